//! `risk-oracle`: a privileged diagnostic, not a deployable planner. It makes the risk head's
//! choice ([`crate::planner::deploy::risk_ranking`]) from the true risk labels instead of
//! predicted ones: every obstacle's present position and velocity (from the harness's oracle,
//! moving on at that velocity, as the training labels assume; a Roomba that turns or
//! bounces does not) and the world's walls, labelled
//! by [`crate::planner::data::risk_labels_levels`] at the same grid, horizon, levels and robot
//! radius as the network's. What it reaches is the ceiling of a perfect risk head with that
//! choice: a suite on which it fails is one where the choice, not the network, is short.
//!
//! [`audit`] (`dyna-lflh planner audit`) is the same labelling turned on a trained risk head:
//! the learned planner drives as deployed, and at every control step its predicted risks are
//! scored against the true labels of the state it is in ([`RiskAudit`]), so that its errors
//! on its own closed-loop states can be set beside its validation loss on the training data.

use crate::decoder::{Obstacle, Shape};
use crate::planner::data::{body_frame_obstacle, body_frame_walls, risk_labels_levels};
use crate::planner::deploy::{
    LearnedFactory, LearnedPlanner, RiskSpec, goal_direction, risk_ranking, risk_ranking_indexed,
};
use lflh_core::{Scan, Twist, Vec2};
use lflh_planners::expert::Oracle;
use lflh_planners::{LocalPlanner, Observation, PlannerFactory};
use lflh_sim::SimConfig;
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Suite};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// Settings of the risk oracle (the network's defaults: see
/// [`crate::planner::data::DatasetConfig`] and [`crate::planner::deploy::DeployConfig`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RiskOracleConfig {
    /// Command grid K_v × K_ω.
    pub bins: [usize; 2],
    /// Look-ahead of the labels (s).
    pub horizon: f64,
    /// Look-ahead levels.
    pub levels: usize,
    /// Radius of the robot's disc in the labels (m).
    pub radius: f64,
    /// Heading uncertainty of the moving obstacles in the labels
    /// ([`crate::planner::data::DatasetConfig::risk_spread`]; 0 = constant velocity).
    pub spread: f64,
    /// Risk weight of the choice.
    pub risk_weight: f64,
    /// Local goal distance along the global path (m).
    pub goal_distance: f64,
}

impl Default for RiskOracleConfig {
    fn default() -> Self {
        let d = crate::planner::data::DatasetConfig::default();
        let p = crate::planner::deploy::DeployConfig::default();
        RiskOracleConfig {
            bins: d.risk_bins,
            horizon: d.risk_horizon,
            levels: d.risk_levels,
            radius: d.risk_radius,
            spread: d.risk_spread,
            risk_weight: p.risk_weight,
            goal_distance: p.goal_distance,
        }
    }
}

impl RiskOracleConfig {
    /// Checks the values (`planners.risk_oracle` in messages).
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        let [nv, nw] = self.bins;
        if !((2..=64).contains(&nv) && (2..=64).contains(&nw)) {
            return Err(format!(
                "planners.risk_oracle.bins must be two counts in 2 … 64 (got [{nv}, {nw}])"
            )
            .into());
        }
        if !(1..=8).contains(&self.levels) {
            return Err(format!(
                "planners.risk_oracle.levels must be 1 … 8 (got {})",
                self.levels
            )
            .into());
        }
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            lflh_planners::check_range(&format!("planners.risk_oracle.{name}"), v, lo, hi)
        };
        r("horizon", self.horizon, 1e-3, 10.0)?;
        r("radius", self.radius, 1e-3, 5.0)?;
        r("spread", self.spread, 0.0, 1.0)?;
        r("risk_weight", self.risk_weight, 0.0, 1e6)?;
        r("goal_distance", self.goal_distance, 1e-3, 1e3)
    }
}

/// The planner; without an oracle it cannot see and stands still.
pub struct RiskOraclePlanner {
    cfg: RiskOracleConfig,
    oracle: Option<Oracle>,
}

impl RiskOraclePlanner {
    /// A risk oracle (an invalid config is refused by [`RiskOracleFactory::new`]).
    fn new(cfg: RiskOracleConfig, oracle: Option<Oracle>) -> Self {
        RiskOraclePlanner { cfg, oracle }
    }
}

/// Labels as logits that are certain: σ(±30) is 0 or 1 to f64's precision, so the ranking
/// of these logits is the ranking of the labels.
fn certain_logits(labels: &[f32]) -> Vec<f32> {
    labels
        .iter()
        .map(|&l| if l > 0.5 { 30.0 } else { -30.0 })
        .collect()
}

/// The true risk labels of the world around the robot now: obstacles in the body frame with
/// the velocity they have now, walls as segments.
fn labels(oracle: &Oracle, obs: &Observation, cfg: &RiskOracleConfig) -> Vec<f32> {
    labels_of(oracle, obs, cfg, None)
}

/// [`labels`], counting only the obstacles in `view` when it is given: (angle_min,
/// angle_max, range_max) of the LiDAR in the body frame; an obstacle is in view when its
/// centre's bearing is within the angles and its surface within range (occlusion ignored).
fn labels_of(
    oracle: &Oracle,
    obs: &Observation,
    cfg: &RiskOracleConfig,
    view: Option<(f64, f64, f64)>,
) -> Vec<f32> {
    let pose = obs.odom.pose;
    let obstacles: Vec<Obstacle> = oracle
        .circles()
        .iter()
        .zip(oracle.velocities())
        .filter(|(c, _)| {
            view.is_none_or(|(lo, hi, range)| {
                let p = pose.inverse_transform_point(c.center);
                let bearing = p.y.atan2(p.x);
                (lo..=hi).contains(&bearing) && p.norm() - c.radius <= range
            })
        })
        .map(|(c, v)| body_frame_obstacle(&pose, c.center, v, c.radius))
        .collect();
    let (boxes, segments) = oracle.walls();
    let walls = body_frame_walls(&pose, boxes, segments);
    risk_labels_levels(
        &obstacles,
        &walls,
        cfg.bins,
        cfg.horizon,
        cfg.radius,
        cfg.levels,
        cfg.spread,
    )
}

impl LocalPlanner for RiskOraclePlanner {
    fn name(&self) -> &str {
        "risk-oracle"
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        let Some(oracle) = self.oracle.as_mut() else {
            return Twist::ZERO;
        };
        oracle.advance_to(obs.time);
        let oracle = self.oracle.as_ref().expect("present");
        let cfg = &self.cfg;
        let logits = certain_logits(&labels(oracle, obs, cfg));
        let goal = goal_direction(obs, cfg.goal_distance);
        let spec = RiskSpec {
            bins: cfg.bins,
            horizon: cfg.horizon,
            levels: cfg.levels,
        };
        risk_ranking(&spec, &logits, goal, cfg.risk_weight)
            .first()
            .map_or(Twist::ZERO, |c| c.1)
    }
}

/// Makes risk oracles: with the harness's oracle they see the world; without one they stand
/// still.
pub struct RiskOracleFactory(RiskOracleConfig);

impl RiskOracleFactory {
    /// A factory, or the config's validation message.
    pub fn new(cfg: RiskOracleConfig) -> Result<Self, lflh_core::InvalidSetting> {
        cfg.validate()?;
        Ok(RiskOracleFactory(cfg))
    }
}

impl PlannerFactory for RiskOracleFactory {
    fn name(&self) -> String {
        "risk-oracle".into()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        Box::new(RiskOraclePlanner::new(self.0.clone(), None))
    }
    fn make_privileged(&self, oracle: Oracle) -> Box<dyn LocalPlanner> {
        Box::new(RiskOraclePlanner::new(self.0.clone(), Some(oracle)))
    }
}

/// Predicted-probability bins of [`RiskAudit`]'s histograms (for the AUC).
pub const AUDIT_BINS: usize = 200;

/// A risk head's predictions along its own closed-loop states against the true labels there
/// (collision of each grid command within each look-ahead level, as the risk oracle labels
/// them). A prediction is positive when σ(logit) > 0.5.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RiskAudit {
    /// Control steps scored.
    pub steps: u64,
    /// Labels scored (steps × commands × levels).
    pub labels: u64,
    /// Labels that are collisions.
    pub positives: u64,
    /// Collisions predicted as collisions.
    pub true_positives: u64,
    /// Safe labels predicted as collisions.
    pub false_positives: u64,
    /// Collisions predicted safe.
    pub false_negatives: u64,
    /// Sum of the binary cross-entropies (nats; the training loss per label is its mean).
    pub bce_sum: f64,
    /// Sum of the squared errors of the probabilities.
    pub brier_sum: f64,
    /// Steps whose best-ranked command (the network's choice before the safety check)
    /// collides within the horizon on the true labels.
    pub chosen_collides: u64,
    /// Of those, steps where some command of the grid was truly free.
    pub chosen_collides_avoidably: u64,
    /// Steps on which every command of the grid collides.
    pub no_free_command: u64,
    /// Steps on which the network's choice is the risk oracle's.
    pub same_as_oracle: u64,
    /// Histogram of σ(logit) over [0, 1] in [`AUDIT_BINS`] bins, of the collision labels.
    pub hist_positive: Vec<u64>,
    /// The same for the safe labels.
    pub hist_negative: Vec<u64>,
}

impl Default for RiskAudit {
    fn default() -> Self {
        RiskAudit {
            steps: 0,
            labels: 0,
            positives: 0,
            true_positives: 0,
            false_positives: 0,
            false_negatives: 0,
            bce_sum: 0.0,
            brier_sum: 0.0,
            chosen_collides: 0,
            chosen_collides_avoidably: 0,
            no_free_command: 0,
            same_as_oracle: 0,
            hist_positive: vec![0; AUDIT_BINS],
            hist_negative: vec![0; AUDIT_BINS],
        }
    }
}

impl RiskAudit {
    /// Scores one control step: `logits` the network's outputs, `labels` the true labels
    /// (both level-major, v-major within a level, as [`risk_labels_levels`]), `goal` the goal
    /// direction and `weight` the choice's risk weight.
    pub fn add_step(
        &mut self,
        spec: &RiskSpec,
        logits: &[f32],
        labels: &[f32],
        goal: Vec2,
        weight: f64,
    ) {
        assert_eq!(logits.len(), labels.len(), "one logit per label");
        self.steps += 1;
        for (&y, &t) in logits.iter().zip(labels) {
            let y = y as f64;
            let positive = t > 0.5;
            let p = crate::planner::deploy::sigmoid(y);
            self.labels += 1;
            // log(1 + e^y) − t·y, written to stay finite for large |y|.
            let softplus = y.max(0.0) + (-y.abs()).exp().ln_1p();
            self.bce_sum += softplus - if positive { y } else { 0.0 };
            self.brier_sum += (p - if positive { 1.0 } else { 0.0 }).powi(2);
            let bin = ((p * AUDIT_BINS as f64) as usize).min(AUDIT_BINS - 1);
            if positive {
                self.positives += 1;
                self.hist_positive[bin] += 1;
                if p > 0.5 {
                    self.true_positives += 1;
                } else {
                    self.false_negatives += 1;
                }
            } else {
                self.hist_negative[bin] += 1;
                if p > 0.5 {
                    self.false_positives += 1;
                }
            }
        }
        let k = spec.bins[0] * spec.bins[1];
        let last = (spec.levels.max(1) - 1) * k;
        let collides = |c: usize| labels[last + c] > 0.5;
        let chosen = risk_ranking_indexed(spec, logits, goal, weight)[0].1;
        let oracle = risk_ranking_indexed(spec, &certain_logits(labels), goal, weight)[0].1;
        let free = (0..k).any(|c| !collides(c));
        if !free {
            self.no_free_command += 1;
        }
        if collides(chosen) {
            self.chosen_collides += 1;
            if free {
                self.chosen_collides_avoidably += 1;
            }
        }
        if chosen == oracle {
            self.same_as_oracle += 1;
        }
    }

    /// Adds `other`'s counts to these.
    pub fn merge(&mut self, other: &RiskAudit) {
        self.steps += other.steps;
        self.labels += other.labels;
        self.positives += other.positives;
        self.true_positives += other.true_positives;
        self.false_positives += other.false_positives;
        self.false_negatives += other.false_negatives;
        self.bce_sum += other.bce_sum;
        self.brier_sum += other.brier_sum;
        self.chosen_collides += other.chosen_collides;
        self.chosen_collides_avoidably += other.chosen_collides_avoidably;
        self.no_free_command += other.no_free_command;
        self.same_as_oracle += other.same_as_oracle;
        for (a, b) in self.hist_positive.iter_mut().zip(&other.hist_positive) {
            *a += b;
        }
        for (a, b) in self.hist_negative.iter_mut().zip(&other.hist_negative) {
            *a += b;
        }
    }

    /// The area under the ROC curve of the predicted probabilities: the chance that a
    /// collision label gets a higher probability than a safe one, ties (here: the same
    /// histogram bin) counted half. `None` without labels of both kinds.
    pub fn auc(&self) -> Option<f64> {
        let pos: u64 = self.hist_positive.iter().sum();
        let neg: u64 = self.hist_negative.iter().sum();
        if pos == 0 || neg == 0 {
            return None;
        }
        let mut below = 0u64; // safe labels in lower bins
        let mut wins = 0.0;
        for (p, n) in self.hist_positive.iter().zip(&self.hist_negative) {
            wins += *p as f64 * (below as f64 + 0.5 * *n as f64);
            below += n;
        }
        Some(wins / (pos as f64 * neg as f64))
    }

    /// The figures as (name, value) rows, for a table.
    pub fn rows(&self) -> Vec<(&'static str, f64)> {
        let f = |a: u64, b: u64| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        let negatives = self.labels - self.positives;
        vec![
            ("control steps", self.steps as f64),
            (
                "collision labels (fraction)",
                f(self.positives, self.labels),
            ),
            (
                "cross-entropy per label (nats)",
                self.bce_sum / self.labels.max(1) as f64,
            ),
            ("Brier score", self.brier_sum / self.labels.max(1) as f64),
            ("AUC", self.auc().unwrap_or(f64::NAN)),
            (
                "recall (collisions predicted)",
                f(self.true_positives, self.positives),
            ),
            (
                "false-alarm rate (safe predicted collision)",
                f(self.false_positives, negatives),
            ),
            (
                "choice collides (steps)",
                f(self.chosen_collides, self.steps),
            ),
            (
                "choice collides, a free command existed",
                f(self.chosen_collides_avoidably, self.steps),
            ),
            (
                "no free command (steps)",
                f(self.no_free_command, self.steps),
            ),
            ("choice = the oracle's", f(self.same_as_oracle, self.steps)),
        ]
    }
}

/// The learned planner driving as deployed, its risk predictions scored at every step.
struct AuditPlanner {
    inner: LearnedPlanner,
    spec: RiskSpec,
    cfg: RiskOracleConfig,
    weight: f64,
    oracle: Option<Oracle>,
    /// The LiDAR's (angle_min, angle_max, range_max), from its scans.
    view: Option<(f64, f64, f64)>,
    audit: [RiskAudit; SLOTS],
    sink: Arc<Mutex<Vec<[RiskAudit; SLOTS]>>>,
}

impl LocalPlanner for AuditPlanner {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn command_source(&self) -> Option<lflh_planners::CommandSource> {
        self.inner.command_source()
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn on_scan(&mut self, scan: &Scan) {
        let n = scan.ranges.len().max(1) as f64;
        let yaw = scan.mount.yaw;
        self.view = Some((
            yaw + scan.angle_min,
            yaw + scan.angle_min + scan.angle_increment * (n - 1.0),
            scan.range_max,
        ));
        self.inner.on_scan(scan);
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        // The goal and outputs are the deployed planner's own, from its one forward pass.
        let (cmd, trace) = self.inner.plan_traced(obs);
        if let (Some((goal, logits)), Some(oracle)) = (trace, self.oracle.as_mut()) {
            oracle.advance_to(obs.time);
            let oracle = self.oracle.as_ref().expect("present");
            let truth = labels_of(oracle, obs, &self.cfg, None);
            self.audit[0].add_step(&self.spec, &logits, &truth, goal, self.weight);
            let seen = labels_of(oracle, obs, &self.cfg, self.view);
            self.audit[1].add_step(&self.spec, &logits, &seen, goal, self.weight);
            // The same step, in its robot-speed class and its nearest-obstacle class.
            let v = obs.odom.twist.v;
            let speed = SPEED_EDGES.iter().filter(|&&e| v >= e).count();
            let me = obs.odom.pose.position();
            let gap = oracle
                .circles()
                .iter()
                .map(|c| (c.center - me).norm() - c.radius)
                .fold(f64::INFINITY, f64::min);
            let near = GAP_EDGES.iter().filter(|&&e| gap >= e).count();
            self.audit[2 + speed].add_step(&self.spec, &logits, &truth, goal, self.weight);
            self.audit[5 + near].add_step(&self.spec, &logits, &truth, goal, self.weight);
        }
        cmd
    }
}

impl Drop for AuditPlanner {
    fn drop(&mut self) {
        // An episode's counts join the run's when its planner is done with.
        if let Ok(mut all) = self.sink.lock() {
            all.push(std::mem::take(&mut self.audit));
        }
    }
}

struct AuditFactory {
    inner: LearnedFactory,
    spec: RiskSpec,
    cfg: RiskOracleConfig,
    sink: Arc<Mutex<Vec<[RiskAudit; SLOTS]>>>,
}

impl PlannerFactory for AuditFactory {
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        // The harness offers every episode's oracle; without one there is nothing to score.
        self.inner.make()
    }
    fn make_privileged(&self, oracle: Oracle) -> Box<dyn LocalPlanner> {
        Box::new(AuditPlanner {
            inner: self.inner.planner().expect("validated by the factory"),
            spec: self.spec,
            cfg: self.cfg.clone(),
            weight: self.inner.cfg.risk_weight,
            oracle: Some(oracle),
            view: None,
            audit: Default::default(),
            sink: self.sink.clone(),
        })
    }
}

/// What [`audit`] measures.
#[derive(Debug, Clone)]
pub struct AuditReport {
    /// The episodes' rows (those of `eval` with the same planner, seed and episodes).
    pub rows: Vec<EpisodeRow>,
    /// The predictions against the true labels of every obstacle and wall.
    pub all: RiskAudit,
    /// Against the labels of the walls and the obstacles in the LiDAR's field of view and
    /// range only (occlusion ignored): what the scans could show.
    pub in_view: RiskAudit,
    /// [`AuditReport::all`]'s steps split by the robot's measured speed: below 0.3 m/s,
    /// 0.3 … 0.6, and faster ([`SPEED_EDGES`]).
    pub by_speed: [RiskAudit; 3],
    /// Split by the nearest obstacle's surface distance: below 0.5 m, 0.5 … 1.5, and farther
    /// ([`GAP_EDGES`]).
    pub by_gap: [RiskAudit; 3],
}

/// Audit slots: all labels, in view, three speed classes, three distance classes.
const SLOTS: usize = 8;
/// Edges of [`AuditReport::by_speed`]'s classes (m/s).
pub const SPEED_EDGES: [f64; 2] = [0.3, 0.6];
/// Edges of [`AuditReport::by_gap`]'s classes (m).
pub const GAP_EDGES: [f64; 2] = [0.5, 1.5];

/// Runs `specs` of `suite` with the learned risk head of `factory` driving as deployed and
/// scores its predictions against the true labels of every state it visits (labelled at the
/// network's grid, horizon and levels, with `labels.radius` as the robot's disc: set it to
/// the training's `dataset.risk_radius`).
pub fn audit(
    suite: &Suite,
    specs: &[EpisodeSpec],
    factory: LearnedFactory,
    labels: &RiskOracleConfig,
    sim: &SimConfig,
    seed: u64,
) -> Result<AuditReport, crate::LearnError> {
    labels.validate()?;
    let Some(spec) = factory.spec.risk else {
        return Err(crate::LearnError::Input(format!(
            "{} is not a risk head (it predicts a command): there is nothing to audit",
            factory.name
        )));
    };
    factory.planner()?;
    let cfg = RiskOracleConfig {
        bins: spec.bins,
        horizon: spec.horizon,
        levels: spec.levels,
        ..labels.clone()
    };
    let sink = Arc::new(Mutex::new(Vec::new()));
    let f = AuditFactory {
        inner: factory,
        spec,
        cfg,
        sink: sink.clone(),
    };
    let rows = suite.run_many(specs, &f, sim, seed, &|_, _| {})?;
    drop(f);
    let mut episodes = std::mem::take(
        &mut *sink
            .lock()
            .map_err(|_| crate::LearnError::Input("an audited episode panicked".into()))?,
    );
    // Episodes finish in any order on the worker threads, and floating-point sums depend
    // on the order: merging in an order of the episodes' own counts makes the figures the
    // same on every run.
    episodes.sort_by(|a, b| {
        let key = |e: &[RiskAudit; SLOTS]| {
            let a = &e[0];
            (
                a.steps,
                a.labels,
                a.positives,
                a.bce_sum.to_bits(),
                a.brier_sum.to_bits(),
            )
        };
        key(a).cmp(&key(b))
    });
    let mut total: [RiskAudit; SLOTS] = Default::default();
    for e in &episodes {
        for (t, a) in total.iter_mut().zip(e) {
            t.merge(a);
        }
    }
    let [all, in_view, s0, s1, s2, g0, g1, g2] = total;
    Ok(AuditReport {
        rows,
        all,
        in_view,
        by_speed: [s0, s1, s2],
        by_gap: [g0, g1, g2],
    })
}

/// [`RiskAudit`] of a risk head on rendered data points (`idx` of `data`, as the validation
/// loss renders them: epoch 0, no augmentation), against their own risk labels: the same
/// figures as [`audit`]'s closed-loop ones, on the training distribution; with them, the
/// points split by their nearest obstacle's surface distance at the last scan, as
/// [`AuditReport::by_gap`] ([`GAP_EDGES`]; an ellipse counts by its larger semi-axis).
pub fn audit_points(
    net: &crate::planner::net::FastNet,
    spec: &RiskSpec,
    data: &dyn crate::planner::data::PointSource,
    idx: &[usize],
    weight: f64,
) -> Result<(RiskAudit, [RiskAudit; 3]), crate::LearnError> {
    let d = data.config();
    let k = spec.bins[0] * spec.bins[1] * spec.levels.max(1);
    if d.risk_bins != spec.bins || d.risk_levels.max(1) != spec.levels.max(1) {
        return Err(crate::LearnError::Input(format!(
            "the data's risk labels ({:?} × {} levels) are not the network's ({:?} × {})",
            d.risk_bins, d.risk_levels, spec.bins, spec.levels
        )));
    }
    let (l, beams, ctx) = (d.history, data.beams(), d.context());
    let clip = d.clip as f32;
    let mut audit = RiskAudit::default();
    let mut by_gap: [RiskAudit; 3] = Default::default();
    for chunk in idx.chunks(1024) {
        let b = data.render(chunk, 0, false);
        for (p, &i) in chunk.iter().enumerate() {
            let scans: Vec<Vec<f32>> = (0..l)
                .map(|h| {
                    let at = (p * l + h) * beams;
                    b.scans[at..at + beams].iter().map(|r| r / clip).collect()
                })
                .collect();
            let refs: Vec<&[f32]> = scans.iter().map(|s| s.as_slice()).collect();
            let g = &b.goal[p * ctx..(p + 1) * ctx];
            let logits = net.outputs(&refs, g);
            let goal = Vec2::new(g[0] as f64, g[1] as f64);
            let labels = &b.risk[p * k..(p + 1) * k];
            audit.add_step(spec, &logits, labels, goal, weight);
            // The scene is the one rendered (same seed, epoch and augmentation).
            let (obstacles, _) = data.scene(i, 0, false);
            let gap = obstacles
                .iter()
                .map(|o| {
                    let r = match o.shape {
                        Shape::Circle(r) => r,
                        Shape::Ellipse([a, b]) => a.max(b),
                    };
                    Vec2::new(o.p0[0], o.p0[1]).norm() - r
                })
                .fold(f64::INFINITY, f64::min);
            let near = GAP_EDGES.iter().filter(|&&e| gap >= e).count();
            by_gap[near].add_step(spec, &logits, labels, goal, weight);
        }
    }
    Ok((audit, by_gap))
}
