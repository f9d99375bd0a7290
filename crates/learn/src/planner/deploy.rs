//! The learned local planner: the trained network at 20 Hz with a 10 Hz scan history, a
//! local goal 2.5 m along the global path, the safety check, and the recovery.
//!
//! Safety check (Dyna-LfLH's, with details changed knowingly): the command is rolled out as a
//! unicycle in steps of 0.01 s for the rollout time T (the paper's 0.2 s, 20 steps; 0.35 s by
//! default, not the paper's); the padded footprint (40 points on its outline) at the
//! final pose is compared beam by beam with the scan extrapolated from the two most recent
//! scans, ŝ = s_k + (s_k − s_{k−1})·(T / (t_k − t_{k−1})). A point farther from the sensor
//! than its beam's extrapolated range is a predicted collision. The original multiplies the
//! difference by the rollout's steps times the scan period (0.4 at 50 Hz, not 10) and measures
//! the footprint points with |x| + |y|; here the extrapolation is over the rollout's time and
//! distances are Euclidean. By default (not the paper's, [`DeployConfig::ego_motion`]) the
//! older scan is first seen from the robot's pose now, so that the difference holds what
//! moved in the world and not the robot's own motion, which the rollout adds. Recovery (the
//! paper's, [`Fallback::StopReverse`]): if the command is unsafe, stop (v = ω = 0) if
//! standing still is predicted safe, otherwise back up (the paper's −0.2 m/s; −0.5 m/s by
//! default). A risk head ranks every command of its grid and takes the best-ranked one that
//! passes the check ([`Fallback::NextBest`], not the paper's); when none does, by default
//! ([`Fallback::Escape`], not the paper's either) it takes the command the extrapolated scan
//! invades least instead of stopping or backing up. With recovery off the network's command
//! is applied as it is.

use crate::planner::net::FastNet;
use lflh_core::geom::integrate_unicycle;
use lflh_core::{LidarSpec, Pose2, Scan, Twist, Vec2};
use lflh_planners::path::local_goal;
use lflh_planners::{CommandSource, LocalPlanner, Observation, PlannerFactory};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::Arc;

/// Settings of the deployed planner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeployConfig {
    /// Local goal distance along the global path (m).
    pub goal_distance: f64,
    /// Safety check and recovery on or off.
    pub recovery: bool,
    /// What replaces a command that fails the safety check ([`Fallback`]; `escape` by
    /// default, which only a risk head uses: every other network gets the paper's
    /// `stop-reverse`).
    pub fallback: Fallback,
    /// Rollout of the safety check (s): 0.35 by default, the paper's 0.2 in the `paper`
    /// preset.
    pub rollout_time: f64,
    /// Step of the rollout (s).
    pub rollout_dt: f64,
    /// Where along the rollout the check looks (not the paper's when > 0): 0 (the paper's,
    /// the default) checks the footprint at the rollout's end only, against the scan
    /// extrapolated over the whole rollout; a positive interval (s) checks it every
    /// `sweep_every` seconds along the rollout too, each pose against the scan extrapolated
    /// to its own time, and the margin is the smallest of them. The end-only check passes a
    /// command whose arc crosses an obstacle's path and clears it by the end. Measured in the
    /// thirteenth round (0.05 s) and left off: worse in every validation room.
    pub sweep_every: f64,
    /// How [`Fallback::Escape`] ranks its commands when none passes the check (not the
    /// paper's when > 0): 0 (the default) takes the largest margin; a positive horizon (s)
    /// takes the command whose first predicted contact of the bare footprint (no padding)
    /// along its rollout over this horizon (checked every 0.05 s, each pose against the scan
    /// extrapolated to its time) comes latest, the larger margin on a tie. When no command
    /// passes, every padded footprint is predicted inside the padding by the check's end;
    /// what then matters is how long each keeps clear of the contact itself. Measured in the
    /// thirteenth round (1 s) and left off: worse in the validation rooms.
    pub escape_horizon: f64,
    /// The check extrapolates what moves in the world only (not the paper's when true): the
    /// older of the two scans is first seen from where the robot is now (its points moved by
    /// the robot's measured velocity over the time between the scans and joined into surface
    /// segments that each beam's ray meets), so that each beam's change is the world's own. The paper's extrapolation
    /// (false; the `paper` preset) keeps the robot's own motion in it, and the rollout then
    /// moves the footprint by the command once more: at 1 m/s a wall ahead is predicted
    /// nearer by the rollout's length than it will be. On by default since the thirteenth
    /// round.
    pub ego_motion: bool,
    /// [`Fallback::Escape`]'s pool holds the three back-ups (straight, and turning either
    /// way) beside the network's commands and standing still (true, the default); false
    /// leaves them out (not the paper's): the scan sees nothing behind the robot, and backing
    /// at `backup_speed` does not outrun a Roomba. Measured in the thirteenth round and left
    /// on: without them the validation rooms were worse.
    pub escape_backups: bool,
    /// Half length and half width of the footprint (m).
    pub footprint_half: [f64; 2],
    /// Padding added on every side (m).
    pub padding: f64,
    /// Back-up speed of the recovery (m/s): −0.5 by default since the thirteenth round, as
    /// fast as the fastest Roomba; the paper's −0.2 in the `paper` preset.
    pub backup_speed: f64,
    /// The safety check's extrapolation takes no beam closer (or farther) than this speed
    /// allows (m/s; 0 = unbounded, the paper's; 2 by default, above every obstacle speed of
    /// DynaBARN's and the arena's). The range of a beam that an obstacle's edge crosses
    /// jumps between the obstacle and what lies behind it, metres in one 0.02 s scan:
    /// extrapolated over the rollout unbounded, such a jump reads as an obstacle at the
    /// sensor, and every command, standing still included, fails the check.
    pub closing_speed_max: f64,
    /// Speed limit (m/s).
    pub v_max: f64,
    /// Yaw-rate limit (rad/s).
    pub omega_max: f64,
    /// A risk-head network's trade (m of goal progress per unit of predicted collision
    /// probability): the command chosen minimises `risk_weight`·p − progress, the progress
    /// being how far the command's arc over the risk horizon goes towards the local goal.
    pub risk_weight: f64,
    /// A risk head's predictions averaged with those for the scene seen in a mirror (not the
    /// paper's; on by default since the eleventh round): the scans' beam order reversed, the
    /// goal's y and the yaw rates negated, as training mirrors half its data points; each
    /// command's probability is the mean of its own and its mirror command's. The task is
    /// symmetric, so the two are two estimates of the same risk. Doubles the network's cost
    /// per step.
    pub mirror_average: bool,
}

impl Default for DeployConfig {
    fn default() -> Self {
        DeployConfig {
            goal_distance: 2.5,
            recovery: true,
            fallback: Fallback::Escape,
            // Not the paper's 0.2 s (the `paper` preset keeps it): chosen on the validation
            // rooms in the twelfth round (README), where half the collisions came while the
            // fallback stood or backed up on a 0.2 s view.
            rollout_time: 0.35,
            rollout_dt: 0.01,
            sweep_every: 0.0,
            escape_horizon: 0.0,
            // Not the paper's (the `paper` preset keeps its extrapolation and its 0.2 m/s
            // back-up): chosen on the validation rooms in the thirteenth round (README), with
            // the faster back-up below, where a third of the collisions came while the
            // escape backed up at 0.2 m/s, slower than the Roomba it backed from.
            ego_motion: true,
            escape_backups: true,
            footprint_half: [0.21, 0.165],
            padding: 0.1,
            backup_speed: -0.5,
            closing_speed_max: 2.0,
            v_max: 1.0,
            omega_max: 1.57,
            risk_weight: 12.0,
            mirror_average: true,
        }
    }
}

impl DeployConfig {
    /// Checks the values (`planners.learned` in messages): positive limits, a rollout of at
    /// most 10,000 steps, a back-up speed ≤ 0.
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        // The planners' shared check, so that the messages read alike.
        let r = |name: &str, v: f64, lo: f64, hi: f64| {
            lflh_planners::check_range(&format!("planners.learned.{name}"), v, lo, hi)
        };
        r("goal_distance", self.goal_distance, 1e-3, 1e3)?;
        r("rollout_time", self.rollout_time, 0.0, 60.0)?;
        r("rollout_dt", self.rollout_dt, 1e-4, 60.0)?;
        r("sweep_every", self.sweep_every, 0.0, 60.0)?;
        r("escape_horizon", self.escape_horizon, 0.0, 60.0)?;
        if self.escape_horizon / ESCAPE_EVERY > 10_000.0 {
            return Err(format!(
                "planners.learned: escape_horizon / {ESCAPE_EVERY} s gives {:.0} poses (at most 10000)",
                self.escape_horizon / ESCAPE_EVERY
            ).into());
        }
        if self.rollout_time / self.rollout_dt > 10_000.0 {
            return Err(format!(
                "planners.learned: rollout_time / rollout_dt gives {:.0} steps (at most 10000)",
                self.rollout_time / self.rollout_dt
            )
            .into());
        }
        r("footprint_half[0]", self.footprint_half[0], 0.0, 10.0)?;
        r("footprint_half[1]", self.footprint_half[1], 0.0, 10.0)?;
        r("padding", self.padding, 0.0, 10.0)?;
        r("backup_speed", self.backup_speed, -100.0, 0.0)?;
        r("closing_speed_max", self.closing_speed_max, 0.0, 1e3)?;
        r("v_max", self.v_max, 0.0, 100.0)?;
        r("omega_max", self.omega_max, 0.0, 100.0)?;
        r("risk_weight", self.risk_weight, 0.0, 1e6)
    }
}

/// What the safety layer does with a command that fails its check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Fallback {
    /// The paper's recovery: stop if standing still passes the check, otherwise back up at
    /// `backup_speed`.
    StopReverse,
    /// Not the paper's; risk-head networks only (others fall back to `stop-reverse`): the
    /// risk head's commands in the order of its trade (`risk_weight`·p − progress), the
    /// first that passes the check; `stop-reverse` only when none does. A Roomba closing in
    /// fails every slow command's check as well, and backing away at 0.2 m/s does not
    /// outrun one at 0.45 m/s, while turning away at speed can.
    NextBest,
    /// Not the paper's: `next-best`, and when no command passes the check, instead of
    /// stopping or backing up straight, the command whose footprint the extrapolated scan
    /// invades least ([`LearnedPlanner::margin`]) among the network's commands, standing
    /// still and backing up straight or turning. In the validation rooms most collisions under
    /// `next-best` came while backing up, hit by the Roomba it backed from.
    #[default]
    Escape,
}

/// What the network needs from its training.
#[derive(Debug, Clone, PartialEq)]
pub struct NetSpec {
    /// Scans in the history (L).
    pub history: usize,
    /// History rate (Hz).
    pub scan_rate_hz: f64,
    /// Range clip of the inputs (m).
    pub clip: f64,
    /// Beams the network was trained on.
    pub beams: usize,
    /// The robot's velocity (odometry) is an input beside the goal.
    pub velocity_input: bool,
    /// The network is a risk head ([`crate::planner::data::DatasetConfig::risk_bins`]).
    pub risk: Option<RiskSpec>,
}

/// What a risk head predicts: collision of each command of its grid within the horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RiskSpec {
    /// K_v × K_ω.
    pub bins: [usize; 2],
    /// Look-ahead of the labels (s).
    pub horizon: f64,
    /// Look-ahead levels: the logits hold, level by level, collision within
    /// `horizon`·h/`levels` for h = 1 … `levels` (1: within the horizon only).
    pub levels: usize,
}

/// The command a risk head chooses: over the grid's commands (v-major, as the logits), the
/// one minimising `weight`·p − progress, p being the mean over the look-ahead levels of
/// σ(logit) (with one level, the predicted probability of a collision within the horizon;
/// with several, a collision predicted sooner costs more) and the progress the dot product
/// of the command's arc end after `horizon` seconds with the goal unit vector `goal`. Ties
/// go to the first in grid order.
pub fn risk_command(spec: &RiskSpec, logits: &[f32], goal: Vec2, weight: f64) -> Twist {
    risk_ranking(spec, logits, goal, weight)
        .first()
        .map_or(Twist::ZERO, |c| c.1)
}

/// Every command of the risk head's grid with its cost `weight`·p − progress (as
/// [`risk_command`]), cheapest first; equal costs keep the grid order.
pub fn risk_ranking(spec: &RiskSpec, logits: &[f32], goal: Vec2, weight: f64) -> Vec<(f64, Twist)> {
    risk_ranking_indexed(spec, logits, goal, weight)
        .into_iter()
        .map(|(cost, _, c)| (cost, c))
        .collect()
}

/// [`risk_ranking`] with each command's index in the grid (v-major: `i·K_ω + j`, the index
/// of its label at every level).
pub fn risk_ranking_indexed(
    spec: &RiskSpec,
    logits: &[f32],
    goal: Vec2,
    weight: f64,
) -> Vec<(f64, usize, Twist)> {
    use crate::planner::net::{BIN_OMEGA, BIN_V, bin_centre};
    let [nv, nw] = spec.bins;
    let levels = spec.levels.max(1);
    let k = nv * nw;
    let mut all = Vec::with_capacity(k);
    for i in 0..nv {
        let v = bin_centre(BIN_V, nv, i) as f64;
        for j in 0..nw {
            let omega = bin_centre(BIN_OMEGA, nw, j) as f64;
            let p = (0..levels)
                .map(|h| sigmoid(logits[h * k + i * nw + j] as f64))
                .sum::<f64>()
                / levels as f64;
            let end = crate::planner::data::arc_position(v, omega, spec.horizon);
            all.push((weight * p - end.dot(goal), i * nw + j, Twist { v, omega }));
        }
    }
    // A stable sort: ties keep the grid order, so the first is risk_command's choice.
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    all
}

/// Counts of what the safety layer did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SafetyCounts {
    /// Control steps.
    pub steps: u64,
    /// Steps whose network command was predicted unsafe.
    pub unsafe_commands: u64,
    /// Steps that backed up.
    pub backups: u64,
    /// Steps that took a later command of the risk head's ranking ([`Fallback::NextBest`]).
    pub next_best: u64,
}

/// The learned local planner.
pub struct LearnedPlanner {
    name: String,
    net: Arc<FastNet>,
    spec: NetSpec,
    cfg: DeployConfig,
    /// (stamp, scaled scan, RNN input projection) of the history, oldest first.
    history: VecDeque<(f64, Vec<f32>, Option<Vec<f32>>)>,
    last: VecDeque<(f64, Vec<f32>)>,
    scan_geometry: Option<(f64, f64, Pose2)>,
    /// Each beam's direction in the sensor frame, for the scan geometry above
    /// ([`DeployConfig::ego_motion`]; kept while the geometry stays).
    rays: Vec<Vec2>,
    footprint: Vec<Vec2>,
    /// The same outline without the padding ([`DeployConfig::escape_horizon`]).
    bare: Vec<Vec2>,
    /// What the safety layer did in this episode.
    pub counts: SafetyCounts,
    /// When set, every control step keeps the network's input here (scaled scans [L × beams],
    /// oldest first, and the non-scan input: the goal, then the velocity where the network
    /// takes it): for checking deployment against training.
    pub last_input: Option<(Vec<f32>, Vec<f32>)>,
    record: bool,
    /// What produced the last command ([`LocalPlanner::command_source`]).
    last_source: Option<CommandSource>,
    /// The robot's measured velocity at the last control step
    /// ([`DeployConfig::ego_motion`]).
    velocity: Twist,
}

impl LearnedPlanner {
    /// A planner around `net`. Panics with the validation message on a config that
    /// [`DeployConfig::validate`] refuses; [`LearnedPlanner::try_new`] returns it instead.
    pub fn new(
        name: impl Into<String>,
        net: Arc<FastNet>,
        spec: NetSpec,
        cfg: DeployConfig,
    ) -> Self {
        Self::try_new(name, net, spec, cfg)
            .unwrap_or_else(|e| panic!("invalid learned-planner config: {e}"))
    }

    /// [`LearnedPlanner::new`], with an invalid config returned as its validation message.
    pub fn try_new(
        name: impl Into<String>,
        net: Arc<FastNet>,
        spec: NetSpec,
        cfg: DeployConfig,
    ) -> Result<Self, lflh_core::InvalidSetting> {
        cfg.validate()?;
        let outline = |pad: f64| {
            let [hx, hy] = [cfg.footprint_half[0] + pad, cfg.footprint_half[1] + pad];
            let mut points = Vec::with_capacity(40);
            for k in 0..10 {
                let f = k as f64 / 10.0;
                points.push(Vec2::new(-hx + 2.0 * hx * f, -hy));
                points.push(Vec2::new(hx, -hy + 2.0 * hy * f));
                points.push(Vec2::new(hx - 2.0 * hx * f, hy));
                points.push(Vec2::new(-hx, hy - 2.0 * hy * f));
            }
            points
        };
        let (footprint, bare) = (outline(cfg.padding), outline(0.0));
        Ok(LearnedPlanner {
            name: name.into(),
            net,
            spec,
            cfg,
            history: VecDeque::new(),
            last: VecDeque::new(),
            scan_geometry: None,
            rays: Vec::new(),
            footprint,
            bare,
            counts: SafetyCounts::default(),
            last_input: None,
            record: false,
            last_source: None,
            velocity: Twist::ZERO,
        })
    }

    /// Keep each control step's network input in [`LearnedPlanner::last_input`].
    pub fn record_inputs(&mut self, on: bool) {
        self.record = on;
    }

    /// The network's input for a goal and the robot's velocity: the L scaled scans (the
    /// first repeated while the history is short), oldest first, and the non-scan input.
    pub fn network_input(&self, goal: Vec2, velocity: Twist) -> Option<(Vec<f32>, Vec<f32>)> {
        let first = &self.history.front()?.1;
        let pad = self.spec.history.saturating_sub(self.history.len());
        let mut x = Vec::with_capacity(self.spec.history * first.len());
        for _ in 0..pad {
            x.extend_from_slice(first);
        }
        for h in &self.history {
            x.extend_from_slice(&h.1);
        }
        Some((x, self.context(goal, velocity)))
    }

    /// The network's non-scan input: the goal, then the velocity if it takes it.
    fn context(&self, goal: Vec2, velocity: Twist) -> Vec<f32> {
        let mut c = vec![goal.x as f32, goal.y as f32];
        if self.spec.velocity_input {
            c.extend_from_slice(&[velocity.v as f32, velocity.omega as f32]);
        }
        c
    }

    /// The network's command for the current history, a goal unit vector and the robot's
    /// measured velocity (used only by a network trained with it).
    pub fn network_command(&self, goal: Vec2, velocity: Twist) -> Twist {
        self.network_candidates(goal, velocity)
            .first()
            .copied()
            .unwrap_or(Twist::ZERO)
    }

    /// The network's outputs for the current history: a risk head's logits (level-major,
    /// v-major within a level; with [`DeployConfig::mirror_average`], averaged with the
    /// mirrored scene's), a regression network's (v, ω) or a categorical head's logits.
    /// `None` before the first scan.
    pub fn network_outputs(&self, goal: Vec2, velocity: Twist) -> Option<Vec<f32>> {
        self.resolve(self.pending_outputs(goal, velocity))
    }

    /// The outputs of a step's pending work, the patch encoder's head computed here.
    fn resolve(&self, pending: Pending) -> Option<Vec<f32>> {
        match pending {
            Pending::Ready(y) => y,
            Pending::Patches(passes) => {
                let (f, g): (Vec<&[f32]>, Vec<&[f32]>) = passes
                    .iter()
                    .map(|(f, g)| (f.as_slice(), g.as_slice()))
                    .unzip();
                Some(self.combine(self.net.patches_outputs_many(&f, &g)))
            }
        }
    }

    /// [`LearnedPlanner::network_outputs`] up to the patch encoder's head, which is left to
    /// the caller so that many planners' heads can share one sweep over its weights
    /// ([`plan_many`]); every other network's outputs are computed here.
    fn pending_outputs(&self, goal: Vec2, velocity: Twist) -> Pending {
        let l = self.spec.history;
        let Some(oldest) = self.history.front().map(|h| &h.1) else {
            return Pending::Ready(None);
        };
        // Too short a history (the first 0.4 s) repeats the oldest scan, as the original.
        let pad = l.saturating_sub(self.history.len());
        let g = self.context(goal, velocity);
        // The scans oldest first, the history padded to L.
        let scans: Vec<&[f32]> = std::iter::repeat_n(oldest.as_slice(), pad)
            .chain(self.history.iter().map(|h| h.1.as_slice()))
            .collect();
        let mirror = self.cfg.mirror_average && self.spec.risk.is_some();
        let mirrored = || {
            let m: Vec<Vec<f32>> = scans
                .iter()
                .map(|s| s.iter().rev().copied().collect())
                .collect();
            let mut gm = g.clone();
            gm[1] = -gm[1];
            if self.spec.velocity_input {
                gm[3] = -gm[3];
            }
            (m, gm)
        };
        let projected = self.history.front().and_then(|h| h.2.as_deref());
        if projected.is_none() && self.net.is_patches() {
            let mut passes = vec![(self.net.patch_features(&scans, &g), g.clone())];
            if mirror {
                let (m, gm) = mirrored();
                let mscans: Vec<&[f32]> = m.iter().map(Vec::as_slice).collect();
                passes.push((self.net.patch_features(&mscans, &gm), gm));
            }
            return Pending::Patches(passes);
        }
        let y = match projected {
            Some(first) => {
                let mut proj: Vec<&[f32]> = vec![first; pad];
                proj.extend(
                    self.history
                        .iter()
                        .map(|h| h.2.as_deref().expect("every entry is projected")),
                );
                self.net.outputs_projected(&proj, &g)
            }
            None => self.net.outputs(&scans, &g),
        };
        if !mirror {
            return Pending::Ready(Some(y));
        }
        let (m, gm) = mirrored();
        let mscans: Vec<&[f32]> = m.iter().map(Vec::as_slice).collect();
        let ym = self.net.outputs(&mscans, &gm);
        Pending::Ready(Some(self.combine(vec![y, ym])))
    }

    /// The outputs of a step's passes: the one pass's, or the scene's averaged with its
    /// mirror's.
    fn combine(&self, mut ys: Vec<Vec<f32>>) -> Vec<f32> {
        match (&self.spec.risk, ys.len()) {
            (Some(risk), 2) => mirror_average(risk, &ys[0], &ys[1]),
            _ => ys.swap_remove(0),
        }
    }

    /// The spec of the network it deploys.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// The network's commands, best first, within the limits: a risk head's whole grid in
    /// the order of its trade ([`risk_ranking`]), a regression network's one command. Empty
    /// before the first scan.
    pub fn network_candidates(&self, goal: Vec2, velocity: Twist) -> Vec<Twist> {
        match self.network_outputs(goal, velocity) {
            Some(y) => self.candidates_of(&y, goal),
            None => vec![Twist::ZERO],
        }
    }

    /// The commands, best first, within the limits, that the network's outputs `y` give.
    fn candidates_of(&self, y: &[f32], goal: Vec2) -> Vec<Twist> {
        let clamp = |c: Twist| Twist {
            v: c.v.clamp(-self.cfg.v_max, self.cfg.v_max),
            omega: c.omega.clamp(-self.cfg.omega_max, self.cfg.omega_max),
        };
        match &self.spec.risk {
            Some(risk) => risk_ranking(risk, y, goal, self.cfg.risk_weight)
                .into_iter()
                .map(|c| clamp(c.1))
                .collect(),
            None => {
                let [v, omega] = self.net.command(y);
                vec![clamp(Twist::new(v as f64, omega as f64))]
            }
        }
    }

    /// The two most recent scans as the check extrapolates them: the latest ranges, each
    /// beam's change since the scan before (less the robot's own part with
    /// [`DeployConfig::ego_motion`], at the velocity of the last control step; bounded by
    /// `closing_speed_max`; 0 where either range is not finite, or with one scan) and the
    /// time between the two (s).
    fn extrapolation(&self) -> Option<(Vec<f32>, Vec<f32>, f64)> {
        let (t1, s1) = self.last.back()?;
        let still = || Some((s1.clone(), vec![0.0; s1.len()], 1.0));
        let Some((t0, s0)) = self.last.iter().rev().nth(1) else {
            return still();
        };
        let dt = t1 - t0;
        if dt <= 1e-6 {
            return still();
        }
        let bound = if self.cfg.closing_speed_max > 0.0 {
            (self.cfg.closing_speed_max * dt) as f32
        } else {
            f32::INFINITY
        };
        // With ego motion: the older scan as the robot would see it from where it is now, so
        // that the difference is what moved in the world.
        let before: Option<Vec<f32>> = match self.scan_geometry {
            Some((angle_min, inc, mount)) if self.cfg.ego_motion => {
                Some(self.seen_from_here(s0, s1, dt, angle_min, inc, mount))
            }
            _ => None,
        };
        let s0 = before.as_deref().unwrap_or(s0);
        let change = s1
            .iter()
            .zip(s0)
            .map(|(&a, &b)| {
                if a.is_finite() && b.is_finite() {
                    (a - b).clamp(-bound, bound)
                } else {
                    0.0
                }
            })
            .collect();
        Some((s1.clone(), change, dt))
    }

    /// The scan `older`, taken `dt` seconds before `latest`, as seen from the robot's pose
    /// now: it moved by the last control step's measured velocity since. Each pair of
    /// neighbouring older points on one surface (ranges within [`SAME_SURFACE`]) is a
    /// segment, and a beam's range is the nearest segment its ray meets; a beam that no
    /// segment spans takes the nearest single point binned to it, and one with neither
    /// `latest`'s range.
    fn seen_from_here(
        &self,
        older: &[f32],
        latest: &[f32],
        dt: f64,
        angle_min: f64,
        inc: f64,
        mount: Pose2,
    ) -> Vec<f32> {
        // Where the robot is now, in its frame of `dt` ago.
        let moved = integrate_unicycle(&Pose2::default(), self.velocity, dt);
        let n = latest.len();
        let points: Vec<Vec2> = older
            .iter()
            .zip(&self.rays)
            .map(|(&r, u)| {
                let p = Vec2::new(r as f64 * u.x, r as f64 * u.y);
                mount.inverse_transform_point(
                    moved.inverse_transform_point(mount.transform_point(p)),
                )
            })
            .collect();
        // Each moved point's bearing, in beams (fractional).
        let beam: Vec<f64> = points
            .iter()
            .map(|q| (q.y.atan2(q.x) - angle_min) / inc)
            .collect();
        let mut out = vec![f32::INFINITY; n];
        for (j, pair) in points.windows(2).enumerate() {
            let (a, b) = (pair[0], pair[1]);
            if (older[j] - older[j + 1]).abs() > SAME_SURFACE {
                continue;
            }
            let (fa, fb) = (beam[j], beam[j + 1]);
            let (lo, hi) = (fa.min(fb).ceil(), fa.max(fb).floor());
            if hi < 0.0 || lo >= n as f64 || hi - lo > 8.0 {
                continue;
            }
            let e = b - a;
            for k in (lo.max(0.0) as usize)..=(hi.min(n as f64 - 1.0) as usize) {
                let u = self.rays[k];
                let den = u.x * e.y - u.y * e.x;
                if den.abs() < 1e-12 {
                    continue;
                }
                // A + t·e on the ray: u × (A + t·e) = 0.
                let t = -(u.x * a.y - u.y * a.x) / den;
                let r = (a + e * t).dot(u);
                if r > 0.0 {
                    out[k] = out[k].min(r as f32);
                }
            }
        }
        let mut single = vec![f32::INFINITY; n];
        for (q, &f) in points.iter().zip(&beam) {
            let k = f.round();
            if k >= 0.0 && (k as usize) < n {
                single[k as usize] = single[k as usize].min(q.norm() as f32);
            }
        }
        for ((o, &p), &l) in out.iter_mut().zip(&single).zip(latest) {
            if !o.is_finite() {
                *o = if p.is_finite() { p } else { l };
            }
        }
        out
    }

    /// Whether `cmd` is predicted collision-free.
    pub fn is_safe(&self, cmd: Twist) -> bool {
        self.margin(cmd) >= 0.0
    }

    /// The safety check's margin of `cmd` (m): the smallest, over the padded footprint's
    /// outline at the rollout's end, of the extrapolated range of the point's beam less the
    /// point's distance from the sensor; negative where the check predicts a collision, +∞
    /// before the first scan or when no point lies within the scan's field of view. With
    /// [`DeployConfig::ego_motion`] the robot's velocity is the one of the last control step
    /// (zero before the first).
    pub fn margin(&self, cmd: Twist) -> f32 {
        self.safety_check()
            .map_or(f32::INFINITY, |c| c.margin(&self.footprint, cmd))
    }

    /// The check against the current scans (extrapolated once, for every command checked in
    /// a step); `None` before the first scan: nothing to check against.
    fn safety_check(&self) -> Option<SafetyCheck> {
        let (angle_min, inc, mount) = self.scan_geometry?;
        let (now, change, scan_dt) = self.extrapolation()?;
        let mut check = SafetyCheck {
            now,
            change,
            scan_dt,
            at: Vec::new(),
            angle_min,
            inc,
            mount,
            dt: self.cfg.rollout_dt,
        };
        check.at = check.poses(self.cfg.rollout_time, self.cfg.sweep_every);
        Some(check)
    }
}

/// Neighbouring beams whose ranges differ by more than this (m) see different surfaces:
/// [`DeployConfig::ego_motion`] does not join them.
const SAME_SURFACE: f32 = 0.2;

/// Interval of the poses [`DeployConfig::escape_horizon`]'s ranking checks (s).
const ESCAPE_EVERY: f64 = 0.05;

/// The safety check of one control step: the scans it extrapolates and the rollout's poses
/// it checks.
#[derive(Clone)]
struct SafetyCheck {
    /// The latest ranges.
    now: Vec<f32>,
    /// Each beam's bounded change since the scan before.
    change: Vec<f32>,
    /// The time between the two scans (s).
    scan_dt: f64,
    /// The rollout steps checked, ascending (the last is the rollout's end), each with its
    /// time in scan periods (the extrapolation's factor).
    at: Vec<(usize, f32)>,
    angle_min: f64,
    inc: f64,
    mount: Pose2,
    dt: f64,
}

impl SafetyCheck {
    /// [`LearnedPlanner::margin`] of `cmd` for the outline points `footprint`: the smallest
    /// over the poses checked.
    fn margin(&self, footprint: &[Vec2], cmd: Twist) -> f32 {
        self.margins(footprint, cmd).fold(f32::INFINITY, f32::min)
    }

    /// How many of the poses checked, from the first, `cmd` keeps the footprint clear at
    /// (all of them when it never touches): the later its first predicted contact, the more.
    fn clear_poses(&self, footprint: &[Vec2], cmd: Twist) -> usize {
        self.margins(footprint, cmd)
            .take_while(|&m| m >= 0.0)
            .count()
    }

    /// The footprint's margin at each pose checked, in order, along `cmd`'s rollout.
    fn margins<'a>(&'a self, footprint: &'a [Vec2], cmd: Twist) -> impl Iterator<Item = f32> + 'a {
        let (mut pose, mut step) = (Pose2::default(), 0);
        self.at.iter().map(move |&(i, k)| {
            while step < i {
                pose = integrate_unicycle(&pose, cmd, self.dt);
                step += 1;
            }
            self.margin_at(footprint, &pose, k)
        })
    }

    /// The rollout steps to check for a rollout of `time` seconds: every `every` seconds
    /// along it (none with 0) and its end, each with its time in scan periods.
    fn poses(&self, time: f64, every: f64) -> Vec<(usize, f32)> {
        let steps = (time / self.dt).round() as usize;
        let every = if every > 0.0 {
            ((every / self.dt).round() as usize).max(1)
        } else {
            usize::MAX
        };
        let mut at: Vec<(usize, f32)> = (1..steps)
            .filter(|i| i % every == 0)
            .map(|i| (i, (i as f64 * self.dt / self.scan_dt) as f32))
            .collect();
        at.push((steps, (time / self.scan_dt) as f32));
        at
    }

    /// The margin of the footprint at `pose` against the scan extrapolated `k` scan periods
    /// ahead.
    fn margin_at(&self, footprint: &[Vec2], pose: &Pose2, k: f32) -> f32 {
        footprint
            .iter()
            .map(|p| {
                let q = self.mount.inverse_transform_point(pose.transform_point(*p));
                let b = ((q.y.atan2(q.x) - self.angle_min) / self.inc).floor();
                if b < 0.0 || b as usize >= self.now.len() {
                    return f32::INFINITY;
                }
                let b = b as usize;
                // ŝ = s_k + (s_k − s_{k−1})·(t / Δt), never below the sensor. Scans hold no
                // NaN (non-finite ranges read as the range limit), so the difference is ≥ 0
                // exactly when the point is within its beam's extrapolated range.
                (self.now[b] + self.change[b] * k).max(0.0) - q.norm() as f32
            })
            .fold(f32::INFINITY, f32::min)
    }
}

impl LocalPlanner for LearnedPlanner {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self) {
        self.history.clear();
        self.last.clear();
        self.scan_geometry = None;
        self.counts = SafetyCounts::default();
        self.last_source = None;
        self.velocity = Twist::ZERO;
    }

    fn on_scan(&mut self, scan: &Scan) {
        // Non-finite ranges are "nothing within range" for a LiDAR driver.
        let raw: Vec<f32> = scan
            .ranges
            .iter()
            .map(|&r| {
                if r.is_finite() {
                    r
                } else {
                    scan.range_max as f32
                }
            })
            .collect();
        let geometry = Some((scan.angle_min, scan.angle_increment, scan.mount));
        if self.cfg.ego_motion && (geometry != self.scan_geometry || self.rays.len() != raw.len()) {
            self.rays = (0..raw.len())
                .map(|k| {
                    let a = scan.angle_min + k as f64 * scan.angle_increment;
                    Vec2::new(a.cos(), a.sin())
                })
                .collect();
        }
        self.scan_geometry = geometry;
        self.last.push_back((scan.stamp, raw.clone()));
        while self.last.len() > 2 {
            self.last.pop_front();
        }
        let due = match self.history.back() {
            None => true,
            Some((t, _, _)) => scan.stamp - t >= 1.0 / self.spec.scan_rate_hz - 1e-3,
        };
        if due {
            let clip = self.spec.clip as f32;
            // Resample to the trained beam count by nearest beam (identity at 720).
            let n = raw.len();
            let scaled: Vec<f32> = (0..self.spec.beams)
                .map(|k| {
                    let j = if self.spec.beams == n {
                        k
                    } else {
                        ((k as f64 + 0.5) * n as f64 / self.spec.beams as f64) as usize
                    };
                    raw[j.min(n - 1)].min(clip) / clip
                })
                .collect();
            let proj = self.net.project(&scaled);
            self.history.push_back((scan.stamp, scaled, proj));
            while self.history.len() > self.spec.history {
                self.history.pop_front();
            }
        }
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        self.plan_traced(obs).0
    }

    fn command_source(&self) -> Option<CommandSource> {
        self.last_source
    }
}

impl LearnedPlanner {
    /// [`LocalPlanner::plan`], with what the network saw and said: the goal direction and
    /// its raw outputs (`None` before the first scan), for a diagnostic that watches it.
    pub fn plan_traced(&mut self, obs: &Observation) -> Traced {
        let (goal, pending) = self.begin_plan(obs);
        let y = self.resolve(pending);
        self.end_plan(goal, y)
    }

    /// The first half of a control step: the counts, the velocity and the goal direction,
    /// and the network's work up to what [`plan_many`] shares.
    fn begin_plan(&mut self, obs: &Observation) -> (Vec2, Pending) {
        self.counts.steps += 1;
        self.velocity = obs.odom.twist;
        let goal = goal_direction(obs, self.cfg.goal_distance);
        if self.record {
            self.last_input = self.network_input(goal, obs.odom.twist);
        }
        (goal, self.pending_outputs(goal, obs.odom.twist))
    }

    /// The second half of a control step: the command from the network's outputs `y`
    /// through the safety layer.
    fn end_plan(&mut self, goal: Vec2, y: Option<Vec<f32>>) -> Traced {
        let candidates = match &y {
            Some(y) => self.candidates_of(y, goal),
            None => vec![Twist::ZERO],
        };
        let trace = y.map(|y| (goal, y));
        (self.choose(&candidates), trace)
    }

    /// The safety layer's choice among the network's candidates, best first.
    fn choose(&mut self, candidates: &[Twist]) -> Twist {
        let (cmd, how) = self.decide(candidates);
        self.last_source = Some(how);
        if how != CommandSource::Planner {
            self.counts.unsafe_commands += 1;
        }
        match how {
            CommandSource::NextBest => self.counts.next_best += 1,
            CommandSource::BackUp => self.counts.backups += 1,
            CommandSource::Escape if cmd.v < 0.0 => self.counts.backups += 1,
            _ => {}
        }
        cmd
    }

    /// [`LearnedPlanner::choose`]'s decision, the scans extrapolated once for every command
    /// it checks.
    fn decide(&self, candidates: &[Twist]) -> (Twist, CommandSource) {
        let first = candidates[0];
        // Without recovery the check is not built at all (it extrapolates every beam).
        let check = match self.cfg.recovery.then(|| self.safety_check()).flatten() {
            Some(c) => c,
            None => return (first, CommandSource::Planner),
        };
        let margin = |c: Twist| check.margin(&self.footprint, c);
        if margin(first) >= 0.0 {
            return (first, CommandSource::Planner);
        }
        if self.cfg.fallback != Fallback::StopReverse
            && let Some(&c) = candidates[1..].iter().find(|&&c| margin(c) >= 0.0)
        {
            return (c, CommandSource::NextBest);
        }
        // Only a risk head's grid is a choice to escape by; other networks recover as the
        // paper does.
        if self.cfg.fallback == Fallback::Escape && self.spec.risk.is_some() {
            // The largest margin among the candidates, standing still and backing up
            // (straight, or turning at half the yaw-rate limit either way); the earlier in
            // that order on a tie.
            let (b, w) = (self.cfg.backup_speed, 0.5 * self.cfg.omega_max);
            let all = [
                Twist::ZERO,
                Twist::new(b, 0.0),
                Twist::new(b, w),
                Twist::new(b, -w),
            ];
            let extra = if self.cfg.escape_backups {
                &all[..]
            } else {
                &all[..1]
            };
            // With an escape horizon, the latest first contact first, then the margin.
            let long = (self.cfg.escape_horizon > 0.0).then(|| SafetyCheck {
                at: check.poses(self.cfg.escape_horizon, ESCAPE_EVERY),
                ..check.clone()
            });
            let mut best = ((0, f32::NEG_INFINITY), Twist::ZERO);
            for &c in candidates.iter().chain(extra) {
                let clear = long.as_ref().map_or(0, |l| l.clear_poses(&self.bare, c));
                let key = (clear, margin(c));
                if key.0 > best.0.0 || (key.0 == best.0.0 && key.1 > best.0.1) {
                    best = (key, c);
                }
            }
            return (best.1, CommandSource::Escape);
        }
        if margin(Twist::ZERO) >= 0.0 {
            return (Twist::ZERO, CommandSource::Stop);
        }
        let back = Twist {
            v: self.cfg.backup_speed,
            omega: 0.0,
        };
        (back, CommandSource::BackUp)
    }
}

/// A control step's command and what the network saw and said (the goal direction and its
/// raw outputs; `None` before the first scan), as [`LearnedPlanner::plan_traced`] gives it.
pub type Traced = (Twist, Option<(Vec2, Vec<f32>)>);

/// What a control step leaves for the network's shared head ([`LearnedPlanner::pending_outputs`]).
enum Pending {
    /// The outputs, computed (`None` before the first scan).
    Ready(Option<Vec<f32>>),
    /// The patch encoder's head-layer input and non-scan input of each pass (the scene; with
    /// the mirror average, then its mirror).
    Patches(Vec<(Vec<f32>, Vec<f32>)>),
}

/// One control step of many planners at once, each with its observation: what
/// [`LearnedPlanner::plan_traced`] gives each (the command, and what the network saw and
/// said), bit for bit, with the patch encoder's head layer 1 applied to all the planners'
/// inputs together where they deploy the same network (the layer is 2.9 MB: read once per
/// four inputs instead of once per input). For episodes run in lock-step (the closed-loop
/// selection).
pub fn plan_many(planners: &mut [&mut LearnedPlanner], obs: &[Observation]) -> Vec<Traced> {
    assert_eq!(planners.len(), obs.len(), "one observation per planner");
    let begun: Vec<(Vec2, Pending)> = planners
        .iter_mut()
        .zip(obs)
        .map(|(p, o)| p.begin_plan(o))
        .collect();
    // Every pass of every planner whose network is the first planner's, in order.
    let shared = |p: &LearnedPlanner| {
        planners
            .first()
            .is_some_and(|first| Arc::ptr_eq(&first.net, &p.net))
    };
    let mut f: Vec<&[f32]> = Vec::new();
    let mut g: Vec<&[f32]> = Vec::new();
    for (p, (_, pending)) in planners.iter().zip(&begun) {
        if let Pending::Patches(passes) = pending
            && shared(p)
        {
            for (pf, pg) in passes {
                f.push(pf);
                g.push(pg);
            }
        }
    }
    let mut heads = match planners.first() {
        Some(first) if !f.is_empty() => first.net.patches_outputs_many(&f, &g),
        _ => Vec::new(),
    }
    .into_iter();
    let mut outputs = Vec::with_capacity(begun.len());
    for (p, (goal, pending)) in planners.iter().zip(begun) {
        let y = match pending {
            Pending::Patches(passes) if shared(p) => {
                let ys = passes
                    .iter()
                    .map(|_| heads.next().expect("a head per pass"));
                Some(p.combine(ys.collect()))
            }
            pending => p.resolve(pending),
        };
        outputs.push((goal, y));
    }
    planners
        .iter_mut()
        .zip(outputs)
        .map(|(p, (goal, y))| p.end_plan(goal, y))
        .collect()
}

/// The logistic function: a risk logit's collision probability.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// The risk logits `y` averaged with `mirrored`, the logits the network gave for the scene
/// seen in a mirror ([`DeployConfig::mirror_average`]): command (i, j) of each level takes the
/// mean of its own probability and that of the mirror's (i, K_ω − 1 − j), returned as a
/// logit.
pub fn mirror_average(spec: &RiskSpec, y: &[f32], mirrored: &[f32]) -> Vec<f32> {
    let [nv, nw] = spec.bins;
    let sig = |x: f32| sigmoid(x as f64);
    let mut out = Vec::with_capacity(y.len());
    for (k, &a) in y.iter().enumerate() {
        let (level, rest) = (k / (nv * nw), k % (nv * nw));
        let (i, j) = (rest / nw, rest % nw);
        let b = mirrored[level * nv * nw + i * nw + (nw - 1 - j)];
        // Clamped away from 0 and 1 so that the logit stays finite.
        let p = ((sig(a) + sig(b)) / 2.0).clamp(1e-12, 1.0 - 1e-12);
        out.push((p / (1.0 - p)).ln() as f32);
    }
    out
}

/// The unit vector, in the robot's frame, towards the point `goal_distance` along the global
/// path (the final goal where the path is shorter): the goal a learned planner (and the risk
/// oracle) steers by; straight ahead where the point is the robot's own position.
pub fn goal_direction(obs: &Observation, goal_distance: f64) -> Vec2 {
    let pose = obs.odom.pose;
    let target = local_goal(obs.global_path, pose.position(), goal_distance, obs.goal);
    pose.inverse_transform_point(target)
        .normalized()
        .unwrap_or(Vec2::new(1.0, 0.0))
}

/// Makes learned planners that share one network.
pub struct LearnedFactory {
    /// Name in reports.
    pub name: String,
    /// The network.
    pub net: Arc<FastNet>,
    /// What it was trained on.
    pub spec: NetSpec,
    /// Deployment settings.
    pub cfg: DeployConfig,
}

impl LearnedFactory {
    /// The factory of a trained planner: `dir` is a training directory (its `best/` is
    /// deployed) or a checkpoint directory; `method` must be the checkpoint's.
    pub fn from_dir(
        method: crate::planner::net::Method,
        dir: &std::path::Path,
        cfg: &DeployConfig,
    ) -> Result<Self, crate::planner::train::CheckpointError> {
        let t = Self::load_checked(dir, cfg)?;
        Self::from_trainer(method, dir, &t, cfg)
    }

    /// [`LearnedFactory::from_dir`] for whatever network the checkpoint holds.
    pub fn from_dir_any(
        dir: &std::path::Path,
        cfg: &DeployConfig,
    ) -> Result<Self, crate::planner::train::CheckpointError> {
        let t = Self::load_checked(dir, cfg)?;
        Self::from_trainer(t.cfg.method, dir, &t, cfg)
    }

    /// The checkpoint `dir` deploys, loaded after `cfg` is checked (so a bad deployment
    /// setting is refused before the network is read).
    fn load_checked(
        dir: &std::path::Path,
        cfg: &DeployConfig,
    ) -> Result<crate::planner::train::PlannerTrainer, crate::planner::train::CheckpointError> {
        use crate::planner::train::{CheckpointError, PlannerTrainer, checkpoint_dir};
        cfg.validate()
            .map_err(|e| CheckpointError::new(dir, e.message()))?;
        PlannerTrainer::load(&checkpoint_dir(dir)?, crate::Device::default())
    }

    /// [`LearnedFactory::from_dir`] with the checkpoint of `dir` already loaded as `t`.
    pub fn from_trainer(
        method: crate::planner::net::Method,
        dir: &std::path::Path,
        t: &crate::planner::train::PlannerTrainer,
        cfg: &DeployConfig,
    ) -> Result<Self, crate::planner::train::CheckpointError> {
        let refuse = |message: String| crate::planner::train::CheckpointError {
            path: dir.to_path_buf(),
            message,
        };
        cfg.validate()
            .map_err(|e| refuse(e.message().to_string()))?;
        if method != t.cfg.method {
            return Err(refuse(format!(
                "the checkpoint is a {} network, not {}",
                t.cfg.method.spec_name(),
                method.spec_name()
            )));
        }
        Ok(LearnedFactory {
            name: format!(
                "{}:{}{}",
                method.spec_name(),
                dir.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                if cfg.recovery { "" } else { ":no-recovery" }
            ),
            net: Arc::new(t.net.fast()),
            spec: t.net_spec(),
            cfg: cfg.clone(),
        })
    }
}

impl LearnedFactory {
    /// The network's command for a scan history handed over whole: what the deployed
    /// planner with recovery off commands when its history holds these scans. `scans` are
    /// raw ranges (m), oldest first, one per history period (1/`scan_rate_hz`, 0.1 s), at
    /// most the trained history L; fewer are padded by repeating the oldest, as in an
    /// episode's first 0.4 s. Any beam count is resampled as a live scan is; a non-finite
    /// range is "no return". `goal` is the local goal in the robot frame (any length; its
    /// direction is used), `velocity` the measured (v, ω), read only by a network trained
    /// with it. The safety check is not applied: it needs the scans at the LiDAR's rate.
    pub fn command_for(
        &self,
        scans: &[&[f32]],
        goal: Vec2,
        velocity: Twist,
    ) -> Result<Twist, crate::LearnError> {
        let l = self.spec.history;
        if scans.is_empty() || scans.len() > l {
            return Err(crate::LearnError::Input(format!(
                "the network takes 1 … {l} scans, oldest first (got {})",
                scans.len()
            )));
        }
        for (k, s) in scans.iter().enumerate() {
            if s.is_empty() {
                return Err(crate::LearnError::Input(format!("scan {k} has no beams")));
            }
            if let Some(j) = s.iter().position(|&r| r < 0.0) {
                return Err(crate::LearnError::Input(format!(
                    "scan {k}, beam {j}: a negative range ({})",
                    s[j]
                )));
            }
        }
        if !(goal.x.is_finite() && goal.y.is_finite()) {
            return Err(crate::LearnError::Input(format!(
                "the goal must be finite (got {}, {})",
                goal.x, goal.y
            )));
        }
        let Some(goal) = goal.normalized() else {
            return Err(crate::LearnError::Input(
                "the goal must not be the zero vector (its direction is used)".into(),
            ));
        };
        if !(velocity.v.is_finite() && velocity.omega.is_finite()) {
            return Err(crate::LearnError::Input(format!(
                "the velocity must be finite (got v = {}, omega = {})",
                velocity.v, velocity.omega
            )));
        }
        // One fresh deployed planner fed the history at its own rate: the same scaling,
        // padding and forward pass as in an episode, so the two agree to the bit.
        let mut p = self.planner()?;
        let lidar = default_lidar();
        for (k, s) in scans.iter().enumerate() {
            let mut scan = Scan::empty(&lidar);
            scan.stamp = k as f64 / self.spec.scan_rate_hz;
            scan.range_max = self.spec.clip;
            scan.ranges = s.to_vec();
            p.on_scan(&scan);
        }
        Ok(p.network_command(goal, velocity))
    }

    /// A planner of this factory as its concrete type (what [`PlannerFactory::make`] boxes).
    pub fn planner(&self) -> Result<LearnedPlanner, lflh_core::InvalidSetting> {
        LearnedPlanner::try_new(
            self.name.clone(),
            self.net.clone(),
            self.spec.clone(),
            self.cfg.clone(),
        )
    }

    /// The trained history length L and beam count of the network's input.
    pub fn input_shape(&self) -> (usize, usize) {
        (self.spec.history, self.spec.beams)
    }
}

impl PlannerFactory for LearnedFactory {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn make(&self) -> Box<dyn LocalPlanner> {
        Box::new(
            self.planner()
                .unwrap_or_else(|e| panic!("invalid learned-planner config: {e}")),
        )
    }
}

/// The LiDAR the planner expects by default (the simulator's).
pub fn default_lidar() -> LidarSpec {
    LidarSpec::default()
}
