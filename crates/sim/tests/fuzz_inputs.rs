//! Every kept fuzz input of the world and keyframe readers (`fuzz/corpus`, and the crashes the
//! fuzzers found, `fuzz/regressions`) through the fuzz targets' own calls (`fuzz/calls/sim.rs`),
//! on the normal toolchain: each must give a result or an error, never a panic or a hang.

#[path = "../../../fuzz/calls/sim.rs"]
mod calls;
#[path = "../../../fuzz/calls/kept.rs"]
mod kept;

use lflh_sim::dynabarn::KeyframeLibrary;
use std::path::Path;

/// The library the world target uses when the DynaBARN data are absent.
fn seed_library() -> KeyframeLibrary {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus/keyframes/small.csv");
    KeyframeLibrary::load(&p).expect("the seed keyframes load")
}

#[test]
fn kept_world_inputs_never_panic() {
    let lib = seed_library();
    let files = kept::inputs("world");
    assert!(!files.is_empty());
    let loaded = files
        .iter()
        .filter(|f| calls::world(&std::fs::read(f).unwrap(), &lib).is_some())
        .count();
    // The hand-written seed is a valid world (with the seed keyframes).
    assert!(loaded >= 1, "no kept world input loads");
}

#[test]
fn kept_keyframe_inputs_never_panic() {
    let files = kept::inputs("keyframes");
    assert!(!files.is_empty());
    for f in &files {
        let _ = calls::keyframes(&std::fs::read(f).unwrap());
    }
    assert_eq!(seed_library().len(), 2);
}
