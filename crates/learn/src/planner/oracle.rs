//! `risk-oracle`: a privileged diagnostic, not a deployable planner. It makes the risk head's
//! choice ([`crate::planner::deploy::risk_ranking`]) from the true risk labels instead of
//! predicted ones: every obstacle's present position and velocity (from the harness's oracle,
//! moving on at that velocity, as the training labels assume; a Roomba that turns or
//! bounces does not) and the world's walls, labelled
//! by [`crate::planner::data::risk_labels_levels`] at the same grid, horizon, levels and robot
//! radius as the network's. What it reaches is the ceiling of a perfect risk head with that
//! choice: a suite on which it fails is one where the choice, not the network, is short.

use crate::decoder::{Obstacle, Shape};
use crate::planner::data::risk_labels_levels;
use crate::planner::deploy::{RiskSpec, risk_ranking};
use lflh_core::{Segment, Twist, Vec2};
use lflh_planners::expert::Oracle;
use lflh_planners::path::local_goal;
use lflh_planners::{LocalPlanner, Observation, PlannerFactory};
use serde::{Deserialize, Serialize};

/// Settings of the risk oracle (the network's defaults: see
/// [`crate::planner::data::DatasetConfig`] and [`crate::planner::deploy::DeployConfig`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RiskOracleConfig {
    /// Command grid K_v × K_ω.
    pub bins: [usize; 2],
    /// Look-ahead of the labels (s).
    pub horizon: f64,
    /// Look-ahead levels.
    pub levels: usize,
    /// Radius of the robot's disc in the labels (m).
    pub radius: f64,
    /// Risk weight of the choice.
    pub risk_weight: f64,
    /// Local goal distance along the global path (m).
    pub goal_distance: f64,
}

impl Default for RiskOracleConfig {
    fn default() -> Self {
        let d = crate::planner::data::DatasetConfig::default();
        let p = crate::planner::deploy::DeployConfig::default();
        RiskOracleConfig {
            bins: d.risk_bins,
            horizon: d.risk_horizon,
            levels: d.risk_levels,
            radius: d.risk_radius,
            risk_weight: p.risk_weight,
            goal_distance: p.goal_distance,
        }
    }
}

impl RiskOracleConfig {
    /// Checks the values (`planners.risk_oracle` in messages).
    pub fn validate(&self) -> Result<(), String> {
        let [nv, nw] = self.bins;
        if !((2..=64).contains(&nv) && (2..=64).contains(&nw)) {
            return Err(format!(
                "planners.risk_oracle.bins must be two counts in 2 … 64 (got [{nv}, {nw}])"
            ));
        }
        if !(1..=8).contains(&self.levels) {
            return Err(format!(
                "planners.risk_oracle.levels must be 1 … 8 (got {})",
                self.levels
            ));
        }
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            lflh_planners::check_range(&format!("planners.risk_oracle.{name}"), v, lo, hi)
        };
        r("horizon", self.horizon, 1e-3, 10.0)?;
        r("radius", self.radius, 1e-3, 5.0)?;
        r("risk_weight", self.risk_weight, 0.0, 1e6)?;
        r("goal_distance", self.goal_distance, 1e-3, 1e3)
    }
}

/// The planner; without an oracle it cannot see and stands still.
pub struct RiskOraclePlanner {
    cfg: RiskOracleConfig,
    oracle: Option<Oracle>,
}

impl RiskOraclePlanner {
    /// A risk oracle (an invalid config is refused by [`RiskOracleFactory::new`]).
    fn new(cfg: RiskOracleConfig, oracle: Option<Oracle>) -> Self {
        RiskOraclePlanner { cfg, oracle }
    }
}

/// The true risk labels of the world around the robot now: obstacles in the body frame with
/// the velocity they have now, walls as segments.
fn labels(oracle: &Oracle, obs: &Observation, cfg: &RiskOracleConfig) -> Vec<f32> {
    let pose = obs.odom.pose;
    let obstacles: Vec<Obstacle> = oracle
        .circles()
        .iter()
        .zip(oracle.velocities())
        .map(|(c, v)| {
            let p = pose.inverse_transform_point(c.center);
            let v = v.rotated(-pose.yaw);
            Obstacle {
                p0: [p.x, p.y],
                v: [v.x, v.y],
                shape: Shape::Circle(c.radius),
            }
        })
        .collect();
    let (boxes, segments) = oracle.walls();
    let body = |a: Vec2, b: Vec2| {
        Segment::new(
            pose.inverse_transform_point(a),
            pose.inverse_transform_point(b),
        )
    };
    let mut walls: Vec<Segment> = segments.iter().map(|s| body(s.a, s.b)).collect();
    for w in boxes {
        let (lo, hi) = (w.min, w.max);
        let c = [lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)];
        for k in 0..4 {
            walls.push(body(c[k], c[(k + 1) % 4]));
        }
    }
    risk_labels_levels(
        &obstacles,
        &walls,
        cfg.bins,
        cfg.horizon,
        cfg.radius,
        cfg.levels,
    )
}

impl LocalPlanner for RiskOraclePlanner {
    fn name(&self) -> &str {
        "risk-oracle"
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        let Some(oracle) = self.oracle.as_mut() else {
            return Twist::ZERO;
        };
        oracle.advance_to(obs.time);
        let oracle = self.oracle.as_ref().expect("present");
        let cfg = &self.cfg;
        // Labels as logits that are certain: σ(±30) is 0 or 1 to f64's precision.
        let logits: Vec<f32> = labels(oracle, obs, cfg)
            .iter()
            .map(|&l| if l > 0.5 { 30.0 } else { -30.0 })
            .collect();
        let pose = obs.odom.pose;
        let target = local_goal(
            obs.global_path,
            pose.position(),
            cfg.goal_distance,
            obs.goal,
        );
        let goal = pose
            .inverse_transform_point(target)
            .normalized()
            .unwrap_or(Vec2::new(1.0, 0.0));
        let spec = RiskSpec {
            bins: cfg.bins,
            horizon: cfg.horizon,
            levels: cfg.levels,
        };
        risk_ranking(&spec, &logits, goal, cfg.risk_weight)
            .first()
            .map_or(Twist::ZERO, |c| c.1)
    }
}

/// Makes risk oracles: with the harness's oracle they see the world; without one they stand
/// still.
pub struct RiskOracleFactory(RiskOracleConfig);

impl RiskOracleFactory {
    /// A factory, or the config's validation message.
    pub fn new(cfg: RiskOracleConfig) -> Result<Self, String> {
        cfg.validate()?;
        Ok(RiskOracleFactory(cfg))
    }
}

impl PlannerFactory for RiskOracleFactory {
    fn name(&self) -> String {
        "risk-oracle".into()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        Box::new(RiskOraclePlanner::new(self.0.clone(), None))
    }
    fn make_privileged(&self, oracle: Oracle) -> Box<dyn LocalPlanner> {
        Box::new(RiskOraclePlanner::new(self.0.clone(), Some(oracle)))
    }
}
