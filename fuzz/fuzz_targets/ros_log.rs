//! A ROS log as `data import` reads it: a ROS 1 bag or an MCAP file (told apart by their
//! magic bytes), written to a file and imported with the default topics; and the same bytes
//! as single odometry and twist messages in both encodings.
#![no_main]

use lflh_io::ImportConfig;
use lflh_io::msgs::{Encoding, decode_odometry, decode_twist};
use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::LazyLock;

static FILE: LazyLock<PathBuf> = LazyLock::new(|| {
    let dir = std::env::temp_dir().join(format!("lflh-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary directory");
    dir.join("log")
});

fuzz_target!(|data: &[u8]| {
    for enc in [Encoding::Ros1, Encoding::Cdr] {
        let _ = decode_odometry(enc, data);
        let _ = decode_twist(enc, data, false);
        let _ = decode_twist(enc, data, true);
    }
    std::fs::write(&*FILE, data).expect("write the input");
    let _ = lflh_io::import(&FILE, &ImportConfig::default(), &mut |_| {});
});
