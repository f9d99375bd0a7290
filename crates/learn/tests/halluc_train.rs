//! The hallucination model end to end on a generated open-space recording: encoder shapes,
//! sampling (the rejection test, counts, reproducibility), checkpoints, and a short training
//! run that must explain most of what the decoder misses with no obstacles.

mod common;

use lflh_core::explore::{ExploreConfig, explore};
use lflh_core::plan::reference_time;
use lflh_core::plan::windows;
use lflh_core::robot::RobotConfig;
use lflh_learn::Device;
use lflh_learn::decoder::{Decoder, Shape};
use lflh_learn::halluc::data::{Prepared, surface_clearance};
use lflh_learn::halluc::model::{Encoder, Kind, PARAMS, feature_len, input_tensor};
use lflh_learn::halluc::sample::{SampleConfig, accepts, quality, sample};
use lflh_learn::halluc::train::{HallucConfig, Trainer};

fn data(seconds: f64, seed: u64) -> Vec<Prepared> {
    let rec = explore(
        &ExploreConfig::default(),
        &RobotConfig::default(),
        seconds,
        seed,
        &mut |_| {},
    )
    .unwrap();
    windows(&rec).map(|w| Prepared::new(&w, 0.1)).collect()
}

#[test]
fn encoder_shapes_follow_the_lflh_stack() {
    let device = Device::default();
    assert_eq!(
        feature_len(),
        832,
        "64 channels × 13 after three strided convolutions"
    );
    let d = data(10.0, 1);
    let enc = Encoder::seeded(3, 8, &device);
    let x = input_tensor(
        &d[..5].iter().map(|p| p.input.clone()).collect::<Vec<_>>(),
        &device,
    );
    assert_eq!(x.dims(), [5, 4, 121]);
    assert_eq!(enc.features(x.clone()).dims(), [5, 832]);
    let draw = enc.draw(x.clone(), Kind::Static, &vec![0.0; 5 * 3 * PARAMS]);
    assert_eq!(draw.params.len(), 3);
    for i in 0..3 {
        assert_eq!(draw.params[i].dims(), [5, PARAMS]);
        // With ε = 0 the sample is the mean; static sizes pass through softplus (> 0).
        let raw = draw.raw[i].to_data().try_to_vec::<f32>().unwrap();
        let mean = draw.mean[i].to_data().try_to_vec::<f32>().unwrap();
        assert_eq!(raw, mean);
        let p = draw.params[i].to_data().try_to_vec::<f32>().unwrap();
        for w in 0..5 {
            assert!(p[w * 4 + 2] > 0.0 && p[w * 4 + 3] > 0.0);
            assert!((p[w * 4 + 2] - (1.0 + raw[w * 4 + 2].exp()).ln()).abs() < 1e-5);
        }
    }
}

#[test]
fn sampling_rejects_draws_near_the_robot_and_is_reproducible() {
    let device = Device::default();
    let enc = Encoder::seeded(2, 5, &device);
    let d = data(20.0, 2);
    let cfg = SampleConfig {
        stride: 3,
        // A demanding clearance so that the untrained model's draws are often rejected.
        reject_clearance: 1.0,
        max_tries_factor: 10,
        ..SampleConfig::default()
    };
    let (sets, counts) = sample(&enc, Kind::Dynamic, 0.5, &d, &cfg, &device, &mut |_| {});
    assert_eq!(counts.windows, d.len().div_ceil(3));
    assert_eq!(counts.accepted, sets.len());
    assert_eq!(counts.draws, counts.accepted + counts.rejected);
    assert!(
        counts.rejected > 0,
        "the test needs some rejections: {counts:?}"
    );
    assert!(
        counts.draws <= counts.windows * 40,
        "at most 10 × S tries per window"
    );
    let by_index: std::collections::HashMap<usize, &Prepared> =
        d.iter().map(|p| (p.index, p)).collect();
    for s in &sets {
        let p = by_index[&s.window];
        assert!(accepts(&cfg, p, &s.obstacles));
        // Independent check of the rule: every obstacle surface > 1.0 m from r₃…r₁₃.
        for o in &s.obstacles {
            assert_eq!(o.shape, Shape::Circle(0.5));
            let path = (3..=13).map(|j| (reference_time(j), p.refs[j]));
            assert!(surface_clearance(o, path) > 1.0);
        }
    }
    // Windows short of S are exactly those with fewer than 4 sets.
    let mut per: std::collections::BTreeMap<usize, usize> = Default::default();
    for s in &sets {
        *per.entry(s.window).or_default() += 1;
    }
    let short = counts.windows - per.values().filter(|&&c| c == 4).count();
    assert_eq!(short, counts.windows_short);
    // Same seed and config, same sets.
    let (again, _) = sample(&enc, Kind::Dynamic, 0.5, &d, &cfg, &device, &mut |_| {});
    assert_eq!(sets, again);
    // Another batch size changes only the rounding of the encoder's arithmetic.
    let (rebatched, _) = sample(
        &enc,
        Kind::Dynamic,
        0.5,
        &d,
        &SampleConfig {
            batch: 7,
            ..cfg.clone()
        },
        &device,
        &mut |_| {},
    );
    assert_eq!(sets.len(), rebatched.len());
    for (a, b) in sets.iter().zip(&rebatched) {
        assert_eq!((a.window, a.sample), (b.window, b.sample));
        for (o, q) in a.obstacles.iter().zip(&b.obstacles) {
            for k in 0..2 {
                assert!((o.p0[k] - q.p0[k]).abs() < 1e-4 && (o.v[k] - q.v[k]).abs() < 1e-4);
            }
        }
    }
}

#[test]
fn checkpoints_round_trip_and_resume_exactly() {
    let d = data(30.0, 4);
    let cfg = HallucConfig {
        epochs: 4,
        ..HallucConfig::default()
    };
    let device = Device::default().autodiff();
    let mut a = Trainer::new(cfg.clone(), device.clone()).unwrap();
    a.epoch(&d);
    a.epoch(&d);
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck");
    a.save(&ck).unwrap();
    let mut b = Trainer::load(&ck, device.clone()).unwrap();
    assert_eq!(b.epoch, 2);
    assert_eq!(b.history, a.history);
    let la = a.epoch(&d);
    let lb = b.epoch(&d);
    let mut c = Trainer::new(cfg.clone(), device.clone()).unwrap();
    c.epoch(&d);
    c.epoch(&d);
    let lc = c.epoch(&d);
    // Same seed, same run; a resumed run continues exactly as the uninterrupted one.
    assert_eq!(c.history[..2], a.history[..2]);
    assert_eq!(lc, la);
    assert_eq!(la, lb);
    // Every file the same: the uninterrupted run, the resumed one, a second identical run.
    for (run, name) in [(&a, "a"), (&b, "b"), (&c, "c")] {
        run.save(&dir.path().join(name)).unwrap();
    }
    common::assert_same_files(&dir.path().join("a"), &dir.path().join("c"), "two runs");
    common::assert_same_files(&dir.path().join("a"), &dir.path().join("b"), "resumed");
    // A damaged checkpoint is an error naming the file.
    std::fs::write(ck.join("model.bpk"), b"not a tensor file").unwrap();
    let err = Trainer::load(&ck, device)
        .err()
        .expect("must fail")
        .to_string();
    assert!(err.contains("model.bpk"), "{err}");
}

#[test]
fn short_training_beats_the_no_obstacle_baseline() {
    let d = data(600.0, 0);
    let cfg = HallucConfig::default();
    let device = Device::default().autodiff();
    let mut t = Trainer::new(cfg.clone(), device.clone()).unwrap();
    for _ in 0..cfg.epochs {
        assert!(t.epoch(&d).recon.is_finite());
    }
    let scfg = SampleConfig {
        stride: 4,
        ..Default::default()
    };
    let (sets, counts) = sample(
        &t.model,
        cfg.kind,
        cfg.radius,
        &d,
        &scfg,
        &device,
        &mut |_| {},
    );
    let q = quality(
        &Decoder::new(cfg.decoder.clone()),
        &cfg.recon,
        &d,
        &sets,
        &counts,
        cfg.prior_time,
    );
    eprintln!("{counts:?}\n{q:#?}");
    assert!(
        q.recon_sampled < 0.5 * q.recon_none,
        "after training the obstacles must explain over half of the no-obstacle error: {q:?}"
    );
    assert!(q.collision_free_fraction > 0.8, "{q:?}");
}

#[test]
fn decoder_checked_proposals_keep_only_sets_that_pass_every_test() {
    use lflh_learn::decoder::DecoderParams;
    use lflh_learn::halluc::broad::{
        BroadConfig, Proposal, chord_direction, hits_default, sample_proposed,
    };
    let d = data(30.0, 4);
    let decoder = Decoder::new(DecoderParams::default());
    let scfg = SampleConfig {
        stride: 4,
        ..SampleConfig::default()
    };
    let plain = BroadConfig::default();
    let mirror = BroadConfig {
        block_mirror: true,
        obstacles: 2,
        ..plain.clone()
    };
    let label = |p: &Prepared| -> Vec<(f64, [f64; 2])> {
        let mut v = vec![(reference_time(0), p.refs[0])];
        v.extend(
            p.target
                .pos
                .iter()
                .enumerate()
                .map(|(k, q)| (k as f64 * 0.02, [q.x, q.y])),
        );
        v
    };
    for (proposal, cfg) in [
        (Proposal::Broad, &plain),
        (Proposal::Counterfactual, &plain),
        (Proposal::Detour, &plain),
        (Proposal::Detour, &mirror),
    ] {
        let run = || {
            sample_proposed(
                proposal,
                &d,
                &scfg,
                cfg,
                &decoder,
                &|_, _| Vec::new(),
                &|_| {},
            )
        };
        let (sets, counts, rejects) = run();
        assert!(!sets.is_empty(), "{proposal:?}: nothing accepted");
        assert_eq!(counts.accepted, sets.len());
        assert_eq!(
            counts.draws,
            counts.accepted + rejects.collides + rejects.irrelevant + rejects.inconsistent
        );
        assert!(counts.draws <= counts.windows * scfg.max_tries_factor * scfg.samples_per_window);
        let by: std::collections::HashMap<usize, &Prepared> =
            d.iter().map(|p| (p.index, p)).collect();
        let mut fast = 0;
        let mut hitting = 0;
        for s in &sets {
            let p = by[&s.window];
            for o in &s.obstacles {
                // Brute force over the recorded motion at the same instants.
                let dmin = label(p)
                    .iter()
                    .map(|&(t, q)| {
                        let c = [o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t];
                        (q[0] - c[0]).hypot(q[1] - c[1]) - 0.5
                    })
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    dmin > scfg.reject_clearance,
                    "a kept obstacle touches the robot"
                );
                assert!(
                    dmin <= cfg.relevance + 1e-9,
                    "a kept obstacle never comes near"
                );
                if o.v[0].hypot(o.v[1]) > 1.0 {
                    fast += 1;
                }
            }
            // The decoder's re-plan with the set stays within the tolerance.
            let rms = |set: &[lflh_learn::decoder::Obstacle]| {
                let sol = decoder.solve(&p.refs, set).unwrap();
                let basis = lflh_core::plan::SplineBasis::label();
                let w = lflh_learn::recon::ReconWeights {
                    position: 1.0,
                    speed: 0.0,
                    yaw_rate: 0.0,
                };
                let l =
                    lflh_learn::recon::loss_and_grad(&basis, &sol.control_points, &p.target, &w).0;
                (2.0 * l.position / 106.0).sqrt()
            };
            assert!(rms(&s.obstacles) <= rms(&[]) + cfg.max_extra_rms + 1e-9);
            let chord = chord_direction(p);
            let dir = match s.goal {
                Some(g) => {
                    assert_eq!(proposal, Proposal::Detour, "only detour sets carry a goal");
                    assert!((g[0].hypot(g[1]) - 1.0).abs() < 1e-9);
                    // Within ±detour_deg of the chord r₀ → r₁₆.
                    let turn = (chord[0] * g[1] - chord[1] * g[0])
                        .atan2(chord[0] * g[0] + chord[1] * g[1]);
                    assert!(turn.abs() <= cfg.detour_deg.to_radians() + 1e-9);
                    g
                }
                None => chord,
            };
            // Brute force: the default motion along `dir` at full speed, every 0.02 s.
            let o = &s.obstacles[0];
            let hit = (0..106).any(|k| {
                let t = k as f64 * 0.02;
                let q = [
                    dir[0] * cfg.default_speed * t,
                    dir[1] * cfg.default_speed * t,
                ];
                let c = [o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t];
                (q[0] - c[0]).hypot(q[1] - c[1]) <= 0.5
            });
            assert_eq!(hit, hits_default(cfg, dir, o));
            if s.goal.is_some() {
                assert!(hit, "a detour set must block the way to its goal");
                if cfg.block_mirror {
                    // The second obstacle blocks the recorded motion mirrored across the
                    // goal's line: brute force over the label instants.
                    let m = &s.obstacles[1];
                    let blocked = label(p).iter().skip(1).any(|&(t, q)| {
                        let a = 2.0 * (q[0] * dir[0] + q[1] * dir[1]);
                        let r = [a * dir[0] - q[0], a * dir[1] - q[1]];
                        let c = [m.p0[0] + m.v[0] * t, m.p0[1] + m.v[1] * t];
                        (r[0] - c[0]).hypot(r[1] - c[1]) <= 0.5
                    });
                    assert!(blocked, "the mirrored motion is free");
                }
            }
            if hit {
                hitting += 1;
            }
        }
        if proposal == Proposal::Detour {
            let with_goal = sets.iter().filter(|s| s.goal.is_some()).count();
            assert!(
                with_goal * 4 > sets.len() && with_goal < sets.len(),
                "{with_goal} of {} detour sets carry a goal",
                sets.len()
            );
        }
        // Broad draws are fast about half the time. Counterfactual sets that would have hit
        // the robot driving straight at full speed are a large share (neutral draws, 15 %,
        // pass the tests far more often, so they make up about half of the kept sets);
        // broad ones seldom do.
        assert!(
            fast * 4 > sets.len(),
            "{proposal:?}: {fast} fast of {}",
            sets.len()
        );
        if proposal != Proposal::Broad {
            assert!(
                hitting * 3 > sets.len(),
                "{hitting} of {} hit the default",
                sets.len()
            );
        } else {
            assert!(
                hitting * 5 < sets.len(),
                "{hitting} of {} broad sets hit",
                sets.len()
            );
        }
        // Reproducible.
        let (again, _, _) = run();
        assert_eq!(again, sets);
    }
}

#[test]
fn relabelled_sets_take_a_clear_motion_from_a_similar_start_that_gets_further() {
    use lflh_learn::decoder::DecoderParams;
    use lflh_learn::halluc::broad::{BroadConfig, Proposal, sample_proposed};
    let d = data(120.0, 5);
    let decoder = Decoder::new(DecoderParams::default());
    let scfg = SampleConfig {
        stride: 8,
        ..SampleConfig::default()
    };
    let cfg = BroadConfig {
        relabel: true,
        ..BroadConfig::default()
    };
    let (sets, _, _) = sample_proposed(
        Proposal::Detour,
        &d,
        &scfg,
        &cfg,
        &decoder,
        &|_, _| Vec::new(),
        &|_| {},
    );
    let by: std::collections::HashMap<usize, &Prepared> = d.iter().map(|p| (p.index, p)).collect();
    let mut relabelled = 0;
    for s in &sets {
        let Some(l) = s.label else { continue };
        relabelled += 1;
        let g = s.goal.expect("only sets with a goal are relabelled");
        let (own, other) = (by[&s.window], by[&l]);
        // A similar start: the same 0.1 m/s × 0.2 rad/s bucket.
        assert_eq!(
            (own.target.v[0] / 0.1).round(),
            (other.target.v[0] / 0.1).round()
        );
        assert_eq!(
            (own.target.omega[0] / 0.2).round(),
            (other.target.omega[0] / 0.2).round()
        );
        // Further towards the goal at the window's end than the window's own motion.
        let end = |p: &Prepared| {
            let e = p.target.pos[p.target.pos.len() - 1];
            e.x * g[0] + e.y * g[1]
        };
        assert!(end(other) > end(own));
        // Clear of every obstacle (brute force at every third label instant, as chosen).
        for o in &s.obstacles {
            let dmin = other
                .target
                .pos
                .iter()
                .enumerate()
                .step_by(3)
                .map(|(k, q)| {
                    let t = k as f64 * 0.02;
                    let c = [o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t];
                    (q.x - c[0]).hypot(q.y - c[1]) - 0.5
                })
                .fold(f64::INFINITY, f64::min);
            assert!(dmin > scfg.reject_clearance, "{dmin}");
        }
    }
    assert!(
        relabelled * 4 > sets.len(),
        "{relabelled} of {}",
        sets.len()
    );
    // Sets without a goal keep their own label.
    assert!(sets.iter().all(|s| s.goal.is_some() || s.label.is_none()));
}

#[test]
fn a_run_stopped_at_a_checkpoint_and_resumed_writes_what_the_whole_run_writes() {
    use lflh_learn::halluc::fit;
    let d = data(30.0, 4);
    let cfg = HallucConfig {
        epochs: 4,
        checkpoint_every: 2,
        ..HallucConfig::default()
    };
    let device = Device::default().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let (whole, part) = (dir.path().join("whole"), dir.path().join("part"));
    struct Seen(Vec<usize>);
    impl fit::EpochObserver for Seen {
        fn epoch(&mut self, epoch: usize, _: &lflh_learn::halluc::train::LossTerms) {
            self.0.push(epoch);
        }
    }
    let mut t = fit::open(&cfg, &whole, false, device.clone()).unwrap();
    let mut seen = Seen(Vec::new());
    let s = fit::fit(&mut t, &d, &whole, &mut seen).unwrap();
    assert_eq!(seen.0, [1, 2, 3, 4]);
    assert_eq!(s.windows, 4 * cfg.batches_per_epoch * cfg.batch_size);
    let two = HallucConfig {
        epochs: 2,
        ..cfg.clone()
    };
    let mut t = fit::open(&two, &part, false, device.clone()).unwrap();
    fit::fit(&mut t, &d, &part, &mut ()).unwrap();
    assert!(
        fit::open(&cfg, &part, false, device.clone())
            .err()
            .expect("a checkpoint is there")
            .to_string()
            .contains("--resume")
    );
    let other = HallucConfig {
        seed: cfg.seed + 1,
        ..cfg.clone()
    };
    assert!(fit::open(&other, &part, true, device.clone()).is_err());
    let mut t = fit::open(&cfg, &part, true, device).unwrap();
    assert_eq!(t.epoch, 2);
    assert_eq!(fit::fit(&mut t, &d, &part, &mut ()).unwrap().epochs, 2);
    common::assert_same_files(
        &whole.join("checkpoint"),
        &part.join("checkpoint"),
        "resumed",
    );
    assert_eq!(
        std::fs::read(whole.join("history.csv")).unwrap(),
        std::fs::read(part.join("history.csv")).unwrap()
    );
}

#[test]
fn the_ellipse_radius_is_the_boundary_and_stays_differentiable_at_a_zero_semi_axis() {
    use burn::tensor::{Tensor, TensorData};
    use lflh_learn::halluc::train::ellipse_radius;
    let dev = Device::default().autodiff();
    let dirs = [(1.0f64, 0.0f64), (0.0, 1.0), (0.6, 0.8), (-0.28, 0.96)];
    let flat: Vec<f32> = dirs.iter().flat_map(|d| [d.0 as f32, d.1 as f32]).collect();
    let dir = || Tensor::<3>::from_data(TensorData::new(flat.clone(), [1, dirs.len(), 2]), &dev);
    // The value: the boundary along each direction, found by bisection on the ellipse's
    // equation (x/a)² + (y/b)² = 1 (an independent computation).
    for (a, b) in [(0.3f64, 0.3f64), (0.5, 0.1), (0.05, 1.2)] {
        let ab = Tensor::<3>::from_data(TensorData::new(vec![a as f32, b as f32], [1, 1, 2]), &dev);
        let r: Vec<f32> = ellipse_radius(dir(), ab)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (k, d) in dirs.iter().enumerate() {
            let inside = |t: f64| (t * d.0 / a).powi(2) + (t * d.1 / b).powi(2) <= 1.0;
            let (mut lo, mut hi) = (0.0, 10.0);
            for _ in 0..100 {
                let m = 0.5 * (lo + hi);
                if inside(m) { lo = m } else { hi = m }
            }
            assert!(
                (r[k] as f64 - lo).abs() < 1e-5 * lo.max(1.0),
                "a {a} b {b} d {d:?}: {} vs {lo}",
                r[k]
            );
        }
    }
    // A semi-axis that underflowed to 0: a finite radius of at most the other semi-axis,
    // and a finite gradient (1/a here gave a NaN that Adam spread to every weight).
    let ab =
        Tensor::<3>::from_data(TensorData::new(vec![0.0f32, 0.4], [1, 1, 2]), &dev).require_grad();
    let r = ellipse_radius(dir(), ab.clone());
    let v: Vec<f32> = r.clone().into_data().try_to_vec::<f32>().unwrap();
    assert!(v.iter().all(|x| x.is_finite() && *x <= 0.4 + 1e-6), "{v:?}");
    let grads = r.sum().backward();
    let g: Vec<f32> = ab
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(g.iter().all(|x| x.is_finite()), "gradient {g:?}");
}

#[test]
fn the_static_model_trains_on_past_the_epoch_where_a_semi_axis_underflowed() {
    // reproduce's recording (10 minutes, seed 0; `data generate` writes these samples) and
    // the static model's settings: in epoch 33 one drawn semi-axis underflowed to 0, the
    // collision regulariser's 1/a gave a NaN gradient, Adam spread it to every weight and the
    // run stopped (every later decode failed).
    let data = data(600.0, 0);
    assert_eq!(data.len(), 29_881, "the recording reproduce trains on");
    let cfg = HallucConfig {
        seed: 0,
        ..HallucConfig::static_lflh()
    };
    let mut t = Trainer::new(cfg, Device::default().autodiff()).unwrap();
    for e in 0..40 {
        let terms = t.epoch(&data);
        assert!(
            lflh_learn::halluc::fit::terms_finite(&terms) && terms.failed < 32,
            "epoch {e}: {terms:?}"
        );
    }
}
