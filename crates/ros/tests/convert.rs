//! Scan resampling and message conversions against brute force and hand-computed layouts.

use lflh_core::lidar::LidarSpec;
use lflh_core::rng::rng_for;
use lflh_core::{Pose2, Twist, Vec2};
use lflh_planners::Odometry;
use lflh_ros::convert::*;
use lflh_ros::msgs::{self, Header, LaserScan, Quaternion};
use rand::RngExt;

fn scan_of(angle_min: f64, inc: f64, ranges: Vec<f32>) -> LaserScan {
    LaserScan {
        angle_min: angle_min as f32,
        angle_max: (angle_min + inc * (ranges.len() as f64 - 1.0)) as f32,
        angle_increment: inc as f32,
        scan_time: 0.02,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        ..Default::default()
    }
}

/// What a target beam should read, by testing every source beam.
fn brute(msg: &LaserScan, target: &LidarSpec, k: usize) -> f32 {
    let clean = |r: f32| -> f64 {
        let r = r as f64;
        if r == f64::NEG_INFINITY {
            target.range_min
        } else if r.is_nan()
            || r.is_infinite()
            || r > msg.range_max as f64
            || r < msg.range_min as f64
        {
            target.range_max
        } else {
            r.clamp(target.range_min, target.range_max)
        }
    };
    let theta = target.beam_angle(k);
    let half = 0.5 * target.angle_increment().abs();
    let a = |j: usize| msg.angle_min as f64 + j as f64 * msg.angle_increment as f64;
    let inside: Vec<f64> = (0..msg.ranges.len())
        .filter(|&j| (a(j) - theta).abs() < half - 1e-7)
        .map(|j| clean(msg.ranges[j]))
        .collect();
    if !inside.is_empty() {
        return inside.into_iter().fold(f64::INFINITY, f64::min) as f32;
    }
    let (j, d) = (0..msg.ranges.len())
        .map(|j| (j, (a(j) - theta).abs()))
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .unwrap();
    if d <= 0.5 * (msg.angle_increment as f64).abs() + 1e-7 {
        clean(msg.ranges[j]) as f32
    } else {
        target.range_max as f32
    }
}

#[test]
fn same_geometry_is_the_identity() {
    let spec = LidarSpec::default();
    let mut rng = rng_for(1, &[]);
    let ranges: Vec<f32> = (0..spec.beams)
        .map(|_| rng.random_range(0.2f32..29.0))
        .collect();
    let msg = scan_of(spec.angle_min, spec.angle_increment(), ranges.clone());
    let s = ScanAdapter::new(spec.clone()).convert(&msg, 1.5).unwrap();
    assert_eq!(s.ranges, ranges);
    assert_eq!(s.stamp, 1.5);
    assert_eq!(s.ranges.len(), 720);
}

#[test]
fn resampling_matches_brute_force_for_other_lidars() {
    let target = LidarSpec::default();
    let ad = ScanAdapter::new(target.clone());
    let mut rng = rng_for(2, &[]);
    // A denser 360° scan, a coarser 240° one, a 1081-beam 270° one (Hokuyo UST-10 style),
    // and a clockwise one.
    for (n, a0, a1) in [
        (1440usize, -std::f64::consts::PI, std::f64::consts::PI),
        (241, -120f64.to_radians(), 120f64.to_radians()),
        (1081, -135f64.to_radians(), 135f64.to_radians()),
        (500, 135f64.to_radians(), -135f64.to_radians()),
    ] {
        let inc = (a1 - a0) / (n as f64 - 1.0);
        let ranges: Vec<f32> = (0..n)
            .map(|_| match rng.random_range(0..20) {
                0 => f32::NAN,
                1 => f32::INFINITY,
                2 => f32::NEG_INFINITY,
                3 => 0.01,
                4 => 45.0,
                _ => rng.random_range(0.15f32..29.0),
            })
            .collect();
        let msg = scan_of(a0, inc, ranges);
        let s = ad.convert(&msg, 0.0).unwrap();
        assert_eq!(s.ranges.len(), target.beams);
        for k in 0..target.beams {
            assert_eq!(s.ranges[k], brute(&msg, &target, k), "n {n}, beam {k}");
        }
    }
}

#[test]
fn rep117_values_resolve_as_drivers_mean_them() {
    let target = LidarSpec::default();
    let ad = ScanAdapter::new(target.clone());
    let inc = target.angle_increment();
    let mut ranges = vec![5.0f32; target.beams];
    ranges[0] = f32::INFINITY;
    ranges[1] = f32::NEG_INFINITY;
    ranges[2] = f32::NAN;
    ranges[3] = 0.05; // below range_min 0.1
    ranges[4] = 31.0; // beyond range_max 30
    let s = ad
        .convert(&scan_of(target.angle_min, inc, ranges), 0.0)
        .unwrap();
    assert_eq!(s.ranges[0], 30.0);
    assert_eq!(s.ranges[1], 0.1);
    assert_eq!(s.ranges[2], 30.0);
    assert_eq!(s.ranges[3], 30.0);
    assert_eq!(s.ranges[4], 30.0);
    assert_eq!(s.ranges[5], 5.0);
}

#[test]
fn a_narrow_field_of_view_leaves_the_rest_unseen() {
    let target = LidarSpec::default();
    let ad = ScanAdapter::new(target.clone());
    // 90° ahead only, everything at 2 m.
    let msg = scan_of(-45f64.to_radians(), 0.5f64.to_radians(), vec![2.0; 181]);
    let s = ad.convert(&msg, 0.0).unwrap();
    for k in 0..target.beams {
        let a = target.beam_angle(k).to_degrees();
        if a.abs() < 44.9 {
            assert_eq!(s.ranges[k], 2.0, "beam {k} at {a}°");
        } else if a.abs() > 45.3 {
            assert_eq!(s.ranges[k], 30.0, "beam {k} at {a}°");
        }
    }
}

#[test]
fn unusable_scans_are_errors() {
    let ad = ScanAdapter::new(LidarSpec::default());
    let e = ad.convert(&scan_of(0.0, 0.01, vec![]), 0.0).unwrap_err();
    assert!(e.to_string().contains("no ranges"), "{e}");
    let e = ad
        .convert(&scan_of(0.0, 0.0, vec![1.0; 10]), 0.0)
        .unwrap_err();
    assert!(e.to_string().contains("angle_increment"), "{e}");
    let mut m = scan_of(0.0, 0.01, vec![1.0; 10]);
    m.angle_min = f32::NAN;
    assert!(ad.convert(&m, 0.0).is_err());
}

#[test]
fn quaternions_carry_yaw() {
    for k in -20..=20 {
        let yaw = k as f64 * 0.157;
        let q = Quaternion::from_yaw(yaw);
        let back = q.yaw();
        assert!(
            lflh_core::wrap_angle(back - yaw).abs() < 1e-12,
            "{yaw} -> {back}"
        );
        assert!((q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0).abs() < 1e-12);
    }
}

#[test]
fn odometry_round_trips_and_bad_odometry_is_refused() {
    let o = Odometry {
        pose: Pose2::new(1.5, -2.0, 2.5),
        twist: Twist {
            v: 0.7,
            omega: -0.3,
        },
    };
    let m = odom_msg(&o, Header::default(), "base_link");
    let back = odom_from_msg(&m).unwrap();
    assert!((back.pose.x - 1.5).abs() < 1e-15 && (back.pose.y + 2.0).abs() < 1e-15);
    assert!((back.pose.yaw - 2.5).abs() < 1e-12);
    assert_eq!(back.twist, o.twist);
    let mut bad = m.clone();
    bad.pose.pose.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 0.0,
    };
    assert!(
        odom_from_msg(&bad)
            .unwrap_err()
            .to_string()
            .contains("rotation")
    );
    let mut bad = m;
    bad.pose.pose.position.x = f64::NAN;
    assert!(
        odom_from_msg(&bad)
            .unwrap_err()
            .to_string()
            .contains("non-finite")
    );
}

#[test]
fn paths_and_commands_convert() {
    let pts = vec![
        Vec2::new(0.0, 0.0),
        Vec2::new(1.0, 0.0),
        Vec2::new(1.0, 1.0),
    ];
    let m = path_msg(&pts, Header::default());
    assert_eq!(path_from_msg(&m), pts);
    assert!((m.poses[1].pose.orientation.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    let t = Twist { v: 0.4, omega: 1.1 };
    assert_eq!(twist_from_msg(&twist_msg(t)), t);
    let mut nan = twist_msg(t);
    nan.linear.x = f64::NAN;
    assert_eq!(twist_from_msg(&nan), Twist::ZERO);
}

#[test]
fn ros1_bytes_have_the_wire_layout() {
    // Hand-computed: header = seq u32, secs u32, nsecs u32, frame_id (u32 length + bytes);
    // then 7 float32; ranges (u32 count + float32 each); intensities (u32 count).
    let mut m = scan_of(-1.0, 0.5, vec![1.0, 2.0, 3.0]);
    m.header = Header {
        seq: 7,
        stamp: msgs::Time { secs: 3, nsecs: 4 },
        frame_id: "laser".into(),
    };
    let b = msgs::to_bytes(&m);
    assert_eq!(b.len(), 12 + 4 + 5 + 7 * 4 + 4 + 12 + 4);
    assert_eq!(&b[0..12], &[7, 0, 0, 0, 3, 0, 0, 0, 4, 0, 0, 0]);
    assert_eq!(&b[12..21], b"\x05\x00\x00\x00laser");
    assert_eq!(&b[21..25], &(-1.0f32).to_le_bytes());
    assert_eq!(&b[49..53], &3u32.to_le_bytes());
    let back: LaserScan = msgs::from_bytes(&b).unwrap();
    assert_eq!(back, m);
    // A fixed-length float64[36] has no count in front of it.
    let o = odom_msg(&Odometry::default(), Header::default(), "");
    let ob = msgs::to_bytes(&o);
    assert_eq!(ob.len(), 12 + 4 + 4 + (7 + 36) * 8 + (6 + 36) * 8);
    assert_eq!(msgs::from_bytes::<msgs::Odometry>(&ob).unwrap(), o);
    // Trailing or missing bytes are errors, not garbage.
    assert!(msgs::from_bytes::<LaserScan>(&b[..b.len() - 1]).is_err());
    let mut longer = b.clone();
    longer.push(0);
    assert!(msgs::from_bytes::<LaserScan>(&longer).is_err());
}

#[test]
fn times_round_trip_to_the_nanosecond() {
    let t = msgs::Time::from_sec(1_797_353_053.8);
    assert_eq!(t.secs, 1_797_353_053);
    assert!((t.nsecs as i64 - 800_000_000).abs() <= 1);
    let e = msgs::Time {
        secs: 100,
        nsecs: 0,
    };
    for n in 0..2000u64 {
        let h = header(e, n as f64 * 0.01, "odom");
        assert_eq!(h.stamp.to_nanos() - e.to_nanos(), n * 10_000_000);
    }
}

/// A LiDAR mounted elsewhere (behind, to the side, turned, seeing all around) mapped onto
/// the planner's: against the truth of casting the planner's own LiDAR in the same scene.
#[test]
fn a_lidar_mounted_elsewhere_is_reprojected_onto_the_planner_s_beams() {
    use lflh_core::lidar::{Lidar, Scene};
    use lflh_core::{Circle, Segment};
    let mut rng = rng_for(11, &[]);
    let mut scene = Scene::default();
    for _ in 0..8 {
        let r = rng.random_range(0.8..4.0);
        let a = rng.random_range(-3.0..3.0f64);
        scene.circles.push(Circle::new(
            Vec2::new(r * a.cos(), r * a.sin()),
            rng.random_range(0.1..0.4),
        ));
    }
    scene
        .segments
        .push(Segment::new(Vec2::new(-5.0, 2.5), Vec2::new(5.0, 2.5)));
    let target = LidarSpec::default();
    let mount = Pose2::new(-0.10, 0.08, 0.6);
    let source = LidarSpec {
        beams: 2000,
        angle_min: -std::f64::consts::PI,
        angle_max: std::f64::consts::PI - 2.0 * std::f64::consts::PI / 2000.0,
        mount_x: 0.0,
        mount_y: 0.0,
        ..LidarSpec::default()
    };
    let mut src = vec![0f32; source.beams];
    Lidar::new(source.clone()).cast(&mount, &scene, &mut src);
    let msg = scan_of(
        source.angle_min,
        source.angle_increment(),
        src.iter()
            .map(|&r| {
                if r as f64 >= source.range_max {
                    f32::INFINITY
                } else {
                    r
                }
            })
            .collect(),
    );
    let adapted = ScanAdapter::new(target.clone())
        .with_source_mount(mount)
        .convert(&msg, 0.0)
        .unwrap();
    let mut truth = vec![0f32; target.beams];
    Lidar::new(target.clone()).cast(
        &Pose2::new(target.mount_x, target.mount_y, 0.0),
        &scene,
        &mut truth,
    );
    let max = target.range_max as f32;
    let mut errs: Vec<f64> = Vec::new();
    let (mut misses, mut missed_right) = (0, 0);
    for (a, t) in adapted.ranges.iter().zip(&truth) {
        if *t >= max {
            misses += 1;
            missed_right += (*a >= max) as usize;
        } else {
            errs.push((a - t).abs() as f64);
        }
    }
    errs.sort_by(f64::total_cmp);
    let q = |p: f64| errs[((errs.len() - 1) as f64 * p) as usize];
    assert!(errs.len() > 300, "{} hits", errs.len());
    assert!(q(0.5) < 0.01, "median error {} m", q(0.5));
    assert!(q(0.9) < 0.05, "90th percentile error {} m", q(0.9));
    assert!(
        missed_right as f64 >= 0.95 * misses as f64,
        "{missed_right} of {misses} open beams stayed open"
    );
    // The same mounting as the planner's keeps the beam-by-beam mapping.
    let same = ScanAdapter::new(target.clone()).with_source_mount(Pose2::new(
        target.mount_x,
        target.mount_y,
        0.0,
    ));
    assert!(same.source_mount().is_none());
}
