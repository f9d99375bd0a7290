//! `lflh-ros`: the robot-facing edges of Dyna-LfLH.
//!
//! - [`msgs`]: the ROS 1 message types used here (hand-written, with their MD5 sums and full
//!   definitions);
//! - [`convert`]: messages to and from the planners' types (scan resampling, REP 117);
//! - [`node`]: the local-planner node (`dyna-lflh ros run`), its logic testable without ROS;
//! - `bridge`: the simulator over ROS (`dyna-lflh ros sim`), lock-stepped or real time;
//! - [`simlink`]: the planner side of a simulator over ROS (lock-step or real time), whatever
//!   the middleware: the ROS 1 bridge's and the ROS 2 simulator's;
//! - [`record`]: one MCAP log per episode (ROS 1 or ROS 2) that Foxglove opens without
//!   plug-ins.
//!
//! ROS 1 communication goes through `roslibrust`'s native ROS 1 backend (XML-RPC to the
//! master, TCPROS between nodes); nothing of a ROS installation is needed to build or run.
//! It comes with the `network` feature (the bridge and [`node::run_node`]), which links
//! OpenSSL through the backend's HTTP client; without it the messages, conversions, the
//! node's logic and the MCAP logs build with nothing outside Rust.
#![warn(missing_docs)]

#[cfg(feature = "network")]
pub mod bridge;
pub mod convert;
pub mod msgs;
pub mod node;
pub mod record;
pub mod simlink;

/// Why a ROS message could not be used, or an episode's log could not be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RosError {
    /// A message that cannot be used (no ranges, an unusable geometry, an orientation that
    /// is not a rotation, bytes that do not parse, time going backwards): why.
    #[error("{0}")]
    Message(String),
    /// An MCAP log that cannot be created or written: the file and why.
    #[error("{0}")]
    Log(String),
}
