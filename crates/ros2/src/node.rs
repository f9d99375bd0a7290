//! The ROS 2 local-planner node: `sensor_msgs/LaserScan` (sensor-data QoS),
//! `nav_msgs/Odometry`, a global plan (`nav_msgs/Path`, as Nav2's planner server publishes
//! it) or a goal (`geometry_msgs/PoseStamped`) in; `geometry_msgs/TwistStamped` (or `Twist`)
//! out, with markers of the chosen trajectory and the safety layer's verdict.
//!
//! The decisions are `lflh-ros`'s [`NodeCore`], the logic the ROS 1 node runs: ROS 2
//! messages are converted to its message types and fed to it, so both nodes plan the same
//! command from the same scan and odometry. What this node adds is ROS 2's side:
//!
//! - **frames**: the LiDAR's mounting comes from TF (`base_frame` → the scan's frame, from
//!   `/tf_static` or `/tf`) or a parameter, and a scan from a LiDAR mounted elsewhere than
//!   the planner's is re-projected onto the planner's beams; a global plan or goal in another
//!   frame than the odometry's (Nav2's `map`) is brought into the odometry frame through TF;
//! - **bad input stops the robot at once**: a frame with no transform, a NaN in an odometry,
//!   plan or goal message, a scan whose geometry is unusable: a zero command, a throttled log
//!   line naming the problem, and the node keeps running; driving resumes with the next
//!   usable message on that topic. Stale inputs (a scan or odometry older than 0.5 s by the
//!   node's clock) stop it as in the ROS 1 node;
//! - **parameters**: the topics, frames and planner settings are declared as ROS 2
//!   parameters ([`crate::params`]), read-only while the node runs.
//!
//! A `LaserScan` range of NaN is REP 117's invalid measurement and counts as no return, as
//! LiDAR drivers mean it; a NaN in the scan's geometry is bad input.

use crate::params;
use crate::tf::{TfTree, compose};
use crate::{DEFAULT_QOS, DdsConfig, LATCHED_QOS, SENSOR_QOS, make_node, publisher, subscription};
use anyhow::Result;
use futures::{FutureExt, StreamExt};
use lflh_core::{Pose2, Twist, Vec2};
use lflh_msgs::ros2::{self as m2, Header, MarkerArray, Time};
use lflh_msgs::{ColorRGBA, Point, Vector3};
use lflh_planners::CommandSource;
use lflh_ros::node::{Command, LatencyStats, NodeCore, Why};
use ros2_client::{NodeOptions, ParameterValue, Publisher};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Topic names of the node (relative names resolve in the node's namespace).
#[derive(Debug, Clone)]
pub struct PlanTopics {
    /// `sensor_msgs/LaserScan` in.
    pub scan: String,
    /// `nav_msgs/Odometry` in.
    pub odom: String,
    /// `nav_msgs/Path` in (Nav2's planner server publishes `/plan`).
    pub plan: String,
    /// `geometry_msgs/PoseStamped` in (RViz's and Nav2's `/goal_pose`).
    pub goal: String,
    /// Commands out.
    pub cmd_vel: String,
    /// `visualization_msgs/MarkerArray` out: the chosen trajectory and the verdict.
    pub markers: String,
}

impl Default for PlanTopics {
    fn default() -> Self {
        PlanTopics {
            scan: "scan".into(),
            odom: "odom".into(),
            plan: "plan".into(),
            goal: "goal_pose".into(),
            cmd_vel: "cmd_vel".into(),
            markers: "dyna_lflh/markers".into(),
        }
    }
}

/// Settings of the ROS 2 node.
#[derive(Debug, Clone)]
pub struct PlanNodeConfig {
    /// Node name (`/namespace/name` or a bare name).
    pub name: String,
    /// Topics.
    pub topics: PlanTopics,
    /// `TwistStamped` commands (Jazzy's Nav2 and the BARN harness); `false`: `Twist`, for
    /// Humble-era stacks.
    pub stamped: bool,
    /// Subscribe to scans and odometry reliably (lossless; matches only reliable publishers)
    /// instead of with sensor-data QoS (best effort, matches every publisher). Lock-stepped
    /// simulation wants every scan.
    pub reliable_inputs: bool,
    /// The robot's base frame (TF's parent of the LiDAR's frame).
    pub base_frame: String,
    /// The LiDAR's mounting on the base (x, y, yaw); `None`: from TF.
    pub lidar_mount: Option<Pose2>,
    /// Publish markers.
    pub markers: bool,
    /// How far ahead (s) the trajectory marker rolls the command out.
    pub marker_horizon: f64,
    /// Settings shown as ROS 2 parameters (besides the node's own).
    pub parameters: Vec<(String, ParameterValue)>,
    /// At most one log line per kind of problem in this interval.
    pub log_every: Duration,
}

impl Default for PlanNodeConfig {
    fn default() -> Self {
        PlanNodeConfig {
            name: "dyna_lflh".into(),
            topics: PlanTopics::default(),
            stamped: true,
            reliable_inputs: false,
            base_frame: "base_link".into(),
            lidar_mount: None,
            markers: true,
            marker_horizon: 2.0,
            parameters: Vec::new(),
            log_every: Duration::from_secs(2),
        }
    }
}

impl PlanNodeConfig {
    /// The node's own settings as parameters.
    pub fn own_parameters(&self) -> Vec<(String, ParameterValue)> {
        let s = |v: &str| ParameterValue::String(v.to_string());
        let t = &self.topics;
        let mut p = vec![
            ("scan_topic".into(), s(&t.scan)),
            ("odom_topic".into(), s(&t.odom)),
            ("plan_topic".into(), s(&t.plan)),
            ("goal_topic".into(), s(&t.goal)),
            ("cmd_vel_topic".into(), s(&t.cmd_vel)),
            ("markers_topic".into(), s(&t.markers)),
            (
                "stamped_cmd_vel".into(),
                ParameterValue::Boolean(self.stamped),
            ),
            (
                "reliable_inputs".into(),
                ParameterValue::Boolean(self.reliable_inputs),
            ),
            ("base_frame".into(), s(&self.base_frame)),
            ("markers".into(), ParameterValue::Boolean(self.markers)),
        ];
        if let Some(m) = self.lidar_mount {
            p.push((
                "lidar_pose".into(),
                ParameterValue::DoubleArray(vec![m.x, m.y, m.yaw]),
            ));
        }
        p
    }
}

/// Stop lines at most once per kind and interval: "the newest scan is 0.52 s old" and
/// "… 0.57 s old" are one kind.
struct Throttle {
    every: Duration,
    last: HashMap<String, Instant>,
}

impl Throttle {
    fn kind(why: &str) -> String {
        why.chars()
            .filter(|c| !c.is_ascii_digit() && *c != '.')
            .take(80)
            .collect()
    }

    fn due(&mut self, why: &str, now: Instant) -> bool {
        let k = Self::kind(why);
        match self.last.get(&k) {
            Some(t) if now.saturating_duration_since(*t) < self.every => false,
            _ => {
                self.last.insert(k, now);
                true
            }
        }
    }
}

/// A plan or goal as it came, kept to be brought into the odometry frame again when TF
/// changes.
#[derive(Debug, Clone, Default)]
struct Raw {
    plan: Option<m2::Path>,
    goal: Option<m2::PoseStamped>,
    tf_generation: u64,
}

/// The node's ROS 2-side state around the shared [`NodeCore`].
pub struct Ros2Planner {
    /// The shared logic.
    pub core: NodeCore,
    cfg: PlanNodeConfig,
    tf: TfTree,
    odom_frame: Option<String>,
    raw: Raw,
    mount_from_tf: Option<Pose2>,
    said: std::collections::HashSet<String>,
    seen_restarts: u64,
    /// Lines for the log: (warning?, text).
    pub log: Vec<(bool, String)>,
}

fn strip(f: &str) -> &str {
    f.strip_prefix('/').unwrap_or(f)
}

fn finite_pose(p: &lflh_msgs::Pose) -> bool {
    [
        p.position.x,
        p.position.y,
        p.position.z,
        p.orientation.x,
        p.orientation.y,
        p.orientation.z,
        p.orientation.w,
    ]
    .iter()
    .all(|v| v.is_finite())
}

impl Ros2Planner {
    /// The ROS 2 side around `core`.
    pub fn new(mut core: NodeCore, cfg: PlanNodeConfig) -> Ros2Planner {
        if let Some(m) = cfg.lidar_mount {
            core.set_lidar_mount(m);
        }
        Ros2Planner {
            core,
            cfg,
            tf: TfTree::new(),
            odom_frame: None,
            raw: Raw::default(),
            mount_from_tf: None,
            said: Default::default(),
            seen_restarts: 0,
            log: Vec::new(),
        }
    }

    fn once(&mut self, warn: bool, line: String) {
        if self.said.insert(line.clone()) {
            self.log.push((warn, line));
        }
    }

    /// A `/tf` or `/tf_static` message.
    pub fn on_tf(&mut self, m: &m2::TFMessage) {
        for why in self.tf.insert_all(m) {
            self.once(true, format!("/tf: {why}"));
        }
    }

    /// A scan arrived at `now`.
    pub fn on_scan(&mut self, m: &m2::LaserScan, now: Instant) -> Option<Command> {
        if self.cfg.lidar_mount.is_none() {
            let frame = strip(&m.header.frame_id).to_string();
            if frame.is_empty() {
                self.once(
                    true,
                    "scans have no frame_id: taking the LiDAR to be mounted where the planner's is"
                        .into(),
                );
            } else {
                match self.tf.lookup(&self.cfg.base_frame, &frame) {
                    Some(p) => {
                        if self.mount_from_tf != Some(p) {
                            self.mount_from_tf = Some(p);
                            self.core.set_lidar_mount(p);
                        }
                        self.core.input_ok("tf");
                    }
                    None => {
                        return Some(self.core.on_bad_input(
                            "tf",
                            format!(
                                "no transform from `{}` to the scan's frame `{frame}` (publish it on /tf_static, or give the LiDAR's pose as a parameter)",
                                self.cfg.base_frame
                            ),
                        ));
                    }
                }
            }
        }
        // The stop for an earlier bad scan is lifted first, so that this scan, if usable, is
        // planned on at once; an unusable one sets it again.
        self.core.input_ok("scan");
        let r = m
            .to_ros1()
            .map_err(|e| e.to_string())
            .and_then(|r1| self.core.on_scan(&r1, now).map_err(|e| e.to_string()));
        self.after_restart();
        self.take_core_lines();
        r.unwrap_or_else(|e| Some(self.core.on_bad_input("scan", e)))
    }

    /// Odometry arrived at `now`.
    pub fn on_odom(&mut self, m: &m2::Odometry, now: Instant) -> Option<Command> {
        // The odometry's frame first: the plan and goal are brought into it before this
        // odometry is planned on (with the odometry trigger, at once).
        let frame = strip(&m.header.frame_id).to_string();
        if self.odom_frame.as_deref() != Some(frame.as_str()) {
            self.odom_frame = Some(frame);
            self.raw.tf_generation = u64::MAX;
        }
        self.refresh_targets();
        // As for scans: lifted first, set again by an unusable message.
        self.core.input_ok("odometry");
        let r = m
            .to_ros1()
            .map_err(|e| e.to_string())
            .and_then(|r1| self.core.on_odom(&r1, now).map_err(|e| e.to_string()));
        self.after_restart();
        self.take_core_lines();
        r.unwrap_or_else(|e| Some(self.core.on_bad_input("odometry", e)))
    }

    /// A global plan arrived.
    pub fn on_plan(&mut self, m: &m2::Path) -> Option<Command> {
        if let Some(k) = m.poses.iter().position(|p| !finite_pose(&p.pose)) {
            return Some(self.core.on_bad_input(
                "plan",
                format!("pose {k} of the global plan has non-finite values"),
            ));
        }
        self.core.input_ok("plan");
        self.raw.plan = Some(m.clone());
        self.raw.tf_generation = u64::MAX;
        self.refresh_targets();
        None
    }

    /// A goal arrived.
    pub fn on_goal(&mut self, m: &m2::PoseStamped) -> Option<Command> {
        if !finite_pose(&m.pose) {
            return Some(
                self.core
                    .on_bad_input("goal", "the goal has non-finite values".into()),
            );
        }
        self.core.input_ok("goal");
        self.raw.goal = Some(m.clone());
        self.raw.tf_generation = u64::MAX;
        self.refresh_targets();
        None
    }

    /// The plan and goal in the odometry frame, again if TF changed since.
    fn refresh_targets(&mut self) {
        if self.raw.tf_generation == self.tf.generation() {
            return;
        }
        let Some(odom) = self.odom_frame.clone() else {
            // Until odometry names its frame.
            return;
        };
        self.raw.tf_generation = self.tf.generation();
        let into_odom = |tf: &TfTree, frame: &str| -> Result<Pose2, String> {
            let f = strip(frame);
            if f.is_empty() || f == odom {
                return Ok(Pose2::new(0.0, 0.0, 0.0));
            }
            tf.lookup(&odom, f)
                .ok_or_else(|| format!("no transform from the odometry frame `{odom}` to `{f}`"))
        };
        if let Some(p) = self.raw.plan.clone() {
            match into_odom(&self.tf, &p.header.frame_id) {
                Ok(t) => {
                    let mut r1 = lflh_msgs::Path {
                        header: lflh_msgs::Header {
                            frame_id: odom.clone(),
                            stamp: lflh_msgs::Time::from_nanos(crate::stamp_ns(p.header.stamp)),
                            seq: 0,
                        },
                        poses: Vec::with_capacity(p.poses.len()),
                    };
                    for ps in &p.poses {
                        let q = compose(t, Pose2::new(ps.pose.position.x, ps.pose.position.y, 0.0));
                        let mut pose = ps.pose;
                        pose.position.x = q.x;
                        pose.position.y = q.y;
                        r1.poses.push(lflh_msgs::PoseStamped {
                            header: r1.header.clone(),
                            pose,
                        });
                    }
                    self.core.on_path(&r1);
                    self.core.input_ok("plan-tf");
                }
                Err(e) => {
                    // The stop goes out at the next tick (the core holds it until TF joins).
                    let _ = self.core.on_bad_input("plan-tf", e);
                }
            }
        }
        if let Some(g) = self.raw.goal.clone() {
            match into_odom(&self.tf, &g.header.frame_id) {
                Ok(t) => {
                    let q = compose(t, Pose2::new(g.pose.position.x, g.pose.position.y, 0.0));
                    self.core
                        .on_goal(Vec2::new(q.x, q.y), crate::stamp_ns(g.header.stamp));
                    self.core.input_ok("goal-tf");
                }
                Err(e) => {
                    let _ = self.core.on_bad_input("goal-tf", e);
                }
            }
        }
        self.take_core_lines();
    }

    /// After the core started over (time went back): the plan and goal of the timeline that
    /// ended are dropped here too, as the core drops its own (see `NodeCore`'s restart).
    fn after_restart(&mut self) {
        let (n, at) = self.core.restarts();
        if n == self.seen_restarts {
            return;
        }
        self.seen_restarts = n;
        let stale = |t: m2::Time| crate::stamp_ns(t) > at + 1_000_000_000;
        if self
            .raw
            .plan
            .as_ref()
            .is_some_and(|p| stale(p.header.stamp))
        {
            self.raw.plan = None;
        }
        if self
            .raw
            .goal
            .as_ref()
            .is_some_and(|g| stale(g.header.stamp))
        {
            self.raw.goal = None;
        }
    }

    fn take_core_lines(&mut self) {
        for n in self.core.notes.drain(..) {
            self.log.push((true, n));
        }
        for n in self.core.info.drain(..) {
            self.log.push((false, n));
        }
    }

    /// The control timer fired.
    pub fn on_tick(&mut self, now: Instant) -> Option<Command> {
        self.refresh_targets();
        // Bad input is the reason to give, before "no scan has arrived" (a scan whose frame
        // has no transform is never handed on).
        if let Some(why) = self.core.blocked() {
            return Some(Command::stop(why));
        }
        let c = self.core.on_tick(now);
        self.take_core_lines();
        c
    }

    /// The staleness watchdog fired.
    pub fn on_watchdog(&mut self, now: Instant) -> Option<Command> {
        self.core.on_watchdog(now)
    }
}

/// The chosen trajectory (the command rolled out as a unicycle from the pose it was planned
/// at) and a text of the verdict, for RViz or Foxglove.
pub fn markers(c: &Command, frame: &str, stamp: Time, horizon: f64) -> MarkerArray {
    let header = Header {
        stamp,
        frame_id: frame.to_string(),
    };
    let (color, verdict) = match (&c.why, c.source) {
        (Why::Stop(why), _) => (rgba(0.9, 0.1, 0.1), format!("STOP: {why}")),
        (_, None | Some(CommandSource::Planner)) => (rgba(0.1, 0.8, 0.2), "planner".to_string()),
        (_, Some(s)) => (
            match s {
                CommandSource::NextBest => rgba(0.9, 0.8, 0.1),
                CommandSource::Stop | CommandSource::BackUp => rgba(0.95, 0.5, 0.1),
                _ => rgba(0.9, 0.1, 0.1),
            },
            format!("safety layer: {}", s.name()),
        ),
    };
    let Some(pose) = c.pose else {
        return MarkerArray { markers: vec![] };
    };
    let mut points = Vec::new();
    let (mut p, dt) = (pose, 0.05);
    let steps = (horizon / dt).ceil().max(1.0) as usize;
    for _ in 0..=steps {
        points.push(Point {
            x: p.x,
            y: p.y,
            z: 0.05,
        });
        p = unicycle(p, c.twist, dt);
    }
    let line = m2::Marker {
        header: header.clone(),
        ns: "trajectory".into(),
        id: 0,
        kind: m2::Marker::LINE_STRIP,
        scale: Vector3 {
            x: 0.03,
            ..Default::default()
        },
        color,
        points,
        pose: lflh_ros::convert::pose_msg(&Pose2::new(0.0, 0.0, 0.0)),
        ..Default::default()
    };
    let text = m2::Marker {
        header,
        ns: "verdict".into(),
        id: 1,
        kind: m2::Marker::TEXT_VIEW_FACING,
        pose: lflh_ros::convert::pose_msg(&Pose2::new(pose.x, pose.y, 0.0)),
        scale: Vector3 {
            z: 0.2,
            ..Default::default()
        },
        color,
        text: format!(
            "v {:.2} m/s, ω {:.2} rad/s · {verdict}",
            c.twist.v, c.twist.omega
        ),
        ..Default::default()
    };
    MarkerArray {
        markers: vec![line, text],
    }
}

fn rgba(r: f32, g: f32, b: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a: 0.9 }
}

/// The unicycle's exact motion over `dt` at a constant command: an arc of chord
/// 2·v/ω·sin(ω·dt/2) along the heading at mid-step.
fn unicycle(p: Pose2, t: Twist, dt: f64) -> Pose2 {
    let half = 0.5 * t.omega * dt;
    let chord = if half.abs() > 1e-9 {
        t.v * dt * half.sin() / half
    } else {
        t.v * dt
    };
    let yaw = p.yaw + half;
    Pose2::new(
        p.x + chord * yaw.cos(),
        p.y + chord * yaw.sin(),
        p.yaw + t.omega * dt,
    )
}

enum CmdPublisher {
    Stamped(Publisher<m2::TwistStamped>),
    Plain(Publisher<lflh_msgs::Twist>),
}

/// What a run of the node did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlanRun {
    /// From a scan's arrival to the publication of the command planned on it.
    pub latency: LatencyStats,
    /// Commands published (planned and stops).
    pub published: usize,
}

/// Runs the node on `dds` until `shutdown` resolves or an internal error occurs; the robot is
/// told to stop either way.
pub fn run_plan_node(
    dds: &DdsConfig,
    cfg: PlanNodeConfig,
    core: NodeCore,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<PlanRun> {
    let ctx = dds.context()?;
    let mut options = NodeOptions::new().start_parameter_services(true);
    let own = cfg.own_parameters();
    let declared: HashMap<String, ParameterValue> =
        own.iter().chain(cfg.parameters.iter()).cloned().collect();
    for (k, v) in &declared {
        options = options.declare_parameter(k, v.clone());
    }
    // The values the node runs with are the only ones it takes (declaring them is a set).
    let options =
        options.parameter_validator(Box::new(move |name, value| match declared.get(name) {
            Some(v) if v == value => Ok(()),
            None if name == "use_sim_time" => Ok(()),
            _ => Err(params::read_only(name)),
        }));
    let mut node = make_node(&ctx, &cfg.name, options)?;
    let t = cfg.topics.clone();
    let input_qos = if cfg.reliable_inputs {
        DEFAULT_QOS
    } else {
        SENSOR_QOS
    };
    let scan_sub = subscription::<m2::LaserScan>(&mut node, &t.scan, input_qos.clone())?;
    let odom_sub = subscription::<m2::Odometry>(&mut node, &t.odom, input_qos)?;
    let plan_sub = subscription::<m2::Path>(&mut node, &t.plan, DEFAULT_QOS)?;
    let goal_sub = subscription::<m2::PoseStamped>(&mut node, &t.goal, DEFAULT_QOS)?;
    let tf_sub = subscription::<m2::TFMessage>(&mut node, "/tf", DEFAULT_QOS)?;
    let tf_static_sub = subscription::<m2::TFMessage>(&mut node, "/tf_static", LATCHED_QOS)?;
    let cmd = if cfg.stamped {
        CmdPublisher::Stamped(publisher(&mut node, &t.cmd_vel, DEFAULT_QOS)?)
    } else {
        CmdPublisher::Plain(publisher(&mut node, &t.cmd_vel, DEFAULT_QOS)?)
    };
    let marker_pub = publisher::<MarkerArray>(&mut node, &t.markers, DEFAULT_QOS)?;
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("cannot start the node's spinner: {e:?}"))?;
    let spin_task = smol::spawn(spinner.spin());

    let name = cfg.name.clone();
    log::info!(
        "{name}: planner {} on {} + {} + {} (or {}) -> {} ({}; {:?} trigger at {} Hz)",
        core.planner_name(),
        t.scan,
        t.odom,
        t.plan,
        t.goal,
        t.cmd_vel,
        if cfg.stamped { "TwistStamped" } else { "Twist" },
        core.config().trigger,
        core.config().rate_hz,
    );
    let rate = core.config().rate_hz;
    let mut throttle = Throttle {
        every: cfg.log_every,
        last: HashMap::new(),
    };
    let mut node_state = Ros2Planner::new(core, cfg.clone());
    let mut latencies = Vec::new();
    let mut stops = 0usize;
    let mut published = 0usize;
    let mut stopped_for: Option<String> = None;
    let base = cfg.base_frame.clone();

    let publish = |c: &Command, odom_frame: &str| -> Result<()> {
        let tw = lflh_ros::convert::twist_msg(c.twist);
        match &cmd {
            CmdPublisher::Stamped(p) => p
                .publish(m2::TwistStamped {
                    header: Header {
                        stamp: Time::from_nanos(c.answers),
                        frame_id: base.clone(),
                    },
                    twist: tw,
                })
                .map_err(|e| format!("{e:?}")),
            CmdPublisher::Plain(p) => p.publish(tw).map_err(|e| format!("{e:?}")),
        }
        .map_err(|e| anyhow::anyhow!("cannot publish on {}: {e}", t.cmd_vel))?;
        if cfg.markers && (c.pose.is_some() || matches!(c.why, Why::Stop(_))) {
            let m = markers(
                c,
                odom_frame,
                Time::from_nanos(c.answers),
                cfg.marker_horizon,
            );
            if !m.markers.is_empty() {
                let _ = marker_pub.publish(m);
            }
        }
        Ok(())
    };

    let result: Result<()> = smol::block_on(async {
        let mut scans = Box::pin(scan_sub.async_stream());
        let mut odoms = Box::pin(odom_sub.async_stream());
        let mut plans = Box::pin(plan_sub.async_stream());
        let mut goals = Box::pin(goal_sub.async_stream());
        let mut tfs = Box::pin(tf_sub.async_stream());
        let mut tf_statics = Box::pin(tf_static_sub.async_stream());
        let mut tick = StreamExt::fuse(smol::Timer::interval(Duration::from_secs_f64(1.0 / rate)));
        // Staleness is checked every 10 ms, so a stop goes out within 10 ms of the limit.
        let mut watchdog = StreamExt::fuse(smol::Timer::interval(Duration::from_millis(10)));
        let shutdown = shutdown.fuse();
        futures::pin_mut!(shutdown);
        loop {
            let now_out: Option<Command> = futures::select! {
                _ = shutdown => break Ok(()),
                m = scans.select_next_some() => match m {
                    Ok((m, _)) => node_state.on_scan(&m, Instant::now()),
                    Err(e) => Some(node_state.core.on_bad_input("scan", format!("message does not decode: {e:?}"))),
                },
                m = odoms.select_next_some() => match m {
                    Ok((m, _)) => node_state.on_odom(&m, Instant::now()),
                    Err(e) => Some(node_state.core.on_bad_input("odometry", format!("message does not decode: {e:?}"))),
                },
                m = plans.select_next_some() => match m {
                    Ok((m, _)) => node_state.on_plan(&m),
                    Err(e) => Some(node_state.core.on_bad_input("plan", format!("message does not decode: {e:?}"))),
                },
                m = goals.select_next_some() => match m {
                    Ok((m, _)) => node_state.on_goal(&m),
                    Err(e) => Some(node_state.core.on_bad_input("goal", format!("message does not decode: {e:?}"))),
                },
                m = tfs.select_next_some() => { if let Ok((m, _)) = m { node_state.on_tf(&m); } None },
                m = tf_statics.select_next_some() => { if let Ok((m, _)) = m { node_state.on_tf(&m); } None },
                _ = tick.select_next_some() => node_state.on_tick(Instant::now()),
                _ = watchdog.select_next_some() => node_state.on_watchdog(Instant::now()),
            };
            let now = Instant::now();
            for (warn, line) in node_state.log.drain(..) {
                if warn {
                    log::warn!("{name}: {line}");
                } else {
                    log::info!("{name}: {line}");
                }
            }
            let Some(c) = now_out else { continue };
            match &c.why {
                Why::Stop(why) => {
                    stops += 1;
                    if throttle.due(why, now) {
                        log::warn!("{name}: stopping the robot: {why}");
                    }
                    stopped_for = Some(why.clone());
                }
                Why::Planned | Why::Repeated => {
                    if stopped_for.take().is_some() {
                        log::info!("{name}: inputs are usable again; driving");
                    }
                }
            }
            let frame = node_state
                .odom_frame
                .clone()
                .unwrap_or_else(|| "odom".into());
            if let Err(e) = publish(&c, &frame) {
                break Err(e);
            }
            published += 1;
            if let Some(f) = node_state.core.fatal.take() {
                break Err(anyhow::anyhow!(f));
            }
            if c.why == Why::Planned
                && let Some(a) = c.scan_arrival
            {
                latencies.push(a.elapsed().as_secs_f64());
            }
        }
    });
    // Stop the robot whatever happened; a second publication covers a lost first one.
    let stop = Command::stop("shutting down".into());
    for _ in 0..2 {
        let _ = publish(&stop, "odom");
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(spin_task);
    match &result {
        Ok(()) => log::info!("{name}: shutting down; the robot was told to stop"),
        Err(e) => log::error!("{name}: {e:#}; the robot was told to stop"),
    }
    result.map(|()| PlanRun {
        latency: LatencyStats::of(&mut latencies, stops),
        published: published + 2,
    })
}
