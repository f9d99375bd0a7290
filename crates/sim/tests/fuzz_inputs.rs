//! Every kept fuzz input of the world, keyframe and BARN readers (`fuzz/corpus`, and the crashes the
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

#[test]
fn kept_barn_inputs_never_panic() {
    let files = kept::inputs("barn");
    assert!(!files.is_empty());
    let loaded: usize = files
        .iter()
        .map(|f| calls::barn(&std::fs::read(f).unwrap()))
        .sum();
    // The seed table (two rows of the shipped one) loads, and so does the seed array.
    assert!(loaded >= 2, "no kept BARN input loads");
    let npy = files
        .iter()
        .find(|f| f.extension().is_some_and(|e| e == "npy"));
    let a = lflh_sim::npy::parse(&std::fs::read(npy.unwrap()).unwrap(), Path::new("seed")).unwrap();
    assert_eq!(a.shape, vec![3, 2]);
}
