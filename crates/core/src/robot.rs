//! The Clearpath Jackal as the simulator drives it: a unicycle that tracks the commanded
//! (v, ω) under acceleration limits, and its collision footprint.

use crate::geom::{OrientedRect, Pose2, Twist, integrate_unicycle};
use serde::{Deserialize, Serialize};

/// Physical parameters of the robot. Defaults are the Jackal's (`jackal_control` limits, outer
/// size including the wheels).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Linear acceleration limit (m/s²).
    pub max_accel: f64,
    /// Angular acceleration limit (rad/s²).
    pub max_alpha: f64,
    /// Hardware speed limit (m/s); commands beyond it are clipped.
    pub max_speed: f64,
    /// Hardware yaw-rate limit (rad/s).
    pub max_yaw_rate: f64,
    /// Collision footprint length along the body x axis (m), centred on the base.
    pub length: f64,
    /// Collision footprint width (m).
    pub width: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            max_accel: 20.0,
            max_alpha: 25.0,
            max_speed: 2.0,
            max_yaw_rate: 4.0,
            length: 0.508,
            width: 0.430,
        }
    }
}

impl RobotConfig {
    /// The collision footprint placed at `pose`.
    pub fn footprint(&self, pose: Pose2) -> OrientedRect {
        OrientedRect {
            pose,
            half_x: self.length / 2.0,
            half_y: self.width / 2.0,
        }
    }

    /// Radius of the circle that encloses the footprint.
    pub fn bounding_radius(&self) -> f64 {
        (self.length / 2.0).hypot(self.width / 2.0)
    }
}

/// The robot's state: where it is and how fast it moves.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotState {
    /// World pose.
    pub pose: Pose2,
    /// Current body-frame velocity.
    pub twist: Twist,
}

impl RobotState {
    /// A robot standing still at `pose`.
    pub fn at_rest(pose: Pose2) -> Self {
        RobotState {
            pose,
            twist: Twist::ZERO,
        }
    }

    /// Advances by `dt`: the velocity moves towards the (clipped) command at most by the
    /// acceleration limits, then the pose follows the exact arc of the new velocity.
    ///
    /// The command must be finite; the episode loop replaces non-finite commands by a stop
    /// before they get here.
    pub fn step(&mut self, cfg: &RobotConfig, cmd: Twist, dt: f64) {
        debug_assert!(cmd.is_finite());
        let target_v = cmd.v.clamp(-cfg.max_speed, cfg.max_speed);
        let target_w = cmd.omega.clamp(-cfg.max_yaw_rate, cfg.max_yaw_rate);
        let dv = (target_v - self.twist.v).clamp(-cfg.max_accel * dt, cfg.max_accel * dt);
        let dw = (target_w - self.twist.omega).clamp(-cfg.max_alpha * dt, cfg.max_alpha * dt);
        self.twist = Twist::new(self.twist.v + dv, self.twist.omega + dw);
        self.pose = integrate_unicycle(&self.pose, self.twist, dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acceleration_limits_are_respected() {
        let cfg = RobotConfig::default();
        let mut s = RobotState::at_rest(Pose2::default());
        s.step(&cfg, Twist::new(1.0, 3.0), 0.01);
        assert!((s.twist.v - 0.2).abs() < 1e-12);
        assert!((s.twist.omega - 0.25).abs() < 1e-12);
        for _ in 0..100 {
            s.step(&cfg, Twist::new(5.0, -9.0), 0.01);
        }
        assert_eq!(s.twist, Twist::new(2.0, -4.0));
    }

    #[test]
    fn straight_drive_distance() {
        let cfg = RobotConfig::default();
        let mut s = RobotState::at_rest(Pose2::new(0.0, 0.0, 0.0));
        for _ in 0..100 {
            s.step(&cfg, Twist::new(1.0, 0.0), 0.01);
        }
        // Speeds 0.2, 0.4, …, 1.0 during the five ramp steps, then 95 steps at 1 m/s.
        let expected = 0.01 * (0.2 + 0.4 + 0.6 + 0.8 + 1.0) + 0.95;
        assert!((s.pose.x - expected).abs() < 1e-12, "{}", s.pose.x);
        assert!(s.pose.y.abs() < 1e-12);
    }
}
