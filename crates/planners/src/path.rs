//! Following a global path: where the robot is along it, and the local goal ahead.

use lflh_core::Vec2;

/// Index of the path segment closest to `p` and the arc length at the closest point.
pub fn project(path: &[Vec2], p: Vec2) -> (usize, f64) {
    let mut best = (0usize, 0.0f64, f64::INFINITY);
    // The squared distance a segment must be within to be worth its exact distance
    // (`hypot`, the costly part): a segment beyond it cannot beat `best` (`hypot` and the
    // square are both within a few ulps of the truth, far inside the 1e-9 margin), so the
    // choice, and every bit of the result, is that of comparing every segment's `hypot`.
    let mut within = f64::INFINITY;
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
        let e = (a + d * t) - p;
        if e.norm_sq() <= within {
            let dist = e.norm();
            if dist < best.2 {
                best = (i, s + t * l2.sqrt(), dist);
                within = (dist * (1.0 + 1e-9)).powi(2);
            }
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

/// A path's cumulative segment lengths, summed in [`point_at`]'s order: with them,
/// [`PathLengths::point_at`] finds a point by bisection instead of a walk from the start,
/// with every bit of [`point_at`]'s answer (for a controller that asks many times of one
/// path).
#[derive(Debug, Clone)]
pub struct PathLengths {
    /// `cum[k]`: the length of the first `k` segments.
    cum: Vec<f64>,
}

impl PathLengths {
    /// The table of `path` (one pass).
    pub fn new(path: &[Vec2]) -> Self {
        let mut cum = Vec::with_capacity(path.len());
        let mut acc = 0.0;
        cum.push(acc);
        for w in path.windows(2) {
            acc += w[0].dist(w[1]);
            cum.push(acc);
        }
        PathLengths { cum }
    }

    /// [`point_at`]`(path, s)` for the (finite) `path` this table was made from.
    pub fn point_at(&self, path: &[Vec2], s: f64) -> Vec2 {
        debug_assert!(path.is_empty() || self.cum.len() == path.len());
        let Some(&first) = path.first() else {
            return Vec2::ZERO;
        };
        if s <= 0.0 {
            return first;
        }
        // The walk stops at the first segment k with cum[k] + l_k = cum[k + 1] ≥ s; the
        // sums are the walk's own (same order), and they never decrease.
        // A NaN `s` runs off the end, as the walk does.
        let k = self.cum[1..].partition_point(|&c| c < s || s.is_nan());
        if k + 1 >= path.len() {
            return *path.last().expect("non-empty");
        }
        let (a, b) = (path[k], path[k + 1]);
        let l = a.dist(b);
        let t = if l > 0.0 { (s - self.cum[k]) / l } else { 0.0 };
        a + (b - a) * t
    }

    /// [`local_goal`] with this table for `path`.
    pub fn local_goal(&self, path: &[Vec2], robot: Vec2, lookahead: f64, fallback: Vec2) -> Vec2 {
        goal_along(path, robot, lookahead, fallback, |s| self.point_at(path, s))
    }
}

/// The local goal: the point `lookahead` metres along the path beyond the robot's closest
/// point on it. An empty path yields `fallback` (usually the final goal).
pub fn local_goal(path: &[Vec2], robot: Vec2, lookahead: f64, fallback: Vec2) -> Vec2 {
    goal_along(path, robot, lookahead, fallback, |s| point_at(path, s))
}

/// The local goal with `point_at` finding the point at an arc length of `path`.
fn goal_along(
    path: &[Vec2],
    robot: Vec2,
    lookahead: f64,
    fallback: Vec2,
    point_at: impl Fn(f64) -> Vec2,
) -> Vec2 {
    match path.len() {
        0 => fallback,
        1 => path[0],
        _ => {
            let (_, s) = project(path, robot);
            point_at(s + lookahead)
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

    /// Every segment's `hypot` compared, as `project` did before it skipped the far ones:
    /// the truth the skipping must reproduce to the bit.
    fn project_exhaustive(path: &[Vec2], p: Vec2) -> (usize, f64) {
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

    /// Random polylines as the global planner makes them (short steps, a repeated point now
    /// and then) and query points near them, on their vertices (where two segments tie) and
    /// far away.
    fn random_paths(n: usize) -> Vec<(Vec<Vec2>, Vec<Vec2>)> {
        use rand::RngExt;
        let mut rng = lflh_core::rng::rng_for(7, &[]);
        (0..n)
            .map(|_| {
                let len = rng.random_range(1..400);
                let mut p = Vec2::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0));
                let mut heading: f64 = rng.random_range(-3.2..3.2);
                let path: Vec<Vec2> = (0..len)
                    .map(|_| {
                        let q = p;
                        if !rng.random_bool(0.05) {
                            heading += rng.random_range(-0.6..0.6);
                            p += Vec2::new(heading.cos(), heading.sin()) * 0.05;
                        }
                        q
                    })
                    .collect();
                let mut queries: Vec<Vec2> = (0..40)
                    .map(|_| {
                        let v = path[rng.random_range(0..path.len())];
                        v + Vec2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3))
                    })
                    .collect();
                queries.extend((0..10).map(|_| path[rng.random_range(0..path.len())]));
                queries.push(Vec2::new(40.0, -30.0));
                (path, queries)
            })
            .collect()
    }

    #[test]
    fn projection_is_the_exhaustive_one_to_the_bit() {
        let mut ties = 0;
        for (path, queries) in random_paths(300) {
            for q in queries {
                let (i, s) = project(&path, q);
                let (j, r) = project_exhaustive(&path, q);
                assert_eq!(
                    (i, s.to_bits()),
                    (j, r.to_bits()),
                    "{q:?} on {} points",
                    path.len()
                );
                // A query on a vertex is as close to both segments that meet there.
                if i + 1 < path.len() && path[i + 1] == q {
                    ties += 1;
                }
            }
        }
        assert!(ties > 100, "only {ties} queries tied two segments");
        let nan = Vec2::new(f64::NAN, 0.0);
        let path = [Vec2::ZERO, Vec2::new(1.0, 0.0)];
        assert_eq!(project(&path, nan).0, project_exhaustive(&path, nan).0);
    }

    #[test]
    fn the_length_table_finds_every_point_the_walk_finds() {
        use rand::RngExt;
        let mut rng = lflh_core::rng::rng_for(8, &[]);
        for (path, queries) in random_paths(200) {
            let table = PathLengths::new(&path);
            let total = table.cum[path.len() - 1];
            let mut arcs: Vec<f64> = (0..60)
                .map(|_| rng.random_range(-1.0..total + 1.0))
                .collect();
            // Exactly on the sums (the walk's `>=`), zero, and past the end.
            arcs.extend(table.cum.iter().copied().take(20));
            arcs.extend([0.0, -0.0, total, total * 2.0, f64::INFINITY, f64::NAN]);
            for s in arcs {
                let (a, b) = (table.point_at(&path, s), point_at(&path, s));
                assert_eq!(
                    (a.x.to_bits(), a.y.to_bits()),
                    (b.x.to_bits(), b.y.to_bits()),
                    "s = {s} on {} points",
                    path.len()
                );
            }
            for q in queries {
                let (a, b) = (
                    table.local_goal(&path, q, 2.5, Vec2::ZERO),
                    local_goal(&path, q, 2.5, Vec2::ZERO),
                );
                assert_eq!(
                    (a.x.to_bits(), a.y.to_bits()),
                    (b.x.to_bits(), b.y.to_bits())
                );
            }
        }
        assert_eq!(PathLengths::new(&[]).point_at(&[], 1.0), Vec2::ZERO);
    }
}
