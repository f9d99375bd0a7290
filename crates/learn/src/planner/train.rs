//! Training a planner network on rendered data points: Adam on the mean squared error of
//! (v, ω), a held-out validation loss per epoch, atomic checkpoints and exact resume.

use crate::planner::data::{DatasetConfig, PointSource};
use crate::planner::net::{Method, PlannerNet, scans_tensor};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::{BurnpackStore, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor, TensorData};
use lflh_core::rng::rng_for;
use rand::RngExt;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A planner training run's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerTrainConfig {
    /// Network and data: Dyna-LfLH (RNN), LfLH (MLP) or BC (RNN on expert data).
    pub method: Method,
    /// Data points per batch.
    pub batch_size: usize,
    /// Passes over the training data.
    pub epochs: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Seed of initialisation and shuffling.
    pub seed: u64,
    /// How `best/` is chosen: `loss` (the lowest validation loss) or `dynagen` (the highest
    /// closed-loop success on the generated validation suite, ties to the lower loss).
    pub select_on: SelectOn,
    /// Trials per world of the closed-loop selection (60 worlds each).
    pub select_trials: usize,
    /// Weights of the squared errors of v and ω (the paper's: 1, 1; ω's variance in an
    /// open-space recording is ten times v's, so with equal weights the loss all but
    /// ignores speed).
    pub loss_weights: [f64; 2],
    /// Feed the local goal to the RNN's first layer at every step as well (the paper's
    /// network sees it only at the output layer, so no hidden unit combines goal and scan).
    pub goal_at_input: bool,
    /// Min-pool the scan in sectors of this many beams before the first layer (1 = none,
    /// the paper's; the beam count must be a multiple).
    pub pool: usize,
    /// A categorical head over K_v × K_ω command bins, trained with the cross-entropy of a
    /// two-hot target ([0, 0]: the paper's (v, ω) regression on the squared error; see
    /// [`crate::planner::net`]).
    pub bins: [usize; 2],
    /// Which network reads the scans: `method` (the method's own, the paper's) or `patches`
    /// (the shared patch encoder, patches 2·`pool` beams wide every `pool` beams).
    pub encoder: crate::planner::net::Encoder,
    /// The data points.
    pub dataset: DatasetConfig,
}

impl Default for PlannerTrainConfig {
    fn default() -> Self {
        PlannerTrainConfig {
            method: Method::DynaLflh,
            batch_size: 256,
            epochs: 8,
            learning_rate: 1e-3,
            seed: 0,
            goal_at_input: false,
            pool: 8,
            bins: [0, 0],
            encoder: crate::planner::net::Encoder::Patches,
            loss_weights: [1.0, 1.0],
            select_on: SelectOn::Dynagen,
            select_trials: 4,
            dataset: DatasetConfig::default(),
        }
    }
}

impl PlannerTrainConfig {
    /// Sets the method and what comes with it: LfLH sees one scan; behaviour cloning learns
    /// the expert's command from demonstrations with real scenes, so the risk head (for
    /// learning from hallucinated obstacles), the random scenes and the extra walls (for
    /// hallucinated data) are off. Returns a note for a setting it turned off that the
    /// configuration asked for.
    pub fn set_method(&mut self, method: Method) -> Option<String> {
        self.method = method;
        let mut note = None;
        match method {
            Method::Lflh => self.dataset.history = 1,
            Method::Bc => {
                if self.dataset.risk() {
                    note = Some(format!(
                        "behaviour cloning learns the expert's command; dataset.risk_bins {:?} is not used",
                        self.dataset.risk_bins
                    ));
                    self.dataset.risk_bins = [0, 0];
                }
                self.dataset.random_scenes = 0.0;
                self.dataset.extra_walls = 0;
            }
            Method::DynaLflh => {}
        }
        note
    }

    /// Checks the values the types cannot (the data set's included).
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        let [nv, nw] = self.bins;
        if !(self.bins == [0, 0] || ((2..=64).contains(&nv) && (2..=64).contains(&nw))) {
            return Err(format!(
                "planner_train.bins must be [0, 0] (regression) or two counts in 2 … 64 (got [{nv}, {nw}])"
            ).into());
        }
        if self.risk_head() && self.bins != [0, 0] {
            return Err(
                "planner_train.bins and dataset.risk_bins are two different heads: set one of them"
                    .into(),
            );
        }
        if self.pool == 0 {
            return Err("planner_train.pool must be at least 1".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return Err(format!(
                "planner_train.learning_rate must be a positive number (got {})",
                self.learning_rate
            )
            .into());
        }
        if self.batch_size == 0 || self.epochs == 0 || self.select_trials == 0 {
            return Err(format!(
                "planner_train.batch_size, epochs and select_trials must be at least 1 (got {}, {}, {})",
                self.batch_size, self.epochs, self.select_trials
            ).into());
        }
        self.dataset.validate()
    }

    /// Whether the network is a risk head: set by [`DatasetConfig::risk_bins`], for the
    /// methods that learn from hallucinated obstacles (behaviour cloning learns the
    /// expert's command).
    pub fn risk_head(&self) -> bool {
        self.method != Method::Bc && self.dataset.risk()
    }

    /// The network's shape options.
    pub fn arch(&self) -> crate::planner::net::Arch {
        crate::planner::net::Arch {
            goal_at_input: self.goal_at_input,
            pool: self.pool.max(1),
            // The risk head has one output per command of its grid, as the categorical head.
            bins: if self.risk_head() {
                self.dataset.risk_bins
            } else {
                self.bins
            },
            encoder: self.encoder,
            history: self.dataset.history,
            context: self.dataset.context(),
            levels: if self.risk_head() {
                self.dataset.risk_levels
            } else {
                1
            },
        }
    }
}

/// Checkpoints written before a setting existed were trained the paper's way: a key missing
/// from a saved config takes the value that was in force then, not today's default.
fn fill_legacy(c: &mut serde_json::Value) {
    use serde_json::json;
    let Some(o) = c.as_object_mut() else { return };
    for (k, v) in [
        ("goal_at_input", json!(false)),
        ("pool", json!(1)),
        ("bins", json!([0, 0])),
        ("encoder", json!("method")),
        ("loss_weights", json!([1.0, 1.0])),
        ("select_on", json!("loss")),
        ("select_trials", json!(1)),
    ] {
        o.entry(k).or_insert(v);
    }
    if let Some(d) = o.get_mut("dataset").and_then(|d| d.as_object_mut()) {
        d.entry("goal_mode").or_insert(json!("along"));
        d.entry("goal_noise_deg").or_insert(json!(0.0));
        d.entry("label_horizon").or_insert(json!(0.0));
        d.entry("risk_bins").or_insert(json!([0, 0]));
        d.entry("random_scenes").or_insert(json!(0.0));
        d.entry("extra_walls").or_insert(json!(0));
        let r = d.get("extra_radius").cloned().unwrap_or(json!(0.5));
        d.entry("extra_radius_min").or_insert(r);
    }
}

/// What picks the deployed checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SelectOn {
    /// Lowest validation loss.
    Loss,
    /// Highest success on the generated validation suite (closed loop).
    Dynagen,
}

/// Loss figures of one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EpochLoss {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Mean training loss, (v − v̂)² + (ω − ω̂)².
    pub train: f64,
    /// Validation loss (no augmentation).
    pub validation: f64,
}

pub use crate::ckpt::CheckpointError;

/// A planner network with its optimiser and progress.
pub struct PlannerTrainer {
    /// Settings.
    pub cfg: PlannerTrainConfig,
    /// Beams per scan.
    pub beams: usize,
    /// The network.
    pub net: PlannerNet,
    optim: ModuleOptimizer,
    device: Device,
    /// Epochs done.
    pub epoch: usize,
    /// Losses per epoch.
    pub history: Vec<EpochLoss>,
}

impl PlannerTrainer {
    /// What a deployed planner needs to know of this network's training.
    pub fn net_spec(&self) -> crate::planner::deploy::NetSpec {
        let d = &self.cfg.dataset;
        crate::planner::deploy::NetSpec {
            history: d.history,
            scan_rate_hz: d.scan_rate_hz,
            clip: d.clip,
            beams: self.beams,
            velocity_input: d.velocity_input,
            risk: self
                .cfg
                .risk_head()
                .then_some(crate::planner::deploy::RiskSpec {
                    bins: d.risk_bins,
                    horizon: d.risk_horizon,
                    levels: d.risk_levels,
                }),
        }
    }

    /// A new run on `device` (an autodiff device for training), for scans of `beams` beams.
    /// Refuses settings that [`PlannerTrainConfig::validate`] refuses and a beam count outside
    /// the LiDAR's limits, before any weight is allocated.
    pub fn new(
        cfg: PlannerTrainConfig,
        beams: usize,
        device: Device,
    ) -> Result<Self, lflh_core::InvalidSetting> {
        cfg.validate()?;
        if !(2..=lflh_core::lidar::MAX_BEAMS).contains(&beams) {
            return Err(lflh_core::InvalidSetting::new(format!(
                "a planner network needs 2 … {} beams per scan (got {beams})",
                lflh_core::lidar::MAX_BEAMS
            )));
        }
        // Training cuts each scan into whole sectors of `pool` beams.
        if cfg.pool > 1 && !beams.is_multiple_of(cfg.pool) {
            return Err(lflh_core::InvalidSetting::new(format!(
                "planner_train.pool = {} must divide the scan's {beams} beams (set sim.lidar.beams to a multiple of it, or another pool)",
                cfg.pool
            )));
        }
        let net = PlannerNet::seeded_with(cfg.method, beams, cfg.arch(), cfg.seed, &device);
        Ok(PlannerTrainer {
            net,
            optim: AdamConfig::new().init(),
            device,
            epoch: 0,
            history: Vec::new(),
            beams,
            cfg,
        })
    }

    /// The loss of a rendered batch `b` of `data` and its size.
    fn batch_loss(
        &self,
        data: &dyn PointSource,
        b: crate::planner::data::Batch,
    ) -> (Tensor<1>, usize) {
        let l = data.config().history;
        let x = scans_tensor(
            &b.scans,
            b.len,
            l,
            self.beams,
            data.config().clip as f32,
            &self.device,
        );
        let ctx = data.config().context();
        let g = Tensor::<2>::from_data(TensorData::new(b.goal, [b.len, ctx]), &self.device);
        let p = self.net.forward(x, g);
        let bins = self.net.bins();
        if self.cfg.risk_head() {
            // Binary cross-entropy of the risk logits, log(1 + e^y) − t·y, summed over the grid.
            let k = bins[0] * bins[1] * data.config().risk_levels;
            assert_eq!(
                b.risk.len(),
                b.len * k,
                "a risk head needs a data source with risk labels (dataset.risk_bins {:?})",
                data.config().risk_bins
            );
            let t = Tensor::<2>::from_data(TensorData::new(b.risk, [b.len, k]), &self.device);
            let sp = burn::tensor::activation::softplus(p.clone(), 1.0);
            return ((sp - p * t).sum_dim(1).mean().reshape([1]), b.len);
        }
        if crate::planner::net::is_categorical(bins) {
            // Cross-entropy of the two-hot targets.
            let k = bins[0] * bins[1];
            let mut t = vec![0f32; b.len * k];
            for (c, row) in b.cmd.chunks_exact(2).zip(t.chunks_exact_mut(k)) {
                crate::planner::net::two_hot(bins, [c[0], c[1]], row);
            }
            let t = Tensor::<2>::from_data(TensorData::new(t, [b.len, k]), &self.device);
            let lp = burn::tensor::activation::log_softmax(p, 1);
            return ((lp * t).sum_dim(1).mean().neg().reshape([1]), b.len);
        }
        let y = Tensor::<2>::from_data(TensorData::new(b.cmd, [b.len, 2]), &self.device);
        let [wv, ww] = self.cfg.loss_weights;
        let w = Tensor::<2>::from_data(
            TensorData::new(vec![wv as f32, ww as f32], [1, 2]),
            &self.device,
        );
        (((p - y).square() * w).sum_dim(1).mean().reshape([1]), b.len)
    }

    /// One pass over `train` (shuffled by (seed, epoch)), then the loss on `val`.
    /// `progress` gets the number of data points done after each batch.
    pub fn epoch(
        &mut self,
        data: &dyn PointSource,
        train: &[usize],
        val: &[usize],
        progress: &mut dyn FnMut(usize, f64),
    ) -> EpochLoss {
        let e = self.epoch as u64;
        let mut order = train.to_vec();
        order.shuffle(&mut rng_for(self.cfg.seed, &[21, e]));
        let (mut sum, mut n) = (0.0, 0usize);
        let chunks: Vec<&[usize]> = order.chunks(self.cfg.batch_size.max(1)).collect();
        let mut next = chunks.first().map(|c| data.render(c, e, true));
        for k in 0..chunks.len() {
            let batch = next.take().expect("each batch is rendered before its step");
            // The next batch is rendered while this one trains, in the same pool: the
            // training step's element-wise tensor work runs on one thread, and the rendering
            // fills the other core (a pool of its own would oversubscribe the cores).
            let ((v, len), rendered) = rayon::join(
                || self.step(data, batch),
                || chunks.get(k + 1).map(|c| data.render(c, e, true)),
            );
            next = rendered;
            sum += v * len as f64;
            n += len;
            progress(len, v);
        }
        let validation = self.validation(data, val);
        let l = EpochLoss {
            epoch: self.epoch,
            train: sum / n.max(1) as f64,
            validation,
        };
        self.history.push(l);
        self.epoch += 1;
        l
    }

    /// One optimiser step on the rendered batch `batch`: its loss and size.
    fn step(&mut self, data: &dyn PointSource, batch: crate::planner::data::Batch) -> (f64, usize) {
        let (loss, k) = self.batch_loss(data, batch);
        let v = loss.clone().into_scalar::<f32>() as f64;
        let grads = GradientsParams::from_grads(loss.backward(), &self.net);
        let net = std::mem::replace(
            &mut self.net,
            PlannerNet::new_with(self.cfg.method, 1, self.cfg.arch(), &self.device),
        );
        self.net = self.optim.step(self.cfg.learning_rate, net, grads);
        (v, k)
    }

    /// Mean loss over `val`, rendered without augmentation.
    pub fn validation(&self, data: &dyn PointSource, val: &[usize]) -> f64 {
        let (mut sum, mut n) = (0.0, 0usize);
        let chunks: Vec<&[usize]> = val.chunks(1024).collect();
        let mut next = chunks.first().map(|c| data.render(c, 0, false));
        for k in 0..chunks.len() {
            let batch = next.take().expect("each chunk is rendered before its loss");
            // As in the epoch: the next chunk renders while this one's loss is computed.
            let ((loss, len), rendered) = rayon::join(
                || self.batch_loss(data, batch),
                || chunks.get(k + 1).map(|c| data.render(c, 0, false)),
            );
            next = rendered;
            sum += loss.into_scalar::<f32>() as f64 * len as f64;
            n += len;
        }
        if n == 0 { f64::NAN } else { sum / n as f64 }
    }

    /// Writes the checkpoint directory atomically (weights as burnpack with the optimiser
    /// state, a safetensors copy, and `state.json`).
    pub fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        let state = serde_json::json!({
            "epoch": self.epoch,
            "beams": self.beams,
            "config": self.cfg,
            "history": self.history,
        });
        crate::ckpt::write_dir(dir, |tmp| {
            let store = |e: &dyn std::fmt::Debug| CheckpointError::new(tmp, format!("{e:?}"));
            let mut s = BurnpackStore::from_file(tmp.join("model.bpk"));
            self.net.save_into(&mut s).map_err(|e| store(&e))?;
            let mut s = SafetensorsStore::from_file(tmp.join("model.safetensors"));
            self.net.save_into(&mut s).map_err(|e| store(&e))?;
            crate::ckpt::canonical_safetensors(&tmp.join("model.safetensors"))?;
            crate::ckpt::save_optimizer(&self.optim, &tmp.join("optimizer.bpk"))?;
            std::fs::write(
                tmp.join("state.json"),
                serde_json::to_vec_pretty(&state).expect("json"),
            )
            .map_err(|e| CheckpointError::new(tmp, e.to_string()))
        })
    }

    /// Restores a checkpoint written by [`PlannerTrainer::save`] onto `device`.
    pub fn load(dir: &Path, device: Device) -> Result<Self, CheckpointError> {
        let err = |p: &Path, m: String| CheckpointError {
            path: p.to_path_buf(),
            message: m,
        };
        let sp = dir.join("state.json");
        let text = std::fs::read_to_string(&sp).map_err(|e| err(&sp, e.to_string()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| err(&sp, e.to_string()))?;
        let mut c = v["config"].clone();
        fill_legacy(&mut c);
        let cfg: PlannerTrainConfig =
            serde_json::from_value(c).map_err(|e| err(&sp, format!("bad config: {e}")))?;
        let beams = v["beams"]
            .as_u64()
            .ok_or_else(|| err(&sp, "no beam count".into()))? as usize;
        let mut t = PlannerTrainer::new(cfg, beams, device).map_err(|e| err(&sp, e.to_string()))?;
        t.epoch = v["epoch"]
            .as_u64()
            .ok_or_else(|| err(&sp, "no epoch".into()))? as usize;
        t.history =
            serde_json::from_value(v["history"].clone()).map_err(|e| err(&sp, e.to_string()))?;
        let wp = dir.join("model.bpk");
        let mut s = BurnpackStore::from_file(&wp);
        t.net
            .load_from(&mut s)
            .map_err(|e| err(&wp, format!("{e:?}")))?;
        let op = dir.join("optimizer.bpk");
        let o = std::mem::replace(&mut t.optim, AdamConfig::new().init());
        t.optim = o.load(&op).map_err(|e| err(&op, format!("{e:?}")))?;
        Ok(t)
    }
}

/// The checkpoint a training directory deploys: its `best/`, or `dir` itself when it is a
/// checkpoint. A training directory with `checkpoint/` but no `best/` is refused: deploying the
/// latest epoch in its place would silently give another network's outcomes.
pub fn checkpoint_dir(dir: &Path) -> Result<PathBuf, CheckpointError> {
    if dir.join("best").join("state.json").exists() {
        return Ok(dir.join("best"));
    }
    let refuse = |message: String| CheckpointError {
        path: dir.to_path_buf(),
        message,
    };
    if dir.join("checkpoint").join("state.json").exists() {
        return Err(refuse(format!(
            "a training directory without best/ (training stopped before it chose one); pass {} to deploy the latest epoch instead, or finish training with --resume",
            dir.join("checkpoint").display()
        )));
    }
    if dir.join("state.json").exists() {
        return Ok(dir.to_path_buf());
    }
    Err(refuse(
        "not a trained planner (no checkpoint/state.json; train one with `dyna-lflh planner train`)"
            .into(),
    ))
}

/// The training backend's f32 product of two `n` × `n` matrices on `device`, in GFLOP/s
/// (2n³ per product; median of `reps` timed products after one warm-up): the reference rate
/// the network's own arithmetic is compared with (`bench learned`).
pub fn backend_matmul_gflops(n: usize, reps: usize, device: &Device) -> f64 {
    let data = |seed: u64| {
        let mut r = rng_for(seed, &[]);
        let v: Vec<f32> = (0..n * n).map(|_| r.random::<f32>() - 0.5).collect();
        Tensor::<2>::from_data(TensorData::new(v, [n, n]), device)
    };
    let (a, b) = (data(1), data(2));
    // The result is read back, so the timing includes the whole product.
    let run = || {
        let c = a.clone().matmul(b.clone());
        std::hint::black_box(c.into_data());
    };
    run();
    let mut times: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            run();
            t.elapsed().as_secs_f64()
        })
        .collect();
    let median = lflh_core::stats::median(&mut times).unwrap_or(f64::NAN);
    2.0 * (n as f64).powi(3) / median / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_method_brings_its_rules() {
        let mut c = PlannerTrainConfig::default();
        assert!(c.dataset.risk() && c.dataset.history > 1 && c.dataset.extra_walls > 0);
        let note = c.clone().set_method(Method::DynaLflh);
        assert_eq!(note, None);
        let mut lflh = c.clone();
        assert_eq!(lflh.set_method(Method::Lflh), None);
        assert_eq!((lflh.method, lflh.dataset.history), (Method::Lflh, 1));
        let note = c
            .set_method(Method::Bc)
            .expect("a note: the risk head was on");
        assert!(note.contains("risk_bins"), "{note}");
        assert_eq!(c.dataset.risk_bins, [0, 0]);
        assert_eq!((c.dataset.random_scenes, c.dataset.extra_walls), (0.0, 0));
        assert!(c.validate().is_ok());
        // Asked again, nothing is left to turn off.
        assert_eq!(c.set_method(Method::Bc), None);
    }
}
