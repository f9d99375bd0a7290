//! The ROS 2 node's own logic (frames, TF, bad input), message by message, without DDS.

use lflh_core::lidar::LidarSpec;
use lflh_core::{Pose2, Twist, Vec2};
use lflh_msgs::ros2::{self as m2, Header, Time};
use lflh_msgs::{Quaternion, Transform, Vector3};
use lflh_planners::{LocalPlanner, Observation};
use lflh_ros::node::{NodeConfig, NodeCore, Trigger, Why};
use lflh_ros2::node::{PlanNodeConfig, Ros2Planner};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The plan a probe was given and the nearest range it saw.
type Seen = Arc<Mutex<(Vec<Vec2>, f32)>>;

/// Records the plan it was given and the nearest range it saw.
struct Probe(Seen);

impl LocalPlanner for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn plan(&mut self, obs: &Observation) -> Twist {
        let nearest = obs
            .scan
            .ranges
            .iter()
            .cloned()
            .fold(f32::INFINITY, f32::min);
        *self.0.lock().unwrap() = (obs.global_path.to_vec(), nearest);
        Twist { v: 0.5, omega: 0.0 }
    }
}

fn stamp(t: f64) -> Time {
    Time::from_nanos(((1000.0 + t) * 1e9) as u64)
}

fn scan(t: f64, frame: &str) -> m2::LaserScan {
    let spec = LidarSpec::default();
    // One return 2 m straight ahead of the LiDAR, nothing else.
    let mut ranges = vec![f32::INFINITY; 720];
    ranges[360] = 2.0;
    m2::LaserScan {
        header: Header {
            stamp: stamp(t),
            frame_id: frame.into(),
        },
        angle_min: spec.angle_min as f32,
        angle_max: spec.angle_max as f32,
        angle_increment: spec.angle_increment() as f32,
        scan_time: 0.02,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        ..Default::default()
    }
}

fn odom(t: f64, x: f64) -> m2::Odometry {
    let mut m = m2::Odometry {
        header: Header {
            stamp: stamp(t),
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        ..Default::default()
    };
    m.pose.pose.position.x = x;
    m.pose.pose.orientation.w = 1.0;
    m
}

fn tf(parent: &str, child: &str, x: f64, y: f64, yaw: f64) -> m2::TFMessage {
    m2::TFMessage {
        transforms: vec![m2::TransformStamped {
            header: Header {
                stamp: stamp(0.0),
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y, z: 0.2 },
                rotation: Quaternion::from_yaw(yaw),
            },
        }],
    }
}

fn plan_in(frame: &str) -> m2::Path {
    let mut p = m2::Path {
        header: Header {
            stamp: stamp(0.0),
            frame_id: frame.into(),
        },
        poses: vec![],
    };
    for k in 0..3 {
        let mut ps = m2::PoseStamped::default();
        ps.pose.position.x = k as f64;
        ps.pose.orientation.w = 1.0;
        p.poses.push(ps);
    }
    p
}

fn node(mount: Option<Pose2>) -> (Ros2Planner, Seen) {
    let seen = Arc::new(Mutex::new((vec![], 0.0)));
    let core = NodeCore::new(
        Box::new(Probe(seen.clone())),
        NodeConfig {
            trigger: Trigger::Odometry,
            ..NodeConfig::default()
        },
    );
    let cfg = PlanNodeConfig {
        lidar_mount: mount,
        ..PlanNodeConfig::default()
    };
    (Ros2Planner::new(core, cfg), seen)
}

fn is_stop(c: &Option<lflh_ros::node::Command>, words: &str) -> bool {
    matches!(c, Some(c) if matches!(&c.why, Why::Stop(w) if w.contains(words)))
}

#[test]
fn a_scan_frame_without_a_transform_stops_until_tf_joins_it() {
    let (mut n, seen) = node(None);
    let now = Instant::now();
    n.on_plan(&plan_in("odom"));
    let c = n.on_scan(&scan(0.0, "laser"), now);
    assert!(
        is_stop(
            &c,
            "no transform from `base_link` to the scan's frame `laser`"
        ),
        "{c:?}"
    );
    assert!(n.on_odom(&odom(0.0, 0.0), now).is_none());
    assert!(
        is_stop(&n.on_tick(now), "no transform"),
        "the ticks say why"
    );
    // The LiDAR mounted 0.3 m behind the base centre and turned round: the return straight
    // ahead of it lies behind the robot, out of the planner's 270° (which looks forward).
    n.on_tf(&tf("base_link", "laser", -0.3, 0.0, std::f64::consts::PI));
    n.on_scan(&scan(0.02, "laser"), now);
    let c = n.on_odom(&odom(0.02, 0.0), now).unwrap();
    assert_eq!(c.why, Why::Planned, "{c:?}");
    assert_eq!(
        seen.lock().unwrap().1,
        30.0,
        "the return behind the robot is unseen"
    );
    // Mounted facing forward at the planner's position: 2 m ahead.
    let (mut n, seen) = node(None);
    n.on_plan(&plan_in("odom"));
    n.on_tf(&tf("base_link", "laser", 0.055, 0.0, 0.0));
    n.on_scan(&scan(0.0, "laser"), now);
    assert_eq!(n.on_odom(&odom(0.0, 0.0), now).unwrap().why, Why::Planned);
    assert!((seen.lock().unwrap().1 - 2.0).abs() < 1e-6);
    assert!(
        n.log
            .iter()
            .any(|(_, l)| l.contains("mapped onto the planner's 720 beams"))
    );
}

#[test]
fn a_plan_in_the_map_frame_is_brought_into_the_odometry_frame() {
    let (mut n, seen) = node(Some(Pose2::new(0.055, 0.0, 0.0)));
    let now = Instant::now();
    n.on_plan(&plan_in("map"));
    n.on_scan(&scan(0.0, "laser"), now);
    let c = n.on_odom(&odom(0.0, 0.0), now);
    assert!(
        is_stop(&c, "no transform from the odometry frame `odom` to `map`"),
        "{c:?}"
    );
    // odom sits at (1, 2) in map, turned by 90°: map's (k, 0) is odom's (-2, 1 - k).
    n.on_tf(&tf("map", "odom", 1.0, 2.0, std::f64::consts::FRAC_PI_2));
    n.on_scan(&scan(0.02, "laser"), now);
    let c = n.on_odom(&odom(0.02, 0.0), now).unwrap();
    assert_eq!(c.why, Why::Planned, "{c:?}");
    let p = seen.lock().unwrap().0.clone();
    for (k, q) in p.iter().enumerate() {
        assert!(
            (q.x + 2.0).abs() < 1e-9 && (q.y - (1.0 - k as f64)).abs() < 1e-9,
            "{p:?}"
        );
    }
}

#[test]
fn bad_odometry_stops_at_once_and_good_odometry_drives_again() {
    let (mut n, _) = node(Some(Pose2::new(0.055, 0.0, 0.0)));
    let now = Instant::now();
    n.on_plan(&plan_in("odom"));
    n.on_scan(&scan(0.0, "laser"), now);
    assert_eq!(n.on_odom(&odom(0.0, 0.0), now).unwrap().why, Why::Planned);
    n.on_scan(&scan(0.05, "laser"), now);
    let c = n.on_odom(&odom(0.05, f64::NAN), now);
    assert!(
        is_stop(&c, "odometry: odometry has non-finite values"),
        "{c:?}"
    );
    n.on_scan(&scan(0.1, "laser"), now);
    assert_eq!(n.on_odom(&odom(0.1, 0.1), now).unwrap().why, Why::Planned);
    // A plan with a NaN: stop until a good plan comes.
    assert!(is_stop(
        &{
            let mut p = plan_in("odom");
            p.poses[1].pose.position.y = f64::NAN;
            n.on_plan(&p)
        },
        "pose 1 of the global plan"
    ));
    n.on_scan(&scan(0.15, "laser"), now);
    assert!(is_stop(&n.on_odom(&odom(0.15, 0.1), now), "plan"));
    n.on_plan(&plan_in("odom"));
    n.on_scan(&scan(0.2, "laser"), now);
    assert_eq!(n.on_odom(&odom(0.2, 0.1), now).unwrap().why, Why::Planned);
}

#[test]
fn markers_show_the_command_rolled_out_and_the_verdict() {
    use lflh_planners::CommandSource;
    use lflh_ros::node::Command;
    let (v, w) = (0.8, 0.5);
    let c = Command {
        twist: Twist { v, omega: w },
        answers: 7,
        why: Why::Planned,
        scan_arrival: None,
        source: Some(CommandSource::NextBest),
        pose: Some(Pose2::new(1.0, 2.0, 0.3)),
    };
    let m = lflh_ros2::node::markers(&c, "odom", Time::from_nanos(7), 2.0);
    assert_eq!(m.markers.len(), 2);
    let line = &m.markers[0];
    assert_eq!(line.kind, m2::Marker::LINE_STRIP);
    assert_eq!(line.header.frame_id, "odom");
    // The end of the strip is where the unicycle's closed-form arc ends after 2 s.
    let end = line.points.last().unwrap();
    let (x, y, yaw) = (1.0, 2.0, 0.3);
    let (ex, ey) = (
        x + v / w * ((yaw + w * 2.0).sin() - yaw.sin()),
        y - v / w * ((yaw + w * 2.0).cos() - yaw.cos()),
    );
    assert!(
        (end.x - ex).abs() < 1e-6 && (end.y - ey).abs() < 1e-6,
        "{end:?} vs ({ex}, {ey})"
    );
    assert!(
        m.markers[1].text.contains("safety layer: next-best"),
        "{}",
        m.markers[1].text
    );
    let stop = lflh_ros2::node::markers(
        &Command {
            pose: Some(Pose2::new(0.0, 0.0, 0.0)),
            ..Command::stop("the newest scan is 0.51 s old".into())
        },
        "odom",
        Time::default(),
        2.0,
    );
    assert!(
        stop.markers[1]
            .text
            .contains("STOP: the newest scan is 0.51 s old")
    );
}
