//! Training the hallucination model: the loop, its losses, and atomic checkpoints.
//!
//! One step: draw a batch of windows (y-flipped with probability ½), sample one obstacle set
//! per window from the encoder, re-plan each window with the decoder against its obstacles,
//! and score the re-plan against the recording (reconstruction). The decoder runs outside
//! the autodiff graph in f64 and returns ∂L_rec/∂θ for the sampled parameters θ by implicit
//! differentiation; the surrogate Σ θ·ḡ (ḡ detached) carries exactly that gradient into the
//! encoder. The priors and the collision regulariser are ordinary tensor expressions:
//! - location prior (LfLH): NLL of the obstacle's centre under N(plan mean, 2·max(plan
//!   variance, floor)); for moving obstacles the centre is taken at the window's middle
//!   (`prior_time`, 1.05 s);
//! - velocity prior (ours, the paper gives none): ‖v‖²/(2σ_v²), σ_v = 1 m/s, keeping speeds
//!   in the range of real moving obstacles (DynaBARN's move at 0.5–1.9 m/s);
//! - size prior (static LfLH): KL to LfLH's pre-softplus prior, its quirk kept;
//! - collision regulariser: Σ max(0, c − d)² with d the distance between an obstacle's surface
//!   and the recorded robot position at the same instant (each reference point at its time),
//!   plus Σ max(0, m − d)² between the surfaces of two moving obstacles at the same instant.
//!
//! Weights follow LfLH's schedules per epoch e (10 batches): λ_loc = 0.3·(0.3 + 0.7·max(0,
//! 1 − e/1000)), λ_size likewise, λ_ref = 2·min(1, (e + 1)/200). Adam.
//!
//! Two defaults differ from LfLH's 1 m/s model, both measured on a 10-minute generated
//! recording, 700 epochs, N = 1 (share of the no-obstacle reconstruction error explained):
//! - learning rate 1e-3 instead of 3e-4: at 3e-4 the model had explained 0.9 % after 700
//!   epochs (variance floor 0.1), at 1e-3 it explains 71–86 % (seeds 0, 1, 2);
//! - location-prior variance floor 0.1 m² instead of 1.0: with 1.0 (and lr 1e-3) the single
//!   moving circle settles ahead of the robot, running away from it, inactive, and explains
//!   nothing (−0.1 … 0.0 % over seeds 0, 1, 2; 38.7 % with 0.25); the tighter lateral prior
//!   keeps it beside the plan where the decoder feels it.

use crate::ckpt::CheckpointError;
use crate::decoder::{Decoder, DecoderParams};
use crate::halluc::data::{Prepared, obstacles};
use crate::halluc::model::{Draw, Encoder, Kind, PARAMS, input_tensor, rows};
use crate::recon::{ReconWeights, loss_and_grad};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use lflh_core::plan::{NUM_CONTROL_POINTS, SplineBasis, reference_time};
use lflh_core::rng::rng_for;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Everything that defines a hallucination model and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HallucConfig {
    /// Moving circles (Dyna-LfLH) or static ellipses (LfLH).
    pub kind: Kind,
    /// Obstacles per set (Dyna-LfLH default 1, up to 5; static LfLH 10).
    pub obstacles: usize,
    /// Radius of the moving circles (m).
    pub radius: f64,
    /// The decoder's constants.
    pub decoder: DecoderParams,
    /// Reconstruction weights.
    pub recon: ReconWeights,
    /// Windows per batch.
    pub batch_size: usize,
    /// Batches per epoch (the unit of the weight schedules and checkpoints).
    pub batches_per_epoch: usize,
    /// Epochs to train.
    pub epochs: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Base weight of the location prior.
    pub loc_weight: f64,
    /// Base weight of the size prior (static only).
    pub size_weight: f64,
    /// Epochs over which the location and size weights decay to 30 %.
    pub prior_anneal_epochs: f64,
    /// Minimum plan variance of the location prior (m²).
    pub loc_var_floor: f64,
    /// Time in the window at which a moving obstacle's centre meets the location prior (s).
    pub prior_time: f64,
    /// Final weight of the collision regulariser.
    pub ref_weight: f64,
    /// Epochs over which it ramps up.
    pub ref_ramp_epochs: f64,
    /// Clearance the regulariser keeps between obstacle surfaces and the plan (m).
    pub ref_clearance: f64,
    /// Clearance between the surfaces of two moving obstacles (m).
    pub mutual_clearance: f64,
    /// Weight of the velocity prior.
    pub vel_weight: f64,
    /// Its standard deviation (m/s).
    pub vel_std: f64,
    /// Size prior of static ellipses: mean and spread of the semi-axes (m), LfLH's.
    pub size_prior: [f64; 2],
    /// Probability of the y-flip augmentation.
    pub flip_prob: f64,
    /// Checkpoint every this many epochs.
    pub checkpoint_every: usize,
    /// Seed of initialisation, batches, flips and samples.
    pub seed: u64,
}

impl Default for HallucConfig {
    fn default() -> Self {
        HallucConfig {
            kind: Kind::Dynamic,
            obstacles: 1,
            radius: 0.5,
            decoder: DecoderParams::default(),
            recon: ReconWeights::default(),
            batch_size: 32,
            batches_per_epoch: 10,
            epochs: 700,
            // LfLH: 3e-4 (see the module documentation).
            learning_rate: 1e-3,
            loc_weight: 0.3,
            size_weight: 0.3,
            prior_anneal_epochs: 1000.0,
            // LfLH: 1.0 (see the module documentation).
            loc_var_floor: 0.1,
            prior_time: 1.05,
            ref_weight: 2.0,
            ref_ramp_epochs: 200.0,
            ref_clearance: 0.5,
            mutual_clearance: 0.0,
            vel_weight: 0.1,
            vel_std: 1.0,
            size_prior: [0.3, 0.05],
            flip_prob: 0.5,
            checkpoint_every: 10,
            seed: 0,
        }
    }
}

impl HallucConfig {
    /// The static LfLH baseline's configuration: 10 ellipses.
    pub fn static_lflh() -> Self {
        HallucConfig {
            kind: Kind::Static,
            obstacles: 10,
            ..HallucConfig::default()
        }
    }

    /// Checks the values that the types cannot.
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        if self.obstacles == 0 || self.obstacles > 20 {
            return Err(format!(
                "hallucinate.obstacles must be 1 … 20 (got {})",
                self.obstacles
            )
            .into());
        }
        if self.batch_size == 0 || self.batches_per_epoch == 0 {
            return Err("hallucinate.batch_size and batches_per_epoch must be positive".into());
        }
        if !(self.radius > 0.0 && self.learning_rate > 0.0 && self.vel_std > 0.0) {
            return Err("hallucinate.radius, learning_rate and vel_std must be positive".into());
        }
        self.decoder
            .validate()
            .map_err(|e| format!("hallucinate.{e}"))?;
        Ok(())
    }

    /// λ_loc at epoch `e`.
    pub fn loc_lambda(&self, e: usize) -> f64 {
        self.loc_weight * (0.3 + 0.7 * (1.0 - e as f64 / self.prior_anneal_epochs).max(0.0))
    }

    /// λ_size at epoch `e`.
    pub fn size_lambda(&self, e: usize) -> f64 {
        self.size_weight * (0.3 + 0.7 * (1.0 - e as f64 / self.prior_anneal_epochs).max(0.0))
    }

    /// λ_ref at epoch `e`.
    pub fn ref_lambda(&self, e: usize) -> f64 {
        self.ref_weight * ((e as f64 + 1.0) / self.ref_ramp_epochs).min(1.0)
    }
}

/// Loss terms averaged over an epoch's batches (or one batch).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LossTerms {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Weighted total.
    pub total: f64,
    /// Reconstruction loss (per window).
    pub recon: f64,
    /// Location prior NLL (unweighted, summed over obstacles).
    pub loc: f64,
    /// Size KL (static only).
    pub size: f64,
    /// Velocity prior (dynamic only).
    pub vel: f64,
    /// Collision regulariser against the plan.
    pub coll: f64,
    /// Collision regulariser between obstacles.
    pub mutual: f64,
    /// Largest position error of a re-plan in the batch (m).
    pub max_pos_err: f64,
    /// Windows whose decode failed and were skipped.
    pub failed: usize,
    /// Batches of the epoch skipped because a loss term was not a number (their draw
    /// overflowed); the averages are over the others. The original skips a batch whose
    /// loss raises in the same way.
    #[serde(default)]
    pub skipped: usize,
}

impl LossTerms {
    fn add(&mut self, o: &LossTerms) {
        self.total += o.total;
        self.recon += o.recon;
        self.loc += o.loc;
        self.size += o.size;
        self.vel += o.vel;
        self.coll += o.coll;
        self.mutual += o.mutual;
        self.max_pos_err = self.max_pos_err.max(o.max_pos_err);
        self.failed += o.failed;
        self.skipped += o.skipped;
    }

    fn scale(&mut self, s: f64) {
        self.total *= s;
        self.recon *= s;
        self.loc *= s;
        self.size *= s;
        self.vel *= s;
        self.coll *= s;
        self.mutual *= s;
    }

    fn is_finite(&self) -> bool {
        [
            self.total,
            self.recon,
            self.loc,
            self.size,
            self.vel,
            self.coll,
            self.mutual,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// Why training stopped early.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A loss became NaN or infinite; the last good checkpoint is kept.
    #[error(
        "the loss became non-finite in epoch {epoch}: {terms:?}; the last good checkpoint in {dir} is kept (lower the learning rate?)"
    )]
    NonFinite {
        /// Epoch.
        epoch: usize,
        /// The offending terms.
        terms: LossTerms,
        /// Checkpoint directory.
        dir: PathBuf,
    },
    /// Not enough windows.
    #[error("the recording yields no complete plan window (needs 121 samples without a gap)")]
    NoWindows,
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] lflh_core::InvalidSetting),
    /// Checkpoint I/O.
    #[error(transparent)]
    Checkpoint(#[from] crate::ckpt::CheckpointError),
}

/// The model and optimiser of a training run.
pub struct Trainer {
    /// Configuration.
    pub cfg: HallucConfig,
    /// The encoder.
    pub model: Encoder,
    optim: ModuleOptimizer,
    decoder: Decoder,
    basis: SplineBasis,
    device: Device,
    /// Epochs completed.
    pub epoch: usize,
    /// Loss history, one entry per completed epoch.
    pub history: Vec<LossTerms>,
}

/// Constant tensors of a batch.
struct BatchConsts {
    refs: Tensor<3>,
    prior_mean: Tensor<2>,
    prior_var: Tensor<2>,
}

impl Trainer {
    /// A fresh model on `device` (an autodiff device), seeded from the configuration.
    pub fn new(cfg: HallucConfig, device: Device) -> Result<Self, TrainError> {
        cfg.validate()?;
        let model = Encoder::seeded(cfg.obstacles, cfg.seed, &device);
        let optim = AdamConfig::new().init();
        Ok(Trainer {
            decoder: Decoder::new(cfg.decoder.clone()),
            basis: SplineBasis::label(),
            model,
            optim,
            device,
            epoch: 0,
            history: Vec::new(),
            cfg,
        })
    }

    /// The device the model lives on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    fn consts(&self, batch: &[&Prepared]) -> BatchConsts {
        let b = batch.len();
        let refs: Vec<f32> = batch
            .iter()
            .flat_map(|p| p.refs.iter().flat_map(|r| [r[0] as f32, r[1] as f32]))
            .collect();
        let mean: Vec<f32> = batch
            .iter()
            .flat_map(|p| p.prior_mean.map(|v| v as f32))
            .collect();
        let var: Vec<f32> = batch
            .iter()
            .flat_map(|p| p.prior_var.map(|v| v as f32))
            .collect();
        BatchConsts {
            refs: Tensor::from_data(
                TensorData::new(refs, [b, NUM_CONTROL_POINTS, 2]),
                &self.device,
            ),
            prior_mean: Tensor::from_data(TensorData::new(mean, [b, 2]), &self.device),
            prior_var: Tensor::from_data(TensorData::new(var, [b, 2]), &self.device),
        }
    }

    /// Obstacle centres at the reference times, [B, 17, 2], from parameters [B, 4].
    fn centres(&self, params: &Tensor<2>, b: usize) -> Tensor<3> {
        let p0 = params.clone().slice([0..b, 0..2]).unsqueeze_dim::<3>(1);
        match self.cfg.kind {
            Kind::Static => p0.repeat_dim(1, NUM_CONTROL_POINTS),
            Kind::Dynamic => {
                let v = params.clone().slice([0..b, 2..4]).unsqueeze_dim::<3>(1);
                let tau: Vec<f32> = (0..NUM_CONTROL_POINTS)
                    .map(|j| reference_time(j) as f32)
                    .collect();
                let tau = Tensor::<3>::from_data(
                    TensorData::new(tau, [1, NUM_CONTROL_POINTS, 1]),
                    &self.device,
                );
                p0 + v * tau
            }
        }
    }

    /// The location prior: the negative log-likelihood of one obstacle's centre (at
    /// `prior_time` for a moving one) under each window's Gaussian, summed over the axes and
    /// averaged over the batch. `params` is the obstacle's [B, 4] parameters.
    fn location_prior(&self, params: &Tensor<2>, c: &BatchConsts, b: usize) -> Tensor<1> {
        let centre = match self.cfg.kind {
            Kind::Dynamic => {
                params.clone().slice([0..b, 0..2])
                    + params
                        .clone()
                        .slice([0..b, 2..4])
                        .mul_scalar(self.cfg.prior_time)
            }
            Kind::Static => params.clone().slice([0..b, 0..2]),
        };
        let z = (centre - c.prior_mean.clone()).square() / c.prior_var.clone();
        let nll = (z + c
            .prior_var
            .clone()
            .mul_scalar(2.0 * std::f64::consts::PI)
            .log())
        .mul_scalar(0.5);
        nll.sum_dim(1).mean()
    }

    /// The velocity prior of a moving obstacle (ours; the paper gives none): ‖v‖²/(2σ²),
    /// averaged over the batch.
    fn velocity_prior(&self, params: &Tensor<2>, b: usize) -> Tensor<1> {
        let v2 = params.clone().slice([0..b, 2..4]).square().sum_dim(1);
        v2.mean()
            .div_scalar(2.0 * self.cfg.vel_std * self.cfg.vel_std)
    }

    /// The size prior of static obstacle `i`: KL(N(μ, σ²) ‖ N(m, w)) per axis in
    /// pre-softplus space (LfLH's, its quirk kept), summed over the axes and averaged over
    /// the batch.
    fn size_prior(&self, draw: &Draw, i: usize, b: usize) -> Tensor<1> {
        let inv_softplus = |y: f64| (y.exp() - 1.0).ln();
        let sp = self.cfg.size_prior;
        let m = inv_softplus(sp[0]);
        let w = inv_softplus(sp[0] + sp[1]).powi(2);
        let mu = draw.mean[i].clone().slice([0..b, 2..4]);
        let lv = draw.logvar[i].clone().slice([0..b, 2..4]);
        let kl = (lv.clone().neg().add_scalar(w.ln())
            + (lv.exp() + mu.sub_scalar(m).square()).div_scalar(w))
        .sub_scalar(1.0)
        .mul_scalar(0.5);
        kl.sum_dim(1).mean()
    }

    /// The collision regulariser against the recorded plan at the same instants:
    /// Σ max(0, clearance − (distance − radius))² over the 17 reference points, per window of
    /// the batch; with the obstacle's centres at those instants ([B, 17, 2]).
    fn plan_clearance(
        &self,
        params: &Tensor<2>,
        c: &BatchConsts,
        b: usize,
    ) -> (Tensor<1>, Tensor<3>) {
        let o = self.centres(params, b);
        let diff = c.refs.clone() - o.clone();
        let dist = diff.clone().square().sum_dim(2).add_scalar(1e-12).sqrt();
        let rho = match self.cfg.kind {
            Kind::Dynamic => Tensor::<3>::ones([b, NUM_CONTROL_POINTS, 1], &self.device)
                .mul_scalar(self.cfg.radius),
            Kind::Static => {
                let dir = diff / dist.clone();
                ellipse_radius(
                    dir,
                    params.clone().slice([0..b, 2..4]).unsqueeze_dim::<3>(1),
                )
            }
        };
        let pen = (dist - rho)
            .neg()
            .add_scalar(self.cfg.ref_clearance)
            .clamp_min(0.0)
            .square();
        (pen.sum().div_scalar(b as f64), o)
    }

    /// The collision regulariser between moving obstacles: max(0, clearance − gap)² between
    /// every pair's discs at the reference instants, per window of the batch.
    fn mutual_clearance(&self, centres: &[Tensor<3>], b: usize) -> Tensor<1> {
        let mut mutual = Tensor::<1>::zeros([1], &self.device);
        for i in 0..centres.len() {
            for k in i + 1..centres.len() {
                let d = (centres[i].clone() - centres[k].clone())
                    .square()
                    .sum_dim(2)
                    .add_scalar(1e-12)
                    .sqrt();
                let pen = d
                    .sub_scalar(2.0 * self.cfg.radius)
                    .neg()
                    .add_scalar(self.cfg.mutual_clearance)
                    .clamp_min(0.0)
                    .square();
                mutual = mutual + pen.sum().div_scalar(b as f64);
            }
        }
        mutual
    }

    /// One optimisation step on `batch`; returns the loss terms of the batch.
    pub fn step(&mut self, batch: &[&Prepared], eps: &[f32]) -> LossTerms {
        let cfg = &self.cfg;
        let b = batch.len();
        let n = cfg.obstacles;
        let e = self.epoch;
        let inputs: Vec<Vec<f64>> = batch.iter().map(|p| p.input.clone()).collect();
        let x = input_tensor(&inputs, &self.device);
        let draw: Draw = self.model.draw(x, cfg.kind, eps);
        let values: Vec<Vec<[f64; PARAMS]>> = {
            let per_obstacle: Vec<Vec<[f64; PARAMS]>> = draw.params.iter().map(rows).collect();
            (0..b)
                .map(|w| (0..n).map(|i| per_obstacle[i][w]).collect())
                .collect()
        };
        // Reconstruction through the decoder, in parallel, with the implicit gradient.
        let results: Vec<Option<(crate::recon::ReconLoss, Vec<[f64; PARAMS]>)>> = batch
            .par_iter()
            .zip(values.par_iter())
            .map(|(p, v)| {
                let obs = obstacles(cfg.kind, cfg.radius, v);
                let sol = self.decoder.solve(&p.refs, &obs).ok()?;
                let (loss, g_c) =
                    loss_and_grad(&self.basis, &sol.control_points, &p.target, &cfg.recon);
                let grads = self.decoder.backward(&obs, &sol, &g_c).ok()?;
                let g: Vec<[f64; PARAMS]> = grads
                    .iter()
                    .map(|g| match cfg.kind {
                        Kind::Dynamic => [g.p0[0], g.p0[1], g.v[0], g.v[1]],
                        Kind::Static => [g.p0[0], g.p0[1], g.shape[0], g.shape[1]],
                    })
                    .collect();
                Some((loss, g))
            })
            .collect();
        let mut terms = LossTerms {
            epoch: e,
            ..Default::default()
        };
        let mut g_tensors: Vec<Vec<f32>> = vec![vec![0.0; b * PARAMS]; n];
        for (w, r) in results.iter().enumerate() {
            match r {
                Some((loss, g)) => {
                    terms.recon += loss.total / b as f64;
                    terms.max_pos_err = terms.max_pos_err.max(loss.max_position_error);
                    for i in 0..n {
                        for k in 0..PARAMS {
                            g_tensors[i][w * PARAMS + k] = (g[i][k] / b as f64) as f32;
                        }
                    }
                }
                None => terms.failed += 1,
            }
        }
        let c = self.consts(batch);
        let mut surrogate = Tensor::<1>::zeros([1], &self.device);
        let mut loc = Tensor::<1>::zeros([1], &self.device);
        let mut size = Tensor::<1>::zeros([1], &self.device);
        let mut vel = Tensor::<1>::zeros([1], &self.device);
        let mut coll = Tensor::<1>::zeros([1], &self.device);
        let mut centres = Vec::with_capacity(n);
        for i in 0..n {
            let params = draw.params[i].clone();
            let g = Tensor::<2>::from_data(
                TensorData::new(g_tensors[i].clone(), [b, PARAMS]),
                &self.device,
            );
            surrogate = surrogate + (params.clone() * g).sum();
            loc = loc + self.location_prior(&params, &c, b);
            match cfg.kind {
                Kind::Dynamic => vel = vel + self.velocity_prior(&params, b),
                Kind::Static => size = size + self.size_prior(&draw, i, b),
            }
            let (pen, o) = self.plan_clearance(&params, &c, b);
            coll = coll + pen;
            centres.push(o);
        }
        let mutual = match cfg.kind {
            Kind::Dynamic => self.mutual_clearance(&centres, b),
            Kind::Static => Tensor::<1>::zeros([1], &self.device),
        };
        let (l_loc, l_size, l_ref) = (cfg.loc_lambda(e), cfg.size_lambda(e), cfg.ref_lambda(e));
        let total = surrogate
            + loc.clone().mul_scalar(l_loc)
            + size.clone().mul_scalar(l_size)
            + vel.clone().mul_scalar(cfg.vel_weight)
            + (coll.clone() + mutual.clone()).mul_scalar(l_ref);
        let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>() as f64;
        terms.loc = scalar(&loc);
        terms.size = scalar(&size);
        terms.vel = scalar(&vel);
        terms.coll = scalar(&coll);
        terms.mutual = scalar(&mutual);
        terms.total = terms.recon
            + l_loc * terms.loc
            + l_size * terms.size
            + cfg.vel_weight * terms.vel
            + l_ref * (terms.coll + terms.mutual);
        if !terms.is_finite() {
            return terms;
        }
        let grads = total.backward();
        let grads = GradientsParams::from_grads(grads, &self.model);
        let model = std::mem::replace(&mut self.model, Encoder::new(0, &self.device));
        self.model = self.optim.step(self.cfg.learning_rate, model, grads);
        terms
    }

    /// Runs one epoch (`batches_per_epoch` steps) over `data`; returns the averaged terms.
    /// Every draw of the step comes from a generator seeded by (seed, global step), so a
    /// resumed run repeats exactly what an uninterrupted one does.
    pub fn epoch(&mut self, data: &[Prepared]) -> LossTerms {
        let cfg = self.cfg.clone();
        let mut acc = LossTerms {
            epoch: self.epoch,
            ..Default::default()
        };
        let mut flipped: Vec<Prepared> = Vec::with_capacity(cfg.batch_size);
        for s in 0..cfg.batches_per_epoch {
            let step = self.epoch * cfg.batches_per_epoch + s;
            let mut rng = rng_for(cfg.seed, &[1, step as u64]);
            flipped.clear();
            let mut picks = Vec::with_capacity(cfg.batch_size);
            for _ in 0..cfg.batch_size {
                let i = rng.random_range(0..data.len());
                let flip = rng.random_bool(cfg.flip_prob);
                picks.push((i, flip));
            }
            for &(i, flip) in &picks {
                flipped.push(if flip {
                    flip_prepared(&data[i])
                } else {
                    data[i].clone()
                });
            }
            let batch: Vec<&Prepared> = flipped.iter().collect();
            let eps: Vec<f32> = (0..cfg.batch_size * cfg.obstacles * PARAMS)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z as f32
                })
                .collect();
            let t = self.step(&batch, &eps);
            // A batch whose loss is not a number took no step (see `step`): it is skipped
            // and the epoch goes on; an epoch in which every batch fails stops the run.
            if !t.is_finite() {
                if acc.skipped + 1 == cfg.batches_per_epoch {
                    return t;
                }
                acc.skipped += 1;
                continue;
            }
            acc.add(&t);
        }
        acc.scale(1.0 / (cfg.batches_per_epoch - acc.skipped) as f64);
        acc.epoch = self.epoch;
        self.history.push(acc);
        self.epoch += 1;
        acc
    }

    /// Saves model weights, optimiser state and progress into `dir` atomically: everything
    /// is written to a fresh directory which then replaces the old checkpoint.
    pub fn save(&self, dir: &Path) -> Result<(), TrainError> {
        let state =
            serde_json::json!({ "epoch": self.epoch, "config": self.cfg, "history": self.history });
        crate::ckpt::write_dir(dir, |tmp| {
            let failed = |e: &dyn std::fmt::Debug| CheckpointError::new(tmp, format!("{e:?}"));
            // Burnpack keeps the parameter ids the optimiser state is keyed by (resume needs
            // them); the safetensors copy is for other tools.
            let mut store = BurnpackStore::from_file(tmp.join("model.bpk"));
            self.model.save_into(&mut store).map_err(|e| failed(&e))?;
            let mut store = SafetensorsStore::from_file(tmp.join("model.safetensors"));
            self.model.save_into(&mut store).map_err(|e| failed(&e))?;
            crate::ckpt::canonical_safetensors(&tmp.join("model.safetensors"))?;
            crate::ckpt::save_optimizer(&self.optim, &tmp.join("optimizer.bpk"))?;
            std::fs::write(
                tmp.join("state.json"),
                serde_json::to_vec_pretty(&state).expect("state serialises"),
            )
            .map_err(|e| CheckpointError::new(tmp, e.to_string()))
        })?;
        Ok(())
    }

    /// Restores a run from a checkpoint directory written by [`Trainer::save`].
    pub fn load(dir: &Path, device: Device) -> Result<Self, TrainError> {
        let err = |p: &Path, m: String| TrainError::from(CheckpointError::new(p, m));
        let state_path = dir.join("state.json");
        let text =
            std::fs::read_to_string(&state_path).map_err(|e| err(&state_path, e.to_string()))?;
        let state: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| err(&state_path, e.to_string()))?;
        let cfg: HallucConfig = serde_json::from_value(state["config"].clone())
            .map_err(|e| err(&state_path, format!("bad config: {e}")))?;
        let mut t = Trainer::new(cfg, device)?;
        t.epoch = state["epoch"]
            .as_u64()
            .ok_or_else(|| err(&state_path, "no epoch".into()))? as usize;
        t.history = serde_json::from_value(state["history"].clone())
            .map_err(|e| err(&state_path, e.to_string()))?;
        let weights = dir.join("model.bpk");
        let mut store = BurnpackStore::from_file(&weights);
        t.model
            .load_from(&mut store)
            .map_err(|e| err(&weights, format!("{e:?}")))?;
        let optim_path = dir.join("optimizer.bpk");
        let optim = std::mem::replace(&mut t.optim, AdamConfig::new().init());
        t.optim = optim
            .load(&optim_path)
            .map_err(|e| err(&optim_path, format!("{e:?}")))?;
        Ok(t)
    }
}

/// The y-mirrored copy of a prepared window (LfLH's augmentation).
pub fn flip_prepared(p: &Prepared) -> Prepared {
    let mut q = p.clone();
    let half = q.input.len() / 2;
    // Channels are x, y, vx, vy: negate y (channel 1) and vy (channel 3).
    let len = half / 2;
    for v in &mut q.input[len..2 * len] {
        *v = -*v;
    }
    for v in &mut q.input[3 * len..4 * len] {
        *v = -*v;
    }
    for r in &mut q.refs {
        r[1] = -r[1];
    }
    for p in &mut q.target.pos {
        p.y = -p.y;
    }
    for w in &mut q.target.omega {
        *w = -*w;
    }
    q.prior_mean[1] = -q.prior_mean[1];
    q
}

/// The radius of axis-aligned ellipses with semi-axes `ab` ([B, 1, 2]) along the unit
/// directions `dir` ([B, K, 2]): 1/√(d₁²/a² + d₂²/b²), as [B, K, 1]. Written as
/// ab/√(d₁²b² + d₂²a²), the same value with no division by a semi-axis: a semi-axis that
/// underflows to 0 (softplus far below zero, in f32) then gives a radius of 0 and a finite
/// gradient, where 1/a gives ∞ and a NaN gradient that Adam spreads to every weight.
pub fn ellipse_radius(dir: Tensor<3>, ab: Tensor<3>) -> Tensor<3> {
    let [b, k, _] = dir.dims();
    let sa = ab.clone().slice([0..b, 0..1, 0..1]);
    let sb = ab.slice([0..b, 0..1, 1..2]);
    let dx = dir.clone().slice([0..b, 0..k, 0..1]);
    let dy = dir.slice([0..b, 0..k, 1..2]);
    let den = (dx.square() * sb.clone().square() + dy.square() * sa.clone().square())
        .add_scalar(1e-12)
        .sqrt();
    (sa * sb) / den
}
