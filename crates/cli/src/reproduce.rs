//! `dyna-lflh reproduce` and `dyna-lflh demo`: the whole pipeline, stage by stage, with
//! stages cached by content, and the report with the paper's Figure 3, Figure 4 and Table II.
//!
//! The run is a list of typed stages ([`lflh_io::stages`]): each one's arguments (the same
//! structs the subcommands take), its input files and its outputs. A stage's key is a SHA-256
//! of the program's version (crate version and the code fingerprint of `build.rs`), its name,
//! its arguments in canonical JSON, the configuration text and the bytes of its inputs. A
//! stage whose key matches the one recorded after its last successful run is skipped;
//! otherwise its outputs are removed and it runs again. So an interrupted run resumes at the
//! first unfinished stage, a changed argument redoes that stage and what reads its outputs, a
//! changed configuration every stage (any of them may read any section), and a new build of
//! changed code everything.

use crate::config::{Config, RunFlags};
use crate::data::{DataCommand, GenerateArgs};
use crate::eval::{EvalArgs, OnOff, SuiteArg};
use crate::figures::PlotArgs;
use crate::halluc::{HallucCommand, KindArg, SampleArgs, TrainArgs as HallucTrainArgs};
use crate::output::write_atomic;
use crate::planner_cmd::{ExpertDataArgs, ExportArgs, MethodArg, PlannerCommand, TrainArgs};
use anyhow::{Context, Result, anyhow};
use clap::Args;
use lflh_core::stats::mean_sd;
use lflh_io::stages::{Pipeline, PipelineError, StageRecord};
use lflh_sim::Summary;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `dyna-lflh reproduce`.
#[derive(Debug, Args)]
pub struct ReproduceArgs {
    /// Output directory (every stage's results, and report.md).
    #[arg(long, value_name = "DIR", default_value = "runs/reproduce")]
    pub out: PathBuf,
    /// TOML config for every stage (see `dyna-lflh config show`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Seed of the recording, the trainings and the evaluations.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads of the evaluations [default: all cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Run only shard I of N of every evaluation (`I/N`); the training stages run in full on
    /// every shard (they are deterministic), so merge the shards' `eval/*` with `dyna-lflh merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Training seeds of every learned planner (seed, seed + 1, …); the report gives the mean
    /// ± sd over them.
    #[arg(long, default_value_t = 3)]
    pub train_seeds: usize,
    /// Leave out the paper-faithful Dyna-LfLH row (the `paper` preset's sampling and training).
    #[arg(long)]
    pub no_paper_row: bool,
}

/// Arguments of `dyna-lflh demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "runs/demo")]
    pub out: PathBuf,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training seeds of each planner (the report gives mean ± sd over them).
    #[arg(long, default_value_t = 1)]
    pub train_seeds: usize,
    /// Leave out the paper-faithful Dyna-LfLH row.
    #[arg(long)]
    pub no_paper_row: bool,
}

/// The stage list of one run, and the records of the stages once run.
type Stages<'a> = Pipeline<'a, anyhow::Error>;

/// The program's identity in every stage key: a new build of changed code reruns every stage.
pub fn program_version() -> String {
    format!(
        "dyna-lflh {} code {}",
        env!("CARGO_PKG_VERSION"),
        env!("DYNA_LFLH_CODE_FINGERPRINT")
    )
}

/// A pipeline error as an `anyhow` error: a stage's own error keeps its chain, with the
/// stage named on top.
fn stage_error(e: PipelineError<anyhow::Error>) -> anyhow::Error {
    match e {
        PipelineError::Stage { stage, err } => err.context(format!("stage {stage}")),
        other => anyhow!("{other}"),
    }
}

/// Appends a stage whose work `f` gets its parameters (their JSON is the stage's key; the list's
/// errors as `anyhow` errors).
fn add<'a, T: serde::Serialize + 'a>(
    run: &mut Stages<'a>,
    name: &str,
    params: T,
    inputs: &[PathBuf],
    outputs: &[PathBuf],
    f: impl FnOnce(T) -> Result<()> + 'a,
) -> Result<()> {
    run.add(name, params, inputs, outputs, f)
        .map_err(stage_error)
}

/// The size of a pipeline run.
struct Plan {
    minutes: f64,
    halluc_epochs: Option<usize>,
    figure_obstacles: Vec<usize>,
    static_lflh: bool,
    sample_stride: usize,
    histories: Vec<usize>,
    planner_epochs: Option<usize>,
    lflh: bool,
    bc_hours: Option<f64>,
    train_seeds: usize,
    paper_row: bool,
    baselines: Vec<&'static str>,
    world_ids: Option<String>,
    dynabarn_trials: usize,
    arena_trials: usize,
    /// Trials per BARN test world (0: no BARN evaluations).
    barn_trials: usize,
    /// Planners run only on BARN, beside every method of the study.
    barn_baselines: Vec<&'static str>,
}

fn eval_args(
    suite: SuiteArg,
    planner: String,
    out: PathBuf,
    recovery: Option<OnOff>,
    trials: usize,
    world_ids: Option<String>,
    r: &ReproduceArgs,
) -> EvalArgs {
    EvalArgs {
        suite,
        set: None,
        worlds: None,
        keyframes: None,
        world_ids: if suite == SuiteArg::Dynabarn {
            world_ids
        } else {
            None
        },
        planner,
        shard: r.shard.clone(),
        recovery,
        trials: Some(trials),
        fields: 20,
        seed: r.seed,
        out: Some(out),
        jobs: r.jobs,
        run: RunFlags {
            config: r.config.clone(),
            quiet: false,
        },
        resume: false,
        max_episodes: None,
        record: None,
        record_format: crate::eval::RecordFormat::Ros1,
    }
}

/// Builds the run's stage list, runs it and writes the report; returns the stage records.
/// The run's directory and recording, and the sizes of its stages: what the groups of
/// stages below are built from.
struct Ctx<'r> {
    r: &'r ReproduceArgs,
    plan: &'r Plan,
    out: PathBuf,
    rec: PathBuf,
}

impl Ctx<'_> {
    /// `halluc/<name>` under the run's directory (the models and their obstacle sets).
    fn halluc(&self, name: &str) -> PathBuf {
        self.out.join("halluc").join(name)
    }
}

/// The files whose bytes stand for a hallucination model's checkpoint.
fn ckpt(d: &Path) -> Vec<PathBuf> {
    vec![
        d.join("checkpoint/state.json"),
        d.join("checkpoint/model.bpk"),
    ]
}

/// The files whose bytes stand for a planner training's chosen network.
fn best(d: &Path) -> Vec<PathBuf> {
    vec![d.join("best/state.json"), d.join("best/model.bpk")]
}

/// The obstacle-set file drawn from model directory `d` (`…/dynamic-1` → `…/dynamic-1-samples.csv`).
fn samples(d: &Path) -> PathBuf {
    d.with_file_name(format!(
        "{}-samples.csv",
        d.file_name().unwrap().to_string_lossy()
    ))
}

/// The hallucination models the planners learn from, by directory.
struct Models {
    /// The dynamic model with one obstacle, which the learned planners' data come from.
    dyn1: PathBuf,
    /// The static model of LfLH (trained only when the plan asks for LfLH).
    stat: PathBuf,
}

/// A learned method of the report: its label, planner kind, one training directory per seed,
/// and the configuration its evaluations read instead of the run's (the paper row's preset).
type Learned = (String, String, Vec<PathBuf>, Option<PathBuf>);

/// A method's evaluations: its label and, per training seed, the DynaBARN and arena directories.
type Evals = Vec<(String, Vec<(PathBuf, PathBuf)>)>;

/// A method's BARN evaluations: its label and one directory per training seed.
pub type BarnEvals = Vec<(String, Vec<PathBuf>)>;

fn pipeline(r: &ReproduceArgs, plan: &Plan) -> Result<Vec<StageRecord>> {
    let cfg = Config::from_arg(r.config.as_deref())?;
    let out = r.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut run: Stages = Pipeline::new(&out, &program_version(), &cfg.to_toml());
    let rec = out.join("data/recording.csv");
    let g = GenerateArgs {
        minutes: plan.minutes,
        max_speed: None,
        seed: r.seed,
        out: rec.clone(),
        run: RunFlags {
            config: r.config.clone(),
            quiet: false,
        },
    };
    add(
        &mut run,
        "recording",
        g,
        &[],
        std::slice::from_ref(&rec),
        |g| crate::data::run(&DataCommand::Generate(g)),
    )?;
    let ctx = Ctx { r, plan, out, rec };
    let models = add_hallucination(&mut run, &ctx)?;
    let learned = add_planners(&mut run, &ctx, &models)?;
    let evals = add_evaluations(&mut run, &ctx, &learned)?;
    let barn = add_barn_evaluations(&mut run, &ctx, &learned)?;
    let records = run
        .run(|e| {
            if e.cached {
                eprintln!("[{}/{}] {}: cached", e.index, e.total, e.name);
            } else {
                eprintln!("[{}/{}] {}", e.index, e.total, e.name);
            }
        })
        .map_err(stage_error)?;
    report(&records, r, &cfg, &evals)?;
    if !barn.is_empty() {
        barn_report(r, &barn)?;
    }
    Ok(records)
}

/// The hallucination stages: the dynamic models of Figure 3, the static model, the obstacle
/// sets drawn from them, and Figure 3.
fn add_hallucination(run: &mut Stages<'_>, ctx: &Ctx<'_>) -> Result<Models> {
    let Ctx { r, plan, out, rec } = ctx;
    let mut models = Vec::new();
    for &n in &plan.figure_obstacles {
        let d = ctx.halluc(&format!("dynamic-{n}"));
        let a = HallucTrainArgs {
            recording: rec.clone(),
            kind: KindArg::Dynamic,
            obstacles: Some(n),
            epochs: plan.halluc_epochs,
            seed: Some(r.seed),
            out: d.clone(),
            resume: false,
            run: RunFlags {
                config: r.config.clone(),
                quiet: false,
            },
        };
        let dd = d.clone();
        // A diverging larger model is reported, not fatal: its last good checkpoint is used.
        add(
            run,
            &format!("halluc-dynamic-{n}"),
            a,
            std::slice::from_ref(rec),
            std::slice::from_ref(&d),
            move |a| match crate::halluc::run(&HallucCommand::Train(a)) {
                Err(e) if n > 1 && dd.join("checkpoint/state.json").exists() => {
                    eprintln!("warning: {e:#}");
                    Ok(())
                }
                x => x,
            },
        )?;
        models.push(d);
    }
    let dyn1 = ctx.halluc("dynamic-1");
    let stat = ctx.halluc("static-10");
    if plan.static_lflh {
        let a = HallucTrainArgs {
            recording: rec.clone(),
            kind: KindArg::Static,
            obstacles: None,
            epochs: plan.halluc_epochs,
            seed: Some(r.seed),
            out: stat.clone(),
            resume: false,
            run: RunFlags {
                config: r.config.clone(),
                quiet: false,
            },
        };
        add(
            run,
            "halluc-static",
            a,
            std::slice::from_ref(rec),
            std::slice::from_ref(&stat),
            |a| crate::halluc::run(&HallucCommand::Train(a)),
        )?;
    }
    let mut sample_sources = vec![dyn1.clone()];
    if plan.static_lflh {
        sample_sources.push(stat.clone());
    }
    for d in &sample_sources {
        let s = samples(d);
        let a = SampleArgs {
            model: d.clone(),
            recording: rec.clone(),
            samples: None,
            stride: Some(plan.sample_stride),
            seed: Some(r.seed),
            proposal: None,
            out: Some(s.clone()),
            run: RunFlags {
                config: r.config.clone(),
                quiet: false,
            },
        };
        let mut inputs = ckpt(d);
        inputs.push(rec.clone());
        add(
            run,
            &format!("sample-{}", d.file_name().unwrap().to_string_lossy()),
            a,
            &inputs,
            &[s.clone(), s.with_extension("json")],
            |a| crate::halluc::run(&HallucCommand::Sample(a)),
        )?;
    }
    let fig = out.join("report");
    let p = PlotArgs {
        models: models.clone(),
        recording: rec.clone(),
        window: None,
        seed: r.seed,
        out: fig.clone(),
    };
    let mut inputs: Vec<PathBuf> = models.iter().flat_map(|d| ckpt(d)).collect();
    inputs.push(rec.clone());
    {
        add(
            run,
            "figure3",
            p,
            &inputs,
            &[fig.join("figure3.png")],
            |p| crate::figures::run(&p),
        )?;
    }
    Ok(Models { dyn1, stat })
}

/// The planner trainings (every learned method, one per training seed; the paper row's
/// sampling), the behaviour-cloning demonstrations and the main method's ONNX export.
fn add_planners(run: &mut Stages<'_>, ctx: &Ctx<'_>, models: &Models) -> Result<Vec<Learned>> {
    let Ctx { r, plan, out, rec } = ctx;
    let (dyn1, stat) = (&models.dyn1, &models.stat);
    let pdir = |n: &str| out.join("planner").join(n);
    let mut learned: Vec<Learned> = Vec::new();
    let seeds: Vec<u64> = (0..plan.train_seeds.max(1) as u64)
        .map(|k| r.seed + k)
        .collect();
    let train = |run: &mut Stages,
                 name: &str,
                 method: MethodArg,
                 history: Option<usize>,
                 samples: PathBuf,
                 demos: PathBuf,
                 extra: Vec<PathBuf>,
                 config: Option<PathBuf>|
     -> Result<Vec<PathBuf>> {
        let mut dirs = Vec::new();
        for (k, &seed) in seeds.iter().enumerate() {
            // The first seed keeps the plain name (what `demo` prints and exports).
            let dname = if k == 0 {
                name.to_string()
            } else {
                format!("{name}-s{k}")
            };
            let d = pdir(&dname);
            let a = TrainArgs {
                method,
                history,
                recording: rec.clone(),
                samples: samples.clone(),
                demos: demos.clone(),
                dagger: None,
                epochs: plan.planner_epochs,
                seed: Some(seed),
                out: d.clone(),
                select_on: None,
                resume: false,
                run: RunFlags {
                    config: config.clone(),
                    quiet: false,
                },
            };
            add(
                run,
                &format!("planner-{dname}"),
                a,
                &extra,
                std::slice::from_ref(&d),
                |a| crate::planner_cmd::run(&PlannerCommand::Train(a)),
            )?;
            dirs.push(d);
        }
        Ok(dirs)
    };
    for &l in &plan.histories {
        let d = train(
            run,
            &format!("dyna-lflh-{l}"),
            MethodArg::DynaLflh,
            Some(l),
            samples(dyn1),
            PathBuf::new(),
            vec![rec.clone(), samples(dyn1)],
            r.config.clone(),
        )?;
        learned.push((format!("Dyna-LfLH (L = {l})"), "dyna-lflh".into(), d, None));
    }
    if plan.paper_row {
        // The paper-faithful pipeline beside the default one: the model's own draws and the
        // paper's training settings (the `paper` preset), from the same recording and model.
        let paper_cfg = out.join("config-paper.toml");
        write_atomic(&paper_cfg, b"preset = \"paper\"\n")?;
        let paper_cfg_eval = paper_cfg.clone();
        let s = ctx.halluc("dynamic-1-samples-paper.csv");
        let a = SampleArgs {
            model: dyn1.clone(),
            recording: rec.clone(),
            samples: None,
            stride: Some(plan.sample_stride),
            seed: Some(r.seed),
            proposal: None,
            out: Some(s.clone()),
            run: RunFlags {
                config: Some(paper_cfg.clone()),
                quiet: false,
            },
        };
        let mut inputs = ckpt(dyn1);
        inputs.push(rec.clone());
        // The preset file is an input: its text is what the stage's configuration is.
        inputs.push(paper_cfg.clone());
        add(
            run,
            "sample-dynamic-1-paper",
            a,
            &inputs,
            &[s.clone(), s.with_extension("json")],
            |a| crate::halluc::run(&HallucCommand::Sample(a)),
        )?;
        let d = train(
            run,
            "dyna-lflh-5-paper",
            MethodArg::DynaLflh,
            Some(5),
            s.clone(),
            PathBuf::new(),
            vec![rec.clone(), s.clone(), paper_cfg.clone()],
            Some(paper_cfg),
        )?;
        // Its evaluations deploy it as the paper does too (the preset's `planners.learned`).
        learned.push((
            "Dyna-LfLH (L = 5), paper preset".into(),
            "dyna-lflh".into(),
            d,
            Some(paper_cfg_eval),
        ));
    }
    if plan.lflh {
        let d = train(
            run,
            "lflh",
            MethodArg::Lflh,
            None,
            samples(stat),
            PathBuf::new(),
            vec![rec.clone(), samples(stat)],
            r.config.clone(),
        )?;
        learned.push(("LfLH".into(), "lflh".into(), d, None));
    }
    if let Some(hours) = plan.bc_hours {
        let demos = out.join("bc/demos.csv");
        let a = ExpertDataArgs {
            hours,
            seed: r.seed,
            out: demos.clone(),
            run: RunFlags {
                config: r.config.clone(),
                quiet: false,
            },
            student: None,
            beta: 0.0,
            roombas: false,
        };
        add(
            run,
            "expert-data",
            a,
            &[],
            std::slice::from_ref(&demos),
            |a| crate::planner_cmd::run(&PlannerCommand::ExpertData(a)),
        )?;
        let d = train(
            run,
            "bc-5",
            MethodArg::Bc,
            Some(5),
            PathBuf::new(),
            demos.clone(),
            vec![demos.clone()],
            r.config.clone(),
        )?;
        learned.push(("BC (L = 5)".into(), "bc".into(), d, None));
    }
    // The deployed checkpoint of the main method, exported.
    if let Some(d) = learned.first().and_then(|(_, _, d, _)| d.first()) {
        let onnx = d.join("planner.onnx");
        let a = ExportArgs {
            model: d.clone(),
            out: Some(onnx.clone()),
        };
        add(
            run,
            "export",
            a,
            &best(d),
            std::slice::from_ref(&onnx),
            |a| crate::planner_cmd::run(&PlannerCommand::Export(a)),
        )?;
    }
    Ok(learned)
}

/// Per method: its label, its evaluations' own configuration, and (planner spec, inputs) per
/// run (the configuration is one of the inputs).
type Entry = (String, Option<PathBuf>, Vec<(String, Vec<PathBuf>)>);

/// The evaluation entries of the learned methods (a run per training seed, reading its chosen
/// network) and of the baselines, given as (planner name, label).
fn method_entries(learned: &[Learned], baselines: &[(&str, &str)]) -> Vec<Entry> {
    let mut entries: Vec<Entry> = learned
        .iter()
        .map(|(label, kind, dirs, config)| {
            let runs = dirs
                .iter()
                .map(|d| {
                    let mut inputs = best(d);
                    inputs.extend(config.clone());
                    (format!("{kind}:{}", d.display()), inputs)
                })
                .collect();
            (label.clone(), config.clone(), runs)
        })
        .collect();
    for (b, label) in baselines {
        entries.push((label.to_string(), None, vec![(b.to_string(), Vec::new())]));
    }
    entries
}

/// A run's name in stage and directory names: a baseline's planner name, or `KIND-DIR` for a
/// learned planner `KIND:…/DIR`.
fn run_name(spec: &str) -> String {
    let short = spec.split(':').next().unwrap_or(spec);
    let tag = spec.rsplit(['/', ':']).next().unwrap_or(short);
    if spec.contains(':') {
        format!("{short}-{tag}")
    } else {
        short.to_string()
    }
}

/// Every method's evaluations on DynaBARN (recovery off for learned planners) and in the
/// arena (recovery on), per training seed, and the baselines'.
fn add_evaluations(run: &mut Stages<'_>, ctx: &Ctx<'_>, learned: &[Learned]) -> Result<Evals> {
    let Ctx { r, plan, out, .. } = ctx;
    let baselines: Vec<(&str, &str)> = plan
        .baselines
        .iter()
        .map(|&b| {
            let label = match b {
                "dwa" => "DWA",
                "log-mppi" => "Log-MPPI",
                "mppi" => "MPPI",
                other => other,
            };
            (b, label)
        })
        .collect();
    let entries = method_entries(learned, &baselines);
    let mut evals: Evals = Vec::new();
    for (label, config, runs) in &entries {
        let mut dirs = Vec::new();
        for (spec, inputs) in runs {
            let name = run_name(spec);
            let learned_planner = spec.contains(':');
            let with_config = |mut a: EvalArgs| {
                if config.is_some() {
                    a.run.config = config.clone();
                }
                a
            };
            let db = out.join("eval").join(format!("dynabarn-{name}"));
            let a = with_config(eval_args(
                SuiteArg::Dynabarn,
                spec.clone(),
                db.clone(),
                learned_planner.then_some(OnOff::Off),
                plan.dynabarn_trials,
                plan.world_ids.clone(),
                r,
            ));
            add(
                run,
                &format!("eval-dynabarn-{name}"),
                a,
                inputs,
                &[db.join("summary.json")],
                |a| crate::eval::run(&a).map(|_| ()),
            )?;
            let ar = out.join("eval").join(format!("arena-{name}"));
            let a = with_config(eval_args(
                SuiteArg::Arena,
                spec.clone(),
                ar.clone(),
                learned_planner.then_some(OnOff::On),
                plan.arena_trials,
                None,
                r,
            ));
            add(
                run,
                &format!("eval-arena-{name}"),
                a,
                inputs,
                &[ar.join("summary.json")],
                |a| crate::eval::run(&a).map(|_| ()),
            )?;
            dirs.push((db, ar));
        }
        evals.push((label.clone(), dirs));
    }
    Ok(evals)
}

/// Every method's evaluation on BARN's test worlds (learned planners with their safety
/// layer, as deployed), and the BARN-only baselines (`dwa-barn`, the organisers' DWA).
fn add_barn_evaluations(
    run: &mut Stages<'_>,
    ctx: &Ctx<'_>,
    learned: &[Learned],
) -> Result<BarnEvals> {
    let Ctx { r, plan, out, .. } = ctx;
    let mut evals = BarnEvals::new();
    if plan.barn_trials == 0 {
        return Ok(evals);
    }
    let baselines: Vec<(&str, &str)> = plan
        .baselines
        .iter()
        .chain(&plan.barn_baselines)
        .map(|&b| {
            let label = match b {
                "dwa" => "DWA (this project's settings)",
                "dwa-barn" => "DWA (the BARN organisers' settings)",
                "log-mppi" => "Log-MPPI",
                "straight" => "straight (avoids nothing)",
                "expert" => "expert (privileged: sees every cylinder)",
                other => other,
            };
            (b, label)
        })
        .collect();
    let entries = method_entries(learned, &baselines);
    for (label, config, runs) in entries {
        let mut dirs = Vec::new();
        for (spec, inputs) in runs {
            let name = run_name(&spec);
            let dir = out.join("eval").join(format!("barn-{name}"));
            let learned_planner = spec.contains(':');
            let mut a = eval_args(
                SuiteArg::Barn,
                spec,
                dir.clone(),
                learned_planner.then_some(OnOff::On),
                plan.barn_trials,
                None,
                r,
            );
            if config.is_some() {
                a.run.config = config.clone();
            }
            add(
                run,
                &format!("eval-barn-{name}"),
                a,
                &inputs,
                &[dir.join("summary.json")],
                |a| crate::eval::run(&a).map(|_| ()),
            )?;
            dirs.push(dir);
        }
        evals.push((label, dirs));
    }
    Ok(evals)
}

/// `report/barn.md`, its CSV and the figure, appended to `report.md` as its BARN section.
fn barn_report(r: &ReproduceArgs, evals: &BarnEvals) -> Result<()> {
    let table = write_barn_report(&r.out.join("report"), evals)?;
    let mut report = std::fs::read_to_string(r.out.join("report.md"))?;
    report.push_str(&format!(
        "\n## Static BARN\n\n{table}\nThe figure and the data: [report/barn.md](report/barn.md).\n"
    ));
    write_atomic(&r.out.join("report.md"), report.as_bytes())?;
    Ok(())
}

/// Writes `barn.md`, `barn.csv` and `barn_difficulty.{png,svg}` into `dir` for the BARN
/// evaluations `evals` (per method, one directory per training seed); returns the table.
pub fn write_barn_report(dir: &Path, evals: &BarnEvals) -> Result<String> {
    use lflh_sim::barn_report as br;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let methods = evals
        .iter()
        .map(|(label, dirs)| br::MethodRuns::load(label, dirs))
        .collect::<Result<Vec<_>, _>>()?;
    let worlds = lflh_sim::barn::bundled()?;
    write_atomic(&dir.join("barn.csv"), br::table_csv(&methods).as_bytes())?;
    write_atomic(
        &dir.join("barn_worlds.csv"),
        br::per_world_csv(&methods, &worlds).as_bytes(),
    )?;
    let curves = br::by_difficulty(&methods, &br::difficulty_by_index(&worlds), 5);
    crate::figures::barn_difficulty(dir, &curves)?;
    let table = br::table_markdown(&methods);
    write_atomic(&dir.join("barn.md"), br::page_markdown(&table).as_bytes())?;
    Ok(table)
}

/// Arguments of `dyna-lflh barn-report`.
#[derive(Debug, Args)]
pub struct BarnReportArgs {
    /// A method and its BARN evaluation directories (one per training seed), as
    /// `LABEL=DIR[,DIR…]` (the last `=` ends the label); repeat for every method, in the
    /// table's order.
    #[arg(long = "method", value_name = "LABEL=DIRS", required = true)]
    pub methods: Vec<String>,
    /// Output directory of barn.md, barn.csv, barn_worlds.csv and barn_difficulty.{png,svg}.
    #[arg(long, value_name = "DIR", default_value = "runs/barn-report")]
    pub out: PathBuf,
}

/// Parses one `--method LABEL=DIR[,DIR…]` of `barn-report`.
fn parse_method(s: &str) -> Result<(String, Vec<PathBuf>)> {
    // The last `=` ends the label: labels hold `=` (`L = 5`) more often than paths do.
    let (label, dirs) = s
        .rsplit_once('=')
        .ok_or_else(|| anyhow!("--method {s:?}: expected LABEL=DIR[,DIR…]"))?;
    let dirs: Vec<PathBuf> = dirs
        .split(',')
        .filter(|d| !d.is_empty())
        .map(PathBuf::from)
        .collect();
    if label.trim().is_empty() || dirs.is_empty() {
        return Err(anyhow!("--method {s:?}: expected LABEL=DIR[,DIR…]"));
    }
    Ok((label.trim().to_string(), dirs))
}

/// Runs `dyna-lflh barn-report`: the BARN table and figure of finished `eval --suite barn` runs.
pub fn barn_report_cmd(a: &BarnReportArgs) -> Result<()> {
    let evals: BarnEvals = a
        .methods
        .iter()
        .map(|m| parse_method(m))
        .collect::<Result<_>>()?;
    let table = write_barn_report(&a.out, &evals)?;
    println!("{table}");
    eprintln!("barn-report: {}", a.out.join("barn.md").display());
    Ok(())
}

/// Runs `dyna-lflh reproduce`.
pub fn reproduce(r: &ReproduceArgs) -> Result<()> {
    if let Some(s) = &r.shard {
        crate::eval::parse_shard(s)?;
    }
    let start = Instant::now();
    let plan = Plan {
        minutes: 10.0,
        halluc_epochs: None,
        figure_obstacles: vec![1, 2, 3, 4, 5],
        static_lflh: true,
        sample_stride: 1,
        histories: vec![1, 3, 5, 10],
        planner_epochs: None,
        lflh: true,
        bc_hours: Some(8.7),
        train_seeds: r.train_seeds,
        paper_row: !r.no_paper_row,
        baselines: vec!["dwa", "log-mppi"],
        world_ids: None,
        dynabarn_trials: 3,
        arena_trials: 20,
        barn_trials: 3,
        barn_baselines: vec!["dwa-barn", "straight", "expert"],
    };
    pipeline(r, &plan)?;
    eprintln!(
        "reproduce: done in {:.0} s; report in {}",
        start.elapsed().as_secs_f64(),
        r.out.join("report.md").display()
    );
    Ok(())
}

/// Runs `dyna-lflh demo`.
pub fn demo(d: &DemoArgs) -> Result<()> {
    let start = Instant::now();
    let r = ReproduceArgs {
        out: d.out.clone(),
        config: None,
        seed: d.seed,
        jobs: None,
        shard: None,
        train_seeds: d.train_seeds,
        no_paper_row: d.no_paper_row,
    };
    let plan = Plan {
        minutes: 10.0,
        halluc_epochs: None,
        figure_obstacles: vec![1],
        static_lflh: false,
        sample_stride: 2,
        histories: vec![5],
        planner_epochs: Some(4),
        lflh: false,
        bc_hours: None,
        train_seeds: d.train_seeds,
        paper_row: !d.no_paper_row,
        baselines: vec!["dwa"],
        world_ids: Some("0-59".into()),
        dynabarn_trials: 1,
        arena_trials: 10,
        barn_trials: 0,
        barn_baselines: Vec::new(),
    };
    pipeline(&r, &plan)?;
    let table = std::fs::read_to_string(d.out.join("report/comparison.txt")).unwrap_or_default();
    println!("{table}");
    println!(
        "demo: done in {:.0} s; report in {}, planner checkpoint in {}, ONNX in {}",
        start.elapsed().as_secs_f64(),
        d.out.join("report.md").display(),
        d.out.join("planner/dyna-lflh-5/best").display(),
        d.out.join("planner/dyna-lflh-5/planner.onnx").display()
    );
    Ok(())
}

fn read_summary(dir: &Path) -> Result<Summary> {
    Ok(lflh_sim::runner::read_summary(dir)?)
}

/// A success rate over seeds: the value for one, mean ± sd for several.
fn rate_cell(v: &[f64]) -> String {
    let (m, sd) = mean_sd(v);
    if v.len() > 1 {
        format!("{m:.3} ± {sd:.3}")
    } else {
        format!("{m:.3}")
    }
}

/// One report row: a method's DynaBARN and arena summaries, one per training seed.
struct Row {
    label: String,
    dynabarn: Vec<Summary>,
    arena: Vec<Summary>,
}

impl Row {
    /// Per seed, the success rate of a tier (`overall` included).
    fn rates(&self, tier: &str) -> Vec<f64> {
        self.dynabarn
            .iter()
            .filter_map(|s| {
                if tier == "overall" {
                    Some(s.overall.success_rate)
                } else {
                    s.tiers
                        .iter()
                        .find(|(k, _)| k.name() == tier)
                        .map(|(_, v)| v.success_rate)
                }
            })
            .collect()
    }
}

fn report(
    stages: &[StageRecord],
    r: &ReproduceArgs,
    cfg: &Config,
    evals: &[(String, Vec<(PathBuf, PathBuf)>)],
) -> Result<()> {
    let dir = r.out.join("report");
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    for (label, runs) in evals {
        let mut row = Row {
            label: label.clone(),
            dynabarn: Vec::new(),
            arena: Vec::new(),
        };
        for (db, ar) in runs {
            row.dynabarn.push(read_summary(db)?);
            row.arena.push(read_summary(ar)?);
        }
        rows.push(row);
    }
    // Figure 4 data and table.
    let tiers = ["easy", "medium", "hard"];
    let mut f4 = String::from("method,tier,seed,episodes,success_rate,ci_low,ci_high\n");
    let mut md4 = String::from(
        "| method | seeds | easy | medium | hard | overall |\n|---|---|---|---|---|---|\n",
    );
    for row in &rows {
        for (k, s) in row.dynabarn.iter().enumerate() {
            for t in tiers {
                if let Some((_, v)) = s.tiers.iter().find(|(x, _)| x.name() == t) {
                    let _ = writeln!(
                        f4,
                        "{},{t},{k},{},{:.4},{:.4},{:.4}",
                        csv_field(&row.label),
                        v.episodes,
                        v.success_rate,
                        v.success_ci95[0],
                        v.success_ci95[1]
                    );
                }
            }
            let o = &s.overall;
            let _ = writeln!(
                f4,
                "{},overall,{k},{},{:.4},{:.4},{:.4}",
                csv_field(&row.label),
                o.episodes,
                o.success_rate,
                o.success_ci95[0],
                o.success_ci95[1]
            );
        }
        let cells: Vec<String> = tiers.iter().map(|t| rate_cell(&row.rates(t))).collect();
        let overall = if row.dynabarn.len() == 1 {
            let o = &row.dynabarn[0].overall;
            format!(
                "{:.3} [{:.3}, {:.3}]",
                o.success_rate, o.success_ci95[0], o.success_ci95[1]
            )
        } else {
            rate_cell(&row.rates("overall"))
        };
        let _ = writeln!(
            md4,
            "| {} | {} | {} | {overall} |",
            row.label,
            row.dynabarn.len(),
            cells.join(" | ")
        );
    }
    write_atomic(&dir.join("figure4.csv"), f4.as_bytes())?;
    let mut t2 = String::from(
        "method,seed,episodes,success_rate,time_on_success_mean_s,time_on_success_sd_s\n",
    );
    let mut md2 = String::from(
        "| method | seeds | success rate | traversal time on success (s) |\n|---|---|---|---|\n",
    );
    for row in &rows {
        let fmt = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_default();
        for (k, a) in row.arena.iter().enumerate() {
            let o = &a.overall;
            let _ = writeln!(
                t2,
                "{},{k},{},{:.4},{},{}",
                csv_field(&row.label),
                o.episodes,
                o.success_rate,
                fmt(o.time_success_mean),
                fmt(o.time_success_sd)
            );
        }
        let rates: Vec<f64> = row.arena.iter().map(|a| a.overall.success_rate).collect();
        let times: Vec<f64> = row
            .arena
            .iter()
            .filter_map(|a| a.overall.time_success_mean)
            .collect();
        let time = match (row.arena.as_slice(), times.is_empty()) {
            (_, true) => "–".into(),
            ([one], false) => match (one.overall.time_success_mean, one.overall.time_success_sd) {
                (Some(m), Some(sd)) => format!("{m:.1} ± {sd:.1}"),
                (Some(m), None) => format!("{m:.1}"),
                _ => "–".into(),
            },
            _ => {
                let (m, sd) = mean_sd(&times);
                format!("{m:.1} ± {sd:.1} (over seeds)")
            }
        };
        let _ = writeln!(
            md2,
            "| {} | {} | {} | {time} |",
            row.label,
            row.arena.len(),
            rate_cell(&rates)
        );
    }
    write_atomic(&dir.join("table2.csv"), t2.as_bytes())?;
    figure4(&dir, &rows)?;
    let comparison = format!("DynaBARN (success rate):\n{md4}\nRoomba arena:\n{md2}");
    write_atomic(&dir.join("comparison.txt"), comparison.as_bytes())?;
    write_atomic(&dir.join("config.toml"), cfg.to_toml().as_bytes())?;
    // The commit and code fingerprint the program was built from (not the working
    // directory's checkout, which may be another or none).
    let commit = env!("DYNA_LFLH_COMMIT");
    let mut md = String::new();
    let _ = writeln!(md, "# Dyna-LfLH: reproduction report\n");
    let _ = writeln!(
        md,
        "Commit `{commit}`, seed {}, dyna-lflh {} (code fingerprint `{}`, part of every stage's key). Configuration: [config.toml](report/config.toml).\n",
        r.seed,
        env!("CARGO_PKG_VERSION"),
        env!("DYNA_LFLH_CODE_FINGERPRINT")
    );
    let _ = writeln!(
        md,
        "## Figure 3: hallucinated obstacles\n\n![Figure 3](report/figure3.png)\n\nRobot trajectory (blue) and the obstacles' swept cylinders in x-y-time ([SVG](report/figure3.svg)); training curves: [PNG](report/training_curves.png), [SVG](report/training_curves.svg).\n"
    );
    let _ = writeln!(
        md,
        "## Figure 4: DynaBARN success rate\n\n![Figure 4](report/figure4.png)\n\n{md4}\nData: [figure4.csv](report/figure4.csv), [SVG](report/figure4.svg). Learned planners without recovery. With several training seeds a cell is the mean ± sd over them (the bars: ± 1 sd); with one, the overall rate has its 95 % Wilson interval. No setting was chosen on DynaBARN or the arena: they are test sets only (settings are chosen on the generated `dynagen` validation suite).\n"
    );
    let _ = writeln!(
        md,
        "## Table II: Roomba arena\n\n{md2}\nData: [table2.csv](report/table2.csv). Learned planners with recovery.\n"
    );
    let _ = writeln!(md, "## Stages\n\n| stage | seconds | |\n|---|---|---|");
    for st in stages {
        let _ = writeln!(
            md,
            "| {} | {:.1} | {} |",
            st.name,
            st.seconds,
            if st.cached {
                "cached (time of the run that made it)"
            } else {
                ""
            }
        );
    }
    let ran: f64 = stages.iter().filter(|s| !s.cached).map(|s| s.seconds).sum();
    let all: f64 = stages.iter().map(|s| s.seconds).sum();
    let _ = writeln!(
        md,
        "| **all {} stages** | {all:.1} | {ran:.1} s run now, the rest cached |",
        stages.len()
    );
    write_atomic(&r.out.join("report.md"), md.as_bytes())?;
    Ok(())
}

fn figure4(dir: &Path, rows: &[Row]) -> Result<()> {
    let groups = ["easy", "medium", "hard", "overall"];
    let colours = [
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(214, 39, 40),
        RGBColor(31, 119, 180),
    ];
    // Per method: (label, per group (rate, interval)).
    type Bars = Vec<(String, Vec<Option<(f64, [f64; 2])>>)>;
    let data: Bars = rows
        .iter()
        .map(|row| {
            let v = groups
                .iter()
                .map(|g| {
                    if row.dynabarn.len() > 1 {
                        // Several seeds: mean ± 1 sd.
                        let rates = row.rates(g);
                        (!rates.is_empty()).then(|| {
                            let (m, sd) = mean_sd(&rates);
                            (m, [(m - sd).max(0.0), (m + sd).min(1.0)])
                        })
                    } else {
                        let s = row.dynabarn.first()?;
                        if *g == "overall" {
                            Some((s.overall.success_rate, s.overall.success_ci95))
                        } else {
                            s.tiers
                                .iter()
                                .find(|(k, _)| k.name() == *g)
                                .map(|(_, r)| (r.success_rate, r.success_ci95))
                        }
                    }
                })
                .collect();
            (row.label.clone(), v)
        })
        .collect();
    macro_rules! draw {
        ($root:expr) => {{
            let root = $root;
            root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
            let n = data.len().max(1);
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    "DynaBARN success rate (one seed: 95 % Wilson interval; several: ± 1 sd)",
                    ("sans-serif", 18),
                )
                .margin(15)
                .x_label_area_size(10)
                .y_label_area_size(50)
                .build_cartesian_2d(0f64..n as f64, 0f64..1.08)
                .map_err(|e| anyhow!("{e:?}"))?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(0)
                .y_desc("success rate")
                .draw()
                .map_err(|e| anyhow!("{e:?}"))?;
            // Method names above their groups (inside the plot: no axis labels to misplace).
            chart
                .draw_series(data.iter().enumerate().map(|(i, d)| {
                    Text::new(d.0.clone(), (i as f64 + 0.08, 1.03), ("sans-serif", 12))
                }))
                .map_err(|e| anyhow!("{e:?}"))?;
            for (gi, g) in groups.iter().enumerate() {
                let c = colours[gi];
                let bars: Vec<Rectangle<(f64, f64)>> = data
                    .iter()
                    .enumerate()
                    .filter_map(|(i, d)| d.1[gi].map(|(v, _)| (i, v)))
                    .map(|(i, v)| {
                        let x0 = i as f64 + 0.1 + gi as f64 * 0.2;
                        Rectangle::new([(x0, 0.0), (x0 + 0.18, v)], c.filled())
                    })
                    .collect();
                chart
                    .draw_series(bars)
                    .map_err(|e| anyhow!("{e:?}"))?
                    .label(*g)
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled())
                    });
                for (i, d) in data.iter().enumerate() {
                    if let Some((_, ci)) = d.1[gi] {
                        let x = i as f64 + 0.19 + gi as f64 * 0.2;
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                vec![(x, ci[0]), (x, ci[1])],
                                BLACK.stroke_width(1),
                            )))
                            .map_err(|e| anyhow!("{e:?}"))?;
                    }
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| anyhow!("{e:?}"))?;
            root.present().map_err(|e| anyhow!("{e:?}"))?;
        }};
    }
    crate::figures::register_fonts()?;
    let size = ((200 * data.len() as u32).max(640), 480);
    let tmp = dir.join("figure4.tmp.png");
    draw!(BitMapBackend::new(&tmp, size).into_drawing_area());
    std::fs::rename(&tmp, dir.join("figure4.png"))?;
    let mut svg = String::new();
    draw!(SVGBackend::with_string(&mut svg, size).into_drawing_area());
    write_atomic(&dir.join("figure4.svg"), svg.as_bytes())?;
    Ok(())
}

/// A CSV field as RFC 4180 writes it: quoted (with inner quotes doubled) when it holds a
/// comma, a quote or a line break, as the paper preset's label does.
fn csv_field(s: &str) -> std::borrow::Cow<'_, str> {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"")).into()
    } else {
        s.into()
    }
}

#[cfg(test)]
mod csv_tests {
    use super::csv_field;

    #[test]
    fn labels_with_commas_or_quotes_are_quoted() {
        assert_eq!(csv_field("DWA"), "DWA");
        assert_eq!(
            csv_field("Dyna-LfLH (L = 5), paper preset"),
            "\"Dyna-LfLH (L = 5), paper preset\""
        );
        assert_eq!(csv_field("a \"b\""), "\"a \"\"b\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
        // The project's CSV reader (the `csv` crate) reads each back as it was.
        let labels = [
            "DWA",
            "Dyna-LfLH (L = 5), paper preset",
            "a \"b\"",
            "two\nlines",
        ];
        let line: Vec<String> = labels.iter().map(|l| csv_field(l).into_owned()).collect();
        let text = format!("{},0.5\n", line.join(","));
        let row = lflh_core::table::rows(&text).next().unwrap().unwrap();
        assert_eq!(
            row.fields().collect::<Vec<_>>(),
            [&labels[..], &["0.5"]].concat()
        );
    }
}
