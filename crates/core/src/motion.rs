//! Obstacle motion that depends only on time: standing still, constant velocity, and the
//! DynaBARN keyframe rule (Gazebo's looping `PoseAnimation`).
//!
//! The keyframe rule follows Gazebo-classic's `PoseAnimation` with ignition-math's `Spline`:
//! the clock wraps with `fmod` over the animation length; within the segment that contains the
//! wrapped time, a cubic Hermite curve runs from keyframe i to i+1 at parameter
//! s = (τ − tᵢ)/(tᵢ₊₁ − tᵢ); tangents are Catmull-Rom in index space (tension 0, not scaled by
//! time); a curve whose first and last points coincide (to 0.001 per axis) is closed and both of
//! its ends use the tangent ½(p₁ − p_{n−2}); when the clock wraps the obstacle jumps from the
//! last keyframe to the first.

use crate::geom::Vec2;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// A looping keyframe trajectory interpolated as Gazebo does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeTrajectory {
    times: Vec<f64>,
    points: Vec<Vec2>,
    tangents: Vec<Vec2>,
    closed: bool,
}

/// Why a keyframe list cannot be animated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KeyframeError {
    /// Fewer than two keyframes.
    #[error("a trajectory needs at least 2 keyframes, got {0}")]
    TooFew(usize),
    /// The first keyframe is not at time 0.
    #[error("the first keyframe must be at t = 0, got {0}")]
    FirstTimeNotZero(f64),
    /// Times do not rise strictly.
    #[error("keyframe times must rise strictly (keyframe {index}: {prev} then {next})")]
    NotIncreasing {
        /// Index of the offending keyframe.
        index: usize,
        /// Time of the previous keyframe.
        prev: f64,
        /// Time of the offending keyframe.
        next: f64,
    },
    /// A time or coordinate is NaN or infinite.
    #[error("keyframe {0} has a non-finite time or position")]
    NonFinite(usize),
}

impl KeyframeTrajectory {
    /// Builds the trajectory from keyframes `(t, position)`; the animation length is the
    /// last keyframe's time.
    pub fn new(keyframes: &[(f64, Vec2)]) -> Result<Self, KeyframeError> {
        let n = keyframes.len();
        if n < 2 {
            return Err(KeyframeError::TooFew(n));
        }
        for (i, (t, p)) in keyframes.iter().enumerate() {
            if !t.is_finite() || !p.is_finite() {
                return Err(KeyframeError::NonFinite(i));
            }
        }
        if keyframes[0].0 != 0.0 {
            return Err(KeyframeError::FirstTimeNotZero(keyframes[0].0));
        }
        for i in 1..n {
            if keyframes[i].0 <= keyframes[i - 1].0 {
                return Err(KeyframeError::NotIncreasing {
                    index: i,
                    prev: keyframes[i - 1].0,
                    next: keyframes[i].0,
                });
            }
        }
        let times: Vec<f64> = keyframes.iter().map(|k| k.0).collect();
        let points: Vec<Vec2> = keyframes.iter().map(|k| k.1).collect();
        let (first, last) = (points[0], points[n - 1]);
        // ignition::math::Vector3::operator== compares each component with tolerance 1e-3.
        let closed = (first.x - last.x).abs() <= 1e-3 && (first.y - last.y).abs() <= 1e-3;
        let mut tangents = vec![Vec2::ZERO; n];
        for i in 1..n - 1 {
            tangents[i] = (points[i + 1] - points[i - 1]) * 0.5;
        }
        if closed {
            // With n = 2 the "closed" tangent degenerates to ½(p₁ − p₀), as in ignition.
            let m = if n > 2 {
                (points[1] - points[n - 2]) * 0.5
            } else {
                (points[1] - points[0]) * 0.5
            };
            tangents[0] = m;
            tangents[n - 1] = m;
        } else {
            tangents[0] = (points[1] - points[0]) * 0.5;
            tangents[n - 1] = (points[n - 1] - points[n - 2]) * 0.5;
        }
        Ok(KeyframeTrajectory {
            times,
            points,
            tangents,
            closed,
        })
    }

    /// Animation length L (s).
    pub fn period(&self) -> f64 {
        *self.times.last().expect("at least two keyframes")
    }

    /// True when the first and last keyframes coincide (closed-loop tangents).
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Keyframe positions.
    pub fn points(&self) -> &[Vec2] {
        &self.points
    }

    /// Keyframe times.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// Time within the loop for world time `t` (Gazebo's `fmod`; negative times wrap
    /// Euclidean so that phase offsets may be negative).
    #[inline]
    pub fn loop_time(&self, t: f64) -> f64 {
        let l = self.period();
        if t >= 0.0 { t % l } else { t.rem_euclid(l) }
    }

    /// Segment index i and parameter s for loop time `tau` ∈ [0, L); `None` means the time
    /// falls exactly on keyframe j (returned as `Err(j)`).
    #[inline]
    fn locate(&self, tau: f64) -> Result<(usize, f64), usize> {
        // First keyframe with t_j >= tau.
        let j = self.times.partition_point(|&t| t < tau);
        if j >= self.times.len() {
            return Err(self.times.len() - 1);
        }
        if self.times[j] == tau {
            return Err(j);
        }
        let i = j - 1;
        let s = (tau - self.times[i]) / (self.times[j] - self.times[i]);
        Ok((i, s))
    }

    /// Position at world time `t`.
    pub fn position(&self, t: f64) -> Vec2 {
        let tau = self.loop_time(t);
        match self.locate(tau) {
            Err(j) => self.points[j],
            Ok((i, s)) => {
                // Gazebo snaps to the keyframes within 1e-6 of the segment ends.
                if s.abs() <= 1e-6 {
                    return self.points[i];
                }
                if (s - 1.0).abs() <= 1e-6 {
                    return self.points[i + 1];
                }
                let s2 = s * s;
                let s3 = s2 * s;
                let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
                let h01 = -2.0 * s3 + 3.0 * s2;
                let h10 = s3 - 2.0 * s2 + s;
                let h11 = s3 - s2;
                self.points[i] * h00
                    + self.points[i + 1] * h01
                    + self.tangents[i] * h10
                    + self.tangents[i + 1] * h11
            }
        }
    }

    /// Velocity at world time `t` (the time derivative of [`Self::position`] inside a
    /// segment; at a keyframe, the start of the following segment).
    pub fn velocity(&self, t: f64) -> Vec2 {
        let tau = self.loop_time(t);
        let (i, s) = match self.locate(tau) {
            Ok(x) => x,
            Err(j) if j + 1 < self.points.len() => (j, 0.0),
            Err(j) => (j - 1, 1.0),
        };
        let dt = self.times[i + 1] - self.times[i];
        let s2 = s * s;
        let d00 = 6.0 * s2 - 6.0 * s;
        let d01 = -6.0 * s2 + 6.0 * s;
        let d10 = 3.0 * s2 - 4.0 * s + 1.0;
        let d11 = 3.0 * s2 - 2.0 * s;
        (self.points[i] * d00
            + self.points[i + 1] * d01
            + self.tangents[i] * d10
            + self.tangents[i + 1] * d11)
            / dt
    }
}

/// How a scripted obstacle moves: its position is a function of world time alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Motion {
    /// Does not move.
    Static(Vec2),
    /// Starts at `p0` at t = 0 and moves with velocity `v`.
    ConstantVelocity {
        /// Position at t = 0.
        p0: Vec2,
        /// Velocity (m/s).
        v: Vec2,
    },
    /// Moves with constant speed inside a box, reflecting off its sides like a billiard ball
    /// (the box bounds the disc's centre).
    Bouncing {
        /// Position at t = 0 (inside the box).
        p0: Vec2,
        /// Velocity at t = 0 (m/s).
        v: Vec2,
        /// Region the centre stays in.
        lo: Vec2,
        /// Upper corner of that region.
        hi: Vec2,
    },
    /// Follows a looping keyframe trajectory; world time t maps to animation time t + `t0`.
    Keyframes {
        /// The shared trajectory.
        traj: Arc<KeyframeTrajectory>,
        /// Animation time at world time 0 (the trial's phase offset).
        t0: f64,
    },
}

impl Motion {
    /// Position at world time `t`.
    pub fn position(&self, t: f64) -> Vec2 {
        match self {
            Motion::Static(p) => *p,
            Motion::ConstantVelocity { p0, v } => *p0 + *v * t,
            Motion::Bouncing { p0, v, lo, hi } => Vec2::new(
                reflect(p0.x + v.x * t, lo.x, hi.x).0,
                reflect(p0.y + v.y * t, lo.y, hi.y).0,
            ),
            Motion::Keyframes { traj, t0 } => traj.position(t + t0),
        }
    }

    /// Velocity at world time `t`.
    pub fn velocity(&self, t: f64) -> Vec2 {
        match self {
            Motion::Static(_) => Vec2::ZERO,
            Motion::ConstantVelocity { v, .. } => *v,
            Motion::Bouncing { p0, v, lo, hi } => Vec2::new(
                v.x * reflect(p0.x + v.x * t, lo.x, hi.x).1,
                v.y * reflect(p0.y + v.y * t, lo.y, hi.y).1,
            ),
            Motion::Keyframes { traj, t0 } => traj.velocity(t + t0),
        }
    }
}

/// Folds an unbounded coordinate into [lo, hi] by mirror reflection; also returns the sign
/// (+1 or −1) the velocity has after the reflections.
#[inline]
fn reflect(u: f64, lo: f64, hi: f64) -> (f64, f64) {
    let w = hi - lo;
    if w <= 0.0 {
        return (lo, 0.0);
    }
    let m = (u - lo).rem_euclid(2.0 * w);
    if m <= w {
        (lo + m, 1.0)
    } else {
        (lo + 2.0 * w - m, -1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_keyframe_profile() {
        // With endpoint tangents, a 2-keyframe curve moves as p0 + (p1 − p0)(−s³ + 1.5s² + 0.5s).
        let k =
            KeyframeTrajectory::new(&[(0.0, Vec2::new(0.0, 0.0)), (10.0, Vec2::new(10.0, 0.0))])
                .unwrap();
        for i in 0..100 {
            let t = i as f64 * 0.1;
            let s: f64 = t / 10.0;
            let expected = 10.0 * (-s.powi(3) + 1.5 * s * s + 0.5 * s);
            assert!((k.position(t).x - expected).abs() < 1e-12);
        }
        // Starts at half the mean speed.
        assert!((k.velocity(0.0).x - 0.5).abs() < 1e-12);
        // Wrap: just after L the obstacle is back at the start.
        assert!(k.position(10.0 + 1e-9).dist(Vec2::ZERO) < 1e-8);
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let k = KeyframeTrajectory::new(&[
            (0.0, Vec2::new(10.0, -6.0)),
            (6.29, Vec2::new(7.78, -3.78)),
            (12.57, Vec2::new(5.56, -1.56)),
            (16.24, Vec2::new(4.0, 0.0)),
            (20.0, Vec2::new(-2.0, 3.0)),
        ])
        .unwrap();
        for i in 1..199 {
            let t = i as f64 * 0.1 + 0.013;
            let h = 1e-6;
            let fd = (k.position(t + h) - k.position(t - h)) / (2.0 * h);
            assert!((fd - k.velocity(t)).norm() < 1e-6, "t = {t}");
        }
    }

    #[test]
    fn closed_curves_use_the_loop_tangent() {
        let pts = [
            (0.0, Vec2::new(0.0, 0.0)),
            (1.0, Vec2::new(1.0, 0.0)),
            (2.0, Vec2::new(1.0, 1.0)),
            (3.0, Vec2::new(0.0005, 0.0)),
        ];
        let k = KeyframeTrajectory::new(&pts).unwrap();
        assert!(k.is_closed());
        let fd = (k.position(1e-4) - k.position(0.0)) / 1e-4;
        // m0 = ½(p1 − p2) = (0, −0.5), over a 1 s segment.
        assert!((fd - Vec2::new(0.0, -0.5)).norm() < 1e-3, "{fd:?}");
    }

    #[test]
    fn bouncing_matches_stepwise_reflection() {
        // Independent truth: integrate in tiny steps, flipping the velocity at each side.
        let lo = Vec2::new(-1.0, -2.0);
        let hi = Vec2::new(3.0, 1.0);
        let m = Motion::Bouncing {
            p0: Vec2::new(0.5, 0.0),
            v: Vec2::new(1.7, -0.9),
            lo,
            hi,
        };
        let (mut p, mut v) = (Vec2::new(0.5, 0.0), Vec2::new(1.7, -0.9));
        let h = 1e-5;
        for i in 1..=1_000_000 {
            p += v * h;
            if p.x > hi.x {
                p.x = 2.0 * hi.x - p.x;
                v.x = -v.x;
            }
            if p.x < lo.x {
                p.x = 2.0 * lo.x - p.x;
                v.x = -v.x;
            }
            if p.y > hi.y {
                p.y = 2.0 * hi.y - p.y;
                v.y = -v.y;
            }
            if p.y < lo.y {
                p.y = 2.0 * lo.y - p.y;
                v.y = -v.y;
            }
            if i % 100_000 == 0 {
                let t = i as f64 * h;
                assert!((m.position(t) - p).norm() < 1e-6, "t = {t}");
                assert!((m.velocity(t) - v).norm() < 1e-12, "t = {t}");
            }
        }
    }

    #[test]
    fn bad_keyframes_are_rejected() {
        assert!(matches!(
            KeyframeTrajectory::new(&[(0.0, Vec2::ZERO)]),
            Err(KeyframeError::TooFew(1))
        ));
        assert!(matches!(
            KeyframeTrajectory::new(&[(0.0, Vec2::ZERO), (0.0, Vec2::ZERO)]),
            Err(KeyframeError::NotIncreasing { .. })
        ));
        assert!(matches!(
            KeyframeTrajectory::new(&[(0.0, Vec2::ZERO), (1.0, Vec2::new(f64::NAN, 0.0))]),
            Err(KeyframeError::NonFinite(1))
        ));
    }
}
