//! DWA's choices, control step by control step, against the commands the previous
//! (unoptimised) implementation chose in the same situations.
//!
//! `data/dwa_commands.txt` was written by this test (with `LFLH_WRITE_DWA_COMMANDS=1`) on the
//! implementation before the speed work: twelve DynaBARN episodes with moving obstacles, the
//! first 12 s of each (240 control steps), every command printed exactly. The replay runs the
//! same episodes; as long as every command matches, the robot's trajectory, and so every
//! later situation, is the same, so a single differing choice fails the test at that step.

use lflh_core::{Scan, Twist};
use lflh_planners::dwa::{DwaConfig, DwaPlanner};
use lflh_planners::{LocalPlanner, Observation};
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::{SimConfig, run_episode};
use std::path::PathBuf;

/// Forwards to DWA and keeps every command.
struct Logged {
    inner: DwaPlanner,
    commands: Vec<Twist>,
}

impl LocalPlanner for Logged {
    fn name(&self) -> &str {
        "dwa"
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn on_scan(&mut self, scan: &Scan) {
        self.inner.on_scan(scan);
    }
    fn plan(&mut self, obs: &Observation) -> Twist {
        let c = self.inner.plan(obs);
        self.commands.push(c);
        c
    }
}

const WORLDS: [usize; 12] = [0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 59];

/// One line per control step: `world step v omega`, floats in Rust's exact shortest form.
fn episodes() -> String {
    let lib = lflh_sim::bundle::keyframes().unwrap();
    let set = lflh_sim::bundle::worlds(lflh_sim::bundle::WorldSet::A, &lib).unwrap();
    let mut out = String::new();
    for w in WORLDS {
        let wf = &set[w];
        assert_eq!(wf.index, Some(w));
        let task = DynaBarnTask::default();
        let global = wf.global_path(&task, &Default::default()).unwrap();
        let mut rng = lflh_core::rng::rng_for(w as u64, &[]);
        let (mut world, _) = wf.instantiate(&task, &global, &mut rng);
        world.task.time_limit = 12.0;
        let mut p = Logged {
            inner: DwaPlanner::new(DwaConfig::default()),
            commands: Vec::new(),
        };
        run_episode(world, &mut p, &SimConfig::default(), &mut rng, None).unwrap();
        for (i, c) in p.commands.iter().enumerate() {
            out.push_str(&format!("{w} {i} {:?} {:?}\n", c.v, c.omega));
        }
    }
    out
}

#[test]
fn dwa_chooses_what_the_previous_implementation_chose() {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/dwa_commands.txt");
    let got = episodes();
    if std::env::var_os("LFLH_WRITE_DWA_COMMANDS").is_some() {
        std::fs::write(&file, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&file).unwrap();
    let (g, w): (Vec<&str>, Vec<&str>) = (got.lines().collect(), want.lines().collect());
    assert!(w.len() > 2000, "{} recorded steps", w.len());
    for (a, b) in g.iter().zip(&w) {
        assert_eq!(a, b, "first differing control step (world step v omega)");
    }
    assert_eq!(g.len(), w.len(), "episodes of different length");
}
