//! Behaviour cloning: the demonstration loader re-renders exactly what the simulator's LiDAR
//! saw, demonstrations round-trip through their file, and the expert drives.

use lflh_core::{Lidar, LidarSpec, Scene};
use lflh_learn::planner::bc::{DemoDataset, collect, demo_csv, demo_fields, parse_demo_csv};
use lflh_learn::planner::data::{DatasetConfig, PointSource};
use lflh_planners::expert::ExpertConfig;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::SimConfig;
use lflh_sim::random_field::RandomFieldConfig;

/// The fields, global planner and simulator every test here drives in.
fn defaults() -> (RandomFieldConfig, GlobalPlannerConfig, SimConfig) {
    (
        RandomFieldConfig::default(),
        GlobalPlannerConfig::default(),
        SimConfig::default(),
    )
}

/// `seconds` of the expert's demonstrations in the default fields of seed `seed` (with their
/// Roombas if `roombas`).
fn expert_points(
    seconds: f64,
    seed: u64,
    roombas: bool,
) -> (
    Vec<lflh_learn::planner::bc::DemoPoint>,
    lflh_learn::planner::bc::CollectReport,
) {
    let (fields, global, sim) = defaults();
    collect(
        seconds,
        seed,
        &fields,
        roombas,
        &global,
        &ExpertConfig::default(),
        &sim,
        2.5,
        None,
        &mut |_| {},
    )
    .unwrap()
}

#[test]
fn demonstrations_render_what_the_simulator_saw() {
    let (fields, global, sim) = defaults();
    // With Roombas: the loader replays their swarm, which the check below steps as the
    // simulator does.
    let (points, rep) = expert_points(60.0, 4, true);
    assert!(points.iter().all(|p| p.roombas));
    assert!(rep.seconds >= 60.0 && rep.episodes >= 1);
    assert!(points.len() > 100, "{} points", points.len());
    // Ten scans 0.1 s apart end at every point; the command is in the limits.
    for p in &points {
        for k in 1..10 {
            assert!((p.times[k] - p.times[k - 1] - 0.1).abs() < 1e-9);
        }
        assert!(p.cmd.v.abs() <= 1.0 + 1e-9 && p.cmd.omega.abs() <= 1.57 + 1e-9);
        assert!((p.goal.norm() - 1.0).abs() < 1e-9);
    }
    // The file round trip keeps everything to its printed precision.
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("d.csv");
    let back = parse_demo_csv(&demo_csv(&points), &f).unwrap();
    assert_eq!(back.len(), points.len());
    assert!((back[7].poses[3].x - points[7].poses[3].x).abs() < 1e-6);
    assert!((back[7].vel.omega - points[7].vel.omega).abs() < 1e-6);
    // The robot moves in a demonstration, and its velocity is kept.
    assert!(points.iter().any(|p| p.vel.v > 0.3));
    assert!(points.iter().all(|p| p.vel.is_finite()));
    assert!(back.iter().all(|p| p.roombas));
    // Files written before the Roomba flag (or also before the velocity) was kept still
    // read: their fields had no Roombas (and their points no velocity, so they cannot train
    // a network that takes it).
    let strip = |k: usize| -> String {
        demo_csv(&points[..20])
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                f[..f.len() - k].join(",") + "\n"
            })
            .collect()
    };
    let v2 = parse_demo_csv(&strip(1), &f).unwrap();
    assert!(v2.iter().all(|p| !p.roombas && p.vel.is_finite()));
    let back = parse_demo_csv(&strip(3), &f).unwrap();
    assert_eq!(back.len(), 20);
    assert!(back.iter().all(|p| p.vel.v.is_nan() && !p.roombas));
    let bad_flag = demo_csv(&points[..2]).replacen(",1\n", ",2\n", 1);
    assert!(
        parse_demo_csv(&bad_flag, &f)
            .unwrap_err()
            .to_string()
            .contains("roombas column"),
    );
    let vcfg = DatasetConfig {
        velocity_input: true,
        ..DatasetConfig::default()
    };
    let err = DemoDataset::new(back, &fields, &global, vcfg, &sim)
        .err()
        .expect("refused");
    assert!(err.to_string().contains("velocity"), "{err}");
    assert!(
        parse_demo_csv("field,t0\n1,2\n", &f)
            .unwrap_err()
            .to_string()
            .contains("d.csv")
    );

    let cfg = DatasetConfig {
        noise_std: 0.0,
        ..DatasetConfig::default()
    };
    let ds = DemoDataset::new(points.clone(), &fields, &global, cfg, &sim).unwrap();
    let lidar = Lidar::new(LidarSpec {
        noise_std: 0.0,
        ..LidarSpec::default()
    });
    // Independent truth: the world (its Roombas included) stepped forward as the simulator
    // steps it.
    let mut roomba_scans = 0;
    for i in (0..points.len()).step_by(points.len() / 12) {
        let p = &points[i];
        let lflh_learn::planner::data::Point {
            scans, goal, cmd, ..
        } = ds.render_one(i, 0, false);
        let mut world = demo_fields(&fields, true).generate(p.field, &global);
        roomba_scans += usize::from(world.field.swarm().is_some());
        let mut scene = Scene::default();
        let t_last = p.times[9];
        let steps = (t_last / sim.dt).round() as usize;
        let mut k_scan = 5;
        for n in 0..=steps {
            let t = n as f64 * sim.dt;
            // Scans 5 … 9 of the point are the history of L = 5.
            if k_scan < 10 && (t - p.times[k_scan]).abs() < 1e-9 {
                world.fill_scene(&mut scene);
                let mut truth = vec![0f32; 720];
                lidar.cast(
                    &lidar.spec().sensor_pose(&p.poses[k_scan]),
                    &scene,
                    &mut truth,
                );
                let h = k_scan - 5;
                for b in 0..720 {
                    let want = truth[b].min(5.0);
                    let got = scans[h * 720 + b];
                    assert!(
                        (got - want).abs() < 1e-4,
                        "point {i} scan {h} beam {b}: {got} vs {want}"
                    );
                }
                k_scan += 1;
            }
            world.field.step(sim.dt);
        }
        assert_eq!(k_scan, 10);
        assert_eq!(goal, [p.goal.x as f32, p.goal.y as f32]);
        assert_eq!(cmd, [p.cmd.v as f32, p.cmd.omega as f32]);
    }
    assert!(
        roomba_scans >= 3,
        "{roomba_scans} checked points with Roombas"
    );
    let (train, val) = ds.split();
    assert!(!train.is_empty() && !val.is_empty());
    assert!(train.iter().all(|i| !val.contains(i)));
}

#[test]
fn with_a_student_the_student_drives_and_the_expert_labels() {
    use lflh_learn::planner::bc::Student;
    use lflh_planners::FnFactory;
    use lflh_planners::straight::{StraightConfig, StraightPlanner};
    let fields = RandomFieldConfig::default();
    let global = GlobalPlannerConfig::default();
    let sim = SimConfig::default();
    let expert = ExpertConfig::default();
    let run = |student: Option<&Student<'_>>| {
        collect(
            20.0,
            6,
            &fields,
            false,
            &global,
            &expert,
            &sim,
            2.5,
            student,
            &mut |_| {},
        )
        .unwrap()
        .0
    };
    let alone = run(None);
    let straight = FnFactory::new("straight", || {
        Box::new(StraightPlanner::new(StraightConfig::default()))
            as Box<dyn lflh_planners::LocalPlanner>
    });
    // β = 1: the expert drives every step, so the data are the expert's own.
    let all_expert = run(Some(&Student {
        factory: &straight,
        beta: 1.0,
    }));
    assert_eq!(all_expert, alone);
    // β = 0: the straight planner drives and the expert only labels. Independent truth: the
    // driving does not depend on the labeller, so a different expert gives the same poses and
    // other labels.
    let dagger = run(Some(&Student {
        factory: &straight,
        beta: 0.0,
    }));
    let other = ExpertConfig {
        v_max: 0.5,
        ..expert.clone()
    };
    let relabelled = collect(
        20.0,
        6,
        &fields,
        false,
        &global,
        &other,
        &sim,
        2.5,
        Some(&Student {
            factory: &straight,
            beta: 0.0,
        }),
        &mut |_| {},
    )
    .unwrap()
    .0;
    assert!(dagger.len() > 50);
    assert_eq!(dagger.len(), relabelled.len());
    for (a, b) in dagger.iter().zip(&relabelled) {
        assert_eq!((a.times, a.poses, a.goal), (b.times, b.poses, b.goal));
        assert!(b.cmd.v <= 0.5 + 1e-9);
    }
    assert!(
        dagger.iter().any(|p| p.cmd.v > 0.6),
        "labels from the expert"
    );
    // And the student's path is not the expert's.
    assert_ne!(
        dagger.iter().map(|p| p.poses[9]).collect::<Vec<_>>(),
        alone.iter().map(|p| p.poses[9]).collect::<Vec<_>>()
    );
    assert!(
        bad_input_is_refused(&fields, &global, &expert, &sim, &straight),
        "β outside [0, 1] must be refused"
    );
}

fn bad_input_is_refused(
    fields: &RandomFieldConfig,
    global: &GlobalPlannerConfig,
    expert: &ExpertConfig,
    sim: &SimConfig,
    f: &dyn lflh_planners::PlannerFactory,
) -> bool {
    let st = lflh_learn::planner::bc::Student {
        factory: f,
        beta: 1.5,
    };
    collect(
        5.0,
        1,
        fields,
        false,
        global,
        expert,
        sim,
        2.5,
        Some(&st),
        &mut |_| {},
    )
    .is_err_and(|e| e.to_string().contains("β"))
}

/// DAgger for the risk head: a demonstration point labelled with the true risk labels of its
/// state. Independent truth: the field stepped forward as the simulator steps it, each
/// obstacle's velocity from two of its positions a physics step apart, and every grid
/// command rolled out in the world frame (not the body frame the labels are computed in).
#[test]
fn risk_labelled_demonstrations_are_the_states_true_labels() {
    use lflh_core::geom::integrate_unicycle;
    use lflh_core::{Pose2, Twist, Vec2};
    use lflh_learn::planner::data::ConcatSource;
    use lflh_learn::planner::net::{BIN_OMEGA, BIN_V, bin_centre};
    let (fields, global, sim) = defaults();
    // With Roombas, thirty of them so that they come near the robot (the default field's
    // zero to four in 20 m × 12 m seldom do): their velocity is the one of the step they
    // just took.
    let fields = RandomFieldConfig {
        roombas: [30, 30],
        ..fields
    };
    let (points, _) = collect(
        40.0,
        6,
        &fields,
        true,
        &global,
        &ExpertConfig::default(),
        &sim,
        2.5,
        None,
        &mut |_| {},
    )
    .unwrap();
    let cfg = DatasetConfig {
        noise_std: 0.0,
        ..DatasetConfig::default()
    };
    assert!(cfg.risk(), "the default data set has a risk head");
    let ds =
        DemoDataset::with_risk_labels(points.clone(), &fields, &global, cfg.clone(), &sim).unwrap();
    let [nv, nw] = cfg.risk_bins;
    let steps = (cfg.risk_horizon / 0.05).round() as usize;
    let (mut agree, mut total, mut positives, mut with_roombas) = (0usize, 0usize, 0usize, 0usize);
    // Labels only a Roomba decides, and how many of them agree.
    let (mut by_roomba, mut by_roomba_agree) = (0usize, 0usize);
    for i in (0..points.len()).step_by(3) {
        let p = &points[i];
        let labels = ds.render_one(i, 0, false).risk;
        assert_eq!(labels.len(), nv * nw * cfg.risk_levels);
        let mut world = demo_fields(&fields, true).generate(p.field, &global);
        with_roombas += usize::from(world.field.swarm().is_some());
        let t_last = p.times[9];
        for _ in 0..(t_last / sim.dt).round() as usize {
            world.field.step(sim.dt);
        }
        let mut now = Scene::default();
        world.fill_scene(&mut now);
        world.field.step(sim.dt);
        let mut next = Scene::default();
        world.fill_scene(&mut next);
        let discs: Vec<(Vec2, Vec2, f64)> = now
            .circles
            .iter()
            .zip(&next.circles)
            .map(|(a, b)| (a.center, (b.center - a.center) * (1.0 / sim.dt), a.radius))
            .collect();
        let pose: Pose2 = p.poses[9];
        let scripted = world.field.scripted().len();
        for a in 0..nv {
            let v = bin_centre(BIN_V, nv, a) as f64;
            for b in 0..nw {
                let w = bin_centre(BIN_OMEGA, nw, b) as f64;
                // (hit by anything, hit by the walls or a scripted obstacle)
                let hits = (1..=steps).fold((false, false), |(all, plain), s| {
                    let t = s as f64 * 0.05;
                    let q = integrate_unicycle(&pose, Twist::new(v, w), t).position();
                    let disc = |k: usize| {
                        let (c, u, r) = discs[k];
                        // The disc grows with the labels' heading uncertainty.
                        (q - (c + u * t)).norm()
                            < r + cfg.risk_spread * u.norm() * t + cfg.risk_radius
                    };
                    let wall = world
                        .walls
                        .iter()
                        .any(|bx| bx.distance_to_point(q) < cfg.risk_radius)
                        || world
                            .wall_segments
                            .iter()
                            .any(|sg| sg.distance_to_point(q) < cfg.risk_radius);
                    let plain_hit = wall || (0..scripted).any(disc);
                    (
                        all || plain_hit || (scripted..discs.len()).any(disc),
                        plain || plain_hit,
                    )
                });
                let (hit, plain) = hits;
                let ok = (labels[a * nw + b] > 0.5) == hit;
                total += 1;
                positives += hit as usize;
                agree += ok as usize;
                if hit != plain {
                    by_roomba += 1;
                    by_roomba_agree += ok as usize;
                }
            }
        }
    }
    assert!(positives > 0 && positives < total, "{positives} of {total}");
    assert!(with_roombas > 0, "no checked point had Roombas");
    assert!(
        by_roomba >= 100 && by_roomba_agree as f64 >= 0.95 * by_roomba as f64,
        "{by_roomba_agree} of the {by_roomba} labels only a Roomba decides agree"
    );
    // Only a velocity taken across a keyframe's turn or a distance on the threshold to the
    // float may differ.
    assert!(
        agree as f64 >= 0.995 * total as f64,
        "{agree} of {total} labels agree"
    );

    // Joined with another source, the points keep their own renders and splits.
    let plain = DemoDataset::new(points.clone(), &fields, &global, cfg.clone(), &sim).unwrap();
    assert!(
        ConcatSource::new(vec![&ds, &plain]).is_err(),
        "a source without risk labels does not join a risk head's"
    );
    let both = ConcatSource::new(vec![&ds, &ds]).unwrap();
    let n = ds.len();
    assert_eq!(both.len(), 2 * n);
    let (t1, v1) = ds.split();
    let (t2, v2) = both.split();
    assert_eq!(t2.len(), 2 * t1.len());
    assert_eq!(v2.len(), 2 * v1.len());
    assert_eq!(t2[t1.len()], t1[0] + n);
    assert_eq!(both.render_one(n + 3, 2, true), ds.render_one(3, 2, true));
    assert_eq!(both.render_one(3, 2, true), ds.render_one(3, 2, true));
}
