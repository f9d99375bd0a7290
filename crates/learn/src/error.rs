//! The error of the learning side's operations that are not a checkpoint's or a run
//! directory's: a refused setting, an episode that could not run, or inputs that do not fit.

use lflh_core::InvalidSetting;
use lflh_sim::SimError;

/// Why a learning-side operation (collecting demonstrations, building a data set, an audit,
/// a command from given scans) was refused or failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    /// A setting is refused by its check.
    #[error(transparent)]
    Setting(#[from] InvalidSetting),
    /// An episode could not be set up or finished.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Inputs given to the call do not fit it (scans of the wrong shape, data sets that do not
    /// fit one network, a network without the head the call needs); the message says which.
    #[error("{0}")]
    Input(String),
}
