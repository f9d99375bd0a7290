//! Episodes in lock-step: many deployed planners sharing one sweep of the network's head
//! layer give each planner the command it gives alone, bit for bit, and the closed-loop
//! validation run that way gives the rows of the simulator's own parallel runner.

mod common;

use common::at_rest_at_origin;
use lflh_core::rng::rng_for;
use lflh_core::{LidarSpec, Scan};
use lflh_learn::Device;
use lflh_learn::planner::deploy::{DeployConfig, LearnedFactory, LearnedPlanner, plan_many};
use lflh_learn::planner::net::Encoder;
use lflh_learn::planner::select::Validator;
use lflh_learn::planner::train::{PlannerTrainConfig, PlannerTrainer};
use lflh_planners::LocalPlanner;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_sim::SimConfig;
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::dynagen::DynaGenConfig;
use lflh_sim::suite::Suite;
use rand::RngExt;
use std::sync::Arc;

/// A freshly initialised network of `cfg` (seed `seed`) and its spec.
fn network(
    mut cfg: PlannerTrainConfig,
    seed: u64,
) -> (
    lflh_learn::planner::net::FastNet,
    lflh_learn::planner::deploy::NetSpec,
) {
    cfg.seed = seed;
    let t = PlannerTrainer::new(cfg, 720, Device::default().autodiff()).unwrap();
    (t.net.fast(), t.net_spec())
}

/// A scan of random ranges at `stamp`.
fn random_scan(rng: &mut lflh_core::rng::Rng, stamp: f64) -> Scan {
    let mut s = Scan::empty(&LidarSpec::default());
    for r in s.ranges.iter_mut() {
        *r = rng.random_range(0.2..5.0);
    }
    s.stamp = stamp;
    s
}

#[test]
fn planners_in_lock_step_take_the_commands_they_take_alone() {
    let risk = PlannerTrainConfig::default();
    let mut regression = PlannerTrainConfig::default();
    regression.dataset.risk_bins = [0, 0];
    let rnn = PlannerTrainConfig {
        encoder: Encoder::Method,
        ..PlannerTrainConfig::default()
    };
    for (cfg, mirror) in [
        (risk.clone(), true),
        (risk, false),
        (regression, false),
        (rnn, true),
    ] {
        let (net, spec) = network(cfg, 5);
        let net = Arc::new(net);
        // Without the safety layer, which would back every planner up in these random
        // scenes: the commands are the networks' own.
        let deploy = DeployConfig {
            mirror_average: mirror,
            recovery: false,
            ..DeployConfig::default()
        };
        // Eleven planners: one batch of eight and a rest of three, each with a history of
        // its own length (none at all for the first: its command comes before any scan).
        let make = || -> Vec<LearnedPlanner> {
            (0..11)
                .map(|_| LearnedPlanner::new("t", net.clone(), spec.clone(), deploy.clone()))
                .collect()
        };
        let (mut alone, mut together) = (make(), make());
        let mut rng = rng_for(17, &[]);
        for (k, (a, b)) in alone.iter_mut().zip(together.iter_mut()).enumerate() {
            for j in 0..k {
                let s = random_scan(&mut rng, 0.1 * j as f64);
                a.on_scan(&s);
                b.on_scan(&s);
            }
        }
        let scan = random_scan(&mut rng, 2.0);
        let obs = at_rest_at_origin(2.0, &scan);
        let want: Vec<_> = alone.iter_mut().map(|p| p.plan_traced(&obs)).collect();
        let mut refs: Vec<&mut LearnedPlanner> = together.iter_mut().collect();
        let got = plan_many(&mut refs, &[obs; 11]);
        assert_eq!(got, want, "mirror {mirror}, spec {spec:?}");
        // The first planner has no scan yet; the others' outputs all differ, so a mix-up of
        // the planners' outputs would show.
        assert!(want[0].1.is_none());
        let outputs: std::collections::HashSet<Vec<u32>> = want[1..]
            .iter()
            .map(|(_, t)| t.as_ref().unwrap().1.iter().map(|y| y.to_bits()).collect())
            .collect();
        assert_eq!(outputs.len(), 10);
    }
}

#[test]
fn the_lock_step_validation_gives_the_rows_of_the_parallel_runner() {
    // Two worlds per tier, two trials: twelve episodes, more than one worker's batch.
    let dynagen = DynaGenConfig {
        per_tier: 2,
        ..DynaGenConfig::default()
    };
    let suite = Suite::dynagen(
        &dynagen,
        DynaBarnTask::default(),
        &GlobalPlannerConfig::default(),
    )
    .unwrap();
    let deploy = DeployConfig {
        recovery: false,
        ..DeployConfig::default()
    };
    let (net, spec) = network(PlannerTrainConfig::default(), 2);
    let sim = SimConfig::default();
    let v = Validator::new(suite.clone(), 2, 101, sim.clone(), deploy.clone());
    assert_eq!(v.specs.len(), 12);
    let factory = LearnedFactory {
        name: "validation".into(),
        net: Arc::new(net.clone()),
        spec: spec.clone(),
        cfg: deploy,
    };
    let want = suite
        .run_many(&v.specs, &factory, &sim, 101, &|_, _| {})
        .unwrap();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let got = pool.install(|| v.rows(net.clone(), spec.clone())).unwrap();
        assert_eq!(got, want, "{threads} threads");
    }
    // The untrained head drives (its risks are alike, so progress ranks the commands): the
    // rows compared are episodes that moved, not a row of robots standing still.
    let moved = want.iter().filter(|r| r.path_length_m > 1.0).count();
    assert!(moved >= 6, "{want:?}");
}
