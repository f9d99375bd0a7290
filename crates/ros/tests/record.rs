//! Episode logs: complete files only, with every channel, readable by the `mcap` crate; the
//! ROS 2 flavour with `ros2msg` schemas and CDR messages that decode to the ROS 1 ones converted.

use lflh_planners::straight::{StraightConfig, StraightPlanner};
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_ros::msgs::{self, ros2};
use lflh_ros::record::{LogFormat, McapRecorder};
use lflh_sim::episode::SimConfig;
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Suite};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::Path;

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

/// Records world 0, trial 1 of [`suite`] with the straight planner at `path` in `format`.
fn record(path: &Path, format: LogFormat) -> EpisodeRow {
    let factory = FnFactory::new("straight", || {
        Box::new(StraightPlanner::new(StraightConfig::default())) as Box<dyn LocalPlanner>
    });
    let mut rec = McapRecorder::create_with(path, &SimConfig::default(), format).unwrap();
    assert_eq!(rec.format(), format);
    suite()
        .run_one_observed(
            EpisodeSpec { world: 0, trial: 1 },
            &factory,
            &SimConfig::default(),
            5,
            Some(&mut rec),
        )
        .unwrap()
        .0
}

/// Every message of a log, by topic, in log order: (log time, bytes).
fn messages(bytes: &[u8]) -> BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let mut out: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        out.entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.into_owned()));
    }
    out
}

/// The ROS 1 message of `ros1` converted to ROS 2 equals the ROS 2 message of `cdr`.
fn same<M1, M2>(topic: &str, ros1: &[u8], cdr: &[u8]) -> M2
where
    M1: DeserializeOwned + Into<M2>,
    M2: DeserializeOwned + PartialEq + Debug,
{
    let want: M2 = msgs::from_bytes::<M1>(ros1).unwrap().into();
    let got: M2 = ros2::from_cdr(cdr).unwrap_or_else(|e| panic!("{topic}: {e}"));
    assert_eq!(got, want, "{topic}");
    got
}

fn episode_metadata(bytes: &[u8]) -> BTreeMap<String, String> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let idx = summary
        .metadata_indexes
        .iter()
        .find(|i| i.name == "episode")
        .expect("an episode metadata record");
    mcap::read::metadata(bytes, idx).unwrap().metadata
}

#[test]
fn a_ros2_log_has_ros2msg_schemas_and_cdr_messages_of_the_converted_ros1_ones() {
    let d = tempfile::tempdir().unwrap();
    let (p1, p2) = (d.path().join("ros1.mcap"), d.path().join("ros2.mcap"));
    let row1 = record(&p1, LogFormat::Ros1);
    let row2 = record(&p2, LogFormat::Ros2);
    assert_eq!(row1, row2, "the same episode twice");
    assert!(!d.path().join("ros2.mcap.partial").exists());
    let (b1, b2) = (std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());

    let header = mcap::read::LinearReader::new(&b2)
        .unwrap()
        .find_map(|r| match r.unwrap() {
            mcap::records::Record::Header(h) => Some(h),
            _ => None,
        })
        .unwrap();
    assert_eq!(header.profile, "ros2");

    let expect: BTreeMap<&str, (String, &str)> = [
        ("/front/scan", ros2_schema::<ros2::LaserScan>()),
        ("/odometry/filtered", ros2_schema::<ros2::Odometry>()),
        ("/tf", ros2_schema::<ros2::TFMessage>()),
        ("/tf_static", ros2_schema::<ros2::TFMessage>()),
        ("/cmd_vel", ros2_schema::<msgs::Twist>()),
        ("/obstacles", ros2_schema::<ros2::MarkerArray>()),
        ("/global_path", ros2_schema::<ros2::Path>()),
        ("/goal", ros2_schema::<ros2::PoseStamped>()),
    ]
    .into();
    let summary = mcap::Summary::read(&b2).unwrap().unwrap();
    assert_eq!(summary.channels.len(), expect.len());
    for c in summary.channels.values() {
        let s = c.schema.as_ref().unwrap();
        let (name, def) = &expect[c.topic.as_str()];
        assert_eq!(s.encoding, "ros2msg", "{}", c.topic);
        assert_eq!(c.message_encoding, "cdr", "{}", c.topic);
        assert_eq!(&s.name, name, "{}", c.topic);
        assert_eq!(std::str::from_utf8(&s.data).unwrap(), *def, "{}", c.topic);
    }
    assert_eq!(
        expect["/front/scan"].0, "sensor_msgs/msg/LaserScan",
        "names as rosbag2 writes them"
    );
    assert!(expect["/front/scan"].1.contains(
        "\n================================================================================\nMSG: std_msgs/Header\n"
    ));

    let (m1, m2) = (messages(&b1), messages(&b2));
    assert_eq!(m1.keys().collect::<Vec<_>>(), m2.keys().collect::<Vec<_>>());
    for (topic, ros1) in &m1 {
        let cdr = &m2[topic];
        assert_eq!(ros1.len(), cdr.len(), "{topic}: message counts");
        for ((t1, a), (t2, b)) in ros1.iter().zip(cdr) {
            assert_eq!(t1, t2, "{topic}: log times");
            let stamp = match topic.as_str() {
                "/front/scan" => Some(same::<msgs::LaserScan, ros2::LaserScan>(topic, a, b).header),
                "/odometry/filtered" => {
                    Some(same::<msgs::Odometry, ros2::Odometry>(topic, a, b).header)
                }
                "/tf" | "/tf_static" => Some(
                    same::<msgs::TFMessage, ros2::TFMessage>(topic, a, b).transforms[0]
                        .header
                        .clone(),
                ),
                "/cmd_vel" => {
                    same::<msgs::Twist, msgs::Twist>(topic, a, b);
                    None
                }
                "/obstacles" => Some(
                    same::<msgs::MarkerArray, ros2::MarkerArray>(topic, a, b).markers[0]
                        .header
                        .clone(),
                ),
                "/global_path" => Some(same::<msgs::Path, ros2::Path>(topic, a, b).header),
                "/goal" => Some(same::<msgs::PoseStamped, ros2::PoseStamped>(topic, a, b).header),
                t => panic!("unexpected topic {t}"),
            };
            if let Some(h) = stamp {
                assert_eq!(h.stamp.to_nanos(), Some(*t2), "{topic}: header stamp");
            }
        }
    }
    assert!(m2["/front/scan"].len() > 10);
    assert_eq!(episode_metadata(&b2), episode_metadata(&b1));
}

fn ros2_schema<T: ros2::Ros2Msg>() -> (String, &'static str) {
    (ros2::type_name::<T>(), T::DEFINITION)
}
