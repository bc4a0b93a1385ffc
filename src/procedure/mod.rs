//! The calibration procedure (bench-layout.md §3): reductions, estimation, requirements.

pub mod estimate;
pub mod reduce;
