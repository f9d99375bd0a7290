//! `dyna-lflh planner train` and `eval --planner dyna-lflh:DIR` as a user runs them.

mod common;
use common::*;

#[test]
fn hallucinate_train_a_planner_and_evaluate_it() {
    let d = tempfile::tempdir().unwrap();
    let small = small_dyna_lflh(d.path());
    let (rec, sets, out, o) = (small.recording, small.samples, small.planner, small.train);
    ok(&o);
    assert!(
        text(&o.stderr).contains("data points"),
        "{}",
        text(&o.stderr)
    );
    let hist = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert_eq!(hist.lines().count(), 2, "{hist}");
    for f in [
        "model.bpk",
        "model.safetensors",
        "optimizer.bpk",
        "state.json",
    ] {
        assert!(out.join("checkpoint").join(f).exists(), "{f}");
        assert!(out.join("best").join(f).exists(), "best/{f}");
    }
    // A second run into the same directory needs --resume.
    let o = run(&[
        "planner",
        "train",
        "--recording",
        s(&rec),
        "--samples",
        s(&sets),
        "--out",
        s(&out),
        "--quiet",
    ]);
    assert!(!o.status.success() && text(&o.stderr).contains("--resume"));

    let onnx = d.path().join("p.onnx");
    ok(&run(&[
        "planner",
        "export",
        "--model",
        s(&out),
        "--out",
        s(&onnx),
    ]));
    assert!(std::fs::metadata(&onnx).unwrap().len() > 500_000);
    assert!(onnx.with_extension("safetensors").exists());

    // A training directory that never chose its best/ is refused, naming the way out; its
    // checkpoint/ deploys when asked for by name.
    let partial = d.path().join("partial");
    std::fs::create_dir_all(partial.join("checkpoint")).unwrap();
    for e in std::fs::read_dir(out.join("checkpoint")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), partial.join("checkpoint").join(e.file_name())).unwrap();
    }
    let o = run(&["planner", "probe", "--model", s(&partial)]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("without best/"),
        "{}",
        text(&o.stderr)
    );
    ok(&run(&[
        "planner",
        "probe",
        "--model",
        s(&partial.join("checkpoint")),
    ]));

    // The audit of the risk head: closed loop, in view and held out, with its JSON.
    let audit = d.path().join("audit.json");
    let o = run(&[
        "planner",
        "audit",
        "--model",
        s(&out),
        "--suite",
        "arena",
        "--trials",
        "2",
        "--recording",
        s(&rec),
        "--samples",
        s(&sets),
        "--out",
        s(&audit),
    ]);
    ok(&o);
    let printed = text(&o.stdout);
    for want in [
        "closed loop",
        "in view",
        "held-out data",
        "recall",
        "by robot speed",
    ] {
        assert!(printed.contains(want), "{want}: {printed}");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&audit).unwrap()).unwrap();
    assert_eq!(j["episodes"], 2);
    assert!(j["held_out_figures"]["AUC"].as_f64().is_some(), "{j}");
    let o = run(&[
        "planner",
        "audit",
        "--model",
        s(&out),
        "--suite",
        "arena",
        "--trials",
        "0",
    ]);
    assert!(!o.status.success() && text(&o.stderr).contains("--trials"));

    let ev = d.path().join("ev");
    let planner = format!("dyna-lflh:{}", s(&out));
    let o = run(&[
        "eval",
        "--planner",
        &planner,
        "--world-ids",
        "3",
        "--trials",
        "1",
        "--recovery",
        "off",
        "--out",
        s(&ev),
        "--quiet",
    ]);
    ok(&o);
    let summary = std::fs::read_to_string(ev.join("summary.json")).unwrap();
    assert!(summary.contains("no-recovery"), "{summary}");
    // The wrong kind of network for the prefix is refused.
    let o = run(&[
        "eval",
        "--planner",
        &format!("lflh:{}", s(&out)),
        "--world-ids",
        "3",
        "--trials",
        "1",
        "--out",
        s(&ev),
        "--quiet",
    ]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("not lflh"), "{}", text(&o.stderr));

    // A damaged obstacle-set file names the file and the line.
    let bad = d.path().join("bad.csv");
    std::fs::write(
        &bad,
        "window,t,sample,obstacle,x0,y0,vx,vy,a,b\n100,2.00,0,0,1.0,NaN,0,0,0.5,0.5\n",
    )
    .unwrap();
    let o = run(&[
        "planner",
        "train",
        "--recording",
        s(&rec),
        "--samples",
        s(&bad),
        "--out",
        s(&d.path().join("q")),
        "--quiet",
    ]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("bad.csv line 2") && e.contains("finite"), "{e}");

    // A shuffled or repeated set would be another data set: refused, naming the line.
    for (rows, line) in [
        (
            "200,4.00,0,0,1.0,0.3,0,0,0.5,0.5\n100,2.00,0,0,1.0,0.3,0,0,0.5,0.5\n",
            "line 3",
        ),
        (
            "100,2.00,1,0,1.0,0.3,0,0,0.5,0.5\n100,2.00,0,0,1.0,0.3,0,0,0.5,0.5\n",
            "line 3",
        ),
        (
            "100,2.00,0,0,1.0,0.3,0,0,0.5,0.5\n200,4.00,0,0,1.0,0.3,0,0,0.5,0.5\n100,2.00,0,0,1.0,0.3,0,0,0.5,0.5\n",
            "line 4",
        ),
    ] {
        std::fs::write(
            &bad,
            format!("window,t,sample,obstacle,x0,y0,vx,vy,a,b\n{rows}"),
        )
        .unwrap();
        let o = run(&[
            "planner",
            "train",
            "--recording",
            s(&rec),
            "--samples",
            s(&bad),
            "--out",
            s(&d.path().join("q")),
            "--quiet",
        ]);
        assert!(!o.status.success());
        let e = text(&o.stderr);
        assert!(
            e.contains(&format!("bad.csv {line}")) && e.contains("increasing (window, sample)"),
            "{e}"
        );
    }
}

/// DAgger for the risk head, as a user runs it: a trained planner drives in random fields,
/// its states join a new training with their true risk labels, and the audit scores the
/// held-out ones.
#[test]
fn dagger_states_train_and_audit_a_risk_head() {
    let d = tempfile::tempdir().unwrap();
    let small = small_dyna_lflh(d.path());
    ok(&small.train);
    let states = d.path().join("dagger.csv");
    let o = run(&[
        "planner",
        "expert-data",
        "--student",
        s(&small.planner),
        "--hours",
        "0.01",
        "--roombas",
        "--out",
        s(&states),
        "--quiet",
    ]);
    ok(&o);
    assert!(
        text(&o.stdout).contains("student under the expert's labels"),
        "{}",
        text(&o.stdout)
    );
    // The file says its fields kept their Roombas, so training rebuilds the same fields.
    let file = std::fs::read_to_string(&states).unwrap();
    let mut lines = file.lines();
    assert!(lines.next().unwrap().ends_with(",roombas"));
    assert!(lines.all(|l| l.ends_with(",1")), "every point flagged");
    let out = d.path().join("p-dagger");
    let train = |extra: &[&str], out: &std::path::Path| {
        let mut args = vec![
            "planner",
            "train",
            "--history",
            "3",
            "--recording",
            s(&small.recording),
            "--samples",
            s(&small.samples),
            "--dagger",
            s(&states),
            "--epochs",
            "1",
            "--select-on",
            "loss",
            "--out",
            s(out),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let o = train(&[], &out);
    ok(&o);
    assert!(
        text(&o.stderr).contains("risk-labelled states"),
        "{}",
        text(&o.stderr)
    );
    let inputs = std::fs::read_to_string(out.join("inputs.json")).unwrap();
    assert!(inputs.contains("dagger"), "{inputs}");
    // Behaviour cloning learns commands, not risk: refused, naming the flag.
    let o = train(&["--method", "bc"], &d.path().join("bc"));
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("--dagger"), "{}", text(&o.stderr));
    let o = run(&[
        "planner",
        "audit",
        "--model",
        s(&out),
        "--suite",
        "arena",
        "--trials",
        "2",
        "--dagger",
        s(&states),
    ]);
    ok(&o);
    assert!(
        text(&o.stderr).contains("held-out DAgger states"),
        "{}",
        text(&o.stderr)
    );
    assert!(
        text(&o.stdout).contains("held-out data"),
        "{}",
        text(&o.stdout)
    );
}
