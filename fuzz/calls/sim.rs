//! What the `world` and `keyframes` fuzz targets do with an input, shared by the targets and
//! by the normal test suite's replay of the kept inputs (`crates/sim/tests/fuzz_inputs.rs`).

use lflh_core::rng::rng_for;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::dynabarn::{DynaBarnTask, KeyframeLibrary, WorldFile, parse_world};
use std::path::Path;

/// Parses a world file with `lib`; a world that loads is also planned on and instantiated.
/// Returns the world when it loaded.
pub fn world(data: &[u8], lib: &KeyframeLibrary) -> Option<WorldFile> {
    let text = std::str::from_utf8(data).ok()?;
    let world = parse_world(Path::new("fuzz.world"), text, lib).ok()?;
    let task = DynaBarnTask::default();
    if let Ok(path) = world.global_path(&task, &GlobalPlannerConfig::default()) {
        let _ = world.instantiate(&task, &path, &mut rng_for(0, &[]));
    }
    Some(world)
}

/// Parses a keyframe table; returns it when it loaded.
pub fn keyframes(data: &[u8]) -> Option<KeyframeLibrary> {
    let text = std::str::from_utf8(data).ok()?;
    KeyframeLibrary::parse(text, Path::new("fuzz.csv")).ok()
}
