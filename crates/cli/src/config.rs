//! The TOML configuration lives in `lflh-config`; the commands take it from here.

pub use lflh_config::Config;
