//! Figures laid out like the paper's Figs. 8–11: (a) Euler angles, (b) body rates,
//! (c) commanded torques, stacked, against time relative to the disturbance onset.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::FigureError;
use crate::reader::TrialArchive;
use crate::records::{PeriodRecord, event_kind};

/// Which figure to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FigureKind {
    /// Figs. 8–11 of the paper (all four share the layout): Euler angles (deg), angular
    /// velocities (rad/s) and the board's commanded torques (N·m).
    Fig8,
}

/// How to draw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FigureOptions {
    /// Time origin in simulation seconds; default: [`onset_s`] of the first trial.
    pub onset_s: Option<f64>,
    /// Plotted interval `(from, to)` in seconds relative to the origin; default: everything.
    pub window_s: Option<(f64, f64)>,
    /// Title above the panels.
    pub title: Option<String>,
    /// Names of the trials for the legend of an overlay; default "trial 1", "trial 2", ...
    pub labels: Vec<String>,
}

const FONT: &str = "sans-serif";
static FONT_ONCE: Once = Once::new();

/// plotters draws text with a registered font; embedding one keeps figures identical on every
/// machine (no fontconfig). DejaVu Sans, Bitstream Vera licence: assets/DejaVuSans-LICENSE.txt.
fn register_font() {
    FONT_ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        // The font is the crate's own asset; it parses or the figure tests fail.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, bytes);
    });
}

/// The time origin of a trial: the first `disturbance_onset` event, else the first period with
/// an active disturbance, else the first period. Seconds of simulation time.
pub fn onset_s(archive: &TrialArchive) -> f64 {
    let ns = archive
        .events
        .iter()
        .find(|e| e.kind == event_kind::DISTURBANCE_ONSET)
        .map(|e| e.t_sim_ns)
        .or_else(|| {
            archive
                .periods
                .iter()
                .find(|p| p.disturbance.active)
                .map(|p| p.t_sim_ns)
        })
        .or_else(|| archive.periods.first().map(|p| p.t_sim_ns))
        .unwrap_or(0);
    ns as f64 * 1e-9
}

/// Draws `kind` for one trial into `path` (`.png` or `.svg`).
pub fn render_figure(
    archive: &TrialArchive,
    kind: FigureKind,
    path: &Path,
    width: u32,
    height: u32,
) -> Result<(), FigureError> {
    render_overlay(
        &[archive],
        kind,
        &FigureOptions::default(),
        path,
        width,
        height,
    )
}

/// Draws `kind` for one or more trials on the same panels (solid, dashed, dotted, ...), each
/// against its own onset unless `options.onset_s` fixes one origin for all.
pub fn render_overlay(
    archives: &[&TrialArchive],
    kind: FigureKind,
    options: &FigureOptions,
    path: &Path,
    width: u32,
    height: u32,
) -> Result<(), FigureError> {
    check_size(width, height)?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext.eq_ignore_ascii_case("png") {
        let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
        draw(&root, archives, kind, options, width)?;
        root.present().map_err(draw_err)
    } else if ext.eq_ignore_ascii_case("svg") {
        let root = SVGBackend::new(path, (width, height)).into_drawing_area();
        draw(&root, archives, kind, options, width)?;
        root.present().map_err(draw_err)
    } else {
        Err(FigureError::UnsupportedFormat {
            path: path.to_path_buf(),
        })
    }
}

/// Like [`render_overlay`] but returns the SVG document, for serving without a file.
pub fn render_svg(
    archives: &[&TrialArchive],
    kind: FigureKind,
    options: &FigureOptions,
    width: u32,
    height: u32,
) -> Result<String, FigureError> {
    check_size(width, height)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        draw(&root, archives, kind, options, width)?;
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

fn check_size(width: u32, height: u32) -> Result<(), FigureError> {
    let ok = |v: u32| (1..=8192).contains(&v);
    if ok(width) && ok(height) {
        Ok(())
    } else {
        Err(FigureError::BadSize { width, height })
    }
}

fn draw_err(e: impl std::fmt::Display) -> FigureError {
    FigureError::Draw {
        message: e.to_string(),
    }
}

/// One panel: what to take from a period, and how to label it.
struct Panel {
    caption: &'static str,
    y_label: &'static str,
    names: [&'static str; 3],
    value: fn(&PeriodRecord) -> Option<[f64; 3]>,
}

const FIG8_PANELS: [Panel; 3] = [
    Panel {
        caption: "(a) Euler angles",
        y_label: "angle (deg)",
        names: ["roll φ", "pitch θ", "yaw ψ"],
        value: |p| Some(p.truth.euler_deg),
    },
    Panel {
        caption: "(b) angular velocities",
        y_label: "Ω (rad/s)",
        names: ["Ω x", "Ω y", "Ω z"],
        value: |p| Some(p.truth.omega_rad_s),
    },
    Panel {
        caption: "(c) commanded torques",
        y_label: "τ (N·m)",
        names: ["τ x", "τ y", "τ z"],
        // A missed period has no command; the line simply bridges it.
        value: |p| p.actuators.as_ref().map(|a| a.torque_nm.map(f64::from)),
    },
];

const COMPONENT_COLOURS: [RGBColor; 3] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
];

type Line = Vec<(f64, f64)>;

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    archives: &[&TrialArchive],
    kind: FigureKind,
    options: &FigureOptions,
    width: u32,
) -> Result<(), FigureError> {
    register_font();
    if archives.iter().all(|a| a.periods.is_empty()) {
        return Err(FigureError::NoPeriods);
    }
    let FigureKind::Fig8 = kind;
    root.fill(&WHITE).map_err(draw_err)?;
    let title = options
        .title
        .clone()
        .unwrap_or_else(|| default_title(archives, options));
    let (title_area, body) = root.split_vertically(28);
    title_area.titled(&title, (FONT, 18)).map_err(draw_err)?;
    let panels = body.split_evenly((3, 1));
    // Enough points per line to keep every pixel column's min and max.
    let buckets = (width as usize).max(16);
    for (area, panel) in panels.iter().zip(&FIG8_PANELS) {
        let lines: Vec<[Line; 3]> = archives
            .iter()
            .map(|a| panel_lines(a, panel, options, buckets))
            .collect();
        draw_panel(area, panel, &lines, options)?;
    }
    Ok(())
}

fn default_title(archives: &[&TrialArchive], options: &FigureOptions) -> String {
    let names: Vec<String> = archives
        .iter()
        .enumerate()
        .map(|(i, a)| trial_label(a, options, i))
        .collect();
    match names.as_slice() {
        [one] => one.clone(),
        many => {
            let styles = ["solid", "dashed", "dotted", "dash-dot"];
            many.iter()
                .zip(styles.iter().cycle())
                .map(|(n, s)| format!("{n} ({s})"))
                .collect::<Vec<_>>()
                .join(" vs ")
        }
    }
}

fn trial_label(archive: &TrialArchive, options: &FigureOptions, index: usize) -> String {
    if let Some(label) = options.labels.get(index) {
        return label.clone();
    }
    if archive.metadata.trial_id.is_empty() {
        format!("trial {}", index + 1)
    } else {
        archive.metadata.trial_id.clone()
    }
}

fn panel_lines(
    archive: &TrialArchive,
    panel: &Panel,
    options: &FigureOptions,
    buckets: usize,
) -> [Line; 3] {
    let origin_s = options.onset_s.unwrap_or_else(|| onset_s(archive));
    let (from, to) = options
        .window_s
        .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let mut lines: [Line; 3] = Default::default();
    for p in &archive.periods {
        let t = p.t_sim_ns as f64 * 1e-9 - origin_s;
        if t < from || t > to {
            continue;
        }
        let Some(v) = (panel.value)(p) else { continue };
        for (line, y) in lines.iter_mut().zip(v) {
            if y.is_finite() {
                line.push((t, y));
            }
        }
    }
    lines.map(|l| decimate(l, buckets))
}

/// Keeps the first, minimum, maximum and last point of each of `buckets` equal time slices,
/// so spikes survive and a long trial stays a small SVG.
fn decimate(line: Line, buckets: usize) -> Line {
    if line.len() <= 4 * buckets {
        return line;
    }
    let (Some(&(t0, _)), Some(&(t1, _))) = (line.first(), line.last()) else {
        return line;
    };
    let span = (t1 - t0).max(f64::MIN_POSITIVE);
    let mut out = Vec::with_capacity(4 * buckets);
    let mut start = 0;
    while start < line.len() {
        let Some(&(ts, _)) = line.get(start) else {
            break;
        };
        let bucket = (((ts - t0) / span) * buckets as f64) as usize;
        let mut end = start;
        while line
            .get(end)
            .is_some_and(|&(t, _)| ((((t - t0) / span) * buckets as f64) as usize) == bucket)
        {
            end += 1;
        }
        let slice = line.get(start..end).unwrap_or(&[]);
        let min = slice
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1));
        let max = slice
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.1.total_cmp(&b.1.1));
        let mut keep: Vec<usize> = vec![0, slice.len().saturating_sub(1)];
        keep.extend(min.map(|m| m.0));
        keep.extend(max.map(|m| m.0));
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().filter_map(|i| slice.get(i).copied()));
        start = end.max(start + 1);
    }
    out
}

fn range(lines: &[[Line; 3]], axis: fn(&(f64, f64)) -> f64) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in lines.iter().flatten().flatten().map(axis) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo, hi)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    lines: &[[Line; 3]],
    options: &FigureOptions,
) -> Result<(), FigureError> {
    let (t_lo, t_hi) = match options.window_s {
        Some(w) => w,
        None => range(lines, |p| p.0),
    };
    let (y_lo, y_hi) = range(lines, |p| p.1);
    let pad = 0.08 * (y_hi - y_lo);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, (FONT, 15))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(64)
        .build_cartesian_2d(t_lo..t_hi, (y_lo - pad)..(y_hi + pad))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(panel.y_label)
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 13))
        .light_line_style(RGBColor(0xee, 0xee, 0xee))
        .draw()
        .map_err(draw_err)?;
    for (trial, trial_lines) in lines.iter().enumerate() {
        for ((line, colour), name) in trial_lines.iter().zip(COMPONENT_COLOURS).zip(panel.names) {
            let style = colour.stroke_width(2);
            let points = line.iter().copied();
            let series = match trial {
                0 => chart.draw_series(LineSeries::new(points, style)),
                1 => chart.draw_series(DashedLineSeries::new(points, 8, 5, style)),
                2 => chart.draw_series(DashedLineSeries::new(points, 2, 4, style)),
                _ => chart.draw_series(DashedLineSeries::new(points, 10, 3, style)),
            }
            .map_err(draw_err)?;
            // The legend names components once; trials are told apart in the title.
            if trial == 0 {
                series.label(name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(0xaa, 0xaa, 0xaa))
        .label_font((FONT, 12))
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_spike_and_the_ends() {
        let mut line: Line = (0..10_000).map(|i| (f64::from(i) * 1e-3, 0.0)).collect();
        line[5_123].1 = 42.0;
        line[7_777].1 = -17.0;
        let out = decimate(line, 100);
        assert!(out.len() <= 400, "{}", out.len());
        assert!(out.iter().any(|p| p.1 == 42.0));
        assert!(out.iter().any(|p| p.1 == -17.0));
        assert_eq!(out.first().unwrap().0, 0.0);
        assert_eq!(out.last().unwrap().0, 9.999);
        assert!(out.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    }

    #[test]
    fn bad_sizes_are_refused() {
        assert!(matches!(
            check_size(0, 10),
            Err(FigureError::BadSize { .. })
        ));
        assert!(matches!(
            check_size(10, 9000),
            Err(FigureError::BadSize { .. })
        ));
        assert!(check_size(800, 600).is_ok());
    }
}
