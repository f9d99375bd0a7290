//! `dyna-lflh planner train`: the learned planner's network trained on data points rendered
//! from a recording and its hallucinated obstacle sets.

use crate::config::{Config, RunFlags};
use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use lflh_learn::Device;
use lflh_learn::halluc::sets::parse_sets_csv;
use lflh_learn::planner::bc::{DemoDataset, Student, collect, demo_csv, parse_demo_csv};
use lflh_learn::planner::data::{ConcatSource, DatasetConfig, PlannerDataset, PointSource};
use lflh_learn::planner::deploy::{DeployConfig, LearnedFactory};
use lflh_learn::planner::fit;
use lflh_learn::planner::net::Method;
use lflh_learn::planner::select::Validator;
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer, SelectOn, checkpoint_dir};
use lflh_learn::rundir::start_or_resume;

/// Run seed of the closed-loop checkpoint selection on the validation suite (the validation
/// figures are reported with seed 100, other trials of the same worlds; the test reports use
/// seed 0 on DynaBARN and the arena).
pub const SELECT_SEED: u64 = 101;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `dyna-lflh planner …`.
#[derive(Debug, Subcommand)]
pub enum PlannerCommand {
    /// Train a planner network on scans rendered from hallucinated obstacles.
    ///
    /// Config section: [planner_train] (and, for the closed-loop selection, [dynagen] and
    /// [planners.learned]).
    Train(TrainArgs),
    /// Drive the privileged expert in random dynamic fields and record its demonstrations
    /// (for `planner train --method bc`).
    ///
    /// Config sections: [field], [planners.expert], [sim].
    ExpertData(ExpertDataArgs),
    /// Export a trained network as ONNX (inputs: raw ranges and goal; output: v, ω) and its
    /// weights as safetensors.
    Export(ExportArgs),
    /// Ask a trained network what it commands in canonical situations (open space, a still
    /// obstacle ahead, crossing and head-on obstacles): a blind network answers all alike.
    Probe(ProbeArgs),
    /// Score a trained risk head's predictions against the true collision labels of the
    /// states it visits while it drives a suite as deployed (privileged; a diagnostic).
    Audit(AuditArgs),
}

/// Arguments of `planner audit`.
#[derive(Debug, Clone, Args)]
pub struct AuditArgs {
    /// A Dyna-LfLH risk head: a training directory (its best/ checkpoint) or a checkpoint
    /// directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Suite to drive (a validation suite: `dynagen`, `field`, or `arena` with a config).
    #[arg(long, value_enum, default_value = "dynagen")]
    pub suite: crate::eval::SuiteArg,
    /// Trials per world [default: as `eval`].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Number of random fields (suite `field`).
    #[arg(long, default_value_t = 20)]
    pub fields: usize,
    /// Run seed.
    #[arg(long, default_value_t = 100)]
    pub seed: u64,
    /// Safety check and recovery [default: off].
    #[arg(long, value_enum, default_value = "off")]
    pub recovery: crate::eval::OnOff,
    /// TOML config (the suite's sections, `[planners.learned]`; `[planners.risk_oracle]`
    /// radius overrides the training's robot disc of the labels).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Robot disc of the true labels (m) [default: the training's `dataset.risk_radius`].
    #[arg(long)]
    pub radius: Option<f64>,
    /// Also score the held-out validation data points of the training (the recording and
    /// obstacle sets it was trained on), for the same figures on the training distribution.
    #[arg(long, value_name = "FILE", requires = "samples")]
    pub recording: Option<PathBuf>,
    /// The obstacle sets of the training (with --recording).
    #[arg(long, value_name = "FILE", requires = "recording")]
    pub samples: Option<PathBuf>,
    /// Score the held-out states of a DAgger file instead (`planner expert-data --student`,
    /// the part `planner train --dagger` validates on), with their true risk labels.
    #[arg(long, value_name = "FILE", conflicts_with = "recording")]
    pub dagger: Option<PathBuf>,
    /// Also write the figures as JSON here.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Arguments of `planner probe`.
#[derive(Debug, Clone, Args)]
pub struct ProbeArgs {
    /// A training directory (its best/ checkpoint) or a checkpoint directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Speed of the robot while the history was taken (m/s).
    #[arg(long, default_value_t = 0.8)]
    pub speed: f64,
    /// Config file (`[planners.learned] risk_weight` for a risk head) or a preset name.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Arguments of `planner expert-data`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct ExpertDataArgs {
    /// Simulated hours of driving.
    #[arg(long, default_value_t = 8.7)]
    pub hours: f64,
    /// Seed of the fields.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output CSV (one demonstration point per row).
    #[arg(long, value_name = "FILE", default_value = "runs/bc/demos.csv")]
    pub out: PathBuf,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
    /// DAgger: a trained planner (training or checkpoint directory; a BC network, or any
    /// learned one whose states a risk head is to learn from with `planner train --dagger`)
    /// drives, with the safety layer off, while the expert labels every point with its own
    /// command.
    #[arg(long, value_name = "DIR")]
    pub student: Option<PathBuf>,
    /// With --student: share of control steps at which the expert's command is applied.
    #[arg(long, default_value_t = 0.0)]
    pub beta: f64,
    /// Keep the fields' Roomba discs ([field] roombas; demonstrations are otherwise driven
    /// without them). The file records it, so training rebuilds the same fields.
    #[arg(long)]
    pub roombas: bool,
}

/// Arguments of `planner export`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct ExportArgs {
    /// A training directory (its best/ checkpoint) or a checkpoint directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Output ONNX file [default: <model>/planner.onnx]; the weights go beside it
    /// (.safetensors).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// The method on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodArg {
    /// Dyna-LfLH: two-layer ReLU RNN over a scan history.
    DynaLflh,
    /// LfLH: MLP on one scan.
    Lflh,
    /// Behaviour cloning: the Dyna-LfLH network on the privileged expert's demonstrations
    /// (`planner expert-data`).
    Bc,
}

/// Checkpoint selection on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SelectArg {
    /// The epoch with the lowest validation loss.
    Loss,
    /// The epoch with the highest success on the generated validation suite.
    Dynagen,
}

/// Arguments of `planner train`.
#[derive(Debug, Clone, Args, serde::Serialize)]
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
    /// Demonstrations for --method bc (CSV from `planner expert-data`).
    #[arg(long, value_name = "FILE", default_value = "runs/bc/demos.csv")]
    pub demos: PathBuf,
    /// States a learned planner drove into in random fields (`planner expert-data
    /// --student`), learnt beside the hallucinated data with their true risk labels
    /// (DAgger for the risk head; privileged, simulated worlds: not the paper's pipeline).
    #[arg(long, value_name = "FILE")]
    pub dagger: Option<PathBuf>,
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
    /// What picks best/: `loss` (lowest validation loss) or `dynagen` (highest closed-loop
    /// success on the generated validation suite) [default: planner_train.select_on].
    #[arg(long, value_enum, value_name = "HOW")]
    pub select_on: Option<SelectArg>,
    /// Continue the run in --out.
    #[arg(long)]
    pub resume: bool,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
}

/// Runs `dyna-lflh planner …`.
pub fn run(cmd: &PlannerCommand) -> Result<()> {
    match cmd {
        PlannerCommand::Train(a) => train(a),
        PlannerCommand::Export(a) => export(a),
        PlannerCommand::ExpertData(a) => expert_data(a),
        PlannerCommand::Probe(a) => probe(a),
        PlannerCommand::Audit(a) => audit(a),
    }
}

fn audit(a: &AuditArgs) -> Result<()> {
    use crate::eval::{EvalArgs, OnOff, build_suite, check_limits, default_trials};
    let mut cfg = Config::from_arg(a.config.as_deref())?;
    cfg.planners.learned.recovery = a.recovery == OnOff::On;
    let mut args = EvalArgs::for_suite(a.suite, None, a.config.clone());
    args.fields = a.fields;
    args.trials = a.trials;
    check_limits(&args)?;
    let trainer = PlannerTrainer::load(&checkpoint_dir(&a.model)?, Device::default())?;
    let mut labels = cfg.planners.risk_oracle.clone();
    labels.radius = a.radius.unwrap_or(trainer.cfg.dataset.risk_radius);
    // The labels the network learnt: its training's heading uncertainty too.
    labels.spread = trainer.cfg.dataset.risk_spread;
    let factory =
        LearnedFactory::from_trainer(Method::DynaLflh, &a.model, &trainer, &cfg.planners.learned)?;
    let suite = build_suite(&args, &cfg)?;
    let trials = a.trials.unwrap_or(default_trials(a.suite));
    let specs = suite.episodes(trials);
    eprintln!(
        "auditing {} on {} episodes (labels: robot disc {:.3} m, spread {})",
        a.model.display(),
        specs.len(),
        labels.radius,
        labels.spread
    );
    let report =
        lflh_learn::planner::oracle::audit(&suite, &specs, factory, &labels, &cfg.sim, a.seed)?;
    let (rows, audit, in_view) = (&report.rows, &report.all, &report.in_view);
    let rates = lflh_sim::suite::Rates::of(rows);
    // The same figures on held-out data points, where asked: the training's own, or a
    // DAgger file's states.
    let held_out: Option<(Box<dyn PointSource>, &str)> = match (&a.recording, &a.samples, &a.dagger)
    {
        (_, _, Some(path)) => Some((
            Box::new(load_dagger(path, &cfg, trainer.cfg.dataset.clone())?),
            "held-out DAgger states",
        )),
        (Some(rec), Some(samples), None) => {
            let text = std::fs::read_to_string(samples)
                .with_context(|| format!("cannot read {}", samples.display()))?;
            let sets = parse_sets_csv(&text, samples)?;
            let (ds, _) = PlannerDataset::new(
                lflh_io::read_recording(rec)?,
                sets,
                trainer.cfg.dataset.clone(),
                cfg.sim.lidar.clone(),
            )
            .map_err(|e| anyhow::anyhow!("{}: {e}", samples.display()))?;
            Some((Box::new(ds), "held-out data points"))
        }
        _ => None,
    };
    let offline = match held_out {
        Some((ds, what)) => {
            let spec = trainer
                .net_spec()
                .risk
                .expect("audit checked it is a risk head");
            let (_, val_idx) = ds.split();
            eprintln!("scoring {} {what}", val_idx.len());
            Some(lflh_learn::planner::oracle::audit_points(
                &trainer.net.fast(),
                &spec,
                ds.as_ref(),
                &val_idx,
                cfg.planners.learned.risk_weight,
            )?)
        }
        None => None,
    };
    let (offline, offline_gap) = match offline {
        Some((a, g)) => (Some(a), Some(g)),
        None => (None, None),
    };
    let off_rows = offline.as_ref().map(|o| o.rows());
    println!(
        "{:<46} {:>11} {:>11}{}",
        "figure",
        "closed loop",
        "in view",
        if offline.is_some() {
            "  held-out data"
        } else {
            ""
        }
    );
    println!("{:<46} {:>11.3}", "success rate", rates.success_rate);
    let seen = in_view.rows();
    for (i, (name, v)) in audit.rows().into_iter().enumerate() {
        match &off_rows {
            Some(o) => println!("{name:<46} {v:>11.4} {:>11.4} {:>14.4}", seen[i].1, o[i].1),
            None => println!("{name:<46} {v:>11.4} {:>11.4}", seen[i].1),
        }
    }
    // Where the errors are: the closed-loop figures by robot speed and by obstacle distance.
    let classes = |edges: [f64; 2], unit: &str| {
        [
            format!("< {} {unit}", edges[0]),
            format!("{} … {} {unit}", edges[0], edges[1]),
            format!(">= {} {unit}", edges[1]),
        ]
    };
    use lflh_learn::planner::oracle::{GAP_EDGES, SPEED_EDGES};
    for (title, names, split) in [
        ("robot speed", classes(SPEED_EDGES, "m/s"), &report.by_speed),
        (
            "nearest obstacle's surface",
            classes(GAP_EDGES, "m"),
            &report.by_gap,
        ),
    ] {
        println!(
            "by {title:<27} {:>8} {:>10} {:>8} {:>8} {:>8}",
            "steps", "collision", "CE", "AUC", "recall"
        );
        for (name, c) in names.iter().zip(split) {
            let r = c.rows();
            println!(
                "  {name:<32} {:>8} {:>10.3} {:>8.3} {:>8.3} {:>8.3}",
                c.steps, r[1].1, r[2].1, r[4].1, r[5].1
            );
        }
    }
    if let Some(gaps) = &offline_gap {
        println!(
            "held-out points by nearest obstacle {:>8} {:>10} {:>8} {:>8} {:>8}",
            "points", "collision", "CE", "AUC", "recall"
        );
        for (name, c) in classes(GAP_EDGES, "m").iter().zip(gaps) {
            let r = c.rows();
            println!(
                "  {name:<32} {:>8} {:>10.3} {:>8.3} {:>8.3} {:>8.3}",
                c.steps, r[1].1, r[2].1, r[4].1, r[5].1
            );
        }
    }
    if let Some(out) = &a.out {
        let figures = |r: Vec<(&str, f64)>| {
            r.into_iter()
                .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
                .collect::<serde_json::Map<_, _>>()
        };
        let v = serde_json::json!({
            "model": a.model.display().to_string(),
            "episodes": rows.len(),
            "success_rate": rates.success_rate,
            "label_radius": labels.radius,
            "label_spread": labels.spread,
            "figures": figures(audit.rows()),
            "counts": audit,
            "in_view_figures": figures(in_view.rows()),
            "in_view_counts": in_view,
            "by_speed_figures": report.by_speed.iter().map(|c| figures(c.rows())).collect::<Vec<_>>(),
            "by_gap_figures": report.by_gap.iter().map(|c| figures(c.rows())).collect::<Vec<_>>(),
            "held_out_by_gap_figures": offline_gap.as_ref().map(|g| g.iter().map(|c| figures(c.rows())).collect::<Vec<_>>()),
            "held_out_figures": off_rows.map(figures),
            "held_out_counts": offline,
        });
        write_atomic(out, serde_json::to_string_pretty(&v)?.as_bytes())?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

fn probe(a: &ProbeArgs) -> Result<()> {
    use lflh_learn::planner::probe::{answer, probes};
    let dir = checkpoint_dir(&a.model)?;
    let t = PlannerTrainer::load(&dir, Device::default())?;
    let net = t.net.fast();
    let d = &t.cfg.dataset;
    let lidar = lflh_core::LidarSpec::default();
    let risk = t.net_spec().risk;
    let weight = Config::from_arg(a.config.as_deref())?
        .planners
        .learned
        .risk_weight;
    if let Some(r) = &risk {
        println!(
            "a risk head over {} × {} commands, {:.1} s ahead at {} level(s); risk weight {weight}",
            r.bins[0], r.bins[1], r.horizon, r.levels
        );
    }
    println!(
        "{} ({:?}, L = {}), robot driving at {:.2} m/s, goal straight ahead:",
        dir.display(),
        t.cfg.method,
        d.history,
        a.speed
    );
    println!("{:<40} {:>7} {:>9}", "situation", "v (m/s)", "ω (rad/s)");
    for p in probes() {
        let y = answer(
            &net,
            &p,
            d.history,
            d.scan_rate_hz,
            d.clip,
            a.speed,
            &lidar,
            risk.as_ref().map(|r| (r, weight)),
        );
        println!("{:<40} {:>7.3} {:>9.3}", p.name, y[0], y[1]);
    }
    Ok(())
}

/// The training settings: the file's `[planner_train]`, the method's rules and the flags.
fn train_config(a: &TrainArgs, file_cfg: &Config) -> Result<PlannerTrainConfig> {
    let mut cfg: PlannerTrainConfig = file_cfg.planner_train.clone();
    let note = cfg.set_method(match a.method {
        MethodArg::DynaLflh => Method::DynaLflh,
        MethodArg::Lflh => Method::Lflh,
        MethodArg::Bc => Method::Bc,
    });
    if let Some(note) = note
        && !a.run.quiet
    {
        eprintln!("note: {note}");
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
    if let Some(s) = a.select_on {
        cfg.select_on = match s {
            SelectArg::Loss => SelectOn::Loss,
            SelectArg::Dynagen => SelectOn::Dynagen,
        };
    }
    cfg.validate()?;
    if a.dagger.is_some() && cfg.method == Method::Bc {
        bail!(
            "--dagger adds risk-labelled states to a risk head's data; --method bc learns the expert's commands from --demos"
        );
    }
    Ok(cfg)
}

/// The method's data points: demonstrations for BC, else the recording with its
/// hallucinated obstacle sets.
fn training_data(
    a: &TrainArgs,
    cfg: &PlannerTrainConfig,
    file_cfg: &Config,
) -> Result<Box<dyn PointSource>> {
    if cfg.method == Method::Bc {
        let text = std::fs::read_to_string(&a.demos).with_context(|| {
            format!(
                "cannot read {} (record it with `dyna-lflh planner expert-data`)",
                a.demos.display()
            )
        })?;
        let points = parse_demo_csv(&text, &a.demos)?;
        let ds = DemoDataset::new(
            points,
            &file_cfg.field,
            &file_cfg.global_planner,
            cfg.dataset.clone(),
            &file_cfg.sim,
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.demos.display()))?;
        eprintln!("{} demonstration points of {}", ds.len(), a.demos.display());
        Ok(Box::new(ds))
    } else {
        let rec = lflh_io::read_recording(&a.recording)?;
        let text = std::fs::read_to_string(&a.samples)
            .with_context(|| format!("cannot read {}", a.samples.display()))?;
        let sets = parse_sets_csv(&text, &a.samples)?;
        let (ds, skipped) =
            PlannerDataset::new(rec, sets, cfg.dataset.clone(), file_cfg.sim.lidar.clone())
                .map_err(|e| anyhow::anyhow!("{}: {e}", a.samples.display()))?;
        eprintln!(
            "{} data points ({skipped} sets without enough history skipped)",
            ds.len()
        );
        Ok(Box::new(ds))
    }
}

/// The closed-loop checkpoint selection on the generated validation suite, when `best/` is
/// chosen by it.
fn selection_validator(cfg: &PlannerTrainConfig, file_cfg: &Config) -> Result<Option<Validator>> {
    if cfg.select_on == SelectOn::Loss {
        return Ok(None);
    }
    file_cfg.dynagen.validate()?;
    let suite = lflh_sim::suite::Suite::dynagen(
        &file_cfg.dynagen,
        file_cfg.dynabarn.clone(),
        &file_cfg.global_planner,
    )?;
    let deploy = DeployConfig {
        recovery: false,
        ..file_cfg.planners.learned.clone()
    };
    Ok(Some(Validator::new(
        suite,
        cfg.select_trials,
        SELECT_SEED,
        file_cfg.sim.clone(),
        deploy,
    )))
}

fn train(a: &TrainArgs) -> Result<()> {
    let file_cfg = Config::from_arg(a.run.config.as_deref())?;
    let cfg = train_config(a, &file_cfg)?;
    let data = training_data(a, &cfg, &file_cfg)?;
    let dagger: Option<DemoDataset> = match &a.dagger {
        None => None,
        Some(path) => {
            let ds = load_dagger(path, &file_cfg, cfg.dataset.clone())?;
            eprintln!("{} risk-labelled states of {}", ds.len(), path.display());
            Some(ds)
        }
    };
    let joined;
    let data: &dyn PointSource = match &dagger {
        None => data.as_ref(),
        Some(d) => {
            joined = ConcatSource::new(vec![data.as_ref(), d])?;
            &joined
        }
    };
    let (train_idx, val_idx) = data.split();
    eprintln!(
        "{} training and {} validation data points",
        train_idx.len(),
        val_idx.len()
    );
    let ckpt = a.out.join("checkpoint");
    let mut inputs: Vec<(&str, &Path)> = if cfg.method == Method::Bc {
        vec![("demonstrations", a.demos.as_path())]
    } else {
        vec![
            ("recording", a.recording.as_path()),
            ("samples", a.samples.as_path()),
        ]
    };
    if let Some(d) = &a.dagger {
        inputs.push(("dagger", d.as_path()));
    }
    let resuming = start_or_resume(&a.out, &ckpt, a.resume, &inputs, &mut |m| eprintln!("{m}"))?;
    let mut t = fit::open(
        &cfg,
        data.beams(),
        &a.out,
        resuming,
        Device::default().autodiff(),
    )?;
    if resuming {
        eprintln!("resuming {} at epoch {}", ckpt.display(), t.epoch);
    }
    let per_epoch = train_idx.len() as u64;
    let bar = crate::output::progress_bar(
        a.run.quiet,
        per_epoch * t.cfg.epochs as u64,
        "[{elapsed_precise}] [{bar:30}] {percent:>3}% eta {eta}  {msg}",
    );
    bar.set_position(per_epoch * t.epoch as u64);
    let validator = selection_validator(&t.cfg, &file_cfg)?;
    /// The progress bar and the per-epoch line.
    struct Bar<'b>(&'b ProgressBar);
    impl fit::TrainObserver for Bar<'_> {
        fn batch(&mut self, epoch: usize, points: usize, loss: f64) {
            self.0.inc(points as u64);
            self.0.set_message(format!("epoch {epoch} loss {loss:.4}"));
        }
        fn epoch(&mut self, r: &fit::EpochReport) {
            self.0.println(format!(
                "epoch {}: training loss {:.4}, validation loss {:.4}{}",
                r.loss.epoch,
                r.loss.train,
                r.loss.validation,
                if r.success.is_nan() {
                    String::new()
                } else {
                    format!(", validation success {:.3}", r.success)
                }
            ));
        }
    }
    let done = fit::fit(&mut t, data, validator.as_ref(), &a.out, &mut Bar(&bar));
    let done = match done {
        Ok(d) => d,
        Err(e) => {
            bar.abandon();
            return Err(e.into());
        }
    };
    bar.finish_and_clear();
    if done.points > 0 {
        eprintln!(
            "trained {} epochs in {:.1} s: {:.0} data points/s (rendering included)",
            done.epochs,
            done.seconds,
            done.points as f64 / done.seconds
        );
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

fn expert_data(a: &ExpertDataArgs) -> Result<()> {
    let cfg = Config::from_arg(a.run.config.as_deref())?;
    // 100 simulated hours are 3.4 M demonstration points (≈ 1.3 GB of CSV).
    if !(a.hours > 0.0 && a.hours <= 100.0) {
        bail!("--hours must be in (0, 100] (got {})", a.hours);
    }
    let bar = crate::output::progress_bar(
        a.run.quiet,
        1000,
        "[{elapsed_precise}] [{bar:30}] {percent:>3}% of the simulated hours, eta {eta}",
    );
    let student = match &a.student {
        Some(dir) => {
            let deploy = DeployConfig {
                recovery: false,
                ..cfg.planners.learned.clone()
            };
            Some(LearnedFactory::from_dir_any(dir, &deploy)?)
        }
        None => None,
    };
    let student = student.as_ref().map(|f| Student {
        factory: f,
        beta: a.beta,
    });
    let start = Instant::now();
    let (points, rep) = collect(
        a.hours * 3600.0,
        a.seed,
        &cfg.field,
        a.roombas,
        &cfg.global_planner,
        &cfg.planners.expert,
        &cfg.sim,
        cfg.planners.learned.goal_distance,
        student.as_ref(),
        &mut |f| bar.set_position((f * 1000.0) as u64),
    )?;
    bar.finish_and_clear();
    write_atomic(&a.out, demo_csv(&points).as_bytes())?;
    println!(
        "{}: {} episodes, {:.2} simulated hours in {:.0} s; success {:.3}, collision {:.3}; {} demonstration points",
        if student.is_some() {
            "student under the expert's labels"
        } else {
            "expert"
        },
        rep.episodes,
        rep.seconds / 3600.0,
        start.elapsed().as_secs_f64(),
        rep.successes as f64 / rep.episodes.max(1) as f64,
        rep.collisions as f64 / rep.episodes.max(1) as f64,
        points.len()
    );
    println!("wrote {}", a.out.display());
    Ok(())
}

fn export(a: &ExportArgs) -> Result<()> {
    let ckpt = checkpoint_dir(&a.model)?;
    let t = PlannerTrainer::load(&ckpt, Device::default())?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.model.join("planner.onnx"));
    let d = &t.cfg.dataset;
    let bytes = if d.risk() {
        lflh_learn::planner::onnx::export_risk(&t.net.fast(), d.history, t.beams, d.clip as f32)
    } else {
        lflh_learn::planner::onnx::export(&t.net.fast(), d.history, t.beams, d.clip as f32)
            .with_context(|| format!("cannot export {}", a.model.display()))?
    };
    write_atomic(&out, &bytes)?;
    let weights = std::fs::read(ckpt.join("model.safetensors"))
        .with_context(|| format!("cannot read {}", ckpt.join("model.safetensors").display()))?;
    let wout = out.with_extension("safetensors");
    write_atomic(&wout, &weights)?;
    let output = if d.risk() {
        format!(
            "risk_logits [N, {}] over the {} × {} command grid at {} look-ahead level(s), level-major (choose with the planner's risk_command)",
            d.risk_bins[0] * d.risk_bins[1] * d.risk_levels,
            d.risk_bins[0],
            d.risk_bins[1],
            d.risk_levels
        )
    } else {
        "cmd [N, 2]".to_string()
    };
    println!(
        "wrote {} ({:?}, L = {}, inputs scans [N, {}, {}] in metres and goal [N, {}]; output {output}) and {}",
        out.display(),
        t.cfg.method,
        d.history,
        d.history,
        t.beams,
        d.context(),
        wout.display()
    );
    Ok(())
}

/// A DAgger file (`planner expert-data --student`) as a risk head's data, labelled at
/// `dataset`'s risk settings in the fields of `cfg` (those it was collected in).
fn load_dagger(path: &Path, cfg: &Config, dataset: DatasetConfig) -> Result<DemoDataset> {
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "cannot read {} (collect it with `dyna-lflh planner expert-data --student DIR`)",
            path.display()
        )
    })?;
    let points = parse_demo_csv(&text, path)?;
    DemoDataset::with_risk_labels(points, &cfg.field, &cfg.global_planner, dataset, &cfg.sim)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
