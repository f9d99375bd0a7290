//! DynaBARN against the reference data in `shared/dynabarn` (the tests that read it are
//! skipped without it; see `lflh_sim::data::dynabarn_for_tests`), and the Gazebo reader's
//! errors.

use lflh_core::Vec2;
use lflh_sim::data::dynabarn_for_tests;
use lflh_sim::dynabarn::{
    DynaBarnTask, KeyframeLibrary, WorldObstacle, load_world, parse_world, world_files,
};
use std::collections::HashMap;
use std::path::Path;

/// The shipped keyframe table (byte-identical to the distribution's; `bundle.rs` checks).
fn library() -> KeyframeLibrary {
    lflh_sim::bundle::keyframes().expect("keyframes load")
}

/// Every row of `reference_positions.csv` (46,375 of them) within 1e-6 m.
#[test]
fn reference_positions_every_row() {
    let Some(db) = dynabarn_for_tests("reference_positions_every_row") else {
        return;
    };
    let lib = KeyframeLibrary::load(&db.join("obstacle_keyframes.csv")).expect("keyframes load");
    assert_eq!(lib.len(), 600);
    let text = std::fs::read_to_string(db.join("reference_positions.csv")).unwrap();
    let mut rows = 0;
    let mut worst = 0.0f64;
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 4, "line {}", i + 1);
        let traj = &lib
            .get(f[0])
            .unwrap_or_else(|| panic!("unknown plugin {}", f[0]))
            .traj;
        let t: f64 = f[1].parse().unwrap();
        let want = Vec2::new(f[2].parse().unwrap(), f[3].parse().unwrap());
        let got = traj.position(t);
        // The file prints 6 decimals, so it carries up to 5e-7 m of rounding itself.
        let err = (got.x - want.x).abs().max((got.y - want.y).abs());
        worst = worst.max(err);
        assert!(
            err <= 1e-6,
            "{} at t = {t}: got {got:?}, want {want:?}",
            f[0]
        );
        rows += 1;
    }
    assert_eq!(rows, 46_375);
    eprintln!("reference positions: {rows} rows, worst error {worst:.2e} m");
}

/// All 120 world files load, with the obstacle lists of `world_obstacles.csv`.
#[test]
fn both_world_sets_match_the_obstacle_table() {
    let Some(db) = dynabarn_for_tests("both_world_sets_match_the_obstacle_table") else {
        return;
    };
    let lib = library();
    let table = std::fs::read_to_string(db.join("world_obstacles.csv")).unwrap();
    let mut expected: HashMap<(String, usize), Vec<String>> = HashMap::new();
    for line in table.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        expected
            .entry((f[0].to_string(), f[1].parse().unwrap()))
            .or_default()
            .push(f[3].to_string());
    }
    for set in ["DynaBARN_worlds_60", "all_cylinder_worlds"] {
        let files = world_files(&db.join(set)).unwrap();
        assert_eq!(files.len(), 60);
        for (i, f) in files.iter().enumerate() {
            let w = load_world(f, &lib).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(w.index, Some(i));
            let plugins: Vec<String> = w
                .obstacles
                .iter()
                .map(|o| match o {
                    WorldObstacle::Moving { plugin, radius, .. } => {
                        assert_eq!(*radius, 0.5);
                        plugin.clone()
                    }
                    WorldObstacle::Static { model, .. } => {
                        panic!("unexpected static model {model}")
                    }
                })
                .collect();
            assert_eq!(plugins, expected[&(set.to_string(), i)], "{}", f.display());
            // back, top and bottom walls; the side at x = +10 is open.
            assert_eq!(w.walls.len(), 3);
            assert!(
                w.walls
                    .iter()
                    .any(|b| (b.min.x + 10.25).abs() < 1e-12 && (b.max.y - 10.0).abs() < 1e-12)
            );
            assert!(
                w.walls
                    .iter()
                    .any(|b| (b.min.y - 9.75).abs() < 1e-12 && (b.max.x - 10.0).abs() < 1e-12)
            );
            assert!(w.walls.iter().any(|b| (b.max.y + 9.75).abs() < 1e-12));
        }
    }
}

/// The Gazebo text of set A's world 0, the base of the reader's error tests.
fn world_0_text(test: &str) -> Option<String> {
    let db = dynabarn_for_tests(test)?;
    Some(std::fs::read_to_string(db.join("DynaBARN_worlds_60/world_0.world")).unwrap())
}

#[test]
fn unknown_plugin_is_an_error_naming_it() {
    let lib = library();
    let Some(text) = world_0_text("unknown_plugin_is_an_error_naming_it") else {
        return;
    };
    let text = text.replace("easylibobs_42.so", "nosuchlibobs_7.so");
    let e = parse_world(Path::new("bad.world"), &text, &lib).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("bad.world:"), "{msg}");
    assert!(
        msg.contains("nosuchlibobs_7.so") && msg.contains("unknown plugin"),
        "{msg}"
    );
}

#[test]
fn truncated_file_is_an_error() {
    let lib = library();
    let Some(text) = world_0_text("truncated_file_is_an_error") else {
        return;
    };
    for cut in [text.len() / 3, text.len() / 2, text.len() - 20] {
        let e = parse_world(Path::new("cut.world"), &text[..cut], &lib).unwrap_err();
        assert!(e.to_string().contains("truncated"), "cut at {cut}: {e}");
    }
}

#[test]
fn world_without_obstacles_is_an_error() {
    let lib = library();
    let Some(text) = world_0_text("world_without_obstacles_is_an_error") else {
        return;
    };
    // Keep everything but the obstacle models (from the first model up to the walls).
    let a = text.find("<model name='easylibobs_131'>").unwrap();
    let b = text.find("<model name=\"back_wall\">").unwrap();
    let stripped = format!("{}{}", &text[..a], &text[b..]);
    let e = parse_world(Path::new("empty.world"), &stripped, &lib).unwrap_err();
    assert!(e.to_string().contains("no obstacles"), "{e}");
}

#[test]
fn unsupported_include_is_an_error() {
    let lib = library();
    let Some(text) = world_0_text("unsupported_include_is_an_error") else {
        return;
    };
    let text = text.replace("model://sun", "model://warehouse");
    let e = parse_world(Path::new("inc.world"), &text, &lib).unwrap_err();
    assert!(e.to_string().contains("model://warehouse"), "{e}");
}

#[test]
fn trials_draw_offsets_in_range_and_start_clear() {
    let lib = library();
    let w = lflh_sim::bundle::worlds(lflh_sim::bundle::WorldSet::A, &lib)
        .unwrap()
        .swap_remove(45);
    assert_eq!(w.index, Some(45));
    let task = DynaBarnTask::default();
    let path = w.global_path(&task, &Default::default()).unwrap();
    // The static map is empty between the walls: the global path is the straight line.
    assert!(path.iter().all(|p| p.y.abs() < 1e-9));
    assert_eq!(
        (path[0], *path.last().unwrap()),
        (task.start.position(), task.goal)
    );
    let mut rng = lflh_core::rng::rng_for(7, &[]);
    for _ in 0..20 {
        let (world, t0) = w.instantiate(&task, &path, &mut rng);
        assert!((5.0..20.0).contains(&t0));
        assert_eq!(world.field.len(), 13);
        let fp = lflh_core::RobotConfig::default().footprint(task.start);
        assert!(world.clearance(&fp) > 0.2);
    }
}

#[test]
fn hostile_worlds_and_keyframes_are_errors_not_crashes() {
    let lib = library();
    let Some(text) = world_0_text("hostile_worlds_and_keyframes_are_errors_not_crashes") else {
        return;
    };
    let wall = "<pose frame=>-10 0 .5 0 0 0</pose>";
    assert!(text.contains(wall));
    for (bad, key) in [
        (
            text.replace(wall, "<pose frame=>1e300 1e300 .5 0 0 0</pose>"),
            "beyond",
        ),
        (
            text.replace(wall, "<pose frame=>0 1e9 .5 0 0 0</pose>"),
            "beyond",
        ),
        (
            text.replace("<size>.5 20 1</size>", "<size>1e308 1e308 1</size>"),
            "beyond",
        ),
        (
            text.replacen("<radius>0.5000</radius>", "<radius>1e308</radius>", 1),
            "beyond",
        ),
    ] {
        let e = parse_world(Path::new("huge.world"), &bad, &lib).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("huge.world:") && msg.contains(key), "{msg}");
    }
    // Within the file's bounds but too far apart for a global-path grid: the planner says so
    // instead of allocating terabytes.
    let far = text.replace(wall, "<pose frame=>0 5000 .5 0 0 0</pose>");
    let w = parse_world(Path::new("far.world"), &far, &lib).unwrap();
    let e = w
        .global_path(&DynaBarnTask::default(), &Default::default())
        .unwrap_err();
    assert!(e.to_string().contains("cells"), "{e}");
    // Deep nesting is refused before it can exhaust the stack.
    let deep = format!(
        "<sdf>{}{}</sdf>",
        "<a>".repeat(200_000),
        "</a>".repeat(200_000)
    );
    let e = parse_world(Path::new("deep.world"), &deep, &lib).unwrap_err();
    assert!(e.to_string().contains("nested deeper"), "{e}");

    // Keyframes far outside any world.
    let kf = lflh_sim::bundle::KEYFRAMES_CSV;
    let mut lines: Vec<String> = kf.lines().map(str::to_string).collect();
    let mut f: Vec<String> = lines[1].split(',').map(str::to_string).collect();
    f[5] = "1e300".into();
    lines[1] = f.join(",");
    let p = std::env::temp_dir().join(format!("lflh-k-{}.csv", std::process::id()));
    std::fs::write(&p, lines.join("\n")).unwrap();
    let e = KeyframeLibrary::load(&p).unwrap_err().to_string();
    let _ = std::fs::remove_file(&p);
    assert!(e.contains("lflh-k-") && e.contains("x_m"), "{e}");
}
