//! The budget's configuration: TOML file and command-line overrides, validated before use.

use serde::{Deserialize, Serialize};
use shaftcal_sim::model::chain::ParamsArcsec;
use shaftcal_sim::model::sweep::{PitchGrid, Schedule};

use crate::config::span::line_col;

/// Everything `shaftcal model budget` computes from. Defaults are the paper's section 5
/// (docs/method/error-model.md §7.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BudgetConfig {
    /// Residual tilts, mounts and the known calibration offsets.
    pub params: ParamsArcsec,
    /// The pitch grid.
    pub grid: PitchGrid,
    /// Azimuth schedules tied to the pitch sweep.
    pub schedules: Vec<Schedule>,
    /// Static carrier attitude `[roll, pitch, heading]`, degrees.
    pub carrier_deg: [f64; 3],
    /// Fig. 7: carrier roll = pitch values, degrees.
    pub carrier_tilts_deg: Vec<f64>,
    /// The schedule Fig. 7 and the Monte Carlo use (by name).
    pub reference_schedule: String,
    /// The paper's claimed maximum heading error, arcsec ("about 6" gives at most 10"").
    pub heading_claim_as: f64,
    /// Monte Carlo settings.
    pub monte_carlo: MonteCarloConfig,
}

impl Default for BudgetConfig {
    fn default() -> Self {
        BudgetConfig {
            params: ParamsArcsec {
                eps_beta_as: [0.0, 6.0],
                eps_gamma_as: [0.0, 5.0],
                eps_theta_as: [0.0, 7.0],
                ..Default::default()
            },
            grid: PitchGrid::default(),
            schedules: vec![Schedule::a(), Schedule::b()],
            carrier_deg: [0.0; 3],
            carrier_tilts_deg: vec![0.0, 10.0, 20.0, 30.0],
            reference_schedule: "B".into(),
            heading_claim_as: 10.0,
            monte_carlo: MonteCarloConfig::default(),
        }
    }
}

/// 1-sigma values of the residuals drawn in the Monte Carlo, arcsec, per component.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SigmaArcsec {
    /// INS azimuth tilt (t1, t2).
    pub eps_beta_as: [f64; 2],
    /// Star azimuth tilt (t1, t2).
    pub eps_gamma_as: [f64; 2],
    /// Pitch tilt (κ, i).
    pub eps_theta_as: [f64; 2],
    /// INS mount residual.
    pub mount_ins_as: [f64; 3],
    /// Star mount residual.
    pub mount_star_as: [f64; 3],
}

impl Default for SigmaArcsec {
    /// The paper's residual magnitudes (6", 5", 7") as the RMS of an isotropic 2-D tilt, i.e.
    /// `magnitude / √2` per component; no mount residual.
    fn default() -> Self {
        let iso = |m: f64| [m / 2f64.sqrt(); 2];
        SigmaArcsec {
            eps_beta_as: iso(6.0),
            eps_gamma_as: iso(5.0),
            eps_theta_as: iso(7.0),
            mount_ins_as: [0.0; 3],
            mount_star_as: [0.0; 3],
        }
    }
}

/// Monte Carlo settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MonteCarloConfig {
    /// Number of draws (0: no Monte Carlo).
    pub draws: usize,
    /// Seed; the result does not depend on the number of threads.
    pub seed: u64,
    /// 1-sigma of each residual.
    pub sigma: SigmaArcsec,
    /// Draw around the configured `params` (true) or around zero (false, the default: residuals
    /// of unknown sign).
    pub centered_on_params: bool,
    /// Histogram bins.
    pub bins: usize,
}

impl Default for MonteCarloConfig {
    fn default() -> Self {
        MonteCarloConfig {
            draws: 0,
            seed: 1,
            sigma: SigmaArcsec::default(),
            centered_on_params: false,
            bins: 40,
        }
    }
}

/// A configuration that cannot be used, with what to do about it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// TOML syntax or schema error, with its position.
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// A value out of its domain.
    #[error("{field}: {why}")]
    Invalid {
        /// The offending key.
        field: String,
        /// What is wrong and what to do.
        why: String,
    },
}

impl BudgetConfig {
    /// Parse TOML text; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &str) -> Result<Self, ConfigError> {
        let cfg: BudgetConfig = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((1, 1));
            ConfigError::Parse {
                path: path.to_string(),
                line,
                column,
                message: e.message().to_string(),
            }
        })?;
        Ok(cfg)
    }

    /// Read and parse a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Check every value; call after applying overrides.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &str, why: String| {
            Err(ConfigError::Invalid {
                field: field.into(),
                why,
            })
        };
        let p = &self.params;
        let all = p
            .eps_beta_as
            .iter()
            .chain(&p.eps_gamma_as)
            .chain(&p.eps_theta_as)
            .chain(&p.mount_ins_as)
            .chain(&p.mount_star_as)
            .chain(&p.calib)
            .chain(&self.carrier_deg)
            .chain(&self.carrier_tilts_deg);
        if all.clone().any(|v| !v.is_finite()) {
            return bad("params", "every angle must be a finite number".into());
        }
        if self.grid.n < 2 {
            return bad(
                "grid.n",
                format!("is {}, needs at least 2 points", self.grid.n),
            );
        }
        if self.grid.from_deg.abs() >= 90.0 || self.grid.to_deg.abs() >= 90.0 {
            return bad(
                "grid",
                "pitch must stay inside (-90°, 90°): the boresight azimuth is undefined at the zenith"
                    .into(),
            );
        }
        if self.schedules.is_empty() {
            return bad("schedules", "give at least one schedule".into());
        }
        for (k, s) in self.schedules.iter().enumerate() {
            if !s.turns_scale.is_finite() || !s.beta_sign.is_finite() || !s.gamma_sign.is_finite() {
                return bad(
                    &format!("schedules[{k}]"),
                    "turns_scale and signs must be finite".into(),
                );
            }
        }
        if self.reference_schedule().is_none() {
            return bad(
                "reference_schedule",
                format!(
                    "`{}` is not one of the schedules ({})",
                    self.reference_schedule,
                    self.schedules
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            );
        }
        let s = &self.monte_carlo.sigma;
        if s.eps_beta_as
            .iter()
            .chain(&s.eps_gamma_as)
            .chain(&s.eps_theta_as)
            .chain(&s.mount_ins_as)
            .chain(&s.mount_star_as)
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return bad(
                "monte_carlo.sigma",
                "every 1-sigma value must be finite and ≥ 0".into(),
            );
        }
        if self.monte_carlo.bins == 0 {
            return bad("monte_carlo.bins", "needs at least one bin".into());
        }
        if !(self.heading_claim_as > 0.0) {
            return bad("heading_claim_as", "must be a positive number".into());
        }
        Ok(())
    }

    /// The schedule named by `reference_schedule`.
    pub fn reference_schedule(&self) -> Option<&Schedule> {
        self.schedules
            .iter()
            .find(|s| s.name == self.reference_schedule)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_valid() {
        let c = BudgetConfig::default();
        c.validate().unwrap();
        assert_eq!(c.params.eps_theta_as, [0.0, 7.0]);
        assert_eq!(c.grid.n, 161);
    }

    #[test]
    fn parse_error_names_line_and_column() {
        let text = "[params]\neps_beta_as = [0.0, 6.0]\nesp_gamma_as = [0.0, 5.0]\n";
        let err = BudgetConfig::from_toml(text, "b.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("b.toml:3:1:"), "{msg}");
        assert!(msg.contains("esp_gamma_as"), "{msg}");
    }

    #[test]
    fn wrong_type_names_line_and_column() {
        let text = "heading_claim_as = 10.0\n[grid]\nn = \"many\"\n";
        let msg = BudgetConfig::from_toml(text, "b.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("b.toml:3:5:"), "{msg}");
    }

    #[test]
    fn invalid_values_are_refused_with_the_field() {
        let mut c = BudgetConfig {
            reference_schedule: "C".into(),
            ..Default::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("reference_schedule")
        );
        c.reference_schedule = "A".into();
        c.grid.to_deg = 95.0;
        assert!(c.validate().unwrap_err().to_string().starts_with("grid"));
    }
}
