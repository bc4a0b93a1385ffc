//! What the procedure needs from a bench, real or simulated: set up a station on a target and
//! take face pairs, move a shaft and wait until it settles, have the INS case adjusted, tear
//! down. The procedure is written once against [`Bench`]; the hardware-in-the-loop bench
//! (drivers over serial and CAN) and the direct simulation used by the statistical tests both
//! implement it.

use std::future::Future;

use serde::{Deserialize, Serialize};
use shaftcal_sim::bench::ShaftId;

use super::reduce::Reduced;
pub use crate::record::messages::StopKind;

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

/// What a station sights. Recorded as one string, its [`Target::key`] (`p_plus_x`,
/// `mutual_s2`), so that every consumer of the log sees one type for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    /// The targets that are not a station.
    pub const FIXED: [Target; 9] = [
        Target::TargetF,
        Target::PPlusX,
        Target::C2PlusX,
        Target::C2PlusY,
        Target::C1PlusX,
        Target::C1PlusY,
        Target::PTop,
        Target::MTop,
        Target::LiquidHorizon,
    ];

    /// Every target: the fixed ones, then a mutual sighting of each station.
    pub fn all() -> impl Iterator<Item = Target> {
        Self::FIXED
            .into_iter()
            .chain(StationId::ALL.into_iter().map(Target::Mutual))
    }

    /// The name in records: snake case, `mutual_` and the station for a mutual sighting.
    pub fn key(self) -> std::borrow::Cow<'static, str> {
        match self {
            Target::TargetF => "target_f".into(),
            Target::PPlusX => "p_plus_x".into(),
            Target::C2PlusX => "c2_plus_x".into(),
            Target::C2PlusY => "c2_plus_y".into(),
            Target::C1PlusX => "c1_plus_x".into(),
            Target::C1PlusY => "c1_plus_y".into(),
            Target::PTop => "p_top".into(),
            Target::MTop => "m_top".into(),
            Target::LiquidHorizon => "liquid_horizon".into(),
            Target::Mutual(s) => format!("mutual_{}", s.key().to_ascii_lowercase()).into(),
        }
    }

    /// The target named `key` (see [`Target::key`]).
    pub fn from_key(key: &str) -> Option<Target> {
        Target::all().find(|t| t.key() == key)
    }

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

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.key())
    }
}

impl Serialize for Target {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.key())
    }
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        /// The key, or the form logs written before it held for a mutual sighting
        /// (`{"mutual": "S2"}`), so that older logs and reports still read.
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            Key(String),
            Mutual { mutual: StationId },
        }
        match Form::deserialize(d)? {
            Form::Mutual { mutual } => Ok(Target::Mutual(mutual)),
            Form::Key(k) => Target::from_key(&k).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "unknown target `{k}`: expected one of {}",
                    Target::all()
                        .map(|t| t.key())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            }),
        }
    }
}

impl schemars::JsonSchema for Target {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Target".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let keys: Vec<_> = Target::all().map(|t| t.key().into_owned()).collect();
        schemars::json_schema!({
            "description": "What the station sights (mutual_<station>: the other theodolite's objective).",
            "type": "string",
            "enum": keys,
        })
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

/// The error of a lower layer (a GeoCOM client, a drive, the recorder), kept whole as the cause
/// of a [`BenchError`]: its message and its own source chain are what the operator reads, and
/// the [`StopKind`] beside it is what scripts and tests read.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a station's sighting could not even be asked of its instrument.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum StationError {
    /// No theodolite is assigned to the station in the configuration.
    #[error("no theodolite is assigned to this station (check [stations] in the configuration)")]
    NotAssigned,
    /// The station's theodolite is not connected.
    #[error("its theodolite is not connected")]
    NotConnected,
    /// The target is not in the instrument's view (simulated bench).
    #[error("the target is not in view")]
    NotInView,
    /// The line of sight is at the zenith, where the horizontal angle is undefined.
    #[error("the line of sight is at the zenith")]
    AtZenith,
}

/// Why the bench could not do what the procedure asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// A theodolite failed (link or instrument error).
    #[error("theodolite {instrument} at {station}: {source}")]
    Theodolite {
        /// Instrument name.
        instrument: String,
        /// Station.
        station: &'static str,
        /// The kind of failure.
        kind: StopKind,
        /// The driver's error.
        source: Cause,
    },
    /// A drive failed or a move was refused.
    #[error("axis {axis}: {source}")]
    Axis {
        /// Axis key.
        axis: &'static str,
        /// The kind of failure.
        kind: StopKind,
        /// The drive's error.
        source: Cause,
    },
    /// The operator aborted (Ctrl-C, SIGTERM, SIGHUP or an answer at a prompt).
    #[error("aborted by the operator")]
    Aborted,
    /// The operator answered a prompt with "repeat the step" or "skip the step": the step under
    /// way ends here, its measurements set aside (the acquisition handles it; it ends no run).
    #[error("the operator asked to {} the step", .0.verb())]
    StepInterrupted(StepRequest),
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
    #[error("{source}")]
    Connect {
        /// The kind of failure.
        kind: StopKind,
        /// Why.
        source: Cause,
    },
    /// The recorder could not write (the run must not go on without its log).
    #[error("recording failed: {0}")]
    Record(#[source] Cause),
}

impl BenchError {
    /// The stable kind of this failure.
    pub fn kind(&self) -> StopKind {
        match self {
            BenchError::Theodolite { kind, .. }
            | BenchError::Axis { kind, .. }
            | BenchError::Connect { kind, .. } => *kind,
            BenchError::Aborted | BenchError::StepInterrupted(_) => StopKind::Aborted,
            BenchError::LinkLost { closed: true, .. } => StopKind::CanLinkClosed,
            BenchError::LinkLost { closed: false, .. } => StopKind::HeartbeatLost,
            BenchError::Record(_) => StopKind::LogFailed,
        }
    }

    /// A station that could not be sighted from ([`StationError`]): a set-up problem.
    pub fn station(instrument: &str, station: StationId, e: StationError) -> Self {
        BenchError::Theodolite {
            instrument: instrument.to_string(),
            station: station.key(),
            kind: StopKind::ConnectFailed,
            source: Box::new(e),
        }
    }

    /// The recorder failed.
    pub fn record(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        BenchError::Record(Box::new(e))
    }
}

/// What the operator asked for at a prompt instead of going on with the step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepRequest {
    /// Set aside what the step measured and do it again from its start.
    Repeat,
    /// Set aside what the step measured and go on with the next step (recorded; what the step
    /// measures is then not measured).
    Skip,
}

impl StepRequest {
    /// "repeat", "skip".
    pub fn verb(self) -> &'static str {
        match self {
            StepRequest::Repeat => "repeat",
            StepRequest::Skip => "skip",
        }
    }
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

/// A bench whose instruments and shafts work at the same time: the overlapped schedule
/// (`plan::execute`) drives it through shared references, one call per planned action, and
/// never runs two calls that share an instrument, a shaft or the operator. `step` names the
/// step in the operator's prompts.
pub trait SharedBench {
    /// Put the instrument of `station` on `target` as the placement rule
    /// (`procedure::setups::Placements`) says, the shafts at `shafts_deg` (β, γ, θ): nothing,
    /// a turn back onto a direction read before, or the operator's pointing or set-up.
    fn place(
        &self,
        step: &str,
        station: StationId,
        target: Target,
        shafts_deg: [f64; 3],
    ) -> impl Future<Output = Result<(), BenchError>>;

    /// Take `sets` face pairs on `target` from `station` (placed), the operator re-levelling
    /// between sets.
    fn read(
        &self,
        step: &str,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> impl Future<Output = Result<Vec<FacePair>, BenchError>>;

    /// Move a shaft to `deg` and wait until it has settled; returns the actual position, degrees.
    fn move_shaft(&self, shaft: ShaftId, deg: f64)
    -> impl Future<Output = Result<f64, BenchError>>;

    /// Hand what the instruments exchanged so far to the log.
    fn flush(&self) -> impl Future<Output = Result<(), BenchError>>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_is_one_string_that_reads_back() {
        let mut seen = std::collections::HashSet::new();
        for t in Target::all() {
            let v = serde_json::to_value(t).unwrap();
            assert!(v.is_string(), "{v}");
            assert!(seen.insert(v.clone()), "{v} twice");
            assert_eq!(serde_json::from_value::<Target>(v).unwrap(), t);
        }
        assert_eq!(
            serde_json::to_value(Target::Mutual(StationId::S5r)).unwrap(),
            "mutual_s5r"
        );
    }

    #[test]
    fn the_older_mutual_form_still_reads_and_unknown_names_are_refused() {
        let old = serde_json::json!({"mutual": "S2"});
        assert_eq!(
            serde_json::from_value::<Target>(old).unwrap(),
            Target::Mutual(StationId::S2)
        );
        let e = serde_json::from_value::<Target>(serde_json::json!("p_plus_z")).unwrap_err();
        assert!(e.to_string().contains("unknown target `p_plus_z`"), "{e}");
    }
}
