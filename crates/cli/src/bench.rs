//! `dyna-lflh bench`: speed figures, measured on one core unless said otherwise.
//!
//! Each figure is the median of several repetitions of a fixed, seeded workload, so a run
//! reports ratios (culled vs unculled ray casting) measured under the same conditions.

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::Motion;
use lflh_core::rng::rng_for;
use lflh_core::{Circle, Lidar, LidarSpec, Pose2, Scene, Twist, Vec2};
use lflh_planners::straight::StraightPlanner;
use lflh_planners::{LocalPlanner, Observation};
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::{SimConfig, run_episode};
use rand::RngExt;
use std::time::Instant;

/// What to measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchWhat {
    /// Everything below except `instructions`.
    All,
    /// LiDAR scans per second against 10, 20 and 50 discs.
    Lidar,
    /// Simulated seconds per wall second of DynaBARN episodes.
    Episode,
    /// Control-cycle time of DWA, Log-MPPI and MPPI.
    Planners,
    /// Hallucination decoder: forward + backward per window with 1 and 10 obstacles.
    Decoder,
    /// Hallucination training throughput (windows per second).
    Halluc,
    /// Learned planner: network + safety check per control step; data loader throughput.
    Learned,
    /// Instructions per call of each hot kernel (counted under valgrind, so independent of
    /// the machine's load) beside its wall time. Needs `valgrind` on the PATH.
    Instructions,
    /// The ROS 2 node over DDS on this host (not in `all`): from a scan's arrival to its
    /// command, and the simulator's round trip, over `--cycles` lock-stepped control cycles
    /// of DynaBARN set A, for each `--planner`.
    Ros2,
}

/// A hot kernel with a fixed, seeded workload: one call is what `bench instructions` counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Kernel {
    /// One 720-beam scan against 20 discs.
    Lidar,
    /// One DWA control cycle (costmap update, maps, rollouts), in turn each of the cycles of
    /// the first 10 s of DWA driving world 45 (the cycles `bench planners` times).
    Dwa,
    /// One Log-MPPI control cycle (2496 × 300 rollouts) at the start of world 45.
    LogMppi,
    /// One MPPI control cycle (Gaussian noise).
    Mppi,
    /// One decoder solve + implicit backward (one obstacle touching the plan).
    Decoder,
    /// One learned-planner control step (Dyna-LfLH, L = 5: network + safety check).
    Learned,
}

/// Arguments of `dyna-lflh bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum, default_value = "all")]
    pub what: BenchWhat,
    /// Repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Also write the figures as JSON here.
    #[arg(long, value_name = "FILE")]
    pub json: Option<std::path::PathBuf>,
    /// Run only this kernel, `--calls` times, and print nothing (what `bench instructions`
    /// runs under valgrind).
    #[arg(long, value_enum, hide = true)]
    pub kernel: Option<Kernel>,
    /// Calls of `--kernel`.
    #[arg(long, default_value_t = 1, hide = true)]
    pub calls: usize,
    /// `ros2`: the planners to measure (repeatable; `dyna-lflh:DIR` for a trained one).
    #[arg(long = "planner", value_name = "NAME", default_value = "dwa")]
    pub planners: Vec<String>,
    /// `ros2`: control cycles per planner.
    #[arg(long, default_value_t = 1000)]
    pub cycles: u64,
}

/// The median of repeated measurements (`lflh_core::stats`: the upper middle value; NaN for
/// none).
fn median(mut v: Vec<f64>) -> f64 {
    lflh_core::stats::median(&mut v).unwrap_or(f64::NAN)
}

/// Random scenes of `n` discs of radius 0.5 m in a 12 × 12 m square around the sensor (none
/// closer than 0.8 m), each with a random sensor heading: the kind of scene the training-data
/// renderer and the simulator see.
fn scenes(n: usize, count: usize) -> Vec<(Pose2, Scene)> {
    let mut rng = rng_for(42, &[n as u64]);
    (0..count)
        .map(|_| {
            let mut s = Scene::default();
            while s.circles.len() < n {
                let p = Vec2::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
                if p.norm() > 0.8 {
                    s.circles.push(Circle::new(p, 0.5));
                }
            }
            (
                Pose2::new(
                    0.0,
                    0.0,
                    rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                ),
                s,
            )
        })
        .collect()
}

fn scans_per_second(lidar: &Lidar, scenes: &[(Pose2, Scene)], culled: bool, reps: usize) -> f64 {
    let mut out = vec![0f32; lidar.spec().beams];
    let mut rates = Vec::new();
    for _ in 0..reps {
        let start = Instant::now();
        let mut k = 0usize;
        // At least 0.3 s per repetition so that timer noise does not matter.
        while start.elapsed().as_secs_f64() < 0.3 {
            for (pose, scene) in scenes {
                if culled {
                    lidar.cast(pose, scene, &mut out);
                } else {
                    lidar.cast_unculled(pose, scene, &mut out);
                }
                std::hint::black_box(&out);
                k += 1;
            }
        }
        rates.push(k as f64 / start.elapsed().as_secs_f64());
    }
    median(rates)
}

fn world_45() -> Result<(lflh_sim::dynabarn::WorldFile, Vec<Vec2>)> {
    let wf = lflh_sim::bundle::world(lflh_sim::bundle::WorldSet::A, 45)?;
    let global = wf.global_path(&DynaBarnTask::default(), &Default::default())?;
    Ok((wf, global))
}

/// Mean planner time per control cycle over the first `seconds` of a DynaBARN episode
/// (world 45, 13 obstacles), on a pool of `threads` threads.
fn cycle_time(
    make: &(dyn Fn() -> Box<dyn LocalPlanner> + Sync),
    seconds: f64,
    threads: usize,
) -> Result<(f64, u32)> {
    let (wf, global) = world_45()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| {
        let mut rng = rng_for(0, &[]);
        let (mut world, _) = wf.instantiate(&DynaBarnTask::default(), &global, &mut rng);
        world.task.time_limit = seconds;
        let mut p = make();
        let r = run_episode(world, p.as_mut(), &SimConfig::default(), &mut rng, None)?;
        Ok((
            r.planner_seconds / r.planner_calls.max(1) as f64,
            r.planner_calls,
        ))
    })
}

fn planners(figures: &mut serde_json::Map<String, serde_json::Value>) -> Result<()> {
    use lflh_planners::dwa::{DwaConfig, DwaPlanner};
    use lflh_planners::mppi::{MppiConfig, MppiPlanner};
    let all = rayon::current_num_threads();
    println!(
        "Planner control cycle (costmap update + optimisation), DynaBARN world 45, first seconds of an episode:"
    );
    let (t, n) = cycle_time(&|| Box::new(DwaPlanner::new(DwaConfig::default())), 10.0, 1)?;
    println!(
        "  dwa       1 thread : {:8.3} ms per cycle ({n} cycles; 12 × 40 samples + 40 rotations)",
        1e3 * t
    );
    figures.insert("dwa_ms_per_cycle_1_thread".into(), (1e3 * t).into());
    let steps = {
        let c = MppiConfig::default();
        c.samples as f64 * (c.horizon * c.rate_hz).round()
    };
    for (name, log) in [("log-mppi", true), ("mppi", false)] {
        for threads in [1, all] {
            let (t, n) = cycle_time(
                &|| Box::new(MppiPlanner::new(MppiConfig::default(), log)),
                3.0,
                threads,
            )?;
            println!(
                "  {name:<9} {threads} thread{}: {:8.1} ms per cycle, {:6.1} M rollout steps/s ({n} cycles of 2496 × 300)",
                if threads == 1 { " " } else { "s" },
                1e3 * t,
                steps / t / 1e6
            );
            figures.insert(
                format!("{name}_ms_per_cycle_{threads}_threads"),
                (1e3 * t).into(),
            );
            figures.insert(
                format!("{name}_rollout_steps_per_s_{threads}_threads"),
                (steps / t).into(),
            );
        }
    }
    Ok(())
}

struct Still;
impl LocalPlanner for Still {
    fn name(&self) -> &str {
        "still"
    }
    fn plan(&mut self, _: &Observation) -> Twist {
        Twist::ZERO
    }
}

/// The start of world 45 as a planner sees it: a scan of the first instant, odometry at
/// rest, the global path and the goal.
struct Situation {
    scan: lflh_core::Scan,
    pose: Pose2,
    path: Vec<Vec2>,
    goal: Vec2,
}

impl Situation {
    fn world_45() -> Result<Self> {
        let (wf, global) = world_45()?;
        let mut rng = rng_for(1, &[]);
        let (world, _) = wf.instantiate(&DynaBarnTask::default(), &global, &mut rng);
        let lidar = Lidar::new(LidarSpec::default());
        let mut scene = Scene::default();
        world.fill_scene(&mut scene);
        let mut scan = lflh_core::Scan::empty(lidar.spec());
        lidar.cast(
            &lidar.spec().sensor_pose(&world.task.start),
            &scene,
            &mut scan.ranges,
        );
        Ok(Situation {
            scan,
            pose: world.task.start,
            path: global,
            goal: world.task.goal,
        })
    }

    fn observation(&self) -> Observation<'_> {
        Observation {
            time: 0.0,
            scan: &self.scan,
            odom: lflh_planners::Odometry {
                pose: self.pose,
                twist: Twist::ZERO,
            },
            global_path: &self.path,
            goal: self.goal,
        }
    }
}

/// A kernel's workload, set up; each call of the closure is one call of the kernel.
fn kernel_workload(k: Kernel) -> Result<Box<dyn FnMut()>> {
    use lflh_planners::dwa::{DwaConfig, DwaPlanner};
    use lflh_planners::mppi::{MppiConfig, MppiPlanner};
    Ok(match k {
        Kernel::Lidar => {
            let lidar = Lidar::new(LidarSpec {
                noise_std: 0.0,
                ..LidarSpec::default()
            });
            let sc = scenes(20, 64);
            let mut out = vec![0f32; lidar.spec().beams];
            let mut i = 0;
            Box::new(move || {
                let (pose, scene) = &sc[i % sc.len()];
                lidar.cast(pose, scene, &mut out);
                std::hint::black_box(&out);
                i += 1;
            })
        }
        Kernel::Dwa => {
            // The situations of an episode, not only its start: near obstacles the outline
            // checks and the distance maps cost most.
            let (seen, path, goal) = dwa_episode_observations()?;
            let mut p = DwaPlanner::new(DwaConfig::default());
            let mut i = 0;
            Box::new(move || {
                if i % seen.len() == 0 {
                    p.reset();
                }
                let (time, scan, odom) = &seen[i % seen.len()];
                let obs = Observation {
                    time: *time,
                    scan,
                    odom: *odom,
                    global_path: &path,
                    goal,
                };
                std::hint::black_box(p.plan(&obs));
                i += 1;
            })
        }
        Kernel::LogMppi | Kernel::Mppi => {
            let sit = Situation::world_45()?;
            let mut p = MppiPlanner::new(MppiConfig::default(), k == Kernel::LogMppi);
            Box::new(move || {
                std::hint::black_box(p.plan(&sit.observation()));
            })
        }
        Kernel::Decoder => {
            use lflh_learn::decoder::Decoder;
            let data = bench_windows()?;
            let dec = Decoder::new(Default::default());
            let mut rng = rng_for(7, &[1]);
            let problems: Vec<_> = data
                .iter()
                .step_by(4)
                .take(64)
                .map(|p| {
                    let obs = touching_obstacles(p, 1, &mut rng);
                    let up: Vec<[f64; 2]> = (0..p.refs.len())
                        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
                        .collect();
                    (p.refs.to_vec(), obs, up)
                })
                .collect();
            let mut i = 0;
            Box::new(move || {
                let (r, o, up) = &problems[i % problems.len()];
                if let Ok(sol) = dec.solve(r, o) {
                    std::hint::black_box(dec.backward(o, &sol, up).ok());
                }
                i += 1;
            })
        }
        Kernel::Learned => {
            use lflh_learn::planner::net::Method;
            let sit = Situation::world_45()?;
            let mut p = untrained_planner(Method::DynaLflh, 5);
            for _ in 0..8 {
                p.on_scan(&sit.scan);
            }
            Box::new(move || {
                std::hint::black_box(p.plan(&sit.observation()));
            })
        }
    })
}

/// What DWA saw at each control cycle of the first 10 s of world 45 (time, scan, odometry),
/// with the global path and goal: the episode `bench planners` times.
#[allow(clippy::type_complexity)]
fn dwa_episode_observations() -> Result<(
    Vec<(f64, lflh_core::Scan, lflh_planners::Odometry)>,
    Vec<Vec2>,
    Vec2,
)> {
    use lflh_planners::dwa::{DwaConfig, DwaPlanner};
    struct Recording {
        dwa: DwaPlanner,
        seen: Vec<(f64, lflh_core::Scan, lflh_planners::Odometry)>,
    }
    impl LocalPlanner for Recording {
        fn name(&self) -> &str {
            "dwa"
        }
        fn plan(&mut self, obs: &Observation) -> Twist {
            self.seen.push((obs.time, obs.scan.clone(), obs.odom));
            self.dwa.plan(obs)
        }
    }
    let (wf, global) = world_45()?;
    let mut rng = rng_for(0, &[]);
    let (mut world, _) = wf.instantiate(&DynaBarnTask::default(), &global, &mut rng);
    world.task.time_limit = 10.0;
    let goal = world.task.goal;
    let mut rec = Recording {
        dwa: DwaPlanner::new(DwaConfig::default()),
        seen: Vec::new(),
    };
    run_episode(world, &mut rec, &SimConfig::default(), &mut rng, None)?;
    anyhow::ensure!(!rec.seen.is_empty(), "DWA saw nothing in world 45");
    Ok((rec.seen, global, goal))
}

/// A deployed learned planner with seeded, untrained weights (its speed does not depend on
/// them) and history `l`.
fn untrained_planner(
    method: lflh_learn::planner::net::Method,
    l: usize,
) -> lflh_learn::planner::deploy::LearnedPlanner {
    use lflh_learn::planner::deploy::{DeployConfig, LearnedPlanner, NetSpec};
    use lflh_learn::planner::net::PlannerNet;
    let net = PlannerNet::seeded(method, 720, 0, &lflh_learn::Device::default()).fast();
    let spec = NetSpec {
        history: l,
        scan_rate_hz: 10.0,
        clip: 5.0,
        beams: 720,
        velocity_input: false,
        risk: None,
    };
    LearnedPlanner::new(
        "bench",
        std::sync::Arc::new(net),
        spec,
        DeployConfig::default(),
    )
}

/// What a robot at the start of `world` is handed after `scans` (the last one current).
fn start_observation<'a>(
    world: &lflh_sim::world::World,
    scans: &'a [lflh_core::Scan],
    global: &'a [Vec2],
) -> Observation<'a> {
    Observation {
        time: 0.2,
        scan: &scans[scans.len() - 1],
        odom: lflh_planners::Odometry {
            pose: world.task.start,
            twist: Twist::ZERO,
        },
        global_path: global,
        goal: world.task.goal,
    }
}

/// The default deployed network (the patch encoder with the risk head, untrained weights):
/// its network alone, one pass (and its arithmetic rate: multiply–adds of its dense layers)
/// and with the mirror average's second pass, and the whole control step with the mirror
/// average.
fn default_network(
    figures: &mut serde_json::Map<String, serde_json::Value>,
    reps: usize,
    scans: &[lflh_core::Scan],
    world: &lflh_sim::world::World,
    global: &[lflh_core::Vec2],
) -> Result<()> {
    use lflh_learn::planner::deploy::{DeployConfig, LearnedPlanner, NetSpec, RiskSpec};
    use lflh_learn::planner::net::PlannerNet;
    use lflh_learn::planner::train::PlannerTrainConfig;
    let cfg = PlannerTrainConfig::default();
    let d = &cfg.dataset;
    let net = PlannerNet::seeded_with(
        cfg.method,
        720,
        cfg.arch(),
        0,
        &lflh_learn::Device::default(),
    )
    .fast();
    let scaled: Vec<Vec<f32>> = scans[scans.len() - d.history..]
        .iter()
        .map(|s| s.ranges.iter().map(|&r| r.min(5.0) / 5.0).collect())
        .collect();
    let mirrored: Vec<Vec<f32>> = scaled
        .iter()
        .map(|s| s.iter().rev().copied().collect())
        .collect();
    let a: Vec<&[f32]> = scaled.iter().map(Vec::as_slice).collect();
    let b: Vec<&[f32]> = mirrored.iter().map(Vec::as_slice).collect();
    let (ga, gb) = ([1.0f32, 0.0], [1.0f32, -0.0]);
    let time = |f: &mut dyn FnMut()| {
        let mut times = Vec::new();
        for _ in 0..reps {
            let n = 2000;
            let start = Instant::now();
            for _ in 0..n {
                f();
            }
            times.push(start.elapsed().as_secs_f64() / n as f64);
        }
        median(times) * 1e6
    };
    let one = time(&mut || {
        std::hint::black_box(net.outputs(&a, &ga));
    });
    let net_macs = net.multiply_adds(d.history, 720);
    let pair = time(&mut || {
        std::hint::black_box(net.outputs_pair((&a, &ga), (&b, &gb)));
    });
    let two = time(&mut || {
        std::hint::black_box((net.outputs(&a, &ga), net.outputs(&b, &gb)));
    });
    let spec = NetSpec {
        history: d.history,
        scan_rate_hz: d.scan_rate_hz,
        clip: d.clip,
        beams: 720,
        velocity_input: d.velocity_input,
        risk: Some(RiskSpec {
            bins: d.risk_bins,
            horizon: d.risk_horizon,
            levels: d.risk_levels,
        }),
    };
    let net = std::sync::Arc::new(net);
    let make = || {
        let mut p =
            LearnedPlanner::new("bench", net.clone(), spec.clone(), DeployConfig::default());
        for s in scans {
            p.on_scan(s);
        }
        p
    };
    let mut p = make();
    let obs = start_observation(world, scans, global);
    let step = time(&mut || {
        std::hint::black_box(p.plan(&obs));
    });
    // Eight planners in lock-step, as the closed-loop selection runs its episodes: the head
    // layer applied to their sixteen passes together (read once per four).
    let mut group: Vec<LearnedPlanner> = (0..8).map(|_| make()).collect();
    let group_obs = [obs; 8];
    let lockstep = time(&mut || {
        let mut refs: Vec<&mut LearnedPlanner> = group.iter_mut().collect();
        std::hint::black_box(lflh_learn::planner::deploy::plan_many(
            &mut refs, &group_obs,
        ));
    }) / 8.0;
    println!(
        "  default network (patch encoder, {}×{} risk head), network only: one pass {one:.1} µs ({:.1} GFLOP/s), with the mirror average's second pass {two:.1} µs as two passes, {pair:.1} µs in one sweep ({:.2}×)",
        d.risk_bins[0],
        d.risk_bins[1],
        2.0 * net_macs as f64 / one / 1e3,
        two / pair
    );
    println!(
        "  default planner (that network, mirror average, safety check): {step:8.1} µs per control step"
    );
    println!(
        "  the same, eight planners in lock-step (the closed-loop selection): {lockstep:8.1} µs per planner and step ({:.2}×)",
        step / lockstep
    );
    figures.insert("default_planner_lockstep_us".into(), lockstep.into());
    figures.insert("default_net_one_pass_us".into(), one.into());
    figures.insert("default_net_mirror_two_passes_us".into(), two.into());
    figures.insert("default_net_mirror_one_sweep_us".into(), pair.into());
    figures.insert(
        "default_net_gflops".into(),
        (2.0 * net_macs as f64 / one / 1e3).into(),
    );
    figures.insert("default_planner_step_us".into(), step.into());
    // The machine's attainable rate, for comparison: the training backend's matrix product
    // (FMA kernels, every core).
    let gemm = lflh_learn::planner::train::backend_matmul_gflops(
        1024,
        reps.max(3),
        &lflh_learn::Device::default(),
    );
    println!(
        "  reference: the training backend's 1024 × 1024 f32 matrix product, all cores: {gemm:.1} GFLOP/s"
    );
    figures.insert("backend_matmul_gflops".into(), gemm.into());
    Ok(())
}

/// Instructions executed by `bench --kernel k --calls n` under valgrind (one thread).
fn count_instructions(exe: &std::path::Path, k: Kernel, n: usize) -> Result<u64> {
    let name = k
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let out = std::process::Command::new("valgrind")
        .args([
            "--tool=cachegrind",
            "--cache-sim=no",
            "--cachegrind-out-file=/dev/null",
        ])
        .arg(exe)
        .args(["bench", "--kernel", &name, "--calls", &n.to_string()])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .context("cannot run valgrind (instruction counts need it on the PATH)")?;
    let err = String::from_utf8_lossy(&out.stderr);
    anyhow::ensure!(
        out.status.success(),
        "valgrind on kernel {name} failed: {}",
        err.lines().rev().take(5).collect::<Vec<_>>().join(" | ")
    );
    instruction_count(&err)
        .with_context(|| format!("no instruction count in valgrind's output for {name}"))
}

/// The total of cachegrind's summary line `==PID== I   refs:      1,234,567`.
fn instruction_count(stderr: &str) -> Option<u64> {
    let line = stderr.lines().find(|l| {
        l.split_once("I")
            .is_some_and(|(_, rest)| rest.trim_start().starts_with("refs:"))
    })?;
    let digits: String = line
        .rsplit(':')
        .next()?
        .chars()
        .filter(|c| c.is_ascii_digit())
        .collect();
    digits.parse().ok()
}

/// `bench instructions`: per kernel, instructions per call from two counted runs (their
/// difference removes the start-up and set-up), and the wall time per call on one core.
fn instructions(
    figures: &mut serde_json::Map<String, serde_json::Value>,
    reps: usize,
) -> Result<()> {
    let exe = std::env::current_exe().context("cannot find this program's own path")?;
    println!(
        "Hot kernels, one thread: instructions per call (valgrind; the same on a busy machine) and wall time per call:"
    );
    println!(
        "{:<10} {:>16} {:>14} {:>10}",
        "kernel", "instructions", "wall µs", "calls"
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    for k in Kernel::value_variants() {
        // Enough calls that the counted difference dwarfs any set-up noise, few enough that
        // valgrind (≈ 50× slower) stays quick.
        let calls = match k {
            Kernel::LogMppi | Kernel::Mppi => 3,
            Kernel::Dwa => 100,
            Kernel::Decoder | Kernel::Learned => 200,
            Kernel::Lidar => 500,
        };
        let a = count_instructions(&exe, *k, 1)?;
        let b = count_instructions(&exe, *k, 1 + calls)?;
        let per_call = b.saturating_sub(a) as f64 / calls as f64;
        let wall = pool.install(|| -> Result<f64> {
            let mut f = kernel_workload(*k)?;
            f();
            let mut times = Vec::new();
            for _ in 0..reps {
                let start = Instant::now();
                for _ in 0..calls {
                    f();
                }
                times.push(start.elapsed().as_secs_f64() / calls as f64);
            }
            Ok(median(times))
        })?;
        let name = k
            .to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default();
        println!(
            "{name:<10} {per_call:>16.0} {:>14.1} {calls:>10}",
            wall * 1e6
        );
        figures.insert(format!("instructions_per_call_{name}"), per_call.into());
        figures.insert(format!("wall_us_per_call_{name}"), (wall * 1e6).into());
    }
    println!(
        "(Under valgrind the vectorised kernels run their AVX2 build: valgrind hides AVX-512.)"
    );
    Ok(())
}

/// Runs `dyna-lflh bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(k) = args.kernel {
        let mut f = kernel_workload(k)?;
        for _ in 0..args.calls {
            f();
        }
        return Ok(());
    }
    let reps = args.reps.max(1);
    let mut figures = serde_json::Map::new();
    if matches!(args.what, BenchWhat::All | BenchWhat::Lidar) {
        let lidar = Lidar::new(LidarSpec {
            noise_std: 0.0,
            ..LidarSpec::default()
        });
        println!("LiDAR, 720 beams over 270°, discs r = 0.5 m in a 12 × 12 m square, one core:");
        println!(
            "{:>6} {:>16} {:>16} {:>8}",
            "discs", "culled scans/s", "every beam", "speed-up"
        );
        for n in [10usize, 20, 50] {
            let sc = scenes(n, 256);
            let c = scans_per_second(&lidar, &sc, true, reps);
            let u = scans_per_second(&lidar, &sc, false, reps);
            println!("{n:>6} {c:>16.0} {u:>16.0} {:>7.1}x", c / u);
            figures.insert(format!("lidar_scans_per_s_{n}_discs"), c.into());
            figures.insert(format!("lidar_unculled_scans_per_s_{n}_discs"), u.into());
        }
        // Throughput with every core busy (training renders scans on all cores).
        let sc = scenes(20, 256);
        let threads = rayon::current_num_threads();
        let start = Instant::now();
        let total: usize = rayon::broadcast(|_| {
            let mut out = vec![0f32; lidar.spec().beams];
            let mut k = 0;
            while start.elapsed().as_secs_f64() < 1.0 {
                for (pose, scene) in &sc {
                    lidar.cast(pose, scene, &mut out);
                    k += 1;
                }
            }
            k
        })
        .into_iter()
        .sum();
        let all = total as f64 / start.elapsed().as_secs_f64();
        println!("{:>6} {all:>16.0} scans/s on {threads} threads", 20);
        figures.insert("lidar_scans_per_s_20_discs_all_threads".into(), all.into());
    }
    if matches!(args.what, BenchWhat::All | BenchWhat::Episode) {
        let (wf, global) = world_45()?;
        let sim = SimConfig::default();
        println!(
            "DynaBARN world 45 ({} obstacles), 100 Hz physics, 50 Hz LiDAR, 20 Hz planner, one core:",
            wf.obstacles.len()
        );
        for planner in ["straight", "still"] {
            let mut rates = Vec::new();
            let mut sim_time = 0.0;
            for rep in 0..reps {
                let mut rng = rng_for(rep as u64, &[]);
                let (world, _) = wf.instantiate(&DynaBarnTask::default(), &global, &mut rng);
                let mut p: Box<dyn LocalPlanner> = if planner == "straight" {
                    Box::new(StraightPlanner::default())
                } else {
                    Box::new(Still)
                };
                let start = Instant::now();
                let r = run_episode(world, p.as_mut(), &sim, &mut rng, None)?;
                rates.push(r.time / start.elapsed().as_secs_f64());
                sim_time = r.time;
            }
            let m = median(rates);
            println!(
                "  planner {planner:<9} {m:>10.0} simulated s per wall s (episode of {sim_time:.1} s)"
            );
            figures.insert(format!("episode_sim_s_per_wall_s_{planner}"), m.into());
        }
        // A field of 50 moving discs, to show how the loop scales with obstacle count.
        let mut rng = rng_for(5, &[]);
        // Discs bounce inside a 20 × 20 m box around the robot, which stands 1 m outside it.
        let (lo, hi) = (Vec2::new(-10.0, -10.0), Vec2::new(10.0, 10.0));
        let discs: Vec<ScriptedDisc> = (0..50)
            .map(|_| ScriptedDisc {
                radius: 0.5,
                motion: Motion::Bouncing {
                    p0: Vec2::new(rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0)),
                    v: Vec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)),
                    lo,
                    hi,
                },
            })
            .collect();
        let arena = lflh_sim::arena::ArenaConfig::default();
        let path = arena.global_path(&Default::default())?;
        let mut world = arena.instantiate(0, &path)?;
        world.walls.clear();
        world.field = ObstacleField::new(discs, None);
        world.task.start = Pose2::new(11.5, 0.0, std::f64::consts::PI);
        world.task.time_limit = 20.0;
        let start = Instant::now();
        let r = run_episode(world, &mut Still, &sim, &mut rng, None)?;
        let m = r.time / start.elapsed().as_secs_f64();
        println!("  50 moving discs, planner still: {m:>10.0} simulated s per wall s");
        figures.insert("episode_sim_s_per_wall_s_50_discs".into(), m.into());
    }
    if matches!(args.what, BenchWhat::All | BenchWhat::Planners) {
        planners(&mut figures)?;
    }
    if matches!(args.what, BenchWhat::All | BenchWhat::Decoder) {
        decoder(&mut figures, reps)?;
    }
    if matches!(args.what, BenchWhat::All | BenchWhat::Halluc) {
        halluc(&mut figures)?;
    }
    if matches!(args.what, BenchWhat::All | BenchWhat::Learned) {
        learned(&mut figures, reps)?;
    }
    if args.what == BenchWhat::Instructions {
        instructions(&mut figures, reps)?;
    }
    if args.what == BenchWhat::Ros2 {
        crate::ros2::bench(&args.planners, args.cycles, &mut figures)?;
    }
    if let Some(p) = &args.json {
        crate::output::write_atomic(p, serde_json::to_string_pretty(&figures)?.as_bytes())?;
    }
    Ok(())
}

/// Plan windows of a generated open-space recording (2 minutes, seed 0).
fn bench_windows() -> Result<Vec<lflh_learn::halluc::data::Prepared>> {
    let rec = lflh_core::explore::explore(
        &Default::default(),
        &Default::default(),
        120.0,
        0,
        &mut |_| {},
    )?;
    Ok(lflh_core::plan::windows(&rec)
        .map(|w| lflh_learn::halluc::data::Prepared::new(&w, 0.1))
        .collect())
}

/// Obstacles that touch the plan: circles of radius 0.5 whose centres sit 0.8–1.2 m to
/// either side of a random reference point, half of them moving at up to 1 m/s, so that the
/// collision terms are active (inactive obstacles would make the solve trivially cheap).
fn touching_obstacles(
    p: &lflh_learn::halluc::data::Prepared,
    n: usize,
    rng: &mut lflh_core::rng::Rng,
) -> Vec<lflh_learn::decoder::Obstacle> {
    use lflh_learn::decoder::{Obstacle, Shape};
    (0..n)
        .map(|i| {
            let j = rng.random_range(2..15);
            let (a, b) = (p.refs[j - 1], p.refs[j + 1]);
            let t = [b[0] - a[0], b[1] - a[1]];
            let len = t[0].hypot(t[1]).max(1e-6);
            let side = if i % 2 == 0 { 1.0 } else { -1.0 };
            let off = side * rng.random_range(0.8..1.2);
            let c = [
                p.refs[j][0] - t[1] / len * off,
                p.refs[j][1] + t[0] / len * off,
            ];
            let v = if i % 2 == 0 {
                [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
            } else {
                [0.0, 0.0]
            };
            let tau = lflh_core::plan::reference_time(j);
            Obstacle {
                p0: [c[0] - v[0] * tau, c[1] - v[1] * tau],
                v,
                shape: Shape::Circle(0.5),
            }
        })
        .collect()
}

fn decoder(figures: &mut serde_json::Map<String, serde_json::Value>, reps: usize) -> Result<()> {
    use lflh_learn::decoder::Decoder;
    let data = bench_windows()?;
    let dec = Decoder::new(Default::default());
    println!("Hallucination decoder, exact solve + implicit backward per window, one core:");
    println!(
        "{:>10} {:>12} {:>12} {:>12} {:>14} {:>12}",
        "obstacles", "solve µs", "backward µs", "total µs", "active terms", "Newton its"
    );
    for n in [1usize, 10] {
        let mut rng = rng_for(7, &[n as u64]);
        let problems: Vec<_> = data
            .iter()
            .step_by(4)
            .take(500)
            .map(|p| {
                let obs = touching_obstacles(p, n, &mut rng);
                let up: Vec<[f64; 2]> = (0..p.refs.len())
                    .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
                    .collect();
                (p.refs.to_vec(), obs, up)
            })
            .collect();
        let (mut fwd, mut bwd) = (Vec::new(), Vec::new());
        let (mut active, mut its) = (0usize, 0usize);
        for rep in 0..reps {
            let start = Instant::now();
            let sols: Vec<_> = problems
                .iter()
                .map(|(r, o, _)| dec.solve(r, o))
                .collect::<std::result::Result<_, _>>()
                .map_err(|e| anyhow::anyhow!("bench problem failed: {e}"))?;
            fwd.push(start.elapsed().as_secs_f64() / problems.len() as f64);
            let start = Instant::now();
            for ((_, o, up), s) in problems.iter().zip(&sols) {
                std::hint::black_box(dec.backward(o, s, up)?);
            }
            bwd.push(start.elapsed().as_secs_f64() / problems.len() as f64);
            if rep == 0 {
                for s in &sols {
                    active += s.active.iter().flatten().filter(|&&a| a).count();
                    its += s.iterations;
                }
            }
        }
        let (f, b) = (median(fwd) * 1e6, median(bwd) * 1e6);
        let k = problems.len() as f64;
        println!(
            "{n:>10} {f:>12.1} {b:>12.1} {:>12.1} {:>14.1} {:>12.1}",
            f + b,
            active as f64 / k,
            its as f64 / k
        );
        figures.insert(format!("decoder_solve_us_{n}_obstacles"), f.into());
        figures.insert(format!("decoder_backward_us_{n}_obstacles"), b.into());
        figures.insert(format!("decoder_total_us_{n}_obstacles"), (f + b).into());
    }
    Ok(())
}

fn halluc(figures: &mut serde_json::Map<String, serde_json::Value>) -> Result<()> {
    use lflh_learn::halluc::train::{HallucConfig, Trainer};
    let data = bench_windows()?;
    println!(
        "Hallucination training, batch 32, on {} threads (encoder on burn's CPU backend):",
        rayon::current_num_threads()
    );
    for (name, cfg) in [
        ("dynamic, 1 obstacle", HallucConfig::default()),
        (
            "dynamic, 5 obstacles",
            HallucConfig {
                obstacles: 5,
                ..HallucConfig::default()
            },
        ),
        ("static, 10 ellipses", HallucConfig::static_lflh()),
    ] {
        let mut t = Trainer::new(cfg.clone(), lflh_learn::Device::default().autodiff())?;
        t.epoch(&data); // warm-up
        let epochs = 20;
        let start = Instant::now();
        for _ in 0..epochs {
            t.epoch(&data);
        }
        let w = (epochs * cfg.batches_per_epoch * cfg.batch_size) as f64
            / start.elapsed().as_secs_f64();
        println!("  {name:<22} {w:>8.0} windows/s");
        figures.insert(
            format!("halluc_windows_per_s_{}", name.replace([' ', ','], "_")),
            w.into(),
        );
    }
    Ok(())
}

fn learned(figures: &mut serde_json::Map<String, serde_json::Value>, reps: usize) -> Result<()> {
    use lflh_learn::planner::data::{DatasetConfig, PlannerDataset, PointSource};
    use lflh_learn::planner::net::Method;
    println!("Learned planner, one control step (network + safety check), one core:");
    let (wf, global) = world_45()?;
    let mut rng = rng_for(1, &[]);
    let (mut world, _) = wf.instantiate(&DynaBarnTask::default(), &global, &mut rng);
    // Real scans: the robot at the start of world 45, obstacles moving.
    let lidar = Lidar::new(LidarSpec::default());
    let mut scene = Scene::default();
    let scans: Vec<lflh_core::Scan> = (0..8)
        .map(|k| {
            world.field.step(0.02);
            world.fill_scene(&mut scene);
            let mut s = lflh_core::Scan::empty(lidar.spec());
            s.stamp = k as f64 * 0.02;
            lidar.cast(
                &lidar.spec().sensor_pose(&world.task.start),
                &scene,
                &mut s.ranges,
            );
            s
        })
        .collect();
    for (method, l) in [
        (Method::DynaLflh, 5usize),
        (Method::DynaLflh, 10),
        (Method::Lflh, 1),
    ] {
        let mut p = untrained_planner(method, l);
        for s in &scans {
            p.on_scan(s);
        }
        let obs = start_observation(&world, &scans, &global);
        let mut times = Vec::new();
        for _ in 0..reps {
            let n = 2000;
            let start = Instant::now();
            for _ in 0..n {
                std::hint::black_box(p.plan(&obs));
            }
            times.push(start.elapsed().as_secs_f64() / n as f64);
        }
        let us = median(times) * 1e6;
        let name = if method == Method::Lflh {
            "lflh".to_string()
        } else {
            format!("dyna-lflh L={l}")
        };
        println!("  {name:<14} {us:>8.1} µs per control step");
        figures.insert(
            format!("learned_step_us_{}", name.replace([' ', '='], "_")),
            us.into(),
        );
    }
    default_network(figures, reps, &scans, &world, &global)?;
    // Loader: rendering L = 5 data points from hallucinated obstacle sets.
    let rec = lflh_core::explore::explore(
        &Default::default(),
        &Default::default(),
        120.0,
        0,
        &mut |_| {},
    )?;
    let sets: Vec<_> = (40..rec.len() - 130)
        .step_by(2)
        .map(|w| lflh_learn::halluc::sample::ObstacleSet {
            window: w,
            sample: 0,
            obstacles: vec![lflh_learn::decoder::Obstacle {
                p0: [1.5, 0.9],
                v: [0.3, -0.4],
                shape: lflh_learn::decoder::Shape::Circle(0.5),
            }],
            goal: None,
            label: None,
        })
        .collect();
    let (data, _) = PlannerDataset::new(rec, sets, DatasetConfig::default(), LidarSpec::default())?;
    let idx: Vec<usize> = (0..data.len()).collect();
    let start = Instant::now();
    for &i in idx.iter().take(2000) {
        std::hint::black_box(data.render_one(i, 0, true));
    }
    let one = 2000.0 / start.elapsed().as_secs_f64();
    let mut rates = Vec::new();
    for rep in 0..reps.max(1) {
        let start = Instant::now();
        let b = data.render(&idx, rep as u64, true);
        rates.push(b.len as f64 / start.elapsed().as_secs_f64());
    }
    let all = median(rates);
    println!(
        "  loader, L = 5 (1 hallucinated + 0–5 random obstacles): {one:.0} data points/s on one core, {all:.0} on {} threads",
        rayon::current_num_threads()
    );
    figures.insert("loader_points_per_s_one_core".into(), one.into());
    figures.insert("loader_points_per_s_all_threads".into(), all.into());
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_cachegrinds_instruction_total() {
        let out = "==11024== Cachegrind, a cache and branch-prediction profiler\n\
                   --11024-- warning: specified LL cache: line_size 64\n\
                   ==11024== \n\
                   ==11024== I   refs:      381,327,800\n";
        assert_eq!(super::instruction_count(out), Some(381_327_800));
        assert_eq!(super::instruction_count("==1== no summary\n"), None);
    }
}
