//! Behaviour cloning: demonstrations of the privileged expert in seeded random dynamic fields
//! (never the test worlds), stored as data points the loader renders like the hallucinated
//! ones.
//!
//! A demonstration point holds, for the last 10 scans at 10 Hz before a control step, the
//! scan time and the robot's pose, plus the local goal (unit vector 2.5 m along the global
//! path, robot frame) and the expert's command. By default the fields are generated without
//! Roomba discs, so that every obstacle's position is a function of time: the loader rebuilds
//! the field from its seed and renders each scan exactly as the simulator saw it (same walls,
//! same obstacles, same pose), without keeping any scan in memory. Fields with Roombas
//! (`roombas` on a point) are rebuilt the same way and their swarm replayed at the
//! simulator's physics step: the discs bounce off each other and the field's bounds but never
//! react to the robot, so a field's Roomba motion is a function of its seed and time too.
//!
//! With a *student* (DAgger, Ross et al. 2011; not in the paper), a trained planner drives
//! and the expert only labels: at every control step both are asked, the student's command is
//! applied (the expert's with probability β), and the expert's is recorded. The data then
//! covers the states the student reaches by its own mistakes, which the expert's own driving
//! never visits.

use crate::decoder::Obstacle;
use crate::planner::data::{
    DatasetConfig, Point, PointSource, body_frame_obstacle, body_frame_walls,
};
use lflh_core::rng::rng_for;
use lflh_core::{Lidar, LidarSpec, Pose2, RobotState, Scan, Scene, Segment, Twist, Vec2};
use lflh_planners::expert::{ExpertConfig, PrivilegedExpert};
use lflh_planners::global::GlobalPlannerConfig;
use lflh_planners::path::local_goal;
use lflh_planners::{LocalPlanner, Observation, PlannerFactory};
use lflh_sim::episode::EpisodeObserver;
use lflh_sim::random_field::RandomFieldConfig;
use lflh_sim::world::World;
use lflh_sim::{SimConfig, run_episode};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Scans kept per demonstration point (any history up to this can be trained).
pub const MAX_HISTORY: usize = 10;

/// One demonstration point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoPoint {
    /// Seed (field number) of the random field.
    pub field: u64,
    /// Scan times (s), oldest first.
    pub times: [f64; MAX_HISTORY],
    /// Robot poses at those times.
    pub poses: [Pose2; MAX_HISTORY],
    /// Local goal unit vector in the robot frame at the last scan.
    pub goal: Vec2,
    /// The expert's command.
    pub cmd: Twist,
    /// The robot's measured velocity at the last scan (NaN in files written before it was
    /// kept).
    pub vel: Twist,
    /// Whether the field had its Roomba discs (false in files written before they could).
    pub roombas: bool,
}

/// What the collection did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CollectReport {
    /// Episodes driven.
    pub episodes: usize,
    /// Simulated seconds.
    pub seconds: f64,
    /// Episodes the expert finished at the goal.
    pub successes: usize,
    /// Episodes that ended in a collision.
    pub collisions: usize,
}

/// The random fields demonstrations are driven in: the configured generator, without its
/// Roombas unless `roombas`.
pub fn demo_fields(cfg: &RandomFieldConfig, roombas: bool) -> RandomFieldConfig {
    if roombas {
        cfg.clone()
    } else {
        RandomFieldConfig {
            roombas: [0, 0],
            ..cfg.clone()
        }
    }
}

/// Field seeds are offset so that they never coincide with the `field` evaluation suite's.
pub const FIELD_SEED_OFFSET: u64 = 1 << 40;

struct Recorder {
    field: u64,
    roombas: bool,
    scans: Vec<(f64, Pose2, Twist)>,
    points: Vec<DemoPoint>,
    path: Vec<Vec2>,
    goal: Vec2,
    lookahead: f64,
    dt: f64,
    /// The expert's latest command where a student drives (DAgger); `None`: the applied one.
    label: Option<Arc<Mutex<Twist>>>,
}

/// A student driving while the expert labels (DAgger).
pub struct Student<'a> {
    /// Makes the student planner.
    pub factory: &'a dyn PlannerFactory,
    /// Share of control steps at which the expert's own command is applied instead.
    pub beta: f64,
}

/// Asks both planners at every control step and applies the student's command (the
/// expert's with probability β); the expert's goes to `label`.
struct Mixed {
    expert: PrivilegedExpert,
    student: Box<dyn LocalPlanner>,
    beta: f64,
    rng: lflh_core::rng::Rng,
    label: Arc<Mutex<Twist>>,
}

impl LocalPlanner for Mixed {
    fn name(&self) -> &str {
        "dagger"
    }

    fn reset(&mut self) {
        self.expert.reset();
        self.student.reset();
    }

    fn on_scan(&mut self, scan: &Scan) {
        self.expert.on_scan(scan);
        self.student.on_scan(scan);
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        let e = self.expert.plan(obs);
        let s = self.student.plan(obs);
        *self.label.lock().unwrap_or_else(|p| p.into_inner()) = e;
        if self.rng.random_bool(self.beta) {
            e
        } else {
            s
        }
    }
}

impl EpisodeObserver for Recorder {
    fn on_scan(&mut self, scan: &Scan, robot: &RobotState) {
        if stamp(scan.stamp).is_some() {
            self.scans.push((scan.stamp, robot.pose, robot.twist));
        }
    }

    fn on_step(&mut self, time: f64, _robot: &RobotState, _world: &World, cmd: Twist) {
        // The first physics step after a 10 Hz control step carries the command decided on
        // that step's scan.
        let t = time - self.dt;
        if stamp(t).is_none() || self.scans.len() < MAX_HISTORY {
            return;
        }
        let last = self.scans[self.scans.len() - 1];
        if (last.0 - t).abs() > 1e-6 {
            return;
        }
        let h = &self.scans[self.scans.len() - MAX_HISTORY..];
        let pose = last.1;
        let target = local_goal(&self.path, pose.position(), self.lookahead, self.goal);
        let g = pose.inverse_transform_point(target);
        let cmd = match &self.label {
            Some(l) => *l.lock().unwrap_or_else(|p| p.into_inner()),
            None => cmd,
        };
        self.points.push(DemoPoint {
            field: self.field,
            times: std::array::from_fn(|i| h[i].0),
            poses: std::array::from_fn(|i| h[i].1),
            goal: g.normalized().unwrap_or(Vec2::new(1.0, 0.0)),
            cmd,
            vel: last.2,
            roombas: self.roombas,
        });
    }
}

/// Drives the expert (or, with `student`, the student under the expert's labels) in random
/// fields (with their Roombas if `roombas`) until `seconds` of simulated driving are
/// recorded. Episodes run in parallel, in rounds, so the result does not depend on the thread
/// count.
#[allow(clippy::too_many_arguments)]
pub fn collect(
    seconds: f64,
    seed: u64,
    fields: &RandomFieldConfig,
    roombas: bool,
    global: &GlobalPlannerConfig,
    expert: &ExpertConfig,
    sim: &SimConfig,
    lookahead: f64,
    student: Option<&Student<'_>>,
    progress: &mut dyn FnMut(f64),
) -> Result<(Vec<DemoPoint>, CollectReport), crate::LearnError> {
    if let Some(s) = student
        && !(0.0..=1.0).contains(&s.beta)
    {
        return Err(crate::LearnError::Input(format!(
            "the expert's share β must be in [0, 1] (got {})",
            s.beta
        )));
    }
    let fields = demo_fields(fields, roombas);
    let mut points = Vec::new();
    let mut rep = CollectReport::default();
    let mut next = 0u64;
    let round = 16u64;
    while rep.seconds < seconds {
        let seeds: Vec<u64> = (next..next + round)
            .map(|k| FIELD_SEED_OFFSET + seed * 1_000_000 + k)
            .collect();
        next += round;
        let results: Vec<Result<(Recorder, lflh_sim::EpisodeResult), lflh_sim::SimError>> = seeds
            .par_iter()
            .map(|&fs| {
                let world = fields.generate(fs, global);
                let oracle = lflh_sim::suite::oracle_of(&world, sim);
                let exp = PrivilegedExpert::new(expert.clone(), Some(oracle));
                let label = student.map(|_| Arc::new(Mutex::new(Twist::ZERO)));
                let mut planner: Box<dyn LocalPlanner> = match (student, &label) {
                    (Some(st), Some(l)) => Box::new(Mixed {
                        expert: exp,
                        student: st.factory.make(),
                        beta: st.beta,
                        rng: rng_for(fs, &[9]),
                        label: l.clone(),
                    }),
                    _ => Box::new(exp),
                };
                let mut rec = Recorder {
                    field: fs,
                    roombas,
                    scans: Vec::new(),
                    points: Vec::new(),
                    path: world.task.global_path.clone(),
                    goal: world.task.goal,
                    lookahead,
                    dt: sim.dt,
                    label,
                };
                let mut rng = rng_for(fs, &[7]);
                let r = run_episode(world, planner.as_mut(), sim, &mut rng, Some(&mut rec))?;
                Ok((rec, r))
            })
            .collect();
        for r in results {
            let (rec, res) = r?;
            if rep.seconds >= seconds {
                break;
            }
            rep.episodes += 1;
            rep.seconds += res.time;
            match res.outcome {
                lflh_sim::Outcome::Success => rep.successes += 1,
                lflh_sim::Outcome::Collision => rep.collisions += 1,
                _ => {}
            }
            points.extend(rec.points);
        }
        progress((rep.seconds / seconds).min(1.0));
    }
    Ok((points, rep))
}

/// The CSV header of demonstration files.
pub fn demo_header() -> String {
    let mut h = demo_header_v2();
    h.push_str(",roombas");
    h
}

/// The header of demonstration files written before fields could keep their Roombas (still
/// read; their fields had none).
pub fn demo_header_v2() -> String {
    let mut h = demo_header_v1();
    h.push_str(",vel_v,vel_omega");
    h
}

/// The header of demonstration files written before the robot's velocity was kept (still
/// read; their points have no velocity).
pub fn demo_header_v1() -> String {
    let mut h = String::from("field");
    for k in 0..MAX_HISTORY {
        let _ = write!(h, ",t{k},x{k},y{k},yaw{k}");
    }
    h.push_str(",goal_x,goal_y,v,omega");
    h
}

/// Demonstration points as CSV.
pub fn demo_csv(points: &[DemoPoint]) -> String {
    let mut s = demo_header();
    s.push('\n');
    for p in points {
        let _ = write!(s, "{}", p.field);
        for k in 0..MAX_HISTORY {
            let q = p.poses[k];
            let _ = write!(s, ",{:.2},{:.6},{:.6},{:.6}", p.times[k], q.x, q.y, q.yaw);
        }
        let _ = writeln!(
            s,
            ",{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            p.goal.x,
            p.goal.y,
            p.cmd.v,
            p.cmd.omega,
            p.vel.v,
            p.vel.omega,
            u8::from(p.roombas)
        );
    }
    s
}

/// Reads a demonstration file; errors name the file and line.
pub fn parse_demo_csv(text: &str, path: &Path) -> Result<Vec<DemoPoint>, lflh_sim::LoadError> {
    let syntax = |e: lflh_core::table::TableError| lflh_sim::LoadError::at(path, e.line, e.message);
    let mut rows = lflh_core::table::rows(text);
    // (velocity kept, Roomba flag kept)
    let header = rows.next().transpose().map_err(syntax)?.map(|h| h.joined());
    let (with_vel, with_roombas) = match header.as_deref() {
        Some(h) if h == demo_header() => (true, true),
        Some(h) if h == demo_header_v2() => (true, false),
        Some(h) if h == demo_header_v1() => (false, false),
        _ => {
            return Err(lflh_sim::LoadError::new(
                path,
                "not a demonstration file (bad header)",
            ));
        }
    };
    let n = 1 + 4 * MAX_HISTORY + if with_vel { 6 } else { 4 } + usize::from(with_roombas);
    let mut out = Vec::new();
    for row in rows {
        let row = row.map_err(syntax)?;
        let f: Vec<&str> = row.fields().collect();
        let bad = |m: &str| lflh_sim::LoadError::at(path, row.line, m);
        if f.len() != n {
            return Err(bad(&format!("expected {n} fields, found {}", f.len())));
        }
        let field: u64 = f[0].parse().map_err(|_| bad("bad field number"))?;
        let (f, roombas) = if with_roombas {
            let flag = match f[n - 1].trim() {
                "0" => false,
                "1" => true,
                _ => return Err(bad("the roombas column must be 0 or 1")),
            };
            (&f[..n - 1], flag)
        } else {
            (&f[..], false)
        };
        let v: Vec<f64> = f[1..]
            .iter()
            .map(|x| x.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| bad("not a finite number"))?;
        out.push(DemoPoint {
            field,
            times: std::array::from_fn(|k| v[4 * k]),
            poses: std::array::from_fn(|k| Pose2::new(v[4 * k + 1], v[4 * k + 2], v[4 * k + 3])),
            goal: Vec2::new(v[4 * MAX_HISTORY], v[4 * MAX_HISTORY + 1]),
            cmd: Twist {
                v: v[4 * MAX_HISTORY + 2],
                omega: v[4 * MAX_HISTORY + 3],
            },
            vel: if with_vel {
                Twist {
                    v: v[4 * MAX_HISTORY + 4],
                    omega: v[4 * MAX_HISTORY + 5],
                }
            } else {
                Twist {
                    v: f64::NAN,
                    omega: f64::NAN,
                }
            },
            roombas,
        });
    }
    Ok(out)
}

/// A field's Roomba discs replayed at the simulator's physics step: the centre and velocity
/// of every disc at each 10 Hz stamp (index `round(10 t)`), from time 0 to the field's last
/// point.
struct RoombaTrack {
    radius: f64,
    states: Vec<Vec<(Vec2, Vec2)>>,
}

impl RoombaTrack {
    /// Replays `world`'s swarm (if it has one) as the simulator steps it, every `dt`, up to
    /// the 10 Hz stamp `last`.
    fn replay(world: &World, dt: f64, last: usize) -> Option<Self> {
        let swarm = world.field.swarm()?;
        let mut field = world.field.clone();
        let mut states = Vec::with_capacity(last + 1);
        let mut n = 0u64;
        while states.len() <= last {
            // The simulator's scan at step n sees the field after n steps; its time is n·dt.
            if stamp(n as f64 * dt) == Some(states.len()) {
                let s = field.swarm().expect("the swarm stays");
                states.push(s.discs().iter().map(|d| (d.pos, d.vel)).collect());
            }
            field.step(dt);
            n += 1;
        }
        Some(RoombaTrack {
            radius: swarm.radius(),
            states,
        })
    }

    /// The discs (centre, velocity) at stored scan time `t`, a stamp the data set checked.
    fn at(&self, t: f64) -> &[(Vec2, Vec2)] {
        &self.states[stamp(t).expect("scan times are checked to be 10 Hz stamps")]
    }
}

/// Demonstrations as a data set: fields rebuilt from their seeds (their Roombas replayed),
/// scans rendered on demand.
pub struct DemoDataset {
    points: Vec<DemoPoint>,
    /// Each (field seed, Roombas kept) rebuilt, with its Roombas replayed if it has any.
    fields: std::collections::HashMap<(u64, bool), (World, Option<RoombaTrack>)>,
    cfg: DatasetConfig,
    lidar: Lidar,
}

/// The index `round(10 t)` of a 10 Hz stamp (the scans demonstrations keep), if `t` (s) is
/// one.
fn stamp(t: f64) -> Option<usize> {
    let k = (t * 10.0).round();
    (t >= 0.0 && (t * 10.0 - k).abs() < 1e-6).then_some(k as usize)
}

impl DemoDataset {
    /// Builds the data set; `fields`, `global` and `sim` (its physics step and LiDAR) must be
    /// those the demonstrations were collected with. Behaviour cloning learns the expert's
    /// command in real worlds, so the risk head ([`DatasetConfig::risk_bins`]) and the
    /// hallucinated data's random scenes and walls are set off here.
    pub fn new(
        points: Vec<DemoPoint>,
        fields: &RandomFieldConfig,
        global: &GlobalPlannerConfig,
        mut cfg: DatasetConfig,
        sim: &SimConfig,
    ) -> Result<Self, crate::LearnError> {
        cfg.risk_bins = [0, 0];
        Self::build(points, fields, global, cfg, sim)
    }

    /// The same points as a risk head's data (DAgger for the risk head; not in the paper):
    /// each point is labelled with the true risk labels of its state instead of the expert's
    /// command (every scripted obstacle of the field at its position and velocity at the
    /// last scan, moving on at that velocity, and the field's walls, at the grid, horizon,
    /// robot disc and levels of `cfg`), the labels a
    /// hallucinated scene ([`DatasetConfig::risk_labels`]). `cfg` must ask for a risk head.
    pub fn with_risk_labels(
        points: Vec<DemoPoint>,
        fields: &RandomFieldConfig,
        global: &GlobalPlannerConfig,
        cfg: DatasetConfig,
        sim: &SimConfig,
    ) -> Result<Self, crate::LearnError> {
        if !cfg.risk() {
            return Err(crate::LearnError::Input(
                "risk-labelled states need a risk head (planner_train.dataset.risk_bins), which this configuration turns off"
                    .into(),
            ));
        }
        Self::build(points, fields, global, cfg, sim)
    }

    fn build(
        points: Vec<DemoPoint>,
        fields: &RandomFieldConfig,
        global: &GlobalPlannerConfig,
        mut cfg: DatasetConfig,
        sim: &SimConfig,
    ) -> Result<Self, crate::LearnError> {
        cfg.random_scenes = 0.0;
        cfg.extra_walls = 0;
        cfg.validate()?;
        if cfg.history > MAX_HISTORY {
            return Err(crate::LearnError::Input(format!(
                "behaviour cloning keeps {MAX_HISTORY} scans per point; history {} is too long",
                cfg.history
            )));
        }
        if points.is_empty() {
            return Err(crate::LearnError::Input("no demonstration points".into()));
        }
        if cfg.velocity_input && points.iter().any(|p| !p.vel.is_finite()) {
            return Err(crate::LearnError::Input(
                "dataset.velocity_input needs the robot's velocity, which this demonstration file does not hold (written before it was kept: collect it again with `planner expert-data`)"
                    .into(),
            ));
        }
        if let Some(i) = points
            .iter()
            .position(|p| p.times.iter().any(|&t| stamp(t).is_none()))
        {
            return Err(crate::LearnError::Input(format!(
                "demonstration point {i} has a scan time off the 10 Hz stamps"
            )));
        }
        // The last stamp each field is rendered at (its Roombas are replayed up to it).
        let mut last: std::collections::BTreeMap<(u64, bool), usize> = Default::default();
        for p in &points {
            let e = last.entry((p.field, p.roombas)).or_insert(0);
            *e = (*e).max(stamp(p.times[MAX_HISTORY - 1]).expect("checked above"));
        }
        let keys: Vec<((u64, bool), usize)> = last.into_iter().collect();
        let (with, without) = (demo_fields(fields, true), demo_fields(fields, false));
        let rebuilt = keys
            .par_iter()
            .map(|&((s, r), last)| {
                let world = if r { &with } else { &without }.generate(s, global);
                let track = RoombaTrack::replay(&world, sim.dt, last);
                ((s, r), (world, track))
            })
            .collect();
        Ok(DemoDataset {
            points,
            fields: rebuilt,
            cfg,
            lidar: Lidar::new(LidarSpec {
                noise_std: 0.0,
                ..sim.lidar.clone()
            }),
        })
    }
}

impl PointSource for DemoDataset {
    fn len(&self) -> usize {
        self.points.len()
    }

    fn config(&self) -> &DatasetConfig {
        &self.cfg
    }

    fn beams(&self) -> usize {
        self.lidar.spec().beams
    }

    fn split(&self) -> (Vec<usize>, Vec<usize>) {
        // By field: the last fields (in collection order) are held out.
        let mut order: Vec<u64> = self.points.iter().map(|p| p.field).collect();
        order.dedup();
        let n_val = ((order.len() as f64) * self.cfg.validation_fraction).ceil() as usize;
        let val_fields: std::collections::HashSet<u64> = order[order.len().saturating_sub(n_val)..]
            .iter()
            .copied()
            .collect();
        let (mut t, mut v) = (Vec::new(), Vec::new());
        for (i, p) in self.points.iter().enumerate() {
            if val_fields.contains(&p.field) {
                v.push(i);
            } else {
                t.push(i);
            }
        }
        (t, v)
    }

    fn scene(&self, i: usize, _epoch: u64, _augment: bool) -> (Vec<Obstacle>, Vec<Segment>) {
        self.scene_at(i)
    }

    fn render_one(&self, i: usize, epoch: u64, augment: bool) -> Point {
        let cfg = &self.cfg;
        let p = &self.points[i];
        let (world, track) = &self.fields[&(p.field, p.roombas)];
        let mut rng = rng_for(cfg.seed, &[31, epoch, i as u64]);
        let noise = Normal::new(0.0, cfg.noise_std.max(1e-12)).expect("valid σ");
        let beams = self.beams();
        let l = cfg.history;
        let mut scans = vec![0f32; l * beams];
        let mut scene = Scene::default();
        // The last L of the stored scans, `scan_stride` stored scans apart (10 Hz storage).
        let stride = (10.0 / cfg.scan_rate_hz).round().max(1.0) as usize;
        for h in 0..l {
            let k = MAX_HISTORY - 1 - (l - 1 - h) * stride;
            let t = p.times[k];
            scene.clear();
            scene.boxes.extend_from_slice(&world.walls);
            scene.segments.extend_from_slice(&world.wall_segments);
            for d in world.field.scripted() {
                scene
                    .circles
                    .push(lflh_core::Circle::new(d.motion.position(t), d.radius));
            }
            if let Some(tr) = track {
                scene.circles.extend(
                    tr.at(t)
                        .iter()
                        .map(|&(c, _)| lflh_core::Circle::new(c, tr.radius)),
                );
            }
            let out = &mut scans[h * beams..(h + 1) * beams];
            self.lidar
                .cast(&self.lidar.spec().sensor_pose(&p.poses[k]), &scene, out);
            for r in out.iter_mut() {
                let mut v = (*r as f64).min(cfg.clip);
                if augment && cfg.noise_std > 0.0 {
                    v = (v + noise.sample(&mut rng)).max(0.0);
                }
                *r = v as f32;
            }
        }
        let risk = if cfg.risk() {
            let (obstacles, walls) = self.scene_at(i);
            cfg.risk_labels(&obstacles, &walls)
        } else {
            Vec::new()
        };
        let mut point = Point {
            scans,
            goal: [p.goal.x as f32, p.goal.y as f32],
            velocity: [p.vel.v as f32, p.vel.omega as f32],
            cmd: [p.cmd.v as f32, p.cmd.omega as f32],
            risk,
        };
        if augment && rng.random_bool(cfg.mirror_prob) {
            point.mirror(beams, cfg.risk_bins[1]);
        }
        point
    }
}

impl DemoDataset {
    /// The state of point `i` as a risk label sees it, in the body frame at its last scan:
    /// every scripted obstacle and Roomba at its position and velocity then (moving on at
    /// that velocity), and the field's walls as segments (a box as its four edges). The same
    /// for every epoch: a demonstration has no random scene.
    fn scene_at(&self, i: usize) -> (Vec<Obstacle>, Vec<Segment>) {
        let p = &self.points[i];
        let (world, track) = &self.fields[&(p.field, p.roombas)];
        let pose = p.poses[MAX_HISTORY - 1];
        let t = p.times[MAX_HISTORY - 1];
        let mut obstacles: Vec<Obstacle> = world
            .field
            .scripted()
            .iter()
            .map(|d| {
                body_frame_obstacle(&pose, d.motion.position(t), d.motion.velocity(t), d.radius)
            })
            .collect();
        if let Some(tr) = track {
            obstacles.extend(
                tr.at(t)
                    .iter()
                    .map(|&(c, v)| body_frame_obstacle(&pose, c, v, tr.radius)),
            );
        }
        let walls = body_frame_walls(&pose, &world.walls, &world.wall_segments);
        (obstacles, walls)
    }
}
