//! SVG charts for the budget and run reports: line plots (curves, readings, reference lines and
//! tolerance bands) and histograms, with axes, ticks and a legend below the plot area so that it
//! never covers the data.
//!
//! The markup is built with `maud`, which escapes every text and attribute value, so labels taken
//! from a configuration (a schedule's name, a unit's serial) cannot break the document. The SVG
//! scales to the width of its container (`viewBox`, `width="100%"`); the same element is written
//! as a standalone `.svg` file and inlined into the HTML report.
//!
//! Series are told apart by colour and by dash pattern or marker shape, so that two identical
//! curves (one drawn on top of the other) both stay visible: a line series also carries markers
//! every few points, at an offset of its own.

use maud::{Markup, html};

/// How a point of a series is marked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// Filled circle.
    Circle,
    /// Open square.
    Square,
    /// Filled triangle, pointing up.
    Triangle,
    /// Open diamond.
    Diamond,
    /// Diagonal cross.
    Cross,
    /// Filled triangle, pointing down.
    TriangleDown,
}

const MARKERS: [Marker; 6] = [
    Marker::Circle,
    Marker::Square,
    Marker::Triangle,
    Marker::Diamond,
    Marker::Cross,
    Marker::TriangleDown,
];

/// Colour-blind-safe palette (Okabe–Ito), then greys.
const COLORS: [&str; 8] = [
    "#0072b2", "#e69f00", "#009e73", "#cc79a7", "#d55e00", "#56b4e9", "#000000", "#999999",
];

/// Dash patterns of line series, in order (solid first).
const DASHES: [&str; 6] = ["", "9 5", "2 4", "12 4 3 4", "5 3", "1 2"];

/// The colour of limits and tolerance bands.
pub const LIMIT_COLOR: &str = "#c0392b";

/// How a series is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// Stroke and fill colour; `None` takes the palette colour of the series' index.
    pub color: Option<String>,
    /// Draw a line through the points.
    pub line: bool,
    /// Dash pattern of the line (SVG `stroke-dasharray`); `None` takes the index's pattern.
    pub dash: Option<String>,
    /// Marker shape; `None` takes the index's shape.
    pub marker: Option<Marker>,
    /// Mark every n-th point (1: every point; 0: no markers).
    pub mark_every: usize,
}

/// One series of a [`LinePlot`].
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points `(x, y)`; a non-finite point breaks the line and is not drawn.
    pub points: Vec<(f64, f64)>,
    /// How it is drawn.
    pub style: Style,
}

impl Series {
    /// A line through `points` (model curves), with a marker every tenth point so that
    /// coinciding curves stay distinguishable.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            style: Style {
                color: None,
                line: true,
                dash: None,
                marker: None,
                mark_every: 10,
            },
        }
    }

    /// A marker at every point (readings).
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            style: Style {
                color: None,
                line: false,
                dash: None,
                marker: None,
                mark_every: 1,
            },
        }
    }

    /// With this colour.
    pub fn color(mut self, color: &str) -> Self {
        self.style.color = Some(color.into());
        self
    }

    /// With this marker shape.
    pub fn marker(mut self, marker: Marker) -> Self {
        self.style.marker = Some(marker);
        self
    }

    /// With this dash pattern (`""` for solid).
    pub fn dash(mut self, dash: &str) -> Self {
        self.style.dash = Some(dash.into());
        self
    }

    /// A plain line, no markers.
    pub fn no_markers(mut self) -> Self {
        self.style.mark_every = 0;
        self
    }
}

/// A horizontal (line plot) or vertical (histogram) reference line, e.g. a limit.
#[derive(Debug, Clone, PartialEq)]
pub struct RefLine {
    /// Where, in data units.
    pub at: f64,
    /// Legend text; empty for a line that repeats another's legend (the mirrored limit).
    pub label: String,
    /// Colour.
    pub color: String,
    /// Dash pattern.
    pub dash: String,
}

impl RefLine {
    /// A limit: solid, in the limit colour.
    pub fn limit(at: f64, label: impl Into<String>) -> Self {
        RefLine {
            at,
            label: label.into(),
            color: LIMIT_COLOR.into(),
            dash: String::new(),
        }
    }

    /// A dashed line in `color`.
    pub fn dashed(at: f64, label: impl Into<String>, color: &str) -> Self {
        RefLine {
            at,
            label: label.into(),
            color: color.into(),
            dash: "6 4".into(),
        }
    }
}

/// A shaded horizontal band `lo ≤ y ≤ hi`, e.g. a tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// Lower edge.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Legend text.
    pub label: String,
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
    /// The series.
    pub series: Vec<Series>,
    /// Horizontal reference lines.
    pub h_lines: Vec<RefLine>,
    /// Shaded bands, drawn beneath everything.
    pub bands: Vec<Band>,
}

const W: f64 = 960.0;
const ML: f64 = 78.0;
const MR: f64 = 24.0;
const MT: f64 = 40.0;
const PH: f64 = 330.0;
const FONT: f64 = 14.0;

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

/// A tick label: at most three decimals, no trailing zeros, a true minus sign.
fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" => "0".into(),
        _ => s.replace('-', "−"),
    }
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

/// Data ranges to the plot area.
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
        MT + PH - (y - self.y0) / (self.y1 - self.y0) * PH
    }
}

/// What a legend entry shows beside its text.
enum Swatch<'a> {
    Series(&'a ResolvedStyle),
    Line { color: &'a str, dash: &'a str },
    Band,
    Bar,
}

struct ResolvedStyle {
    color: String,
    line: bool,
    dash: String,
    marker: Marker,
    mark_every: usize,
    phase: usize,
}

fn resolve(k: usize, s: &Style) -> ResolvedStyle {
    ResolvedStyle {
        color: s
            .color
            .clone()
            .unwrap_or_else(|| COLORS[k % COLORS.len()].into()),
        line: s.line,
        dash: s
            .dash
            .clone()
            .unwrap_or_else(|| DASHES[k % DASHES.len()].into()),
        marker: s.marker.unwrap_or(MARKERS[k % MARKERS.len()]),
        mark_every: s.mark_every,
        phase: if s.mark_every > 1 {
            (k * 3) % s.mark_every
        } else {
            0
        },
    }
}

/// A marker at pixel `(x, y)`.
fn marker(m: Marker, x: f64, y: f64, color: &str) -> Markup {
    let r = 3.6;
    let poly = |pts: &[(f64, f64)]| {
        pts.iter()
            .map(|(dx, dy)| format!("{:.1},{:.1}", x + dx, y + dy))
            .collect::<Vec<_>>()
            .join(" ")
    };
    html! {
        @match m {
            Marker::Circle => circle cx=(f1(x)) cy=(f1(y)) r=(r) fill=(color) {}
            Marker::Square => rect x=(f1(x - r)) y=(f1(y - r)) width=(2.0 * r) height=(2.0 * r)
                fill="none" stroke=(color) stroke-width="1.4" {}
            Marker::Triangle => polygon points=(poly(&[(0.0, -r * 1.2), (r * 1.1, r * 0.8), (-r * 1.1, r * 0.8)]))
                fill=(color) {}
            Marker::TriangleDown => polygon points=(poly(&[(0.0, r * 1.2), (r * 1.1, -r * 0.8), (-r * 1.1, -r * 0.8)]))
                fill=(color) {}
            Marker::Diamond => polygon points=(poly(&[(0.0, -r * 1.3), (r * 1.1, 0.0), (0.0, r * 1.3), (-r * 1.1, 0.0)]))
                fill="none" stroke=(color) stroke-width="1.4" {}
            Marker::Cross => path d=(format!("M{:.1},{:.1}L{:.1},{:.1}M{:.1},{:.1}L{:.1},{:.1}",
                    x - r, y - r, x + r, y + r, x - r, y + r, x + r, y - r))
                stroke=(color) stroke-width="1.6" fill="none" {}
        }
    }
}

/// The `stroke-dasharray` attribute: absent for a solid line.
fn dasharray(d: &str) -> Option<&str> {
    (!d.is_empty()).then_some(d)
}

fn f1(v: f64) -> String {
    format!("{v:.1}")
}

/// Legend entries laid out in rows below the plot: returns the markup and its height.
fn legend(entries: &[(String, Swatch<'_>)], top: f64) -> (Markup, f64) {
    let entries: Vec<&(String, Swatch<'_>)> =
        entries.iter().filter(|(l, _)| !l.is_empty()).collect();
    if entries.is_empty() {
        return (html! {}, 0.0);
    }
    // Text width estimated at 0.56 em per character (sans-serif average).
    let longest = entries
        .iter()
        .map(|(l, _)| l.chars().count())
        .max()
        .unwrap_or(1) as f64;
    let cell = (longest * 0.56 * FONT + 48.0).min(W - ML - MR);
    let cols = (((W - ML - MR) / cell).floor() as usize).clamp(1, entries.len());
    let cell = (W - ML - MR) / cols as f64;
    let row_h = FONT + 8.0;
    let rows = entries.len().div_ceil(cols);
    let m = html! {
        g class="legend" {
            @for (i, (label, swatch)) in entries.iter().enumerate() {
                @let x = ML + cell * (i % cols) as f64;
                @let y = top + row_h * (i / cols) as f64 + row_h / 2.0;
                @match swatch {
                    Swatch::Series(s) => {
                        @if s.line {
                            line x1=(f1(x)) y1=(f1(y)) x2=(f1(x + 30.0)) y2=(f1(y)) stroke=(s.color)
                                stroke-width="2" stroke-dasharray=[dasharray(&s.dash)] {}
                        }
                        @if s.mark_every > 0 {
                            (marker(s.marker, x + 15.0, y, &s.color))
                        }
                    }
                    Swatch::Line { color, dash } => {
                        line x1=(f1(x)) y1=(f1(y)) x2=(f1(x + 30.0)) y2=(f1(y)) stroke=(color)
                            stroke-width="2" stroke-dasharray=[dasharray(dash)] {}
                    }
                    Swatch::Band => {
                        rect x=(f1(x)) y=(f1(y - 6.0)) width="30" height="12" fill=(LIMIT_COLOR)
                            fill-opacity="0.12" stroke=(LIMIT_COLOR) stroke-opacity="0.5" {}
                    }
                    Swatch::Bar => {
                        rect x=(f1(x)) y=(f1(y - 6.0)) width="30" height="12" fill=(COLORS[0])
                            fill-opacity="0.7" {}
                    }
                }
                text x=(f1(x + 38.0)) y=(f1(y + FONT * 0.35)) { (label) }
            }
        }
    };
    (m, rows as f64 * row_h + 6.0)
}

/// The SVG element around a chart: background, title, grid, ticks, frame and axis labels, then
/// `body` (clipped to the plot area) and the legend below.
fn chart(
    f: &Frame,
    title: &str,
    x_label: &str,
    y_label: &str,
    body: Markup,
    legend_entries: &[(String, Swatch<'_>)],
) -> Markup {
    let x_ticks = ticks(f.x0, f.x1, 10);
    let y_ticks = ticks(f.y0, f.y1, 7);
    let bottom = MT + PH;
    let x_label_y = bottom + FONT * 2.9;
    let (legend, legend_h) = legend(legend_entries, x_label_y + 10.0);
    let h = x_label_y + 10.0 + legend_h + 6.0;
    let clip = format!("clip{:016x}", fingerprint(title, f));
    html! {
        svg xmlns="http://www.w3.org/2000/svg" viewBox=(format!("0 0 {W} {}", f1(h))) width="100%"
            font-family="DejaVu Sans, Helvetica, Arial, sans-serif" font-size=(FONT) role="img" {
            title { (title) }
            defs {
                clipPath id=(clip) {
                    rect x=(ML) y=(MT) width=(W - ML - MR) height=(PH) {}
                }
            }
            rect width=(W) height=(f1(h)) fill="white" {}
            text x=(W / 2.0) y="24" text-anchor="middle" font-size=(FONT + 2.0) font-weight="bold" { (title) }
            @for t in &x_ticks {
                @let x = f1(f.px(*t));
                line x1=(x) y1=(MT) x2=(x) y2=(bottom) stroke="#e6e6e6" {}
                text x=(x) y=(f1(bottom + FONT * 1.3)) text-anchor="middle" { (fmt_tick(*t)) }
            }
            @for t in &y_ticks {
                @let y = f1(f.py(*t));
                line x1=(ML) y1=(y) x2=(W - MR) y2=(y) stroke="#e6e6e6" {}
                text x=(ML - 6.0) y=(f1(f.py(*t) + FONT * 0.35)) text-anchor="end" { (fmt_tick(*t)) }
            }
            g clip-path=(format!("url(#{clip})")) { (body) }
            rect x=(ML) y=(MT) width=(W - ML - MR) height=(PH) fill="none" stroke="#333" {}
            text x=(ML + (W - ML - MR) / 2.0) y=(f1(x_label_y)) text-anchor="middle" { (x_label) }
            text transform=(format!("translate({} {}) rotate(-90)", FONT + 4.0, MT + PH / 2.0))
                text-anchor="middle" { (y_label) }
            (legend)
        }
    }
}

/// A stable identifier for a chart's clip path (unique enough within one report).
fn fingerprint(title: &str, f: &Frame) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    title.hash(&mut h);
    for v in [f.x0, f.x1, f.y0, f.y1] {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

impl LinePlot {
    /// The SVG element.
    pub fn to_markup(&self) -> Markup {
        let (x0, x1) = bounds(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0)),
        );
        let (y0, y1) = bounds(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1))
                .chain(self.h_lines.iter().map(|h| h.at))
                .chain(self.bands.iter().flat_map(|b| [b.lo, b.hi])),
        );
        let f = Frame { x0, x1, y0, y1 };
        let styles: Vec<ResolvedStyle> = self
            .series
            .iter()
            .enumerate()
            .map(|(k, s)| resolve(k, &s.style))
            .collect();
        let body = html! {
            @for b in &self.bands {
                rect class="band" x=(ML) y=(f1(f.py(b.hi))) width=(W - ML - MR)
                    height=(f1(f.py(b.lo) - f.py(b.hi))) fill=(LIMIT_COLOR) fill-opacity="0.12" {}
            }
            @for h in &self.h_lines {
                @let y = f1(f.py(h.at));
                line class="ref" x1=(ML) y1=(y) x2=(W - MR) y2=(y) stroke=(h.color)
                    stroke-width="1.6" stroke-dasharray=[dasharray(&h.dash)] {}
            }
            @for (s, st) in self.series.iter().zip(&styles) {
                g class="series" data-label=(s.label) data-points=(s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).count()) {
                    @if st.line {
                        @for seg in segments(&s.points) {
                            polyline fill="none" stroke=(st.color) stroke-width="1.8"
                                stroke-dasharray=[dasharray(&st.dash)] stroke-linejoin="round"
                                points=(seg.iter().map(|&(x, y)| format!("{:.1},{:.1}", f.px(x), f.py(y))).collect::<Vec<_>>().join(" ")) {}
                        }
                    }
                    @if st.mark_every > 0 {
                        @for (i, &(x, y)) in s.points.iter().enumerate() {
                            @if x.is_finite() && y.is_finite() && i % st.mark_every == st.phase {
                                (marker(st.marker, f.px(x), f.py(y), &st.color))
                            }
                        }
                    }
                }
            }
        };
        let mut entries: Vec<(String, Swatch<'_>)> = self
            .series
            .iter()
            .zip(&styles)
            .map(|(s, st)| (s.label.clone(), Swatch::Series(st)))
            .collect();
        for b in &self.bands {
            entries.push((b.label.clone(), Swatch::Band));
        }
        for h in &self.h_lines {
            entries.push((
                h.label.clone(),
                Swatch::Line {
                    color: &h.color,
                    dash: &h.dash,
                },
            ));
        }
        chart(
            &f,
            &self.title,
            &self.x_label,
            &self.y_label,
            body,
            &entries,
        )
    }

    /// A standalone SVG document.
    pub fn to_svg(&self) -> String {
        self.to_markup().into_string() + "\n"
    }
}

/// The runs of finite points of a line, split where a point is not finite.
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for &p in points {
        if p.0.is_finite() && p.1.is_finite() {
            if let Some(last) = out.last_mut() {
                last.push(p);
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// A histogram of samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Histogram {
    /// Title above the chart.
    pub title: String,
    /// x-axis label, with its unit.
    pub x_label: String,
    /// Legend text of the bars.
    pub label: String,
    /// The samples.
    pub samples: Vec<f64>,
    /// Number of bins.
    pub bins: usize,
    /// Vertical lines, e.g. percentiles and the limit; the x range includes them.
    pub markers: Vec<RefLine>,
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

    /// The SVG element.
    pub fn to_markup(&self) -> Markup {
        let (counts, lo, width) = self.counts();
        let hi = lo + width * counts.len() as f64;
        let cmax = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
        let (x0, x1) = bounds(
            [lo, hi]
                .into_iter()
                .chain(self.markers.iter().map(|m| m.at)),
        );
        let f = Frame {
            x0,
            x1,
            y0: 0.0,
            y1: cmax * 1.08,
        };
        let body = html! {
            @for (k, &c) in counts.iter().enumerate() {
                @let xa = f.px(lo + width * k as f64);
                @let xb = f.px(lo + width * (k + 1) as f64);
                @let y = f.py(c as f64);
                rect class="bar" x=(f1(xa)) y=(f1(y)) width=(f1((xb - xa - 0.5).max(0.5)))
                    height=(f1((MT + PH - y).max(0.0))) fill=(COLORS[0]) fill-opacity="0.7" {}
            }
            @for m in &self.markers {
                @let x = f1(f.px(m.at));
                line class="ref" x1=(x) y1=(MT) x2=(x) y2=(MT + PH) stroke=(m.color)
                    stroke-width="1.8" stroke-dasharray=[dasharray(&m.dash)] {}
            }
        };
        let mut entries = vec![(self.label.clone(), Swatch::Bar)];
        for m in &self.markers {
            entries.push((
                m.label.clone(),
                Swatch::Line {
                    color: &m.color,
                    dash: &m.dash,
                },
            ));
        }
        chart(
            &f,
            &self.title,
            &self.x_label,
            "draws per bin",
            body,
            &entries,
        )
    }

    /// A standalone SVG document.
    pub fn to_svg(&self) -> String {
        self.to_markup().into_string() + "\n"
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use quick_xml::Reader;
    use quick_xml::events::Event;

    /// One element of a parsed SVG: name and attributes.
    #[derive(Debug)]
    pub(crate) struct El {
        pub name: String,
        pub attrs: Vec<(String, String)>,
        /// Attributes of the enclosing `g class="series"`, if any.
        pub series: Option<String>,
    }

    impl El {
        pub fn attr(&self, k: &str) -> Option<&str> {
            self.attrs
                .iter()
                .find(|(n, _)| n == k)
                .map(|(_, v)| v.as_str())
        }
        pub fn num(&self, k: &str) -> f64 {
            self.attr(k)
                .and_then(|v| v.parse().ok())
                .unwrap_or(f64::NAN)
        }
    }

    /// Parse an SVG (a well-formedness check too) into its elements, with the text of each
    /// `<text>`.
    pub(crate) fn parse(svg: &str) -> (Vec<El>, Vec<String>) {
        let mut r = Reader::from_str(svg);
        let mut els = Vec::new();
        let mut texts = Vec::new();
        let mut stack: Vec<Option<String>> = Vec::new();
        loop {
            match r.read_event().expect("well-formed SVG") {
                Event::Empty(e) => {
                    let (name, attrs) = element(&e);
                    let parent = stack.last().cloned().flatten();
                    els.push(El {
                        name,
                        attrs,
                        series: parent,
                    });
                }
                Event::Start(e) => {
                    let (name, attrs) = element(&e);
                    let parent = stack.last().cloned().flatten();
                    let is_series = attrs.iter().any(|(k, v)| k == "class" && v == "series");
                    let label = attrs
                        .iter()
                        .find(|(k, _)| k == "data-label")
                        .map(|(_, v)| v.clone());
                    els.push(El {
                        name,
                        attrs,
                        series: parent.clone(),
                    });
                    stack.push(if is_series { label } else { parent });
                }
                Event::End(_) => {
                    stack.pop();
                }
                Event::Text(t) => {
                    texts.push(
                        t.xml_content(quick_xml::XmlVersion::Implicit1_0)
                            .into_owned(),
                    );
                }
                Event::GeneralRef(g) => {
                    if let Some(last) = texts.last_mut() {
                        let s = g.into_inner().into_owned();
                        last.push_str(&format!("&{s};"));
                    }
                }
                Event::Eof => break,
                _ => {}
            }
        }
        (els, texts)
    }

    fn element(e: &quick_xml::events::BytesStart<'_>) -> (String, Vec<(String, String)>) {
        let name = e.name().as_ref().to_owned();
        let attrs = e
            .attributes()
            .map(|a| {
                let a = a.expect("attribute");
                (
                    a.key.as_ref().to_owned(),
                    a.normalized_value(quick_xml::XmlVersion::Implicit1_0)
                        .expect("escaped value")
                        .into_owned(),
                )
            })
            .collect();
        (name, attrs)
    }

    /// The pixel coordinates of every point of the series `label` (polyline vertices).
    pub(crate) fn polyline_points(els: &[El], label: &str) -> Vec<(f64, f64)> {
        els.iter()
            .filter(|e| e.name == "polyline" && e.series.as_deref() == Some(label))
            .flat_map(|e| {
                e.attr("points")
                    .unwrap_or_default()
                    .split_whitespace()
                    .map(|p| {
                        let (x, y) = p.split_once(',').expect("x,y");
                        (x.parse().expect("x"), y.parse().expect("y"))
                    })
                    .collect::<Vec<(f64, f64)>>()
            })
            .collect()
    }

    /// Every point of every polyline and marker lies inside the plot area.
    pub(crate) fn inside_plot_area(x: f64, y: f64) -> bool {
        (ML - 0.05..=W - MR + 0.05).contains(&x) && (MT - 0.05..=MT + PH + 0.05).contains(&y)
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            ticks(-80.0, 80.0, 8),
            vec![-80., -60., -40., -20., 0., 20., 40., 60., 80.]
        );
        let t = ticks(0.0, 7.3, 6);
        assert_eq!(t.first(), Some(&0.0));
        assert!(t.last().unwrap() <= &7.3);
        assert_eq!(fmt_tick(-2.5), "−2.5");
        assert_eq!(fmt_tick(-0.0001), "0");
    }

    #[test]
    fn line_plot_is_wellformed_svg_with_escaped_text() {
        let p = LinePlot {
            title: "a < b & c \"quoted\"".into(),
            x_label: "θ [°]".into(),
            y_label: "ε [″]".into(),
            series: vec![Series::line(
                "<script>alert(1)</script>",
                vec![(0.0, 1.0), (1.0, 2.0)],
            )],
            h_lines: vec![RefLine::limit(1.5, "limit 1.5″")],
            bands: vec![Band {
                lo: -1.0,
                hi: 1.0,
                label: "band".into(),
            }],
        };
        let svg = p.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("a &lt; b &amp; c"));
        assert!(!svg.contains("<script>"));
        let (els, texts) = parse(&svg);
        assert!(texts.iter().any(|t| t.contains("θ [°]")));
        assert_eq!(
            polyline_points(&els, "<script>alert(1)</script>").len(),
            2,
            "the label round-trips through the attribute escaping"
        );
        assert!(svg.contains("viewBox") && svg.contains("width=\"100%\""));
    }

    #[test]
    fn every_point_is_inside_the_plot_area_and_the_legend_below_it() {
        let pts: Vec<(f64, f64)> = (0..161)
            .map(|k| {
                let t = -80.0 + k as f64;
                (t, 7.0 * t.to_radians().tan())
            })
            .collect();
        let p = LinePlot {
            title: "t".into(),
            series: vec![
                Series::line("a", pts.clone()),
                Series::line("b", pts.clone()),
                Series::markers("c", pts),
            ],
            h_lines: vec![RefLine::limit(12.0, "claim")],
            ..Default::default()
        };
        let (els, texts) = parse(&p.to_svg());
        for label in ["a", "b"] {
            let v = polyline_points(&els, label);
            assert_eq!(v.len(), 161);
            assert!(v.iter().all(|&(x, y)| inside_plot_area(x, y)));
        }
        let circles: Vec<&El> = els
            .iter()
            .filter(|e| e.series.as_deref() == Some("c"))
            .collect();
        assert_eq!(circles.len(), 161);
        // Identical curves a and b differ in dash pattern and marker phase.
        let dash = |l: &str| {
            els.iter()
                .find(|e| e.name == "polyline" && e.series.as_deref() == Some(l))
                .and_then(|e| e.attr("stroke-dasharray"))
                .map(str::to_owned)
        };
        assert_ne!(dash("a"), dash("b"));
        // Legend texts sit below the plot area.
        let legend_y: Vec<f64> = els
            .iter()
            .filter(|e| e.name == "text")
            .map(|e| e.num("y"))
            .filter(|y| *y > MT + PH + FONT * 3.0)
            .collect();
        assert_eq!(legend_y.len(), 4, "{texts:?}");
    }

    #[test]
    fn broken_lines_skip_non_finite_points() {
        let s = segments(&[(0., 1.), (1., f64::NAN), (2., 3.), (3., 4.)]);
        assert_eq!(s, vec![vec![(0., 1.)], vec![(2., 3.), (3., 4.)]]);
    }

    #[test]
    fn histogram_counts_every_sample_and_shows_its_limit() {
        let h = Histogram {
            samples: (0..1000).map(|k| k as f64 / 10.0).collect(),
            bins: 10,
            markers: vec![RefLine::limit(150.0, "limit")],
            ..Default::default()
        };
        let (c, lo, w) = h.counts();
        assert_eq!(c.iter().sum::<usize>(), 1000);
        assert_eq!(lo, 0.0);
        assert!((w - 9.99).abs() < 1e-9);
        let (els, _) = parse(&h.to_svg());
        assert_eq!(
            els.iter()
                .filter(|e| e.name == "rect" && e.attr("class") == Some("bar"))
                .count(),
            10
        );
        let limit = els
            .iter()
            .find(|e| e.name == "line" && e.attr("class") == Some("ref"))
            .expect("limit line");
        assert!(inside_plot_area(limit.num("x1"), MT + 1.0));
    }
}
