//! Outside tools for tests: an interpreter that has the Python modules a test needs, under
//! the project's rule for missing tools.
//!
//! A test that needs such a tool asks [`python_with`]. Without one it says so loudly and is
//! skipped, unless `LFLH_REQUIRE_FIXTURE_TOOLS` is set (as CI sets it), which makes a missing
//! tool a failure. `LFLH_FIXTURE_PYTHON` names the interpreter to try first.

use std::path::PathBuf;
use std::process::Command;

/// The first of `$LFLH_FIXTURE_PYTHON`, `/usr/bin/python3` and `python3` that can
/// `import {modules}`, or `None` after printing a skip notice that ends with `install` (how
/// to get them). Panics instead when `LFLH_REQUIRE_FIXTURE_TOOLS` is set.
pub fn python_with(modules: &str, install: &str) -> Option<PathBuf> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("LFLH_FIXTURE_PYTHON") {
        candidates.push(p.into());
    }
    candidates.push("/usr/bin/python3".into());
    candidates.push("python3".into());
    let found = candidates.into_iter().find(|py| {
        Command::new(py)
            .args(["-c", &format!("import {modules}")])
            .output()
            .is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        let msg = format!(
            "no Python with `{modules}` (tried $LFLH_FIXTURE_PYTHON, /usr/bin/python3, python3); {install}"
        );
        missing(&msg);
    }
    found
}

/// What a test does when an outside tool or data set it needs is not here: prints a skip
/// notice with `msg` (the test then returns early), or panics with it when
/// `LFLH_REQUIRE_FIXTURE_TOOLS` is set (as CI sets it).
pub fn missing(msg: &str) {
    if std::env::var_os("LFLH_REQUIRE_FIXTURE_TOOLS").is_some() {
        panic!("{msg} (LFLH_REQUIRE_FIXTURE_TOOLS is set)");
    }
    eprintln!("\n!!!!!!!! SKIPPED: {msg} !!!!!!!!\n");
}
