//! Small, dependency-free SVG charts for the budget and run reports: line plots with axes, ticks,
//! a legend and a caption, and histograms. The output is a self-contained SVG document that any
//! browser shows and that can be inlined into an HTML report.

use std::fmt::Write as _;

/// One line of a [`LinePlot`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Draw markers instead of a line (for readings; lines are for model curves).
    pub markers: bool,
}

impl Series {
    /// A line through `points`.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            markers: false,
        }
    }

    /// Markers at `points`.
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            markers: true,
        }
    }
}

/// A line chart.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinePlot {
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with its unit.
    pub x_label: String,
    /// y-axis label, with its unit.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Horizontal reference lines `(y, label)`, e.g. a limit.
    pub h_lines: Vec<(f64, String)>,
}

const W: f64 = 720.0;
const H: f64 = 420.0;
const ML: f64 = 70.0;
const MR: f64 = 20.0;
const MT: f64 = 40.0;
const MB: f64 = 55.0;
const COLORS: [&str; 8] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// Escape text for SVG/XML.
pub fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// "Nice" tick positions covering `[lo, hi]`, about `target` of them.
fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let span = (hi - lo).abs().max(1e-12);
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let start = (lo / step).ceil() * step;
    let mut v = Vec::new();
    let mut t = start;
    while t <= hi + step * 1e-9 {
        v.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    v
}

fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if (hi - lo).abs() < 1e-12 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        ML + (x - self.x0) / (self.x1 - self.x0) * (W - ML - MR)
    }
    fn py(&self, y: f64) -> f64 {
        H - MB - (y - self.y0) / (self.y1 - self.y0) * (H - MT - MB)
    }
}

fn axes(out: &mut String, f: &Frame, title: &str, x_label: &str, y_label: &str) {
    let _ = write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {W} {H}" width="{W}" height="{H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = write!(
        out,
        r#"<rect width="{W}" height="{H}" fill="white"/><text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        W / 2.0,
        xml_escape(title)
    );
    for t in ticks(f.x0, f.x1, 8) {
        let x = f.px(t);
        let _ = write!(
            out,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#e5e5e5"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            MT,
            H - MB,
            H - MB + 16.0,
            fmt_tick(t)
        );
    }
    for t in ticks(f.y0, f.y1, 6) {
        let y = f.py(t);
        let _ = write!(
            out,
            r##"<line x1="{ML}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e5e5e5"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            W - MR,
            ML - 6.0,
            y + 4.0,
            fmt_tick(t)
        );
    }
    let _ = write!(
        out,
        r##"<rect x="{ML}" y="{MT}" width="{:.1}" height="{:.1}" fill="none" stroke="#333"/><text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text><text transform="translate(16 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"##,
        W - ML - MR,
        H - MT - MB,
        ML + (W - ML - MR) / 2.0,
        H - 12.0,
        xml_escape(x_label),
        MT + (H - MT - MB) / 2.0,
        xml_escape(y_label)
    );
}

impl LinePlot {
    /// Render to an SVG document.
    pub fn to_svg(&self) -> String {
        let (x0, x1) = bounds(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0)),
        );
        let (y0, y1) = bounds(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1))
                .chain(self.h_lines.iter().map(|h| h.0)),
        );
        let f = Frame { x0, x1, y0, y1 };
        let mut out = String::new();
        axes(&mut out, &f, &self.title, &self.x_label, &self.y_label);
        for (k, (y, label)) in self.h_lines.iter().enumerate() {
            let py = f.py(*y);
            let _ = write!(
                out,
                r##"<line x1="{ML}" y1="{py:.1}" x2="{:.1}" y2="{py:.1}" stroke="#d62728" stroke-dasharray="6 4"/><text x="{:.1}" y="{:.1}" text-anchor="end" fill="#d62728">{}</text>"##,
                W - MR,
                W - MR - 4.0,
                py - 4.0 - 12.0 * k as f64,
                xml_escape(label)
            );
        }
        for (k, s) in self.series.iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            if s.markers {
                for &(x, y) in s
                    .points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                {
                    let _ = write!(
                        out,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="2.5" fill="{color}"/>"#,
                        f.px(x),
                        f.py(y)
                    );
                }
            } else {
                let pts: Vec<String> = s
                    .points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .map(|&(x, y)| format!("{:.1},{:.1}", f.px(x), f.py(y)))
                    .collect();
                let _ = write!(
                    out,
                    r#"<polyline fill="none" stroke="{color}" stroke-width="1.6" points="{}"/>"#,
                    pts.join(" ")
                );
            }
            let ly = MT + 14.0 + 15.0 * k as f64;
            let _ = write!(
                out,
                r#"<rect x="{:.1}" y="{:.1}" width="14" height="3" fill="{color}"/><text x="{:.1}" y="{:.1}">{}</text>"#,
                ML + 8.0,
                ly - 4.0,
                ML + 27.0,
                ly,
                xml_escape(&s.label)
            );
        }
        out.push_str("</svg>\n");
        out
    }
}

/// A histogram of samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Histogram {
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with its unit.
    pub x_label: String,
    /// The samples.
    pub samples: Vec<f64>,
    /// Number of bins.
    pub bins: usize,
    /// Vertical markers `(x, label)`, e.g. percentiles.
    pub markers: Vec<(f64, String)>,
}

impl Histogram {
    /// Bin counts and the bin edges `(lo, width)`.
    pub fn counts(&self) -> (Vec<usize>, f64, f64) {
        let bins = self.bins.max(1);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in self.samples.iter().filter(|v| v.is_finite()) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            return (vec![0; bins], 0.0, 1.0);
        }
        let width = ((hi - lo) / bins as f64).max(1e-12);
        let mut c = vec![0; bins];
        for &v in self.samples.iter().filter(|v| v.is_finite()) {
            let k = (((v - lo) / width) as usize).min(bins - 1);
            c[k] += 1;
        }
        (c, lo, width)
    }

    /// Render to an SVG document.
    pub fn to_svg(&self) -> String {
        let (counts, lo, width) = self.counts();
        let hi = lo + width * counts.len() as f64;
        let cmax = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        let f = Frame {
            x0: lo,
            x1: hi,
            y0: 0.0,
            y1: cmax * 1.08,
        };
        let mut out = String::new();
        axes(&mut out, &f, &self.title, &self.x_label, "draws per bin");
        for (k, &c) in counts.iter().enumerate() {
            let xa = f.px(lo + width * k as f64);
            let xb = f.px(lo + width * (k + 1) as f64);
            let y = f.py(c as f64);
            let _ = write!(
                out,
                r##"<rect x="{xa:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="#1f77b4" fill-opacity="0.75"/>"##,
                (xb - xa - 0.5).max(0.5),
                (H - MB - y).max(0.0)
            );
        }
        for (k, (x, label)) in self.markers.iter().enumerate() {
            let px = f.px(*x);
            let _ = write!(
                out,
                r##"<line x1="{px:.1}" y1="{MT}" x2="{px:.1}" y2="{:.1}" stroke="#d62728" stroke-dasharray="5 3"/><text x="{:.1}" y="{:.1}" fill="#d62728">{}</text>"##,
                H - MB,
                px + 3.0,
                MT + 14.0 + 14.0 * k as f64,
                xml_escape(label)
            );
        }
        out.push_str("</svg>\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(-80.0, 80.0, 8),
            vec![-80., -60., -40., -20., 0., 20., 40., 60., 80.]
        );
        let t = ticks(0.0, 7.3, 6);
        assert_eq!(t.first(), Some(&0.0));
        assert!(t.last().unwrap() <= &7.3);
    }

    #[test]
    fn line_plot_is_wellformed_svg_with_escaped_text() {
        let p = LinePlot {
            title: "a < b & c".into(),
            x_label: "theta [deg]".into(),
            y_label: "e [arcsec]".into(),
            series: vec![Series::line("s", vec![(0.0, 1.0), (1.0, 2.0)])],
            h_lines: vec![(1.5, "limit".into())],
        };
        let svg = p.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &lt; b &amp; c"));
        assert!(svg.contains("<polyline"));
    }

    #[test]
    fn histogram_counts_every_sample() {
        let h = Histogram {
            samples: (0..1000).map(|k| k as f64 / 10.0).collect(),
            bins: 10,
            ..Default::default()
        };
        let (c, lo, w) = h.counts();
        assert_eq!(c.iter().sum::<usize>(), 1000);
        assert_eq!(lo, 0.0);
        assert!((w - 9.99).abs() < 1e-9);
        assert!(h.to_svg().contains("<rect"));
    }
}
