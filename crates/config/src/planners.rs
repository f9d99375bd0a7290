//! Planners by name, as `dyna-lflh eval --planner` and the Python package take them:
//! `straight`, `dwa`, `log-mppi`, `mppi`, `expert`, and trained ones as `METHOD:DIR`.

use crate::PlannersConfig;
use lflh_learn::planner::deploy::{DeployConfig, LearnedFactory};
use lflh_learn::planner::net::Method;
use lflh_planners::dwa::DwaPlanner;
use lflh_planners::expert::{ExpertConfig, Oracle, PrivilegedExpert};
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
        "dwa-barn",
        "DWA as the BARN Challenge organisers run it: max 0.5 m/s, ±1.57 rad/s, 6 × 20 samples",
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
    (
        "risk-oracle",
        "the risk head's choice on the true collision labels (privileged; the ceiling of a perfect risk head)",
    ),
];

/// Why a planner name does not give a planner.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// Not a name of [`PLANNERS`].
    #[error("unknown planner `{0}`; available: {1}")]
    Unknown(String, String),
    /// `KIND:DIR` with a kind that is not a learned method.
    #[error("unknown learned planner kind `{0}`; use dyna-lflh:DIR, lflh:DIR or bc:DIR")]
    UnknownKind(String),
    /// The planner's settings are invalid.
    #[error(transparent)]
    Config(#[from] lflh_core::InvalidSetting),
    /// The trained planner's directory does not load.
    #[error(transparent)]
    Load(#[from] lflh_learn::planner::train::CheckpointError),
}

/// A factory for the planner called `name`, configured from `p`.
pub fn factory(name: &str, p: &PlannersConfig) -> Result<Box<dyn PlannerFactory>, PlannerError> {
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
        "dwa-barn" => {
            let c = barn_organisers_dwa(&p.dwa);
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
        "risk-oracle" => Box::new(
            lflh_learn::planner::oracle::RiskOracleFactory::new(p.risk_oracle.clone())
                .map_err(PlannerError::Config)?,
        ),
        other if other.contains(':') => {
            let (method, dir) = other.split_once(':').expect("has a colon");
            Box::new(learned(method, std::path::Path::new(dir), &p.learned)?)
        }
        other => {
            let names: Vec<&str> = PLANNERS.iter().map(|p| p.0).collect();
            return Err(PlannerError::Unknown(other.into(), names.join(", ")));
        }
    })
}

/// DWA in the BARN Challenge organisers' settings (their `base_local_planner_params` for
/// static BARN: max_vel_x 0.5 m/s, max_vel_theta 1.57 rad/s, 6 forward-speed and 20 turn-rate
/// samples), everything else as `dwa`.
pub fn barn_organisers_dwa(dwa: &lflh_planners::dwa::DwaConfig) -> lflh_planners::dwa::DwaConfig {
    lflh_planners::dwa::DwaConfig {
        max_vel_x: 0.5,
        max_vel_theta: 1.57,
        vx_samples: 6,
        vtheta_samples: 20,
        ..dwa.clone()
    }
}

/// The trained planner of kind `method` (`dyna-lflh`, `lflh` or `bc`) in `dir` (a
/// `planner train` output directory or one of its checkpoints).
pub fn learned(
    method: &str,
    dir: &std::path::Path,
    cfg: &DeployConfig,
) -> Result<LearnedFactory, PlannerError> {
    let method = match method {
        "dyna-lflh" => Method::DynaLflh,
        "lflh" => Method::Lflh,
        "bc" => Method::Bc,
        other => return Err(PlannerError::UnknownKind(other.into())),
    };
    Ok(LearnedFactory::from_dir(method, dir, cfg)?)
}

/// Makes privileged experts: with the harness's oracle they see the future; without one they
/// stand still.
pub struct ExpertFactory(pub ExpertConfig);

impl PlannerFactory for ExpertFactory {
    fn name(&self) -> String {
        "expert".into()
    }
    fn make(&self) -> Box<dyn LocalPlanner> {
        Box::new(PrivilegedExpert::new(self.0.clone(), None))
    }
    fn make_privileged(&self, oracle: Oracle) -> Box<dyn LocalPlanner> {
        Box::new(PrivilegedExpert::new(self.0.clone(), Some(oracle)))
    }
}
