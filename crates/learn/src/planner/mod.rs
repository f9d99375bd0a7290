//! The learned planner: data points rendered from hallucinated obstacles, the Dyna-LfLH RNN
//! and LfLH MLP, their training, and the deployed local planner with its safety check.

pub mod bc;
pub mod data;
pub mod deploy;
pub mod fit;
pub mod net;
pub mod onnx;
pub mod oracle;
pub mod probe;
pub mod select;
pub mod train;
