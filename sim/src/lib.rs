//! # shaftcal-sim
//!
//! The physics of the calibration bench and its simulated devices.
//!
//! * [`model`]: the corrected shaft error model of `docs/method/error-model.md` (shafts as exact rotations
//!   about tilted axes, mount residuals, the transfer chain of eq. 17 corrected, the transfer
//!   errors in both directions, eq. 1 and the level offsets).
//! * [`bench`]: the bench truth the simulated devices share.
//!
//! The root crate `shaftcal` re-uses the model for its error budget and estimators; this crate
//! never depends on it, so the simulator stays an independent reading of the specs.

#![warn(missing_docs)]

pub mod bench;
pub mod canopen;
pub mod clock;
pub mod geocom;
pub mod model;
pub mod pty;
pub mod slcan;
pub mod theodolite;
