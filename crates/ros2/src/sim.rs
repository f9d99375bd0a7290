//! The simulator over ROS 2: episodes of a suite (DynaBARN sets A and B, any `.world`, the
//! arena, random fields) published as a robot would be, and the robot driven by the commands
//! any ROS 2 stack sends, so that a ROS 2 planner is scored on DynaBARN in minutes and
//! without Gazebo.
//!
//! | topic | type | QoS | when |
//! |---|---|---|---|
//! | `/clock` | `rosgraph_msgs/Clock` | reliable | every scan and control step |
//! | `scan` | `sensor_msgs/LaserScan` (frame `laser`) | reliable, last 10 | every scan |
//! | `odom` | `nav_msgs/Odometry` (`odom` → `base_link`) | reliable, last 10 | every control step |
//! | `/tf` | `tf2_msgs/TFMessage` (`odom` → `base_link`) | reliable | every control step |
//! | `/tf_static` | `tf2_msgs/TFMessage` (`base_link` → `laser`) | latched | once per episode |
//! | `plan` | `nav_msgs/Path` (the global path, `odom`) | latched | each episode, again every 1 s |
//! | `goal_pose` | `geometry_msgs/PoseStamped` | latched | each episode |
//! | `obstacles` | `visualization_msgs/MarkerArray` | reliable | 10 Hz |
//! | `cmd_vel` (in) | `geometry_msgs/TwistStamped` (or `Twist`) | reliable | |
//!
//! The episode loop, the LiDAR noise and the outcome record are the in-process ones
//! ([`Suite::run_built`]); only the planner is on the other side of DDS. Two modes:
//!
//! - **lock-step**: at each control step the simulator publishes the step's odometry and
//!   waits for a `TwistStamped` stamped at that odometry's stamp or up to 1 s after it (the planner node
//!   with the odometry trigger stamps its answer with the odometry it answers; a stack on sim
//!   time stamps with the `/clock` time, which is the step's), re-sending the step's scan
//!   and odometry if none comes within `resend_after`. It runs as fast as the planner
//!   answers, and a planner that sees every message plans what it plans in-process, so the
//!   outcome is `eval`'s;
//! - **real time**: scans and odometry by the wall clock (times `speed`); the newest command
//!   drives the robot, a stop once none has come for `cmd_timeout` (0.5 s), as a base
//!   controller's watchdog does.
//!
//! Each episode's clock starts 10,000 s before the previous episode's did, so every node on
//! simulated time sees its clock jump back and starts over (the planner node resets its
//! planner, as `eval` does between episodes; TF buffers clear).

use crate::{DEFAULT_QOS, DdsConfig, LATCHED_QOS, absolute, make_node, publisher, subscription};
use anyhow::{Context as _, Result, anyhow};
use futures::StreamExt;
use lflh_core::lidar::Scan;
use lflh_core::{Pose2, Vec2};
use lflh_msgs::ros2::{self as m2, Clock, TFMessage, Time};
use lflh_planners::Observation;
use lflh_ros::convert::{header, odom_msg, path_msg, pose_msg, scan_msg, twist_from_msg};
use lflh_ros::simlink::{LiveMarkers, Pacing, Received, SimLink, SimPlanner, recv_from};
use lflh_sim::episode::{EpisodeObserver, EpisodeResult, SimConfig};
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Suite};
use ros2_client::{Node, NodeOptions, Publisher};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Topic and frame names of the simulator.
#[derive(Debug, Clone)]
pub struct SimTopics {
    /// Scans out.
    pub scan: String,
    /// Odometry out.
    pub odom: String,
    /// The global path out.
    pub plan: String,
    /// The goal out.
    pub goal: String,
    /// Commands in.
    pub cmd_vel: String,
    /// Obstacle markers out.
    pub obstacles: String,
    /// Odometry frame.
    pub odom_frame: String,
    /// Base frame.
    pub base_frame: String,
    /// LiDAR frame.
    pub laser_frame: String,
}

impl Default for SimTopics {
    fn default() -> Self {
        let n = crate::node::PlanTopics::default();
        SimTopics {
            scan: n.scan,
            odom: n.odom,
            plan: n.plan,
            goal: n.goal,
            cmd_vel: n.cmd_vel,
            obstacles: "obstacles".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            laser_frame: "laser".into(),
        }
    }
}

/// Settings of the simulator.
#[derive(Debug, Clone)]
pub struct Ros2SimConfig {
    /// Node name.
    pub name: String,
    /// Lock-step instead of real time.
    pub lockstep: bool,
    /// Commands come as `TwistStamped` (required for lock-step); `false`: `Twist`.
    pub stamped: bool,
    /// Names.
    pub topics: SimTopics,
    /// How long (s) to wait for a planner to subscribe and publish before giving up.
    pub wait_for_planner: f64,
    /// Lock-step: re-send a step's scan and odometry after this long without an answer (s).
    pub resend_after: f64,
    /// Lock-step: give up after this long without an answer (s).
    pub give_up_after: f64,
    /// Real time: stop the robot when no command has come for this long (s).
    pub cmd_timeout: f64,
    /// Real time: simulated seconds per wall second.
    pub speed: f64,
}

impl Default for Ros2SimConfig {
    fn default() -> Self {
        Ros2SimConfig {
            name: "dyna_lflh_sim".into(),
            lockstep: false,
            stamped: true,
            topics: SimTopics::default(),
            wait_for_planner: 30.0,
            resend_after: 0.5,
            give_up_after: 10.0,
            cmd_timeout: 0.5,
            speed: 1.0,
        }
    }
}

/// Seconds between consecutive episodes' clock origins (each earlier than the last).
pub const EPISODE_CLOCK_GAP_S: u64 = 10_000;

struct Pubs {
    clock: Publisher<Clock>,
    scan: Publisher<m2::LaserScan>,
    odom: Publisher<m2::Odometry>,
    tf: Publisher<TFMessage>,
    tf_static: Publisher<TFMessage>,
    plan: Publisher<m2::Path>,
    goal: Publisher<m2::PoseStamped>,
    obstacles: Publisher<m2::MarkerArray>,
}

/// The ROS 2 side of [`SimPlanner`]: what is published for a scan and a control step, and the
/// commands that come back.
struct Ros2Link<'a> {
    topics: &'a SimTopics,
    pubs: &'a Pubs,
    rx: mpsc::Receiver<Received>,
    epoch: lflh_msgs::Time,
    lidar_max_angle: f64,
    lidar_rate: f64,
    last_scan: Option<m2::LaserScan>,
    last_odom: Option<m2::Odometry>,
    path: m2::Path,
    next_path: f64,
    /// The global path `path` holds (to notice a re-planned one: BARN's).
    path_points: Vec<Vec2>,
}

impl Ros2Link<'_> {
    fn clock(&self, t: f64) {
        let h = header(self.epoch, t, "");
        let _ = self.pubs.clock.publish(Clock {
            clock: h.stamp.into(),
        });
    }
}

impl SimLink for Ros2Link<'_> {
    fn send_scan(&mut self, scan: &Scan) {
        let h = header(self.epoch, scan.stamp, &self.topics.laser_frame);
        let m: m2::LaserScan = scan_msg(scan, self.lidar_max_angle, h, self.lidar_rate).into();
        self.clock(scan.stamp);
        if let Err(e) = self.pubs.scan.publish(m.clone()) {
            log::warn!("cannot publish {}: {e:?}", self.topics.scan);
        }
        self.last_scan = Some(m);
    }

    fn send_step(&mut self, obs: &Observation) -> u64 {
        let t = self.topics;
        let h = header(self.epoch, obs.time, &t.odom_frame);
        let m: m2::Odometry = odom_msg(&obs.odom, h.clone(), &t.base_frame).into();
        let tf = TFMessage {
            transforms: vec![transform(h.into(), &t.base_frame, &obs.odom.pose)],
        };
        // A re-planned global path (BARN's, planned on what the LiDAR has seen) goes out
        // at once, as a planner server publishes a new plan, before the odometry that the
        // planner answers.
        if obs.global_path != self.path_points.as_slice() {
            self.path_points = obs.global_path.to_vec();
            self.path =
                path_msg(obs.global_path, header(self.epoch, obs.time, &t.odom_frame)).into();
            self.next_path = obs.time;
        }
        // The global plan again every second, as a planner server republishes it, for
        // subscribers that joined late with volatile QoS.
        if obs.time >= self.next_path {
            let _ = self.pubs.plan.publish(self.path.clone());
            self.next_path = obs.time + 1.0;
        }
        self.clock(obs.time);
        let _ = self.pubs.tf.publish(tf);
        if let Err(e) = self.pubs.odom.publish(m.clone()) {
            log::warn!("cannot publish {}: {e:?}", t.odom);
        }
        let want = crate::stamp_ns(m.header.stamp);
        self.last_odom = Some(m);
        want
    }

    fn resend(&mut self) {
        if let Some(s) = &self.last_scan {
            let _ = self.pubs.scan.publish(s.clone());
        }
        if let Some(o) = &self.last_odom {
            let _ = self.pubs.odom.publish(o.clone());
        }
    }

    fn recv(&mut self, wait: Duration) -> Received {
        recv_from(&self.rx, wait)
    }

    fn cmd_topic(&self) -> &str {
        &self.topics.cmd_vel
    }
}

fn transform(h: m2::Header, child: &str, p: &Pose2) -> m2::TransformStamped {
    m2::TransformStamped {
        header: h,
        child_frame_id: child.into(),
        transform: lflh_msgs::Transform {
            translation: lflh_msgs::Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            },
            rotation: lflh_msgs::Quaternion::from_yaw(p.yaw),
        },
    }
}

/// What one episode over ROS 2 gave.
#[derive(Debug, Clone)]
pub struct SimEpisode {
    /// The outcome record (as `eval` writes it).
    pub row: EpisodeRow,
    /// The episode's result.
    pub result: EpisodeResult,
    /// Odometry messages published (control steps).
    pub control_steps: u64,
    /// Wall-clock seconds the episode took.
    pub wall_s: f64,
    /// Lock-step: from publishing a step's odometry to receiving its answer.
    pub round_trip: Option<lflh_ros::node::LatencyStats>,
    /// Lock-step: each step's round trip (s).
    pub round_trips: Vec<f64>,
}

/// The simulator's DDS node: its publishers and the commands it receives.
pub struct Ros2Sim {
    // Dropped in this order: the endpoints before their node, the node before the context.
    pubs: Pubs,
    rx: Option<mpsc::Receiver<Received>>,
    _reader: smol::Task<()>,
    cmd_topic: String,
    _spin: smol::Task<()>,
    node: Node,
    // Held until the node and its endpoints are gone.
    _ctx: ros2_client::Context,
    cfg: Ros2SimConfig,
    episodes: u64,
}

impl Ros2Sim {
    /// Joins `dds`, advertises every topic and subscribes to the commands.
    pub fn connect(dds: &DdsConfig, cfg: Ros2SimConfig) -> Result<Ros2Sim> {
        let ctx = dds.context()?;
        let mut node = make_node(&ctx, &cfg.name, NodeOptions::new())?;
        let t = &cfg.topics;
        // Deep writer histories: a reader that falls behind a lock-stepped run (a recorder, a
        // visualiser) gets what it missed re-sent instead of losing it, without slowing the
        // run down.
        let stream = DEFAULT_QOS.history(ros2_client::qos::History::KeepLast { depth: 200 });
        let pubs = Pubs {
            clock: publisher(&mut node, "/clock", stream.clone())?,
            scan: publisher(&mut node, &t.scan, stream.clone())?,
            odom: publisher(&mut node, &t.odom, stream.clone())?,
            tf: publisher(&mut node, "/tf", stream.clone())?,
            tf_static: publisher(&mut node, "/tf_static", LATCHED_QOS)?,
            plan: publisher(&mut node, &t.plan, LATCHED_QOS)?,
            goal: publisher(&mut node, &t.goal, LATCHED_QOS)?,
            obstacles: publisher(&mut node, &t.obstacles, stream.clone())?,
        };
        let (tx, rx) = mpsc::channel();
        let cmd_topic = absolute(&node, &t.cmd_vel);
        let reader = if cfg.stamped {
            let sub = subscription::<m2::TwistStamped>(&mut node, &t.cmd_vel, DEFAULT_QOS)?;
            smol::spawn(async move {
                let mut s = Box::pin(sub.async_stream());
                while let Some(m) = s.next().await {
                    if let Ok((m, _)) = m
                        && tx
                            .send(Received::Stamped(
                                crate::stamp_ns(m.header.stamp),
                                twist_from_msg(&m.twist),
                            ))
                            .is_err()
                    {
                        break;
                    }
                }
            })
        } else {
            let sub = subscription::<lflh_msgs::Twist>(&mut node, &t.cmd_vel, DEFAULT_QOS)?;
            smol::spawn(async move {
                let mut s = Box::pin(sub.async_stream());
                while let Some(m) = s.next().await {
                    if let Ok((m, _)) = m
                        && tx
                            .send(Received::Plain(Instant::now(), twist_from_msg(&m)))
                            .is_err()
                    {
                        break;
                    }
                }
            })
        };
        let spinner = node
            .spinner()
            .map_err(|e| anyhow!("cannot start the simulator's spinner: {e:?}"))?;
        let spin = smol::spawn(async move {
            let _ = spinner.spin().await;
        });
        Ok(Ros2Sim {
            cfg,
            _ctx: ctx,
            node,
            pubs,
            rx: Some(rx),
            cmd_topic,
            episodes: 0,
            _spin: spin,
            _reader: reader,
        })
    }

    /// Waits for a planner: a subscriber to the scan and the odometry and a publisher of
    /// commands (an error after `wait_for_planner` seconds).
    pub fn wait_for_planner(&self) -> Result<()> {
        let t = &self.cfg.topics;
        let waited = Instant::now();
        log::info!(
            "waiting for a planner to subscribe to {} and {} and publish on {}",
            t.scan,
            t.odom,
            t.cmd_vel
        );
        loop {
            let subs = self.node.subscription_count(&absolute(&self.node, &t.scan)) > 0
                && self.node.subscription_count(&absolute(&self.node, &t.odom)) > 0;
            if subs && self.node.publisher_count(&self.cmd_topic) > 0 {
                break;
            }
            if waited.elapsed().as_secs_f64() > self.cfg.wait_for_planner {
                return Err(anyhow!(
                    "no planner subscribed to {} and {} and published on {} within {:.0} s",
                    t.scan,
                    t.odom,
                    t.cmd_vel,
                    self.cfg.wait_for_planner
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // Matching is per pair of endpoints: give the other subscriptions (plan, TF) and
        // the planner's command writer a moment to match ours.
        std::thread::sleep(Duration::from_millis(500));
        Ok(())
    }

    /// Runs episode `spec` of `suite`.
    pub fn run_episode(
        &mut self,
        suite: &Suite,
        spec: EpisodeSpec,
        sim: &SimConfig,
        seed: u64,
        observer: Option<&mut dyn EpisodeObserver>,
    ) -> Result<SimEpisode> {
        let built = suite.build(spec, seed).map_err(|e| anyhow!(e))?;
        let t = &self.cfg.topics;
        // Each episode's clock starts earlier than the last one's, so nodes on sim time
        // start over.
        let origin_s = 1_000_000_000u64.saturating_sub(self.episodes * EPISODE_CLOCK_GAP_S);
        self.episodes += 1;
        let epoch = lflh_msgs::Time {
            secs: origin_s as u32,
            nsecs: 0,
        };
        let rx = self
            .rx
            .take()
            .context("the simulator's command channel is gone")?;
        // Drop commands that answered the previous episode.
        while rx.try_recv().is_ok() {}
        let path: m2::Path =
            path_msg(&built.0.task.global_path, header(epoch, 0.0, &t.odom_frame)).into();
        let goal: Vec2 = built.0.task.goal;
        let goal_msg = m2::PoseStamped {
            header: header(epoch, 0.0, &t.odom_frame).into(),
            pose: pose_msg(&Pose2::new(goal.x, goal.y, 0.0)),
        };
        let mount = Pose2::new(sim.lidar.mount_x, sim.lidar.mount_y, 0.0);
        let statics = TFMessage {
            transforms: vec![transform(
                header(epoch, 0.0, &t.base_frame).into(),
                &t.laser_frame,
                &mount,
            )],
        };
        let _ = self.pubs.clock.publish(Clock {
            clock: Time::from(epoch),
        });
        self.pubs
            .tf_static
            .publish(statics)
            .map_err(|e| anyhow!("cannot publish /tf_static: {e:?}"))?;
        self.pubs
            .plan
            .publish(path.clone())
            .map_err(|e| anyhow!("cannot publish {}: {e:?}", t.plan))?;
        self.pubs
            .goal
            .publish(goal_msg)
            .map_err(|e| anyhow!("cannot publish {}: {e:?}", t.goal))?;
        log::debug!(
            "{} {} trial {}: start ({:.2}, {:.2}), goal ({:.2}, {:.2}), {}",
            suite.name,
            built.0.name,
            spec.trial,
            built.0.task.start.x,
            built.0.task.start.y,
            goal.x,
            goal.y,
            if self.cfg.lockstep {
                "lock-step"
            } else {
                "real time"
            }
        );
        let link = Ros2Link {
            topics: &self.cfg.topics,
            pubs: &self.pubs,
            rx,
            epoch,
            lidar_max_angle: sim.lidar.angle_max,
            lidar_rate: sim.lidar.rate_hz,
            last_scan: None,
            last_odom: None,
            path,
            next_path: 1.0,
            path_points: built.0.task.global_path.clone(),
        };
        let c = &self.cfg;
        let mut planner = SimPlanner::new(
            link,
            Pacing {
                lockstep: c.lockstep,
                speed: c.speed,
                resend_after: c.resend_after,
                give_up_after: c.give_up_after,
                cmd_timeout: c.cmd_timeout,
            },
        );
        let obstacles = &self.pubs.obstacles;
        let mut live = LiveMarkers::new(
            epoch,
            &t.odom_frame,
            |m: lflh_msgs::MarkerArray| {
                let _ = obstacles.publish(m.into());
            },
            observer,
        );
        let started = Instant::now();
        let (row, result) = suite
            .run_built(spec, seed, built, &mut planner, sim, Some(&mut live))
            .map_err(|e| anyhow!(e))?;
        let wall_s = started.elapsed().as_secs_f64();
        let failure = planner.failure.take();
        let control_steps = planner.control_steps;
        let round_trips = planner.round_trips.clone();
        let round_trip = (!planner.round_trips.is_empty())
            .then(|| lflh_ros::node::LatencyStats::of(&mut planner.round_trips, 0));
        self.rx = Some(planner.link.rx);
        if let Some(f) = failure {
            return Err(anyhow!(f))
                .with_context(|| format!("{} {} trial {}", suite.name, row.world, spec.trial));
        }
        Ok(SimEpisode {
            row,
            result,
            control_steps,
            wall_s,
            round_trip,
            round_trips,
        })
    }
}

/// What [`run_suite`] gave.
#[derive(Debug, Clone)]
pub struct SuiteRun {
    /// The episodes' outcome records, in order.
    pub rows: Vec<EpisodeRow>,
    /// Their summary (as `eval`'s `summary.json`).
    pub summary: lflh_sim::Summary,
    /// Wall-clock seconds of all episodes.
    pub wall_s: f64,
    /// Control steps over all episodes.
    pub control_steps: u64,
}

/// Runs `specs` of `suite` over ROS 2, one after another, writing `episodes.csv` (after each
/// episode, atomically) and `summary.json` (at the end) into `out` as `eval` writes them,
/// with `planner` as the planner's name in the summary; `on_episode` sees each episode.
#[allow(clippy::too_many_arguments)]
pub fn run_suite(
    sim_node: &mut Ros2Sim,
    suite: &Suite,
    specs: &[EpisodeSpec],
    sim: &SimConfig,
    seed: u64,
    trials: usize,
    planner: &str,
    out: &std::path::Path,
    mut on_episode: impl FnMut(&SimEpisode),
) -> Result<SuiteRun> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut rows = Vec::with_capacity(specs.len());
    let (mut wall_s, mut control_steps) = (0.0, 0);
    for &spec in specs {
        let e = sim_node.run_episode(suite, spec, sim, seed, None)?;
        wall_s += e.wall_s;
        control_steps += e.control_steps;
        on_episode(&e);
        rows.push(e.row);
        lflh_io::write_atomic(
            &out.join("episodes.csv"),
            lflh_sim::runner::episodes_csv(&rows).as_bytes(),
        )?;
    }
    let summary = lflh_sim::Summary::new(&suite.name, planner, seed, trials, &rows);
    let text = serde_json::to_string_pretty(&summary)? + "\n";
    lflh_io::write_atomic(&out.join("summary.json"), text.as_bytes())?;
    Ok(SuiteRun {
        rows,
        summary,
        wall_s,
        control_steps,
    })
}
