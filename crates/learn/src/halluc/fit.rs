//! A hallucination training run from start to end, in a directory: the trainer started or
//! resumed from its checkpoint, epochs with the NaN stop, and `checkpoint/` with
//! `history.csv` every `checkpoint_every` epochs and at the end, written atomically, so that a
//! run stopped anywhere resumes exactly from its last checkpoint. The CLI's `hallucinate
//! train` is this plus its flags, a progress bar and the quality report.

use crate::ckpt::CheckpointError;
use crate::halluc::data::Prepared;
use crate::halluc::train::{HallucConfig, LossTerms, TrainError, Trainer};
use burn::tensor::Device;
use lflh_core::atomic::write_atomic;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// What a training run tells the program that drives it, after each epoch (`epoch` counts
/// the epochs done, resumed ones included).
pub trait EpochObserver {
    /// After an epoch, with its loss terms.
    fn epoch(&mut self, _epoch: usize, _terms: &LossTerms) {}
}

/// An observer that ignores everything.
impl EpochObserver for () {}

/// A finished run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSummary {
    /// Epochs trained by this call.
    pub epochs: usize,
    /// Windows trained on by this call (epochs × batches × batch size).
    pub windows: usize,
    /// Wall time of this call (s).
    pub seconds: f64,
}

/// The trainer of a run in `out`: the checkpoint's when `resuming` (refused when its kind,
/// obstacle count or seed differ from `cfg`'s; only the number of epochs may change), else a
/// new one (refused where a checkpoint already is).
pub fn open(
    cfg: &HallucConfig,
    out: &Path,
    resuming: bool,
    device: Device,
) -> Result<Trainer, TrainError> {
    let ckpt = out.join("checkpoint");
    if resuming {
        let mut t = Trainer::load(&ckpt, device)?;
        if t.cfg.kind != cfg.kind || t.cfg.obstacles != cfg.obstacles || t.cfg.seed != cfg.seed {
            return Err(TrainError::Config(format!(
                "{}: the checkpoint is a {:?} model with {} obstacles (seed {}); the command asks for {:?} with {} (seed {})",
                ckpt.display(),
                t.cfg.kind,
                t.cfg.obstacles,
                t.cfg.seed,
                cfg.kind,
                cfg.obstacles,
                cfg.seed
            ).into()));
        }
        t.cfg.epochs = cfg.epochs;
        return Ok(t);
    }
    if ckpt.exists() {
        return Err(TrainError::Config(format!(
            "{} already holds a checkpoint; pass --resume to continue it or choose another --out",
            out.display()
        ).into()));
    }
    Trainer::new(cfg.clone(), device)
}

/// `history.csv`: the loss terms per epoch.
pub fn history_csv(h: &[LossTerms]) -> String {
    let mut s =
        String::from("epoch,total,recon,loc,size,vel,coll,mutual,max_pos_err,failed,skipped\n");
    for t in h {
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{},{}",
            t.epoch,
            t.total,
            t.recon,
            t.loc,
            t.size,
            t.vel,
            t.coll,
            t.mutual,
            t.max_pos_err,
            t.failed,
            t.skipped
        );
    }
    s
}

/// Whether every loss term is a number.
pub fn terms_finite(t: &LossTerms) -> bool {
    [t.total, t.recon, t.loc, t.size, t.vel, t.coll, t.mutual]
        .iter()
        .all(|v| v.is_finite())
}

/// Writes `out/checkpoint` and `out/history.csv`.
pub fn checkpoint(t: &Trainer, out: &Path) -> Result<(), TrainError> {
    t.save(&out.join("checkpoint"))?;
    let path = out.join("history.csv");
    write_atomic(&path, history_csv(&t.history).as_bytes())
        .map_err(|e| CheckpointError::new(&e.path, e.err.to_string()).into())
}

/// Trains `t` on `data` until `t.cfg.epochs`, in `out` (see the module). A non-finite loss
/// stops the run with [`TrainError::NonFinite`] (the checkpoint on disk is the last good
/// state), or with a configuration error when no checkpoint was written yet.
pub fn fit(
    t: &mut Trainer,
    data: &[Prepared],
    out: &Path,
    observer: &mut dyn EpochObserver,
) -> Result<FitSummary, TrainError> {
    let ckpt = out.join("checkpoint");
    let total = t.cfg.epochs;
    let start = Instant::now();
    let first = t.epoch;
    while t.epoch < total {
        let terms = t.epoch(data);
        if !terms_finite(&terms) {
            // The model in memory took steps inside the failed epoch; the checkpoint on disk
            // is the last good state.
            if ckpt.join("state.json").exists() {
                return Err(TrainError::NonFinite {
                    epoch: t.epoch,
                    terms,
                    dir: ckpt,
                });
            }
            return Err(TrainError::Config(format!(
                "the loss became non-finite at epoch {} ({terms:?}) before the first checkpoint; nothing was saved (lower the learning rate?)",
                t.epoch
            ).into()));
        }
        observer.epoch(t.epoch, &terms);
        if t.epoch.is_multiple_of(t.cfg.checkpoint_every.max(1)) || t.epoch == total {
            checkpoint(t, out)?;
        }
    }
    checkpoint(t, out)?;
    Ok(FitSummary {
        epochs: t.epoch - first,
        windows: (t.epoch - first) * t.cfg.batches_per_epoch * t.cfg.batch_size,
        seconds: start.elapsed().as_secs_f64(),
    })
}
