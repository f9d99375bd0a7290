//! The DynaBARN tables shipped in the program (`data/dynabarn/`) against the Gazebo world
//! files and keyframe table they were written from (`shared/dynabarn`; those tests are
//! skipped without it), and the table reader's errors.

use lflh_planners::straight::StraightPlanner;
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_sim::bundle::{self, KEYFRAMES_CSV, WORLDS_CSV, WorldSet, parse_worlds};
use lflh_sim::data::dynabarn_for_tests;
use lflh_sim::dynabarn::{KeyframeLibrary, WorldFile, WorldObstacle, load_world, world_files};
use lflh_sim::{SimConfig, Suite};
use std::path::Path;

/// The shipped files are exactly what `data bundle-dynabarn` writes from the distribution,
/// and the keyframe table is byte-identical to the distribution's.
#[test]
fn shipped_tables_are_what_the_bundler_writes() {
    let Some(db) = dynabarn_for_tests("shipped_tables_are_what_the_bundler_writes") else {
        return;
    };
    let (worlds, keyframes) = bundle::bundle_from(&db).unwrap();
    assert!(worlds == WORLDS_CSV, "data/dynabarn/worlds.csv is stale");
    assert!(
        keyframes == KEYFRAMES_CSV,
        "data/dynabarn/keyframes.csv is stale"
    );
    let original = std::fs::read_to_string(db.join("obstacle_keyframes.csv")).unwrap();
    assert!(original == KEYFRAMES_CSV);
}

fn same_world(a: &WorldFile, b: &WorldFile) {
    let name = a.path.display();
    assert_eq!(a.index, b.index, "{name}");
    assert_eq!(a.name(), b.name(), "{name}");
    assert_eq!(a.tier(), b.tier(), "{name}");
    assert_eq!(a.walls, b.walls, "{name}");
    assert_eq!(a.wall_segments, b.wall_segments, "{name}");
    assert_eq!(a.obstacles.len(), b.obstacles.len(), "{name}");
    for (p, q) in a.obstacles.iter().zip(&b.obstacles) {
        match (p, q) {
            (
                WorldObstacle::Moving {
                    model: m1,
                    plugin: p1,
                    radius: r1,
                    traj: t1,
                },
                WorldObstacle::Moving {
                    model: m2,
                    plugin: p2,
                    radius: r2,
                    traj: t2,
                },
            ) => {
                assert_eq!((m1, p1, r1), (m2, p2, r2), "{name}");
                assert_eq!(t1.times(), t2.times(), "{name} {p1}");
                assert_eq!(t1.points(), t2.points(), "{name} {p1}");
                assert_eq!(t1.is_closed(), t2.is_closed(), "{name} {p1}");
            }
            (
                WorldObstacle::Static {
                    model: m1,
                    circle: c1,
                },
                WorldObstacle::Static {
                    model: m2,
                    circle: c2,
                },
            ) => assert_eq!((m1, c1), (m2, c2), "{name}"),
            _ => panic!("{name}: {p:?} against {q:?}"),
        }
    }
}

/// Every shipped world reads back equal to its Gazebo file, read by the Gazebo reader.
#[test]
fn every_shipped_world_equals_its_gazebo_file() {
    let Some(db) = dynabarn_for_tests("every_shipped_world_equals_its_gazebo_file") else {
        return;
    };
    let gazebo_lib = KeyframeLibrary::load(&db.join("obstacle_keyframes.csv")).unwrap();
    let lib = bundle::keyframes().unwrap();
    for set in WorldSet::ALL {
        let files = world_files(&db.join(set.dir_name())).unwrap();
        let shipped = bundle::worlds(set, &lib).unwrap();
        assert_eq!(files.len(), shipped.len());
        for (f, w) in files.iter().zip(&shipped) {
            same_world(&load_world(f, &gazebo_lib).unwrap(), w);
        }
    }
}

/// Episodes on the shipped set A are the episodes on the Gazebo files, row for row.
#[test]
fn episodes_on_the_shipped_set_equal_the_gazebo_files() {
    let Some(db) = dynabarn_for_tests("episodes_on_the_shipped_set_equal_the_gazebo_files") else {
        return;
    };
    let task = Default::default();
    let global = Default::default();
    let gazebo = Suite::dynabarn(
        &db.join("DynaBARN_worlds_60"),
        &db.join("obstacle_keyframes.csv"),
        task,
        &global,
    )
    .unwrap();
    let shipped = Suite::dynabarn_bundled(WorldSet::A, Default::default(), &global).unwrap();
    let specs = gazebo.episodes(2);
    assert_eq!(specs, shipped.episodes(2));
    let sim = SimConfig::default();
    let f = FnFactory::new("straight", || {
        Box::new(StraightPlanner::default()) as Box<dyn LocalPlanner>
    });
    let a = gazebo.run_many(&specs, &f, &sim, 5, &|_, _| {}).unwrap();
    let b = shipped.run_many(&specs, &f, &sim, 5, &|_, _| {}).unwrap();
    assert_eq!(a.len(), 120);
    assert_eq!(a, b);
}

/// What the shipped sets hold, checked without the distribution: 60 worlds each, the
/// obstacle counts of the DynaBARN README (646 in set A, 963 in set B), radius 0.5 m, the
/// three walls, 600 trajectories.
#[test]
fn shipped_sets_hold_what_dynabarn_describes() {
    let lib = bundle::keyframes().unwrap();
    assert_eq!(lib.len(), 600);
    for (set, count) in [(WorldSet::A, 646), (WorldSet::B, 963)] {
        let worlds = bundle::worlds(set, &lib).unwrap();
        assert_eq!(worlds.len(), 60);
        let mut n = 0;
        for (i, w) in worlds.iter().enumerate() {
            assert_eq!(w.index, Some(i));
            assert_eq!(w.name(), format!("world_{i}"));
            assert_eq!(w.walls.len(), 3, "{}", w.name());
            for o in &w.obstacles {
                match o {
                    WorldObstacle::Moving { radius, .. } => assert_eq!(*radius, 0.5),
                    WorldObstacle::Static { model, .. } => panic!("static {model}"),
                }
            }
            n += w.obstacles.len();
        }
        assert_eq!(n, count, "{set:?}");
    }
}

/// A damaged world table is an error that names the file, the line and the problem.
#[test]
fn damaged_world_tables_are_errors_naming_the_line() {
    let lib = bundle::keyframes().unwrap();
    let head = "set,world,kind,model,plugin,x0,y0,x1,y1,radius";
    let ok = "A,0,moving,m,easylibobs_0,,,,,0.5";
    let p = Path::new("w.csv");
    // The good base case reads.
    let good = parse_worlds(&format!("{head}\n{ok}\n"), p, &lib).unwrap();
    assert_eq!(good.len(), 1);
    for (text, line, key) in [
        ("".to_string(), None, "empty"),
        ("set,world\nA,0".to_string(), Some(1), "header"),
        (
            format!("{head}\nA,0,moving,m"),
            Some(2),
            "10 comma-separated",
        ),
        (
            format!("{head}\nC,0,moving,m,easylibobs_0,,,,,0.5"),
            Some(2),
            "unknown world set",
        ),
        (
            format!("{head}\nA,x,moving,m,easylibobs_0,,,,,0.5"),
            Some(2),
            "world index",
        ),
        (
            format!("{head}\nA,0,moving,m,nosuch_9,,,,,0.5"),
            Some(2),
            "unknown plugin",
        ),
        (
            format!("{head}\nA,0,moving,m,easylibobs_0,,,,,-1"),
            Some(2),
            "positive",
        ),
        (
            format!("{head}\nA,0,moving,m,easylibobs_0,,,,,NaN"),
            Some(2),
            "radius",
        ),
        (
            format!("{head}\n{ok}\nA,0,static,s,,1e300,0,,,0.5"),
            Some(3),
            "x0",
        ),
        (
            format!("{head}\n{ok}\nA,0,wall,,,1,1,0,0,"),
            Some(3),
            "lower left",
        ),
        (
            format!("{head}\n{ok}\nA,0,door,,,1,1,0,0,"),
            Some(3),
            "unknown kind",
        ),
        (
            format!("{head}\n{ok}\nA,1,moving,m,easylibobs_0,,,,,0.5\n{ok}"),
            Some(4),
            "began on line 2",
        ),
        (format!("{head}\nA,0,wall,,,0,0,1,1,"), None, "no obstacles"),
        (format!("{head}\n"), None, "no world rows"),
    ] {
        let e = parse_worlds(&text, p, &lib).unwrap_err();
        assert_eq!(e.line, line, "{text}: {e}");
        assert!(
            e.to_string().starts_with("w.csv") && e.to_string().contains(key),
            "{e}"
        );
    }
}
