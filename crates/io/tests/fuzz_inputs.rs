//! Every kept fuzz input of the recording, samples and ROS-log readers (`fuzz/corpus`, and the
//! crashes the fuzzers found, `fuzz/regressions`) through the fuzz targets' own calls
//! (`fuzz/calls/io.rs`), on the normal toolchain: each must give a result or an error, never a
//! panic.

#[path = "../../../fuzz/calls/io.rs"]
mod calls;
#[path = "../../../fuzz/calls/kept.rs"]
mod kept;

use lflh_io::ImportConfig;
use std::path::Path;

#[test]
fn kept_csv_inputs_never_panic() {
    let (mut recordings, mut samples) = (0, 0);
    for f in kept::inputs("recording") {
        recordings += calls::recording(&std::fs::read(&f).unwrap()) as usize;
    }
    for f in kept::inputs("samples") {
        samples += calls::samples(&std::fs::read(&f).unwrap()) as usize;
    }
    // The seeds themselves are valid files.
    assert!(recordings >= 1 && samples >= 1, "{recordings} {samples}");
}

#[test]
fn kept_ros_log_inputs_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("log");
    let mut imported = 0;
    for f in kept::inputs("ros_log") {
        if let Ok(imp) = calls::ros_log(&std::fs::read(&f).unwrap(), &file) {
            assert!(imp.recording.len() > 10, "{}", f.display());
            imported += 1;
        }
    }
    // The seed logs (a plain and a bz2 bag, a zstd MCAP) import.
    assert!(imported >= 3, "{imported} seed logs imported");
}

#[test]
fn an_mcap_length_field_beyond_its_record_is_refused_before_allocating() {
    // Found by fuzzing: a channel record whose topic states 4 GiB - 2 bytes; the crate
    // reserved that much before finding the record too short.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions/ros_log");
    let f = root.join("mcap-channel-topic-4gib");
    let e = match lflh_io::import(&f, &ImportConfig::default(), &mut |_| {}) {
        Ok(_) => panic!("a damaged file imported"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("mcap-channel-topic-4gib") && e.contains("states a field longer than itself"),
        "{e}"
    );
}
