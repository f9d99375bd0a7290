//! A decoder problem file as `hallucinate decode` reads and solves it (`calls/learn.rs`).
#![no_main]

#[path = "../calls/learn.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::decoder_json(data);
});
