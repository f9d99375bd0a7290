//! `dyna-lflh hallucinate decode | train | sample | plot` as a user runs them.

mod common;
use common::*;

use serde_json::Value;

#[test]
fn decode_follows_the_json_interface() {
    let d = tempfile::tempdir().unwrap();
    // A curved reference, one moving circle touching it, one ellipse far away.
    let reference: Vec<[f64; 2]> = (0..17)
        .map(|j| {
            let t = (j as f64 - 1.0) * 0.15;
            [t, 0.2 * t * t]
        })
        .collect();
    let upstream: Vec<[f64; 2]> = (0..17).map(|j| [0.1 * j as f64, -0.05]).collect();
    let problems = serde_json::json!({
        "problems": [
            {
                "reference": reference,
                "obstacles": [{"p0": [1.0, 1.1], "v": [0.0, -0.2], "radius": 0.5},
                              {"p0": [9.0, -9.0], "semi_axes": [0.3, 0.4]}],
                "upstream": upstream
            },
            { "reference": reference, "obstacles": [] },
            { "reference": reference, "obstacles": [{"p0": [1.0, 1.0], "radius": -1.0}] },
            { "reference": reference, "obstacles": [{"p0": [1.0, 1.0]}] }
        ]
    });
    let input = d.path().join("p.json");
    let output = d.path().join("s.json");
    std::fs::write(&input, problems.to_string()).unwrap();
    let o = run(&[
        "hallucinate",
        "decode",
        "--input",
        s(&input),
        "--output",
        s(&output),
    ]);
    ok(&o);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    let sols = v["solutions"].as_array().unwrap();
    assert_eq!(sols.len(), 4, "one slot per problem, failures included");
    let first = &sols[0];
    let cp = first["control_points"].as_array().unwrap();
    assert_eq!(cp.len(), 17);
    // End points are fixed to the reference.
    assert_eq!(cp[0][0].as_f64().unwrap(), reference[0][0]);
    assert_eq!(cp[16][1].as_f64().unwrap(), reference[16][1]);
    assert!(first["objective"].as_f64().unwrap() > 0.0);
    let active = first["active"].as_array().unwrap();
    assert_eq!(active.len(), 2);
    assert!(active[0].as_array().unwrap().iter().any(|a| a == 1));
    assert!(active[1].as_array().unwrap().iter().all(|a| a == 0));
    let grad = first["grad"].as_array().unwrap();
    assert!(grad[0]["radius"].is_number() && grad[1]["semi_axes"].is_array());
    // Without upstream there is no gradient; with no obstacles the plan is the straight,
    // evenly spaced line between the end points (zero second and third differences).
    assert!(sols[1].get("grad").is_none());
    let cp1 = sols[1]["control_points"].as_array().unwrap();
    for (j, c) in cp1.iter().enumerate() {
        let f = j as f64 / 16.0;
        let want = reference[0][1] + f * (reference[16][1] - reference[0][1]);
        assert!((c[1].as_f64().unwrap() - want).abs() < 1e-9);
    }
    assert!(sols[2]["error"].as_str().unwrap().contains("size"));
    assert!(sols[3]["error"].as_str().unwrap().contains("radius"));

    // The interface's window is 17 points: 16 or 18 is an error of that problem.
    let short = serde_json::json!({"problems": [
        {"reference": &reference[..16]},
        {"reference": reference.iter().chain(&reference[..1]).collect::<Vec<_>>()},
    ]});
    std::fs::write(&input, short.to_string()).unwrap();
    ok(&run(&[
        "hallucinate",
        "decode",
        "--input",
        s(&input),
        "--output",
        s(&output),
    ]));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    for (k, n) in [(0, 16), (1, 18)] {
        let e = v["solutions"][k]["error"].as_str().unwrap();
        assert!(
            e.contains("17 points") && e.contains(&format!("got {n}")),
            "{e}"
        );
    }
    // Constants that cannot give a solution are refused before any problem is solved.
    for (params, key) in [
        (serde_json::json!({"knot_dt": 0.0}), "knot_dt"),
        (serde_json::json!({"lambda_coll": 1e300}), "lambda_coll"),
        (serde_json::json!({"v_max": -1.0}), "v_max"),
        (serde_json::json!({"a_max": -1.0}), "a_max"),
        (serde_json::json!({"clearance": -1.0}), "clearance"),
    ] {
        let file = serde_json::json!({"params": params, "problems": [{"reference": reference}]});
        std::fs::write(&input, file.to_string()).unwrap();
        let o = run(&["hallucinate", "decode", "--input", s(&input)]);
        assert!(!o.status.success(), "{params}");
        let e = text(&o.stderr);
        assert!(e.contains("p.json") && e.contains(key), "{e}");
    }

    // A file that is not a problem set names itself.
    std::fs::write(&input, "{\"problems\": 3}").unwrap();
    let o = run(&["hallucinate", "decode", "--input", s(&input)]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("p.json"), "{}", text(&o.stderr));
}

#[test]
fn train_resume_sample_and_plot() {
    let d = tempfile::tempdir().unwrap();
    let rec = d.path().join("rec.csv");
    ok(&run(&[
        "data",
        "generate",
        "--minutes",
        "0.5",
        "--seed",
        "1",
        "--quiet",
        "--out",
        s(&rec),
    ]));
    let cfg = d.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[hallucinate]\nepochs = 4\nbatches_per_epoch = 2\ncheckpoint_every = 2\n",
    )
    .unwrap();
    let out = d.path().join("run");
    let train = |extra: &[&str]| {
        let mut a = vec![
            "hallucinate",
            "train",
            "--recording",
            s(&rec),
            "--config",
            s(&cfg),
            "--out",
            s(&out),
            "--quiet",
        ];
        a.extend_from_slice(extra);
        run(&a)
    };
    let o = train(&["--epochs", "2"]);
    ok(&o);
    assert!(text(&o.stdout).contains("explained"), "{}", text(&o.stdout));
    // Training again into the same directory needs --resume.
    let o = train(&[]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--resume"), "{}", text(&o.stderr));
    // A resume must go on with the same recording: another file with other content is
    // refused, naming it.
    let other = d.path().join("other.csv");
    let mut bytes = std::fs::read(&rec).unwrap();
    bytes.extend_from_slice(b"\n");
    std::fs::write(&other, bytes).unwrap();
    let o = run(&[
        "hallucinate",
        "train",
        "--recording",
        s(&other),
        "--config",
        s(&cfg),
        "--out",
        s(&out),
        "--quiet",
        "--resume",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("other.csv") && e.contains("not the recording"),
        "{e}"
    );
    let o = train(&["--resume"]);
    ok(&o);
    assert!(text(&o.stderr).contains("resuming"), "{}", text(&o.stderr));
    // --resume where there is nothing to resume says so.
    let fresh = d.path().join("fresh");
    let o = run(&[
        "hallucinate",
        "train",
        "--recording",
        s(&rec),
        "--config",
        s(&cfg),
        "--epochs",
        "1",
        "--out",
        s(&fresh),
        "--quiet",
        "--resume",
    ]);
    ok(&o);
    assert!(
        text(&o.stderr).contains("no checkpoint"),
        "{}",
        text(&o.stderr)
    );
    let hist = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert_eq!(
        hist.lines().count(),
        1 + 4,
        "header and four epochs:\n{hist}"
    );
    let q: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("quality.json")).unwrap()).unwrap();
    assert_eq!(q["epochs"], 4);
    // No temporary checkpoint directories are left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let samples = d.path().join("sets.csv");
    let o = run(&[
        "hallucinate",
        "sample",
        "--model",
        s(&out),
        "--recording",
        s(&rec),
        "--stride",
        "10",
        "--out",
        s(&samples),
        "--quiet",
    ]);
    ok(&o);
    let csv = std::fs::read_to_string(&samples).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "window,t,sample,obstacle,x0,y0,vx,vy,a,b,goal_x,goal_y,label"
    );
    // The default proposal sets no goal or label of its own: the last three fields are empty.
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 13, "{l}");
            assert!(
                f[10].is_empty() && f[11].is_empty() && f[12].is_empty(),
                "{l}"
            );
            f[..10].iter().map(|v| v.parse().unwrap()).collect()
        })
        .collect();
    assert!(!rows.is_empty());
    for r in &rows {
        assert!(
            r[2] < 4.0 && r[3] == 0.0 && r[8] == 0.5 && r[9] == 0.5,
            "{r:?}"
        );
        // t is the recording time of the window's t = 0 sample (50 Hz).
        assert!((r[1] - r[0] * 0.02).abs() < 1e-6);
    }
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(samples.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(
        meta["counts"]["accepted"].as_u64().unwrap() as usize,
        rows.len()
    );

    let figs = d.path().join("figs");
    let o = run(&[
        "hallucinate",
        "plot",
        "--model",
        s(&out),
        "--recording",
        s(&rec),
        "--out",
        s(&figs),
    ]);
    ok(&o);
    for f in [
        "figure3.png",
        "figure3.svg",
        "training_curves.png",
        "training_curves.svg",
    ] {
        let meta = std::fs::metadata(figs.join(f)).unwrap();
        assert!(meta.len() > 1000, "{f} is too small");
    }
    let svg = std::fs::read_to_string(figs.join("figure3.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("robot"));

    // A directory without a model is a clear error.
    let o = run(&[
        "hallucinate",
        "sample",
        "--model",
        s(d.path()),
        "--recording",
        s(&rec),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("not a hallucination model"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn a_diverging_run_stops_with_a_clear_message() {
    let d = tempfile::tempdir().unwrap();
    let rec = d.path().join("rec.csv");
    ok(&run(&[
        "data",
        "generate",
        "--minutes",
        "0.5",
        "--seed",
        "2",
        "--quiet",
        "--out",
        s(&rec),
    ]));
    // An absurd learning rate: the parameters blow up and the loss stops being finite.
    let cfg = d.path().join("c.toml");
    std::fs::write(
        &cfg,
        "[hallucinate]\nepochs = 30\nbatches_per_epoch = 2\ncheckpoint_every = 1\nlearning_rate = 1e30\n",
    )
    .unwrap();
    let out = d.path().join("run");
    let o = run(&[
        "hallucinate",
        "train",
        "--recording",
        s(&rec),
        "--config",
        s(&cfg),
        "--out",
        s(&out),
        "--quiet",
    ]);
    assert!(!o.status.success(), "{}", text(&o.stdout));
    let e = text(&o.stderr);
    assert!(e.contains("non-finite"), "{e}");
    if e.contains("checkpoint") && !e.contains("before the first checkpoint") {
        // The last good checkpoint is still loadable.
        assert!(out.join("checkpoint").join("state.json").exists());
    }
}
