//! A rolling local costmap built from LiDAR scans, with ROS `costmap_2d` semantics.
//!
//! Two layers, as in the move_base local costmap the baselines were run with:
//! - an **obstacle layer** that persists in the world frame: each scan clears the cells its
//!   beams pass through (up to `raytrace_range`) and marks the cells its returns fall in
//!   (up to `obstacle_range`); beams without a return are dropped, as `laser_geometry` drops
//!   them, so they neither mark nor clear; cells under the robot's footprint are cleared;
//! - an **inflation layer**: every lethal cell spreads cost to its neighbours by distance d:
//!   254 (lethal) at d = 0, 253 (inscribed) for d ≤ the footprint's inscribed radius, and
//!   ⌊252·exp(−k·(d − r_inscribed))⌋ out to the inflation radius.
//!
//! The window is re-centred on the robot before each update, moving the obstacle layer with it
//! (cells that scroll in are free, as with `track_unknown_space: false`).

use crate::Observation;
use crate::mapgrid::walk_line;
use lflh_core::{Pose2, Scan, Vec2};
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

/// Cost of a free cell.
pub const FREE: u8 = 0;
/// Cost of a cell inside the footprint's inscribed circle of an obstacle.
pub const INSCRIBED: u8 = 253;
/// Cost of a cell holding an obstacle.
pub const LETHAL: u8 = 254;
/// Cost of a cell outside the map.
pub const NO_INFORMATION: u8 = 255;

/// Costmap parameters (the DynaBARN harness's local costmap by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostmapConfig {
    /// Side of the square rolling window (m).
    pub size: f64,
    /// Cell size (m).
    pub resolution: f64,
    /// Footprint half length along body x, before padding (m).
    pub footprint_half_x: f64,
    /// Footprint half width along body y, before padding (m).
    pub footprint_half_y: f64,
    /// Added to the footprint on every side (m).
    pub footprint_padding: f64,
    /// Cost spreads this far from obstacles (m).
    pub inflation_radius: f64,
    /// Exponential decay rate of inflated cost (1/m).
    pub cost_scaling_factor: f64,
    /// Returns closer than this mark obstacles (m).
    pub obstacle_range: f64,
    /// Beams clear free space out to this range (m).
    pub raytrace_range: f64,
}

impl CostmapConfig {
    /// Checks the values (`name` is the config section, for the message); the window is at
    /// most 4,000 cells per side.
    pub fn validate(&self, name: &str) -> Result<(), crate::InvalidSetting> {
        use crate::check_range as r;
        r(&format!("{name}.size"), self.size, 1e-3, 1e3)?;
        r(&format!("{name}.resolution"), self.resolution, 1e-3, 10.0)?;
        if self.size / self.resolution > 4000.0 {
            return Err(format!(
                "{name}: size / resolution must be at most 4000 cells per side (got {:.0})",
                self.size / self.resolution
            )
            .into());
        }
        r(
            &format!("{name}.footprint_half_x"),
            self.footprint_half_x,
            0.0,
            10.0,
        )?;
        r(
            &format!("{name}.footprint_half_y"),
            self.footprint_half_y,
            0.0,
            10.0,
        )?;
        r(
            &format!("{name}.footprint_padding"),
            self.footprint_padding,
            0.0,
            10.0,
        )?;
        r(
            &format!("{name}.inflation_radius"),
            self.inflation_radius,
            0.0,
            100.0,
        )?;
        r(
            &format!("{name}.cost_scaling_factor"),
            self.cost_scaling_factor,
            0.0,
            1e6,
        )?;
        r(
            &format!("{name}.obstacle_range"),
            self.obstacle_range,
            0.0,
            1e3,
        )?;
        r(
            &format!("{name}.raytrace_range"),
            self.raytrace_range,
            0.0,
            1e3,
        )
    }
}

impl Default for CostmapConfig {
    fn default() -> Self {
        CostmapConfig {
            size: 10.0,
            resolution: 0.05,
            footprint_half_x: 0.21,
            footprint_half_y: 0.165,
            footprint_padding: 0.1,
            inflation_radius: 0.30,
            cost_scaling_factor: 10.0,
            obstacle_range: 2.5,
            raytrace_range: 3.0,
        }
    }
}

impl CostmapConfig {
    /// Half extents of the padded footprint.
    pub fn padded_half_extents(&self) -> (f64, f64) {
        (
            self.footprint_half_x + self.footprint_padding,
            self.footprint_half_y + self.footprint_padding,
        )
    }

    /// Inscribed radius of the padded footprint (distance from the centre to its nearest edge).
    pub fn inscribed_radius(&self) -> f64 {
        let (hx, hy) = self.padded_half_extents();
        hx.min(hy)
    }

    /// Circumscribed radius of the padded footprint.
    pub fn circumscribed_radius(&self) -> f64 {
        let (hx, hy) = self.padded_half_extents();
        hx.hypot(hy)
    }

    /// The padded footprint's corners at `pose`, counter-clockwise.
    pub fn footprint_corners(&self, pose: &Pose2) -> [Vec2; 4] {
        let (hx, hy) = self.padded_half_extents();
        [
            Vec2::new(hx, hy),
            Vec2::new(-hx, hy),
            Vec2::new(-hx, -hy),
            Vec2::new(hx, -hy),
        ]
        .map(|p| pose.transform_point(p))
    }

    /// The `costmap_2d` inflation cost at a distance of `cells` cells from an obstacle.
    pub fn inflation_cost(&self, cells: f64) -> u8 {
        if cells == 0.0 {
            return LETHAL;
        }
        let d = cells * self.resolution;
        if d <= self.inscribed_radius() {
            return INSCRIBED;
        }
        let factor = (-self.cost_scaling_factor * (d - self.inscribed_radius())).exp();
        ((INSCRIBED - 1) as f64 * factor) as u8
    }
}

/// The rolling costmap.
#[derive(Debug, Clone)]
pub struct Costmap {
    cfg: CostmapConfig,
    /// Cells per side.
    n: usize,
    /// Cell indices of the lower-left cell in the world's cell lattice.
    origin_cell: (i64, i64),
    obstacles: Vec<u8>,
    costs: Vec<u8>,
    /// Inflation stamp: a square of 2r + 1 rows of 2r + 1 costs (r = `kernel_reach`), the
    /// cost of every offset within the inflation radius and free outside it (a maximum with a
    /// free cell changes nothing), so each row is stamped as one element-wise maximum.
    kernel_square: Vec<u8>,
    kernel_reach: usize,
    /// The obstacle layer's previous buffer, reused when the window moves.
    spare: Vec<u8>,
    lethal_list: Vec<usize>,
    initialised: bool,
}

impl Costmap {
    /// An empty costmap. Panics with the validation message on a config that
    /// [`CostmapConfig::validate`] refuses; [`Costmap::try_new`] returns it instead.
    pub fn new(cfg: CostmapConfig) -> Self {
        Self::try_new(cfg).unwrap_or_else(|e| panic!("invalid costmap config: {e}"))
    }

    /// [`Costmap::new`], with an invalid config returned as its validation message.
    pub fn try_new(cfg: CostmapConfig) -> Result<Self, crate::InvalidSetting> {
        cfg.validate("costmap")?;
        let n = (cfg.size / cfg.resolution).round().max(1.0) as usize;
        let r = (cfg.inflation_radius / cfg.resolution).ceil() as i32;
        let side = 2 * r as usize + 1;
        let mut kernel_square = vec![FREE; side * side];
        for dy in -r..=r {
            for dx in -r..=r {
                let d = ((dx * dx + dy * dy) as f64).sqrt();
                if d <= r as f64 {
                    kernel_square[(dy + r) as usize * side + (dx + r) as usize] =
                        cfg.inflation_cost(d);
                }
            }
        }
        Ok(Costmap {
            n,
            origin_cell: (0, 0),
            obstacles: vec![FREE; n * n],
            costs: vec![FREE; n * n],
            kernel_square,
            kernel_reach: r as usize,
            spare: Vec::new(),
            lethal_list: Vec::new(),
            initialised: false,
            cfg,
        })
    }

    /// Parameters.
    pub fn config(&self) -> &CostmapConfig {
        &self.cfg
    }

    /// Cells per side.
    pub fn size_cells(&self) -> usize {
        self.n
    }

    /// Cell size (m).
    pub fn resolution(&self) -> f64 {
        self.cfg.resolution
    }

    /// World coordinates of the lower-left corner of cell (0, 0).
    pub fn origin(&self) -> Vec2 {
        Vec2::new(self.origin_cell.0 as f64, self.origin_cell.1 as f64) * self.cfg.resolution
    }

    /// Clears everything (a new episode).
    pub fn reset(&mut self) {
        self.obstacles.fill(FREE);
        self.costs.fill(FREE);
        self.initialised = false;
    }

    /// The cell holding world point `p`, if inside the window.
    #[inline]
    pub fn world_to_map(&self, p: Vec2) -> Option<(usize, usize)> {
        let fx = p.x / self.cfg.resolution - self.origin_cell.0 as f64;
        let fy = p.y / self.cfg.resolution - self.origin_cell.1 as f64;
        if fx < 0.0 || fy < 0.0 {
            return None;
        }
        let (cx, cy) = (fx as usize, fy as usize);
        (cx < self.n && cy < self.n).then_some((cx, cy))
    }

    /// Centre of cell (cx, cy) in world coordinates.
    #[inline]
    pub fn map_to_world(&self, cx: usize, cy: usize) -> Vec2 {
        Vec2::new(
            (self.origin_cell.0 as f64 + cx as f64 + 0.5) * self.cfg.resolution,
            (self.origin_cell.1 as f64 + cy as f64 + 0.5) * self.cfg.resolution,
        )
    }

    /// Cost of cell (cx, cy).
    #[inline]
    pub fn cost(&self, cx: usize, cy: usize) -> u8 {
        self.costs[cy * self.n + cx]
    }

    /// Cost at world point `p` (`NO_INFORMATION` outside the window).
    #[inline]
    pub fn cost_at(&self, p: Vec2) -> u8 {
        match self.world_to_map(p) {
            Some((x, y)) => self.cost(x, y),
            None => NO_INFORMATION,
        }
    }

    /// The whole cost grid, row-major from the lower-left cell.
    pub fn costs(&self) -> &[u8] {
        &self.costs
    }

    /// Moves the window so that it is centred on `p`, keeping the obstacle cells that remain
    /// inside it.
    fn recentre(&mut self, p: Vec2) {
        let res = self.cfg.resolution;
        let half = self.n as i64 / 2;
        let new = (
            (p.x / res).floor() as i64 - half,
            (p.y / res).floor() as i64 - half,
        );
        if !self.initialised {
            self.origin_cell = new;
            self.initialised = true;
            return;
        }
        let (dx, dy) = (new.0 - self.origin_cell.0, new.1 - self.origin_cell.1);
        if dx == 0 && dy == 0 {
            return;
        }
        let n = self.n as i64;
        let mut moved = std::mem::take(&mut self.spare);
        moved.clear();
        moved.resize(self.obstacles.len(), FREE);
        for y in 0..n {
            let sy = y + dy;
            if !(0..n).contains(&sy) {
                continue;
            }
            for x in 0..n {
                let sx = x + dx;
                if (0..n).contains(&sx) {
                    moved[(y * n + x) as usize] = self.obstacles[(sy * n + sx) as usize];
                }
            }
        }
        self.spare = std::mem::replace(&mut self.obstacles, moved);
        self.origin_cell = new;
    }

    /// Folds one scan, taken with the robot's base at `base`, into the map and recomputes the
    /// inflated costs.
    pub fn update(&mut self, base: &Pose2, scan: &Scan) {
        self.recentre(base.position());
        let sensor = scan.sensor_pose(base);
        let o = sensor.position();
        // Clearing first, then marking, as costmap_2d's obstacle layer does.
        for k in 0..scan.ranges.len() {
            if !scan.is_hit(k) {
                continue;
            }
            let r = scan.ranges[k] as f64;
            let dir = Vec2::from_angle(sensor.yaw + scan.angle(k));
            let end = o + dir * r.min(self.cfg.raytrace_range);
            let hit_cell = self.world_to_map(o + dir * r);
            self.raytrace_clear(o, end, hit_cell);
        }
        for k in 0..scan.ranges.len() {
            if !scan.is_hit(k) {
                continue;
            }
            let r = scan.ranges[k] as f64;
            if r > self.cfg.obstacle_range {
                continue;
            }
            let p = o + Vec2::from_angle(sensor.yaw + scan.angle(k)) * r;
            if let Some((cx, cy)) = self.world_to_map(p) {
                self.obstacles[cy * self.n + cx] = LETHAL;
            }
        }
        self.clear_footprint(base);
        self.inflate();
    }

    /// Sets the cells on the segment from `a` to `b` free, except the cell of the return
    /// itself (Bresenham over cells, clipped to the window).
    fn raytrace_clear(&mut self, a: Vec2, b: Vec2, keep: Option<(usize, usize)>) {
        let res = self.cfg.resolution;
        let cell = |p: Vec2| ((p.x / res).floor() as i64, (p.y / res).floor() as i64);
        let (n, origin) = (self.n, self.origin_cell);
        let obstacles = &mut self.obstacles;
        let _ = walk_line(cell(a), cell(b), |x, y| {
            let (cx, cy) = (x - origin.0, y - origin.1);
            if (0..n as i64).contains(&cx) && (0..n as i64).contains(&cy) {
                let c = (cx as usize, cy as usize);
                if Some(c) != keep {
                    obstacles[c.1 * n + c.0] = FREE;
                }
            }
            ControlFlow::<()>::Continue(())
        });
    }

    /// Frees the cells whose centres lie inside the padded footprint at `base`.
    fn clear_footprint(&mut self, base: &Pose2) {
        let (hx, hy) = self.cfg.padded_half_extents();
        let r = hx.hypot(hy);
        let lo = base.position() - Vec2::new(r, r);
        let res = self.cfg.resolution;
        let lo_x = ((lo.x / res).floor() as i64 - self.origin_cell.0).max(0) as usize;
        let lo_y = ((lo.y / res).floor() as i64 - self.origin_cell.1).max(0) as usize;
        let steps = (2.0 * r / res).ceil() as usize + 2;
        for cy in lo_y..(lo_y + steps).min(self.n) {
            for cx in lo_x..(lo_x + steps).min(self.n) {
                let q = base.inverse_transform_point(self.map_to_world(cx, cy));
                if q.x.abs() <= hx && q.y.abs() <= hy {
                    self.obstacles[cy * self.n + cx] = FREE;
                }
            }
        }
    }

    /// Recomputes the inflated costs from the obstacle layer.
    fn inflate(&mut self) {
        self.costs.fill(FREE);
        self.lethal_list.clear();
        self.lethal_list.extend(
            self.obstacles
                .iter()
                .enumerate()
                .filter(|&(_, &c)| c == LETHAL)
                .map(|(i, _)| i),
        );
        let (n, r, side) = (self.n, self.kernel_reach, 2 * self.kernel_reach + 1);
        for &i in &self.lethal_list {
            let (x, y) = (i % n, i / n);
            // The stamp's columns that land on the map: all of them away from its edges.
            let (lo, hi) = (r.saturating_sub(x), side.min(n + r - x));
            for (k, stamp) in self.kernel_square.chunks_exact(side).enumerate() {
                let Some(v) = (y + k).checked_sub(r).filter(|&v| v < n) else {
                    continue;
                };
                let row = v * n + x + lo - r;
                let slots = &mut self.costs[row..row + hi - lo];
                for (slot, &c) in slots.iter_mut().zip(&stamp[lo..hi]) {
                    *slot = (*slot).max(c);
                }
            }
        }
    }

    /// Marks a cell lethal directly (tests and tools).
    pub fn set_obstacle(&mut self, cx: usize, cy: usize) {
        self.obstacles[cy * self.n + cx] = LETHAL;
    }

    /// Recomputes inflation after [`Costmap::set_obstacle`] calls.
    pub fn refresh(&mut self) {
        self.inflate();
    }

    /// Places the window centred on `p` without changing its contents (tests and tools).
    pub fn centre_on(&mut self, p: Vec2) {
        self.recentre(p);
    }

    /// Convenience for planners: updates from an observation.
    pub fn update_from(&mut self, obs: &Observation) {
        self.update(&obs.odom.pose, obs.scan);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_core::{Circle, Lidar, LidarSpec, Scene};

    #[test]
    fn inflation_matches_the_costmap_2d_formula_by_brute_force() {
        let cfg = CostmapConfig::default();
        let mut m = Costmap::new(cfg.clone());
        m.centre_on(Vec2::ZERO);
        let obstacles = [
            (100usize, 100usize),
            (104, 101),
            (60, 130),
            (0, 5),
            (199, 199),
        ];
        for &(x, y) in &obstacles {
            m.set_obstacle(x, y);
        }
        m.refresh();
        let r_cells = (cfg.inflation_radius / cfg.resolution).ceil();
        let inscribed = cfg.inscribed_radius();
        for cy in 0..200 {
            for cx in 0..200 {
                // Independent truth: the distance to the nearest obstacle, then the formula.
                let d = obstacles
                    .iter()
                    .map(|&(x, y)| {
                        ((x as f64 - cx as f64).powi(2) + (y as f64 - cy as f64).powi(2)).sqrt()
                    })
                    .fold(f64::INFINITY, f64::min);
                let expected = if d > r_cells {
                    0
                } else if d == 0.0 {
                    254
                } else if d * 0.05 <= inscribed {
                    253
                } else {
                    (252.0 * (-10.0 * (d * 0.05 - inscribed)).exp()).floor() as u8
                };
                assert_eq!(m.cost(cx, cy), expected, "cell ({cx}, {cy}) at {d} cells");
            }
        }
        // Spot values: inscribed radius 0.265 m, so 6 cells (0.30 m) away costs
        // 252·exp(−10·0.035) = 177.
        assert_eq!(cfg.inflation_cost(6.0), 177);
        assert_eq!(cfg.inflation_cost(5.0), 253);
    }

    fn scan_of(scene: &Scene, base: Pose2) -> Scan {
        let spec = LidarSpec {
            noise_std: 0.0,
            ..LidarSpec::default()
        };
        let lidar = Lidar::new(spec.clone());
        let mut scan = Scan::empty(&spec);
        lidar.cast(&spec.sensor_pose(&base), scene, &mut scan.ranges);
        scan
    }

    #[test]
    fn scans_mark_obstacles_and_moving_away_clears_them() {
        let mut m = Costmap::new(CostmapConfig::default());
        let base = Pose2::new(0.0, 0.0, 0.0);
        let disc = Scene {
            circles: vec![Circle::new(Vec2::new(2.0, 0.0), 0.3)],
            ..Default::default()
        };
        m.update(&base, &scan_of(&disc, base));
        assert_eq!(m.cost_at(Vec2::new(1.71, 0.0)), LETHAL);
        assert!(m.cost_at(Vec2::new(1.5, 0.0)) >= INSCRIBED);
        assert_eq!(m.cost_at(Vec2::new(0.8, 0.0)), FREE);
        // The disc moves away and a wall behind it is seen: the old cells are cleared.
        let wall = Scene {
            boxes: vec![lflh_core::Aabb::new(
                Vec2::new(2.8, -3.0),
                Vec2::new(3.0, 3.0),
            )],
            ..Default::default()
        };
        m.update(&base, &scan_of(&wall, base));
        assert_eq!(m.cost_at(Vec2::new(1.71, 0.0)), FREE);
        // The wall is beyond obstacle_range (2.5 m from the sensor at 0.055 m): not marked.
        assert_eq!(m.cost_at(Vec2::new(2.81, 0.0)), FREE);
    }

    #[test]
    fn max_range_beams_neither_mark_nor_clear() {
        let mut m = Costmap::new(CostmapConfig::default());
        let base = Pose2::default();
        let disc = Scene {
            circles: vec![Circle::new(Vec2::new(2.0, 0.0), 0.3)],
            ..Default::default()
        };
        m.update(&base, &scan_of(&disc, base));
        // Nothing in view now: every beam reads max range, so the mark persists (as in ROS).
        m.update(&base, &scan_of(&Scene::default(), base));
        assert_eq!(m.cost_at(Vec2::new(1.71, 0.0)), LETHAL);
    }

    #[test]
    fn window_follows_the_robot_and_keeps_marks() {
        let mut m = Costmap::new(CostmapConfig::default());
        let base = Pose2::default();
        let disc = Scene {
            circles: vec![Circle::new(Vec2::new(1.0, 1.0), 0.2)],
            ..Default::default()
        };
        m.update(&base, &scan_of(&disc, base));
        let probe = Vec2::new(
            1.0 - 0.2 * std::f64::consts::FRAC_1_SQRT_2,
            1.0 - 0.2 * std::f64::consts::FRAC_1_SQRT_2,
        );
        assert!(m.cost_at(probe) >= INSCRIBED);
        let moved = Pose2::new(-1.3, -0.7, 0.0);
        m.update(&moved, &scan_of(&Scene::default(), moved));
        assert!(
            m.cost_at(probe) >= INSCRIBED,
            "the mark must move with the world, not the window"
        );
        assert_eq!(m.cost_at(Vec2::new(4.5, 0.0)), NO_INFORMATION);
    }
}
