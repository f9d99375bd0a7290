//! Episode logs: complete files only, with every channel, readable by the `mcap` crate.

use lflh_planners::straight::{StraightConfig, StraightPlanner};
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_ros::msgs;
use lflh_ros::record::McapRecorder;
use lflh_sim::episode::SimConfig;
use lflh_sim::suite::{EpisodeSpec, Suite};
use std::collections::BTreeMap;

fn suite() -> Suite {
    Suite::dynabarn_worlds(
        vec![lflh_sim::bundle::world(lflh_sim::bundle::WorldSet::A, 10).unwrap()],
        Default::default(),
        &Default::default(),
    )
    .unwrap()
}

#[test]
fn a_log_is_complete_or_marked_partial() {
    let sim = SimConfig::default();
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("sub/ep.mcap");
    let factory = FnFactory::new("straight", || {
        Box::new(StraightPlanner::new(StraightConfig::default())) as Box<dyn LocalPlanner>
    });
    let mut rec = McapRecorder::create(&path, &sim).unwrap();
    let (row, _) = suite()
        .run_one_observed(
            EpisodeSpec { world: 0, trial: 1 },
            &factory,
            &sim,
            5,
            Some(&mut rec),
        )
        .unwrap();
    assert!(path.exists());
    assert!(!d.path().join("sub/ep.mcap.partial").exists());

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut topics = BTreeMap::new();
    for c in summary.channels.values() {
        let s = c.schema.as_ref().unwrap();
        assert_eq!(s.encoding, "ros1msg");
        assert_eq!(c.message_encoding, "ros1");
        assert!(!s.data.is_empty());
        topics.insert(c.topic.clone(), s.name.clone());
    }
    assert_eq!(topics.len(), 8, "{topics:?}");
    assert_eq!(topics["/front/scan"], "sensor_msgs/LaserScan");
    let mut scans = 0usize;
    let mut last_t = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/front/scan" {
            let s: msgs::LaserScan = msgs::from_bytes(&m.data).unwrap();
            assert_eq!(s.ranges.len(), 720);
            assert_eq!(s.header.stamp.to_nanos(), m.log_time);
            assert!(m.log_time >= last_t);
            last_t = m.log_time;
            scans += 1;
        }
    }
    let expect = (row.time_s / 0.02).ceil() as usize;
    assert!(
        scans.abs_diff(expect) <= 1,
        "{scans} scans in {} s",
        row.time_s
    );

    // A recorder that never finishes (a killed run) leaves only the partial file.
    let other = d.path().join("killed.mcap");
    let rec = McapRecorder::create(&other, &sim).unwrap();
    drop(rec);
    assert!(!other.exists());
    assert!(d.path().join("killed.mcap.partial").exists());
}
