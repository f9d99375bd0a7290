//! `lflh-io`: the edges of dyna-lflh, where recordings enter and leave.
//!
//! - [`csv`]: the canonical recording file (50 Hz CSV with the header
//!   `t,x,y,yaw,v,omega,cmd_v,cmd_omega`), read with validation and written atomically;
//! - [`import`]: a robot log to a recording: ROS 1 bags, ROS 2 MCAP files (CDR or ROS 1
//!   messages) and CSV, with `nav_msgs/Odometry` and `geometry_msgs/Twist(Stamped)`, resampled
//!   to 50 Hz; gaps, unordered stamps, NaN and missing topics are errors that name topic and
//!   time;
//! - [`msgs`]: the hand-written ROS 1 and CDR decoders for those messages;
//! - [`stages`]: a pipeline of typed stages cached by a SHA-256 of their parameters, inputs
//!   and the program's version (what `reproduce` and `demo` run on).
//!
//! It is not a ROS client: it reads log files offline and needs no ROS installation, and it
//! reads no other message types (LiDAR scans, TF). The recording type itself, windows and
//! splines live in `lflh-core`.
#![warn(missing_docs)]

pub mod atomic;
mod bag;
pub mod csv;
pub mod error;
pub mod import;
mod mcap_file;
pub mod msgs;
pub mod stages;

pub use atomic::write_atomic;
pub use csv::{read_recording, write_recording};
pub use error::{Error, Result};
pub use import::{Format, ImportConfig, ImportReport, Imported, TimeSource, import};
