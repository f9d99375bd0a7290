//! A planner training run from start to end, in a directory: the trainer started or
//! resumed from its checkpoint, epochs with the NaN stop, the choice of `best/` (the lowest
//! validation loss, or with closed-loop selection the highest success on the validation
//! suite), and after every epoch `checkpoint/`, `best/`, `selection.json` and `history.csv`
//! written atomically, so that a run stopped anywhere resumes exactly. The CLI's `planner
//! train` is this plus its flags and a progress bar.

use crate::planner::select::Validator;
use crate::planner::train::{CheckpointError, EpochLoss, PlannerTrainConfig, PlannerTrainer};
use burn::tensor::Device;
use lflh_core::atomic::{WriteError, write_atomic};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a training run tells the program that drives it (progress bars, logs).
pub trait TrainObserver {
    /// After each batch of epoch `epoch`: its data points and its loss.
    fn batch(&mut self, _epoch: usize, _points: usize, _loss: f64) {}
    /// After each epoch, once its files are written.
    fn epoch(&mut self, _report: &EpochReport) {}
}

/// An observer that ignores everything.
impl TrainObserver for () {}

/// One finished epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// Its losses.
    pub loss: EpochLoss,
    /// Success rate on the validation suite (NaN without closed-loop selection).
    pub success: f64,
    /// It became `best/`.
    pub best: bool,
}

/// A finished run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSummary {
    /// Epochs trained by this call (not counting those before a resume).
    pub epochs: usize,
    /// Data points trained on by this call.
    pub points: usize,
    /// Wall time of this call (s).
    pub seconds: f64,
}

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The training loss became NaN or infinite; the checkpoint on disk is the last good one.
    #[error(
        "the training loss became non-finite in epoch {epoch}; the last good checkpoint in {} is kept",
        dir.display()
    )]
    NonFinite {
        /// The epoch.
        epoch: usize,
        /// The checkpoint directory.
        dir: PathBuf,
    },
    /// No data to train or to validate on.
    #[error(
        "{} data points split into {train} training and {validation} validation ones: record longer, draw more sets, or change planner_train.dataset.validation_fraction",
        train + validation
    )]
    Split {
        /// Training points.
        train: usize,
        /// Validation points.
        validation: usize,
    },
    /// A checkpoint that holds another run's settings.
    #[error("{}: the checkpoint was trained with other settings; train into another --out", dir.display())]
    OtherSettings {
        /// The checkpoint directory.
        dir: PathBuf,
    },
    /// A fresh run where a checkpoint already is.
    #[error(
        "{} already holds a checkpoint; pass --resume to continue it or choose another --out",
        dir.display()
    )]
    Exists {
        /// The run directory.
        dir: PathBuf,
    },
    /// The closed-loop validation failed.
    #[error("closed-loop validation: {0}")]
    Validation(lflh_sim::SimError),
    /// Settings that cannot train.
    #[error(transparent)]
    Config(#[from] lflh_core::InvalidSetting),
    /// Reading or writing a checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Writing a record.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// A run's record that does not parse.
    #[error("{}: {msg} (the run's selection record; delete the directory to start afresh)", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
}

/// The trainer of a run in `out`: the checkpoint's when `resuming` (refused when its method,
/// data settings or seed differ from `cfg`'s; only the number of epochs may change), else a
/// new one for scans of `beams` beams (refused where a checkpoint already is).
pub fn open(
    cfg: &PlannerTrainConfig,
    beams: usize,
    out: &Path,
    resuming: bool,
    device: Device,
) -> Result<PlannerTrainer, FitError> {
    let ckpt = out.join("checkpoint");
    if resuming {
        let mut t = PlannerTrainer::load(&ckpt, device)?;
        if t.cfg.method != cfg.method || t.cfg.dataset != cfg.dataset || t.cfg.seed != cfg.seed {
            return Err(FitError::OtherSettings { dir: ckpt });
        }
        t.cfg.epochs = cfg.epochs;
        return Ok(t);
    }
    if ckpt.exists() {
        return Err(FitError::Exists {
            dir: out.to_path_buf(),
        });
    }
    PlannerTrainer::new(cfg.clone(), beams, device).map_err(FitError::Config)
}

/// `history.csv`: epoch, training and validation loss per epoch.
pub fn history_csv(t: &PlannerTrainer) -> String {
    let mut s = String::from("epoch,train,validation\n");
    for h in &t.history {
        let _ = writeln!(s, "{},{:.6},{:.6}", h.epoch, h.train, h.validation);
    }
    s
}

/// Trains `t` on `data` until `t.cfg.epochs`, in `out` (see the module). `validator`, when
/// given, scores each epoch's network in closed loop and picks `best/` by success (ties by
/// the lower validation loss); without it `best/` is the lowest validation loss.
pub fn fit(
    t: &mut PlannerTrainer,
    data: &dyn crate::planner::data::PointSource,
    validator: Option<&Validator>,
    out: &Path,
    observer: &mut dyn TrainObserver,
) -> Result<FitSummary, FitError> {
    let (train_idx, val_idx) = data.split();
    // An empty side would train on nothing or select `best/` on a NaN loss.
    if train_idx.is_empty() || val_idx.is_empty() {
        return Err(FitError::Split {
            train: train_idx.len(),
            validation: val_idx.len(),
        });
    }
    let ckpt = out.join("checkpoint");
    let best_dir = out.join("best");
    // The selection so far (kept beside the checkpoints, so that a resumed run goes on).
    let sel_path = out.join("selection.json");
    // (epoch, success, validation loss); the success is null without closed-loop selection.
    let mut selection: Vec<(usize, f64, f64)> = match std::fs::read_to_string(&sel_path) {
        Err(_) => Vec::new(),
        Ok(text) => serde_json::from_str::<Vec<(usize, Option<f64>, f64)>>(&text)
            .map_err(|e| FitError::Record {
                path: sel_path.clone(),
                msg: e.to_string(),
            })?
            .into_iter()
            .map(|(e, s, v)| (e, s.unwrap_or(f64::NAN), v))
            .collect(),
    };
    selection.retain(|s| s.0 < t.epoch);
    let start = Instant::now();
    let first = t.epoch;
    while t.epoch < t.cfg.epochs {
        let e = t.epoch;
        let l = t.epoch(data, &train_idx, &val_idx, &mut |k, loss| {
            observer.batch(e, k, loss)
        });
        if !l.train.is_finite() {
            return Err(FitError::NonFinite {
                epoch: e,
                dir: ckpt,
            });
        }
        // The deployed network is the one with the lowest validation loss (early stopping:
        // the network overfits after a few epochs), or, with closed-loop selection, the one
        // that succeeds most often on the validation suite.
        let success = match validator {
            Some(v) => {
                v.rates(t.net.fast(), t.net_spec())
                    .map_err(FitError::Validation)?
                    .success_rate
            }
            None => f64::NAN,
        };
        let better = match validator {
            None => {
                let best = t
                    .history
                    .iter()
                    .map(|h| h.validation)
                    .fold(f64::INFINITY, f64::min);
                l.validation <= best
            }
            Some(_) => selection
                .iter()
                .all(|&(_, s, v)| success > s || (success == s && l.validation <= v)),
        };
        selection.push((e, success, l.validation));
        let best = better || !best_dir.join("state.json").exists();
        if best {
            t.save(&best_dir)?;
        }
        let record: Vec<(usize, Option<f64>, f64)> = selection
            .iter()
            .map(|&(e, s, v)| (e, s.is_finite().then_some(s), v))
            .collect();
        write_atomic(
            &sel_path,
            serde_json::to_string(&record)
                .expect("numbers serialise")
                .as_bytes(),
        )?;
        t.save(&ckpt)?;
        write_atomic(&out.join("history.csv"), history_csv(t).as_bytes())?;
        observer.epoch(&EpochReport {
            loss: l,
            success,
            best,
        });
    }
    Ok(FitSummary {
        epochs: t.epoch - first,
        points: (t.epoch - first) * train_idx.len(),
        seconds: start.elapsed().as_secs_f64(),
    })
}
