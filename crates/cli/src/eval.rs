//! `dyna-lflh eval`: run a planner on a suite and write `episodes.csv` and `summary.json`.
//!
//! Finished episodes are appended to `DIR/episodes.partial.jsonl` as they complete, so an
//! interrupted run loses nothing and `--resume` carries on where it stopped. The final files
//! are written atomically at the end and the partial file is removed, so a directory with a
//! `summary.json` always holds a complete run.

use crate::config::Config;
use crate::output::{episodes_csv, summary_table, write_atomic};
use crate::planners::planner_factory;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use lflh_core::rng::hash_str;
use lflh_sim::dynabarn::KeyframeLibrary;
use lflh_sim::episode::EpisodeObserver;
use lflh_sim::{EpisodeRow, EpisodeSpec, Outcome, Suite, Summary};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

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
    /// DynaBARN world file or directory of Gazebo `.world` files, instead of a shipped set.
    #[arg(long, value_name = "DIR_OR_FILE")]
    pub worlds: Option<PathBuf>,
    /// Keyframe table of the obstacle plugins, for --worlds
    /// [default: obstacle_keyframes.csv beside the worlds directory, else the shipped table].
    #[arg(long, value_name = "FILE")]
    pub keyframes: Option<PathBuf>,
    /// Only these world indices, e.g. `0-19,45` (DynaBARN) or field numbers.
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
    /// Trials per world [default: 3 for dynabarn, 4 for dynagen, 20 for arena, 1 for field].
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
    /// TOML config (keys it omits keep their defaults; see `dyna-lflh config show`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Continue an interrupted run in the same directory.
    #[arg(long)]
    pub resume: bool,
    /// Run at most this many episodes now and stop; the run stays resumable (for
    /// time-boxed jobs: repeat with --resume until it completes).
    #[arg(long, value_name = "N")]
    pub max_episodes: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Write one MCAP log per episode into DIR (scan, odometry, TF, commands, obstacles,
    /// global path; ROS 1 schemas that Foxglove opens as they are).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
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
            config,
            resume: false,
            max_episodes: None,
            quiet: true,
            record: None,
        }
    }
}

/// First line of `episodes.partial.jsonl`: what run the rows belong to.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct PartialHeader {
    fingerprint: String,
    suite: String,
    planner: String,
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
        SuiteArg::Field => 1,
    }
}

fn parse_ids(list: &str) -> Result<BTreeSet<i64>> {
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
        SuiteArg::Arena => {
            Suite::arena(cfg.arena.clone(), &cfg.global_planner).map_err(anyhow::Error::msg)?
        }
        SuiteArg::Field => {
            Suite::random_fields(cfg.field.clone(), args.fields, &cfg.global_planner)
        }
        SuiteArg::Dynagen => {
            cfg.dynagen.validate().map_err(anyhow::Error::msg)?;
            Suite::dynagen(&cfg.dynagen, cfg.dynabarn.clone(), &cfg.global_planner)?
        }
    })
}

/// Runs `dyna-lflh eval`.
/// Returns the summary, or `None` when `--max-episodes` stopped the run before the end.
pub fn run(args: &EvalArgs) -> Result<Option<Summary>> {
    check_limits(args)?;
    let mut cfg = Config::from_arg(args.config.as_deref())?;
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
    if let Some(list) = &args.world_ids {
        let ids = parse_ids(list)?;
        specs.retain(|s| ids.contains(&suite.world_index(s.world)));
        if specs.is_empty() {
            bail!("--world-ids {list} selects no world of the suite");
        }
    }
    // The whole run's identity (before sharding): `merge` checks that its shards are all of
    // one run, and all of it.
    // Everything that determines the rows of `specs` goes into a fingerprint, so --resume
    // can refuse to mix rows of different runs.
    let config_toml = cfg.to_toml();
    let fingerprint = |specs: &[EpisodeSpec]| {
        let mut fp = format!(
            "{}|{}|{}|{}|{}",
            suite.name,
            factory.name(),
            args.seed,
            trials,
            config_toml
        );
        for s in specs {
            fp.push_str(&format!("|{}:{}", suite.world_name(s.world), s.trial));
        }
        format!("{:016x}", hash_str(&fp))
    };
    let run_episodes = specs.len();
    let mut shard = None;
    if let Some(sh) = &args.shard {
        let (i, n) = parse_shard(sh)?;
        shard = Some(ShardRecord {
            shard: i,
            of: n,
            run: fingerprint(&specs),
            run_episodes,
        });
        specs = specs
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, s)| s)
            .collect();
        if specs.is_empty() {
            bail!("--shard {sh} selects no episode");
        }
    }
    let planner_name = factory.name();
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "runs/eval/{}-{}",
            suite.name,
            planner_name.replace([':', '/'], "_")
        ))
    });
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;

    let header = PartialHeader {
        fingerprint: fingerprint(&specs),
        suite: suite.name.clone(),
        planner: planner_name.clone(),
    };
    let partial_path = out.join("episodes.partial.jsonl");
    let mut done_rows: HashMap<(String, usize), EpisodeRow> = HashMap::new();
    if partial_path.exists() {
        if !args.resume {
            bail!(
                "{} holds an unfinished run; pass --resume to continue it, or delete the file to start over",
                partial_path.display()
            );
        }
        done_rows = read_partial(&partial_path, &header)?;
    }
    // Before the partial file exists: a recording directory that cannot be made must not
    // leave a partial run behind that blocks the next attempt.
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create recording directory {}", dir.display()))?;
    }
    // Rewrite the partial file with the valid rows only (a torn last line is dropped).
    {
        let mut text = serde_json::to_string(&header)? + "\n";
        for r in done_rows.values() {
            text += &(serde_json::to_string(r)? + "\n");
        }
        write_atomic(&partial_path, text.as_bytes())?;
    }
    let mut todo: Vec<EpisodeSpec> = specs
        .iter()
        .copied()
        .filter(|s| !done_rows.contains_key(&(suite.world_name(s.world), s.trial)))
        .collect();
    let stopping_early = args.max_episodes.is_some_and(|m| m < todo.len());
    if let Some(m) = args.max_episodes {
        todo.truncate(m);
    }

    let worlds_run: BTreeSet<usize> = specs.iter().map(|s| s.world).collect();
    eprintln!(
        "eval: suite {} · planner {} · {} worlds × {} trials = {} episodes · seed {}{}",
        suite.name,
        planner_name,
        worlds_run.len(),
        trials,
        specs.len(),
        args.seed,
        if done_rows.is_empty() {
            String::new()
        } else {
            format!(" · resuming with {} done", done_rows.len())
        }
    );

    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(specs.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] [{bar:36}] {pos}/{len} episodes · {msg} · eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_position(done_rows.len() as u64);
    let successes = AtomicUsize::new(
        done_rows
            .values()
            .filter(|r| r.outcome == Outcome::Success)
            .count(),
    );
    let finished = AtomicUsize::new(done_rows.len());
    let planner_seconds = Mutex::new((0.0f64, 0u64));
    let file = Mutex::new(
        std::fs::OpenOptions::new()
            .append(true)
            .open(&partial_path)
            .with_context(|| format!("cannot append to {}", partial_path.display()))?,
    );
    let write_error: Mutex<Option<String>> = Mutex::new(None);
    let started = Instant::now();
    let observe = |spec: EpisodeSpec| -> Result<Option<Box<dyn EpisodeObserver + Send>>, String> {
        let Some(dir) = &args.record else {
            return Ok(None);
        };
        let name = format!(
            "{}_{}_t{}.mcap",
            suite.name,
            suite.world_name(spec.world),
            spec.trial
        );
        let r = lflh_ros::record::McapRecorder::create(&dir.join(name), &cfg.sim)?;
        Ok(Some(Box::new(r)))
    };
    let run = || {
        suite.run_many_observed(
            &todo,
            factory.as_ref(),
            &cfg.sim,
            args.seed,
            &observe,
            &|row, res| {
                let line = serde_json::to_string(row).expect("row serialises") + "\n";
                {
                    let mut f = file.lock().expect("partial file lock");
                    if let Err(e) = f.write_all(line.as_bytes()).and_then(|_| f.flush()) {
                        *write_error.lock().expect("lock") =
                            Some(format!("cannot append to {}: {e}", partial_path.display()));
                    }
                }
                {
                    let mut p = planner_seconds.lock().expect("lock");
                    p.0 += res.planner_seconds;
                    p.1 += res.planner_calls as u64;
                }
                if row.outcome == Outcome::Success {
                    successes.fetch_add(1, Ordering::Relaxed);
                }
                let n = finished.fetch_add(1, Ordering::Relaxed) + 1;
                bar.set_message(format!(
                    "success {:.2}",
                    successes.load(Ordering::Relaxed) as f64 / n as f64
                ));
                bar.inc(1);
            },
        )
    };
    let new_rows = match args.jobs {
        Some(j) => rayon::ThreadPoolBuilder::new()
            .num_threads(j.max(1))
            .build()
            .context("cannot start worker threads")?
            .install(run),
        None => run(),
    }
    .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    if let Some(e) = write_error.into_inner().expect("lock") {
        bail!(e);
    }
    let wall = started.elapsed().as_secs_f64();
    if stopping_early {
        eprintln!(
            "eval: stopped after {} episodes as asked; {} of {} are done; continue with --resume",
            todo.len(),
            done_rows.len() + new_rows.len(),
            specs.len()
        );
        return Ok(None);
    }

    for r in new_rows {
        done_rows.insert((r.world.clone(), r.trial), r);
    }
    let rows: Vec<EpisodeRow> = specs
        .iter()
        .map(|s| {
            done_rows
                .remove(&(suite.world_name(s.world), s.trial))
                .expect("every episode has a row")
        })
        .collect();
    let summary = Summary::new(&suite.name, &planner_name, args.seed, trials, &rows);
    write_atomic(&out.join("episodes.csv"), episodes_csv(&rows).as_bytes())?;
    // The same rows, machine-readable, for `dyna-lflh merge`.
    let mut jsonl = String::new();
    for r in &rows {
        jsonl += &(serde_json::to_string(r)? + "\n");
    }
    write_atomic(&out.join("episodes.jsonl"), jsonl.as_bytes())?;
    write_atomic(&out.join("config.toml"), cfg.to_toml().as_bytes())?;
    let (ps, calls) = planner_seconds.into_inner().expect("lock");
    let timing = serde_json::json!({
        "wall_seconds": wall,
        "episodes_run": todo.len(),
        "planner_calls": calls,
        "planner_ms_per_call": if calls > 0 { 1e3 * ps / calls as f64 } else { 0.0 },
    });
    write_atomic(
        &out.join("timing.json"),
        serde_json::to_string_pretty(&timing)?.as_bytes(),
    )?;
    let shard_path = out.join("shard.json");
    match &shard {
        Some(r) => write_atomic(&shard_path, serde_json::to_string_pretty(r)?.as_bytes())?,
        // A whole run in a directory that once held a shard.
        None if shard_path.exists() => std::fs::remove_file(&shard_path)
            .with_context(|| format!("cannot remove {}", shard_path.display()))?,
        None => {}
    }
    // The summary goes last: its presence marks the run complete.
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    std::fs::remove_file(&partial_path)
        .with_context(|| format!("cannot remove {}", partial_path.display()))?;

    println!("{}", summary_table(&summary));
    let sim_seconds: f64 = rows.iter().map(|r| r.time_s).sum();
    eprintln!(
        "{} episodes in {wall:.1} s wall ({:.0} simulated s per wall s); planner {:.3} ms per call; results in {}",
        todo.len(),
        sim_seconds / wall.max(1e-9),
        if calls > 0 {
            1e3 * ps / calls as f64
        } else {
            0.0
        },
        out.display()
    );
    Ok(Some(summary))
}

/// Rows of an unfinished run, after checking that it is the same run. A torn last line (the
/// process died mid-write) is dropped; any other bad line is an error.
fn read_partial(
    path: &Path,
    header: &PartialHeader,
) -> Result<HashMap<(String, usize), EpisodeRow>> {
    let f = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let lines: Vec<String> = std::io::BufReader::new(f)
        .lines()
        .collect::<std::io::Result<_>>()?;
    let Some(first) = lines.first() else {
        return Ok(HashMap::new());
    };
    let h: PartialHeader = serde_json::from_str(first)
        .with_context(|| format!("{}: bad header line", path.display()))?;
    if h != *header {
        bail!(
            "{} belongs to a different run (suite {}, planner {}, or other settings differ); delete it to start over",
            path.display(),
            h.suite,
            h.planner
        );
    }
    let mut rows = HashMap::new();
    let n = lines.len();
    for (i, l) in lines.iter().enumerate().skip(1) {
        match serde_json::from_str::<EpisodeRow>(l) {
            Ok(r) => {
                rows.insert((r.world.clone(), r.trial), r);
            }
            Err(_) if i == n - 1 => {
                eprintln!("eval: dropping a torn last line of {}", path.display())
            }
            Err(e) => bail!("{}:{}: not an episode row: {e}", path.display(), i + 1),
        }
    }
    Ok(rows)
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

/// `shard.json` of a run made with `--shard I/N`: which shard it is and of which run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ShardRecord {
    /// I.
    shard: usize,
    /// N.
    of: usize,
    /// Fingerprint of the whole (unsharded) run.
    run: String,
    /// Episodes of the whole run.
    run_episodes: usize,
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
        let jp = d.join("episodes.jsonl");
        let text = std::fs::read_to_string(&jp)
            .with_context(|| format!("cannot read {}", jp.display()))?;
        for (k, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            rows.push(
                serde_json::from_str(line)
                    .with_context(|| format!("{} line {}", jp.display(), k + 1))?,
            );
        }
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
