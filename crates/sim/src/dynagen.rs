//! DynaBARN-style generated worlds: the closed-loop **validation suite** on which every
//! setting of the learned planners is chosen. They share DynaBARN's layout (a 20 × 20 m box
//! walled on three sides, the robot entering from x = 11 and leaving for x = −9) and its kind
//! of traffic (r = 0.5 m cylinders looping through keyframes from one border to another, at
//! the speeds of DynaBARN's three batches), but the trajectories are this project's own
//! draws from a seed, never DynaBARN's plugins: DynaBARN, its set B and the arena stay test
//! sets, looked at only for the final report.
//!
//! A trajectory starts at a random border point, visits `waypoints` random interior points
//! sorted along a random principal direction (so it crosses the box instead of circling),
//! and ends at another border point; its segment speeds are drawn around a per-trajectory
//! mean. Worlds 0–19 / 20–39 / 40–59 are easy / medium / hard by obstacle count and speed,
//! as DynaBARN's blocks are.

use crate::dynabarn::{WorldFile, WorldObstacle};
use lflh_core::motion::KeyframeTrajectory;
use lflh_core::rng::rng_for;
use lflh_core::{Aabb, InvalidSetting, Vec2};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// One difficulty block of the generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TierSpec {
    /// Obstacle count range (inclusive).
    pub obstacles: [usize; 2],
    /// Range of a trajectory's mean speed (m/s).
    pub speed: [f64; 2],
    /// Interior waypoints per trajectory (inclusive range).
    pub waypoints: [usize; 2],
}

/// Generator parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynaGenConfig {
    /// Worlds per tier (DynaBARN: 20).
    pub per_tier: usize,
    /// Easy, medium and hard blocks.
    pub tiers: [TierSpec; 3],
    /// Spread of segment speeds around a trajectory's mean (m/s).
    pub speed_std: f64,
    /// Obstacle radius (m).
    pub radius: f64,
    /// Seed of the worlds (the run seed varies only the trial phase and the noise).
    pub seed: u64,
}

impl Default for DynaGenConfig {
    fn default() -> Self {
        DynaGenConfig {
            per_tier: 20,
            tiers: [
                TierSpec {
                    obstacles: [5, 12],
                    speed: [0.5, 1.0],
                    waypoints: [1, 4],
                },
                TierSpec {
                    obstacles: [8, 16],
                    speed: [0.5, 1.5],
                    waypoints: [2, 6],
                },
                TierSpec {
                    obstacles: [12, 22],
                    speed: [1.0, 1.9],
                    waypoints: [3, 8],
                },
            ],
            speed_std: 0.08,
            radius: 0.5,
            seed: 7_000_001,
        }
    }
}

/// A random point on the border of [−10, 10]².
fn border_point(rng: &mut lflh_core::rng::Rng) -> Vec2 {
    let u = rng.random_range(-10.0..10.0);
    match rng.random_range(0..4) {
        0 => Vec2::new(10.0, u),
        1 => Vec2::new(-10.0, u),
        2 => Vec2::new(u, 10.0),
        _ => Vec2::new(u, -10.0),
    }
}

impl DynaGenConfig {
    /// Checks the values the types cannot.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        for (i, t) in self.tiers.iter().enumerate() {
            if t.obstacles[0] > t.obstacles[1]
                || t.waypoints[0] > t.waypoints[1]
                || !(t.speed[0] > 0.0 && t.speed[1] >= t.speed[0])
            {
                return Err(format!(
                    "dynagen.tiers[{i}]: ranges must be [low, high] with low ≤ high and speeds > 0"
                )
                .into());
            }
        }
        if self.per_tier == 0
            || self.radius.is_nan()
            || self.radius <= 0.0
            || self.speed_std.is_nan()
            || self.speed_std < 0.0
        {
            return Err("dynagen: per_tier and radius must be positive, speed_std ≥ 0".into());
        }
        Ok(())
    }

    /// One trajectory of tier `spec`.
    fn trajectory(&self, spec: &TierSpec, rng: &mut lflh_core::rng::Rng) -> KeyframeTrajectory {
        let a = border_point(rng);
        let mut b = border_point(rng);
        while b.dist(a) < 8.0 {
            b = border_point(rng);
        }
        let k = rng.random_range(spec.waypoints[0]..=spec.waypoints[1]);
        let mut inner: Vec<Vec2> = (0..k)
            .map(|_| Vec2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0)))
            .collect();
        // Visit the interior points in order along a → b, so that the obstacle crosses.
        let dir = b - a;
        inner.sort_by(|p, q| (*p - a).dot(dir).total_cmp(&(*q - a).dot(dir)));
        let mut pts = vec![a];
        pts.extend(inner);
        pts.push(b);
        let mean = rng.random_range(spec.speed[0]..=spec.speed[1]);
        let mut keys = vec![(0.0, pts[0])];
        let mut t = 0.0;
        for w in pts.windows(2) {
            // A normal draw by Box–Muller (σ = speed_std).
            let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            let v = (mean + self.speed_std * z).clamp(0.2, 2.5);
            t += (w[1].dist(w[0]) / v).max(0.05);
            keys.push((t, w[1]));
        }
        KeyframeTrajectory::new(&keys).expect("times rise and are finite")
    }

    /// The worlds: 3 × `per_tier`, easy first; world i is named `gen_i` and has index i
    /// scaled to DynaBARN's blocks (so its tier reads as DynaBARN's).
    pub fn worlds(&self) -> Vec<WorldFile> {
        let walls = vec![
            Aabb::from_center_size(Vec2::new(-10.0, 0.0), Vec2::new(0.5, 20.0)),
            Aabb::from_center_size(Vec2::new(0.0, 10.0), Vec2::new(20.0, 0.5)),
            Aabb::from_center_size(Vec2::new(0.0, -10.0), Vec2::new(20.0, 0.5)),
        ];
        let mut out = Vec::with_capacity(3 * self.per_tier);
        for (tier, spec) in self.tiers.iter().enumerate() {
            for j in 0..self.per_tier {
                let i = tier * self.per_tier + j;
                let mut rng = rng_for(self.seed, &[41, i as u64]);
                let n = rng.random_range(spec.obstacles[0]..=spec.obstacles[1]);
                let obstacles = (0..n)
                    .map(|k| WorldObstacle::Moving {
                        model: format!("obstacle_{k}"),
                        plugin: format!("gen_{i}_{k}"),
                        radius: self.radius,
                        traj: Arc::new(self.trajectory(spec, &mut rng)),
                    })
                    .collect();
                // DynaBARN's tier blocks are 20 worlds wide.
                let index = tier * 20 + j * 20 / self.per_tier;
                out.push(WorldFile {
                    path: PathBuf::from(format!("dynagen/gen_{i}.world")),
                    index: Some(index),
                    obstacles,
                    walls: walls.clone(),
                    wall_segments: Vec::new(),
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Tier;

    #[test]
    fn worlds_are_seeded_tiered_and_cross_the_box() {
        let cfg = DynaGenConfig::default();
        let a = cfg.worlds();
        let b = cfg.worlds();
        assert_eq!(a.len(), 60);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.obstacles.len(), y.obstacles.len());
        }
        assert_eq!(a[0].tier(), Tier::Easy);
        assert_eq!(a[25].tier(), Tier::Medium);
        assert_eq!(a[59].tier(), Tier::Hard);
        let other = DynaGenConfig {
            seed: 1,
            ..cfg.clone()
        }
        .worlds();
        let counts = |w: &[WorldFile]| w.iter().map(|w| w.obstacles.len()).collect::<Vec<_>>();
        assert_ne!(counts(&a), counts(&other), "the seed changes the worlds");
        // Mean speed per tier rises, and every trajectory starts and ends on the border.
        let mut speeds = [0.0; 3];
        for (i, w) in a.iter().enumerate() {
            for o in &w.obstacles {
                let WorldObstacle::Moving { traj, .. } = o else {
                    panic!("all moving")
                };
                let p = traj.points();
                for q in [p[0], p[p.len() - 1]] {
                    assert!((q.x.abs() - 10.0).abs() < 1e-9 || (q.y.abs() - 10.0).abs() < 1e-9);
                }
                let len: f64 = p.windows(2).map(|w| w[1].dist(w[0])).sum();
                speeds[i / 20] += len / traj.period() / w.obstacles.len() as f64 / 20.0;
            }
        }
        assert!(speeds[0] < speeds[1] && speeds[1] < speeds[2], "{speeds:?}");
        assert!(speeds[0] > 0.5 && speeds[2] < 1.95, "{speeds:?}");
    }
}
