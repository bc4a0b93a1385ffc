//! The error budget of the paper's section 5, reproduced with the corrected model
//! (docs/method/error-model.md §7), and its Monte Carlo extension.
//!
//! [`compute`] evaluates the curves of Figs. 5, 6 and 7 and checks the paper's claim
//! ("about 6" of residual gives at most 10" of heading error") against them; [`monte_carlo`]
//! draws the residuals from 1-sigma values; [`report`] writes CSV, JSON, SVG and the summary.

pub mod config;
pub mod monte_carlo;
pub mod report;

use serde::Serialize;
use shaftcal_sim::model::chain::{Carrier, Chain, ParamsArcsec};
use shaftcal_sim::model::rot::rad_to_as;
use shaftcal_sim::model::sweep::{Schedule, sweep_max};

pub use config::{BudgetConfig, ConfigError, MonteCarloConfig, SigmaArcsec};

/// The curves of one schedule along the pitch sweep, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScheduleCurves {
    /// Schedule name.
    pub schedule: String,
    /// β at each point, degrees.
    pub beta_deg: Vec<f64>,
    /// γ at each point, degrees.
    pub gamma_deg: Vec<f64>,
    /// `e_A` (N, E, D): INS → CNS.
    pub e_a_n_as: Vec<[f64; 3]>,
    /// `e_B` (N, E, D): CNS → INS.
    pub e_b_n_as: Vec<[f64; 3]>,
    /// Fig. 5: hypot(e_A,N, e_A,E), the level error transferred to the star sensor.
    pub level_to_star_as: Vec<f64>,
    /// Fig. 6: e_B,D, the heading error transferred to the INS.
    pub heading_to_ins_as: Vec<f64>,
    /// The star frame's own Euler heading error (the tan law).
    pub euler_heading_s_as: Vec<f64>,
    /// The star frame's Euler roll error.
    pub euler_roll_s_as: Vec<f64>,
}

/// Maxima of one schedule, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScheduleSummary {
    /// Schedule name.
    pub schedule: String,
    /// `k` of `s = k (θ − θ0)`.
    pub turns_scale: f64,
    /// max |e_B,D|.
    pub max_heading_to_ins_as: f64,
    /// θ of that maximum, degrees.
    pub at_theta_deg: f64,
    /// max hypot(e_A,N, e_A,E).
    pub max_level_to_star_as: f64,
    /// θ of that maximum, degrees.
    pub level_at_theta_deg: f64,
    /// max |star Euler heading error|.
    pub max_euler_heading_s_as: f64,
    /// max |star Euler roll error|.
    pub max_euler_roll_s_as: f64,
}

/// Fig. 7: the INS heading error for one carrier tilt.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CarrierCurve {
    /// Carrier roll = pitch, degrees.
    pub tilt_deg: f64,
    /// e_B,D along the sweep, arcsec.
    pub heading_to_ins_as: Vec<f64>,
    /// Its maximum magnitude.
    pub max_abs_as: f64,
}

/// Where the paper's claim does and does not hold, with the numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClaimCheck {
    /// The claimed heading error, arcsec.
    pub claim_as: f64,
    /// RMS of the residual magnitudes ("about 6"").
    pub residual_rms_as: f64,
    /// Root-sum-square of the residual magnitudes.
    pub residual_rss_as: f64,
    /// max |e_B,D| over all schedules, level carrier as configured.
    pub max_heading_to_ins_as: f64,
    /// `|ε_θ| sin(max |θ|)`: the pitch shaft's heading law.
    pub pitch_law_as: f64,
    /// max |star Euler heading| (the tan law) over all schedules.
    pub max_tan_law_as: f64,
    /// |θ| at which the pitch tilt's tan law `|ε_θ| tan θ` reaches the claim, degrees.
    pub tan_law_reaches_claim_at_deg: f64,
    /// Smallest |θ| of the sweep at which the star frame's full Euler heading error (all
    /// residuals) reaches the claim, degrees (None: never).
    pub star_heading_reaches_claim_at_deg: Option<f64>,
    /// Worst heading when the pitch tilt of the same magnitude may point in any direction
    /// (collimation and trunnion mixed).
    pub free_direction_max_heading_as: f64,
    /// Smallest carrier roll = pitch (degrees, 0.5° steps up to 45°) at which the reference
    /// schedule's heading reaches the claim (None: not within 45°).
    pub carrier_tilt_to_reach_claim_deg: Option<f64>,
    /// Plain statements for the output and the README.
    pub statements: Vec<String>,
}

/// The deterministic part of the budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Budget {
    /// θ grid, degrees.
    pub theta_deg: Vec<f64>,
    /// Per schedule curves.
    pub curves: Vec<ScheduleCurves>,
    /// Per schedule maxima.
    pub summary: Vec<ScheduleSummary>,
    /// Fig. 7 curves for the reference schedule.
    pub carrier: Vec<CarrierCurve>,
    /// The claim check.
    pub claim: ClaimCheck,
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(k, _)| k)
}

fn schedule_curves(
    cfg: &BudgetConfig,
    params: &ParamsArcsec,
    schedule: &Schedule,
) -> ScheduleCurves {
    let chain = Chain::new(&params.to_rad(), &Carrier::from_deg(cfg.carrier_deg));
    let poses = cfg.grid.poses(schedule);
    let mut c = ScheduleCurves {
        schedule: schedule.name.clone(),
        beta_deg: Vec::with_capacity(poses.len()),
        gamma_deg: Vec::with_capacity(poses.len()),
        e_a_n_as: Vec::with_capacity(poses.len()),
        e_b_n_as: Vec::with_capacity(poses.len()),
        level_to_star_as: Vec::with_capacity(poses.len()),
        heading_to_ins_as: Vec::with_capacity(poses.len()),
        euler_heading_s_as: Vec::with_capacity(poses.len()),
        euler_roll_s_as: Vec::with_capacity(poses.len()),
    };
    for pose in &poses {
        let e = chain.eval(pose);
        let a = e.to_arcsec();
        c.beta_deg.push(pose.beta.to_degrees());
        c.gamma_deg.push(pose.gamma.to_degrees());
        c.e_a_n_as.push(a.e_a_n_as);
        c.e_b_n_as.push(a.e_b_n_as);
        c.level_to_star_as.push(rad_to_as(e.nav.level_to_star()));
        c.heading_to_ins_as.push(rad_to_as(e.nav.heading_to_ins()));
        c.euler_heading_s_as.push(a.euler_s_as[0]);
        c.euler_roll_s_as.push(a.euler_s_as[2]);
    }
    c
}

fn max_heading(cfg: &BudgetConfig, params: &ParamsArcsec, carrier: [f64; 3], s: &Schedule) -> f64 {
    let chain = Chain::new(&params.to_rad(), &Carrier::from_deg(carrier));
    rad_to_as(sweep_max(&chain, &cfg.grid.poses(s)).heading_to_ins)
}

/// Compute the curves, the summary and the claim check. `cfg` must be validated.
pub fn compute(cfg: &BudgetConfig) -> Budget {
    let theta_deg = cfg.grid.thetas_deg();
    let curves: Vec<ScheduleCurves> = cfg
        .schedules
        .iter()
        .map(|s| schedule_curves(cfg, &cfg.params, s))
        .collect();
    let summary: Vec<ScheduleSummary> = curves
        .iter()
        .zip(&cfg.schedules)
        .map(|(c, s)| {
            let abs_h: Vec<f64> = c.heading_to_ins_as.iter().map(|v| v.abs()).collect();
            let kh = argmax(&abs_h);
            let kl = argmax(&c.level_to_star_as);
            let max_abs = |v: &[f64]| v.iter().fold(0f64, |m, x| m.max(x.abs()));
            ScheduleSummary {
                schedule: s.name.clone(),
                turns_scale: s.turns_scale,
                max_heading_to_ins_as: abs_h[kh],
                at_theta_deg: theta_deg[kh],
                max_level_to_star_as: c.level_to_star_as[kl],
                level_at_theta_deg: theta_deg[kl],
                max_euler_heading_s_as: max_abs(&c.euler_heading_s_as),
                max_euler_roll_s_as: max_abs(&c.euler_roll_s_as),
            }
        })
        .collect();

    let reference = cfg
        .reference_schedule()
        .cloned()
        .unwrap_or_else(Schedule::b);
    let carrier: Vec<CarrierCurve> = cfg
        .carrier_tilts_deg
        .iter()
        .map(|&t| {
            let sub = BudgetConfig {
                carrier_deg: [t, t, cfg.carrier_deg[2]],
                ..cfg.clone()
            };
            let c = schedule_curves(&sub, &cfg.params, &reference);
            let max_abs_as = c.heading_to_ins_as.iter().fold(0f64, |m, x| m.max(x.abs()));
            CarrierCurve {
                tilt_deg: t,
                heading_to_ins_as: c.heading_to_ins_as,
                max_abs_as,
            }
        })
        .collect();

    let claim = claim_check(cfg, &theta_deg, &curves, &summary, &reference);
    Budget {
        theta_deg,
        curves,
        summary,
        carrier,
        claim,
    }
}

fn claim_check(
    cfg: &BudgetConfig,
    theta_deg: &[f64],
    curves: &[ScheduleCurves],
    summary: &[ScheduleSummary],
    reference: &Schedule,
) -> ClaimCheck {
    let p = &cfg.params;
    let mags = [
        p.eps_beta_as[0].hypot(p.eps_beta_as[1]),
        p.eps_gamma_as[0].hypot(p.eps_gamma_as[1]),
        p.eps_theta_as[0].hypot(p.eps_theta_as[1]),
    ];
    let ss: f64 = mags.iter().map(|m| m * m).sum();
    let residual_rms_as = (ss / 3.0).sqrt();
    let residual_rss_as = ss.sqrt();
    let claim_as = cfg.heading_claim_as;
    let max_heading_to_ins_as = summary
        .iter()
        .fold(0f64, |m, s| m.max(s.max_heading_to_ins_as));
    let theta_max = theta_deg.iter().fold(0f64, |m, t| m.max(t.abs()));
    let pitch_law_as = mags[2] * theta_max.to_radians().sin();
    let max_tan_law_as = summary
        .iter()
        .fold(0f64, |m, s| m.max(s.max_euler_heading_s_as));
    let tan_law_reaches_claim_at_deg = (claim_as / mags[2]).atan().to_degrees();
    let star_heading_reaches_claim_at_deg = curves
        .iter()
        .flat_map(|c| {
            theta_deg
                .iter()
                .zip(&c.euler_heading_s_as)
                .filter(|(_, e)| e.abs() >= claim_as)
                .map(|(t, _)| t.abs())
        })
        .min_by(f64::total_cmp);
    // The pitch tilt of the same magnitude in any direction of the (κ, i) plane.
    let free_direction_max_heading_as = (0..72)
        .map(|k| {
            let phi = (k as f64 * 5.0).to_radians();
            let params = ParamsArcsec {
                eps_theta_as: [mags[2] * phi.sin(), mags[2] * phi.cos()],
                ..*p
            };
            cfg.schedules
                .iter()
                .map(|s| max_heading(cfg, &params, cfg.carrier_deg, s))
                .fold(0f64, f64::max)
        })
        .fold(0f64, f64::max);
    let carrier_tilt_to_reach_claim_deg = (0..=90)
        .map(|k| k as f64 * 0.5)
        .find(|&t| max_heading(cfg, p, [t, t, cfg.carrier_deg[2]], reference) >= claim_as);

    let mut statements = vec![format!(
        "Residuals {:.2}\", {:.2}\", {:.2}\" (INS azimuth, star azimuth, pitch): RMS {:.2}\" (the paper's \"about 6\"\"), root-sum-square {:.2}\".",
        mags[0], mags[1], mags[2], residual_rms_as, residual_rss_as
    )];
    let holds = max_heading_to_ins_as <= claim_as;
    statements.push(format!(
        "Heading error transferred to the INS (e_B,D), carrier as configured: max {:.3}\" over all schedules; the pitch-shaft law |eps_theta| sin(max|theta|) gives {:.3}\". The azimuth-shaft tilts add no first-order heading. \"At most {:.0}\"\" {} as a bound, but the model does not reach {:.0}\": the paper's figure does not come out of a consistent model of a static level carrier.",
        max_heading_to_ins_as,
        pitch_law_as,
        claim_as,
        if holds { "holds" } else { "does NOT hold" },
        claim_as
    ));
    statements.push(format!(
        "If \"heading\" means the star frame's own Euler heading or its boresight azimuth, the pitch tilt alone gives the tan law |eps_theta| tan(theta) = {:.0}\" at |theta| = {:.1} deg; with all residuals the star heading error reaches {:.0}\" {} and grows to {:.1}\" within the sweep, so the claim would need a sweep limit of about ±{:.0} deg.",
        claim_as,
        tan_law_reaches_claim_at_deg,
        claim_as,
        match star_heading_reaches_claim_at_deg {
            Some(t) => format!("from |theta| = {t:.0} deg"),
            None => "nowhere".to_string(),
        },
        max_tan_law_as,
        star_heading_reaches_claim_at_deg.unwrap_or(tan_law_reaches_claim_at_deg)
    ));
    statements.push(format!(
        "If the pitch tilt of {:.2}\" may point in any direction (collimation and trunnion mixed), the worst INS heading is {:.3}\" ({} {:.0}\").",
        mags[2],
        free_direction_max_heading_as,
        if free_direction_max_heading_as >= claim_as {
            "reaching"
        } else {
            "still below"
        },
        claim_as
    ));
    statements.push(match carrier_tilt_to_reach_claim_deg {
        Some(t) => format!(
            "With carrier roll = pitch tilted, level errors couple into heading: schedule {} reaches {:.0}\" at {:.1} deg of roll and pitch (Fig. 7).",
            reference.name, claim_as, t
        ),
        None => format!(
            "With carrier roll = pitch up to 45 deg, schedule {} stays below {:.0}\" (Fig. 7).",
            reference.name, claim_as
        ),
    });
    statements.push(format!(
        "Budget arithmetic: the root-sum-square of the residuals is {:.2}\" ({} {:.0}\"); a heading error of that size needs every residual to go into heading with unit gain, which the geometry contradicts.",
        residual_rss_as,
        if residual_rss_as >= claim_as {
            "at or above"
        } else {
            "below"
        },
        claim_as
    ));
    ClaimCheck {
        claim_as,
        residual_rms_as,
        residual_rss_as,
        max_heading_to_ins_as,
        pitch_law_as,
        max_tan_law_as,
        tan_law_reaches_claim_at_deg,
        star_heading_reaches_claim_at_deg,
        free_direction_max_heading_as,
        carrier_tilt_to_reach_claim_deg,
        statements,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_budget_reproduces_section_7() {
        let b = compute(&BudgetConfig::default());
        let a = &b.summary[0];
        let bb = &b.summary[1];
        assert!((a.max_heading_to_ins_as - 6.894).abs() < 1e-3);
        assert_eq!(a.at_theta_deg.abs(), 80.0);
        assert!((a.max_level_to_star_as - 11.31).abs() < 0.01);
        assert!((bb.max_level_to_star_as - 12.86).abs() < 0.01);
        assert!((a.max_euler_heading_s_as - 39.7).abs() < 0.05);
        assert!((a.max_euler_roll_s_as - 33.3).abs() < 0.05);
        let c = &b.claim;
        assert!((c.residual_rms_as - 6.06).abs() < 0.01);
        assert!((c.residual_rss_as - 10.49).abs() < 0.01);
        assert!((c.tan_law_reaches_claim_at_deg - 55.0).abs() < 0.05);
        // The azimuth tilts' level errors add to the star heading through tan θ: earlier than 55°.
        assert!(c.star_heading_reaches_claim_at_deg.unwrap() < 55.0);
        assert!(
            (c.free_direction_max_heading_as - 9.0).abs() < 0.05,
            "{}",
            c.free_direction_max_heading_as
        );
        // Schedule B reaches 10" between 20° (9.60") and 30° (10.41") of carrier tilt.
        let t = c.carrier_tilt_to_reach_claim_deg.unwrap();
        assert!(t > 20.0 && t < 30.0, "{t}");
        assert!((b.carrier[3].max_abs_as - 10.41).abs() < 0.01);
    }
}
