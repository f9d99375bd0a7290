//! Helpers shared by the command-line tests: run the binary, read its output.

#![allow(dead_code)]

use std::path::Path;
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
