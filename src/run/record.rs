//! Recording glue: how the run's measurements, GeoCOM exchanges, angles, estimates and results
//! go into the MCAP log.

use crate::procedure::evaluate::Evaluation;
use crate::procedure::measure::Measurement;
use crate::procedure::requirements::Outcome;
use crate::record::{self, Recorder};

pub(crate) fn to_record_outcome(o: Outcome) -> record::messages::Outcome {
    match o {
        Outcome::Pass => record::messages::Outcome::Pass,
        Outcome::Fail => record::messages::Outcome::Fail,
        Outcome::Error => record::messages::Outcome::Error,
        Outcome::Aborted => record::messages::Outcome::Aborted,
        Outcome::Indeterminate => record::messages::Outcome::Indeterminate,
    }
}

pub(crate) fn log_results(recorder: &Recorder, e: &Evaluation) {
    if let Ok(ch) = recorder.channel::<record::messages::StepResult>() {
        for (k, r) in e.requirements.iter().enumerate() {
            let _ = ch.log(&record::messages::StepResult {
                step: r.step.clone(),
                step_index: k as u32,
                attempt: 1,
                measurement: r.id.clone(),
                value: r.measured,
                unit: r.unit.clone(),
                low: match r.comparison {
                    crate::procedure::requirements::Comparison::AbsAtMost => Some(-r.limit),
                    crate::procedure::requirements::Comparison::AtMost => None,
                },
                high: Some(r.limit),
                outcome: to_record_outcome(r.outcome),
            });
        }
    }
    if let Ok(ch) = recorder.channel::<record::messages::Estimate>() {
        for (step, name, r) in [
            ("6", "INS azimuth shaft tilt", &e.ins_shaft),
            ("7", "star azimuth shaft tilt", &e.star_shaft),
            ("8a", "pitch shaft (kappa, i), gamma 0", &e.pitch_shaft),
            ("8b", "pitch shaft (kappa, i), gamma 180", &e.pitch_reversal),
        ] {
            if let Some(r) = r {
                let c = r.tilt.cov_as2;
                let _ = ch.log(&record::messages::Estimate {
                    estimator: format!("circle fit with drift: {name}"),
                    step: step.into(),
                    parameters: ["t1", "t2"]
                        .iter()
                        .enumerate()
                        .map(|(k, n)| record::messages::Parameter {
                            name: (*n).into(),
                            unit: "arcsec".into(),
                            value: r.tilt.value_as[k],
                            sigma: r.tilt.sigma_as[k],
                        })
                        .collect(),
                    covariance: vec![c[0][0], c[0][1], c[1][0], c[1][1]],
                    residuals_arcsec: r
                        .fit
                        .residuals_as
                        .iter()
                        .flatten()
                        .copied()
                        .filter(|v| v.is_finite())
                        .collect(),
                    rms_residual_arcsec: r.fit.rms_as,
                    observations: r.fit.n_used as u32,
                    degrees_of_freedom: r.tilt.dof,
                    uncertainty_source: Some(uncertainty_source(r.tilt.source)),
                });
            }
        }
    }
}

fn uncertainty_source(
    s: crate::procedure::uncertainty::Source,
) -> record::messages::UncertaintySource {
    use crate::procedure::uncertainty::Source;
    use record::messages::UncertaintySource as U;
    match s {
        Source::Data => U::Data,
        Source::ConfiguredReadingNoise => U::ConfiguredReadingNoise,
        Source::Combined => U::Combined,
    }
}

/// A measurement as logged for `shaftcal analyze`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(transparent)]
pub struct MeasurementRecord(pub Measurement);

impl MeasurementRecord {
    /// Topic of the measurements.
    pub const TOPIC: &'static str = "/procedure/measurement";
}

impl record::messages::Payload for MeasurementRecord {
    const SCHEMA_NAME: &'static str = "shaftcal.Measurement";
    const TOPIC: &'static str = "/procedure/measurement";
}

/// A GeoCOM exchange record as logged.
pub(crate) fn exchange_record(
    instrument: &str,
    x: &crate::geocom::Exchange,
) -> record::messages::TheodoliteExchange {
    use crate::geocom::Outcome as O;
    use record::messages::ExchangeOutcome as E;
    let (outcome, return_code, error) = match &x.outcome {
        O::Ok => (E::Ok, Some(0), None),
        O::Warning { code, .. } => (E::Warning, Some(*code), None),
        O::InstrumentError { code, .. } => (E::InstrumentError, Some(*code), None),
        O::ComError { code, .. } => (E::ComError, Some(*code), None),
        O::Timeout => (
            E::Timeout,
            None,
            Some("no reply within the timeout".to_string()),
        ),
        O::Framing { error, .. } => (E::Framing, None, Some(error.clone())),
        O::Decode { error, .. } => (E::Decode, None, Some(error.clone())),
        O::MissingCrc => (
            E::MissingCrc,
            None,
            Some("reply without the expected CRC".to_string()),
        ),
        O::Closed => (E::Closed, None, Some("the port closed".to_string())),
        O::Io { error, .. } => (E::Io, None, Some(error.clone())),
    };
    record::messages::TheodoliteExchange {
        instrument: instrument.to_string(),
        rpc: x.rpc,
        attempt: x.attempt,
        request: x.request.clone(),
        reply: x.reply.clone(),
        discarded: x.discarded.clone(),
        sent_ms: x.sent_at.as_secs_f64() * 1e3,
        received_ms: x.received_at.map(|d| d.as_secs_f64() * 1e3),
        outcome,
        return_code,
        error,
    }
}

/// An angle reading as logged: degrees and arcseconds.
pub(crate) fn angle_record(
    instrument: &str,
    a: &crate::geocom::AngleComplete,
) -> record::messages::AngleMeasurement {
    let as_ = |r: f64| r.to_degrees() * 3600.0;
    record::messages::AngleMeasurement {
        instrument: instrument.to_string(),
        hz_deg: a.hz.to_degrees(),
        v_deg: a.v.to_degrees(),
        face: match a.face {
            crate::geocom::Face::I => record::messages::Face::I,
            crate::geocom::Face::II => record::messages::Face::II,
        },
        accuracy_arcsec: Some(as_(a.angle_accuracy)),
        cross_incline_arcsec: Some(as_(a.cross_incline)),
        length_incline_arcsec: Some(as_(a.length_incline)),
    }
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub(crate) fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
