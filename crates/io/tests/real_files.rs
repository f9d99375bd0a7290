//! Import of logs written by the real tools: ROS 1 bags by the `rosbag` Python library with
//! genpy-generated message classes, MCAP files by the `mcap` and `mcap-ros2-support` Python
//! packages. The scripts in `tests/fixtures/` record a known trajectory (see `trajectory.py`),
//! and the imported recording is compared with that trajectory computed here from the same
//! formulas.
//!
//! Without the tools the tests say so loudly and pass; with `LFLH_REQUIRE_FIXTURE_TOOLS` set
//! (as CI does) a missing tool is a failure. `LFLH_FIXTURE_PYTHON` names the interpreter to
//! try first.

use lflh_core::plan::window_indices;
use lflh_core::wrap_angle;
use lflh_io::{ImportConfig, Imported, import};
use std::path::{Path, PathBuf};
use std::process::Command;

const BASE_NS: i64 = 1_700_000_000_000_000_000;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// An interpreter that can import `modules`, or `None` (after saying so) when there is none.
fn python_with(modules: &str) -> Option<PathBuf> {
    lflh_core::fixture::python_with(
        modules,
        "install Debian's python3-rosbag, python3-nav-msgs and python3-geometry-msgs, \
         and `pip install mcap mcap-ros2-support` (.ci/run does both)",
    )
}

/// Runs a fixture script; returns the file it wrote.
fn make(dir: &Path, py: &Path, script: &str, variant: &str, ext: &str) -> PathBuf {
    let out = dir.join(format!("{variant}.{ext}"));
    let o = Command::new(py)
        .arg(fixtures().join(script))
        .arg(&out)
        .arg(variant)
        .output()
        .expect("run the fixture script");
    assert!(
        o.status.success(),
        "{script} {variant} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn bag_python() -> Option<PathBuf> {
    python_with("rosbag, genpy, nav_msgs.msg, geometry_msgs.msg, std_msgs.msg")
}

fn mcap_python() -> Option<PathBuf> {
    python_with("mcap, mcap_ros2.writer")
}

/// The known trajectory (the formulas of `trajectory.py`): pose and (v, ω) at time `t`.
fn truth(t: f64) -> ([f64; 3], [f64; 2]) {
    let (dx, dy) = ((0.25 * t).cos(), (0.5 * t).cos());
    let (ddx, ddy) = (-0.25 * (0.25 * t).sin(), -0.5 * (0.5 * t).sin());
    let v2 = dx * dx + dy * dy;
    (
        [
            10.0 + 4.0 * (0.25 * t).sin(),
            -5.0 + 2.0 * (0.5 * t).sin(),
            dy.atan2(dx),
        ],
        [v2.sqrt(), (dx * ddy - dy * ddx) / v2],
    )
}

/// Largest differences from the truth: position (m), yaw (rad), v, ω, command.
fn compare(imp: &Imported) -> [f64; 5] {
    let t0 = (imp.report.start_ns - BASE_NS) as f64 * 1e-9;
    let mut e = [0.0f64; 5];
    for s in imp.recording.samples() {
        let t = t0 + s.t;
        let (p, tw) = truth(t);
        e[0] = e[0].max((s.pose.x - p[0]).hypot(s.pose.y - p[1]));
        e[1] = e[1].max(wrap_angle(s.pose.yaw - p[2]).abs());
        e[2] = e[2].max((s.vel.v - tw[0]).abs());
        e[3] = e[3].max((s.vel.omega - tw[1]).abs());
        // Commands every 50 ms from t = 0, each the true (v, ω) at its own time, held.
        let (_, c) = truth((t / 0.05 + 1e-9).floor() * 0.05);
        e[4] = e[4].max((s.cmd.v - c[0]).abs().max((s.cmd.omega - c[1]).abs()));
    }
    e
}

fn check_round_trip(imp: &Imported, what: &str) {
    let r = &imp.recording;
    // Odometry from 0.013 s to ~29.99 s, commands 0 … 30 s: about 29.98 s at 50 Hz.
    assert!(
        (1495..=1500).contains(&r.len()),
        "{what}: {} samples",
        r.len()
    );
    assert_eq!(r.segments().len(), 1);
    assert_eq!(imp.report.start_ns, BASE_NS + 13_000_000, "{what}");
    let e = compare(imp);
    eprintln!(
        "{what}: {} samples; max |position error| {:.2e} m, yaw {:.2e} rad, v {:.2e} m/s, \
         omega {:.2e} rad/s, command {:.2e}",
        r.len(),
        e[0],
        e[1],
        e[2],
        e[3],
        e[4]
    );
    // Linear interpolation over ≤ 28 ms of a curve with curvature ≤ 1.1/m at ≤ 1.42 m/s.
    assert!(e[0] < 2e-4, "{what}: position error {}", e[0]);
    assert!(e[1] < 2e-3, "{what}: yaw error {}", e[1]);
    assert!(e[2] < 2e-3 && e[3] < 5e-3, "{what}: velocity error {e:?}");
    assert!(e[4] < 1e-12, "{what}: commands differ by {}", e[4]);
}

fn err(path: &Path, cfg: &ImportConfig) -> String {
    match import(path, cfg, &mut |_| {}) {
        Ok(i) => panic!(
            "{} imported ({} samples)",
            path.display(),
            i.recording.len()
        ),
        Err(e) => e.to_string(),
    }
}

#[test]
fn ros1_bags_round_trip() {
    let Some(py) = bag_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let cfg = ImportConfig::default();
    let bag = make(d.path(), &py, "make_bag.py", "plain", "bag");
    let imp = import(&bag, &cfg, &mut |_| {}).unwrap();
    check_round_trip(&imp, "ROS 1 bag");
    let t = &imp.report.topics;
    assert_eq!(t["/odometry/filtered"].count, 1500);
    assert_eq!(t["/cmd_vel"].count, 601);
    assert_eq!(t["/status"].datatype, "std_msgs/String");
    assert_eq!(
        imp.report.frames,
        Some(("odom".to_string(), "base_link".to_string()))
    );
    // Header stamps: the 1.5 ms the log received the odometry late are measured.
    assert!((imp.report.clock_offset_s.unwrap() - 0.0015).abs() < 1e-9);

    // Compressed chunks, and a TwistStamped command topic.
    let bz2 = make(d.path(), &py, "make_bag.py", "bz2", "bag");
    let imp2 = import(&bz2, &cfg, &mut |_| {}).unwrap();
    assert_eq!(imp2.recording, imp.recording);
    let stamped = ImportConfig {
        cmd_topic: "/cmd_vel_stamped".into(),
        ..cfg.clone()
    };
    let imp3 = import(&bz2, &stamped, &mut |_| {}).unwrap();
    check_round_trip(&imp3, "ROS 1 bag, bz2, TwistStamped");

    // On the receive clock everything moves by the 1.5 ms delay of the odometry.
    let log = ImportConfig {
        time_source: lflh_io::TimeSource::Log,
        ..cfg.clone()
    };
    let imp4 = import(&bag, &log, &mut |_| {}).unwrap();
    assert_eq!(imp4.report.start_ns, BASE_NS + 14_500_000);

    // A topic that is not there: the error lists what is.
    let wrong = ImportConfig {
        odom_topic: "/odom".into(),
        ..cfg.clone()
    };
    let e = err(&bag, &wrong);
    eprintln!("missing topic: {e}");
    assert!(e.contains("odometry topic /odom is not in the log"), "{e}");
    assert!(
        e.contains("/odometry/filtered (nav_msgs/Odometry, 1500)"),
        "{e}"
    );
    assert!(e.contains("--odom-topic"), "{e}");
    // A topic of the wrong type.
    let swapped = ImportConfig {
        cmd_topic: "/status".into(),
        ..cfg
    };
    let e = err(&bag, &swapped);
    assert!(
        e.contains("command topic /status has type std_msgs/String"),
        "{e}"
    );
}

#[test]
fn bad_bags_give_clear_errors() {
    let Some(py) = bag_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let cfg = ImportConfig::default();

    let truncated = make(d.path(), &py, "make_bag.py", "truncated", "bag");
    let e = err(&truncated, &cfg);
    eprintln!("truncated bag: error: {e}");
    assert!(e.starts_with(&truncated.display().to_string()), "{e}");
    assert!(e.contains("the file is truncated"), "{e}");

    let cut = make(d.path(), &py, "make_bag.py", "cut_index", "bag");
    let e = err(&cut, &cfg);
    eprintln!("bag without the end of its index: error: {e}");
    assert!(e.contains("the index section is damaged or cut off"), "{e}");

    let unclosed = make(d.path(), &py, "make_bag.py", "unclosed", "bag");
    let e = err(&unclosed, &cfg);
    eprintln!("unclosed bag: error: {e}");
    assert!(
        e.contains("the bag has no index") && e.contains("rosbag reindex"),
        "{e}"
    );

    let gap = make(d.path(), &py, "make_bag.py", "gap", "bag");
    let e = err(&gap, &cfg);
    eprintln!("gap bag: error: {e}");
    assert!(e.starts_with(&gap.display().to_string()), "{e}");
    assert!(
        e.contains("1 gap longer than 0.2 s") && e.contains("/odometry/filtered: no message for"),
        "{e}"
    );
    // The gap is the 1 s stretch of trajectory.py: its edges are within one message of it.
    let from: f64 = e.split("from t = ").nth(1).unwrap()[..6].parse().unwrap();
    let to: f64 = e.split("to t = ").nth(1).unwrap()[..6].parse().unwrap();
    assert!((from - (12.0 - 0.013)).abs() < 0.025, "{from}");
    assert!((to - (13.0 - 0.013)).abs() < 0.025, "{to}");
    // Allowed, the gap stays a gap: two segments, no sample inside it, no window across it.
    let allow = ImportConfig {
        allow_gaps: true,
        ..cfg.clone()
    };
    let imp = import(&gap, &allow, &mut |_| {}).unwrap();
    let segs = imp.recording.segments();
    assert_eq!(segs.len(), 2);
    assert_eq!(imp.report.gaps.len(), 1);
    let s = imp.recording.samples();
    assert!(s[segs[0].end - 1].t <= from + 1e-9 && s[segs[1].start].t >= to - 1e-9);
    let e = compare(&imp);
    assert!(e[0] < 2e-4, "{e:?}");
    assert!(
        window_indices(&imp.recording)
            .iter()
            .all(|&i| i + 112 < segs[0].end || i >= segs[1].start + 8)
    );

    let nan = make(d.path(), &py, "make_bag.py", "nan", "bag");
    let e = err(&nan, &cfg);
    eprintln!("NaN bag: error: {e}");
    assert!(
        e.contains("/odometry/filtered: message 401 at t = 8.0") && e.contains("non-finite"),
        "{e}"
    );

    let back = make(d.path(), &py, "make_bag.py", "backwards", "bag");
    let e = err(&back, &cfg);
    eprintln!("backwards bag: error: {e}");
    assert!(
        e.contains("/odometry/filtered: stamps are not increasing: message 601"),
        "{e}"
    );
}

#[test]
fn ros2_mcap_round_trips() {
    let Some(py) = mcap_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let cfg = ImportConfig::default();
    let file = make(d.path(), &py, "make_mcap.py", "plain", "mcap");
    let imp = import(&file, &cfg, &mut |_| {}).unwrap();
    check_round_trip(&imp, "ROS 2 MCAP");
    assert_eq!(imp.report.topics["/odometry/filtered"].count, 1500);
    assert_eq!(
        imp.report.topics["/odometry/filtered"].datatype,
        "nav_msgs/msg/Odometry"
    );
    assert_eq!(imp.report.topics["/status"].count, 30);
    // A ROS 2 bag directory (metadata.yaml beside the file) reads the same.
    let dir = d.path().join("rosbag2_run");
    std::fs::create_dir(&dir).unwrap();
    std::fs::copy(&file, dir.join("rosbag2_run_0.mcap")).unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        "rosbag2_bagfile_information: {}\n",
    )
    .unwrap();
    assert_eq!(
        import(&dir, &cfg, &mut |_| {}).unwrap().recording,
        imp.recording
    );

    let truncated = make(d.path(), &py, "make_mcap.py", "truncated", "mcap");
    let e = err(&truncated, &cfg);
    eprintln!("truncated MCAP: error: {e}");
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn canonical_csv_imports_unchanged() {
    let rec = lflh_core::explore::explore(
        &Default::default(),
        &Default::default(),
        30.0,
        5,
        &mut |_| {},
    )
    .unwrap();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("r.csv");
    lflh_io::write_recording(&p, &rec).unwrap();
    let imp = import(&p, &ImportConfig::default(), &mut |_| {}).unwrap();
    assert_eq!(imp.recording, rec);
    // At 100 Hz it is resampled to the same 50 Hz poses.
    let mut fine = String::from(lflh_io::csv::HEADER);
    fine.push('\n');
    for k in 0..=200 {
        let t = k as f64 / 100.0;
        fine.push_str(&format!("{t},{},0,0,1,0,1,0\n", t));
    }
    let p = d.path().join("fine.txt");
    std::fs::write(&p, fine).unwrap();
    let e = lflh_io::read_recording(&p).unwrap_err().to_string();
    assert!(e.contains("not on the 50 Hz grid"), "{e}");
    let imp = import(&p, &ImportConfig::default(), &mut |_| {}).unwrap();
    assert_eq!(imp.recording.len(), 101);
    assert!(
        imp.recording
            .samples()
            .iter()
            .all(|s| (s.pose.x - s.t).abs() < 1e-12)
    );
}

/// An MCAP file written here with the `mcap` crate: `n` small messages in many chunks.
fn small_mcap(path: &Path, compression: Option<mcap::Compression>, n: u64) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(2048))
        .create(file)
        .unwrap();
    let sid = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
        .unwrap();
    let cid = w
        .add_channel(sid, "/status", "cdr", &Default::default())
        .unwrap();
    for k in 0..n {
        let h = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: k as u32,
            log_time: k * 10_000_000,
            publish_time: k * 10_000_000,
        };
        let mut data = vec![0u8, 1, 0, 0, 8, 0, 0, 0];
        data.extend_from_slice(format!("msg {k:03}").as_bytes());
        w.write_to_known_channel(&h, &data).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn damaged_mcap_files_are_errors_never_crashes() {
    let d = tempfile::tempdir().unwrap();
    let cfg = ImportConfig::default();
    for (name, compression) in [("plain", None), ("zstd", Some(mcap::Compression::Zstd))] {
        let good = d.path().join(format!("{name}.mcap"));
        small_mcap(&good, compression, 400);
        let bytes = std::fs::read(&good).unwrap();
        // The intact file reads (it has no odometry, which the import then says).
        let _ = import(&good, &cfg, &mut |_| {});
        // 0xff over 400 bytes at 40 places: every one an answer, none a panic or an abort.
        let bad = d.path().join(format!("{name}-bad.mcap"));
        let mut errors = 0;
        for k in 0..40 {
            let at = 8 + k * (bytes.len() - 16) / 40;
            let mut b = bytes.clone();
            let end = (at + 400).min(b.len());
            b[at..end].fill(0xff);
            std::fs::write(&bad, &b).unwrap();
            if let Err(e) = import(&bad, &cfg, &mut |_| {}) {
                assert!(e.to_string().contains("bad.mcap"), "{e}");
                errors += 1;
            }
        }
        assert!(
            errors > 30,
            "{name}: only {errors} of 40 damaged files refused"
        );
        // A chunk whose size field claims exabytes is refused before anything is allocated.
        let mut b = bytes.clone();
        let mut at = 8;
        let chunk = loop {
            let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
            if b[at] == 0x06 {
                break at;
            }
            at += 9 + len;
        };
        b[chunk + 9 + 16..chunk + 9 + 24].copy_from_slice(&(u64::MAX / 3).to_le_bytes());
        std::fs::write(&bad, &b).unwrap();
        let e = import(&bad, &cfg, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("uncompressed size"), "{name}: {e}");
    }
}
