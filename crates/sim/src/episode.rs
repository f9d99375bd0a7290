//! The episode loop: physics at 100 Hz, LiDAR at 50 Hz, the planner at 20 Hz.
//!
//! Each physics step: take a scan if one is due (and hand it to the planner as a subscriber
//! callback would), ask the planner for a command if one is due, advance the robot and the
//! obstacles, then check for contact (exact footprint-vs-disc and footprint-vs-wall
//! geometry), success and timeout. A command that is NaN or infinite is replaced by a stop
//! and counted as a planner fault; it never reaches the robot.

use crate::world::World;
use lflh_core::lidar::{Lidar, LidarSpec, Scan, Scene};
use lflh_core::rng::Rng;
use lflh_core::{RobotConfig, RobotState, Twist};
use lflh_planners::{LocalPlanner, Observation, Odometry};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Simulation rates and models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics step (s).
    pub dt: f64,
    /// Planner rate (Hz); must divide the physics rate.
    pub control_rate_hz: f64,
    /// The robot.
    pub robot: RobotConfig,
    /// The LiDAR; its rate must divide the physics rate.
    pub lidar: LidarSpec,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt: 0.01,
            control_rate_hz: 20.0,
            robot: RobotConfig::default(),
            lidar: LidarSpec::default(),
        }
    }
}

impl SimConfig {
    /// Physics steps per control step and per scan; errors name the bad setting.
    pub fn step_ratios(&self) -> Result<(u64, u64), String> {
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return Err(format!(
                "sim.dt must be a positive number of seconds (got {})",
                self.dt
            ));
        }
        let ratio = |hz: f64, what: &str| -> Result<u64, String> {
            let r = 1.0 / (hz * self.dt);
            if !(r.is_finite() && r >= 1.0 - 1e-9 && (r - r.round()).abs() < 1e-6) {
                return Err(format!(
                    "{what} = {hz} Hz is not a whole fraction of the physics rate {} Hz",
                    1.0 / self.dt
                ));
            }
            Ok(r.round() as u64)
        };
        self.lidar.validate()?;
        Ok((
            ratio(self.control_rate_hz, "sim.control_rate_hz")?,
            ratio(self.lidar.rate_hz, "sim.lidar.rate_hz")?,
        ))
    }
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Reached the goal region without contact.
    Success,
    /// Touched an obstacle or a wall.
    Collision,
    /// Ran out of time.
    Timeout,
}

impl Outcome {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }
}

/// What a collision touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Contact {
    /// A wall (box or wall segment of the world).
    Wall,
    /// One of the disc obstacles (moving or still).
    Obstacle,
}

impl Contact {
    /// Lower-case name (as in `episodes.csv`).
    pub fn name(self) -> &'static str {
        match self {
            Contact::Wall => "wall",
            Contact::Obstacle => "obstacle",
        }
    }
}

/// What happened in one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated time at the end (s).
    pub time: f64,
    /// Distance driven (m).
    pub path_length: f64,
    /// Smallest footprint-to-obstacle/wall clearance seen (m; ≤ 0 on contact).
    pub min_clearance: f64,
    /// Commands that were NaN or infinite (each replaced by a stop).
    pub invalid_commands: u32,
    /// What a collision touched (none for other outcomes).
    #[serde(default)]
    pub contact: Option<Contact>,
    /// Planner calls made.
    pub planner_calls: u32,
    /// Wall-clock seconds spent inside the planner (not deterministic; not in artefacts
    /// that must repeat).
    #[serde(skip)]
    pub planner_seconds: f64,
}

/// A window onto the episode as it runs (for logs, plots and recordings).
pub trait EpisodeObserver {
    /// Called after every physics step with the new state and the command in force.
    fn on_step(&mut self, time: f64, robot: &RobotState, world: &World, cmd: Twist);
    /// Called for every scan taken, before the planner sees it.
    fn on_scan(&mut self, _scan: &Scan, _robot: &RobotState) {}
    /// Called once when the episode has ended (a recorder completes its file here); an
    /// error fails the episode.
    fn finish(
        &mut self,
        _row: &crate::suite::EpisodeRow,
        _result: &EpisodeResult,
    ) -> Result<(), String> {
        Ok(())
    }
}

/// Runs one episode of `planner` in `world` (consumed: the obstacles move), drawing LiDAR
/// noise from `rng`.
pub fn run_episode(
    mut world: World,
    planner: &mut dyn LocalPlanner,
    cfg: &SimConfig,
    rng: &mut Rng,
    mut observer: Option<&mut dyn EpisodeObserver>,
) -> Result<EpisodeResult, String> {
    let (control_every, scan_every) = cfg.step_ratios()?;
    let lidar = Lidar::new(cfg.lidar.clone());
    let mut scene = Scene::default();
    let mut scan = Scan::empty(&cfg.lidar);
    let mut robot = RobotState::at_rest(world.task.start);
    let mut cmd = Twist::ZERO;
    planner.reset();

    let mut res = EpisodeResult {
        outcome: Outcome::Timeout,
        time: 0.0,
        path_length: 0.0,
        min_clearance: f64::INFINITY,
        invalid_commands: 0,
        contact: None,
        planner_calls: 0,
        planner_seconds: 0.0,
    };
    let max_steps = (world.task.time_limit / cfg.dt).round() as u64;
    let c0 = world.clearance(&cfg.robot.footprint(robot.pose));
    res.min_clearance = c0;
    if c0 <= 0.0 {
        res.outcome = Outcome::Collision;
        res.contact = Some(world.contact(&cfg.robot.footprint(robot.pose)));
        return Ok(res);
    }
    for n in 0..max_steps {
        let t = n as f64 * cfg.dt;
        if n % scan_every == 0 {
            world.fill_scene(&mut scene);
            let sensor = cfg.lidar.sensor_pose(&robot.pose);
            lidar.cast(&sensor, &scene, &mut scan.ranges);
            lidar.add_noise(&mut scan.ranges, rng);
            scan.stamp = t;
            if let Some(o) = observer.as_deref_mut() {
                o.on_scan(&scan, &robot);
            }
            planner.on_scan(&scan);
        }
        if n % control_every == 0 {
            let obs = Observation {
                time: t,
                scan: &scan,
                odom: Odometry {
                    pose: robot.pose,
                    twist: robot.twist,
                },
                global_path: &world.task.global_path,
                goal: world.task.goal,
            };
            let started = Instant::now();
            let c = planner.plan(&obs);
            res.planner_seconds += started.elapsed().as_secs_f64();
            res.planner_calls += 1;
            cmd = if c.is_finite() {
                c
            } else {
                res.invalid_commands += 1;
                Twist::ZERO
            };
        }
        let before = robot.pose.position();
        robot.step(&cfg.robot, cmd, cfg.dt);
        world.field.step(cfg.dt);
        res.path_length += robot.pose.position().dist(before);
        res.time = (n + 1) as f64 * cfg.dt;
        if let Some(o) = observer.as_deref_mut() {
            o.on_step(res.time, &robot, &world, cmd);
        }
        let c = world.clearance(&cfg.robot.footprint(robot.pose));
        res.min_clearance = res.min_clearance.min(c);
        if c <= 0.0 {
            res.outcome = Outcome::Collision;
            res.contact = Some(world.contact(&cfg.robot.footprint(robot.pose)));
            return Ok(res);
        }
        if robot.pose.position().dist(world.task.goal) <= world.task.goal_radius {
            res.outcome = Outcome::Success;
            return Ok(res);
        }
    }
    res.outcome = Outcome::Timeout;
    Ok(res)
}
