//! The simulated bench for `backend = "sim"`: its world (truth, instruments), the simulated
//! devices that speak the real protocols, the simulated operator, the fault injection, and the
//! direct simulation. The bench a run drives over the drivers is `crate::hil`, the same for the
//! simulated and the real devices.

pub mod control;
pub mod devices;
pub mod direct;
pub mod fault;
pub mod memory;
pub mod operator;
pub mod scenario;
pub mod serve;
pub mod world;
