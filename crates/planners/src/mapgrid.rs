//! Grid distance maps over the local costmap, as `base_local_planner`'s `MapGrid` computes
//! them: 4-connected breadth-first search counting one per cell, from the global path's cells
//! (the path map) or from the local goal (the goal map).
//!
//! Cells that are lethal, inscribed or unknown are blocked (value `blocked()` = number of
//! cells), unless they lie under the robot; cells the search cannot reach keep
//! `unreachable()` = number of cells + 1. Seed cells get 0 whatever their cost, as in ROS.

use crate::costmap::{Costmap, INSCRIBED, LETHAL, NO_INFORMATION};
use lflh_core::Vec2;
use std::ops::ControlFlow;

/// Distance value of a border cell of the padded grid (never read, never entered).
const BORDER: u32 = u32::MAX;

/// Walks the cells of the Bresenham line from cell `a` to cell `b`, both included, in order,
/// handing each `(x, y)` to `visit`, which stops the walk by returning
/// [`ControlFlow::Break`]. The one line walk of the planners: the costmap's ray clearing and
/// DWA's footprint edges (costmap_2d's `raytraceLine` and `base_local_planner`'s line cost
/// walk the same cells). Each step moves one cell along the major axis, and along the minor
/// axis when the ideal line is nearer the next row: every cell is within half a cell of it.
#[inline]
pub fn walk_line<B>(
    a: (i64, i64),
    b: (i64, i64),
    mut visit: impl FnMut(i64, i64) -> ControlFlow<B>,
) -> ControlFlow<B> {
    walk_line_with(a, b, a, |(x, y)| visit(x, y))
}

/// What a line walk carries from cell to cell: the cell's coordinates, or its index in a
/// row-major grid ([`GridIndex`]), so that a walk over one grid reads its cells without a
/// multiplication per cell.
pub trait LineCursor: Copy {
    /// One cell along x (`s` = ±1).
    fn step_x(&mut self, s: i64);
    /// One cell along y (`s` = ±1).
    fn step_y(&mut self, s: i64);
}

impl LineCursor for (i64, i64) {
    #[inline]
    fn step_x(&mut self, s: i64) {
        self.0 += s;
    }
    #[inline]
    fn step_y(&mut self, s: i64) {
        self.1 += s;
    }
}

/// A cell as its index `y · row + x` in a row-major grid with `row` cells per row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridIndex {
    /// The cell's index.
    pub index: i64,
    /// Cells per row.
    pub row: i64,
}

impl LineCursor for GridIndex {
    #[inline]
    fn step_x(&mut self, s: i64) {
        self.index += s;
    }
    #[inline]
    fn step_y(&mut self, s: i64) {
        self.index += s * self.row;
    }
}

/// [`walk_line`] with the cursor `start` (the cursor of cell `a`) moved along the line and
/// handed to `visit` at every cell.
#[inline]
pub fn walk_line_with<C: LineCursor, B>(
    a: (i64, i64),
    b: (i64, i64),
    start: C,
    mut visit: impl FnMut(C) -> ControlFlow<B>,
) -> ControlFlow<B> {
    let mut at = start;
    let (dx, dy) = ((b.0 - a.0).abs(), -(b.1 - a.1).abs());
    let (sx, sy) = (
        if a.0 < b.0 { 1 } else { -1 },
        if a.1 < b.1 { 1 } else { -1 },
    );
    let mut err = dx + dy;
    // The line has one cell per step of its major axis: counting them bounds the walk.
    // (A plain countdown: an inclusive range's iterator costs a flag test per cell.)
    let mut left = dx.max(-dy);
    loop {
        visit(at)?;
        if left == 0 {
            break;
        }
        left -= 1;
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            at.step_x(sx);
        }
        if e2 <= dx {
            err += dx;
            at.step_y(sy);
        }
    }
    ControlFlow::Continue(())
}

/// Which cells a distance search may enter: not lethal, inscribed or unknown, or under the
/// robot. Held as the starting state of a [`MapGrid`]'s padded grid (enterable cells
/// [`UNVISITED`], the others the unreachable value, the border [`BORDER`]), so one mask
/// serves every map of a control cycle and each search starts from a copy of it.
#[derive(Debug, Clone, Default)]
pub struct Passable {
    n: usize,
    start: Vec<u32>,
}

/// Distance value of an enterable cell the search has not reached yet; at the end of a
/// search every such cell becomes the unreachable value.
const UNVISITED: u32 = u32::MAX - 1;

impl Passable {
    /// Recomputes the mask from the costmap; `within_robot` marks cells under the footprint,
    /// which are never blocked.
    pub fn update(&mut self, costmap: &Costmap, within_robot: &[bool]) {
        self.n = costmap.size_cells();
        let n = self.n;
        let w = n + 2;
        let unreachable = (n * n + 1) as u32;
        self.start.clear();
        self.start.resize(w * w, BORDER);
        let costs = costmap.costs();
        for y in 0..n {
            let base = (y + 1) * w + 1;
            let row = &costs[y * n..(y + 1) * n];
            let under = &within_robot[y * n..(y + 1) * n];
            let out = &mut self.start[base..base + n];
            for ((o, &c), &r) in out.iter_mut().zip(row).zip(under) {
                let enter = r || !(c == LETHAL || c == INSCRIBED || c == NO_INFORMATION);
                *o = if enter { UNVISITED } else { unreachable };
            }
        }
    }
}

/// One distance map.
///
/// Stored on a grid padded by one border cell on every side (so the search needs no bounds
/// tests and no division to find a cell's neighbours), as whole cell counts.
#[derive(Debug, Clone, Default)]
pub struct MapGrid {
    n: usize,
    dist: Vec<u32>,
    /// FIFO of padded cell indices: every cell is pushed at most once, so a vector and a
    /// read position replace a ring buffer (sized once to the grid).
    queue: Vec<u32>,
}

impl MapGrid {
    /// Value of a blocked cell.
    pub fn blocked(&self) -> f64 {
        (self.n * self.n) as f64
    }

    /// Value of a cell the search did not reach.
    pub fn unreachable(&self) -> f64 {
        (self.n * self.n) as f64 + 1.0
    }

    /// Distance (cells) of cell (cx, cy).
    #[inline]
    pub fn get(&self, cx: usize, cy: usize) -> f64 {
        self.dist[(cy + 1) * (self.n + 2) + cx + 1] as f64
    }

    /// Recomputes the map from `seeds` (cells with distance 0). `within_robot` marks cells
    /// under the footprint, which are never blocked.
    pub fn compute(&mut self, costmap: &Costmap, seeds: &[(usize, usize)], within_robot: &[bool]) {
        let mut passable = Passable::default();
        passable.update(costmap, within_robot);
        self.compute_from(&passable, seeds);
    }

    /// Recomputes the map from `seeds` (cells with distance 0) over a mask of enterable cells.
    pub fn compute_from(&mut self, passable: &Passable, seeds: &[(usize, usize)]) {
        self.n = passable.n;
        let n = self.n;
        let w = n + 2;
        let unreachable = (n * n + 1) as u32;
        let blocked = (n * n) as u32;
        self.dist.clear();
        self.dist.extend_from_slice(&passable.start);
        // Every cell is pushed at most once (seeds included).
        self.queue.resize(w * w, 0);
        let mut tail = 0;
        for &(x, y) in seeds {
            let i = (y + 1) * w + x + 1;
            if self.dist[i] != 0 {
                self.dist[i] = 0;
                self.queue[tail] = i as u32;
                tail += 1;
            }
        }
        let (dist, queue) = (&mut self.dist[..], &mut self.queue[..]);
        let mut head = 0;
        while head < tail {
            let i = queue[head] as usize;
            head += 1;
            // Breadth-first order: the first visit of a cell is its shortest distance. A
            // blocked neighbour gets the blocked value when the search touches it (cells it
            // never touches stay unreachable, as in ROS). One load per neighbour: its state
            // says both whether it was reached and whether it may be entered.
            let d = dist[i] + 1;
            for j in [i - 1, i + 1, i - w, i + w] {
                let v = dist[j];
                if v == UNVISITED {
                    dist[j] = d;
                    queue[tail] = j as u32;
                    tail += 1;
                } else if v == unreachable {
                    dist[j] = blocked;
                }
            }
        }
        for v in dist.iter_mut() {
            if *v == UNVISITED {
                *v = unreachable;
            }
        }
    }
}

/// The cells of a path resampled at the costmap resolution, in order, keeping the first run
/// of consecutive points inside the window (as `MapGrid::setTargetCells` does).
pub fn path_cells(costmap: &Costmap, path: &[Vec2]) -> Vec<(usize, usize)> {
    let res = costmap.resolution();
    let mut out: Vec<(usize, usize)> = Vec::new();
    let mut started = false;
    let mut push = |p: Vec2, out: &mut Vec<(usize, usize)>| -> bool {
        match costmap.world_to_map(p) {
            Some(c) => {
                started = true;
                if out.last() != Some(&c) {
                    out.push(c);
                }
                true
            }
            None => !started,
        }
    };
    if let Some(&first) = path.first()
        && !push(first, &mut out)
    {
        return out;
    }
    for w in path.windows(2) {
        let n = (w[1].dist(w[0]) / res).ceil().max(1.0) as usize;
        for k in 1..=n {
            if !push(w[0] + (w[1] - w[0]) * (k as f64 / n as f64), &mut out) {
                return out;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costmap::CostmapConfig;

    #[test]
    fn line_walks_are_the_cells_nearest_the_ideal_line() {
        // Independent truth, Bresenham's defining property: one cell per step of the major
        // axis, 8-connected, from a to b, each cell within half a cell (ties allowed) of the
        // ideal line measured along the minor axis.
        // Every pair of cells in a 13 × 13 square: all octants, both directions, the
        // degenerate lines.
        let square: Vec<(i64, i64)> = (-6..=6)
            .flat_map(|x| (-6..=6).map(move |y| (x, y)))
            .collect();
        for (a, b) in square
            .iter()
            .flat_map(|&a| square.iter().map(move |&b| (a, b)))
        {
            let mut cells = Vec::new();
            let done = walk_line(a, b, |x, y| {
                cells.push((x, y));
                ControlFlow::<()>::Continue(())
            });
            assert!(done.is_continue());
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            assert_eq!(
                cells.len() as i64,
                dx.abs().max(dy.abs()) + 1,
                "{a:?} → {b:?}"
            );
            assert_eq!((cells[0], *cells.last().unwrap()), (a, b));
            for w in cells.windows(2) {
                let step = ((w[1].0 - w[0].0).abs(), (w[1].1 - w[0].1).abs());
                assert!(
                    step.0 <= 1 && step.1 <= 1 && step != (0, 0),
                    "{a:?} → {b:?}: {w:?}"
                );
            }
            for &(x, y) in &cells {
                // Distance from the line, in minor-axis cells: |cross| / |major|.
                let cross = (dx * (y - a.1) - dy * (x - a.0)).abs() as f64;
                let major = dx.abs().max(dy.abs()).max(1) as f64;
                assert!(cross / major <= 0.5 + 1e-12, "{a:?} → {b:?}: ({x}, {y})");
            }
            // The index walk visits the same cells.
            let row = 100;
            let index = |(x, y): (i64, i64)| (y + 50) * row + x + 50;
            let mut indices = Vec::new();
            let _ = walk_line_with(
                a,
                b,
                GridIndex {
                    index: index(a),
                    row,
                },
                |c| {
                    indices.push(c.index);
                    ControlFlow::<()>::Continue(())
                },
            );
            assert_eq!(indices, cells.iter().map(|&c| index(c)).collect::<Vec<_>>());
            // A break stops the walk at the cell that asked for it.
            let mut seen = 0;
            let stop = walk_line(a, b, |_, _| {
                seen += 1;
                if seen == 2 {
                    ControlFlow::Break(seen)
                } else {
                    ControlFlow::Continue(())
                }
            });
            assert_eq!(
                stop,
                if cells.len() >= 2 {
                    ControlFlow::Break(2)
                } else {
                    ControlFlow::Continue(())
                }
            );
        }
    }

    #[test]
    fn bfs_counts_four_connected_steps_around_obstacles() {
        let mut m = Costmap::new(CostmapConfig {
            inflation_radius: 0.0,
            ..Default::default()
        });
        m.centre_on(Vec2::ZERO);
        // A wall of lethal cells at x = 105 from y = 90 to 110.
        for y in 90..=110 {
            m.set_obstacle(105, y);
        }
        m.refresh();
        let mut g = MapGrid::default();
        let within = vec![false; 200 * 200];
        g.compute(&m, &[(100, 100)], &within);
        assert_eq!(g.get(100, 100), 0.0);
        assert_eq!(g.get(103, 102), 5.0);
        assert_eq!(g.get(105, 100), g.blocked());
        // Around the wall: down to y = 89, across, and back up.
        assert_eq!(g.get(106, 100), (11 + 6 + 11) as f64);
        // Independent truth on an open cell: the Manhattan distance.
        assert_eq!(g.get(20, 180), (80 + 80) as f64);
    }

    /// `base_local_planner`'s search as the textbook writes it: an unpadded grid, a queue,
    /// bounds tests, every cell starting unreachable.
    fn plain_search(m: &Costmap, seeds: &[(usize, usize)], within: &[bool]) -> Vec<f64> {
        let n = m.size_cells();
        let (blocked, unreachable) = ((n * n) as f64, (n * n + 1) as f64);
        let mut dist = vec![unreachable; n * n];
        let mut queue = std::collections::VecDeque::new();
        for &(x, y) in seeds {
            if dist[y * n + x] != 0.0 {
                dist[y * n + x] = 0.0;
                queue.push_back((x, y));
            }
        }
        while let Some((x, y)) = queue.pop_front() {
            let d = dist[y * n + x] + 1.0;
            let (x, y) = (x as i64, y as i64);
            for (a, b) in [(x - 1, y), (x + 1, y), (x, y - 1), (x, y + 1)] {
                if a < 0 || b < 0 || a >= n as i64 || b >= n as i64 {
                    continue;
                }
                let (a, b) = (a as usize, b as usize);
                if dist[b * n + a] != unreachable {
                    continue;
                }
                let c = m.cost(a, b);
                if within[b * n + a] || !(c == LETHAL || c == INSCRIBED || c == NO_INFORMATION) {
                    dist[b * n + a] = d;
                    queue.push_back((a, b));
                } else {
                    dist[b * n + a] = blocked;
                }
            }
        }
        dist
    }

    #[test]
    fn searches_give_the_plain_search_s_distances_on_random_maps() {
        let mut state = 7u64;
        let mut next = |k: usize| {
            state = lflh_core::rng::splitmix64(state);
            (state >> 11) as usize % k
        };
        let mut g = MapGrid::default();
        let mut passable = Passable::default();
        let (mut unreached, mut blocked_seen) = (0, 0);
        for round in 0..12 {
            let mut m = Costmap::new(CostmapConfig::default());
            m.centre_on(Vec2::ZERO);
            let n = m.size_cells();
            // Walls and blobs: enough to cut off pockets that the search cannot reach.
            for _ in 0..(round * 40) {
                let (x, y, len) = (next(n), next(n), next(60));
                let vertical = next(2) == 0;
                for k in 0..len {
                    let (cx, cy) = if vertical { (x, y + k) } else { (x + k, y) };
                    if cx < n && cy < n {
                        m.set_obstacle(cx, cy);
                    }
                }
            }
            m.refresh();
            let mut within = vec![false; n * n];
            let (rx, ry) = (next(n - 12), next(n - 12));
            for y in ry..ry + 12 {
                for x in rx..rx + 12 {
                    within[y * n + x] = true;
                }
            }
            // Seeds on any cell, lethal ones and repeats included.
            let seeds: Vec<(usize, usize)> =
                (0..1 + next(30)).map(|_| (next(n), next(n))).collect();
            passable.update(&m, &within);
            g.compute_from(&passable, &seeds);
            let want = plain_search(&m, &seeds, &within);
            for y in 0..n {
                for x in 0..n {
                    assert_eq!(
                        g.get(x, y),
                        want[y * n + x],
                        "round {round}, cell ({x}, {y})"
                    );
                }
            }
            unreached += want.iter().filter(|&&d| d == g.unreachable()).count();
            blocked_seen += want.iter().filter(|&&d| d == g.blocked()).count();
        }
        // The maps had cells of both kinds that are not distances.
        assert!(
            unreached > 1000 && blocked_seen > 1000,
            "{unreached} {blocked_seen}"
        );
    }

    #[test]
    fn path_cells_stop_at_the_window_edge() {
        let mut m = Costmap::new(CostmapConfig::default());
        m.centre_on(Vec2::ZERO);
        let cells = path_cells(&m, &[Vec2::new(0.0, 0.0), Vec2::new(20.0, 0.0)]);
        assert_eq!(cells.first(), Some(&(100, 100)));
        assert_eq!(cells.last().unwrap().0, 199);
        assert!(cells.windows(2).all(|w| w[1].0 == w[0].0 + 1));
    }
}
