//! Static BARN: the shipped table against the dataset and the organisers' world files
//! (`shared/barn`; those tests are skipped without it), the task's clock and timeout, the
//! BARN-format world reader, and the errors on damaged input.

use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::{LocalPlanner, Observation};
use lflh_sim::barn::{
    self, BarnTask, BarnWorld, Grid, PathSource, WORLDS_CSV, bundle_csv, parse_worlds_csv,
    reference_path_length, shortest_reference_path,
};
use lflh_sim::data::shared_dir;
use lflh_sim::npy;
use lflh_sim::{Outcome, SimConfig, Suite};
use std::path::{Path, PathBuf};

/// The BARN dataset beside the repository, or `None` (with a notice naming `test`; a
/// failure where CI requires the data).
fn barn_for_tests(test: &str) -> Option<PathBuf> {
    let dir = shared_dir()
        .map(|s| s.join("barn"))
        .filter(|d| d.join("barn_cylinders.csv").is_file());
    if dir.is_none() {
        lflh_core::fixture::missing(&format!(
            "{test}: the BARN dataset (../shared/barn or $DYNA_LFLH_SHARED/barn) is not here"
        ));
    }
    dir
}

#[test]
fn shipped_table_is_what_the_bundler_writes() {
    let Some(dir) = barn_for_tests("shipped_table_is_what_the_bundler_writes") else {
        return;
    };
    assert!(
        bundle_csv(&dir).unwrap() == WORLDS_CSV,
        "data/barn/worlds.csv is stale"
    );
}

/// Every world's cylinders are the organisers' Gazebo cylinders (`barn_cylinders.csv`, read
/// from their 300 world files), one for one; every C-space is the dataset's.
#[test]
fn every_cylinder_and_every_cspace_is_the_datasets() {
    let Some(dir) = barn_for_tests("every_cylinder_and_every_cspace_is_the_datasets") else {
        return;
    };
    let worlds = barn::bundled().unwrap();
    assert_eq!(worlds.len(), 300);
    let text = std::fs::read_to_string(dir.join("barn_cylinders.csv")).unwrap();
    let mut truth: Vec<Vec<(i64, i64)>> = vec![Vec::new(); 300];
    let um = |v: f64| (v * 1e6).round() as i64;
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let w: usize = f[0].parse().unwrap();
        truth[w].push((um(f[2].parse().unwrap()), um(f[3].parse().unwrap())));
    }
    let mut total = 0;
    for (w, world) in worlds.iter().enumerate() {
        let mut ours: Vec<(i64, i64)> =
            world.cylinders.iter().map(|p| (um(p.x), um(p.y))).collect();
        ours.sort();
        truth[w].sort();
        assert_eq!(ours, truth[w], "world {w}");
        total += ours.len();
        let grid = grid_of(&dir, w);
        let cs = npy::read(&dir.join(format!("cspace_files/cspace_{w}.npy"))).unwrap();
        let want: Vec<bool> = cs.data.iter().map(|&v| v == 1.0).collect();
        let got: Vec<bool> = grid.cspace().cells.iter().flatten().copied().collect();
        assert_eq!(got, want, "C-space of world {w}");
        assert_eq!(world.path_source, PathSource::Dataset);
        assert!(world.difficulty().is_some());
    }
    assert_eq!(total, 78_925);
}

fn grid_of(dir: &Path, w: usize) -> Grid {
    let g = npy::read(&dir.join(format!("grid_files/grid_{w}.npy"))).unwrap();
    let mut cells = [[false; 30]; 30];
    for (k, v) in g.data.iter().enumerate() {
        cells[k / 30][k % 30] = *v == 1.0;
    }
    Grid { cells }
}

/// The reference path computed for worlds without a path file is never longer than the
/// dataset's (which the generator's random end cells, turn limit and obstacle penalty
/// lengthen): 0.92 of it on average, 0.78 at least (printed).
#[test]
fn computed_reference_paths_are_close_to_the_datasets() {
    let worlds = barn::bundled().unwrap();
    let task = BarnTask::default();
    let (s, g) = (task.start.position(), task.goal());
    let mut ratios = Vec::new();
    for w in &worlds {
        let grid = Grid::from_cylinders(&w.cylinders).unwrap();
        let cells = shortest_reference_path(&grid.cspace(), s, g).expect("connected");
        for c in &cells {
            assert!(!grid.cspace().cells[c[0] as usize][c[1] as usize]);
        }
        let ours = reference_path_length(&cells, s, g);
        let theirs = w.path_length(&task);
        assert!(ours <= theirs + 1e-9, "{}: {ours} > {theirs}", w.name);
        ratios.push(ours / theirs);
    }
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    let min = ratios.iter().copied().fold(f64::INFINITY, f64::min);
    eprintln!("computed / dataset path length over 300 worlds: mean {mean:.4}, min {min:.4}");
    assert!(mean > 0.9 && min > 0.75, "{mean} {min}");
}

/// The dataset's path lengths, recomputed here: with the pre-2024 start (−2, 3) they are the
/// reference note's figures (10.01 – 13.88 m over the 300 worlds, mean 11.45; on the test
/// worlds mean 11.61); with today's start (−2.25, 3), NumPy's on the same files (10.053 –
/// 13.735 m, mean 11.417; test worlds 11.556).
#[test]
fn path_lengths_are_the_harness_figures() {
    let worlds = barn::bundled().unwrap();
    let check = |task: &BarnTask, want: [f64; 4]| {
        let lens: Vec<f64> = worlds.iter().map(|w| w.path_length(task)).collect();
        let (lo, hi) = lens
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &l| (a.min(l), b.max(l)));
        let mean = lens.iter().sum::<f64>() / 300.0;
        let test: Vec<f64> = barn::test_world_ids().iter().map(|&i| lens[i]).collect();
        assert_eq!(test.len(), 50);
        let got = [lo, hi, mean, test.iter().sum::<f64>() / 50.0];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 0.006, "{got:?} against {want:?}");
        }
    };
    check(&BarnTask::default(), [10.053, 13.735, 11.417, 11.556]);
    let before_2024 = BarnTask {
        start: Pose2::new(-2.0, 3.0, std::f64::consts::FRAC_PI_2),
        ..Default::default()
    };
    check(&before_2024, [10.01, 13.88, 11.45, 11.61]);
}

/// Stands still for `wait` seconds, then drives straight ahead at `v` for `drive` metres.
struct WaitThenDrive {
    wait: f64,
    v: f64,
    drive: f64,
    from: Option<Vec2>,
}

impl LocalPlanner for WaitThenDrive {
    fn name(&self) -> &str {
        "wait-then-drive"
    }
    fn reset(&mut self) {
        self.from = None;
    }
    fn plan(&mut self, obs: &Observation<'_>) -> Twist {
        if obs.time < self.wait {
            return Twist::ZERO;
        }
        let p = obs.odom.pose.position();
        let from = *self.from.get_or_insert(p);
        if p.dist(from) >= self.drive {
            return Twist::ZERO;
        }
        Twist::new(self.v, 0.0)
    }
}

/// An empty BARN world (no cylinders), for the clock tests.
fn empty_world() -> BarnWorld {
    BarnWorld {
        index: Some(0),
        name: "world_0".into(),
        cylinders: Vec::new(),
        path: (0..30).map(|c| [15, c]).collect(),
        path_source: PathSource::Dataset,
        metrics: None,
        norm_metrics: None,
    }
}

fn run(
    world: BarnWorld,
    planner: &mut dyn LocalPlanner,
) -> (lflh_sim::EpisodeRow, lflh_sim::EpisodeResult) {
    let suite = Suite::barn(vec![world], BarnTask::default(), &Default::default(), 0.215).unwrap();
    let spec = suite.episodes(1)[0];
    let built = suite.build(spec, 0).unwrap();
    suite
        .run_built(spec, 0, built, planner, &SimConfig::default(), None)
        .unwrap()
}

#[test]
fn the_clock_starts_when_the_robot_has_moved_a_tenth_of_a_metre() {
    let mut p = WaitThenDrive {
        wait: 3.0,
        v: 1.0,
        drive: 100.0,
        from: None,
    };
    let (row, r) = run(empty_world(), &mut p);
    assert_eq!(r.outcome, Outcome::Success);
    // Moving at 1 m/s after 3 s (the robot accelerates at 20 m/s²): 0.1 m takes ~0.13 s.
    assert!((3.05..3.3).contains(&r.clock_start), "{}", r.clock_start);
    assert!((row.time_s - (r.time - r.clock_start)).abs() < 1e-9);
    // 9 m from there to the goal radius at 1 m/s.
    assert!((8.8..9.2).contains(&row.time_s), "{}", row.time_s);
    let ot = row.optimal_time_s.unwrap();
    let len = reference_path_length(
        &empty_world().path,
        Vec2::new(-2.25, 3.0),
        Vec2::new(-2.25, 13.0),
    );
    assert!((ot - len / 2.0).abs() < 1e-12);
    // The summary carries the score: ot / clip(9 s, 2·ot, 8·ot).
    let s = lflh_sim::Summary::new("barn", "p", 0, 1, std::slice::from_ref(&row));
    let b = s.barn.unwrap();
    let want = ot / row.time_s.clamp(2.0 * ot, 8.0 * ot);
    assert!((b.score_k2 - want).abs() < 1e-12, "{} {want}", b.score_k2);
}

#[test]
fn the_timeout_counts_from_the_clock_start() {
    // Never moves: times out at 100 s of simulated time.
    let mut still = WaitThenDrive {
        wait: 1e9,
        v: 0.0,
        drive: 0.0,
        from: None,
    };
    let (row, r) = run(empty_world(), &mut still);
    assert_eq!(r.outcome, Outcome::Timeout);
    assert!((r.time - 100.0).abs() < 1e-9 && r.clock_start == 0.0);
    assert_eq!(row.time_s, r.time);
    // Moves 0.5 m after 20 s, then stops: times out 100 s after the clock started.
    let mut short = WaitThenDrive {
        wait: 20.0,
        v: 1.0,
        drive: 0.5,
        from: None,
    };
    let (row, r) = run(empty_world(), &mut short);
    assert_eq!(r.outcome, Outcome::Timeout);
    assert!(r.clock_start > 20.0);
    assert!(
        (r.time - r.clock_start - 100.0).abs() < 0.011,
        "{} {}",
        r.time,
        r.clock_start
    );
    assert!((row.time_s - 100.0).abs() < 0.011);
}

#[test]
fn a_barn_world_ends_in_contact_with_its_cylinders() {
    // `straight` drives into the obstacles of world 0 or threads them; the walls of the
    // start area stop a robot that turns into them. Either way the episode is bounded and
    // the row is complete.
    let worlds = barn::bundled().unwrap();
    let w = worlds[0].clone();
    let mut p = lflh_planners::straight::StraightPlanner::new(Default::default());
    let (row, r) = run(w, &mut p);
    assert_eq!(row.world, "world_0");
    assert_eq!(row.obstacles, 209);
    assert!(r.time <= 200.0);
    assert!(row.optimal_time_s.is_some());
}

/// A Gazebo world of `cylinders` in the format of the BARN world files.
fn world_text(cylinders: &[Vec2]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\" ?>\n<sdf version=\"1.6\">\n<world name=\"default\">\n<include><uri>model://ground_plane</uri></include>\n<include><uri>model://sun</uri></include>\n",
    );
    for (k, p) in cylinders.iter().enumerate() {
        s.push_str(&format!(
            "<model name='unit_cylinder_{k}'><pose frame=''>{} {} 0.5 0 0 0</pose><link name='link'><collision name='collision'><geometry><cylinder><radius>0.075000</radius><length>1</length></cylinder></geometry></collision></link></model>\n",
            p.x, p.y
        ));
    }
    s.push_str("</world>\n</sdf>\n");
    s
}

#[test]
fn barn_format_world_files_load_with_and_without_a_path_file() {
    let tmp = tempdir("barn-worlds");
    let worlds = barn::bundled().unwrap();
    for i in [3usize, 7] {
        std::fs::write(
            tmp.join(format!("world_{i}.world")),
            world_text(&worlds[i].cylinders),
        )
        .unwrap();
    }
    // World 3 has its path file in `path_files/`, world 7 none.
    std::fs::create_dir_all(tmp.join("path_files")).unwrap();
    let cells: Vec<f64> = worlds[3]
        .path
        .iter()
        .flat_map(|c| [c[0] as f64, c[1] as f64])
        .collect();
    std::fs::write(
        tmp.join("path_files/path_3.npy"),
        npy::write(&[worlds[3].path.len(), 2], &cells, false),
    )
    .unwrap();
    let task = BarnTask::default();
    let read = barn::load_dir(&tmp, &task).unwrap();
    assert_eq!(read.len(), 2);
    assert_eq!((read[0].index, read[1].index), (Some(3), Some(7)));
    assert_eq!(read[0].cylinders, worlds[3].cylinders);
    assert_eq!(read[0].path, worlds[3].path);
    assert_eq!(read[0].path_source, PathSource::Dataset);
    assert_eq!(read[1].path_source, PathSource::Computed);
    assert!(read[1].path_length(&task) <= worlds[7].path_length(&task) + 1e-9);
    // Damaged inputs are refused, naming the file.
    std::fs::write(
        tmp.join("path_files/path_3.npy"),
        npy::write(&[2, 2], &[1.0, 2.0, 30.0, 5.0], false),
    )
    .unwrap();
    let e = barn::load_dir(&tmp, &task).unwrap_err().to_string();
    assert!(
        e.contains("path_3.npy") && e.contains("leaves the 30 × 30 grid"),
        "{e}"
    );
    std::fs::write(
        tmp.join("path_files/path_3.npy"),
        b"\x93NUMPY\x01\x00garbage",
    )
    .unwrap();
    let e = barn::load_dir(&tmp, &task).unwrap_err().to_string();
    assert!(
        e.contains("path_3.npy") && e.contains("not a usable .npy"),
        "{e}"
    );
    std::fs::remove_file(tmp.join("path_files/path_3.npy")).unwrap();
    let mut off = worlds[7].cylinders.clone();
    off.push(Vec2::new(-2.0, 7.777));
    std::fs::write(tmp.join("world_7.world"), world_text(&off)).unwrap();
    let e = barn::load_dir(&tmp, &task).unwrap_err().to_string();
    assert!(
        e.contains("world_7.world") && e.contains("not on the BARN lattice"),
        "{e}"
    );
}

#[test]
fn a_damaged_table_is_refused_with_its_line() {
    let p = Path::new("worlds.csv");
    let head = "world,grid,path,metrics,norm_metrics\n";
    let row0 = WORLDS_CSV.lines().nth(1).unwrap();
    assert!(parse_worlds_csv(&format!("{head}{row0}\n"), p).is_ok());
    let bad_grid = row0.replacen(",f", ",z", 1);
    let e = parse_worlds_csv(&format!("{head}{bad_grid}\n"), p)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("worlds.csv:2:") && e.contains("hexadecimal"),
        "{e}"
    );
    let bad_path = row0.replacen("26:0;", "26:40;", 1);
    let e = parse_worlds_csv(&format!("{head}{bad_path}\n"), p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("leaves the 30 × 30 grid"), "{e}");
    let e = parse_worlds_csv(&format!("{head}{}\n", row0.replacen("0,", "5,", 1)), p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected world 0, found 5"), "{e}");
}

#[test]
fn the_start_before_2024_is_a_setting() {
    let t = BarnTask {
        start: Pose2::new(-2.0, 3.0, std::f64::consts::FRAC_PI_2),
        ..Default::default()
    };
    assert_eq!(t.goal(), Vec2::new(-2.0, 13.0));
    assert!(t.validate().is_ok());
    let bad = BarnTask {
        time_limit: f64::NAN,
        ..Default::default()
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("barn.time_limit")
    );
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lflh-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
