//! Helpers shared by the command-line tests: run the binary, read its output.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `dyna-lflh` with `args`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dyna-lflh"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// Bytes of stdout or stderr as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Asserts the command succeeded, showing its output if not.
pub fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "failed:\n{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
}

/// What [`small_dyna_lflh`] made.
pub struct SmallPipeline {
    /// A generated 1-minute recording.
    pub recording: PathBuf,
    /// Obstacle sets sampled from a 2-epoch hallucination model.
    pub samples: PathBuf,
    /// The trained planner's directory (Dyna-LfLH, L = 3, one epoch).
    pub planner: PathBuf,
    /// What `planner train` printed.
    pub train: Output,
}

/// The whole pipeline at the smallest scale, in `dir`: a recording, a hallucination model, its
/// obstacle sets and a Dyna-LfLH planner trained on them.
pub fn small_dyna_lflh(dir: &Path) -> SmallPipeline {
    let recording = dir.join("rec.csv");
    ok(&run(&[
        "data",
        "generate",
        "--minutes",
        "1",
        "--seed",
        "3",
        "--quiet",
        "--out",
        s(&recording),
    ]));
    let hc = dir.join("h.toml");
    std::fs::write(&hc, "[hallucinate]\nepochs = 2\nbatches_per_epoch = 2\n").unwrap();
    let h = dir.join("h");
    ok(&run(&[
        "hallucinate",
        "train",
        "--recording",
        s(&recording),
        "--config",
        s(&hc),
        "--out",
        s(&h),
        "--quiet",
    ]));
    let samples = dir.join("sets.csv");
    ok(&run(&[
        "hallucinate",
        "sample",
        "--model",
        s(&h),
        "--recording",
        s(&recording),
        "--stride",
        "5",
        "--out",
        s(&samples),
        "--quiet",
    ]));
    let planner = dir.join("p");
    let train = train_small_planner(&recording, &samples, &planner, &[]);
    SmallPipeline {
        recording,
        samples,
        planner,
        train,
    }
}

/// `planner train` of [`small_dyna_lflh`]'s planner (Dyna-LfLH, L = 3, one epoch) on a
/// recording and its obstacle sets into `out`, with `extra` arguments (a `--config`, say).
pub fn train_small_planner(recording: &Path, samples: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "planner",
        "train",
        "--method",
        "dyna-lflh",
        "--history",
        "3",
        "--recording",
        s(recording),
        "--samples",
        s(samples),
        "--epochs",
        "1",
        "--out",
        s(out),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    run(&args)
}
