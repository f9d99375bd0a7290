//! Checkpoint selection in closed loop: a network is scored by the success rate of the
//! deployed planner on a validation suite (generated worlds, never a test set), not by its
//! validation loss, which barely moves while the success rate moves by several points.

use crate::planner::deploy::{DeployConfig, LearnedFactory, NetSpec};
use crate::planner::net::FastNet;
use lflh_sim::SimConfig;
use lflh_sim::suite::{EpisodeSpec, Rates, Suite};
use std::sync::Arc;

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
    pub fn rates(&self, net: FastNet, spec: NetSpec) -> Result<Rates, lflh_sim::SimError> {
        let factory = LearnedFactory {
            name: "validation".into(),
            net: Arc::new(net),
            spec,
            cfg: self.deploy.clone(),
        };
        let rows = self
            .suite
            .run_many(&self.specs, &factory, &self.sim, self.seed, &|_, _| {})?;
        Ok(Rates::of(&rows))
    }
}
