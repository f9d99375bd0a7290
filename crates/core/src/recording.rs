//! Open-space recordings: what the robot did, 50 times a second.
//!
//! A [`Recording`] is the raw material of learning from hallucination: the pose, the measured
//! body-frame velocity and the commanded velocity of a robot driving in open space, sampled on a
//! 50 Hz grid. It may have gaps (an imported log that lost messages, when the user allowed it):
//! a gap is a jump of the time column, never filled in, and [`Recording::segments`] gives the
//! stretches of contiguous samples that windows may be cut from.
//!
//! Reading and writing the file format (CSV) is `lflh-io`'s job; this module is the in-memory
//! type and its invariants.

use crate::geom::{Pose2, Twist};
use std::fmt;
use std::ops::Range;

/// Sample rate of every recording (Hz), as in the LfLH data (`odom_freq: 50`).
pub const RATE_HZ: f64 = 50.0;

/// Sample spacing (s).
pub const DT: f64 = 1.0 / RATE_HZ;

/// How far a step may be from [`DT`] and still count as one step of the grid (s). Times are
/// stored in text with full precision, so anything looser than rounding error would be a
/// different rate.
pub const GRID_TOLERANCE: f64 = 1e-6;

/// One sample of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Time (s) since the start of the recording.
    pub t: f64,
    /// World (odometry-frame) pose.
    pub pose: Pose2,
    /// Measured body-frame velocity: forward speed v (m/s) and yaw rate ω (rad/s).
    pub vel: Twist,
    /// The velocity command the robot was following at `t`.
    pub cmd: Twist,
}

impl Sample {
    /// True when every field is a finite number.
    pub fn is_finite(&self) -> bool {
        self.t.is_finite() && self.pose.is_finite() && self.vel.is_finite() && self.cmd.is_finite()
    }
}

/// Why a list of samples is not a valid recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordingError {
    /// A field is NaN or infinite.
    #[error("sample {index} (t = {t} s) has a non-finite value")]
    NonFinite {
        /// Index of the sample.
        index: usize,
        /// Its time.
        t: f64,
    },
    /// Time does not increase.
    #[error("sample {index}: time {t} s does not increase (previous sample at {prev} s)")]
    NonMonotonic {
        /// Index of the sample.
        index: usize,
        /// Its time.
        t: f64,
        /// The previous sample's time.
        prev: f64,
    },
    /// Two samples are closer or farther than one 50 Hz step, but not far enough to be a gap.
    #[error(
        "sample {index}: step of {step} s from t = {prev} s is not on the 50 Hz grid \
         (expected 0.02 s, or a gap of at least 0.04 s)"
    )]
    OffGrid {
        /// Index of the sample.
        index: usize,
        /// The step to it.
        step: f64,
        /// The previous sample's time.
        prev: f64,
    },
    /// A field is finite but beyond what a ground robot's log can hold (see
    /// [`Recording::LIMITS`]); such values would overflow the statistics to infinity.
    #[error("sample {index} (t = {t} s): {field} = {value} is beyond ±{limit}")]
    OutOfRange {
        /// Index of the sample.
        index: usize,
        /// Its time.
        t: f64,
        /// The field's CSV name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The bound on its magnitude.
        limit: f64,
    },
}

/// A 50 Hz open-space recording: samples in time order, contiguous except at gaps.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    samples: Vec<Sample>,
}

impl Recording {
    /// Bounds on the magnitude of t, x, y, yaw, v, omega, cmd_v, cmd_omega (s, m, rad, m/s,
    /// rad/s): a year of time, 10,000 km (UTM-sized coordinates pass), an unwrapped yaw of a
    /// million radians, 100 m/s and 100 rad/s. Far beyond any ground robot, and far enough
    /// below `f64::MAX` that no statistic of a recording can overflow.
    pub const LIMITS: [f64; 8] = [3.2e7, 1e7, 1e7, 1e6, 100.0, 100.0, 100.0, 100.0];

    /// Checks the samples and makes a recording of them.
    ///
    /// Every field must be finite and within [`Recording::LIMITS`], time must increase, and
    /// each step must be one 50 Hz step (within [`GRID_TOLERANCE`]) or at least two (a gap;
    /// the samples after it continue on a grid of their own).
    pub fn new(samples: Vec<Sample>) -> Result<Recording, RecordingError> {
        for (index, s) in samples.iter().enumerate() {
            if !s.is_finite() {
                return Err(RecordingError::NonFinite { index, t: s.t });
            }
            let fields = [
                ("t", s.t),
                ("x", s.pose.x),
                ("y", s.pose.y),
                ("yaw", s.pose.yaw),
                ("v", s.vel.v),
                ("omega", s.vel.omega),
                ("cmd_v", s.cmd.v),
                ("cmd_omega", s.cmd.omega),
            ];
            for ((field, value), limit) in fields.into_iter().zip(Self::LIMITS) {
                if value.abs() > limit {
                    return Err(RecordingError::OutOfRange {
                        index,
                        t: s.t,
                        field,
                        value,
                        limit,
                    });
                }
            }
            if index == 0 {
                continue;
            }
            let prev = samples[index - 1].t;
            let step = s.t - prev;
            if step <= 0.0 {
                return Err(RecordingError::NonMonotonic {
                    index,
                    t: s.t,
                    prev,
                });
            }
            if (step - DT).abs() > GRID_TOLERANCE && step < 2.0 * DT - GRID_TOLERANCE {
                return Err(RecordingError::OffGrid { index, step, prev });
            }
        }
        Ok(Recording { samples })
    }

    /// The samples in time order.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The samples, giving up the recording.
    pub fn into_samples(self) -> Vec<Sample> {
        self.samples
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Index ranges of the contiguous stretches (no gap inside), in order.
    pub fn segments(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..self.samples.len() {
            if self.samples[i].t - self.samples[i - 1].t > DT + GRID_TOLERANCE {
                out.push(start..i);
                start = i;
            }
        }
        if !self.samples.is_empty() {
            out.push(start..self.samples.len());
        }
        out
    }

    /// Summary figures, to compare a recording with the LfLH ones.
    pub fn stats(&self) -> RecordingStats {
        let n = self.samples.len();
        let segments = self.segments();
        let mut st = RecordingStats {
            samples: n,
            segments: segments.len(),
            ..RecordingStats::default()
        };
        if n == 0 {
            return st;
        }
        // Speed as the LfLH data define it: the norm of the position's finite difference times
        // the rate (their `vel` equals diff(pos)·50). Only within segments: a gap is not a step.
        let (mut sum, mut count) = (0.0, 0usize);
        for seg in &segments {
            st.duration_s += self.samples[seg.end - 1].t - self.samples[seg.start].t;
            for i in seg.start + 1..seg.end {
                let (a, b) = (&self.samples[i - 1], &self.samples[i]);
                let d = b.pose.position().dist(a.pose.position());
                let speed = d / (b.t - a.t);
                st.path_length_m += d;
                st.speed_max = st.speed_max.max(speed);
                sum += speed;
                count += 1;
            }
        }
        st.speed_mean = if count > 0 { sum / count as f64 } else { 0.0 };
        let first = self.samples[0];
        st.cmd_v = [first.cmd.v, first.cmd.v];
        st.cmd_omega = [first.cmd.omega, first.cmd.omega];
        st.omega = [first.vel.omega, first.vel.omega];
        let mut abs_omega = 0.0;
        for s in &self.samples {
            st.cmd_v = [st.cmd_v[0].min(s.cmd.v), st.cmd_v[1].max(s.cmd.v)];
            st.cmd_omega = [
                st.cmd_omega[0].min(s.cmd.omega),
                st.cmd_omega[1].max(s.cmd.omega),
            ];
            st.omega = [st.omega[0].min(s.vel.omega), st.omega[1].max(s.vel.omega)];
            st.cmd_v_mean += s.cmd.v;
            abs_omega += s.vel.omega.abs();
        }
        st.cmd_v_mean /= n as f64;
        st.omega_abs_mean = abs_omega / n as f64;
        st
    }
}

/// Summary figures of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RecordingStats {
    /// Number of samples.
    pub samples: usize,
    /// Number of contiguous segments (1 when there is no gap).
    pub segments: usize,
    /// Time covered by the segments (s), gaps excluded.
    pub duration_s: f64,
    /// Distance driven (m).
    pub path_length_m: f64,
    /// Mean speed from position differences (m/s).
    pub speed_mean: f64,
    /// Largest speed from position differences (m/s).
    pub speed_max: f64,
    /// Mean commanded forward speed (m/s).
    pub cmd_v_mean: f64,
    /// Smallest and largest commanded forward speed (m/s).
    pub cmd_v: [f64; 2],
    /// Smallest and largest commanded yaw rate (rad/s).
    pub cmd_omega: [f64; 2],
    /// Smallest and largest measured yaw rate (rad/s).
    pub omega: [f64; 2],
    /// Mean absolute measured yaw rate (rad/s).
    pub omega_abs_mean: f64,
}

impl fmt::Display for RecordingStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "samples           {}", self.samples)?;
        writeln!(f, "segments          {}", self.segments)?;
        writeln!(f, "duration          {:.1} s", self.duration_s)?;
        writeln!(f, "path length       {:.1} m", self.path_length_m)?;
        writeln!(f, "speed mean        {:.3} m/s", self.speed_mean)?;
        writeln!(f, "speed max         {:.3} m/s", self.speed_max)?;
        writeln!(f, "cmd v mean        {:.3} m/s", self.cmd_v_mean)?;
        writeln!(
            f,
            "cmd v range       [{:.3}, {:.3}] m/s",
            self.cmd_v[0], self.cmd_v[1]
        )?;
        writeln!(
            f,
            "cmd omega range   [{:.3}, {:.3}] rad/s",
            self.cmd_omega[0], self.cmd_omega[1]
        )?;
        writeln!(
            f,
            "omega range       [{:.3}, {:.3}] rad/s",
            self.omega[0], self.omega[1]
        )?;
        write!(f, "|omega| mean      {:.3} rad/s", self.omega_abs_mean)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: f64, x: f64) -> Sample {
        Sample {
            t,
            pose: Pose2::new(x, 0.0, 0.0),
            vel: Twist::new(1.0, 0.0),
            cmd: Twist::new(1.0, 0.1),
        }
    }

    #[test]
    fn validation_catches_each_problem() {
        assert!(Recording::new(vec![at(0.0, 0.0), at(0.02, 0.02)]).is_ok());
        let mut bad = at(0.02, f64::NAN);
        assert!(matches!(
            Recording::new(vec![at(0.0, 0.0), bad]),
            Err(RecordingError::NonFinite { index: 1, .. })
        ));
        bad = at(0.0, 0.0);
        assert!(matches!(
            Recording::new(vec![at(0.0, 0.0), bad]),
            Err(RecordingError::NonMonotonic { index: 1, .. })
        ));
        assert!(matches!(
            Recording::new(vec![at(0.0, 0.0), at(0.03, 0.0)]),
            Err(RecordingError::OffGrid { index: 1, .. })
        ));
        // A jump of two steps or more is a gap, which is allowed.
        assert!(Recording::new(vec![at(0.0, 0.0), at(0.04, 0.0)]).is_ok());
        // Finite but absurd values, which would overflow the statistics to infinity.
        assert!(matches!(
            Recording::new(vec![at(0.0, 0.0), at(0.02, 1e300)]),
            Err(RecordingError::OutOfRange {
                index: 1,
                field: "x",
                ..
            })
        ));
        let mut fast = at(0.02, 0.0);
        fast.cmd.omega = -101.0;
        assert!(matches!(
            Recording::new(vec![at(0.0, 0.0), fast]),
            Err(RecordingError::OutOfRange {
                field: "cmd_omega",
                ..
            })
        ));
        // UTM-sized coordinates are fine.
        assert!(Recording::new(vec![at(0.0, 5.0e6), at(0.02, 5.0e6)]).is_ok());
    }

    #[test]
    fn segments_split_at_gaps_and_stats_skip_them() {
        let mut s: Vec<Sample> = (0..10)
            .map(|k| at(k as f64 / 50.0, k as f64 / 50.0))
            .collect();
        // 1 s gap in which the robot "moved" 5 m: not a step, so it must not count as speed.
        s.extend((0..5).map(|k| at(1.18 + k as f64 / 50.0, 5.0 + k as f64 / 50.0)));
        let r = Recording::new(s).unwrap();
        assert_eq!(r.segments(), vec![0..10, 10..15]);
        let st = r.stats();
        assert_eq!(st.segments, 2);
        assert!((st.speed_mean - 1.0).abs() < 1e-9, "{st:?}");
        assert!((st.speed_max - 1.0).abs() < 1e-9);
        assert!((st.path_length_m - 0.26).abs() < 1e-9);
        assert!((st.duration_s - 0.26).abs() < 1e-9);
        assert_eq!(st.cmd_omega, [0.1, 0.1]);
    }
}
