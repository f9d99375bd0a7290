//! Learned hallucination: an encoder proposes obstacles that would make a recorded plan
//! optimal, and the fixed differentiable decoder checks the proposal by re-planning.

pub mod broad;
pub mod data;
pub mod fit;
pub mod model;
pub mod sample;
pub mod sets;
pub mod stats;
pub mod train;
