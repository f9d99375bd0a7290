//! `lflh-sim`: the simulator dyna-lflh measures planners in.
//!
//! - [`sdf`]: a lenient reader for Gazebo world files (which are not well-formed XML);
//! - [`dynabarn`]: DynaBARN worlds, their keyframe trajectories, and the benchmark task;
//! - [`bundle`]: both DynaBARN world sets and the keyframes, compiled into the program;
//! - [`arena`]: the Roomba arena of the paper's physical test;
//! - [`barn`]: static BARN's 300 worlds, the BARN Challenge task and its official score
//!   (with [`npy`], a reader for the dataset's arrays, and [`mapping`], the global path
//!   re-planned on what the LiDAR has seen; [`barn_report`], a study's BARN table);
//! - [`random_field`]: seeded random dynamic fields for training;
//! - [`world`]: a world instance (walls, moving obstacles, task) and exact clearance;
//! - [`episode`]: the 100 Hz episode loop with 50 Hz LiDAR and a 20 Hz planner;
//! - [`suite`]: suites, the parallel runner, and outcome statistics with Wilson intervals;
//! - [`runner`]: an evaluation run into a directory: resumable, shardable, never mixed with
//!   another run (what `dyna-lflh eval` runs).
//!
//! Planners plug in through `lflh_planners::LocalPlanner` and see only what a robot sees.
#![warn(missing_docs)]

pub mod arena;
pub mod barn;
pub mod barn_report;
pub mod bundle;
pub mod data;
pub mod dynabarn;
pub mod dynagen;
pub mod episode;
pub mod error;
pub mod mapping;
pub mod npy;
pub mod random_field;
pub mod runner;
pub mod sdf;
pub mod suite;
pub mod world;

pub use episode::{
    Contact, ContactDetail, Episode, EpisodeResult, Outcome, SimConfig, run_episode,
};
pub use error::{LoadError, SimError};
pub use suite::{ContactAnatomy, EpisodeRow, EpisodeSpec, Rates, SourceCount, Suite, Summary};
pub use world::{Task, Tier, World};
