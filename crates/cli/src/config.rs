//! The TOML configuration lives in `lflh-config`; the commands take it from here, with the
//! flags that choose it.

pub use lflh_config::Config;
use std::path::PathBuf;

/// `--config` and `--quiet`, the flags of every command that runs long work (flattened into
/// its arguments; the command's description names the config sections it reads).
#[derive(Debug, Clone, Default, clap::Args, serde::Serialize)]
pub struct RunFlags {
    /// TOML config: the keys it omits keep their defaults (`dyna-lflh config show` prints
    /// every section; a preset name such as `paper` also works).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// No progress bar or report.
    #[arg(long)]
    pub quiet: bool,
}
