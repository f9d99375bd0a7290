//! `dyna_lflh._core`: the Rust side of the Python package. The Python modules
//! (`dyna_lflh/__init__.py`, `envs.py`) build the gymnasium environments on these classes.
//!
//! - [`Sim`]: one suite (DynaBARN set A or B, the arena, random fields, the validation
//!   worlds) and the episode being stepped on it, through `lflh_sim::suite::Suite::episode`,
//!   so an episode driven from Python is the episode `dyna-lflh eval` runs;
//! - [`Planner`]: any planner `dyna-lflh eval --planner` takes, driving a [`Sim`];
//! - [`BatchSim`]: N simulations stepped in parallel, scans written into one array;
//! - [`LearnedPolicy`]: a trained learned planner as a function (scan history, goal) → command;
//! - `decode`: the hallucination decoder's JSON interface (`dyna-lflh hallucinate decode`);
//! - `summarize`: the outcome statistics of `episodes.csv` rows, with Wilson intervals.
//!
//! Every failure is a Python exception carrying the Rust message; nothing here panics on
//! input from Python.

use lflh_config::Config;
use lflh_core::{Scan, Twist, Vec2};
use lflh_planners::path::PathLengths;
use lflh_planners::{LocalPlanner, PlannerFactory};
use lflh_sim::SimConfig;
use lflh_sim::episode::Outcome;
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Suite, SuiteEpisode, Summary};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use rayon::prelude::*;

/// At most this many scans wait for a [`Planner`] between two of its calls (a planner keeps
/// a history of a few; a policy that never asks one must not grow memory).
const MAX_PENDING: usize = 32;

fn value_err(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn config(text: Option<&str>) -> PyResult<Config> {
    match text {
        None => Ok(Config::default()),
        Some(t) => Config::parse(t).map_err(value_err),
    }
}

fn build_suite(kind: &str, set: &str, fields: usize, cfg: &Config) -> PyResult<Suite> {
    let global = &cfg.global_planner;
    match kind {
        "dynabarn" => {
            let set = match set.to_ascii_lowercase().as_str() {
                "a" => lflh_sim::bundle::WorldSet::A,
                "b" => lflh_sim::bundle::WorldSet::B,
                other => {
                    return Err(value_err(format!(
                        "unknown DynaBARN set `{other}` (a or b)"
                    )));
                }
            };
            Suite::dynabarn_bundled(set, cfg.dynabarn.clone(), global).map_err(value_err)
        }
        "arena" => Suite::arena(cfg.arena.clone(), global).map_err(value_err),
        "field" => {
            if !(1..=100_000).contains(&fields) {
                return Err(value_err(format!(
                    "fields must be 1 … 100000 (got {fields})"
                )));
            }
            Ok(Suite::random_fields(cfg.field.clone(), fields, global))
        }
        "dynagen" => Suite::dynagen(&cfg.dynagen, cfg.dynabarn.clone(), global).map_err(value_err),
        "barn" => {
            let worlds = lflh_sim::barn::bundled().map_err(value_err)?;
            Suite::barn(worlds, cfg.barn.clone(), global, cfg.sim.robot.width / 2.0)
                .map_err(value_err)
        }
        other => Err(value_err(format!(
            "unknown suite `{other}` (dynabarn, arena, field, dynagen or barn)"
        ))),
    }
}

/// One suite and the episode being stepped on it.
#[pyclass(module = "dyna_lflh._core", unsendable)]
pub struct Sim {
    suite: std::sync::Arc<Suite>,
    sim: SimConfig,
    goal_distance: f64,
    ep: Option<SuiteEpisode>,
    /// The episode's global path lengths, for its local goal at every step.
    lengths: PathLengths,
    pending: std::collections::VecDeque<Scan>,
}

impl Sim {
    fn episode(&self) -> PyResult<&SuiteEpisode> {
        self.ep
            .as_ref()
            .ok_or_else(|| PyRuntimeError::new_err("call reset() before stepping"))
    }

    /// Runs to the next command (or the end), keeping the scans for a planner when `keep`.
    fn advance(&mut self, keep: bool) {
        let ep = self.ep.as_mut().expect("an episode");
        let pending = &mut self.pending;
        ep.episode.advance(&mut ep.rng, None, &mut |s| {
            if keep {
                if pending.len() == MAX_PENDING {
                    pending.pop_front();
                }
                pending.push_back(s.clone());
            }
        });
    }

    fn start(&mut self, world: usize, trial: usize, seed: u64) -> PyResult<()> {
        let n = self.suite.world_count();
        if world >= n {
            return Err(value_err(format!(
                "world {world} is out of range: the suite has {n} worlds"
            )));
        }
        let spec = EpisodeSpec { world, trial };
        self.ep = Some(
            self.suite
                .episode(spec, seed, &self.sim)
                .map_err(value_err)?,
        );
        self.lengths = PathLengths::new(
            self.ep
                .as_ref()
                .expect("an episode")
                .episode
                .observation()
                .global_path,
        );
        self.pending.clear();
        self.advance(true);
        Ok(())
    }

    fn command(&mut self, v: f64, omega: f64) -> PyResult<bool> {
        let ep = self
            .ep
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("call reset() before step()"))?;
        if ep.episode.is_done() {
            return Err(PyRuntimeError::new_err(
                "the episode has ended: call reset()",
            ));
        }
        if !(v.is_finite() && omega.is_finite()) {
            return Err(value_err(format!(
                "the action must be finite (got v = {v}, omega = {omega})"
            )));
        }
        ep.episode.command(Twist::new(v, omega));
        self.advance(true);
        Ok(self.ep.as_ref().expect("an episode").episode.is_done())
    }

    fn local_goal_vec(&self) -> PyResult<Vec2> {
        let ep = &self.episode()?.episode;
        let obs = ep.observation();
        let pose = obs.odom.pose;
        let target = self.lengths.local_goal(
            obs.global_path,
            pose.position(),
            self.goal_distance,
            obs.goal,
        );
        Ok(pose.inverse_transform_point(target))
    }
}

#[pymethods]
impl Sim {
    /// `suite`: `dynabarn` (with `set` `a` or `b`), `arena`, `field` (`fields` seeded random
    /// fields) or `dynagen` (the validation worlds); `config`: TOML text as `--config` takes.
    #[new]
    #[pyo3(signature = (suite, set = "a", fields = 60, config = None))]
    fn new(suite: &str, set: &str, fields: usize, config: Option<&str>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        cfg.sim.step_ratios().map_err(value_err)?;
        Ok(Sim {
            suite: std::sync::Arc::new(build_suite(suite, set, fields, &cfg)?),
            sim: cfg.sim.clone(),
            goal_distance: cfg.planners.learned.goal_distance,
            ep: None,
            lengths: PathLengths::new(&[]),
            pending: Default::default(),
        })
    }

    /// Number of worlds of the suite.
    fn world_count(&self) -> usize {
        self.suite.world_count()
    }

    /// Name of world `w`.
    fn world_name(&self, w: usize) -> PyResult<String> {
        if w >= self.suite.world_count() {
            return Err(value_err(format!("world {w} is out of range")));
        }
        Ok(self.suite.world_name(w))
    }

    /// Starts trial `trial` of world `world` under run seed `seed` (the episode `dyna-lflh
    /// eval --seed SEED` runs as that world's trial), up to the first command.
    fn reset(&mut self, world: usize, trial: usize, seed: u64) -> PyResult<()> {
        self.start(world, trial, seed)
    }

    /// Applies (v, ω) until the next command is due; returns whether the episode ended.
    fn step(&mut self, v: f64, omega: f64) -> PyResult<bool> {
        self.command(v, omega)
    }

    /// Everything an environment step returns, in one native call: the latest scan clipped
    /// at the range (float32, a new array), the local goal and the velocity (float32
    /// pairs), whether the episode has ended, the distance to the goal and the time.
    #[allow(clippy::type_complexity)]
    fn observe<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<f32>>,
        bool,
        f64,
        f64,
    )> {
        let ep = &self.episode()?.episode;
        let mut scan = vec![0.0f32; ep.observation().scan.ranges.len()];
        let (mut goal, mut vel) = ([0.0f32; 2], [0.0f32; 2]);
        self.observe_rows(&mut scan, &mut goal, &mut vel);
        Ok((
            PyArray1::from_vec(py, scan),
            PyArray1::from_slice(py, &goal),
            PyArray1::from_slice(py, &vel),
            ep.is_done(),
            self.dist_now(),
            ep.time(),
        ))
    }

    /// The latest scan (ranges in m, first beam first, counter-clockwise).
    fn scan<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let ep = &self.episode()?.episode;
        Ok(PyArray1::from_slice(py, &ep.observation().scan.ranges))
    }

    /// The scans taken since a [`Planner`] last acted on this simulation (or, with none, the
    /// latest 32), oldest first, as (stamp in s, ranges in m): what a planner driving it is
    /// handed, for a policy that keeps its own history.
    fn pending_scans<'py>(&self, py: Python<'py>) -> Vec<(f64, Bound<'py, PyArray1<f32>>)> {
        self.pending
            .iter()
            .map(|s| (s.stamp, PyArray1::from_slice(py, &s.ranges)))
            .collect()
    }

    /// The local goal in the robot's frame (m): the point `planners.learned.goal_distance`
    /// along the global path, as the learned planners take it.
    fn local_goal(&self) -> PyResult<(f64, f64)> {
        let g = self.local_goal_vec()?;
        Ok((g.x, g.y))
    }

    /// The robot's velocity (v, ω).
    fn velocity(&self) -> PyResult<(f64, f64)> {
        let t = self.episode()?.episode.robot().twist;
        Ok((t.v, t.omega))
    }

    /// The robot's pose (x, y, yaw).
    fn pose(&self) -> PyResult<(f64, f64, f64)> {
        let p = self.episode()?.episode.robot().pose;
        Ok((p.x, p.y, p.yaw))
    }

    /// Simulated time (s).
    fn time(&self) -> PyResult<f64> {
        Ok(self.episode()?.episode.time())
    }

    /// Straight-line distance from the robot to the goal (m).
    fn goal_distance(&self) -> PyResult<f64> {
        self.episode()?;
        Ok(self.dist_now())
    }

    /// Whether the episode has ended.
    fn done(&self) -> PyResult<bool> {
        Ok(self.episode()?.episode.is_done())
    }

    /// The episode's `episodes.csv` row as JSON (final once it has ended).
    fn row(&self) -> PyResult<String> {
        serde_json::to_string(&self.episode()?.row()).map_err(value_err)
    }

    /// (beams, range_max, max_speed, max_yaw_rate, task time limit).
    fn spec(&self) -> (usize, f64, f64, f64) {
        (
            self.sim.lidar.beams,
            self.sim.lidar.range_max,
            self.sim.robot.max_speed,
            self.sim.robot.max_yaw_rate,
        )
    }

    /// What a top-down picture shows: (obstacles (x, y, r), walls (x0, y0, x1, y1), wall
    /// segments (x0, y0, x1, y1), global path (x, y), goal (x, y)).
    #[allow(clippy::type_complexity)]
    fn scene(
        &self,
    ) -> PyResult<(
        Vec<(f64, f64, f64)>,
        Vec<(f64, f64, f64, f64)>,
        Vec<(f64, f64, f64, f64)>,
        Vec<(f64, f64)>,
        (f64, f64),
    )> {
        let w = self.episode()?.episode.world();
        Ok((
            w.field
                .circles()
                .iter()
                .map(|c| (c.center.x, c.center.y, c.radius))
                .collect(),
            w.walls
                .iter()
                .map(|b| (b.min.x, b.min.y, b.max.x, b.max.y))
                .collect(),
            w.wall_segments
                .iter()
                .map(|s| (s.a.x, s.a.y, s.b.x, s.b.y))
                .collect(),
            w.task.global_path.iter().map(|p| (p.x, p.y)).collect(),
            (w.task.goal.x, w.task.goal.y),
        ))
    }
}

/// A planner of `dyna-lflh eval --planner`, driving a [`Sim`].
#[pyclass(module = "dyna_lflh._core", unsendable)]
pub struct Planner {
    factory: Box<dyn PlannerFactory>,
    inst: Option<Box<dyn LocalPlanner>>,
}

#[pymethods]
impl Planner {
    /// `name`: `straight`, `dwa`, `log-mppi`, `mppi`, `expert`, `dyna-lflh:DIR`, `lflh:DIR`,
    /// `bc:DIR`; `config`: TOML text (its `[planners]` section).
    #[new]
    #[pyo3(signature = (name, config = None))]
    fn new(name: &str, config: Option<&str>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        Ok(Planner {
            factory: lflh_config::planners::factory(name, &cfg.planners).map_err(value_err)?,
            inst: None,
        })
    }

    /// The planner's name.
    fn name(&self) -> String {
        self.factory.name()
    }

    /// A fresh planner for the episode `sim` has just started (the expert gets that
    /// episode's oracle, as under `dyna-lflh eval`).
    fn reset(&mut self, sim: &Sim) -> PyResult<()> {
        let ep = sim.episode()?;
        let mut p = self.factory.make_privileged(ep.oracle.clone());
        p.reset();
        self.inst = Some(p);
        Ok(())
    }

    /// The command (v, ω) for `sim`'s current step, after handing the planner every scan
    /// taken since its last call.
    fn act(&mut self, sim: &mut Sim) -> PyResult<(f64, f64)> {
        let p = self
            .inst
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("call reset(sim) before act(sim)"))?;
        let ep = sim
            .ep
            .as_ref()
            .ok_or_else(|| PyRuntimeError::new_err("call sim.reset() first"))?;
        if ep.episode.is_done() {
            return Err(PyRuntimeError::new_err("the episode has ended"));
        }
        for s in sim.pending.drain(..) {
            p.on_scan(&s);
        }
        let c = p.plan(&ep.episode.observation());
        Ok((c.v, c.omega))
    }
}

/// A trained learned planner as a function of its input (`dyna_lflh.load_planner`): the
/// scan history and goal in, the command out, with no simulator.
#[pyclass(module = "dyna_lflh._core", unsendable)]
pub struct LearnedPolicy {
    f: lflh_learn::planner::deploy::LearnedFactory,
}

#[pymethods]
impl LearnedPolicy {
    /// `method`: `dyna-lflh`, `lflh` or `bc`; `dir`: the training directory (its `best/`) or
    /// a checkpoint directory; `config`: TOML text (its `[planners.learned]` section).
    #[new]
    #[pyo3(signature = (method, dir, config = None))]
    fn new(method: &str, dir: &str, config: Option<&str>) -> PyResult<Self> {
        let cfg = self::config(config)?;
        let f = lflh_config::planners::learned(
            method,
            std::path::Path::new(dir),
            &cfg.planners.learned,
        )
        .map_err(value_err)?;
        Ok(LearnedPolicy { f })
    }

    /// The planner's name (as in `eval`'s reports).
    fn name(&self) -> String {
        self.f.name.clone()
    }

    /// (L, beams): the trained history length and beam count.
    fn input_shape(&self) -> (usize, usize) {
        self.f.input_shape()
    }

    /// The command (v, ω) for `scans` (an (n, beams) float32 array of ranges in metres,
    /// oldest first, one per 0.1 s, 1 ≤ n ≤ L), the local goal in the robot frame and the
    /// measured velocity (v, ω).
    #[pyo3(signature = (scans, goal, velocity = (0.0, 0.0)))]
    fn act(
        &self,
        scans: &Bound<'_, PyArray2<f32>>,
        goal: (f64, f64),
        velocity: (f64, f64),
    ) -> PyResult<(f64, f64)> {
        let ro = scans.try_readonly().map_err(value_err)?;
        let a = ro.as_array();
        let rows: Vec<Vec<f32>> = a.outer_iter().map(|r| r.to_vec()).collect();
        let refs: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
        let c = self
            .f
            .command_for(
                &refs,
                Vec2::new(goal.0, goal.1),
                Twist::new(velocity.0, velocity.1),
            )
            .map_err(value_err)?;
        Ok((c.v, c.omega))
    }
}

/// N simulations of one suite, stepped in parallel (rayon), their scans written into one
/// (N, beams) array.
#[pyclass(module = "dyna_lflh._core", unsendable)]
pub struct BatchSim {
    sims: Vec<Sim>,
    /// The vector environment's own loop ([`BatchSim::reset_all`], [`BatchSim::step_all`]):
    /// its seed, each simulation's episode count and last distance to its goal.
    auto: Option<AutoReset>,
}

/// Bookkeeping of [`BatchSim::step_all`]: every simulation draws its k-th episode (world,
/// trial) from a hash of (seed, index, k), so the draws are the same whatever the thread
/// count, whichever simulations end first and whichever autoreset mode steps them.
struct AutoReset {
    seed: u64,
    run_seed: u64,
    episodes: Vec<u64>,
    dist: Vec<f64>,
    /// The simulations whose episode ended in a `next_step` call: the next call restarts
    /// them instead of stepping them.
    waiting: Vec<bool>,
}

/// The observation of an episode's last step (scan, local goal, velocity), kept by
/// [`BatchSim::step_all`] before the restart that overwrites it.
type FinalObservation = (Vec<f32>, [f32; 2], [f32; 2]);

/// The three buffers of a batch of observations: scans (N, beams), goals and velocities
/// (N, 2).
type ObservationBuffers<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
);

/// Reward of a vector-environment step ended with `outcome` (none while running): the
/// bonus added to the progress (the README's reward; `envs.py` reads the same constants).
fn terminal_reward(outcome: Option<Outcome>) -> f64 {
    match outcome {
        Some(Outcome::Success) => SUCCESS_REWARD,
        Some(Outcome::Collision) => COLLISION_REWARD,
        _ => 0.0,
    }
}

/// Reward on reaching the goal.
const SUCCESS_REWARD: f64 = 10.0;
/// Reward on a collision.
const COLLISION_REWARD: f64 = -10.0;

impl Sim {
    /// Starts the `k`-th episode of simulation `i` of a [`BatchSim`] loop seeded `seed`
    /// (world and trial drawn by [`AutoReset`]'s rule) under the run seed `run_seed` (`eval
    /// --seed`).
    fn start_drawn(
        &mut self,
        (seed, run_seed): (u64, u64),
        i: usize,
        k: u64,
    ) -> Result<(), String> {
        let d = lflh_core::rng::derive_seed(seed, &[i as u64, k]);
        let world = (d % self.suite.world_count() as u64) as usize;
        let trial = ((d >> 32) % (1 << 31)) as usize;
        self.start(world, trial, run_seed)
            .map_err(|e| e.to_string())
    }

    /// Distance to the goal now (an episode exists).
    fn dist_now(&self) -> f64 {
        let ep = &self.ep.as_ref().expect("an episode").episode;
        ep.robot().pose.position().dist(ep.world().task.goal)
    }

    /// Writes the observation of the episode now: the scan clipped at the range (as the
    /// observation space bounds it), the local goal and the velocity.
    fn observe_rows(&self, scan: &mut [f32], goal: &mut [f32], vel: &mut [f32]) {
        let ep = &self.ep.as_ref().expect("an episode").episode;
        let max = self.sim.lidar.range_max as f32;
        for (d, &r) in scan.iter_mut().zip(&ep.observation().scan.ranges) {
            *d = r.min(max);
        }
        let g = self.local_goal_vec().expect("an episode");
        goal.copy_from_slice(&[g.x as f32, g.y as f32]);
        let t = ep.robot().twist;
        vel.copy_from_slice(&[t.v as f32, t.omega as f32]);
    }
}

impl BatchSim {
    /// The (N, 2) actions, flattened, or an error for a wrong shape or a non-finite value.
    fn actions(&self, actions: &numpy::PyReadonlyArray2<'_, f64>) -> PyResult<Vec<f64>> {
        check_shape(actions.shape(), "actions", &[self.sims.len(), 2])?;
        let a: Vec<f64> = actions.as_array().iter().copied().collect();
        if let Some(i) = a.iter().position(|x| !x.is_finite()) {
            return Err(value_err(format!(
                "the actions must be finite (row {} holds {})",
                i / 2,
                a[i]
            )));
        }
        Ok(a)
    }

    /// The (N, beams) and (N, 2) shapes of the observation buffers, or an error naming the
    /// wrong one.
    fn check_observation_shapes(
        &self,
        scans: &Bound<'_, PyArray2<f32>>,
        goals: &Bound<'_, PyArray2<f32>>,
        velocities: &Bound<'_, PyArray2<f32>>,
    ) -> PyResult<()> {
        let (n, beams) = (self.sims.len(), self.sims[0].sim.lidar.beams);
        check_shape(scans.shape(), "scans", &[n, beams])?;
        check_shape(goals.shape(), "goals", &[n, 2])?;
        check_shape(velocities.shape(), "velocities", &[n, 2])
    }

    /// Writes every simulation's observation into the buffers, in parallel
    /// ([`Sim::observe_rows`]).
    fn write_observations(
        &self,
        py: Python<'_>,
        scans: &Bound<'_, PyArray2<f32>>,
        goals: &Bound<'_, PyArray2<f32>>,
        velocities: &Bound<'_, PyArray2<f32>>,
    ) -> PyResult<()> {
        let (n, beams) = (self.sims.len(), self.sims[0].sim.lidar.beams);
        let mut sc = scans.try_readwrite().map_err(value_err)?;
        let mut go = goals.try_readwrite().map_err(value_err)?;
        let mut ve = velocities.try_readwrite().map_err(value_err)?;
        let sc = rows_mut(&mut sc, "scans", &[n, beams])?;
        let go = rows_mut(&mut go, "goals", &[n, 2])?;
        let ve = rows_mut(&mut ve, "velocities", &[n, 2])?;
        let sims = &self.sims;
        py.detach(|| {
            sims.par_iter()
                .zip(sc.par_chunks_exact_mut(beams))
                .zip(go.par_chunks_exact_mut(2).zip(ve.par_chunks_exact_mut(2)))
                .for_each(|((s, scan), (goal, vel))| s.observe_rows(scan, goal, vel))
        });
        Ok(())
    }
}

/// An error naming `name` unless an array's shape `got` is `want`.
fn check_shape(got: &[usize], name: &str, want: &[usize]) -> PyResult<()> {
    if got == want {
        Ok(())
    } else {
        Err(value_err(format!(
            "{name} must have shape {want:?}, got {got:?}"
        )))
    }
}

/// A C-contiguous writable view of `a` with `shape`, or an error naming `name`.
fn rows_mut<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a mut numpy::PyReadwriteArray<'_, T, D>,
    name: &str,
    shape: &[usize],
) -> PyResult<&'a mut [T]> {
    check_shape(a.shape(), name, shape)?;
    a.as_slice_mut()
        .map_err(|e| value_err(format!("{name} must be C-contiguous: {e}")))
}

#[pymethods]
impl BatchSim {
    /// `n` simulations of the suite `Sim(suite, set, fields, config)` names.
    #[new]
    #[pyo3(signature = (n, suite, set = "a", fields = 60, config = None))]
    fn new(
        n: usize,
        suite: &str,
        set: &str,
        fields: usize,
        config: Option<&str>,
    ) -> PyResult<Self> {
        if !(1..=4096).contains(&n) {
            return Err(value_err(format!("n must be 1 … 4096 (got {n})")));
        }
        let first = Sim::new(suite, set, fields, config)?;
        let mut sims = Vec::with_capacity(n);
        for _ in 1..n {
            sims.push(Sim {
                suite: first.suite.clone(),
                sim: first.sim.clone(),
                goal_distance: first.goal_distance,
                ep: None,
                lengths: PathLengths::new(&[]),
                pending: Default::default(),
            });
        }
        sims.insert(0, first);
        Ok(BatchSim { sims, auto: None })
    }

    /// Number of simulations.
    fn __len__(&self) -> usize {
        self.sims.len()
    }

    /// Starts simulation `i` on (world, trial, seed).
    fn reset_one(&mut self, i: usize, world: usize, trial: usize, seed: u64) -> PyResult<()> {
        let n = self.sims.len();
        self.sims
            .get_mut(i)
            .ok_or_else(|| value_err(format!("index {i} is out of range (n = {n})")))?
            .start(world, trial, seed)
    }

    /// Applies `actions` ((N, 2): v, ω) to every running simulation in parallel; returns
    /// which ones have ended (an ended one is not stepped: reset it).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: numpy::PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Vec<bool>> {
        let a = self.actions(&actions)?;
        if let Some(i) = self.sims.iter().position(|s| s.ep.is_none()) {
            return Err(PyRuntimeError::new_err(format!(
                "simulation {i} has not been reset"
            )));
        }
        let sims = &mut self.sims;
        py.detach(|| {
            sims.par_iter_mut()
                .zip(a.par_chunks_exact(2))
                .for_each(|(s, c)| {
                    let ep = &mut s.ep.as_mut().expect("reset").episode;
                    if !ep.is_done() {
                        ep.command(Twist::new(c[0], c[1]));
                        // No planner reads these scans: they are not kept.
                        s.advance(false);
                    }
                })
        });
        Ok(self
            .sims
            .iter()
            .map(|s| s.ep.as_ref().expect("reset").episode.is_done())
            .collect())
    }

    /// Writes every simulation's latest scan into `out` ((N, beams) float32, C order).
    fn scans_into(&self, out: &Bound<'_, PyArray2<f32>>) -> PyResult<()> {
        let beams = self.sims[0].sim.lidar.beams;
        if out.shape() != [self.sims.len(), beams] {
            return Err(value_err(format!(
                "out must have shape ({}, {beams}), got {:?}",
                self.sims.len(),
                out.shape()
            )));
        }
        let mut rw = out.try_readwrite().map_err(value_err)?;
        let dst = rw
            .as_slice_mut()
            .map_err(|e| value_err(format!("out must be C-contiguous: {e}")))?;
        for (s, row) in self.sims.iter().zip(dst.chunks_exact_mut(beams)) {
            let ep = &s.episode()?.episode;
            row.copy_from_slice(&ep.observation().scan.ranges);
        }
        Ok(())
    }

    /// Local goals (N, 2) in each robot's frame and velocities (N, 2).
    #[allow(clippy::type_complexity)]
    fn state<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let mut g = Vec::with_capacity(self.sims.len() * 2);
        let mut v = Vec::with_capacity(self.sims.len() * 2);
        for s in &self.sims {
            let l = s.local_goal_vec()?;
            g.extend([l.x, l.y]);
            let t = s.episode()?.episode.robot().twist;
            v.extend([t.v, t.omega]);
        }
        let n = self.sims.len();
        let g = PyArray1::from_vec(py, g).reshape([n, 2])?;
        let v = PyArray1::from_vec(py, v).reshape([n, 2])?;
        Ok((g, v))
    }

    /// Starts every simulation on its first episode of the loop `seed` (world and trial
    /// drawn per simulation from (seed, index, episode number); `run_seed` is `eval --seed`) and
    /// writes the first observations: `scans` (N, beams) float32 clipped at the range,
    /// `goals` and `velocities` (N, 2) float32. The start of [`BatchSim::step_all`]'s loop.
    fn reset_all(
        &mut self,
        py: Python<'_>,
        seed: u64,
        run_seed: u64,
        scans: &Bound<'_, PyArray2<f32>>,
        goals: &Bound<'_, PyArray2<f32>>,
        velocities: &Bound<'_, PyArray2<f32>>,
    ) -> PyResult<()> {
        self.check_observation_shapes(scans, goals, velocities)?;
        let sims = &mut self.sims;
        let dist: Vec<Result<f64, String>> = py.detach(|| {
            sims.par_iter_mut()
                .enumerate()
                .map(|(i, s)| {
                    s.start_drawn((seed, run_seed), i, 0)?;
                    Ok(s.dist_now())
                })
                .collect()
        });
        let dist = dist
            .into_iter()
            .collect::<Result<Vec<_>, _>>()
            .map_err(value_err)?;
        self.auto = Some(AutoReset {
            seed,
            run_seed,
            episodes: vec![0; self.sims.len()],
            dist,
            waiting: vec![false; self.sims.len()],
        });
        self.write_observations(py, scans, goals, velocities)
    }

    /// One step of the vector environment, all in Rust and in parallel: applies `actions`
    /// ((N, 2) float64, v and ω), writes each reward (progress towards the goal in m, ±10 on
    /// success or collision) into `rewards` (N,) float64 and the end flags into `terminated`
    /// (success or collision) and `truncated` (time limit) (N,) bool, starts a new episode
    /// wherever one ended (drawn as [`BatchSim::reset_all`] draws), and writes the
    /// observations (of the new episode where one ended) as `reset_all` does. Returns the
    /// ended episodes as (index, `episodes.csv` row as JSON).
    ///
    /// `final_observations` (scans, goals, velocities buffers shaped as the observation
    /// buffers): where an episode ended, its last observation is written into its row there
    /// before the restart (the other rows are left as they are); nothing else changes.
    ///
    /// `next_step = True` (gymnasium's next-step autoreset): an episode that ends is not
    /// restarted, so the observations written are its last ones; the next call restarts
    /// that simulation instead of stepping it (its action is ignored) and writes the new
    /// episode's first observation with reward 0 and both end flags false. The k-th episode
    /// of simulation i is the same in both modes. A same-step call while restarts are due
    /// (after a `next_step` call that ended an episode) is refused.
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (
        actions, scans, goals, velocities, rewards, terminated, truncated,
        *, next_step = false, final_observations = None
    ))]
    fn step_all<'py>(
        &mut self,
        py: Python<'py>,
        actions: numpy::PyReadonlyArray2<'py, f64>,
        scans: &Bound<'py, PyArray2<f32>>,
        goals: &Bound<'py, PyArray2<f32>>,
        velocities: &Bound<'py, PyArray2<f32>>,
        rewards: &Bound<'py, PyArray1<f64>>,
        terminated: &Bound<'py, PyArray1<bool>>,
        truncated: &Bound<'py, PyArray1<bool>>,
        next_step: bool,
        final_observations: Option<ObservationBuffers<'py>>,
    ) -> PyResult<Vec<(usize, String)>> {
        let n = self.sims.len();
        let Some(auto) = self.auto.as_ref() else {
            return Err(PyRuntimeError::new_err(
                "call reset_all() before step_all()",
            ));
        };
        if !next_step && let Some(i) = auto.waiting.iter().position(|&w| w) {
            return Err(PyRuntimeError::new_err(format!(
                "simulation {i} waits for its restart: a next_step call ended its episode, \
                 so step_all(next_step=True) must follow"
            )));
        }
        if next_step && final_observations.is_some() {
            return Err(value_err(
                "final_observations are for same-step calls: with next_step the observations \
                 written are the final ones",
            ));
        }
        let a = self.actions(&actions)?;
        // Every shape is checked before anything is stepped.
        self.check_observation_shapes(scans, goals, velocities)?;
        if let Some((fs, fg, fv)) = &final_observations {
            self.check_observation_shapes(fs, fg, fv)?;
            // No buffer may share memory with another (each is written in turn).
            let _all = [scans, goals, velocities, fs, fg, fv]
                .iter()
                .map(|b| b.try_readwrite())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| value_err(format!("the observation buffers must not overlap: {e}")))?;
        }
        let want_final = final_observations.is_some();
        let beams = self.sims[0].sim.lidar.beams;
        let mut re = rewards.try_readwrite().map_err(value_err)?;
        let mut te = terminated.try_readwrite().map_err(value_err)?;
        let mut tr = truncated.try_readwrite().map_err(value_err)?;
        let re = rows_mut(&mut re, "rewards", &[n])?;
        let te = rows_mut(&mut te, "terminated", &[n])?;
        let tr = rows_mut(&mut tr, "truncated", &[n])?;
        let auto = self.auto.as_mut().expect("checked above");
        let seed = (auto.seed, auto.run_seed);
        let sims = &mut self.sims;
        type Ended = Option<(usize, String, Option<FinalObservation>)>;
        let ended: Vec<Result<Ended, String>> = py.detach(|| {
            sims.par_iter_mut()
                .zip(a.par_chunks_exact(2))
                .zip(
                    auto.episodes
                        .par_iter_mut()
                        .zip(auto.dist.par_iter_mut().zip(auto.waiting.par_iter_mut())),
                )
                .zip(
                    re.par_iter_mut()
                        .zip(te.par_iter_mut().zip(tr.par_iter_mut())),
                )
                .enumerate()
                .map(|(i, (((s, c), (k, (dist, wait))), (rew, (term, trunc))))| {
                    if *wait {
                        // Next-step autoreset: the episode ended in the previous call.
                        *wait = false;
                        *k += 1;
                        s.start_drawn(seed, i, *k)?;
                        *dist = s.dist_now();
                        (*rew, *term, *trunc) = (0.0, false, false);
                        return Ok(None);
                    }
                    let ep = &mut s.ep.as_mut().expect("reset_all").episode;
                    ep.command(Twist::new(c[0], c[1]));
                    // No planner reads these scans: they are not kept.
                    s.advance(false);
                    let d = s.dist_now();
                    let ep = &s.ep.as_ref().expect("reset_all");
                    let done = ep.episode.is_done();
                    let outcome = done.then(|| ep.episode.result().outcome);
                    *rew = *dist - d + terminal_reward(outcome);
                    *term = matches!(outcome, Some(Outcome::Success | Outcome::Collision));
                    *trunc = matches!(outcome, Some(Outcome::Timeout));
                    let row = if done {
                        let row = serde_json::to_string(&ep.row()).map_err(|e| e.to_string())?;
                        let last = want_final.then(|| {
                            let mut f: FinalObservation = (vec![0.0; beams], [0.0; 2], [0.0; 2]);
                            s.observe_rows(&mut f.0, &mut f.1, &mut f.2);
                            f
                        });
                        if next_step {
                            *wait = true;
                        } else {
                            *k += 1;
                            s.start_drawn(seed, i, *k)?;
                        }
                        Some((i, row, last))
                    } else {
                        None
                    };
                    *dist = s.dist_now();
                    Ok(row)
                })
                .collect()
        });
        let mut out = Vec::new();
        let mut last = Vec::new();
        for r in ended {
            if let Some((i, row, f)) = r.map_err(value_err)? {
                out.push((i, row));
                last.extend(f.map(|f| (i, f)));
            }
        }
        if let Some((fs, fg, fv)) = &final_observations {
            let mut fs = fs.try_readwrite().map_err(value_err)?;
            let mut fg = fg.try_readwrite().map_err(value_err)?;
            let mut fv = fv.try_readwrite().map_err(value_err)?;
            let fs = rows_mut(&mut fs, "final scans", &[n, beams])?;
            let fg = rows_mut(&mut fg, "final goals", &[n, 2])?;
            let fv = rows_mut(&mut fv, "final velocities", &[n, 2])?;
            for (i, (scan, goal, vel)) in last {
                fs[i * beams..(i + 1) * beams].copy_from_slice(&scan);
                fg[i * 2..i * 2 + 2].copy_from_slice(&goal);
                fv[i * 2..i * 2 + 2].copy_from_slice(&vel);
            }
        }
        self.write_observations(py, scans, goals, velocities)?;
        Ok(out)
    }

    /// Simulation `i`'s row as JSON.
    fn row(&self, i: usize) -> PyResult<String> {
        let s = self
            .sims
            .get(i)
            .ok_or_else(|| value_err(format!("index {i} is out of range")))?;
        s.row()
    }

    /// Each simulation's straight-line distance to its goal (m).
    fn goal_distances(&self) -> PyResult<Vec<f64>> {
        self.sims.iter().map(|s| s.goal_distance()).collect()
    }
}

/// Solves a decoder problem file (the JSON of `dyna-lflh hallucinate decode`) and returns the
/// solutions as JSON: one per problem, an `error` entry where a problem is malformed.
#[pyfunction]
fn decode_json(py: Python<'_>, text: &str) -> PyResult<String> {
    let out = py
        .detach(|| lflh_learn::decode_file::solve_file(text))
        .map_err(value_err)?;
    serde_json::to_string(&out).map_err(value_err)
}

/// The outcome statistics of `rows` (a JSON list of `episodes.csv` rows) as `dyna-lflh
/// eval`'s `summary.json`: per tier and overall, with 95 % Wilson intervals.
#[pyfunction]
#[pyo3(signature = (rows, suite, planner, seed, trials))]
fn summarize(rows: &str, suite: &str, planner: &str, seed: u64, trials: usize) -> PyResult<String> {
    let rows: Vec<EpisodeRow> = serde_json::from_str(rows).map_err(value_err)?;
    serde_json::to_string(&Summary::new(suite, planner, seed, trials, &rows)).map_err(value_err)
}

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Sim>()?;
    m.add_class::<Planner>()?;
    m.add_class::<BatchSim>()?;
    m.add("SUCCESS_REWARD", SUCCESS_REWARD)?;
    m.add("COLLISION_REWARD", COLLISION_REWARD)?;
    m.add_class::<LearnedPolicy>()?;
    m.add_function(wrap_pyfunction!(decode_json, m)?)?;
    m.add_function(wrap_pyfunction!(summarize, m)?)?;
    Ok(())
}
