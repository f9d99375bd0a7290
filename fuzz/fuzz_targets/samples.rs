//! Samples in the canonical layout at any rate (what import reads from a CSV log).
#![no_main]

#[path = "../calls/io.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::samples(data);
});
