//! `dyna-lflh`: the command line of the Dyna-LfLH pipeline.
//!
//! `main` only parses arguments and reports errors; each subcommand lives in its own module.

mod bench;
mod config;
mod data;
mod eval;
mod figures;
mod halluc;
mod output;
mod planner_cmd;
mod planners;
mod reproduce;
#[cfg(feature = "ros")]
mod ros;
mod ros2;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Dyna-LfLH: learning agile navigation among moving obstacles from learned hallucination.
///
/// Simulate DynaBARN and a Roomba arena, evaluate local planners on them, and (in later
/// stages) learn a planner from open-space driving alone.
#[derive(Debug, Parser)]
#[command(
    name = "dyna-lflh",
    version = concat!(env!("CARGO_PKG_VERSION"), " (commit ", env!("DYNA_LFLH_COMMIT"), ")"),
    about,
    long_about = None,
    propagate_version = true
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Evaluate a planner on a suite; writes episodes.csv and summary.json.
    ///
    /// Config sections: [sim], the suite's ([dynabarn], [arena], [field], [dynagen],
    /// [global_planner]) and the planner's ([planners.*]).
    Eval(eval::EvalArgs),
    /// Show or check the TOML configuration.
    Config {
        #[command(subcommand)]
        action: ConfigAction,
    },
    /// Measure speed: LiDAR scans per second, simulated seconds per wall second.
    Bench(bench::BenchArgs),
    /// Open-space recordings: generate, import a ROS log, print statistics.
    Data {
        #[command(subcommand)]
        action: data::DataCommand,
    },
    /// The whole pipeline at a small scale, in minutes: a short recording, Dyna-LfLH (L = 5)
    /// and DWA on DynaBARN and the arena, a comparison table and a report (runs/demo).
    Demo(reproduce::DemoArgs),
    /// Regenerate the paper's evidence from nothing: recording, hallucinations, every planner,
    /// every evaluation, and report.md with Figures 3 and 4 and Table II. Stages are cached.
    Reproduce(reproduce::ReproduceArgs),
    /// The BARN table and figure (success, collision, timeout, time, score at k = 2 and 4,
    /// and both against difficulty) of finished `eval --suite barn` runs, per method.
    BarnReport(reproduce::BarnReportArgs),
    /// Merge the shards of an evaluation run (`eval --shard I/N`) into one result.
    Merge(eval::MergeArgs),
    /// The learned planner: train its network on rendered scans (random scenes by default; hallucinated in the paper preset).
    Planner {
        #[command(subcommand)]
        action: planner_cmd::PlannerCommand,
    },
    /// Learned hallucination: decode, train, sample obstacle sets, plot Figure 3.
    Hallucinate {
        #[command(subcommand)]
        action: halluc::HallucCommand,
    },
    /// ROS 2 (Jazzy, Humble): run a planner as a local-planner node, or score any ROS 2
    /// planner on a suite through the simulator over ROS 2.
    Ros2 {
        #[command(subcommand)]
        action: ros2::Ros2Command,
    },
    /// ROS 1: run a planner as a local-planner node, or the simulator over ROS (in builds
    /// with the `ros` feature: `cargo build --release --features ros`).
    #[cfg(feature = "ros")]
    Ros {
        #[command(subcommand)]
        action: ros::RosCommand,
    },
}

#[derive(Debug, Subcommand)]
enum ConfigAction {
    /// Print the default configuration (every key, with its default).
    Show {
        /// Print this file's effective configuration instead (defaults filled in).
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
    },
    /// Check a config file and report the first problem.
    Check {
        /// The file to check.
        file: std::path::PathBuf,
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval(args) => eval::run(&args).map(|_| ()),
        Command::Config {
            action: ConfigAction::Show { config },
        } => {
            print!("{}", config::Config::from_arg(config.as_deref())?.to_toml());
            Ok(())
        }
        Command::Config {
            action: ConfigAction::Check { file },
        } => {
            config::Config::load(&file)?;
            println!("{}: ok", file.display());
            Ok(())
        }
        Command::Bench(args) => bench::run(&args),
        Command::Data { action } => data::run(&action),
        Command::Hallucinate { action } => halluc::run(&action),
        Command::Planner { action } => planner_cmd::run(&action),
        Command::Merge(a) => eval::merge(&a).map(|_| ()),
        Command::Demo(a) => reproduce::demo(&a),
        Command::Reproduce(a) => reproduce::reproduce(&a),
        Command::BarnReport(a) => reproduce::barn_report_cmd(&a),
        Command::Ros2 { action } => ros2::run(&action),
        #[cfg(feature = "ros")]
        Command::Ros { action } => ros::run(&action),
    }
}

/// Tells glibc's allocator to keep freed blocks up to 32 MB on the heap instead of returning
/// them to the system. By default a block over 128 kB is its own memory mapping, unmapped
/// when freed, so every training batch's tensors (a few MB each, allocated and freed by
/// burn at every step) were mapped and faulted in afresh: 4–5 s of the kernel's time in a
/// 16 s epoch. The limits only change where memory comes from, never a result.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets allocator parameters; it is called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
