//! Atomic checkpoint directories: everything is written into a fresh sibling directory,
//! which then replaces the old checkpoint, so a crash never leaves a half-written one.

use std::path::{Path, PathBuf};

/// Writes `dir` through `fill` (which gets the temporary directory). On error, returns the
/// path concerned and the message; the previous checkpoint, if any, is untouched.
pub fn write_dir(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), (PathBuf, String)> {
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| (parent.to_path_buf(), e.to_string()))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| (tmp.clone(), e.to_string()))?;
    if let Err(m) = fill(&tmp) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err((tmp, m));
    }
    // Swap: the old checkpoint is removed only after the new one is in place.
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| (dir.to_path_buf(), e.to_string()))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| (dir.to_path_buf(), e.to_string()))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}
