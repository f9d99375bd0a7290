//! Checkpoint selection in closed loop: a network is scored by the success rate of the
//! deployed planner on a validation suite (generated worlds, never a test set), not by its
//! validation loss, which barely moves while the success rate moves by several points.

use crate::planner::deploy::{DeployConfig, LearnedPlanner, NetSpec, plan_many};
use crate::planner::net::FastNet;
use lflh_planners::{LocalPlanner, Observation};
use lflh_sim::suite::{EpisodeRow, EpisodeSpec, Rates, Suite, SuiteEpisode};
use lflh_sim::{SimConfig, SimError};
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Episodes a worker runs in lock-step: with the mirror average's two passes each, sixteen
/// inputs go through the patch encoder's head layer together ([`plan_many`]).
const LOCKSTEP: usize = 8;

/// A closed-loop validation run: a suite, its episodes and the run seed.
pub struct Validator {
    /// The validation suite.
    pub suite: Suite,
    /// Its episodes.
    pub specs: Vec<EpisodeSpec>,
    /// Run seed (phase offsets, noise).
    pub seed: u64,
    /// Simulation settings.
    pub sim: SimConfig,
    /// Deployment settings (recovery as in the report: off for DynaBARN-style worlds).
    pub deploy: DeployConfig,
}

impl Validator {
    /// `trials` trials of every world of `suite`.
    pub fn new(
        suite: Suite,
        trials: usize,
        seed: u64,
        sim: SimConfig,
        deploy: DeployConfig,
    ) -> Self {
        let specs = suite.episodes(trials.max(1));
        Validator {
            suite,
            specs,
            seed,
            sim,
            deploy,
        }
    }

    /// The deployed planner's rates with `net` on the validation episodes.
    pub fn rates(&self, net: FastNet, spec: NetSpec) -> Result<Rates, SimError> {
        Ok(Rates::of(&self.rows(net, spec)?))
    }

    /// Every validation episode's row, in episode order. Each worker of the rayon pool keeps
    /// up to [`LOCKSTEP`] episodes in lock-step (one [`plan_many`] per control step), taking
    /// the next episode from a shared counter as one ends. An episode's course depends only
    /// on its world, its LiDAR noise and its own planner (`plan_many` gives every planner
    /// [`LocalPlanner::plan`]'s command bit for bit), so the rows are those that
    /// [`Suite::run_many`] gives, at any thread count.
    pub fn rows(&self, net: FastNet, spec: NetSpec) -> Result<Vec<EpisodeRow>, SimError> {
        let net = Arc::new(net);
        let next = AtomicUsize::new(0);
        let workers = rayon::current_num_threads().clamp(1, self.specs.len().max(1));
        let parts: Vec<Vec<(usize, EpisodeRow)>> = (0..workers)
            .into_par_iter()
            .map(|_| self.worker(&next, &net, &spec))
            .collect::<Result<_, _>>()?;
        let mut rows: Vec<Option<EpisodeRow>> = vec![None; self.specs.len()];
        for (i, row) in parts.into_iter().flatten() {
            rows[i] = Some(row);
        }
        Ok(rows
            .into_iter()
            .map(|r| r.expect("every episode is taken by one worker"))
            .collect())
    }

    /// One worker of [`Validator::rows`]: (episode index, row) of each episode it ran.
    fn worker(
        &self,
        next: &AtomicUsize,
        net: &Arc<FastNet>,
        spec: &NetSpec,
    ) -> Result<Vec<(usize, EpisodeRow)>, SimError> {
        struct Live {
            index: usize,
            ep: SuiteEpisode,
            planner: LearnedPlanner,
        }
        let mut live: Vec<Live> = Vec::with_capacity(LOCKSTEP);
        let mut done = Vec::new();
        loop {
            while live.len() < LOCKSTEP {
                let index = next.fetch_add(1, Ordering::Relaxed);
                let Some(&s) = self.specs.get(index) else {
                    break;
                };
                let ep = self.suite.episode(s, self.seed, &self.sim)?;
                let mut planner = LearnedPlanner::try_new(
                    "validation",
                    net.clone(),
                    spec.clone(),
                    self.deploy.clone(),
                )?;
                planner.reset();
                live.push(Live { index, ep, planner });
            }
            if live.is_empty() {
                return Ok(done);
            }
            // Every episode on to its next command, or to its end.
            let mut k = 0;
            while k < live.len() {
                let Live { ep, planner, .. } = &mut live[k];
                if ep
                    .episode
                    .advance(&mut ep.rng, None, &mut |s| planner.on_scan(s))
                {
                    k += 1;
                    continue;
                }
                let mut l = live.swap_remove(k);
                // As `run_episode` ends: the command in force at a contact.
                l.ep.episode.note_command_source(l.planner.command_source());
                done.push((l.index, l.ep.row()));
            }
            let (mut planners, obs): (Vec<&mut LearnedPlanner>, Vec<Observation>) = live
                .iter_mut()
                .map(|l| (&mut l.planner, l.ep.episode.observation()))
                .unzip();
            let commands = plan_many(&mut planners, &obs);
            for (l, (c, _)) in live.iter_mut().zip(commands) {
                l.ep.episode.command(c);
            }
        }
    }
}
