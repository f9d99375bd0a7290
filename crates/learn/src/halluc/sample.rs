//! Drawing obstacle sets from a trained model, with LfLH's rejection test, and the quality
//! metrics of a model: how much of each manoeuvre its obstacles explain, how often a draw is
//! collision-free, and how much the draws of one window differ (mode collapse).

use crate::decoder::{Decoder, Obstacle};
use crate::halluc::data::{Prepared, centre_at, obstacles, surface_clearance};
use crate::halluc::model::{Encoder, Kind, PARAMS, input_tensor, rows};
use crate::recon::{ReconLoss, ReconWeights, loss_and_grad};
use burn::tensor::Device;
use lflh_core::plan::{SplineBasis, reference_time};
use lflh_core::rng::rng_for;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How obstacle sets are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SampleConfig {
    /// Accepted sets per window (S).
    pub samples_per_window: usize,
    /// Use every `stride`-th window.
    pub stride: usize,
    /// A set is rejected when an obstacle surface comes this close to the robot (m)…
    pub reject_clearance: f64,
    /// …at any reference point from this index…
    pub check_first: usize,
    /// …to this one (inclusive), each at its own time (LfLH: r₃…r₁₃, τ = 0.3…1.8 s).
    pub check_last: usize,
    /// Draws per window at most, as a multiple of S (LfLH: 10; here 40, as the broad
    /// proposals reject most of their draws).
    pub max_tries_factor: usize,
    /// Windows per encoder batch.
    pub batch: usize,
    /// Seed of the draws.
    pub seed: u64,
    /// Where the obstacles come from: the model's draws (`model`, the paper's), the model's
    /// critical point with a broad velocity (`critical`), or no model (`broad`).
    pub proposal: crate::halluc::broad::Proposal,
    /// Settings of the `critical` and `broad` proposals.
    pub broad: crate::halluc::broad::BroadConfig,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            samples_per_window: 4,
            stride: 1,
            reject_clearance: 0.3,
            check_first: 3,
            check_last: 13,
            max_tries_factor: 40,
            batch: 512,
            seed: 0,
            proposal: crate::halluc::broad::Proposal::Counterfactual,
            broad: crate::halluc::broad::BroadConfig::default(),
        }
    }
}

/// One accepted obstacle set.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleSet {
    /// Index of the window's t = 0 sample in the recording.
    pub window: usize,
    /// Sample number within the window (0 … S−1).
    pub sample: usize,
    /// The obstacles, in the window's body frame at t = 0 (centre p0 + v·t).
    pub obstacles: Vec<Obstacle>,
    /// The local goal the set was made for (a unit vector in the same frame), where the
    /// proposal chose one (the detour proposal); `None`: the data set's goal mode decides.
    pub goal: Option<[f64; 2]>,
    /// The recording sample whose command labels the set, where the relabelling chose another
    /// window's motion (`BroadConfig::relabel`); `None`: the window's own command.
    pub label: Option<usize>,
}

/// Counts of a sampling run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SampleCounts {
    /// Windows asked for.
    pub windows: usize,
    /// Sets accepted.
    pub accepted: usize,
    /// Draws made in all.
    pub draws: usize,
    /// Draws rejected (by the clearance test; for the decoder-checked proposals, by any test).
    pub rejected: usize,
    /// Windows that reached the try limit before S sets were accepted.
    pub windows_short: usize,
}

impl SampleCounts {
    /// Adds another run's counts (of other windows) to these.
    pub fn add(&mut self, o: &SampleCounts) {
        self.windows += o.windows;
        self.accepted += o.accepted;
        self.draws += o.draws;
        self.rejected += o.rejected;
        self.windows_short += o.windows_short;
    }

    /// Fraction of draws that passed the clearance test.
    pub fn collision_free_fraction(&self) -> f64 {
        if self.draws == 0 {
            return f64::NAN;
        }
        1.0 - self.rejected as f64 / self.draws as f64
    }
}

/// Whether `set` keeps every obstacle surface more than the clearance from the recorded
/// reference points (each at its own instant).
pub fn accepts(cfg: &SampleConfig, p: &Prepared, set: &[Obstacle]) -> bool {
    let last = cfg.check_last.min(p.refs.len() - 1);
    set.iter().all(|o| {
        let path = (cfg.check_first..=last).map(|j| (reference_time(j), p.refs[j]));
        surface_clearance(o, path) > cfg.reject_clearance
    })
}

/// Draws the model's obstacle sets for `data[w]` with the given ε (B × N × 4 values).
fn draw_sets(
    model: &Encoder,
    kind: Kind,
    radius: f64,
    batch: &[&Prepared],
    eps: &[f32],
    device: &Device,
) -> Vec<Vec<Obstacle>> {
    let inputs: Vec<Vec<f64>> = batch.iter().map(|p| p.input.clone()).collect();
    let x = input_tensor(&inputs, device);
    let d = model.draw(x, kind, eps);
    let per: Vec<Vec<[f64; PARAMS]>> = d.params.iter().map(rows).collect();
    (0..batch.len())
        .map(|w| {
            let v: Vec<[f64; PARAMS]> = per.iter().map(|o| o[w]).collect();
            obstacles(kind, radius, &v)
        })
        .collect()
}

/// Draws S accepted sets per window (every `stride`-th of `data`). Each window's draws come
/// from a generator seeded by (seed, window index, try), so the result does not depend on the
/// batching. `progress` gets the number of windows finished.
pub fn sample(
    model: &Encoder,
    kind: Kind,
    radius: f64,
    data: &[Prepared],
    cfg: &SampleConfig,
    device: &Device,
    progress: &mut dyn FnMut(usize),
) -> (Vec<ObstacleSet>, SampleCounts) {
    let s = cfg.samples_per_window.max(1);
    let n = model.obstacles();
    let max_tries = cfg.max_tries_factor.max(1) * s;
    let chosen: Vec<&Prepared> = data.iter().step_by(cfg.stride.max(1)).collect();
    let mut counts = SampleCounts {
        windows: chosen.len(),
        ..Default::default()
    };
    let mut out = Vec::with_capacity(chosen.len() * s);
    for chunk in chosen.chunks(cfg.batch.max(1)) {
        let mut accepted: Vec<Vec<Vec<Obstacle>>> = vec![Vec::new(); chunk.len()];
        let mut tries = vec![0usize; chunk.len()];
        loop {
            // One round: every window still short draws as many sets as it still needs.
            let mut batch = Vec::new();
            let mut owners = Vec::new();
            let mut eps = Vec::new();
            for (k, p) in chunk.iter().enumerate() {
                let need = (s - accepted[k].len()).min(max_tries - tries[k]);
                for _ in 0..need {
                    let mut rng = rng_for(cfg.seed, &[3, p.index as u64, tries[k] as u64]);
                    tries[k] += 1;
                    eps.extend((0..n * PARAMS).map(|_| {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        z as f32
                    }));
                    batch.push(*p);
                    owners.push(k);
                }
            }
            if batch.is_empty() {
                break;
            }
            let sets = draw_sets(model, kind, radius, &batch, &eps, device);
            for ((set, &k), p) in sets.into_iter().zip(&owners).zip(&batch) {
                counts.draws += 1;
                if accepts(cfg, p, &set) {
                    accepted[k].push(set);
                } else {
                    counts.rejected += 1;
                }
            }
        }
        for (k, p) in chunk.iter().enumerate() {
            if accepted[k].len() < s {
                counts.windows_short += 1;
            }
            for (i, set) in accepted[k].drain(..).enumerate() {
                counts.accepted += 1;
                out.push(ObstacleSet {
                    window: p.index,
                    sample: i,
                    obstacles: set,
                    goal: None,
                    label: None,
                });
            }
        }
        progress(chunk.len());
    }
    (out, counts)
}

/// The reconstruction loss of `p` re-planned against `set` (`None` if the decode fails).
pub fn recon_with(
    decoder: &Decoder,
    basis: &SplineBasis,
    w: &ReconWeights,
    p: &Prepared,
    set: &[Obstacle],
) -> Option<ReconLoss> {
    let sol = decoder.solve(&p.refs, set).ok()?;
    Some(loss_and_grad(basis, &sol.control_points, &p.target, w).0)
}

/// Quality of a model's obstacle sets.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quality {
    /// Windows scored.
    pub windows: usize,
    /// Sets scored.
    pub sets: usize,
    /// Mean reconstruction loss per window with the sampled obstacles.
    pub recon_sampled: f64,
    /// Mean reconstruction loss per window with no obstacles (the decoder's straight line).
    pub recon_none: f64,
    /// 1 − sampled/none: the share of the no-obstacle error the obstacles remove.
    pub explained: f64,
    /// RMS position error of the re-plan with the sampled obstacles (m).
    pub pos_rms_sampled: f64,
    /// RMS position error with no obstacles (m).
    pub pos_rms_none: f64,
    /// Fraction of draws that passed the clearance test.
    pub collision_free_fraction: f64,
    /// Mean over windows of the RMS distance of a set's obstacle centres (at the window's
    /// middle) from that window's mean centre: the spread of one window's samples (m).
    pub spread_position: f64,
    /// The same for obstacle velocities (m/s).
    pub spread_velocity: f64,
    /// RMS distance of obstacle centres from the mean over all windows, for scale (m).
    pub spread_position_all: f64,
    /// Mean obstacle speed (m/s).
    pub mean_speed: f64,
}

/// Scores accepted sets against their windows (`data` indexed by window sample index).
pub fn quality(
    decoder: &Decoder,
    w: &ReconWeights,
    data: &[Prepared],
    sets: &[ObstacleSet],
    counts: &SampleCounts,
    middle: f64,
) -> Quality {
    let basis = SplineBasis::label();
    let by_index: std::collections::HashMap<usize, &Prepared> =
        data.iter().map(|p| (p.index, p)).collect();
    let per_set: Vec<Option<(f64, f64)>> = sets
        .par_iter()
        .map(|s| {
            let p = by_index.get(&s.window)?;
            let l = recon_with(decoder, &basis, w, p, &s.obstacles)?;
            Some((l.total, l.position))
        })
        .collect();
    let mut windows: Vec<usize> = sets.iter().map(|s| s.window).collect();
    windows.dedup();
    let per_window: Vec<Option<(f64, f64)>> = windows
        .par_iter()
        .map(|i| {
            let p = by_index.get(i)?;
            let l = recon_with(decoder, &basis, w, p, &[])?;
            Some((l.total, l.position))
        })
        .collect();
    let labels = basis.times.len() as f64;
    let mean = |v: &[Option<(f64, f64)>], f: fn(&(f64, f64)) -> f64| {
        let ok: Vec<f64> = v.iter().flatten().map(f).collect();
        ok.iter().sum::<f64>() / ok.len().max(1) as f64
    };
    let recon_sampled = mean(&per_set, |x| x.0);
    let recon_none = mean(&per_window, |x| x.0);
    // Position part is ½Σ‖e‖², so the RMS error is √(2·pos/labels).
    let pos_rms_sampled = (2.0 * mean(&per_set, |x| x.1) / labels).sqrt();
    let pos_rms_none = (2.0 * mean(&per_window, |x| x.1) / labels).sqrt();
    // Spread: per window and obstacle slot, RMS deviation of the samples from their mean.
    let mut groups: std::collections::BTreeMap<usize, Vec<&ObstacleSet>> = Default::default();
    for s in sets {
        groups.entry(s.window).or_default().push(s);
    }
    let (mut sp, mut sv, mut ng) = (0.0, 0.0, 0usize);
    let mut all_c = Vec::new();
    let mut speed_sum = 0.0;
    for g in groups.values() {
        let n_obs = g[0].obstacles.len();
        for o in 0..n_obs {
            let cs: Vec<[f64; 2]> = g
                .iter()
                .map(|s| centre_at(&s.obstacles[o], middle))
                .collect();
            let vs: Vec<[f64; 2]> = g.iter().map(|s| s.obstacles[o].v).collect();
            all_c.extend(cs.iter().copied());
            speed_sum += vs.iter().map(|v| v[0].hypot(v[1])).sum::<f64>();
            if g.len() > 1 {
                sp += rms_spread(&cs);
                sv += rms_spread(&vs);
                ng += 1;
            }
        }
    }
    Quality {
        windows: windows.len(),
        sets: sets.len(),
        recon_sampled,
        recon_none,
        explained: 1.0 - recon_sampled / recon_none,
        pos_rms_sampled,
        pos_rms_none,
        collision_free_fraction: counts.collision_free_fraction(),
        spread_position: sp / ng.max(1) as f64,
        spread_velocity: sv / ng.max(1) as f64,
        spread_position_all: rms_spread(&all_c),
        mean_speed: speed_sum / all_c.len().max(1) as f64,
    }
}

/// RMS distance of points from their mean.
fn rms_spread(p: &[[f64; 2]]) -> f64 {
    if p.is_empty() {
        return 0.0;
    }
    let n = p.len() as f64;
    let m = [
        p.iter().map(|q| q[0]).sum::<f64>() / n,
        p.iter().map(|q| q[1]).sum::<f64>() / n,
    ];
    (p.iter()
        .map(|q| (q[0] - m[0]).powi(2) + (q[1] - m[1]).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// `per_window` raw draws of the model for every window of `data` (no rejection test), by
/// window sample index, seeded by (seed, window, draw): what the critical proposal starts
/// from.
pub fn model_draws(
    model: &Encoder,
    kind: Kind,
    radius: f64,
    data: &[Prepared],
    per_window: usize,
    seed: u64,
    device: &Device,
) -> std::collections::HashMap<usize, Vec<Vec<Obstacle>>> {
    let n = model.obstacles();
    let mut out: std::collections::HashMap<usize, Vec<Vec<Obstacle>>> = Default::default();
    for chunk in data.chunks(512) {
        let mut batch = Vec::new();
        let mut eps = Vec::new();
        for p in chunk {
            for k in 0..per_window {
                let mut rng = rng_for(seed, &[29, p.index as u64, k as u64]);
                eps.extend((0..n * PARAMS).map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z as f32
                }));
                batch.push(p);
            }
        }
        let sets = draw_sets(model, kind, radius, &batch, &eps, device);
        for (set, p) in sets.into_iter().zip(batch) {
            out.entry(p.index).or_default().push(set);
        }
    }
    out
}
