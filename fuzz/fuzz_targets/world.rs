//! A Gazebo world file: parsed with the DynaBARN keyframes when the data are found
//! (`DYNA_LFLH_SHARED` or `../shared`), else with the seed keyframes; a world that loads is also planned on
//! (its static global path, bounded by the grid limit) and instantiated.
#![no_main]

use lflh_core::rng::rng_for;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::dynabarn::{DynaBarnTask, KeyframeLibrary, parse_world};
use libfuzzer_sys::fuzz_target;
use std::path::{Path, PathBuf};
use std::sync::LazyLock;

static LIBRARY: LazyLock<KeyframeLibrary> = LazyLock::new(|| {
    let shared = std::env::var_os("DYNA_LFLH_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    let file = shared.join("dynabarn/obstacle_keyframes.csv");
    // Without the data, the seed keyframes (which the seed world uses).
    let text = std::fs::read_to_string(&file)
        .unwrap_or_else(|_| include_str!("../corpus/keyframes/small.csv").to_string());
    KeyframeLibrary::parse(&text, &file).expect("the keyframes load")
});

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(world) = parse_world(Path::new("fuzz.world"), text, &LIBRARY) else {
        return;
    };
    let task = DynaBarnTask::default();
    if let Ok(path) = world.global_path(&task, &GlobalPlannerConfig::default()) {
        let _ = world.instantiate(&task, &path, &mut rng_for(0, &[]));
    }
});
