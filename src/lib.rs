//! # shaftcal
//!
//! Hardware-in-the-loop test-bench driver for calibrating the shafts of a semi-platform INS/CNS
//! unit. See `README.md` for the operator's view and `docs/architecture.md` for the layout.

#![warn(missing_docs)]

pub use shaftcal_sim as sim;
