//! Helpers shared by the planner tests.

use lflh_core::explore::{ExploreConfig, explore};
use lflh_core::recording::Recording;
use lflh_core::robot::RobotConfig;
use lflh_core::{Pose2, Scan, Twist, Vec2};
use lflh_planners::{Observation, Odometry};

/// A seeded open-space recording of `seconds` (the exploration driver, seed 9).
#[allow(dead_code)] // not every test file uses it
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

/// Every file of checkpoint directory `a` is byte-identical to the one of that name in `b`.
#[allow(dead_code)] // not every test file uses it
pub fn assert_same_files(a: &std::path::Path, b: &std::path::Path, what: &str) {
    let mut names: Vec<_> = std::fs::read_dir(a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert!(names.len() >= 4, "{what}: {names:?}");
    for n in names {
        let (x, y) = (
            std::fs::read(a.join(&n)).unwrap(),
            std::fs::read(b.join(&n)).unwrap(),
        );
        let differ = x.iter().zip(&y).filter(|(p, q)| p != q).count();
        assert!(
            x.len() == y.len() && differ == 0,
            "{what}: {n:?} differs between two identical runs ({} vs {} bytes, {differ} differ)",
            x.len(),
            y.len()
        );
    }
}

/// The global path of a robot at the origin to the goal (10, 0).
static PATH_TO_10: [Vec2; 2] = [Vec2::new(0.0, 0.0), Vec2::new(10.0, 0.0)];

/// What a robot at rest at the origin, its goal at (10, 0), is handed at `time` with `scan`.
#[allow(dead_code)] // not every test file uses it
pub fn at_rest_at_origin(time: f64, scan: &Scan) -> Observation<'_> {
    Observation {
        time,
        scan,
        odom: Odometry {
            pose: Pose2::default(),
            twist: Twist::ZERO,
        },
        global_path: &PATH_TO_10,
        goal: Vec2::new(10.0, 0.0),
    }
}
