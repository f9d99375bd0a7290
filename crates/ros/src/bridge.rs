//! The simulator over ROS: an episode of a suite, with the robot's scan, odometry, TF and
//! global path published on a ROS 1 master and the robot driven by what arrives on
//! `/cmd_vel`, so that the node, or any ROS planner, can be tested against DynaBARN.
//!
//! The bridge is a [`LocalPlanner`] to the episode loop: the loop, the LiDAR noise and the
//! outcome record are those of an in-process run ([`Suite::run_built`]); only the planner
//! sits on the other side of the master. Two modes:
//!
//! - **real time** (default): scans at 50 Hz and odometry at 20 Hz by the wall clock (times
//!   `speed`); the newest `/cmd_vel` drives the robot, a stop once none has come for
//!   `cmd_timeout` (0.5 s), as a base controller's watchdog does;
//! - **lock-step** (`lockstep`): as fast as the planner answers. At each control step the
//!   bridge publishes odometry and waits for the stamped command that answers it (the node's
//!   `cmd_vel_stamped`, stamped with that odometry), re-sending the step's scan and odometry
//!   if no answer comes within `resend_after`. The planner then sees exactly what it sees
//!   in-process, so the outcome is the in-process one.

use crate::convert::{header, odom_msg, path_msg, scan_msg, twist_from_msg};
use crate::msgs::{self, Clock, LaserScan, TFMessage, Time, TransformStamped};
use crate::simlink::{LiveMarkers, Pacing, Received, SimLink, SimPlanner, recv_from};
use anyhow::{Context, Result, anyhow};
use lflh_core::lidar::Scan;
use lflh_core::{Pose2, Vec2};
use lflh_planners::Observation;
use lflh_sim::episode::{EpisodeObserver, EpisodeResult, SimConfig};
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Suite};
use roslibrust::ros1::{NodeHandle, Publisher};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tokio::runtime::Runtime;

/// Topic and frame names of the bridge.
#[derive(Debug, Clone)]
pub struct BridgeTopics {
    /// `sensor_msgs/LaserScan` out.
    pub scan: String,
    /// `nav_msgs/Odometry` out.
    pub odom: String,
    /// `nav_msgs/Path` out (latched).
    pub path: String,
    /// `geometry_msgs/Twist` in (real time).
    pub cmd_vel: String,
    /// `geometry_msgs/TwistStamped` in (lock-step).
    pub cmd_vel_stamped: String,
    /// Odometry frame.
    pub odom_frame: String,
    /// Robot base frame.
    pub base_frame: String,
    /// LiDAR frame.
    pub laser_frame: String,
    /// `visualization_msgs/MarkerArray` out: the obstacles and walls (10 Hz), for RViz.
    pub obstacles: String,
}

impl Default for BridgeTopics {
    fn default() -> Self {
        let n = crate::node::NodeTopics::default();
        BridgeTopics {
            scan: n.scan,
            odom: n.odom,
            path: n.path,
            cmd_vel: n.cmd_vel,
            cmd_vel_stamped: n.cmd_vel_stamped,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            laser_frame: "front_laser".into(),
            obstacles: "/obstacles".into(),
        }
    }
}

/// Settings of the bridge.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Lock-step instead of real time.
    pub lockstep: bool,
    /// Names.
    pub topics: BridgeTopics,
    /// How long (s) to wait for a planner to subscribe before giving up.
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

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            lockstep: false,
            topics: BridgeTopics::default(),
            wait_for_planner: 30.0,
            resend_after: 0.5,
            give_up_after: 10.0,
            cmd_timeout: 0.5,
            speed: 1.0,
        }
    }
}

/// The ROS 1 side of [`SimPlanner`]: what is published for a scan and a control step, and the
/// commands that come back.
struct Ros1Link<'a> {
    rt: &'a Runtime,
    topics: &'a BridgeTopics,
    epoch: Time,
    scan_pub: Publisher<LaserScan>,
    odom_pub: Publisher<msgs::Odometry>,
    tf_pub: Publisher<TFMessage>,
    clock_pub: Publisher<Clock>,
    rx: mpsc::Receiver<Received>,
    lidar_max_angle: f64,
    lidar_rate: f64,
    last_scan: Option<LaserScan>,
    last_odom: Option<msgs::Odometry>,
    stamped: bool,
}

impl Ros1Link<'_> {
    fn publish_scan(&self, m: &LaserScan) {
        if let Err(e) = self.rt.block_on(self.scan_pub.publish(m)) {
            log::warn!("cannot publish {}: {e}", self.topics.scan);
        }
    }
}

impl SimLink for Ros1Link<'_> {
    fn send_scan(&mut self, scan: &Scan) {
        let h = header(self.epoch, scan.stamp, &self.topics.laser_frame);
        let m = scan_msg(scan, self.lidar_max_angle, h, self.lidar_rate);
        self.publish_scan(&m);
        self.last_scan = Some(m);
    }

    fn send_step(&mut self, obs: &Observation) -> u64 {
        let t = self.topics;
        let h = header(self.epoch, obs.time, &t.odom_frame);
        let m = odom_msg(&obs.odom, h.clone(), &t.base_frame);
        let tf = TFMessage {
            transforms: vec![transform(h.clone(), &t.base_frame, &obs.odom.pose)],
        };
        let clock = Clock { clock: h.stamp };
        self.rt.block_on(async {
            let _ = self.clock_pub.publish(&clock).await;
            let _ = self.tf_pub.publish(&tf).await;
            if let Err(e) = self.odom_pub.publish(&m).await {
                log::warn!("cannot publish {}: {e}", t.odom);
            }
        });
        let want = m.header.stamp.to_nanos();
        self.last_odom = Some(m);
        want
    }

    fn resend(&mut self) {
        if let Some(s) = &self.last_scan {
            self.publish_scan(s);
        }
        if let Some(o) = &self.last_odom {
            self.rt.block_on(async {
                let _ = self.odom_pub.publish(o).await;
            });
        }
    }

    fn recv(&mut self, wait: Duration) -> Received {
        recv_from(&self.rx, wait)
    }

    fn cmd_topic(&self) -> &str {
        if self.stamped {
            &self.topics.cmd_vel_stamped
        } else {
            &self.topics.cmd_vel
        }
    }
}

fn transform(h: msgs::Header, child: &str, p: &Pose2) -> TransformStamped {
    TransformStamped {
        header: h,
        child_frame_id: child.into(),
        transform: msgs::Transform {
            translation: msgs::Vector3 {
                x: p.x,
                y: p.y,
                z: 0.0,
            },
            rotation: msgs::Quaternion::from_yaw(p.yaw),
        },
    }
}

/// What one bridged episode gave.
#[derive(Debug, Clone)]
pub struct BridgeRun {
    /// The outcome record (as `eval` writes it).
    pub row: EpisodeRow,
    /// The episode's result.
    pub result: EpisodeResult,
    /// Odometry messages published (control steps).
    pub control_steps: u64,
    /// Wall-clock seconds the episode took.
    pub wall_s: f64,
    /// Lock-step: from publishing a step's odometry to receiving its answer (transport both
    /// ways plus the planner).
    pub round_trip: Option<crate::node::LatencyStats>,
}

/// The bridge's registration with the master: its publishers and the commands received.
struct Links {
    nh: NodeHandle,
    scan_pub: Publisher<LaserScan>,
    odom_pub: Publisher<msgs::Odometry>,
    path_pub: Publisher<msgs::Path>,
    tf_pub: Publisher<TFMessage>,
    static_pub: Publisher<TFMessage>,
    clock_pub: Publisher<Clock>,
    marker_pub: Publisher<msgs::MarkerArray>,
    rx: mpsc::Receiver<Received>,
}

/// Registers the node, advertises every topic and subscribes to the planner's commands
/// (stamped in lock-step, plain in real time), forwarded to the returned receiver.
async fn connect(master_uri: &str, node_name: &str, cfg: &BridgeConfig) -> Result<Links> {
    let t = &cfg.topics;
    let nh = NodeHandle::new(master_uri, node_name)
        .await
        .with_context(|| {
            format!("cannot register node {node_name} with the ROS master at {master_uri}")
        })?;
    let scan_pub = nh.advertise::<LaserScan>(&t.scan, 10, false).await?;
    let odom_pub = nh.advertise::<msgs::Odometry>(&t.odom, 10, false).await?;
    let path_pub = nh.advertise::<msgs::Path>(&t.path, 1, true).await?;
    let tf_pub = nh.advertise::<TFMessage>("/tf", 10, false).await?;
    let static_pub = nh.advertise::<TFMessage>("/tf_static", 1, true).await?;
    let clock_pub = nh.advertise::<Clock>("/clock", 10, false).await?;
    let marker_pub = nh
        .advertise::<msgs::MarkerArray>(&t.obstacles, 2, false)
        .await?;
    let (tx, rx) = mpsc::channel();
    if cfg.lockstep {
        let mut sub = nh
            .subscribe::<msgs::TwistStamped>(&t.cmd_vel_stamped, 100)
            .await?;
        tokio::spawn(async move {
            while let Some(m) = sub.next().await {
                if let Ok(m) = m
                    && tx
                        .send(Received::Stamped(
                            m.header.stamp.to_nanos(),
                            twist_from_msg(&m.twist),
                        ))
                        .is_err()
                {
                    break;
                }
            }
        });
    } else {
        let mut sub = nh.subscribe::<msgs::Twist>(&t.cmd_vel, 10).await?;
        tokio::spawn(async move {
            while let Some(m) = sub.next().await {
                if let Ok(m) = m
                    && tx
                        .send(Received::Plain(Instant::now(), twist_from_msg(&m)))
                        .is_err()
                {
                    break;
                }
            }
        });
    }
    Ok(Links {
        nh,
        scan_pub,
        odom_pub,
        path_pub,
        tf_pub,
        static_pub,
        clock_pub,
        marker_pub,
        rx,
    })
}

/// Waits for a planner: someone subscribed to both the scan and the odometry (an error after
/// `wait_for_planner` seconds), then briefly for the latched path and the planner's command
/// publisher to connect.
fn wait_for_planner(links: &Links, cfg: &BridgeConfig) -> Result<()> {
    let t = &cfg.topics;
    let waited = Instant::now();
    log::info!(
        "waiting for a planner to subscribe to {} and {}",
        t.scan,
        t.odom
    );
    while !(links.scan_pub.has_connected_clients() && links.odom_pub.has_connected_clients()) {
        if waited.elapsed().as_secs_f64() > cfg.wait_for_planner {
            return Err(anyhow!(
                "no planner subscribed to {} and {} within {:.0} s",
                t.scan,
                t.odom,
                cfg.wait_for_planner
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Give the planner's subscription to the (latched) path a moment to connect: a planner
    // that plans along the path needs it before the first step. Planners that take no path
    // start without it after 2 s.
    let waited = Instant::now();
    while !links.path_pub.has_connected_clients() && waited.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
    }
    // And its command publisher a moment to reach our subscription.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

/// Runs episode `spec` of `suite` over the ROS master at `master_uri`.
#[allow(clippy::too_many_arguments)]
pub fn run_bridge(
    master_uri: &str,
    node_name: &str,
    suite: &Suite,
    spec: EpisodeSpec,
    sim: &SimConfig,
    seed: u64,
    cfg: &BridgeConfig,
    observer: Option<&mut dyn EpisodeObserver>,
) -> Result<BridgeRun> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let built = suite.build(spec, seed).map_err(|e| anyhow!(e))?;
    let t = &cfg.topics;
    let links = rt.block_on(connect(master_uri, node_name, cfg))?;
    let epoch = Time::from_sec(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs() as f64)
            .unwrap_or(0.0),
    );
    let path = path_msg(&built.0.task.global_path, header(epoch, 0.0, &t.odom_frame));
    let mount = Pose2::new(sim.lidar.mount_x, sim.lidar.mount_y, 0.0);
    let statics = TFMessage {
        transforms: vec![transform(
            header(epoch, 0.0, &t.base_frame),
            &t.laser_frame,
            &mount,
        )],
    };
    rt.block_on(async {
        links.path_pub.publish(&path).await?;
        links.static_pub.publish(&statics).await?;
        anyhow::Ok(())
    })?;
    wait_for_planner(&links, cfg)?;

    let goal: Vec2 = built.0.task.goal;
    log::info!(
        "{} {} trial {}: start ({:.2}, {:.2}), goal ({:.2}, {:.2}), {}",
        suite.name,
        built.0.name,
        spec.trial,
        built.0.task.start.x,
        built.0.task.start.y,
        goal.x,
        goal.y,
        if cfg.lockstep {
            "lock-step"
        } else {
            "real time"
        }
    );
    let link = Ros1Link {
        rt: &rt,
        topics: t,
        epoch,
        scan_pub: links.scan_pub,
        odom_pub: links.odom_pub,
        tf_pub: links.tf_pub,
        clock_pub: links.clock_pub,
        rx: links.rx,
        lidar_max_angle: sim.lidar.angle_max,
        lidar_rate: sim.lidar.rate_hz,
        last_scan: None,
        last_odom: None,
        stamped: cfg.lockstep,
    };
    let mut planner = SimPlanner::new(
        link,
        Pacing {
            lockstep: cfg.lockstep,
            speed: cfg.speed,
            resend_after: cfg.resend_after,
            give_up_after: cfg.give_up_after,
            cmd_timeout: cfg.cmd_timeout,
        },
    );
    let markers = links.marker_pub;
    let mut live = LiveMarkers::new(
        epoch,
        &t.odom_frame,
        |m: msgs::MarkerArray| {
            let _ = rt.block_on(markers.publish(&m));
        },
        observer,
    );
    let started = Instant::now();
    let (row, result) = suite
        .run_built(spec, seed, built, &mut planner, sim, Some(&mut live))
        .map_err(|e| anyhow!(e))?;
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(f) = planner.failure.take() {
        return Err(anyhow!(f));
    }
    let control_steps = planner.control_steps;
    let round_trip = (!planner.round_trips.is_empty())
        .then(|| crate::node::LatencyStats::of(&mut planner.round_trips, 0));
    drop(live);
    drop(planner);
    drop(links.nh);
    Ok(BridgeRun {
        row,
        result,
        control_steps,
        wall_s,
        round_trip,
    })
}
