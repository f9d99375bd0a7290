//! Planners by name, as `--planner` takes them.

use crate::config::Config;
use anyhow::{Result, bail};
use lflh_planners::dwa::DwaPlanner;
use lflh_planners::mppi::MppiPlanner;
use lflh_planners::straight::StraightPlanner;
use lflh_planners::{FnFactory, LocalPlanner, PlannerFactory};

/// The planner names `--planner` accepts, with what they are.
pub const PLANNERS: &[(&str, &str)] = &[
    (
        "straight",
        "steers at the local goal, avoids nothing (reference lower bound)",
    ),
    (
        "dwa",
        "ROS TrajectoryPlannerROS with dwa: true, on a LiDAR costmap",
    ),
    (
        "log-mppi",
        "Log-MPPI (normal–log-normal sampling), 2496 × 300 rollouts",
    ),
    ("mppi", "plain MPPI (Gaussian sampling), same costs"),
    (
        "dyna-lflh:DIR",
        "a trained Dyna-LfLH planner (`planner train` output directory)",
    ),
    ("lflh:DIR", "a trained LfLH planner"),
    (
        "expert",
        "the privileged expert of behaviour cloning (sees the obstacles' future; a ceiling)",
    ),
    ("bc:DIR", "a behaviour-cloned planner"),
];

/// A factory for the planner called `name`, configured from `cfg`.
pub fn planner_factory(name: &str, cfg: &Config) -> Result<Box<dyn PlannerFactory>> {
    let p = &cfg.planners;
    Ok(match name {
        "straight" => {
            let c = p.straight.clone();
            Box::new(FnFactory::new(name, move || {
                Box::new(StraightPlanner::new(c.clone())) as Box<dyn LocalPlanner>
            }))
        }
        "dwa" => {
            let c = p.dwa.clone();
            Box::new(FnFactory::new(name, move || {
                Box::new(DwaPlanner::new(c.clone())) as Box<dyn LocalPlanner>
            }))
        }
        "log-mppi" | "mppi" => {
            let c = p.mppi.clone();
            let log = name == "log-mppi";
            Box::new(FnFactory::new(name, move || {
                Box::new(MppiPlanner::new(c.clone(), log)) as Box<dyn LocalPlanner>
            }))
        }
        "expert" => Box::new(ExpertFactory(p.expert.clone())),
        other if other.contains(':') => {
            let (method, dir) = other.split_once(':').expect("has a colon");
            if !matches!(method, "dyna-lflh" | "lflh" | "bc") {
                bail!(
                    "unknown learned planner kind `{method}`; use dyna-lflh:DIR, lflh:DIR or bc:DIR"
                );
            }
            Box::new(crate::planner_cmd::learned_factory(
                method,
                std::path::Path::new(dir),
                &p.learned,
            )?)
        }
        other => {
            let names: Vec<&str> = PLANNERS.iter().map(|p| p.0).collect();
            bail!("unknown planner `{other}`; available: {}", names.join(", "))
        }
    })
}

/// Makes privileged experts: with the harness's oracle they see the future; without one they
/// stand still.
struct ExpertFactory(lflh_planners::expert::ExpertConfig);

impl PlannerFactory for ExpertFactory {
    fn name(&self) -> String {
        "expert".into()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        Box::new(lflh_planners::expert::PrivilegedExpert::new(
            self.0.clone(),
            None,
        ))
    }
    fn make_privileged(&self, oracle: lflh_planners::expert::Oracle) -> Box<dyn LocalPlanner> {
        Box::new(lflh_planners::expert::PrivilegedExpert::new(
            self.0.clone(),
            Some(oracle),
        ))
    }
}
