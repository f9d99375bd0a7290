//! The learned planner's pieces against independent truths: rendered scans against the
//! geometry of a disc, the goal against the recorded path, the plain-Rust network against
//! burn's, checkpoints, and the safety check against obvious scenes.

mod common;

use common::recording;
use lflh_core::{LidarSpec, Scan, Twist, Vec2};
use lflh_learn::Device;
use lflh_learn::decoder::{Obstacle, Shape};
use lflh_learn::halluc::sample::ObstacleSet;
use lflh_learn::planner::data::{
    DatasetConfig, GoalMode, PlannerDataset, Point, PointSource, Source, goal_at,
};
use lflh_learn::planner::deploy::{DeployConfig, Fallback, LearnedPlanner, NetSpec};
use lflh_learn::planner::net::{Arch, Encoder, Method, PlannerNet, scans_tensor};
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer};
use lflh_planners::{CommandSource, LocalPlanner};
use std::sync::Arc;

fn sets_at(windows: &[usize]) -> Vec<ObstacleSet> {
    windows
        .iter()
        .map(|&w| ObstacleSet {
            window: w,
            sample: 0,
            obstacles: vec![Obstacle {
                p0: [2.0, 0.3],
                v: [0.0, -0.5],
                shape: Shape::Circle(0.5),
            }],
            goal: None,
            label: None,
        })
        .collect()
}

#[test]
fn rendered_scans_match_the_disc_geometry() {
    let rec = recording(30.0);
    let cfg = DatasetConfig {
        noise_std: 0.0,
        // The set's own obstacles, not random ones.
        random_scenes: 0.0,
        ..DatasetConfig::default()
    };
    let spec = LidarSpec::default();
    let (data, skipped) = PlannerDataset::new(
        rec.clone(),
        sets_at(&[200, 400, 5]),
        cfg.clone(),
        spec.clone(),
    )
    .unwrap();
    assert_eq!(skipped, 1, "window 5 has no 0.4 s of history");
    let i = data
        .items()
        .iter()
        .position(|it| it.source == Source::Hallucinated(0))
        .unwrap();
    let Point {
        scans, goal, cmd, ..
    } = data.render_one(i, 0, false);
    assert_eq!(scans.len(), 5 * 720);
    let s = rec.samples();
    for h in 0..5 {
        // Independent truth: the range along each beam to the disc, by solving the
        // ray-circle quadratic in the frame of the window's t = 0.
        let k = 200 - (4 - h) * 5;
        let tau = s[k].t - s[200].t;
        let c = Vec2::new(2.0, 0.3 - 0.5 * tau);
        let pose = s[200].pose.relative(&s[k].pose);
        let sensor = spec.sensor_pose(&pose);
        let mut hits = 0;
        for b in 0..720 {
            let a = sensor.yaw + spec.beam_angle(b);
            let d = Vec2::new(a.cos(), a.sin());
            let o = sensor.position() - c;
            let bq = o.x * d.x + o.y * d.y;
            let disc = bq * bq - (o.norm_sq() - 0.25);
            let truth = if disc >= 0.0 && -bq - disc.sqrt() > 0.0 {
                hits += 1;
                (-bq - disc.sqrt()).min(5.0)
            } else {
                5.0
            };
            let got = scans[h * 720 + b] as f64;
            assert!(
                (got - truth).abs() < 1e-4,
                "scan {h} beam {b}: {got} vs {truth}"
            );
        }
        assert!(hits > 10);
    }
    // The default goal: 2.5 m along the recorded trajectory.
    let g = goal_at(&rec, 200, 2.5);
    assert_eq!(goal, [g.x as f32, g.y as f32]);
    // The chord goal: 2.5 m ahead of the robot's projection on the line from sample 192 to
    // sample 312, in the robot frame; computed here by hand.
    let chord = DatasetConfig {
        goal_mode: GoalMode::Chord,
        ..cfg.clone()
    };
    let (cdata, _) =
        PlannerDataset::new(rec.clone(), sets_at(&[200]), chord, spec.clone()).unwrap();
    let cgoal = cdata.render_one(0, 0, false).goal;
    let s = rec.samples();
    let (a, b, pose) = (s[192].pose, s[312].pose, s[200].pose);
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let n = dx.hypot(dy);
    let (ux, uy) = (dx / n, dy / n);
    let along = (pose.x - a.x) * ux + (pose.y - a.y) * uy + 2.5;
    let (tx, ty) = (a.x + ux * along - pose.x, a.y + uy * along - pose.y);
    let (c, sn) = (pose.yaw.cos(), pose.yaw.sin());
    let (gx, gy) = (c * tx + sn * ty, -sn * tx + c * ty);
    let m = gx.hypot(gy);
    assert!(
        (cgoal[0] as f64 - gx / m).abs() < 1e-5 && (cgoal[1] as f64 - gy / m).abs() < 1e-5,
        "{cgoal:?} vs ({}, {})",
        gx / m,
        gy / m
    );
    assert!((g.norm() - 1.0).abs() < 1e-9);
    assert_eq!(cmd, [s[200].cmd.v as f32, s[200].cmd.omega as f32]);

    assert_eq!(
        data.render_one(i, 0, false).velocity,
        [s[200].vel.v as f32, s[200].vel.omega as f32],
        "the measured velocity at the window's t = 0"
    );

    // Augmented renders: noise, extras and mirrors, reproducible per (seed, epoch, item).
    let a = data.render_one(i, 3, true);
    assert_eq!(a, data.render_one(i, 3, true));
    assert_ne!(a, data.render_one(i, 4, true));
    assert!(a.scans.iter().all(|r| *r >= 0.0 && r.is_finite()));
}

#[test]
fn the_goal_points_along_the_recorded_path() {
    let rec = recording(30.0);
    let s = rec.samples();
    for i in [100, 700, 1200] {
        let g = goal_at(&rec, i, 2.5);
        // Brute force: the first later sample 2.5 m of path away.
        let mut acc = 0.0;
        let mut k = i;
        while acc < 2.5 {
            k += 1;
            acc += (s[k].pose.position() - s[k - 1].pose.position()).norm();
        }
        let want = s[i].pose.inverse_transform_point(s[k].pose.position());
        let want = want * (1.0 / want.norm());
        assert!((g - want).norm() < 1e-9);
    }
}

#[test]
fn the_plain_network_equals_burns() {
    let device = Device::default();
    let plain = Arch::default();
    let pooled = Arch {
        goal_at_input: true,
        pool: 8,
        ..Arch::default()
    };
    let binned = Arch {
        bins: [6, 13],
        ..pooled
    };
    let patches = Arch {
        encoder: Encoder::Patches,
        pool: 8,
        ..Arch::default()
    };
    // The velocity beside the goal (4 non-scan inputs) in every network kind.
    let vel = |a: Arch| Arch { context: 4, ..a };
    for (method, arch) in [
        (Method::DynaLflh, vel(pooled)),
        (Method::DynaLflh, vel(plain)),
        (Method::Lflh, vel(plain)),
        (Method::DynaLflh, vel(patches)),
        (Method::DynaLflh, patches),
        (
            Method::Bc,
            Arch {
                bins: [4, 7],
                ..patches
            },
        ),
        (
            Method::Lflh,
            Arch {
                history: 1,
                ..patches
            },
        ),
        (Method::DynaLflh, binned),
        (
            Method::Lflh,
            Arch {
                bins: [3, 5],
                ..plain
            },
        ),
        (Method::DynaLflh, plain),
        (Method::Lflh, plain),
        (Method::DynaLflh, pooled),
        (Method::DynaLflh, Arch { pool: 1, ..pooled }),
        (Method::Lflh, Arch { pool: 4, ..plain }),
    ] {
        let net = PlannerNet::seeded_with(method, 720, arch, 1, &device);
        let fast = net.fast();
        let mut rng = lflh_core::rng::rng_for(3, &[]);
        use rand::RngExt;
        let l = if method == Method::Lflh { 1 } else { 5 };
        let scans: Vec<f32> = (0..2 * l * 720)
            .map(|_| rng.random_range(0.0..5.0f32))
            .collect();
        let c = arch.context;
        let goal: Vec<f32> = [0.6f32, -0.8, 0.7, 0.3, -1.0, 0.0, 0.2, -1.1]
            .chunks(4)
            .flat_map(|r| r[..c].to_vec())
            .collect();
        let x = scans_tensor(&scans, 2, l, 720, 5.0, &device);
        let g = burn::tensor::Tensor::<2>::from_data(
            burn::tensor::TensorData::new(goal.clone(), [2, c]),
            &device,
        );
        let y: Vec<f32> = net.forward(x, g).to_data().try_to_vec().unwrap();
        // burn gives the categorical head's logits; decode them here.
        let k = lflh_learn::planner::net::head_outputs(arch.bins);
        assert_eq!(y.len(), 2 * k);
        let y: Vec<f32> = y
            .chunks_exact(k)
            .flat_map(|r| {
                if k == 2 {
                    [r[0], r[1]]
                } else {
                    lflh_learn::planner::net::decode_bins(arch.bins, r)
                }
            })
            .collect();
        for b in 0..2 {
            let scaled: Vec<Vec<f32>> = (0..l)
                .map(|t| {
                    scans[(b * l + t) * 720..(b * l + t + 1) * 720]
                        .iter()
                        .map(|r| r / 5.0)
                        .collect()
                })
                .collect();
            let refs: Vec<&[f32]> = scaled.iter().map(|v| v.as_slice()).collect();
            let gb = &goal[c * b..c * (b + 1)];
            assert_eq!(fast.context(), c);
            let f = fast.forward(&refs, gb);
            if method == Method::DynaLflh && arch.encoder == Encoder::Method {
                // The deployed path: input projections cached per scan.
                let proj: Vec<Vec<f32>> = refs.iter().map(|r| fast.project(r).unwrap()).collect();
                let pr: Vec<&[f32]> = proj.iter().map(|v| v.as_slice()).collect();
                let fp = fast.forward_projected(&pr, gb);
                assert!((fp[0] - f[0]).abs() < 1e-6 && (fp[1] - f[1]).abs() < 1e-6);
            }
            for k in 0..2 {
                assert!(
                    (f[k] - y[2 * b + k]).abs() < 1e-4,
                    "{method:?} {arch:?}: {f:?} vs {:?}",
                    &y[2 * b..2 * b + 2]
                );
            }
        }
    }
}

#[test]
fn training_lowers_the_validation_loss_and_resumes_exactly() {
    let rec = recording(120.0);
    let windows: Vec<usize> = (40..rec.len() - 130).step_by(7).collect();
    let mut sets = sets_at(&windows);
    // Vary the obstacle so that the data is not one scene.
    for (k, s) in sets.iter_mut().enumerate() {
        s.obstacles[0].p0[1] = if k % 2 == 0 { 0.9 } else { -0.9 };
    }
    // The default (risk head, patch encoder) and the paper's (v, ω) regression on the RNN.
    let default = PlannerTrainConfig {
        epochs: 3,
        batch_size: 64,
        ..Default::default()
    };
    let mut paper = default.clone();
    paper.dataset.risk_bins = [0, 0];
    paper.encoder = Encoder::Method;
    for (name, cfg, gain) in [("default", default, 0.9), ("paper", paper, 0.5)] {
        let (data, _) = PlannerDataset::new(
            rec.clone(),
            sets.clone(),
            cfg.dataset.clone(),
            LidarSpec::default(),
        )
        .unwrap();
        let (train, val) = data.split();
        assert!(!val.is_empty() && train.len() > 5 * val.len());
        let device = Device::default().autodiff();
        let mut t = PlannerTrainer::new(cfg.clone(), 720, device.clone()).unwrap();
        let before = t.validation(&data, &val);
        t.epoch(&data, &train, &val, &mut |_, _| {});
        let dir = tempfile::tempdir().unwrap();
        t.save(&dir.path().join("ck")).unwrap();
        // A second run from the same seed and data writes the same bytes in every file
        // (weights, optimiser state, safetensors copy, state).
        let mut twin = PlannerTrainer::new(cfg.clone(), 720, device.clone()).unwrap();
        twin.epoch(&data, &train, &val, &mut |_, _| {});
        twin.save(&dir.path().join("twin")).unwrap();
        common::assert_same_files(&dir.path().join("ck"), &dir.path().join("twin"), name);
        let mut r = PlannerTrainer::load(&dir.path().join("ck"), device).unwrap();
        assert_eq!(r.cfg, cfg, "{name}");
        let a = t.epoch(&data, &train, &val, &mut |_, _| {});
        let b = r.epoch(&data, &train, &val, &mut |_, _| {});
        assert_eq!(a, b, "{name}: a resumed run continues exactly");
        assert!(
            a.validation < gain * before,
            "{name}: validation loss {before} → {}",
            a.validation
        );
    }
}

#[test]
fn checkpoints_from_before_the_new_settings_load_as_the_paper_network() {
    // A checkpoint of the paper's network, saved, then its config stripped of the keys that
    // did not exist when such checkpoints were written.
    let cfg = PlannerTrainConfig {
        goal_at_input: false,
        pool: 1,
        ..Default::default()
    };
    let t = PlannerTrainer::new(cfg, 720, Device::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck");
    t.save(&ck).unwrap();
    let sp = ck.join("state.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sp).unwrap()).unwrap();
    let c = v["config"].as_object_mut().unwrap();
    for k in [
        "goal_at_input",
        "pool",
        "loss_weights",
        "select_on",
        "select_trials",
    ] {
        assert!(c.remove(k).is_some(), "{k} is saved");
    }
    c["dataset"].as_object_mut().unwrap().remove("goal_mode");
    std::fs::write(&sp, serde_json::to_vec(&v).unwrap()).unwrap();
    let back = PlannerTrainer::load(&ck, Device::default()).unwrap();
    assert_eq!(back.cfg.pool, 1);
    assert!(!back.cfg.goal_at_input);
    assert_eq!(back.net.fast(), t.net.fast());
}

fn scan_with(ranges: Vec<f32>, stamp: f64) -> Scan {
    let spec = LidarSpec::default();
    let mut s = Scan::empty(&spec);
    s.stamp = stamp;
    s.ranges = ranges;
    s
}

/// The default padded footprint's outline (±0.31 × ±0.265 m, ten points per side from each
/// corner), as the deployed check places it.
fn padded_outline() -> Vec<(f64, f64)> {
    let (hx, hy) = (0.31, 0.265);
    let mut outline = vec![];
    for k in 0..10 {
        let f = k as f64 / 10.0;
        outline.extend([
            (-hx + 2.0 * hx * f, -hy),
            (hx, -hy + 2.0 * hy * f),
            (hx - 2.0 * hx * f, hy),
            (-hx, hy - 2.0 * hy * f),
        ]);
    }
    outline
}

/// Where the unicycle arc of (v, ω) from the origin ends after `t` seconds, in closed form:
/// (x, y, yaw).
fn arc_end(v: f64, omega: f64, t: f64) -> (f64, f64, f64) {
    if omega == 0.0 {
        (v * t, 0.0, 0.0)
    } else {
        let r = v / omega;
        (
            r * (omega * t).sin(),
            r * (1.0 - (omega * t).cos()),
            omega * t,
        )
    }
}

/// A deployed planner on a seeded Dyna-LfLH network (no risk head), default settings.
fn plain_planner() -> LearnedPlanner {
    planner_with(DeployConfig::default())
}

/// [`plain_planner`] with deployment settings `cfg`.
fn planner_with(cfg: DeployConfig) -> LearnedPlanner {
    let net = PlannerNet::seeded(Method::DynaLflh, 720, 2, &Device::default()).fast();
    let spec = NetSpec {
        history: 5,
        scan_rate_hz: 10.0,
        clip: 5.0,
        beams: 720,
        velocity_input: false,
        risk: None,
    };
    LearnedPlanner::new("t", Arc::new(net), spec, cfg)
}

#[test]
fn the_safety_check_sees_walls_and_approaching_obstacles() {
    let mk = plain_planner;
    // Open space: everything is safe.
    let mut p = mk();
    p.on_scan(&scan_with(vec![30.0; 720], 0.0));
    p.on_scan(&scan_with(vec![30.0; 720], 0.02));
    assert!(p.is_safe(Twist { v: 1.0, omega: 0.0 }));
    // A wall 0.45 m ahead of the sensor: driving at 1 m/s for the rollout's 0.35 s puts the
    // padded front (0.31 m ahead of the centre) into it; standing still does not.
    let spec_l = LidarSpec::default();
    let wall: Vec<f32> = (0..720)
        .map(|k| {
            let a = spec_l.beam_angle(k);
            if a.cos() > 0.2 {
                (0.45 / a.cos()) as f32
            } else {
                30.0
            }
        })
        .collect();
    let mut p = mk();
    p.on_scan(&scan_with(wall.clone(), 0.0));
    p.on_scan(&scan_with(wall.clone(), 0.02));
    assert!(!p.is_safe(Twist { v: 1.0, omega: 0.0 }));
    assert!(p.is_safe(Twist::ZERO));
    // Backing away is safe.
    assert!(p.is_safe(Twist {
        v: -0.2,
        omega: 0.0
    }));
    // The same wall approaching at 2 m/s (0.04 m per 0.02 s scan): standing still is unsafe
    // too, since in the rollout's 0.35 s it will have come 0.7 m closer.
    let mut p = mk();
    let near: Vec<f32> = wall
        .iter()
        .map(|r| if *r < 29.0 { r + 0.04 } else { *r })
        .collect();
    p.on_scan(&scan_with(near, 0.0));
    p.on_scan(&scan_with(wall, 0.02));
    assert!(!p.is_safe(Twist::ZERO));
    // In plan(): the wall coming at 2 m/s reaches the footprint within the rollout whatever
    // the robot does (it cannot back away at 2 m/s), so the network's command and standing
    // still are both unsafe, and the planner backs up (the paper's recovery: a regression
    // network has no grid to escape by).
    let scan = scan_with(vec![30.0; 720], 0.04);
    let obs = common::at_rest_at_origin(0.0, &scan);
    let cmd = p.plan(&obs);
    let raw = p.network_command(Vec2::new(1.0, 0.0), Twist::ZERO);
    assert!(
        !p.is_safe(raw),
        "the network's command {raw:?} is unsafe here"
    );
    assert_ne!(raw, cmd);
    assert_eq!(
        cmd,
        Twist {
            v: DeployConfig::default().backup_speed,
            omega: 0.0
        }
    );
    assert_eq!(p.command_source(), Some(CommandSource::BackUp));
}

#[test]
fn the_margin_is_the_room_the_scan_leaves_the_footprint() {
    let mut p = plain_planner();
    // Every beam reads 0.8 m and nothing moves: the margin of a command is 0.8 m less the
    // distance from the sensor (0.055 m ahead of the centre) of the farthest of the padded
    // footprint's outline points (±0.31 × ±0.265 m, ten per side from each corner) that lie
    // in the scan's field of view, where the rollout's arc ends (in closed form; the
    // rollout is the default's 0.35 s, 35 steps of 0.01 s).
    p.on_scan(&scan_with(vec![0.8; 720], 0.0));
    p.on_scan(&scan_with(vec![0.8; 720], 0.02));
    let lidar = LidarSpec::default();
    // Beam k covers [angle_min + k·inc, angle_min + (k + 1)·inc).
    let (lo, hi) = (
        lidar.angle_min,
        lidar.angle_min + 720.0 * lidar.angle_increment(),
    );
    let outline = padded_outline();
    for (v, omega) in [
        (0.0f64, 0.0f64),
        (0.5, 0.0),
        (-0.2, 0.0),
        (1.0, 1.2),
        (0.3, -1.5),
    ] {
        let t = DeployConfig::default().rollout_time;
        let (x, y, yaw) = arc_end(v, omega, t);
        let far = outline
            .iter()
            .map(|&(cx, cy)| {
                let wx = x + cx * yaw.cos() - cy * yaw.sin() - 0.055;
                let wy = y + cx * yaw.sin() + cy * yaw.cos();
                (wy.atan2(wx), wx.hypot(wy))
            })
            .filter(|&(a, _)| a >= lo && a < hi)
            .fold(0.0, |m: f64, (_, d)| m.max(d));
        let m = p.margin(Twist { v, omega }) as f64;
        assert!(
            (m - (0.8 - far)).abs() < 1e-5,
            "({v}, {omega}): {m} vs {}",
            0.8 - far
        );
        assert_eq!(p.is_safe(Twist { v, omega }), m >= 0.0);
    }
    // Before any scan there is nothing to check against.
    p.reset();
    assert_eq!(p.margin(Twist::ZERO), f32::INFINITY);
    // Something on the right, behind the sensor, closing in at 2 m/s: no command passes, and
    // a network without a risk head recovers as the paper does (back up straight) under the
    // default fallback too.
    assert_eq!(DeployConfig::default().fallback, Fallback::Escape);
    let side = |d: f32| -> Vec<f32> {
        (0..720)
            .map(|k| {
                let a = lidar.beam_angle(k);
                if a > -2.36 && a < -1.6 { d } else { 30.0 }
            })
            .collect()
    };
    p.on_scan(&scan_with(side(0.40), 0.0));
    p.on_scan(&scan_with(side(0.36), 0.02));
    let raw = p.network_command(Vec2::new(1.0, 0.0), Twist::ZERO);
    // Turning while backing would leave more room here than backing straight.
    assert!(p.margin(Twist::new(-0.2, -0.785)) > p.margin(Twist::new(-0.2, 0.0)));
    assert!(!p.is_safe(raw) && !p.is_safe(Twist::ZERO));
    let scan = scan_with(side(0.36), 0.02);
    let obs = common::at_rest_at_origin(0.02, &scan);
    assert_eq!(
        p.plan(&obs),
        Twist {
            v: DeployConfig::default().backup_speed,
            omega: 0.0
        }
    );
}

#[test]
fn the_sweep_check_takes_the_smallest_margin_along_the_rollout() {
    // Brute force: for each pose checked (every 0.05 s of the 0.35 s rollout, and its end),
    // the arc in closed form, every outline point's beam, its range extrapolated to the
    // pose's time (bounded at 2 m/s) and the smallest difference; against the planner's.
    let cfg = DeployConfig {
        sweep_every: 0.05,
        ..DeployConfig::default()
    };
    let mut p = planner_with(cfg.clone());
    let lidar = LidarSpec::default();
    // A still post 0.35 m away on the left (beams between 25° and 35°), something on the
    // right closing faster than the bound, open elsewhere.
    let ranges = |t: f32| -> Vec<f32> {
        (0..720)
            .map(|k| {
                let a = lidar.beam_angle(k).to_degrees();
                if (25.0..35.0).contains(&a) {
                    0.35
                } else if (-60.0..-45.0).contains(&a) {
                    1.5 - 5.0 * t
                } else {
                    8.0
                }
            })
            .collect()
    };
    p.on_scan(&scan_with(ranges(0.0), 0.0));
    p.on_scan(&scan_with(ranges(0.02), 0.02));
    let (s0, s1) = (ranges(0.0), ranges(0.02));
    let outline = padded_outline();
    let inc = lidar.angle_increment();
    let margin_at = |v: f64, omega: f64, t: f64| -> f64 {
        let (x, y, yaw) = arc_end(v, omega, t);
        outline
            .iter()
            .filter_map(|&(cx, cy)| {
                let wx = x + cx * yaw.cos() - cy * yaw.sin() - 0.055;
                let wy = y + cx * yaw.sin() + cy * yaw.cos();
                let b = ((wy.atan2(wx) - lidar.angle_min) / inc).floor();
                if !(0.0..720.0).contains(&b) {
                    return None;
                }
                let b = b as usize;
                let change = (s1[b] - s0[b]).clamp(-0.04, 0.04) as f64;
                let pred = (s1[b] as f64 + change * t / 0.02).max(0.0);
                Some(pred - wx.hypot(wy))
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut crossed = 0;
    for (v, omega) in [
        (0.0f64, 0.0f64),
        (1.0, 0.0),
        (1.0, 1.5),
        (0.8, -1.2),
        (0.5, 0.7),
        (-0.2, 0.4),
        (1.0, 3.0),
        // Turning right away from the post: its rear corner passes through the post's beams
        // on the way and is clear of them at the end.
        (0.3, -1.57),
    ] {
        let times = [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35];
        let want = times
            .iter()
            .map(|&t| margin_at(v, omega, t))
            .fold(f64::INFINITY, f64::min);
        let m = p.margin(Twist { v, omega }) as f64;
        assert!((m - want).abs() < 1e-4, "({v}, {omega}): {m} vs {want}");
        // The end-only check (the default) sees the last pose alone.
        let end = margin_at(v, omega, 0.35);
        let mut q = planner_with(DeployConfig::default());
        q.on_scan(&scan_with(ranges(0.0), 0.0));
        q.on_scan(&scan_with(ranges(0.02), 0.02));
        let m_end = q.margin(Twist { v, omega }) as f64;
        assert!(
            (m_end - end).abs() < 1e-4,
            "({v}, {omega}): {m_end} vs {end}"
        );
        if end >= 0.0 && want < 0.0 {
            crossed += 1;
        }
    }
    // At least one arc clears the post at its end and passes through it on the way.
    assert!(crossed >= 1, "no arc tells the two checks apart");
    // The setting is checked.
    let bad = DeployConfig {
        sweep_every: -0.1,
        ..cfg
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("sweep_every")
    );
}

#[test]
fn ego_motion_takes_the_robots_own_motion_out_of_the_extrapolation() {
    use lflh_core::Pose2;
    use lflh_planners::LocalPlanner;
    // A round room (radius 2 m, centre off the robot's) seen from two poses 0.02 s apart as
    // the robot drives at (0.9 m/s, 0.6 rad/s): every range in closed form, the ray from the
    // sensor meeting the circle. Nothing in the room moves, so with ego motion the check's
    // extrapolation must leave the latest scan as it is (up to the re-binning of the older
    // one): every command's margin as against that scan held still; without, the room is
    // predicted to close in ahead.
    let lidar = LidarSpec::default();
    let (c, radius) = (Vec2::new(0.4, 0.3), 2.0f64);
    let render = |pose: Pose2, stamp: f64| -> Scan {
        let mut s = Scan::empty(&lidar);
        s.stamp = stamp;
        let sensor = pose.transform_point(s.mount.position());
        let d = sensor - c;
        s.ranges = (0..720)
            .map(|k| {
                let a = pose.yaw + s.mount.yaw + lidar.beam_angle(k);
                let u = Vec2::new(a.cos(), a.sin());
                let b = d.dot(u);
                (-b + (b * b - (d.dot(d) - radius * radius)).sqrt()) as f32
            })
            .collect();
        s
    };
    let velocity = Twist::new(0.9, 0.6);
    let later = lflh_core::geom::integrate_unicycle(&Pose2::default(), velocity, 0.02);
    let (s0, s1) = (render(Pose2::default(), 0.0), render(later, 0.02));
    let feed = |cfg: DeployConfig, first: &Scan| {
        let mut p = planner_with(cfg);
        p.on_scan(first);
        p.on_scan(&s1);
        let mut obs = common::at_rest_at_origin(0.02, &s1);
        obs.odom.twist = velocity;
        p.plan(&obs);
        p
    };
    let ego = DeployConfig {
        ego_motion: true,
        ..DeployConfig::default()
    };
    let with = feed(ego.clone(), &s0);
    let paper = DeployConfig {
        ego_motion: false,
        ..DeployConfig::default()
    };
    let without = feed(paper, &s0);
    // The truth: the latest scan twice (no change to extrapolate).
    let still = feed(ego, &s1);
    let mut apart = 0;
    for (v, omega) in [(0.0, 0.0), (1.0, 0.0), (0.5, 1.2), (0.8, -1.0), (-0.2, 0.0)] {
        let cmd = Twist::new(v, omega);
        let (m, truth, paper) = (with.margin(cmd), still.margin(cmd), without.margin(cmd));
        assert!((m - truth).abs() < 0.01, "({v}, {omega}): {m} vs {truth}");
        if (paper - truth).abs() > 0.1 {
            apart += 1;
        }
    }
    assert!(apart >= 3, "the paper's extrapolation hardly differs here");
}

#[test]
fn two_hot_targets_decode_to_their_command_and_the_head_keeps_a_mode() {
    use lflh_learn::planner::net::{BIN_OMEGA, BIN_V, bin_centre, decode_bins, two_hot};
    let bins = [6, 13];
    let k = bins[0] * bins[1];
    let mut t = vec![0f32; k];
    let mut rng = lflh_core::rng::rng_for(5, &[]);
    use rand::RngExt;
    for _ in 0..500 {
        let c = [
            rng.random_range(0.0..1.0f32),
            rng.random_range(-1.57..1.57f32),
        ];
        two_hot(bins, c, &mut t);
        assert!((t.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!(t.iter().all(|&w| w >= 0.0));
        assert!(t.iter().filter(|&&w| w > 0.0).count() <= 4);
        // Its mean over the bin centres is the command (brute force over the grid).
        let (mut v, mut w) = (0f32, 0f32);
        for i in 0..bins[0] {
            for j in 0..bins[1] {
                v += t[i * bins[1] + j] * bin_centre(BIN_V, bins[0], i);
                w += t[i * bins[1] + j] * bin_centre(BIN_OMEGA, bins[1], j);
            }
        }
        assert!((v - c[0]).abs() < 1e-5 && (w - c[1]).abs() < 1e-5, "{c:?}");
        // Logits that are the target's log-probabilities decode to the command.
        let logits: Vec<f32> = t.iter().map(|&p| (p + 1e-12).ln()).collect();
        let d = decode_bins(bins, &logits);
        assert!(
            (d[0] - c[0]).abs() < 1e-4 && (d[1] - c[1]).abs() < 1e-4,
            "{c:?} → {d:?}"
        );
    }
    // Outside the ranges, the target sits on the edge bin.
    two_hot(bins, [1.7, -3.0], &mut t);
    assert!((t[(bins[0] - 1) * bins[1]] - 1.0).abs() < 1e-6);
    // Two modes, left (0.45) and right (0.55): the decoded command is the right one, not the
    // mean (straight ahead), which a regression on the squared error would give.
    let mut left = vec![0f32; k];
    let mut right = vec![0f32; k];
    two_hot(bins, [0.6, 1.0], &mut left);
    two_hot(bins, [0.6, -1.0], &mut right);
    let logits: Vec<f32> = left
        .iter()
        .zip(&right)
        .map(|(a, b)| (0.45 * a + 0.55 * b + 1e-9).ln())
        .collect();
    let d = decode_bins(bins, &logits);
    assert!(
        (d[1] + 1.0).abs() < 0.05 && (d[0] - 0.6).abs() < 1e-3,
        "{d:?}"
    );
}

#[test]
fn set_goals_labels_and_the_label_horizon_reach_the_data_point() {
    let rec = recording(30.0);
    let s = rec.samples();
    let mut sets = sets_at(&[200, 300]);
    sets[0].goal = Some([0.6, -0.8]);
    sets[1].label = Some(700);
    for horizon in [0.0, 0.5] {
        let cfg = DatasetConfig {
            noise_std: 0.0,
            label_horizon: horizon,
            // The set's own obstacles, not random ones.
            random_scenes: 0.0,
            ..DatasetConfig::default()
        };
        let (data, _) =
            PlannerDataset::new(rec.clone(), sets.clone(), cfg, LidarSpec::default()).unwrap();
        let at = |k: usize| {
            data.items()
                .iter()
                .position(|it| it.source == Source::Hallucinated(k))
                .unwrap()
        };
        // Independent truth: the mean recorded command over [t, t + horizon].
        let mean = |from: usize| {
            let n = (horizon / 0.02).round() as usize + 1;
            let v: f64 = s[from..from + n].iter().map(|p| p.cmd.v).sum::<f64>() / n as f64;
            let w: f64 = s[from..from + n].iter().map(|p| p.cmd.omega).sum::<f64>() / n as f64;
            [v as f32, w as f32]
        };
        let Point { goal, cmd, .. } = data.render_one(at(0), 0, false);
        assert_eq!(goal, [0.6, -0.8], "the set's own goal");
        let want = mean(200);
        assert!((cmd[0] - want[0]).abs() < 1e-5 && (cmd[1] - want[1]).abs() < 1e-5);
        let cmd = data.render_one(at(1), 0, false).cmd;
        let want = mean(700);
        assert!(
            (cmd[0] - want[0]).abs() < 1e-5 && (cmd[1] - want[1]).abs() < 1e-5,
            "the relabelled window's command: {cmd:?} vs {want:?}"
        );
    }
    // A label past the recording is refused.
    let mut bad = sets_at(&[200]);
    bad[0].label = Some(s.len());
    assert!(PlannerDataset::new(rec, bad, DatasetConfig::default(), LidarSpec::default()).is_err());
}

#[test]
fn the_velocity_input_is_the_measured_one_and_mirrors_with_the_scan() {
    let rec = recording(30.0);
    let cfg = DatasetConfig {
        noise_std: 0.0,
        extra_obstacles: 0,
        velocity_input: true,
        // The set's own obstacles, not random ones.
        random_scenes: 0.0,
        ..DatasetConfig::default()
    };
    assert_eq!(cfg.context(), 4);
    let mirrored = DatasetConfig {
        mirror_prob: 1.0,
        ..cfg.clone()
    };
    let spec = LidarSpec::default();
    let (plain, _) = PlannerDataset::new(rec.clone(), sets_at(&[300]), cfg, spec.clone()).unwrap();
    let (mirror, _) = PlannerDataset::new(rec.clone(), sets_at(&[300]), mirrored, spec).unwrap();
    let s = rec.samples();
    let a = plain.render_one(0, 0, false);
    let b = mirror.render_one(0, 0, true);
    // Independent truth: the recording's own sample, and its mirror image.
    assert_eq!(a.velocity, [s[300].vel.v as f32, s[300].vel.omega as f32]);
    assert_eq!(b.velocity, [a.velocity[0], -a.velocity[1]]);
    assert_eq!(b.goal, [a.goal[0], -a.goal[1]]);
    assert_eq!(b.cmd, [a.cmd[0], -a.cmd[1]]);
    // The batch carries goal then velocity, four per point.
    let batch = plain.render(&[0, 0], 0, false);
    assert_eq!(batch.goal.len(), 8);
    assert_eq!(&batch.goal[..4], a.context(4).as_slice());
    assert_eq!(
        &batch.goal[..4],
        &[a.goal[0], a.goal[1], a.velocity[0], a.velocity[1]]
    );
}

#[test]
fn a_trainer_is_never_built_from_settings_that_cannot_train() {
    // Each of these trained to nonsense or crashed when only the CLI checked its config.
    let bad = [
        (
            PlannerTrainConfig {
                learning_rate: -1.0,
                ..Default::default()
            },
            720,
            "learning_rate",
        ),
        (
            PlannerTrainConfig {
                batch_size: 0,
                ..Default::default()
            },
            720,
            "batch_size",
        ),
        // The patch encoder cuts scans into sectors of `pool` (8) beams: 36 panicked in burn.
        (PlannerTrainConfig::default(), 36, "pool"),
        (PlannerTrainConfig::default(), 1, "beams"),
        (PlannerTrainConfig::default(), 200_000_000, "beams"),
    ];
    for (cfg, beams, key) in bad {
        let e = match PlannerTrainer::new(cfg, beams, Device::default()) {
            Ok(_) => panic!("built with {key} wrong"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(key), "{key}: {e}");
    }
    assert!(PlannerTrainer::new(PlannerTrainConfig::default(), 32, Device::default()).is_ok());
}

#[test]
fn a_run_stopped_after_an_epoch_and_resumed_writes_what_the_whole_run_writes() {
    use lflh_learn::planner::fit::{self, EpochReport, FitError, TrainObserver};
    use lflh_learn::planner::train::SelectOn;
    let rec = recording(120.0);
    let windows: Vec<usize> = (40..rec.len() - 130).step_by(11).collect();
    let mut sets = sets_at(&windows);
    for (k, s) in sets.iter_mut().enumerate() {
        s.obstacles[0].p0[1] = if k % 2 == 0 { 0.9 } else { -0.9 };
    }
    let cfg = PlannerTrainConfig {
        epochs: 2,
        batch_size: 64,
        select_on: SelectOn::Loss,
        ..Default::default()
    };
    let (data, _) =
        PlannerDataset::new(rec.clone(), sets, cfg.dataset.clone(), LidarSpec::default()).unwrap();
    struct Count(usize, Vec<EpochReport>);
    impl TrainObserver for Count {
        fn batch(&mut self, _: usize, points: usize, _: f64) {
            self.0 += points;
        }
        fn epoch(&mut self, r: &EpochReport) {
            self.1.push(*r);
        }
    }
    let device = Device::default().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let (whole, part) = (dir.path().join("whole"), dir.path().join("part"));
    // The whole run in one call.
    let mut t = fit::open(&cfg, 720, &whole, false, device.clone()).unwrap();
    let mut seen = Count(0, Vec::new());
    let s = fit::fit(&mut t, &data, None, &whole, &mut seen).unwrap();
    let (train, _) = data.split();
    assert_eq!((s.epochs, s.points), (2, 2 * train.len()));
    assert_eq!(seen.0, 2 * train.len());
    assert_eq!(seen.1.len(), 2);
    assert!(seen.1[0].best && seen.1.iter().all(|r| r.success.is_nan()));
    // The same run stopped after one epoch, then resumed from its directory.
    let one = PlannerTrainConfig {
        epochs: 1,
        ..cfg.clone()
    };
    let mut t = fit::open(&one, 720, &part, false, device.clone()).unwrap();
    fit::fit(&mut t, &data, None, &part, &mut ()).unwrap();
    // A fresh run where a checkpoint is, and a resume with another seed, are refused.
    assert!(matches!(
        fit::open(&cfg, 720, &part, false, device.clone()),
        Err(FitError::Exists { .. })
    ));
    let other = PlannerTrainConfig {
        seed: 9,
        ..cfg.clone()
    };
    assert!(matches!(
        fit::open(&other, 720, &part, true, device.clone()),
        Err(FitError::OtherSettings { .. })
    ));
    let mut t = fit::open(&cfg, 720, &part, true, device).unwrap();
    assert_eq!(t.epoch, 1);
    let s = fit::fit(&mut t, &data, None, &part, &mut ()).unwrap();
    assert_eq!(s.epochs, 1);
    for sub in ["checkpoint", "best"] {
        common::assert_same_files(&whole.join(sub), &part.join(sub), sub);
    }
    for f in ["selection.json", "history.csv"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(part.join(f)).unwrap(),
            "{f}"
        );
    }
}
