//! Every kept fuzz input of the config, decoder-file, obstacle-set and model-directory readers
//! (`fuzz/corpus`, and the crashes the fuzzers found, `fuzz/regressions`) through the fuzz
//! targets' own calls (`fuzz/calls/learn.rs`), on the normal toolchain: each must give a
//! result or an error, never a panic, and the seeds themselves must load.

#[path = "../../../fuzz/calls/learn.rs"]
mod calls;
#[path = "../../../fuzz/calls/kept.rs"]
mod kept;

fn loaded(target: &str, call: impl Fn(&[u8]) -> bool) -> usize {
    kept::inputs(target)
        .iter()
        .filter(|f| call(&std::fs::read(f).unwrap()))
        .count()
}

#[test]
fn kept_config_inputs_never_panic() {
    // The defaults (`config show`) and a preset with overrides.
    assert!(loaded("config", calls::config) >= 2);
}

#[test]
fn kept_decoder_files_never_panic() {
    assert!(loaded("decoder_json", calls::decoder_json) >= 1);
}

#[test]
fn kept_obstacle_set_files_never_panic() {
    // The demo's first sets, sets with goals and labels, and the first format's header.
    assert!(loaded("obstacle_sets", calls::obstacle_sets) >= 3);
}

#[test]
fn kept_model_directories_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("model");
    // A planner checkpoint (32 beams) and a hallucination model's.
    assert!(loaded("model_dir", |b| calls::model_dir(b, &d)) >= 2);
}
