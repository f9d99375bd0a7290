//! A model directory (a planner's or a hallucination model's checkpoint: `state.json`,
//! `model.bpk`, `optimizer.bpk`) written from the input and loaded as `eval --planner` and
//! `hallucinate sample` load one (`calls/learn.rs` has the input's layout).
#![no_main]

#[path = "../calls/learn.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::LazyLock;

static DIR: LazyLock<PathBuf> =
    LazyLock::new(|| std::env::temp_dir().join(format!("lflh-fuzz-model-{}", std::process::id())));

fuzz_target!(|data: &[u8]| {
    let _ = calls::model_dir(data, &DIR);
});
