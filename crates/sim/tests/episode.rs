//! The episode loop and the suite runner.

use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::Motion;
use lflh_core::{Aabb, Pose2, Scan, Twist, Vec2};
use lflh_planners::straight::StraightPlanner;
use lflh_planners::{CommandSource, FnFactory, LocalPlanner, Observation};
use lflh_sim::arena::ArenaConfig;
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::world::straight_path;
use lflh_sim::{Contact, Outcome, SimConfig, Suite, Task, World, run_episode};

fn open_world(obstacles: Vec<ScriptedDisc>, walls: Vec<Aabb>) -> World {
    let start = Pose2::new(0.0, 0.0, 0.0);
    let goal = Vec2::new(10.0, 0.0);
    World {
        name: "test".into(),
        walls,
        wall_segments: vec![],
        field: ObstacleField::new(obstacles, None),
        task: Task {
            start,
            goal,
            goal_radius: 1.0,
            time_limit: 30.0,
            global_path: straight_path(start.position(), goal, 0.05),
            clock_start_distance: 0.0,
            mapping: None,
        },
    }
}

fn rng() -> lflh_core::rng::Rng {
    lflh_core::rng::rng_for(0, &[])
}

/// One episode of `planner` in `world` under the default simulation.
fn run(world: World, planner: &mut dyn LocalPlanner) -> lflh_sim::EpisodeResult {
    run_episode(world, planner, &SimConfig::default(), &mut rng(), None).unwrap()
}

#[test]
fn straight_reaches_the_goal_in_open_space() {
    let mut p = StraightPlanner::default();
    let r = run_episode(
        open_world(vec![], vec![]),
        &mut p,
        &SimConfig::default(),
        &mut rng(),
        None,
    )
    .unwrap();
    assert_eq!(r.outcome, Outcome::Success);
    // 9 m at 1 m/s plus a 0.05 s ramp, at 0.01 s resolution.
    assert!((r.time - 9.03).abs() < 0.02, "{}", r.time);
    assert!((r.path_length - 9.0).abs() < 0.011, "{}", r.path_length);
    assert_eq!(r.invalid_commands, 0);
    assert_eq!(r.contact, None);
    assert_eq!(r.planner_calls, (r.time * 20.0).ceil() as u32);
}

#[test]
fn contact_with_a_wall_is_detected_at_the_right_time() {
    // A wall whose face is at x = 5: the footprint's front (0.254 m ahead) touches it when the
    // base reaches 4.746 m.
    let wall = Aabb::new(Vec2::new(5.0, -2.0), Vec2::new(5.5, 2.0));
    // A still disc beside the path, nearer the robot's start than the wall but never touched.
    let beside = ScriptedDisc {
        radius: 0.3,
        motion: Motion::ConstantVelocity {
            p0: Vec2::new(2.0, 1.0),
            v: Vec2::new(0.0, 0.0),
        },
    };
    let mut p = StraightPlanner::default();
    let r = run_episode(
        open_world(vec![beside], vec![wall]),
        &mut p,
        &SimConfig::default(),
        &mut rng(),
        None,
    )
    .unwrap();
    assert_eq!(r.outcome, Outcome::Collision);
    // The ramp (0.05 s) covers 0.03 m, then 1 m/s.
    let expected = 0.05 + (4.746 - 0.03);
    assert!(
        (r.time - expected).abs() <= 0.011,
        "collided at {} instead of {expected}",
        r.time
    );
    assert!(r.min_clearance <= 0.0);
    assert_eq!(r.contact, Some(Contact::Wall));
}

#[test]
fn moving_disc_collision() {
    // A disc crossing the robot's path: it reaches y = 0 at x = 3 at t = 3 s, as does the robot.
    let disc = ScriptedDisc {
        radius: 0.5,
        motion: Motion::ConstantVelocity {
            p0: Vec2::new(3.07, -3.0),
            v: Vec2::new(0.0, 1.0),
        },
    };
    // A wall across the path far beyond the disc.
    let far = Aabb::new(Vec2::new(8.0, -2.0), Vec2::new(8.5, 2.0));
    let mut p = StraightPlanner::default();
    let r = run_episode(
        open_world(vec![disc], vec![far]),
        &mut p,
        &SimConfig::default(),
        &mut rng(),
        None,
    )
    .unwrap();
    assert_eq!(r.outcome, Outcome::Collision);
    assert!(r.time > 1.5 && r.time < 3.5, "{}", r.time);
    assert_eq!(r.contact, Some(Contact::Obstacle));
}

/// A planner that never moves.
struct StandStill;
impl LocalPlanner for StandStill {
    fn name(&self) -> &str {
        "still"
    }
    fn plan(&mut self, _: &Observation) -> Twist {
        Twist::ZERO
    }
    fn command_source(&self) -> Option<CommandSource> {
        Some(CommandSource::Stop)
    }
}

fn disc(p0: Vec2, v: Vec2, radius: f64) -> ScriptedDisc {
    ScriptedDisc {
        radius,
        motion: Motion::ConstantVelocity { p0, v },
    }
}

#[test]
fn a_collision_says_who_closed_the_gap_and_from_where() {
    // A disc overtaking a standing robot from behind at 0.5 m/s.
    let r = run(
        open_world(
            vec![disc(Vec2::new(-3.0, 0.0), Vec2::new(0.5, 0.0), 0.3)],
            vec![],
        ),
        &mut StandStill,
    );
    assert_eq!(r.outcome, Outcome::Collision);
    let d = r.contact_detail.expect("a disc contact has its detail");
    assert!(
        d.robot_speed.abs() < 1e-12 && d.robot_closing.abs() < 1e-12,
        "{d:?}"
    );
    assert!((d.obstacle_speed - 0.5).abs() < 1e-9, "{d:?}");
    assert!((d.obstacle_closing - 0.5).abs() < 1e-6, "{d:?}");
    assert!((d.bearing_deg.abs() - 180.0).abs() < 1e-6, "{d:?}");
    assert!(d.obstacle_closed());
    // The planner's word on its command in force is kept.
    assert_eq!(d.command_source, Some(CommandSource::Stop));

    // The robot driving at 1 m/s into a still disc ahead.
    let mut p = StraightPlanner::default();
    let r = run(
        open_world(vec![disc(Vec2::new(3.0, 0.0), Vec2::ZERO, 0.3)], vec![]),
        &mut p,
    );
    let d = r.contact_detail.expect("a disc contact has its detail");
    assert!((d.robot_speed - 1.0).abs() < 1e-9, "{d:?}");
    assert!((d.robot_closing - 1.0).abs() < 1e-3, "{d:?}");
    assert_eq!((d.obstacle_speed, d.obstacle_closing), (0.0, 0.0));
    assert!(d.bearing_deg.abs() < 1.0, "{d:?}");
    assert!(!d.obstacle_closed());
    assert_eq!(d.command_source, None, "straight does not say");

    // A disc crossing from the robot's right, square to its path, meets it beside.
    let r = run(
        open_world(
            vec![disc(Vec2::new(0.0, -3.0), Vec2::new(0.0, 1.0), 0.3)],
            vec![],
        ),
        &mut StandStill,
    );
    let d = r.contact_detail.expect("a disc contact has its detail");
    assert!(d.bearing_deg < -45.0 && d.bearing_deg > -135.0, "{d:?}");
    assert!(d.obstacle_closing > 0.0 && d.obstacle_closed(), "{d:?}");

    // A wall has no detail.
    let wall = Aabb::new(Vec2::new(2.0, -2.0), Vec2::new(2.5, 2.0));
    let r = run(
        open_world(vec![], vec![wall]),
        &mut StraightPlanner::default(),
    );
    assert_eq!((r.contact, r.contact_detail), (Some(Contact::Wall), None));
}

struct NanPlanner;
impl LocalPlanner for NanPlanner {
    fn name(&self) -> &str {
        "nan"
    }
    fn plan(&mut self, _: &Observation) -> Twist {
        Twist::new(f64::NAN, f64::INFINITY)
    }
}

#[test]
fn non_finite_commands_stop_the_robot_and_are_counted() {
    let r = run_episode(
        open_world(vec![], vec![]),
        &mut NanPlanner,
        &SimConfig::default(),
        &mut rng(),
        None,
    )
    .unwrap();
    assert_eq!(r.outcome, Outcome::Timeout);
    assert_eq!(r.path_length, 0.0);
    assert_eq!(r.invalid_commands, 600);
}

/// Counts scans and checks that what the planner receives is a real scan of the world.
struct ScanCounter {
    scans: usize,
    last_stamp: f64,
    min_seen: f32,
}
impl LocalPlanner for ScanCounter {
    fn name(&self) -> &str {
        "counter"
    }
    fn on_scan(&mut self, scan: &Scan) {
        assert!(scan.stamp >= self.last_stamp);
        self.last_stamp = scan.stamp;
        self.scans += 1;
        self.min_seen = scan.ranges.iter().copied().fold(self.min_seen, f32::min);
    }
    fn plan(&mut self, obs: &Observation) -> Twist {
        // The scan handed to the planner is never older than one LiDAR period.
        assert!(obs.time - obs.scan.stamp < 0.02 + 1e-9);
        Twist::ZERO
    }
}

#[test]
fn lidar_runs_at_50_hz_and_sees_obstacles() {
    let disc = ScriptedDisc {
        radius: 0.5,
        motion: Motion::Static(Vec2::new(3.0, 0.0)),
    };
    let mut w = open_world(vec![disc], vec![]);
    w.task.time_limit = 2.0;
    let mut p = ScanCounter {
        scans: 0,
        last_stamp: 0.0,
        min_seen: f32::INFINITY,
    };
    run_episode(w, &mut p, &SimConfig::default(), &mut rng(), None).unwrap();
    assert_eq!(p.scans, 100);
    // Sensor 0.055 m ahead of the base: the disc's near face is 2.445 m away.
    assert!((p.min_seen - 2.445).abs() < 0.005, "{}", p.min_seen);
}

#[test]
fn episodes_are_determined_by_suite_world_trial_and_seed() {
    let suite = Suite::dynabarn_bundled(
        lflh_sim::bundle::WorldSet::A,
        DynaBarnTask::default(),
        &Default::default(),
    )
    .unwrap();
    let f = FnFactory::new("straight", || {
        Box::new(StraightPlanner::default()) as Box<dyn LocalPlanner>
    });
    let sim = SimConfig::default();
    let specs = suite.episodes(2);
    let specs = &specs[40..46];
    let a = suite.run_many(specs, &f, &sim, 3, &|_, _| {}).unwrap();
    // Reversed order, and one at a time: the same rows.
    let mut b: Vec<_> = specs
        .iter()
        .rev()
        .map(|s| suite.run_one(*s, &f, &sim, 3).unwrap().0)
        .collect();
    b.reverse();
    assert_eq!(a, b);
    let c = suite.run_many(specs, &f, &sim, 4, &|_, _| {}).unwrap();
    assert_ne!(
        a.iter().map(|r| r.phase_offset_s).collect::<Vec<_>>(),
        c.iter().map(|r| r.phase_offset_s).collect::<Vec<_>>()
    );
}

#[test]
fn arena_trials_run_and_differ() {
    let suite = Suite::arena(ArenaConfig::default(), &Default::default()).unwrap();
    let f = FnFactory::new("straight", || {
        Box::new(StraightPlanner::default()) as Box<dyn LocalPlanner>
    });
    let rows = suite
        .run_many(&suite.episodes(6), &f, &SimConfig::default(), 0, &|_, _| {})
        .unwrap();
    assert_eq!(rows.len(), 6);
    assert!(rows.iter().all(|r| r.obstacles == 11));
    let times: Vec<f64> = rows.iter().map(|r| r.time_s).collect();
    assert!(
        times.windows(2).any(|w| w[0] != w[1]),
        "all trials identical: {times:?}"
    );
}

/// A suite episode stepped from outside (as the Python environments drive it) takes the same
/// course as `Suite::run_one`: the same row, to the bit.
#[test]
fn a_suite_episode_stepped_from_outside_is_run_one() {
    use lflh_planners::dwa::{DwaConfig, DwaPlanner};
    let suite = Suite::dynabarn_bundled(
        lflh_sim::bundle::WorldSet::A,
        DynaBarnTask::default(),
        &Default::default(),
    )
    .unwrap();
    let sim = SimConfig::default();
    let f = FnFactory::new("dwa", || {
        Box::new(DwaPlanner::new(DwaConfig::default())) as Box<dyn LocalPlanner>
    });
    for spec in [
        lflh_sim::EpisodeSpec { world: 7, trial: 1 },
        lflh_sim::EpisodeSpec {
            world: 45,
            trial: 0,
        },
    ] {
        let (row, _) = suite.run_one(spec, &f, &sim, 3).unwrap();
        let mut ep = suite.episode(spec, 3, &sim).unwrap();
        let mut p = DwaPlanner::new(DwaConfig::default());
        p.reset();
        let mut calls = 0;
        while ep.episode.advance(&mut ep.rng, None, &mut |s| p.on_scan(s)) {
            let c = p.plan(&ep.episode.observation());
            ep.episode.command(c);
            calls += 1;
        }
        assert!(ep.episode.is_done() && calls > 10);
        assert_eq!(ep.row(), row);
    }
}
