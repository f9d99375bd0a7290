//! The `dyna-lflh` binary as a user runs it.

use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn eval_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "eval",
        "--suite",
        "dynabarn",
        "--world-ids",
        "3,41",
        "--trials",
        "2",
        "--quiet",
        "--out",
        out,
    ];
    v.extend_from_slice(extra);
    v
}

#[test]
fn eval_writes_rows_and_summary() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    let o = run(&eval_args(out.to_str().unwrap(), &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("episodes.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5);
    assert!(lines[0].starts_with("suite,world,world_index,tier,trial,obstacles,outcome"));
    assert!(lines[1].starts_with("dynabarn,world_3,3,easy,0,5,"));
    assert!(lines[3].starts_with("dynabarn,world_41,41,hard,0,17,"));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "suite",
        "planner",
        "episodes",
        "success_rate",
        "collision_rate",
        "timeout_rate",
        "success_ci95",
        "tiers",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(s["episodes"], 4);
    assert_eq!(s["tiers"]["easy"]["episodes"], 2);
    assert_eq!(s["tiers"]["hard"]["episodes"], 2);
    let rate = s["success_rate"].as_f64().unwrap()
        + s["collision_rate"].as_f64().unwrap()
        + s["timeout_rate"].as_f64().unwrap();
    assert!((rate - 1.0).abs() < 1e-12);
    assert!(!out.join("episodes.partial.jsonl").exists());
    // The table goes to stdout.
    assert!(String::from_utf8_lossy(&o.stdout).contains("overall"));
}

#[test]
fn interrupted_runs_resume_to_the_same_rows() {
    let d = tempfile::tempdir().unwrap();
    let full = d.path().join("full");
    let part = d.path().join("part");
    let (full_s, part_s) = (full.to_str().unwrap(), part.to_str().unwrap());
    assert!(run(&eval_args(full_s, &[])).status.success());

    let o = run(&eval_args(part_s, &["--max-episodes", "3"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        !part.join("summary.json").exists(),
        "a stopped run must not look complete"
    );
    let partial = std::fs::read_to_string(part.join("episodes.partial.jsonl")).unwrap();
    assert_eq!(partial.lines().count(), 4, "header and three rows");

    // Without --resume the unfinished run is not overwritten.
    let o = run(&eval_args(part_s, &[]));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    // A different run may not resume it.
    let o = run(&eval_args(part_s, &["--resume", "--seed", "9"]));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("different run"), "{}", stderr(&o));

    // A torn last line (killed mid-write) is dropped and redone.
    std::fs::write(
        part.join("episodes.partial.jsonl"),
        format!("{partial}{{\"suite\":\"dyna"),
    )
    .unwrap();
    let o = run(&eval_args(part_s, &["--resume"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(full.join("episodes.csv")).unwrap(),
        std::fs::read_to_string(part.join("episodes.csv")).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(full.join("summary.json")).unwrap(),
        std::fs::read_to_string(part.join("summary.json")).unwrap()
    );
}

#[test]
fn bad_inputs_give_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let cfg = d.path().join("bad.toml");
    std::fs::write(&cfg, "[sim.lidar]\nbeems = 720\n").unwrap();
    let o = run(&[
        "eval",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        d.path().join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("beems"), "{e}");

    // A truncated Gazebo file (needs one from the DynaBARN distribution).
    if let Some(db) = lflh_sim::data::dynabarn_for_tests("bad_inputs (truncated world)") {
        let world = d.path().join("world_7.world");
        let src = std::fs::read_to_string(db.join("DynaBARN_worlds_60/world_7.world")).unwrap();
        std::fs::write(&world, &src[..src.len() / 2]).unwrap();
        let keyframes = db.join("obstacle_keyframes.csv");
        let o = run(&[
            "eval",
            "--worlds",
            world.to_str().unwrap(),
            "--keyframes",
            keyframes.to_str().unwrap(),
            "--out",
            d.path().join("y").to_str().unwrap(),
        ]);
        assert!(!o.status.success());
        let e = stderr(&o);
        assert!(
            e.contains("world_7.world") && e.contains("truncated"),
            "{e}"
        );
    }

    let o = run(&["eval", "--planner", "teleport"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown planner `teleport`"));
}

/// `eval --suite barn` scores the run with the official formula (checked here from the rows
/// alone: per trial success × OT / clip(AT, k·OT, 8·OT), averaged per world, then over the
/// worlds), `barn-report` tabulates runs per method, and bad input is refused with its name.
#[test]
fn barn_eval_scores_with_the_formula_and_barn_report_tabulates() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("barn");
    let o = run(&[
        "eval",
        "--suite",
        "barn",
        "--planner",
        "dwa-barn",
        "--world-ids",
        "36,42,6",
        "--trials",
        "2",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(out.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 6);
    let mut per_world: std::collections::BTreeMap<i64, Vec<(bool, f64, f64)>> = Default::default();
    for r in &rows {
        assert_eq!(r["suite"], "barn");
        per_world
            .entry(r["world_index"].as_i64().unwrap())
            .or_default()
            .push((
                r["outcome"] == "success",
                r["time_s"].as_f64().unwrap(),
                r["optimal_time_s"].as_f64().unwrap(),
            ));
    }
    let score = |k: f64| {
        let means: Vec<f64> = per_world
            .values()
            .map(|trials| {
                trials
                    .iter()
                    .map(|&(ok, at, ot)| {
                        if ok {
                            ot / at.max(k * ot).min(8.0 * ot)
                        } else {
                            0.0
                        }
                    })
                    .sum::<f64>()
                    / trials.len() as f64
            })
            .collect();
        means.iter().sum::<f64>() / means.len() as f64
    };
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let b = &s["barn"];
    assert_eq!(b["worlds"], 3);
    for (key, k) in [("score_k2", 2.0), ("score_k4", 4.0)] {
        let got = b[key].as_f64().unwrap();
        assert!(
            (got - score(k)).abs() < 1e-12,
            "{key}: {got} against {}",
            score(k)
        );
    }
    // Worlds 36 and 42 are passed (a score that says something), world 6 is not.
    assert!(b["score_k2"].as_f64().unwrap() > 0.05, "{b}");
    assert!(rows.iter().any(|r| r["outcome"] != "success"));

    // The table: one run and the same run as two "seeds" (mean ± sd).
    let rep = d.path().join("report");
    let o = run(&[
        "barn-report",
        "--method",
        &format!("DWA={}", out.display()),
        "--method",
        &format!("twice (k = 2)={},{}", out.display(), out.display()),
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(rep.join("barn.md")).unwrap();
    assert!(md.contains("| DWA | 1 | 6 |"), "{md}");
    assert!(
        md.contains("| twice (k = 2) | 2 | 6 |") && md.contains("± 0.000"),
        "{md}"
    );
    let csv = std::fs::read_to_string(rep.join("barn.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    // Per world, with the dataset's difficulty metrics beside each method's figures.
    let worlds = std::fs::read_to_string(rep.join("barn_worlds.csv")).unwrap();
    let lines: Vec<&str> = worlds.lines().collect();
    assert_eq!(lines.len(), 4, "{worlds}");
    assert!(
        lines[0].contains("tortuosity,difficulty,DWA success"),
        "{worlds}"
    );
    assert!(
        lines[1].starts_with("6,") && !lines[1].contains(",,"),
        "{worlds}"
    );
    for f in ["barn_difficulty.png", "barn_difficulty.svg"] {
        assert!(rep.join(f).metadata().unwrap().len() > 1000, "{f}");
    }

    // Bad input, each named.
    let o = run(&[
        "barn-report",
        "--method",
        "no-dirs",
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("expected LABEL=DIR"), "{}", stderr(&o));
    let missing = d.path().join("never-run");
    let o = run(&[
        "barn-report",
        "--method",
        &format!("x={}", missing.display()),
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("never-run"), "{}", stderr(&o));
    let o = run(&[
        "eval",
        "--suite",
        "barn",
        "--world-ids",
        "400",
        "--out",
        d.path().join("z").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("indices 0–299"), "{}", stderr(&o));
    let o = run(&[
        "eval",
        "--suite",
        "barn",
        "--worlds",
        missing.to_str().unwrap(),
        "--out",
        d.path().join("z").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("never-run"), "{}", stderr(&o));
}

#[test]
fn config_show_round_trips() {
    let o = run(&["config", "show"]);
    assert!(o.status.success());
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("c.toml");
    std::fs::write(&p, &o.stdout).unwrap();
    let o2 = run(&["config", "check", p.to_str().unwrap()]);
    assert!(o2.status.success(), "{}", stderr(&o2));
    // Read back, the printed configuration prints as itself: every setting survives the
    // round trip, none is dropped or changed (the defaults are not simply re-filled).
    let again = run(&["config", "show", "--config", p.to_str().unwrap()]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(
        String::from_utf8_lossy(&again.stdout),
        String::from_utf8_lossy(&o.stdout)
    );
    // A changed setting is carried, not reset to its default.
    let text = String::from_utf8_lossy(&o.stdout).replace("batch_size = 256", "batch_size = 77");
    assert_ne!(
        text,
        String::from_utf8_lossy(&o.stdout),
        "the planner's batch size is printed"
    );
    std::fs::write(&p, &text).unwrap();
    let changed = run(&["config", "show", "--config", p.to_str().unwrap()]);
    assert!(changed.status.success(), "{}", stderr(&changed));
    assert_eq!(String::from_utf8_lossy(&changed.stdout), text);
}

#[test]
fn shards_merge_into_the_unsharded_result() {
    let d = tempfile::tempdir().unwrap();
    let run = |extra: &[&str], out: &std::path::Path| {
        let mut a = vec![
            "eval",
            "--planner",
            "straight",
            "--world-ids",
            "0-9",
            "--quiet",
            "--out",
        ];
        a.push(out.to_str().unwrap());
        a.extend_from_slice(extra);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
            .args(&a)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let whole = d.path().join("whole");
    run(&[], &whole);
    let (s0, s1, s2) = (
        d.path().join("s0"),
        d.path().join("s1"),
        d.path().join("s2"),
    );
    run(&["--shard", "0/3"], &s0);
    run(&["--shard", "1/3"], &s1);
    run(&["--shard", "2/3"], &s2);
    let merged = d.path().join("merged");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args([
            "merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
            s2.to_str().unwrap(),
            "--out",
        ])
        .arg(&merged)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let a = std::fs::read_to_string(whole.join("episodes.csv")).unwrap();
    let b = std::fs::read_to_string(merged.join("episodes.csv")).unwrap();
    assert_eq!(a, b, "merging the shards gives the unsharded episodes");
    let sa: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("summary.json")).unwrap())
            .unwrap();
    let sb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(sa, sb);
    // A shard given twice is refused.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(["merge", s0.to_str().unwrap(), s0.to_str().unwrap(), "--out"])
        .arg(d.path().join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("given twice"));
    // A missing shard is refused, naming it.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(["merge", s0.to_str().unwrap(), s2.to_str().unwrap(), "--out"])
        .arg(d.path().join("partial"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("1/3") && e.contains("missing"), "{e}");
    assert!(!d.path().join("partial").join("summary.json").exists());
    // So is a shard of a differently split run.
    let other = d.path().join("other");
    run(&["--shard", "1/2"], &other);
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args([
            "merge",
            s0.to_str().unwrap(),
            other.to_str().unwrap(),
            s2.to_str().unwrap(),
            "--out",
        ])
        .arg(d.path().join("mixed"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another run"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(["eval", "--shard", "3/3", "--quiet"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("I/N"));
}

#[test]
fn demo_runs_end_to_end_and_caches_its_stages() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(["demo", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("Dyna-LfLH (L = 5)") && stdout.contains("DWA"),
        "{stdout}"
    );
    for f in [
        "report.md",
        "report/figure3.png",
        "report/figure4.png",
        "report/figure4.svg",
        "report/figure4.csv",
        "report/table2.csv",
        "planner/dyna-lflh-5/planner.onnx",
        "planner/dyna-lflh-5/best/model.safetensors",
    ] {
        assert!(out.join(f).exists(), "{f} is missing");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("Table II") && report.contains("Figure 4") && report.contains("Commit")
    );
    // A second run finds every stage cached and redoes nothing.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(["demo", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let stages = err.lines().filter(|l| l.starts_with('[')).count();
    let cached = err
        .lines()
        .filter(|l| l.starts_with('[') && l.ends_with(": cached"))
        .count();
    assert!(stages >= 10 && stages == cached, "{err}");
}

#[test]
fn a_recording_directory_that_cannot_be_made_leaves_no_partial_run() {
    let d = tempfile::tempdir().unwrap();
    let blocker = d.path().join("file");
    std::fs::write(&blocker, "not a directory").unwrap();
    let out = d.path().join("run");
    let eval = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
            .args([
                "eval",
                "--planner",
                "straight",
                "--world-ids",
                "0",
                "--quiet",
            ])
            .arg("--out")
            .arg(&out)
            .args(extra)
            .output()
            .unwrap()
    };
    let bad = blocker.join("logs");
    let o = eval(&["--record", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("recording directory"));
    assert!(!out.join("episodes.partial.jsonl").exists());
    // The next run needs no --resume.
    let o = eval(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The profile an MCAP file's header record names (after the magic: opcode 0x01, record
/// length, then the profile as a length-prefixed string).
fn mcap_profile(b: &[u8]) -> String {
    assert!(b.starts_with(b"\x89MCAP0\r\n") && b[8] == 0x01);
    let n = u32::from_le_bytes(b[17..21].try_into().unwrap()) as usize;
    String::from_utf8(b[21..21 + n].to_vec()).unwrap()
}

#[test]
fn eval_record_format_picks_the_logs_ros_version() {
    let d = tempfile::tempdir().unwrap();
    for (format, profile) in [
        (None, "ros1"),
        (Some("ros1"), "ros1"),
        (Some("ros2"), "ros2"),
    ] {
        let tag = format.unwrap_or("default");
        let logs = d.path().join(format!("logs-{tag}"));
        let out = d.path().join(format!("run-{tag}"));
        let mut args = vec![
            "eval",
            "--world-ids",
            "3",
            "--trials",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
            "--record",
            logs.to_str().unwrap(),
        ];
        if let Some(f) = format {
            args.extend(["--record-format", f]);
        }
        let o = run(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let b = std::fs::read(logs.join("dynabarn_world_3_t0.mcap")).unwrap();
        assert_eq!(mcap_profile(&b), profile, "--record-format {tag}");
    }
    // Without --record there is nothing to choose the format of.
    let o = run(&["eval", "--world-ids", "3", "--record-format", "ros2"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--record"), "{}", stderr(&o));
    let o = run(&["eval", "--record", "x", "--record-format", "ros3"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("ros2"), "{}", stderr(&o));
}
