//! ROS 2 episode logs against two independent readers: the `mcap` Python package with
//! `mcap-ros2-support` (what Foxglove's decoding follows) and `rosbags` (its rosbag2 reader,
//! with the types registered from the file's own schemas and its CDR deserialiser). Both must
//! decode every channel, see as many messages per topic as the ROS 1 log of the same episode,
//! and read back the scans, the odometry and the header stamps the recorder was given.
//!
//! Skipped (loudly) where those are not installed, unless `LFLH_REQUIRE_FIXTURE_TOOLS` is set
//! (as `.ci/run` does), which makes a missing tool a failure.

use lflh_planners::straight::{StraightConfig, StraightPlanner};
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_ros::msgs;
use lflh_ros::record::{LogFormat, McapRecorder};
use lflh_sim::episode::SimConfig;
use lflh_sim::suite::{EpisodeSpec, Suite};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn python_with(modules: &str) -> Option<PathBuf> {
    lflh_core::fixture::python_with(
        modules,
        "`pip install mcap mcap-ros2-support rosbags` (.ci/run does)",
    )
}

fn run_python(py: &Path, script: &str, input: &str) -> String {
    let mut child = Command::new(py)
        .args(["-c", script])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "python failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Records what the recorder was shown: scan count, the first scan, the last pose.
struct Tap<'a> {
    inner: &'a mut McapRecorder,
    scans: usize,
    first_scan: Vec<f32>,
    last_pose: Option<lflh_core::Pose2>,
}

impl lflh_sim::episode::EpisodeObserver for Tap<'_> {
    fn on_step(
        &mut self,
        time: f64,
        robot: &lflh_core::RobotState,
        world: &lflh_sim::world::World,
        cmd: lflh_core::Twist,
    ) {
        self.inner.on_step(time, robot, world, cmd);
    }
    fn on_scan(&mut self, scan: &lflh_core::Scan, robot: &lflh_core::RobotState) {
        if self.scans == 0 {
            self.first_scan = scan.ranges.clone();
        }
        self.scans += 1;
        self.last_pose = Some(robot.pose);
        self.inner.on_scan(scan, robot);
    }
    fn finish(
        &mut self,
        row: &lflh_sim::suite::EpisodeRow,
        result: &lflh_sim::episode::EpisodeResult,
    ) -> Result<(), lflh_sim::SimError> {
        self.inner.finish(row, result)
    }
}

/// Reads the log named on stdin with both readers; prints, per reader, what each topic held:
/// message count, log times and header stamps (ns), and the first scan, its angles and the last
/// odometry pose. Non-finite ranges are written as -1 (JSON has no infinity).
const READ_BOTH: &str = r#"
import sys, json, math, pathlib
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

def stamp(topic, m):
    h = None
    if topic in ('/front/scan', '/odometry/filtered', '/global_path', '/goal'):
        h = m.header
    elif topic in ('/tf', '/tf_static'):
        h = m.transforms[0].header
    elif topic == '/obstacles':
        h = m.markers[0].header
    return None if h is None else int(h.stamp.sec) * 1000000000 + int(h.stamp.nanosec)

class Seen:
    def __init__(self):
        self.topics = {}; self.first_scan = None; self.angles = None; self.last_pose = None
        self.markers = 0; self.schemas = {}
    def add(self, topic, t, m):
        e = self.topics.setdefault(topic, {'count': 0, 'log_times': [], 'stamps': []})
        e['count'] += 1; e['log_times'].append(int(t))
        s = stamp(topic, m)
        if s is not None:
            e['stamps'].append(s)
        if topic == '/front/scan' and self.first_scan is None:
            self.first_scan = [float(x) if math.isfinite(x) else -1.0 for x in m.ranges]
            self.angles = [float(x) for x in (m.angle_min, m.angle_max, m.angle_increment,
                                              m.range_min, m.range_max)]
        if topic == '/odometry/filtered':
            p = m.pose.pose; q = p.orientation
            self.last_pose = [float(p.position.x), float(p.position.y),
                              math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))]
        if topic == '/obstacles':
            self.markers = max(self.markers, len(m.markers))
    def out(self):
        return {'topics': self.topics, 'first_scan': self.first_scan, 'angles': self.angles,
                'last_pose': self.last_pose, 'markers': self.markers, 'schemas': self.schemas}

path = sys.stdin.read().strip()
a = Seen()
with open(path, 'rb') as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    profile = r.get_header().profile
    for schema, channel, message, m in r.iter_decoded_messages(log_time_order=False):
        a.schemas[channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
        a.add(channel.topic, message.log_time, m)
    meta = {x.name: dict(x.metadata) for x in r.iter_metadata()}

b = Seen()
with Reader(pathlib.Path(path)) as r:
    store = get_typestore(Stores.EMPTY)
    types = {}
    for c in r.connections:
        types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
    store.register(types)
    for c in r.connections:
        b.schemas[c.topic] = [c.msgtype, c.msgdef.format.name, c.ext.serialization_format]
    for c, t, raw in r.messages():
        b.add(c.topic, t, store.deserialize_cdr(raw, c.msgtype))
print(json.dumps({'profile': profile, 'meta': meta, 'mcap': a.out(), 'rosbags': b.out()}))
"#;

/// Per topic of a ROS 1 log: (log times, header stamps) in ns.
type Times = BTreeMap<String, (Vec<u64>, Vec<u64>)>;

fn ros1_times(bytes: &[u8]) -> Times {
    let mut out: Times = BTreeMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let d = &m.data;
        let h = match m.channel.topic.as_str() {
            "/front/scan" => Some(msgs::from_bytes::<msgs::LaserScan>(d).unwrap().header),
            "/odometry/filtered" => Some(msgs::from_bytes::<msgs::Odometry>(d).unwrap().header),
            "/global_path" => Some(msgs::from_bytes::<msgs::Path>(d).unwrap().header),
            "/goal" => Some(msgs::from_bytes::<msgs::PoseStamped>(d).unwrap().header),
            "/tf" | "/tf_static" => Some(
                msgs::from_bytes::<msgs::TFMessage>(d).unwrap().transforms[0]
                    .header
                    .clone(),
            ),
            "/obstacles" => Some(
                msgs::from_bytes::<msgs::MarkerArray>(d).unwrap().markers[0]
                    .header
                    .clone(),
            ),
            _ => None,
        };
        let e = out.entry(m.channel.topic.clone()).or_default();
        e.0.push(m.log_time);
        if let Some(h) = h {
            e.1.push(h.stamp.to_nanos());
        }
    }
    out
}

fn nums(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn ints(v: &serde_json::Value) -> Vec<u64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect()
}

#[test]
fn ros2_episode_logs_read_back_with_mcap_ros2_and_rosbags() {
    let Some(py) = python_with("mcap, mcap_ros2.decoder, rosbags.rosbag2, rosbags.typesys") else {
        return;
    };
    let suite = Suite::dynabarn_worlds(
        vec![lflh_sim::bundle::world(lflh_sim::bundle::WorldSet::A, 3).unwrap()],
        Default::default(),
        &Default::default(),
    )
    .unwrap();
    let sim = SimConfig::default();
    let factory = FnFactory::new("straight", || {
        Box::new(StraightPlanner::new(StraightConfig::default())) as Box<dyn LocalPlanner>
    });
    let d = tempfile::tempdir().unwrap();
    let spec = EpisodeSpec { world: 0, trial: 0 };

    // The same episode as a ROS 1 log, the reference for counts and times.
    let p1 = d.path().join("ros1.mcap");
    let mut rec1 = McapRecorder::create(&p1, &sim).unwrap();
    let (row1, _) = suite
        .run_one_observed(spec, &factory, &sim, 0, Some(&mut rec1))
        .unwrap();
    let want = ros1_times(&std::fs::read(&p1).unwrap());

    let path = d.path().join("ep.mcap");
    let mut rec = McapRecorder::create_with(&path, &sim, LogFormat::Ros2).unwrap();
    let mut tap = Tap {
        inner: &mut rec,
        scans: 0,
        first_scan: vec![],
        last_pose: None,
    };
    let (row, _) = suite
        .run_one_observed(spec, &factory, &sim, 0, Some(&mut tap))
        .unwrap();
    assert_eq!(row, row1);
    assert!(path.exists() && !d.path().join("ep.mcap.partial").exists());

    let out = run_python(&py, READ_BOTH, path.to_str().unwrap());
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["profile"], "ros2");
    assert_eq!(v["meta"]["episode"]["outcome"], row.outcome.name());
    assert_eq!(v["meta"]["episode"]["world"], "world_3");
    assert_eq!(v["meta"]["episode"]["trial"], "0");

    let first: Vec<f64> = tap
        .first_scan
        .iter()
        .map(|&r| {
            if r >= sim.lidar.range_max as f32 {
                -1.0
            } else {
                r as f64
            }
        })
        .collect();
    let l = &sim.lidar;
    let angles = [
        l.angle_min as f32,
        l.angle_max as f32,
        l.angle_increment() as f32,
        l.range_min as f32,
        l.range_max as f32,
    ]
    .map(|x| x as f64)
    .to_vec();
    let types: BTreeMap<&str, &str> = [
        ("/front/scan", "sensor_msgs/msg/LaserScan"),
        ("/odometry/filtered", "nav_msgs/msg/Odometry"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/tf_static", "tf2_msgs/msg/TFMessage"),
        ("/cmd_vel", "geometry_msgs/msg/Twist"),
        ("/obstacles", "visualization_msgs/msg/MarkerArray"),
        ("/global_path", "nav_msgs/msg/Path"),
        ("/goal", "geometry_msgs/msg/PoseStamped"),
    ]
    .into();
    for reader in ["mcap", "rosbags"] {
        let r = &v[reader];
        let topics = r["topics"].as_object().unwrap();
        assert_eq!(
            topics.keys().map(String::as_str).collect::<Vec<_>>(),
            want.keys().map(String::as_str).collect::<Vec<_>>(),
            "{reader}: every channel decodes"
        );
        for (topic, (log_times, stamps)) in &want {
            let t = &topics[topic];
            assert_eq!(
                t["count"].as_u64().unwrap() as usize,
                log_times.len(),
                "{reader} {topic}: count"
            );
            assert_eq!(&ints(&t["log_times"]), log_times, "{reader} {topic}");
            assert_eq!(
                &ints(&t["stamps"]),
                stamps,
                "{reader} {topic}: header stamps"
            );
            let (name, enc, msg_enc) = match reader {
                "mcap" => (types[topic.as_str()], "ros2msg", "cdr"),
                _ => (types[topic.as_str()], "MSG", "cdr"),
            };
            assert_eq!(
                r["schemas"][topic],
                serde_json::json!([name, enc, msg_enc]),
                "{reader} {topic}"
            );
        }
        assert_eq!(
            topics["/front/scan"]["count"].as_u64().unwrap() as usize,
            tap.scans,
            "{reader}"
        );
        assert_eq!(nums(&r["first_scan"]), first, "{reader}: first scan");
        assert_eq!(nums(&r["angles"]), angles, "{reader}: scan angles");
        let lp = tap.last_pose.unwrap();
        let p = nums(&r["last_pose"]);
        assert!((p[0] - lp.x).abs() < 1e-12, "{reader}: {p:?} vs {lp:?}");
        assert!((p[1] - lp.y).abs() < 1e-12, "{reader}: {p:?} vs {lp:?}");
        assert!(
            lflh_core::wrap_angle(p[2] - lp.yaw).abs() < 1e-9,
            "{reader}"
        );
        assert!(r["markers"].as_u64().unwrap() > 1, "{reader}");
    }
    // Header stamps are the simulated seconds, to the nanosecond, and the log times.
    let scans = &want["/front/scan"];
    assert_eq!(scans.0, scans.1);
    assert!(
        scans
            .0
            .windows(2)
            .all(|w| (w[1] - w[0]).abs_diff(20_000_000) <= 1)
    );
}
