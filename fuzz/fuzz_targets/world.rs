//! A Gazebo world file: parsed with the DynaBARN keyframes the program ships
//! (`lflh_sim::bundle`); a world that loads is also planned on (its static global path,
//! bounded by the grid limit) and instantiated (`calls/sim.rs`).
#![no_main]

#[path = "../calls/sim.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use lflh_sim::dynabarn::KeyframeLibrary;
use libfuzzer_sys::fuzz_target;
use std::sync::LazyLock;

static LIBRARY: LazyLock<KeyframeLibrary> =
    LazyLock::new(|| lflh_sim::bundle::keyframes().expect("the shipped keyframes load"));

fuzz_target!(|data: &[u8]| {
    let _ = calls::world(data, &LIBRARY);
});
