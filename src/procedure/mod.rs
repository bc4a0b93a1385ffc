//! The calibration procedure (docs/method/bench-layout.md §3): reductions, estimation, requirements.

pub mod acquire;
pub mod bench;
pub mod coverage;
pub mod estimate;
pub mod evaluate;
pub mod measure;
pub mod predict;
pub mod reduce;
pub mod report;
pub mod requirements;
pub mod setups;
pub mod uncertainty;
