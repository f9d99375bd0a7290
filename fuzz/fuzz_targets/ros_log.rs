//! A ROS log as `data import` reads it: a ROS 1 bag or an MCAP file (told apart by their
//! magic bytes), written to a file and imported with the default topics; and the same bytes
//! as single odometry and twist messages in both encodings (`calls/io.rs`).
#![no_main]

#[path = "../calls/io.rs"]
#[allow(dead_code)] // each target calls one of the module's functions
mod calls;

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::LazyLock;

static FILE: LazyLock<PathBuf> = LazyLock::new(|| {
    let dir = std::env::temp_dir().join(format!("lflh-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary directory");
    dir.join("log")
});

fuzz_target!(|data: &[u8]| {
    let _ = calls::ros_log(data, &FILE);
});
