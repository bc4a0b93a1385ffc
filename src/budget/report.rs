//! Writing the budget: CSV and JSON of the curves, SVG plots, and a plain-text summary.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::monte_carlo::MonteCarlo;
use super::{Budget, BudgetConfig};
use crate::plot::{Histogram, LinePlot, Marker, RefLine, Series};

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

    for (name, svg) in figures(cfg, budget, mc) {
        write(dir, name, &svg, &mut written)?;
    }
    if let Some(mc) = mc {
        let mut draws = String::from("draw,max_heading_to_ins_as,max_level_to_star_as\n");
        for (k, (h, l)) in mc.heading_samples.iter().zip(&mc.level_samples).enumerate() {
            let _ = writeln!(draws, "{k},{h},{l}");
        }
        write(dir, "monte_carlo_draws.csv", &draws, &mut written)?;
    }
    write(dir, "summary.txt", &summary_text(budget, mc), &mut written)?;
    Ok(written)
}

/// The figures of the budget as `(file name, SVG document)`: every point of every curve drawn
/// (the axis range covers them all), coinciding curves told apart by dash and marker, legends
/// below the plot area.
pub fn figures(
    cfg: &BudgetConfig,
    budget: &Budget,
    mc: Option<&MonteCarlo>,
) -> Vec<(&'static str, String)> {
    let theta = &budget.theta_deg;
    let xy =
        |v: &[f64]| -> Vec<(f64, f64)> { theta.iter().copied().zip(v.iter().copied()).collect() };
    let x_label = "star-sensor pitch θ [°]";
    let mut out = Vec::new();
    let fig5 = LinePlot {
        title: "Fig. 5: level error transferred to the star sensor (INS → CNS)".into(),
        x_label: x_label.into(),
        y_label: "√(e_A,N² + e_A,E²) [″]".into(),
        series: budget
            .curves
            .iter()
            .map(|c| Series::line(format!("schedule {}", c.schedule), xy(&c.level_to_star_as)))
            .collect(),
        ..Default::default()
    };
    out.push(("fig5_level_to_star.svg", fig5.to_svg()));

    let claim = budget.claim.claim_as;
    let mut series: Vec<Series> = budget
        .curves
        .iter()
        .map(|c| {
            Series::line(
                format!("e_B,D (rotation vector), schedule {}", c.schedule),
                xy(&c.heading_to_ins_as),
            )
        })
        .collect();
    if let Some(c) = budget.curves.first() {
        // The tan-law quantity, every point of it: the axis range follows it.
        series.push(
            Series::markers(
                format!("star-frame Euler heading ψ_s, schedule {}", c.schedule),
                xy(&c.euler_heading_s_as),
            )
            .marker(Marker::Cross),
        );
    }
    let fig6 = LinePlot {
        title: "Fig. 6: heading error transferred to the INS (CNS → INS)".into(),
        x_label: x_label.into(),
        y_label: "heading error [″]".into(),
        series,
        h_lines: vec![
            RefLine::limit(claim, format!("the paper's claim ±{claim:.0}″")),
            RefLine::limit(-claim, ""),
        ],
        ..Default::default()
    };
    out.push(("fig6_heading_to_ins.svg", fig6.to_svg()));

    let fig7 = LinePlot {
        title: format!(
            "Fig. 7: carrier roll = pitch couples level errors into heading (schedule {})",
            cfg.reference_schedule
        ),
        x_label: x_label.into(),
        y_label: "INS heading error e_B,D [″]".into(),
        series: budget
            .carrier
            .iter()
            .map(|c| {
                Series::line(
                    format!("roll = pitch = {}°", c.tilt_deg),
                    xy(&c.heading_to_ins_as),
                )
            })
            .collect(),
        h_lines: vec![
            RefLine::limit(claim, format!("±{claim:.0}″")),
            RefLine::limit(-claim, ""),
        ],
        ..Default::default()
    };
    out.push(("fig7_carrier_tilt.svg", fig7.to_svg()));

    if let Some(mc) = mc {
        for (name, title, what, samples, st) in [
            (
                "monte_carlo_heading.svg",
                "Monte Carlo: worst heading error transferred to the INS per sweep",
                "worst |e_B,D| of a sweep",
                &mc.heading_samples,
                &mc.heading_to_ins,
            ),
            (
                "monte_carlo_level.svg",
                "Monte Carlo: worst level error transferred to the star sensor per sweep",
                "worst √(e_A,N² + e_A,E²) of a sweep",
                &mc.level_samples,
                &mc.level_to_star,
            ),
        ] {
            let h = Histogram {
                title: format!("{title} ({} draws)", mc.draws),
                x_label: "per-sweep maximum [″]".into(),
                label: what.into(),
                samples: samples.clone(),
                bins: cfg.monte_carlo.bins,
                markers: percentile_lines(st),
            };
            out.push((name, h.to_svg()));
        }
    }
    out
}

/// The p50, p95 and p99 of a Monte Carlo statistic as dashed lines.
pub fn percentile_lines(st: &super::monte_carlo::Stats) -> Vec<RefLine> {
    vec![
        RefLine::dashed(st.p50, format!("p50 {:.2}″", st.p50), "#333333"),
        RefLine::dashed(st.p95, format!("p95 {:.2}″", st.p95), "#7f3c8d"),
        RefLine::dashed(st.p99, format!("p99 {:.2}″", st.p99), "#e68310"),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::{inside_plot_area, parse, polyline_points};

    #[test]
    fn every_point_of_every_curve_is_drawn() {
        let cfg = BudgetConfig::from_toml(
            include_str!("../../bench-configs/budget-paper.toml"),
            "budget-paper.toml",
        )
        .expect("the paper's budget configuration");
        let budget = crate::budget::compute(&cfg);
        let n = budget.theta_deg.len();
        let euler_max = budget.curves[0]
            .euler_heading_s_as
            .iter()
            .fold(0f64, |m, v| m.max(v.abs()));
        assert!(euler_max > 3.0 * budget.claim.claim_as, "{euler_max}");
        for (name, svg) in figures(&cfg, &budget, None) {
            let (els, _) = parse(&svg);
            let labels: Vec<String> = els
                .iter()
                .filter(|e| e.attr("class") == Some("series"))
                .map(|e| e.attr("data-label").unwrap_or_default().to_owned())
                .collect();
            assert!(!labels.is_empty(), "{name}");
            for label in &labels {
                let line = polyline_points(&els, label);
                let marks: Vec<&crate::plot::tests::El> = els
                    .iter()
                    .filter(|e| e.series.as_deref() == Some(label.as_str()) && e.name != "polyline")
                    .collect();
                if line.is_empty() {
                    assert_eq!(marks.len(), n, "{name}: {label}: a marker per point");
                } else {
                    assert_eq!(line.len(), n, "{name}: {label}: every point on the line");
                    assert!(
                        line.iter().all(|&(x, y)| inside_plot_area(x, y)),
                        "{name}: {label}: a point outside the plot area"
                    );
                }
                for m in marks {
                    let (x, y) = match m.name.as_str() {
                        "circle" => (m.num("cx"), m.num("cy")),
                        "rect" => (
                            m.num("x") + m.num("width") / 2.0,
                            m.num("y") + m.num("height") / 2.0,
                        ),
                        _ => continue,
                    };
                    assert!(inside_plot_area(x, y), "{name}: {label}: marker outside");
                }
            }
        }
        // Fig. 6 carries the Euler heading's maximum (39.7″ at 80° in the README).
        let fig6 = &figures(&cfg, &budget, None)[1].1;
        let (els, _) = parse(fig6);
        let euler = els
            .iter()
            .filter(|e| {
                e.series
                    .as_deref()
                    .is_some_and(|s| s.starts_with("star-frame Euler heading"))
            })
            .count();
        assert_eq!(euler, n);
    }

    #[test]
    fn coinciding_curves_are_told_apart() {
        let cfg = BudgetConfig::from_toml(
            include_str!("../../bench-configs/budget-paper.toml"),
            "budget-paper.toml",
        )
        .expect("the paper's budget configuration");
        let budget = crate::budget::compute(&cfg);
        let gap = budget.curves[0]
            .heading_to_ins_as
            .iter()
            .zip(&budget.curves[1].heading_to_ins_as)
            .fold(0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            gap < 0.01,
            "schedules A and B give the same e_B,D to 0.01″ (README): {gap}"
        );
        let fig6 = &figures(&cfg, &budget, None)[1].1;
        let (els, _) = parse(fig6);
        let style = |k: usize| {
            let label = &els
                .iter()
                .filter(|e| e.attr("class") == Some("series"))
                .nth(k)
                .expect("series")
                .attrs;
            let label = label
                .iter()
                .find(|(k, _)| k == "data-label")
                .unwrap()
                .1
                .clone();
            let line = els
                .iter()
                .find(|e| e.name == "polyline" && e.series.as_deref() == Some(label.as_str()))
                .expect("line");
            let first_marker = els
                .iter()
                .find(|e| e.name != "polyline" && e.series.as_deref() == Some(label.as_str()))
                .map(|e| (e.name.clone(), e.attrs.clone()));
            (
                line.attr("stroke").map(str::to_owned),
                line.attr("stroke-dasharray").map(str::to_owned),
                first_marker,
            )
        };
        let (a, b) = (style(0), style(1));
        assert_ne!(a.0, b.0, "colour");
        assert_ne!(a.1, b.1, "dash pattern");
        assert_ne!(a.2, b.2, "markers");
    }
}
