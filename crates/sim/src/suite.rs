//! Benchmark suites, the parallel episode runner, and outcome statistics.
//!
//! Every episode is fully determined by (suite, world, trial, seed): the world instance
//! (obstacle phase, Roomba placement) and the LiDAR noise come from generators seeded by
//! hashing those four, so episodes can run in any order, on any number of threads or
//! machines, and give the same rows.

use crate::arena::ArenaConfig;
use crate::dynabarn::{DynaBarnTask, KeyframeLibrary, WorldFile, load_world, world_files};
use crate::episode::{
    Contact, ContactDetail, Episode, EpisodeObserver, EpisodeResult, Outcome, SimConfig,
    run_episode,
};
use crate::error::{LoadError, SimError};
use crate::random_field::RandomFieldConfig;
use crate::world::{Tier, World};
use lflh_core::Vec2;
use lflh_core::rng::{derive_seed, hash_str, rng_for};
use lflh_planners::global::GlobalPlannerConfig;
use lflh_planners::{LocalPlanner, PlannerFactory};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Where a suite's worlds come from.
#[derive(Debug, Clone)]
pub enum SuiteSource {
    /// DynaBARN world files.
    DynaBarn {
        /// Parsed worlds, in index order.
        worlds: Vec<WorldFile>,
        /// Task definition.
        task: DynaBarnTask,
        /// Global path of each world (planned once, on its static map).
        paths: Vec<Vec<Vec2>>,
    },
    /// The Roomba arena (one layout, trials differ by seed).
    Arena {
        /// Layout and task.
        cfg: ArenaConfig,
        /// Global path.
        path: Vec<Vec2>,
    },
    /// Static BARN worlds ([`crate::barn`]).
    Barn {
        /// The worlds, in index order.
        worlds: Vec<crate::barn::BarnWorld>,
        /// The task.
        task: crate::barn::BarnTask,
        /// The global planner of the LiDAR-built map.
        global: GlobalPlannerConfig,
        /// The robot's inscribed radius (the map's fallback clearance).
        inscribed: f64,
    },
    /// `count` random dynamic fields.
    RandomField {
        /// Generator.
        cfg: RandomFieldConfig,
        /// Number of distinct fields.
        count: usize,
        /// Global planner for each field's static map.
        global: GlobalPlannerConfig,
    },
}

/// A named set of worlds to evaluate on.
#[derive(Debug, Clone)]
pub struct Suite {
    /// Name used in reports and seeds (`dynabarn`, `arena`, `field`).
    pub name: String,
    /// Worlds and task.
    pub source: SuiteSource,
}

impl EpisodeRow {
    /// This row with the outcome figures of `r`.
    pub fn with_result(self, r: &EpisodeResult) -> EpisodeRow {
        EpisodeRow {
            outcome: r.outcome,
            time_s: r.time - r.clock_start,
            path_length_m: r.path_length,
            min_clearance_m: r.min_clearance,
            invalid_commands: r.invalid_commands,
            contact: r.contact,
            contact_detail: r.contact_detail,
            ..self
        }
    }
}

/// An episode of a suite stepped from outside ([`Suite::episode`]).
pub struct SuiteEpisode {
    /// The episode.
    pub episode: Episode,
    /// Its LiDAR noise (pass to [`Episode::advance`]).
    pub rng: lflh_core::rng::Rng,
    /// What the privileged expert sees of this episode's world (its future included).
    pub oracle: lflh_planners::expert::Oracle,
    row: EpisodeRow,
}

impl SuiteEpisode {
    /// The `episodes.csv` row of the episode as it stands (final once it has ended).
    pub fn row(&self) -> EpisodeRow {
        self.row.clone().with_result(self.episode.result())
    }
}

/// One episode to run: which world of the suite, which trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct EpisodeSpec {
    /// Position of the world in the suite.
    pub world: usize,
    /// Trial number (0-based).
    pub trial: usize,
}

/// One row of `episodes.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Suite name.
    pub suite: String,
    /// World name.
    pub world: String,
    /// World index (−1 when the world has none).
    pub world_index: i64,
    /// Difficulty bin.
    pub tier: Tier,
    /// Trial number.
    pub trial: usize,
    /// Number of obstacles.
    pub obstacles: usize,
    /// How the episode ended.
    pub outcome: Outcome,
    /// Simulated seconds at the end, counted from the clock's start (BARN: once the robot
    /// has moved 0.1 m; elsewhere from the episode's start).
    pub time_s: f64,
    /// Distance driven (m).
    pub path_length_m: f64,
    /// Smallest clearance (m).
    pub min_clearance_m: f64,
    /// Non-finite commands replaced by a stop.
    pub invalid_commands: u32,
    /// Obstacle clock offset T₀ of the trial (s; 0 where not applicable).
    pub phase_offset_s: f64,
    /// What a collision touched (none for other outcomes; rows written before this field
    /// existed read as none).
    #[serde(default)]
    pub contact: Option<Contact>,
    /// How a collision with a disc came about (`episodes.jsonl` only; absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_detail: Option<ContactDetail>,
    /// BARN's optimal time OT of the world (its reference path at 2 m/s), which the score
    /// divides by the traversal time (`episodes.jsonl` only; absent for other suites).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimal_time_s: Option<f64>,
}

impl Suite {
    /// The static BARN suite on `worlds` ([`crate::barn::bundled`] or
    /// [`crate::barn::load_dir`]), named `barn`; `inscribed` is the robot's inscribed radius.
    pub fn barn(
        worlds: Vec<crate::barn::BarnWorld>,
        task: crate::barn::BarnTask,
        global: &GlobalPlannerConfig,
        inscribed: f64,
    ) -> Result<Suite, LoadError> {
        task.validate()
            .map_err(|e| LoadError::new(Path::new("[barn]"), e.to_string()))?;
        Ok(Suite {
            name: "barn".into(),
            source: SuiteSource::Barn {
                worlds,
                task,
                global: global.clone(),
                inscribed,
            },
        })
    }

    /// The DynaBARN suite from a world file or directory and a keyframe file; each world's
    /// global path is planned once on its static map with `global`.
    pub fn dynabarn(
        worlds: &Path,
        keyframes: &Path,
        task: DynaBarnTask,
        global: &GlobalPlannerConfig,
    ) -> Result<Suite, LoadError> {
        Self::dynabarn_lib(worlds, &KeyframeLibrary::load(keyframes)?, task, global)
    }

    /// [`Suite::dynabarn`] with the keyframes already read.
    pub fn dynabarn_lib(
        worlds: &Path,
        lib: &KeyframeLibrary,
        task: DynaBarnTask,
        global: &GlobalPlannerConfig,
    ) -> Result<Suite, LoadError> {
        let files = world_files(worlds)?;
        let worlds = files
            .par_iter()
            .map(|f| load_world(f, lib))
            .collect::<Result<Vec<_>, _>>()?;
        Self::dynabarn_worlds(worlds, task, global)
    }

    /// The DynaBARN suite on the world set shipped with the program
    /// ([`crate::bundle`]): the same worlds, obstacles and episodes as its Gazebo files.
    pub fn dynabarn_bundled(
        set: crate::bundle::WorldSet,
        task: DynaBarnTask,
        global: &GlobalPlannerConfig,
    ) -> Result<Suite, LoadError> {
        let lib = crate::bundle::keyframes()?;
        Self::dynabarn_worlds(crate::bundle::worlds(set, &lib)?, task, global)
    }

    /// The DynaBARN suite on worlds already read.
    pub fn dynabarn_worlds(
        worlds: Vec<WorldFile>,
        task: DynaBarnTask,
        global: &GlobalPlannerConfig,
    ) -> Result<Suite, LoadError> {
        let paths = worlds
            .par_iter()
            .map(|w| w.global_path(&task, global))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Suite {
            name: "dynabarn".into(),
            source: SuiteSource::DynaBarn {
                worlds,
                task,
                paths,
            },
        })
    }

    /// The validation suite: DynaBARN-style generated worlds ([`crate::dynagen`]), named
    /// `dynagen`, with DynaBARN's task.
    pub fn dynagen(
        cfg: &crate::dynagen::DynaGenConfig,
        task: DynaBarnTask,
        global: &GlobalPlannerConfig,
    ) -> Result<Suite, LoadError> {
        let worlds = cfg.worlds();
        let paths = worlds
            .par_iter()
            .map(|w| w.global_path(&task, global))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Suite {
            name: "dynagen".into(),
            source: SuiteSource::DynaBarn {
                worlds,
                task,
                paths,
            },
        })
    }

    /// The Roomba arena suite.
    pub fn arena(cfg: ArenaConfig, global: &GlobalPlannerConfig) -> Result<Suite, SimError> {
        let path = cfg.global_path(global)?;
        Ok(Suite {
            name: "arena".into(),
            source: SuiteSource::Arena { cfg, path },
        })
    }

    /// A suite of `count` random fields.
    pub fn random_fields(
        cfg: RandomFieldConfig,
        count: usize,
        global: &GlobalPlannerConfig,
    ) -> Suite {
        Suite {
            name: "field".into(),
            source: SuiteSource::RandomField {
                cfg,
                count,
                global: global.clone(),
            },
        }
    }

    /// Number of distinct worlds.
    pub fn world_count(&self) -> usize {
        match &self.source {
            SuiteSource::DynaBarn { worlds, .. } => worlds.len(),
            SuiteSource::Arena { .. } => 1,
            SuiteSource::Barn { worlds, .. } => worlds.len(),
            SuiteSource::RandomField { count, .. } => *count,
        }
    }

    /// Every (world, trial) pair, world-major.
    pub fn episodes(&self, trials: usize) -> Vec<EpisodeSpec> {
        (0..self.world_count())
            .flat_map(|w| (0..trials).map(move |trial| EpisodeSpec { world: w, trial }))
            .collect()
    }

    /// Name of world `w` (file stem for DynaBARN).
    pub fn world_name(&self, w: usize) -> String {
        match &self.source {
            SuiteSource::DynaBarn { worlds, .. } => worlds[w].name(),
            SuiteSource::Arena { .. } => "arena".into(),
            SuiteSource::Barn { worlds, .. } => worlds[w].name.clone(),
            SuiteSource::RandomField { .. } => format!("field_{w}"),
        }
    }

    /// Index of world `w` (−1 when it has none).
    pub fn world_index(&self, w: usize) -> i64 {
        match &self.source {
            SuiteSource::DynaBarn { worlds, .. } => worlds[w].index.map_or(-1, |i| i as i64),
            SuiteSource::Arena { .. } => -1,
            SuiteSource::Barn { worlds, .. } => worlds[w].index.map_or(-1, |i| i as i64),
            SuiteSource::RandomField { .. } => w as i64,
        }
    }

    /// Seed of everything random in episode `spec`: a hash of suite, world name, trial and
    /// the run's seed, independent of the order and place episodes run in.
    pub fn episode_seed(&self, spec: EpisodeSpec, seed: u64) -> u64 {
        derive_seed(
            seed,
            &[
                hash_str(&self.name),
                hash_str(&self.world_name(spec.world)),
                spec.trial as u64,
            ],
        )
    }

    /// The world instance of an episode and its obstacle clock offset.
    pub fn build(&self, spec: EpisodeSpec, seed: u64) -> Result<(World, f64, Tier), SimError> {
        let s = self.episode_seed(spec, seed);
        match &self.source {
            SuiteSource::DynaBarn {
                worlds,
                task,
                paths,
            } => {
                let wf = &worlds[spec.world];
                let mut rng = rng_for(s, &[1]);
                let (w, t0) = wf.instantiate(task, &paths[spec.world], &mut rng);
                Ok((w, t0, wf.tier()))
            }
            SuiteSource::Arena { cfg, path } => Ok((
                cfg.instantiate(derive_seed(s, &[1]), path)?,
                0.0,
                Tier::Other,
            )),
            SuiteSource::Barn {
                worlds,
                task,
                global,
                inscribed,
            } => Ok((
                worlds[spec.world].instantiate(task, global, *inscribed),
                0.0,
                Tier::Other,
            )),
            SuiteSource::RandomField { cfg, global, .. } => {
                // Fields are fixed per world; trials vary only the LiDAR noise.
                let field_seed = derive_seed(seed, &[hash_str(&self.name), spec.world as u64]);
                let mut w = cfg.generate(field_seed, global);
                w.name = self.world_name(spec.world);
                Ok((w, 0.0, Tier::Other))
            }
        }
    }

    /// Runs one episode.
    pub fn run_one(
        &self,
        spec: EpisodeSpec,
        factory: &dyn PlannerFactory,
        sim: &SimConfig,
        seed: u64,
    ) -> Result<(EpisodeRow, EpisodeResult), SimError> {
        self.run_one_observed(spec, factory, sim, seed, None)
    }

    /// Runs one episode, showing it to `observer` (a recorder, say) as it runs.
    pub fn run_one_observed(
        &self,
        spec: EpisodeSpec,
        factory: &dyn PlannerFactory,
        sim: &SimConfig,
        seed: u64,
        observer: Option<&mut dyn EpisodeObserver>,
    ) -> Result<(EpisodeRow, EpisodeResult), SimError> {
        let (world, t0, tier) = self.build(spec, seed)?;
        let mut planner = factory.make_privileged(oracle_of(&world, sim));
        self.run_built(
            spec,
            seed,
            (world, t0, tier),
            planner.as_mut(),
            sim,
            observer,
        )
    }

    /// Runs episode `spec` in `built` (what [`Suite::build`] gave for it) with `planner`:
    /// the same LiDAR noise and outcome record as [`Suite::run_one`], for planners that live
    /// elsewhere (behind a ROS bridge, say).
    pub fn run_built(
        &self,
        spec: EpisodeSpec,
        seed: u64,
        built: (World, f64, Tier),
        planner: &mut dyn LocalPlanner,
        sim: &SimConfig,
        mut observer: Option<&mut dyn EpisodeObserver>,
    ) -> Result<(EpisodeRow, EpisodeResult), SimError> {
        let (world, t0, tier) = built;
        let row = self.row_of(spec, &world, t0, tier);
        let mut rng = rng_for(self.episode_seed(spec, seed), &[2]);
        let r = match observer.as_mut() {
            Some(o) => run_episode(world, planner, sim, &mut rng, Some(&mut **o))?,
            None => run_episode(world, planner, sim, &mut rng, None)?,
        };
        let row = row.with_result(&r);
        if let Some(o) = observer.as_mut() {
            o.finish(&row, &r)?;
        }
        Ok((row, r))
    }

    /// The row of episode `spec` in `world` before it runs (its outcome figures are filled
    /// in by [`EpisodeRow::with_result`]).
    fn row_of(&self, spec: EpisodeSpec, world: &World, t0: f64, tier: Tier) -> EpisodeRow {
        EpisodeRow {
            suite: self.name.clone(),
            world: world.name.clone(),
            world_index: self.world_index(spec.world),
            tier,
            trial: spec.trial,
            obstacles: world.field.len(),
            outcome: Outcome::Timeout,
            time_s: 0.0,
            path_length_m: 0.0,
            min_clearance_m: 0.0,
            invalid_commands: 0,
            phase_offset_s: t0,
            contact: None,
            contact_detail: None,
            optimal_time_s: match &self.source {
                SuiteSource::Barn { worlds, task, .. } => {
                    Some(worlds[spec.world].optimal_time(task))
                }
                _ => None,
            },
        }
    }

    /// The BARN worlds of the suite, when it is the BARN suite.
    pub fn barn_worlds(&self) -> Option<&[crate::barn::BarnWorld]> {
        match &self.source {
            SuiteSource::Barn { worlds, .. } => Some(worlds),
            _ => None,
        }
    }

    /// Episode `spec` of the suite, to be stepped from outside ([`Episode`]): the world,
    /// LiDAR noise and outcome record of [`Suite::run_one`] for a driver that is not a
    /// [`LocalPlanner`] (a Python policy, say). A planner driven through it takes the same
    /// decisions, and the episode ends the same, as under [`Suite::run_one`].
    pub fn episode(
        &self,
        spec: EpisodeSpec,
        seed: u64,
        sim: &SimConfig,
    ) -> Result<SuiteEpisode, SimError> {
        let (world, t0, tier) = self.build(spec, seed)?;
        let oracle = oracle_of(&world, sim);
        let row = self.row_of(spec, &world, t0, tier);
        Ok(SuiteEpisode {
            episode: Episode::new(world, sim)?,
            rng: rng_for(self.episode_seed(spec, seed), &[2]),
            oracle,
            row,
        })
    }

    /// Runs `specs` in parallel on the current rayon pool, calling `done` as each finishes
    /// (from worker threads, in completion order). Rows come back in `specs` order.
    pub fn run_many(
        &self,
        specs: &[EpisodeSpec],
        factory: &dyn PlannerFactory,
        sim: &SimConfig,
        seed: u64,
        done: &(dyn Fn(&EpisodeRow, &EpisodeResult) + Sync),
    ) -> Result<Vec<EpisodeRow>, SimError> {
        self.run_many_observed(specs, factory, sim, seed, &|_| Ok(None), done)
    }

    /// [`Suite::run_many`], with an observer per episode from `observe` (a recorder, say).
    pub fn run_many_observed(
        &self,
        specs: &[EpisodeSpec],
        factory: &dyn PlannerFactory,
        sim: &SimConfig,
        seed: u64,
        observe: &ObserverFactory<'_>,
        done: &(dyn Fn(&EpisodeRow, &EpisodeResult) + Sync),
    ) -> Result<Vec<EpisodeRow>, SimError> {
        specs
            .par_iter()
            .map(|&spec| {
                let mut obs = observe(spec)?;
                let (row, r) = self.run_one_observed(
                    spec,
                    factory,
                    sim,
                    seed,
                    obs.as_deref_mut().map(|o| o as &mut dyn EpisodeObserver),
                )?;
                done(&row, &r);
                Ok(row)
            })
            .collect()
    }
}

/// Makes the observer of an episode, or none.
pub type ObserverFactory<'a> =
    dyn Fn(EpisodeSpec) -> Result<Option<Box<dyn EpisodeObserver + Send>>, SimError> + Sync + 'a;

/// The 95 % Wilson score interval of a binomial proportion.
pub fn wilson_interval(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054;
    let nf = n as f64;
    let p = successes as f64 / nf;
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Outcome rates of a set of episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// Number of episodes.
    pub episodes: usize,
    /// Successes.
    pub successes: usize,
    /// Collisions.
    pub collisions: usize,
    /// Those of the collisions that touched a wall (the rest touched an obstacle).
    #[serde(default)]
    pub wall_collisions: usize,
    /// Timeouts.
    pub timeouts: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// collisions / episodes.
    pub collision_rate: f64,
    /// timeouts / episodes.
    pub timeout_rate: f64,
    /// 95 % Wilson interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Mean traversal time of successful episodes (s).
    pub time_success_mean: Option<f64>,
    /// Standard deviation of that time (s).
    pub time_success_sd: Option<f64>,
    /// Mean path length of successful episodes (m).
    pub path_length_success_mean: Option<f64>,
    /// Episodes with at least one non-finite command.
    pub episodes_with_invalid_commands: usize,
}

impl Rates {
    /// Rates of `rows`.
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a EpisodeRow>) -> Rates {
        let rows: Vec<&EpisodeRow> = rows.into_iter().collect();
        let n = rows.len();
        let count = |o: Outcome| rows.iter().filter(|r| r.outcome == o).count();
        let (s, c, t) = (
            count(Outcome::Success),
            count(Outcome::Collision),
            count(Outcome::Timeout),
        );
        let rate = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
        let times: Vec<f64> = rows
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .map(|r| r.time_s)
            .collect();
        let lens: Vec<f64> = rows
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .map(|r| r.path_length_m)
            .collect();
        let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        let sd = |v: &[f64]| {
            (v.len() > 1).then(|| {
                let m = v.iter().sum::<f64>() / v.len() as f64;
                (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
            })
        };
        Rates {
            episodes: n,
            successes: s,
            collisions: c,
            wall_collisions: rows
                .iter()
                .filter(|r| r.contact == Some(Contact::Wall))
                .count(),
            timeouts: t,
            success_rate: rate(s),
            collision_rate: rate(c),
            timeout_rate: rate(t),
            success_ci95: wilson_interval(s, n),
            time_success_mean: mean(&times),
            time_success_sd: sd(&times),
            path_length_success_mean: mean(&lens),
            episodes_with_invalid_commands: rows.iter().filter(|r| r.invalid_commands > 0).count(),
        }
    }
}

/// `summary.json`: overall rates plus per-tier rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Suite name.
    pub suite: String,
    /// Planner name.
    pub planner: String,
    /// Run seed.
    pub seed: u64,
    /// Trials per world.
    pub trials: usize,
    /// Overall rates.
    #[serde(flatten)]
    pub overall: Rates,
    /// Rates per difficulty bin (only bins that occur).
    pub tiers: BTreeMap<Tier, Rates>,
    /// How the collisions with discs came about (absent when there were none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obstacle_contacts: Option<ContactAnatomy>,
    /// BARN's official score (only where every row has an optimal time: the BARN suite).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub barn: Option<crate::barn::BarnScore>,
}

/// How a set of collisions with disc obstacles came about ([`ContactDetail`] counted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactAnatomy {
    /// Collisions with a disc.
    pub count: usize,
    /// Those in which the disc closed more of the gap than the robot.
    pub obstacle_closed: usize,
    /// Those with the robot standing (|v| < 0.05 m/s).
    pub robot_standing: usize,
    /// Those with the robot backing up (v ≤ −0.05 m/s).
    pub robot_backing: usize,
    /// The disc ahead (|bearing| < 45°), beside (45–135°), behind (> 135°).
    pub ahead: usize,
    /// See `ahead`.
    pub beside: usize,
    /// See `ahead`.
    pub behind: usize,
    /// Mean forward speed of the robot at contact (m/s).
    pub robot_speed_mean: f64,
    /// Mean speed of the disc at contact (m/s).
    pub obstacle_speed_mean: f64,
    /// The collisions by what produced the command in force, and of those how many with the
    /// robot standing ([`ContactDetail::command_source`]; only the sources that occur; empty
    /// for planners that do not say).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_source: Vec<SourceCount>,
}

/// One line of [`ContactAnatomy::by_source`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SourceCount {
    /// What produced the command in force.
    pub source: lflh_planners::CommandSource,
    /// Collisions with it.
    pub count: usize,
    /// Those with the robot standing (|v| < 0.05 m/s).
    pub standing: usize,
}

impl ContactAnatomy {
    /// Counts the details of `rows`' collisions; `None` when none has one.
    pub fn of<'a>(rows: impl IntoIterator<Item = &'a EpisodeRow>) -> Option<Self> {
        let d: Vec<&ContactDetail> = rows
            .into_iter()
            .filter_map(|r| r.contact_detail.as_ref())
            .collect();
        if d.is_empty() {
            return None;
        }
        let count = |f: &dyn Fn(&ContactDetail) -> bool| d.iter().filter(|c| f(c)).count();
        let mean = |f: &dyn Fn(&ContactDetail) -> f64| {
            d.iter().map(|c| f(c)).sum::<f64>() / d.len() as f64
        };
        Some(ContactAnatomy {
            count: d.len(),
            obstacle_closed: count(&|c| c.obstacle_closed()),
            robot_standing: count(&|c| c.robot_speed.abs() < 0.05),
            robot_backing: count(&|c| c.robot_speed <= -0.05),
            ahead: count(&|c| c.bearing_deg.abs() < 45.0),
            beside: count(&|c| (45.0..=135.0).contains(&c.bearing_deg.abs())),
            behind: count(&|c| c.bearing_deg.abs() > 135.0),
            robot_speed_mean: mean(&|c| c.robot_speed),
            obstacle_speed_mean: mean(&|c| c.obstacle_speed),
            by_source: lflh_planners::CommandSource::ALL
                .into_iter()
                .map(|s| SourceCount {
                    source: s,
                    count: count(&|c| c.command_source == Some(s)),
                    standing: count(&|c| c.command_source == Some(s) && c.robot_speed.abs() < 0.05),
                })
                .filter(|s| s.count > 0)
                .collect(),
        })
    }
}

impl Summary {
    /// Summarises `rows`.
    pub fn new(
        suite: &str,
        planner: &str,
        seed: u64,
        trials: usize,
        rows: &[EpisodeRow],
    ) -> Summary {
        let mut tiers = BTreeMap::new();
        for tier in [Tier::Easy, Tier::Medium, Tier::Hard, Tier::Other] {
            let sel: Vec<&EpisodeRow> = rows.iter().filter(|r| r.tier == tier).collect();
            if !sel.is_empty() {
                tiers.insert(tier, Rates::of(sel));
            }
        }
        Summary {
            suite: suite.into(),
            planner: planner.into(),
            seed,
            trials,
            overall: Rates::of(rows),
            tiers,
            obstacle_contacts: ContactAnatomy::of(rows),
            barn: barn_score(rows),
        }
    }
}

/// The BARN score of `rows` when every one has an optimal time ([`EpisodeRow::optimal_time_s`]):
/// what `summary.json` holds under `barn`, recomputed from a run's `episodes.jsonl`.
pub fn barn_score(rows: &[EpisodeRow]) -> Option<crate::barn::BarnScore> {
    let trials: Option<Vec<(String, bool, f64, f64)>> = rows
        .iter()
        .map(|r| {
            r.optimal_time_s.map(|ot| {
                (
                    format!("{}#{}", r.world, r.world_index),
                    r.outcome == Outcome::Success,
                    r.time_s,
                    ot,
                )
            })
        })
        .collect();
    crate::barn::BarnScore::of(&trials?)
}

/// The privileged view of `world` that only the expert planner uses.
pub fn oracle_of(world: &World, sim: &SimConfig) -> lflh_planners::expert::Oracle {
    lflh_planners::expert::Oracle::new(
        world.field.clone(),
        world.walls.clone(),
        world.wall_segments.clone(),
        sim.dt,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contact_anatomy_counts_the_details() {
        use lflh_planners::CommandSource;
        let row = |v: f64, closing: [f64; 2], bearing: f64| EpisodeRow {
            suite: "s".into(),
            world: "w".into(),
            world_index: 0,
            tier: Tier::Other,
            trial: 0,
            obstacles: 1,
            outcome: Outcome::Collision,
            time_s: 1.0,
            path_length_m: 0.0,
            min_clearance_m: 0.0,
            invalid_commands: 0,
            phase_offset_s: 0.0,
            optimal_time_s: None,
            contact: Some(Contact::Obstacle),
            contact_detail: Some(ContactDetail {
                robot_speed: v,
                obstacle_speed: 0.4,
                robot_closing: closing[0],
                obstacle_closing: closing[1],
                bearing_deg: bearing,
                // Standing: the safety layer's stop; moving: the planner's own command.
                command_source: Some(if v.abs() < 0.05 {
                    CommandSource::Stop
                } else {
                    CommandSource::Planner
                }),
            }),
        };
        let mut wall = row(0.0, [0.0; 2], 0.0);
        wall.contact = Some(Contact::Wall);
        wall.contact_detail = None;
        let rows = [
            row(0.0, [0.0, 0.4], 170.0),
            row(-0.2, [0.1, 0.3], -100.0),
            row(0.9, [0.8, 0.1], 10.0),
            row(0.5, [0.2, 0.3], -170.0),
            wall,
        ];
        let a = ContactAnatomy::of(&rows).unwrap();
        assert_eq!(
            (
                a.count,
                a.obstacle_closed,
                a.robot_standing,
                a.robot_backing
            ),
            (4, 3, 1, 1)
        );
        assert_eq!((a.ahead, a.beside, a.behind), (1, 1, 2));
        assert!((a.robot_speed_mean - 0.3).abs() < 1e-12);
        assert!((a.obstacle_speed_mean - 0.4).abs() < 1e-12);
        let by: Vec<_> = a
            .by_source
            .iter()
            .map(|s| (s.source, s.count, s.standing))
            .collect();
        assert_eq!(
            by,
            [(CommandSource::Planner, 3, 0), (CommandSource::Stop, 1, 1)]
        );
        assert_eq!(ContactAnatomy::of(&rows[4..]), None);
        // In the summary, and absent from its JSON when there is none.
        let s = Summary::new("s", "p", 0, 1, &rows);
        assert_eq!(s.obstacle_contacts, Some(a));
        let none = serde_json::to_string(&Summary::new("s", "p", 0, 1, &rows[4..])).unwrap();
        assert!(!none.contains("obstacle_contacts"), "{none}");
    }

    #[test]
    fn wilson_matches_known_values() {
        // Reference values from the closed form evaluated independently (R's prop.test
        // without continuity correction gives the same): 7/10 → [0.3968, 0.8922].
        let [lo, hi] = wilson_interval(7, 10);
        assert!(
            (lo - 0.396_778).abs() < 1e-5 && (hi - 0.892_208).abs() < 1e-5,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson_interval(0, 20);
        assert!(lo == 0.0 && (hi - 0.161_125).abs() < 1e-5, "{hi}");
        let [lo, hi] = wilson_interval(20, 20);
        assert!((lo - 0.838_875).abs() < 1e-5 && hi == 1.0);
    }
}
