//! Writing the budget: CSV and JSON of the curves, SVG plots, and a plain-text summary.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::monte_carlo::MonteCarlo;
use super::{Budget, BudgetConfig};
use crate::plot::{Histogram, LinePlot, Series};

/// A file that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source} (check that the output folder is writable and has space)")]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub source: std::io::Error,
}

fn write(dir: &Path, name: &str, text: &str, written: &mut Vec<PathBuf>) -> Result<(), WriteError> {
    let path = dir.join(name);
    std::fs::write(&path, text).map_err(|source| WriteError {
        path: path.clone(),
        source,
    })?;
    written.push(path);
    Ok(())
}

/// The summary table and the claim statements, for the terminal and `summary.txt`.
pub fn summary_text(budget: &Budget, mc: Option<&MonteCarlo>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Shaft-error transfer budget (corrected model, exact chain), {} points, theta {:.0}..{:.0} deg",
        budget.theta_deg.len(),
        budget.theta_deg.first().unwrap_or(&0.0),
        budget.theta_deg.last().unwrap_or(&0.0)
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<10} {:>6} {:>14} {:>9} {:>14} {:>9} {:>15} {:>13}",
        "schedule",
        "k",
        "heading->INS",
        "at theta",
        "level->star",
        "at theta",
        "star Euler hdg",
        "star roll"
    );
    for r in &budget.summary {
        let _ = writeln!(
            s,
            "{:<10} {:>6.2} {:>13.3}\" {:>8.1}° {:>13.3}\" {:>8.1}° {:>14.2}\" {:>12.2}\"",
            r.schedule,
            r.turns_scale,
            r.max_heading_to_ins_as,
            r.at_theta_deg,
            r.max_level_to_star_as,
            r.level_at_theta_deg,
            r.max_euler_heading_s_as,
            r.max_euler_roll_s_as
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "Carrier roll = pitch (Fig. 7), max |heading -> INS|:");
    for c in &budget.carrier {
        let _ = writeln!(s, "  {:>5.1} deg: {:.3}\"", c.tilt_deg, c.max_abs_as);
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "The paper's claim: \"about 6\" of residual gives at most {:.0}\" of heading error\"",
        budget.claim.claim_as
    );
    for st in &budget.claim.statements {
        let _ = writeln!(s, "  - {st}");
    }
    if let Some(mc) = mc {
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "Monte Carlo: {} draws (seed {}), schedule {}, {} points per sweep",
            mc.draws, mc.seed, mc.schedule, mc.points
        );
        let _ = writeln!(
            s,
            "{:<22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "per-sweep maximum", "mean", "p50", "p90", "p95", "p99", "p99.73", "max"
        );
        for (name, st) in [
            ("heading -> INS [\"]", &mc.heading_to_ins),
            ("level -> star [\"]", &mc.level_to_star),
        ] {
            let _ = writeln!(
                s,
                "{:<22} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                name, st.mean, st.p50, st.p90, st.p95, st.p99, st.p99_73, st.max
            );
        }
        let _ = writeln!(
            s,
            "Share of draws whose worst heading reaches {:.0}\": {:.3}%",
            budget.claim.claim_as,
            100.0 * mc.share_heading_reaches_claim
        );
    }
    s
}

/// Write every output file into `dir` (created if needed); returns the paths written.
pub fn write_all(
    dir: &Path,
    cfg: &BudgetConfig,
    budget: &Budget,
    mc: Option<&MonteCarlo>,
) -> Result<Vec<PathBuf>, WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();

    // Curves as CSV: one row per theta, columns per schedule.
    let mut csv = String::from("theta_deg");
    for c in &budget.curves {
        let n = &c.schedule;
        let _ = write!(
            csv,
            ",beta_deg_{n},gamma_deg_{n},eA_N_as_{n},eA_E_as_{n},eA_D_as_{n},eB_N_as_{n},eB_E_as_{n},eB_D_as_{n},level_to_star_as_{n},heading_to_ins_as_{n},euler_heading_s_as_{n},euler_roll_s_as_{n}"
        );
    }
    for c in &budget.carrier {
        let _ = write!(csv, ",heading_to_ins_as_carrier_{}deg", c.tilt_deg);
    }
    csv.push('\n');
    for (k, t) in budget.theta_deg.iter().enumerate() {
        let _ = write!(csv, "{t}");
        for c in &budget.curves {
            let (a, b) = (c.e_a_n_as[k], c.e_b_n_as[k]);
            let _ = write!(
                csv,
                ",{},{},{},{},{},{},{},{},{},{},{},{}",
                c.beta_deg[k],
                c.gamma_deg[k],
                a[0],
                a[1],
                a[2],
                b[0],
                b[1],
                b[2],
                c.level_to_star_as[k],
                c.heading_to_ins_as[k],
                c.euler_heading_s_as[k],
                c.euler_roll_s_as[k]
            );
        }
        for c in &budget.carrier {
            let _ = write!(csv, ",{}", c.heading_to_ins_as[k]);
        }
        csv.push('\n');
    }
    write(dir, "budget.csv", &csv, &mut written)?;

    let doc = json!({
        "config": cfg,
        "budget": budget,
        "monte_carlo": mc,
    });
    let text = serde_json::to_string_pretty(&doc).unwrap_or_default();
    write(dir, "budget.json", &text, &mut written)?;

    let theta = &budget.theta_deg;
    let xy =
        |v: &[f64]| -> Vec<(f64, f64)> { theta.iter().copied().zip(v.iter().copied()).collect() };
    let fig5 = LinePlot {
        title: "Fig. 5: level error transferred to the star sensor (INS -> CNS)".into(),
        x_label: "star-sensor pitch theta [deg]".into(),
        y_label: "hypot(eA_N, eA_E) [arcsec]".into(),
        series: budget
            .curves
            .iter()
            .map(|c| Series::line(format!("schedule {}", c.schedule), xy(&c.level_to_star_as)))
            .collect(),
        h_lines: vec![],
    };
    write(dir, "fig5_level_to_star.svg", &fig5.to_svg(), &mut written)?;

    let claim = budget.claim.claim_as;
    let mut series: Vec<Series> = budget
        .curves
        .iter()
        .map(|c| {
            Series::line(
                format!("eB_D, schedule {}", c.schedule),
                xy(&c.heading_to_ins_as),
            )
        })
        .collect();
    if let Some(c) = budget.curves.first() {
        // The tan-law quantity, clipped to the plotted range so the rotation-vector curves stay
        // readable; the full curve is in budget.csv.
        let lim = 3.0 * claim;
        let clipped: Vec<(f64, f64)> = xy(&c.euler_heading_s_as)
            .into_iter()
            .filter(|p| p.1.abs() <= lim)
            .collect();
        series.push(Series::markers(
            format!("star frame Euler heading, schedule {}", c.schedule),
            clipped,
        ));
    }
    let fig6 = LinePlot {
        title: "Fig. 6: heading error transferred to the INS (CNS -> INS)".into(),
        x_label: "star-sensor pitch theta [deg]".into(),
        y_label: "heading error [arcsec]".into(),
        series,
        h_lines: vec![
            (claim, format!("paper's claim {claim:.0}\"")),
            (-claim, String::new()),
        ],
    };
    write(dir, "fig6_heading_to_ins.svg", &fig6.to_svg(), &mut written)?;

    let fig7 = LinePlot {
        title: format!(
            "Fig. 7: carrier roll = pitch couples level errors into heading (schedule {})",
            cfg.reference_schedule
        ),
        x_label: "star-sensor pitch theta [deg]".into(),
        y_label: "INS heading error eB_D [arcsec]".into(),
        series: budget
            .carrier
            .iter()
            .map(|c| {
                Series::line(
                    format!("roll = pitch = {} deg", c.tilt_deg),
                    xy(&c.heading_to_ins_as),
                )
            })
            .collect(),
        h_lines: vec![(claim, format!("{claim:.0}\"")), (-claim, String::new())],
    };
    write(dir, "fig7_carrier_tilt.svg", &fig7.to_svg(), &mut written)?;

    if let Some(mc) = mc {
        let mut draws = String::from("draw,max_heading_to_ins_as,max_level_to_star_as\n");
        for (k, (h, l)) in mc.heading_samples.iter().zip(&mc.level_samples).enumerate() {
            let _ = writeln!(draws, "{k},{h},{l}");
        }
        write(dir, "monte_carlo_draws.csv", &draws, &mut written)?;
        for (name, title, samples, st) in [
            (
                "monte_carlo_heading.svg",
                "Monte Carlo: worst heading error transferred to the INS per sweep",
                &mc.heading_samples,
                &mc.heading_to_ins,
            ),
            (
                "monte_carlo_level.svg",
                "Monte Carlo: worst level error transferred to the star sensor per sweep",
                &mc.level_samples,
                &mc.level_to_star,
            ),
        ] {
            let h = Histogram {
                title: format!("{title} ({} draws)", mc.draws),
                x_label: "per-sweep maximum [arcsec]".into(),
                samples: samples.clone(),
                bins: cfg.monte_carlo.bins,
                markers: vec![
                    (st.p50, format!("p50 {:.2}\"", st.p50)),
                    (st.p95, format!("p95 {:.2}\"", st.p95)),
                    (st.p99, format!("p99 {:.2}\"", st.p99)),
                ],
            };
            write(dir, name, &h.to_svg(), &mut written)?;
        }
    }
    write(dir, "summary.txt", &summary_text(budget, mc), &mut written)?;
    Ok(written)
}
