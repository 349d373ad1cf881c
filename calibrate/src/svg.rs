//! A small hand-drawn SVG chart: scatter points and polylines on linear axes with ticks.

use std::fmt::Write as _;

/// Something drawn on a chart.
pub(crate) enum Mark {
    /// Circles; `titles` (one per point, or empty) become hover tooltips.
    Points {
        xy: Vec<(f64, f64)>,
        color: &'static str,
        radius: f64,
        label: String,
        titles: Vec<String>,
    },
    /// A polyline.
    Line {
        xy: Vec<(f64, f64)>,
        color: &'static str,
        label: String,
    },
}

impl Mark {
    fn xy(&self) -> &[(f64, f64)] {
        match self {
            Self::Points { xy, .. } | Self::Line { xy, .. } => xy,
        }
    }

    fn label(&self) -> (&str, &'static str) {
        match self {
            Self::Points { label, color, .. } | Self::Line { label, color, .. } => (label, color),
        }
    }
}

/// A chart.
pub(crate) struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub marks: Vec<Mark>,
    /// Draw y = 0 (for residual plots).
    pub zero_line: bool,
    /// Start the y axis at 0 when all data are positive.
    pub y_from_zero: bool,
    /// Where the legend goes.
    pub legend: Corner,
}

/// A corner of the plot area.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Corner {
    TopLeft,
    TopRight,
    BottomRight,
}

/// `&`, `<`, `>`, `"` escaped.
pub(crate) fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}

/// A number for an axis or a table: five significant digits, plain in [0.01, 10⁶), else with
/// an exponent.
pub(crate) fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !v.is_finite() {
        format!("{v}")
    } else if !(0.01..1e6).contains(&a) {
        format!("{v:.3e}")
    } else {
        let decimals = (4 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{v:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            s
        }
    }
}

/// Tick positions at 1, 2 or 5 × 10ᵏ covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) {
        return vec![lo];
    }
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 7.0)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

impl Chart {
    pub(crate) fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.to_owned(),
            x_label: x_label.to_owned(),
            y_label: y_label.to_owned(),
            marks: Vec::new(),
            zero_line: false,
            y_from_zero: false,
            legend: Corner::TopRight,
        }
    }

    /// The SVG element.
    pub(crate) fn render(&self, width: f64, height: f64) -> String {
        let frame = self.frame(width, height);
        let mut s = String::new();
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="11">"#
        );
        self.axes(&mut s, &frame, height);
        self.draw_marks(&mut s, &frame);
        self.draw_legend(&mut s, &frame);
        s.push_str("</svg>");
        s
    }

    /// The plot area inside a `width` × `height` chart and the data ranges it shows: the
    /// finite points of all marks, padded by 5 % each side.
    fn frame(&self, width: f64, height: f64) -> Frame {
        let (left, right, top, bottom) = (78.0, 16.0, 30.0, 46.0);
        let pw = width - left - right;
        let ph = height - top - bottom;
        let all: Vec<(f64, f64)> = self
            .marks
            .iter()
            .flat_map(|m| m.xy().iter().copied())
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let fold = |f: fn(&(f64, f64)) -> f64| {
            all.iter()
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                })
        };
        let (mut x0, mut x1) = fold(|p| p.0);
        let (mut y0, mut y1) = fold(|p| p.1);
        if all.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if self.zero_line || (self.y_from_zero && y0 > 0.0) {
            y0 = y0.min(0.0);
            y1 = y1.max(0.0);
        }
        let pad = |a: f64, b: f64| {
            let s = if b > a { b - a } else { a.abs().max(1e-12) };
            (a - 0.05 * s, b + 0.05 * s)
        };
        (x0, x1) = pad(x0, x1);
        (y0, y1) = pad(y0, y1);
        if self.y_from_zero && y0 < 0.0 && fold(|p| p.1).0 >= 0.0 {
            y0 = 0.0;
        }
        Frame {
            left,
            top,
            pw,
            ph,
            x0,
            x1,
            y0,
            y1,
        }
    }

    /// Title, frame, grid lines with tick labels, the dashed y = 0 line and the axis labels.
    fn axes(&self, s: &mut String, f: &Frame, height: f64) {
        let Frame {
            left,
            top,
            pw,
            ph,
            x0,
            x1,
            y0,
            y1,
        } = *f;
        let _ = write!(
            s,
            r#"<text x="{}" y="18" font-size="13" font-weight="bold">{}</text>"#,
            left,
            esc(&self.title)
        );
        let _ = write!(
            s,
            r##"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#888"/>"##
        );
        for t in ticks(x0, x1) {
            let x = f.sx(t);
            let _ = write!(
                s,
                r##"<line x1="{x:.1}" y1="{top}" x2="{x:.1}" y2="{:.1}" stroke="#eee"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                top + ph,
                top + ph + 14.0,
                num(t)
            );
        }
        for t in ticks(y0, y1) {
            let y = f.sy(t);
            let _ = write!(
                s,
                r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                left + pw,
                left - 4.0,
                y + 4.0,
                num(t)
            );
        }
        if self.zero_line && y0 < 0.0 && y1 > 0.0 {
            let y = f.sy(0.0);
            let _ = write!(
                s,
                r##"<line x1="{left}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#444" stroke-dasharray="4 3"/>"##,
                left + pw
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            left + pw / 2.0,
            height - 8.0,
            esc(&self.x_label)
        );
        let _ = write!(
            s,
            r#"<text transform="translate(14 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            top + ph / 2.0,
            esc(&self.y_label)
        );
    }

    /// The marks, in order; points with a non-finite coordinate are left out.
    fn draw_marks(&self, s: &mut String, f: &Frame) {
        let inside = |x: f64, y: f64| x.is_finite() && y.is_finite();
        for m in &self.marks {
            match m {
                Mark::Line { xy, color, .. } => {
                    let pts: Vec<String> = xy
                        .iter()
                        .filter(|(x, y)| inside(*x, *y))
                        .map(|(x, y)| format!("{:.1},{:.1}", f.sx(*x), f.sy(*y)))
                        .collect();
                    let _ = write!(
                        s,
                        r#"<polyline fill="none" stroke="{color}" stroke-width="1.6" points="{}"/>"#,
                        pts.join(" ")
                    );
                }
                Mark::Points {
                    xy,
                    color,
                    radius,
                    titles,
                    ..
                } => {
                    for (k, (x, y)) in xy.iter().enumerate() {
                        if !inside(*x, *y) {
                            continue;
                        }
                        match titles.get(k) {
                            Some(t) => {
                                let _ = write!(
                                    s,
                                    r#"<circle cx="{:.1}" cy="{:.1}" r="{radius}" fill="{color}"><title>{}</title></circle>"#,
                                    f.sx(*x),
                                    f.sy(*y),
                                    esc(t)
                                );
                            }
                            None => {
                                let _ = write!(
                                    s,
                                    r#"<circle cx="{:.1}" cy="{:.1}" r="{radius}" fill="{color}"/>"#,
                                    f.sx(*x),
                                    f.sy(*y)
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// A colour swatch and label for each mark with a label, in [`Chart::legend`]'s corner.
    fn draw_legend(&self, s: &mut String, f: &Frame) {
        let Frame {
            left, top, pw, ph, ..
        } = *f;
        let labels = self
            .marks
            .iter()
            .filter(|m| !m.label().0.is_empty())
            .count();
        let mut ly = match self.legend {
            Corner::BottomRight => top + ph - 14.0 * labels as f64 + 6.0,
            _ => top + 14.0,
        };
        let lx = match self.legend {
            Corner::TopLeft => left + 10.0,
            _ => left + pw - (pw * 0.45).min(190.0),
        };
        for m in &self.marks {
            let (label, color) = m.label();
            if label.is_empty() {
                continue;
            }
            let _ = write!(
                s,
                r#"<rect x="{lx:.1}" y="{:.1}" width="10" height="10" fill="{color}"/><text x="{:.1}" y="{ly:.1}">{}</text>"#,
                ly - 9.0,
                lx + 14.0,
                esc(label)
            );
            ly += 14.0;
        }
    }
}

/// The plot area of a chart (left and top edges, width and height, in pixels) and the data
/// ranges it spans.
#[derive(Clone, Copy)]
struct Frame {
    left: f64,
    top: f64,
    pw: f64,
    ph: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Frame {
    /// Data x to pixels.
    fn sx(&self, x: f64) -> f64 {
        self.left + (x - self.x0) / (self.x1 - self.x0) * self.pw
    }

    /// Data y to pixels (y grows downwards).
    fn sy(&self, y: f64) -> f64 {
        self.top + self.ph - (y - self.y0) / (self.y1 - self.y0) * self.ph
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_inside() {
        let t = ticks(0.0, 43_000.0);
        assert!(t.len() >= 3 && t.len() <= 8, "{t:?}");
        assert!(t.iter().all(|v| (0.0..=43_000.0).contains(v)));
        assert_eq!(t[1] - t[0], 10_000.0);
        assert_eq!(num(1.5e-9), "1.500e-9");
        assert_eq!(num(12.5), "12.5");
        assert_eq!(num(43_021.46), "43021");
        assert_eq!(num(0.030_41), "0.03041");
        assert_eq!(num(20_000.0), "20000");
        assert_eq!(esc("<a&b>"), "&lt;a&amp;b&gt;");
    }
}
