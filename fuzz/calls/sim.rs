//! What the `world`, `keyframes` and `barn` fuzz targets do with an input, shared by the targets and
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

/// Reads the bytes as a BARN world table (`data/barn/worlds.csv`'s format) and as a `.npy`
/// array (the dataset's grids and paths); a table that loads has each world's cylinders,
/// C-space, reference path length and difficulty computed. Returns the worlds loaded.
pub fn barn(data: &[u8]) -> usize {
    let _ = lflh_sim::npy::parse(data, Path::new("fuzz.npy"));
    let Some(text) = std::str::from_utf8(data).ok() else {
        return 0;
    };
    let Ok(worlds) = lflh_sim::barn::parse_worlds_csv(text, Path::new("fuzz.csv")) else {
        return 0;
    };
    let task = lflh_sim::barn::BarnTask::default();
    for w in &worlds {
        let _ = (w.optimal_time(&task), w.difficulty(), w.map_bounds(&task));
        if let Ok(g) = lflh_sim::barn::Grid::from_cylinders(&w.cylinders) {
            let _ = g.cspace();
        }
    }
    worlds.len()
}
