//! A recording in the canonical 50 Hz CSV layout.
#![no_main]

#[path = "../calls/io.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::recording(data);
});
