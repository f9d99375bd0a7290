//! DWA as the authors ran it: ROS `base_local_planner/TrajectoryPlannerROS` with `dwa: true`.
//!
//! Each control cycle:
//! 1. fold the scan into the rolling costmap; prune the global path to the part ahead of the
//!    robot (from the first point within 1 m); compute the path and goal distance maps;
//! 2. sample the dynamic window reachable in one control period, `vx_samples` forward speeds
//!    × (vθ = 0 plus `vtheta_samples − 1` turn rates), then `vtheta_samples` in-place
//!    rotations;
//! 3. roll each sample out for `sim_time` with the speed ramping towards it at the
//!    acceleration limits, checking the padded footprint's outline against the costmap at
//!    every step and keeping the largest cell cost;
//! 4. score `pdist·path_dist + gdist·goal_dist + occdist·occ_cost` at the trajectory's last
//!    checked point, take the cheapest, and command its *sample* velocity;
//! 5. with nothing valid, back up at `escape_vel` (even through obstacles, as ROS does).
//!
//! TrajectoryPlanner quirks reproduced on purpose (see the README): the angular step count
//! lacks the factor `sim_time`; only the poses before each step are checked, never the final
//! one; path/goal distances come from the last checked point only; in-place rotations are
//! gated by `stuck_left` when turning *right* (negative vθ) and vice versa; the θ samples start
//! at the window minimum and never reach its maximum; distances are in cells scaled by the
//! resolution (`meter_scoring`), while the occupancy term is the raw 0–252 cell cost.

use crate::costmap::{Costmap, CostmapConfig, LETHAL, NO_INFORMATION};
use crate::mapgrid::{GridIndex, MapGrid, Passable, path_cells, walk_line_with};
use crate::{LocalPlanner, Observation};
use lflh_core::{Pose2, Twist, Vec2, wrap_angle};
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

// The outline checks test `cost >= LETHAL` for "lethal or unknown".
const _: () = assert!(NO_INFORMATION > LETHAL);

/// TrajectoryPlannerROS parameters (the paper's limits, the authors' harness otherwise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DwaConfig {
    /// Largest forward speed (m/s).
    pub max_vel_x: f64,
    /// Smallest forward speed of a forward sample (m/s).
    pub min_vel_x: f64,
    /// Largest |yaw rate| (rad/s).
    pub max_vel_theta: f64,
    /// Smallest |yaw rate| of an in-place rotation (rad/s).
    pub min_in_place_vel_theta: f64,
    /// Linear acceleration limit (m/s²).
    pub acc_lim_x: f64,
    /// Angular acceleration limit (rad/s²).
    pub acc_lim_theta: f64,
    /// Forward speed samples.
    pub vx_samples: usize,
    /// Turn-rate samples.
    pub vtheta_samples: usize,
    /// Rollout horizon (s).
    pub sim_time: f64,
    /// Rollout step length (m).
    pub sim_granularity: f64,
    /// Rollout step angle (rad).
    pub angular_sim_granularity: f64,
    /// Control rate (Hz): sets the dynamic window's period.
    pub controller_frequency: f64,
    /// Weight of the distance to the global path.
    pub pdist_scale: f64,
    /// Weight of the distance to the local goal.
    pub gdist_scale: f64,
    /// Weight of the largest cell cost along the trajectory.
    pub occdist_scale: f64,
    /// Scale the distance weights by the resolution, so they count metres.
    pub meter_scoring: bool,
    /// Look-ahead of the in-place rotation test (m).
    pub heading_lookahead: f64,
    /// Back-up speed when nothing is valid (m/s).
    pub escape_vel: f64,
    /// Travel that resets the oscillation flags (m).
    pub oscillation_reset_dist: f64,
    /// Travel that ends an escape (m).
    pub escape_reset_dist: f64,
    /// Rotation that ends an escape (rad).
    pub escape_reset_theta: f64,
    /// Global path points before the first one within this distance are pruned (m).
    pub prune_distance: f64,
    /// The local costmap.
    pub costmap: CostmapConfig,
}

impl DwaConfig {
    /// Checks the values (`planners.dwa` in messages): signs, non-zero steps, and at most
    /// 10,000 rollout steps per sample and 1,000 samples per axis, so that a control cycle's
    /// work is bounded.
    pub fn validate(&self) -> Result<(), crate::InvalidSetting> {
        use crate::{check_count as n, check_range as r};
        r("planners.dwa.max_vel_x", self.max_vel_x, 1e-6, 100.0)?;
        r("planners.dwa.min_vel_x", self.min_vel_x, 0.0, 100.0)?;
        if self.min_vel_x > self.max_vel_x {
            return Err(format!(
                "planners.dwa.min_vel_x ({}) must not exceed max_vel_x ({})",
                self.min_vel_x, self.max_vel_x
            )
            .into());
        }
        r(
            "planners.dwa.max_vel_theta",
            self.max_vel_theta,
            1e-6,
            100.0,
        )?;
        r(
            "planners.dwa.min_in_place_vel_theta",
            self.min_in_place_vel_theta,
            0.0,
            self.max_vel_theta,
        )?;
        r("planners.dwa.acc_lim_x", self.acc_lim_x, 1e-6, 1e6)?;
        r("planners.dwa.acc_lim_theta", self.acc_lim_theta, 1e-6, 1e6)?;
        n("planners.dwa.vx_samples", self.vx_samples, 1, 1000)?;
        n("planners.dwa.vtheta_samples", self.vtheta_samples, 1, 1000)?;
        r("planners.dwa.sim_time", self.sim_time, 1e-3, 60.0)?;
        r(
            "planners.dwa.sim_granularity",
            self.sim_granularity,
            1e-4,
            10.0,
        )?;
        r(
            "planners.dwa.angular_sim_granularity",
            self.angular_sim_granularity,
            1e-4,
            10.0,
        )?;
        // The longest rollout: full speed (or full turn) over sim_time at the granularity.
        let steps = (self.sim_time * self.max_vel_x / self.sim_granularity)
            .max(self.sim_time * self.max_vel_theta / self.angular_sim_granularity);
        if steps > 10_000.0 {
            return Err(format!(
                "planners.dwa: sim_time / sim_granularity gives {steps:.0} rollout steps per sample (at most 10000)"
            ).into());
        }
        r(
            "planners.dwa.controller_frequency",
            self.controller_frequency,
            1e-3,
            1e3,
        )?;
        for (k, v) in [
            ("pdist_scale", self.pdist_scale),
            ("gdist_scale", self.gdist_scale),
            ("occdist_scale", self.occdist_scale),
            ("heading_lookahead", self.heading_lookahead),
            ("oscillation_reset_dist", self.oscillation_reset_dist),
            ("escape_reset_dist", self.escape_reset_dist),
            ("escape_reset_theta", self.escape_reset_theta),
            ("prune_distance", self.prune_distance),
        ] {
            r(&format!("planners.dwa.{k}"), v, 0.0, 1e6)?;
        }
        r("planners.dwa.escape_vel", self.escape_vel, -100.0, 0.0)?;
        self.costmap.validate("planners.dwa.costmap")
    }
}

impl Default for DwaConfig {
    fn default() -> Self {
        DwaConfig {
            max_vel_x: 1.0,
            min_vel_x: 0.1,
            max_vel_theta: 1.57,
            min_in_place_vel_theta: 0.314,
            acc_lim_x: 10.0,
            acc_lim_theta: 20.0,
            vx_samples: 12,
            vtheta_samples: 40,
            sim_time: 2.0,
            sim_granularity: 0.02,
            angular_sim_granularity: 0.02,
            controller_frequency: 20.0,
            pdist_scale: 0.75,
            gdist_scale: 1.0,
            occdist_scale: 0.1,
            meter_scoring: true,
            heading_lookahead: 0.325,
            escape_vel: -0.5,
            oscillation_reset_dist: 0.05,
            escape_reset_dist: 0.1,
            escape_reset_theta: 0.1,
            prune_distance: 1.0,
            costmap: CostmapConfig::default(),
        }
    }
}

/// How a trajectory sample scored, as a case to match on ([`Score::verdict`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Scored to its end: the weighted path, goal and occupancy cost (≥ 0).
    Cost(f64),
    /// The footprint is in collision, or the rollout left the costmap (TrajectoryPlanner's −1).
    Invalid,
    /// The rollout reached a cell from which neither the path nor the goal can be reached
    /// (TrajectoryPlanner's −2).
    Unreachable,
    /// Abandoned once it was sure to cost more than the best sample so far: it cannot be
    /// chosen, so the choice is an exhaustive search's.
    Abandoned,
}

/// A sample's score in one number, as TrajectoryPlanner keeps it (a cost ≥ 0, −1, −2, or +∞
/// for an abandoned sample): the choice compares these numbers directly (with the rollout
/// returning the enum instead, a control cycle took 0.1 % more instructions and measured 4 %
/// longer here). Read it through [`Score::verdict`] or [`Score::cost`]; the sentinels stay
/// inside this module.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score(f64);

impl Score {
    const INVALID: Score = Score(-1.0);
    const UNREACHABLE: Score = Score(-2.0);
    const ABANDONED: Score = Score(f64::INFINITY);

    /// The case.
    pub fn verdict(self) -> Verdict {
        match self.0 {
            -1.0 => Verdict::Invalid,
            -2.0 => Verdict::Unreachable,
            f64::INFINITY => Verdict::Abandoned,
            c => Verdict::Cost(c),
        }
    }

    /// The cost of a sample scored to its end; `None` for an invalid, unreachable or
    /// abandoned one.
    pub fn cost(self) -> Option<f64> {
        match self.verdict() {
            Verdict::Cost(c) => Some(c),
            _ => None,
        }
    }

    /// Whether the sample may be chosen (TrajectoryPlanner's cost ≥ 0; an abandoned sample
    /// counts, and with its +∞ never wins).
    fn valid(self) -> bool {
        self.0 >= 0.0
    }
}

/// A scored trajectory sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Commanded forward speed.
    pub vx: f64,
    /// Commanded yaw rate.
    pub vtheta: f64,
    /// How it scored.
    pub score: Score,
    /// Last checked pose.
    pub end: Pose2,
}

/// Everything a rollout reads.
pub struct Scorer<'a> {
    /// Parameters.
    pub cfg: &'a DwaConfig,
    /// The costmap.
    pub costmap: &'a Costmap,
    /// Path distance map.
    pub path_map: &'a MapGrid,
    /// Goal distance map.
    pub goal_map: &'a MapGrid,
    /// Per cell (row-major): the largest cost in the square of cells that can hold the
    /// footprint outline of a pose in this cell, or [`NO_INFORMATION`] where that square
    /// leaves the map (or the cell is not one the cycle reads). The outline of a pose in a
    /// cell whose value is below [`LETHAL`] and does not exceed the rollout's occupancy so
    /// far touches no lethal cell and cannot raise the occupancy, so it need not be traced
    /// ([`DwaPlanner`] computes it each cycle with a separable running maximum).
    pub near: &'a [u8],
    /// [`Scorer::near`] over the smaller rectangles that hold the outline of a heading within
    /// 22.5° of the x axis and of the y axis ([`axis_reach`]), if kept.
    near_axes: Option<[&'a [u8]; 2]>,
    /// Padded half extents of the footprint (m).
    half: (f64, f64),
    /// Edge costs already traced this cycle, if kept.
    memo: Option<&'a EdgeMemo>,
    /// Skip the outlines [`Scorer::near`] rules out and reuse an outline edge whose corner
    /// cells did not change (off: every outline traced afresh, the plain computation the
    /// equivalence test compares with).
    shortcuts: bool,
}

/// The cost of every outline edge traced in one control cycle, by its two corner cells: all
/// rollouts of a cycle start at the robot's pose and neighbouring samples stay within a cell
/// of each other for much of their length, so their outlines share edges. Open addressing
/// over a fixed table (cleared each cycle); a slot holds an occupied bit, the key (two cell
/// indices of 24 bits; the costmap has at most 4000² < 2²⁴ cells) and the cost + 1 (9 bits).
/// A key that finds no free slot within a few probes is traced and not stored.
struct EdgeMemo {
    slots: Vec<std::cell::Cell<u64>>,
}

impl EdgeMemo {
    const BITS: u32 = 14;
    const PROBES: usize = 8;
    const OCCUPIED: u64 = 1 << 63;

    fn new() -> Self {
        EdgeMemo {
            slots: (0..1usize << Self::BITS)
                .map(|_| std::cell::Cell::new(0))
                .collect(),
        }
    }

    fn clear(&mut self) {
        for s in &mut self.slots {
            *s.get_mut() = 0;
        }
    }

    /// The cost stored under `key`, or `trace()`'s, stored if there is room.
    #[inline]
    fn get_or(&self, key: u64, trace: impl FnOnce() -> f64) -> f64 {
        let mask = self.slots.len() - 1;
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - Self::BITS)) as usize;
        for _ in 0..Self::PROBES {
            let s = self.slots[i].get();
            if s == 0 {
                let v = trace();
                // Costs are −1 … 253: stored + 1 in nine bits.
                self.slots[i].set(Self::OCCUPIED | key << 9 | (v + 1.0) as u64);
                return v;
            }
            if (s >> 9) & ((1 << 48) - 1) == key {
                return (s & 0x1ff) as f64 - 1.0;
            }
            i = (i + 1) & mask;
        }
        trace()
    }
}

/// `buf[i]` becomes the largest of `buf[i]`, `buf[i + step]`, …, `buf[i + (k − 1)·step]`
/// for every `i` whose window lies in `buf` (the other values are left meaningless): windows
/// of 2, 4, … up to the largest power of two p ≤ k by doubling, then two windows of p that
/// overlap to cover k. Each pass is one element-wise maximum of the buffer with itself
/// shifted, which the compiler vectorises; `tmp` is reused.
fn window_max(buf: &mut Vec<u8>, tmp: &mut Vec<u8>, step: usize, k: usize) {
    let shifted_max = |from: &[u8], to: &mut Vec<u8>, by: usize| {
        let len = from.len().saturating_sub(by);
        to.clear();
        let ahead = from.get(by..).unwrap_or(&[]);
        to.extend(from[..len].iter().zip(ahead).map(|(&a, &b)| a.max(b)));
    };
    let mut p = 1;
    while 2 * p <= k {
        shifted_max(buf, tmp, p * step);
        std::mem::swap(buf, tmp);
        p *= 2;
    }
    if p < k {
        shifted_max(buf, tmp, (k - p) * step);
        std::mem::swap(buf, tmp);
    }
}

/// Per cell of `region` (inclusive cell bounds) of the `n` × `n` grid `costs`: the largest
/// cost in the rectangle of (2·rx + 1) × (2·ry + 1) cells centred on it, or
/// [`NO_INFORMATION`] where the rectangle leaves the grid and for every other cell: a running
/// maximum along the rows, then along the columns ([`window_max`]: ⌈log₂ k⌉ vectorised
/// passes each).
fn near_map(
    costs: &[u8],
    n: usize,
    region: [usize; 4],
    (rx, ry): (usize, usize),
    (block, scratch): (&mut Vec<u8>, &mut Vec<u8>),
    out: &mut Vec<u8>,
) {
    out.clear();
    out.resize(n * n, NO_INFORMATION);
    // Cells whose rectangle lies on the grid.
    let [x0, y0, x1, y1] = [
        region[0].max(rx),
        region[1].max(ry),
        region[2].min(n.saturating_sub(rx + 1)),
        region[3].min(n.saturating_sub(ry + 1)),
    ];
    // (A rectangle wider than the grid leaves x0 > x1 or y0 > y1.)
    if x0 > x1 || y0 > y1 {
        return;
    }
    // The block of cells the rectangles cover, row by row; its running maximum along the
    // rows (step 1), then along the columns (step one row). A window that runs past a row's
    // end gives a value no output reads.
    let width = x1 - x0 + 1 + 2 * rx;
    block.clear();
    for y in y0 - ry..=y1 + ry {
        block.extend_from_slice(&costs[y * n + x0 - rx..=y * n + x1 + rx]);
    }
    window_max(block, scratch, 1, 2 * rx + 1);
    window_max(block, scratch, width, 2 * ry + 1);
    for (k, y) in (y0..=y1).enumerate() {
        out[y * n + x0..=y * n + x1].copy_from_slice(&block[k * width..k * width + x1 - x0 + 1]);
    }
}

/// The corner cells of the footprint outline a rollout checked last, and each edge's cost
/// (edge i joins corners i and i + 1); no corner matches at first.
#[derive(Debug, Clone, Copy)]
struct OutlineCache {
    corners: [(usize, usize); 4],
    edges: [f64; 4],
}

impl Default for OutlineCache {
    fn default() -> Self {
        OutlineCache {
            corners: [(usize::MAX, usize::MAX); 4],
            edges: [0.0; 4],
        }
    }
}

/// Cells from a footprint's centre cell to its farthest outline cell, at most: a corner lies
/// within the circumscribed radius R of the centre, so along each axis its cell is at most
/// ⌈R / resolution⌉ cells from the centre's, and the outline's cells lie between its corners'.
/// ⌊R / resolution⌋ + 1 is that or one more where R / resolution is whole, which covers the
/// rounding of the corner's coordinates and of a rollout's heading (a few ulps) there.
fn footprint_reach(cfg: &DwaConfig, costmap: &Costmap) -> usize {
    cells_beyond(cfg.costmap.circumscribed_radius(), costmap.resolution())
}

/// ⌊d / resolution⌋ + 1 (see [`footprint_reach`]).
fn cells_beyond(d: f64, resolution: f64) -> usize {
    (d / resolution + 1e-6).floor() as usize + 1
}

/// sin 22.5°: a heading (cos θ, sin θ) with |sin θ| at most this is within 22.5° of the x
/// axis, one with |cos θ| at most this within 22.5° of the y axis.
const AXIS_SIN: f64 = 0.382_683_432_365_089_8;

/// The half extents, in cells along and across the axis (as [`footprint_reach`]), of the
/// rectangle that holds the outline of every heading within 22.5° of an axis: a corner's
/// offset along the axis is |cos θ|·hx + |sin θ|·hy at most, which grows with |θ| up to
/// atan(hy / hx) and so is largest at the bin's edge (or at that angle, if it lies inside);
/// across, |sin θ|·hx + |cos θ|·hy, bounded with |cos θ| ≤ 1. Never more than the square's.
fn axis_reach(cfg: &DwaConfig, costmap: &Costmap) -> (usize, usize) {
    let (hx, hy) = cfg.costmap.padded_half_extents();
    let (s0, c0) = (AXIS_SIN, (1.0 - AXIS_SIN * AXIS_SIN).sqrt());
    let along = if hy / hx < s0 / c0 {
        // The corner's largest offset, at atan(hy / hx), lies inside the bin.
        hx.hypot(hy)
    } else {
        c0 * hx + s0 * hy
    };
    let across = s0 * hx + hy;
    let (res, r) = (costmap.resolution(), footprint_reach(cfg, costmap));
    (
        cells_beyond(along, res).min(r),
        cells_beyond(across, res).min(r),
    )
}

impl<'a> Scorer<'a> {
    /// A scorer over the given maps.
    pub fn new(
        cfg: &'a DwaConfig,
        costmap: &'a Costmap,
        path_map: &'a MapGrid,
        goal_map: &'a MapGrid,
        near: &'a [u8],
    ) -> Self {
        Scorer {
            cfg,
            costmap,
            path_map,
            goal_map,
            near,
            near_axes: None,
            half: cfg.costmap.padded_half_extents(),
            shortcuts: true,
            memo: None,
        }
    }

    /// Cost of the padded footprint at `pose`: the largest cell cost under its outline, or
    /// −1 when the outline touches a lethal or unknown cell.
    /// `heading` is the unit vector (cos θ, sin θ) of the pose's yaw.
    pub fn footprint_cost(&self, p: Vec2, heading: Vec2) -> f64 {
        self.trace_outline(p, heading, &mut OutlineCache::default())
    }

    /// The footprint's cost, traced along its outline, reusing the edges of the outline
    /// `cache` last held: an edge's cells are the Bresenham line between its two corner
    /// cells, so an edge whose corner cells are unchanged costs what it cost before (exact,
    /// not an approximation). A rollout step moves the corners by less than a cell, so most
    /// edges repeat.
    fn trace_outline(&self, p: Vec2, heading: Vec2, cache: &mut OutlineCache) -> f64 {
        let (hx, hy) = self.half;
        let (fwd, left) = (heading * hx, heading.perp() * hy);
        let points = [
            p + fwd + left,
            p - fwd + left,
            p - fwd - left,
            p + fwd - left,
        ];
        let mut corners = [(0, 0); 4];
        for (c, &q) in corners.iter_mut().zip(&points) {
            match self.costmap.world_to_map(q) {
                Some(m) => *c = m,
                None => {
                    // An edge off the map is an edge on a lethal cell.
                    *cache = OutlineCache::default();
                    return -1.0;
                }
            }
        }
        let mut worst = 0.0f64;
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            let v = if cache.corners[i] == a && cache.corners[(i + 1) % 4] == b {
                cache.edges[i]
            } else {
                self.memo_line_cost(a, b)
            };
            if v < 0.0 {
                *cache = OutlineCache::default();
                return -1.0;
            }
            cache.edges[i] = v;
            worst = worst.max(v);
        }
        cache.corners = corners;
        worst
    }

    /// [`Scorer::line_cost`] through the cycle's memo of edges ([`EdgeMemo`]), when it has
    /// one.
    fn memo_line_cost(&self, a: (usize, usize), b: (usize, usize)) -> f64 {
        let Some(memo) = self.memo else {
            return self.line_cost(a, b);
        };
        let n = self.costmap.size_cells();
        let key = ((a.1 * n + a.0) as u64) << 24 | (b.1 * n + b.0) as u64;
        memo.get_or(key, || self.line_cost(a, b))
    }

    /// Largest cost of the cells on the Bresenham line between two cells, −1 on a
    /// lethal/unknown cell.
    fn line_cost(&self, ca: (usize, usize), cb: (usize, usize)) -> f64 {
        let costs = self.costmap.costs();
        let n = self.costmap.size_cells() as i64;
        let mut worst = 0u8;
        // Walk the cell index itself: both ends are on the map, so every cell between is,
        // and the index is the cell.
        let (a, b) = ((ca.0 as i64, ca.1 as i64), (cb.0 as i64, cb.1 as i64));
        let start = GridIndex {
            index: a.1 * n + a.0,
            row: n,
        };
        let walk = walk_line_with(a, b, start, |at| {
            let c = costs[at.index as usize];
            // LETHAL and NO_INFORMATION are the two largest costs.
            if c >= LETHAL {
                return ControlFlow::Break(());
            }
            worst = worst.max(c);
            ControlFlow::Continue(())
        });
        if walk.is_break() { -1.0 } else { worst as f64 }
    }

    /// `generateTrajectory`: rolls the sample out from `pose` at velocity `vel` and scores it.
    /// The rollout stops early, with cost +∞, once its cost is sure to exceed `prune_above`
    /// (the occupancy term alone never decreases, and the distance terms are ≥ 0): such a
    /// sample cannot be chosen, so the choice is exactly what a full rollout would give.
    pub fn rollout(
        &self,
        pose: Pose2,
        vel: Twist,
        vx_samp: f64,
        vtheta_samp: f64,
        prune_above: f64,
    ) -> Sample {
        let cfg = self.cfg;
        let steps = ((vx_samp.abs() * cfg.sim_time / cfg.sim_granularity)
            .max(vtheta_samp.abs() / cfg.angular_sim_granularity)
            + 0.5) as usize;
        let steps = steps.max(1);
        let dt = cfg.sim_time / steps as f64;
        let (mut x, mut y, mut th) = (pose.x, pose.y, pose.yaw);
        let (mut c, mut s) = (th.cos(), th.sin());
        let (mut vx, mut vth) = (vel.v, vel.omega);
        let (mut path_dist, mut goal_dist, mut occ) = (0.0, 0.0, 0.0f64);
        let impossible = self.path_map.blocked();
        let mut end = pose;
        // (Δθ, cos Δθ, sin Δθ) of the last step.
        let mut rot = (f64::NAN, 1.0, 0.0);
        let mut outline = OutlineCache::default();
        let n = self.costmap.size_cells();
        for _ in 0..steps {
            if !self.shortcuts {
                outline = OutlineCache::default();
            }
            let here = Pose2::new(x, y, th);
            let Some(cell) = self.costmap.world_to_map(Vec2::new(x, y)) else {
                return Sample {
                    vx: vx_samp,
                    vtheta: vtheta_samp,
                    score: Score::INVALID,
                    end,
                };
            };
            // Exact shortcut: nothing near enough to touch the outline is lethal or costs
            // more than the rollout has already met. (The occupancy so far can be lethal: the
            // centre cell counts, and a small obstacle can lie inside the outline.)
            let near = match self.near_axes {
                Some([along_x, _]) if s.abs() <= AXIS_SIN => along_x,
                Some([_, along_y]) if c.abs() <= AXIS_SIN => along_y,
                _ => self.near,
            }[cell.1 * n + cell.0];
            let fc = if self.shortcuts && near < LETHAL && near as f64 <= occ {
                0.0
            } else {
                self.trace_outline(Vec2::new(x, y), Vec2::new(c, s), &mut outline)
            };
            if fc < 0.0 {
                return Sample {
                    vx: vx_samp,
                    vtheta: vtheta_samp,
                    score: Score::INVALID,
                    end,
                };
            }
            occ = occ.max(fc).max(self.costmap.cost(cell.0, cell.1) as f64);
            if cfg.occdist_scale * occ > prune_above {
                return Sample {
                    vx: vx_samp,
                    vtheta: vtheta_samp,
                    score: Score::ABANDONED,
                    end,
                };
            }
            path_dist = self.path_map.get(cell.0, cell.1);
            goal_dist = self.goal_map.get(cell.0, cell.1);
            if impossible <= goal_dist || impossible <= path_dist {
                return Sample {
                    vx: vx_samp,
                    vtheta: vtheta_samp,
                    score: Score::UNREACHABLE,
                    end,
                };
            }
            end = here;
            vx = ramp(vx_samp, vx, cfg.acc_lim_x, dt);
            vth = ramp(vtheta_samp, vth, cfg.acc_lim_theta, dt);
            x += vx * c * dt;
            y += vx * s * dt;
            // Rotate (cos θ, sin θ) by Δθ: the rollout's trigonometry was most of its cost,
            // and Δθ is almost always below 0.05 rad, where the series is exact to 1e-12.
            let a = vth * dt;
            th += a;
            if a.abs() < 0.1 {
                // Once the turn rate has ramped to its sample, the step rotation repeats.
                if a != rot.0 {
                    let a2 = a * a;
                    rot = (
                        a,
                        1.0 - a2 * (0.5 - a2 / 24.0),
                        a * (1.0 - a2 * (1.0 / 6.0 - a2 / 120.0)),
                    );
                }
                let (ca, sa) = (rot.1, rot.2);
                (c, s) = (c * ca - s * sa, s * ca + c * sa);
            } else {
                (s, c) = th.sin_cos();
            }
        }
        let cost = trajectory_cost(cfg, self.costmap.resolution(), path_dist, goal_dist, occ);
        Sample {
            vx: vx_samp,
            vtheta: vtheta_samp,
            score: Score(cost),
            end,
        }
    }
}

/// The cost of a trajectory scored to its end (TrajectoryPlanner's three critics):
/// `pdist_scale` × the path distance and `gdist_scale` × the goal distance of its last checked
/// cell (in cells, or in metres with `meter_scoring`, `resolution` m per cell), plus
/// `occdist_scale` × the largest cell cost under the footprint along it (0–252; a lethal cell
/// makes the trajectory invalid instead).
fn trajectory_cost(
    cfg: &DwaConfig,
    resolution: f64,
    path_dist: f64,
    goal_dist: f64,
    occupancy: f64,
) -> f64 {
    let scale = if cfg.meter_scoring { resolution } else { 1.0 };
    cfg.pdist_scale * scale * path_dist
        + cfg.gdist_scale * scale * goal_dist
        + cfg.occdist_scale * occupancy
}

/// `computeNewVelocity`: one acceleration-limited step from `v` towards `target`.
#[inline]
fn ramp(target: f64, v: f64, acc: f64, dt: f64) -> f64 {
    if (target - v).abs() < acc * dt {
        target
    } else if target > v {
        v + acc * dt
    } else {
        v - acc * dt
    }
}

/// The dynamic window for one control period: (min_vx, max_vx, min_vθ, max_vθ).
pub fn dynamic_window(
    cfg: &DwaConfig,
    vel: Twist,
    dist_to_goal: Option<f64>,
) -> (f64, f64, f64, f64) {
    let period = 1.0 / cfg.controller_frequency;
    let mut max_vel_x = cfg.max_vel_x;
    if let Some(d) = dist_to_goal {
        max_vel_x = max_vel_x.min(d / cfg.sim_time);
    }
    let max_vx = (max_vel_x.min(vel.v + cfg.acc_lim_x * period)).max(cfg.min_vel_x);
    let min_vx = cfg.min_vel_x.max(vel.v - cfg.acc_lim_x * period);
    let max_vth = cfg
        .max_vel_theta
        .min(vel.omega + cfg.acc_lim_theta * period);
    let min_vth = (-cfg.max_vel_theta).max(vel.omega - cfg.acc_lim_theta * period);
    (min_vx, max_vx, min_vth, max_vth)
}

/// The DWA local planner.
pub struct DwaPlanner {
    cfg: DwaConfig,
    costmap: Costmap,
    path_map: MapGrid,
    goal_map: MapGrid,
    within_robot: Vec<bool>,
    /// The cells the distance maps may enter, shared by both.
    passable: Passable,
    near: Vec<u8>,
    /// [`Scorer::near`] over the x axis's and the y axis's rectangles.
    near_axes: [Vec<u8>; 2],
    /// The cycle's edge memo.
    memo: EdgeMemo,
    /// Scratch for [`DwaPlanner::compute_near`].
    block: Vec<u8>,
    scratch: Vec<u8>,
    rotating_left: bool,
    rotating_right: bool,
    stuck_left: bool,
    stuck_right: bool,
    prev: Vec2,
    escaping: bool,
    escape_pose: Pose2,
    /// The samples of the last cycle (for plots and tests).
    last_samples: Vec<Sample>,
    /// Run the plain computation instead of the exact shortcuts (for the equivalence test).
    reference: bool,
    /// Abandon a rollout once it cannot beat the best sample so far (off: every rollout runs
    /// to its end, the exhaustive search the pruning test compares with).
    prune: bool,
}

impl DwaPlanner {
    /// A planner with the given parameters. Panics with the validation message on a config
    /// that [`DwaConfig::validate`] refuses; [`DwaPlanner::try_new`] returns it instead.
    pub fn new(cfg: DwaConfig) -> Self {
        Self::try_new(cfg).unwrap_or_else(|e| panic!("invalid DWA config: {e}"))
    }

    /// [`DwaPlanner::new`], with an invalid config returned as its validation message.
    pub fn try_new(cfg: DwaConfig) -> Result<Self, crate::InvalidSetting> {
        cfg.validate()?;
        Ok(DwaPlanner {
            costmap: Costmap::new(cfg.costmap.clone()),
            cfg,
            path_map: MapGrid::default(),
            goal_map: MapGrid::default(),
            within_robot: Vec::new(),
            passable: Passable::default(),
            near: Vec::new(),
            near_axes: [Vec::new(), Vec::new()],
            memo: EdgeMemo::new(),
            block: Vec::new(),
            scratch: Vec::new(),
            rotating_left: false,
            rotating_right: false,
            stuck_left: false,
            stuck_right: false,
            prev: Vec2::ZERO,
            escaping: false,
            escape_pose: Pose2::default(),
            last_samples: Vec::new(),
            reference: false,
            prune: true,
        })
    }

    /// The costmap as of the last cycle.
    pub fn costmap(&self) -> &Costmap {
        &self.costmap
    }

    /// The samples scored in the last cycle.
    pub fn last_samples(&self) -> &[Sample] {
        &self.last_samples
    }

    /// [`Scorer::near`] for the cells of `region` (inclusive cell bounds; every other cell
    /// gets [`NO_INFORMATION`], which only means its outline is traced), over the square of
    /// [`footprint_reach`] and over the two axes' rectangles of [`axis_reach`].
    fn compute_near(&mut self, region: [usize; 4]) {
        let r = footprint_reach(&self.cfg, &self.costmap);
        let (along, across) = axis_reach(&self.cfg, &self.costmap);
        let (costs, n) = (self.costmap.costs(), self.costmap.size_cells());
        let [along_x, along_y] = &mut self.near_axes;
        for (out, reach) in [
            (&mut self.near, (r, r)),
            (along_x, (along, across)),
            (along_y, (across, along)),
        ] {
            near_map(
                costs,
                n,
                region,
                reach,
                (&mut self.block, &mut self.scratch),
                out,
            );
        }
    }

    /// The distance maps, and [`Scorer::near`] for the cells a cycle at `pose` reads: its
    /// rollouts and heading checks stay within `reach` metres of the robot (infinite: every
    /// cell; the plain computation computes every cell too).
    fn update_maps(&mut self, pose: &Pose2, path: &[Vec2], goal: Vec2, reach: f64) {
        let n = self.costmap.size_cells();
        self.within_robot.clear();
        self.within_robot.resize(n * n, false);
        let (hx, hy) = self.cfg.costmap.padded_half_extents();
        let r = hx.hypot(hy);
        let res = self.costmap.resolution();
        let steps = (r / res).ceil() as i64 + 1;
        if let Some((cx, cy)) = self.costmap.world_to_map(pose.position()) {
            for dy in -steps..=steps {
                for dx in -steps..=steps {
                    let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                    if x < 0 || y < 0 || x >= n as i64 || y >= n as i64 {
                        continue;
                    }
                    let q = pose
                        .inverse_transform_point(self.costmap.map_to_world(x as usize, y as usize));
                    if q.x.abs() <= hx && q.y.abs() <= hy {
                        self.within_robot[y as usize * n + x as usize] = true;
                    }
                }
            }
        }
        // Prune: drop the path before the first point within prune_distance of the robot.
        let p = pose.position();
        let start = path
            .iter()
            .position(|q| q.dist(p) < self.cfg.prune_distance)
            .unwrap_or_else(|| {
                // ROS would erase the whole plan here; keep going from the closest point instead.
                crate::path::project(path, p).0
            });
        let mut pruned: Vec<Vec2> = path[start.min(path.len())..].to_vec();
        if pruned.is_empty() {
            pruned.push(goal);
        }
        let cells = path_cells(&self.costmap, &pruned);
        self.passable.update(&self.costmap, &self.within_robot);
        // The cells the cycle reads: a box around the robot's cell, two cells of rounding to
        // spare. Off the map (or with the plain computation) every cell.
        let whole = [0, 0, n.saturating_sub(1), n.saturating_sub(1)];
        let region = match self.costmap.world_to_map(pose.position()) {
            Some((cx, cy)) if reach.is_finite() && !self.reference => {
                let k = (reach / res).ceil() as usize + 2;
                [
                    cx.saturating_sub(k),
                    cy.saturating_sub(k),
                    (cx + k).min(n.saturating_sub(1)),
                    (cy + k).min(n.saturating_sub(1)),
                ]
            }
            _ => whole,
        };
        self.path_map.compute_from(&self.passable, &cells);
        let goal_seed: Vec<(usize, usize)> = cells.last().copied().into_iter().collect();
        self.goal_map.compute_from(&self.passable, &goal_seed);
        self.compute_near(region);
    }

    /// One control cycle from pose and velocity (after the costmap has been updated).
    pub fn compute(&mut self, pose: Pose2, vel: Twist, path: &[Vec2], goal: Vec2) -> Twist {
        let window = dynamic_window(&self.cfg, vel, Some(pose.position().dist(goal)));
        let (min_vx, max_vx, _, _) = window;
        // Every rollout's speed ramps from the robot's towards its sample, so none gets
        // further than the fastest of them over sim_time; the heading check looks beyond.
        let vmax = [vel.v, min_vx, max_vx, self.cfg.escape_vel]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let reach = self.cfg.sim_time * vmax + self.cfg.heading_lookahead;
        self.update_maps(&pose, path, goal, reach);
        self.memo.clear();
        // The samples are kept for `last_samples` in the planner's own buffer, taken while
        // the scorer borrows the maps.
        let mut samples = std::mem::take(&mut self.last_samples);
        samples.clear();
        let mut scorer = Scorer::new(
            &self.cfg,
            &self.costmap,
            &self.path_map,
            &self.goal_map,
            &self.near,
        );
        scorer.shortcuts = !self.reference;
        if !self.reference {
            scorer.memo = Some(&self.memo);
            scorer.near_axes = Some([&self.near_axes[0], &self.near_axes[1]]);
        }
        let best = self.search(&scorer, pose, vel, window, &mut samples);
        // Nothing valid: back up, even if the footprint check fails on the way.
        let back = (!best.score.valid())
            .then(|| scorer.rollout(pose, vel, self.cfg.escape_vel, 0.0, f64::INFINITY));
        samples.extend(back);
        self.last_samples = samples;
        match back {
            None => self.follow(best, pose),
            Some(back) => self.back_up(back, pose),
        }
    }

    /// TrajectoryPlanner's search of the dynamic window `(min_vx, max_vx, min_vθ, max_vθ)`:
    /// every (vx, vθ) sample (none while escaping), then the in-place rotations, preferring
    /// the one that looks most towards the goal. Every sample scored goes to `samples`.
    fn search(
        &self,
        scorer: &Scorer<'_>,
        pose: Pose2,
        vel: Twist,
        (min_vx, max_vx, min_vth, max_vth): (f64, f64, f64, f64),
        samples: &mut Vec<Sample>,
    ) -> Sample {
        let cfg = &self.cfg;
        let dvx = if cfg.vx_samples > 1 {
            (max_vx - min_vx) / (cfg.vx_samples - 1) as f64
        } else {
            0.0
        };
        let dvth = if cfg.vtheta_samples > 1 {
            (max_vth - min_vth) / (cfg.vtheta_samples - 1) as f64
        } else {
            0.0
        };
        let mut best = Sample {
            vx: 0.0,
            vtheta: 0.0,
            score: Score::INVALID,
            end: pose,
        };
        let better =
            |c: &Sample, b: &Sample| c.score.valid() && (c.score.0 < b.score.0 || !b.score.valid());
        // Without a valid best yet nothing may be abandoned.
        let prune = self.prune;
        let bound = |b: &Sample| {
            if prune && b.score.valid() {
                b.score.0
            } else {
                f64::INFINITY
            }
        };
        if !self.escaping {
            let mut vx = min_vx;
            for _ in 0..cfg.vx_samples {
                let s = scorer.rollout(pose, vel, vx, 0.0, bound(&best));
                samples.push(s);
                if better(&s, &best) {
                    best = s;
                }
                let mut vth = min_vth;
                for _ in 0..cfg.vtheta_samples.saturating_sub(1) {
                    let s = scorer.rollout(pose, vel, vx, vth, bound(&best));
                    samples.push(s);
                    if better(&s, &best) {
                        best = s;
                    }
                    vth += dvth;
                }
                vx += dvx;
            }
        }
        let mut heading_dist = f64::INFINITY;
        let mut vth = min_vth;
        for _ in 0..cfg.vtheta_samples {
            let limited = if vth > 0.0 {
                vth.max(cfg.min_in_place_vel_theta)
            } else {
                vth.min(-cfg.min_in_place_vel_theta)
            };
            let s = scorer.rollout(pose, vel, 0.0, limited, bound(&best));
            samples.push(s);
            if s.score.valid()
                && (s.score.0 <= best.score.0 || !best.score.valid())
                && (vth > dvth || vth < -dvth)
            {
                let ahead = s.end.position() + s.end.heading() * cfg.heading_lookahead;
                if let Some((cx, cy)) = self.costmap.world_to_map(ahead) {
                    let g = self.goal_map.get(cx, cy);
                    // Quirk kept from TrajectoryPlanner: a negative (rightward) sample is
                    // gated by stuck_left, a positive one by stuck_right.
                    if g < heading_dist
                        && ((vth < 0.0 && !self.stuck_left) || (vth > 0.0 && !self.stuck_right))
                    {
                        best = s;
                        heading_dist = g;
                    }
                }
            }
            vth += dvth;
        }
        best
    }

    /// The command of a valid `best`, after TrajectoryPlanner's bookkeeping: an in-place
    /// rotation marks its side (stuck once repeated), and the flags and the escape end once
    /// the robot has moved far enough.
    fn follow(&mut self, best: Sample, pose: Pose2) -> Twist {
        let here = pose.position();
        if best.vx <= 0.0 {
            if best.vtheta < 0.0 {
                if self.rotating_right {
                    self.stuck_right = true;
                }
                self.rotating_right = true;
            } else if best.vtheta > 0.0 {
                if self.rotating_left {
                    self.stuck_left = true;
                }
                self.rotating_left = true;
            }
            self.prev = here;
        }
        self.clear_oscillation_if_moved(here);
        self.end_escape_if_moved(pose);
        Twist::new(best.vx, best.vtheta)
    }

    /// The command when no sample is valid: the back-up rollout `back`, starting an escape
    /// (or zero when no reachable cell has a path).
    fn back_up(&mut self, back: Sample, pose: Pose2) -> Twist {
        self.clear_oscillation_if_moved(pose.position());
        if !self.escaping && back.score.0 > Score::UNREACHABLE.0 {
            self.escape_pose = pose;
            self.escaping = true;
        }
        self.end_escape_if_moved(pose);
        if back.score == Score::UNREACHABLE {
            // No path from any reachable cell: ROS then commands zero velocity.
            return Twist::ZERO;
        }
        Twist::new(self.cfg.escape_vel, 0.0)
    }

    /// Clears the oscillation flags once the robot is `oscillation_reset_dist` from where it
    /// last rotated in place.
    fn clear_oscillation_if_moved(&mut self, here: Vec2) {
        if here.dist(self.prev) > self.cfg.oscillation_reset_dist {
            (
                self.rotating_left,
                self.rotating_right,
                self.stuck_left,
                self.stuck_right,
            ) = (false, false, false, false);
        }
    }

    /// Ends an escape once the robot has moved or turned far enough from where it began.
    fn end_escape_if_moved(&mut self, pose: Pose2) {
        if pose.position().dist(self.escape_pose.position()) > self.cfg.escape_reset_dist
            || wrap_angle(pose.yaw - self.escape_pose.yaw).abs() > self.cfg.escape_reset_theta
        {
            self.escaping = false;
        }
    }
}

impl LocalPlanner for DwaPlanner {
    fn name(&self) -> &str {
        "dwa"
    }

    fn reset(&mut self) {
        *self = DwaPlanner::new(self.cfg.clone());
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        self.costmap.update_from(obs);
        self.compute(obs.odom.pose, obs.odom.twist, obs.global_path, obs.goal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_follows_trajectory_planner() {
        let cfg = DwaConfig::default();
        let (a, b, c, d) = dynamic_window(&cfg, Twist::new(0.5, 0.2), None);
        // ±acc·period = ±0.5 m/s and ±1.0 rad/s around the current velocity, clipped.
        assert_eq!((a, b), (0.1, 1.0));
        assert!((c + 0.8).abs() < 1e-12 && (d - 1.2).abs() < 1e-12);
        // 1 m from the goal caps the speed at d / sim_time.
        let (a, b, _, _) = dynamic_window(&cfg, Twist::new(0.5, 0.0), Some(1.0));
        assert_eq!((a, b), (0.1, 0.5));
        // From rest: max_vx = max(min(1.0, 0.5), 0.1).
        let (a, b, _, _) = dynamic_window(&cfg, Twist::ZERO, None);
        assert_eq!((a, b), (0.1, 0.5));
    }

    /// A planner whose maps are built for an empty costmap around the origin, path along +x.
    fn open_planner() -> DwaPlanner {
        let mut p = DwaPlanner::new(DwaConfig::default());
        p.costmap.centre_on(Vec2::ZERO);
        p.costmap.refresh();
        let path: Vec<Vec2> = (0..=200).map(|i| Vec2::new(i as f64 * 0.05, 0.0)).collect();
        p.update_maps(
            &Pose2::default(),
            &path,
            Vec2::new(10.0, 0.0),
            f64::INFINITY,
        );
        p
    }

    /// Independent re-simulation of a rollout: the ramp and Euler steps written out plainly.
    fn resimulate(cfg: &DwaConfig, v0: Twist, vx: f64, vth: f64) -> (Pose2, usize) {
        let steps = ((vx.abs() * cfg.sim_time / cfg.sim_granularity)
            .max(vth.abs() / cfg.angular_sim_granularity)
            + 0.5) as usize;
        let dt = cfg.sim_time / steps as f64;
        let (mut x, mut y, mut th, mut v, mut w) = (0.0f64, 0.0f64, 0.0f64, v0.v, v0.omega);
        let mut last = Pose2::default();
        for _ in 0..steps {
            last = Pose2::new(x, y, th);
            v = if (vx - v).abs() < cfg.acc_lim_x * dt {
                vx
            } else {
                v + (vx - v).signum() * cfg.acc_lim_x * dt
            };
            w = if (vth - w).abs() < cfg.acc_lim_theta * dt {
                vth
            } else {
                w + (vth - w).signum() * cfg.acc_lim_theta * dt
            };
            x += v * th.cos() * dt;
            y += v * th.sin() * dt;
            th += w * dt;
        }
        (last, steps)
    }

    #[test]
    fn rollout_scores_like_trajectory_planner() {
        let p = open_planner();
        let scorer = Scorer::new(&p.cfg, &p.costmap, &p.path_map, &p.goal_map, &p.near);
        for &(vx, vth) in &[(1.0, 0.0), (0.1, 1.0), (0.6, -0.7), (0.0, 0.5)] {
            let s = scorer.rollout(Pose2::default(), Twist::ZERO, vx, vth, f64::INFINITY);
            let (end, steps) = resimulate(&p.cfg, Twist::ZERO, vx, vth);
            assert!(
                s.end.position().dist(end.position()) < 1e-9,
                "({vx}, {vth}): {:?} vs {end:?}",
                s.end
            );
            // The angular step count has no sim_time factor: vθ = 1 gives 50 steps, not 100.
            if vth == 1.0 {
                assert_eq!(steps, 50);
            }
            // Cost from the last checked point only: path distance is the lateral offset in
            // cells (BFS from the path row), goal distance the Manhattan cell distance to the
            // goal cell (the last path cell inside the window).
            let (cx, cy) = p.costmap.world_to_map(end.position()).unwrap();
            let (gx, gy) = p.costmap.world_to_map(Vec2::new(4.95, 0.0)).unwrap();
            let (_, py) = p.costmap.world_to_map(Vec2::ZERO).unwrap();
            let path_cells = (cy as f64 - py as f64).abs();
            let goal_cells = (gx as f64 - cx as f64).abs() + (gy as f64 - cy as f64).abs();
            let expected = 0.75 * 0.05 * path_cells + 1.0 * 0.05 * goal_cells;
            let Verdict::Cost(cost) = s.score.verdict() else {
                panic!("({vx}, {vth}): {:?}", s.score)
            };
            assert!(
                (cost - expected).abs() < 1e-9,
                "({vx}, {vth}): {cost} vs {expected}"
            );
        }
    }

    #[test]
    fn obstacles_invalidate_and_steer() {
        let mut p = DwaPlanner::new(DwaConfig::default());
        p.costmap.centre_on(Vec2::ZERO);
        // A wall of lethal cells 1 m ahead, across the path.
        let (wx, wy) = p.costmap.world_to_map(Vec2::new(1.0, 0.0)).unwrap();
        for dy in 0..11 {
            p.costmap.set_obstacle(wx, wy - 5 + dy);
        }
        p.costmap.refresh();
        let path: Vec<Vec2> = (0..=200).map(|i| Vec2::new(i as f64 * 0.05, 0.0)).collect();
        p.update_maps(
            &Pose2::default(),
            &path,
            Vec2::new(10.0, 0.0),
            f64::INFINITY,
        );
        let scorer = Scorer::new(&p.cfg, &p.costmap, &p.path_map, &p.goal_map, &p.near);
        let s = scorer.rollout(
            Pose2::default(),
            Twist::new(1.0, 0.0),
            1.0,
            0.0,
            f64::INFINITY,
        );
        assert_eq!(
            s.score.verdict(),
            Verdict::Invalid,
            "driving into the wall must be invalid"
        );
        let cmd = p.compute(
            Pose2::default(),
            Twist::new(1.0, 0.0),
            &path,
            Vec2::new(10.0, 0.0),
        );
        assert!(
            cmd.omega.abs() > 0.3,
            "should turn away from the wall: {cmd:?}"
        );
    }

    /// The random situations of the equivalence tests, from a seed: a pose near the origin, a
    /// velocity, up to 25 discs around it, and a straight 6 m path in a random direction with
    /// its end as the goal.
    struct Situations(u64);

    impl Situations {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = lflh_core::rng::splitmix64(self.0);
            lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
        }

        #[allow(clippy::type_complexity)]
        fn next(&mut self) -> (Pose2, Twist, Vec<Vec2>, Vec2, Vec<(Vec2, f64)>) {
            let pose = Pose2::new(
                self.uniform(-0.5, 0.5),
                self.uniform(-0.5, 0.5),
                self.uniform(-3.1, 3.1),
            );
            let vel = Twist::new(self.uniform(-0.2, 1.0), self.uniform(-1.5, 1.5));
            let discs: Vec<(Vec2, f64)> = (0..self.uniform(0.0, 25.0) as usize)
                .map(|_| {
                    (
                        Vec2::new(self.uniform(-4.0, 4.0), self.uniform(-4.0, 4.0)),
                        self.uniform(0.05, 0.5),
                    )
                })
                .collect();
            let dir = Vec2::from_angle(self.uniform(-3.1, 3.1));
            let path: Vec<Vec2> = (0..=120)
                .map(|i| pose.position() + dir * (i as f64 * 0.05))
                .collect();
            let goal = *path.last().unwrap();
            (pose, vel, path, goal, discs)
        }
    }

    impl DwaPlanner {
        /// The costmap centred on `pose` with the cells inside `discs` lethal.
        fn load_discs(&mut self, pose: Pose2, discs: &[(Vec2, f64)]) {
            self.costmap.reset();
            self.costmap.centre_on(pose.position());
            let n = self.costmap.size_cells();
            for cy in 0..n {
                for cx in 0..n {
                    let q = self.costmap.map_to_world(cx, cy);
                    if discs.iter().any(|&(c, r)| q.dist(c) < r) {
                        self.costmap.set_obstacle(cx, cy);
                    }
                }
            }
            self.costmap.refresh();
        }
    }

    /// The three critics of a finished trajectory, on hand-picked values: each weight scales
    /// its own term, and `meter_scoring` turns the two distances from cells into metres.
    #[test]
    fn trajectory_cost_weighs_path_goal_and_occupancy() {
        let cfg = DwaConfig {
            pdist_scale: 0.75,
            gdist_scale: 1.0,
            occdist_scale: 0.01,
            meter_scoring: false,
            ..DwaConfig::default()
        };
        // 0.75·4 + 1·10 + 0.01·100 = 14 (cells); the resolution does not enter.
        assert_eq!(trajectory_cost(&cfg, 0.05, 4.0, 10.0, 100.0), 14.0);
        let m = DwaConfig {
            meter_scoring: true,
            ..cfg.clone()
        };
        // 0.75·4·0.05 + 1·10·0.05 + 0.01·100 = 1.65 (metres; occupancy stays a cell cost).
        assert!((trajectory_cost(&m, 0.05, 4.0, 10.0, 100.0) - 1.65).abs() < 1e-12);
        for (p, g, o, want) in [
            (1.0, 0.0, 0.0, 0.75),
            (0.0, 1.0, 0.0, 1.0),
            (0.0, 0.0, 1.0, 0.01),
        ] {
            assert!((trajectory_cost(&cfg, 0.05, p, g, o) - want).abs() < 1e-15);
        }
    }

    /// Abandoned samples never hide the winner: on many situations (random obstacle fields,
    /// poses, velocities and paths, one after another so the oscillation state carries over)
    /// the planner chooses the command an exhaustive search chooses, in which every rollout
    /// runs to its end. A sample scored in both has the same cost; an abandoned one is, in
    /// full, invalid or dearer than the best valid sample before it (the bound it lost to).
    #[test]
    fn pruning_chooses_what_an_exhaustive_search_chooses() {
        let mut situations = Situations(777);
        let mut pruned = DwaPlanner::new(DwaConfig::default());
        let mut full = DwaPlanner::new(DwaConfig::default());
        full.prune = false;
        let (mut abandoned, mut decided_by_rotation) = (0usize, 0usize);
        for _ in 0..300 {
            let (pose, vel, path, goal, discs) = situations.next();
            for p in [&mut pruned, &mut full] {
                p.load_discs(pose, &discs);
            }
            let a = pruned.compute(pose, vel, &path, goal);
            let b = full.compute(pose, vel, &path, goal);
            assert_eq!(a, b, "pruning changed the choice at {pose:?}, {vel:?}");
            let (ps, fs) = (pruned.last_samples(), full.last_samples());
            assert_eq!(ps.len(), fs.len());
            assert!(fs.iter().all(|s| s.score.verdict() != Verdict::Abandoned));
            let mut best_before = f64::INFINITY;
            for (p, f) in ps.iter().zip(fs) {
                assert_eq!((p.vx, p.vtheta), (f.vx, f.vtheta));
                if p.score.verdict() == Verdict::Abandoned {
                    abandoned += 1;
                    assert!(
                        f.score.cost().is_none_or(|c| c > best_before),
                        "an abandoned sample ({}, {}) scores {:?} in full, below the best before it {best_before}",
                        f.vx,
                        f.vtheta,
                        f.score
                    );
                } else {
                    assert_eq!(p.score, f.score);
                    assert_eq!(p.end, f.end);
                }
                if let Some(c) = f.score.cost() {
                    best_before = best_before.min(c);
                }
            }
            // The rotate-in-place rule (a sample outside the grid, chosen by heading) decides
            // some of them; the comparison covers it.
            decided_by_rotation += (b.v == 0.0 && b.omega != 0.0) as usize;
        }
        assert!(abandoned > 1000, "{abandoned}");
        assert!(decided_by_rotation > 0);
    }

    /// The exact shortcuts change nothing: on many situations (random obstacle fields, poses,
    /// velocities and paths, one after another so the oscillation state carries over) the
    /// planner chooses the command the plain computation chooses, from samples with the same
    /// costs and ends, bit for bit.
    #[test]
    fn shortcuts_choose_what_the_plain_computation_chooses() {
        let mut situations = Situations(12345);
        let mut fast = DwaPlanner::new(DwaConfig::default());
        let mut plain = DwaPlanner::new(DwaConfig::default());
        plain.reference = true;
        let (mut touched, mut invalid) = (0usize, 0usize);
        for _ in 0..300 {
            let (pose, vel, path, goal, discs) = situations.next();
            for p in [&mut fast, &mut plain] {
                p.load_discs(pose, &discs);
            }
            let a = fast.compute(pose, vel, &path, goal);
            let b = plain.compute(pose, vel, &path, goal);

            assert_eq!(a, b);
            assert_eq!(fast.last_samples(), plain.last_samples());
            touched += fast
                .last_samples()
                .iter()
                .any(|s| matches!(s.score.verdict(), Verdict::Cost(c) if c > 0.0))
                as usize;
            invalid += fast
                .last_samples()
                .iter()
                .any(|s| s.score.verdict() == Verdict::Invalid) as usize;
        }
        // The situations reach the outline checks and the lethal cells.
        assert!(touched > 100 && invalid > 50, "{touched} {invalid}");
    }

    /// A planner whose costmap (centred on the origin) holds `count` lethal cells drawn from
    /// `seed`, inflated, and the draw (a number below k) to go on with.
    fn scattered_obstacles(count: usize, seed: u64) -> (DwaPlanner, impl FnMut(usize) -> usize) {
        let mut state = seed;
        let mut draw = move |k: usize| {
            state = lflh_core::rng::splitmix64(state);
            (state % k as u64) as usize
        };
        let mut p = DwaPlanner::new(DwaConfig::default());
        p.costmap.centre_on(Vec2::ZERO);
        let n = p.costmap.size_cells();
        for _ in 0..count {
            p.costmap.set_obstacle(draw(n), draw(n));
        }
        p.costmap.refresh();
        (p, draw)
    }

    /// The running maximum gives, cell by cell, the largest cost in the square around it
    /// (brute force over the square), and marks every cell outside the region or too near
    /// the map's edge as one to trace.
    #[test]
    fn near_is_the_largest_cost_in_the_outline_square() {
        let (mut p, _) = scattered_obstacles(60, 5);
        let n = p.costmap.size_cells();
        let r = footprint_reach(&p.cfg, &p.costmap);
        let (along, across) = axis_reach(&p.cfg, &p.costmap);
        // At the defaults the axes' rectangles are smaller than the square (or the test of
        // them would be the square's again).
        assert!(along < r && across < r, "{along} {across} {r}");
        for region in [[0, 0, n - 1, n - 1], [20, 35, 70, 61], [3, 3, 12, 200]] {
            p.compute_near(region);
            for (map, (rx, ry)) in [
                (&p.near, (r, r)),
                (&p.near_axes[0], (along, across)),
                (&p.near_axes[1], (across, along)),
            ] {
                let mut below_lethal = 0;
                for cy in 0..n {
                    for cx in 0..n {
                        let inside = (region[0]..=region[2]).contains(&cx)
                            && (region[1]..=region[3]).contains(&cy)
                            && cx >= rx
                            && cy >= ry
                            && cx + rx < n
                            && cy + ry < n;
                        let want = if inside {
                            let mut m = 0u8;
                            for y in cy - ry..=cy + ry {
                                for x in cx - rx..=cx + rx {
                                    m = m.max(p.costmap.cost(x, y));
                                }
                            }
                            m
                        } else {
                            NO_INFORMATION
                        };
                        assert_eq!(
                            map[cy * n + cx],
                            want,
                            "cell ({cx}, {cy}) of {region:?}, reach ({rx}, {ry})"
                        );
                        below_lethal += (want < LETHAL) as usize;
                    }
                }
                assert!(below_lethal > 0);
            }
        }
    }

    /// Every cell of the outline of a pose in a cell lies within [`footprint_reach`] of it,
    /// and within the axis's rectangle of [`axis_reach`] for a heading within 22.5° of an
    /// axis: the bounds the shortcut's exactness rests on, checked on a million random
    /// poses, headings exactly on the bins' edges included.
    #[test]
    fn outlines_lie_within_the_reach_of_their_centre_cell() {
        let (p, _) = scattered_obstacles(0, 1);
        let scorer = Scorer::new(&p.cfg, &p.costmap, &p.path_map, &p.goal_map, &p.near);
        let r = footprint_reach(&p.cfg, &p.costmap) as i64;
        let (along, across) = axis_reach(&p.cfg, &p.costmap);
        let (along, across) = (along as i64, across as i64);
        let mut rng = Situations(11);
        let edge = AXIS_SIN.asin();
        let (mut axis_poses, mut widest) = (0, (0i64, 0i64));
        for k in 0..1_000_000 {
            let p0 = Vec2::new(rng.uniform(-3.0, 3.0), rng.uniform(-3.0, 3.0));
            let th = match k % 4 {
                0 => edge * if k % 8 == 0 { 1.0 } else { -1.0 },
                1 => std::f64::consts::FRAC_PI_2 - edge,
                _ => rng.uniform(-3.2, 3.2),
            };
            let (s, c) = th.sin_cos();
            let centre = p.costmap.world_to_map(p0).unwrap();
            let (hx, hy) = scorer.half;
            let (fwd, left) = (Vec2::new(c, s) * hx, Vec2::new(c, s).perp() * hy);
            let mut far = (0i64, 0i64);
            for q in [
                p0 + fwd + left,
                p0 - fwd + left,
                p0 - fwd - left,
                p0 + fwd - left,
            ] {
                let m = p.costmap.world_to_map(q).unwrap();
                far.0 = far.0.max((m.0 as i64 - centre.0 as i64).abs());
                far.1 = far.1.max((m.1 as i64 - centre.1 as i64).abs());
            }
            // Bresenham cells lie between their ends: the corners bound the outline.
            assert!(far.0 <= r && far.1 <= r, "{th}: {far:?} beyond {r}");
            if s.abs() <= AXIS_SIN {
                assert!(far.0 <= along && far.1 <= across, "{th}: {far:?}");
                axis_poses += 1;
                widest = (widest.0.max(far.0), widest.1.max(far.1));
            }
            if c.abs() <= AXIS_SIN {
                assert!(far.1 <= along && far.0 <= across, "{th}: {far:?}");
            }
        }
        // The bound is reached: the rectangle is as small as it can be.
        assert!(axis_poses > 100_000);
        assert_eq!(widest.0, along, "{widest:?}");
    }

    /// The outline's edge walk (one cell index) visits the cells of the textbook Bresenham
    /// line in (x, y), written out plainly here, and finds their largest cost or a lethal one.
    #[test]
    fn edge_cost_is_the_largest_cost_on_the_bresenham_line() {
        let (p, mut draw) = scattered_obstacles(200, 3);
        let n = p.costmap.size_cells();
        // The plain computation: every cell of the line (the walk itself is checked against
        // the line's geometry in `mapgrid`), read through the costmap's own accessor, the
        // largest cost kept, any lethal or unknown cell making the edge −1.
        let plain = |a: (usize, usize), b: (usize, usize)| -> f64 {
            let mut cells = Vec::new();
            let _ = crate::mapgrid::walk_line(
                (a.0 as i64, a.1 as i64),
                (b.0 as i64, b.1 as i64),
                |x, y| {
                    cells.push(p.costmap.cost(x as usize, y as usize));
                    ControlFlow::<()>::Continue(())
                },
            );
            if cells.iter().any(|&c| c == LETHAL || c == NO_INFORMATION) {
                -1.0
            } else {
                cells.iter().fold(0.0f64, |m, &c| m.max(c as f64))
            }
        };
        let scorer = Scorer::new(&p.cfg, &p.costmap, &p.path_map, &p.goal_map, &p.near);
        let (mut lethal, mut costly) = (0, 0);
        for _ in 0..5000 {
            let a = (draw(n), draw(n));
            let b = (
                (a.0 + draw(30)).saturating_sub(15).min(n - 1),
                (a.1 + draw(30)).saturating_sub(15).min(n - 1),
            );
            let (got, want) = (scorer.line_cost(a, b), plain(a, b));
            assert_eq!(got, want, "{a:?} → {b:?}");
            lethal += (want < 0.0) as usize;
            costly += (want > 0.0) as usize;
        }
        assert!(lethal > 100 && costly > 100, "{lethal} {costly}");
    }

    #[test]
    fn try_new_refuses_what_validate_refuses() {
        // A zero granularity hung the rollout loop before it was checked.
        let bad = DwaConfig {
            sim_granularity: 0.0,
            ..Default::default()
        };
        let e = DwaPlanner::try_new(bad).err().expect("refused");
        assert!(e.to_string().contains("sim_granularity"), "{e}");
        let mut c = DwaConfig::default();
        c.costmap.resolution = 1e-4;
        assert!(Costmap::try_new(c.costmap.clone()).is_err());
        assert!(DwaPlanner::try_new(DwaConfig::default()).is_ok());
    }
}
