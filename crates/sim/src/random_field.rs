//! Seeded random dynamic fields: many discs with varied motion in a walled rectangle, for
//! training data (the behaviour-cloning expert drives here) and stress tests. Never used as a
//! test suite for the paper's comparison.
//!
//! Each obstacle is static, bounces around the field at constant speed, or loops through
//! random waypoints with DynaBARN's keyframe rule; optionally a few Roomba discs roam too.
//! Nothing starts within `clear_radius` of the robot's start or the goal.

use crate::world::{Task, World, static_global_path};
use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::{KeyframeTrajectory, Motion};
use lflh_core::rng::Rng;
use lflh_core::roomba::{RoombaConfig, RoombaSwarm};
use lflh_core::{Aabb, Circle, InvalidSetting, Pose2, Vec2};
use lflh_planners::global::GlobalPlannerConfig;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Generator parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomFieldConfig {
    /// Field size (m), centred on the origin.
    pub size: [f64; 2],
    /// Range of the number of scripted obstacles.
    pub obstacles: [usize; 2],
    /// Range of obstacle radii (m).
    pub radius: [f64; 2],
    /// Range of obstacle speeds (m/s).
    pub speed: [f64; 2],
    /// Probability that an obstacle is static.
    pub p_static: f64,
    /// Probability that an obstacle bounces at constant speed (the rest follow keyframes).
    pub p_bouncing: f64,
    /// Range of the number of waypoints of a keyframe loop.
    pub waypoints: [usize; 2],
    /// Range of the number of Roomba discs.
    pub roombas: [usize; 2],
    /// Free radius around start and goal at t = 0 (m).
    pub clear_radius: f64,
    /// Success radius (m).
    pub goal_radius: f64,
    /// Timeout (s).
    pub time_limit: f64,
}

impl Default for RandomFieldConfig {
    fn default() -> Self {
        RandomFieldConfig {
            size: [20.0, 12.0],
            obstacles: [8, 24],
            radius: [0.2, 0.6],
            speed: [0.3, 1.9],
            p_static: 0.15,
            p_bouncing: 0.45,
            waypoints: [3, 8],
            roombas: [0, 4],
            clear_radius: 2.0,
            goal_radius: 1.0,
            time_limit: 60.0,
        }
    }
}

impl RandomFieldConfig {
    /// Checks the values that the types cannot (and bounds the work: at most 1 km a side,
    /// 1,000 obstacles and 100 Roombas or waypoints).
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        let [w, h] = self.size;
        if !(4.0..=1000.0).contains(&w) || !(4.0..=1000.0).contains(&h) {
            return Err(
                format!("field.size must be 4 … 1000 m a side (got [{w:?}, {h:?}])").into(),
            );
        }
        let [rlo, rhi] = self.radius;
        if !(rlo > 0.0 && rlo <= rhi && rhi <= w.min(h) / 4.0) {
            return Err(format!(
                "field.radius must be [low, high] with 0 < low ≤ high ≤ a quarter of the field's side (got [{rlo:?}, {rhi:?}])"
            ).into());
        }
        let [slo, shi] = self.speed;
        if !(slo > 0.0 && slo <= shi && shi <= 20.0) {
            return Err(format!(
                "field.speed must be [low, high] with 0 < low ≤ high ≤ 20 m/s (got [{slo:?}, {shi:?}])"
            ).into());
        }
        let p_ok = |p: f64| (0.0..=1.0).contains(&p);
        if !(p_ok(self.p_static) && p_ok(self.p_bouncing) && self.p_static + self.p_bouncing <= 1.0)
        {
            return Err(format!(
                "field.p_static and p_bouncing must be probabilities summing to at most 1 (got {:?}, {:?})",
                self.p_static, self.p_bouncing
            ).into());
        }
        for (name, [lo, hi], min, max) in [
            ("obstacles", self.obstacles, 0, 1000),
            ("waypoints", self.waypoints, 1, 100),
            ("roombas", self.roombas, 0, 100),
        ] {
            if !(lo >= min && lo <= hi && hi <= max) {
                return Err(format!(
                    "field.{name} must be [low, high] with {min} ≤ low ≤ high ≤ {max} (got [{lo}, {hi}])"
                ).into());
            }
        }
        if !(self.clear_radius >= 0.0 && self.clear_radius <= w.min(h) / 2.0) {
            return Err(format!(
                "field.clear_radius must be in [0, half the field's side] (got {:?})",
                self.clear_radius
            )
            .into());
        }
        if !(self.goal_radius > 0.0 && self.time_limit > 0.0 && self.time_limit <= 3600.0) {
            return Err(format!(
                "field.goal_radius must be positive and time_limit in (0, 3600] s (got {:?}, {:?})",
                self.goal_radius, self.time_limit
            )
            .into());
        }
        Ok(())
    }

    /// Draws one field from `seed`; the global path is planned around its static discs.
    pub fn generate(&self, seed: u64, global: &GlobalPlannerConfig) -> World {
        let mut rng = Rng::seed_from_u64(seed);
        let (hw, hh) = (self.size[0] / 2.0, self.size[1] / 2.0);
        let bounds = Aabb::new(Vec2::new(-hw, -hh), Vec2::new(hw, hh));
        let start = Pose2::new(
            -hw + 1.5,
            rng.random_range(-hh / 2.0..hh / 2.0),
            rng.random_range(-0.3..0.3),
        );
        let goal = Vec2::new(hw - 1.5, rng.random_range(-hh / 2.0..hh / 2.0));
        let free = |p: Vec2, r: f64| {
            p.dist(start.position()) > self.clear_radius + r && p.dist(goal) > self.clear_radius + r
        };
        let n = rng.random_range(self.obstacles[0]..=self.obstacles[1]);
        let mut scripted = Vec::with_capacity(n);
        let mut tries = 0;
        while scripted.len() < n && tries < 100 * n.max(1) {
            tries += 1;
            let r = rng.random_range(self.radius[0]..=self.radius[1]);
            let lo = bounds.min + Vec2::new(r, r);
            let hi = bounds.max - Vec2::new(r, r);
            let p0 = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
            if !free(p0, r) {
                continue;
            }
            let speed = rng.random_range(self.speed[0]..=self.speed[1]);
            let u: f64 = rng.random();
            let motion = if u < self.p_static {
                Motion::Static(p0)
            } else if u < self.p_static + self.p_bouncing {
                let v =
                    Vec2::from_angle(rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
                        * speed;
                Motion::Bouncing { p0, v, lo, hi }
            } else {
                // A closed loop through random waypoints, timed at the drawn speed.
                let k = rng.random_range(self.waypoints[0]..=self.waypoints[1]);
                let mut pts = vec![p0];
                for _ in 1..k {
                    pts.push(Vec2::new(
                        rng.random_range(lo.x..hi.x),
                        rng.random_range(lo.y..hi.y),
                    ));
                }
                pts.push(p0);
                let mut t = 0.0;
                let mut frames = vec![(0.0, pts[0])];
                for w in pts.windows(2) {
                    t += (w[1].dist(w[0]) / speed).max(0.05);
                    frames.push((t, w[1]));
                }
                let traj = KeyframeTrajectory::new(&frames).expect("times rise by construction");
                Motion::Keyframes {
                    traj: Arc::new(traj),
                    t0: 0.0,
                }
            };
            scripted.push(ScriptedDisc { radius: r, motion });
        }
        let nr = rng.random_range(self.roombas[0]..=self.roombas[1]);
        let swarm = (nr > 0).then(|| {
            RoombaSwarm::new(
                RoombaConfig::default(),
                bounds,
                bounds,
                nr,
                &[start.position(), goal],
                self.clear_radius,
                rng.random(),
            )
            .ok()
        });
        let t = 0.5;
        let walls = vec![
            Aabb::new(Vec2::new(-hw - t, -hh - t), Vec2::new(hw + t, -hh)),
            Aabb::new(Vec2::new(-hw - t, hh), Vec2::new(hw + t, hh + t)),
            Aabb::new(Vec2::new(-hw - t, -hh), Vec2::new(-hw, hh)),
            Aabb::new(Vec2::new(hw, -hh), Vec2::new(hw + t, hh)),
        ];
        let statics: Vec<Circle> = scripted
            .iter()
            .filter_map(|d| match d.motion {
                Motion::Static(p) => Some(Circle::new(p, d.radius)),
                _ => None,
            })
            .collect();
        // Static discs never sit on the start or goal, so a path exists unless they wall the
        // field off; then the robot is sent straight at the goal.
        let global_path = static_global_path(&walls, &[], &statics, start.position(), goal, global)
            .unwrap_or_else(|_| {
                crate::world::straight_path(start.position(), goal, global.spacing)
            });
        World {
            name: format!("field_{seed:016x}"),
            walls,
            wall_segments: vec![],
            field: ObstacleField::new(scripted, swarm.flatten()),
            task: Task {
                start,
                goal,
                goal_radius: self.goal_radius,
                time_limit: self.time_limit,
                global_path,
                clock_start_distance: 0.0,
                mapping: None,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_core::RobotConfig;

    #[test]
    fn field_settings_that_cannot_work_are_refused() {
        let ok = RandomFieldConfig::default();
        assert!(ok.validate().is_ok());
        let cases: [(RandomFieldConfig, &str); 6] = [
            (
                RandomFieldConfig {
                    radius: [-1.0, 0.5],
                    ..ok.clone()
                },
                "field.radius",
            ),
            (
                RandomFieldConfig {
                    speed: [0.0, 1.0],
                    ..ok.clone()
                },
                "field.speed",
            ),
            (
                RandomFieldConfig {
                    size: [1e9, 10.0],
                    ..ok.clone()
                },
                "field.size",
            ),
            (
                RandomFieldConfig {
                    obstacles: [5, 100_000],
                    ..ok.clone()
                },
                "field.obstacles",
            ),
            (
                RandomFieldConfig {
                    p_static: 0.7,
                    p_bouncing: 0.7,
                    ..ok.clone()
                },
                "p_bouncing",
            ),
            (
                RandomFieldConfig {
                    time_limit: 0.0,
                    ..ok.clone()
                },
                "time_limit",
            ),
        ];
        for (bad, key) in cases {
            let e = bad.validate().unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
    }

    #[test]
    fn fields_are_reproducible_and_start_clear() {
        let cfg = RandomFieldConfig::default();
        let robot = RobotConfig::default();
        let g = GlobalPlannerConfig::default();
        for seed in 0..50 {
            let a = cfg.generate(seed, &g);
            let b = cfg.generate(seed, &g);
            assert_eq!(a.field.circles(), b.field.circles());
            assert!(a.field.len() >= cfg.obstacles[0]);
            let fp = robot.footprint(a.task.start);
            assert!(
                a.clearance(&fp) > 1.0,
                "seed {seed}: the start is not clear"
            );
        }
        assert_ne!(
            cfg.generate(1, &g).field.circles(),
            cfg.generate(2, &g).field.circles()
        );
    }
}
