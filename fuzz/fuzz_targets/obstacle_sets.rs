//! An obstacle-set file as `planner train --samples` reads it (`calls/learn.rs`).
#![no_main]

#[path = "../calls/learn.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::obstacle_sets(data);
});
