//! Following a global path: where the robot is along it, and the local goal ahead.

use lflh_core::Vec2;

/// Index of the path segment closest to `p` and the arc length at the closest point.
pub fn project(path: &[Vec2], p: Vec2) -> (usize, f64) {
    let mut best = (0usize, 0.0f64, f64::INFINITY);
    let mut s = 0.0;
    for i in 0..path.len().saturating_sub(1) {
        let (a, b) = (path[i], path[i + 1]);
        let d = b - a;
        let l2 = d.norm_sq();
        let t = if l2 > 0.0 {
            ((p - a).dot(d) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let dist = (a + d * t).dist(p);
        if dist < best.2 {
            best = (i, s + t * l2.sqrt(), dist);
        }
        s += l2.sqrt();
    }
    (best.0, best.1)
}

/// The point at arc length `s` along the path (clamped to its ends).
pub fn point_at(path: &[Vec2], s: f64) -> Vec2 {
    let Some(&first) = path.first() else {
        return Vec2::ZERO;
    };
    if s <= 0.0 {
        return first;
    }
    let mut acc = 0.0;
    for w in path.windows(2) {
        let l = w[0].dist(w[1]);
        if acc + l >= s {
            let t = if l > 0.0 { (s - acc) / l } else { 0.0 };
            return w[0] + (w[1] - w[0]) * t;
        }
        acc += l;
    }
    *path.last().expect("non-empty")
}

/// The local goal: the point `lookahead` metres along the path beyond the robot's closest
/// point on it. An empty path yields `fallback` (usually the final goal).
pub fn local_goal(path: &[Vec2], robot: Vec2, lookahead: f64, fallback: Vec2) -> Vec2 {
    match path.len() {
        0 => fallback,
        1 => path[0],
        _ => {
            let (_, s) = project(path, robot);
            point_at(path, s + lookahead)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookahead_on_a_polyline() {
        let path = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 3.0),
        ];
        let g = local_goal(&path, Vec2::new(1.0, 0.5), 2.5, Vec2::ZERO);
        // Closest point (1, 0) at s = 1; s = 3.5 lies 1.5 m up the second leg.
        assert!((g - Vec2::new(2.0, 1.5)).norm() < 1e-12);
        assert_eq!(
            local_goal(&path, Vec2::new(2.0, 2.9), 2.5, Vec2::ZERO),
            Vec2::new(2.0, 3.0)
        );
        assert_eq!(
            local_goal(&[], Vec2::ZERO, 1.0, Vec2::new(5.0, 5.0)),
            Vec2::new(5.0, 5.0)
        );
    }
}
