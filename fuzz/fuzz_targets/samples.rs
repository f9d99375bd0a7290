//! Samples in the canonical layout at any rate (what import reads from a CSV log).
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = lflh_io::csv::parse_samples(text, Path::new("fuzz.csv"));
    }
});
