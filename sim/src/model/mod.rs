//! The corrected shaft error model (docs/method/error-model.md §1–§4, §6–§8).
//!
//! * [`rot`]: passive DCMs, Rodrigues, the rotation-vector exp/log maps, Euler angles.
//! * [`shaft`]: one tilted shaft, exact and first order.
//! * [`chain`]: mounts, the calibration matrix of eq. 16, the transfer chain of eq. 17 corrected,
//!   both transfer directions, Euler and line-of-sight errors.
//! * [`offsets`]: eq. 1 with its wrap rule and the level offsets ρx, ρy.
//! * [`sweep`]: the paper's section-5 sweep.
//! * [`observe`]: the exact readings of the shaft-tilt calibration sightings (§8).

pub mod chain;
pub mod observe;
pub mod offsets;
pub mod rot;
pub mod shaft;
pub mod sweep;

pub use chain::{
    Calib, Carrier, Chain, ChainParams, NavErrors, ParamsArcsec, Pose, TransferErrors,
};
pub use shaft::ShaftKind;
