//! The risk head's pieces against independent truths: its labels against a fine rollout of
//! the simulator's robot, their mirror image against the labels of the mirrored obstacles,
//! the deployed choice against obvious scenes, and a short training run.

mod common;

use common::recording;
use lflh_core::rng::rng_for;
use lflh_core::robot::{RobotConfig, RobotState};
use lflh_core::{LidarSpec, Pose2, Twist, Vec2};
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

#[test]
fn risk_labels_match_a_fine_rollout_of_the_robot() {
    let robot = RobotConfig::default();
    let (horizon, radius) = (1.5, 0.3);
    let (mut ones, mut total) = (0, 0);
    for seed in 0..40 {
        let obstacles = random_obstacles(seed, 3);
        let labels = risk_labels(&obstacles, BINS, horizon, radius);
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
                }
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
    // The scenes call for both answers.
    assert!(
        ones > total / 20 && ones < total * 19 / 20,
        "{ones} of {total}"
    );

    // An obvious one: a still disc 2 m ahead is hit going straight at 1 m/s within 1.5 s,
    // not by standing still.
    let ahead = [Obstacle {
        p0: [2.0, 0.0],
        v: [0.0, 0.0],
        shape: Shape::Circle(0.4),
    }];
    let l = risk_labels(&ahead, BINS, 1.5, 0.3);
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
    let truth = risk_labels(&obstacles, BINS, cfg.risk_horizon, cfg.risk_radius);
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
    let mirror_truth = risk_labels(&reflected, BINS, cfg.risk_horizon, cfg.risk_radius);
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
    let mut t = PlannerTrainer::new(cfg.clone(), 720, device);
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
    ] {
        let e = bad.validate().unwrap_err();
        assert!(e.contains(key), "{e}");
    }
}
