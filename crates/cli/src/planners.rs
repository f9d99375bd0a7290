//! Planners by name, as `--planner` takes them (the registry is `lflh_config::planners`).

use crate::config::Config;
use anyhow::Result;

/// A factory for the planner called `name`, configured from `cfg`.
pub fn planner_factory(name: &str, cfg: &Config) -> Result<Box<dyn lflh_planners::PlannerFactory>> {
    Ok(lflh_config::planners::factory(name, &cfg.planners)?)
}
