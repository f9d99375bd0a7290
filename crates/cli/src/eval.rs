//! `dyna-lflh eval`: run a planner on a suite and write `episodes.csv` and `summary.json`
//! (the flags, the suite and planner they name, and a progress bar, around
//! [`lflh_sim::runner`], which does the run).
//!
//! Finished episodes are appended to `DIR/episodes.partial.jsonl` as they complete, so an
//! interrupted run loses nothing and `--resume` carries on where it stopped. The final files
//! are written atomically at the end and the partial file is removed, so a directory with a
//! `summary.json` always holds a complete run.

use crate::config::{Config, RunFlags};
use crate::output::{summary_table, write_atomic};
use crate::planners::planner_factory;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::ProgressBar;
use lflh_sim::dynabarn::KeyframeLibrary;
use lflh_sim::episode::EpisodeObserver;
use lflh_sim::runner::{
    self, RunOutcome, RunPlan, RunProgress, RunStart, ShardRecord, episodes_csv,
};
use lflh_sim::{EpisodeRow, EpisodeSpec, Outcome, SimError, Suite, Summary};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Which suite to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SuiteArg {
    /// DynaBARN worlds (Gazebo files + keyframes).
    Dynabarn,
    /// The Roomba arena of the paper's physical test.
    Arena,
    /// Seeded random dynamic fields (training worlds, not a benchmark).
    Field,
    /// The validation suite: 60 DynaBARN-style generated worlds (config `[dynagen]`), on
    /// which every learned setting is chosen; not a test set.
    Dynagen,
    /// Static BARN: the 300 worlds of the BARN benchmark, the BARN Challenge task (config
    /// `[barn]`) and its official score; by default the organisers' test worlds 0, 6, …, 294
    /// × 10 trials. `--worlds DIR` reads BARN-format Gazebo worlds instead.
    Barn,
}

/// A switch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnOff {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

/// The ROS version of the episode logs of `--record`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordFormat {
    /// ROS 1: `ros1msg` schemas, ROS 1 messages.
    #[default]
    Ros1,
    /// ROS 2: `ros2msg` schemas, CDR messages (as rosbag2 writes; `ros2 bag` reads it).
    Ros2,
}

impl From<RecordFormat> for lflh_ros::record::LogFormat {
    fn from(f: RecordFormat) -> Self {
        match f {
            RecordFormat::Ros1 => lflh_ros::record::LogFormat::Ros1,
            RecordFormat::Ros2 => lflh_ros::record::LogFormat::Ros2,
        }
    }
}

/// A DynaBARN world set shipped with the program.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WorldSetArg {
    /// Set A, `DynaBARN_worlds_60`: the 60 worlds of the DynaBARN and Dyna-LfLH papers.
    A,
    /// Set B, `all_cylinder_worlds`: 60 denser worlds on the same obstacle plugins.
    B,
}

impl From<WorldSetArg> for lflh_sim::bundle::WorldSet {
    fn from(s: WorldSetArg) -> Self {
        match s {
            WorldSetArg::A => lflh_sim::bundle::WorldSet::A,
            WorldSetArg::B => lflh_sim::bundle::WorldSet::B,
        }
    }
}

/// Arguments of `dyna-lflh eval`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct EvalArgs {
    /// Suite to evaluate on.
    #[arg(long, value_enum, default_value = "dynabarn")]
    pub suite: SuiteArg,
    /// DynaBARN world set shipped with the program: `a` (the 60 worlds of the paper) or `b`
    /// (`all_cylinder_worlds`, denser) [default: a].
    #[arg(long, value_enum, value_name = "SET", conflicts_with = "worlds")]
    pub set: Option<WorldSetArg>,
    /// DynaBARN world file or directory of Gazebo `.world` files, instead of a shipped set
    /// (for `--suite barn`: BARN-format `world_N.world` files, scored on `path_N.npy` beside
    /// each or in `path_files/`, else on a reference path computed from the cylinders).
    #[arg(long, value_name = "DIR_OR_FILE")]
    pub worlds: Option<PathBuf>,
    /// Keyframe table of the obstacle plugins, for --worlds
    /// [default: obstacle_keyframes.csv beside the worlds directory, else the shipped table].
    #[arg(long, value_name = "FILE")]
    pub keyframes: Option<PathBuf>,
    /// Only these world indices, e.g. `0-19,45` (DynaBARN) or field numbers [default for
    /// the shipped BARN worlds: the organisers' test worlds 0, 6, …, 294; `0-299` for all].
    #[arg(long, value_name = "LIST")]
    pub world_ids: Option<String>,
    /// Planner: straight, dwa, log-mppi, mppi, or a trained one: dyna-lflh:DIR, lflh:DIR, bc:DIR.
    #[arg(long, default_value = "straight")]
    pub planner: String,
    /// Run only shard I of N (`I/N`, 0-based): every N-th episode starting at the I-th, for
    /// spreading a run over machines; combine the shards with `dyna-lflh merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Safety check and recovery of learned planners [default: planners.learned.recovery, on].
    #[arg(long, value_enum)]
    pub recovery: Option<OnOff>,
    /// Trials per world [default: 3 for dynabarn, 4 for dynagen, 10 for barn, 20 for arena,
    /// 1 for field].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Number of random fields (suite `field`).
    #[arg(long, default_value_t = 20)]
    pub fields: usize,
    /// Run seed: with the suite, world and trial it fixes everything random in an episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory [default: runs/eval/<suite>-<planner>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
    /// Continue an interrupted run in the same directory.
    #[arg(long)]
    pub resume: bool,
    /// Run at most this many episodes now and stop; the run stays resumable (for
    /// time-boxed jobs: repeat with --resume until it completes).
    #[arg(long, value_name = "N")]
    pub max_episodes: Option<usize>,
    /// Write one MCAP log per episode into DIR (scan, odometry, TF, commands, obstacles,
    /// global path; schemas with full definitions, which Foxglove opens as they are).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// The ROS version of the `--record` logs.
    #[arg(
        long,
        value_enum,
        value_name = "FORMAT",
        default_value_t = RecordFormat::Ros1,
        requires = "record"
    )]
    pub record_format: RecordFormat,
}

impl EvalArgs {
    /// The arguments that only name a suite (for commands that build one to look at it,
    /// not to evaluate a planner): `straight`, one trial, run seed 0, quiet; change fields on
    /// top as needed.
    pub fn for_suite(suite: SuiteArg, worlds: Option<PathBuf>, config: Option<PathBuf>) -> Self {
        EvalArgs {
            suite,
            set: None,
            worlds,
            keyframes: None,
            world_ids: None,
            planner: "straight".into(),
            shard: None,
            recovery: None,
            trials: None,
            fields: 20,
            seed: 0,
            out: None,
            jobs: None,
            run: RunFlags {
                config,
                quiet: true,
            },
            resume: false,
            max_episodes: None,
            record: None,
            record_format: RecordFormat::Ros1,
        }
    }
}

/// Most world ids one `--world-ids` may name, most `--fields`, most trials per world, most
/// worker threads: limits on the work one command may ask for.
pub const MAX_WORLD_IDS: i64 = 100_000;
/// Most random fields of `--suite field`.
pub const MAX_FIELDS: usize = 100_000;
/// Most trials per world.
pub const MAX_TRIALS: usize = 10_000;
/// Most worker threads of `--jobs`.
pub const MAX_JOBS: usize = 1024;

/// Refuses counts that cannot work or that ask for unbounded work, naming the flag.
pub(crate) fn check_limits(args: &EvalArgs) -> Result<()> {
    if args.suite == SuiteArg::Field && !(1..=MAX_FIELDS).contains(&args.fields) {
        bail!("--fields must be 1 … {MAX_FIELDS} (got {})", args.fields);
    }
    if let Some(t) = args.trials
        && !(1..=MAX_TRIALS).contains(&t)
    {
        bail!("--trials must be 1 … {MAX_TRIALS} (got {t})");
    }
    if let Some(j) = args.jobs
        && !(1..=MAX_JOBS).contains(&j)
    {
        bail!("--jobs must be 1 … {MAX_JOBS} (got {j})");
    }
    Ok(())
}

/// Trials per world when `--trials` is not given: the protocol of each suite's report.
pub fn default_trials(suite: SuiteArg) -> usize {
    match suite {
        SuiteArg::Dynabarn => 3,
        SuiteArg::Dynagen => 4,
        SuiteArg::Arena => 20,
        SuiteArg::Barn => 10,
        SuiteArg::Field => 1,
    }
}

pub(crate) fn parse_ids(list: &str) -> Result<BTreeSet<i64>> {
    let mut ids = BTreeSet::new();
    for part in list.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once('-') {
            let (a, b): (i64, i64) = (
                a.trim()
                    .parse()
                    .with_context(|| format!("bad world id `{a}` in --world-ids"))?,
                b.trim()
                    .parse()
                    .with_context(|| format!("bad world id `{b}` in --world-ids"))?,
            );
            if b < a {
                bail!("empty range `{part}` in --world-ids");
            }
            if b - a >= MAX_WORLD_IDS {
                bail!("range `{part}` in --world-ids names more than {MAX_WORLD_IDS} worlds");
            }
            ids.extend(a..=b);
        } else {
            ids.insert(
                part.parse()
                    .with_context(|| format!("bad world id `{part}` in --world-ids"))?,
            );
        }
    }
    Ok(ids)
}

/// The keyframe file beside a worlds path: `obstacle_keyframes.csv` in the directory that
/// holds the worlds directory (the layout of the DynaBARN distribution), if there is one.
fn keyframes_beside(worlds: &Path) -> Option<PathBuf> {
    let base = if worlds.is_dir() {
        worlds.parent()
    } else {
        worlds.parent().and_then(Path::parent)
    };
    base.map(|b| b.join("obstacle_keyframes.csv"))
        .filter(|p| p.is_file())
}

/// Builds the suite an `eval` invocation names.
pub fn build_suite(args: &EvalArgs, cfg: &Config) -> Result<Suite> {
    Ok(match args.suite {
        SuiteArg::Dynabarn => match &args.worlds {
            None => Suite::dynabarn_bundled(
                args.set.unwrap_or(WorldSetArg::A).into(),
                cfg.dynabarn.clone(),
                &cfg.global_planner,
            )?,
            Some(worlds) => {
                let lib = match args.keyframes.clone().or_else(|| keyframes_beside(worlds)) {
                    Some(k) => KeyframeLibrary::load(&k)?,
                    None => lflh_sim::bundle::keyframes()?,
                };
                Suite::dynabarn_lib(worlds, &lib, cfg.dynabarn.clone(), &cfg.global_planner)?
            }
        },
        SuiteArg::Arena => Suite::arena(cfg.arena.clone(), &cfg.global_planner)?,
        SuiteArg::Field => {
            Suite::random_fields(cfg.field.clone(), args.fields, &cfg.global_planner)
        }
        SuiteArg::Dynagen => {
            cfg.dynagen.validate()?;
            Suite::dynagen(&cfg.dynagen, cfg.dynabarn.clone(), &cfg.global_planner)?
        }
        SuiteArg::Barn => {
            let worlds = match &args.worlds {
                None => lflh_sim::barn::bundled()?,
                Some(dir) => lflh_sim::barn::load_dir(dir, &cfg.barn)?,
            };
            Suite::barn(
                worlds,
                cfg.barn.clone(),
                &cfg.global_planner,
                cfg.sim.robot.width / 2.0,
            )?
        }
    })
}

/// The suite's world indices as `LO–HI` (or `none`).
pub fn index_range(suite: &Suite) -> String {
    let ids: Vec<i64> = (0..suite.world_count())
        .map(|w| suite.world_index(w))
        .collect();
    match (ids.iter().min(), ids.iter().max()) {
        (Some(lo), Some(hi)) => format!("{lo}–{hi}"),
        _ => "none".into(),
    }
}

/// The world indices an `eval` runs: `--world-ids`, or for the shipped BARN worlds the
/// organisers' test worlds; `None`: every world of the suite.
pub fn selected_world_ids(args: &EvalArgs) -> Result<Option<BTreeSet<i64>>> {
    if let Some(list) = &args.world_ids {
        return Ok(Some(parse_ids(list)?));
    }
    Ok(
        (args.suite == SuiteArg::Barn && args.worlds.is_none()).then(|| {
            lflh_sim::barn::test_world_ids()
                .into_iter()
                .map(|i| i as i64)
                .collect()
        }),
    )
}

/// Runs `dyna-lflh eval`.
/// Returns the summary, or `None` when `--max-episodes` stopped the run before the end.
pub fn run(args: &EvalArgs) -> Result<Option<Summary>> {
    check_limits(args)?;
    let mut cfg = Config::from_arg(args.run.config.as_deref())?;
    if let Some(r) = args.recovery {
        cfg.planners.learned.recovery = r == OnOff::On;
    }
    let suite = build_suite(args, &cfg)?;
    let factory = planner_factory(&args.planner, &cfg)?;
    let trials = args.trials.unwrap_or(default_trials(args.suite));
    if trials == 0 {
        bail!("--trials must be at least 1");
    }
    let mut specs = suite.episodes(trials);
    if let Some(ids) = selected_world_ids(args)? {
        specs.retain(|s| ids.contains(&suite.world_index(s.world)));
        if specs.is_empty() {
            bail!(
                "--world-ids {} selects no world of the suite ({} worlds, indices {})",
                args.world_ids.as_deref().unwrap_or(""),
                suite.world_count(),
                index_range(&suite)
            );
        }
    }
    let shard = args.shard.as_deref().map(parse_shard).transpose()?;
    let planner_name = factory.name();
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/eval/{}-{}",
            suite.name,
            planner_name.replace([':', '/'], "_")
        ))
    });
    // Before the run's partial file exists: a recording directory that cannot be made must
    // not leave a partial run behind that blocks the next attempt.
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create recording directory {}", dir.display()))?;
    }
    let config_toml = cfg.to_toml();
    let plan = RunPlan {
        suite: &suite,
        specs,
        trials,
        factory: factory.as_ref(),
        sim: &cfg.sim,
        seed: args.seed,
        config_text: &config_toml,
        shard,
        resume: args.resume,
        max_episodes: args.max_episodes,
        jobs: args.jobs,
    };
    let bar = crate::output::progress_bar(
        args.run.quiet,
        0,
        "{spinner} [{elapsed_precise}] [{bar:36}] {pos}/{len} episodes · {msg} · eta {eta}",
    );
    /// The progress bar with the running success rate, and the run's first line.
    struct Progress<'b> {
        bar: &'b ProgressBar,
        line: String,
        trials: usize,
        seed: u64,
        successes: AtomicUsize,
        finished: AtomicUsize,
    }
    impl RunProgress for Progress<'_> {
        fn started(&self, s: RunStart) {
            eprintln!(
                "{} · {} worlds × {} trials = {} episodes · seed {}{}",
                self.line,
                s.worlds,
                self.trials,
                s.episodes,
                self.seed,
                if s.done == 0 {
                    String::new()
                } else {
                    format!(" · resuming with {} done", s.done)
                }
            );
            self.bar.set_length(s.episodes as u64);
            self.bar.set_position(s.done as u64);
            self.finished.store(s.done, Ordering::Relaxed);
            self.successes.store(s.done_successes, Ordering::Relaxed);
        }
        fn notice(&self, message: &str) {
            if self.bar.is_hidden() {
                eprintln!("{message}");
            } else {
                self.bar.println(message);
            }
        }
        fn episode(&self, row: &EpisodeRow) {
            if row.outcome == Outcome::Success {
                self.successes.fetch_add(1, Ordering::Relaxed);
            }
            let n = self.finished.fetch_add(1, Ordering::Relaxed) + 1;
            self.bar.set_message(format!(
                "success {:.2}",
                self.successes.load(Ordering::Relaxed) as f64 / n as f64
            ));
            self.bar.inc(1);
        }
    }
    let progress = Progress {
        bar: &bar,
        line: format!("eval: suite {} · planner {}", suite.name, planner_name),
        trials,
        seed: args.seed,
        successes: AtomicUsize::new(0),
        finished: AtomicUsize::new(0),
    };
    let observe = |spec: EpisodeSpec| -> Result<Option<Box<dyn EpisodeObserver + Send>>, SimError> {
        let Some(dir) = &args.record else {
            return Ok(None);
        };
        let name = format!(
            "{}_{}_t{}.mcap",
            suite.name,
            suite.world_name(spec.world),
            spec.trial
        );
        let r = lflh_ros::record::McapRecorder::create_with(
            &dir.join(name),
            &cfg.sim,
            args.record_format.into(),
        )
        .map_err(|e| SimError::Observer(e.to_string()))?;
        Ok(Some(Box::new(r)))
    };
    let outcome = runner::run(&plan, &out, &observe, &progress);
    bar.finish_and_clear();
    let report = match outcome? {
        RunOutcome::Stopped { ran, done, total } => {
            eprintln!(
                "eval: stopped after {ran} episodes as asked; {done} of {total} are done; continue with --resume"
            );
            return Ok(None);
        }
        RunOutcome::Complete(r) => r,
    };
    println!("{}", summary_table(&report.summary));
    let sim_seconds: f64 = report.rows.iter().map(|r| r.time_s).sum();
    eprintln!(
        "{} episodes in {:.1} s wall ({:.0} simulated s per wall s); planner {:.3} ms per call; results in {}",
        report.ran,
        report.wall_seconds,
        sim_seconds / report.wall_seconds.max(1e-9),
        report.planner_ms_per_call,
        out.display()
    );
    Ok(Some(report.summary))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_id_lists() {
        assert_eq!(
            parse_ids("0-3, 7").unwrap().into_iter().collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 7]
        );
        assert!(parse_ids("5-2").is_err());
        assert!(parse_ids("x").is_err());
        // A range that would allocate without bound is refused before it is expanded.
        let e = format!("{:#}", parse_ids("0-100000000000").unwrap_err());
        assert!(e.contains("100000"), "{e}");
    }

    #[test]
    fn counts_that_cannot_work_or_are_unbounded_are_refused_by_flag() {
        let base = EvalArgs::for_suite(SuiteArg::Field, None, None);
        check_limits(&base).unwrap();
        for (args, flag) in [
            (
                EvalArgs {
                    fields: 0,
                    ..base.clone()
                },
                "--fields",
            ),
            (
                EvalArgs {
                    fields: 100_000_000,
                    ..base.clone()
                },
                "--fields",
            ),
            (
                EvalArgs {
                    jobs: Some(0),
                    ..base.clone()
                },
                "--jobs",
            ),
            (
                EvalArgs {
                    jobs: Some(10_000),
                    ..base.clone()
                },
                "--jobs",
            ),
            (
                EvalArgs {
                    trials: Some(0),
                    ..base.clone()
                },
                "--trials",
            ),
        ] {
            let e = check_limits(&args).unwrap_err().to_string();
            assert!(e.contains(flag), "{e}");
        }
    }
}

/// Parses `I/N` with 0 ≤ I < N.
pub fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("--shard must be I/N with 0 ≤ I < N (got `{s}`)");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

/// Arguments of `dyna-lflh merge`.
#[derive(Debug, Clone, Args)]
pub struct MergeArgs {
    /// The shards' output directories (each with summary.json and episodes.jsonl).
    #[arg(required = true, value_name = "DIR")]
    pub shards: Vec<PathBuf>,
    /// Output directory of the merged run.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Checks that `dirs` (with their shard records) are every shard of one run, once, and that
/// their `rows` episodes are all of it. Directories written before shard records existed
/// cannot be checked: that is said, not passed over.
fn check_shards(dirs: &[PathBuf], records: &[Option<ShardRecord>], rows: usize) -> Result<()> {
    let known: Vec<(&PathBuf, &ShardRecord)> = dirs
        .iter()
        .zip(records)
        .filter_map(|(d, r)| r.as_ref().map(|r| (d, r)))
        .collect();
    if known.is_empty() {
        eprintln!(
            "merge: warning: no shard.json in the inputs (runs made before shards were recorded, or not made with --shard); cannot check that every shard is there"
        );
        return Ok(());
    }
    if known.len() != dirs.len() {
        let d = dirs
            .iter()
            .zip(records)
            .find(|(_, r)| r.is_none())
            .map(|(d, _)| d)
            .expect("one has no record");
        bail!(
            "{}: no shard.json, unlike the other inputs: not a shard of this run",
            d.display()
        );
    }
    let (d0, r0) = known[0];
    let mut seen = vec![false; r0.of];
    for (d, r) in &known {
        if r.run != r0.run || r.of != r0.of {
            bail!(
                "{}: shard {}/{} of another run than {} (shard {}/{})",
                d.display(),
                r.shard,
                r.of,
                d0.display(),
                r0.shard,
                r0.of
            );
        }
        if r.shard >= r.of || std::mem::replace(&mut seen[r.shard], true) {
            bail!("{}: shard {}/{} given twice", d.display(), r.shard, r.of);
        }
    }
    let missing: Vec<String> = seen
        .iter()
        .enumerate()
        .filter(|(_, s)| !**s)
        .map(|(i, _)| format!("{i}/{}", r0.of))
        .collect();
    if !missing.is_empty() {
        bail!(
            "shard(s) {} missing: {} of the run's {} episodes are here",
            missing.join(", "),
            rows,
            r0.run_episodes
        );
    }
    if rows != r0.run_episodes {
        bail!(
            "the shards hold {rows} episodes, the run has {}",
            r0.run_episodes
        );
    }
    Ok(())
}

/// Merges the shards of one evaluation into one result.
pub fn merge(a: &MergeArgs) -> Result<Summary> {
    let mut rows: Vec<EpisodeRow> = Vec::new();
    let mut head: Option<(String, String, u64, usize)> = None;
    let mut records: Vec<Option<ShardRecord>> = Vec::new();
    for d in &a.shards {
        let sp = d.join("summary.json");
        let text = std::fs::read_to_string(&sp)
            .with_context(|| format!("{}: not a finished shard (no summary.json)", d.display()))?;
        let s: Summary = serde_json::from_str(&text)
            .with_context(|| format!("{}: bad summary", sp.display()))?;
        let h = (s.suite.clone(), s.planner.clone(), s.seed, s.trials);
        match &head {
            None => head = Some(h),
            Some(h0) if *h0 != h => bail!(
                "{}: shard of another run ({} / {} / seed {} / {} trials, expected {} / {} / seed {} / {} trials)",
                d.display(),
                h.0,
                h.1,
                h.2,
                h.3,
                h0.0,
                h0.1,
                h0.2,
                h0.3
            ),
            _ => {}
        }
        let rp = d.join("shard.json");
        records.push(if rp.exists() {
            let t = std::fs::read_to_string(&rp)
                .with_context(|| format!("cannot read {}", rp.display()))?;
            Some(
                serde_json::from_str::<ShardRecord>(&t)
                    .with_context(|| format!("{}: bad shard record", rp.display()))?,
            )
        } else {
            None
        });
        rows.extend(lflh_sim::runner::read_rows(d)?);
    }
    let (suite, planner, seed, trials) = head.expect("at least one shard");
    check_shards(&a.shards, &records, rows.len())?;
    rows.sort_by(|x, y| {
        (x.world_index, &x.world, x.trial).cmp(&(y.world_index, &y.world, y.trial))
    });
    let before = rows.len();
    rows.dedup_by(|x, y| x.world == y.world && x.trial == y.trial);
    if rows.len() != before {
        bail!(
            "the shards overlap: {} episodes appear twice",
            before - rows.len()
        );
    }
    let summary = Summary::new(&suite, &planner, seed, trials, &rows);
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    write_atomic(&a.out.join("episodes.csv"), episodes_csv(&rows).as_bytes())?;
    let mut jsonl = String::new();
    for r in &rows {
        jsonl += &(serde_json::to_string(r)? + "\n");
    }
    write_atomic(&a.out.join("episodes.jsonl"), jsonl.as_bytes())?;
    write_atomic(
        &a.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    println!("{}", summary_table(&summary));
    eprintln!(
        "merged {} shards, {} episodes, into {}",
        a.shards.len(),
        rows.len(),
        a.out.display()
    );
    Ok(summary)
}
