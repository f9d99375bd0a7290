//! Atomic file writes ([`lflh_core::atomic`]) with this crate's error type.

use crate::error::{Error, Result};
use std::path::Path;

/// Writes `bytes` to `path` atomically ([`lflh_core::atomic::write_atomic`]): a crash or a
/// full disk leaves the old file (or none), never a half-written one under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    lflh_core::atomic::write_atomic(path, bytes).map_err(|e| Error::io(&e.path, e.err))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_and_leaves_no_temporaries() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/r.csv");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
        // A target that cannot be written (a directory) fails and leaves nothing behind.
        let target = d.path().join("sub");
        let e = write_atomic(&target, b"x").unwrap_err().to_string();
        assert!(e.contains(&target.display().to_string()), "{e}");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("sub")]);
    }
}
