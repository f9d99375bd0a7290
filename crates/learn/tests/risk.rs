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
use lflh_learn::planner::data::{DatasetConfig, PlannerDataset, PointSource, RISK_DT, risk_labels};
use lflh_learn::planner::deploy::{RiskSpec, risk_command};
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

#[test]
fn risk_labels_match_a_fine_rollout_of_the_robot() {
    let robot = RobotConfig::default();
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
                let cmd = Twist::new(
                    bin_centre(BIN_V, BINS[0], i) as f64,
                    bin_centre(BIN_OMEGA, BINS[1], j) as f64,
                );
                // Truth: the simulator's robot already at the command, stepped at 1 ms, its
                // centre compared with every obstacle at the labels' instants.
                let mut s = RobotState {
                    pose: Pose2::default(),
                    twist: cmd,
                };
                let per = (RISK_DT / 0.001).round() as usize;
                let steps = (horizon / 0.001).round() as usize;
                let mut hit = false;
                let mut wall_hit = false;
                let mut borderline = false;
                for k in 1..=steps {
                    s.step(&robot, cmd, 0.001);
                    if k % per != 0 {
                        continue;
                    }
                    let t = k as f64 * 0.001;
                    for o in &obstacles {
                        let Shape::Circle(r) = o.shape else {
                            unreachable!()
                        };
                        let c = Vec2::new(o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t);
                        let d = s.pose.position().dist(c) - r - radius;
                        hit |= d < 0.0;
                        borderline |= d.abs() < 1e-6;
                    }
                    for w in &walls {
                        let d = point_segment_distance(s.pose.position(), w.a, w.b) - radius;
                        wall_hit |= d < 0.0;
                        borderline |= d.abs() < 1e-6;
                    }
                }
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
    let truth = risk_labels(&obstacles, &[], BINS, cfg.risk_horizon, cfg.risk_radius);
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
    let mirror_truth = risk_labels(&reflected, &[], BINS, cfg.risk_horizon, cfg.risk_radius);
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
    assert!(clash.validate().unwrap_err().contains("risk_bins"));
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
        assert!(e.contains(key), "{e}");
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
        let truth = risk_labels(&got, &[], BINS, base.risk_horizon, base.risk_radius);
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
