//! Planners by name, as `--planner` takes them.

use crate::config::Config;
use anyhow::{Result, bail};
use lflh_planners::straight::StraightPlanner;
use lflh_planners::{FnFactory, LocalPlanner, PlannerFactory};

/// The planner names `--planner` accepts.
pub const PLANNER_NAMES: &[&str] = &["straight"];

/// A factory for the planner called `name`, configured from `cfg`.
pub fn planner_factory(name: &str, cfg: &Config) -> Result<Box<dyn PlannerFactory>> {
    match name {
        "straight" => {
            let c = cfg.planners.straight.clone();
            Ok(Box::new(FnFactory::new("straight", move || {
                Box::new(StraightPlanner::new(c.clone())) as Box<dyn LocalPlanner>
            })))
        }
        other => bail!(
            "unknown planner `{other}`; available: {}",
            PLANNER_NAMES.join(", ")
        ),
    }
}
