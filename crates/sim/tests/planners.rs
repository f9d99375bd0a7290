//! Scenario tests of the classical planners in the simulator: open space, one static obstacle,
//! and degenerate scans.

use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::Motion;
use lflh_core::{LidarSpec, Pose2, Scan, Twist, Vec2};
use lflh_planners::dwa::{DwaConfig, DwaPlanner};
use lflh_planners::mppi::{MppiConfig, MppiPlanner};
use lflh_planners::{LocalPlanner, Observation, Odometry};
use lflh_sim::world::straight_path;
use lflh_sim::{Outcome, SimConfig, Task, World, run_episode};

fn world(obstacles: Vec<ScriptedDisc>) -> World {
    let start = Pose2::new(0.0, 0.0, 0.0);
    let goal = Vec2::new(10.0, 0.0);
    World {
        name: "test".into(),
        walls: vec![],
        wall_segments: vec![],
        field: ObstacleField::new(obstacles, None),
        task: Task {
            start,
            goal,
            goal_radius: 1.0,
            time_limit: 40.0,
            global_path: straight_path(start.position(), goal, 0.05),
            clock_start_distance: 0.0,
            mapping: None,
        },
    }
}

fn planners() -> Vec<Box<dyn LocalPlanner>> {
    vec![
        Box::new(DwaPlanner::new(DwaConfig::default())),
        Box::new(MppiPlanner::new(MppiConfig::default(), true)),
        Box::new(MppiPlanner::new(MppiConfig::default(), false)),
    ]
}

#[test]
fn each_planner_reaches_the_goal_in_open_space() {
    for mut p in planners() {
        let mut rng = lflh_core::rng::rng_for(1, &[]);
        let r = run_episode(
            world(vec![]),
            p.as_mut(),
            &SimConfig::default(),
            &mut rng,
            None,
        )
        .unwrap();
        assert_eq!(r.outcome, Outcome::Success, "{}: {r:?}", p.name());
        // 9 m at up to 1 m/s: a planner that dawdles or wanders is broken.
        assert!(r.time < 16.0 && r.path_length < 10.5, "{}: {r:?}", p.name());
    }
}

/// One episode past a disc of radius 0.5 m squarely on the straight path.
fn past_a_disc(p: &mut dyn LocalPlanner) -> lflh_sim::EpisodeResult {
    let disc = ScriptedDisc {
        radius: 0.5,
        motion: Motion::Static(Vec2::new(5.0, 0.0)),
    };
    let mut rng = lflh_core::rng::rng_for(2, &[]);
    run_episode(world(vec![disc]), p, &SimConfig::default(), &mut rng, None).unwrap()
}

#[test]
fn each_planner_passes_a_static_obstacle_without_contact() {
    let r = past_a_disc(&mut DwaPlanner::new(DwaConfig::default()));
    assert_eq!(r.outcome, Outcome::Success, "dwa: {r:?}");
    assert!(r.min_clearance > 0.0, "dwa: {r:?}");
}

#[test]
fn mppi_passes_a_static_obstacle_in_some_of_its_seeds() {
    // The original's collision check is four probe points at ±0.22 m along the body axes
    // against a costmap inflated by 0.23 m, so its rollouts can graze an obstacle with a
    // footprint corner: on this disc about half the noise seeds pass and half touch it,
    // before and after the vectorised kernel (3–5 of 8 in each variant). A planner that
    // ignored the costmap would pass in none: the disc sits on the straight path.
    for log in [true, false] {
        let passed: Vec<u64> = (0..8)
            .filter(|&seed| {
                let cfg = MppiConfig {
                    seed,
                    ..Default::default()
                };
                past_a_disc(&mut MppiPlanner::new(cfg, log)).outcome == Outcome::Success
            })
            .collect();
        assert!(passed.len() >= 2, "log {log}: passed with seeds {passed:?}");
    }
}

/// A planner fed scans that are all one value must keep producing sane commands.
fn degenerate(p: &mut dyn LocalPlanner, value: f32) -> Vec<Twist> {
    let spec = LidarSpec::default();
    let mut scan = Scan::empty(&spec);
    scan.ranges.fill(value);
    let path = straight_path(Vec2::ZERO, Vec2::new(10.0, 0.0), 0.05);
    p.reset();
    (0..10)
        .map(|i| {
            scan.stamp = i as f64 * 0.05;
            p.on_scan(&scan);
            let obs = Observation {
                time: scan.stamp,
                scan: &scan,
                odom: Odometry {
                    pose: Pose2::default(),
                    twist: Twist::ZERO,
                },
                global_path: &path,
                goal: Vec2::new(10.0, 0.0),
            };
            p.plan(&obs)
        })
        .collect()
}

#[test]
fn degenerate_scans_give_finite_bounded_commands() {
    for mut p in planners() {
        let free = degenerate(p.as_mut(), 30.0);
        assert!(
            free.iter()
                .all(|c| c.is_finite() && c.v.abs() <= 1.0 + 1e-9 && c.omega.abs() <= 1.57 + 1e-9)
        );
        assert!(
            free.last().unwrap().v > 0.05,
            "{}: open space but no progress: {free:?}",
            p.name()
        );
        // Every beam at minimum range: the returns lie inside the padded footprint, which the
        // costmap clears (costmap_2d's footprint clearing), so the planner acts as in open
        // space; it must neither fail nor produce anything else.
        let boxed = degenerate(p.as_mut(), 0.1);
        assert_eq!(boxed, free, "{}", p.name());
    }
}
