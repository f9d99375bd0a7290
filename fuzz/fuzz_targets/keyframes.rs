//! The obstacle keyframe table (`obstacle_keyframes.csv`).
#![no_main]

#[path = "../calls/sim.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::keyframes(data);
});
