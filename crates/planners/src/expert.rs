//! The privileged expert of the behaviour-cloning baseline.
//!
//! **Privileged**: unlike every other planner here it is handed an [`Oracle`], a copy of the
//! world's obstacle field and walls that it runs forward to see where every obstacle will be.
//! It exists to produce demonstrations (and a ceiling for the outcome rates); no deployable
//! planner may use it.
//!
//! Each control step it samples constant (v, ω) commands (11 speeds from 0 to v_max × 15 yaw
//! rates, plus a back-up), rolls each out for 2 s in steps of 0.1 s, and checks the robot's
//! enclosing circle (plus a margin) against every obstacle *at the same future instant* and
//! against the walls. Among the rollouts that stay free for the whole horizon it takes the one
//! that ends closest to the local goal 3 m along the global path, with a small penalty for
//! passing close to obstacles; if none stays free, the one that stays free longest.

use crate::path::local_goal;
use crate::{LocalPlanner, Observation};
use lflh_core::field::ObstacleField;
use lflh_core::geom::integrate_unicycle;
use lflh_core::{Aabb, Circle, Pose2, Segment, Twist, Vec2};
use serde::{Deserialize, Serialize};

/// A privileged view of a world: its obstacle field (advanced in step with the simulation)
/// and its walls.
#[derive(Debug, Clone)]
pub struct Oracle {
    field: ObstacleField,
    walls: Vec<Aabb>,
    segments: Vec<Segment>,
    dt: f64,
}

impl Oracle {
    /// An oracle of a world at time 0, stepping its field by `dt` as the simulation does.
    pub fn new(field: ObstacleField, walls: Vec<Aabb>, segments: Vec<Segment>, dt: f64) -> Self {
        Oracle {
            field,
            walls,
            segments,
            dt,
        }
    }

    /// The obstacles now.
    pub fn circles(&self) -> &[Circle] {
        self.field.circles()
    }

    /// The obstacles' velocities now, in the order of [`Oracle::circles`].
    pub fn velocities(&self) -> Vec<Vec2> {
        self.field.velocities()
    }

    /// The world's walls: boxes and zero-thickness segments.
    pub fn walls(&self) -> (&[Aabb], &[Segment]) {
        (&self.walls, &self.segments)
    }

    /// Brings the field to time `t` (never backwards).
    pub fn advance_to(&mut self, t: f64) {
        while self.field.time() < t - 1e-9 {
            let h = self.dt.min(t - self.field.time());
            self.field.step(h);
        }
    }

    /// The obstacles at `steps` future instants `k·dt` (k = 1 … steps) after now.
    pub fn predict(&self, dt: f64, steps: usize) -> Vec<Vec<Circle>> {
        let mut f = self.field.clone();
        let sub = (dt / self.dt).round().max(1.0) as usize;
        (0..steps)
            .map(|_| {
                for _ in 0..sub {
                    f.step(dt / sub as f64);
                }
                f.circles().to_vec()
            })
            .collect()
    }

    /// Distance from `p` to the nearest wall.
    pub fn wall_distance(&self, p: Vec2) -> f64 {
        let a = self
            .walls
            .iter()
            .map(|w| w.distance_to_point(p))
            .fold(f64::INFINITY, f64::min);
        self.segments
            .iter()
            .map(|s| s.distance_to_point(p))
            .fold(a, f64::min)
    }
}

/// The expert's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Rollout horizon (s).
    pub horizon: f64,
    /// Rollout step (s).
    pub dt: f64,
    /// Speeds sampled from 0 to `v_max`.
    pub v_samples: usize,
    /// Yaw rates sampled from −ω_max to ω_max.
    pub omega_samples: usize,
    /// Speed limit (m/s).
    pub v_max: f64,
    /// Yaw-rate limit (rad/s).
    pub omega_max: f64,
    /// Radius of the robot's enclosing circle (m).
    pub robot_radius: f64,
    /// Extra margin kept from obstacles and walls (m).
    pub margin: f64,
    /// Local goal distance along the global path (m).
    pub lookahead: f64,
    /// Weight of the proximity penalty (per metre of clearance deficit below 0.5 m).
    pub proximity_weight: f64,
}

impl ExpertConfig {
    /// Checks the values (`planners.expert` in messages): positive steps and limits, at most
    /// 10,000 rollout steps and 1,000 samples per axis.
    pub fn validate(&self) -> Result<(), crate::InvalidSetting> {
        use crate::{check_count as n, check_range as r};
        r("planners.expert.horizon", self.horizon, 1e-3, 60.0)?;
        r("planners.expert.dt", self.dt, 1e-4, self.horizon)?;
        if self.horizon / self.dt > 10_000.0 {
            return Err(format!(
                "planners.expert: horizon / dt gives {:.0} rollout steps (at most 10000)",
                self.horizon / self.dt
            )
            .into());
        }
        n("planners.expert.v_samples", self.v_samples, 1, 1000)?;
        n("planners.expert.omega_samples", self.omega_samples, 1, 1000)?;
        r("planners.expert.v_max", self.v_max, 1e-6, 100.0)?;
        r("planners.expert.omega_max", self.omega_max, 1e-6, 100.0)?;
        r(
            "planners.expert.robot_radius",
            self.robot_radius,
            0.0,
            100.0,
        )?;
        r("planners.expert.margin", self.margin, 0.0, 100.0)?;
        r("planners.expert.lookahead", self.lookahead, 1e-6, 1e3)?;
        r(
            "planners.expert.proximity_weight",
            self.proximity_weight,
            0.0,
            1e9,
        )
    }
}

impl Default for ExpertConfig {
    fn default() -> Self {
        ExpertConfig {
            horizon: 2.0,
            dt: 0.1,
            v_samples: 11,
            omega_samples: 15,
            v_max: 1.0,
            omega_max: 1.57,
            robot_radius: 0.34,
            margin: 0.1,
            lookahead: 3.0,
            proximity_weight: 1.0,
        }
    }
}

/// The privileged expert planner.
pub struct PrivilegedExpert {
    cfg: ExpertConfig,
    oracle: Option<Oracle>,
}

impl PrivilegedExpert {
    /// An expert; without an oracle it cannot see and stands still. Panics with the
    /// validation message on a config that [`ExpertConfig::validate`] refuses;
    /// [`PrivilegedExpert::try_new`] returns it instead.
    pub fn new(cfg: ExpertConfig, oracle: Option<Oracle>) -> Self {
        Self::try_new(cfg, oracle).unwrap_or_else(|e| panic!("invalid expert config: {e}"))
    }

    /// [`PrivilegedExpert::new`], with an invalid config returned as its validation message.
    pub fn try_new(
        cfg: ExpertConfig,
        oracle: Option<Oracle>,
    ) -> Result<Self, crate::InvalidSetting> {
        cfg.validate()?;
        Ok(PrivilegedExpert { cfg, oracle })
    }
}

impl LocalPlanner for PrivilegedExpert {
    fn name(&self) -> &str {
        "expert"
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        let cfg = &self.cfg;
        let Some(oracle) = self.oracle.as_mut() else {
            return Twist::ZERO;
        };
        oracle.advance_to(obs.time);
        let oracle = &*oracle;
        let steps = (cfg.horizon / cfg.dt).round() as usize;
        let future = oracle.predict(cfg.dt, steps);
        let pose = obs.odom.pose;
        let goal = local_goal(obs.global_path, pose.position(), cfg.lookahead, obs.goal);
        let mut cands: Vec<Twist> = Vec::new();
        for i in 0..cfg.v_samples {
            let v = cfg.v_max * i as f64 / (cfg.v_samples - 1).max(1) as f64;
            for j in 0..cfg.omega_samples {
                let w = -cfg.omega_max
                    + 2.0 * cfg.omega_max * j as f64 / (cfg.omega_samples - 1).max(1) as f64;
                cands.push(Twist { v, omega: w });
            }
        }
        cands.push(Twist {
            v: -0.3,
            omega: 0.0,
        });
        let r = cfg.robot_radius + cfg.margin;
        // (free steps, score) per candidate; more free steps first, then the best score.
        let mut best: Option<(usize, f64, Twist)> = None;
        for c in cands {
            let mut p: Pose2 = pose;
            let mut free = steps;
            let mut penalty = 0.0;
            for (k, obstacles) in future.iter().enumerate() {
                p = integrate_unicycle(&p, c, cfg.dt);
                let q = p.position();
                let mut clear = oracle.wall_distance(q) - r;
                for o in obstacles {
                    clear = clear.min(q.dist(o.center) - o.radius - r);
                }
                if clear <= 0.0 {
                    free = k;
                    break;
                }
                penalty += (0.5 - clear).max(0.0);
            }
            let score = -p.position().dist(goal) - cfg.proximity_weight * penalty * cfg.dt;
            let better = match best {
                None => true,
                Some((f, s, _)) => free > f || (free == f && score > s),
            };
            if better {
                best = Some((free, score, c));
            }
        }
        best.map(|b| b.2).unwrap_or(Twist::ZERO)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Odometry;
    use lflh_core::field::ScriptedDisc;
    use lflh_core::lidar::{LidarSpec, Scan};
    use lflh_core::motion::Motion;

    fn disc(p0: Vec2, v: Vec2) -> ScriptedDisc {
        ScriptedDisc {
            radius: 0.3,
            motion: Motion::ConstantVelocity { p0, v },
        }
    }

    /// The robot at the origin facing +x, at rest, its path straight along x to (10, 0).
    fn plan(expert: &mut PrivilegedExpert, time: f64) -> Twist {
        let scan = Scan::empty(&LidarSpec::default());
        let path: Vec<Vec2> = (0..=200).map(|i| Vec2::new(i as f64 * 0.05, 0.0)).collect();
        expert.plan(&Observation {
            time,
            scan: &scan,
            odom: Odometry {
                pose: Pose2::default(),
                twist: Twist::ZERO,
            },
            global_path: &path,
            goal: Vec2::new(10.0, 0.0),
        })
    }

    #[test]
    fn the_oracle_predicts_where_the_obstacles_will_be() {
        let (p0, v) = (Vec2::new(3.0, -2.0), Vec2::new(-0.5, 1.2));
        let mut o = Oracle::new(
            ObstacleField::new(vec![disc(p0, v)], None),
            vec![],
            vec![],
            0.01,
        );
        o.advance_to(0.37);
        for (k, circles) in o.predict(0.1, 20).iter().enumerate() {
            // Closed form of a constant-velocity disc, 0.1 (k + 1) s after 0.37 s.
            let t = 0.37 + 0.1 * (k + 1) as f64;
            assert!(circles[0].center.dist(p0 + v * t) < 1e-9, "step {k}");
        }
        // Predicting does not move the oracle's own field.
        assert!(o.circles()[0].center.dist(p0 + v * 0.37) < 1e-9);
        let walls = vec![Aabb::new(Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0))];
        let segments = vec![Segment::new(Vec2::new(-1.0, -3.0), Vec2::new(1.0, -3.0))];
        let o = Oracle::new(ObstacleField::new(vec![], None), walls, segments, 0.01);
        assert!((o.wall_distance(Vec2::new(0.0, 0.0)) - 2f64.sqrt()).abs() < 1e-12);
        assert!((o.wall_distance(Vec2::new(0.0, -2.5)) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn in_open_space_it_drives_at_full_speed_towards_the_goal() {
        let oracle = Oracle::new(ObstacleField::new(vec![], None), vec![], vec![], 0.01);
        let mut e = PrivilegedExpert::new(ExpertConfig::default(), Some(oracle));
        let c = plan(&mut e, 0.0);
        assert_eq!((c.v, c.omega), (1.0, 0.0));
        // Blind, it stands still.
        let mut blind = PrivilegedExpert::new(ExpertConfig::default(), None);
        assert_eq!(plan(&mut blind, 0.0), Twist::ZERO);
    }

    #[test]
    fn it_avoids_an_obstacle_that_would_hit_driving_straight_on() {
        let cfg = ExpertConfig::default();
        // A disc crossing the x axis from the left: at 1 m/s straight on, the robot meets it
        // 1.4 m ahead 1.4 s from now.
        let field = ObstacleField::new(vec![disc(Vec2::new(1.4, 1.4), Vec2::new(0.0, -1.0))], None);
        let truth = field.clone();
        let mut e =
            PrivilegedExpert::new(cfg.clone(), Some(Oracle::new(field, vec![], vec![], 0.01)));
        let c = plan(&mut e, 0.0);
        // The truth: the robot and the disc simulated at 1 ms, closed form for the disc.
        let gap = |c: Twist| {
            let mut p = Pose2::default();
            let mut min = f64::INFINITY;
            for k in 1..=2000 {
                p = integrate_unicycle(&p, c, 0.001);
                let centre = truth.scripted()[0].motion.position(k as f64 * 0.001);
                min = min.min(p.position().dist(centre) - 0.3 - cfg.robot_radius);
            }
            min
        };
        assert!(
            gap(Twist::new(1.0, 0.0)) < 0.0,
            "the scenario must be a collision"
        );
        assert!(gap(c) > 0.0, "the expert's {c:?} collides");
        assert!(c != Twist::new(1.0, 0.0));
    }
}
