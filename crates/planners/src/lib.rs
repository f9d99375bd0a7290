//! `lflh-planners`: the one interface every local planner implements, what planners share,
//! and the planners that need no learning.
//!
//! A planner sees what a robot sees, nothing more: LiDAR scans as they arrive, odometry, the
//! global path and the goal ([`Observation`]). It never reads simulator internals.
//!
//! - [`LocalPlanner`]: the trait, called at the control rate (20 Hz by default);
//! - [`path`]: local goals along the global path; [`global`]: the global path on the static map;
//! - [`costmap`]: the rolling LiDAR costmap with `costmap_2d` semantics; [`mapgrid`]: its
//!   grid distance maps;
//! - [`straight`]: the `straight` reference planner (steers at the local goal, avoids nothing);
//! - [`dwa`]: DWA as ROS `TrajectoryPlannerROS` with `dwa: true`;
//! - [`expert`]: the privileged expert of the behaviour-cloning baseline (sees the future);
//! - [`mppi`]: Log-MPPI and plain MPPI; [`savgol`]: the Savitzky–Golay filter it smooths with;
//!   [`fastmath`]: the branch-free f32 random numbers and functions its rollouts vectorise with.
#![warn(missing_docs)]

pub mod costmap;
pub mod dwa;
pub mod expert;
pub mod fastmath;
pub mod global;
pub mod mapgrid;
pub mod mppi;
pub mod path;
pub mod savgol;
pub mod straight;

use lflh_core::{Pose2, Scan, Twist, Vec2};

/// Odometry as a robot reports it: pose in the odometry frame and body-frame velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// Pose.
    pub pose: Pose2,
    /// Body-frame velocity.
    pub twist: Twist,
}

/// Everything a planner may use at one control step.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Current time (s since the episode began).
    pub time: f64,
    /// The most recent scan.
    pub scan: &'a Scan,
    /// Current odometry.
    pub odom: Odometry,
    /// Global path, start to goal, in the odometry frame.
    pub global_path: &'a [Vec2],
    /// Final goal.
    pub goal: Vec2,
}

/// A local planner: turns observations into velocity commands.
///
/// The simulator (or the ROS node) calls [`LocalPlanner::on_scan`] for every scan as it
/// arrives (50 Hz in DynaBARN), like a subscriber callback, and [`LocalPlanner::plan`] at the
/// control rate. A command that is NaN or infinite is treated as a fault: the robot is stopped
/// and the fault is counted.
pub trait LocalPlanner: Send {
    /// Short name for reports (`dwa`, `straight`, …).
    fn name(&self) -> &str;

    /// Forgets all state from a previous episode.
    fn reset(&mut self) {}

    /// A new scan has arrived. Planners that keep a scan history buffer it here.
    fn on_scan(&mut self, _scan: &Scan) {}

    /// The command to apply until the next control step.
    fn plan(&mut self, obs: &Observation) -> Twist;

    /// What produced the last command [`LocalPlanner::plan`] returned, for diagnostics: a
    /// planner with a safety layer names whether the command is its own or the layer's
    /// replacement; `None` (the default) for a planner with one source.
    fn command_source(&self) -> Option<CommandSource> {
        None
    }
}

/// What produced a command ([`LocalPlanner::command_source`]): the planner's own choice or
/// what its safety layer put in its place (the learned planner's `next-best`, stop,
/// back-up and `escape`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum CommandSource {
    /// The planner's own command (for a learned planner: the network's first choice).
    Planner,
    /// A later command of the planner's own ranking that passed the safety check.
    NextBest,
    /// Standing still, because it passed the check.
    Stop,
    /// Backing up straight, because nothing passed.
    BackUp,
    /// The command the check predicted least unsafe, because nothing passed.
    Escape,
}

impl CommandSource {
    /// Every source, in the order reports list them.
    pub const ALL: [CommandSource; 5] = [
        CommandSource::Planner,
        CommandSource::NextBest,
        CommandSource::Stop,
        CommandSource::BackUp,
        CommandSource::Escape,
    ];

    /// The name in reports (`planner`, `next-best`, `stop`, `back-up`, `escape`).
    pub fn name(self) -> &'static str {
        match self {
            CommandSource::Planner => "planner",
            CommandSource::NextBest => "next-best",
            CommandSource::Stop => "stop",
            CommandSource::BackUp => "back-up",
            CommandSource::Escape => "escape",
        }
    }
}

/// Something that makes fresh planners, one per episode (episodes run in parallel).
pub trait PlannerFactory: Send + Sync {
    /// Name of the planners it makes.
    fn name(&self) -> String;
    /// A new planner in its initial state.
    fn make(&self) -> Box<dyn LocalPlanner>;
    /// A new planner for an episode whose future the harness offers through `oracle`. Only
    /// the privileged expert takes it; every other planner ignores it (the default).
    fn make_privileged(&self, _oracle: expert::Oracle) -> Box<dyn LocalPlanner> {
        self.make()
    }
}

/// A [`PlannerFactory`] from a name and a closure.
pub struct FnFactory<F> {
    name: String,
    make: F,
}

impl<F> FnFactory<F>
where
    F: Fn() -> Box<dyn LocalPlanner> + Send + Sync,
{
    /// Wraps `make` under `name`.
    pub fn new(name: impl Into<String>, make: F) -> Self {
        FnFactory {
            name: name.into(),
            make,
        }
    }
}

impl<F> PlannerFactory for FnFactory<F>
where
    F: Fn() -> Box<dyn LocalPlanner> + Send + Sync,
{
    fn name(&self) -> String {
        self.name.clone()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        (self.make)()
    }
}

pub use lflh_core::setting::{InvalidSetting, check_count, check_range};

#[cfg(test)]
mod config_tests {
    use crate::costmap::CostmapConfig;
    use crate::dwa::DwaConfig;
    use crate::expert::ExpertConfig;
    use crate::global::GlobalPlannerConfig;
    use crate::mppi::MppiConfig;

    fn refused(r: Result<(), lflh_core::InvalidSetting>, key: &str) {
        let e = r.expect_err(key);
        assert!(e.to_string().contains(key), "{key}: {e}");
    }

    #[test]
    fn defaults_pass_and_values_that_cannot_work_are_refused_by_name() {
        DwaConfig::default().validate().unwrap();
        MppiConfig::default().validate().unwrap();
        ExpertConfig::default().validate().unwrap();
        GlobalPlannerConfig::default().validate().unwrap();
        CostmapConfig::default().validate("c").unwrap();
        let dwa = DwaConfig::default;
        let d = |f: fn(&mut DwaConfig)| {
            let mut c = dwa();
            f(&mut c);
            c.validate()
        };
        refused(d(|c| c.sim_granularity = 0.0), "sim_granularity");
        refused(d(|c| c.vx_samples = 0), "vx_samples");
        refused(d(|c| c.min_vel_x = 2.0), "min_vel_x");
        refused(
            d(|c| {
                c.sim_granularity = 1e-4;
                c.sim_time = 50.0;
            }),
            "rollout steps",
        );
        let m = |f: fn(&mut MppiConfig)| {
            let mut c = MppiConfig::default();
            f(&mut c);
            c.validate()
        };
        refused(
            m(|c| {
                c.v_min = 1.0;
                c.v_max = -1.0;
            }),
            "v_min",
        );
        refused(m(|c| c.horizon = 1e4), "horizon");
        refused(m(|c| c.savgol_window = 4), "savgol_window");
        refused(m(|c| c.samples = 0), "samples");
        let e = |f: fn(&mut ExpertConfig)| {
            let mut c = ExpertConfig::default();
            f(&mut c);
            c.validate()
        };
        refused(e(|c| c.dt = 0.0), "planners.expert.dt");
        refused(e(|c| c.v_max = f64::NAN), "v_max");
        refused(
            GlobalPlannerConfig {
                resolution: 1e-6,
                ..GlobalPlannerConfig::default()
            }
            .validate(),
            "resolution",
        );
        refused(
            CostmapConfig {
                size: 1e3,
                resolution: 0.01,
                ..CostmapConfig::default()
            }
            .validate("planners.dwa.costmap"),
            "4000 cells",
        );
    }
}
