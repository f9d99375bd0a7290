//! `lflh-learn`: everything in dyna-lflh that has gradients.
//!
//! - [`decoder`]: the LfLH convex re-planner, solved exactly and differentiated implicitly
//!   ([`decode_file`]: its JSON interface);
//! - [`recon`]: the reconstruction loss of a re-plan against the recording, with its gradient;
//! - [`halluc`]: the hallucination encoder, its training, and sampling;
//! - [`planner`]: the learned planner: its data set, networks, training (the whole run:
//!   [`planner::fit`]) and deployment;
//! - [`rundir`]: a training run's directory: start or resume, and the record of its inputs;
//! - [`error`]: [`LearnError`], the error of the operations that are neither.
//!
//! Tensors run on burn; the CPU backend (`flex`) is the default, and the `cuda` feature adds
//! NVIDIA GPUs with no change to the code (select with `BURN_DEVICE=cuda`).
#![warn(missing_docs)]
// Numerical kernels index several parallel arrays by the same counter; iterators would hide that.
#![allow(clippy::needless_range_loop)]

pub mod ckpt;
pub mod decode_file;
pub mod decoder;
pub mod error;
pub mod halluc;
pub mod planner;
pub mod recon;
pub mod rundir;

/// The device tensors run on (burn's; `Device::default()` is the CPU unless `BURN_DEVICE`
/// names another).
pub use burn::tensor::Device;
pub use error::LearnError;

/// Held while a model seeds the device's process-wide generator and draws its initial weights,
/// so that models built on different threads each get exactly their own seed's weights.
pub(crate) static INIT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
