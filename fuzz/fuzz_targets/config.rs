//! A TOML config file as `--config` and `config check` read it (presets, every section's
//! validation), and the round trip of an accepted one through its own TOML (`calls/learn.rs`).
#![no_main]

#[path = "../calls/learn.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = calls::config(data);
});
