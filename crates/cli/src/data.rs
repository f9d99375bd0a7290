//! `dyna-lflh data`: open-space recordings, the raw material of learning from hallucination.
//!
//! - `generate`: the simulator's Jackal driving in open space under a smooth random command
//!   (`lflh_core::explore` documents the process), recorded at 50 Hz;
//! - `import`: a robot log (ROS 1 bag, ROS 2 MCAP, or CSV) resampled to 50 Hz, refusing gaps,
//!   unordered stamps, NaN and missing topics unless told otherwise;
//! - `stats`: a recording's figures next to the LfLH 1 m/s recording's;
//! - `bundle-dynabarn`: the DynaBARN tables the program ships (`lflh_sim::bundle`), written
//!   from the Gazebo world files and the keyframe table.
//!
//! Every recording is the canonical CSV of `lflh_io::csv`, written atomically.

use crate::config::{Config, RunFlags};
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::ProgressBar;
use lflh_core::explore::explore;
use lflh_core::plan::window_indices;
use lflh_core::recording::{Recording, RecordingStats};
use lflh_io::TimeSource;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `dyna-lflh data …`.
#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Drive the simulated Jackal in open space under a smooth random command and record it
    /// at 50 Hz (pose, velocity, command) as CSV.
    ///
    /// Config section: [recording.generate].
    Generate(GenerateArgs),
    /// Import a robot log: a ROS 1 bag, a ROS 2 MCAP file (or bag directory), or a CSV
    /// recording; nav_msgs/Odometry and geometry_msgs/Twist resampled to 50 Hz.
    ///
    /// Config section: [recording.import].
    Import(ImportArgs),
    /// Print a recording's statistics beside the LfLH 1 m/s recording's.
    Stats(StatsArgs),
    /// Write the DynaBARN tables the program ships (`data/dynabarn/worlds.csv` and
    /// `keyframes.csv`) from a DynaBARN distribution: its Gazebo world files (sets A and B)
    /// and its keyframe table.
    BundleDynabarn(BundleArgs),
    /// Write the BARN table the program ships (`data/barn/worlds.csv`) from the BARN
    /// dataset: its grids, reference paths and difficulty metrics (`.npy` files).
    BundleBarn(BundleBarnArgs),
}

/// Arguments of `data bundle-barn`.
#[derive(Debug, Clone, Args)]
pub struct BundleBarnArgs {
    /// The BARN dataset: `grid_files/`, `path_files/`, `metrics_files/`,
    /// `norm_metrics_files/` [default: ../shared/barn].
    #[arg(long, value_name = "DIR")]
    pub from: Option<PathBuf>,
    /// Output file.
    #[arg(long, value_name = "FILE", default_value = "data/barn/worlds.csv")]
    pub out: PathBuf,
}

/// Arguments of `data bundle-dynabarn`.
#[derive(Debug, Clone, Args)]
pub struct BundleArgs {
    /// The DynaBARN distribution: `obstacle_keyframes.csv`, `DynaBARN_worlds_60/` and
    /// `all_cylinder_worlds/` [default: ../shared/dynabarn].
    #[arg(long, value_name = "DIR")]
    pub from: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "data/dynabarn")]
    pub out: PathBuf,
}

/// Arguments of `data generate`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct GenerateArgs {
    /// Length of the recording (minutes of simulated driving).
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Fastest commanded speed (m/s) [default: recording.generate.v_max, 1.0].
    #[arg(long, value_name = "M_PER_S")]
    pub max_speed: Option<f64>,
    /// Seed: the same seed gives the same recording, byte for byte.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file.
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub out: PathBuf,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
}

/// Which clock orders imported messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TimeSourceArg {
    /// Header stamps where the messages have them, receive times for plain Twist commands.
    Header,
    /// The log's receive times for every topic.
    Log,
}

/// Arguments of `data import`.
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// The log: .bag (ROS 1), .mcap or a ROS 2 bag directory, or .csv; told apart by content.
    #[arg(long, value_name = "FILE")]
    pub input: PathBuf,
    /// Odometry topic, nav_msgs/Odometry [default: /odometry/filtered, as on a Jackal].
    #[arg(long, value_name = "TOPIC")]
    pub odom_topic: Option<String>,
    /// Command topic, geometry_msgs/Twist or TwistStamped [default: /cmd_vel].
    #[arg(long, value_name = "TOPIC")]
    pub cmd_topic: Option<String>,
    /// Longest silence of a topic that is still bridged (s) [default: 0.2].
    #[arg(long, value_name = "SECONDS")]
    pub max_gap: Option<f64>,
    /// Keep longer gaps as breaks in the recording (never filled in) instead of refusing.
    #[arg(long)]
    pub allow_gaps: bool,
    /// Clock to order messages by [default: header].
    #[arg(long, value_enum)]
    pub time_source: Option<TimeSourceArg>,
    /// Output file [default: runs/data/<input name>.csv].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// `--config` and `--quiet`.
    #[command(flatten)]
    pub run: RunFlags,
}

/// Arguments of `data stats`.
#[derive(Debug, Clone, Args)]
pub struct StatsArgs {
    /// A recording (CSV, as written by `data generate` or `data import`).
    pub file: PathBuf,
}

/// Runs `dyna-lflh data …`.
pub fn run(cmd: &DataCommand) -> Result<()> {
    match cmd {
        DataCommand::Generate(a) => generate(a),
        DataCommand::Import(a) => import(a),
        DataCommand::Stats(a) => {
            let rec = lflh_io::read_recording(&a.file)?;
            print!("{}", stats_table(&a.file, &rec));
            Ok(())
        }
        DataCommand::BundleDynabarn(a) => bundle(a),
        DataCommand::BundleBarn(a) => {
            let from = a
                .from
                .clone()
                .unwrap_or_else(|| lflh_sim::data::shared_path("barn"));
            let text = lflh_sim::barn::bundle_csv(&from)?;
            lflh_io::atomic::write_atomic(&a.out, text.as_bytes())
                .with_context(|| format!("cannot write {}", a.out.display()))?;
            println!("wrote {} ({} bytes)", a.out.display(), text.len());
            Ok(())
        }
    }
}

fn bundle(a: &BundleArgs) -> Result<()> {
    let from = a
        .from
        .clone()
        .unwrap_or_else(|| lflh_sim::data::shared_path("dynabarn"));
    let (worlds, keyframes) = lflh_sim::bundle::bundle_from(&from)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    for (name, text) in [("worlds.csv", &worlds), ("keyframes.csv", &keyframes)] {
        let p = a.out.join(name);
        lflh_io::atomic::write_atomic(&p, text.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        println!("wrote {} ({} bytes)", p.display(), text.len());
    }
    Ok(())
}

fn bar(quiet: bool, what: &str) -> ProgressBar {
    crate::output::progress_bar(
        quiet,
        1000,
        &format!("{{spinner}} [{{elapsed_precise}}] [{{bar:36}}] {{percent:>3}}% {what}"),
    )
}

fn generate(a: &GenerateArgs) -> Result<()> {
    let cfg = Config::from_arg(a.run.config.as_deref())?;
    let mut gen_cfg = cfg.recording.generate.clone();
    if let Some(v) = a.max_speed {
        gen_cfg.v_max = v;
    }
    // A day of driving is 4.3 M samples (≈ 0.5 GB in memory); more is a typo, not a plan.
    if !(a.minutes > 0.0 && a.minutes <= 1440.0) {
        bail!("--minutes must be in (0, 1440] (got {})", a.minutes);
    }
    gen_cfg
        .validate(&cfg.sim.robot)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context(if a.max_speed.is_some() {
            "bad --max-speed or [recording.generate] setting"
        } else {
            "bad [recording.generate] setting"
        })?;
    let bar = bar(a.run.quiet, "simulated");
    let rec = explore(
        &gen_cfg,
        &cfg.sim.robot,
        a.minutes * 60.0,
        a.seed,
        &mut |f| bar.set_position((f * 1000.0) as u64),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    bar.finish_and_clear();
    lflh_io::write_recording(&a.out, &rec)?;
    if !a.run.quiet {
        print!("{}", stats_table(&a.out, &rec));
    }
    println!(
        "wrote {} ({} samples, {:.1} min, seed {})",
        a.out.display(),
        rec.len(),
        a.minutes,
        a.seed
    );
    Ok(())
}

fn default_import_out(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "imported".into());
    PathBuf::from("runs/data").join(format!("{stem}.csv"))
}

fn import(a: &ImportArgs) -> Result<()> {
    let cfg = Config::from_arg(a.run.config.as_deref())?;
    let mut ic = cfg.recording.import.clone();
    if let Some(t) = &a.odom_topic {
        ic.odom_topic = t.clone();
    }
    if let Some(t) = &a.cmd_topic {
        ic.cmd_topic = t.clone();
    }
    if let Some(g) = a.max_gap {
        ic.max_gap_s = g;
    }
    if a.allow_gaps {
        ic.allow_gaps = true;
    }
    if let Some(t) = a.time_source {
        ic.time_source = match t {
            TimeSourceArg::Header => TimeSource::Header,
            TimeSourceArg::Log => TimeSource::Log,
        };
    }
    ic.validate()
        .map_err(|e| anyhow::anyhow!("bad import setting: {e}"))?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| default_import_out(&a.input));
    if out
        .canonicalize()
        .ok()
        .is_some_and(|o| Some(o) == a.input.canonicalize().ok())
    {
        bail!(
            "--out {} is the input file; choose another output",
            out.display()
        );
    }
    let bar = bar(a.run.quiet, "read");
    let imported = lflh_io::import(&a.input, &ic, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    });
    bar.finish_and_clear();
    let imported = imported?;
    lflh_io::write_recording(&out, &imported.recording)?;
    if !a.run.quiet {
        print!("{}", imported.report);
        print!("{}", stats_table(&out, &imported.recording));
    }
    println!(
        "wrote {} ({} samples in {} segment{})",
        out.display(),
        imported.recording.len(),
        imported.recording.segments().len(),
        if imported.recording.segments().len() == 1 {
            ""
        } else {
            "s"
        }
    );
    Ok(())
}

/// The LfLH 1 m/s recording (`data/2D/1m.p` of the original LfLH code), as measured from the
/// file: samples, duration, mean and max speed (position differences × 50), command ranges.
const LFLH_1M: LflhReference = LflhReference {
    samples: 25_249,
    duration_s: 505.0,
    speed_mean: 0.81,
    speed_max: 1.14,
    cmd_v: [0.15, 1.0],
    cmd_omega: [-1.29, 1.24],
};

struct LflhReference {
    samples: usize,
    duration_s: f64,
    speed_mean: f64,
    speed_max: f64,
    cmd_v: [f64; 2],
    cmd_omega: [f64; 2],
}

/// The statistics of a recording beside the LfLH reference.
pub fn stats_table(file: &Path, rec: &Recording) -> String {
    let s: RecordingStats = rec.stats();
    let r = &LFLH_1M;
    let range = |x: [f64; 2]| format!("[{:.2}, {:.2}]", x[0], x[1]);
    let mut out = String::new();
    let _ = writeln!(out, "{}", file.display());
    let _ = writeln!(
        out,
        "  {:<24} {:>16} {:>18}",
        "", "this recording", "LfLH 1 m/s (1m.p)"
    );
    let mut row = |name: &str, ours: String, theirs: String| {
        let _ = writeln!(out, "  {name:<24} {ours:>16} {theirs:>18}");
    };
    row(
        "samples (50 Hz)",
        s.samples.to_string(),
        r.samples.to_string(),
    );
    row(
        "duration (s)",
        format!("{:.1}", s.duration_s),
        format!("{:.0}", r.duration_s),
    );
    row("segments", s.segments.to_string(), "1".into());
    row(
        "windows (121 samples)",
        window_indices(rec).len().to_string(),
        (r.samples - 120).to_string(),
    );
    row(
        "mean speed (m/s)",
        format!("{:.3}", s.speed_mean),
        format!("{:.2}", r.speed_mean),
    );
    row(
        "max speed (m/s)",
        format!("{:.3}", s.speed_max),
        format!("{:.2}", r.speed_max),
    );
    row("cmd v (m/s)", range(s.cmd_v), range(r.cmd_v));
    row("cmd omega (rad/s)", range(s.cmd_omega), range(r.cmd_omega));
    row(
        "mean cmd v (m/s)",
        format!("{:.3}", s.cmd_v_mean),
        "-".into(),
    );
    row(
        "mean |omega| (rad/s)",
        format!("{:.3}", s.omega_abs_mean),
        "-".into(),
    );
    row(
        "path length (m)",
        format!("{:.0}", s.path_length_m),
        "-".into(),
    );
    out
}
