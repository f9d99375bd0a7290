//! What the deployed planner feeds the network is what training fed it: the same episode is
//! driven twice by the privileged expert, once recorded as demonstrations (the training data
//! path) and once with a learned planner riding along that keeps its network input at every
//! control step (the deployment path). At every demonstration point the two inputs must
//! agree tensor by tensor: beam order and direction, frame, scan timing and history spacing,
//! clipping, scaling, the goal and the robot's velocity (the network here takes it).

use lflh_core::rng::rng_for;
use lflh_core::{Scan, Twist};
use lflh_learn::Device;
use lflh_learn::planner::bc::{DemoDataset, FIELD_SEED_OFFSET, collect, demo_fields};
use lflh_learn::planner::data::{DatasetConfig, PointSource};
use lflh_learn::planner::deploy::{DeployConfig, LearnedPlanner, NetSpec};
use lflh_learn::planner::net::{Arch, Method, PlannerNet};
use lflh_planners::expert::{ExpertConfig, PrivilegedExpert};
use lflh_planners::global::GlobalPlannerConfig;
use lflh_planners::{LocalPlanner, Observation};
use lflh_sim::random_field::RandomFieldConfig;
use lflh_sim::suite::oracle_of;
use lflh_sim::{SimConfig, run_episode};
use std::sync::Arc;

/// The expert drives; the learned planner sees the same scans and observations and records
/// its network input at each control step.
struct RideAlong {
    expert: PrivilegedExpert,
    learned: LearnedPlanner,
    inputs: Vec<(f64, Vec<f32>, Vec<f32>)>,
}

impl LocalPlanner for RideAlong {
    fn name(&self) -> &str {
        "ride-along"
    }
    fn on_scan(&mut self, scan: &Scan) {
        self.expert.on_scan(scan);
        self.learned.on_scan(scan);
    }
    fn plan(&mut self, obs: &Observation) -> Twist {
        let _ = self.learned.plan(obs);
        if let Some((x, g)) = self.learned.last_input.take() {
            self.inputs.push((obs.time, x, g));
        }
        self.expert.plan(obs)
    }
}

#[test]
fn deployment_feeds_the_network_what_training_fed_it() {
    let fields = RandomFieldConfig::default();
    let global = GlobalPlannerConfig::default();
    let sim = SimConfig::default();
    let expert = ExpertConfig::default();
    let seed = 9;
    let (points, _) = collect(
        15.0,
        seed,
        &fields,
        true,
        &global,
        &expert,
        &sim,
        2.5,
        None,
        &mut |_| {},
    )
    .unwrap();
    let fs = FIELD_SEED_OFFSET + seed * 1_000_000;
    let mine: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].field == fs)
        .collect();
    assert!(mine.len() > 50, "{} points in the first field", mine.len());

    // The same episode again, with the learned planner riding along.
    // With its Roombas, whose replay in the loader must match the simulator's swarm.
    let world = demo_fields(&fields, true).generate(fs, &global);
    assert!(world.field.swarm().is_some(), "the first field has Roombas");
    let oracle = oracle_of(&world, &sim);
    // A network that takes the velocity, so that its part of the input is compared too.
    let arch = Arch {
        context: 4,
        ..Arch::default()
    };
    let net = PlannerNet::seeded_with(Method::Bc, 720, arch, 3, &Device::default()).fast();
    assert_eq!(net.context(), 4);
    let spec = NetSpec {
        history: 5,
        scan_rate_hz: 10.0,
        clip: 5.0,
        beams: 720,
        velocity_input: true,
        risk: None,
    };
    let mut learned = LearnedPlanner::new("l", Arc::new(net), spec, DeployConfig::default());
    learned.record_inputs(true);
    let mut ride = RideAlong {
        expert: PrivilegedExpert::new(expert.clone(), Some(oracle)),
        learned,
        inputs: Vec::new(),
    };
    let mut rng = rng_for(fs, &[7]);
    run_episode(world, &mut ride, &sim, &mut rng, None).unwrap();

    // Training's rendering, without noise or mirroring; the simulator's LiDAR noise
    // (σ = 1 mm) is the only allowed difference.
    let cfg = DatasetConfig {
        noise_std: 0.0,
        velocity_input: true,
        ..DatasetConfig::default()
    };
    let ds = DemoDataset::new(points.clone(), &fields, &global, cfg, &sim).unwrap();
    let mut compared = 0;
    for &i in &mine {
        let p = &points[i];
        let t = p.times[9];
        let Some((_, x, g)) = ride.inputs.iter().find(|(tt, _, _)| (tt - t).abs() < 1e-6) else {
            panic!("no control step at the demonstration time {t}");
        };
        let lflh_learn::planner::data::Point {
            scans,
            goal,
            velocity,
            ..
        } = ds.render_one(i, 0, false);
        assert_eq!(x.len(), scans.len());
        let mut worst = 0f32;
        for (a, b) in x.iter().zip(&scans) {
            // Training keeps metres (the network scales by 1/clip); deployment keeps scaled.
            worst = worst.max((a * 5.0 - b).abs());
        }
        assert!(
            worst < 0.01,
            "point {i} at t = {t}: scans differ by up to {worst} m"
        );
        assert!(
            (g[0] - goal[0]).abs() < 1e-5 && (g[1] - goal[1]).abs() < 1e-5,
            "point {i}: goal {g:?} deployed, {goal:?} trained"
        );
        assert_eq!(g.len(), 4);
        assert!(
            (g[2] - velocity[0]).abs() < 1e-5 && (g[3] - velocity[1]).abs() < 1e-5,
            "point {i}: velocity {:?} deployed, {velocity:?} trained",
            &g[2..]
        );
        compared += 1;
    }
    assert!(compared > 50, "compared {compared} points");
}
