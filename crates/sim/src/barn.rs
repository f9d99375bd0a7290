//! Static BARN (Perille, Truong, Xiao, Stone, SSRR 2020): 300 Jackal worlds of 0.075 m
//! cylinders made by a cellular automaton, the task of the BARN Challenge harness, and its
//! official score.
//!
//! **Geometry.** A world is a 30 × 30 occupancy grid (`grid_N.npy`, row r, column c). Its
//! cylinders stand on a lattice of 30 columns × 64 rows at 0.15 m: grid cell (r, c) is the
//! lattice point x = −4.425 + 0.15·r, y = 5.175 + 0.15·c (lattice rows 34–63). A filled cell
//! gets a cylinder when one of its eight neighbours is empty (outside the grid counts as
//! empty): the world files leave out the cylinders buried inside an obstacle, which no
//! sensor or contact can tell from solid. Below the grid, the lattice's outer columns and its
//! bottom row are walls of cylinders that close the start area; the top is open. This rule
//! reproduces every cylinder of the organisers' 300 world files (a test checks it against
//! `barn_cylinders.csv`). Walls and obstacles are the same discs, as in Gazebo.
//!
//! **Task** (`run.py` of the BARN Challenge): the Jackal starts at (−2.25, 3) facing +y
//! ((−2, 3) before 2024: [`BarnTask::start`]), the goal is 10 m ahead; the clock starts once
//! the robot has moved 0.1 m; success within 1 m of the goal, failure at any contact, timeout
//! 100 s after the clock starts. The navigation stack has no map: the global path is
//! re-planned on what the LiDAR has seen ([`crate::mapping`]), as move_base's navfn re-plans
//! on its sensor-built global costmap in the harness.
//!
//! **Score** ([`trial_score`]): per trial `success × OT / clip(AT, k·OT, 8·OT)`, OT the
//! reference path's length over 2 m/s, AT the traversal time; k = 2 since 2024 (ceiling
//! 0.5), k = 4 in 2022–2023 (ceiling 0.25). The reference path is the dataset's `path_N.npy`
//! (grid cells), converted as the harness converts it ([`path_cell_xy`]), the start put in
//! front and the goal at the end ([`reference_path_length`]).
//!
//! The 300 worlds are shipped in `data/barn/worlds.csv` ([`WORLDS_CSV`]: grid, reference
//! path and difficulty metrics per world, with the dataset's provenance and licence beside
//! it); [`bundle_csv`] writes it from the dataset's `.npy` files, and a test checks the two
//! agree. Other worlds in the dataset's format load with [`load_dir`].

use crate::error::LoadError;
use crate::world::{MappingArea, Task, World, straight_path};
use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::Motion;
use lflh_core::{Aabb, Pose2, Vec2};
use lflh_planners::global::GlobalPlannerConfig;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Cells per side of a BARN grid.
pub const SIZE: usize = 30;
/// Lattice pitch and grid cell size (m).
pub const PITCH: f64 = 0.15;
/// Radius of every BARN cylinder (m).
pub const CYLINDER_RADIUS: f64 = 0.075;
/// Lattice x of grid row 0 (m).
pub const LATTICE_X0: f64 = -4.425;
/// Lattice y of lattice row 0, the bottom wall (m).
pub const LATTICE_Y0: f64 = 0.075;
/// The lattice row of grid column 0.
pub const GRID_ROW0: usize = 34;
/// How far from the LiDAR a return marks the global map (m): the harness's global costmap
/// `obstacle_range`.
pub const MAP_OBSTACLE_RANGE: f64 = 2.5;
/// Number of BARN worlds of the dataset.
pub const WORLDS: usize = 300;
/// The five difficulty metrics of `metrics_N.npy`, in order.
pub const METRIC_NAMES: [&str; 5] = [
    "distance_to_closest_obstacle",
    "average_visibility",
    "dispersion",
    "characteristic_dimension",
    "tortuosity",
];
/// How each metric relates to difficulty in [`BarnWorld::difficulty`]: +1 where a larger
/// value is harder (dispersion, tortuosity), −1 where it is easier (clearance, visibility,
/// the width of the passages).
pub const METRIC_SIGNS: [f64; 5] = [-1.0, -1.0, 1.0, -1.0, 1.0];

/// The shipped world table.
pub const WORLDS_CSV: &str = include_str!("../../../data/barn/worlds.csv");
/// Header of the world table.
pub const WORLDS_HEADER: &str = "world,grid,path,metrics,norm_metrics";

/// The name errors about the shipped table give.
pub fn worlds_path() -> PathBuf {
    PathBuf::from("data/barn/worlds.csv")
}

/// The organisers' test worlds: 0, 6, …, 294 (`test.sh` of the BARN Challenge).
pub fn test_world_ids() -> Vec<usize> {
    (0..WORLDS).step_by(6).collect()
}

/// A 30 × 30 occupancy grid, `cells[r][c]` as in `grid_N.npy`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Grid {
    /// Whether each cell is filled.
    pub cells: [[bool; SIZE]; SIZE],
}

impl Grid {
    /// The cylinders of the world: the walls of the start area, then the filled cells with
    /// an empty neighbour (the module's doc), row by row.
    pub fn cylinders(&self) -> Vec<Vec2> {
        let mut out = Vec::new();
        let lat = |i: usize, j: usize| {
            Vec2::new(LATTICE_X0 + PITCH * i as f64, LATTICE_Y0 + PITCH * j as f64)
        };
        for i in 0..SIZE {
            out.push(lat(i, 0));
        }
        for j in 1..GRID_ROW0 {
            out.push(lat(0, j));
            out.push(lat(SIZE - 1, j));
        }
        for r in 0..SIZE {
            for c in 0..SIZE {
                if self.cells[r][c] && self.has_empty_neighbour(r, c) {
                    out.push(lat(r, GRID_ROW0 + c));
                }
            }
        }
        out
    }

    fn has_empty_neighbour(&self, r: usize, c: usize) -> bool {
        for dr in -1i64..=1 {
            for dc in -1i64..=1 {
                if (dr, dc) == (0, 0) {
                    continue;
                }
                let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                let inside = (0..SIZE as i64).contains(&rr) && (0..SIZE as i64).contains(&cc);
                if !inside || !self.cells[rr as usize][cc as usize] {
                    return true;
                }
            }
        }
        false
    }

    /// The C-space grid of the dataset (`cspace_N.npy`): every filled cell grown by two cells
    /// in each direction (a 5 × 5 square), for the Jackal's size.
    pub fn cspace(&self) -> Grid {
        let mut out = [[false; SIZE]; SIZE];
        for r in 0..SIZE {
            for c in 0..SIZE {
                if self.cells[r][c] {
                    let cols = c.saturating_sub(2)..(c + 3).min(SIZE);
                    for row in &mut out[r.saturating_sub(2)..(r + 3).min(SIZE)] {
                        row[cols.clone()].fill(true);
                    }
                }
            }
        }
        Grid { cells: out }
    }

    /// The grid whose cylinders (by [`Grid::cylinders`]'s rule) are `cylinders`: the cells of
    /// the lattice points at or above [`GRID_ROW0`] (a cell buried inside an obstacle has no
    /// cylinder and reads as empty; its C-space is the same, since its neighbours grow over
    /// it). An error names the first cylinder off the lattice.
    pub fn from_cylinders(cylinders: &[Vec2]) -> Result<Grid, String> {
        let mut cells = [[false; SIZE]; SIZE];
        for p in cylinders {
            let i = (p.x - LATTICE_X0) / PITCH;
            let j = (p.y - LATTICE_Y0) / PITCH;
            let (ri, rj) = (i.round(), j.round());
            if (i - ri).abs() > 1e-3 || (j - rj).abs() > 1e-3 || ri < 0.0 || ri >= SIZE as f64 {
                return Err(format!(
                    "the cylinder at ({:.4}, {:.4}) is not on the BARN lattice (x = {LATTICE_X0} + 0.15·i, y = {LATTICE_Y0} + 0.15·j)",
                    p.x, p.y
                ));
            }
            let j = rj as i64 - GRID_ROW0 as i64;
            if (0..SIZE as i64).contains(&j) {
                cells[ri as usize][j as usize] = true;
            }
        }
        Ok(Grid { cells })
    }

    /// The grid as 225 hexadecimal digits, row-major, four cells a digit (most significant
    /// bit first).
    pub fn to_hex(&self) -> String {
        let bits: Vec<bool> = self.cells.iter().flatten().copied().collect();
        bits.chunks(4)
            .map(|b| {
                let v = b.iter().fold(0u32, |a, &x| (a << 1) | u32::from(x));
                char::from_digit(v, 16).expect("a nibble")
            })
            .collect()
    }

    /// The grid of [`Grid::to_hex`]'s text.
    pub fn from_hex(s: &str) -> Result<Grid, String> {
        if s.len() != SIZE * SIZE / 4 {
            return Err(format!(
                "a grid has {} hexadecimal digits, this one {}",
                SIZE * SIZE / 4,
                s.len()
            ));
        }
        let mut cells = [[false; SIZE]; SIZE];
        for (k, ch) in s.chars().enumerate() {
            let v = ch
                .to_digit(16)
                .ok_or_else(|| format!("`{ch}` is not a hexadecimal digit"))?;
            for b in 0..4 {
                let n = k * 4 + b;
                cells[n / SIZE][n % SIZE] = (v >> (3 - b)) & 1 == 1;
            }
        }
        Ok(Grid { cells })
    }
}

/// Where a world's reference path came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathSource {
    /// The dataset's `path_N.npy`.
    Dataset,
    /// Computed here ([`shortest_reference_path`]): no path file was given.
    Computed,
}

/// A BARN world: its cylinders, reference path and difficulty.
#[derive(Debug, Clone)]
pub struct BarnWorld {
    /// `N` of `world_N`, when it has one.
    pub index: Option<usize>,
    /// Name for reports (`world_N`).
    pub name: String,
    /// Cylinder centres (radius [`CYLINDER_RADIUS`]).
    pub cylinders: Vec<Vec2>,
    /// The reference path as grid cells (row, column).
    pub path: Vec<[i64; 2]>,
    /// Where the path came from.
    pub path_source: PathSource,
    /// The dataset's five difficulty metrics ([`METRIC_NAMES`]), when known.
    pub metrics: Option<[f64; 5]>,
    /// The same, z-scored over the dataset.
    pub norm_metrics: Option<[f64; 5]>,
}

impl BarnWorld {
    /// One difficulty number: the mean of the normalised metrics, each signed so that larger
    /// is harder ([`METRIC_SIGNS`]); `None` without metrics.
    pub fn difficulty(&self) -> Option<f64> {
        self.norm_metrics
            .map(|m| m.iter().zip(METRIC_SIGNS).map(|(v, s)| v * s).sum::<f64>() / 5.0)
    }

    /// The reference path's length for the task (the harness's rule; [`reference_path_length`]).
    pub fn path_length(&self, task: &BarnTask) -> f64 {
        reference_path_length(&self.path, task.start.position(), task.goal())
    }

    /// OT: the reference path's length at 2 m/s.
    pub fn optimal_time(&self, task: &BarnTask) -> f64 {
        self.path_length(task) / 2.0
    }

    /// The area of the LiDAR-built map: the cylinders, start and goal with a 1 m margin.
    pub fn map_bounds(&self, task: &BarnTask) -> Aabb {
        let (s, g) = (task.start.position(), task.goal());
        let mut lo = Vec2::new(s.x.min(g.x), s.y.min(g.y));
        let mut hi = Vec2::new(s.x.max(g.x), s.y.max(g.y));
        for p in &self.cylinders {
            lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        Aabb::new(lo - Vec2::new(1.0, 1.0), hi + Vec2::new(1.0, 1.0))
    }

    /// The world instance of a trial (BARN's worlds do not move: trials differ only by the
    /// LiDAR's noise). The first global path is the straight line to the goal, what a planner
    /// gives on an empty map; it is re-planned as the LiDAR sees the cylinders.
    pub fn instantiate(
        &self,
        task: &BarnTask,
        global: &GlobalPlannerConfig,
        inscribed: f64,
    ) -> World {
        let scripted = self
            .cylinders
            .iter()
            .map(|&c| ScriptedDisc {
                radius: CYLINDER_RADIUS,
                motion: Motion::Static(c),
            })
            .collect();
        World {
            name: self.name.clone(),
            walls: Vec::new(),
            wall_segments: Vec::new(),
            field: ObstacleField::new(scripted, None),
            task: Task {
                start: task.start,
                goal: task.goal(),
                goal_radius: task.goal_radius,
                time_limit: task.time_limit,
                global_path: straight_path(task.start.position(), task.goal(), global.spacing),
                clock_start_distance: task.clock_start_distance,
                mapping: Some(MappingArea {
                    bounds: self.map_bounds(task),
                    global: global.clone(),
                    inscribed,
                    obstacle_range: MAP_OBSTACLE_RANGE,
                }),
            },
        }
    }
}

/// The BARN Challenge task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BarnTask {
    /// Start pose: (−2.25, 3) facing +y since 2024; (−2, 3) before (and in the organisers'
    /// `report_test.py`).
    pub start: Pose2,
    /// The goal relative to the start (m).
    pub goal_offset: [f64; 2],
    /// Success radius (m).
    pub goal_radius: f64,
    /// Timeout, counted from the clock's start (s).
    pub time_limit: f64,
    /// The clock starts once the robot has moved this far (m).
    pub clock_start_distance: f64,
}

impl Default for BarnTask {
    fn default() -> Self {
        BarnTask {
            start: Pose2::new(-2.25, 3.0, std::f64::consts::FRAC_PI_2),
            goal_offset: [0.0, 10.0],
            goal_radius: 1.0,
            time_limit: 100.0,
            clock_start_distance: 0.1,
        }
    }
}

impl BarnTask {
    /// The goal position.
    pub fn goal(&self) -> Vec2 {
        self.start.position() + Vec2::new(self.goal_offset[0], self.goal_offset[1])
    }

    /// Checks the values (`barn` in messages).
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        let finite = [
            self.start.x,
            self.start.y,
            self.start.yaw,
            self.goal_offset[0],
            self.goal_offset[1],
        ]
        .iter()
        .all(|v| v.is_finite() && v.abs() <= 1e3);
        if !finite {
            return Err("barn.start and barn.goal_offset must be finite and within ±1000 m".into());
        }
        lflh_core::setting::check_range("barn.goal_radius", self.goal_radius, 1e-3, 100.0)?;
        lflh_core::setting::check_range("barn.time_limit", self.time_limit, 0.1, 1e4)?;
        lflh_core::setting::check_range(
            "barn.clock_start_distance",
            self.clock_start_distance,
            0.0,
            10.0,
        )
    }
}

/// A reference path cell's position as the harness converts it: x = 0.15·row − 4.575,
/// y = 0.15·col + 5.075. (It is a cell and a third to the lower left of the lattice point
/// of the same cell; the harness uses it only for the path's length.)
pub fn path_cell_xy(cell: [i64; 2]) -> Vec2 {
    Vec2::new(
        PITCH * cell[0] as f64 - 4.575,
        PITCH * cell[1] as f64 + 5.075,
    )
}

/// The reference path's length as the harness computes it: the start, the path's cells
/// ([`path_cell_xy`]), the goal, Euclidean segments summed.
pub fn reference_path_length(cells: &[[i64; 2]], start: Vec2, goal: Vec2) -> f64 {
    let pts: Vec<Vec2> = std::iter::once(start)
        .chain(cells.iter().map(|&c| path_cell_xy(c)))
        .chain(std::iter::once(goal))
        .collect();
    pts.windows(2).map(|w| w[0].dist(w[1])).sum()
}

/// One trial's score: `success × OT / clip(AT, k·OT, 8·OT)` with OT the optimal time and AT
/// the traversal time (s).
pub fn trial_score(success: bool, traversal: f64, optimal: f64, k: f64) -> f64 {
    // (NaN optimal times score 0 too.)
    if !success || optimal.is_nan() || optimal <= 0.0 {
        return 0.0;
    }
    optimal / traversal.clamp(k * optimal, 8.0 * optimal)
}

/// The official score of a set of BARN episodes: the mean over worlds of each world's mean
/// trial score, at k = 2 and k = 4, with 95 % intervals over the worlds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BarnScore {
    /// Worlds scored.
    pub worlds: usize,
    /// Score with k = 2 (the 2024– harness; at most 0.5).
    pub score_k2: f64,
    /// 95 % interval of `score_k2` (normal, over the per-world means, clipped to [0, 0.5]).
    pub score_k2_ci95: [f64; 2],
    /// Score with k = 4 (the 2022–2023 harness; at most 0.25).
    pub score_k4: f64,
    /// 95 % interval of `score_k4` (the same, clipped to [0, 0.25]).
    pub score_k4_ci95: [f64; 2],
    /// Mean optimal time OT over the worlds (s).
    pub optimal_time_mean: f64,
}

impl BarnScore {
    /// The score of `trials`: (world, success, traversal time, optimal time) per trial;
    /// `None` when there are none.
    pub fn of(trials: &[(String, bool, f64, f64)]) -> Option<BarnScore> {
        if trials.is_empty() {
            return None;
        }
        let mut by_world: std::collections::BTreeMap<&str, Vec<(bool, f64, f64)>> =
            Default::default();
        for (w, s, at, ot) in trials {
            by_world.entry(w).or_default().push((*s, *at, *ot));
        }
        let world_means = |k: f64| -> Vec<f64> {
            by_world
                .values()
                .map(|t| {
                    t.iter()
                        .map(|&(s, at, ot)| trial_score(s, at, ot, k))
                        .sum::<f64>()
                        / t.len() as f64
                })
                .collect()
        };
        let (k2, k4) = (world_means(2.0), world_means(4.0));
        let n = by_world.len();
        let ot = by_world.values().map(|t| t[0].2).sum::<f64>() / n as f64;
        Some(BarnScore {
            worlds: n,
            score_k2: mean(&k2),
            score_k2_ci95: interval(&k2, 2.0),
            score_k4: mean(&k4),
            score_k4_ci95: interval(&k4, 4.0),
            optimal_time_mean: ot,
        })
    }
}

fn mean(v: &[f64]) -> f64 {
    lflh_core::stats::mean_sd(v).0
}

/// mean ± 1.96 sd/√n over the worlds (the mean itself for a single value), clipped to the
/// score's range [0, 1/k]: a normal interval of a mean near 0 would otherwise reach below 0.
fn interval(v: &[f64], k: f64) -> [f64; 2] {
    let (m, sd) = lflh_core::stats::mean_sd(v);
    if v.len() < 2 {
        return [m, m];
    }
    let h = 1.959_963_984_540_054 * sd / (v.len() as f64).sqrt();
    [(m - h).max(0.0), (m + h).min(1.0 / k)]
}

/// The shortest path through the C-space grid's free cells from column 0 to the last column
/// (8-connected, no corner cutting between two filled cells), measured as
/// [`reference_path_length`] measures it, from `start` to `goal`: the reference path for
/// worlds without a path file. The dataset's generator ran A* between random open cells of
/// the first and last columns with a 45° turn limit and a penalty near obstacles, so its
/// paths are longer: on the 300 dataset worlds this one is 8 % shorter on average (22 % at
/// most; a test measures it), and a world scored on it scores lower for the same run.
/// `None` when the columns do not connect.
pub fn shortest_reference_path(cspace: &Grid, start: Vec2, goal: Vec2) -> Option<Vec<[i64; 2]>> {
    use std::cmp::Reverse;
    let n = SIZE as i64;
    let free = |r: i64, c: i64| {
        (0..n).contains(&r) && (0..n).contains(&c) && !cspace.cells[r as usize][c as usize]
    };
    // Dijkstra over cells with a virtual source (the start) and sink (the goal); costs in
    // micrometres keep the ordering exact.
    let um = |d: f64| (d * 1e6).round() as u64;
    let idx = |r: i64, c: i64| (r * n + c) as usize;
    let mut best = vec![u64::MAX; SIZE * SIZE];
    let mut prev = vec![usize::MAX; SIZE * SIZE];
    let mut heap = std::collections::BinaryHeap::new();
    for r in 0..n {
        if free(r, 0) {
            let d = um(start.dist(path_cell_xy([r, 0])));
            if d < best[idx(r, 0)] {
                best[idx(r, 0)] = d;
                heap.push(Reverse((d, idx(r, 0))));
            }
        }
    }
    let mut finish: Option<(u64, usize)> = None;
    while let Some(Reverse((d, i))) = heap.pop() {
        if d > best[i] {
            continue;
        }
        let (r, c) = ((i / SIZE) as i64, (i % SIZE) as i64);
        if c == n - 1 {
            let total = d + um(path_cell_xy([r, c]).dist(goal));
            if finish.is_none_or(|(t, _)| total < t) {
                finish = Some((total, i));
            }
        }
        if finish.is_some_and(|(t, _)| d >= t) {
            break;
        }
        for dr in -1..=1 {
            for dc in -1..=1 {
                let (rr, cc) = (r + dr, c + dc);
                if (dr, dc) == (0, 0) || !free(rr, cc) {
                    continue;
                }
                if dr != 0 && dc != 0 && !free(r + dr, c) && !free(r, c + dc) {
                    continue;
                }
                let nd = d + um(PITCH * ((dr * dr + dc * dc) as f64).sqrt());
                let j = idx(rr, cc);
                if nd < best[j] {
                    best[j] = nd;
                    prev[j] = i;
                    heap.push(Reverse((nd, j)));
                }
            }
        }
    }
    let (_, mut i) = finish?;
    let mut cells = vec![[(i / SIZE) as i64, (i % SIZE) as i64]];
    while prev[i] != usize::MAX {
        i = prev[i];
        cells.push([(i / SIZE) as i64, (i % SIZE) as i64]);
    }
    cells.reverse();
    Some(cells)
}

/// The shipped 300 worlds ([`WORLDS_CSV`]).
pub fn bundled() -> Result<Vec<BarnWorld>, LoadError> {
    parse_worlds_csv(WORLDS_CSV, &worlds_path())
}

/// Reads a world table in [`WORLDS_HEADER`]'s format (`path` names it in errors).
pub fn parse_worlds_csv(text: &str, path: &Path) -> Result<Vec<BarnWorld>, LoadError> {
    let rows = crate::dynabarn::table_rows(text, path, WORLDS_HEADER, 5)?;
    let mut out = Vec::with_capacity(rows.len());
    for row in rows {
        let at = |m: String| LoadError::at(path, row.line, m);
        let index: usize = row
            .get(0)
            .trim()
            .parse()
            .map_err(|_| at(format!("bad world index `{}`", row.get(0))))?;
        if out.len() != index {
            return Err(at(format!("expected world {}, found {index}", out.len())));
        }
        let grid = Grid::from_hex(row.get(1)).map_err(at)?;
        let cells = parse_path_text(row.get(2)).map_err(at)?;
        check_path(&cells).map_err(at)?;
        let metrics = parse_five(row.get(3)).map_err(at)?;
        let norm = parse_five(row.get(4)).map_err(at)?;
        out.push(BarnWorld {
            index: Some(index),
            name: format!("world_{index}"),
            cylinders: grid.cylinders(),
            path: cells,
            path_source: PathSource::Dataset,
            metrics: Some(metrics),
            norm_metrics: Some(norm),
        });
    }
    if out.is_empty() {
        return Err(LoadError::new(path, "the table holds no world"));
    }
    Ok(out)
}

fn parse_path_text(s: &str) -> Result<Vec<[i64; 2]>, String> {
    s.split(';')
        .map(|p| {
            let (r, c) = p
                .split_once(':')
                .ok_or_else(|| format!("bad path cell `{p}` (expected ROW:COL)"))?;
            Ok([
                r.parse().map_err(|_| format!("bad path row `{r}`"))?,
                c.parse().map_err(|_| format!("bad path column `{c}`"))?,
            ])
        })
        .collect()
}

fn parse_five(s: &str) -> Result<[f64; 5], String> {
    let v: Vec<f64> = s
        .split(' ')
        .map(|x| x.parse::<f64>().map_err(|_| format!("bad metric `{x}`")))
        .collect::<Result<_, _>>()?;
    let v: [f64; 5] = v
        .try_into()
        .map_err(|v: Vec<f64>| format!("expected 5 metrics, found {}", v.len()))?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err("a metric is not finite".into());
    }
    Ok(v)
}

/// A reference path must have a cell and stay on the grid.
fn check_path(cells: &[[i64; 2]]) -> Result<(), String> {
    if cells.is_empty() {
        return Err("the reference path is empty".into());
    }
    if let Some(c) = cells
        .iter()
        .find(|c| !(0..SIZE as i64).contains(&c[0]) || !(0..SIZE as i64).contains(&c[1]))
    {
        return Err(format!(
            "the reference path leaves the {SIZE} × {SIZE} grid at cell ({}, {})",
            c[0], c[1]
        ));
    }
    Ok(())
}

/// One world's dataset files: its grid, reference path cells, metrics and normalised metrics.
type DatasetWorld = (Grid, Vec<[i64; 2]>, [f64; 5], [f64; 5]);

/// The dataset's files of world `i` in `dir` (the layout of the BARN dataset:
/// `grid_files/grid_N.npy`, …), as a world.
fn dataset_world(dir: &Path, i: usize) -> Result<DatasetWorld, LoadError> {
    let grid_file = dir.join(format!("grid_files/grid_{i}.npy"));
    let g = crate::npy::read(&grid_file)?;
    let grid = grid_from_array(&g).map_err(|m| LoadError::new(&grid_file, m))?;
    let path_file = dir.join(format!("path_files/path_{i}.npy"));
    let cells = read_path(&path_file)?;
    let five = |f: PathBuf| -> Result<[f64; 5], LoadError> {
        let a = crate::npy::read(&f)?;
        let v: [f64; 5] = a.data.clone().try_into().map_err(|_| {
            LoadError::new(&f, format!("expected 5 metrics, found shape {:?}", a.shape))
        })?;
        Ok(v)
    };
    let m = five(dir.join(format!("metrics_files/metrics_{i}.npy")))?;
    let nm = five(dir.join(format!("norm_metrics_files/norm_metrics_{i}.npy")))?;
    Ok((grid, cells, m, nm))
}

fn grid_from_array(a: &crate::npy::NpyArray) -> Result<Grid, String> {
    if a.shape != [SIZE, SIZE] {
        return Err(format!(
            "a BARN grid is {SIZE} × {SIZE}, this one has shape {:?}",
            a.shape
        ));
    }
    let mut cells = [[false; SIZE]; SIZE];
    for (k, &v) in a.data.iter().enumerate() {
        cells[k / SIZE][k % SIZE] = match v {
            0.0 => false,
            1.0 => true,
            other => return Err(format!("grid cells are 0 or 1, found {other}")),
        };
    }
    Ok(Grid { cells })
}

/// Reads a `path_N.npy`: an (n, 2) array of (row, column) cells on the grid.
pub fn read_path(file: &Path) -> Result<Vec<[i64; 2]>, LoadError> {
    let a = crate::npy::read(file)?;
    if a.shape.len() != 2 || a.shape[1] != 2 {
        return Err(LoadError::new(
            file,
            format!(
                "a reference path is an (n, 2) array of cells, this one has shape {:?}",
                a.shape
            ),
        ));
    }
    let cells: Vec<[i64; 2]> = a
        .data
        .chunks_exact(2)
        .map(|c| [c[0] as i64, c[1] as i64])
        .collect();
    if a.data.iter().any(|v| v.fract() != 0.0) {
        return Err(LoadError::new(
            file,
            "reference path cells must be whole numbers",
        ));
    }
    check_path(&cells).map_err(|m| LoadError::new(file, m))?;
    Ok(cells)
}

/// The world table ([`WORLDS_HEADER`]) of the BARN dataset in `dir` (`grid_files/`,
/// `path_files/`, `metrics_files/`, `norm_metrics_files/`): what `data/barn/worlds.csv` holds.
/// Numbers are written as the shortest decimal that reads back to the same double.
pub fn bundle_csv(dir: &Path) -> Result<String, LoadError> {
    let mut s = String::new();
    s.push_str(WORLDS_HEADER);
    s.push('\n');
    for i in 0..WORLDS {
        let (grid, cells, m, nm) = dataset_world(dir, i)?;
        let path: Vec<String> = cells.iter().map(|c| format!("{}:{}", c[0], c[1])).collect();
        let five = |v: [f64; 5]| v.map(|x| format!("{x:?}")).join(" ");
        let _ = writeln!(
            s,
            "{i},{},{},{},{}",
            grid.to_hex(),
            path.join(";"),
            five(m),
            five(nm)
        );
    }
    Ok(s)
}

/// BARN-format worlds in `dir`: Gazebo `world_N.world` files of cylinders, each scored on
/// `path_N.npy` beside it (or in `path_files/` beside it); without one, the reference path
/// is computed ([`shortest_reference_path`]) from the cylinders, which must then sit on the
/// BARN lattice. `metrics_N.npy` and `norm_metrics_N.npy` beside it (or in
/// `metrics_files/`, `norm_metrics_files/`) are read when present.
pub fn load_dir(dir: &Path, task: &BarnTask) -> Result<Vec<BarnWorld>, LoadError> {
    let files = crate::dynabarn::world_files(dir)?;
    let lib = crate::dynabarn::KeyframeLibrary::empty();
    files
        .iter()
        .map(|f| load_world_file(f, &lib, task))
        .collect()
}

fn load_world_file(
    f: &Path,
    lib: &crate::dynabarn::KeyframeLibrary,
    task: &BarnTask,
) -> Result<BarnWorld, LoadError> {
    let wf = crate::dynabarn::load_world(f, lib)?;
    let mut cylinders = Vec::new();
    for o in &wf.obstacles {
        match o {
            crate::dynabarn::WorldObstacle::Static { circle, model } => {
                if (circle.radius - CYLINDER_RADIUS).abs() > 1e-6 {
                    return Err(LoadError::new(
                        f,
                        format!(
                            "model `{model}` has radius {} m; BARN cylinders have {CYLINDER_RADIUS} m",
                            circle.radius
                        ),
                    ));
                }
                cylinders.push(circle.center);
            }
            crate::dynabarn::WorldObstacle::Moving { model, .. } => {
                return Err(LoadError::new(
                    f,
                    format!("model `{model}` moves: a BARN world is static (use --suite dynabarn)"),
                ));
            }
        }
    }
    if !wf.walls.is_empty() || !wf.wall_segments.is_empty() {
        return Err(LoadError::new(
            f,
            "a BARN world holds only cylinders, this one has boxes",
        ));
    }
    let index = wf.index;
    let dir = f.parent().unwrap_or(Path::new("."));
    let beside = |sub: &str, stem: &str| -> Option<PathBuf> {
        let i = index?;
        [
            dir.join(format!("{stem}_{i}.npy")),
            dir.join(sub).join(format!("{stem}_{i}.npy")),
        ]
        .into_iter()
        .find(|p| p.is_file())
    };
    let (path, path_source) = match beside("path_files", "path") {
        Some(p) => (read_path(&p)?, PathSource::Dataset),
        None => {
            let grid = Grid::from_cylinders(&cylinders).map_err(|m| {
                LoadError::new(f, format!("{m}; give path_N.npy beside it to score it"))
            })?;
            let p = shortest_reference_path(&grid.cspace(), task.start.position(), task.goal())
                .ok_or_else(|| {
                    LoadError::new(
                        f,
                        "no path through the grid's C-space from its first column to its last",
                    )
                })?;
            (p, PathSource::Computed)
        }
    };
    let five = |sub: &str, stem: &str| -> Result<Option<[f64; 5]>, LoadError> {
        let Some(p) = beside(sub, stem) else {
            return Ok(None);
        };
        let a = crate::npy::read(&p)?;
        let v: [f64; 5] = a.data.clone().try_into().map_err(|_| {
            LoadError::new(&p, format!("expected 5 metrics, found shape {:?}", a.shape))
        })?;
        Ok(Some(v))
    };
    Ok(BarnWorld {
        index,
        name: wf.name(),
        cylinders,
        path,
        path_source,
        metrics: five("metrics_files", "metrics")?,
        norm_metrics: five("norm_metrics_files", "norm_metrics")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_round_trip_through_hex() {
        let mut cells = [[false; SIZE]; SIZE];
        cells[0][0] = true;
        cells[3][7] = true;
        cells[29][29] = true;
        let g = Grid { cells };
        let h = g.to_hex();
        assert_eq!(h.len(), 225);
        assert!(h.starts_with('8'));
        assert_eq!(Grid::from_hex(&h).unwrap(), g);
        assert!(Grid::from_hex("12").is_err());
        assert!(Grid::from_hex(&"g".repeat(225)).is_err());
    }

    #[test]
    fn only_cells_with_an_empty_neighbour_get_a_cylinder() {
        // A 3 × 3 block at the grid's centre: its middle cell is buried.
        let mut cells = [[false; SIZE]; SIZE];
        for row in cells.iter_mut().skip(10).take(3) {
            for c in row.iter_mut().skip(10).take(3) {
                *c = true;
            }
        }
        let g = Grid { cells };
        let walls = SIZE + 2 * (GRID_ROW0 - 1);
        let cyl = g.cylinders();
        assert_eq!(cyl.len(), walls + 8);
        let buried = Vec2::new(
            LATTICE_X0 + PITCH * 11.0,
            LATTICE_Y0 + PITCH * (GRID_ROW0 + 11) as f64,
        );
        assert!(cyl.iter().all(|p| p.dist(buried) > 1e-9));
        // Reading the cylinders back gives the block without its middle, with the same C-space.
        let back = Grid::from_cylinders(&cyl).unwrap();
        assert!(!back.cells[11][11] && back.cells[10][10]);
        assert_eq!(back.cspace(), g.cspace());
        assert!(Grid::from_cylinders(&[Vec2::new(0.01, 6.0)]).is_err());
    }

    #[test]
    fn the_score_is_the_harness_formula() {
        // OT = 5.8 s: a trial at 10 s scores 5.8/11.6 with k = 2 (clipped up to 2·OT) and
        // 5.8/23.2 with k = 4; at 30 s, 5.8/30 with either; past 8·OT, 1/8; a failure 0.
        let ot = 5.8;
        assert!((trial_score(true, 10.0, ot, 2.0) - 0.5).abs() < 1e-12);
        assert!((trial_score(true, 10.0, ot, 4.0) - 0.25).abs() < 1e-12);
        assert!((trial_score(true, 30.0, ot, 2.0) - ot / 30.0).abs() < 1e-12);
        assert!((trial_score(true, 60.0, ot, 4.0) - 0.125).abs() < 1e-12);
        assert_eq!(trial_score(false, 10.0, ot, 2.0), 0.0);
        // Two worlds: a (1 success at 20 s, 1 failure) and b (one success at 12 s, OT 6).
        let t = |w: &str, s: bool, at: f64, ot: f64| (w.to_string(), s, at, ot);
        let s = BarnScore::of(&[
            t("a", true, 20.0, ot),
            t("a", false, 50.0, ot),
            t("b", true, 12.0, 6.0),
        ])
        .unwrap();
        let a2 = (ot / 20.0 + 0.0) / 2.0;
        let b2 = 6.0 / 12.0;
        assert!((s.score_k2 - (a2 + b2) / 2.0).abs() < 1e-12);
        let a4 = (ot / 23.2) / 2.0;
        let b4 = 6.0 / 24.0;
        assert!((s.score_k4 - (a4 + b4) / 2.0).abs() < 1e-12);
        assert_eq!(s.worlds, 2);
        assert!(s.score_k2_ci95[0] < s.score_k2 && s.score_k2 < s.score_k2_ci95[1]);
        // The interval stays within the score's range: one world passed at the ceiling among
        // three failed has a normal interval from below 0 to above 1/k.
        let s = BarnScore::of(&[
            t("a", true, 1.0, ot),
            t("b", false, 50.0, ot),
            t("c", false, 50.0, ot),
            t("d", false, 50.0, ot),
        ])
        .unwrap();
        assert_eq!(s.score_k2_ci95[0], 0.0);
        assert_eq!(s.score_k4_ci95[0], 0.0);
        assert!(s.score_k2 > 0.0 && s.score_k2_ci95[1] <= 0.5);
    }

    #[test]
    fn path_length_follows_the_harness_conversion() {
        // Cells (0,0) and (0,1): (−4.575, 5.075) and (−4.575, 5.225).
        let start = Vec2::new(-4.575, 2.075);
        let goal = Vec2::new(-4.575, 9.225);
        let l = reference_path_length(&[[0, 0], [0, 0], [0, 1]], start, goal);
        assert!((l - (3.0 + 0.15 + 4.0)).abs() < 1e-12, "{l}");
    }

    #[test]
    fn the_shortest_reference_path_is_shortest() {
        // An empty C-space: the best path runs straight up the column nearest the line.
        let empty = Grid {
            cells: [[false; SIZE]; SIZE],
        };
        let task = BarnTask::default();
        let p = shortest_reference_path(&empty, task.start.position(), task.goal()).unwrap();
        assert_eq!(p.first().unwrap()[1], 0);
        assert_eq!(p.last().unwrap()[1], SIZE as i64 - 1);
        let l = reference_path_length(&p, task.start.position(), task.goal());
        // Brute force over straight columns: none is shorter.
        let best = (0..SIZE as i64)
            .map(|r| {
                let cells: Vec<[i64; 2]> = (0..SIZE as i64).map(|c| [r, c]).collect();
                reference_path_length(&cells, task.start.position(), task.goal())
            })
            .fold(f64::INFINITY, f64::min);
        assert!(l <= best + 1e-9, "{l} {best}");
        // A full wall across the grid leaves no path.
        let mut wall = [[false; SIZE]; SIZE];
        for row in wall.iter_mut() {
            row[15] = true;
        }
        assert!(
            shortest_reference_path(&Grid { cells: wall }, task.start.position(), task.goal())
                .is_none()
        );
    }
}
