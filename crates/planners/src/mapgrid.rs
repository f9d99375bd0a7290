//! Grid distance maps over the local costmap, as `base_local_planner`'s `MapGrid` computes
//! them: 4-connected breadth-first search counting one per cell, from the global path's cells
//! (the path map) or from the local goal (the goal map).
//!
//! Cells that are lethal, inscribed or unknown are blocked (value `blocked()` = number of
//! cells), unless they lie under the robot; cells the search cannot reach keep
//! `unreachable()` = number of cells + 1. Seed cells get 0 whatever their cost, as in ROS.

use crate::costmap::{Costmap, INSCRIBED, LETHAL, NO_INFORMATION};
use lflh_core::Vec2;

/// One distance map.
#[derive(Debug, Clone, Default)]
pub struct MapGrid {
    n: usize,
    dist: Vec<f64>,
    marked: Vec<bool>,
    /// FIFO of cell indices: every cell is pushed at most once, so a vector and a read
    /// position replace a ring buffer.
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
        self.dist[cy * self.n + cx]
    }

    /// Recomputes the map from `seeds` (cells with distance 0). `within_robot` marks cells
    /// under the footprint, which are never blocked.
    pub fn compute(&mut self, costmap: &Costmap, seeds: &[(usize, usize)], within_robot: &[bool]) {
        self.n = costmap.size_cells();
        let n = self.n;
        let unreachable = self.unreachable();
        let blocked = self.blocked();
        self.dist.clear();
        self.dist.resize(n * n, unreachable);
        self.marked.clear();
        self.marked.resize(n * n, false);
        self.queue.clear();
        for &(x, y) in seeds {
            let i = y * n + x;
            if !self.marked[i] {
                self.dist[i] = 0.0;
                self.marked[i] = true;
                self.queue.push(i as u32);
            }
        }
        let costs = costmap.costs();
        let (dist, marked, queue) = (&mut self.dist[..], &mut self.marked[..], &mut self.queue);
        let mut head = 0;
        while head < queue.len() {
            let i = queue[head] as usize;
            head += 1;
            let (x, y) = (i % n, i / n);
            // Breadth-first order: the first visit of a cell is its shortest distance.
            let d = dist[i] + 1.0;
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < n).then(|| i + 1),
                (y > 0).then(|| i - n),
                (y + 1 < n).then(|| i + n),
            ];
            for j in neighbours.into_iter().flatten() {
                if marked[j] {
                    continue;
                }
                let c = costs[j];
                if !within_robot[j] && (c == LETHAL || c == INSCRIBED || c == NO_INFORMATION) {
                    dist[j] = blocked;
                    continue;
                }
                dist[j] = d;
                marked[j] = true;
                queue.push(j as u32);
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
