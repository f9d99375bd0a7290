//! `dyna-lflh ros`: the planners as a ROS 1 local-planner node, and the simulator over ROS.

use crate::config::Config;
use crate::eval::{EvalArgs, SuiteArg, build_suite};
use crate::output::write_atomic;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use lflh_ros::bridge::{BridgeConfig, BridgeTopics, run_bridge};
use lflh_ros::node::{NodeTopics, run_node};
use lflh_sim::EpisodeSpec;
use lflh_sim::episode::EpisodeObserver;
use std::path::PathBuf;

/// What `ros` does.
#[derive(Debug, Subcommand)]
pub enum RosCommand {
    /// Run a planner as a ROS 1 local-planner node: scan, odometry and global plan in,
    /// `/cmd_vel` out at 20 Hz; stops the robot when its inputs go stale (0.5 s), on shutdown
    /// and on an internal error.
    Run(RunArgs),
    /// Run one simulated episode over ROS: publishes scan, odometry, TF and the global path,
    /// and drives the robot from `/cmd_vel`.
    Sim(SimArgs),
}

/// Where the ROS master is and what this node is called.
#[derive(Debug, Args)]
pub struct MasterArgs {
    /// ROS master URI [default: $ROS_MASTER_URI, else http://localhost:11311].
    #[arg(long, value_name = "URI")]
    pub master_uri: Option<String>,
}

impl MasterArgs {
    fn uri(&self) -> String {
        self.master_uri
            .clone()
            .or_else(|| std::env::var("ROS_MASTER_URI").ok())
            .unwrap_or_else(|| "http://localhost:11311".into())
    }
}

/// Topic names, shared by the node and the simulator.
#[derive(Debug, Args)]
pub struct TopicArgs {
    /// Scan topic (`sensor_msgs/LaserScan`; the node takes any beam count and field of view).
    #[arg(long, default_value = "/front/scan")]
    pub scan_topic: String,
    /// Odometry topic (`nav_msgs/Odometry`).
    #[arg(long, default_value = "/odometry/filtered")]
    pub odom_topic: String,
    /// Global plan topic (`nav_msgs/Path`, in the odometry frame; the simulator latches it).
    #[arg(long, default_value = "/move_base/TrajectoryPlannerROS/global_plan")]
    pub path_topic: String,
    /// Command topic (`geometry_msgs/Twist`).
    #[arg(long, default_value = "/cmd_vel")]
    pub cmd_topic: String,
    /// The same commands as `geometry_msgs/TwistStamped`, stamped with the odometry they
    /// answer (zero for stops); what a lock-stepped simulator waits for.
    #[arg(long, default_value = "/dyna_lflh/cmd_vel_stamped")]
    pub cmd_stamped_topic: String,
}

/// `ros run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The planner and the node's settings (as `ros2 plan`'s).
    #[command(flatten)]
    pub node: crate::ros2::NodeArgs,
    #[command(flatten)]
    pub master: MasterArgs,
    /// Node name.
    #[arg(long, default_value = "dyna_lflh")]
    pub name: String,
    #[command(flatten)]
    pub topics: TopicArgs,
}

/// `ros sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Suite.
    #[arg(long, value_enum, default_value = "dynabarn")]
    pub suite: SuiteArg,
    /// World index (DynaBARN 0–59, a field number; ignored for the arena).
    #[arg(long, default_value_t = 0)]
    pub world: i64,
    /// Trial (with the seed it fixes the obstacles' phase and the LiDAR noise).
    #[arg(long, default_value_t = 0)]
    pub trial: usize,
    /// Run seed (as `eval --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Lock-step: advance only when the planner has answered each control step (needs a
    /// planner that publishes stamped commands, as `ros run --trigger odometry` does); the
    /// outcome is then the in-process one. Default: real time.
    #[arg(long)]
    pub lockstep: bool,
    /// Real time: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    #[command(flatten)]
    pub master: MasterArgs,
    /// Node name.
    #[arg(long, default_value = "dyna_lflh_sim")]
    pub name: String,
    #[command(flatten)]
    pub topics: TopicArgs,
    /// How long to wait for a planner to subscribe (s).
    #[arg(long, default_value_t = 30.0)]
    pub wait: f64,
    /// Write the episode's outcome record (JSON, as a row of `eval`) here.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Also write the episode's MCAP log here.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// DynaBARN worlds (as `eval --worlds`).
    #[arg(long, value_name = "DIR_OR_FILE")]
    pub worlds: Option<PathBuf>,
    /// TOML config (simulation settings; see `dyna-lflh config show`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

fn init_logging() {
    let env = env_logger::Env::default()
        .default_filter_or("info,roslibrust=warn,roslibrust_ros1=warn,roslibrust_common=warn");
    let _ = env_logger::Builder::from_env(env)
        .format_timestamp_millis()
        .try_init();
}

/// Runs a `ros` subcommand.
pub fn run(cmd: &RosCommand) -> Result<()> {
    init_logging();
    match cmd {
        RosCommand::Run(a) => run_node_cmd(a),
        RosCommand::Sim(a) => run_sim_cmd(a),
    }
}

fn run_node_cmd(a: &RunArgs) -> Result<()> {
    let (_, core) = a.node.core()?;
    let t = &a.topics;
    let topics = NodeTopics {
        scan: t.scan_topic.clone(),
        odom: t.odom_topic.clone(),
        path: t.path_topic.clone(),
        cmd_vel: t.cmd_topic.clone(),
        cmd_vel_stamped: t.cmd_stamped_topic.clone(),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let uri = a.master.uri();
    let stats = rt.block_on(async {
        let shutdown = async {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .expect("SIGTERM handler");
            tokio::select! {
                _ = tokio::signal::ctrl_c() => log::info!("interrupted"),
                _ = term.recv() => log::info!("terminated"),
            }
        };
        run_node(&uri, &a.name, &topics, core, shutdown).await
    })?;
    log::info!(
        "{} commands planned, {} stops; scan arrival to /cmd_vel: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        stats.planned,
        stats.stops,
        stats.median_ms,
        stats.p99_ms,
        stats.max_ms
    );
    a.node.write_stats(&stats)
}

fn run_sim_cmd(a: &SimArgs) -> Result<()> {
    let cfg = Config::from_arg(a.config.as_deref())?;
    let eval_args = EvalArgs {
        trials: Some(a.trial + 1),
        fields: (a.world.max(0) as usize + 1).max(20),
        seed: a.seed,
        ..EvalArgs::for_suite(a.suite, a.worlds.clone(), a.config.clone())
    };
    let suite = build_suite(&eval_args, &cfg)?;
    let world = match a.suite {
        SuiteArg::Arena => 0,
        _ => (0..suite.world_count())
            .find(|&w| suite.world_index(w) == a.world)
            .with_context(|| format!("suite {} has no world {}", suite.name, a.world))?,
    };
    let spec = EpisodeSpec {
        world,
        trial: a.trial,
    };
    if !(a.speed > 0.0 && a.speed.is_finite()) {
        bail!("--speed must be positive (got {})", a.speed);
    }
    let bridge = BridgeConfig {
        lockstep: a.lockstep,
        topics: BridgeTopics {
            scan: a.topics.scan_topic.clone(),
            odom: a.topics.odom_topic.clone(),
            path: a.topics.path_topic.clone(),
            cmd_vel: a.topics.cmd_topic.clone(),
            cmd_vel_stamped: a.topics.cmd_stamped_topic.clone(),
            ..BridgeTopics::default()
        },
        wait_for_planner: a.wait,
        speed: a.speed,
        ..BridgeConfig::default()
    };
    let mut recorder = match &a.record {
        Some(p) => Some(lflh_ros::record::McapRecorder::create(p, &cfg.sim)?),
        None => None,
    };
    let run = run_bridge(
        &a.master.uri(),
        &a.name,
        &suite,
        spec,
        &cfg.sim,
        a.seed,
        &bridge,
        recorder.as_mut().map(|r| r as &mut dyn EpisodeObserver),
    )?;
    let r = &run.row;
    println!(
        "{} {} trial {}: {} at {:.2} s, path {:.2} m, min clearance {:.3} m; {} control steps in {:.1} s wall",
        r.suite,
        r.world,
        r.trial,
        r.outcome.name(),
        r.time_s,
        r.path_length_m,
        r.min_clearance_m,
        run.control_steps,
        run.wall_s
    );
    if let Some(rt) = &run.round_trip {
        println!(
            "odometry published to its command received: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            rt.median_ms, rt.p99_ms, rt.max_ms
        );
    }
    if let Some(p) = &a.out {
        write_atomic(p, (serde_json::to_string_pretty(r)? + "\n").as_bytes())?;
    }
    Ok(())
}
