//! The planner's training data: data points rendered on the fly from a recording and its
//! hallucinated obstacle sets.
//!
//! A data point ends at the t = 0 sample of a plan window. It holds L scans at 10 Hz ending
//! there, each rendered by the simulator's ray caster (720 beams, ±135°) from the robot's
//! recorded pose at that instant against the set's obstacles at the same instant (centre
//! p0 + v·τ, τ ≤ 0 for the history; by default random ones of the hallucinated obstacles'
//! sizes, [`DatasetConfig::random_scenes`]), up to four random still walls by default
//! ([`DatasetConfig::extra_walls`]), and up to five random moving obstacles that keep
//! clear of the robot's recorded trajectory (over the history by default; the paper's also
//! for 2 s after it); the local goal (unit vector towards the point
//! 2.5 m further along the recorded trajectory, in the robot frame at the last scan, or the
//! set's own goal where its proposal chose one, see `Proposal::Detour`); and the recorded
//! command there, or, for the risk head (the default, not the paper's;
//! [`DatasetConfig::risk_bins`]), whether each command of a grid driven from there would hit
//! one of the obstacles within 1.5 s. Windows driven faster than 0.9 m/s also appear once
//! with no hallucinated obstacles (open space; the risk head's get the random ones). Ranges are clipped at 5 m, then get Gaussian noise
//! (σ = 0.03 m); half the points are mirrored (beam order reversed, goal y and ω negated).
//!
//! The loader keeps only obstacle parameters: memory does not grow with the number of scans,
//! and every render is seeded by (seed, epoch, item), so an epoch is reproducible.

use crate::decoder::{Obstacle, Shape};
use crate::halluc::sample::ObstacleSet;
use lflh_core::plan::WINDOW_BEFORE;
use lflh_core::recording::Recording;
use lflh_core::rng::rng_for;
use lflh_core::{Circle, Lidar, LidarSpec, Pose2, Scene, Segment, Vec2};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How data points are made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Scans per data point (L).
    pub history: usize,
    /// Scan rate of the history (Hz).
    pub scan_rate_hz: f64,
    /// Distance along the recorded trajectory of the local goal (m).
    pub goal_distance: f64,
    /// Where the training goal comes from: `along` the recorded trajectory (the paper's; it
    /// tells the network where the plan goes, avoidance included) or the `chord`, the
    /// straight line between the plan window's ends (i − 8 … i + 112), as a straight global
    /// path would be at deployment.
    pub goal_mode: GoalMode,
    /// Gaussian noise on the goal's direction during training (degrees, σ; 0 = none).
    pub goal_noise_deg: f64,
    /// The label is the mean recorded command over this long from the window's t = 0 (s;
    /// 0 = the command at t = 0, the paper's). The recording's commands change slowly, so the
    /// command at t = 0 is mostly the robot's current motion; the manoeuvre that the
    /// obstacles are placed to explain comes later in the window. Hallucinated data only
    /// (a demonstration holds one command).
    pub label_horizon: f64,
    /// The robot's own measured velocity (v, ω) at the last scan joins the goal as the
    /// network's input (not the paper's). In an open-space recording the command at t = 0 is
    /// almost exactly the robot's current velocity, which the scans of moving obstacles do
    /// not show; with it as an input, what is left to learn is how the command changes,
    /// which is what the obstacles are placed to explain (pair it with `label_horizon`).
    /// A deployed planner reads it from odometry.
    pub velocity_input: bool,
    /// Ranges are clipped here (m).
    pub clip: f64,
    /// Noise added after the clip (m).
    pub noise_std: f64,
    /// Random moving obstacles added per data point: 0 … this many.
    pub extra_obstacles: usize,
    /// Their radius (m): the largest, when `extra_radius_min` is smaller.
    pub extra_radius: f64,
    /// The smallest radius (m): each extra obstacle's radius is drawn uniformly in
    /// [`extra_radius_min`, `extra_radius`] (equal: all the same, the paper's).
    pub extra_radius_min: f64,
    /// Their speed range (m/s).
    pub extra_speed: [f64; 2],
    /// Their surface stays at least this far from the robot at every instant of the data
    /// point's span (history plus `extra_horizon`) (m).
    pub extra_clearance: f64,
    /// How far past the data point the extra obstacles must keep clear (s).
    pub extra_horizon: f64,
    /// Random straight walls added per data point: 0 … this many (not the paper's; 0 = none,
    /// the paper's; default 4). Each is a still, zero-thickness segment of a length drawn from
    /// `wall_length`, its centre 0.5 … 5 m away in any direction at any angle, kept at least
    /// `risk_radius` from the robot's recorded positions over the history (the robot did not
    /// drive through it). A recording in open space has no walls, so without them every
    /// wall the deployed planner sees is unlike anything it learnt from. Walls are seen in
    /// the scans and, with the risk head, count in its labels like the obstacles.
    pub extra_walls: usize,
    /// Their length range (m).
    pub wall_length: [f64; 2],
    /// Windows whose mean speed exceeds this also appear with no obstacles (m/s).
    pub open_space_speed: f64,
    /// Probability of mirroring a data point.
    pub mirror_prob: f64,
    /// Fraction of the recording (its end) held out for validation.
    pub validation_fraction: f64,
    /// A risk head instead of the command (not the paper's; [0, 0]: off). The network
    /// predicts, for each of K_v × K_ω constant commands (the categorical head's grid, see
    /// [`crate::planner::net::bin_centre`]), whether driving it from the last scan's pose for
    /// `risk_horizon` seconds hits one of the data point's obstacles, and the deployed planner
    /// picks the command with the best trade of goal progress against predicted risk. The
    /// labels come from the obstacles' own motion, which the scans only show; with it the
    /// random extra obstacles also join the open-space points, and may cross the robot's path
    /// after the last scan (set `extra_horizon` to 0).
    pub risk_bins: [usize; 2],
    /// How far ahead the risk labels look (s).
    pub risk_horizon: f64,
    /// Look-ahead levels of the risk labels (not the paper's; 1, the default = one label per
    /// command: a collision within `risk_horizon`). With H levels each command gets H
    /// labels, collision within `risk_horizon`·h/H for h = 1 … H (level-major), and the
    /// deployed planner's risk is their mean, so that a collision predicted sooner costs
    /// more: a rough time to collision, which the privileged expert's choice (the command
    /// that stays free longest) also uses.
    pub risk_levels: usize,
    /// Radius of the robot's disc in the risk labels (m; the footprint's circumscribed
    /// 0.267 m plus a margin).
    pub risk_radius: f64,
    /// Heading uncertainty of the moving obstacles in the risk labels (not the paper's; 0.25
    /// by default; 0 = each obstacle keeps its velocity, p0 + v·τ). With κ > 0 an obstacle of
    /// speed s may be anywhere within κ·s·τ of that point after τ seconds (κ is the sine of
    /// a heading error: 0.5 ≈ ±30°), so its disc grows along the horizon: a Roomba that
    /// turns or bounces, or passes close beside a robot that stands still, counts as a
    /// threat that the constant-velocity labels call safe. Still obstacles and walls are
    /// unchanged.
    pub risk_spread: f64,
    /// Fraction of the hallucinated obstacle sets whose obstacles are replaced by random
    /// ones (not the paper's; 0 = none, the paper's; 1, the default = no learned
    /// hallucination in the planner's data at all: for the risk head, random scenes were
    /// better on the validation suites, see the README). Each replaced obstacle keeps its
    /// radius and is drawn as the extra obstacles are (0.5 … 4 m away within ±135°,
    /// `extra_speed`, any heading, clear of the recorded robot by `extra_clearance` over the
    /// history and `extra_horizon`). Which sets are replaced, and by what, is fixed per set
    /// (seeded by the set, not the epoch), as a samples file of random sets would be.
    pub random_scenes: f64,
    /// Seed of the renders.
    pub seed: u64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            history: 5,
            scan_rate_hz: 10.0,
            goal_distance: 2.5,
            goal_mode: GoalMode::Along,
            goal_noise_deg: 0.0,
            label_horizon: 0.0,
            velocity_input: false,
            clip: 5.0,
            noise_std: 0.03,
            extra_obstacles: 5,
            extra_radius: 0.5,
            extra_radius_min: 0.5,
            // With the risk head the extra obstacles are where most of its labels come from:
            // still ones too, and free to cross the robot's path after the last scan (the
            // paper's: 0.5 … 2 m/s, 0.5 m clear for 2 s after).
            extra_speed: [0.0, 2.0],
            extra_clearance: 0.1,
            extra_horizon: 0.0,
            extra_walls: 4,
            wall_length: [1.0, 10.0],
            open_space_speed: 0.9,
            mirror_prob: 0.5,
            validation_fraction: 0.1,
            risk_bins: [5, 9],
            risk_horizon: 1.5,
            risk_levels: 1,
            risk_radius: 0.3,
            // Chosen on the validation suites (the eleventh round): ±14° of heading error.
            risk_spread: 0.25,
            random_scenes: 1.0,
            seed: 0,
        }
    }
}

impl DatasetConfig {
    /// Checks the values that the types cannot.
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        if self.history == 0 || self.history > 50 {
            return Err(format!("dataset.history must be 1 … 50 (got {})", self.history).into());
        }
        if !(self.scan_rate_hz > 0.0 && self.clip > 0.0 && self.goal_distance > 0.0) {
            return Err("dataset.scan_rate_hz, clip and goal_distance must be positive".into());
        }
        if !(self.noise_std >= 0.0
            && self.validation_fraction > 0.0
            && self.validation_fraction < 1.0)
        {
            // A validation fraction of 0 leaves no validation data: its loss would be NaN.
            return Err(format!(
                "dataset.noise_std must be ≥ 0 and validation_fraction in (0, 1) (got {}, {})",
                self.noise_std, self.validation_fraction
            )
            .into());
        }
        if !(self.extra_radius_min > 0.0
            && self.extra_radius_min <= self.extra_radius
            && self.extra_radius <= 10.0)
        {
            return Err(format!(
                "dataset.extra_radius_min and extra_radius must be 0 < min ≤ max ≤ 10 m (got {}, {})",
                self.extra_radius_min, self.extra_radius
            ).into());
        }
        let [lo, hi] = self.wall_length;
        if !(lo > 0.0 && lo <= hi && hi <= 100.0) || self.extra_walls > 64 {
            return Err(format!(
                "dataset.wall_length must be [low, high] with 0 < low ≤ high ≤ 100 m and extra_walls ≤ 64 (got [{lo}, {hi}], {})",
                self.extra_walls
            ).into());
        }
        if self.extra_speed[0] > self.extra_speed[1] || self.extra_speed[0] < 0.0 {
            return Err("dataset.extra_speed must be [low, high] with 0 ≤ low ≤ high".into());
        }
        let [nv, nw] = self.risk_bins;
        if !(self.risk_bins == [0, 0] || ((2..=64).contains(&nv) && (2..=64).contains(&nw))) {
            return Err(format!(
                "dataset.risk_bins must be [0, 0] (off) or two counts in 2 … 64 (got [{nv}, {nw}])"
            )
            .into());
        }
        if !(1..=8).contains(&self.risk_levels) {
            return Err(format!(
                "dataset.risk_levels must be 1 … 8 (got {})",
                self.risk_levels
            )
            .into());
        }
        let horizon_ok = self.risk_horizon > 0.0 && self.risk_horizon <= 10.0;
        if !(horizon_ok && self.risk_radius > 0.0 && self.risk_radius <= 5.0) {
            return Err(format!(
                "dataset.risk_horizon must be in (0, 10] s and risk_radius in (0, 5] m (got {}, {})",
                self.risk_horizon, self.risk_radius
            ).into());
        }
        if !(0.0..=1.0).contains(&self.risk_spread) {
            return Err(format!(
                "dataset.risk_spread must be in [0, 1], the sine of a heading error (got {})",
                self.risk_spread
            )
            .into());
        }
        if !(0.0..=1.0).contains(&self.random_scenes) {
            return Err(format!(
                "dataset.random_scenes must be a fraction in [0, 1] (got {})",
                self.random_scenes
            )
            .into());
        }
        if !(0.0..=2.1).contains(&self.label_horizon) {
            return Err(format!(
                "dataset.label_horizon must be in [0, 2.1] s, the plan window (got {})",
                self.label_horizon
            )
            .into());
        }
        Ok(())
    }

    /// Width of the network's non-scan input: the goal (2), and the velocity (2 more) with
    /// `velocity_input`.
    pub fn context(&self) -> usize {
        if self.velocity_input { 4 } else { 2 }
    }

    /// Whether the network is a risk head ([`DatasetConfig::risk_bins`]).
    pub fn risk(&self) -> bool {
        crate::planner::net::is_categorical(self.risk_bins)
    }

    /// The risk labels of a scene (body frame at the data point's last scan) at this
    /// configuration's grid, horizon, robot disc, levels and spread ([`risk_labels_levels`]); empty
    /// without a risk head.
    pub fn risk_labels(&self, obstacles: &[Obstacle], walls: &[Segment]) -> Vec<f32> {
        if !self.risk() {
            return Vec::new();
        }
        risk_labels_levels(
            obstacles,
            walls,
            self.risk_bins,
            self.risk_horizon,
            self.risk_radius,
            self.risk_levels,
            self.risk_spread,
        )
    }

    /// Samples between two history scans of a 50 Hz recording.
    pub fn scan_stride(&self) -> usize {
        (50.0 / self.scan_rate_hz).round().max(1.0) as usize
    }
}

/// Where a hallucination data point's local goal comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GoalMode {
    /// `goal_distance` along the recorded trajectory (the paper's).
    Along,
    /// `goal_distance` ahead of the robot's projection on the straight line between the plan
    /// window's first and last samples.
    Chord,
}

/// What a data point draws its obstacles from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A hallucinated obstacle set (index into the sets).
    Hallucinated(usize),
    /// No obstacles (open-space augmentation).
    OpenSpace,
}

/// One data point, before rendering.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    /// Index of the last scan's sample in the recording (a window's t = 0).
    pub end: usize,
    /// Its obstacles.
    pub source: Source,
}

/// One rendered data point.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Point {
    /// L × beams scans (m, clipped), oldest first.
    pub scans: Vec<f32>,
    /// Local goal unit vector in the robot frame at the last scan.
    pub goal: [f32; 2],
    /// The robot's measured velocity (v, ω) at the last scan.
    pub velocity: [f32; 2],
    /// The label (v, ω).
    pub cmd: [f32; 2],
    /// Risk labels, K_v × K_ω, v-major (1: the constant command hits an obstacle within the
    /// horizon); empty without [`DatasetConfig::risk_bins`].
    pub risk: Vec<f32>,
}

impl Point {
    /// The point seen in a mirror across the robot's x axis: each scan's beam order reversed,
    /// the goal's y, the label's ω and the velocity's ω negated, and the risk labels' ω order
    /// reversed (the grid's ω range is symmetric, so bin j mirrors to bin K_ω − 1 − j).
    pub fn mirror(&mut self, beams: usize, risk_omega_bins: usize) {
        for scan in self.scans.chunks_exact_mut(beams) {
            scan.reverse();
        }
        if !self.risk.is_empty() {
            for row in self.risk.chunks_exact_mut(risk_omega_bins) {
                row.reverse();
            }
        }
        self.goal[1] = -self.goal[1];
        self.cmd[1] = -self.cmd[1];
        self.velocity[1] = -self.velocity[1];
    }

    /// The network's non-scan input: the goal, then the velocity when `context` is 4.
    pub fn context(&self, context: usize) -> Vec<f32> {
        let mut c = self.goal.to_vec();
        if context == 4 {
            c.extend_from_slice(&self.velocity);
        }
        c
    }
}

/// A rendered batch, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Batch {
    /// Data points.
    pub len: usize,
    /// Scans [B, L, beams], oldest first.
    pub scans: Vec<f32>,
    /// The network's non-scan input [B, context]: the local goal unit vector, then the
    /// robot's velocity with [`DatasetConfig::velocity_input`].
    pub goal: Vec<f32>,
    /// Recorded commands (v, ω) [B, 2].
    pub cmd: Vec<f32>,
    /// Risk labels [B, levels·K_v·K_ω] (empty without a risk head).
    pub risk: Vec<f32>,
}

/// Anything the planner trainer can draw rendered data points from.
pub trait PointSource: Sync {
    /// Number of data points.
    fn len(&self) -> usize;
    /// True when there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// How points are rendered.
    fn config(&self) -> &DatasetConfig;
    /// Beams per scan.
    fn beams(&self) -> usize;
    /// Training and validation indices, with no overlap in time or world.
    fn split(&self) -> (Vec<usize>, Vec<usize>);
    /// One data point.
    fn render_one(&self, i: usize, epoch: u64, augment: bool) -> Point;
    /// The scene data point `i` is rendered and labelled from, in the body frame at its last
    /// scan: the obstacles (moving as p0 + v·τ, or, for simulated worlds, where they are at
    /// the last scan with their velocity then) and the still walls.
    fn scene(&self, i: usize, epoch: u64, augment: bool) -> (Vec<Obstacle>, Vec<Segment>);
    /// Renders the items `idx` in parallel into one batch.
    fn render(&self, idx: &[usize], epoch: u64, augment: bool) -> Batch {
        let l = self.config().history;
        let ctx = self.config().context();
        let beams = self.beams();
        let rows: Vec<Point> = idx
            .par_iter()
            .map(|&i| self.render_one(i, epoch, augment))
            .collect();
        let mut b = Batch {
            len: rows.len(),
            scans: Vec::with_capacity(rows.len() * l * beams),
            goal: Vec::with_capacity(rows.len() * ctx),
            cmd: Vec::with_capacity(rows.len() * 2),
            risk: Vec::new(),
        };
        for p in rows {
            b.risk.extend_from_slice(&p.risk);
            b.scans.extend_from_slice(&p.scans);
            b.goal.extend_from_slice(&p.goal);
            if ctx == 4 {
                b.goal.extend_from_slice(&p.velocity);
            }
            b.cmd.extend_from_slice(&p.cmd);
        }
        b
    }
}

/// Several point sources trained as one: point indices run through the parts in order, and
/// each part keeps its own split and its own render seeds. All parts must render the same
/// inputs and labels (history, beams, network input, risk grid and levels).
pub struct ConcatSource<'a> {
    parts: Vec<&'a dyn PointSource>,
    offsets: Vec<usize>,
}

impl<'a> ConcatSource<'a> {
    /// Joins `parts`; refuses parts whose points would not fit one network.
    pub fn new(parts: Vec<&'a dyn PointSource>) -> Result<Self, crate::LearnError> {
        let Some(first) = parts.first() else {
            return Err(crate::LearnError::Input("no data sources to join".into()));
        };
        let key = |p: &dyn PointSource| {
            let c = p.config();
            (
                c.history,
                c.context(),
                c.risk_bins,
                c.risk_levels,
                p.beams(),
            )
        };
        let k0 = key(*first);
        for (n, p) in parts.iter().enumerate().skip(1) {
            let k = key(*p);
            if k != k0 {
                return Err(crate::LearnError::Input(format!(
                    "data source {n} renders other points than the first: (history, network input, risk grid, levels, beams) {k:?} against {k0:?}"
                )));
            }
        }
        let mut offsets = Vec::with_capacity(parts.len());
        let mut n = 0;
        for p in &parts {
            offsets.push(n);
            n += p.len();
        }
        Ok(ConcatSource { parts, offsets })
    }

    /// The part holding point `i` and its index there.
    fn locate(&self, i: usize) -> (usize, usize) {
        let k = self.offsets.partition_point(|&o| o <= i) - 1;
        (k, i - self.offsets[k])
    }
}

impl PointSource for ConcatSource<'_> {
    fn len(&self) -> usize {
        self.parts.iter().map(|p| p.len()).sum()
    }

    fn config(&self) -> &DatasetConfig {
        self.parts[0].config()
    }

    fn beams(&self) -> usize {
        self.parts[0].beams()
    }

    fn split(&self) -> (Vec<usize>, Vec<usize>) {
        let (mut t, mut v) = (Vec::new(), Vec::new());
        for (p, &o) in self.parts.iter().zip(&self.offsets) {
            let (pt, pv) = p.split();
            t.extend(pt.into_iter().map(|i| i + o));
            v.extend(pv.into_iter().map(|i| i + o));
        }
        (t, v)
    }

    fn render_one(&self, i: usize, epoch: u64, augment: bool) -> Point {
        let (k, j) = self.locate(i);
        self.parts[k].render_one(j, epoch, augment)
    }

    fn scene(&self, i: usize, epoch: u64, augment: bool) -> (Vec<Obstacle>, Vec<Segment>) {
        let (k, j) = self.locate(i);
        self.parts[k].scene(j, epoch, augment)
    }
}

/// The data set: a recording, its obstacle sets, and the list of data points.
pub struct PlannerDataset {
    rec: Recording,
    sets: Vec<ObstacleSet>,
    items: Vec<Item>,
    cfg: DatasetConfig,
    lidar: Lidar,
}

/// A problem building the data set.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A set refers to a sample the recording does not have, or one without enough history.
    #[error(
        "obstacle set {set} refers to window {window}, which the recording (of {len} samples) cannot serve"
    )]
    BadWindow {
        /// Set index.
        set: usize,
        /// Its window.
        window: usize,
        /// Recording length.
        len: usize,
    },
    /// Nothing to learn from.
    #[error(
        "no data points: the obstacle sets are empty and no window is fast enough for open space"
    )]
    Empty,
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] lflh_core::InvalidSetting),
}

impl PlannerDataset {
    /// Builds the list of data points. Sets whose window lacks the scan history are
    /// skipped (counted in the second value).
    pub fn new(
        rec: Recording,
        sets: Vec<ObstacleSet>,
        cfg: DatasetConfig,
        lidar: LidarSpec,
    ) -> Result<(Self, usize), DatasetError> {
        cfg.validate().map_err(DatasetError::Config)?;
        let lidar = Lidar::new(LidarSpec {
            noise_std: 0.0,
            ..lidar
        });
        let span = cfg.scan_stride() * (cfg.history - 1);
        let samples = rec.samples();
        let mut items = Vec::new();
        let mut skipped = 0;
        let mut windows = Vec::new();
        for (i, s) in sets.iter().enumerate() {
            if s.window >= samples.len() {
                return Err(DatasetError::BadWindow {
                    set: i,
                    window: s.window,
                    len: samples.len(),
                });
            }
            if let Some(l) = s.label
                && l >= samples.len()
            {
                return Err(DatasetError::BadWindow {
                    set: i,
                    window: l,
                    len: samples.len(),
                });
            }
            if !has_history(&rec, s.window, span) {
                skipped += 1;
                continue;
            }
            items.push(Item {
                end: s.window,
                source: Source::Hallucinated(i),
            });
            windows.push(s.window);
        }
        windows.dedup();
        for w in windows {
            // Mean speed over the window's label (0 … 2.1 s).
            let hi = (w + 105).min(samples.len() - 1);
            let v = samples[w..=hi].iter().map(|s| s.vel.v).sum::<f64>() / (hi - w + 1) as f64;
            if v > cfg.open_space_speed {
                items.push(Item {
                    end: w,
                    source: Source::OpenSpace,
                });
            }
        }
        if items.is_empty() {
            return Err(DatasetError::Empty);
        }
        Ok((
            PlannerDataset {
                rec,
                sets,
                items,
                cfg,
                lidar,
            },
            skipped,
        ))
    }

    /// The data points.
    pub fn items(&self) -> &[Item] {
        &self.items
    }
}

impl PointSource for PlannerDataset {
    /// The scene of data point `i` in epoch `epoch`, in the body frame at its end (the
    /// window's t = 0): its obstacles (the set's, or random ones, plus the random extras)
    /// moving as p0 + v·τ, and its still walls. What `render_one` renders and labels.
    fn scene(&self, i: usize, epoch: u64, augment: bool) -> (Vec<Obstacle>, Vec<Segment>) {
        let (o, w, _) = self.draw_scene(i, epoch, augment);
        (o, w)
    }

    fn len(&self) -> usize {
        self.items.len()
    }

    fn config(&self) -> &DatasetConfig {
        &self.cfg
    }

    fn beams(&self) -> usize {
        self.lidar.spec().beams
    }

    /// The validation part is the last `validation_fraction` of the recording's time, with a
    /// margin so that no window overlaps both parts.
    fn split(&self) -> (Vec<usize>, Vec<usize>) {
        let n = self.rec.len();
        let cut = ((1.0 - self.cfg.validation_fraction) * n as f64) as usize;
        // Windows span 2.4 s; keep a gap so that none straddles the cut.
        let margin = 121 + self.cfg.scan_stride() * self.cfg.history;
        let mut train = Vec::new();
        let mut val = Vec::new();
        for (i, it) in self.items.iter().enumerate() {
            if it.end + margin < cut {
                train.push(i);
            } else if it.end >= cut + margin.min(n / 20) {
                val.push(i);
            }
        }
        (train, val)
    }

    /// `epoch` enters the seed: each epoch draws new extra obstacles, noise and mirrors;
    /// `augment = false` renders without them (for validation).
    fn render_one(&self, i: usize, epoch: u64, augment: bool) -> Point {
        let cfg = &self.cfg;
        let it = &self.items[i];
        let samples = self.rec.samples();
        let origin = samples[it.end].pose;
        let stride = cfg.scan_stride();
        let (obstacles, walls, mut rng) = self.draw_scene(i, epoch, augment);
        let beams = self.beams();
        let mut scans = vec![0f32; cfg.history * beams];
        let mut scene = Scene::default();
        let noise = Normal::new(0.0, cfg.noise_std.max(1e-12)).expect("valid σ");
        for h in 0..cfg.history {
            let back = (cfg.history - 1 - h) * stride;
            let k = it.end - back;
            let tau = samples[k].t - samples[it.end].t;
            let pose = origin.relative(&samples[k].pose);
            scene.clear();
            scene.segments.extend_from_slice(&walls);
            for o in &obstacles {
                let c = Vec2::new(o.p0[0] + o.v[0] * tau, o.p0[1] + o.v[1] * tau);
                match o.shape {
                    Shape::Circle(r) => scene.circles.push(Circle {
                        center: c,
                        radius: r,
                    }),
                    Shape::Ellipse([a, b]) => scene.ellipses.push(lflh_core::Ellipse {
                        center: c,
                        semi_axes: Vec2::new(a, b),
                    }),
                }
            }
            let out = &mut scans[h * beams..(h + 1) * beams];
            self.lidar
                .cast(&self.lidar.spec().sensor_pose(&pose), &scene, out);
            for r in out.iter_mut() {
                let mut v = (*r as f64).min(cfg.clip);
                if augment && cfg.noise_std > 0.0 {
                    v = (v + noise.sample(&mut rng)).max(0.0);
                }
                *r = v as f32;
            }
        }
        // A set made for a goal of its own (the detour proposal) is learnt with that goal, and
        // a relabelled set with the command of the window whose motion was chosen for it.
        let (own, label) = match it.source {
            Source::Hallucinated(s) => (self.sets[s].goal, self.sets[s].label),
            Source::OpenSpace => (None, None),
        };
        let mut g = match (own, cfg.goal_mode) {
            (Some([x, y]), _) => Vec2::new(x, y),
            (None, GoalMode::Along) => goal_at(&self.rec, it.end, cfg.goal_distance),
            (None, GoalMode::Chord) => chord_goal_at(&self.rec, it.end, cfg.goal_distance),
        };
        if augment && cfg.goal_noise_deg > 0.0 {
            let a: f64 = rand_distr::StandardNormal.sample(&mut rng);
            let a = a * cfg.goal_noise_deg.to_radians();
            g = Vec2::new(g.x * a.cos() - g.y * a.sin(), g.x * a.sin() + g.y * a.cos());
        }
        let from = label.unwrap_or(it.end);
        let cmd = if cfg.label_horizon > 0.0 {
            let t0 = samples[from].t;
            let span: Vec<_> = samples[from..]
                .iter()
                .take_while(|s| s.t - t0 <= cfg.label_horizon + 1e-9)
                .collect();
            let n = span.len().max(1) as f64;
            lflh_core::Twist {
                v: span.iter().map(|s| s.cmd.v).sum::<f64>() / n,
                omega: span.iter().map(|s| s.cmd.omega).sum::<f64>() / n,
            }
        } else {
            samples[from].cmd
        };
        // The state the scans are seen from: the measured velocity at the last scan.
        let vel = samples[it.end].vel;
        let risk = cfg.risk_labels(&obstacles, &walls);
        let mut p = Point {
            scans,
            goal: [g.x as f32, g.y as f32],
            velocity: [vel.v as f32, vel.omega as f32],
            cmd: [cmd.v as f32, cmd.omega as f32],
            risk,
        };
        if augment && rng.random_bool(cfg.mirror_prob) {
            p.mirror(beams, cfg.risk_bins[1]);
        }
        p
    }
}

impl PlannerDataset {
    /// [`PlannerDataset::scene`], with the data point's generator after the scene's draws
    /// (its noise and mirror come next).
    fn draw_scene(
        &self,
        i: usize,
        epoch: u64,
        augment: bool,
    ) -> (Vec<Obstacle>, Vec<Segment>, lflh_core::rng::Rng) {
        let cfg = &self.cfg;
        let it = &self.items[i];
        let samples = self.rec.samples();
        let mut rng = rng_for(cfg.seed, &[11, epoch, i as u64]);
        let origin = samples[it.end].pose;
        // Obstacles in the body frame at the data point's end (the window's t = 0).
        let mut obstacles: Vec<Obstacle> = match it.source {
            Source::Hallucinated(s) => self.scene_obstacles(s, it.end, &origin),
            Source::OpenSpace => Vec::new(),
        };
        // A risk head learns from every obstacle near the robot, so open space gets them too.
        if augment && (cfg.risk() || matches!(it.source, Source::Hallucinated(_))) {
            let k = rng.random_range(0..=cfg.extra_obstacles);
            for _ in 0..k {
                if let Some(o) = self.extra_obstacle(it.end, &origin, None, &mut rng) {
                    obstacles.push(o);
                }
            }
        }
        // Drawn after everything else, and only when asked for: without walls the draws
        // (and so every earlier model's data) stay as they were.
        let mut walls = Vec::new();
        if augment && cfg.extra_walls > 0 {
            let k = rng.random_range(0..=cfg.extra_walls);
            for _ in 0..k {
                if let Some(w) = self.extra_wall(it.end, &origin, &mut rng) {
                    walls.push(w);
                }
            }
        }
        (obstacles, walls, rng)
    }

    /// The obstacles of hallucinated set `s` as the planner learns from them: the set's own,
    /// or, for the sets that [`DatasetConfig::random_scenes`] picks, random ones of the same
    /// radii (an obstacle for which 20 draws find no clear place keeps its hallucinated one).
    pub fn scene_obstacles(&self, s: usize, end: usize, origin: &Pose2) -> Vec<Obstacle> {
        let cfg = &self.cfg;
        let own = &self.sets[s].obstacles;
        if cfg.random_scenes <= 0.0 {
            return own.clone();
        }
        // Seeded by the set alone: the same replacement in every epoch and for validation.
        let mut rng = rng_for(cfg.seed, &[13, s as u64]);
        if !rng.random_bool(cfg.random_scenes) {
            return own.clone();
        }
        own.iter()
            .map(|o| {
                let radius = match o.shape {
                    Shape::Circle(r) => r,
                    Shape::Ellipse([a, b]) => a.max(b),
                };
                self.extra_obstacle(end, origin, Some(radius), &mut rng)
                    .unwrap_or(*o)
            })
            .collect()
    }

    /// A random moving circle, in the body frame at `end`, whose surface stays clear of the
    /// robot's recorded positions over the data point's history and `extra_horizon` after
    /// it; `None` after 20 failed draws. Its radius is `radius`, or drawn as the extra
    /// obstacles' are.
    fn extra_obstacle(
        &self,
        end: usize,
        origin: &Pose2,
        radius: Option<f64>,
        rng: &mut lflh_core::rng::Rng,
    ) -> Option<Obstacle> {
        let cfg = &self.cfg;
        let samples = self.rec.samples();
        let first = end - cfg.scan_stride() * (cfg.history - 1);
        let last = (end + (cfg.extra_horizon * 50.0) as usize).min(samples.len() - 1);
        let t_end = samples[end].t;
        for _ in 0..20 {
            let r = rng.random_range(0.5..4.0);
            let th = rng.random_range(-2.356..2.356f64);
            let speed = rng.random_range(cfg.extra_speed[0]..=cfg.extra_speed[1]);
            let dir = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            // One radius unless a range is asked for (so the paper's draws stay as they were).
            let radius = match radius {
                Some(r) => r,
                None if cfg.extra_radius_min < cfg.extra_radius => {
                    rng.random_range(cfg.extra_radius_min..=cfg.extra_radius)
                }
                None => cfg.extra_radius,
            };
            let o = Obstacle {
                p0: [r * th.cos(), r * th.sin()],
                v: [speed * dir.cos(), speed * dir.sin()],
                shape: Shape::Circle(radius),
            };
            let clear = (first..=last).step_by(5).all(|k| {
                let tau = samples[k].t - t_end;
                let p = origin.inverse_transform_point(samples[k].pose.position());
                let c = Vec2::new(o.p0[0] + o.v[0] * tau, o.p0[1] + o.v[1] * tau);
                (p - c).norm() - radius > cfg.extra_clearance
            });
            if clear {
                return Some(o);
            }
        }
        None
    }

    /// A random still wall segment in the body frame at `end` (see
    /// [`DatasetConfig::extra_walls`]), at least `risk_radius` from the robot's recorded
    /// positions over the data point's history; `None` after 20 failed draws.
    fn extra_wall(
        &self,
        end: usize,
        origin: &Pose2,
        rng: &mut lflh_core::rng::Rng,
    ) -> Option<Segment> {
        let cfg = &self.cfg;
        let samples = self.rec.samples();
        let first = end - cfg.scan_stride() * (cfg.history - 1);
        for _ in 0..20 {
            let d = rng.random_range(0.5..5.0);
            let bearing = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let dir = rng.random_range(0.0..std::f64::consts::PI);
            let len = rng.random_range(cfg.wall_length[0]..=cfg.wall_length[1]);
            let c = Vec2::new(d * bearing.cos(), d * bearing.sin());
            let half = Vec2::new(dir.cos(), dir.sin()) * (0.5 * len);
            let w = Segment::new(c - half, c + half);
            let clear = (first..=end).step_by(cfg.scan_stride()).all(|k| {
                let p = origin.inverse_transform_point(samples[k].pose.position());
                w.distance_to_point(p) > cfg.risk_radius
            });
            if clear {
                return Some(w);
            }
        }
        None
    }
}

/// A disc seen from `pose`, as a risk label takes it: its centre and velocity in the body
/// frame, moving on at that velocity.
pub fn body_frame_obstacle(pose: &Pose2, centre: Vec2, velocity: Vec2, radius: f64) -> Obstacle {
    let c = pose.inverse_transform_point(centre);
    let v = velocity.rotated(-pose.yaw);
    Obstacle {
        p0: [c.x, c.y],
        v: [v.x, v.y],
        shape: Shape::Circle(radius),
    }
}

/// A world's walls seen from `pose`, as the risk labels take them: every segment, and every
/// box as its four edges, in the body frame.
pub fn body_frame_walls(
    pose: &Pose2,
    boxes: &[lflh_core::Aabb],
    segments: &[Segment],
) -> Vec<Segment> {
    let body = |a: Vec2, b: Vec2| {
        Segment::new(
            pose.inverse_transform_point(a),
            pose.inverse_transform_point(b),
        )
    };
    let mut walls: Vec<Segment> = segments.iter().map(|s| body(s.a, s.b)).collect();
    for w in boxes {
        let c = w.corners();
        for k in 0..4 {
            walls.push(body(c[k], c[(k + 1) % 4]));
        }
    }
    walls
}

/// Step of the risk labels' collision check (s).
pub const RISK_DT: f64 = 0.05;

/// The position after `t` seconds of the constant command (v, ω) from the origin facing +x
/// (the exact arc of a unicycle).
pub fn arc_position(v: f64, omega: f64, t: f64) -> Vec2 {
    lflh_core::geom::integrate_unicycle(&Pose2::default(), lflh_core::Twist::new(v, omega), t)
        .position()
}

/// The risk labels of `obstacles` (body frame at the data point's end, moving as p0 + v·τ)
/// and still `walls`: for each command of the K_v × K_ω grid (v-major), 1 if a disc of
/// `radius` driven at that constant command from the origin comes within an obstacle's
/// radius of its centre, or within `radius` of a wall, at some instant of (0, `horizon`]
/// (checked every [`RISK_DT`]), else 0. An ellipse counts as the circle of its larger
/// semi-axis (conservative).
pub fn risk_labels(
    obstacles: &[Obstacle],
    walls: &[Segment],
    bins: [usize; 2],
    horizon: f64,
    radius: f64,
) -> Vec<f32> {
    risk_labels_levels(obstacles, walls, bins, horizon, radius, 1, 0.0)
}

/// [`risk_labels`] at `levels` look-ahead levels, level-major: level h (1 … `levels`) holds
/// the labels of a collision within `horizon`·h/`levels` (rounded to [`RISK_DT`]), so the
/// last level is [`risk_labels`]'s. With `spread` κ > 0 each obstacle's radius grows to
/// r + κ·‖v‖·τ at time τ (its heading uncertain, [`DatasetConfig::risk_spread`]); 0 gives
/// [`risk_labels`]'s constant-velocity discs.
pub fn risk_labels_levels(
    obstacles: &[Obstacle],
    walls: &[Segment],
    bins: [usize; 2],
    horizon: f64,
    radius: f64,
    levels: usize,
    spread: f64,
) -> Vec<f32> {
    use crate::planner::net::{BIN_OMEGA, BIN_V, bin_centre};
    let [nv, nw] = bins;
    let levels = levels.max(1);
    let steps = (horizon / RISK_DT).round().max(1.0) as usize;
    let k = nv * nw;
    let mut out = vec![0f32; k * levels];
    // Each obstacle's radius and its growth rate (κ·speed), once.
    let discs: Vec<(f64, f64)> = obstacles
        .iter()
        .map(|o| {
            let r = match o.shape {
                Shape::Circle(r) => r,
                Shape::Ellipse([a, b]) => a.max(b),
            };
            (r, spread * o.v[0].hypot(o.v[1]))
        })
        .collect();
    for i in 0..nv {
        let v = bin_centre(BIN_V, nv, i) as f64;
        for j in 0..nw {
            let w = bin_centre(BIN_OMEGA, nw, j) as f64;
            // The first step that collides, if any within the horizon.
            let first = (1..=steps).find(|&s| {
                let t = s as f64 * RISK_DT;
                let p = arc_position(v, w, t);
                obstacles.iter().zip(&discs).any(|(o, &(r0, grow))| {
                    let r = r0 + grow * t;
                    let c = Vec2::new(o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t);
                    // Squared distances: the square roots were most of the labelling's cost.
                    (p - c).norm_sq() < (r + radius) * (r + radius)
                }) || walls
                    .iter()
                    .any(|w| w.distance_sq_to_point(p) < radius * radius)
            });
            if let Some(first) = first {
                for h in 1..=levels {
                    let within = if h == levels {
                        steps
                    } else {
                        (horizon * h as f64 / levels as f64 / RISK_DT).round() as usize
                    };
                    if first <= within {
                        out[(h - 1) * k + i * nw + j] = 1.0;
                    }
                }
            }
        }
    }
    out
}

/// True when the `span` samples before `end` exist and contain no gap.
fn has_history(rec: &Recording, end: usize, span: usize) -> bool {
    if end < span.max(WINDOW_BEFORE) {
        return false;
    }
    let s = rec.samples();
    ((s[end].t - s[end - span].t) - span as f64 * 0.02).abs() < 0.011
}

/// The chord goal of sample `i`: the unit vector, in the robot frame at `i`, towards the
/// point `dist` metres ahead of the robot's projection on the straight line from sample
/// i − 8 to sample i + 112 (the plan window's ends, clamped to the recording), the way a
/// straight global path gives the goal at deployment.
pub fn chord_goal_at(rec: &Recording, i: usize, dist: f64) -> Vec2 {
    let s = rec.samples();
    let a = s[i.saturating_sub(WINDOW_BEFORE)].pose.position();
    let b = s[(i + 112).min(s.len() - 1)].pose.position();
    let pose = s[i].pose;
    let Some(dir) = (b - a).normalized() else {
        return goal_at(rec, i, dist);
    };
    let along = (pose.position() - a).dot(dir);
    let target = a + dir * (along + dist);
    pose.inverse_transform_point(target)
        .normalized()
        .unwrap_or(Vec2::new(1.0, 0.0))
}

/// The local goal of sample `i`: the unit vector, in the robot frame at `i`, towards the
/// point `dist` metres further along the recorded trajectory (its last point if the
/// recording ends first).
pub fn goal_at(rec: &Recording, i: usize, dist: f64) -> Vec2 {
    let s = rec.samples();
    let pose = s[i].pose;
    let mut acc = 0.0;
    let mut target = s[s.len() - 1].pose.position();
    for k in i + 1..s.len() {
        acc += (s[k].pose.position() - s[k - 1].pose.position()).norm();
        if acc >= dist {
            target = s[k].pose.position();
            break;
        }
    }
    let g = pose.inverse_transform_point(target);
    let n = g.norm();
    if n < 1e-9 {
        Vec2::new(1.0, 0.0)
    } else {
        g * (1.0 / n)
    }
}
