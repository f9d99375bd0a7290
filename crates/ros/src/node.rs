//! The local-planner node: scan, odometry and global plan in, `/cmd_vel` out.
//!
//! [`NodeCore`] is the node's logic without any I/O, so it can be tested message by message;
//! [`run_node`] wires it to a ROS 1 master through `roslibrust`.
//!
//! Two triggers decide when the planner runs:
//!
//! - [`Trigger::Timer`] (the default, as on the robot): every control period (20 Hz) on the
//!   newest scan and odometry;
//! - [`Trigger::Odometry`]: once per odometry message, as soon as the scan that precedes it
//!   (by the scan's `scan_time`) has arrived. A lock-stepped simulator publishes odometry at
//!   each control step, so the planner sees exactly what it would see in-process.
//!
//! Whatever the trigger, the robot is told to stop (a zero command, with the reason in the
//! log) while the newest scan or odometry is older than `stale_after` (0.5 s) by the
//! node's own clock (checked every 10 ms, and repeated at every control tick), before any has arrived, when the planner's command is not finite, on
//! shutdown, and on an internal error (after which the node exits).

use crate::RosError;
use crate::convert::{ScanAdapter, odom_from_msg, path_from_msg};
use crate::msgs::{self, LaserScan, Time};
use lflh_core::lidar::{LidarSpec, Scan};
use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::{CommandSource, LocalPlanner, Observation, Odometry};
use serde::Serialize;
use std::time::{Duration, Instant};

/// When the planner runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// At the control rate on the newest data.
    Timer,
    /// Once per odometry message.
    Odometry,
}

/// Settings of the node.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// When the planner runs.
    pub trigger: Trigger,
    /// Control rate (Hz) of the timer (and of the staleness check).
    pub rate_hz: f64,
    /// Age (s) beyond which a scan or odometry is too old to drive on.
    pub stale_after: f64,
    /// The scan geometry the planner was trained on (scans are resampled to it).
    pub lidar: LidarSpec,
    /// With [`Trigger::Odometry`]: how long (s) to wait for the scan that precedes an
    /// odometry message before planning with the newest scan there is. Long by default: the
    /// trigger serves lock-stepped simulation, where that scan is sure to come and planning
    /// without it would break the equality with the in-process run (5 s: a sample lost on a
    /// loaded machine can take a DDS writer's heartbeat period, 1 s, to be repaired).
    pub scan_wait: f64,
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            trigger: Trigger::Timer,
            rate_hz: 20.0,
            stale_after: 0.5,
            lidar: LidarSpec::default(),
            scan_wait: 5.0,
        }
    }
}

/// Why a command was sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Why {
    /// The planner's command.
    Planned,
    /// A repeat of the command already sent for this odometry stamp (a re-sent message).
    Repeated,
    /// A stop, for the reason given.
    Stop(String),
}

/// A command to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// The command.
    pub twist: Twist,
    /// Stamp of the odometry it answers (ns; zero for stops not tied to one).
    pub answers: u64,
    /// Why.
    pub why: Why,
    /// Arrival of the newest scan it used (for latency figures).
    pub scan_arrival: Option<Instant>,
    /// What produced a planned command (the planner or its safety layer), where the planner
    /// says.
    pub source: Option<CommandSource>,
    /// The robot's pose (odometry frame) the command was planned from.
    pub pose: Option<Pose2>,
}

impl Command {
    /// A stop, for the reason given.
    pub fn stop(why: String) -> Command {
        Command {
            twist: Twist::ZERO,
            answers: 0,
            why: Why::Stop(why),
            scan_arrival: None,
            source: None,
            pose: None,
        }
    }
}

/// The node's logic: feed it messages with their arrival times, get commands back.
pub struct NodeCore {
    planner: Box<dyn LocalPlanner>,
    adapter: ScanAdapter,
    cfg: NodeConfig,
    origin_ns: Option<u64>,
    scan: Option<Scan>,
    scan_stamp_ns: u64,
    scan_period_ns: u64,
    scan_arrival: Option<Instant>,
    odom: Option<(Odometry, u64)>,
    odom_arrival: Option<Instant>,
    pending: Option<Instant>,
    answered: Option<(u64, Twist)>,
    path: Vec<Vec2>,
    path_frame: String,
    odom_frame: String,
    /// Warnings worth one log line each (frame mismatch, time going backwards, …).
    pub notes: Vec<String>,
    /// Facts worth one log line each (how the LiDAR's scans are mapped onto the planner's).
    pub info: Vec<String>,
    described_scan: Option<(usize, u32, u32)>,
    goal: Option<Vec2>,
    path_stamp_ns: u64,
    goal_stamp_ns: u64,
    restarts: u64,
    restart_ns: u64,
    bad_input: std::collections::BTreeMap<String, String>,
    /// An internal error after which the node must stop the robot and exit.
    pub fatal: Option<String>,
    stopped_stale: bool,
}

impl NodeCore {
    /// A node around `planner`.
    pub fn new(planner: Box<dyn LocalPlanner>, cfg: NodeConfig) -> Self {
        NodeCore {
            planner,
            adapter: ScanAdapter::new(cfg.lidar.clone()),
            cfg,
            origin_ns: None,
            scan: None,
            scan_stamp_ns: 0,
            scan_period_ns: 20_000_000,
            scan_arrival: None,
            odom: None,
            odom_arrival: None,
            pending: None,
            answered: None,
            path: Vec::new(),
            path_frame: String::new(),
            odom_frame: String::new(),
            notes: Vec::new(),
            info: Vec::new(),
            described_scan: None,
            goal: None,
            path_stamp_ns: 0,
            goal_stamp_ns: 0,
            restarts: 0,
            restart_ns: 0,
            bad_input: Default::default(),
            fatal: None,
            stopped_stale: false,
        }
    }

    /// The planner's name.
    pub fn planner_name(&self) -> &str {
        self.planner.name()
    }

    /// The settings the node runs with.
    pub fn config(&self) -> &NodeConfig {
        &self.cfg
    }

    /// Where the robot's LiDAR is mounted on the base (x, y, yaw), when it is known (from TF
    /// or a parameter); scans are then re-projected onto the planner's LiDAR if the two
    /// differ.
    pub fn set_lidar_mount(&mut self, mount: Pose2) {
        let adapter = ScanAdapter::new(self.cfg.lidar.clone()).with_source_mount(mount);
        if adapter.source_mount() != self.adapter.source_mount() {
            // Said again with the next scan.
            self.described_scan = None;
        }
        self.adapter = adapter;
    }

    /// A goal stamped `stamp_ns` arrived (in the odometry frame): with no global plan, the
    /// planner drives along the straight line to it.
    pub fn on_goal(&mut self, goal: Vec2, stamp_ns: u64) {
        self.goal = Some(goal);
        self.goal_stamp_ns = stamp_ns;
    }

    /// How many times the node has started over (time went back), and the stamp of the
    /// message that made it start over the last time.
    pub fn restarts(&self) -> (u64, u64) {
        (self.restarts, self.restart_ns)
    }

    /// A message on `source` could not be used (`why`): the robot stops now, and stays
    /// stopped until a usable message comes on that topic ([`NodeCore::input_ok`]).
    pub fn on_bad_input(&mut self, source: &str, why: String) -> Command {
        let c = Command::stop(format!("{source}: {why}"));
        self.bad_input.insert(source.to_string(), why);
        self.pending = None;
        c
    }

    /// A usable message came on `source`: lifts the stop [`NodeCore::on_bad_input`] set.
    pub fn input_ok(&mut self, source: &str) {
        self.bad_input.remove(source);
    }

    /// Why the robot must not drive on its inputs now (bad input on some topic), if so.
    pub fn blocked(&self) -> Option<String> {
        self.bad_input
            .iter()
            .next()
            .map(|(s, w)| format!("{s}: {w}"))
    }

    fn rel(&mut self, stamp: Time) -> Result<f64, RosError> {
        let ns = stamp.to_nanos();
        let origin = *self.origin_ns.get_or_insert(ns);
        if ns + 1_000_000_000 < origin {
            return Err(RosError::Message("time went backwards".into()));
        }
        Ok((ns as i128 - origin as i128) as f64 / 1e9)
    }

    /// Starts over at the message stamped `at_ns`: a new episode (time went backwards, as
    /// when a simulation restarts or a bag loops). A global plan or goal stamped more than a
    /// second after `at_ns` belongs to the timeline that ended and is dropped; one stamped
    /// before is the new episode's, which may have come first.
    fn restart(&mut self, why: &str, at_ns: u64) {
        self.notes.push(format!("{why}: resetting the planner"));
        self.restarts += 1;
        self.restart_ns = at_ns;
        if self.path_stamp_ns > at_ns + 1_000_000_000 {
            self.path.clear();
        }
        if self.goal_stamp_ns > at_ns + 1_000_000_000 {
            self.goal = None;
        }
        self.planner.reset();
        self.origin_ns = None;
        self.scan = None;
        self.scan_stamp_ns = 0;
        self.odom = None;
        self.pending = None;
        self.answered = None;
    }

    /// A scan arrived at `now`.
    pub fn on_scan(&mut self, msg: &LaserScan, now: Instant) -> Result<Option<Command>, RosError> {
        let ns = msg.header.stamp.to_nanos();
        if self.scan.is_some() && ns <= self.scan_stamp_ns {
            if ns + 1_000_000_000 < self.scan_stamp_ns {
                self.restart("scan stamps went back by more than 1 s", ns);
            } else {
                // A repeat (a lock-stepped simulator re-sends) or an out-of-order scan: the
                // planner has seen it or newer, but the sensor is alive.
                if ns == self.scan_stamp_ns {
                    self.scan_arrival = Some(now);
                    if self.pending.is_some() && self.scan_covers_odom() {
                        return Ok(self.plan(now));
                    }
                }
                return Ok(None);
            }
        }
        let t = match self.rel(msg.header.stamp) {
            Ok(t) => t,
            Err(_) => {
                self.restart("scan stamp is before the start of this run", ns);
                self.rel(msg.header.stamp)?
            }
        };
        let scan = self.adapter.convert(msg, t)?;
        let geometry = (
            msg.ranges.len(),
            msg.angle_min.to_bits(),
            msg.angle_increment.to_bits(),
        );
        if self.described_scan != Some(geometry) {
            self.described_scan = Some(geometry);
            self.info.push(self.adapter.describe(msg));
        }
        if msg.scan_time.is_finite() && msg.scan_time > 0.0 {
            self.scan_period_ns = (msg.scan_time as f64 * 1e9).round() as u64;
        }
        self.planner.on_scan(&scan);
        self.scan = Some(scan);
        self.scan_stamp_ns = ns;
        self.scan_arrival = Some(now);
        if self.pending.is_some() && self.scan_covers_odom() {
            return Ok(self.plan(now));
        }
        Ok(None)
    }

    /// Odometry arrived at `now`.
    pub fn on_odom(
        &mut self,
        msg: &msgs::Odometry,
        now: Instant,
    ) -> Result<Option<Command>, RosError> {
        let odom = odom_from_msg(msg)?;
        let ns = msg.header.stamp.to_nanos();
        if let Some((_, last)) = self.odom
            && ns + 1_000_000_000 < last
        {
            self.restart("odometry stamps went back by more than 1 s", ns);
        }
        if self.odom_frame != msg.header.frame_id {
            self.odom_frame = msg.header.frame_id.clone();
            self.check_frames();
        }
        if self.rel(msg.header.stamp).is_err() {
            self.restart("odometry stamp is before the start of this run", ns);
            self.rel(msg.header.stamp)?;
        }
        self.odom = Some((odom, ns));
        self.odom_arrival = Some(now);
        if self.cfg.trigger != Trigger::Odometry {
            return Ok(None);
        }
        if let Some((stamp, twist)) = self.answered
            && stamp == ns
        {
            // The same odometry again (a lock-stepped simulator re-sends when an answer is
            // slow): answer as before, without running the planner twice.
            return Ok(Some(Command {
                twist,
                answers: ns,
                why: Why::Repeated,
                scan_arrival: self.scan_arrival,
                source: self.planner.command_source(),
                pose: Some(self.odom.expect("just stored").0.pose),
            }));
        }
        self.pending = Some(now);
        if self.scan_covers_odom() {
            return Ok(self.plan(now));
        }
        Ok(None)
    }

    /// A global plan arrived.
    pub fn on_path(&mut self, msg: &msgs::Path) {
        self.path = path_from_msg(msg);
        self.path_stamp_ns = msg.header.stamp.to_nanos();
        if self.path_frame != msg.header.frame_id {
            self.path_frame = msg.header.frame_id.clone();
            self.check_frames();
        }
    }

    fn check_frames(&mut self) {
        if !self.path_frame.is_empty()
            && !self.odom_frame.is_empty()
            && self.path_frame != self.odom_frame
        {
            self.notes.push(format!(
                "the global plan is in frame `{}` but odometry in `{}`; the node uses the plan as if it were in the odometry frame",
                self.path_frame, self.odom_frame
            ));
        }
    }

    /// Whether the newest scan is the last one taken at or before the pending odometry.
    fn scan_covers_odom(&self) -> bool {
        match (&self.scan, self.odom) {
            (Some(_), Some((_, ns))) => self.scan_stamp_ns + self.scan_period_ns > ns,
            _ => false,
        }
    }

    /// Why the robot must stop now, if it must.
    pub fn stale(&self, now: Instant) -> Option<String> {
        let limit = Duration::from_secs_f64(self.cfg.stale_after);
        match (self.scan_arrival, self.odom_arrival) {
            (None, _) => Some("no scan has arrived yet".into()),
            (_, None) => Some("no odometry has arrived yet".into()),
            (Some(s), Some(o)) => {
                let (sa, oa) = (
                    now.saturating_duration_since(s),
                    now.saturating_duration_since(o),
                );
                if sa > limit {
                    Some(format!("the newest scan is {:.2} s old", sa.as_secs_f64()))
                } else if oa > limit {
                    Some(format!(
                        "the newest odometry is {:.2} s old",
                        oa.as_secs_f64()
                    ))
                } else {
                    None
                }
            }
        }
    }

    /// The watchdog (faster than the control rate) fired at `now`: a stop the moment the
    /// inputs go stale, rather than at the next control tick. Only the first check that finds
    /// them stale answers; the control ticks repeat the stop after that.
    pub fn on_watchdog(&mut self, now: Instant) -> Option<Command> {
        match self.stale(now) {
            Some(why) if !self.stopped_stale => {
                self.stopped_stale = true;
                self.pending = None;
                Some(Command::stop(why))
            }
            Some(_) => None,
            None => {
                self.stopped_stale = false;
                None
            }
        }
    }

    /// The control timer fired at `now`.
    pub fn on_tick(&mut self, now: Instant) -> Option<Command> {
        if let Some(why) = self.stale(now) {
            self.pending = None;
            self.stopped_stale = true;
            return Some(Command::stop(why));
        }
        match self.cfg.trigger {
            Trigger::Timer => self.plan(now),
            Trigger::Odometry => match self.pending {
                Some(since)
                    if now.saturating_duration_since(since).as_secs_f64() >= self.cfg.scan_wait =>
                {
                    self.notes.push(format!(
                        "the scan before odometry at {:.3} s did not arrive within {:.2} s; planning with the newest",
                        self.odom.map_or(0.0, |o| o.1 as f64 / 1e9),
                        self.cfg.scan_wait
                    ));
                    self.plan(now)
                }
                _ => None,
            },
        }
    }

    fn plan(&mut self, now: Instant) -> Option<Command> {
        self.pending = None;
        if let Some(why) = self.stale(now) {
            return Some(Command::stop(why));
        }
        if let Some(why) = self.blocked() {
            return Some(Command::stop(why));
        }
        let (Some(scan), Some((odom, ns))) = (&self.scan, self.odom) else {
            return Some(Command::stop("waiting for a scan and odometry".into()));
        };
        // With a goal and no global plan, the straight line to the goal is the plan.
        let line;
        let path: &[Vec2] = match (self.path.is_empty(), self.goal) {
            (true, Some(g)) => {
                line = [odom.pose.position(), g];
                &line
            }
            _ => &self.path,
        };
        let Some(&goal) = path.last() else {
            return Some(Command::stop(
                "no global plan or goal has arrived (or the plan is empty)".into(),
            ));
        };
        let time = (ns as i128 - self.origin_ns.unwrap_or(ns) as i128) as f64 / 1e9;
        let obs = Observation {
            time,
            scan,
            odom,
            global_path: path,
            goal,
        };
        // A panicking planner is an internal error: stop the robot and end the node.
        let planner = &mut self.planner;
        let twist =
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| planner.plan(&obs))) {
                Ok(t) => t,
                Err(p) => {
                    let msg = p
                        .downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                        .unwrap_or_else(|| "unknown panic".into());
                    self.fatal = Some(format!("the planner failed: {msg}"));
                    return Some(Command::stop("internal error in the planner".into()));
                }
            };
        if !twist.is_finite() {
            return Some(Command::stop(format!(
                "the planner returned a non-finite command ({twist:?})"
            )));
        }
        self.answered = Some((ns, twist));
        Some(Command {
            twist,
            answers: ns,
            why: Why::Planned,
            scan_arrival: self.scan_arrival,
            source: self.planner.command_source(),
            pose: Some(odom.pose),
        })
    }
}

/// Latency figures of a run (ms), from the arrival of the newest scan a command used to its
/// publication.
#[derive(Debug, Clone, Default, Serialize)]
pub struct LatencyStats {
    /// Commands the planner computed.
    pub planned: usize,
    /// Stops sent.
    pub stops: usize,
    /// Median latency (ms).
    pub median_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// Largest (ms).
    pub max_ms: f64,
}

impl LatencyStats {
    /// Figures of `samples` (s).
    pub fn of(samples: &mut [f64], stops: usize) -> LatencyStats {
        lflh_core::stats::sort(samples);
        let q =
            |p: f64| lflh_core::stats::quantile_sorted(samples, p).map_or(f64::NAN, |s| s * 1e3);
        LatencyStats {
            planned: samples.len(),
            stops,
            median_ms: q(0.5),
            p99_ms: q(0.99),
            max_ms: q(1.0),
        }
    }
}

/// Topic names of the node.
#[derive(Debug, Clone)]
pub struct NodeTopics {
    /// `sensor_msgs/LaserScan` in.
    pub scan: String,
    /// `nav_msgs/Odometry` in.
    pub odom: String,
    /// `nav_msgs/Path` in.
    pub path: String,
    /// `geometry_msgs/Twist` out.
    pub cmd_vel: String,
    /// `geometry_msgs/TwistStamped` out: the same commands, stamped with the odometry they
    /// answer (zero for stops), for lock-stepped simulation and for logs.
    pub cmd_vel_stamped: String,
}

impl Default for NodeTopics {
    fn default() -> Self {
        NodeTopics {
            scan: "/front/scan".into(),
            odom: "/odometry/filtered".into(),
            path: "/move_base/TrajectoryPlannerROS/global_plan".into(),
            cmd_vel: "/cmd_vel".into(),
            cmd_vel_stamped: "/dyna_lflh/cmd_vel_stamped".into(),
        }
    }
}

/// Runs the node on the master at `master_uri` until `shutdown` resolves or an internal error
/// occurs; the robot is stopped either way. Returns the latency figures.
#[cfg(feature = "network")]
pub async fn run_node(
    master_uri: &str,
    node_name: &str,
    topics: &NodeTopics,
    mut core: NodeCore,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<LatencyStats> {
    use anyhow::Context;
    use roslibrust::ros1::NodeHandle;

    let nh = NodeHandle::new(master_uri, node_name)
        .await
        .with_context(|| {
            format!("cannot register node {node_name} with the ROS master at {master_uri}")
        })?;
    let cmd = nh
        .advertise::<msgs::Twist>(&topics.cmd_vel, 10, false)
        .await?;
    let cmd_stamped = nh
        .advertise::<msgs::TwistStamped>(&topics.cmd_vel_stamped, 10, false)
        .await?;
    let mut scan_sub = nh.subscribe::<LaserScan>(&topics.scan, 10).await?;
    let mut odom_sub = nh.subscribe::<msgs::Odometry>(&topics.odom, 10).await?;
    let mut path_sub = nh.subscribe::<msgs::Path>(&topics.path, 2).await?;
    log::info!(
        "{node_name}: planner {} on {} + {} + {} -> {} ({:?} trigger)",
        core.planner_name(),
        topics.scan,
        topics.odom,
        topics.path,
        topics.cmd_vel,
        core.cfg.trigger
    );
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / core.cfg.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // Staleness is checked every 10 ms, so a stop goes out within 10 ms of the limit.
    let mut watchdog = tokio::time::interval(Duration::from_millis(10));
    watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    let mut latencies: Vec<f64> = Vec::new();
    let mut stops = 0usize;
    let mut last_stop: Option<String> = None;
    let mut bad_input_logged = std::collections::HashSet::new();

    let publish = async |c: &Command| -> anyhow::Result<()> {
        cmd.publish(&crate::convert::twist_msg(c.twist)).await?;
        let stamped = msgs::TwistStamped {
            header: msgs::Header {
                seq: 0,
                stamp: Time::from_nanos(c.answers),
                frame_id: "base_link".into(),
            },
            twist: crate::convert::twist_msg(c.twist),
        };
        cmd_stamped.publish(&stamped).await?;
        Ok(())
    };

    let result: anyhow::Result<()> = loop {
        let now_out = tokio::select! {
            _ = &mut shutdown => break Ok(()),
            m = scan_sub.next() => match m {
                Some(Ok(m)) => core.on_scan(&m, Instant::now()).map_err(|e| format!("{}: {e}", topics.scan)),
                Some(Err(e)) => Err(format!("{}: message does not decode: {e}", topics.scan)),
                None => break Err(anyhow::anyhow!("the subscription to {} ended", topics.scan)),
            },
            m = odom_sub.next() => match m {
                Some(Ok(m)) => core.on_odom(&m, Instant::now()).map_err(|e| format!("{}: {e}", topics.odom)),
                Some(Err(e)) => Err(format!("{}: message does not decode: {e}", topics.odom)),
                None => break Err(anyhow::anyhow!("the subscription to {} ended", topics.odom)),
            },
            m = path_sub.next() => match m {
                Some(Ok(m)) => { core.on_path(&m); Ok(None) }
                Some(Err(e)) => Err(format!("{}: message does not decode: {e}", topics.path)),
                None => break Err(anyhow::anyhow!("the subscription to {} ended", topics.path)),
            },
            _ = tick.tick() => Ok(core.on_tick(Instant::now())),
            _ = watchdog.tick() => Ok(core.on_watchdog(Instant::now())),
        };
        for n in core.notes.drain(..) {
            log::warn!("{node_name}: {n}");
        }
        for n in core.info.drain(..) {
            log::info!("{node_name}: {n}");
        }
        let out = match now_out {
            Ok(o) => o,
            Err(e) => {
                // Bad input is dropped (the staleness check stops the robot if it persists);
                // each kind of problem is logged once.
                let key: String = e.chars().take(60).collect();
                if bad_input_logged.insert(key) {
                    log::warn!("{node_name}: dropped a message: {e}");
                }
                None
            }
        };
        let Some(c) = out else { continue };
        match &c.why {
            Why::Stop(why) => {
                stops += 1;
                // One line per reason: "the newest scan is 0.52 s old" and "… 0.57 s old" are
                // the same reason.
                let kind = |w: &str| {
                    w.split(|c: char| c.is_ascii_digit())
                        .next()
                        .unwrap_or("")
                        .to_string()
                };
                if last_stop.as_deref().map(kind) != Some(kind(why)) {
                    log::warn!("{node_name}: stopping the robot: {why}");
                }
                last_stop = Some(why.clone());
            }
            Why::Planned | Why::Repeated => {
                if last_stop.take().is_some() {
                    log::info!("{node_name}: inputs are fresh again; driving");
                }
            }
        }
        if let Err(e) = publish(&c).await {
            break Err(e.context(format!("cannot publish on {}", topics.cmd_vel)));
        }
        if let Some(f) = core.fatal.take() {
            break Err(anyhow::anyhow!(f));
        }
        if c.why == Why::Planned
            && let Some(a) = c.scan_arrival
        {
            latencies.push(a.elapsed().as_secs_f64());
        }
    };
    // Stop the robot whatever happened; a second publication covers a lost first one.
    let stop = Command::stop("shutting down".into());
    for _ in 0..2 {
        let _ = publish(&stop).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    match &result {
        Ok(()) => log::info!("{node_name}: shutting down; the robot was told to stop"),
        Err(e) => log::error!("{node_name}: {e:#}; the robot was told to stop"),
    }
    result.map(|()| LatencyStats::of(&mut latencies, stops))
}
