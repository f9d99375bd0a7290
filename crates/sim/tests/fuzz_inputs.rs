//! Every kept fuzz input of the world and keyframe readers (`fuzz/corpus`, and the crashes the
//! fuzzers found, `fuzz/regressions`) through the same calls as the fuzz targets, on the
//! normal toolchain: each must give a result or an error, never a panic or a hang.

use lflh_core::rng::rng_for;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::dynabarn::{DynaBarnTask, KeyframeLibrary, parse_world};
use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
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

/// The library the world target uses when the DynaBARN data are absent.
fn seed_library() -> KeyframeLibrary {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus/keyframes/small.csv");
    KeyframeLibrary::load(&p).expect("the seed keyframes load")
}

#[test]
fn kept_world_inputs_never_panic() {
    let lib = seed_library();
    let files = inputs("world");
    assert!(!files.is_empty());
    let mut loaded = 0;
    for f in &files {
        let text = String::from_utf8_lossy(&std::fs::read(f).unwrap()).into_owned();
        if let Ok(world) = parse_world(f, &text, &lib) {
            loaded += 1;
            let task = DynaBarnTask::default();
            if let Ok(path) = world.global_path(&task, &GlobalPlannerConfig::default()) {
                let _ = world.instantiate(&task, &path, &mut rng_for(0, &[]));
            }
        }
    }
    // The hand-written seed is a valid world (with the seed keyframes).
    assert!(loaded >= 1, "no kept world input loads");
}

#[test]
fn kept_keyframe_inputs_never_panic() {
    let files = inputs("keyframes");
    assert!(!files.is_empty());
    for f in &files {
        let text = String::from_utf8_lossy(&std::fs::read(f).unwrap()).into_owned();
        let _ = KeyframeLibrary::parse(&text, f);
    }
    assert_eq!(seed_library().len(), 2);
}
