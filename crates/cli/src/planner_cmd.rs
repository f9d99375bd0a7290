//! `dyna-lflh planner train`: the learned planner's network trained on data points rendered
//! from a recording and its hallucinated obstacle sets.

use crate::config::Config;
use crate::halluc::parse_sets_csv;
use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use lflh_learn::Device;
use lflh_learn::planner::data::PlannerDataset;
use lflh_learn::planner::deploy::{DeployConfig, LearnedFactory, NetSpec};
use lflh_learn::planner::net::Method;
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// `dyna-lflh planner …`.
#[derive(Debug, Subcommand)]
pub enum PlannerCommand {
    /// Train a planner network on scans rendered from hallucinated obstacles.
    Train(TrainArgs),
}

/// The method on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// Dyna-LfLH: two-layer ReLU RNN over a scan history.
    DynaLflh,
    /// LfLH: MLP on one scan.
    Lflh,
}

/// Arguments of `planner train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Network.
    #[arg(long, value_enum, default_value = "dyna-lflh")]
    pub method: MethodArg,
    /// Scans in the history (L; 1 for lflh) [default: planner_train.dataset.history, 5].
    #[arg(long, value_name = "L")]
    pub history: Option<usize>,
    /// The recording the obstacle sets belong to.
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub recording: PathBuf,
    /// Obstacle sets (CSV from `hallucinate sample`).
    #[arg(
        long,
        value_name = "FILE",
        default_value = "runs/halluc/dynamic-1/samples.csv"
    )]
    pub samples: PathBuf,
    /// Epochs [default: planner_train.epochs].
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed [default: planner_train.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (checkpoint/: the latest state, to resume; best/: the epoch with the
    /// lowest validation loss, what `eval` deploys; history.csv).
    #[arg(long, value_name = "DIR", default_value = "runs/planner/dyna-lflh-5")]
    pub out: PathBuf,
    /// Continue the run in --out.
    #[arg(long)]
    pub resume: bool,
    /// TOML config (section [planner_train]).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `dyna-lflh planner …`.
pub fn run(cmd: &PlannerCommand) -> Result<()> {
    match cmd {
        PlannerCommand::Train(a) => train(a),
    }
}

fn train(a: &TrainArgs) -> Result<()> {
    let file_cfg = Config::from_arg(a.config.as_deref())?;
    let mut cfg: PlannerTrainConfig = file_cfg.planner_train.clone();
    cfg.method = match a.method {
        MethodArg::DynaLflh => Method::DynaLflh,
        MethodArg::Lflh => Method::Lflh,
    };
    if cfg.method == Method::Lflh {
        cfg.dataset.history = 1;
    }
    if let Some(l) = a.history {
        if cfg.method == Method::Lflh && l != 1 {
            bail!("--method lflh sees one scan; --history must be 1");
        }
        cfg.dataset.history = l;
    }
    if let Some(e) = a.epochs {
        cfg.epochs = e;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    cfg.dataset.validate().map_err(anyhow::Error::msg)?;
    let rec = lflh_io::read_recording(&a.recording)?;
    let text = std::fs::read_to_string(&a.samples)
        .with_context(|| format!("cannot read {}", a.samples.display()))?;
    let sets = parse_sets_csv(&text, &a.samples)?;
    let (data, skipped) =
        PlannerDataset::new(rec, sets, cfg.dataset.clone(), file_cfg.sim.lidar.clone())
            .map_err(|e| anyhow::anyhow!("{}: {e}", a.samples.display()))?;
    let (train_idx, val_idx) = data.split();
    eprintln!(
        "{} data points ({} training, {} validation; {} sets without enough history skipped)",
        data.len(),
        train_idx.len(),
        val_idx.len(),
        skipped
    );
    let ckpt = a.out.join("checkpoint");
    let device = Device::default().autodiff();
    let mut t = if a.resume && ckpt.join("state.json").exists() {
        let mut t = PlannerTrainer::load(&ckpt, device)?;
        if t.cfg.method != cfg.method || t.cfg.dataset != cfg.dataset || t.cfg.seed != cfg.seed {
            bail!(
                "{}: the checkpoint was trained with other settings; train into another --out",
                ckpt.display()
            );
        }
        t.cfg.epochs = cfg.epochs;
        eprintln!("resuming {} at epoch {}", ckpt.display(), t.epoch);
        t
    } else {
        if ckpt.exists() {
            bail!(
                "{} already holds a checkpoint; pass --resume to continue it or choose another --out",
                a.out.display()
            );
        }
        PlannerTrainer::new(cfg.clone(), data.beams(), device)
    };
    let per_epoch = train_idx.len() as u64;
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(per_epoch * t.cfg.epochs as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "[{elapsed_precise}] [{bar:30}] {percent:>3}% eta {eta}  {msg}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(per_epoch * t.epoch as u64);
    let start = Instant::now();
    let first = t.epoch;
    while t.epoch < t.cfg.epochs {
        let e = t.epoch;
        let l = t.epoch(&data, &train_idx, &val_idx, &mut |k, loss| {
            bar.inc(k as u64);
            bar.set_message(format!("epoch {e} loss {loss:.4}"));
        });
        if !(l.train.is_finite()) {
            bar.abandon();
            bail!(
                "the training loss became non-finite in epoch {e}; the last good checkpoint in {} is kept",
                ckpt.display()
            );
        }
        bar.println(format!(
            "epoch {e}: training loss {:.4}, validation loss {:.4}",
            l.train, l.validation
        ));
        // The deployed network is the one with the lowest validation loss (early stopping:
        // mode-collapsed hallucinations make consecutive windows nearly alike, and the
        // network overfits after a few epochs).
        let best = t
            .history
            .iter()
            .map(|h| h.validation)
            .fold(f64::INFINITY, f64::min);
        if l.validation <= best || !a.out.join("best").join("state.json").exists() {
            t.save(&a.out.join("best"))?;
        }
        t.save(&ckpt)?;
        write_atomic(&a.out.join("history.csv"), history_csv(&t).as_bytes())?;
    }
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let done = (t.epoch - first) as f64 * train_idx.len() as f64;
    if done > 0.0 {
        eprintln!(
            "trained {} epochs in {secs:.1} s: {:.0} data points/s (rendering included)",
            t.epoch - first,
            done / secs
        );
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

fn history_csv(t: &PlannerTrainer) -> String {
    let mut s = String::from("epoch,train,validation\n");
    for h in &t.history {
        let _ = writeln!(s, "{},{:.6},{:.6}", h.epoch, h.train, h.validation);
    }
    s
}

/// A factory for a trained planner: `method:DIR` where DIR is a training directory (its
/// `best/` checkpoint is used) or a checkpoint directory.
pub fn learned_factory(method: &str, dir: &Path, cfg: &DeployConfig) -> Result<LearnedFactory> {
    let ckpt = if dir.join("best").join("state.json").exists() {
        dir.join("best")
    } else if dir.join("checkpoint").join("state.json").exists() {
        dir.join("checkpoint")
    } else {
        dir.to_path_buf()
    };
    if !ckpt.join("state.json").exists() {
        bail!(
            "{}: not a trained planner (no checkpoint/state.json; train one with `dyna-lflh planner train`)",
            dir.display()
        );
    }
    let t = PlannerTrainer::load(&ckpt, Device::default())?;
    let want = match method {
        "lflh" => Method::Lflh,
        _ => Method::DynaLflh,
    };
    if (want == Method::Lflh) != (t.cfg.method == Method::Lflh) {
        bail!(
            "{}: the checkpoint is a {:?} network, not {method}",
            dir.display(),
            t.cfg.method
        );
    }
    let d = &t.cfg.dataset;
    Ok(LearnedFactory {
        name: format!(
            "{method}:{}{}",
            dir.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            if cfg.recovery { "" } else { ":no-recovery" }
        ),
        net: Arc::new(t.net.fast()),
        spec: NetSpec {
            history: d.history,
            scan_rate_hz: d.scan_rate_hz,
            clip: d.clip,
            beams: t.beams,
        },
        cfg: cfg.clone(),
    })
}
