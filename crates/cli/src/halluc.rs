//! `dyna-lflh hallucinate`: the learned hallucination of Dyna-LfLH.
//!
//! - `decode`: the decoder's JSON interface (documented in the README), to check it against any
//!   external solver;
//! - `train`: trains the encoder on a recording's plan windows, with atomic checkpoints,
//!   `--resume`, and a stop with a clear message when the loss stops being finite;
//! - `sample`: draws S obstacle sets per window with LfLH's rejection test and writes them
//!   as CSV, with the quality metrics beside it;
//! - `plot`: the paper's Figure 3 (x-y-time plots of the plan and the obstacles' swept
//!   cylinders) and the training curves.

use crate::config::{Config, RunFlags};
use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use lflh_core::plan::windows;
use lflh_learn::Device;
use lflh_learn::decode_file::solve_file;
use lflh_learn::decoder::Decoder;
use lflh_learn::halluc::broad::{Proposal, sample_proposed};
use lflh_learn::halluc::data::Prepared;
use lflh_learn::halluc::fit;
use lflh_learn::halluc::model::Kind;
use lflh_learn::halluc::sample::{
    ObstacleSet, Quality, SampleCounts, model_draws, quality, sample,
};
use lflh_learn::halluc::sets::{parse_sets_csv, sets_csv};
use lflh_learn::halluc::train::{HallucConfig, LossTerms, Trainer};
use lflh_learn::rundir::start_or_resume;
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `dyna-lflh hallucinate …`.
#[derive(Debug, Subcommand)]
pub enum HallucCommand {
    /// Solve decoder problems given as JSON (the decoder's JSON interface, see the README).
    Decode(DecodeArgs),
    /// Train a hallucination model on a recording's plan windows.
    ///
    /// Config section: [hallucinate].
    Train(TrainArgs),
    /// Draw obstacle sets from a trained model for every window of a recording.
    ///
    /// Config section: [sample].
    Sample(SampleArgs),
    /// Render Figure 3 (x-y-time hallucinations) and the training curves.
    Plot(crate::figures::PlotArgs),
    /// Diagnostics: speed, heading, closest approach and its time of the obstacles in
    /// sample files, next to the same figures for suites' obstacles (JSON and a histogram
    /// figure).
    Stats(StatsArgs),
}

/// Arguments of `hallucinate stats`.
#[derive(Debug, Clone, Args)]
pub struct StatsArgs {
    /// Obstacle-set files (`hallucinate sample` output); repeat for several.
    #[arg(long = "samples", value_name = "FILE")]
    pub samples: Vec<PathBuf>,
    /// The recording the sets belong to.
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub recording: PathBuf,
    /// Suites to compare with: `dynabarn` (set A), `dynabarn-b` (set B), `dynabarn=DIR` (any
    /// Gazebo worlds), `dynagen` (the validation suite), `arena`, `field`; repeat for several.
    #[arg(long = "suite", value_name = "SUITE")]
    pub suites: Vec<String>,
    /// Trials per suite world (phase offsets differ per trial).
    #[arg(long, default_value_t = 3)]
    pub trials: usize,
    /// Speed of the nominal robot that drives a suite's global path (m/s).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Only obstacles that come this close to the robot count (surface distance, m).
    #[arg(long, default_value_t = 1.0)]
    pub relevance: f64,
    /// Output directory (stats.json, stats.png, stats.svg).
    #[arg(long, value_name = "DIR", default_value = "runs/halluc/stats")]
    pub out: PathBuf,
    /// TOML config (suite settings).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Arguments of `hallucinate decode`.
#[derive(Debug, Clone, Args)]
pub struct DecodeArgs {
    /// Problems (JSON: optional "params", and "problems").
    #[arg(long, value_name = "FILE")]
    pub input: PathBuf,
    /// Where to write the solutions (JSON); `-` for standard output.
    #[arg(long, value_name = "FILE", default_value = "-")]
    pub output: PathBuf,
}

/// Obstacle kind on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum KindArg {
    /// Dyna-LfLH: moving circles of fixed radius.
    Dynamic,
    /// Static LfLH: ellipses that do not move (10 by default).
    Static,
}

/// Arguments of `hallucinate train`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct TrainArgs {
    /// The recording (canonical CSV, from `data generate` or `data import`).
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub recording: PathBuf,
    /// Moving circles (Dyna-LfLH) or static ellipses (the LfLH baseline).
    #[arg(long, value_enum, default_value = "dynamic")]
    pub kind: KindArg,
    /// Obstacles per set [default: hallucinate.obstacles, 1; 10 for --kind static].
    #[arg(long, value_name = "N")]
    pub obstacles: Option<usize>,
    /// Epochs of 10 batches [default: hallucinate.epochs].
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed of initialisation, batches and draws [default: hallucinate.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory (checkpoint/, history.csv, quality.json).
    #[arg(long, value_name = "DIR", default_value = "runs/halluc/dynamic-1")]
    pub out: PathBuf,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
}

/// Arguments of `hallucinate sample`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct SampleArgs {
    /// A training directory (its checkpoint/ is used) or a checkpoint directory.
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// The recording whose windows get obstacles.
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub recording: PathBuf,
    /// Accepted sets per window [default: sample.samples_per_window, 4].
    #[arg(long, value_name = "S")]
    pub samples: Option<usize>,
    /// Use every n-th window [default: sample.stride, 1].
    #[arg(long)]
    pub stride: Option<usize>,
    /// Seed of the draws [default: sample.seed].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Where obstacles come from: `model` (the model's draws, the paper's), `critical` (the
    /// model's critical point with a broadly drawn velocity), `broad` (no model: critical
    /// points near the straight line), `counterfactual` (obstacles that would hit a
    /// straight full-speed motion but miss the recorded one) or `detour` (the same for a
    /// goal of the set's own, turned from the straight line); all but `model` are
    /// decoder-checked [default: sample.proposal, counterfactual; the paper preset: model].
    #[arg(long, value_name = "P")]
    pub proposal: Option<lflh_learn::halluc::broad::Proposal>,
    /// Output CSV [default: <model>/samples.csv]; the metrics go beside it (.json).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
}

/// Runs `dyna-lflh hallucinate …`.
pub fn run(cmd: &HallucCommand) -> Result<()> {
    match cmd {
        HallucCommand::Decode(a) => decode(a),
        HallucCommand::Train(a) => train(a),
        HallucCommand::Sample(a) => sample_cmd(a),
        HallucCommand::Plot(a) => crate::figures::run(a),
        HallucCommand::Stats(a) => stats_cmd(a),
    }
}

// ---------------------------------------------------------------------------------------
// decode

fn decode(a: &DecodeArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.input)
        .with_context(|| format!("cannot read {}", a.input.display()))?;
    let solutions = solve_file(&text).map_err(|e| anyhow::anyhow!("{}: {e}", a.input.display()))?;
    let out = serde_json::to_string_pretty(&json!({ "solutions": solutions }))?;
    if a.output.as_os_str() == "-" {
        println!("{out}");
    } else {
        write_atomic(&a.output, out.as_bytes())?;
        let failed = solutions
            .iter()
            .filter(|s| s.get("error").is_some())
            .count();
        eprintln!(
            "wrote {} ({} solutions, {} failed)",
            a.output.display(),
            solutions.len(),
            failed
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// train

/// The prepared windows of a recording file.
pub fn prepared_windows(path: &Path, var_floor: f64) -> Result<Vec<Prepared>> {
    let rec = lflh_io::read_recording(path)?;
    let data: Vec<Prepared> = windows(&rec)
        .map(|w| Prepared::new(&w, var_floor))
        .collect();
    if data.is_empty() {
        bail!(
            "{}: the recording yields no complete plan window (each needs 121 samples, 2.4 s, without a gap)",
            path.display()
        );
    }
    Ok(data)
}

/// The device training runs on: burn's default (CPU `flex`, or what `BURN_DEVICE` names),
/// with autodiff.
fn train_device() -> Device {
    Device::default().autodiff()
}

fn train(a: &TrainArgs) -> Result<()> {
    let file_cfg = Config::from_arg(a.run.config.as_deref())?;
    let mut cfg: HallucConfig = file_cfg.hallucinate.clone();
    if a.kind == KindArg::Static {
        cfg.kind = Kind::Static;
        if a.obstacles.is_none() && a.run.config.is_none() {
            cfg.obstacles = HallucConfig::static_lflh().obstacles;
        }
    }
    if let Some(n) = a.obstacles {
        cfg.obstacles = n;
    }
    if let Some(e) = a.epochs {
        cfg.epochs = e;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    cfg.validate()?;
    let data = prepared_windows(&a.recording, cfg.loc_var_floor)?;
    let ckpt = a.out.join("checkpoint");
    let resuming = start_or_resume(
        &a.out,
        &ckpt,
        a.resume,
        &[("recording", &a.recording)],
        &mut |m| eprintln!("{m}"),
    )?;
    let mut t = fit::open(&cfg, &a.out, resuming, train_device())?;
    if resuming {
        eprintln!("resuming {} at epoch {}", ckpt.display(), t.epoch);
    }
    let total = t.cfg.epochs;
    let bar = crate::output::progress_bar(
        a.run.quiet,
        total as u64,
        "[{elapsed_precise}] [{bar:30}] {pos}/{len} epochs, eta {eta}  {msg}",
    );
    bar.set_position(t.epoch as u64);
    eprintln!(
        "training a {:?} model ({} obstacles) on {} windows of {}",
        t.cfg.kind,
        t.cfg.obstacles,
        data.len(),
        a.recording.display()
    );
    /// The progress bar with the main loss terms.
    struct Bar<'b>(&'b ProgressBar, Kind);
    impl fit::EpochObserver for Bar<'_> {
        fn epoch(&mut self, epoch: usize, terms: &LossTerms) {
            let dynamic = self.1 == Kind::Dynamic;
            self.0.set_position(epoch as u64);
            self.0.set_message(format!(
                "recon {:.2} loc {:.2} {} {:.2} coll {:.3}",
                terms.recon,
                terms.loc,
                if dynamic { "vel" } else { "size" },
                if dynamic { terms.vel } else { terms.size },
                terms.coll
            ));
        }
    }
    let kind = t.cfg.kind;
    let done = match fit::fit(&mut t, &data, &a.out, &mut Bar(&bar, kind)) {
        Ok(d) => d,
        Err(e) => {
            bar.abandon();
            return Err(e.into());
        }
    };
    bar.finish_and_clear();
    let (secs, trained) = (done.seconds, done.windows);
    if trained > 0 {
        eprintln!(
            "trained {} epochs in {:.1} s: {:.0} windows/s",
            done.epochs,
            secs,
            trained as f64 / secs
        );
    }
    // Quality on the recording's windows (every 4th, as LfLH's sampling), S = 4.
    let scfg = lflh_learn::halluc::sample::SampleConfig {
        stride: 4,
        ..file_cfg.sample.clone()
    };
    let infer = Device::default();
    let model = Trainer::load(&ckpt, infer.clone())?;
    let (sets, counts) = sample(
        &model.model,
        model.cfg.kind,
        model.cfg.radius,
        &data,
        &scfg,
        &infer,
        &mut |_| {},
    );
    let q = score(&model, &data, &sets, &counts);
    let report = json!({
        "recording": a.recording,
        "kind": model.cfg.kind,
        "obstacles": model.cfg.obstacles,
        "epochs": model.epoch,
        "windows": data.len(),
        "train_seconds_this_run": secs,
        "windows_per_second": if trained > 0 { trained as f64 / secs } else { f64::NAN },
        "sample": scfg,
        "counts": counts,
        "quality": q,
    });
    write_atomic(
        &a.out.join("quality.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// Scores a model's sets on their windows and prints the metrics.
fn score(
    model: &Trainer,
    data: &[Prepared],
    sets: &[ObstacleSet],
    counts: &SampleCounts,
) -> Quality {
    let q = quality(
        &Decoder::new(model.cfg.decoder.clone()),
        &model.cfg.recon,
        data,
        sets,
        counts,
        model.cfg.prior_time,
    );
    print!("{}", quality_table(&q, counts));
    q
}

/// The quality metrics as a table.
pub fn quality_table(q: &Quality, c: &SampleCounts) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "quality over {} windows, {} sets:", q.windows, q.sets);
    let _ = writeln!(
        s,
        "  reconstruction loss per window   {:>9.3} with the obstacles, {:>9.3} with none ({:.1} % explained)",
        q.recon_sampled,
        q.recon_none,
        100.0 * q.explained
    );
    let _ = writeln!(
        s,
        "  RMS position error of the re-plan {:>8.3} m with the obstacles, {:>7.3} m with none",
        q.pos_rms_sampled, q.pos_rms_none
    );
    let _ = writeln!(
        s,
        "  collision-free draws             {:>9.1} % ({} of {}; {} windows short of S)",
        100.0 * q.collision_free_fraction,
        c.draws - c.rejected,
        c.draws,
        c.windows_short
    );
    let _ = writeln!(
        s,
        "  spread within a window           {:>9.3} m, {:.3} m/s (all windows: {:.3} m)",
        q.spread_position, q.spread_velocity, q.spread_position_all
    );
    let _ = writeln!(
        s,
        "  mean obstacle speed              {:>9.3} m/s",
        q.mean_speed
    );
    s
}

// ---------------------------------------------------------------------------------------
// sample

/// Loads a model from a training directory or a checkpoint directory onto `device`.
pub fn load_model(dir: &Path, device: Device) -> Result<Trainer> {
    let ckpt = if dir.join("checkpoint").join("state.json").exists() {
        dir.join("checkpoint")
    } else {
        dir.to_path_buf()
    };
    if !ckpt.join("state.json").exists() {
        bail!(
            "{}: not a hallucination model (no checkpoint/state.json; train one with `dyna-lflh hallucinate train`)",
            dir.display()
        );
    }
    Ok(Trainer::load(&ckpt, device)?)
}

fn sample_cmd(a: &SampleArgs) -> Result<()> {
    let file_cfg = Config::from_arg(a.run.config.as_deref())?;
    let mut scfg = file_cfg.sample.clone();
    if let Some(s) = a.samples {
        scfg.samples_per_window = s;
    }
    if let Some(s) = a.stride {
        scfg.stride = s;
    }
    if let Some(s) = a.seed {
        scfg.seed = s;
    }
    if let Some(p) = a.proposal {
        scfg.proposal = p;
    }
    if scfg.samples_per_window == 0 || scfg.stride == 0 {
        bail!("--samples and --stride must be positive");
    }
    scfg.broad.validate()?;
    let device = Device::default();
    let model = load_model(&a.model, device.clone())?;
    let rec = lflh_io::read_recording(&a.recording)?;
    let times: Vec<f64> = rec.samples().iter().map(|s| s.t).collect();
    let data = prepared_windows(&a.recording, model.cfg.loc_var_floor)?;
    let n_windows = data.len().div_ceil(scfg.stride);
    let bar = crate::output::progress_bar(
        a.run.quiet,
        n_windows as u64,
        "[{elapsed_precise}] [{bar:30}] {pos}/{len} windows, eta {eta}",
    );
    if model.cfg.kind != Kind::Dynamic && scfg.proposal != Proposal::Model {
        // The broad proposals draw moving circles: a static (LfLH) model keeps its own draws.
        if a.proposal.is_some() {
            bail!(
                "--proposal {:?} is for dynamic models; {} is a static one (use --proposal model)",
                scfg.proposal,
                a.model.display()
            );
        }
        eprintln!(
            "note: {} is a static model; sampling its own draws (proposal model)",
            a.model.display()
        );
        scfg.proposal = Proposal::Model;
    }
    let start = Instant::now();
    let mut rejects = None;
    let (sets, counts) = match scfg.proposal {
        Proposal::Model => sample(
            &model.model,
            model.cfg.kind,
            model.cfg.radius,
            &data,
            &scfg,
            &device,
            &mut |n| bar.inc(n as u64),
        ),
        p => {
            let draws = if p == Proposal::Critical {
                let chosen: Vec<Prepared> = data.iter().step_by(scfg.stride).cloned().collect();
                model_draws(
                    &model.model,
                    model.cfg.kind,
                    model.cfg.radius,
                    &chosen,
                    scfg.samples_per_window,
                    scfg.seed,
                    &device,
                )
            } else {
                Default::default()
            };
            let decoder = Decoder::new(model.cfg.decoder.clone());
            let (sets, counts, r) = sample_proposed(
                p,
                &data,
                &scfg,
                &scfg.broad,
                &decoder,
                &|w, k| {
                    draws
                        .get(&w.index)
                        .map(|d| d[k % d.len()].clone())
                        .unwrap_or_default()
                },
                &|n| bar.inc(n as u64),
            );
            rejects = Some(r);
            (sets, counts)
        }
    };
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let out = a.out.clone().unwrap_or_else(|| a.model.join("samples.csv"));
    write_atomic(&out, sets_csv(&sets, &times).as_bytes())?;
    let q = score(&model, &data, &sets, &counts);
    let meta = json!({
        "model": a.model,
        "recording": a.recording,
        "kind": model.cfg.kind,
        "obstacles": model.cfg.obstacles,
        "sample": scfg,
        "counts": counts,
        "rejected_by": rejects,
        "quality": q,
        "seconds": secs,
    });
    write_atomic(
        &out.with_extension("json"),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )?;
    println!(
        "wrote {} ({} sets for {} windows in {:.1} s)",
        out.display(),
        counts.accepted,
        counts.windows,
        secs
    );
    Ok(())
}

fn stats_cmd(a: &StatsArgs) -> Result<()> {
    use crate::eval::{EvalArgs, SuiteArg, build_suite};
    use lflh_learn::halluc::stats::{EncounterStats, set_encounters, suite_encounters};
    if a.samples.is_empty() && a.suites.is_empty() {
        bail!("nothing to describe: give --samples FILE and/or --suite NAME");
    }
    if !(a.speed > 0.0 && a.relevance > 0.0) {
        bail!("--speed and --relevance must be positive");
    }
    let cfg = Config::from_arg(a.config.as_deref())?;
    let mut dists: Vec<(String, Vec<lflh_learn::halluc::stats::Encounter>)> = Vec::new();
    if !a.samples.is_empty() {
        let data = prepared_windows(&a.recording, 0.1)?;
        for f in &a.samples {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read {}", f.display()))?;
            let sets = parse_sets_csv(&text, f)?;
            let label = f
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            dists.push((label, set_encounters(&data, &sets, a.relevance)));
        }
    }
    for name in &a.suites {
        let (kind, worlds) = match name.split_once('=') {
            Some((k, w)) => (k, Some(PathBuf::from(w))),
            None => (name.as_str(), None),
        };
        let suite = match kind {
            "dynabarn" | "dynabarn-b" => SuiteArg::Dynabarn,
            "dynagen" => SuiteArg::Dynagen,
            "arena" => SuiteArg::Arena,
            "field" => SuiteArg::Field,
            _ => bail!(
                "--suite {name}: expected dynabarn (set A), dynabarn-b, dynabarn=DIR, dynagen, arena or field"
            ),
        };
        let args = EvalArgs {
            trials: Some(a.trials),
            fields: 60,
            set: (kind == "dynabarn-b").then_some(crate::eval::WorldSetArg::B),
            ..EvalArgs::for_suite(suite, worlds.clone(), a.config.clone())
        };
        let s = build_suite(&args, &cfg)?;
        let label = match &worlds {
            Some(w) => format!(
                "{kind} {}",
                w.file_name()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            ),
            None => kind.to_string(),
        };
        let e = suite_encounters(&s, a.trials, 0, a.speed, a.relevance)
            .map_err(|e| anyhow::anyhow!("suite {name}: {e}"))?;
        dists.push((label, e));
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut table = String::new();
    let _ = writeln!(
        table,
        "{:<28} {:>7}  {:>16}  {:>5} {:>6} {:>7} {:>5}  {:>17}  {:>15}",
        "obstacles",
        "count",
        "speed 5/50/95 %",
        "with",
        "across",
        "towards",
        "slow",
        "closest 5/50/95 %",
        "t closest 50 %"
    );
    let mut json_rows = serde_json::Map::new();
    for (label, e) in &dists {
        let st = EncounterStats::of(e);
        let _ = writeln!(
            table,
            "{:<28} {:>7}  {:>4.2}/{:>4.2}/{:>4.2} m/s  {:>5.2} {:>6.2} {:>7.2} {:>5.2}  {:>5.2}/{:>4.2}/{:>4.2} m  {:>13.2} s",
            label,
            st.count,
            st.speed_q[0],
            st.speed_q[2],
            st.speed_q[4],
            st.with_robot,
            st.across,
            st.towards,
            st.slow,
            st.closest_q[0],
            st.closest_q[2],
            st.closest_q[4],
            st.closest_time_q[2]
        );
        json_rows.insert(label.clone(), serde_json::to_value(&st)?);
    }
    print!("{table}");
    let meta = json!({
        "relevance_m": a.relevance,
        "nominal_speed_m_s": a.speed,
        "trials": a.trials,
        "distributions": json_rows,
    });
    write_atomic(
        &a.out.join("stats.json"),
        serde_json::to_string_pretty(&meta)?.as_bytes(),
    )?;
    write_atomic(&a.out.join("stats.txt"), table.as_bytes())?;
    let refs: Vec<crate::figures::Distribution> = dists
        .iter()
        .map(|(l, e)| (l.clone(), e.as_slice()))
        .collect();
    crate::figures::encounter_figure(&a.out.join("stats"), &refs)?;
    println!("wrote {}/stats.json, stats.png, stats.svg", a.out.display());
    Ok(())
}
