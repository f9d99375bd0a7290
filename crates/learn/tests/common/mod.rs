//! Helpers shared by the planner tests.

use lflh_core::explore::{ExploreConfig, explore};
use lflh_core::recording::Recording;
use lflh_core::robot::RobotConfig;

/// A seeded open-space recording of `seconds` (the exploration driver, seed 9).
pub fn recording(seconds: f64) -> Recording {
    explore(
        &ExploreConfig::default(),
        &RobotConfig::default(),
        seconds,
        9,
        &mut |_| {},
    )
    .unwrap()
}
