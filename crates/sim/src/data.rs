//! Locating the external data (`shared/`: DynaBARN worlds and keyframes, BARN).
//!
//! The data lives beside the repository, at `../shared` relative to its root. Tools and tests
//! may run from the root, from a crate directory, or from anywhere below, so the lookup walks
//! up from the current directory. `DYNA_LFLH_SHARED` overrides it.

use std::path::{Path, PathBuf};

/// The `shared/` directory, if it can be found.
pub fn shared_dir() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("DYNA_LFLH_SHARED") {
        return Some(PathBuf::from(p));
    }
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors()
        .map(|a| a.join("shared"))
        .find(|s| s.join("dynabarn").is_dir())
}

/// A path inside `shared/`, or the relative path `../shared/<rel>` (which then fails to open
/// with an error naming it) when the directory cannot be found.
pub fn shared_path(rel: impl AsRef<Path>) -> PathBuf {
    match shared_dir() {
        Some(s) => s.join(rel),
        None => Path::new("../shared").join(rel),
    }
}

/// The DynaBARN distribution (`shared/dynabarn`: the Gazebo world files, the keyframe table,
/// the reference positions), for the tests that check the shipped tables and the Gazebo
/// reader against it. Without it, prints a notice naming `test` and returns `None` (the test
/// is skipped: a bare clone runs the suite on the shipped tables alone), unless
/// `LFLH_REQUIRE_FIXTURE_TOOLS` is set (as CI sets it), which makes its absence a failure.
pub fn dynabarn_for_tests(test: &str) -> Option<PathBuf> {
    let dir = shared_dir()
        .map(|s| s.join("dynabarn"))
        .filter(|d| d.is_dir());
    if dir.is_none() {
        let msg = format!(
            "{test}: the DynaBARN distribution (../shared/dynabarn or $DYNA_LFLH_SHARED/dynabarn) is not here"
        );
        lflh_core::fixture::missing(&msg);
    }
    dir
}
