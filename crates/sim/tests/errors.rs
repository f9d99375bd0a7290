//! The simulator's failures come back as typed errors that a program can match on, with the
//! messages a person reads.

use lflh_core::{Aabb, InvalidSetting, Vec2};
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::arena::ArenaConfig;
use lflh_sim::world::static_global_path;
use lflh_sim::{Episode, EpisodeSpec, SimConfig, SimError, Suite};

#[test]
fn a_walled_in_start_is_no_global_path_with_both_ends() {
    // A closed 2 m square of 0.2 m walls around the start; the goal outside it.
    let walls = [
        Aabb::new(Vec2::new(-1.2, -1.2), Vec2::new(1.2, -1.0)),
        Aabb::new(Vec2::new(-1.2, 1.0), Vec2::new(1.2, 1.2)),
        Aabb::new(Vec2::new(-1.2, -1.2), Vec2::new(-1.0, 1.2)),
        Aabb::new(Vec2::new(1.0, -1.2), Vec2::new(1.2, 1.2)),
    ];
    let (start, goal) = (Vec2::new(0.0, 0.0), Vec2::new(5.0, 0.5));
    let e = static_global_path(
        &walls,
        &[],
        &[],
        start,
        goal,
        &GlobalPlannerConfig::default(),
    )
    .unwrap_err();
    assert_eq!(
        e,
        SimError::NoGlobalPath {
            from: start,
            to: goal
        }
    );
    assert_eq!(
        e.to_string(),
        "no global path from (0.00, 0.00) to (5.00, 0.50) on the static map"
    );
    // With one wall gone the same call finds a path: the error came from the walls.
    assert!(
        static_global_path(
            &walls[..3],
            &[],
            &[],
            start,
            goal,
            &GlobalPlannerConfig::default()
        )
        .is_ok()
    );
}

#[test]
fn an_arena_too_small_for_its_roombas_is_a_refused_setting() {
    let cfg = ArenaConfig {
        roombas: 10_000,
        ..ArenaConfig::default()
    };
    let global = GlobalPlannerConfig::default();
    let suite = Suite::arena(cfg.clone(), &global).expect("the walls leave a path");
    let path = cfg.global_path(&global).unwrap();
    let e = cfg.instantiate(0, &path).unwrap_err();
    assert!(e.message().contains("could not place 10000 discs"), "{e}");
    // Through the suite the same refusal is the simulator's `Setting` case.
    match suite.build(EpisodeSpec { world: 0, trial: 0 }, 0) {
        Err(SimError::Setting(s)) => assert_eq!(s, e),
        other => panic!("expected a refused setting, got {:?}", other.err()),
    }
    // The default arena instantiates.
    let ok = ArenaConfig::default();
    assert!(ok.instantiate(0, &ok.global_path(&global).unwrap()).is_ok());
}

#[test]
fn a_physics_step_of_zero_is_refused_by_its_key() {
    let cfg = ArenaConfig::default();
    let global = GlobalPlannerConfig::default();
    let world = cfg
        .instantiate(0, &cfg.global_path(&global).unwrap())
        .unwrap();
    let sim = SimConfig {
        dt: 0.0,
        ..SimConfig::default()
    };
    let e: InvalidSetting = Episode::new(world, &sim).err().expect("refused");
    assert!(e.message().starts_with("sim.dt must be"), "{e}");
}
