//! Recording glue: how the run's measurements, GeoCOM exchanges, angles, estimates and results
//! go into the MCAP log.

use crate::procedure::bench::StepRequest;
use crate::procedure::evaluate::Evaluation;
use crate::procedure::measure::{Measurement, Step};
use crate::procedure::requirements::Verdict;
use crate::record::{self, Recorder};

pub(crate) fn to_record_outcome(o: Verdict) -> record::messages::Outcome {
    match o {
        Verdict::Pass => record::messages::Outcome::Pass,
        Verdict::Fail => record::messages::Outcome::Fail,
        Verdict::Error => record::messages::Outcome::Error,
        Verdict::Aborted => record::messages::Outcome::Aborted,
        Verdict::Indeterminate => record::messages::Outcome::Indeterminate,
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
        for est in estimates(e) {
            let _ = ch.log(&est);
        }
    }
}

/// A parameter in arcseconds.
fn arcsec(name: &str, value: f64, sigma: f64) -> record::messages::Parameter {
    record::messages::Parameter {
        name: name.into(),
        unit: "arcsec".into(),
        value,
        sigma,
    }
}

/// Every estimate of the evaluation as `/estimate` records: the alignment attempts, the offsets
/// and their repeat, each shaft's tilt and liquid-horizon tie, and the combined pitch tilt, each
/// with its covariance, degrees of freedom and the source of its uncertainty.
pub fn estimates(e: &Evaluation) -> Vec<record::messages::Estimate> {
    use crate::procedure::estimate::Estimate2;
    let mut out = Vec::new();
    let two = |estimator: String,
               step: &str,
               names: [&str; 2],
               t: &Estimate2,
               fit: Option<&crate::procedure::estimate::CircleFit>| {
        let c = t.cov_as2;
        record::messages::Estimate {
            estimator,
            step: step.into(),
            parameters: (0..2)
                .map(|k| arcsec(names[k], t.value_as[k], t.sigma_as[k]))
                .collect(),
            covariance: vec![c[0][0], c[0][1], c[1][0], c[1][1]],
            residuals_arcsec: fit.map_or_else(Vec::new, |f| {
                f.residuals_as
                    .iter()
                    .flatten()
                    .copied()
                    .filter(|v| v.is_finite())
                    .collect()
            }),
            rms_residual_arcsec: fit.map_or(0.0, |f| f.rms_as),
            observations: fit.map_or(0, |f| f.n_used as u32),
            degrees_of_freedom: t.dof,
            uncertainty_source: Some(uncertainty_source(t.source)),
        }
    };
    for a in &e.alignment {
        let s = a.sigma_as;
        out.push(record::messages::Estimate {
            estimator: format!("INS alignment, attempt {}", a.attempt),
            step: "1-3".into(),
            parameters: vec![
                arcsec("roll", a.roll_as, s[0]),
                arcsec("pitch", a.pitch_as, s[1]),
                arcsec("heading", a.heading_as, s[2]),
            ],
            // Roll, pitch and heading come from different sightings: independent.
            covariance: (0..3)
                .flat_map(|i| (0..3).map(move |j| if i == j { s[i] * s[i] } else { 0.0 }))
                .collect(),
            residuals_arcsec: Vec::new(),
            rms_residual_arcsec: 0.0,
            observations: 4,
            degrees_of_freedom: a.dof,
            uncertainty_source: Some(uncertainty_source(a.source)),
        });
    }
    for (step, name, o) in [
        ("4-5", "gimbal-base offsets, exact reduction", &e.offsets),
        ("9 V2", "gimbal-base offsets, repeat", &e.offsets_repeat),
    ] {
        if let Some(o) = o {
            out.push(record::messages::Estimate {
                estimator: name.into(),
                step: step.into(),
                parameters: vec![
                    arcsec("rho_x", o.rho_x_as, o.rho_x_sigma_as),
                    arcsec("rho_y", o.rho_y_as, o.rho_y_sigma_as),
                    arcsec("dH_z", o.dh_z_deg * 3600.0, o.dh_sigma_as),
                ],
                covariance: o.cov_as2.iter().flatten().copied().collect(),
                residuals_arcsec: Vec::new(),
                rms_residual_arcsec: 0.0,
                observations: 8,
                degrees_of_freedom: o.dof,
                uncertainty_source: Some(uncertainty_source(o.source)),
            });
        }
    }
    for (step, name, r) in [
        ("6", "INS azimuth shaft tilt", &e.ins_shaft),
        ("7", "star azimuth shaft tilt", &e.star_shaft),
        ("8a", "pitch shaft (kappa, i), gamma 0", &e.pitch_shaft),
        ("8b", "pitch shaft (kappa, i), gamma 180", &e.pitch_reversal),
    ] {
        let Some(r) = r else { continue };
        let names = if step.starts_with('8') {
            ["kappa", "i"]
        } else {
            ["t1", "t2"]
        };
        out.push(two(
            format!("circle fit with drift: {name}"),
            step,
            names,
            &r.tilt,
            Some(&r.fit),
        ));
        if let Some(tie) = &r.tie {
            out.push(two(
                format!("liquid-horizon tie: {name}"),
                step,
                ["t1", "t2"],
                tie,
                None,
            ));
        }
    }
    if let Some(t) = &e.eps_theta {
        out.push(two(
            "pitch shaft (kappa, i), 8a and 8b combined".into(),
            "8",
            ["kappa", "i"],
            t,
            None,
        ));
    }
    out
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

/// The event of a step's attempt set aside at the operator's `request` (`step_repeated`,
/// `step_skipped`), which `shaftcal analyze` reads to leave that attempt out.
pub(crate) fn set_aside_event(
    step: Step,
    step_index: u32,
    attempt: u32,
    request: StepRequest,
    sightings: usize,
) -> record::messages::ProcedureEvent {
    use record::messages::EventKind;
    record::messages::ProcedureEvent {
        kind: match request {
            StepRequest::Repeat => EventKind::StepRepeated,
            StepRequest::Skip => EventKind::StepSkipped,
        },
        step: step.title().into(),
        step_index,
        attempt,
        text: Some(format!(
            "the operator answered {}: {sightings} sightings of attempt {attempt} set aside",
            request.verb()
        )),
        outcome: None,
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
    use crate::geocom::AttemptOutcome as O;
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
        face: a.face,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_estimate_of_the_evaluation_goes_to_the_log_with_its_covariance() {
        let cfg = crate::config::BenchConfig::from_toml(
            include_str!("../../bench-configs/default.toml"),
            "default.toml",
        )
        .unwrap();
        let e = crate::simbench::direct::run_direct(&cfg).unwrap();
        let logged = estimates(&e);
        let steps: Vec<&str> = logged.iter().map(|x| x.step.as_str()).collect();
        // Two alignment attempts, the offsets and their repeat, the four fits, the two ties and
        // the combined pitch tilt.
        assert_eq!(
            steps,
            [
                "1-3", "1-3", "4-5", "9 V2", "6", "6", "7", "7", "8a", "8b", "8"
            ],
            "{logged:#?}"
        );
        for x in &logged {
            let n = x.parameters.len();
            assert_eq!(x.covariance.len(), n * n, "{}", x.estimator);
            for (k, p) in x.parameters.iter().enumerate() {
                assert!(p.sigma > 0.0, "{}: {}", x.estimator, p.name);
                assert!((x.covariance[k * n + k].sqrt() - p.sigma).abs() < 1e-9);
            }
            assert!(x.uncertainty_source.is_some());
        }
        let off = e.offsets.as_ref().unwrap();
        let o = &logged[2];
        assert_eq!(o.parameters[0].value, off.rho_x_as);
        assert_eq!(o.parameters[2].value, off.dh_z_deg * 3600.0);
        assert_eq!(o.covariance[1], off.cov_as2[0][1]);
        let last = e.alignment.last().unwrap();
        assert_eq!(logged[1].parameters[2].value, last.heading_as);
        assert_eq!(
            logged[10].parameters[1].value,
            e.eps_theta.unwrap().value_as[1]
        );
    }
}
