//! `lflh-core`: the vocabulary every other crate of dyna-lflh speaks.
//!
//! - [`geom`]: `Vec2`, `Pose2`, `Twist`, boxes, segments, circles, ellipses, footprints;
//! - [`robot`]: the Jackal as a velocity-tracking unicycle, and its collision footprint;
//! - [`lidar`]: the scanner spec and exact analytic ray casting with sector culling;
//! - [`motion`]: time-scripted obstacle motion, including DynaBARN's keyframe animation;
//! - [`roomba`]: interacting Roomba-like discs (spiral, wall following, bounces);
//! - [`field`]: the set of moving obstacles of a world, advanced together;
//! - [`rng`]: seeding, so that every random draw is reproducible.
//! - [`recording`]: 50 Hz open-space recordings (pose, velocity, command) and their statistics;
//! - [`explore`]: generated recordings, the Jackal driving under a smooth random command;
//! - [`plan`]: body-frame plan windows and the cubic B-spline basis of the hallucination decoder;
//! - [`fixture`]: for tests that need outside tools (a Python with some modules);
//! - [`atomic`]: atomic file writes (temporary file, fsync, rename), for every crate's results;
//! - [`stats`]: the one median and quantile of every reported figure;
//! - [`setting`]: [`InvalidSetting`], the error of every configuration check, and its range checks.
//!
//! It is not a simulator (that is `lflh-sim`) and knows nothing of planners or learning.
#![warn(missing_docs)]

pub mod atomic;
pub mod explore;
pub mod field;
pub mod fixture;
pub mod geom;
pub mod lidar;
pub mod motion;
pub mod plan;
pub mod recording;
pub mod rng;
pub mod robot;
pub mod roomba;
pub mod setting;
pub mod stats;
pub mod table;

pub use geom::{Aabb, Circle, Ellipse, OrientedRect, Pose2, Segment, Twist, Vec2, wrap_angle};
pub use lidar::{Lidar, LidarSpec, Scan, Scene};
pub use robot::{RobotConfig, RobotState};
pub use setting::InvalidSetting;
