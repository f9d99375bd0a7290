//! The risk head's pieces against independent truths: its labels against a fine rollout of
//! the simulator's robot, their mirror image against the labels of the mirrored obstacles,
//! the deployed choice against obvious scenes, and a short training run.

mod common;

use common::recording;
use lflh_core::rng::rng_for;
use lflh_core::robot::{RobotConfig, RobotState};
use lflh_core::{LidarSpec, Pose2, Segment, Twist, Vec2};
use lflh_learn::Device;
use lflh_learn::decoder::{Obstacle, Shape};
use lflh_learn::halluc::sample::ObstacleSet;
use lflh_learn::planner::data::{
    DatasetConfig, PlannerDataset, PointSource, RISK_DT, risk_labels, risk_labels_levels,
};
use lflh_learn::planner::deploy::{RiskSpec, risk_command, risk_ranking};
use lflh_learn::planner::net::{BIN_OMEGA, BIN_V, bin_centre};
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer};
use rand::RngExt;

const BINS: [usize; 2] = [5, 9];

fn random_obstacles(seed: u64, n: usize) -> Vec<Obstacle> {
    let mut rng = rng_for(seed, &[]);
    (0..n)
        .map(|_| {
            let r = rng.random_range(0.8..4.0);
            let th = rng.random_range(-2.3..2.3f64);
            let speed = rng.random_range(0.0..2.0);
            let dir = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            Obstacle {
                p0: [r * th.cos(), r * th.sin()],
                v: [speed * dir.cos(), speed * dir.sin()],
                shape: Shape::Circle(rng.random_range(0.1..0.5)),
            }
        })
        .collect()
}

fn random_walls(seed: u64, n: usize) -> Vec<Segment> {
    let mut rng = rng_for(seed, &[5]);
    (0..n)
        .map(|_| {
            let c = Vec2::new(rng.random_range(0.8..3.0), rng.random_range(-2.0..2.0));
            let a = rng.random_range(0.0..std::f64::consts::PI);
            let h = Vec2::new(a.cos(), a.sin()) * rng.random_range(0.5..3.0);
            Segment::new(c - h, c + h)
        })
        .collect()
}

/// Distance from `p` to the segment a–b, by projection (written here, not the library's).
fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let (abx, aby) = (b.x - a.x, b.y - a.y);
    let t = (((p.x - a.x) * abx + (p.y - a.y) * aby) / (abx * abx + aby * aby)).clamp(0.0, 1.0);
    (p.x - a.x - t * abx).hypot(p.y - a.y - t * aby)
}

/// Truth for one constant command: the simulator's robot already at the command, stepped at
/// 1 ms, its centre compared at the labels' instants with every obstacle (its disc grown by
/// `spread`·speed·t) and wall. Returns (obstacle hit, wall hit, borderline within 1e-6 m).
fn fine_rollout(
    obstacles: &[Obstacle],
    walls: &[Segment],
    cmd: Twist,
    horizon: f64,
    radius: f64,
    spread: f64,
) -> (bool, bool, bool) {
    let robot = RobotConfig::default();
    let mut s = RobotState {
        pose: Pose2::default(),
        twist: cmd,
    };
    let per = (RISK_DT / 0.001).round() as usize;
    let steps = (horizon / 0.001).round() as usize;
    let (mut hit, mut wall_hit, mut borderline) = (false, false, false);
    for k in 1..=steps {
        s.step(&robot, cmd, 0.001);
        if k % per != 0 {
            continue;
        }
        let t = k as f64 * 0.001;
        for o in obstacles {
            let Shape::Circle(r) = o.shape else {
                unreachable!()
            };
            let c = Vec2::new(o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t);
            let grown = r + spread * (o.v[0] * o.v[0] + o.v[1] * o.v[1]).sqrt() * t;
            let d = s.pose.position().dist(c) - grown - radius;
            hit |= d < 0.0;
            borderline |= d.abs() < 1e-6;
        }
        for w in walls {
            let d = point_segment_distance(s.pose.position(), w.a, w.b) - radius;
            wall_hit |= d < 0.0;
            borderline |= d.abs() < 1e-6;
        }
    }
    (hit, wall_hit, borderline)
}

/// The grid's command (i, j).
fn grid_command(i: usize, j: usize) -> Twist {
    Twist::new(
        bin_centre(BIN_V, BINS[0], i) as f64,
        bin_centre(BIN_OMEGA, BINS[1], j) as f64,
    )
}

#[test]
fn risk_labels_match_a_fine_rollout_of_the_robot() {
    let (horizon, radius) = (1.5, 0.3);
    let (mut ones, mut total) = (0, 0);
    let (mut wall_ones, mut wall_only) = (0, 0);
    for seed in 0..40 {
        let obstacles = random_obstacles(seed, 3);
        // Every other scene also has a still wall.
        let walls = if seed % 2 == 1 {
            random_walls(seed, 1)
        } else {
            vec![]
        };
        let labels = risk_labels(&obstacles, &walls, BINS, horizon, radius);
        for i in 0..BINS[0] {
            for j in 0..BINS[1] {
                let cmd = grid_command(i, j);
                let (hit, wall_hit, borderline) =
                    fine_rollout(&obstacles, &walls, cmd, horizon, radius, 0.0);
                if wall_hit && !hit {
                    wall_only += 1;
                }
                let hit = hit || wall_hit;
                wall_ones += wall_hit as usize;
                if !borderline {
                    assert_eq!(
                        labels[i * BINS[1] + j],
                        if hit { 1.0 } else { 0.0 },
                        "seed {seed}, command {cmd:?}"
                    );
                }
                ones += hit as usize;
                total += 1;
            }
        }
    }
    // The scenes call for both answers, and the walls matter on their own.
    assert!(
        ones > total / 20 && ones < total * 19 / 20,
        "{ones} of {total}"
    );
    assert!(wall_ones > 20 && wall_only > 10, "{wall_ones}, {wall_only}");

    // An obvious one: a still disc 2 m ahead is hit going straight at 1 m/s within 1.5 s,
    // not by standing still.
    let ahead = [Obstacle {
        p0: [2.0, 0.0],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.4),
    }];
    let l = risk_labels(&ahead, &[], BINS, 1.5, 0.3);
    assert_eq!(l[4 * 9 + 4], 1.0, "straight at full speed");
    assert_eq!(l[4], 0.0, "standing still");
}

#[test]
fn spread_labels_grow_each_moving_disc_with_its_speed() {
    // Random scenes at κ = 0.5, against the fine rollout with grown discs; the spread makes
    // more commands risky than the constant-velocity labels, never fewer.
    let (horizon, radius, spread) = (1.5, 0.3, 0.5);
    let (mut grown, mut total) = (0, 0);
    for seed in 0..40 {
        let obstacles = random_obstacles(seed, 3);
        let walls = random_walls(seed, (seed % 2) as usize);
        let labels = risk_labels_levels(&obstacles, &walls, BINS, horizon, radius, 1, spread);
        let plain = risk_labels(&obstacles, &walls, BINS, horizon, radius);
        for i in 0..BINS[0] {
            for j in 0..BINS[1] {
                let k = i * BINS[1] + j;
                let cmd = grid_command(i, j);
                let (hit, wall_hit, borderline) =
                    fine_rollout(&obstacles, &walls, cmd, horizon, radius, spread);
                if !borderline {
                    let want = if hit || wall_hit { 1.0 } else { 0.0 };
                    assert_eq!(labels[k], want, "seed {seed}, command {cmd:?}");
                }
                assert!(labels[k] >= plain[k], "seed {seed}, command {cmd:?}");
                grown += (labels[k] > plain[k]) as usize;
                total += 1;
            }
        }
    }
    assert!(grown > total / 50, "{grown} of {total} labels changed");

    // Closed form: a disc (r = 0.25) passing 0.8 m beside a robot standing still, at
    // 1 m/s, nearest at t = 0.75 s. Constant velocity: its gap 0.8 − 0.25 − 0.3 = 0.25 m is
    // never closed. Grown by κ·1·t it is closed when √(0.64 + (t − 0.75)²) < 0.55 + κt for
    // some t ≤ 1.5 s, i.e. κ > min over t of (√(0.64 + (t − 0.75)²) − 0.55)/t = 0.288 (at
    // t = 0.99 s).
    let beside = [Obstacle {
        p0: [-0.75, 0.8],
        v: [1.0, 0.0],
        shape: Shape::Circle(0.25),
    }];
    let stand = |spread: f64| risk_labels_levels(&beside, &[], BINS, 1.5, 0.3, 1, spread)[4];
    assert_eq!(stand(0.0), 0.0, "constant velocity: it passes by");
    assert_eq!(stand(0.27), 0.0, "κ = 0.27 < 0.288");
    assert_eq!(stand(0.31), 1.0, "κ = 0.31 > 0.288");
    // A still obstacle does not grow.
    let still = [Obstacle {
        p0: [0.0, 0.6],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.25),
    }];
    assert_eq!(
        risk_labels_levels(&still, &[], BINS, 1.5, 0.3, 1, 1.0)[4],
        0.0,
        "a still disc 0.05 m clear stays clear"
    );
}

#[test]
fn the_risk_labels_reach_the_data_point_and_mirror_with_it() {
    let rec = recording(30.0);
    let obstacles = random_obstacles(7, 4);
    let sets = vec![ObstacleSet {
        window: 300,
        sample: 0,
        obstacles: obstacles.clone(),
        goal: None,
        label: None,
    }];
    let cfg = DatasetConfig {
        noise_std: 0.0,
        extra_obstacles: 0,
        risk_bins: BINS,
        // The set's own obstacles, not random ones.
        random_scenes: 0.0,
        ..DatasetConfig::default()
    };
    let mirrored = DatasetConfig {
        mirror_prob: 1.0,
        ..cfg.clone()
    };
    let spec = LidarSpec::default();
    let (plain, _) =
        PlannerDataset::new(rec.clone(), sets.clone(), cfg.clone(), spec.clone()).unwrap();
    let (mirror, _) = PlannerDataset::new(rec, sets, mirrored, spec).unwrap();
    let a = plain.render_one(0, 0, false);
    let b = mirror.render_one(0, 0, true);
    let truth = risk_labels_levels(
        &obstacles,
        &[],
        BINS,
        cfg.risk_horizon,
        cfg.risk_radius,
        1,
        cfg.risk_spread,
    );
    assert_eq!(a.risk, truth);
    assert!(truth.contains(&1.0) && truth.contains(&0.0), "{truth:?}");
    // The mirror image's labels are those of the obstacles mirrored across the x axis.
    let reflected: Vec<Obstacle> = obstacles
        .iter()
        .map(|o| Obstacle {
            p0: [o.p0[0], -o.p0[1]],
            v: [o.v[0], -o.v[1]],
            shape: o.shape,
        })
        .collect();
    let mirror_truth = risk_labels_levels(
        &reflected,
        &[],
        BINS,
        cfg.risk_horizon,
        cfg.risk_radius,
        1,
        cfg.risk_spread,
    );
    assert_ne!(mirror_truth, truth, "the scene is not symmetric");
    assert_eq!(b.risk, mirror_truth);
    let batch = plain.render(&[0, 0], 0, false);
    assert_eq!(batch.risk.len(), 2 * BINS[0] * BINS[1]);
}

#[test]
fn the_risk_head_trades_progress_against_predicted_collision() {
    let spec = RiskSpec {
        bins: BINS,
        horizon: 1.5,
        levels: 1,
    };
    let k = BINS[0] * BINS[1];
    let straight = Vec2::new(1.0, 0.0);
    // Nothing predicted: full speed towards the goal.
    let c = risk_command(&spec, &vec![-30.0; k], straight, 4.0);
    assert_eq!((c.v, c.omega.abs() < 1e-6), (1.0, true), "{c:?}");
    // A goal to the left: the full-speed command whose arc ends furthest that way.
    let left = Vec2::new(0.0, 1.0);
    let c = risk_command(&spec, &vec![-30.0; k], left, 4.0);
    assert!(c.v > 0.0 && c.omega > 0.5, "{c:?}");
    // Every moving command predicted to collide: standing still.
    let mut logits = vec![30.0; k];
    for l in logits.iter_mut().take(BINS[1]) {
        *l = -30.0;
    }
    let c = risk_command(&spec, &logits, straight, 4.0);
    assert_eq!(c.v, 0.0, "{c:?}");
    // Only the straight ones predicted to collide: a turn at full speed.
    let mut logits = vec![-30.0; k];
    for i in 0..BINS[0] {
        logits[i * BINS[1] + 4] = 30.0;
    }
    let c = risk_command(&spec, &logits, straight, 4.0);
    assert!(c.v == 1.0 && c.omega.abs() > 0.1, "{c:?}");
    // With no weight on risk the prediction is ignored.
    let c = risk_command(&spec, &logits, straight, 0.0);
    assert_eq!((c.v, c.omega.abs() < 1e-6), (1.0, true), "{c:?}");
}

#[test]
fn a_risk_head_learns_its_labels() {
    let rec = recording(120.0);
    let windows: Vec<usize> = (40..rec.len() - 130).step_by(2).collect();
    let sets: Vec<ObstacleSet> = windows
        .iter()
        .enumerate()
        .map(|(k, &w)| ObstacleSet {
            window: w,
            sample: 0,
            obstacles: random_obstacles(100 + k as u64, 2),
            goal: None,
            label: None,
        })
        .collect();
    let mut cfg = PlannerTrainConfig {
        epochs: 12,
        batch_size: 64,
        ..Default::default()
    };

    cfg.dataset.risk_bins = BINS;
    cfg.dataset.extra_obstacles = 0;
    assert!(cfg.validate().is_ok());
    let (data, _) =
        PlannerDataset::new(rec, sets, cfg.dataset.clone(), LidarSpec::default()).unwrap();
    let (train, val) = data.split();
    // The loss of the best constant prediction, the base rate of collisions per command.
    let batch = data.render(&val, 0, false);
    let mut rate = vec![0f64; BINS[0] * BINS[1]];
    for row in batch.risk.chunks_exact(rate.len()) {
        for (r, &t) in rate.iter_mut().zip(row) {
            *r += t as f64 / val.len() as f64;
        }
    }
    let base: f64 = rate
        .iter()
        .map(|&p| {
            let p = p.clamp(1e-9, 1.0 - 1e-9);
            -(p * p.ln() + (1.0 - p) * (1.0 - p).ln())
        })
        .sum();
    let device = Device::default().autodiff();
    let mut t = PlannerTrainer::new(cfg.clone(), 720, device).unwrap();
    assert_eq!(t.net_spec().risk.map(|r| r.bins), Some(BINS));
    let mut last = f64::INFINITY;
    // Measured: about 0.92, 0.77, 0.69, 0.67 of the base rate's loss after 3, 6, 9, 12 epochs
    // with the default patch encoder (0.94, 0.93, 0.80, 0.76 with the paper's RNN).
    for _ in 0..12 {
        last = t.epoch(&data, &train, &val, &mut |_, _| {}).validation;
    }
    assert!(
        last < 0.85 * base,
        "validation BCE {last} against {base} for the base rate"
    );
    // The head and the command grid are one setting, not two.
    let mut clash = cfg.clone();
    clash.bins = [3, 3];
    assert!(
        clash
            .validate()
            .unwrap_err()
            .to_string()
            .contains("risk_bins")
    );
}

#[test]
fn risk_and_extra_obstacle_settings_are_checked() {
    let ok = DatasetConfig {
        extra_radius_min: 0.15,
        extra_radius: 0.6,
        ..DatasetConfig::default()
    };
    assert!(ok.validate().is_ok());
    for (bad, key) in [
        (
            DatasetConfig {
                extra_radius_min: 0.7,
                ..ok.clone()
            },
            "extra_radius_min",
        ),
        (
            DatasetConfig {
                extra_radius_min: 0.0,
                ..ok.clone()
            },
            "extra_radius_min",
        ),
        (
            DatasetConfig {
                risk_bins: [1, 9],
                ..ok.clone()
            },
            "risk_bins",
        ),
        (
            DatasetConfig {
                risk_horizon: 0.0,
                ..ok.clone()
            },
            "risk_horizon",
        ),
        (
            DatasetConfig {
                wall_length: [2.0, 1.0],
                ..ok.clone()
            },
            "wall_length",
        ),
        (
            DatasetConfig {
                random_scenes: 1.5,
                ..ok.clone()
            },
            "random_scenes",
        ),
    ] {
        let e = bad.validate().unwrap_err();
        assert!(e.to_string().contains(key), "{e}");
    }
}

#[test]
fn random_scenes_replace_the_hallucinated_obstacles_as_specified() {
    let rec = recording(60.0);
    let samples = rec.samples();
    // One distinctive still obstacle per set, where no random draw would put it exactly.
    let own = Obstacle {
        p0: [1.234, 0.321],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.37),
    };
    let windows: Vec<usize> = (0..100).map(|i| 300 + 25 * i).collect();
    let sets: Vec<ObstacleSet> = windows
        .iter()
        .map(|&w| ObstacleSet {
            window: w,
            sample: 0,
            obstacles: vec![own],
            goal: None,
            label: None,
        })
        .collect();
    let base = DatasetConfig {
        noise_std: 0.0,
        extra_obstacles: 0,
        risk_bins: BINS,
        ..DatasetConfig::default()
    };
    let spec = LidarSpec::default();
    let dataset = |fraction: f64| {
        let cfg = DatasetConfig {
            random_scenes: fraction,
            ..base.clone()
        };
        PlannerDataset::new(rec.clone(), sets.clone(), cfg, spec.clone())
            .unwrap()
            .0
    };
    let replaced = |d: &PlannerDataset| {
        (0..sets.len())
            .filter(|&s| {
                let w = windows[s];
                d.scene_obstacles(s, w, &samples[w].pose) != vec![own]
            })
            .count()
    };

    assert_eq!(replaced(&dataset(0.0)), 0, "off keeps every set");
    let half = replaced(&dataset(0.5));
    assert!((30..=70).contains(&half), "{half} of 100 replaced at 0.5");

    let all = dataset(1.0);
    assert_eq!(replaced(&all), sets.len());
    let stride = base.scan_stride();
    for (s, &w) in windows.iter().enumerate() {
        let origin = samples[w].pose;
        let got = all.scene_obstacles(s, w, &origin);
        assert_eq!(got, all.scene_obstacles(s, w, &origin), "fixed per set");
        assert_eq!(got.len(), 1);
        let o = got[0];
        assert_eq!(o.shape, Shape::Circle(0.37), "the radius is kept");
        let (d, bearing) = (o.p0[0].hypot(o.p0[1]), o.p0[1].atan2(o.p0[0]));
        let speed = o.v[0].hypot(o.v[1]);
        assert!((0.5..4.0).contains(&d) && bearing.abs() < 2.356, "{o:?}");
        assert!(speed <= base.extra_speed[1] + 1e-12, "{o:?}");
        // Clear of the recorded robot at every scan of the history, by hand in the body
        // frame at the window's end.
        let (c, sn) = (origin.yaw.cos(), origin.yaw.sin());
        for h in 0..base.history {
            let k = w - h * stride;
            let tau = samples[k].t - samples[w].t;
            let (dx, dy) = (samples[k].pose.x - origin.x, samples[k].pose.y - origin.y);
            let (px, py) = (c * dx + sn * dy, -sn * dx + c * dy);
            let (cx, cy) = (o.p0[0] + o.v[0] * tau, o.p0[1] + o.v[1] * tau);
            let gap = (px - cx).hypot(py - cy) - 0.37;
            assert!(gap > base.extra_clearance, "set {s}: {gap} m at τ = {tau}");
        }
        // And it is what the data point is labelled (and rendered) with.
        let point = all.render_one(s, 0, false);
        let truth = risk_labels_levels(
            &got,
            &[],
            BINS,
            base.risk_horizon,
            base.risk_radius,
            1,
            base.risk_spread,
        );
        assert_eq!(point.risk, truth, "set {s}");
    }
}

#[test]
fn random_walls_are_seen_and_labelled() {
    let rec = recording(60.0);
    let samples = rec.samples();
    let windows: Vec<usize> = (0..30).map(|i| 300 + 80 * i).collect();
    let sets: Vec<ObstacleSet> = windows
        .iter()
        .map(|&w| ObstacleSet {
            window: w,
            sample: 0,
            obstacles: vec![],
            goal: None,
            label: None,
        })
        .collect();
    let cfg = DatasetConfig {
        noise_std: 0.0,
        mirror_prob: 0.0,
        extra_obstacles: 0,
        extra_walls: 3,
        wall_length: [1.0, 6.0],
        risk_bins: BINS,
        ..DatasetConfig::default()
    };
    let spec = LidarSpec::default();
    let (data, _) = PlannerDataset::new(rec.clone(), sets, cfg.clone(), spec.clone()).unwrap();
    let stride = cfg.scan_stride();
    let (mut walls_seen, mut wall_beams) = (0, 0);
    for (i, &w) in windows.iter().enumerate() {
        for epoch in 0..3 {
            let (obstacles, walls) = data.scene(i, epoch, true);
            assert!(obstacles.is_empty());
            assert!(walls.len() <= 3);
            assert!(
                data.scene(i, epoch, false).1.is_empty(),
                "no walls unaugmented"
            );
            walls_seen += walls.len();
            let origin = samples[w].pose;
            for s in &walls {
                let len = s.a.dist(s.b);
                assert!((1.0 - 1e-9..=6.0 + 1e-9).contains(&len), "{len}");
                // Clear of the recorded robot over the history.
                for h in 0..cfg.history {
                    let p = origin.inverse_transform_point(samples[w - h * stride].pose.position());
                    let d = point_segment_distance(p, s.a, s.b);
                    assert!(d > cfg.risk_radius, "window {w}: {d} m");
                }
            }
            let point = data.render_one(i, epoch, true);
            assert_eq!(
                point.risk,
                risk_labels(&[], &walls, BINS, cfg.risk_horizon, cfg.risk_radius)
            );
            // The last scan against a ray–segment intersection by hand.
            let sensor = spec.sensor_pose(&Pose2::default());
            let last = &point.scans[(cfg.history - 1) * 720..];
            for (b, &got) in last.iter().enumerate() {
                let a = sensor.yaw + spec.beam_angle(b);
                let (dx, dy) = (a.cos(), a.sin());
                let mut truth = 5.0f64;
                for s in &walls {
                    let (ex, ey) = (s.b.x - s.a.x, s.b.y - s.a.y);
                    let den = dx * ey - dy * ex;
                    if den.abs() < 1e-12 {
                        continue;
                    }
                    let (wx, wy) = (s.a.x - sensor.x, s.a.y - sensor.y);
                    let t = (wx * ey - wy * ex) / den;
                    let u = (wx * dy - wy * dx) / den;
                    if t > 0.0 && (0.0..=1.0).contains(&u) {
                        truth = truth.min(t);
                    }
                }
                wall_beams += (truth < 5.0) as usize;
                assert!(
                    (got as f64 - truth).abs() < 1e-3,
                    "window {w} epoch {epoch} beam {b}: {got} vs {truth}"
                );
            }
        }
    }
    assert!(
        walls_seen > 60 && wall_beams > 10_000,
        "{walls_seen} walls, {wall_beams} beams"
    );
}

/// A freshly initialised risk head (seed `seed`) deployed with `fallback`, after `scans`.
fn deployed_risk_head(
    seed: u64,
    fallback: lflh_learn::planner::deploy::Fallback,
    scans: impl IntoIterator<Item = lflh_core::Scan>,
) -> lflh_learn::planner::deploy::LearnedPlanner {
    let deploy = lflh_learn::planner::deploy::DeployConfig {
        fallback,
        ..Default::default()
    };
    deployed_risk_head_with(seed, deploy, scans)
}

/// [`deployed_risk_head`] with a deployment configuration of its own.
fn deployed_risk_head_with(
    seed: u64,
    deploy: lflh_learn::planner::deploy::DeployConfig,
    scans: impl IntoIterator<Item = lflh_core::Scan>,
) -> lflh_learn::planner::deploy::LearnedPlanner {
    use lflh_learn::planner::deploy::LearnedPlanner;
    use lflh_planners::LocalPlanner;
    let mut cfg = PlannerTrainConfig {
        seed,
        ..Default::default()
    };
    cfg.dataset.risk_bins = BINS;
    let t = PlannerTrainer::new(cfg, 720, Device::default().autodiff()).unwrap();
    let mut p = LearnedPlanner::new("t", std::sync::Arc::new(t.net.fast()), t.net_spec(), deploy);
    for s in scans {
        p.on_scan(&s);
    }
    p
}

#[test]
fn next_best_takes_the_first_command_of_the_ranking_that_passes_the_check() {
    use lflh_learn::planner::deploy::Fallback;
    use lflh_planners::LocalPlanner;
    let spec_l = LidarSpec::default();
    // A wall 0.40 m ahead of the sensor: every command that drives forward for the check's
    // 0.2 s fails it, turning on the spot and standing still pass.
    let wall: Vec<f32> = (0..720)
        .map(|k| {
            let a = spec_l.beam_angle(k);
            if a.cos() > 0.2 {
                (0.40 / a.cos()) as f32
            } else {
                30.0
            }
        })
        .collect();
    let scan = |stamp: f64| {
        let mut s = lflh_core::Scan::empty(&spec_l);
        s.stamp = stamp;
        s.ranges = wall.clone();
        s
    };
    let mut exercised = 0;
    for seed in 0..6u64 {
        let mk =
            |fallback| deployed_risk_head(seed, fallback, (0..6).map(|k| scan(k as f64 * 0.1)));
        let last = scan(0.5);
        let obs = common::at_rest_at_origin(0.5, &last);
        let mut nb = mk(Fallback::NextBest);
        let ranking = nb.network_candidates(Vec2::new(1.0, 0.0), Twist::ZERO);
        assert_eq!(ranking.len(), BINS[0] * BINS[1]);
        // Brute force over the ranking: the first that passes the check.
        let first_safe = ranking.iter().copied().find(|&c| nb.is_safe(c));
        let cmd = nb.plan(&obs);
        assert_eq!(Some(cmd), first_safe, "seed {seed}");
        let mut sr = mk(Fallback::StopReverse);
        let paper = sr.plan(&obs);
        if !nb.is_safe(ranking[0]) {
            // The paper's recovery stops instead (standing still passes here).
            assert_eq!(paper, Twist::ZERO, "seed {seed}");
            assert!(cmd != ranking[0] && nb.counts.next_best == 1, "seed {seed}");
            exercised += 1;
        } else {
            assert_eq!(paper, ranking[0]);
        }
    }
    assert!(exercised > 0, "no seed's first choice failed the check");
}

#[test]
fn escape_takes_the_command_the_scan_invades_least_when_none_passes() {
    use lflh_learn::planner::deploy::Fallback;
    use lflh_planners::LocalPlanner;
    let spec_l = LidarSpec::default();
    // Something beside and behind on the left (beams 57–135°), 0.35 m from the sensor and
    // closing at 1 m/s: within the check's 0.2 s it reaches the padded footprint's side, so
    // no command passes, backing up included; driving on at speed buys the most room.
    let ranges = |d: f32| -> Vec<f32> {
        (0..720)
            .map(|k| {
                let a = spec_l.beam_angle(k);
                if a > 1.0 && a < 2.36 { d } else { 30.0 }
            })
            .collect()
    };
    let scan = |stamp: f64, d: f32| {
        let mut s = lflh_core::Scan::empty(&spec_l);
        s.stamp = stamp;
        s.ranges = ranges(d);
        s
    };
    let mk = |fallback| {
        let scans = (0..6).map(|k| scan(k as f64 * 0.02, 0.45 - 0.02 * k as f32));
        deployed_risk_head(0, fallback, scans)
    };
    let last = scan(0.1, 0.35);
    let obs = common::at_rest_at_origin(0.1, &last);
    let mut esc = mk(Fallback::Escape);
    let ranking = esc.network_candidates(Vec2::new(1.0, 0.0), Twist::ZERO);
    assert!(ranking.iter().all(|&c| !esc.is_safe(c)), "a command passes");
    let b = lflh_learn::planner::deploy::DeployConfig::default().backup_speed;
    let back = Twist { v: b, omega: 0.0 };
    assert!(!esc.is_safe(Twist::ZERO) && !esc.is_safe(back));
    // Brute force: the largest margin over the ranking, standing still and the three
    // back-ups, the first on a tie.
    let w = 0.5 * 1.57;
    let pool: Vec<Twist> = ranking
        .iter()
        .copied()
        .chain([Twist::ZERO, back, Twist::new(b, w), Twist::new(b, -w)])
        .collect();
    let mut best = pool[0];
    for &c in &pool {
        if esc.margin(c) > esc.margin(best) {
            best = c;
        }
    }
    let cmd = esc.plan(&obs);
    assert_eq!(cmd, best);
    // It drives on, away from what closes in, with more room than the paper's back-up.
    assert!(cmd.v > 0.5, "{cmd:?}");
    let mut sr = mk(Fallback::StopReverse);
    assert_eq!(sr.plan(&obs), back);
    assert!(esc.margin(cmd) > esc.margin(back));
    // Without the back-ups in its pool: the largest margin over the ranking and standing
    // still, never a back-up (with them, a back-up it takes leaves at least as much room).
    let scans = || (0..6).map(|k| scan(k as f64 * 0.02, 0.45 - 0.02 * k as f32));
    let with = |escape_backups| lflh_learn::planner::deploy::DeployConfig {
        escape_backups,
        ..Default::default()
    };
    for seed in 0..6u64 {
        let mut a = deployed_risk_head_with(seed, with(true), scans());
        let mut b = deployed_risk_head_with(seed, with(false), scans());
        let ranking = b.network_candidates(Vec2::new(1.0, 0.0), Twist::ZERO);
        let mut best = ranking[0];
        for &c in ranking.iter().chain(&[Twist::ZERO]) {
            if b.margin(c) > b.margin(best) {
                best = c;
            }
        }
        let (ca, cb) = (a.plan(&obs), b.plan(&obs));
        assert_eq!(cb, best, "seed {seed}");
        assert!(cb.v >= 0.0, "seed {seed}: {cb:?}");
        if ca.v < 0.0 {
            assert!(a.margin(ca) >= b.margin(cb), "seed {seed}");
        }
    }
}

#[test]
fn an_escape_horizon_takes_the_command_that_stays_clear_longest() {
    use lflh_learn::planner::deploy::DeployConfig;
    use lflh_planners::LocalPlanner;
    let spec_l = LidarSpec::default();
    // Closing in on the left and, slower, ahead on the right: no command passes the 0.35 s
    // check, and the commands differ in how long their rollouts stay clear.
    let ranges = |t: f32| -> Vec<f32> {
        (0..720)
            .map(|k| {
                let a = spec_l.beam_angle(k);
                if a > 1.0 && a < 2.36 {
                    0.6 - t
                } else if a > -0.9 && a < -0.2 {
                    1.2 - 0.5 * t
                } else {
                    30.0
                }
            })
            .collect()
    };
    let scan = |stamp: f64| {
        let mut s = lflh_core::Scan::empty(&spec_l);
        s.stamp = stamp;
        s.ranges = ranges(stamp as f32);
        s
    };
    let history = || (0..6).map(|k| scan(k as f64 * 0.02));
    let horizon = DeployConfig {
        escape_horizon: 1.0,
        ..Default::default()
    };
    let mut differs = 0;
    for seed in 0..4u64 {
        let mut esc = deployed_risk_head_with(seed, horizon.clone(), history());
        let plain = deployed_risk_head_with(seed, DeployConfig::default(), history());
        let ranking = esc.network_candidates(Vec2::new(1.0, 0.0), Twist::ZERO);
        assert!(ranking.iter().all(|&c| !esc.is_safe(c)), "a command passes");
        // Brute force: how many of the poses every 0.05 s up to 1 s each command keeps the
        // bare footprint clear at from the first, by the end-only check of a rollout that
        // long without padding; the most first, then the largest margin of the 0.35 s
        // check, the first on a tie.
        let at: Vec<_> = (1..=20)
            .map(|j| {
                let cfg = DeployConfig {
                    rollout_time: 0.05 * j as f64,
                    padding: 0.0,
                    ..Default::default()
                };
                deployed_risk_head_with(seed, cfg, history())
            })
            .collect();
        let clear = |c: Twist| at.iter().take_while(|p| p.is_safe(c)).count();
        let (b, w) = (horizon.backup_speed, 0.5 * 1.57);
        let pool: Vec<Twist> = ranking
            .iter()
            .copied()
            .chain([
                Twist::ZERO,
                Twist::new(b, 0.0),
                Twist::new(b, w),
                Twist::new(b, -w),
            ])
            .collect();
        let mut best = pool[0];
        for &c in &pool {
            let (a, b) = ((clear(c), esc.margin(c)), (clear(best), esc.margin(best)));
            if a.0 > b.0 || (a.0 == b.0 && a.1 > b.1) {
                best = c;
            }
        }
        let last = scan(0.1);
        let obs = common::at_rest_at_origin(0.1, &last);
        let cmd = esc.plan(&obs);
        assert_eq!(cmd, best, "seed {seed}");
        assert!(clear(cmd) > 0, "seed {seed}: {cmd:?}");
        // The plain escape's largest margin, for comparison.
        let mut plain = plain;
        let p = plain.plan(&obs);
        if p != cmd {
            assert!(clear(cmd) > clear(p), "seed {seed}: {cmd:?} vs {p:?}");
            differs += 1;
        }
    }
    assert!(differs > 0, "the horizon never changed the escape");
}

#[test]
fn look_ahead_levels_label_the_time_of_the_first_collision() {
    // A still disc of radius 0.2 m centred 1 m ahead, the robot's disc 0.3 m: driving
    // straight at v, the discs touch when v·t = 0.5 m (first checked step after it).
    let obstacles = [Obstacle {
        p0: [1.0, 0.0],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.2),
    }];
    let straight = (BINS[1] - 1) / 2;
    assert!(bin_centre(BIN_OMEGA, BINS[1], straight).abs() < 1e-6);
    let levels = risk_labels_levels(&obstacles, &[], BINS, 1.5, 0.3, 3, 0.0);
    let k = BINS[0] * BINS[1];
    assert_eq!(levels.len(), 3 * k);
    // The last level is the one-level label.
    assert_eq!(
        &levels[2 * k..],
        &risk_labels(&obstacles, &[], BINS, 1.5, 0.3)[..]
    );
    for i in 0..BINS[0] {
        let v = bin_centre(BIN_V, BINS[0], i) as f64;
        let contact = if v > 0.0 { 0.5 / v } else { f64::INFINITY };
        for h in 1..=3 {
            let within = 0.5 * h as f64;
            let want = contact + RISK_DT / 2.0 < within;
            let got = levels[(h - 1) * k + i * BINS[1] + straight] == 1.0;
            assert_eq!(got, want, "v {v}, level {h} (within {within} s)");
        }
    }
    // Cumulative: a collision within a shorter look-ahead is one within every longer one.
    for c in 0..k {
        assert!(levels[c] <= levels[k + c] && levels[k + c] <= levels[2 * k + c]);
    }
}

#[test]
fn the_ranking_costs_the_mean_risk_over_the_levels() {
    let spec = RiskSpec {
        bins: BINS,
        horizon: 1.5,
        levels: 3,
    };
    let k = BINS[0] * BINS[1];
    let mut rng = rng_for(7, &[31]);
    let logits: Vec<f32> = (0..3 * k).map(|_| rng.random_range(-4.0..4.0)).collect();
    let goal = Vec2::new(0.8, 0.6);
    let ranking = risk_ranking(&spec, &logits, goal, 5.0);
    assert_eq!(ranking.len(), k);
    // Brute force: every command's cost from its three logits.
    let sigma = |x: f32| 1.0 / (1.0 + (-(x as f64)).exp());
    for (cost, c) in &ranking {
        let i = (0..BINS[0])
            .find(|&i| (bin_centre(BIN_V, BINS[0], i) as f64 - c.v).abs() < 1e-9)
            .unwrap();
        let j = (0..BINS[1])
            .find(|&j| (bin_centre(BIN_OMEGA, BINS[1], j) as f64 - c.omega).abs() < 1e-9)
            .unwrap();
        let p = (0..3)
            .map(|h| sigma(logits[h * k + i * BINS[1] + j]))
            .sum::<f64>()
            / 3.0;
        let end = lflh_learn::planner::data::arc_position(c.v, c.omega, 1.5);
        assert!((cost - (5.0 * p - end.dot(goal))).abs() < 1e-9);
    }
    assert!(ranking.windows(2).all(|w| w[0].0 <= w[1].0));
    assert_eq!(risk_command(&spec, &logits, goal, 5.0), ranking[0].1);
}

#[test]
fn the_risk_oracle_labels_the_world_in_the_robots_frame() {
    use lflh_core::field::{ObstacleField, ScriptedDisc};
    use lflh_core::geom::Aabb;
    use lflh_core::motion::Motion;
    use lflh_learn::planner::oracle::{RiskOracleConfig, RiskOracleFactory};
    use lflh_planners::expert::Oracle;
    use lflh_planners::{Observation, Odometry, PlannerFactory};
    // One disc crossing in front of a robot that stands rotated and away from the origin,
    // and a wall box: the oracle's choice must be the ranking of the labels of the same
    // scene written in the robot's frame by hand.
    let (px, py, yaw) = (1.0, 2.0, 0.7);
    let disc = ScriptedDisc {
        radius: 0.3,
        motion: Motion::ConstantVelocity {
            p0: Vec2::new(2.2, 2.1),
            v: Vec2::new(-0.4, 0.9),
        },
    };
    let wall = Aabb::new(Vec2::new(1.6, 3.4), Vec2::new(3.0, 3.6));
    let cfg = RiskOracleConfig {
        levels: 3,
        radius: 0.37,
        ..Default::default()
    };
    let field = ObstacleField::new(vec![disc], None);
    let oracle = Oracle::new(field, vec![wall], vec![], 0.05);
    let factory = RiskOracleFactory::new(cfg.clone()).unwrap();
    let mut planner = factory.make_privileged(oracle);
    let scan = lflh_core::Scan::empty(&LidarSpec::default());
    let goal_world = Vec2::new(6.0, 2.0);
    let path = [Vec2::new(px, py), goal_world];
    let pose = Pose2::new(px, py, yaw);
    let obs = Observation {
        time: 0.0,
        scan: &scan,
        odom: Odometry {
            pose,
            twist: Twist::ZERO,
        },
        global_path: &path,
        goal: goal_world,
    };
    let chosen = planner.plan(&obs);
    // By hand: rotate world offsets by −yaw.
    let (c, s) = (yaw.cos(), yaw.sin());
    let body =
        |x: f64, y: f64| Vec2::new(c * (x - px) + s * (y - py), -s * (x - px) + c * (y - py));
    let bv = |x: f64, y: f64| Vec2::new(c * x + s * y, -s * x + c * y);
    let p0 = body(2.2, 2.1);
    let v = bv(-0.4, 0.9);
    let obstacles = [Obstacle {
        p0: [p0.x, p0.y],
        v: [v.x, v.y],
        shape: Shape::Circle(0.3),
    }];
    let corners = [(1.6, 3.4), (3.0, 3.4), (3.0, 3.6), (1.6, 3.6)];
    let walls: Vec<Segment> = (0..4)
        .map(|k| {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            Segment::new(body(a.0, a.1), body(b.0, b.1))
        })
        .collect();
    let labels = risk_labels_levels(
        &obstacles,
        &walls,
        cfg.bins,
        cfg.horizon,
        cfg.radius,
        3,
        cfg.spread,
    );
    assert!(labels.contains(&1.0) && labels.contains(&0.0));
    let logits: Vec<f32> = labels
        .iter()
        .map(|&l| if l > 0.5 { 30.0 } else { -30.0 })
        .collect();
    // The local goal 2.5 m along the straight path, in the robot's frame.
    let g = body(px + 2.5, py).normalized().unwrap();
    let spec = RiskSpec {
        bins: cfg.bins,
        horizon: cfg.horizon,
        levels: 3,
    };
    let want = risk_ranking(&spec, &logits, g, cfg.risk_weight)[0].1;
    assert_eq!(chosen, want);
    // Without the oracle it cannot see, and stands still.
    assert_eq!(factory.make().plan(&obs), Twist::ZERO);
    // Settings are checked.
    let bad = RiskOracleConfig {
        levels: 0,
        ..Default::default()
    };
    assert!(
        RiskOracleFactory::new(bad)
            .err()
            .unwrap()
            .to_string()
            .contains("levels")
    );
}

#[test]
fn mirror_average_is_the_mean_of_a_scene_and_its_mirror_image() {
    use lflh_learn::planner::deploy::DeployConfig;
    let spec_l = LidarSpec::default();
    let mut rng = rng_for(3, &[]);
    // Six scans of an asymmetric scene, 0.1 s apart, and the same scene in a mirror.
    let scenes: Vec<Vec<f32>> = (0..6)
        .map(|_| (0..720).map(|_| rng.random_range(0.3..6.0f32)).collect())
        .collect();
    let (spec_l, scenes) = (&spec_l, &scenes);
    let scans = |mirror: bool| {
        scenes.iter().enumerate().map(move |(k, r)| {
            let mut s = lflh_core::Scan::empty(spec_l);
            s.stamp = k as f64 * 0.1;
            s.ranges = if mirror {
                r.iter().rev().copied().collect()
            } else {
                r.clone()
            };
            s
        })
    };
    let (goal, goal_m) = (Vec2::new(0.8, 0.6), Vec2::new(0.8, -0.6));
    let outputs = |mirror_average: bool, mirror: bool| {
        let deploy = DeployConfig {
            mirror_average,
            ..Default::default()
        };
        deployed_risk_head_with(0, deploy, scans(mirror))
            .network_outputs(if mirror { goal_m } else { goal }, Twist::ZERO)
            .unwrap()
    };
    let (plain, plain_m) = (outputs(false, false), outputs(false, true));
    let (avg, avg_m) = (outputs(true, false), outputs(true, true));
    let sig = |x: f32| 1.0 / (1.0 + (-x as f64).exp());
    let nw = BINS[1];
    let mirror_of = |k: usize| (k / nw) * nw + (nw - 1 - k % nw);
    let mut asymmetry = 0f64;
    for k in 0..BINS[0] * nw {
        // The mean of the two probabilities, written out here.
        let want = (sig(plain[k]) + sig(plain_m[mirror_of(k)])) / 2.0;
        assert!(
            (sig(avg[k]) - want).abs() < 1e-6,
            "command {k}: {} vs {want}",
            sig(avg[k])
        );
        // The averaged head sees the mirror image as the mirror image.
        assert!(
            (sig(avg[k]) - sig(avg_m[mirror_of(k)])).abs() < 1e-6,
            "command {k}"
        );
        asymmetry = asymmetry.max((sig(plain[k]) - sig(plain_m[mirror_of(k)])).abs());
    }
    // The plain network is not symmetric, so the checks above can tell.
    assert!(asymmetry > 1e-4, "{asymmetry}");
}
