//! `compensation.toml`: the estimated shaft tilts and offsets, each with its 1σ, which the
//! unit's navigation software subtracts. Written by the `toml` serializer from [`CompensationTable`],
//! so any serial number or model name gives a valid file that reads back the same.

use serde::{Deserialize, Serialize};

use super::RunHeader;
use crate::procedure::estimate::Estimate2;
use crate::procedure::evaluate::Evaluation;
use crate::procedure::uncertainty::Source;

/// The comment heading the file (no run data in it: every value is a TOML value).
const PREAMBLE: &str = "\
# Shaft compensation table written by shaftcal.
# Conventions of the error model: FRD frames; tilts t = (t1, t2) of the azimuth shafts and
# (kappa, i) of the pitch shaft; offsets of eq. 16 with dH_z = -dH_(1). Arcseconds (_as)
# unless the key names another unit; every value has its 1-sigma beside it (_sigma_as), the
# degrees of freedom it rests on (dof; absent: infinite, a configured known sigma) and where it
# comes from (sigma_source: data, configured_reading_noise or combined). cov_as2 is the
# covariance in arcsec^2: of (t1, t2) or (kappa, i) for a tilt; of cov_order for the offsets.
";

/// The order of the offsets' covariance matrix.
pub const COV_ORDER: [&str; 3] = ["rho_x", "rho_y", "dH_z"];

/// A tilt of two components.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tilt {
    /// Value, arcsec.
    pub value_as: [f64; 2],
    /// 1σ of each component, arcsec.
    pub sigma_as: [f64; 2],
    /// Covariance of the two components, arcsec².
    pub cov_as2: [[f64; 2]; 2],
    /// Degrees of freedom of the covariance; absent: infinite (a configured σ).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub dof: Option<f64>,
    /// Where the covariance comes from.
    pub sigma_source: Source,
}

/// The offsets ΔH_z, ρx, ρy (steps 4–5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calib {
    /// ρx, arcsec.
    pub rho_x_as: f64,
    /// 1σ of ρx, arcsec.
    pub rho_x_sigma_as: f64,
    /// ρy, arcsec.
    pub rho_y_as: f64,
    /// 1σ of ρy, arcsec.
    pub rho_y_sigma_as: f64,
    /// ΔH_z, degrees.
    #[serde(rename = "dH_z_deg")]
    pub dh_z_deg: f64,
    /// 1σ of ΔH_z, arcsec.
    #[serde(rename = "dH_z_sigma_as")]
    pub dh_z_sigma_as: f64,
    /// ΔH_(1) of eq. 1, arcsec.
    #[serde(rename = "dH1_as")]
    pub dh1_as: f64,
    /// 1σ of ΔH_(1), arcsec.
    #[serde(rename = "dH1_sigma_as")]
    pub dh1_sigma_as: f64,
    /// Degrees of freedom of the σ; absent: infinite (a configured σ).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub dof: Option<f64>,
    /// Where the σ come from.
    pub sigma_source: Source,
    /// The order of `cov_as2`'s rows and columns: `["rho_x", "rho_y", "dH_z"]`.
    pub cov_order: [String; 3],
    /// Covariance of (ρx, ρy, ΔH_z), arcsec² (ΔH_z in arcsec here).
    pub cov_as2: [[f64; 3]; 3],
}

/// The whole table. Scalars first, then the tables (TOML's order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompensationTable {
    /// Unit model.
    pub unit_model: String,
    /// Unit serial number.
    pub unit_serial: String,
    /// The run that estimated it.
    pub run_id: String,
    /// When the run finished (UTC, RFC 3339).
    pub finished_utc: String,
    /// The run's verdict: apply the table only when it is PASS.
    pub verdict: String,
    /// shaftcal version.
    pub software_version: String,
    /// INS azimuth-shaft tilt.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub eps_beta: Option<Tilt>,
    /// Star azimuth-shaft tilt.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub eps_gamma: Option<Tilt>,
    /// Pitch-shaft tilt (κ, i), combined over γ = 0° and 180°.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub eps_theta: Option<Tilt>,
    /// Offsets.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub calib: Option<Calib>,
}

/// Rounded to `decimals` for a readable file (0.1 mas is far below any σ here).
fn round(v: f64, decimals: i32) -> f64 {
    let k = 10f64.powi(decimals);
    if v.is_finite() {
        (v * k).round() / k
    } else {
        v
    }
}

fn tilt(t: &Estimate2) -> Tilt {
    Tilt {
        value_as: t.value_as.map(|v| round(v, 4)),
        sigma_as: t.sigma_as.map(|v| round(v, 4)),
        cov_as2: t.cov_as2.map(|r| r.map(|v| round(v, 6))),
        dof: t.dof,
        sigma_source: t.source,
    }
}

impl CompensationTable {
    /// The table of an evaluation.
    pub fn new(header: &RunHeader, e: &Evaluation) -> Self {
        CompensationTable {
            unit_model: header.unit_model.clone(),
            unit_serial: header.unit_serial.clone(),
            run_id: header.run_id.clone(),
            finished_utc: header.finished_utc.clone(),
            verdict: e.verdict.as_str().into(),
            software_version: header.software_version.clone(),
            eps_beta: e.ins_shaft.as_ref().map(|r| tilt(&r.tilt)),
            eps_gamma: e.star_shaft.as_ref().map(|r| tilt(&r.tilt)),
            eps_theta: e.eps_theta.as_ref().map(tilt),
            calib: e.offsets.as_ref().map(|o| Calib {
                rho_x_as: round(o.rho_x_as, 4),
                rho_x_sigma_as: round(o.rho_x_sigma_as, 4),
                rho_y_as: round(o.rho_y_as, 4),
                rho_y_sigma_as: round(o.rho_y_sigma_as, 4),
                dh_z_deg: round(o.dh_z_deg, 8),
                dh_z_sigma_as: round(o.dh_sigma_as, 4),
                dh1_as: round(o.dh1_as, 4),
                dh1_sigma_as: round(o.dh_sigma_as, 4),
                dof: o.dof,
                sigma_source: o.source,
                cov_order: COV_ORDER.map(String::from),
                cov_as2: o.cov_as2.map(|r| r.map(|v| round(v, 6))),
            }),
        }
    }
}

/// The text of `compensation.toml`.
pub fn compensation_toml(header: &RunHeader, e: &Evaluation) -> Result<String, toml::ser::Error> {
    let body = toml::to_string(&CompensationTable::new(header, e))?;
    Ok(format!("{PREAMBLE}\n{body}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn table(serial: &str) -> CompensationTable {
        CompensationTable {
            unit_model: "model \"X\"\n# not a comment".into(),
            unit_serial: serial.into(),
            run_id: format!("{serial}-20260101T000000Z"),
            finished_utc: "2026-01-01T00:00:00Z".into(),
            verdict: "PASS".into(),
            software_version: "0.1.0".into(),
            eps_beta: Some(Tilt {
                value_as: [4.0123, -6.5],
                sigma_as: [0.12, 0.13],
                cov_as2: [[0.0144, 0.001], [0.001, 0.0169]],
                dof: Some(16.0),
                sigma_source: Source::Data,
            }),
            eps_gamma: None,
            eps_theta: Some(Tilt {
                value_as: [f64::NAN, 1.0],
                sigma_as: [1.0, 1.0],
                cov_as2: [[1.0, 0.0], [0.0, 1.0]],
                dof: None,
                sigma_source: Source::ConfiguredReadingNoise,
            }),
            calib: Some(Calib {
                rho_x_as: 1.0,
                rho_x_sigma_as: 0.5,
                rho_y_as: -2.0,
                rho_y_sigma_as: 0.5,
                dh_z_deg: 0.01234567,
                dh_z_sigma_as: 0.7,
                dh1_as: -44.44,
                dh1_sigma_as: 0.7,
                dof: None,
                sigma_source: Source::Combined,
                cov_order: COV_ORDER.map(String::from),
                cov_as2: [[0.25, 0.01, 0.0], [0.01, 0.25, 0.02], [0.0, 0.02, 0.49]],
            }),
        }
    }

    fn round_trip(serial: &str) {
        let t = table(serial);
        let text = format!("{PREAMBLE}\n{}", toml::to_string(&t).expect("serializes"));
        let back: CompensationTable = toml::from_str(&text)
            .unwrap_or_else(|e| panic!("{serial:?} gave an invalid file: {e}\n{text}"));
        assert_eq!(back.unit_serial, serial);
        assert_eq!(back.unit_model, t.unit_model);
        assert_eq!(back.eps_beta, t.eps_beta);
        assert_eq!(back.calib, t.calib);
        assert!(back.eps_theta.expect("eps_theta").value_as[0].is_nan());
    }

    #[test]
    fn odd_serials_give_valid_files() {
        for s in [
            "SIM-0001",
            "",
            "a\"b",
            "line\nbreak = 1",
            "[table]",
            "back\\slash",
            "'single'",
            "tab\there",
            "ctrl\u{1}\u{7f}",
            "ünï ☃ 𝄞",
            "\"\"\"",
            "# comment",
        ] {
            round_trip(s);
        }
    }

    proptest! {
        #[test]
        fn any_serial_gives_a_valid_file(serial in any::<String>()) {
            round_trip(&serial);
        }
    }
}
