//! Measurements as recorded: every sighting of the run with its face pairs, so that the
//! estimation can be re-run from the log alone (`shaftcal analyze`).

use serde::{Deserialize, Serialize};

use super::bench::{FacePair, StationId, Target};
use super::reduce::Reduced;

/// The procedure steps (docs/method/bench-layout.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Step {
    /// Steps 1–3: INS fore-aft and level alignment with re-measure.
    Alignment,
    /// Step 4: ΔH by mutual sighting.
    DeltaH,
    /// Step 5: ρx, ρy from the cube normals.
    LevelOffsets,
    /// Step 6: INS azimuth shaft.
    InsShaft,
    /// Step 7: star azimuth shaft.
    StarShaft,
    /// Step 8a: pitch shaft at γ = 0.
    PitchShaft,
    /// Step 8b: pitch shaft at γ = 180°.
    PitchReversal,
    /// Step 9 V1: return to zero.
    ReturnToZero,
    /// Step 9 V2: repeat of steps 4–5.
    Repeat,
    /// An ad-hoc sweep (`shaftcal sweep`), outside the procedure.
    AdHoc,
}

impl Step {
    /// The procedure's steps in order (not the ad-hoc sweep).
    pub const PROCEDURE: [Step; 9] = [
        Step::Alignment,
        Step::DeltaH,
        Step::LevelOffsets,
        Step::InsShaft,
        Step::StarShaft,
        Step::PitchShaft,
        Step::PitchReversal,
        Step::ReturnToZero,
        Step::Repeat,
    ];

    /// Title for reports and progress.
    pub fn title(self) -> &'static str {
        match self {
            Step::Alignment => "1-3 INS azimuth and level alignment",
            Step::DeltaH => "4 dH by mutual sighting",
            Step::LevelOffsets => "5 level offsets rho_x, rho_y",
            Step::InsShaft => "6 INS azimuth shaft",
            Step::StarShaft => "7 star azimuth shaft",
            Step::PitchShaft => "8a pitch shaft",
            Step::PitchReversal => "8b pitch shaft, reversal",
            Step::ReturnToZero => "9 V1 return to zero",
            Step::Repeat => "9 V2 repeat of dH and level offsets",
            Step::AdHoc => "ad-hoc sweep",
        }
    }
}

/// What a sighting is for within its step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case", tag = "role", content = "index")]
pub enum Role {
    /// Alignment attempt k: target F.
    AlignF(u32),
    /// Alignment attempt k: P +x.
    AlignP(u32),
    /// Alignment attempt k: C2 +x.
    AlignC2x(u32),
    /// Alignment attempt k: C2 +y.
    AlignC2y(u32),
    /// S1 on P +x (step 4).
    S1OnP,
    /// S1 on S2.
    S1OnS2,
    /// S2 on C1 +x.
    S2OnC1,
    /// S2 on S1.
    S2OnS1,
    /// Elevation of C2 +x.
    ElevC2x,
    /// Elevation of C2 +y.
    ElevC2y,
    /// Elevation of C1 +x.
    ElevC1x,
    /// Elevation of C1 +y.
    ElevC1y,
    /// Liquid horizon reading, before (0) or after (1) a sweep.
    LiquidHorizon(u32),
    /// Sweep station k.
    Sweep(u32),
    /// Held-out position k (V3).
    HeldOut(u32),
}

/// One sighting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Measurement {
    /// Step.
    pub step: Step,
    /// Role within the step.
    pub role: Role,
    /// Station.
    pub station: StationId,
    /// Instrument name.
    pub instrument: String,
    /// Target.
    pub target: Target,
    /// Shaft angles (β, γ, θ) as reached, degrees.
    pub shafts_deg: [f64; 3],
    /// Station index within a sweep (the time regressor of the drift term).
    pub index: u32,
    /// The attempt of the step it was taken in, 1-based: a step the operator repeats is taken
    /// again as attempt 2, and what attempt 1 measured is set aside (logged before this field
    /// was: 1).
    #[serde(default = "first_attempt")]
    pub attempt: u32,
    /// The face pairs, radians.
    pub pairs: Vec<FacePair>,
}

fn first_attempt() -> u32 {
    1
}

impl Measurement {
    /// The mean of the face pairs' reductions.
    pub fn reduced(&self) -> Reduced {
        let sets: Vec<Reduced> = self.pairs.iter().map(FacePair::reduce).collect();
        Reduced::mean(&sets).unwrap_or(Reduced {
            hz: f64::NAN,
            zenith: f64::NAN,
            collimation_term: f64::NAN,
            index: f64::NAN,
        })
    }
}

/// Look-ups over the measurements of a run.
pub trait Measurements {
    /// The last measurement of `step` with `role`.
    fn find(&self, step: Step, role: Role) -> Option<&Measurement>;
    /// The measurements of a step in order.
    fn of_step(&self, step: Step) -> Vec<&Measurement>;
}

impl Measurements for [Measurement] {
    fn find(&self, step: Step, role: Role) -> Option<&Measurement> {
        self.iter().rev().find(|m| m.step == step && m.role == role)
    }
    fn of_step(&self, step: Step) -> Vec<&Measurement> {
        self.iter().filter(|m| m.step == step).collect()
    }
}
