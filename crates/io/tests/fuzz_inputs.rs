//! Every kept fuzz input of the recording, samples and ROS-log readers (`fuzz/corpus`, and the
//! crashes the fuzzers found, `fuzz/regressions`) through the same calls as the fuzz targets,
//! on the normal toolchain: each must give a result or an error, never a panic.

use lflh_io::ImportConfig;
use lflh_io::msgs::{Encoding, decode_odometry, decode_twist};
use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut files: Vec<PathBuf> = ["corpus", "regressions"]
        .iter()
        .filter_map(|d| std::fs::read_dir(root.join(d).join(target)).ok())
        .flatten()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().is_some_and(|n| n != ".keep"))
        .collect();
    files.sort();
    files
}

#[test]
fn kept_csv_inputs_never_panic() {
    let (mut recordings, mut samples) = (0, 0);
    for f in inputs("recording") {
        let text = String::from_utf8_lossy(&std::fs::read(&f).unwrap()).into_owned();
        recordings += lflh_io::csv::parse_recording(&text, &f).is_ok() as usize;
    }
    for f in inputs("samples") {
        let text = String::from_utf8_lossy(&std::fs::read(&f).unwrap()).into_owned();
        samples += lflh_io::csv::parse_samples(&text, &f).is_ok() as usize;
    }
    // The seeds themselves are valid files.
    assert!(recordings >= 1 && samples >= 1, "{recordings} {samples}");
}

#[test]
fn kept_ros_log_inputs_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("log");
    let mut imported = 0;
    for f in inputs("ros_log") {
        let data = std::fs::read(&f).unwrap();
        for enc in [Encoding::Ros1, Encoding::Cdr] {
            let _ = decode_odometry(enc, &data);
            let _ = decode_twist(enc, &data, false);
            let _ = decode_twist(enc, &data, true);
        }
        std::fs::write(&file, &data).unwrap();
        if let Ok(imp) = lflh_io::import(&file, &ImportConfig::default(), &mut |_| {}) {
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
