//! The kept inputs of a fuzz target: its corpus and the crashes found (`fuzz/corpus/TARGET`,
//! `fuzz/regressions/TARGET`), for the normal test suite's replay.

use std::path::{Path, PathBuf};

/// Every kept input file of `target`, sorted.
pub fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut files: Vec<PathBuf> = ["corpus", "regressions"]
        .iter()
        .filter_map(|d| std::fs::read_dir(root.join(d).join(target)).ok())
        .flatten()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().is_some_and(|n| n != ".keep"))
        .collect();
    files.sort();
    files
}
