//! The message types and the episode logs against independent readers: ROS's own Python
//! message classes (`genpy`, Debian's `python3-*-msgs`) for MD5 sums, definitions and bytes,
//! and the `mcap` Python package with `mcap-ros1-support` for the MCAP logs.
//!
//! Skipped (loudly) where those are not installed, unless `LFLH_REQUIRE_FIXTURE_TOOLS` is set
//! (as `.ci/run` does), which makes a missing tool a failure.

use lflh_planners::straight::{StraightConfig, StraightPlanner};
use lflh_planners::{FnFactory, LocalPlanner};
use lflh_ros::msgs::{self, describe};
use lflh_ros::record::McapRecorder;
use lflh_sim::episode::SimConfig;
use lflh_sim::suite::{EpisodeSpec, Suite};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn python_with(modules: &str) -> Option<PathBuf> {
    lflh_core::fixture::python_with(
        modules,
        "install Debian's ros-core, python3-sensor-msgs, python3-nav-msgs, python3-tf2-msgs, \
         python3-visualization-msgs and `pip install mcap mcap-ros1-support` (.ci/run does)",
    )
}

fn run_python(py: &PathBuf, script: &str, input: &str) -> String {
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

#[derive(Serialize)]
struct Case {
    name: &'static str,
    md5: &'static str,
    definition: &'static str,
    hex: String,
}

fn case<T: msgs::RosMsg + Serialize>(sample: &T) -> Case {
    let (name, md5, definition) = describe::<T>();
    let hex = msgs::to_bytes(sample)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Case {
        name,
        md5,
        definition,
        hex,
    }
}

const CHECK_TYPES: &str = r#"
import sys, json, importlib, re
def sections(text):
    out, name, cur = {}, '', []
    for line in text.split('\n'):
        line = line.split('#', 1)[0].strip()
        if line.startswith('====='):
            out[name] = cur; cur = []; continue
        if line.startswith('MSG:'):
            name = line[4:].strip(); continue
        if line:
            cur.append(' '.join(line.replace('=', ' = ').split()).replace(' = ', '='))
    out[name] = cur
    return out
res = []
for c in json.load(sys.stdin):
    pkg, typ = c['name'].split('/')
    cls = getattr(importlib.import_module(pkg + '.msg'), typ)
    msg = cls()
    raw = bytes.fromhex(c['hex'])
    msg.deserialize(raw)
    import io
    buf = io.BytesIO(); msg.serialize(buf)
    mine, theirs = sections(c['definition']), sections(cls._full_text)
    res.append({'name': c['name'], 'md5': cls._md5sum == c['md5'], 'theirs_md5': cls._md5sum,
                'definition': mine == theirs, 'mine': mine, 'theirs': theirs,
                'bytes': buf.getvalue() == raw})
print(json.dumps(res))
"#;

#[test]
fn md5_sums_definitions_and_bytes_match_ros_python_classes() {
    let Some(py) = python_with(
        "genpy, std_msgs.msg, sensor_msgs.msg, nav_msgs.msg, geometry_msgs.msg, tf2_msgs.msg, rosgraph_msgs.msg, visualization_msgs.msg",
    ) else {
        return;
    };
    let mut scan = msgs::LaserScan {
        angle_min: -2.3,
        angle_max: 2.3,
        angle_increment: 0.01,
        ranges: vec![1.0, f32::INFINITY, 2.5],
        intensities: vec![3.0],
        ..Default::default()
    };
    scan.header.frame_id = "front_laser".into();
    scan.header.stamp = msgs::Time { secs: 17, nsecs: 5 };
    let mut odom = msgs::Odometry::default();
    odom.pose.pose.position.x = 1.25;
    odom.pose.covariance.0[35] = 0.5;
    odom.child_frame_id = "base_link".into();
    let path = lflh_ros::convert::path_msg(
        &[
            lflh_core::Vec2::new(0.0, 1.0),
            lflh_core::Vec2::new(2.0, 3.0),
        ],
        msgs::Header::default(),
    );
    let markers = msgs::MarkerArray {
        markers: vec![msgs::Marker {
            kind: msgs::Marker::LINE_LIST,
            points: vec![msgs::Point::default(); 2],
            frame_locked: true,
            text: "x".into(),
            ..Default::default()
        }],
    };
    let tf = msgs::TFMessage {
        transforms: vec![msgs::TransformStamped::default()],
    };
    let cases = vec![
        case(&msgs::Header::default()),
        case(&scan),
        case(&odom),
        case(&path),
        case(&msgs::Twist::default()),
        case(&msgs::TwistStamped::default()),
        case(&msgs::PoseStamped::default()),
        case(&tf),
        case(&msgs::Clock::default()),
        case(&markers),
    ];
    let out = run_python(&py, CHECK_TYPES, &serde_json::to_string(&cases).unwrap());
    let res: Vec<serde_json::Value> = serde_json::from_str(&out).unwrap();
    assert_eq!(res.len(), cases.len());
    for r in res {
        let name = r["name"].as_str().unwrap();
        assert!(
            r["md5"].as_bool().unwrap(),
            "{name}: ROS says md5 {}",
            r["theirs_md5"]
        );
        assert!(
            r["definition"].as_bool().unwrap(),
            "{name}: definitions differ\nmine:   {}\ntheirs: {}",
            r["mine"],
            r["theirs"]
        );
        assert!(
            r["bytes"].as_bool().unwrap(),
            "{name}: genpy re-serialises other bytes"
        );
    }
}

const MAKE_BYTES: &str = r#"
import sys, io
from sensor_msgs.msg import LaserScan
from nav_msgs.msg import Odometry
s = LaserScan(); s.header.seq = 3; s.header.stamp.secs = 9; s.header.stamp.nsecs = 7
s.header.frame_id = 'laser'; s.angle_min = -1.5; s.angle_increment = 0.25; s.range_max = 10.0
s.ranges = [0.5, float('inf'), float('nan'), 4.0]
o = Odometry(); o.header.frame_id = 'odom'; o.child_frame_id = 'base'
o.pose.pose.position.x = 2.0; o.pose.pose.orientation.z = 0.7071067811865476
o.pose.pose.orientation.w = 0.7071067811865476; o.twist.twist.linear.x = 0.8
o.twist.twist.angular.z = -0.4; o.pose.covariance = [float(k) for k in range(36)]
for m in (s, o):
    b = io.BytesIO(); m.serialize(b); print(b.getvalue().hex())
"#;

#[test]
fn bytes_from_ros_python_decode_here() {
    let Some(py) = python_with("genpy, sensor_msgs.msg, nav_msgs.msg") else {
        return;
    };
    let out = run_python(&py, MAKE_BYTES, "");
    let lines: Vec<Vec<u8>> = out
        .lines()
        .map(|l| {
            (0..l.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&l[i..i + 2], 16).unwrap())
                .collect()
        })
        .collect();
    let s: msgs::LaserScan = msgs::from_bytes(&lines[0]).unwrap();
    assert_eq!(s.header.seq, 3);
    assert_eq!(s.header.stamp, msgs::Time { secs: 9, nsecs: 7 });
    assert_eq!(s.header.frame_id, "laser");
    assert_eq!(
        (s.angle_min, s.angle_increment, s.range_max),
        (-1.5, 0.25, 10.0)
    );
    assert_eq!(s.ranges[0], 0.5);
    assert!(s.ranges[1].is_infinite() && s.ranges[2].is_nan());
    let o: msgs::Odometry = msgs::from_bytes(&lines[1]).unwrap();
    let odom = lflh_ros::convert::odom_from_msg(&o).unwrap();
    assert_eq!(odom.pose.x, 2.0);
    assert!((odom.pose.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    assert_eq!((odom.twist.v, odom.twist.omega), (0.8, -0.4));
    assert_eq!(o.pose.covariance.0[35], 35.0);
    assert_eq!(o.child_frame_id, "base");
}

/// Records counts and a few values of what it was shown, to compare with the reader's.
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

const READ_MCAP: &str = r#"
import sys, json, collections, math
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory
counts = collections.Counter(); schemas = {}; first_scan = None; last_pose = None; markers = 0
with open(sys.stdin.read().strip(), 'rb') as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, m in r.iter_decoded_messages(log_time_order=True):
        counts[channel.topic] += 1
        schemas[channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
        if channel.topic == '/front/scan' and first_scan is None:
            first_scan = [x if math.isfinite(x) else -1.0 for x in m.ranges]
        if channel.topic == '/odometry/filtered':
            q = m.pose.pose.orientation
            last_pose = [m.pose.pose.position.x, m.pose.pose.position.y, math.atan2(2*q.w*q.z, 1 - 2*q.z*q.z)]
        if channel.topic == '/obstacles':
            markers = max(markers, len(m.markers))
    meta = {x.name: dict(x.metadata) for x in r.iter_metadata()}
print(json.dumps({'counts': counts, 'schemas': schemas, 'first_scan': first_scan,
                  'last_pose': last_pose, 'markers': markers, 'meta': meta}))
"#;

#[test]
fn episode_logs_read_back_with_the_mcap_python_package() {
    let Some(py) = python_with("mcap, mcap_ros1.decoder") else {
        return;
    };
    let suite = Suite::dynabarn_worlds(
        vec![lflh_sim::bundle::world(lflh_sim::bundle::WorldSet::A, 3).unwrap()],
        Default::default(),
        &Default::default(),
    )
    .unwrap();
    let sim = SimConfig::default();
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("ep.mcap");
    let mut rec = McapRecorder::create(&path, &sim).unwrap();
    let factory = FnFactory::new("straight", || {
        Box::new(StraightPlanner::new(StraightConfig::default())) as Box<dyn LocalPlanner>
    });
    let mut tap = Tap {
        inner: &mut rec,
        scans: 0,
        first_scan: vec![],
        last_pose: None,
    };
    let (row, _) = suite
        .run_one_observed(
            EpisodeSpec { world: 0, trial: 0 },
            &factory,
            &sim,
            0,
            Some(&mut tap),
        )
        .unwrap();
    assert!(path.exists() && !d.path().join("ep.mcap.partial").exists());
    let out = run_python(&py, READ_MCAP, path.to_str().unwrap());
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        v["counts"]["/front/scan"].as_u64().unwrap() as usize,
        tap.scans
    );
    assert_eq!(
        v["counts"]["/odometry/filtered"].as_u64().unwrap() as usize,
        tap.scans
    );
    assert_eq!(v["counts"]["/global_path"], 1);
    let steps = (row.time_s / 0.05).round() as u64;
    let cmds = v["counts"]["/cmd_vel"].as_u64().unwrap();
    assert!(
        cmds + 1 >= steps && cmds <= steps + 1,
        "{cmds} commands in {steps} control steps"
    );
    assert!(v["markers"].as_u64().unwrap() > 1);
    assert_eq!(
        v["schemas"]["/obstacles"],
        serde_json::json!(["visualization_msgs/MarkerArray", "ros1msg", "ros1"])
    );
    let first: Vec<f32> = tap
        .first_scan
        .iter()
        .map(|&r| {
            if r >= sim.lidar.range_max as f32 {
                -1.0
            } else {
                r
            }
        })
        .collect();
    let theirs: Vec<f32> = v["first_scan"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    assert_eq!(theirs, first);
    let lp = tap.last_pose.unwrap();
    let p = v["last_pose"].as_array().unwrap();
    assert!((p[0].as_f64().unwrap() - lp.x).abs() < 1e-12);
    assert!((p[1].as_f64().unwrap() - lp.y).abs() < 1e-12);
    assert!(lflh_core::wrap_angle(p[2].as_f64().unwrap() - lp.yaw).abs() < 1e-9);
    assert_eq!(v["meta"]["episode"]["outcome"], row.outcome.name());
    assert_eq!(v["meta"]["episode"]["world"], "world_3");
}
