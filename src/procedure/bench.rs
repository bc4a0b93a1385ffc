//! What the procedure needs from a bench, real or simulated: set up a station on a target and
//! take face pairs, move a shaft and wait until it settles, have the INS case adjusted, tear
//! down. The procedure is written once against [`Bench`]; the hardware-in-the-loop bench
//! (drivers over serial and CAN) and the direct simulation used by the statistical tests both
//! implement it.

use std::future::Future;

use serde::{Deserialize, Serialize};
use shaftcal_sim::bench::ShaftId;

use super::reduce::Reduced;

/// The stations of docs/method/bench-layout.md §1.3.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
pub enum StationId {
    /// Over the fore-aft line, at P's height.
    S1,
    /// On the C1 +x normal line.
    S2,
    /// On the C2 +x normal line.
    S3,
    /// On the C2 +y normal line.
    S4,
    /// On the pitch axis, starboard.
    S5,
    /// On the pitch-axis line, port (reversal).
    S5r,
    /// Into pentaprism PP1 (INS azimuth shaft).
    S6,
    /// Into pentaprism PP2 (star azimuth shaft).
    S7,
}

impl StationId {
    /// Every station.
    pub const ALL: [StationId; 8] = [
        StationId::S1,
        StationId::S2,
        StationId::S3,
        StationId::S4,
        StationId::S5,
        StationId::S5r,
        StationId::S6,
        StationId::S7,
    ];

    /// The configuration key.
    pub fn key(self) -> &'static str {
        match self {
            StationId::S1 => "S1",
            StationId::S2 => "S2",
            StationId::S3 => "S3",
            StationId::S4 => "S4",
            StationId::S5 => "S5",
            StationId::S5r => "S5r",
            StationId::S6 => "S6",
            StationId::S7 => "S7",
        }
    }
}

/// What a station sights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// The fore-aft reference target F.
    TargetF,
    /// P +x (autocollimation).
    PPlusX,
    /// C2 +x.
    C2PlusX,
    /// C2 +y.
    C2PlusY,
    /// C1 +x.
    C1PlusX,
    /// C1 +y.
    C1PlusY,
    /// P's top face through pentaprism PP1.
    PTop,
    /// M's top face through pentaprism PP2.
    MTop,
    /// The liquid horizon under the station's pentaprism.
    LiquidHorizon,
    /// The other station of a mutual sighting.
    Mutual(StationId),
}

impl Target {
    /// A human-readable name for prompts and records.
    pub fn describe(self) -> String {
        match self {
            Target::TargetF => "the fore-aft target F".into(),
            Target::PPlusX => "mirror P +x (autocollimation)".into(),
            Target::C2PlusX => "cube C2 +x (autocollimation)".into(),
            Target::C2PlusY => "cube C2 +y (autocollimation)".into(),
            Target::C1PlusX => "cube C1 +x (autocollimation)".into(),
            Target::C1PlusY => "cube C1 +y (autocollimation)".into(),
            Target::PTop => "P top face through the pentaprism".into(),
            Target::MTop => "mirror M top face through the pentaprism".into(),
            Target::LiquidHorizon => "the liquid horizon through the pentaprism".into(),
            Target::Mutual(s) => format!("the objective of the theodolite at {}", s.key()),
        }
    }
}

/// One face pair as read, radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FacePair {
    /// Face I horizontal angle.
    pub hz1: f64,
    /// Face I zenith angle.
    pub v1: f64,
    /// Face II horizontal angle.
    pub hz2: f64,
    /// Face II zenith angle.
    pub v2: f64,
}

impl FacePair {
    /// The two-face reduction.
    pub fn reduce(&self) -> Reduced {
        Reduced::from_faces(self.hz1, self.v1, self.hz2, self.v2)
    }
}

/// Why the bench could not do what the procedure asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// A theodolite failed (link or instrument error), with the reason.
    #[error("theodolite {instrument} at {station}: {reason}")]
    Theodolite {
        /// Instrument name.
        instrument: String,
        /// Station.
        station: &'static str,
        /// What happened (from the driver's error).
        reason: String,
    },
    /// A drive failed or a move was refused.
    #[error("axis {axis}: {reason}")]
    Axis {
        /// Axis key.
        axis: &'static str,
        /// What happened.
        reason: String,
    },
    /// The operator aborted (Ctrl-C, SIGTERM, SIGHUP or an answer at a prompt).
    #[error("aborted by the operator")]
    Aborted,
    /// A drive's link was lost; the run stopped wherever it was.
    #[error(
        "axis {axis}: {}: the run stopped and the other axes were quick-stopped; check the drive's power, its CAN cable and termination",
        if *.closed { "the CAN link closed" } else { "heartbeat lost" }
    )]
    LinkLost {
        /// The axis.
        axis: String,
        /// The transport closed (rather than the heartbeat timing out).
        closed: bool,
    },
    /// The bench could not be connected.
    #[error("{0}")]
    Connect(String),
    /// The recorder could not write (the run must not go on without its log).
    #[error("recording failed: {0}")]
    Record(String),
}

/// The INS alignment the operator is asked to take out, radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InsAlignment {
    /// Roll φ_I.
    pub roll: f64,
    /// Pitch θ_I.
    pub pitch: f64,
    /// Heading ψ_I.
    pub heading: f64,
}

/// The operations the procedure needs. Each returns when done (positions settled, readings taken).
pub trait Bench {
    /// Set up `station` (with its instrument) on `target` and take `sets` face pairs, re-levelling
    /// between sets where the station is re-set-up.
    fn sight(
        &mut self,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> impl Future<Output = Result<Vec<FacePair>, BenchError>>;

    /// Move a shaft to `deg` and wait until it has settled; returns the actual position, degrees.
    fn move_shaft(
        &mut self,
        shaft: ShaftId,
        deg: f64,
    ) -> impl Future<Output = Result<f64, BenchError>>;

    /// Ask for the INS case to be adjusted by the measured misalignment.
    fn adjust_ins(
        &mut self,
        measured: InsAlignment,
    ) -> impl Future<Output = Result<(), BenchError>>;

    /// A step boundary: flush the log; a chance for the bench to report an error it saw.
    fn step_boundary(&mut self, step: &str) -> impl Future<Output = Result<(), BenchError>>;
}
