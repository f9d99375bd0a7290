//! A planar LiDAR: exact analytic ray casting against circles, axis-aligned ellipses, boxes and
//! segments.
//!
//! Speed comes from culling by angular sector: each shape is first mapped to the contiguous run
//! of beams that can possibly hit it (from its bounding circle or its corners), and only those
//! beams are intersected with it. A 0.5 m disc 3 m away covers about 50 of 720 beams, so a scan
//! against 20 discs costs about a thousand ray–circle tests instead of 14,400.
//!
//! Conventions (those of a Gazebo ray sensor): a beam starts at `range_min` from the sensor;
//! it reports the first surface crossing in `[range_min, range_max]`; a beam that starts inside
//! a solid reads `range_min`; a beam that hits nothing reads `range_max`.

use crate::geom::{Aabb, Circle, Ellipse, Pose2, Segment, Vec2, wrap_angle};
use crate::setting::InvalidSetting;
use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// What the LiDAR is: beam layout, range limits, rate, noise and where it sits on the robot.
/// Defaults: the Jackal's 720-beam, 270° scanner (Hokuyo UST-10 / SICK LMS1xx in simulation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarSpec {
    /// Number of beams.
    pub beams: usize,
    /// Angle of the first beam in the sensor frame (rad).
    pub angle_min: f64,
    /// Angle of the last beam (rad); both end beams are included.
    pub angle_max: f64,
    /// Minimum range (m).
    pub range_min: f64,
    /// Maximum range (m).
    pub range_max: f64,
    /// Scan rate (Hz).
    pub rate_hz: f64,
    /// Standard deviation of the Gaussian range noise (m).
    pub noise_std: f64,
    /// Sensor position ahead of the robot's base centre (m, body x).
    pub mount_x: f64,
    /// Sensor lateral offset (m, body y).
    pub mount_y: f64,
}

impl Default for LidarSpec {
    fn default() -> Self {
        LidarSpec {
            beams: 720,
            angle_min: -135f64.to_radians(),
            angle_max: 135f64.to_radians(),
            range_min: 0.1,
            range_max: 30.0,
            rate_hz: 50.0,
            noise_std: 0.001,
            mount_x: 0.055,
            mount_y: 0.0,
        }
    }
}

/// Most beams a scan may have (a real 2D LiDAR has a few thousand; the limit bounds the work
/// and memory of every scan).
pub const MAX_BEAMS: usize = 100_000;

impl LidarSpec {
    /// Angular step between consecutive beams.
    pub fn angle_increment(&self) -> f64 {
        if self.beams > 1 {
            (self.angle_max - self.angle_min) / (self.beams - 1) as f64
        } else {
            0.0
        }
    }

    /// Angle of beam `k` in the sensor frame.
    pub fn beam_angle(&self, k: usize) -> f64 {
        self.angle_min + k as f64 * self.angle_increment()
    }

    /// Checks that the spec describes a real scanner; the message names the bad field.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if !(2..=MAX_BEAMS).contains(&self.beams) {
            return Err(format!("lidar.beams must be 2 … {MAX_BEAMS} (got {})", self.beams).into());
        }
        if !(self.angle_min.is_finite()
            && self.angle_max.is_finite()
            && self.angle_max > self.angle_min)
        {
            return Err("lidar.angle_max must be greater than lidar.angle_min".into());
        }
        if self.angle_max - self.angle_min > 2.0 * PI + 1e-9 {
            return Err("lidar field of view exceeds 360°".into());
        }
        if !(self.range_min >= 0.0 && self.range_max > self.range_min && self.range_max.is_finite())
        {
            return Err(format!(
                "lidar ranges must satisfy 0 <= range_min < range_max (got {} and {})",
                self.range_min, self.range_max
            )
            .into());
        }
        if self.rate_hz.is_nan()
            || self.rate_hz <= 0.0
            || self.noise_std.is_nan()
            || self.noise_std < 0.0
        {
            return Err("lidar.rate_hz must be positive and lidar.noise_std non-negative".into());
        }
        Ok(())
    }

    /// The sensor's world pose when the robot's base is at `robot`.
    pub fn sensor_pose(&self, robot: &Pose2) -> Pose2 {
        let p = robot.transform_point(Vec2::new(self.mount_x, self.mount_y));
        Pose2::new(p.x, p.y, robot.yaw)
    }
}

/// Everything a beam can hit, in world coordinates.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Discs.
    pub circles: Vec<Circle>,
    /// Axis-aligned ellipses.
    pub ellipses: Vec<Ellipse>,
    /// Axis-aligned solid boxes.
    pub boxes: Vec<Aabb>,
    /// Zero-thickness walls.
    pub segments: Vec<Segment>,
}

impl Scene {
    /// Removes every shape, keeping the allocations.
    pub fn clear(&mut self) {
        self.circles.clear();
        self.ellipses.clear();
        self.boxes.clear();
        self.segments.clear();
    }
}

/// One scan as a robot receives it (the fields of a ROS `sensor_msgs/LaserScan`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// Time the scan was taken (s).
    pub stamp: f64,
    /// Angle of the first beam (rad).
    pub angle_min: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Minimum valid range (m).
    pub range_min: f64,
    /// Maximum range (m).
    pub range_max: f64,
    /// Where the sensor sits in the robot's base frame (what TF would tell a ROS node).
    pub mount: Pose2,
    /// Ranges (m), one per beam, first beam first (counter-clockwise).
    pub ranges: Vec<f32>,
}

impl Scan {
    /// An empty scan laid out as `spec`, every beam at max range.
    pub fn empty(spec: &LidarSpec) -> Self {
        Scan {
            stamp: 0.0,
            angle_min: spec.angle_min,
            angle_increment: spec.angle_increment(),
            range_min: spec.range_min,
            range_max: spec.range_max,
            mount: Pose2::new(spec.mount_x, spec.mount_y, 0.0),
            ranges: vec![spec.range_max as f32; spec.beams],
        }
    }

    /// Angle of beam `k`.
    pub fn angle(&self, k: usize) -> f64 {
        self.angle_min + k as f64 * self.angle_increment
    }

    /// The sensor's world pose when the robot's base is at `base`.
    pub fn sensor_pose(&self, base: &Pose2) -> Pose2 {
        base.compose(&self.mount)
    }

    /// True when beam `k` returned a hit (a reading inside [range_min, range_max), finite).
    pub fn is_hit(&self, k: usize) -> bool {
        let r = self.ranges[k] as f64;
        r.is_finite() && r >= self.range_min && r < self.range_max
    }
}

/// Storage type of a range buffer (`f32` for scans, `f64` for checks).
pub trait RangeValue: Copy + Send + Sync + 'static {
    /// Converts from the internal `f64`.
    fn from_f64(v: f64) -> Self;
    /// Converts to `f64`.
    fn to_f64(self) -> f64;
}
impl RangeValue for f32 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}
impl RangeValue for f64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}

/// A LiDAR ready to cast: the spec plus precomputed beam directions.
#[derive(Debug, Clone)]
pub struct Lidar {
    spec: LidarSpec,
    /// Beam unit vectors in the sensor frame (cos, sin).
    dirs: Vec<(f64, f64)>,
    inc: f64,
}

impl Lidar {
    /// Precomputes the beam table. Panics on an invalid spec; call [`LidarSpec::validate`] on
    /// user input first.
    pub fn new(spec: LidarSpec) -> Self {
        if let Err(e) = spec.validate() {
            panic!("invalid lidar spec: {e}");
        }
        let inc = spec.angle_increment();
        let dirs = (0..spec.beams)
            .map(|k| {
                let (s, c) = spec.beam_angle(k).sin_cos();
                (c, s)
            })
            .collect();
        Lidar { spec, dirs, inc }
    }

    /// The spec this LiDAR was built from.
    pub fn spec(&self) -> &LidarSpec {
        &self.spec
    }

    /// Casts every beam from the sensor at `sensor` (a world pose, see
    /// [`LidarSpec::sensor_pose`]) into `scene`, without noise. `out` must hold one value
    /// per beam.
    pub fn cast<R: RangeValue>(&self, sensor: &Pose2, scene: &Scene, out: &mut [R]) {
        assert_eq!(
            out.len(),
            self.spec.beams,
            "range buffer has the wrong number of beams"
        );
        // Misses are marked +∞ while casting and turned into range_max at the end.
        out.fill(R::from_f64(f64::INFINITY));
        let o = sensor.position();
        let rmin = self.spec.range_min;
        let rmax = self.spec.range_max;
        let (sy, cy) = sensor.yaw.sin_cos();

        for c in &scene.circles {
            let d = c.center - o;
            // Centre in the sensor frame.
            let cx = cy * d.x + sy * d.y;
            let cyy = -sy * d.x + cy * d.y;
            let d2 = cx * cx + cyy * cyy;
            let r = c.radius;
            let dist = d2.sqrt();
            if dist - r > rmax || r <= 0.0 {
                continue;
            }
            let cc = d2 - r * r;
            if dist <= r + rmin {
                // The sensor is inside or right next to the disc: some beams may start inside.
                for (&(ux, uy), slot) in self.dirs.iter().zip(out.iter_mut()) {
                    let b = ux * cx + uy * cyy;
                    let disc = b * b - cc;
                    if disc < 0.0 {
                        continue;
                    }
                    let s = disc.sqrt();
                    min_into(slot, resolve_hit(b - s, b + s, rmin));
                }
                continue;
            }
            // Outside: both roots are positive and the first exceeds range_min, so the sector
            // loop needs no branches (a miss gives NaN, which `min` ignores).
            let half = (r / dist).asin();
            let phi = cyy.atan2(cx);
            self.for_sector(phi - half, phi + half, |lo, hi| {
                for (&(ux, uy), slot) in self.dirs[lo..hi].iter().zip(out[lo..hi].iter_mut()) {
                    let b = ux * cx + uy * cyy;
                    let t = b - (b * b - cc).sqrt();
                    *slot = R::from_f64(slot.to_f64().min(t));
                }
            });
        }

        for e in &scene.ellipses {
            let (a, b) = (e.semi_axes.x, e.semi_axes.y);
            if !(a > 0.0 && b > 0.0) {
                continue;
            }
            let d = e.center - o;
            let dist = d.norm();
            let bound = a.max(b);
            if dist - bound > rmax {
                continue;
            }
            // Ray o + t·w in the frame where the ellipse is the unit circle.
            let ox = -d.x / a;
            let oy = -d.y / b;
            let cterm = ox * ox + oy * oy - 1.0;
            let mut test = |k: usize| {
                let (ux, uy) = self.dirs[k];
                let wx = (cy * ux - sy * uy) / a;
                let wy = (sy * ux + cy * uy) / b;
                let qa = wx * wx + wy * wy;
                let qb = ox * wx + oy * wy;
                let disc = qb * qb - qa * cterm;
                if disc < 0.0 {
                    return;
                }
                let s = disc.sqrt();
                let hit = resolve_hit((-qb - s) / qa, (-qb + s) / qa, rmin);
                min_into(&mut out[k], hit);
            };
            if dist <= bound + rmin {
                (0..self.dirs.len()).for_each(&mut test);
            } else {
                let half = (bound / dist).asin();
                let phi = d.y.atan2(d.x) - sensor.yaw;
                self.for_sector(phi - half, phi + half, |lo, hi| {
                    (lo..hi).for_each(&mut test)
                });
            }
        }

        for bx in &scene.boxes {
            if bx.distance_to_point(o) > rmax {
                continue;
            }
            let mut test = |k: usize| {
                let (ux, uy) = self.dirs[k];
                let wx = cy * ux - sy * uy;
                let wy = sy * ux + cy * uy;
                let (ix, iy) = (1.0 / wx, 1.0 / wy);
                let tx1 = (bx.min.x - o.x) * ix;
                let tx2 = (bx.max.x - o.x) * ix;
                let ty1 = (bx.min.y - o.y) * iy;
                let ty2 = (bx.max.y - o.y) * iy;
                let t_enter = tx1.min(tx2).max(ty1.min(ty2));
                let t_exit = tx1.max(tx2).min(ty1.max(ty2));
                if t_exit >= t_enter {
                    min_into(&mut out[k], resolve_hit(t_enter, t_exit, rmin));
                }
            };
            // Within range_min of the box some beams may start inside it; test them all.
            if bx.distance_to_point(o) <= rmin {
                (0..self.dirs.len()).for_each(&mut test);
            } else {
                let (lo, hi) = angular_extent(o, &bx.corners(), sensor.yaw);
                self.for_sector(lo, hi, |a, b| (a..b).for_each(&mut test));
            }
        }

        for sg in &scene.segments {
            if sg.distance_to_point(o) > rmax {
                continue;
            }
            let e = sg.b - sg.a;
            let ao = sg.a - o;
            let mut test = |k: usize| {
                let (ux, uy) = self.dirs[k];
                let w = Vec2::new(cy * ux - sy * uy, sy * ux + cy * uy);
                let denom = w.cross(e);
                if denom == 0.0 {
                    return;
                }
                let t = ao.cross(e) / denom;
                let s = ao.cross(w) / denom;
                if t >= rmin && (0.0..=1.0).contains(&s) {
                    min_into(&mut out[k], t);
                }
            };
            if sg.distance_to_point(o) <= 1e-9 {
                // The sensor sits on the wall itself: any direction may graze it.
                (0..self.dirs.len()).for_each(&mut test);
            } else {
                let (lo, hi) = angular_extent(o, &[sg.a, sg.b], sensor.yaw);
                self.for_sector(lo, hi, |a, b| (a..b).for_each(&mut test));
            }
        }

        for v in out.iter_mut() {
            let x = v.to_f64();
            // NaN cannot reach here (min ignores it), but +∞ and overlong hits can.
            if x > rmax {
                *v = R::from_f64(rmax);
            }
        }
    }

    /// Reference implementation without culling: every beam against every shape, with the
    /// same intersection rules. Used by tests and benchmarks to measure what culling buys.
    pub fn cast_unculled<R: RangeValue>(&self, sensor: &Pose2, scene: &Scene, out: &mut [R]) {
        assert_eq!(
            out.len(),
            self.spec.beams,
            "range buffer has the wrong number of beams"
        );
        let mut tmp = vec![0f64; self.spec.beams];
        self.cast_all_beams(sensor, scene, &mut tmp);
        let rmax = self.spec.range_max;
        for (v, t) in out.iter_mut().zip(&tmp) {
            *v = R::from_f64(t.min(rmax));
        }
    }

    /// Every beam against every shape, +∞ for a miss. Helper of [`Lidar::cast_unculled`].
    fn cast_all_beams(&self, sensor: &Pose2, scene: &Scene, out: &mut [f64]) {
        let o = sensor.position();
        let rmin = self.spec.range_min;
        let (sy, cy) = sensor.yaw.sin_cos();
        for (k, v) in out.iter_mut().enumerate() {
            let (ux, uy) = self.dirs[k];
            let w = Vec2::new(cy * ux - sy * uy, sy * ux + cy * uy);
            let mut best = f64::INFINITY;
            for c in &scene.circles {
                let d = o - c.center;
                let b = d.dot(w);
                let disc = b * b - (d.norm_sq() - c.radius * c.radius);
                if disc >= 0.0 {
                    let s = disc.sqrt();
                    best = best.min(resolve_hit(-b - s, -b + s, rmin));
                }
            }
            for e in &scene.ellipses {
                let (a, b) = (e.semi_axes.x, e.semi_axes.y);
                let (ox, oy) = ((o.x - e.center.x) / a, (o.y - e.center.y) / b);
                let (wx, wy) = (w.x / a, w.y / b);
                let qa = wx * wx + wy * wy;
                let qb = ox * wx + oy * wy;
                let disc = qb * qb - qa * (ox * ox + oy * oy - 1.0);
                if disc >= 0.0 {
                    let s = disc.sqrt();
                    best = best.min(resolve_hit((-qb - s) / qa, (-qb + s) / qa, rmin));
                }
            }
            for bx in &scene.boxes {
                let tx1 = (bx.min.x - o.x) / w.x;
                let tx2 = (bx.max.x - o.x) / w.x;
                let ty1 = (bx.min.y - o.y) / w.y;
                let ty2 = (bx.max.y - o.y) / w.y;
                let t0 = tx1.min(tx2).max(ty1.min(ty2));
                let t1 = tx1.max(tx2).min(ty1.max(ty2));
                if t1 >= t0 {
                    best = best.min(resolve_hit(t0, t1, rmin));
                }
            }
            for sg in &scene.segments {
                let e = sg.b - sg.a;
                let ao = sg.a - o;
                let denom = w.cross(e);
                if denom != 0.0 {
                    let t = ao.cross(e) / denom;
                    let s = ao.cross(w) / denom;
                    if t >= rmin && (0.0..=1.0).contains(&s) {
                        best = best.min(t);
                    }
                }
            }
            *v = best;
        }
    }

    /// Calls `f(lo, hi)` with the half-open beam index ranges whose angles fall in
    /// `[a0, a1]` (sensor frame, any real numbers with a1 − a0 < 2π). One beam of margin is
    /// added on each side so that rounding never drops a beam that grazes the shape.
    #[inline]
    fn for_sector(&self, a0: f64, a1: f64, mut f: impl FnMut(usize, usize)) {
        let n = self.dirs.len() as i64;
        let amin = self.spec.angle_min;
        // Try the interval and its two 2π shifts so that fans and sectors crossing ±π work.
        for shift in [0.0, 2.0 * PI, -2.0 * PI] {
            let lo = ((a0 + shift - amin) / self.inc).floor() as i64;
            let hi = ((a1 + shift - amin) / self.inc).ceil() as i64 + 1;
            let lo = lo.max(0);
            let hi = hi.min(n);
            if lo < hi {
                f(lo as usize, hi as usize);
            }
        }
    }

    /// Adds Gaussian range noise to a scan (only to beams that returned a hit), clamped to
    /// `[range_min, range_max]`.
    pub fn add_noise<R: RangeValue>(&self, ranges: &mut [R], rng: &mut impl Rng) {
        if self.spec.noise_std <= 0.0 {
            return;
        }
        let normal = Normal::new(0.0, self.spec.noise_std).expect("validated noise std");
        let (rmin, rmax) = (self.spec.range_min, self.spec.range_max);
        for v in ranges {
            let x = v.to_f64();
            if x < rmax {
                *v = R::from_f64((x + normal.sample(rng)).clamp(rmin, rmax));
            }
        }
    }
}

/// The hit distance of a beam that enters a convex solid at `t_in` and leaves it at `t_out`:
/// the entry point if it lies beyond `range_min`, `range_min` if the beam starts inside, and
/// +∞ if the solid is wholly behind the beam's start.
#[inline(always)]
fn resolve_hit(t_in: f64, t_out: f64, rmin: f64) -> f64 {
    if t_in >= rmin {
        t_in
    } else if t_out >= rmin {
        rmin
    } else {
        f64::INFINITY
    }
}

#[inline(always)]
fn min_into<R: RangeValue>(slot: &mut R, t: f64) {
    if t < slot.to_f64() {
        *slot = R::from_f64(t);
    }
}

/// The angular interval (sensor frame, relative to `yaw`) spanned by a convex point set seen
/// from `o`, which must lie outside it. Returns (lo, hi) with hi − lo < π.
fn angular_extent(o: Vec2, pts: &[Vec2], yaw: f64) -> (f64, f64) {
    let centre = pts.iter().fold(Vec2::ZERO, |a, p| a + *p) / pts.len() as f64;
    let phi = (centre - o).angle();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        let a = wrap_angle((*p - o).angle() - phi);
        lo = lo.min(a);
        hi = hi.max(a);
    }
    (phi - yaw + lo, phi - yaw + hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lidar() -> Lidar {
        Lidar::new(LidarSpec {
            noise_std: 0.0,
            ..LidarSpec::default()
        })
    }

    #[test]
    fn beam_layout_includes_both_ends() {
        let s = LidarSpec::default();
        assert!((s.beam_angle(0) + 135f64.to_radians()).abs() < 1e-12);
        assert!((s.beam_angle(719) - 135f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn circle_straight_ahead() {
        let l = lidar();
        let scene = Scene {
            circles: vec![Circle::new(Vec2::new(3.0, 0.0), 0.5)],
            ..Default::default()
        };
        let mut out = vec![0f64; 720];
        // Beams 359 and 360 straddle 0°, at ±0.1877°.
        l.cast(&Pose2::default(), &scene, &mut out);
        let a = l.spec().beam_angle(360);
        let expected = 3.0 * a.cos() - (0.25 - (3.0 * a.sin()).powi(2)).sqrt();
        assert!((out[360] - expected).abs() < 1e-12);
        assert_eq!(out[0], 30.0);
    }

    #[test]
    fn inside_a_disc_reads_range_min() {
        let l = lidar();
        let scene = Scene {
            circles: vec![Circle::new(Vec2::new(0.0, 0.0), 1.0)],
            ..Default::default()
        };
        let mut out = vec![0f64; 720];
        l.cast(&Pose2::default(), &scene, &mut out);
        assert!(out.iter().all(|&r| r == 0.1));
    }

    #[test]
    fn rotation_of_sensor_rotates_scan() {
        let l = lidar();
        let scene = Scene {
            circles: vec![Circle::new(Vec2::new(2.0, 1.0), 0.4)],
            boxes: vec![Aabb::new(Vec2::new(-3.0, -3.0), Vec2::new(3.0, -2.5))],
            ..Default::default()
        };
        let mut a = vec![0f64; 720];
        l.cast(&Pose2::new(0.0, 0.0, 0.0), &scene, &mut a);
        // The scan of the disc and the box together is, beam by beam, the nearer of the two
        // alone, and the box is seen (the beams towards −y).
        let alone = |s: Scene| {
            let mut r = vec![0f64; 720];
            l.cast(&Pose2::default(), &s, &mut r);
            r
        };
        let disc = alone(Scene {
            circles: scene.circles.clone(),
            ..Default::default()
        });
        let wall = alone(Scene {
            boxes: scene.boxes.clone(),
            ..Default::default()
        });
        for k in 0..720 {
            assert_eq!(a[k], disc[k].min(wall[k]), "beam {k}");
        }
        let max = l.spec.range_max;
        assert!(wall.iter().filter(|&&r| r < max).count() > 100);
        assert!(a.iter().zip(&disc).any(|(x, d)| x < d));
        // Rotating the world and the sensor together changes nothing.
        let rot = 0.9;
        let rc = |p: Vec2| p.rotated(rot);
        let scene2 = Scene {
            circles: vec![Circle::new(rc(Vec2::new(2.0, 1.0)), 0.4)],
            ..Default::default()
        };
        let mut b = vec![0f64; 720];
        l.cast(&Pose2::new(0.0, 0.0, rot), &scene2, &mut b);
        let mut a_circle_only = vec![0f64; 720];
        let scene1 = Scene {
            circles: scene.circles.clone(),
            ..Default::default()
        };
        l.cast(&Pose2::default(), &scene1, &mut a_circle_only);
        for k in 0..720 {
            assert!((a_circle_only[k] - b[k]).abs() < 1e-9, "beam {k}");
        }
    }

    /// Brute-force truth: march along the beam in small steps testing point membership, then
    /// bisect the first crossing. Independent of every formula in the caster.
    fn march(o: Vec2, w: Vec2, scene: &Scene, rmin: f64, rmax: f64) -> (f64, bool) {
        let inside = |p: Vec2| {
            scene.circles.iter().any(|c| p.dist(c.center) <= c.radius)
                || scene.ellipses.iter().any(|e| e.contains(p))
                || scene.boxes.iter().any(|b| b.contains(p))
        };
        // Signed side of every segment, for crossings of zero-thickness walls.
        let crossed = |p: Vec2, q: Vec2| {
            scene.segments.iter().any(|s| {
                let e = s.b - s.a;
                let sp = e.cross(p - s.a);
                let sq = e.cross(q - s.a);
                if sp * sq > 0.0 {
                    return false;
                }
                // The crossing point of the line must lie within the segment.
                let f = if sp == sq { 0.0 } else { sp / (sp - sq) };
                let x = p + (q - p) * f;
                let along = (x - s.a).dot(e) / e.norm_sq();
                (-1e-12..=1.0 + 1e-12).contains(&along)
            })
        };
        let start = o + w * rmin;
        if inside(start) {
            return (rmin, false);
        }
        let step = 1e-3;
        let mut t = rmin;
        while t < rmax {
            let t2 = (t + step).min(rmax);
            let p = o + w * t;
            let q = o + w * t2;
            if inside(q) || crossed(p, q) {
                let (mut lo, mut hi) = (t, t2);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    let m = o + w * mid;
                    if inside(m) || crossed(p, m) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                return (hi, true);
            }
            t = t2;
        }
        (rmax, false)
    }

    /// Length of the chord a beam cuts through the nearest shape it hits: below the march
    /// step the march may legitimately step over it (a grazing beam).
    fn grazing(o: Vec2, w: Vec2, scene: &Scene, hit: f64) -> bool {
        let probe = |t: f64| {
            let p = o + w * t;
            scene.circles.iter().any(|c| p.dist(c.center) <= c.radius)
                || scene.ellipses.iter().any(|e| e.contains(p))
                || scene.boxes.iter().any(|b| b.contains(p))
        };
        // A hit whose interior extends less than 2 mm along the beam is a graze.
        !(probe(hit + 2e-3) && probe(hit + 1e-3))
    }

    fn arb_scene() -> impl Strategy<Value = Scene> {
        let v = || (-8.0f64..8.0, -8.0f64..8.0);
        (
            prop::collection::vec((v(), 0.05f64..1.5), 0..8),
            prop::collection::vec((v(), 0.05f64..1.5, 0.05f64..1.5), 0..4),
            prop::collection::vec((v(), 0.05f64..3.0, 0.05f64..3.0), 0..3),
            prop::collection::vec((v(), v()), 0..3),
        )
            .prop_map(|(cs, es, bs, ss)| Scene {
                circles: cs
                    .into_iter()
                    .map(|((x, y), r)| Circle::new(Vec2::new(x, y), r))
                    .collect(),
                ellipses: es
                    .into_iter()
                    .map(|((x, y), a, b)| Ellipse::new(Vec2::new(x, y), Vec2::new(a, b)))
                    .collect(),
                boxes: bs
                    .into_iter()
                    .map(|((x, y), w, h)| Aabb::from_center_size(Vec2::new(x, y), Vec2::new(w, h)))
                    .collect(),
                segments: ss
                    .into_iter()
                    .map(|((ax, ay), (bx, by))| Segment::new(Vec2::new(ax, ay), Vec2::new(bx, by)))
                    .collect(),
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 96, .. ProptestConfig::default() })]

        /// Culling never changes a range: the culled caster equals the every-beam caster.
        #[test]
        fn culled_equals_unculled(scene in arb_scene(), x in -6.0f64..6.0, y in -6.0f64..6.0, yaw in -4.0f64..4.0) {
            let l = Lidar::new(LidarSpec { range_max: 12.0, noise_std: 0.0, ..LidarSpec::default() });
            let pose = Pose2::new(x, y, yaw);
            let mut a = vec![0f64; 720];
            let mut b = vec![0f64; 720];
            l.cast(&pose, &scene, &mut a);
            l.cast_unculled(&pose, &scene, &mut b);
            for k in 0..720 {
                let bk = b[k].min(12.0);
                prop_assert!((a[k] - bk).abs() < 1e-9, "beam {}: culled {} unculled {}", k, a[k], bk);
            }
        }

        /// The analytic ranges agree with a brute-force ray march on random scenes.
        #[test]
        fn matches_ray_march(scene in arb_scene(), x in -6.0f64..6.0, y in -6.0f64..6.0, yaw in -4.0f64..4.0) {
            let spec = LidarSpec { beams: 73, range_max: 12.0, noise_std: 0.0, ..LidarSpec::default() };
            let l = Lidar::new(spec.clone());
            let pose = Pose2::new(x, y, yaw);
            let mut a = vec![0f64; spec.beams];
            l.cast(&pose, &scene, &mut a);
            let o = pose.position();
            for (k, &ak) in a.iter().enumerate() {
                let w = Vec2::from_angle(yaw + spec.beam_angle(k));
                let (m, _) = march(o, w, &scene, spec.range_min, spec.range_max);
                if (ak - m).abs() > 1e-6 {
                    // The only admissible disagreement: the march stepped over a grazing chord.
                    prop_assert!(m > ak && grazing(o, w, &scene, ak),
                        "beam {}: analytic {} march {}", k, ak, m);
                }
            }
        }
    }

    #[test]
    fn fan_crossing_pi_is_culled_correctly() {
        // A 360° scanner whose seam (±π) points at an obstacle.
        let spec = LidarSpec {
            beams: 360,
            angle_min: -PI,
            angle_max: PI - 2.0 * PI / 360.0,
            range_max: 10.0,
            noise_std: 0.0,
            ..LidarSpec::default()
        };
        let l = Lidar::new(spec);
        let scene = Scene {
            circles: vec![Circle::new(Vec2::new(-3.0, 0.05), 0.5)],
            ..Default::default()
        };
        let mut a = vec![0f64; 360];
        let mut b = vec![0f64; 360];
        l.cast(&Pose2::default(), &scene, &mut a);
        l.cast_unculled(&Pose2::default(), &scene, &mut b);
        assert!(a[0] < 3.0 && a[359] < 3.0);
        for k in 0..360 {
            assert!((a[k] - b[k].min(10.0)).abs() < 1e-12);
        }
    }
}
