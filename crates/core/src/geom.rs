//! Planar geometry: vectors, poses, twists and the few convex shapes the simulator needs.
//!
//! Everything is `f64`: the simulator integrates for 100 s at 100 Hz and the DynaBARN reference
//! positions are checked to 1e-6 m, so single precision would be a false economy here. Scans are
//! stored as `f32` elsewhere because that is where the memory goes.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// A 2D vector or point in metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vec2 {
    /// x coordinate (m).
    pub x: f64,
    /// y coordinate (m).
    pub y: f64,
}

impl Vec2 {
    /// The origin.
    pub const ZERO: Vec2 = Vec2 { x: 0.0, y: 0.0 };

    /// A vector from its coordinates.
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }

    /// The unit vector at angle `a` (rad) from the x axis.
    #[inline]
    pub fn from_angle(a: f64) -> Self {
        let (s, c) = a.sin_cos();
        Vec2 { x: c, y: s }
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }

    /// z component of the 3D cross product (positive when `o` is counter-clockwise of `self`).
    #[inline]
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }

    /// Squared Euclidean length.
    #[inline]
    pub fn norm_sq(self) -> f64 {
        self.dot(self)
    }

    /// Euclidean length.
    #[inline]
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }

    /// Angle from the x axis (rad, in (−π, π]).
    #[inline]
    pub fn angle(self) -> f64 {
        self.y.atan2(self.x)
    }

    /// This vector scaled to unit length, or `None` for a (near) zero vector.
    #[inline]
    pub fn normalized(self) -> Option<Vec2> {
        let n = self.norm();
        (n > 1e-12).then(|| self / n)
    }

    /// Rotated counter-clockwise by `a` radians.
    #[inline]
    pub fn rotated(self, a: f64) -> Vec2 {
        let (s, c) = a.sin_cos();
        Vec2::new(c * self.x - s * self.y, s * self.x + c * self.y)
    }

    /// Rotated counter-clockwise by 90°.
    #[inline]
    pub fn perp(self) -> Vec2 {
        Vec2::new(-self.y, self.x)
    }

    /// Distance to another point.
    #[inline]
    pub fn dist(self, o: Vec2) -> f64 {
        (self - o).norm()
    }

    /// True when both coordinates are finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    #[inline]
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}
impl AddAssign for Vec2 {
    #[inline]
    fn add_assign(&mut self, o: Vec2) {
        self.x += o.x;
        self.y += o.y;
    }
}
impl Sub for Vec2 {
    type Output = Vec2;
    #[inline]
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}
impl SubAssign for Vec2 {
    #[inline]
    fn sub_assign(&mut self, o: Vec2) {
        self.x -= o.x;
        self.y -= o.y;
    }
}
impl Mul<f64> for Vec2 {
    type Output = Vec2;
    #[inline]
    fn mul(self, s: f64) -> Vec2 {
        Vec2::new(self.x * s, self.y * s)
    }
}
impl Mul<Vec2> for f64 {
    type Output = Vec2;
    #[inline]
    fn mul(self, v: Vec2) -> Vec2 {
        v * self
    }
}
impl Div<f64> for Vec2 {
    type Output = Vec2;
    #[inline]
    fn div(self, s: f64) -> Vec2 {
        Vec2::new(self.x / s, self.y / s)
    }
}
impl Neg for Vec2 {
    type Output = Vec2;
    #[inline]
    fn neg(self) -> Vec2 {
        Vec2::new(-self.x, -self.y)
    }
}

/// Wraps an angle to (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r <= -PI {
        r += 2.0 * PI;
    }
    r
}

/// A planar pose: position and heading (yaw, rad, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    /// x position (m).
    pub x: f64,
    /// y position (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
}

impl Pose2 {
    /// A pose from its components.
    #[inline]
    pub const fn new(x: f64, y: f64, yaw: f64) -> Self {
        Pose2 { x, y, yaw }
    }

    /// The position part.
    #[inline]
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// The unit heading vector.
    #[inline]
    pub fn heading(&self) -> Vec2 {
        Vec2::from_angle(self.yaw)
    }

    /// Maps a point given in this pose's body frame to the world frame.
    #[inline]
    pub fn transform_point(&self, p: Vec2) -> Vec2 {
        p.rotated(self.yaw) + self.position()
    }

    /// Maps a world point into this pose's body frame.
    #[inline]
    pub fn inverse_transform_point(&self, p: Vec2) -> Vec2 {
        (p - self.position()).rotated(-self.yaw)
    }

    /// Composition `self ∘ other`: `other` expressed in this pose's frame, mapped to the world.
    #[inline]
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let p = self.transform_point(other.position());
        Pose2::new(p.x, p.y, wrap_angle(self.yaw + other.yaw))
    }

    /// `other` expressed in this pose's body frame.
    #[inline]
    pub fn relative(&self, other: &Pose2) -> Pose2 {
        let p = self.inverse_transform_point(other.position());
        Pose2::new(p.x, p.y, wrap_angle(other.yaw - self.yaw))
    }

    /// True when every component is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }
}

/// A body-frame velocity command or measurement of a unicycle: forward speed and yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Forward speed (m/s).
    pub v: f64,
    /// Yaw rate (rad/s, counter-clockwise positive).
    pub omega: f64,
}

impl Twist {
    /// Standing still.
    pub const ZERO: Twist = Twist { v: 0.0, omega: 0.0 };

    /// A twist from its components.
    #[inline]
    pub const fn new(v: f64, omega: f64) -> Self {
        Twist { v, omega }
    }

    /// True when both components are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.v.is_finite() && self.omega.is_finite()
    }
}

/// Exact unicycle motion: the pose after driving `twist` for `dt` seconds (an arc, or a line
/// when ω is zero).
#[inline]
pub fn integrate_unicycle(pose: &Pose2, twist: Twist, dt: f64) -> Pose2 {
    let dth = twist.omega * dt;
    // Below this turn the arc formula loses precision; the second-order expansion is exact to
    // within 1e-16 m for any speed a ground robot reaches.
    let (fwd, side) = if dth.abs() < 1e-6 {
        (
            twist.v * dt * (1.0 - dth * dth / 6.0),
            twist.v * dt * dth / 2.0,
        )
    } else {
        let r = twist.v / twist.omega;
        (r * dth.sin(), r * (1.0 - dth.cos()))
    };
    let d = Vec2::new(fwd, side).rotated(pose.yaw);
    Pose2::new(pose.x + d.x, pose.y + d.y, wrap_angle(pose.yaw + dth))
}

/// An axis-aligned box (also used for walls).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower-left corner.
    pub min: Vec2,
    /// Upper-right corner.
    pub max: Vec2,
}

impl Aabb {
    /// A box from two corners (in any order).
    pub fn new(a: Vec2, b: Vec2) -> Self {
        Aabb {
            min: Vec2::new(a.x.min(b.x), a.y.min(b.y)),
            max: Vec2::new(a.x.max(b.x), a.y.max(b.y)),
        }
    }

    /// A box from its centre and full size.
    pub fn from_center_size(c: Vec2, size: Vec2) -> Self {
        let h = size * 0.5;
        Aabb::new(c - h, c + h)
    }

    /// True when `p` lies inside or on the boundary.
    #[inline]
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// The four corners, counter-clockwise from the lower left.
    pub fn corners(&self) -> [Vec2; 4] {
        [
            self.min,
            Vec2::new(self.max.x, self.min.y),
            self.max,
            Vec2::new(self.min.x, self.max.y),
        ]
    }

    /// Distance from `p` to the box (0 inside).
    #[inline]
    pub fn distance_to_point(&self, p: Vec2) -> f64 {
        let dx = (self.min.x - p.x).max(0.0).max(p.x - self.max.x);
        let dy = (self.min.y - p.y).max(0.0).max(p.y - self.max.y);
        dx.hypot(dy)
    }
}

/// A line segment (a zero-thickness wall).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// First end point.
    pub a: Vec2,
    /// Second end point.
    pub b: Vec2,
}

impl Segment {
    /// A segment between two points.
    pub const fn new(a: Vec2, b: Vec2) -> Self {
        Segment { a, b }
    }

    /// The point of the segment closest to `p`.
    #[inline]
    pub fn closest_point(&self, p: Vec2) -> Vec2 {
        let d = self.b - self.a;
        let l2 = d.norm_sq();
        let t = if l2 > 0.0 {
            ((p - self.a).dot(d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.a + d * t
    }

    /// Distance from `p` to the closest point of the segment.
    #[inline]
    pub fn distance_to_point(&self, p: Vec2) -> f64 {
        self.closest_point(p).dist(p)
    }

    /// Squared distance from `p` to the closest point of the segment (no square root, for
    /// comparisons against a squared radius in hot loops).
    #[inline]
    pub fn distance_sq_to_point(&self, p: Vec2) -> f64 {
        (self.closest_point(p) - p).norm_sq()
    }
}

/// A circle (a disc obstacle).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Circle {
    /// Centre.
    pub center: Vec2,
    /// Radius (m).
    pub radius: f64,
}

impl Circle {
    /// A circle from centre and radius.
    pub const fn new(center: Vec2, radius: f64) -> Self {
        Circle { center, radius }
    }
}

/// An axis-aligned ellipse (the static LfLH obstacle shape).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ellipse {
    /// Centre.
    pub center: Vec2,
    /// Semi-axes along world x and y (m).
    pub semi_axes: Vec2,
}

impl Ellipse {
    /// An ellipse from centre and semi-axes.
    pub const fn new(center: Vec2, semi_axes: Vec2) -> Self {
        Ellipse { center, semi_axes }
    }

    /// True when `p` is inside or on the ellipse.
    #[inline]
    pub fn contains(&self, p: Vec2) -> bool {
        let d = p - self.center;
        let u = d.x / self.semi_axes.x;
        let v = d.y / self.semi_axes.y;
        u * u + v * v <= 1.0
    }
}

/// An oriented rectangle: a robot footprint placed at a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedRect {
    /// Centre pose (the rectangle's axes are the pose's body axes).
    pub pose: Pose2,
    /// Half length along the body x axis.
    pub half_x: f64,
    /// Half width along the body y axis.
    pub half_y: f64,
}

impl OrientedRect {
    /// The four corners in world coordinates, counter-clockwise.
    pub fn corners(&self) -> [Vec2; 4] {
        let (hx, hy) = (self.half_x, self.half_y);
        [
            self.pose.transform_point(Vec2::new(-hx, -hy)),
            self.pose.transform_point(Vec2::new(hx, -hy)),
            self.pose.transform_point(Vec2::new(hx, hy)),
            self.pose.transform_point(Vec2::new(-hx, hy)),
        ]
    }

    /// Signed distance from the rectangle to a point: positive outside, negative inside
    /// (minus the depth to the nearest edge).
    #[inline]
    pub fn signed_distance_to_point(&self, p: Vec2) -> f64 {
        let q = self.pose.inverse_transform_point(p);
        let dx = q.x.abs() - self.half_x;
        let dy = q.y.abs() - self.half_y;
        let outside = Vec2::new(dx.max(0.0), dy.max(0.0)).norm();
        outside + dx.max(dy).min(0.0)
    }

    /// Signed clearance to a circle: distance between the surfaces, negative when they overlap.
    #[inline]
    pub fn clearance_to_circle(&self, c: &Circle) -> f64 {
        self.signed_distance_to_point(c.center) - c.radius
    }

    /// Clearance to an axis-aligned box: the distance between the two convex sets, or 0 when
    /// they touch or overlap (overlap depth is not needed by the simulator).
    pub fn clearance_to_aabb(&self, b: &Aabb) -> f64 {
        let rc = self.corners();
        let bc = b.corners();
        if convex_overlap(&rc, &bc) {
            return 0.0;
        }
        // Two disjoint convex polygons: their distance is attained between a vertex of one and
        // an edge of the other.
        let mut best = f64::INFINITY;
        for i in 0..4 {
            let e_r = Segment::new(rc[i], rc[(i + 1) % 4]);
            let e_b = Segment::new(bc[i], bc[(i + 1) % 4]);
            for j in 0..4 {
                best = best.min(e_r.distance_to_point(bc[j]));
                best = best.min(e_b.distance_to_point(rc[j]));
            }
        }
        best
    }

    /// Clearance to a segment: 0 when they touch or cross.
    pub fn clearance_to_segment(&self, s: &Segment) -> f64 {
        let rc = self.corners();
        if convex_overlap(&rc, &[s.a, s.b]) {
            return 0.0;
        }
        let mut best = s.distance_to_point(rc[0]);
        for i in 0..4 {
            best = best.min(s.distance_to_point(rc[i]));
            let e = Segment::new(rc[i], rc[(i + 1) % 4]);
            best = best
                .min(e.distance_to_point(s.a))
                .min(e.distance_to_point(s.b));
        }
        best
    }
}

/// Separating-axis test for two convex polygons given as vertex lists (counter-clockwise or
/// not; a two-point list is a segment). True when they touch or overlap.
pub fn convex_overlap(a: &[Vec2], b: &[Vec2]) -> bool {
    fn separated_along_edges(p: &[Vec2], q: &[Vec2]) -> bool {
        let n = p.len();
        let edges = if n == 2 { 1 } else { n };
        for i in 0..edges {
            let axis = (p[(i + 1) % n] - p[i]).perp();
            let (mut pmin, mut pmax) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in p {
                let d = axis.dot(*v);
                pmin = pmin.min(d);
                pmax = pmax.max(d);
            }
            let (mut qmin, mut qmax) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in q {
                let d = axis.dot(*v);
                qmin = qmin.min(d);
                qmax = qmax.max(d);
            }
            if pmax < qmin || qmax < pmin {
                return true;
            }
        }
        false
    }
    !(separated_along_edges(a, b) || separated_along_edges(b, a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distances_match_a_dense_sampling_of_the_segment() {
        let segs = [
            Segment::new(Vec2::new(0.0, 0.0), Vec2::new(2.0, 1.0)),
            Segment::new(Vec2::new(-1.0, 3.0), Vec2::new(-1.0, 3.0)),
            Segment::new(Vec2::new(5.0, -2.0), Vec2::new(1.0, -2.5)),
        ];
        for s in segs {
            for &p in &[
                Vec2::new(0.3, 2.0),
                Vec2::new(3.0, 3.0),
                Vec2::new(-2.0, -1.0),
                Vec2::new(1.0, 0.5),
                Vec2::new(4.0, -2.2),
            ] {
                // Brute force: the nearest of 100,001 points along the segment.
                let brute = (0..=100_000)
                    .map(|k| (s.a + (s.b - s.a) * (k as f64 / 100_000.0)).dist(p))
                    .fold(f64::INFINITY, f64::min);
                let d = s.distance_to_point(p);
                assert!((d - brute).abs() < 1e-4, "{s:?} {p:?}: {d} vs {brute}");
                let d2 = s.distance_sq_to_point(p);
                assert!((d2 - d * d).abs() < 1e-12 * (1.0 + d2), "{d2} vs {}", d * d);
            }
        }
    }

    #[test]
    fn wrap_angle_range() {
        for k in -20..20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-9
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9
            );
        }
        assert_eq!(wrap_angle(-PI), PI);
    }

    #[test]
    fn pose_round_trip() {
        let p = Pose2::new(1.0, -2.0, 0.7);
        let q = Vec2::new(3.0, 4.0);
        let back = p.transform_point(p.inverse_transform_point(q));
        assert!(back.dist(q) < 1e-12);
        let o = Pose2::new(-0.5, 0.25, -2.0);
        let r = p.relative(&p.compose(&o));
        assert!((r.x - o.x).abs() < 1e-12 && (r.y - o.y).abs() < 1e-12);
        assert!(wrap_angle(r.yaw - o.yaw).abs() < 1e-12);
    }

    #[test]
    fn unicycle_matches_fine_euler() {
        // Independent truth: many tiny Euler steps converge to the exact arc.
        for &(v, w) in &[
            (1.0, 0.0),
            (0.8, 1.3),
            (-0.2, -2.0),
            (0.0, 3.0),
            (1.5, 1e-8),
        ] {
            let start = Pose2::new(0.3, -0.1, 0.4);
            let exact = integrate_unicycle(&start, Twist::new(v, w), 0.5);
            let mut p = start;
            let n = 200_000;
            let h = 0.5 / n as f64;
            for _ in 0..n {
                p.x += v * p.yaw.cos() * h;
                p.y += v * p.yaw.sin() * h;
                p.yaw += w * h;
            }
            assert!(
                (exact.x - p.x).abs() < 1e-5 && (exact.y - p.y).abs() < 1e-5,
                "{v} {w}"
            );
            assert!(wrap_angle(exact.yaw - p.yaw).abs() < 1e-9);
        }
    }

    #[test]
    fn rect_signed_distance() {
        let r = OrientedRect {
            pose: Pose2::new(0.0, 0.0, PI / 2.0),
            half_x: 1.0,
            half_y: 0.5,
        };
        // Rotated by 90°, the long axis points along world y.
        assert!((r.signed_distance_to_point(Vec2::new(0.0, 2.0)) - 1.0).abs() < 1e-12);
        assert!((r.signed_distance_to_point(Vec2::new(1.5, 0.0)) - 1.0).abs() < 1e-12);
        assert!((r.signed_distance_to_point(Vec2::ZERO) + 0.5).abs() < 1e-12);
        let corner = r.signed_distance_to_point(Vec2::new(1.5, 2.0));
        assert!((corner - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn rect_box_clearance_brute_force() {
        // Independent truth: minimum over a dense sampling of both boundaries.
        let r = OrientedRect {
            pose: Pose2::new(0.0, 0.0, 0.3),
            half_x: 0.254,
            half_y: 0.215,
        };
        let b = Aabb::new(Vec2::new(0.6, -1.0), Vec2::new(1.1, 1.0));
        let exact = r.clearance_to_aabb(&b);
        let sample = |c: [Vec2; 4]| -> Vec<Vec2> {
            let mut pts = Vec::new();
            for i in 0..4 {
                for k in 0..2000 {
                    let t = k as f64 / 2000.0;
                    pts.push(c[i] + (c[(i + 1) % 4] - c[i]) * t);
                }
            }
            pts
        };
        let pr = sample(r.corners());
        let pb = sample(b.corners());
        let mut best = f64::INFINITY;
        for p in &pr {
            for q in pb.iter().step_by(7) {
                best = best.min(p.dist(*q));
            }
        }
        assert!((exact - best).abs() < 2e-3, "{exact} vs {best}");
        let touching = Aabb::new(Vec2::new(0.2, -0.1), Vec2::new(1.0, 0.1));
        assert_eq!(r.clearance_to_aabb(&touching), 0.0);
    }
}
