//! The node's logic message by message, with a planner that records what it was shown.

use lflh_core::lidar::{LidarSpec, Scan};
use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::{LocalPlanner, Observation, Odometry};
use lflh_ros::convert::{header, odom_msg, path_msg};
use lflh_ros::msgs::{self, LaserScan, Time};
use lflh_ros::node::{NodeConfig, NodeCore, Trigger, Why};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Default)]
struct Seen {
    scans: Vec<f64>,
    plans: Vec<(f64, f64, usize)>,
    resets: usize,
}

/// Answers v = time of the observation, so tests can tell which inputs it planned on.
struct Probe {
    seen: Arc<Mutex<Seen>>,
    fail: Option<&'static str>,
}

impl LocalPlanner for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn reset(&mut self) {
        self.seen.lock().unwrap().resets += 1;
    }
    fn on_scan(&mut self, scan: &Scan) {
        self.seen.lock().unwrap().scans.push(scan.stamp);
    }
    fn plan(&mut self, obs: &Observation) -> Twist {
        match self.fail {
            Some("nan") => {
                return Twist {
                    v: f64::NAN,
                    omega: 0.0,
                };
            }
            Some(m) => panic!("{m}"),
            None => {}
        }
        self.seen
            .lock()
            .unwrap()
            .plans
            .push((obs.time, obs.scan.stamp, obs.global_path.len()));
        Twist {
            v: obs.time,
            omega: obs.scan.stamp,
        }
    }
}

const EPOCH: Time = Time {
    secs: 1000,
    nsecs: 0,
};

fn scan_at(t: f64) -> LaserScan {
    let spec = LidarSpec::default();
    LaserScan {
        header: header(EPOCH, t, "front_laser"),
        angle_min: spec.angle_min as f32,
        angle_max: spec.angle_max as f32,
        angle_increment: spec.angle_increment() as f32,
        scan_time: 0.02,
        range_min: 0.1,
        range_max: 30.0,
        ranges: vec![3.0; 720],
        ..Default::default()
    }
}

fn odom_at(t: f64) -> msgs::Odometry {
    odom_msg(
        &Odometry {
            pose: Pose2::new(t, 0.0, 0.0),
            twist: Twist::ZERO,
        },
        header(EPOCH, t, "odom"),
        "base_link",
    )
}

fn path() -> msgs::Path {
    path_msg(
        &[Vec2::new(0.0, 0.0), Vec2::new(5.0, 0.0)],
        header(EPOCH, 0.0, "odom"),
    )
}

fn node(trigger: Trigger, fail: Option<&'static str>) -> (NodeCore, Arc<Mutex<Seen>>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let p = Probe {
        seen: seen.clone(),
        fail,
    };
    let cfg = NodeConfig {
        trigger,
        scan_wait: 0.1,
        ..NodeConfig::default()
    };
    (NodeCore::new(Box::new(p), cfg), seen)
}

fn ms(t0: Instant, ms: u64) -> Instant {
    t0 + Duration::from_millis(ms)
}

#[test]
fn odometry_trigger_plans_once_per_control_step_on_the_scan_before_it() {
    let (mut n, seen) = node(Trigger::Odometry, None);
    let t0 = Instant::now();
    n.on_path(&path());
    // The in-process order: scans at 0.00, 0.02, 0.04; odometry at 0.00 and 0.05.
    assert!(n.on_scan(&scan_at(0.0), ms(t0, 0)).unwrap().is_none());
    let c = n.on_odom(&odom_at(0.0), ms(t0, 1)).unwrap().unwrap();
    assert_eq!(c.why, Why::Planned);
    assert_eq!(c.answers, EPOCH.to_nanos());
    n.on_scan(&scan_at(0.02), ms(t0, 2)).unwrap();
    // Odometry at 0.05 overtakes the scan at 0.04: the node waits for it.
    assert!(n.on_odom(&odom_at(0.05), ms(t0, 3)).unwrap().is_none());
    let c = n.on_scan(&scan_at(0.04), ms(t0, 4)).unwrap().unwrap();
    assert_eq!(c.why, Why::Planned);
    assert!((c.twist.v - 0.05).abs() < 1e-12 && (c.twist.omega - 0.04).abs() < 1e-12);
    // The same odometry again (a re-send) is answered from the cache.
    let c = n.on_odom(&odom_at(0.05), ms(t0, 5)).unwrap().unwrap();
    assert_eq!(c.why, Why::Repeated);
    // A re-sent scan is not shown to the planner twice.
    assert!(n.on_scan(&scan_at(0.04), ms(t0, 6)).unwrap().is_none());
    let s = seen.lock().unwrap();
    assert_eq!(s.plans.len(), 2);
    assert_eq!(s.scans.len(), 3);
    assert_eq!(s.plans[0], (0.0, 0.0, 2));
}

#[test]
fn a_missing_scan_is_waited_for_only_so_long() {
    let (mut n, seen) = node(Trigger::Odometry, None);
    let t0 = Instant::now();
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), ms(t0, 0)).unwrap();
    n.on_odom(&odom_at(0.0), ms(t0, 0)).unwrap().unwrap();
    assert!(n.on_odom(&odom_at(0.05), ms(t0, 10)).unwrap().is_none());
    assert!(n.on_tick(ms(t0, 50)).is_none());
    let c = n.on_tick(ms(t0, 120)).unwrap();
    assert_eq!(c.why, Why::Planned);
    assert_eq!(c.twist.omega, 0.0); // planned on the scan at 0.00
    assert!(n.notes.iter().any(|m| m.contains("did not arrive")));
    assert_eq!(seen.lock().unwrap().plans.len(), 2);
}

#[test]
fn stale_inputs_stop_the_robot_within_the_limit() {
    let (mut n, _) = node(Trigger::Timer, None);
    let t0 = Instant::now();
    let c = n.on_tick(t0).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("no scan")),
        "{c:?}"
    );
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), ms(t0, 0)).unwrap();
    let c = n.on_tick(ms(t0, 10)).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("no odometry")),
        "{c:?}"
    );
    // Fresh data at 20 Hz: the planner drives.
    let mut t = 0;
    for k in 1..=20u64 {
        t = k * 50;
        n.on_scan(&scan_at(k as f64 * 0.05), ms(t0, t)).unwrap();
        n.on_odom(&odom_at(k as f64 * 0.05), ms(t0, t)).unwrap();
        let c = n.on_tick(ms(t0, t + 5)).unwrap();
        assert_eq!(c.why, Why::Planned, "tick {k}");
    }
    // The scan stops; odometry goes on. Ticks every 50 ms until the stop.
    let mut stopped_at = None;
    for k in 1..=20u64 {
        let now = t + k * 50;
        n.on_odom(&odom_at((t + k * 50) as f64 / 1000.0), ms(t0, now))
            .unwrap();
        let c = n.on_tick(ms(t0, now)).unwrap();
        if let Why::Stop(w) = &c.why {
            assert!(w.contains("scan is"), "{w}");
            assert_eq!(c.twist, Twist::ZERO);
            stopped_at.get_or_insert(k * 50);
        } else {
            assert!(stopped_at.is_none(), "drove again after a stop");
        }
    }
    let after = stopped_at.expect("the node stopped the robot");
    assert!(
        (500..=550).contains(&after),
        "stopped {after} ms after the last scan"
    );
    // Stale odometry stops it as well.
    let (mut n, _) = node(Trigger::Timer, None);
    n.on_path(&path());
    n.on_odom(&odom_at(0.0), t0).unwrap();
    for k in 0..12u64 {
        n.on_scan(&scan_at(k as f64 * 0.05), ms(t0, k * 50))
            .unwrap();
    }
    let c = n.on_tick(ms(t0, 560)).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("odometry is")),
        "{c:?}"
    );
}

#[test]
fn no_plan_no_drive_and_frame_mismatch_is_reported() {
    let (mut n, _) = node(Trigger::Timer, None);
    let t0 = Instant::now();
    n.on_scan(&scan_at(0.0), t0).unwrap();
    n.on_odom(&odom_at(0.0), t0).unwrap();
    let c = n.on_tick(t0).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("global plan")),
        "{c:?}"
    );
    let mut p = path();
    p.header.frame_id = "map".into();
    n.on_path(&p);
    assert!(
        n.notes
            .iter()
            .any(|m| m.contains("`map`") && m.contains("`odom`"))
    );
    assert_eq!(n.on_tick(t0).unwrap().why, Why::Planned);
}

#[test]
fn time_going_backwards_resets_the_planner() {
    let (mut n, seen) = node(Trigger::Timer, None);
    let t0 = Instant::now();
    n.on_path(&path());
    n.on_scan(&scan_at(10.0), t0).unwrap();
    n.on_odom(&odom_at(10.0), t0).unwrap();
    assert_eq!(n.on_tick(t0).unwrap().twist.v, 0.0); // time is relative to the first stamp
    n.on_scan(&scan_at(10.5), t0).unwrap();
    n.on_odom(&odom_at(10.5), t0).unwrap();
    assert!((n.on_tick(t0).unwrap().twist.v - 0.5).abs() < 1e-12);
    // A restarted simulation: stamps back to 2 s.
    n.on_scan(&scan_at(2.0), t0).unwrap();
    n.on_odom(&odom_at(2.0), t0).unwrap();
    assert_eq!(n.on_tick(t0).unwrap().twist.v, 0.0);
    assert!(seen.lock().unwrap().resets >= 1);
    assert!(n.notes.iter().any(|m| m.contains("resetting")));
}

#[test]
fn bad_planner_output_stops_and_a_panic_is_fatal() {
    let (mut n, _) = node(Trigger::Timer, Some("nan"));
    let t0 = Instant::now();
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), t0).unwrap();
    n.on_odom(&odom_at(0.0), t0).unwrap();
    let c = n.on_tick(t0).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("non-finite")),
        "{c:?}"
    );
    assert!(n.fatal.is_none());
    let (mut n, _) = node(Trigger::Timer, Some("weights went missing"));
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), t0).unwrap();
    n.on_odom(&odom_at(0.0), t0).unwrap();
    let c = n.on_tick(t0).unwrap();
    assert_eq!(c.twist, Twist::ZERO);
    assert!(n.fatal.as_deref().unwrap().contains("weights went missing"));
}

#[test]
fn bad_messages_are_refused_with_reasons() {
    let (mut n, _) = node(Trigger::Timer, None);
    let t0 = Instant::now();
    let mut s = scan_at(0.0);
    s.ranges.clear();
    assert!(
        n.on_scan(&s, t0)
            .unwrap_err()
            .to_string()
            .contains("no ranges")
    );
    let mut o = odom_at(0.0);
    o.pose.pose.position.y = f64::INFINITY;
    assert!(
        n.on_odom(&o, t0)
            .unwrap_err()
            .to_string()
            .contains("non-finite")
    );
    // Nothing usable arrived: still stopped.
    assert!(matches!(n.on_tick(t0).unwrap().why, Why::Stop(_)));
}

#[test]
fn the_watchdog_stops_the_moment_inputs_go_stale_and_once() {
    let (mut n, _) = node(Trigger::Timer, None);
    let t0 = Instant::now();
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), t0).unwrap();
    n.on_odom(&odom_at(0.0), t0).unwrap();
    for k in 0..=50u64 {
        assert!(n.on_watchdog(ms(t0, k * 10)).is_none(), "at {} ms", k * 10);
    }
    let c = n.on_watchdog(ms(t0, 510)).unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("0.51 s old")),
        "{c:?}"
    );
    assert!(n.on_watchdog(ms(t0, 520)).is_none());
    // The control tick keeps repeating the stop.
    assert!(matches!(n.on_tick(ms(t0, 530)).unwrap().why, Why::Stop(_)));
    // Fresh data again: driving, and a later staleness stops again.
    n.on_scan(&scan_at(1.0), ms(t0, 1000)).unwrap();
    n.on_odom(&odom_at(1.0), ms(t0, 1000)).unwrap();
    assert!(n.on_watchdog(ms(t0, 1000)).is_none());
    assert_eq!(n.on_tick(ms(t0, 1001)).unwrap().why, Why::Planned);
    assert!(n.on_watchdog(ms(t0, 1600)).is_some());
}

#[test]
fn a_resent_step_is_answered_once_the_plan_is_in() {
    // Lock-step start-up: the first step arrives before the latched plan; the simulator
    // re-sends it 0.6 s later, by which time the scan would be stale were a re-sent scan not
    // taken as a sign of life.
    let (mut n, seen) = node(Trigger::Odometry, None);
    let t0 = Instant::now();
    n.on_scan(&scan_at(0.0), t0).unwrap();
    let c = n.on_odom(&odom_at(0.0), t0).unwrap().unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("global plan")),
        "{c:?}"
    );
    assert_eq!(c.answers, 0, "a stop must not answer the step");
    n.on_path(&path());
    assert!(n.on_scan(&scan_at(0.0), ms(t0, 600)).unwrap().is_none());
    let c = n.on_odom(&odom_at(0.0), ms(t0, 601)).unwrap().unwrap();
    assert_eq!(c.why, Why::Planned);
    assert_eq!(c.answers, EPOCH.to_nanos());
    let s = seen.lock().unwrap();
    assert_eq!((s.scans.len(), s.plans.len()), (1, 1));
}

/// A simulator that starts the next episode with its clock set back (as `ros2 sim` does):
/// the plan of the episode that ended must not steer the first step of the next one, and
/// the next episode's plan, wherever it arrives among the first messages, is kept.
#[test]
fn a_plan_from_the_timeline_that_ended_is_dropped_on_a_restart() {
    let (mut n, seen) = node(Trigger::Odometry, None);
    let t0 = Instant::now();
    let late = |t: f64| Time::from_nanos(EPOCH.to_nanos() + (t * 1e9) as u64);
    // Episode 1 at EPOCH + 100 s, with its plan.
    let mut p1 = path();
    p1.header.stamp = late(100.0);
    n.on_path(&p1);
    let mut s = scan_at(0.0);
    s.header.stamp = late(100.0);
    let mut o = odom_at(0.0);
    o.header.stamp = late(100.0);
    n.on_scan(&s, t0).unwrap();
    assert_eq!(n.on_odom(&o, t0).unwrap().unwrap().why, Why::Planned);
    // Episode 2 starts at EPOCH: its first scan and odometry come before its plan.
    n.on_scan(&scan_at(0.0), ms(t0, 10)).unwrap();
    let c = n.on_odom(&odom_at(0.0), ms(t0, 10)).unwrap().unwrap();
    assert!(
        matches!(&c.why, Why::Stop(w) if w.contains("global plan")),
        "planned on the old plan: {c:?}"
    );
    assert_eq!(n.restarts().0, 1);
    // Its plan arrives; the re-sent step is answered.
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), ms(t0, 600)).unwrap();
    assert_eq!(
        n.on_odom(&odom_at(0.0), ms(t0, 601)).unwrap().unwrap().why,
        Why::Planned
    );
    // A plan stamped at the new origin that comes before the new episode's first messages
    // is kept through the restart.
    let (mut n, _) = node(Trigger::Odometry, None);
    n.on_path(&p1);
    n.on_scan(&s, t0).unwrap();
    n.on_odom(&o, t0).unwrap();
    n.on_path(&path());
    n.on_scan(&scan_at(0.0), ms(t0, 10)).unwrap();
    assert_eq!(
        n.on_odom(&odom_at(0.0), ms(t0, 10)).unwrap().unwrap().why,
        Why::Planned,
        "the new episode's plan, come first, was dropped"
    );
    assert!(seen.lock().unwrap().resets >= 1);
}
