//! The obstacle keyframe table (`obstacle_keyframes.csv`).
#![no_main]

use lflh_sim::dynabarn::KeyframeLibrary;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = KeyframeLibrary::parse(text, Path::new("fuzz.csv"));
    }
});
