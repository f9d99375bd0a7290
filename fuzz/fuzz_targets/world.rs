//! A Gazebo world file: parsed with the DynaBARN keyframes when the data are found
//! (`DYNA_LFLH_SHARED` or `../shared`), else with the seed keyframes; a world that loads is
//! also planned on (its static global path, bounded by the grid limit) and instantiated
//! (`calls/sim.rs`).
#![no_main]

#[path = "../calls/sim.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use lflh_sim::dynabarn::KeyframeLibrary;
use libfuzzer_sys::fuzz_target;
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

static LIBRARY: LazyLock<KeyframeLibrary> = LazyLock::new(|| {
    let shared = std::env::var_os("DYNA_LFLH_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    let file = shared.join("dynabarn/obstacle_keyframes.csv");
    // Without the data, the seed keyframes (which the seed world uses).
    let text = std::fs::read_to_string(&file)
        .unwrap_or_else(|_| include_str!("../corpus/keyframes/small.csv").to_string());
    KeyframeLibrary::parse(&text, &file).expect("the keyframes load")
});

fuzz_target!(|data: &[u8]| {
    let _ = calls::world(data, &LIBRARY);
});
