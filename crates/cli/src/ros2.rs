//! `dyna-lflh ros2`: the planners as a ROS 2 local-planner node, and the simulator over
//! ROS 2 (both in `lflh-ros2`; this file only parses flags).

use crate::config::Config;
use crate::eval::{EvalArgs, OnOff, SuiteArg, WorldSetArg, build_suite, default_trials};
use crate::output::{summary_table, write_atomic};
use crate::planners::planner_factory;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use lflh_core::Pose2;
use lflh_ros::node::{NodeConfig, NodeCore, Trigger};
use lflh_ros2::DdsConfig;
use lflh_ros2::node::{PlanNodeConfig, PlanTopics, run_plan_node};
use lflh_ros2::sim::{Ros2Sim, Ros2SimConfig, SimTopics, run_suite};
use std::path::PathBuf;

/// What `ros2` does.
#[derive(Debug, Subcommand)]
pub enum Ros2Command {
    /// Run a planner as a ROS 2 local-planner node: LaserScan, Odometry and a global plan
    /// (nav_msgs/Path) or a goal in, TwistStamped (or Twist) out at 20 Hz, with markers of
    /// the chosen trajectory and the safety layer's verdict. Stops the robot when its inputs
    /// go stale (0.5 s) or are unusable, on shutdown and on an internal error.
    ///
    /// Config sections: [sim.lidar] (the planner's beams) and the planner's ([planners.*]),
    /// also declared as the node's read-only ROS 2 parameters.
    Plan(PlanArgs),
    /// Run a suite's episodes over ROS 2: publishes /clock, LaserScan, Odometry, TF, the
    /// global path, the goal and the obstacles as markers, drives the robot from cmd_vel,
    /// and writes episodes.csv and summary.json as `eval` does.
    ///
    /// Config sections: [sim] and the suite's ([dynabarn], [arena], [field], [dynagen],
    /// [global_planner]).
    Sim(SimArgs),
}

/// The DDS domain.
#[derive(Debug, Args)]
pub struct DdsArgs {
    /// ROS 2 domain [default: $ROS_DOMAIN_ID, else 0].
    #[arg(long, value_name = "ID")]
    pub domain_id: Option<u16>,
    /// Discover and talk on this host only [default: on when $ROS_LOCALHOST_ONLY=1 or
    /// $ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST].
    #[arg(long)]
    pub localhost_only: bool,
}

impl DdsArgs {
    fn config(&self) -> Result<DdsConfig> {
        let mut d = DdsConfig::from_env()?;
        if let Some(id) = self.domain_id {
            if id > 232 {
                bail!("--domain-id must be 0 … 232 (got {id})");
            }
            d.domain_id = id;
        }
        d.localhost_only |= self.localhost_only;
        Ok(d)
    }
}

/// Topic names, shared by the node and the simulator (relative names resolve in the node's
/// namespace).
#[derive(Debug, Args)]
pub struct TopicArgs {
    /// Scan topic (sensor_msgs/LaserScan; the node takes any beam count, field of view and
    /// mounting).
    #[arg(long, default_value = "scan")]
    pub scan_topic: String,
    /// Odometry topic (nav_msgs/Odometry).
    #[arg(long, default_value = "odom")]
    pub odom_topic: String,
    /// Global plan topic (nav_msgs/Path; the node takes it in any frame TF joins to the
    /// odometry's).
    #[arg(long, default_value = "plan")]
    pub plan_topic: String,
    /// Goal topic (geometry_msgs/PoseStamped; with no plan, the node drives the straight line
    /// to it).
    #[arg(long, default_value = "goal_pose")]
    pub goal_topic: String,
    /// Command topic.
    #[arg(long, default_value = "cmd_vel")]
    pub cmd_topic: String,
}

/// When the node runs its planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TriggerArg {
    /// At the control rate on the newest data (on a robot).
    Timer,
    /// Once per odometry message, after the scan before it (lock-stepped simulation).
    Odometry,
}

/// `ros2 plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Node name (`/namespace/name` puts relative topics in the namespace).
    #[arg(long, default_value = "dyna_lflh")]
    pub name: String,
    #[command(flatten)]
    pub topics: TopicArgs,
    /// Marker topic (visualization_msgs/MarkerArray).
    #[arg(long, default_value = "dyna_lflh/markers")]
    pub markers_topic: String,
    /// Publish geometry_msgs/Twist instead of TwistStamped (Humble-era stacks).
    #[arg(long)]
    pub twist: bool,
    /// Subscribe to scans and odometry reliably instead of with sensor-data QoS (lossless;
    /// for lock-stepped simulation; matches reliable publishers only).
    #[arg(long)]
    pub reliable_inputs: bool,
    /// The robot's base frame.
    #[arg(long, default_value = "base_link")]
    pub base_frame: String,
    /// The LiDAR's pose on the base, `X,Y,YAW` (m, m, rad), instead of reading it from TF.
    #[arg(long, value_name = "X,Y,YAW", allow_hyphen_values = true)]
    pub lidar_pose: Option<String>,
    /// Publish no markers.
    #[arg(long)]
    pub no_markers: bool,
    #[command(flatten)]
    pub node: NodeArgs,
    #[command(flatten)]
    pub dds: DdsArgs,
}

/// The node's planner and its settings, shared by the ROS 2 node and the ROS 1 node (`ros
/// run`).
#[derive(Debug, Args)]
pub struct NodeArgs {
    /// Planner: dyna-lflh:DIR, lflh:DIR, bc:DIR, dwa, log-mppi, mppi or straight.
    #[arg(long)]
    pub planner: String,
    /// Control rate (Hz).
    #[arg(long, default_value_t = 20.0)]
    pub rate: f64,
    /// Stop the robot when the newest scan or odometry is older than this (s).
    #[arg(long, default_value_t = 0.5)]
    pub stale_after: f64,
    /// When the planner runs.
    #[arg(long, value_enum, default_value = "timer")]
    pub trigger: TriggerArg,
    /// With `--trigger odometry`: how long to wait for the scan before an odometry message
    /// before planning with the newest one (s). Long, for lock-step: a lost DDS sample can
    /// take a writer's heartbeat period (1 s in RustDDS) to be repaired.
    #[arg(long, default_value_t = 5.0)]
    pub scan_wait: f64,
    /// Safety check and recovery of learned planners [default: planners.learned.recovery, on].
    #[arg(long, value_enum)]
    pub recovery: Option<OnOff>,
    /// TOML config (planner parameters; see `dyna-lflh config show`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Set one configuration key, e.g. `--set planners.dwa.max_vel_x=0.5` (repeatable;
    /// applied after --config).
    #[arg(long, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Write latency figures (JSON) here on exit.
    #[arg(long, value_name = "FILE")]
    pub stats: Option<PathBuf>,
}

impl NodeArgs {
    /// The configuration (`--config`, `--set`, `--recovery`), the planner's core and the
    /// node's settings, or what is wrong with the flags.
    pub fn core(&self) -> Result<(Config, NodeCore)> {
        if !(self.rate > 0.0 && self.rate.is_finite() && self.rate <= 1000.0) {
            bail!(
                "--rate must be a positive number of Hz up to 1000 (got {})",
                self.rate
            );
        }
        if !(self.stale_after > 0.0 && self.stale_after.is_finite()) {
            bail!(
                "--stale-after must be a positive number of seconds (got {})",
                self.stale_after
            );
        }
        if !(self.scan_wait > 0.0 && self.scan_wait.is_finite()) {
            bail!(
                "--scan-wait must be a positive number of seconds (got {})",
                self.scan_wait
            );
        }
        let mut cfg = Config::from_arg(self.config.as_deref())?;
        for kv in &self.set {
            let (k, v) = kv
                .split_once('=')
                .with_context(|| format!("--set takes KEY=VALUE (got `{kv}`)"))?;
            cfg = cfg.with_setting(k.trim(), v.trim())?;
        }
        if let Some(r) = self.recovery {
            cfg.planners.learned.recovery = r == OnOff::On;
        }
        if self.planner == "expert" {
            bail!(
                "the expert is privileged (it reads the simulator's future); a ROS node cannot run it"
            );
        }
        let factory = planner_factory(&self.planner, &cfg)?;
        let node_cfg = NodeConfig {
            trigger: match self.trigger {
                TriggerArg::Timer => Trigger::Timer,
                TriggerArg::Odometry => Trigger::Odometry,
            },
            rate_hz: self.rate,
            stale_after: self.stale_after,
            lidar: cfg.sim.lidar.clone(),
            scan_wait: self.scan_wait,
        };
        let core = NodeCore::new(factory.make(), node_cfg);
        Ok((cfg, core))
    }

    /// Writes the latency figures to `--stats`, if given.
    pub fn write_stats(&self, l: &lflh_ros::node::LatencyStats) -> Result<()> {
        if let Some(p) = &self.stats {
            write_atomic(p, (serde_json::to_string_pretty(l)? + "\n").as_bytes())?;
        }
        Ok(())
    }
}

/// `ros2 sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Suite.
    #[arg(long, value_enum, default_value = "dynabarn")]
    pub suite: SuiteArg,
    /// DynaBARN world set shipped with the program: `a` or `b` [default: a].
    #[arg(long, value_enum, value_name = "SET", conflicts_with = "worlds")]
    pub set: Option<WorldSetArg>,
    /// DynaBARN world file or directory of Gazebo `.world` files, instead of a shipped set.
    #[arg(long, value_name = "DIR_OR_FILE")]
    pub worlds: Option<PathBuf>,
    /// Keyframe table of the obstacle plugins, for --worlds.
    #[arg(long, value_name = "FILE")]
    pub keyframes: Option<PathBuf>,
    /// Only these world indices, e.g. `0-19,45` [default: every world of the suite; for the
    /// shipped BARN worlds the organisers' test worlds 0, 6, …, 294].
    #[arg(long, value_name = "LIST")]
    pub world_ids: Option<String>,
    /// Trials per world [default: 1; 20 for the arena].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Number of random fields (suite `field`).
    #[arg(long, default_value_t = 20)]
    pub fields: usize,
    /// Run seed (as `eval --seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Lock-step: advance only when the planner has answered each control step with a
    /// TwistStamped stamped at the step's odometry or up to 1 s after it (as `ros2 plan --trigger
    /// odometry` does); the outcome is then `eval`'s. Default: real time.
    #[arg(long)]
    pub lockstep: bool,
    /// Real time: simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Take geometry_msgs/Twist commands instead of TwistStamped (real time only).
    #[arg(long)]
    pub twist: bool,
    /// Node name.
    #[arg(long, default_value = "dyna_lflh_sim")]
    pub name: String,
    #[command(flatten)]
    pub topics: TopicArgs,
    /// How long to wait for a planner (s).
    #[arg(long, default_value_t = 30.0)]
    pub wait: f64,
    /// Lock-step: give up on a step after this long without an answer (s).
    #[arg(long, default_value_t = 10.0)]
    pub give_up_after: f64,
    /// Output directory (episodes.csv, summary.json) [default: runs/ros2/<suite>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The planner's name for summary.json.
    #[arg(long, default_value = "ros2")]
    pub planner_name: String,
    /// TOML config (simulation settings; see `dyna-lflh config show`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub dds: DdsArgs,
}

fn init_logging() {
    let env = env_logger::Env::default()
        .default_filter_or("info,rustdds=error,rustdds::discovery=off,rustdds::network=off,rustdds::dds::pubsub=off,ros2_client=warn,ros2_client::distributions=error");
    let _ = env_logger::Builder::from_env(env)
        .format_timestamp_millis()
        .try_init();
}

/// Runs a `ros2` subcommand.
pub fn run(cmd: &Ros2Command) -> Result<()> {
    init_logging();
    match cmd {
        Ros2Command::Plan(a) => plan(a),
        Ros2Command::Sim(a) => sim(a),
    }
}

fn parse_pose(s: &str) -> Result<Pose2> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--lidar-pose must be X,Y,YAW in m, m, rad (got `{s}`)"))?;
    match v[..] {
        [x, y, yaw] if [x, y, yaw].iter().all(|v| v.is_finite()) => Ok(Pose2::new(x, y, yaw)),
        _ => bail!("--lidar-pose must be three finite numbers X,Y,YAW (got `{s}`)"),
    }
}

fn plan(a: &PlanArgs) -> Result<()> {
    let (cfg, core) = a.node.core()?;
    let lidar_mount = a.lidar_pose.as_deref().map(parse_pose).transpose()?;
    let dds = a.dds.config()?;
    let parameters = lflh_ros2::params::from_toml(&cfg.to_toml(), &["planners", "sim"])?
        .into_iter()
        .filter(|(k, _)| k.starts_with("planners.") || k.starts_with("sim.lidar."))
        .collect();
    let pcfg = PlanNodeConfig {
        name: a.name.clone(),
        topics: PlanTopics {
            scan: a.topics.scan_topic.clone(),
            odom: a.topics.odom_topic.clone(),
            plan: a.topics.plan_topic.clone(),
            goal: a.topics.goal_topic.clone(),
            cmd_vel: a.topics.cmd_topic.clone(),
            markers: a.markers_topic.clone(),
        },
        stamped: !a.twist,
        reliable_inputs: a.reliable_inputs,
        base_frame: a.base_frame.clone(),
        lidar_mount,
        markers: !a.no_markers,
        parameters,
        ..PlanNodeConfig::default()
    };
    let shutdown = lflh_ros2::on_interrupt()?;
    let run = run_plan_node(&dds, pcfg, core, shutdown)?;
    let l = &run.latency;
    log::info!(
        "{} commands planned, {} stops; scan arrival to command: median {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        l.planned,
        l.stops,
        l.median_ms,
        l.p99_ms,
        l.max_ms
    );
    a.node.write_stats(l)
}

fn sim(a: &SimArgs) -> Result<()> {
    let cfg = Config::from_arg(a.config.as_deref())?;
    if !(a.speed > 0.0 && a.speed.is_finite()) {
        bail!("--speed must be positive (got {})", a.speed);
    }
    if a.lockstep && a.twist {
        bail!("--lockstep needs stamped commands (TwistStamped): drop --twist");
    }
    if !(a.wait > 0.0 && a.wait.is_finite() && a.give_up_after > 0.0 && a.give_up_after.is_finite())
    {
        bail!("--wait and --give-up-after must be positive numbers of seconds");
    }
    let trials = a.trials.unwrap_or(match a.suite {
        SuiteArg::Arena => default_trials(SuiteArg::Arena),
        _ => 1,
    });
    let eval_args = EvalArgs {
        set: a.set,
        keyframes: a.keyframes.clone(),
        trials: Some(trials),
        fields: a.fields,
        seed: a.seed,
        ..EvalArgs::for_suite(a.suite, a.worlds.clone(), a.config.clone())
    };
    crate::eval::check_limits(&eval_args)?;
    let suite = build_suite(&eval_args, &cfg)?;
    let mut specs = suite.episodes(trials);
    let select = EvalArgs {
        world_ids: a.world_ids.clone(),
        ..eval_args.clone()
    };
    if let Some(ids) = crate::eval::selected_world_ids(&select)? {
        specs.retain(|s| ids.contains(&suite.world_index(s.world)));
        if specs.is_empty() {
            bail!(
                "--world-ids {} selects no world of the suite ({} worlds, indices {})",
                a.world_ids.as_deref().unwrap_or(""),
                suite.world_count(),
                crate::eval::index_range(&suite)
            );
        }
    }
    let dds = a.dds.config()?;
    let scfg = Ros2SimConfig {
        name: a.name.clone(),
        lockstep: a.lockstep,
        stamped: !a.twist,
        topics: SimTopics {
            scan: a.topics.scan_topic.clone(),
            odom: a.topics.odom_topic.clone(),
            plan: a.topics.plan_topic.clone(),
            goal: a.topics.goal_topic.clone(),
            cmd_vel: a.topics.cmd_topic.clone(),
            ..SimTopics::default()
        },
        wait_for_planner: a.wait,
        give_up_after: a.give_up_after,
        speed: a.speed,
        ..Ros2SimConfig::default()
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/ros2/{}", suite.name)));
    let mut node = Ros2Sim::connect(&dds, scfg)?;
    node.wait_for_planner()?;
    eprintln!(
        "ros2 sim: suite {} · {} episodes · seed {} · {} · domain {}{}",
        suite.name,
        specs.len(),
        a.seed,
        if a.lockstep { "lock-step" } else { "real time" },
        dds.domain_id,
        if dds.localhost_only {
            " (this host only)"
        } else {
            ""
        }
    );
    let bar = crate::output::progress_bar(
        false,
        specs.len() as u64,
        "{spinner} [{elapsed_precise}] [{bar:36}] {pos}/{len} episodes · {msg}",
    );
    let mut successes = 0usize;
    let mut done = 0usize;
    let mut trips: Vec<f64> = Vec::new();
    let r = run_suite(
        &mut node,
        &suite,
        &specs,
        &cfg.sim,
        a.seed,
        trials,
        &a.planner_name,
        &out,
        |e| {
            done += 1;
            successes += (e.row.outcome == lflh_sim::Outcome::Success) as usize;
            if let Some(rt) = &e.round_trip {
                trips.push(rt.median_ms);
            }
            bar.set_message(format!("success {:.2}", successes as f64 / done as f64));
            bar.inc(1);
        },
    );
    bar.finish_and_clear();
    let r = r?;
    println!("{}", summary_table(&r.summary));
    let sim_s: f64 = r.rows.iter().map(|x| x.time_s).sum();
    eprintln!(
        "{} episodes, {} control steps in {:.1} s wall ({:.1} simulated s per wall s){}; results in {}",
        r.rows.len(),
        r.control_steps,
        r.wall_s,
        sim_s / r.wall_s.max(1e-9),
        if trips.is_empty() {
            String::new()
        } else {
            lflh_core::stats::sort(&mut trips);
            format!(
                "; odometry to its command: median of episodes' medians {:.2} ms",
                lflh_core::stats::quantile_sorted(&trips, 0.5).unwrap_or(f64::NAN)
            )
        },
        out.display()
    );
    Ok(())
}

/// `bench ros2`: each planner as the node against the lock-stepped simulator on DynaBARN set
/// A, in this process, over DDS on the loopback interface (domain `$ROS_DOMAIN_ID`, else 0).
pub fn bench(
    planners: &[String],
    cycles: u64,
    figures: &mut serde_json::Map<String, serde_json::Value>,
) -> Result<()> {
    init_logging();
    if !(1..=1_000_000).contains(&cycles) {
        bail!("--cycles must be 1 … 1000000 (got {cycles})");
    }
    let cfg = Config::default();
    let suite = build_suite(&EvalArgs::for_suite(SuiteArg::Dynabarn, None, None), &cfg)?;
    let specs = suite.episodes(1);
    let mut dds = DdsConfig::from_env()?;
    dds.localhost_only = true;
    println!(
        "ROS 2 node over DDS (loopback, domain {}), lock-stepped DynaBARN set A, >= {cycles} control cycles each:",
        dds.domain_id
    );
    println!(
        "{:<28} {:>7} {:>22} {:>22}",
        "planner", "cycles", "scan -> command p50/p99", "round trip p50/p99"
    );
    for name in planners {
        let factory = planner_factory(name, &cfg)?;
        let node_cfg = NodeConfig {
            trigger: Trigger::Odometry,
            lidar: cfg.sim.lidar.clone(),
            ..NodeConfig::default()
        };
        let core = NodeCore::new(factory.make(), node_cfg);
        let b = lflh_ros2::bench::latency(&dds, core, &suite, &specs, &cfg.sim, cycles)?;
        let (l, r) = (&b.scan_to_command, &b.round_trip);
        println!(
            "{:<28} {:>7} {:>11.3} / {:>6.3} ms {:>11.3} / {:>6.3} ms",
            name, b.cycles, l.median_ms, l.p99_ms, r.median_ms, r.p99_ms
        );
        figures.insert(format!("ros2_{name}"), serde_json::to_value(&b)?);
    }
    Ok(())
}
