//! A recording in the canonical 50 Hz CSV layout.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = lflh_io::csv::parse_recording(text, Path::new("fuzz.csv"));
    }
});
