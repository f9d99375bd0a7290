//! Generated open-space recordings: the Jackal model driving under a smooth random command.
//!
//! The LfLH recordings are random exploration in open space: about 8.5 minutes of driving with
//! commands v ∈ [0.15, 1.0] m/s and ω ∈ [−1.3, 1.3] rad/s, mean speed 0.81 m/s, in one continuous
//! run. [`explore`] makes a recording like that from the simulator's robot model.
//!
//! # The command process
//!
//! Knots are placed at random times, each 1–3 s (uniform, [`ExploreConfig::hold_s`]) after the
//! previous one. Every knot draws a target command:
//!
//! - v = clamp(N(0.9·v_max, (0.35·v_max)²), v_min, v_max) ([`ExploreConfig::speed_mean`],
//!   [`ExploreConfig::speed_sd`]): mostly fast, about 39 % of the knots at full speed and a few
//!   at the slowest, never stopping; the mean is 0.81 m/s for [0.15, 1.0];
//! - ω ~ U(−ω_max, ω_max).
//!
//! Between knots the command moves from one target to the next along a smoothstep
//! (3s² − 2s³), so it is continuous with a continuous rate of change: no steps for the
//! acceleration limits to clip. The command is sampled at the control rate (20 Hz) and held in
//! between, as a planner would send it; the robot model ([`RobotState::step`]) follows it at the
//! physics rate (100 Hz) and a sample is recorded every 0.02 s. The robot starts at rest at the
//! origin; open space has no walls, so it never has to be moved (no teleports).

use crate::geom::{Pose2, Twist};
use crate::recording::{DT, Recording, Sample};
use crate::rng::{Rng, hash_str, rng_for};
use crate::robot::{RobotConfig, RobotState};
use crate::setting::InvalidSetting;
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Parameters of the random command process and of the simulation that records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExploreConfig {
    /// Slowest commanded forward speed (m/s).
    pub v_min: f64,
    /// Fastest commanded forward speed (m/s); `data generate --max-speed` sets it.
    pub v_max: f64,
    /// Largest commanded yaw rate magnitude (rad/s).
    pub omega_max: f64,
    /// Mean of the normal that knot speeds are drawn from, as a fraction of `v_max` (the draw
    /// is then clamped to [v_min, v_max]).
    pub speed_mean: f64,
    /// Its standard deviation, as a fraction of `v_max`.
    pub speed_sd: f64,
    /// Range of the time between two knots of the command process (s).
    pub hold_s: [f64; 2],
    /// Rate at which commands are sent (Hz).
    pub command_rate_hz: f64,
    /// Physics step (s).
    pub physics_dt: f64,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        ExploreConfig {
            v_min: 0.15,
            v_max: 1.0,
            omega_max: 1.3,
            speed_mean: 0.9,
            speed_sd: 0.35,
            hold_s: [1.0, 3.0],
            command_rate_hz: 20.0,
            physics_dt: 0.01,
        }
    }
}

impl ExploreConfig {
    /// Checks the values against each other and against the robot's limits.
    pub fn validate(&self, robot: &RobotConfig) -> Result<(), InvalidSetting> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be a positive number (got {v})"))
            }
        };
        pos("v_max", self.v_max)?;
        pos("omega_max", self.omega_max)?;
        pos("speed_mean", self.speed_mean)?;
        pos("speed_sd", self.speed_sd)?;
        pos("command_rate_hz", self.command_rate_hz)?;
        pos("physics_dt", self.physics_dt)?;
        if !(self.v_min >= 0.0 && self.v_min < self.v_max) {
            return Err(format!(
                "v_min must satisfy 0 <= v_min < v_max (got v_min {}, v_max {})",
                self.v_min, self.v_max
            )
            .into());
        }
        if self.v_max > robot.max_speed {
            return Err(format!(
                "v_max {} m/s exceeds the robot's hardware limit {} m/s",
                self.v_max, robot.max_speed
            )
            .into());
        }
        if self.omega_max > robot.max_yaw_rate {
            return Err(format!(
                "omega_max {} rad/s exceeds the robot's hardware limit {} rad/s",
                self.omega_max, robot.max_yaw_rate
            )
            .into());
        }
        let [lo, hi] = self.hold_s;
        if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
            return Err(format!(
                "hold_s must be [low, high] with 0 < low <= high (got [{lo}, {hi}])"
            )
            .into());
        }
        self.steps_per_sample()?;
        self.steps_per_command()?;
        Ok(())
    }

    fn ratio(&self, period: f64, what: &str) -> Result<usize, InvalidSetting> {
        let r = period / self.physics_dt;
        let n = r.round();
        if n < 1.0 || (r - n).abs() > 1e-9 {
            return Err(format!(
                "the {what} period {period} s must be a whole number of physics steps ({} s)",
                self.physics_dt
            )
            .into());
        }
        Ok(n as usize)
    }

    fn steps_per_sample(&self) -> Result<usize, InvalidSetting> {
        self.ratio(DT, "recording")
    }

    fn steps_per_command(&self) -> Result<usize, InvalidSetting> {
        self.ratio(1.0 / self.command_rate_hz, "command")
    }
}

/// The smooth random command process described in the [module docs](self).
#[derive(Debug, Clone)]
pub struct CommandProcess {
    cfg: ExploreConfig,
    rng: Rng,
    /// Time and target of the knot before the current time, and of the one after it.
    prev: (f64, Twist),
    next: (f64, Twist),
}

impl CommandProcess {
    /// A process whose draws all come from `rng`.
    pub fn new(cfg: &ExploreConfig, mut rng: Rng) -> Self {
        let first = Self::draw_target(cfg, &mut rng);
        let second = Self::draw_target(cfg, &mut rng);
        let hold = Self::draw_hold(cfg, &mut rng);
        CommandProcess {
            cfg: cfg.clone(),
            rng,
            prev: (0.0, first),
            next: (hold, second),
        }
    }

    fn draw_target(cfg: &ExploreConfig, rng: &mut Rng) -> Twist {
        let normal = Normal::new(cfg.speed_mean * cfg.v_max, cfg.speed_sd * cfg.v_max)
            .expect("validated speed distribution");
        let v = normal.sample(rng).clamp(cfg.v_min, cfg.v_max);
        let omega = rng.random_range(-cfg.omega_max..=cfg.omega_max);
        Twist::new(v, omega)
    }

    fn draw_hold(cfg: &ExploreConfig, rng: &mut Rng) -> f64 {
        let [lo, hi] = cfg.hold_s;
        if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        }
    }

    /// The command at time `t`. Times must not decrease from one call to the next (the process
    /// draws its knots as time passes).
    pub fn at(&mut self, t: f64) -> Twist {
        while t >= self.next.0 {
            let target = Self::draw_target(&self.cfg, &mut self.rng);
            let hold = Self::draw_hold(&self.cfg, &mut self.rng);
            self.prev = self.next;
            self.next = (self.prev.0 + hold, target);
        }
        let s = ((t - self.prev.0) / (self.next.0 - self.prev.0)).clamp(0.0, 1.0);
        let w = s * s * (3.0 - 2.0 * s);
        let (a, b) = (self.prev.1, self.next.1);
        Twist::new(a.v + (b.v - a.v) * w, a.omega + (b.omega - a.omega) * w)
    }
}

/// Drives the robot in open space for `duration_s` seconds under the command process and
/// records it at 50 Hz. The same (config, robot, duration, seed) always gives the same
/// recording. `progress` is called now and then with the fraction done.
pub fn explore(
    cfg: &ExploreConfig,
    robot: &RobotConfig,
    duration_s: f64,
    seed: u64,
    progress: &mut dyn FnMut(f64),
) -> Result<Recording, InvalidSetting> {
    cfg.validate(robot)?;
    if !(duration_s > 0.0 && duration_s.is_finite()) {
        return Err(format!(
            "the duration must be a positive number of seconds (got {duration_s})"
        )
        .into());
    }
    let per_sample = cfg.steps_per_sample()?;
    let per_command = cfg.steps_per_command()?;
    let n_samples = (duration_s * crate::recording::RATE_HZ).round() as usize + 1;
    let mut process = CommandProcess::new(cfg, rng_for(seed, &[hash_str("explore")]));
    let mut state = RobotState::at_rest(Pose2::default());
    let mut cmd = Twist::ZERO;
    let mut samples = Vec::with_capacity(n_samples);
    let mut step = 0usize;
    while samples.len() < n_samples {
        // Times come from integer step counts, so the grid does not drift with rounding.
        let t = step as f64 * cfg.physics_dt;
        if step.is_multiple_of(per_command) {
            cmd = process.at(t);
        }
        if step.is_multiple_of(per_sample) {
            let k = samples.len();
            samples.push(Sample {
                t: k as f64 / crate::recording::RATE_HZ,
                pose: state.pose,
                vel: state.twist,
                cmd,
            });
            if k.is_multiple_of(1000) {
                progress(k as f64 / n_samples as f64);
            }
        }
        state.step(robot, cmd, cfg.physics_dt);
        step += 1;
    }
    progress(1.0);
    Recording::new(samples)
        .map_err(|e| InvalidSetting::new(format!("generated recording is invalid: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::rng_for;

    #[test]
    fn commands_stay_in_range_and_change_smoothly() {
        let cfg = ExploreConfig::default();
        let mut p = CommandProcess::new(&cfg, rng_for(7, &[]));
        let dt = 0.01;
        let mut prev = p.at(0.0);
        let mut prev_rate = 0.0f64;
        let mut max_jerk_step = 0.0f64;
        for k in 1..200_000 {
            let c = p.at(k as f64 * dt);
            assert!(
                c.v >= cfg.v_min - 1e-12 && c.v <= cfg.v_max + 1e-12,
                "{c:?}"
            );
            assert!(c.omega.abs() <= cfg.omega_max + 1e-12, "{c:?}");
            // The largest slope of a smoothstep over a hold of at least 1 s between values at
            // most (v_max − v_min) apart is 1.5·range per second.
            let rate = (c.v - prev.v) / dt;
            assert!(rate.abs() <= 1.5 * (cfg.v_max - cfg.v_min) + 1e-9, "{rate}");
            // The rate of change is continuous: it changes by O(dt) per step, never jumps.
            max_jerk_step = max_jerk_step.max((rate - prev_rate).abs());
            prev_rate = rate;
            prev = c;
        }
        assert!(max_jerk_step < 0.1, "command rate jumps by {max_jerk_step}");
    }

    #[test]
    fn recording_is_deterministic_continuous_and_resembles_lflh() {
        let cfg = ExploreConfig::default();
        let robot = RobotConfig::default();
        let a = explore(&cfg, &robot, 120.0, 3, &mut |_| {}).unwrap();
        let b = explore(&cfg, &robot, 120.0, 3, &mut |_| {}).unwrap();
        let c = explore(&cfg, &robot, 120.0, 4, &mut |_| {}).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.len(), 6001);
        assert_eq!(a.segments().len(), 1);
        let st = a.stats();
        // No teleports: no step is longer than the top speed allows.
        assert!(st.speed_max <= cfg.v_max + 1e-9, "{st:?}");
        assert!((0.7..0.9).contains(&st.speed_mean), "{st:?}");
        assert!(st.cmd_v[0] >= 0.15 && st.cmd_v[1] <= 1.0, "{st:?}");
        assert!(st.cmd_omega[0] >= -1.3 && st.cmd_omega[1] <= 1.3, "{st:?}");
        // The poses are what the unicycle makes of the velocities: check one step directly.
        let s = a.samples();
        let mut st0 = RobotState {
            pose: s[100].pose,
            twist: s[100].vel,
        };
        st0.step(&robot, s[100].cmd, 0.01);
        st0.step(&robot, s[100].cmd, 0.01);
        assert!((st0.pose.x - s[101].pose.x).abs() < 1e-12);
        assert!((st0.pose.y - s[101].pose.y).abs() < 1e-12);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let robot = RobotConfig::default();
        let cfg = ExploreConfig {
            v_max: 3.0,
            ..Default::default()
        };
        assert!(
            cfg.validate(&robot)
                .unwrap_err()
                .to_string()
                .contains("v_max")
        );
        let cfg = ExploreConfig {
            command_rate_hz: 30.0,
            ..Default::default()
        };
        assert!(
            cfg.validate(&robot)
                .unwrap_err()
                .to_string()
                .contains("command")
        );
        assert!(explore(&ExploreConfig::default(), &robot, -1.0, 0, &mut |_| {}).is_err());
    }
}
