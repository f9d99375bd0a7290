//! The evaluation runner behind `dyna-lflh eval`: a planner on a suite's episodes, written
//! into a directory so that no work is lost and no run is mixed with another.
//!
//! Finished episodes are appended to `episodes.partial.jsonl` as they complete (its first
//! line names the run: a fingerprint of the suite, planner, seed, trials, configuration and
//! episode list), so an interrupted run resumes where it stopped and a different run is
//! refused. At the end `episodes.csv`, `episodes.jsonl`, `config.toml`, `timing.json`,
//! `shard.json` (for a shard of a larger run, which `merge` checks) and last `summary.json`
//! are written atomically and the partial file is removed: a directory with a
//! `summary.json` always holds a complete run.

use crate::episode::{Outcome, SimConfig};
use crate::suite::{EpisodeRow, EpisodeSpec, ObserverFactory, Suite, Summary};
use lflh_core::atomic::{WriteError, write_atomic};
use lflh_core::rng::hash_str;
use lflh_planners::PlannerFactory;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// Column names of `episodes.csv`.
pub const EPISODE_COLUMNS: &str = "suite,world,world_index,tier,trial,obstacles,outcome,time_s,path_length_m,min_clearance_m,invalid_commands,phase_offset_s,contact";

/// `episodes.csv` text.
pub fn episodes_csv(rows: &[EpisodeRow]) -> String {
    let mut s = String::with_capacity(80 * (rows.len() + 1));
    s.push_str(EPISODE_COLUMNS);
    s.push('\n');
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{:.2},{:.4},{:.4},{},{:.4},{}",
            r.suite,
            r.world,
            r.world_index,
            r.tier.name(),
            r.trial,
            r.obstacles,
            r.outcome.name(),
            r.time_s,
            r.path_length_m,
            r.min_clearance_m,
            r.invalid_commands,
            r.phase_offset_s,
            r.contact.map_or("", |c| c.name())
        );
    }
    s
}

/// `shard.json` of a run made as shard I of N: which shard it is and of which run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardRecord {
    /// I.
    pub shard: usize,
    /// N.
    pub of: usize,
    /// Fingerprint of the whole (unsharded) run.
    pub run: String,
    /// Episodes of the whole run.
    pub run_episodes: usize,
}

/// First line of `episodes.partial.jsonl`: what run the rows belong to.
#[derive(Debug, Serialize, Deserialize, PartialEq)]
struct PartialHeader {
    fingerprint: String,
    suite: String,
    planner: String,
}

/// One evaluation run.
pub struct RunPlan<'a> {
    /// The suite.
    pub suite: &'a Suite,
    /// The run's episodes (all of them, before sharding).
    pub specs: Vec<EpisodeSpec>,
    /// Trials per world (for the summary and the fingerprint).
    pub trials: usize,
    /// The planner.
    pub factory: &'a dyn PlannerFactory,
    /// Simulation settings.
    pub sim: &'a SimConfig,
    /// Run seed.
    pub seed: u64,
    /// The configuration's text: part of the run's identity, and written as `config.toml`.
    pub config_text: &'a str,
    /// Only shard I of N (every N-th episode from the I-th).
    pub shard: Option<(usize, usize)>,
    /// Continue an unfinished run in the directory (without it, one is refused).
    pub resume: bool,
    /// Run at most this many episodes now and stop, resumable.
    pub max_episodes: Option<usize>,
    /// Worker threads (all cores when `None`).
    pub jobs: Option<usize>,
}

/// Where a run starts (of this shard, for a shard).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunStart {
    /// Episodes of the run.
    pub episodes: usize,
    /// Worlds they are in.
    pub worlds: usize,
    /// Episodes already done (a resumed run).
    pub done: usize,
    /// Successes among them.
    pub done_successes: usize,
}

/// What a run tells the program that drives it (progress bars).
pub trait RunProgress: Sync {
    /// Before the first episode.
    fn started(&self, _start: RunStart) {}
    /// After each episode (from worker threads).
    fn episode(&self, _row: &EpisodeRow) {}
    /// Something the user should know that is not an error (a torn last line dropped).
    fn notice(&self, _message: &str) {}
}

/// A progress observer that ignores everything.
impl RunProgress for () {}

/// A completed run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The summary (also in `summary.json`).
    pub summary: Summary,
    /// Every episode's row, in the run's order.
    pub rows: Vec<EpisodeRow>,
    /// Episodes run by this call (not counting resumed ones).
    pub ran: usize,
    /// Wall time of this call (s).
    pub wall_seconds: f64,
    /// Planner time per control call (ms), over this call's episodes.
    pub planner_ms_per_call: f64,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub enum RunOutcome {
    /// All episodes done; the files are written.
    Complete(Box<RunReport>),
    /// Stopped after `max_episodes` as asked; resumable.
    Stopped {
        /// Episodes run by this call.
        ran: usize,
        /// Episodes done in all.
        done: usize,
        /// Episodes of the run.
        total: usize,
    },
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// No episode to run.
    #[error("{0}")]
    Empty(String),
    /// An unfinished run is there and `resume` was not asked.
    #[error(
        "{} holds an unfinished run; pass --resume to continue it, or delete the file to start over",
        path.display()
    )]
    Unfinished {
        /// The partial file.
        path: PathBuf,
    },
    /// The unfinished run there is another one.
    #[error(
        "{} belongs to a different run (suite {suite}, planner {planner}, or other settings differ); delete it to start over",
        path.display()
    )]
    OtherRun {
        /// The partial file.
        path: PathBuf,
        /// Its suite.
        suite: String,
        /// Its planner.
        planner: String,
    },
    /// A line of the partial file that is not a row (other than a torn last line).
    #[error("{}:{line}: {msg}", path.display())]
    BadLine {
        /// The partial file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// Reading or appending to a file.
    #[error("{}: {err}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the system said.
        err: std::io::Error,
    },
    /// Writing a result.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// An episode could not run (a planner or world that fails).
    #[error(transparent)]
    Episode(#[from] crate::SimError),
    /// The worker threads could not be started.
    #[error("cannot start worker threads: {0}")]
    Threads(String),
}

/// The error of an I/O call on `path`.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |err| RunError::Io {
        path: path.to_path_buf(),
        err,
    }
}

/// Runs `plan` into `out` (see the module); `observe` makes each episode's observer (e.g.
/// an MCAP recorder).
pub fn run(
    plan: &RunPlan<'_>,
    out: &Path,
    observe: &ObserverFactory<'_>,
    progress: &dyn RunProgress,
) -> Result<RunOutcome, RunError> {
    let suite = plan.suite;
    let planner_name = plan.factory.name();
    let (specs, shard) = shard_of(plan, &planner_name)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let header = PartialHeader {
        fingerprint: fingerprint(plan, &planner_name, &specs),
        suite: suite.name.clone(),
        planner: planner_name.clone(),
    };
    let partial_path = out.join("episodes.partial.jsonl");
    let mut done_rows = open_partial(&partial_path, &header, plan.resume, progress)?;
    let mut todo: Vec<EpisodeSpec> = specs
        .iter()
        .copied()
        .filter(|s| !done_rows.contains_key(&(suite.world_name(s.world), s.trial)))
        .collect();
    let stopping_early = plan.max_episodes.is_some_and(|m| m < todo.len());
    if let Some(m) = plan.max_episodes {
        todo.truncate(m);
    }
    progress.started(RunStart {
        episodes: specs.len(),
        worlds: specs
            .iter()
            .map(|s| s.world)
            .collect::<std::collections::BTreeSet<_>>()
            .len(),
        done: done_rows.len(),
        done_successes: done_rows
            .values()
            .filter(|r| r.outcome == Outcome::Success)
            .count(),
    });
    let planner_seconds = Mutex::new((0.0f64, 0u64));
    let file = Mutex::new(
        std::fs::OpenOptions::new()
            .append(true)
            .open(&partial_path)
            .map_err(io(&partial_path))?,
    );
    let write_error: Mutex<Option<std::io::Error>> = Mutex::new(None);
    let started = Instant::now();
    let go = || {
        suite.run_many_observed(
            &todo,
            plan.factory,
            plan.sim,
            plan.seed,
            observe,
            &|row, res| {
                let line = json_line(row);
                {
                    let mut f = file.lock().expect("partial file lock");
                    if let Err(e) = f.write_all(line.as_bytes()).and_then(|_| f.flush()) {
                        *write_error.lock().expect("lock") = Some(e);
                    }
                }
                {
                    let mut p = planner_seconds.lock().expect("lock");
                    p.0 += res.planner_seconds;
                    p.1 += res.planner_calls as u64;
                }
                progress.episode(row);
            },
        )
    };
    let new_rows = match plan.jobs {
        Some(j) => rayon::ThreadPoolBuilder::new()
            .num_threads(j.max(1))
            .build()
            .map_err(|e| RunError::Threads(e.to_string()))?
            .install(go),
        None => go(),
    }?;
    if let Some(err) = write_error.into_inner().expect("lock") {
        return Err(io(&partial_path)(err));
    }
    let wall = started.elapsed().as_secs_f64();
    let ran = todo.len();
    if stopping_early {
        return Ok(RunOutcome::Stopped {
            ran,
            done: done_rows.len() + new_rows.len(),
            total: specs.len(),
        });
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
    let summary = Summary::new(&suite.name, &planner_name, plan.seed, plan.trials, &rows);
    let (ps, calls) = planner_seconds.into_inner().expect("lock");
    let per_call = if calls > 0 {
        1e3 * ps / calls as f64
    } else {
        0.0
    };
    let timing = serde_json::json!({
        "wall_seconds": wall,
        "episodes_run": ran,
        "planner_calls": calls,
        "planner_ms_per_call": per_call,
    });
    write_results(
        out,
        plan,
        &rows,
        &timing,
        shard.as_ref(),
        &summary,
        &partial_path,
    )?;
    Ok(RunOutcome::Complete(Box::new(RunReport {
        summary,
        rows,
        ran,
        wall_seconds: wall,
        planner_ms_per_call: per_call,
    })))
}

/// Everything that determines the rows of `specs`, as a fingerprint: a resume refuses to
/// mix rows of different runs by it, and `merge` checks that its shards are all of one run,
/// and all of it.
fn fingerprint(plan: &RunPlan<'_>, planner_name: &str, specs: &[EpisodeSpec]) -> String {
    let suite = plan.suite;
    let mut fp = format!(
        "{}|{}|{}|{}|{}",
        suite.name, planner_name, plan.seed, plan.trials, plan.config_text
    );
    for s in specs {
        let _ = write!(fp, "|{}:{}", suite.world_name(s.world), s.trial);
    }
    format!("{:016x}", hash_str(&fp))
}

/// The episodes this process runs (every one, or shard i of n: every n-th from the i-th)
/// and, for a shard, its record.
fn shard_of(
    plan: &RunPlan<'_>,
    planner_name: &str,
) -> Result<(Vec<EpisodeSpec>, Option<ShardRecord>), RunError> {
    let specs = plan.specs.clone();
    if specs.is_empty() {
        return Err(RunError::Empty("the run has no episode".into()));
    }
    let Some((i, n)) = plan.shard else {
        return Ok((specs, None));
    };
    let record = ShardRecord {
        shard: i,
        of: n,
        run: fingerprint(plan, planner_name, &specs),
        run_episodes: specs.len(),
    };
    let specs: Vec<EpisodeSpec> = specs
        .into_iter()
        .enumerate()
        .filter(|(k, _)| k % n == i)
        .map(|(_, s)| s)
        .collect();
    if specs.is_empty() {
        return Err(RunError::Empty(format!(
            "--shard {i}/{n} selects no episode"
        )));
    }
    Ok((specs, Some(record)))
}

/// The rows an unfinished run in `partial_path` already holds (none without one), after
/// checking it is this run; the file is then rewritten with those rows only (a torn last
/// line dropped), ready for appending.
fn open_partial(
    partial_path: &Path,
    header: &PartialHeader,
    resume: bool,
    progress: &dyn RunProgress,
) -> Result<HashMap<(String, usize), EpisodeRow>, RunError> {
    let mut done_rows = HashMap::new();
    if partial_path.exists() {
        if !resume {
            return Err(RunError::Unfinished {
                path: partial_path.to_path_buf(),
            });
        }
        done_rows = read_partial(partial_path, header, progress)?;
    }
    let mut text = serde_json::to_string(header).expect("header serialises") + "\n";
    for r in done_rows.values() {
        text += &json_line(r);
    }
    write_atomic(partial_path, text.as_bytes())?;
    Ok(done_rows)
}

/// The rows of a finished run in `dir` (its `episodes.jsonl`), in file order.
pub fn read_rows(dir: &Path) -> Result<Vec<EpisodeRow>, crate::LoadError> {
    let p = dir.join("episodes.jsonl");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| crate::LoadError::new(&p, format!("cannot read: {e}")))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(k, l)| {
            serde_json::from_str(l)
                .map_err(|e| crate::LoadError::new(&p, format!("line {}: bad row: {e}", k + 1)))
        })
        .collect()
}

/// The summary of a finished run in `dir` (its `summary.json`).
pub fn read_summary(dir: &Path) -> Result<Summary, crate::LoadError> {
    let p = dir.join("summary.json");
    let text = std::fs::read_to_string(&p)
        .map_err(|e| crate::LoadError::new(&p, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| crate::LoadError::new(&p, format!("bad summary: {e}")))
}

/// A row as one line of JSON (the partial file's and `episodes.jsonl`'s format).
fn json_line(row: &EpisodeRow) -> String {
    serde_json::to_string(row).expect("row serialises") + "\n"
}

/// Writes a complete run's files: the rows (CSV and JSON lines), the configuration, the
/// timing, the shard record (or removes a stale one), and last the summary, whose presence
/// marks the run complete; then removes the partial file.
fn write_results(
    out: &Path,
    plan: &RunPlan<'_>,
    rows: &[EpisodeRow],
    timing: &serde_json::Value,
    shard: Option<&ShardRecord>,
    summary: &Summary,
    partial_path: &Path,
) -> Result<(), RunError> {
    write_atomic(&out.join("episodes.csv"), episodes_csv(rows).as_bytes())?;
    // The same rows, machine-readable, for `dyna-lflh merge`.
    let jsonl: String = rows.iter().map(json_line).collect();
    write_atomic(&out.join("episodes.jsonl"), jsonl.as_bytes())?;
    write_atomic(&out.join("config.toml"), plan.config_text.as_bytes())?;
    write_atomic(
        &out.join("timing.json"),
        serde_json::to_string_pretty(timing)
            .expect("numbers serialise")
            .as_bytes(),
    )?;
    let shard_path = out.join("shard.json");
    match shard {
        Some(r) => write_atomic(
            &shard_path,
            serde_json::to_string_pretty(r)
                .expect("record serialises")
                .as_bytes(),
        )?,
        // A whole run in a directory that once held a shard.
        None if shard_path.exists() => {
            std::fs::remove_file(&shard_path).map_err(io(&shard_path))?
        }
        None => {}
    }
    // The summary goes last: its presence marks the run complete.
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(summary)
            .expect("summary serialises")
            .as_bytes(),
    )?;
    std::fs::remove_file(partial_path).map_err(io(partial_path))?;
    Ok(())
}

/// Rows of an unfinished run, after checking that it is the same run. A torn last line (the
/// process died mid-write) is dropped; any other bad line is an error.
fn read_partial(
    path: &Path,
    header: &PartialHeader,
    progress: &dyn RunProgress,
) -> Result<HashMap<(String, usize), EpisodeRow>, RunError> {
    let f = std::fs::File::open(path).map_err(io(path))?;
    let lines: Vec<String> = std::io::BufReader::new(f)
        .lines()
        .collect::<std::io::Result<_>>()
        .map_err(io(path))?;
    let Some(first) = lines.first() else {
        return Ok(HashMap::new());
    };
    let h: PartialHeader = serde_json::from_str(first).map_err(|e| RunError::BadLine {
        path: path.to_path_buf(),
        line: 1,
        msg: format!("bad header line: {e}"),
    })?;
    if h != *header {
        return Err(RunError::OtherRun {
            path: path.to_path_buf(),
            suite: h.suite,
            planner: h.planner,
        });
    }
    let mut rows = HashMap::new();
    let n = lines.len();
    for (i, l) in lines.iter().enumerate().skip(1) {
        match serde_json::from_str::<EpisodeRow>(l) {
            Ok(r) => {
                rows.insert((r.world.clone(), r.trial), r);
            }
            Err(_) if i == n - 1 => progress.notice(&format!(
                "eval: dropping a torn last line of {}",
                path.display()
            )),
            Err(e) => {
                return Err(RunError::BadLine {
                    path: path.to_path_buf(),
                    line: i + 1,
                    msg: format!("not an episode row: {e}"),
                });
            }
        }
    }
    Ok(rows)
}
