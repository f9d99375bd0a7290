//! `dyna-lflh data generate | import | stats` as a user runs them.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::Command;

#[test]
fn generate_is_deterministic_and_stats_compare_with_lflh() {
    let d = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        d.path().join("a.csv"),
        d.path().join("b.csv"),
        d.path().join("c.csv"),
    );
    for (out, seed) in [(&a, "4"), (&b, "4"), (&c, "5")] {
        let o = run(&[
            "data",
            "generate",
            "--minutes",
            "1",
            "--seed",
            seed,
            "--quiet",
            "--out",
            s(out),
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        assert!(
            text(&o.stdout).contains("3001 samples"),
            "{}",
            text(&o.stdout)
        );
    }
    let bytes = std::fs::read(&a).unwrap();
    assert_eq!(bytes, std::fs::read(&b).unwrap());
    assert_ne!(bytes, std::fs::read(&c).unwrap());
    assert!(text(&bytes).starts_with("t,x,y,yaw,v,omega,cmd_v,cmd_omega\n"));

    let o = run(&["data", "stats", s(&a)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    for row in [
        "samples (50 Hz)",
        "mean speed (m/s)",
        "max speed (m/s)",
        "cmd v (m/s)",
        "cmd omega (rad/s)",
        "LfLH 1 m/s",
        "25249",
    ] {
        assert!(out.contains(row), "{row} missing from\n{out}");
    }
    let line = out.lines().find(|l| l.contains("windows")).unwrap();
    assert!(line.contains(" 2881 "), "{line}");

    // A faster generator, and one the robot cannot follow.
    let o = run(&[
        "data",
        "generate",
        "--minutes",
        "0.5",
        "--max-speed",
        "2.0",
        "--quiet",
        "--out",
        s(&c),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let o = run(&["data", "generate", "--max-speed", "3.0", "--out", s(&c)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("v_max 3 m/s exceeds the robot's hardware limit"));
    // Durations that would exhaust memory are refused before any work.
    let o = run(&["data", "generate", "--minutes", "1e9", "--out", s(&c)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--minutes must be in (0, 1440]"));
}

#[test]
fn csv_import_is_the_identity_and_bad_input_is_named() {
    let d = tempfile::tempdir().unwrap();
    let a = d.path().join("a.csv");
    let o = run(&[
        "data",
        "generate",
        "--minutes",
        "0.5",
        "--quiet",
        "--out",
        s(&a),
    ]);
    assert!(o.status.success());
    let b = d.path().join("out/b.csv");
    let o = run(&["data", "import", "--input", s(&a), "--out", s(&b)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Never over the input.
    let o = run(&["data", "import", "--input", s(&a), "--out", s(&a)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("is the input file"));

    let bad = d.path().join("bad.csv");
    std::fs::write(
        &bad,
        "t,x,y,yaw,v,omega,cmd_v,cmd_omega\n0,0,0,0,0,0,0,0\n0.02,0,NaN,0,0,0,0,0\n",
    )
    .unwrap();
    let o = run(&["data", "stats", s(&bad)]);
    assert!(!o.status.success());
    assert_eq!(
        text(&o.stderr).trim_end(),
        format!("error: {}:3: column `y` is NaN", bad.display())
    );
    let o = run(&["data", "import", "--input", s(&bad), "--out", s(&b)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains(":3: column `y` is NaN"));
    // The earlier good output is still there, untouched.
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn recording_config_is_checked() {
    let d = tempfile::tempdir().unwrap();
    let f = d.path().join("c.toml");
    std::fs::write(&f, "[recording.import]\nmax_gap_s = 0.001\n").unwrap();
    let o = run(&["config", "check", s(&f)]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("recording.import.max_gap_s"),
        "{}",
        text(&o.stderr)
    );
    std::fs::write(&f, "[recording.generate]\nomega_max = 1.0\n").unwrap();
    let o = run(&["config", "check", s(&f)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// The fixture interpreter (see `crates/io/tests/real_files.rs`), if there is one.
fn bag_python() -> Option<PathBuf> {
    lflh_core::fixture::python_with(
        "rosbag, nav_msgs.msg, geometry_msgs.msg",
        "install python3-rosbag, python3-nav-msgs and python3-geometry-msgs (.ci/run does)",
    )
}

#[test]
fn bad_bags_are_refused_with_their_reason() {
    let Some(py) = bag_python() else { return };
    let d = tempfile::tempdir().unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../io/tests/fixtures/make_bag.py");
    let out = d.path().join("r.csv");
    for (variant, expect) in [
        ("truncated", "the file is truncated"),
        ("gap", "1 gap longer than 0.2 s"),
    ] {
        let bag = d.path().join(format!("{variant}.bag"));
        let o = Command::new(&py)
            .arg(&script)
            .arg(&bag)
            .arg(variant)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o.stderr));
        let o = run(&["data", "import", "--input", s(&bag), "--out", s(&out)]);
        let err = text(&o.stderr);
        eprintln!("dyna-lflh data import --input {variant}.bag:\n{err}");
        assert!(!o.status.success());
        assert!(
            err.starts_with(&format!("error: {}: ", bag.display())),
            "{err}"
        );
        assert!(err.contains(expect), "{err}");
        assert!(!out.exists(), "nothing is written on error");
    }
    // The gap bag goes through when gaps are allowed, and the recording keeps the break.
    let bag = d.path().join("gap.bag");
    let o = run(&[
        "data",
        "import",
        "--input",
        s(&bag),
        "--allow-gaps",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report = text(&o.stdout);
    assert!(report.contains("in 2 segments"), "{report}");
    assert!(report.contains("gap (allowed, not filled in)"), "{report}");
}
