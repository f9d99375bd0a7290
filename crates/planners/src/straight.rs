//! `straight`: the reference planner. It steers at the local goal on the global path and
//! ignores the scan completely, so it is a lower bound on what a planner should achieve and a
//! predictable driver for tests.

use crate::path::local_goal;
use crate::{LocalPlanner, Observation};
use lflh_core::{Twist, wrap_angle};
use serde::{Deserialize, Serialize};

/// Parameters of the `straight` planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StraightConfig {
    /// Cruise speed (m/s).
    pub max_speed: f64,
    /// Yaw-rate limit (rad/s).
    pub max_yaw_rate: f64,
    /// Proportional gain on the heading error (1/s).
    pub heading_gain: f64,
    /// Distance of the local goal along the global path (m).
    pub lookahead: f64,
}

impl Default for StraightConfig {
    fn default() -> Self {
        StraightConfig {
            max_speed: 1.0,
            max_yaw_rate: 1.57,
            heading_gain: 2.0,
            lookahead: 2.5,
        }
    }
}

/// Pure pursuit of the local goal with no obstacle avoidance.
#[derive(Debug, Clone, Default)]
pub struct StraightPlanner {
    cfg: StraightConfig,
}

impl StraightPlanner {
    /// A planner with the given parameters.
    pub fn new(cfg: StraightConfig) -> Self {
        StraightPlanner { cfg }
    }
}

impl LocalPlanner for StraightPlanner {
    fn name(&self) -> &str {
        "straight"
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        let pose = obs.odom.pose;
        let target = local_goal(
            obs.global_path,
            pose.position(),
            self.cfg.lookahead,
            obs.goal,
        );
        let err = wrap_angle((target - pose.position()).angle() - pose.yaw);
        let omega =
            (self.cfg.heading_gain * err).clamp(-self.cfg.max_yaw_rate, self.cfg.max_yaw_rate);
        // Slow down while the goal is far off the nose, so turns stay tight.
        let v = self.cfg.max_speed * err.cos().max(0.0);
        Twist::new(v, omega)
    }
}
