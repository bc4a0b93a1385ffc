//! The run folder's reports: `report.json` (the complete record), `report.html` (self-contained,
//! verdict first, tables and plots), `junit.xml` (one test case per requirement) and the
//! compensation table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::evaluate::{Evaluation, ShaftResult};
use super::measure::Measurement;
use super::requirements::Outcome;
use crate::plot::{LinePlot, Series, xml_escape};

/// Who and what the run was about.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunHeader {
    /// Run identifier (the folder name).
    pub run_id: String,
    /// Unit model.
    pub unit_model: String,
    /// Unit serial number.
    pub unit_serial: String,
    /// Station name.
    pub station: String,
    /// Operator.
    pub operator: String,
    /// Backend ("sim" or "hardware").
    pub backend: String,
    /// shaftcal version.
    pub software_version: String,
    /// SHA-256 of the configuration file, hex.
    pub config_sha256: String,
    /// Configuration file path.
    pub config_path: String,
    /// Start time (UTC, RFC 3339).
    pub started_utc: String,
    /// End time (UTC, RFC 3339).
    pub finished_utc: String,
    /// Instruments and drives as identified at connect.
    pub instruments: serde_json::Value,
    /// Why the run stopped early, if it did.
    pub stop_reason: Option<String>,
}

/// The complete record written to `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report<'a> {
    /// Header.
    pub header: &'a RunHeader,
    /// Verdict.
    pub verdict: Outcome,
    /// The evaluation (estimates, uncertainties, requirements).
    pub evaluation: &'a Evaluation,
    /// Every measurement.
    pub measurements: &'a [Measurement],
}

/// The compensation table for the unit: the estimated shaft tilts and offsets, which the unit's
/// navigation software subtracts.
pub fn compensation_toml(header: &RunHeader, e: &Evaluation) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Shaft compensation table for {} {}",
        header.unit_model, header.unit_serial
    );
    let _ = writeln!(
        s,
        "# Run {} ({}), verdict {}.",
        header.run_id,
        header.finished_utc,
        e.verdict.as_str()
    );
    let _ = writeln!(
        s,
        "# Conventions of error-model.md §1: FRD frames, tilts t = (t1, t2) of the azimuth axes,"
    );
    let _ = writeln!(
        s,
        "# (kappa, i) of the pitch axis, offsets of eq. 16 with dH_z = -dH_(1). Arcseconds unless named."
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "unit_serial = {:?}", header.unit_serial);
    let _ = writeln!(s, "run_id = {:?}", header.run_id);
    let _ = writeln!(s, "verdict = {:?}", e.verdict.as_str());
    let mut tilt = |name: &str, t: Option<&super::estimate::Estimate2>| {
        if let Some(t) = t {
            let _ = writeln!(s, "\n[{name}]");
            let _ = writeln!(s, "value_as = [{:.4}, {:.4}]", t.value_as[0], t.value_as[1]);
            let _ = writeln!(s, "sigma_as = [{:.4}, {:.4}]", t.sigma_as[0], t.sigma_as[1]);
        }
    };
    tilt("eps_beta", e.ins_shaft.as_ref().map(|r| &r.tilt));
    tilt("eps_gamma", e.star_shaft.as_ref().map(|r| &r.tilt));
    tilt("eps_theta", e.eps_theta.as_ref());
    if let Some(o) = &e.offsets {
        let _ = writeln!(s, "\n[calib]");
        let _ = writeln!(s, "rho_x_as = {:.4}", o.rho_x_as);
        let _ = writeln!(s, "rho_y_as = {:.4}", o.rho_y_as);
        let _ = writeln!(s, "dH_z_deg = {:.8}", o.dh_z_deg);
        let _ = writeln!(s, "dH1_as = {:.4}", o.dh1_as);
    }
    s
}

/// JUnit XML: one test case per requirement.
pub fn junit_xml(header: &RunHeader, e: &Evaluation) -> String {
    let failures = e
        .requirements
        .iter()
        .filter(|r| r.outcome == Outcome::Fail)
        .count();
    let errors = e
        .requirements
        .iter()
        .filter(|r| matches!(r.outcome, Outcome::Error | Outcome::Aborted))
        .count();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        s,
        "<testsuites name=\"shaftcal\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\">",
        e.requirements.len()
    );
    let _ = writeln!(
        s,
        "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\" timestamp=\"{}\" hostname=\"{}\">",
        xml_escape(&format!("{} {}", header.unit_model, header.unit_serial)),
        e.requirements.len(),
        xml_escape(&header.started_utc),
        xml_escape(&header.station)
    );
    for r in &e.requirements {
        let _ = write!(
            s,
            "    <testcase classname=\"shaftcal.step{}\" name=\"{}\">",
            xml_escape(&r.step.replace(' ', "_")),
            xml_escape(&r.id)
        );
        match r.outcome {
            Outcome::Pass => {}
            Outcome::Fail => {
                let _ = write!(
                    s,
                    "<failure message=\"{}\">{}</failure>",
                    xml_escape(&r.detail),
                    xml_escape(&r.name)
                );
            }
            Outcome::Error | Outcome::Aborted => {
                let _ = write!(
                    s,
                    "<error message=\"{}\">{}</error>",
                    xml_escape(&r.detail),
                    xml_escape(&r.name)
                );
            }
        }
        let _ = writeln!(
            s,
            "<system-out>{}</system-out></testcase>",
            xml_escape(&format!("{}: {}", r.name, r.detail))
        );
    }
    s.push_str("  </testsuite>\n</testsuites>\n");
    s
}

fn sweep_plots(title: &str, r: &ShaftResult, angle_label: &str, components: [&str; 2]) -> String {
    let mut out = String::new();
    for k in 0..2 {
        let readings: Vec<(f64, f64)> = r
            .angles_deg
            .iter()
            .zip(&r.readings_as)
            .map(|(&a, u)| (a, u[k]))
            .collect();
        // The fitted circle model over the full range (drift at mid-sweep).
        let t_mid = (r.angles_deg.len() as f64 - 1.0) / 2.0;
        let (lo, hi) = r
            .angles_deg
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &a| {
                (l.min(a), h.max(a))
            });
        let model: Vec<(f64, f64)> = (0..=200)
            .map(|j| {
                let a = lo + (hi - lo) * j as f64 / 200.0;
                (a, r.fit.predict(a.to_radians(), t_mid).0[k])
            })
            .collect();
        let p = LinePlot {
            title: format!("{title}: {} reading and fit", components[k]),
            x_label: angle_label.into(),
            y_label: format!("{} [arcsec]", components[k]),
            series: vec![
                Series::markers("readings", readings),
                Series::line("fitted model", model),
            ],
            h_lines: vec![],
        };
        out.push_str(&p.to_svg());
        let res: Vec<(f64, f64)> = r
            .angles_deg
            .iter()
            .zip(&r.fit.residuals_as)
            .map(|(&a, u)| (a, u[k]))
            .collect();
        let p = LinePlot {
            title: format!(
                "{title}: {} residuals (RMS {:.3}\")",
                components[k], r.fit.rms_as
            ),
            x_label: angle_label.into(),
            y_label: "residual [arcsec]".into(),
            series: vec![Series::markers("residual", res)],
            h_lines: vec![(0.0, String::new())],
        };
        out.push_str(&p.to_svg());
    }
    out
}

/// The self-contained HTML report.
pub fn html(header: &RunHeader, e: &Evaluation) -> String {
    let color = match e.verdict {
        Outcome::Pass => "#1a7f37",
        Outcome::Fail => "#cf222e",
        Outcome::Error => "#9a6700",
        Outcome::Aborted => "#57606a",
    };
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>shaftcal {} {} — {}</title>\
<style>body{{font-family:sans-serif;margin:2em;max-width:1100px}}table{{border-collapse:collapse;margin:1em 0}}\
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:left}}th{{background:#f3f3f3}}\
.verdict{{font-size:2.4em;font-weight:bold;color:white;background:{color};padding:0.4em 0.8em;display:inline-block;border-radius:6px}}\
.PASS{{color:#1a7f37;font-weight:bold}}.FAIL{{color:#cf222e;font-weight:bold}}.ERROR{{color:#9a6700;font-weight:bold}}.ABORTED{{color:#57606a;font-weight:bold}}\
svg{{max-width:100%;height:auto}}</style></head><body>",
        xml_escape(&header.unit_model),
        xml_escape(&header.unit_serial),
        e.verdict.as_str()
    );
    let _ = write!(
        s,
        "<div class=\"verdict\" id=\"verdict\">{}</div>",
        e.verdict.as_str()
    );
    let _ = write!(
        s,
        "<h1>Shaft calibration of {} {}</h1><p>Run <b>{}</b> on {} ({} backend), operator {}. Started {}, finished {}. shaftcal {}; configuration {} (SHA-256 {}).</p>",
        xml_escape(&header.unit_model),
        xml_escape(&header.unit_serial),
        xml_escape(&header.run_id),
        xml_escape(&header.station),
        xml_escape(&header.backend),
        xml_escape(&header.operator),
        xml_escape(&header.started_utc),
        xml_escape(&header.finished_utc),
        xml_escape(&header.software_version),
        xml_escape(&header.config_path),
        xml_escape(&header.config_sha256)
    );
    if let Some(why) = &header.stop_reason {
        let _ = write!(
            s,
            "<p class=\"{}\">The run stopped early: {}</p>",
            e.verdict.as_str(),
            xml_escape(why)
        );
    }
    for p in &e.problems {
        let _ = write!(s, "<p class=\"ERROR\">{}</p>", xml_escape(p));
    }
    s.push_str("<h2>Requirements</h2><table><tr><th>requirement</th><th>step</th><th>measured</th><th>limit</th><th>outcome</th></tr>");
    for r in &e.requirements {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{} {}</td><td class=\"{}\">{}</td></tr>",
            xml_escape(&r.name),
            xml_escape(&r.step),
            r.measured.map_or("—".to_string(), |v| format!(
                "{v:.3} {}{}",
                xml_escape(&r.unit),
                r.sigma.map_or(String::new(), |s| format!(" ± {s:.3}"))
            )),
            match r.comparison {
                super::requirements::Comparison::AbsAtMost => "|x| ≤",
                super::requirements::Comparison::AtMost => "≤",
            },
            format_args!("{} {}", r.limit, xml_escape(&r.unit)),
            r.outcome.as_str(),
            r.outcome.as_str()
        );
    }
    s.push_str(
        "</table><h2>Estimates</h2><table><tr><th>quantity</th><th>value</th><th>1σ</th></tr>",
    );
    let mut row = |name: &str, v: String, sig: String| {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{v}</td><td>{sig}</td></tr>",
            xml_escape(name)
        );
    };
    if let Some(a) = e.alignment.last() {
        row(
            &format!(
                "INS alignment residual (attempt {} of {})",
                a.attempt,
                e.alignment.len()
            ),
            format!(
                "roll {:+.2}\", pitch {:+.2}\", heading {:+.2}\"",
                a.roll_as, a.pitch_as, a.heading_as
            ),
            "—".into(),
        );
    }
    if let Some(o) = &e.offsets {
        row("ΔH₍₁₎ (eq. 1)", format!("{:+.2}\"", o.dh1_as), "—".into());
        row(
            "ρx, ρy",
            format!("{:+.2}\", {:+.2}\"", o.rho_x_as, o.rho_y_as),
            "—".into(),
        );
    }
    for (name, r) in [
        ("INS azimuth shaft t_β", &e.ins_shaft),
        ("star azimuth shaft t_γ", &e.star_shaft),
        ("pitch shaft (κ, i) at γ = 0", &e.pitch_shaft),
        ("pitch shaft (κ, i) at γ = 180°", &e.pitch_reversal),
    ] {
        if let Some(r) = r {
            row(
                name,
                format!(
                    "({:+.3}\", {:+.3}\")",
                    r.tilt.value_as[0], r.tilt.value_as[1]
                ),
                format!(
                    "({:.3}\", {:.3}\"); fit RMS {:.3}\", cond {:.2}, {} used, {} rejected",
                    r.tilt.sigma_as[0],
                    r.tilt.sigma_as[1],
                    r.fit.rms_as,
                    r.fit.cond,
                    r.fit.n_used,
                    r.fit.rejected.len()
                ),
            );
        }
    }
    if let Some(t) = &e.eps_theta {
        row(
            "pitch shaft (κ, i), combined",
            format!("({:+.3}\", {:+.3}\")", t.value_as[0], t.value_as[1]),
            format!("({:.3}\", {:.3}\")", t.sigma_as[0], t.sigma_as[1]),
        );
    }
    s.push_str("</table>");
    let mut rejected = Vec::new();
    for (name, r) in [
        ("step 6", &e.ins_shaft),
        ("step 7", &e.star_shaft),
        ("step 8a", &e.pitch_shaft),
        ("step 8b", &e.pitch_reversal),
    ] {
        if let Some(r) = r {
            for x in &r.fit.rejected {
                rejected.push(format!(
                    "{name}: position {} rejected, residual ({:+.2}\", {:+.2}\") beyond {:.2}\"",
                    x.index, x.residual_as[0], x.residual_as[1], x.threshold_as
                ));
            }
        }
    }
    let _ = write!(
        s,
        "<p>Outlier rule: a sweep position with a residual component beyond {} robust sigmas (1.4826 × MAD) is rejected and the fit repeated once. {}</p>",
        e.outlier_sigmas,
        if rejected.is_empty() {
            "No reading was rejected.".to_string()
        } else {
            xml_escape(&rejected.join("; "))
        }
    );
    s.push_str("<h2>Sweeps</h2>");
    if let Some(r) = &e.ins_shaft {
        s.push_str(&sweep_plots(
            "Step 6, INS azimuth shaft",
            r,
            "beta [deg]",
            ["u_x", "u_y"],
        ));
    }
    if let Some(r) = &e.star_shaft {
        s.push_str(&sweep_plots(
            "Step 7, star azimuth shaft",
            r,
            "gamma [deg]",
            ["u_x", "u_y"],
        ));
    }
    if let Some(r) = &e.pitch_shaft {
        s.push_str(&sweep_plots(
            "Step 8a, pitch shaft (gamma 0)",
            r,
            "theta [deg]",
            ["p_1 = -e", "p_2 = -dA"],
        ));
    }
    if let Some(r) = &e.pitch_reversal {
        s.push_str(&sweep_plots(
            "Step 8b, pitch shaft (gamma 180 deg)",
            r,
            "theta [deg]",
            ["p_1 = -e", "p_2 = -dA"],
        ));
    }
    if let Some(p) = &e.prediction {
        s.push_str("<h2>Predicted transfer errors (V4)</h2>");
        let _ = write!(
            s,
            "<p>After compensation, the residual tilts are drawn from N(0, Σ̂) of the estimates and the offsets' error from their repeatability; {} draws over the paper's sweep (θ −80…+80°, schedule {}). Worst heading CNS→INS per sweep: p50 {:.2}\", p99.73 {:.2}\". Worst level INS→CNS: p50 {:.2}\", p99.73 {:.2}\".</p>",
            p.compensated.draws,
            xml_escape(&p.compensated.schedule),
            p.compensated.heading_to_ins.p50,
            p.compensated.heading_to_ins.p99_73,
            p.compensated.level_to_star.p50,
            p.compensated.level_to_star.p99_73
        );
        let u = &p.uncompensated;
        let xy = |v: &[f64]| {
            u.theta_deg
                .iter()
                .copied()
                .zip(v.iter().copied())
                .collect::<Vec<_>>()
        };
        let plot = LinePlot {
            title: "Transfer errors of the unit as estimated, uncompensated".into(),
            x_label: "star-sensor pitch theta [deg]".into(),
            y_label: "error [arcsec]".into(),
            series: u
                .curves
                .iter()
                .flat_map(|c| {
                    [
                        Series::line(
                            format!("heading CNS->INS, schedule {}", c.schedule),
                            xy(&c.heading_to_ins_as),
                        ),
                        Series::line(
                            format!("level INS->CNS, schedule {}", c.schedule),
                            xy(&c.level_to_star_as),
                        ),
                    ]
                })
                .collect(),
            h_lines: vec![],
        };
        s.push_str(&plot.to_svg());
    }
    s.push_str("</body></html>\n");
    s
}

/// Write `report.json`, `report.html`, `junit.xml` and `compensation.toml` into `dir`.
pub fn write_reports(
    dir: &Path,
    header: &RunHeader,
    e: &Evaluation,
    measurements: &[Measurement],
) -> std::io::Result<Vec<PathBuf>> {
    let report = Report {
        header,
        verdict: e.verdict,
        evaluation: e,
        measurements,
    };
    let mut written = Vec::new();
    let mut put = |name: &str, text: String| -> std::io::Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, text)?;
        written.push(p);
        Ok(())
    };
    put(
        "report.json",
        serde_json::to_string_pretty(&report).map_err(std::io::Error::other)?,
    )?;
    put("report.html", html(header, e))?;
    put("junit.xml", junit_xml(header, e))?;
    put("compensation.toml", compensation_toml(header, e))?;
    Ok(written)
}
