//! The simulated bench for `backend = "sim"`: its world (truth, instruments, the simulated
//! operator), the direct simulation, and the hardware-in-the-loop simulation over real
//! protocols.

pub mod control;
pub mod devices;
pub mod direct;
pub mod fault;
pub mod hil;
pub mod scenario;
pub mod serve;
pub mod world;
