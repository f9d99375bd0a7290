//! `planner audit`'s figures against independent truths: its counts and AUC against a brute
//! recount over every pair of labels, its cross-entropy on the training's held-out points
//! against the trainer's own validation loss, and its episodes against `eval`'s.

mod common;

use common::recording;
use lflh_core::rng::rng_for;
use lflh_core::{LidarSpec, Vec2};
use lflh_learn::Device;
use lflh_learn::decoder::{Obstacle, Shape};
use lflh_learn::halluc::sample::ObstacleSet;
use lflh_learn::planner::data::{PlannerDataset, PointSource};
use lflh_learn::planner::deploy::{DeployConfig, LearnedFactory, RiskSpec, risk_ranking_indexed};
use lflh_learn::planner::oracle::{AUDIT_BINS, RiskAudit, RiskOracleConfig, audit, audit_points};
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer};
use rand::RngExt;
use std::sync::Arc;

const BINS: [usize; 2] = [5, 9];

#[test]
fn the_audit_counts_and_auc_are_a_brute_recount() {
    let spec = RiskSpec {
        bins: BINS,
        horizon: 1.5,
        levels: 2,
    };
    let k = BINS[0] * BINS[1] * 2;
    let mut rng = rng_for(7, &[]);
    let mut audit = RiskAudit::default();
    // Every probability at a bin's centre, so that the histogram's ties are the exact ties.
    let (mut probs, mut truth) = (Vec::new(), Vec::new());
    let (mut collides, mut avoidable, mut none_free) = (0, 0, 0);
    let steps = 40;
    for _ in 0..steps {
        let p: Vec<f64> = (0..k)
            .map(|_| (rng.random_range(0..AUDIT_BINS) as f64 + 0.5) / AUDIT_BINS as f64)
            .collect();
        let logits: Vec<f32> = p.iter().map(|&p| (p / (1.0 - p)).ln() as f32).collect();
        let all_collide = rng.random_bool(0.1);
        let labels: Vec<f32> = (0..k)
            .map(|_| f32::from(all_collide || rng.random_bool(0.3)))
            .collect();
        let goal = Vec2::new(1.0, rng.random_range(-0.5..0.5))
            .normalized()
            .unwrap();
        audit.add_step(&spec, &logits, &labels, goal, 12.0);
        // The choice's label at the last level, by hand.
        let chosen = risk_ranking_indexed(&spec, &logits, goal, 12.0)[0].1;
        let last = BINS[0] * BINS[1];
        let free = (0..last).any(|c| labels[last + c] < 0.5);
        if labels[last + chosen] > 0.5 {
            collides += 1;
            avoidable += usize::from(free);
        }
        none_free += usize::from(!free);
        // The probabilities the audit sees are σ(logit) in f64 of the f32 logit.
        probs.extend(logits.iter().map(|&y| 1.0 / (1.0 + (-(y as f64)).exp())));
        truth.extend(labels.iter().map(|&l| l > 0.5));
    }
    assert_eq!(audit.steps, steps);
    assert_eq!(audit.labels as usize, probs.len());
    let pos = truth.iter().filter(|&&t| t).count();
    assert_eq!(audit.positives as usize, pos);
    let tp = probs
        .iter()
        .zip(&truth)
        .filter(|(p, t)| **t && **p > 0.5)
        .count();
    let fp = probs
        .iter()
        .zip(&truth)
        .filter(|(p, t)| !**t && **p > 0.5)
        .count();
    assert_eq!(
        (
            audit.true_positives as usize,
            audit.false_positives as usize
        ),
        (tp, fp)
    );
    assert_eq!(audit.false_negatives as usize, pos - tp);
    assert_eq!(audit.chosen_collides as usize, collides);
    assert_eq!(audit.chosen_collides_avoidably as usize, avoidable);
    assert_eq!(audit.no_free_command as usize, none_free);
    // AUC over every (collision, safe) pair, ties half.
    let (mut wins, mut pairs) = (0.0, 0.0);
    for (a, &ta) in probs.iter().zip(&truth) {
        if !ta {
            continue;
        }
        for (b, &tb) in probs.iter().zip(&truth) {
            if tb {
                continue;
            }
            pairs += 1.0;
            wins += if (a - b).abs() < 1e-9 {
                0.5
            } else if a > b {
                1.0
            } else {
                0.0
            };
        }
    }
    let auc = audit.auc().unwrap();
    assert!(
        (auc - wins / pairs).abs() < 1e-12,
        "{auc} against {}",
        wins / pairs
    );
    // Cross-entropy and Brier score by their definitions.
    let bce: f64 = probs
        .iter()
        .zip(&truth)
        .map(|(&p, &t)| if t { -p.ln() } else { -(1.0 - p).ln() })
        .sum();
    assert!(
        (audit.bce_sum - bce).abs() < 1e-6 * bce,
        "{} against {bce}",
        audit.bce_sum
    );
    let brier: f64 = probs
        .iter()
        .zip(&truth)
        .map(|(&p, &t)| (p - f64::from(u8::from(t))).powi(2))
        .sum();
    assert!((audit.brier_sum - brier).abs() < 1e-9 * brier);
    // Merging is adding.
    let mut twice = audit.clone();
    twice.merge(&audit);
    assert_eq!(twice.labels, 2 * audit.labels);
    assert_eq!(twice.auc(), audit.auc());
}

/// A small risk head trained on random obstacles, with its data.
fn trained() -> (PlannerTrainer, PlannerDataset, Vec<usize>) {
    let rec = recording(60.0);
    let windows: Vec<usize> = (40..rec.len() - 130).step_by(3).collect();
    let sets: Vec<ObstacleSet> = windows
        .iter()
        .enumerate()
        .map(|(k, &w)| {
            let mut rng = rng_for(300 + k as u64, &[]);
            let obstacles = (0..2)
                .map(|_| Obstacle {
                    p0: [rng.random_range(-1.0..4.0), rng.random_range(-2.5..2.5)],
                    v: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
                    shape: Shape::Circle(0.4),
                })
                .collect();
            ObstacleSet {
                window: w,
                sample: 0,
                obstacles,
                goal: None,
                label: None,
            }
        })
        .collect();
    let mut cfg = PlannerTrainConfig {
        epochs: 1,
        batch_size: 64,
        ..Default::default()
    };
    cfg.dataset.risk_bins = BINS;
    cfg.dataset.risk_levels = 2;
    cfg.dataset.extra_obstacles = 1;
    let (data, _) =
        PlannerDataset::new(rec, sets, cfg.dataset.clone(), LidarSpec::default()).unwrap();
    let (train, val) = data.split();
    let mut t = PlannerTrainer::new(cfg, 720, Device::default().autodiff()).unwrap();
    t.epoch(&data, &train, &val, &mut |_, _| {});
    (t, data, val)
}

#[test]
fn the_held_out_cross_entropy_is_the_trainers_validation_loss_and_the_audit_drives_as_eval() {
    let (t, data, val) = trained();
    let spec = t.net_spec().risk.unwrap();
    let net = t.net.fast();
    let (a, gaps) = audit_points(&net, &spec, &data, &val, 12.0).unwrap();
    assert_eq!(a.steps as usize, val.len());
    // The distance classes split the points without loss.
    assert_eq!(gaps.iter().map(|c| c.steps).sum::<u64>(), a.steps);
    assert_eq!(gaps.iter().map(|c| c.positives).sum::<u64>(), a.positives);
    // The trainer's validation loss is the cross-entropy summed over a point's labels, mean
    // over the points (burn, batched); the audit's is the fast network's, label by label.
    let k = (BINS[0] * BINS[1] * 2) as f64;
    let per_point = a.bce_sum / a.steps as f64;
    let want = t.validation(&data, &val);
    assert!(
        (per_point - want).abs() < 1e-4 * want,
        "audit {per_point} against the trainer's {want}"
    );
    assert!((a.bce_sum / a.labels as f64 - want / k).abs() < 1e-4 * want / k);

    // Driving: the audited episodes are eval's (the wrapper only watches).
    let factory = || LearnedFactory {
        name: "audit-test".into(),
        net: Arc::new(t.net.fast()),
        spec: t.net_spec(),
        cfg: DeployConfig {
            recovery: false,
            ..Default::default()
        },
    };
    let global = lflh_planners::global::GlobalPlannerConfig::default();
    let suite =
        lflh_sim::suite::Suite::arena(lflh_sim::arena::ArenaConfig::default(), &global).unwrap();
    let specs: Vec<_> = suite.episodes(3);
    let sim = lflh_sim::SimConfig::default();
    let want = suite
        .run_many(&specs, &factory(), &sim, 5, &|_, _| {})
        .unwrap();
    let run = || {
        audit(
            &suite,
            &specs,
            factory(),
            &RiskOracleConfig::default(),
            &sim,
            5,
        )
        .unwrap()
    };
    let r = run();
    assert_eq!(r.rows.len(), want.len());
    for (got, want) in r.rows.iter().zip(&want) {
        assert_eq!(got.outcome, want.outcome);
        assert_eq!(got.time_s, want.time_s);
        assert_eq!(got.path_length_m, want.path_length_m);
    }
    // One scored step per control step after the first scan, the same for both label sets;
    // the labels of the obstacles in view are a subset of all.
    assert!(r.all.steps > 50);
    assert_eq!(r.all.steps, r.in_view.steps);
    assert!(r.in_view.positives <= r.all.positives);
    // The speed and distance classes split the steps, and their labels, without loss.
    for split in [&r.by_speed, &r.by_gap] {
        assert_eq!(split.iter().map(|c| c.steps).sum::<u64>(), r.all.steps);
        assert_eq!(
            split.iter().map(|c| c.positives).sum::<u64>(),
            r.all.positives
        );
        let bce: f64 = split.iter().map(|c| c.bce_sum).sum();
        assert!((bce - r.all.bce_sum).abs() <= 1e-9 * r.all.bce_sum);
    }
    assert!(r.by_gap.iter().filter(|c| c.steps > 0).count() >= 2);
    // The same run gives the same figures to the bit, whatever order its episodes finish in.
    let again = run();
    assert_eq!(again.all, r.all);
    assert_eq!(again.by_gap, r.by_gap);
    // A regression network has nothing to audit.
    let mut regression = factory();
    regression.spec.risk = None;
    let err = audit(
        &suite,
        &specs,
        regression,
        &RiskOracleConfig::default(),
        &sim,
        5,
    )
    .unwrap_err();
    assert!(err.to_string().contains("not a risk head"), "{err}");
}
