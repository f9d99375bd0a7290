//! Between ROS messages and the planners' types: scans (resampled to the beams a planner was
//! trained on, with REP 117's special values resolved), odometry, paths and commands.

use crate::RosError;
use crate::msgs::{self, Header, LaserScan, Time};
use lflh_core::lidar::{LidarSpec, Scan};
use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::Odometry;

/// Turns `sensor_msgs/LaserScan` messages of any beam count, field of view and direction into
/// scans with the geometry a planner expects.
///
/// Ranges follow REP 117 as LiDAR drivers mean them: `+inf` (nothing within range) and
/// readings beyond the message's `range_max` become the planner's maximum range; `-inf`
/// (something closer than the sensor can measure) becomes the planner's minimum range; `NaN`
/// and finite readings below the message's `range_min` are invalid returns and, like a beam
/// that saw nothing, become the maximum range. Each target beam takes the smallest range of the
/// source beams inside its angular cell (so a thin obstacle survives downsampling); when the
/// source is coarser, the nearest source beam; outside the source's field of view, the
/// maximum range.
///
/// A LiDAR mounted elsewhere than the planner's ([`ScanAdapter::with_source_mount`]: another
/// position or yaw on the robot) is mapped through the points it saw: each valid return is
/// placed in the robot's base frame from the source's mounting, seen from the planner's
/// LiDAR, and kept as the nearest return of the planner beam whose angle cell holds it.
/// Planner beams that no return falls into (angles the source does not cover, or hid from
/// it) are no return (the maximum range).
#[derive(Debug, Clone)]
pub struct ScanAdapter {
    target: LidarSpec,
    source_mount: Option<Pose2>,
}

impl ScanAdapter {
    /// An adapter to `target`'s beams, range limits and mounting, for a LiDAR mounted where
    /// `target` says.
    pub fn new(target: LidarSpec) -> Self {
        ScanAdapter {
            target,
            source_mount: None,
        }
    }

    /// The same adapter for a LiDAR at `mount` in the base frame (x, y, yaw); a mounting
    /// equal to the target's (to 1e-9) keeps the beam-by-beam mapping.
    pub fn with_source_mount(mut self, mount: Pose2) -> Self {
        let same = (mount.x - self.target.mount_x).abs() < 1e-9
            && (mount.y - self.target.mount_y).abs() < 1e-9
            && mount.yaw.abs() < 1e-9;
        self.source_mount = (!same).then_some(mount);
        self
    }

    /// The source LiDAR's mounting when it differs from the target's.
    pub fn source_mount(&self) -> Option<Pose2> {
        self.source_mount
    }

    /// One line for the log: how scans of `msg`'s geometry are mapped onto the planner's.
    pub fn describe(&self, msg: &LaserScan) -> String {
        let t = &self.target;
        let mut s = format!(
            "scans of {} beams over [{:.1}°, {:.1}°] (range {:.2}–{:.1} m) mapped onto the planner's {} beams over [{:.1}°, {:.1}°] (range {:.2}–{:.1} m)",
            msg.ranges.len(),
            (msg.angle_min as f64).to_degrees(),
            (msg.angle_min as f64
                + msg.angle_increment as f64 * msg.ranges.len().saturating_sub(1) as f64)
                .to_degrees(),
            msg.range_min,
            msg.range_max,
            t.beams,
            t.angle_min.to_degrees(),
            t.angle_max.to_degrees(),
            t.range_min,
            t.range_max
        );
        match self.source_mount {
            Some(m) => s.push_str(&format!(
                "; the LiDAR is at ({:.3}, {:.3}) m, yaw {:.1}° on the base, the planner's at ({:.3}, {:.3}) m: returns re-projected",
                m.x,
                m.y,
                m.yaw.to_degrees(),
                t.mount_x,
                t.mount_y
            )),
            None => s.push_str("; same mounting, beam by beam"),
        }
        s
    }

    /// The geometry scans are resampled to.
    pub fn target(&self) -> &LidarSpec {
        &self.target
    }

    /// The scan in the target geometry, stamped `stamp` (s). Errors say what is wrong with
    /// the message.
    pub fn convert(&self, msg: &LaserScan, stamp: f64) -> Result<Scan, RosError> {
        let n = msg.ranges.len();
        if n == 0 {
            return Err(RosError::Message("LaserScan has no ranges".into()));
        }
        let (a0, inc) = (msg.angle_min as f64, msg.angle_increment as f64);
        if !a0.is_finite() || !inc.is_finite() || (n > 1 && inc == 0.0) {
            return Err(RosError::Message(format!(
                "LaserScan has an unusable geometry (angle_min {}, angle_increment {}, {} beams)",
                msg.angle_min, msg.angle_increment, n
            )));
        }
        let (t_min, t_max) = (self.target.range_min, self.target.range_max);
        let (m_min, m_max) = (msg.range_min as f64, msg.range_max as f64);
        let clean = |r: f32| -> f64 {
            let r = r as f64;
            if r == f64::NEG_INFINITY {
                t_min
            } else if r.is_nan() || r == f64::INFINITY || r > m_max || r < m_min {
                t_max
            } else {
                r.clamp(t_min, t_max)
            }
        };
        let mut scan = Scan::empty(&self.target);
        scan.stamp = stamp;
        if let Some(m) = self.source_mount {
            self.reproject(msg, m, &mut scan, |r| {
                let r = r as f64;
                // Only real returns carry a point: -inf (too close to measure) is put at
                // the source's minimum range, everything that saw nothing is dropped.
                if r == f64::NEG_INFINITY {
                    Some(m_min.max(0.0))
                } else if r.is_finite() && r >= m_min && r <= m_max {
                    Some(r)
                } else {
                    None
                }
            });
            return Ok(scan);
        }
        let t_inc = self.target.angle_increment();
        let half = 0.5 * t_inc.abs();
        let s_inc = if n > 1 { inc } else { 0.0 };
        for (k, out) in scan.ranges.iter_mut().enumerate() {
            let theta = self.target.beam_angle(k);
            *out = if n == 1 {
                clean(msg.ranges[0])
            } else {
                // Source beams j with |a0 + j·inc − θ| < half, found from the index range.
                let lo = (theta - half - a0) / s_inc;
                let hi = (theta + half - a0) / s_inc;
                let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
                let j0 = (lo - 1e-9).ceil().max(0.0);
                let j1 = (hi - 1e-9).ceil().min(n as f64) as usize;
                let mut best = f64::INFINITY;
                if j0 < n as f64 {
                    for j in j0 as usize..j1.max(j0 as usize) {
                        best = best.min(clean(msg.ranges[j]));
                    }
                }
                if best.is_finite() {
                    best
                } else {
                    let j = ((theta - a0) / s_inc).round();
                    if j >= 0.0
                        && j < n as f64
                        && (a0 + j * s_inc - theta).abs() <= 0.5 * s_inc.abs() + 1e-9
                    {
                        clean(msg.ranges[j as usize])
                    } else {
                        t_max
                    }
                }
            } as f32;
        }
        Ok(scan)
    }
}

impl ScanAdapter {
    /// The mounted-elsewhere mapping: every return as a point, seen from the target LiDAR.
    fn reproject(
        &self,
        msg: &LaserScan,
        m: Pose2,
        scan: &mut Scan,
        range_of: impl Fn(f32) -> Option<f64>,
    ) {
        let t = &self.target;
        let (t_min, t_max) = (t.range_min, t.range_max);
        let t_inc = t.angle_increment();
        let (c, s) = (m.yaw.cos(), m.yaw.sin());
        for (j, &raw) in msg.ranges.iter().enumerate() {
            let Some(r) = range_of(raw) else { continue };
            let a = msg.angle_min as f64 + j as f64 * msg.angle_increment as f64;
            // The point in the source frame, then the base frame, then the target frame.
            let (px, py) = (r * a.cos(), r * a.sin());
            let bx = m.x + c * px - s * py;
            let by = m.y + s * px + c * py;
            let (dx, dy) = (bx - t.mount_x, by - t.mount_y);
            let range = dx.hypot(dy);
            let theta = dy.atan2(dx);
            let k = ((theta - t.angle_min) / t_inc).round();
            if !(k >= 0.0 && k < t.beams as f64) {
                continue;
            }
            let out = &mut scan.ranges[k as usize];
            let r = range.clamp(t_min, t_max) as f32;
            if r < *out {
                *out = r;
            }
        }
    }
}

/// The message a simulator publishes for `scan` (no-return beams as `+inf`, as Gazebo's
/// LiDAR plug-in does).
pub fn scan_msg(scan: &Scan, beams_max_angle: f64, header: Header, rate_hz: f64) -> LaserScan {
    let rmax = scan.range_max as f32;
    LaserScan {
        header,
        angle_min: scan.angle_min as f32,
        angle_max: beams_max_angle as f32,
        angle_increment: scan.angle_increment as f32,
        time_increment: 0.0,
        scan_time: (1.0 / rate_hz) as f32,
        range_min: scan.range_min as f32,
        range_max: rmax,
        ranges: scan
            .ranges
            .iter()
            .map(|&r| if r >= rmax { f32::INFINITY } else { r })
            .collect(),
        intensities: Vec::new(),
    }
}

/// A `nav_msgs/Odometry` of a robot at `odom` (pose in `header`'s frame, twist in
/// `child_frame_id`).
pub fn odom_msg(odom: &Odometry, header: Header, child_frame_id: &str) -> msgs::Odometry {
    let mut m = msgs::Odometry {
        header,
        child_frame_id: child_frame_id.into(),
        ..Default::default()
    };
    m.pose.pose = pose_msg(&odom.pose);
    m.twist.twist = twist_msg(odom.twist);
    m
}

/// The planar part of a `nav_msgs/Odometry`, or why it is unusable.
pub fn odom_from_msg(m: &msgs::Odometry) -> Result<Odometry, RosError> {
    let p = &m.pose.pose;
    let o = p.orientation;
    let norm = (o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt();
    if !(norm.is_finite() && norm > 1e-6) {
        return Err(RosError::Message(format!(
            "odometry orientation is not a rotation ({o:?})"
        )));
    }
    let pose = Pose2::new(p.position.x, p.position.y, o.yaw());
    let t = &m.twist.twist;
    let twist = Twist {
        v: t.linear.x,
        omega: t.angular.z,
    };
    if !pose.is_finite() || !twist.is_finite() {
        return Err(RosError::Message(format!(
            "odometry has non-finite values (pose {pose:?}, twist {twist:?})"
        )));
    }
    Ok(Odometry { pose, twist })
}

/// A `geometry_msgs/Pose` on the ground plane.
pub fn pose_msg(p: &Pose2) -> msgs::Pose {
    msgs::Pose {
        position: msgs::Point {
            x: p.x,
            y: p.y,
            z: 0.0,
        },
        orientation: msgs::Quaternion::from_yaw(p.yaw),
    }
}

/// A `geometry_msgs/Twist` of a unicycle command.
pub fn twist_msg(t: Twist) -> msgs::Twist {
    msgs::Twist {
        linear: msgs::Vector3 {
            x: t.v,
            ..Default::default()
        },
        angular: msgs::Vector3 {
            z: t.omega,
            ..Default::default()
        },
    }
}

/// The unicycle part of a `geometry_msgs/Twist` (non-finite values become a stop).
pub fn twist_from_msg(m: &msgs::Twist) -> Twist {
    let t = Twist {
        v: m.linear.x,
        omega: m.angular.z,
    };
    if t.is_finite() { t } else { Twist::ZERO }
}

/// A `nav_msgs/Path` through `points`.
pub fn path_msg(points: &[Vec2], header: Header) -> msgs::Path {
    msgs::Path {
        poses: points
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let next = points.get(k + 1).copied().unwrap_or(*p);
                let yaw = if next == *p && k > 0 {
                    (*p - points[k - 1]).angle()
                } else {
                    (next - *p).angle()
                };
                msgs::PoseStamped {
                    header: header.clone(),
                    pose: pose_msg(&Pose2::new(p.x, p.y, yaw)),
                }
            })
            .collect(),
        header,
    }
}

/// The points of a `nav_msgs/Path` (non-finite ones dropped).
pub fn path_from_msg(m: &msgs::Path) -> Vec<Vec2> {
    m.poses
        .iter()
        .map(|p| Vec2::new(p.pose.position.x, p.pose.position.y))
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect()
}

/// A header stamped `t` seconds after `epoch`.
pub fn header(epoch: Time, t: f64, frame_id: &str) -> Header {
    Header {
        seq: 0,
        stamp: Time::from_nanos(epoch.to_nanos() + (t.max(0.0) * 1e9).round() as u64),
        frame_id: frame_id.into(),
    }
}
