//! The evaluation runner against the plain parallel runner: a run stopped part way and
//! resumed writes the rows a whole run writes, a shard holds its share, and a directory
//! holding another run's rows is refused.

use lflh_planners::straight::StraightPlanner;
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::runner::{self, RunError, RunOutcome, RunPlan, episodes_csv};
use lflh_sim::{SimConfig, Suite};

#[test]
fn a_stopped_and_resumed_run_writes_the_rows_of_a_whole_run() {
    let suite = Suite::dynabarn_bundled(
        lflh_sim::bundle::WorldSet::A,
        DynaBarnTask::default(),
        &Default::default(),
    )
    .unwrap();
    let f = FnFactory::new("straight", || {
        Box::new(StraightPlanner::default()) as Box<dyn LocalPlanner>
    });
    let sim = SimConfig::default();
    let specs: Vec<_> = suite.episodes(1)[10..18].to_vec();
    let truth = suite.run_many(&specs, &f, &sim, 7, &|_, _| {}).unwrap();
    let plan =
        |max: Option<usize>, resume: bool, seed: u64, shard: Option<(usize, usize)>| RunPlan {
            suite: &suite,
            specs: specs.clone(),
            trials: 1,
            factory: &f,
            sim: &sim,
            seed,
            config_text: "config",
            shard,
            resume,
            max_episodes: max,
            jobs: Some(2),
        };
    let none = |_| Ok(None);
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    match runner::run(&plan(Some(3), false, 7, None), &out, &none, &()).unwrap() {
        RunOutcome::Stopped { ran, done, total } => assert_eq!((ran, done, total), (3, 3, 8)),
        RunOutcome::Complete(_) => panic!("asked to stop after 3"),
    }
    assert!(!out.join("summary.json").exists());
    // Without resume the unfinished run is kept, and another run may not resume it.
    assert!(matches!(
        runner::run(&plan(None, false, 7, None), &out, &none, &()),
        Err(RunError::Unfinished { .. })
    ));
    assert!(matches!(
        runner::run(&plan(None, true, 8, None), &out, &none, &()),
        Err(RunError::OtherRun { .. })
    ));
    let RunOutcome::Complete(r) =
        runner::run(&plan(None, true, 7, None), &out, &none, &()).unwrap()
    else {
        panic!("the rest of the run completes");
    };
    assert_eq!(r.ran, 5);
    assert_eq!(r.rows, truth);
    assert_eq!(
        std::fs::read_to_string(out.join("episodes.csv")).unwrap(),
        episodes_csv(&truth)
    );
    assert!(out.join("summary.json").exists() && !out.join("episodes.partial.jsonl").exists());
    // Shard 1 of 3: every third episode from the second, with the whole run's identity.
    let sh = d.path().join("shard");
    let RunOutcome::Complete(s) =
        runner::run(&plan(None, false, 7, Some((1, 3))), &sh, &none, &()).unwrap()
    else {
        panic!("a shard completes");
    };
    let want: Vec<_> = truth.iter().skip(1).step_by(3).cloned().collect();
    assert_eq!(s.rows, want);
    let rec: runner::ShardRecord =
        serde_json::from_str(&std::fs::read_to_string(sh.join("shard.json")).unwrap()).unwrap();
    assert_eq!((rec.shard, rec.of, rec.run_episodes), (1, 3, 8));
}
