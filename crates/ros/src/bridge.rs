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
use anyhow::{Context, Result, anyhow};
use lflh_core::lidar::Scan;
use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::{LocalPlanner, Observation};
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

/// What arrives on the command topic.
enum Cmd {
    Plain(Instant, Twist),
    Stamped(u64, Twist),
}

/// The planner side of the episode loop: publishes, and waits for or takes commands.
struct RosPlanner<'a> {
    rt: &'a Runtime,
    cfg: &'a BridgeConfig,
    epoch: Time,
    wall_start: Instant,
    scan_pub: Publisher<LaserScan>,
    odom_pub: Publisher<msgs::Odometry>,
    tf_pub: Publisher<TFMessage>,
    clock_pub: Publisher<Clock>,
    rx: mpsc::Receiver<Cmd>,
    lidar_max_angle: f64,
    lidar_rate: f64,
    last_scan: Option<LaserScan>,
    latest: Option<(Instant, Twist)>,
    failure: Option<String>,
    published_odom: u64,
    round_trips: Vec<f64>,
}

impl RosPlanner<'_> {
    fn pace(&self, t: f64) {
        if self.cfg.lockstep {
            return;
        }
        let due = self.wall_start + Duration::from_secs_f64(t / self.cfg.speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }

    fn publish_scan(&self, m: &LaserScan) {
        if let Err(e) = self.rt.block_on(self.scan_pub.publish(m)) {
            log::warn!("cannot publish {}: {e}", self.cfg.topics.scan);
        }
    }

    fn publish_odom(&self, obs: &Observation) -> msgs::Odometry {
        let t = &self.cfg.topics;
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
        m
    }
}

impl LocalPlanner for RosPlanner<'_> {
    fn name(&self) -> &str {
        "ros"
    }

    fn on_scan(&mut self, scan: &Scan) {
        if self.failure.is_some() {
            // The episode only runs out now; flooding the planner helps nobody.
            return;
        }
        self.pace(scan.stamp);
        let h = header(self.epoch, scan.stamp, &self.cfg.topics.laser_frame);
        let m = scan_msg(scan, self.lidar_max_angle, h, self.lidar_rate);
        self.publish_scan(&m);
        self.last_scan = Some(m);
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        if self.failure.is_some() {
            return Twist::ZERO;
        }
        self.pace(obs.time);
        let odom = self.publish_odom(obs);
        self.published_odom += 1;
        if !self.cfg.lockstep {
            while let Ok(c) = self.rx.try_recv() {
                if let Cmd::Plain(at, t) = c {
                    self.latest = Some((at, t));
                }
            }
            return match self.latest {
                Some((at, t)) if at.elapsed().as_secs_f64() <= self.cfg.cmd_timeout => t,
                _ => Twist::ZERO,
            };
        }
        let want = odom.header.stamp.to_nanos();
        let started = Instant::now();
        let mut resend_at = started + Duration::from_secs_f64(self.cfg.resend_after);
        loop {
            let wait = resend_at.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(wait) {
                Ok(Cmd::Stamped(ns, t)) if ns == want => {
                    self.round_trips.push(started.elapsed().as_secs_f64());
                    return t;
                }
                Ok(_) => continue,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if started.elapsed().as_secs_f64() >= self.cfg.give_up_after {
                        self.failure = Some(format!(
                            "no command answered the odometry at t = {:.2} s within {:.1} s (is the planner node running, with the odometry trigger?)",
                            obs.time, self.cfg.give_up_after
                        ));
                        return Twist::ZERO;
                    }
                    if let Some(s) = &self.last_scan {
                        self.publish_scan(s);
                    }
                    self.rt.block_on(async {
                        let _ = self.odom_pub.publish(&odom).await;
                    });
                    resend_at = Instant::now() + Duration::from_secs_f64(self.cfg.resend_after);
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    self.failure = Some(format!(
                        "the subscription to {} ended",
                        self.cfg.topics.cmd_vel_stamped
                    ));
                    return Twist::ZERO;
                }
            }
        }
    }
}

/// Publishes the obstacles as markers while the episode runs, and passes everything on to
/// the caller's observer (a recorder, say).
struct LiveMarkers<'a, 'b> {
    rt: &'a Runtime,
    publisher: Publisher<msgs::MarkerArray>,
    epoch: Time,
    frame: String,
    next: f64,
    scene: lflh_core::Scene,
    inner: Option<&'b mut dyn EpisodeObserver>,
}

impl EpisodeObserver for LiveMarkers<'_, '_> {
    fn on_step(
        &mut self,
        time: f64,
        robot: &lflh_core::RobotState,
        world: &lflh_sim::world::World,
        cmd: Twist,
    ) {
        if time >= self.next - 1e-9 {
            self.next += 0.1;
            let m = crate::record::obstacle_markers(
                world,
                header(self.epoch, time, &self.frame),
                &mut self.scene,
            );
            let _ = self.rt.block_on(self.publisher.publish(&m));
        }
        if let Some(o) = self.inner.as_deref_mut() {
            o.on_step(time, robot, world, cmd);
        }
    }

    fn on_scan(&mut self, scan: &Scan, robot: &lflh_core::RobotState) {
        if let Some(o) = self.inner.as_deref_mut() {
            o.on_scan(scan, robot);
        }
    }

    fn finish(
        &mut self,
        row: &EpisodeRow,
        result: &EpisodeResult,
    ) -> Result<(), lflh_sim::SimError> {
        match self.inner.as_deref_mut() {
            Some(o) => o.finish(row, result),
            None => Ok(()),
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
    rx: mpsc::Receiver<Cmd>,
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
                        .send(Cmd::Stamped(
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
                        .send(Cmd::Plain(Instant::now(), twist_from_msg(&m)))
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
    let mut planner = RosPlanner {
        rt: &rt,
        cfg,
        epoch,
        wall_start: Instant::now(),
        scan_pub: links.scan_pub,
        odom_pub: links.odom_pub,
        tf_pub: links.tf_pub,
        clock_pub: links.clock_pub,
        rx: links.rx,
        lidar_max_angle: sim.lidar.angle_max,
        lidar_rate: sim.lidar.rate_hz,
        last_scan: None,
        latest: None,
        failure: None,
        published_odom: 0,
        round_trips: Vec::new(),
    };
    let mut live = LiveMarkers {
        rt: &rt,
        publisher: links.marker_pub,
        epoch,
        frame: t.odom_frame.clone(),
        next: 0.0,
        scene: Default::default(),
        inner: observer,
    };
    let started = Instant::now();
    let (row, result) = suite
        .run_built(spec, seed, built, &mut planner, sim, Some(&mut live))
        .map_err(|e| anyhow!(e))?;
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(f) = planner.failure.take() {
        return Err(anyhow!(f));
    }
    let control_steps = planner.published_odom;
    let round_trip = (!planner.round_trips.is_empty())
        .then(|| crate::node::LatencyStats::of(&mut planner.round_trips, 0));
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
