//! The episode loop: physics at 100 Hz, LiDAR at 50 Hz, the planner at 20 Hz.
//!
//! Each physics step: take a scan if one is due (and hand it to the planner as a subscriber
//! callback would), ask the planner for a command if one is due, advance the robot and the
//! obstacles, then check for contact (exact footprint-vs-disc and footprint-vs-wall
//! geometry), success and timeout. A command that is NaN or infinite is replaced by a stop
//! and counted as a planner fault; it never reaches the robot.

use crate::error::SimError;
use crate::world::World;
use lflh_core::InvalidSetting;
use lflh_core::geom::{OrientedRect, wrap_angle};
use lflh_core::lidar::{Lidar, LidarSpec, Scan, Scene};
use lflh_core::rng::Rng;
use lflh_core::{RobotConfig, RobotState, Twist};
use lflh_planners::{CommandSource, LocalPlanner, Observation, Odometry};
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
    pub fn step_ratios(&self) -> Result<(u64, u64), InvalidSetting> {
        if !(self.dt > 0.0 && self.dt.is_finite()) {
            return Err(format!(
                "sim.dt must be a positive number of seconds (got {})",
                self.dt
            )
            .into());
        }
        let ratio = |hz: f64, what: &str| -> Result<u64, InvalidSetting> {
            let r = 1.0 / (hz * self.dt);
            if !(r.is_finite() && r >= 1.0 - 1e-9 && (r - r.round()).abs() < 1e-6) {
                return Err(format!(
                    "{what} = {hz} Hz is not a whole fraction of the physics rate {} Hz",
                    1.0 / self.dt
                )
                .into());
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

/// How a collision with a disc obstacle came about: who closed the gap, and from where.
/// Measured at the first physics step in contact, along the line from the robot's centre to
/// the obstacle's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactDetail {
    /// The robot's forward speed (m/s; negative when backing up).
    pub robot_speed: f64,
    /// The obstacle's speed (m/s).
    pub obstacle_speed: f64,
    /// The robot's velocity towards the obstacle (m/s; > 0: the robot drove into it).
    pub robot_closing: f64,
    /// The obstacle's velocity towards the robot (m/s; > 0: it moved into the robot).
    pub obstacle_closing: f64,
    /// Where the obstacle was, in the robot's frame (degrees; 0 ahead, ±180 behind).
    pub bearing_deg: f64,
    /// What produced the command in force ([`LocalPlanner::command_source`]; none for a
    /// planner that does not say, and in rows written before this field existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_source: Option<CommandSource>,
}

impl ContactDetail {
    /// The detail of a contact between `robot` and the disc of `world` nearest its footprint
    /// `fp`; `None` when the world has no discs.
    pub fn of(world: &World, robot: &RobotState, fp: &OrientedRect) -> Option<Self> {
        let (i, _) = world.nearest_disc(fp)?;
        let vel = world.field.velocities()[i];
        let centre = world.field.circles()[i].center;
        let d = centre - robot.pose.position();
        let n = d * (1.0 / d.norm().max(1e-9));
        Some(ContactDetail {
            robot_speed: robot.twist.v,
            obstacle_speed: vel.norm(),
            robot_closing: (robot.pose.heading() * robot.twist.v).dot(n),
            obstacle_closing: -vel.dot(n),
            bearing_deg: wrap_angle(d.y.atan2(d.x) - robot.pose.yaw).to_degrees(),
            command_source: None,
        })
    }

    /// Whether the obstacle closed more of the gap than the robot did.
    pub fn obstacle_closed(&self) -> bool {
        self.obstacle_closing > self.robot_closing
    }
}

/// What happened in one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// How it ended.
    pub outcome: Outcome,
    /// Simulated time at the end (s).
    pub time: f64,
    /// Simulated time at which the clock started ([`crate::Task::clock_start_distance`]; 0
    /// where it starts at once, and for a robot that never moved that far): the episode's
    /// traversal time is `time − clock_start`.
    #[serde(default)]
    pub clock_start: f64,
    /// Distance driven (m).
    pub path_length: f64,
    /// Smallest footprint-to-obstacle/wall clearance seen (m; ≤ 0 on contact).
    pub min_clearance: f64,
    /// Commands that were NaN or infinite (each replaced by a stop).
    pub invalid_commands: u32,
    /// What a collision touched (none for other outcomes).
    #[serde(default)]
    pub contact: Option<Contact>,
    /// How a collision with a disc came about (none for other outcomes and for walls).
    #[serde(default)]
    pub contact_detail: Option<ContactDetail>,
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
    ) -> Result<(), SimError> {
        Ok(())
    }
}

/// One episode, stepped from outside: the loop of [`run_episode`] with the planner taken out,
/// for drivers that are not a [`LocalPlanner`] (a Python policy, a ROS node). Physics,
/// scans, noise and the end checks are exactly [`run_episode`]'s, which runs on it.
pub struct Episode {
    world: World,
    cfg: SimConfig,
    lidar: Lidar,
    scene: Scene,
    scan: Scan,
    robot: RobotState,
    cmd: Twist,
    control_every: u64,
    scan_every: u64,
    max_steps: u64,
    /// The next physics step to run.
    n: u64,
    /// Whether step `n`'s scan has been taken and its command given.
    scanned: bool,
    commanded: bool,
    res: EpisodeResult,
    done: bool,
    /// The physics step at which the clock started (0 until it has).
    clock_step: u64,
    clock_started: bool,
    /// The LiDAR-built map the global path is re-planned on, where the task asks for one.
    map: Option<crate::mapping::ScanMap>,
}

impl Episode {
    /// An episode in `world` (consumed: the obstacles move) under `cfg`. When the robot
    /// starts in contact, the episode has already ended in a collision.
    pub fn new(world: World, cfg: &SimConfig) -> Result<Self, InvalidSetting> {
        let (control_every, scan_every) = cfg.step_ratios()?;
        let robot = RobotState::at_rest(world.task.start);
        let max_steps = (world.task.time_limit / cfg.dt).round() as u64;
        let c0 = world.clearance(&cfg.robot.footprint(robot.pose));
        let mut ep = Episode {
            lidar: Lidar::new(cfg.lidar.clone()),
            scene: Scene::default(),
            scan: Scan::empty(&cfg.lidar),
            robot,
            cmd: Twist::ZERO,
            control_every,
            scan_every,
            max_steps,
            n: 0,
            scanned: false,
            commanded: false,
            res: EpisodeResult {
                outcome: Outcome::Timeout,
                time: 0.0,
                clock_start: 0.0,
                path_length: 0.0,
                min_clearance: c0,
                invalid_commands: 0,
                contact: None,
                contact_detail: None,
                planner_calls: 0,
                planner_seconds: 0.0,
            },
            done: false,
            clock_step: 0,
            clock_started: world.task.clock_start_distance <= 0.0,
            map: world.task.mapping.as_ref().map(|m| {
                crate::mapping::ScanMap::new(m.bounds, &m.global, m.inscribed, m.obstacle_range)
            }),
            cfg: cfg.clone(),
            world,
        };
        if c0 <= 0.0 {
            ep.res.outcome = Outcome::Collision;
            Self::record_contact(&mut ep.res, &ep.world, &ep.robot, &ep.cfg.robot);
            ep.done = true;
        }
        Ok(ep)
    }

    /// Runs the simulation up to the next step at which a command is due, taking every scan
    /// that falls due on the way (with LiDAR noise from `rng`; each is handed to
    /// `on_scan`, as a subscriber callback would get it, and to the observer). Returns
    /// `true` when a command is due ([`Episode::observation`] is then what the robot sees,
    /// and [`Episode::command`] gives the command), `false` when the episode has ended
    /// ([`Episode::result`]).
    pub fn advance(
        &mut self,
        rng: &mut Rng,
        mut observer: Option<&mut dyn EpisodeObserver>,
        on_scan: &mut dyn FnMut(&Scan),
    ) -> bool {
        let cfg = &self.cfg;
        while !self.done {
            if self.n - self.clock_step >= self.max_steps {
                self.res.outcome = Outcome::Timeout;
                self.done = true;
                break;
            }
            let t = self.n as f64 * cfg.dt;
            if !self.scanned && self.n.is_multiple_of(self.scan_every) {
                self.world.fill_scene(&mut self.scene);
                let sensor = cfg.lidar.sensor_pose(&self.robot.pose);
                self.lidar.cast(&sensor, &self.scene, &mut self.scan.ranges);
                self.lidar.add_noise(&mut self.scan.ranges, rng);
                self.scan.stamp = t;
                if let Some(o) = observer.as_deref_mut() {
                    o.on_scan(&self.scan, &self.robot);
                }
                on_scan(&self.scan);
                if let Some(m) = self.map.as_mut() {
                    m.add_scan(&self.scan, &self.robot.pose);
                }
            }
            self.scanned = true;
            if !self.commanded && self.n.is_multiple_of(self.control_every) {
                self.replan_if_due(t);
                return true;
            }
            let before = self.robot.pose.position();
            self.robot.step(&cfg.robot, self.cmd, cfg.dt);
            self.world.field.step(cfg.dt);
            self.res.path_length += self.robot.pose.position().dist(before);
            self.n += 1;
            (self.scanned, self.commanded) = (false, false);
            self.res.time = self.n as f64 * cfg.dt;
            if !self.clock_started
                && self
                    .robot
                    .pose
                    .position()
                    .dist(self.world.task.start.position())
                    > self.world.task.clock_start_distance
            {
                self.clock_started = true;
                self.clock_step = self.n;
                self.res.clock_start = self.res.time;
            }
            if let Some(o) = observer.as_deref_mut() {
                o.on_step(self.res.time, &self.robot, &self.world, self.cmd);
            }
            let c = self.world.clearance(&cfg.robot.footprint(self.robot.pose));
            self.res.min_clearance = self.res.min_clearance.min(c);
            if c <= 0.0 {
                self.res.outcome = Outcome::Collision;
                Self::record_contact(&mut self.res, &self.world, &self.robot, &cfg.robot);
                self.done = true;
            } else if self.robot.pose.position().dist(self.world.task.goal)
                <= self.world.task.goal_radius
            {
                self.res.outcome = Outcome::Success;
                self.done = true;
            }
        }
        false
    }

    /// Re-plans the global path on the LiDAR-built map when one is kept and a re-plan is due
    /// (before a command, so the planner sees the new path); a failed plan keeps the old path.
    fn replan_if_due(&mut self, t: f64) {
        let Some(m) = self.map.as_mut() else {
            return;
        };
        if m.replan_due(t)
            && let Some(p) = m.replan(t, self.robot.pose.position(), self.world.task.goal)
        {
            self.world.task.global_path = p;
        }
    }

    /// Notes in `res` what the robot touches, and how, at a collision.
    fn record_contact(
        res: &mut EpisodeResult,
        world: &World,
        robot: &RobotState,
        cfg: &RobotConfig,
    ) {
        let fp = cfg.footprint(robot.pose);
        let contact = world.contact(&fp);
        res.contact = Some(contact);
        res.contact_detail = match contact {
            Contact::Obstacle => ContactDetail::of(world, robot, &fp),
            Contact::Wall => None,
        };
    }

    /// What the robot sees now: the latest scan, its odometry, the global path and goal.
    pub fn observation(&self) -> Observation<'_> {
        Observation {
            time: self.n as f64 * self.cfg.dt,
            scan: &self.scan,
            odom: Odometry {
                pose: self.robot.pose,
                twist: self.robot.twist,
            },
            global_path: &self.world.task.global_path,
            goal: self.world.task.goal,
        }
    }

    /// The command for the step [`Episode::advance`] stopped at; it stays in force until
    /// the next. A NaN or infinite command is replaced by a stop and counted.
    pub fn command(&mut self, c: Twist) {
        self.res.planner_calls += 1;
        self.cmd = if c.is_finite() {
            c
        } else {
            self.res.invalid_commands += 1;
            Twist::ZERO
        };
        self.commanded = true;
    }

    /// Notes what produced the command in force (the planner's
    /// [`LocalPlanner::command_source`]) in the contact detail of a collision, as
    /// [`run_episode`] does when the episode has ended; nothing otherwise.
    pub fn note_command_source(&mut self, source: Option<CommandSource>) {
        if let Some(d) = self.res.contact_detail.as_mut() {
            d.command_source = source;
        }
    }

    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The figures so far (final once [`Episode::is_done`]).
    pub fn result(&self) -> &EpisodeResult {
        &self.res
    }

    /// The robot's state.
    pub fn robot(&self) -> &RobotState {
        &self.robot
    }

    /// The world as it is now (obstacles where they are).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.n as f64 * self.cfg.dt
    }
}

/// Runs one episode of `planner` in `world` (consumed: the obstacles move), drawing LiDAR
/// noise from `rng`.
pub fn run_episode(
    world: World,
    planner: &mut dyn LocalPlanner,
    cfg: &SimConfig,
    rng: &mut Rng,
    mut observer: Option<&mut dyn EpisodeObserver>,
) -> Result<EpisodeResult, SimError> {
    planner.reset();
    let mut ep = Episode::new(world, cfg)?;
    loop {
        // (Re-borrowed each time round: `advance` holds it only for the call.)
        let obs = observer
            .as_deref_mut()
            .map(|o| o as &mut dyn EpisodeObserver);
        if !ep.advance(rng, obs, &mut |s| planner.on_scan(s)) {
            break;
        }
        let started = Instant::now();
        let c = planner.plan(&ep.observation());
        ep.res.planner_seconds += started.elapsed().as_secs_f64();
        ep.command(c);
    }
    // The command in force at the contact is the last one planned.
    ep.note_command_source(planner.command_source());
    Ok(ep.res)
}
