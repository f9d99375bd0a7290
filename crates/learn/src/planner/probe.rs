//! Probing a trained planner network with canonical situations: what it commands in open
//! space, with a still obstacle ahead, with one crossing the path from either side and with
//! one coming head-on. A network that avoids nothing answers them all alike.

use crate::planner::net::FastNet;
use lflh_core::{Circle, Lidar, LidarSpec, Pose2, Scene, Vec2};

/// One probe: an obstacle of radius 0.5 m (or none) seen from a robot that drives straight
/// along +x at `robot_speed` through the origin at t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// What it shows.
    pub name: &'static str,
    /// Obstacle centre at t = 0 and velocity (robot frame at t = 0), if any.
    pub obstacle: Option<(Vec2, Vec2)>,
}

/// The canonical probes.
pub fn probes() -> Vec<Probe> {
    let p = |name, x: f64, y: f64, vx: f64, vy: f64| Probe {
        name,
        obstacle: Some((Vec2::new(x, y), Vec2::new(vx, vy))),
    };
    vec![
        Probe {
            name: "open space",
            obstacle: None,
        },
        p("still, 3 m ahead", 3.0, 0.0, 0.0, 0.0),
        p("still, 1.5 m ahead", 1.5, 0.0, 0.0, 0.0),
        p("still, 1.5 m ahead, 0.5 m left", 1.5, 0.5, 0.0, 0.0),
        p("crossing from the left, 1.2 m/s", 1.5, 1.5, 0.0, -1.2),
        p("crossing from the right, 1.2 m/s", 1.5, -1.5, 0.0, 1.2),
        p("crossing from the left, far ahead", 3.0, 2.5, 0.0, -1.2),
        p("head-on, 1 m/s, 3 m", 3.0, 0.0, -1.0, 0.0),
        p("passing beside, 1 m/s, 1.2 m left", 3.0, 1.2, -1.0, 0.0),
    ]
}

/// The network's (v, ω) for `probe`: L scans at `rate_hz` ending at t = 0, rendered with the
/// simulator's ray caster, clipped and scaled as in training, goal straight ahead. A risk
/// head (`risk`: what it predicts and the deployed risk weight) answers with the command the
/// deployed planner would choose.
#[allow(clippy::too_many_arguments)]
pub fn answer(
    net: &FastNet,
    probe: &Probe,
    history: usize,
    rate_hz: f64,
    clip: f64,
    robot_speed: f64,
    lidar: &LidarSpec,
    risk: Option<(&crate::planner::deploy::RiskSpec, f64)>,
) -> [f32; 2] {
    let lidar = Lidar::new(LidarSpec {
        noise_std: 0.0,
        ..lidar.clone()
    });
    let mut scans = Vec::with_capacity(history);
    let mut scene = Scene::default();
    for h in 0..history {
        let tau = -((history - 1 - h) as f64) / rate_hz;
        let pose = Pose2::new(robot_speed * tau, 0.0, 0.0);
        scene.clear();
        if let Some((c, v)) = probe.obstacle {
            scene.circles.push(Circle::new(c + v * tau, 0.5));
        }
        let mut out = vec![0f32; lidar.spec().beams];
        lidar.cast(&lidar.spec().sensor_pose(&pose), &scene, &mut out);
        scans.push(
            out.iter()
                .map(|r| (r.min(clip as f32)) / clip as f32)
                .collect::<Vec<f32>>(),
        );
    }
    let refs: Vec<&[f32]> = scans.iter().map(|s| s.as_slice()).collect();
    // Goal straight ahead; a network that takes its velocity is told it drives straight
    // at the probe's speed.
    let ctx = [1.0, 0.0, robot_speed as f32, 0.0];
    let ctx = &ctx[..net.context()];
    match risk {
        Some((spec, weight)) => {
            let logits = net.outputs(&refs, ctx);
            let c =
                crate::planner::deploy::risk_command(spec, &logits, Vec2::new(1.0, 0.0), weight);
            [c.v as f32, c.omega as f32]
        }
        None => net.forward(&refs, ctx),
    }
}
