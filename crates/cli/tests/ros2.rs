//! `dyna-lflh ros2 plan` and `ros2 sim` over real DDS, as a user runs them: the two talking
//! only over DDS (ROS 2's wire protocol), and ROS 2's own Python client (`rclpy` with Fast
//! DDS, from the Python registry's ROS 2 wheels) playing into the node and recording the
//! simulator.
//!
//! Everything stays on this host: each test has its own ROS 2 domain and
//! `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (the node's DDS participant then advertises and
//! multicasts on the loopback interface only). The rclpy tests need `LFLH_ROS2_PYTHON`, a
//! Python with `rclpy` and the message packages (what `.ci/run` installs); they are skipped
//! (loudly) without it, unless `LFLH_REQUIRE_FIXTURE_TOOLS` is set, which makes its absence a
//! failure.

mod common;
use common::*;
use lflh_core::Pose2;
use lflh_core::lidar::Scan;
use lflh_planners::{LocalPlanner, Observation};
use lflh_ros::convert::{header, odom_msg, path_msg, scan_msg};
use lflh_ros::msgs::ros2 as m2;
use lflh_ros::node::{NodeConfig, NodeCore, Trigger, Why};
use lflh_ros2::node::{PlanNodeConfig, Ros2Planner};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

/// A domain of its own for each run of a node and its peers (and each run of the test
/// binary).
fn domain() -> String {
    static NEXT: AtomicU16 = AtomicU16::new(0);
    let base = (std::process::id() % 10) as u16 * 20;
    (10 + base + NEXT.fetch_add(1, Ordering::Relaxed) % 20).to_string()
}

/// One test at a time: the timing checks (the stale stop) must not share two cores with a
/// lock-stepped episode or a training.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A child process killed when dropped, its output in a log file.
struct Proc {
    child: Child,
    log: PathBuf,
}

impl Proc {
    fn spawn(program: &Path, args: &[&str], domain: &str, log: PathBuf) -> Proc {
        let f = std::fs::File::create(&log).unwrap();
        let child = Command::new(program)
            .args(args)
            .env("ROS_DOMAIN_ID", domain)
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .env_remove("ROS_LOCALHOST_ONLY")
            .env("RUST_LOG", "info,rustdds=off,ros2_client=error")
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap();
        Proc { child, log }
    }

    fn dyna(args: &[&str], domain: &str, log: PathBuf) -> Proc {
        Proc::spawn(
            Path::new(env!("CARGO_BIN_EXE_dyna-lflh")),
            args,
            domain,
            log,
        )
    }

    fn interrupt(&self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
    }

    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            if t.elapsed() > timeout {
                let _ = self.child.kill();
                panic!(
                    "{} did not exit within {timeout:?}; its log:\n{}",
                    self.log.display(),
                    self.text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn text(&self) -> String {
        let mut s = String::new();
        if let Ok(mut f) = std::fs::File::open(&self.log) {
            let _ = f.read_to_string(&mut s);
        }
        s
    }

    /// Interrupts the node and checks that it shut down cleanly, having told the robot to
    /// stop; its log.
    fn stop_node(mut self) -> String {
        self.interrupt();
        let st = self.wait(Duration::from_secs(20));
        let log = self.text();
        assert!(st.success(), "the node failed:\n{log}");
        assert!(
            log.contains("shutting down; the robot was told to stop"),
            "{log}"
        );
        log
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The Python with rclpy, or `None` (the test is skipped) where there is none.
fn rclpy() -> Option<PathBuf> {
    let required = std::env::var_os("LFLH_REQUIRE_FIXTURE_TOOLS").is_some();
    match std::env::var_os("LFLH_ROS2_PYTHON").map(PathBuf::from) {
        Some(p) if p.exists() => Some(p),
        _ if required => panic!(
            "LFLH_ROS2_PYTHON is not a Python with rclpy (set by .ci/run; LFLH_REQUIRE_FIXTURE_TOOLS makes this a failure)"
        ),
        _ => {
            eprintln!("SKIPPED: set LFLH_ROS2_PYTHON to a Python with rclpy to run this test");
            None
        }
    }
}

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/ros2_py")
        .join(name)
}

/// Runs an rclpy script to its end; its JSON result (the last line of stdout).
fn python(py: &Path, name: &str, args: &[&str], domain: &str, dir: &Path) -> serde_json::Value {
    let log = dir.join(format!("{name}.log"));
    let mut p = Proc::spawn(
        py,
        &[s(&script(name))]
            .iter()
            .chain(args)
            .copied()
            .collect::<Vec<_>>(),
        domain,
        log,
    );
    let st = p.wait(Duration::from_secs(300));
    let out = p.text();
    let last = out
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("{name} printed no result:\n{out}"));
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    assert!(
        st.success() && v.get("error").is_none(),
        "{name} failed:\n{out}"
    );
    v
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `ros2 sim --lockstep` against `ros2 plan --trigger odometry`, over DDS only: the
/// episodes' rows equal `eval`'s, byte for byte. Returns the node's latency figures.
fn lockstep_equals_eval(
    dir: &Path,
    planner: &str,
    episodes: &[&str],
    config: Option<&Path>,
) -> serde_json::Value {
    let d = domain();
    static RUN: AtomicU16 = AtomicU16::new(0);
    let tag = format!(
        "{}-{}",
        planner.replace([':', '/'], "_"),
        RUN.fetch_add(1, Ordering::Relaxed)
    );
    let stats = dir.join(format!("{tag}-stats.json"));
    let mut node_args = vec![
        "ros2",
        "plan",
        "--planner",
        planner,
        "--trigger",
        "odometry",
        "--reliable-inputs",
        "--stats",
        s(&stats),
    ];
    let mut extra = vec![];
    if let Some(c) = config {
        extra.extend(["--config", s(c)]);
    }
    node_args.extend(&extra);
    let node = Proc::dyna(&node_args, &d, dir.join(format!("{tag}-node.log")));
    let out = dir.join(format!("{tag}-ros2"));
    let mut sim_args = vec!["ros2", "sim", "--lockstep", "--out", s(&out)];
    sim_args.extend(episodes);
    sim_args.extend(&extra);
    let mut sim = Proc::dyna(&sim_args, &d, dir.join(format!("{tag}-sim.log")));
    let st = sim.wait(Duration::from_secs(600));
    assert!(
        st.success(),
        "ros2 sim failed:\n{}\nnode:\n{}",
        sim.text(),
        node.text()
    );
    let nlog = node.stop_node();
    let ev = dir.join(format!("{tag}-eval"));
    let mut eval_args = vec!["eval", "--planner", planner, "--out", s(&ev), "--quiet"];
    eval_args.extend(episodes);
    eval_args.extend(&extra);
    ok(&run(&eval_args));
    let (ros, local) = (
        read(&out.join("episodes.csv")),
        read(&ev.join("episodes.csv")),
    );
    assert_eq!(
        ros,
        local,
        "over ROS 2 and in-process differ\nnode:\n{nlog}\nsim:\n{}",
        sim.text()
    );
    assert!(out.join("summary.json").exists());
    let st: serde_json::Value = serde_json::from_str(&read(&stats)).unwrap();
    eprintln!(
        "{planner} on {episodes:?} over ROS 2 (lock-step): rows equal to eval's\n{ros}scan arrival to command: median {} ms, p99 {} ms; {}",
        st["median_ms"],
        st["p99_ms"],
        sim.text()
            .lines()
            .filter(|l| l.contains("control steps"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    st
}

#[test]
fn lockstep_episodes_over_ros2_equal_eval() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    lockstep_equals_eval(
        dir.path(),
        "dwa",
        &["--world-ids", "0,12", "--trials", "1"],
        None,
    );
    // Static BARN: the global path is re-planned on the LiDAR map as the robot drives, and
    // each new path reaches the node over ROS 2 before the step that uses it.
    lockstep_equals_eval(
        dir.path(),
        "dwa-barn",
        &["--suite", "barn", "--world-ids", "42", "--trials", "1"],
        None,
    );
    // Episodes one after another in one world: a late answer to the episode before (whose
    // clock ran ahead) must not answer the next one's first step.
    lockstep_equals_eval(
        dir.path(),
        "dwa",
        &["--suite", "arena", "--trials", "3"],
        None,
    );

    // A small trained Dyna-LfLH planner (as the ROS 1 test: constant-velocity labels and the
    // paper's safety layer, so that it moves enough for the comparison to say something).
    let small = small_dyna_lflh(dir.path());
    ok(&small.train);
    let cfg = dir.path().join("stop-reverse.toml");
    std::fs::write(
        &cfg,
        "[planner_train.dataset]\nrisk_spread = 0.0\n[planners.learned]\nfallback = \"stop-reverse\"\nclosing_speed_max = 0.0\nmirror_average = false\nego_motion = false\nbackup_speed = -0.2\n",
    )
    .unwrap();
    let p = dir.path().join("p-cv");
    ok(&train_small_planner(
        &small.recording,
        &small.samples,
        &p,
        &["--config", s(&cfg)],
    ));
    lockstep_equals_eval(
        dir.path(),
        &format!("dyna-lflh:{}", s(&p)),
        &["--world-ids", "12", "--trials", "1"],
        Some(&cfg),
    );
}

/// Captures what a robot would publish during an in-process episode: the scans and odometry
/// (ROS 2, CDR) in the order the planner sees them, and the global plan.
struct Tap {
    inner: Box<dyn LocalPlanner>,
    epoch: lflh_ros::msgs::Time,
    lidar_max: f64,
    rate: f64,
    events: Vec<(&'static str, Vec<u8>)>,
    steps: usize,
    max_steps: usize,
}

impl LocalPlanner for Tap {
    fn name(&self) -> &str {
        "tap"
    }
    fn on_scan(&mut self, scan: &Scan) {
        if self.steps < self.max_steps {
            let m: m2::LaserScan = scan_msg(
                scan,
                self.lidar_max,
                header(self.epoch, scan.stamp, "laser"),
                self.rate,
            )
            .into();
            self.events.push(("scan", m2::to_cdr(&m)));
        }
        self.inner.on_scan(scan);
    }
    fn plan(&mut self, obs: &Observation) -> lflh_core::Twist {
        if self.steps == 0 {
            let p: m2::Path = path_msg(obs.global_path, header(self.epoch, 0.0, "odom")).into();
            self.events.push(("plan", m2::to_cdr(&p)));
        }
        if self.steps < self.max_steps {
            let o: m2::Odometry =
                odom_msg(&obs.odom, header(self.epoch, obs.time, "odom"), "base_link").into();
            self.events.push(("odom", m2::to_cdr(&o)));
        }
        self.steps += 1;
        self.inner.plan(obs)
    }
}

#[test]
fn rclpy_player_commands_equal_the_in_process_node() {
    let _one = serial();
    let Some(py) = rclpy() else { return };
    let dir = tempfile::tempdir().unwrap();
    // Inputs: the first 8 s of a DWA episode of DynaBARN world 3.
    let cfg = lflh_config::Config::default();
    let suite = lflh_sim::Suite::dynabarn_bundled(
        lflh_sim::bundle::WorldSet::A,
        cfg.dynabarn.clone(),
        &cfg.global_planner,
    )
    .unwrap();
    let spec = lflh_sim::EpisodeSpec { world: 3, trial: 0 };
    let make = || {
        lflh_config::planners::factory("dwa", &cfg.planners)
            .unwrap()
            .make()
    };
    let mut tap = Tap {
        inner: make(),
        epoch: lflh_ros::msgs::Time {
            secs: 1_000_000,
            nsecs: 0,
        },
        lidar_max: cfg.sim.lidar.angle_max,
        rate: cfg.sim.lidar.rate_hz,
        events: vec![],
        steps: 0,
        max_steps: 160,
    };
    let built = suite.build(spec, 0).unwrap();
    suite
        .run_built(spec, 0, built, &mut tap, &cfg.sim, None)
        .unwrap();
    let events = tap.events;
    let lines: String = events
        .iter()
        .map(|(k, b)| {
            let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
            format!("{{\"kind\": \"{k}\", \"hex\": \"{hex}\"}}\n")
        })
        .collect();
    let file = dir.path().join("events.jsonl");
    std::fs::write(&file, lines).unwrap();

    // In-process truth: the node's own logic on the same messages, in the same order.
    let node_cfg = NodeConfig {
        trigger: Trigger::Odometry,
        lidar: cfg.sim.lidar.clone(),
        ..NodeConfig::default()
    };
    let mount = Pose2::new(cfg.sim.lidar.mount_x, cfg.sim.lidar.mount_y, 0.0);
    let mut truth_node = Ros2Planner::new(
        NodeCore::new(make(), node_cfg),
        PlanNodeConfig {
            lidar_mount: Some(mount),
            ..PlanNodeConfig::default()
        },
    );
    let mut truth = vec![];
    for (k, b) in &events {
        let now = Instant::now();
        let c = match *k {
            "scan" => truth_node.on_scan(&m2::from_cdr(b).unwrap(), now),
            "odom" => truth_node.on_odom(&m2::from_cdr(b).unwrap(), now),
            _ => truth_node.on_plan(&m2::from_cdr(b).unwrap()),
        };
        match c {
            Some(c) if c.why == Why::Planned => truth.push((c.answers, c.twist.v, c.twist.omega)),
            Some(c) => panic!("the in-process node did not plan on {k}: {c:?}"),
            None => {}
        }
    }
    assert_eq!(truth.len(), 160, "every step planned in-process");

    let d = domain();
    let node = Proc::dyna(
        &[
            "ros2",
            "plan",
            "--planner",
            "dwa",
            "--trigger",
            "odometry",
            "--reliable-inputs",
            "--lidar-pose",
            "0.055,0,0",
        ],
        &d,
        dir.path().join("node.log"),
    );
    let r = python(&py, "player.py", &[s(&file)], &d, dir.path());
    let log = node.stop_node();
    let got: Vec<(u64, f64, f64)> = r["commands"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c[0].as_u64().unwrap(),
                c[1].as_f64().unwrap(),
                c[2].as_f64().unwrap(),
            )
        })
        .filter(|c| c.0 != 0)
        .collect();
    assert_eq!(got.len(), truth.len(), "commands answering odometry\n{log}");
    for (g, t) in got.iter().zip(&truth) {
        assert_eq!(g.0, t.0, "stamps");
        assert!(
            (g.1 - t.1).abs() <= 1e-9 && (g.2 - t.2).abs() <= 1e-9,
            "{g:?} vs {t:?}"
        );
    }
    assert!(got.iter().any(|c| c.1 > 0.1), "the robot drove");
    eprintln!(
        "rclpy played {} odometry messages; {} commands equal to the in-process node's in {:.1} s",
        r["odoms"],
        got.len(),
        r["wall_s"].as_f64().unwrap()
    );
}

#[test]
fn rclpy_stale_and_bad_inputs_stop_the_robot_and_the_node_survives() {
    let _one = serial();
    let Some(py) = rclpy() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain();
    let node = Proc::dyna(
        &[
            "ros2",
            "plan",
            "--planner",
            "straight",
            "--lidar-pose",
            "0.055,0,0",
        ],
        &d,
        dir.path().join("node.log"),
    );
    let r = python(&py, "watchdog.py", &[], &d, dir.path());
    let log = node.stop_node();
    let stop = r["stale_stop_after_s"]
        .as_f64()
        .expect("a stop after the inputs went stale");
    assert!(
        (0.45..=0.62).contains(&stop),
        "stale stop after {stop} s\n{log}"
    );
    assert_eq!(
        r["zero_before_limit"], false,
        "no stop before the limit\n{log}"
    );
    for (name, words) in [
        ("odometry", "odometry: odometry has non-finite values"),
        ("scan", "scan: LaserScan has an unusable geometry"),
        (
            "plan",
            "plan: pose 10 of the global plan has non-finite values",
        ),
        ("goal", "goal: the goal has non-finite values"),
    ] {
        let b = &r["bad"][name];
        let s = b["stop_after_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("no stop after a bad {name}\n{r}\n{log}"));
        assert!(s <= 0.2, "{name}: stop after {s} s");
        assert!(
            b["resumed_after_s"].as_f64().is_some(),
            "{name}: never drove again\n{r}\n{log}"
        );
        assert!(
            log.contains(words),
            "the log names the problem ({words}):\n{log}"
        );
    }
    eprintln!(
        "stale stop {stop:.3} s after the last scan; bad inputs: {}",
        r["bad"]
    );
}

#[test]
fn rclpy_records_the_simulator_s_topics_with_their_types_and_rates() {
    let _one = serial();
    let Some(py) = rclpy() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = domain();
    let log = dir.path().join("recorder.log");
    let mut rec = Proc::spawn(&py, &[s(&script("recorder.py"))], &d, log);
    // Wait until the recorder has joined before the episode starts.
    let t = Instant::now();
    while !rec.text().contains("ready") && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let node = Proc::dyna(
        &[
            "ros2",
            "plan",
            "--planner",
            "dwa",
            "--trigger",
            "odometry",
            "--reliable-inputs",
        ],
        &d,
        dir.path().join("node.log"),
    );
    let out = dir.path().join("ros2");
    let mut sim = Proc::dyna(
        &[
            "ros2",
            "sim",
            "--world-ids",
            "0",
            "--lockstep",
            "--out",
            s(&out),
        ],
        &d,
        dir.path().join("sim.log"),
    );
    assert!(
        sim.wait(Duration::from_secs(300)).success(),
        "{}",
        sim.text()
    );
    node.stop_node();
    assert!(
        rec.wait(Duration::from_secs(60)).success(),
        "{}",
        rec.text()
    );
    let text = rec.text();
    let r: serde_json::Value =
        serde_json::from_str(text.lines().rev().find(|l| l.starts_with('{')).unwrap()).unwrap();
    let time_s: f64 = read(&out.join("episodes.csv"))
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(7)
        .unwrap()
        .parse()
        .unwrap();
    let stamps = |k: &str| -> Vec<f64> {
        r[k].as_array()
            .unwrap_or_else(|| panic!("no {k} received\n{text}"))
            .iter()
            .map(|v| v.as_u64().unwrap() as f64 * 1e-9)
            .collect()
    };
    // Rates in simulated time (stamps), over the episode.
    let rate = |k: &str| {
        let s = stamps(k);
        (s.len() - 1) as f64 / (s[s.len() - 1] - s[0])
    };
    let cfg = lflh_config::Config::default();
    let (scan_hz, odom_hz) = (rate("scan"), rate("odom"));
    assert!(
        (scan_hz - cfg.sim.lidar.rate_hz).abs() < 0.02 * cfg.sim.lidar.rate_hz,
        "scan at {scan_hz} Hz"
    );
    assert!(
        (odom_hz - cfg.sim.control_rate_hz).abs() < 0.02 * cfg.sim.control_rate_hz,
        "odometry at {odom_hz} Hz"
    );
    assert!(
        (rate("obstacles") - 10.0).abs() < 0.5,
        "obstacles at {} Hz",
        rate("obstacles")
    );
    // From the first odometry the recorder saw (its subscription may match the simulator's
    // writer a moment after the episode starts), every control step's odometry: none lost
    // though the lock-stepped run is faster than real time, up to the episode's last step.
    let o = stamps("odom");
    let period = 1.0 / cfg.sim.control_rate_hz;
    let steps = ((o[o.len() - 1] - o[0]) / period).round() + 1.0;
    assert_eq!(o.len() as f64, steps, "odometry lost after the first");
    assert!(
        (o[o.len() - 1] % 10_000.0 - (time_s - period)).abs() < 0.06,
        "the last odometry is the episode's last step"
    );
    let n_odom = o.len() as f64;
    assert!(stamps("cmd_vel").len() as f64 >= n_odom - 1.0);
    assert!(stamps("/clock").len() as f64 >= n_odom);
    assert_eq!(r["scan:extra"][0], cfg.sim.lidar.beams);
    assert_eq!(r["odom:extra"][0], "odom>base_link");
    assert!(r["plan:extra"][0].as_u64().unwrap() > 2);
    assert!(!stamps("goal_pose").is_empty());
    eprintln!(
        "rclpy recorded: scan {scan_hz:.2} Hz, odometry {odom_hz:.2} Hz, obstacles {:.2} Hz, clock {} messages over a {time_s} s episode",
        rate("obstacles"),
        stamps("/clock").len()
    );
}

#[test]
fn ros2_bad_arguments_fail_before_anything_runs() {
    for (args, words) in [
        (vec!["ros2", "plan", "--planner", "nope"], "nope"),
        (vec!["ros2", "plan", "--planner", "expert"], "privileged"),
        (
            vec!["ros2", "plan", "--planner", "dwa", "--lidar-pose", "1,2"],
            "--lidar-pose",
        ),
        (
            vec![
                "ros2",
                "plan",
                "--planner",
                "dwa",
                "--set",
                "planners.dwa.nope=1",
            ],
            "planners.dwa.nope",
        ),
        (
            vec!["ros2", "plan", "--planner", "dwa", "--rate", "0"],
            "--rate",
        ),
        (
            vec!["ros2", "plan", "--planner", "dwa", "--domain-id", "300"],
            "--domain-id",
        ),
        (vec!["ros2", "sim", "--lockstep", "--twist"], "--lockstep"),
        (
            vec!["ros2", "sim", "--world-ids", "999"],
            "selects no world",
        ),
    ] {
        let o = run(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        let e = text(&o.stderr);
        assert!(e.contains(words), "{args:?}: {e}");
    }
}
