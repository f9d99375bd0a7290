//! What the `recording`, `samples` and `ros_log` fuzz targets do with an input, shared by the
//! targets and by the normal test suite's replay of the kept inputs
//! (`crates/io/tests/fuzz_inputs.rs`).

use lflh_io::msgs::{Encoding, decode_odometry, decode_twist, decode_twist_stamped};
use lflh_io::{ImportConfig, Imported};
use std::path::Path;

/// Parses a 50 Hz recording CSV; true when it loaded.
pub fn recording(data: &[u8]) -> bool {
    std::str::from_utf8(data)
        .is_ok_and(|t| lflh_io::csv::parse_recording(t, Path::new("fuzz.csv")).is_ok())
}

/// Parses samples at any rate; true when they loaded.
pub fn samples(data: &[u8]) -> bool {
    std::str::from_utf8(data)
        .is_ok_and(|t| lflh_io::csv::parse_samples(t, Path::new("fuzz.csv")).is_ok())
}

/// Decodes the bytes as single odometry and twist messages in both encodings, then writes them
/// to `file` and imports it as a log (a bag or an MCAP file, told apart by their magic).
pub fn ros_log(data: &[u8], file: &Path) -> lflh_io::Result<Imported> {
    for enc in [Encoding::Ros1, Encoding::Cdr] {
        let _ = decode_odometry(enc, data);
        let _ = decode_twist(enc, data);
        let _ = decode_twist_stamped(enc, data);
    }
    std::fs::write(file, data).expect("write the input");
    lflh_io::import(file, &ImportConfig::default(), &mut |_| {})
}
