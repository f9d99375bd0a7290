//! `dyna-lflh ros run` and `ros sim` through a real ROS 1 master (`roscore`, from Debian's
//! `ros-core`), as a user runs them.
//!
//! Skipped (loudly) where `roscore` is not installed, unless `LFLH_REQUIRE_FIXTURE_TOOLS` is
//! set (as `.ci/run` does), which makes its absence a failure.
#![cfg(feature = "ros")]

mod common;
use common::*;
use std::io::Read;
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A child process killed (with its process group) when dropped.
struct Proc {
    child: Child,
    log: PathBuf,
}

impl Proc {
    fn signal(&self, sig: &str) {
        let _ = Command::new("kill")
            .args([sig, "--", &format!("-{}", self.child.id())])
            .stderr(Stdio::null())
            .status();
    }

    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            if t.elapsed() > timeout {
                panic!(
                    "{} did not exit within {timeout:?}; its log:\n{}",
                    self.log.display(),
                    self.log_text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn log_text(&self) -> String {
        let mut s = String::new();
        if let Ok(mut f) = std::fs::File::open(&self.log) {
            let _ = f.read_to_string(&mut s);
        }
        s
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.signal("-KILL");
            let _ = self.child.kill();
            // Reap it, but never hang a test on a process that will not die.
            for _ in 0..100 {
                if self.child.try_wait().ok().flatten().is_some() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// A master on a free loopback port, with its own ROS_HOME.
struct Master {
    _core: Proc,
    uri: String,
    dir: tempfile::TempDir,
}

impl Master {
    fn env(&self, c: &mut Command) {
        c.env("ROS_MASTER_URI", &self.uri)
            .env("ROS_IP", "127.0.0.1")
            .env_remove("ROS_HOSTNAME")
            .env("ROS_HOME", self.dir.path().join("ros_home"));
    }

    fn spawn(&self, name: &str, program: &Path, args: &[&str]) -> Proc {
        let log = self.dir.path().join(format!("{name}.log"));
        let f = std::fs::File::create(&log).unwrap();
        let mut c = Command::new(program);
        c.args(args)
            .stdin(Stdio::null())
            .stdout(f.try_clone().unwrap())
            .stderr(f);
        self.env(&mut c);
        std::os::unix::process::CommandExt::process_group(&mut c, 0);
        Proc {
            child: c.spawn().unwrap(),
            log,
        }
    }

    fn dyna(&self, name: &str, args: &[&str]) -> Proc {
        self.spawn(name, Path::new(env!("CARGO_BIN_EXE_dyna-lflh")), args)
    }
}

fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(program))
            .find(|f| f.is_file())
    })
}

fn master() -> Option<Master> {
    let Some(roscore) = on_path("roscore") else {
        let msg = "roscore not found; install Debian's ros-core (.ci/run does)";
        if std::env::var_os("LFLH_REQUIRE_FIXTURE_TOOLS").is_some() {
            panic!("{msg}");
        }
        eprintln!("\n!!!!!!!! SKIPPED: {msg} !!!!!!!!\n");
        return None;
    };
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let uri = format!("http://127.0.0.1:{port}");
    let mut m = Master {
        _core: Proc {
            child: Command::new("true").spawn().unwrap(),
            log: PathBuf::new(),
        },
        uri,
        dir,
    };
    m._core = m.spawn("roscore", &roscore, &["-p", &port.to_string()]);
    let t = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "roscore did not listen on port {port} within 30 s:\n{}",
            m._core.log_text()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    Some(m)
}

fn csv_row(path: &Path) -> Vec<(String, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    head.iter()
        .zip(row)
        .map(|(h, v)| (h.to_string(), v.to_string()))
        .collect()
}

fn field(row: &[(String, String)], k: &str) -> String {
    row.iter().find(|(h, _)| h == k).unwrap().1.clone()
}

/// Runs `planner` on DynaBARN world `world` over ROS in lock-step and in-process (both with
/// the planner settings of `config`, if given), and checks that the two agree. Returns the
/// node's latency figures.
fn lockstep_matches_in_process(
    m: &Master,
    planner: &str,
    world: &str,
    config: Option<&Path>,
) -> serde_json::Value {
    let d = m.dir.path();
    let tag = planner.replace([':', '/'], "_");
    let stats = d.join(format!("{tag}-stats.json"));
    let mut node_args = vec![
        "ros",
        "run",
        "--planner",
        planner,
        "--trigger",
        "odometry",
        "--stats",
        s(&stats),
    ];
    let mut eval_config = vec![];
    if let Some(c) = config {
        node_args.extend(["--config", s(c)]);
        eval_config.extend(["--config", s(c)]);
    }
    let mut node = m.dyna(&format!("node-{tag}"), &node_args);
    let out = d.join(format!("{tag}-sim.json"));
    let rec = d.join(format!("{tag}.mcap"));
    let mut sim = m.dyna(
        &format!("sim-{tag}"),
        &[
            "ros",
            "sim",
            "--world",
            world,
            "--lockstep",
            "--out",
            s(&out),
            "--record",
            s(&rec),
        ],
    );
    let st = sim.wait(Duration::from_secs(300));
    assert!(
        st.success(),
        "ros sim failed:\n{}\nnode:\n{}",
        sim.log_text(),
        node.log_text()
    );
    node.signal("-TERM");
    assert!(
        node.wait(Duration::from_secs(20)).success(),
        "{}",
        node.log_text()
    );
    let nlog = node.log_text();
    assert!(
        nlog.contains("shutting down; the robot was told to stop"),
        "{nlog}"
    );

    let ros: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let ev = d.join(format!("{tag}-eval"));
    let mut eval_args = vec![
        "eval",
        "--planner",
        planner,
        "--world-ids",
        world,
        "--trials",
        "1",
        "--out",
        s(&ev),
        "--quiet",
    ];
    eval_args.extend(eval_config);
    ok(&run(&eval_args));
    let local = csv_row(&ev.join("episodes.csv"));
    let num = |v: &serde_json::Value| v.as_f64().unwrap();
    let path_len = num(&ros["path_length_m"]);
    assert!(path_len > 1.0, "the robot hardly moved: {ros}");
    let why = format!("{ros}\n{local:?}\nnode:\n{nlog}\nsim:\n{}", sim.log_text());
    assert_eq!(
        ros["outcome"].as_str().unwrap(),
        field(&local, "outcome"),
        "{why}"
    );
    let lt: f64 = field(&local, "time_s").parse().unwrap();
    let lp: f64 = field(&local, "path_length_m").parse().unwrap();
    assert!((num(&ros["time_s"]) - lt).abs() <= 0.05, "{why}");
    assert!((path_len - lp).abs() <= 0.01, "{why}");
    assert!(rec.exists());

    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    let steps = (lt / 0.05).ceil();
    assert!(
        (num(&st["planned"]) - steps).abs() <= 1.0,
        "planned {} times in {steps} control steps",
        st["planned"]
    );
    let sim_log = sim.log_text();
    eprintln!(
        "{planner} on world {world} over ROS (lock-step): {} in {} s, path {:.2} m (in-process {} in {lt} s, {lp:.2} m); \
         scan arrival to /cmd_vel median {:.2} ms, p99 {:.2} ms; {}",
        ros["outcome"],
        ros["time_s"],
        path_len,
        field(&local, "outcome"),
        num(&st["median_ms"]),
        num(&st["p99_ms"]),
        sim_log
            .lines()
            .filter(|l| l.contains("median"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    st
}

#[test]
fn lockstep_episodes_over_ros_equal_in_process_runs() {
    let Some(m) = master() else { return };
    lockstep_matches_in_process(&m, "dwa", "0", None);

    // A small trained Dyna-LfLH planner, as `ros run --planner dyna-lflh:DIR` takes it. Its
    // one-epoch risk head picks nearly the same grid command at every step; with the default
    // labels and safety layer the robot hardly moves (ROS and in-process alike), too little
    // for the comparison to say anything. Trained on constant-velocity labels
    // (`risk_spread = 0`) and deployed with the paper's layer (`stop-reverse`, the
    // extrapolation unbounded and with the robot's own motion in it, the 0.2 m/s back-up, no
    // mirror average), it backs up and about (3.9 m), on both sides.
    let small = small_dyna_lflh(m.dir.path());
    ok(&small.train);
    let cfg = m.dir.path().join("stop-reverse.toml");
    std::fs::write(
        &cfg,
        "[planner_train.dataset]\nrisk_spread = 0.0\n[planners.learned]\nfallback = \"stop-reverse\"\nclosing_speed_max = 0.0\nmirror_average = false\nego_motion = false\nbackup_speed = -0.2\n",
    )
    .unwrap();
    let p = m.dir.path().join("p-cv");
    ok(&common::train_small_planner(
        &small.recording,
        &small.samples,
        &p,
        &["--config", s(&cfg)],
    ));
    lockstep_matches_in_process(&m, &format!("dyna-lflh:{}", s(&p)), "12", Some(&cfg));
}

#[test]
fn bad_arguments_fail_before_anything_runs() {
    let o = run(&["ros", "sim", "--world", "99"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("has no world 99"),
        "{}",
        text(&o.stderr)
    );
    let o = run(&["ros", "run", "--planner", "nonsense"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("unknown planner"),
        "{}",
        text(&o.stderr)
    );
    let o = run(&["ros", "run", "--planner", "dwa", "--rate", "0"]);
    assert!(text(&o.stderr).contains("--rate"), "{}", text(&o.stderr));
    let o = run(&["ros", "run", "--planner", "expert"]);
    assert!(
        text(&o.stderr).contains("privileged"),
        "{}",
        text(&o.stderr)
    );
    // No master listening: a clear error, not a hang.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let uri = format!("http://127.0.0.1:{port}");
    let o = run(&["ros", "run", "--planner", "dwa", "--master-uri", &uri]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("cannot register node"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn eval_record_writes_one_complete_log_per_episode() {
    let d = tempfile::tempdir().unwrap();
    let logs = d.path().join("logs");
    ok(&run(&[
        "eval",
        "--planner",
        "straight",
        "--world-ids",
        "3,45",
        "--trials",
        "2",
        "--out",
        s(&d.path().join("ev")),
        "--record",
        s(&logs),
        "--quiet",
    ]));
    let mut names: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "dynabarn_world_3_t0.mcap",
            "dynabarn_world_3_t1.mcap",
            "dynabarn_world_45_t0.mcap",
            "dynabarn_world_45_t1.mcap"
        ]
    );
    for n in names {
        let b = std::fs::read(logs.join(&n)).unwrap();
        assert!(
            b.starts_with(b"\x89MCAP0\r\n") && b.ends_with(b"\x89MCAP0\r\n"),
            "{n}"
        );
    }
}

/// Prints `wall-time v omega` for every `/cmd_vel` message.
const LISTENER: &str = r#"
import sys, time, rospy
from geometry_msgs.msg import Twist
out = open(sys.argv[1], 'w', buffering=1)
def got(m):
    out.write('%.6f %r %r\n' % (time.time(), m.linear.x, m.angular.z))
rospy.init_node('cmd_listener', disable_signals=True)
rospy.Subscriber('/cmd_vel', Twist, got, queue_size=100)
rospy.spin()
"#;

#[test]
fn killing_the_scan_publisher_stops_the_robot_within_0_6_s() {
    let Some(m) = master() else { return };
    let mut node = m.dyna("node", &["ros", "run", "--planner", "dwa"]);
    let sim = m.dyna("sim", &["ros", "sim", "--world", "0"]);

    // An independent subscriber on /cmd_vel (rospy, ROS's own Python client) records what
    // arrives and when, by the wall clock.
    let py = PathBuf::from("/usr/bin/python3");
    let has_rospy = Command::new(&py)
        .args(["-c", "import rospy, geometry_msgs.msg"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_rospy {
        let msg = "Debian's python3-rospy and python3-geometry-msgs are not installed (.ci/run installs them)";
        if std::env::var_os("LFLH_REQUIRE_FIXTURE_TOOLS").is_some() {
            panic!("{msg}");
        }
        eprintln!("\n!!!!!!!! SKIPPED: {msg} !!!!!!!!\n");
        return;
    }
    let cmd_log = m.dir.path().join("cmd_vel.txt");
    let listener = m.spawn("listener", &py, &["-c", LISTENER, s(&cmd_log)]);
    let read = || -> Vec<(f64, f64, f64)> {
        std::fs::read_to_string(&cmd_log)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| {
                let v: Vec<f64> = l.split(' ').filter_map(|x| x.parse().ok()).collect();
                (v.len() == 3).then(|| (v[0], v[1], v[2]))
            })
            .collect()
    };
    let t = Instant::now();
    loop {
        let moving = read().iter().filter(|c| c.1 != 0.0 || c.2 != 0.0).count();
        if moving >= 20 {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the node did not drive the robot; node:\n{}\nsim:\n{}\nlistener:\n{}",
            node.log_text(),
            sim.log_text(),
            listener.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let now = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64()
    };
    let killed = now();
    sim.signal("-KILL");
    std::thread::sleep(Duration::from_millis(1500));
    node.signal("-TERM");
    assert!(
        node.wait(Duration::from_secs(20)).success(),
        "{}",
        node.log_text()
    );
    std::thread::sleep(Duration::from_millis(200));
    let cmds = read();
    drop(listener);
    let after: Vec<_> = cmds.iter().filter(|c| c.0 >= killed).collect();
    // The first command from which on every command is a stop.
    let first_stop = after
        .iter()
        .rposition(|c| c.1 != 0.0 || c.2 != 0.0)
        .map_or(0, |k| k + 1);
    assert!(
        first_stop < after.len(),
        "no stop after the scan ended: {after:?}"
    );
    let delay = after[first_stop].0 - killed;
    let stops = after.len() - first_stop;
    eprintln!(
        "scan publisher killed: the node commanded zero {:.0} ms later and kept stopping ({stops} stop commands seen)",
        delay * 1e3
    );
    assert!(delay <= 0.6, "stopped only after {delay:.3} s");
    assert!(stops >= 10, "{stops} stop commands in ~1 s");
    let log = node.log_text();
    // Odometry (20 Hz) usually goes stale a little before the scan (50 Hz).
    assert!(
        log.contains("stopping the robot: the newest scan is")
            || log.contains("stopping the robot: the newest odometry is"),
        "{log}"
    );
    assert!(log.contains("the robot was told to stop"), "{log}");
}
