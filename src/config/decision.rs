//! The configuration of uncertainty and decisions (docs/method/uncertainty.md): the theodolites'
//! configured reading noise (`[instrument_noise]`) and the decision rules of the requirements
//! (`[limits.decision]`), with their validation.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{Backend, BenchConfig};

/// The theodolites' stated reading noise, arcsec. With one set per sighting it gives the σ of
/// every estimate taken from the sightings; with more sets it is the prior pooled with the sets'
/// scatter when `dof > 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstrumentNoise {
    /// 1-sigma of one face reading of either circle (e.g. the ISO 17123-3 figure of the
    /// instrument times √2, since that figure is for a two-face mean).
    pub reading_as: f64,
    /// 1-sigma per component of the standing axis's residual tilt after levelling.
    #[serde(default)]
    pub residual_tilt_as: f64,
    /// Degrees of freedom the figures rest on (0: used only where the data cannot give σ).
    #[serde(default)]
    pub dof: f64,
}

/// How a measured value is decided against its limit (ISO 14253-1, JCGM 106).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecisionRule {
    /// Accept when the measured value is within the limit.
    Simple,
    /// Accept when the value plus `k·u` is within the limit, reject when the value minus `k·u`
    /// is beyond it, and call it indeterminate in between.
    Guarded,
}

/// `[limits.decision]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecisionConfig {
    /// The rule of every measured requirement without its own entry in `rules`.
    pub rule: DecisionRule,
    /// The guard-band factor `k` of the guarded rule (the band is `k·u`; `u` is the standard
    /// uncertainty, with Student's t where it rests on few degrees of freedom: the band is then
    /// `t_ν(Φ(k)) · u`).
    pub guard_k: f64,
    /// Rules per requirement id (e.g. `return_to_zero = "simple"`).
    pub rules: BTreeMap<String, DecisionRule>,
    /// The false-alarm rate of the run's consistency checks together (V2 repeat, pitch reversal,
    /// held-out positions), split equally among them.
    pub consistency_alpha: f64,
}

impl Default for DecisionConfig {
    fn default() -> Self {
        DecisionConfig {
            rule: DecisionRule::Guarded,
            guard_k: 2.0,
            rules: [
                "return_to_zero",
                "offsets_repeatability",
                "tilt_uncertainty",
                "sweep_fit_rms",
            ]
            .into_iter()
            .map(|id| (id.to_string(), DecisionRule::Simple))
            .collect(),
            consistency_alpha: 0.0027,
        }
    }
}

impl DecisionConfig {
    /// The rule of requirement `id`.
    pub fn rule_of(&self, id: &str) -> DecisionRule {
        self.rules.get(id).copied().unwrap_or(self.rule)
    }
}

/// The measured requirements (those a decision rule applies to), by id.
pub const MEASURED_REQUIREMENTS: [&str; 11] = [
    "ins_heading_alignment",
    "ins_level_alignment",
    "ins_shaft_tilt",
    "star_azimuth_shaft_tilt",
    "pitch_shaft_tilt",
    "tilt_uncertainty",
    "sweep_fit_rms",
    "return_to_zero",
    "offsets_repeatability",
    "predicted_heading_to_ins",
    "predicted_level_to_star",
];

/// The configured reading noise: `[instrument_noise]`, else for the simulated bench its `[sim]`
/// noise (`noise_as`, `instrument.residual_tilt_as`, no degrees of freedom: not pooled).
pub fn configured_noise(cfg: &BenchConfig) -> Option<InstrumentNoise> {
    cfg.instrument_noise.or_else(|| {
        cfg.sim
            .as_ref()
            .filter(|_| cfg.backend == Backend::Sim)
            .map(|s| InstrumentNoise {
                reading_as: s.noise_as,
                residual_tilt_as: s.instrument.residual_tilt_as,
                dof: 0.0,
            })
    })
}

/// Check the uncertainty and decision settings, and that the plan determines every σ. On error:
/// the dotted key and what to do.
pub fn validate(cfg: &BenchConfig) -> Result<(), (String, String)> {
    if let Some(n) = &cfg.instrument_noise {
        if !(n.reading_as > 0.0) || !n.reading_as.is_finite() {
            return Err((
                "instrument_noise.reading_as".into(),
                "give the theodolites' 1-sigma of one face reading, arcsec (> 0)".into(),
            ));
        }
        if !(n.residual_tilt_as >= 0.0) || !n.residual_tilt_as.is_finite() {
            return Err((
                "instrument_noise.residual_tilt_as".into(),
                "must be ≥ 0 arcsec".into(),
            ));
        }
        if !(n.dof >= 0.0) || !n.dof.is_finite() {
            return Err((
                "instrument_noise.dof".into(),
                "degrees of freedom must be ≥ 0 (0: not pooled with the data)".into(),
            ));
        }
    }
    if cfg.plan.sets == 1 && configured_noise(cfg).is_none() {
        return Err((
            "plan.sets".into(),
            "with one set per sighting nothing in the data gives the σ of dH, rho_x, rho_y and the \
             INS alignment: configure the theodolites' reading noise ([instrument_noise] \
             reading_as, residual_tilt_as) or take sets ≥ 2"
                .into(),
        ));
    }
    let d = &cfg.limits.decision;
    if !(d.guard_k >= 0.0) || !d.guard_k.is_finite() {
        return Err((
            "limits.decision.guard_k".into(),
            "the guard-band factor must be a number ≥ 0 (2 is usual)".into(),
        ));
    }
    if !(d.consistency_alpha > 0.0 && d.consistency_alpha < 0.5) {
        return Err((
            "limits.decision.consistency_alpha".into(),
            "a false-alarm rate between 0 and 0.5 (0.0027 is \"3 sigma\")".into(),
        ));
    }
    if let Some(id) = d
        .rules
        .keys()
        .find(|k| !MEASURED_REQUIREMENTS.contains(&k.as_str()))
    {
        return Err((
            format!("limits.decision.rules.{id}"),
            format!(
                "not a measured requirement; those are {}",
                MEASURED_REQUIREMENTS.join(", ")
            ),
        ));
    }
    Ok(())
}
