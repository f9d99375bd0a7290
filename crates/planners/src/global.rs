//! The global path on the static map: A* on an occupancy grid (as navfn plans on the static
//! costmap), then line-of-sight shortcutting and resampling.
//!
//! Cells closer than `clearance` to a static obstacle are blocked, so the path keeps the
//! robot's inscribed radius from walls. The search is the `pathfinding` crate's A* over the
//! 8-connected grid with the octile heuristic; string pulling then removes the grid's
//! staircase, so in open space the path is the straight segment from start to goal.

use lflh_core::{Aabb, Circle, Segment, Vec2};
use serde::{Deserialize, Serialize};

/// Global planner parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GlobalPlannerConfig {
    /// Grid cell size (m).
    pub resolution: f64,
    /// Cells closer than this to a static obstacle are blocked (m).
    pub clearance: f64,
    /// Spacing of the returned path's points (m).
    pub spacing: f64,
}

impl GlobalPlannerConfig {
    /// Checks the values: a cell of 1 cm … 1 m (a finer grid over a 30 m world is millions
    /// of cells; the world's own size is bounded where worlds are read), clearance ≥ 0,
    /// path spacing of 1 mm … 10 m.
    pub fn validate(&self) -> Result<(), crate::InvalidSetting> {
        use crate::check_range as r;
        r("global_planner.resolution", self.resolution, 0.01, 1.0)?;
        r("global_planner.clearance", self.clearance, 0.0, 10.0)?;
        r("global_planner.spacing", self.spacing, 1e-3, 10.0)
    }
}

impl Default for GlobalPlannerConfig {
    fn default() -> Self {
        GlobalPlannerConfig {
            resolution: 0.05,
            clearance: 0.265,
            spacing: 0.05,
        }
    }
}

/// The static obstacles a global path must avoid.
#[derive(Debug, Clone, Default)]
pub struct StaticMap {
    /// Solid boxes.
    pub boxes: Vec<Aabb>,
    /// Thin walls.
    pub segments: Vec<Segment>,
    /// Discs that do not move.
    pub circles: Vec<Circle>,
}

impl StaticMap {
    fn distance(&self, p: Vec2) -> f64 {
        let b = self.boxes.iter().map(|b| b.distance_to_point(p));
        let s = self.segments.iter().map(|s| s.distance_to_point(p));
        let c = self
            .circles
            .iter()
            .map(|c| (p.dist(c.center) - c.radius).max(0.0));
        b.chain(s).chain(c).fold(f64::INFINITY, f64::min)
    }
}

struct Grid {
    lo: Vec2,
    res: f64,
    w: i64,
    h: i64,
    free: Vec<bool>,
}

impl Grid {
    fn cell(&self, p: Vec2) -> (i64, i64) {
        (
            ((p.x - self.lo.x) / self.res).floor() as i64,
            ((p.y - self.lo.y) / self.res).floor() as i64,
        )
    }
    fn centre(&self, c: (i64, i64)) -> Vec2 {
        self.lo + Vec2::new((c.0 as f64 + 0.5) * self.res, (c.1 as f64 + 0.5) * self.res)
    }
    fn is_free(&self, c: (i64, i64)) -> bool {
        c.0 >= 0
            && c.1 >= 0
            && c.0 < self.w
            && c.1 < self.h
            && self.free[(c.1 * self.w + c.0) as usize]
    }
    /// True when the straight segment between two cell centres stays on free cells (sampled
    /// at a quarter cell).
    fn visible(&self, a: (i64, i64), b: (i64, i64)) -> bool {
        let (pa, pb) = (self.centre(a), self.centre(b));
        let n = ((pb - pa).norm() / (0.25 * self.res)).ceil().max(1.0) as usize;
        (0..=n).all(|i| self.is_free(self.cell(pa + (pb - pa) * (i as f64 / n as f64))))
    }
}

/// The most cells a global-path grid may have (a 250 m square at the default 5 cm).
pub const MAX_GRID_CELLS: f64 = 25e6;

/// Cells of the grid over `bounds` at `resolution` (as a float: it may be huge).
pub fn grid_cells(bounds: Aabb, resolution: f64) -> f64 {
    ((bounds.max.x - bounds.min.x) / resolution).ceil()
        * ((bounds.max.y - bounds.min.y) / resolution).ceil()
}

/// Plans from `start` to `goal` inside `bounds`. Returns points every `cfg.spacing` metres
/// from `start` to `goal` (exact end points), or `None` when the goal cannot be reached.
pub fn plan(
    map: &StaticMap,
    bounds: Aabb,
    start: Vec2,
    goal: Vec2,
    cfg: &GlobalPlannerConfig,
) -> Option<Vec<Vec2>> {
    let res = cfg.resolution;
    // Callers check the size with a message first; this only keeps a bad one from
    // allocating without bound.
    let cells = grid_cells(bounds, res);
    if !(cells.is_finite() && cells <= MAX_GRID_CELLS) {
        return None;
    }
    let w = ((bounds.max.x - bounds.min.x) / res).ceil() as i64;
    let h = ((bounds.max.y - bounds.min.y) / res).ceil() as i64;
    if w <= 0 || h <= 0 {
        return None;
    }
    let mut grid = Grid {
        lo: bounds.min,
        res,
        w,
        h,
        free: vec![true; (w * h) as usize],
    };
    for cy in 0..h {
        for cx in 0..w {
            grid.free[(cy * w + cx) as usize] =
                map.distance(grid.centre((cx, cy))) >= cfg.clearance;
        }
    }
    search(grid, start, goal, cfg.spacing)
}

/// A grid of free and blocked cells to plan on ([`plan_on_grid`]): `w` × `h` cells of
/// `res` metres from `lo`, row-major (`free[y * w + x]`).
#[derive(Debug, Clone, Copy)]
pub struct FreeGrid<'a> {
    /// The lower corner of cell (0, 0).
    pub lo: Vec2,
    /// Cell size (m).
    pub res: f64,
    /// Cells along x.
    pub w: usize,
    /// Cells along y.
    pub h: usize,
    /// Whether each cell may be crossed.
    pub free: &'a [bool],
}

/// [`plan`] on a grid the caller built (a map made from LiDAR returns, say): the same search,
/// string pulling and resampling, points every `spacing` metres from `start` to `goal`, or
/// `None` when the goal cannot be reached or the grid is malformed. The start and goal cells
/// are taken as free.
pub fn plan_on_grid(
    grid: FreeGrid<'_>,
    start: Vec2,
    goal: Vec2,
    spacing: f64,
) -> Option<Vec<Vec2>> {
    if grid.w == 0
        || grid.h == 0
        || grid.free.len() != grid.w * grid.h
        || grid.res.is_nan()
        || grid.res <= 0.0
    {
        return None;
    }
    let g = Grid {
        lo: grid.lo,
        res: grid.res,
        w: grid.w as i64,
        h: grid.h as i64,
        free: grid.free.to_vec(),
    };
    search(g, start, goal, spacing)
}

/// A* from `start`'s cell to `goal`'s on `grid` (both made free), then string pulling and
/// resampling every `spacing` metres.
fn search(mut grid: Grid, start: Vec2, goal: Vec2, spacing: f64) -> Option<Vec<Vec2>> {
    let (res, w, h) = (grid.res, grid.w, grid.h);
    let (s, g) = (grid.cell(start), grid.cell(goal));
    // The robot may start or end nearer to a wall than the clearance; let it leave.
    for c in [s, g] {
        if c.0 >= 0 && c.1 >= 0 && c.0 < w && c.1 < h {
            grid.free[(c.1 * w + c.0) as usize] = true;
        } else {
            return None;
        }
    }
    // Integer costs (millimetres per move) keep A* exact without float ordering issues.
    let straight = (res * 1000.0).round() as u64;
    let diagonal = (res * 1000.0 * std::f64::consts::SQRT_2).round() as u64;
    let (cells, _) = pathfinding::directed::astar::astar(
        &s,
        |&(x, y)| {
            let mut next = Vec::with_capacity(8);
            for (dx, dy) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let c = (x + dx, y + dy);
                // No corner cutting: a diagonal move needs both side cells free.
                if grid.is_free(c)
                    && (dx == 0
                        || dy == 0
                        || (grid.is_free((x + dx, y)) && grid.is_free((x, y + dy))))
                {
                    next.push((
                        c,
                        if dx != 0 && dy != 0 {
                            diagonal
                        } else {
                            straight
                        },
                    ));
                }
            }
            next
        },
        |&(x, y)| {
            let (dx, dy) = ((x - g.0).unsigned_abs(), (y - g.1).unsigned_abs());
            let (lo, hi) = (dx.min(dy), dx.max(dy));
            lo * diagonal + (hi - lo) * straight
        },
        |&c| c == g,
    )?;
    // String pulling: keep a cell only when the next one cannot be seen from the last kept.
    let mut corners = vec![cells[0]];
    let mut i = 0;
    while i + 1 < cells.len() {
        let mut j = i + 1;
        while j + 1 < cells.len() && grid.visible(cells[i], cells[j + 1]) {
            j += 1;
        }
        corners.push(cells[j]);
        i = j;
    }
    let mut pts: Vec<Vec2> = corners.iter().map(|&c| grid.centre(c)).collect();
    pts[0] = start;
    *pts.last_mut().expect("non-empty") = goal;
    Some(resample(&pts, spacing))
}

/// Points every `spacing` metres along a polyline, both ends included.
pub fn resample(pts: &[Vec2], spacing: f64) -> Vec<Vec2> {
    let mut out = vec![pts[0]];
    for w in pts.windows(2) {
        let n = (w[1].dist(w[0]) / spacing).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * (k as f64 / n as f64)));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_space_gives_the_straight_line() {
        let bounds = Aabb::new(Vec2::new(-10.0, -10.0), Vec2::new(12.0, 10.0));
        let p = plan(
            &StaticMap::default(),
            bounds,
            Vec2::new(11.0, 0.0),
            Vec2::new(-9.0, 0.0),
            &Default::default(),
        )
        .unwrap();
        assert_eq!(p[0], Vec2::new(11.0, 0.0));
        assert_eq!(*p.last().unwrap(), Vec2::new(-9.0, 0.0));
        assert!(p.iter().all(|q| q.y.abs() < 1e-9));
        let len: f64 = p.windows(2).map(|w| w[0].dist(w[1])).sum();
        assert!((len - 20.0).abs() < 1e-9);
    }

    #[test]
    fn goes_around_a_wall_with_clearance() {
        // A wall across the direct line, with a gap at the top.
        let map = StaticMap {
            boxes: vec![Aabb::new(Vec2::new(-0.1, -5.0), Vec2::new(0.1, 2.0))],
            ..Default::default()
        };
        let bounds = Aabb::new(Vec2::new(-5.0, -5.0), Vec2::new(5.0, 5.0));
        let cfg = GlobalPlannerConfig::default();
        let p = plan(
            &map,
            bounds,
            Vec2::new(-3.0, 0.0),
            Vec2::new(3.0, 0.0),
            &cfg,
        )
        .unwrap();
        assert!(
            p.iter()
                .all(|q| map.distance(*q) >= cfg.clearance - cfg.resolution)
        );
        assert!(p.iter().any(|q| q.y > 2.0));
        let len: f64 = p.windows(2).map(|w| w[0].dist(w[1])).sum();
        // Shortest route: via the wall's top corner, widened by the clearance.
        let corner = Vec2::new(0.0, 2.0 + cfg.clearance);
        let best = Vec2::new(-3.0, 0.0).dist(corner) + corner.dist(Vec2::new(3.0, 0.0));
        assert!(len >= best - 0.05 && len < best + 0.3, "{len} vs {best}");
    }

    #[test]
    fn unreachable_goal_is_none() {
        let map = StaticMap {
            boxes: vec![Aabb::new(Vec2::new(-0.1, -6.0), Vec2::new(0.1, 6.0))],
            ..Default::default()
        };
        let bounds = Aabb::new(Vec2::new(-5.0, -5.0), Vec2::new(5.0, 5.0));
        assert!(
            plan(
                &map,
                bounds,
                Vec2::new(-3.0, 0.0),
                Vec2::new(3.0, 0.0),
                &Default::default()
            )
            .is_none()
        );
    }
}
