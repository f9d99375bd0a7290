//! What the planner is trained on against what it meets: the distribution of obstacle speed,
//! heading relative to the robot, closest approach in space-time to the robot's motion over
//! the next 2.1 s, and the time of that approach, for hallucinated obstacle sets and for a
//! suite's obstacles.
//!
//! For a set, the robot's motion is the recorded plan (the window's 106 label samples) and the
//! heading is the obstacle velocity's direction in the body frame at t = 0 (0° = the way the
//! robot drives, ±90° = across it, 180° = towards it). For a suite, a nominal robot drives the
//! global path at constant speed from the start; every 0.5 s each obstacle is taken in the
//! same frame against the nominal robot's next 2.1 s. Only obstacles that come within
//! `relevance` (surface to robot centre) are counted, on both sides, so the figures compare
//! the obstacles that matter.

use crate::decoder::{Obstacle, Shape};
use crate::halluc::data::{Prepared, centre_at};
use crate::halluc::sample::ObstacleSet;
use lflh_core::{Pose2, Vec2};
use serde::{Deserialize, Serialize};

/// One obstacle as the robot would meet it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Encounter {
    /// Speed (m/s).
    pub speed: f64,
    /// Velocity direction relative to the robot's heading (degrees, −180 … 180).
    pub heading_deg: f64,
    /// Smallest surface distance to the robot at the same instant over 0 … 2.1 s (m).
    pub closest: f64,
    /// When it happens (s after t = 0).
    pub closest_time: f64,
}

/// Summary figures of a list of encounters.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EncounterStats {
    /// Encounters counted.
    pub count: usize,
    /// Speed quantiles 5, 25, 50, 75, 95 % (m/s).
    pub speed_q: [f64; 5],
    /// Closest-approach quantiles (m).
    pub closest_q: [f64; 5],
    /// Time-of-closest-approach quantiles (s).
    pub closest_time_q: [f64; 5],
    /// Share moving with the robot (|heading| < 45°).
    pub with_robot: f64,
    /// Share moving across (45° ≤ |heading| ≤ 135°).
    pub across: f64,
    /// Share coming towards it (|heading| > 135°).
    pub towards: f64,
    /// Share slower than 0.2 m/s (nearly static).
    pub slow: f64,
}

fn quantiles(mut v: Vec<f64>) -> [f64; 5] {
    lflh_core::stats::sort(&mut v);
    [0.05, 0.25, 0.5, 0.75, 0.95]
        .map(|q| lflh_core::stats::quantile_sorted(&v, q).unwrap_or(f64::NAN))
}

impl EncounterStats {
    /// The figures of `e`.
    pub fn of(e: &[Encounter]) -> Self {
        let n = e.len().max(1) as f64;
        let share = |f: &dyn Fn(&Encounter) -> bool| e.iter().filter(|x| f(x)).count() as f64 / n;
        EncounterStats {
            count: e.len(),
            speed_q: quantiles(e.iter().map(|x| x.speed).collect()),
            closest_q: quantiles(e.iter().map(|x| x.closest).collect()),
            closest_time_q: quantiles(e.iter().map(|x| x.closest_time).collect()),
            with_robot: share(&|x| x.heading_deg.abs() < 45.0),
            across: share(&|x| (45.0..=135.0).contains(&x.heading_deg.abs())),
            towards: share(&|x| x.heading_deg.abs() > 135.0),
            slow: share(&|x| x.speed < 0.2),
        }
    }
}

fn radius_of(o: &Obstacle) -> f64 {
    match o.shape {
        Shape::Circle(r) => r,
        Shape::Ellipse([a, b]) => a.max(b),
    }
}

/// The encounters of obstacle sets with their windows' recorded plans (`data` holds the
/// windows; sets whose window is missing are skipped), keeping those within `relevance`.
pub fn set_encounters(data: &[Prepared], sets: &[ObstacleSet], relevance: f64) -> Vec<Encounter> {
    let by: std::collections::HashMap<usize, &Prepared> =
        data.iter().map(|p| (p.index, p)).collect();
    let mut out = Vec::new();
    for s in sets {
        let Some(p) = by.get(&s.window) else { continue };
        for o in &s.obstacles {
            let mut best = (f64::INFINITY, 0.0);
            for (k, q) in p.target.pos.iter().enumerate() {
                let t = k as f64 * 0.02;
                let c = centre_at(o, t);
                let d = (q.x - c[0]).hypot(q.y - c[1]) - radius_of(o);
                if d < best.0 {
                    best = (d, t);
                }
            }
            if best.0 > relevance {
                continue;
            }
            out.push(Encounter {
                speed: o.v[0].hypot(o.v[1]),
                heading_deg: o.v[1].atan2(o.v[0]).to_degrees(),
                closest: best.0,
                closest_time: best.1,
            });
        }
    }
    out
}

/// The obstacle track of an episode: circles (centre, radius) and velocities every `dt`
/// seconds from t = 0, as the simulator would produce them.
pub struct Track {
    /// Sampling step (s).
    pub dt: f64,
    /// Per sample: (centre, radius, velocity) of every obstacle.
    pub frames: Vec<Vec<(Vec2, f64, Vec2)>>,
}

/// Encounters of a nominal robot driving `path` at `speed` with the obstacles of `track`,
/// taken every `every` seconds while it drives, within `relevance`.
pub fn track_encounters(
    track: &Track,
    path: &[Vec2],
    speed: f64,
    every: f64,
    relevance: f64,
) -> Vec<Encounter> {
    let pose_at = |t: f64| -> Option<Pose2> {
        let mut left = t * speed;
        for w in path.windows(2) {
            let seg = w[1].dist(w[0]);
            if left <= seg && seg > 0.0 {
                let d = (w[1] - w[0]) * (1.0 / seg);
                let p = w[0] + d * left;
                return Some(Pose2::new(p.x, p.y, d.y.atan2(d.x)));
            }
            left -= seg;
        }
        None
    };
    let horizon = 2.1;
    let step = (every / track.dt).round().max(1.0) as usize;
    let ahead = (horizon / track.dt).round() as usize;
    let mut out = Vec::new();
    let mut k = 0;
    while k + ahead < track.frames.len() {
        let t0 = k as f64 * track.dt;
        let (Some(p0), Some(_)) = (pose_at(t0), pose_at(t0 + horizon)) else {
            break;
        };
        for (i, &(_, r, v)) in track.frames[k].iter().enumerate() {
            let mut best = (f64::INFINITY, 0.0);
            for j in 0..=ahead {
                let t = j as f64 * track.dt;
                let Some(q) = pose_at(t0 + t) else { break };
                let (c, _, _) = track.frames[k + j][i];
                let d = q.position().dist(c) - r;
                if d < best.0 {
                    best = (d, t);
                }
            }
            if best.0 > relevance {
                continue;
            }
            // The velocity in the robot frame: rotate by −θ.
            let (sn, cs) = p0.yaw.sin_cos();
            let vb = Vec2::new(cs * v.x + sn * v.y, -sn * v.x + cs * v.y);
            out.push(Encounter {
                speed: v.norm(),
                heading_deg: vb.y.atan2(vb.x).to_degrees(),
                closest: best.0,
                closest_time: best.1,
            });
        }
        k += step;
    }
    out
}

/// A histogram of `values` over `[lo, hi)` in `bins` bins, normalised to sum 1 (values
/// outside are clamped into the end bins).
pub fn histogram(values: impl Iterator<Item = f64>, lo: f64, hi: f64, bins: usize) -> Vec<f64> {
    let mut h = vec![0.0; bins];
    let mut n = 0.0;
    for v in values {
        let k = (((v - lo) / (hi - lo)) * bins as f64).floor();
        let k = k.clamp(0.0, (bins - 1) as f64) as usize;
        h[k] += 1.0;
        n += 1.0;
    }
    if n > 0.0 {
        for x in &mut h {
            *x /= n;
        }
    }
    h
}

/// The obstacle track of a world instance from its start, every `dt` for `duration` seconds
/// (the world's field is copied, so the world itself is untouched).
pub fn world_track(world: &lflh_sim::world::World, duration: f64, dt: f64) -> Track {
    let mut field = world.field.clone();
    let n = (duration / dt).ceil() as usize + 1;
    let mut frames = Vec::with_capacity(n);
    for _ in 0..n {
        let v = field.velocities();
        frames.push(
            field
                .circles()
                .iter()
                .zip(v)
                .map(|(c, v)| (c.center, c.radius, v))
                .collect(),
        );
        field.step(dt);
    }
    Track { dt, frames }
}

/// The encounters of a nominal robot (global path at `speed`) over every episode of
/// `suite` with `trials` trials and run seed `seed`.
pub fn suite_encounters(
    suite: &lflh_sim::suite::Suite,
    trials: usize,
    seed: u64,
    speed: f64,
    relevance: f64,
) -> Result<Vec<Encounter>, lflh_sim::SimError> {
    use rayon::prelude::*;
    let per: Vec<Result<Vec<Encounter>, lflh_sim::SimError>> = suite
        .episodes(trials)
        .par_iter()
        .map(|&spec| {
            let (world, _, _) = suite.build(spec, seed)?;
            let path = &world.task.global_path;
            let len: f64 = path.windows(2).map(|w| w[1].dist(w[0])).sum();
            let track = world_track(&world, len / speed + 2.5, 0.05);
            Ok(track_encounters(&track, path, speed, 0.5, relevance))
        })
        .collect();
    let mut out = Vec::new();
    for p in per {
        out.extend(p?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_crossing_obstacle_is_met_where_and_when_geometry_says() {
        // Robot along +x at 1 m/s; an obstacle crossing at x = 1.5 from y = −1.5 at 1 m/s
        // passes through the robot's line at t = 1.5 s, when the robot is at x = 1.5: a
        // surface distance of −r there.
        let dt = 0.05;
        let frames = (0..200)
            .map(|k| {
                let t = k as f64 * dt;
                vec![(Vec2::new(1.5, -1.5 + t), 0.5, Vec2::new(0.0, 1.0))]
            })
            .collect();
        let track = Track { dt, frames };
        let path = vec![Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0)];
        let e = track_encounters(&track, &path, 1.0, 100.0, 1.0);
        assert_eq!(e.len(), 1);
        assert!((e[0].heading_deg - 90.0).abs() < 1e-9, "{:?}", e[0]);
        assert!((e[0].speed - 1.0).abs() < 1e-12);
        assert!((e[0].closest_time - 1.5).abs() < 1e-9, "{:?}", e[0]);
        assert!((e[0].closest + 0.5).abs() < 1e-9, "{:?}", e[0]);
        // Far obstacles are not relevant.
        let far = Track {
            dt,
            frames: (0..200)
                .map(|_| vec![(Vec2::new(0.0, 9.0), 0.5, Vec2::ZERO)])
                .collect(),
        };
        assert!(track_encounters(&far, &path, 1.0, 0.5, 1.0).is_empty());
    }

    #[test]
    fn shares_and_histograms_add_up() {
        let e: Vec<Encounter> = [0.0, 10.0, 90.0, -100.0, 170.0]
            .iter()
            .map(|&h| Encounter {
                speed: 1.0,
                heading_deg: h,
                closest: 0.2,
                closest_time: 1.0,
            })
            .collect();
        let s = EncounterStats::of(&e);
        assert!((s.with_robot - 0.4).abs() < 1e-12);
        assert!((s.across - 0.4).abs() < 1e-12);
        assert!((s.towards - 0.2).abs() < 1e-12);
        let h = histogram([0.05, 0.15, 0.15, 5.0].into_iter(), 0.0, 1.0, 10);
        assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(h[1], 0.5);
        assert_eq!(h[9], 0.25);
    }
}
