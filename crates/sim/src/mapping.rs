//! The global path re-planned on what the robot's LiDAR has seen, for worlds whose obstacles
//! the navigation stack does not know in advance (static BARN).
//!
//! The BARN harness gives move_base no map: its global costmap starts empty, the LiDAR's
//! returns mark it, and navfn re-plans on it as the robot drives. [`ScanMap`] is that
//! costmap's obstacle layer: every LiDAR return within the layer's `obstacle_range` (2.5 m in
//! the harness) marks its cell for good (the worlds are static; a beam without a return marks
//! nothing), and each cell keeps the distance from its
//! centre to the nearest return marked so far, up to the inflation reach. The path is
//! planned with [`lflh_planners::global::plan_on_grid`] on the cells at least the global
//! planner's clearance from every return; where no such path exists (a gap narrower than the
//! clearance, which navfn would cross through inflated but not lethal cells), it is planned
//! again at the robot's inscribed radius, then with only the marked cells blocked, and when
//! even that fails the previous path is kept.

use lflh_core::{Aabb, Pose2, Scan, Vec2};
use lflh_planners::global::{FreeGrid, GlobalPlannerConfig, plan_on_grid};

/// How often the path is re-planned (s of simulated time). navfn in the harness re-plans at
/// the controller's rate; every half second keeps the cost of a long episode small (an A*
/// over the map each time) and is well inside the time the robot takes to cross a cell's
/// worth of new obstacles at BARN speeds.
pub const REPLAN_PERIOD: f64 = 0.5;

/// A LiDAR-built occupancy map and the global path planned on it.
#[derive(Debug, Clone)]
pub struct ScanMap {
    lo: Vec2,
    res: f64,
    w: usize,
    h: usize,
    /// Whether a return has fallen in the cell.
    hit: Vec<bool>,
    /// Distance from the cell's centre to the nearest return marked (m; `reach` when none
    /// is nearer).
    dist: Vec<f32>,
    reach: f64,
    /// Returns farther than this from the sensor mark nothing (m).
    obstacle_range: f64,
    /// The clearances tried in turn ([`ScanMap`]'s doc).
    clearances: [f64; 3],
    spacing: f64,
    next_replan: f64,
    free: Vec<bool>,
}

impl ScanMap {
    /// An empty map over `bounds` at the global planner's resolution; `inscribed` is the
    /// robot's inscribed radius (the second clearance tried); returns beyond
    /// `obstacle_range` of the sensor are not marked.
    pub fn new(
        bounds: Aabb,
        cfg: &GlobalPlannerConfig,
        inscribed: f64,
        obstacle_range: f64,
    ) -> ScanMap {
        let res = cfg.resolution;
        let w = (((bounds.max.x - bounds.min.x) / res).ceil() as usize).max(1);
        let h = (((bounds.max.y - bounds.min.y) / res).ceil() as usize).max(1);
        let reach = cfg.clearance.max(inscribed) + res;
        ScanMap {
            lo: bounds.min,
            res,
            w,
            h,
            hit: vec![false; w * h],
            dist: vec![reach as f32; w * h],
            reach,
            obstacle_range,
            clearances: [cfg.clearance, inscribed.min(cfg.clearance), 1e-9],
            spacing: cfg.spacing,
            next_replan: 0.0,
            free: vec![true; w * h],
        }
    }

    fn cell(&self, p: Vec2) -> Option<(usize, usize)> {
        let x = ((p.x - self.lo.x) / self.res).floor();
        let y = ((p.y - self.lo.y) / self.res).floor();
        (x >= 0.0 && y >= 0.0 && x < self.w as f64 && y < self.h as f64)
            .then_some((x as usize, y as usize))
    }

    fn centre(&self, x: usize, y: usize) -> Vec2 {
        self.lo + Vec2::new((x as f64 + 0.5) * self.res, (y as f64 + 0.5) * self.res)
    }

    /// Marks the returns of `scan`, taken with the robot at `base`. Only the first return
    /// in a cell spreads its distance (later ones in the same cell change it by less than a
    /// cell), which keeps a scan's cost to its new cells.
    pub fn add_scan(&mut self, scan: &Scan, base: &Pose2) {
        let sensor = scan.sensor_pose(base);
        let span = (self.reach / self.res).ceil() as i64;
        for k in 0..scan.ranges.len() {
            if !scan.is_hit(k) {
                continue;
            }
            let a = sensor.yaw + scan.angle(k);
            let r = f64::from(scan.ranges[k]);
            if r > self.obstacle_range {
                continue;
            }
            let p = Vec2::new(sensor.x + r * a.cos(), sensor.y + r * a.sin());
            let Some((cx, cy)) = self.cell(p) else {
                continue;
            };
            let i = cy * self.w + cx;
            if self.hit[i] {
                continue;
            }
            self.hit[i] = true;
            let (x0, x1) = (
                (cx as i64 - span).max(0) as usize,
                (cx as i64 + span).min(self.w as i64 - 1) as usize,
            );
            let (y0, y1) = (
                (cy as i64 - span).max(0) as usize,
                (cy as i64 + span).min(self.h as i64 - 1) as usize,
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let d = self.centre(x, y).dist(p) as f32;
                    let j = y * self.w + x;
                    if d < self.dist[j] {
                        self.dist[j] = d;
                    }
                }
            }
        }
    }

    /// Whether a re-plan is due at simulated time `t`.
    pub fn replan_due(&self, t: f64) -> bool {
        t + 1e-9 >= self.next_replan
    }

    /// Plans from `from` to `goal` on the map as it stands (the first clearance that gives
    /// a path; [`ScanMap`]'s doc), and sets the next re-plan [`REPLAN_PERIOD`] after `t`.
    /// `None` when no clearance gives one.
    pub fn replan(&mut self, t: f64, from: Vec2, goal: Vec2) -> Option<Vec<Vec2>> {
        self.next_replan = t + REPLAN_PERIOD;
        for k in 0..self.clearances.len() {
            let c = self.clearances[k];
            for (f, (&d, &h)) in self.free.iter_mut().zip(self.dist.iter().zip(&self.hit)) {
                *f = !h && f64::from(d) >= c;
            }
            let grid = FreeGrid {
                lo: self.lo,
                res: self.res,
                w: self.w,
                h: self.h,
                free: &self.free,
            };
            if let Some(p) = plan_on_grid(grid, from, goal, self.spacing) {
                return Some(p);
            }
        }
        None
    }

    /// Cells with a return in them.
    pub fn marked(&self) -> usize {
        self.hit.iter().filter(|&&h| h).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_core::lidar::{Lidar, LidarSpec, Scene};
    use lflh_core::{Circle, Pose2};

    #[test]
    fn the_path_goes_round_what_the_lidar_saw_and_only_that() {
        // A row of discs across the straight line from start to goal, with a gap at x = 2.
        let discs: Vec<Circle> = (-10..=10)
            .filter(|&i| i != 4 && i != 5)
            .map(|i| Circle::new(Vec2::new(i as f64 * 0.4, 3.0), 0.1))
            .collect();
        let scene = Scene {
            circles: discs.clone(),
            ..Default::default()
        };
        let spec = LidarSpec::default();
        let lidar = Lidar::new(spec.clone());
        let base = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let mut scan = Scan::empty(&spec);
        lidar.cast(&spec.sensor_pose(&base), &scene, &mut scan.ranges);
        let cfg = GlobalPlannerConfig::default();
        let bounds = Aabb::new(Vec2::new(-6.0, -2.0), Vec2::new(6.0, 8.0));
        let mut map = ScanMap::new(bounds, &cfg, 0.215, 30.0);
        let (start, goal) = (Vec2::new(0.0, 0.0), Vec2::new(0.0, 6.0));
        // Before any scan: the straight line.
        let p0 = map.replan(0.0, start, goal).unwrap();
        assert!(p0.iter().all(|q| q.x.abs() < 1e-9));
        map.add_scan(&scan, &base);
        assert!(map.marked() > 10);
        assert!(!map.replan_due(0.49) && map.replan_due(0.5));
        let p = map.replan(0.5, start, goal).unwrap();
        // Through the gap, keeping the clearance from every disc it passes.
        let crossing = p
            .windows(2)
            .find(|w| (w[0].y - 3.0) * (w[1].y - 3.0) <= 0.0)
            .unwrap();
        assert!((1.5..2.1).contains(&crossing[0].x), "{crossing:?}");
        for q in &p {
            for d in &discs {
                assert!(
                    q.dist(d.center) - d.radius >= cfg.clearance - cfg.resolution,
                    "{q:?}"
                );
            }
        }
        assert_eq!((p[0], *p.last().unwrap()), (start, goal));
    }

    #[test]
    fn a_gap_narrower_than_the_clearance_is_still_crossed() {
        // Two walls of discs 0.5 m apart at the surfaces: narrower than twice the 0.265 m
        // clearance, wider than the robot's 0.43 m.
        let mut discs = Vec::new();
        for i in 0..30 {
            let x = 0.35 + i as f64 * 0.1;
            discs.push(Circle::new(Vec2::new(x, 3.0), 0.1));
            discs.push(Circle::new(Vec2::new(-x, 3.0), 0.1));
        }
        let scene = Scene {
            circles: discs,
            ..Default::default()
        };
        let spec = LidarSpec::default();
        let base = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let mut scan = Scan::empty(&spec);
        Lidar::new(spec.clone()).cast(&spec.sensor_pose(&base), &scene, &mut scan.ranges);
        let cfg = GlobalPlannerConfig {
            clearance: 0.6,
            ..Default::default()
        };
        let bounds = Aabb::new(Vec2::new(-3.5, -1.0), Vec2::new(3.5, 7.0));
        let mut map = ScanMap::new(bounds, &cfg, 0.215, 30.0);
        map.add_scan(&scan, &base);
        let p = map
            .replan(0.0, Vec2::new(0.0, 0.0), Vec2::new(0.0, 6.0))
            .unwrap();
        assert!(p.iter().all(|q| q.x.abs() < 0.2), "{p:?}");
    }
}
