//! A self-contained HTML report: the data, the fits and their residuals, the rejected rows,
//! the step responses, and the profile beside the paper's Table 1 (plant-model's defaults).
//!
//! Plots are inline SVG drawn by hand; the page loads nothing.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use plant_model::{MotorParams, PwmLaw, VehicleParams};

use crate::calibration::{Calibration, SteadyPoint};
use crate::fit::{Estimate, LineFit, ProportionalFit};
use crate::select::{LogForm, Rejection};
use crate::svg::{Chart, Corner, Mark, esc, num};
use crate::tau::{Direction, METHOD};

/// Rejected rows listed per log; the rest are counted.
pub const MAX_LISTED_REJECTIONS: usize = 300;
/// Step responses drawn per report; all are tabulated.
pub const MAX_DRAWN_STEPS: usize = 8;

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;\
color:#222}table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;\
text-align:right;font-size:13px}th{background:#f3f3f3}td.l,th.l{text-align:left}\
.plots{display:flex;flex-wrap:wrap;gap:8px}.note{background:#fff8e0;padding:4px 8px;\
border-left:3px solid #e0b000}details{margin:.5em 0}code{font-size:12px}";

const KEPT: &str = "#1f77b4";
const FIT: &str = "#d62728";
const REJECTED: &str = "#bbbbbb";

fn reason_key(r: &Rejection) -> &'static str {
    match r {
        Rejection::NoSpeed => "rotor speed 0",
        Rejection::Transient { .. } => "ESC signal changed too recently",
        Rejection::SparseWindow { .. } => "too few rows in the settling window",
        Rejection::Unsettled { .. } => "speed not settled",
    }
}

fn est_cells(e: &Estimate) -> String {
    format!(
        "<td>{}</td><td>{}</td><td>[{}, {}]</td>",
        num(e.value),
        num(e.std_error),
        num(e.ci95[0]),
        num(e.ci95[1])
    )
}

fn curve(f: impl Fn(f64) -> f64, x0: f64, x1: f64) -> Vec<(f64, f64)> {
    (0..=100)
        .map(|k| {
            let x = x0 + (x1 - x0) * f64::from(k) / 100.0;
            (x, f(x))
        })
        .collect()
}

/// Tooltips: each fitted point's speed, value and source lines (`points` in the fit's order).
fn titles(
    cal: &Calibration,
    points: &[&SteadyPoint],
    y: &[f64],
    scale: f64,
    unit: &str,
) -> Vec<String> {
    points
        .iter()
        .zip(y)
        .enumerate()
        .map(|(k, (p, y))| {
            format!(
                "point {}: w = {} rpm, {} {unit} — {} lines {}–{}",
                k + 1,
                num(p.rpm),
                num(y * scale),
                cal.logs[p.log].name,
                p.lines[0],
                p.lines[1]
            )
        })
        .collect()
}

/// Data and curve vs w, and residuals vs w, for a fit through the origin in w².
fn proportional_plots(
    cal: &Calibration,
    points: &[&SteadyPoint],
    f: &ProportionalFit,
    name: &str,
    y_label: &str,
    scale: f64,
    unit: &str,
) -> String {
    let w: Vec<f64> = f.x.iter().map(|x| x.sqrt()).collect();
    let wmax = w.iter().copied().fold(0.0, f64::max);
    let k = f.coefficient.value;
    let mut data = Chart::new(
        &format!("{name}: data and fit"),
        "rotor speed w (rpm)",
        y_label,
    );
    data.y_from_zero = true;
    data.legend = Corner::TopLeft;
    data.marks.push(Mark::Points {
        xy: w.iter().zip(&f.y).map(|(w, y)| (*w, y * scale)).collect(),
        color: KEPT,
        radius: 3.0,
        label: "steady points".into(),
        titles: titles(cal, points, &f.y, scale, unit),
    });
    data.marks.push(Mark::Line {
        xy: curve(|w| k * w * w * scale, 0.0, wmax * 1.02),
        color: FIT,
        label: format!("{name} w², {name} = {}", num(k)),
    });
    let mut res = Chart::new(
        &format!("{name}: residuals"),
        "rotor speed w (rpm)",
        &format!("residual ({unit})"),
    );
    res.zero_line = true;
    res.marks.push(Mark::Points {
        xy: w
            .iter()
            .zip(&f.residuals)
            .map(|(w, r)| (*w, r * scale))
            .collect(),
        color: KEPT,
        radius: 3.0,
        label: String::new(),
        titles: Vec::new(),
    });
    format!(
        "<div class=\"plots\">{}{}</div>",
        data.render(540.0, 320.0),
        res.render(540.0, 320.0)
    )
}

fn line_plots(f: &LineFit) -> String {
    let wmin = f.x.iter().copied().fold(f64::INFINITY, f64::min);
    let wmax = f.x.iter().copied().fold(0.0, f64::max);
    let (a, b) = (f.slope.value, f.intercept.value);
    let mut data = Chart::new(
        "PWM law: data and fit",
        "rotor speed w (rpm)",
        "duty Pw (%)",
    );
    data.marks.push(Mark::Points {
        xy: f.x.iter().copied().zip(f.y.iter().copied()).collect(),
        color: KEPT,
        radius: 3.0,
        label: "steady points".into(),
        titles: f
            .x
            .iter()
            .zip(&f.y)
            .map(|(w, d)| format!("w = {} rpm, Pw = {} %", num(*w), num(*d)))
            .collect(),
    });
    data.marks.push(Mark::Line {
        xy: curve(|w| a * w + b, wmin * 0.98, wmax * 1.02),
        color: FIT,
        label: format!("Pw = {}·w + {}", num(a), num(b)),
    });
    let mut res = Chart::new("PWM law: residuals", "rotor speed w (rpm)", "residual (%)");
    res.zero_line = true;
    res.marks.push(Mark::Points {
        xy: f
            .x
            .iter()
            .copied()
            .zip(f.residuals.iter().copied())
            .collect(),
        color: KEPT,
        radius: 3.0,
        label: String::new(),
        titles: Vec::new(),
    });
    format!(
        "<div class=\"plots\">{}{}</div>",
        data.render(540.0, 320.0),
        res.render(540.0, 320.0)
    )
}

fn fit_table_row(s: &mut String, key: &str, e: &Estimate, r2: f64, n: usize, dof: usize) {
    let _ = write!(
        s,
        "<tr><td class=\"l\"><code>{key}</code></td>{}<td>{}</td><td>{}</td><td>{r2:.6}</td>\
         <td>{n}</td><td>{dof}</td></tr>",
        est_cells(e),
        num(e.std_error_classical),
        num(e.std_error_hc3),
    );
}

fn profile_table(cal: &Calibration) -> String {
    let v = VehicleParams::default();
    let law = PwmLaw::default();
    let motor = MotorParams::default();
    let p = &cal.profile;
    let q = &p.quality;
    let opt = |x: Option<f64>| x.map_or_else(|| "<i>not measured</i>".to_owned(), num);
    let qual = |f: Option<crate::profile::FitQuality>| {
        f.map_or_else(
            || "<td></td><td></td>".to_owned(),
            |f| {
                format!(
                    "<td>{}</td><td>[{}, {}]</td>",
                    num(f.std_error),
                    num(f.ci95[0]),
                    num(f.ci95[1])
                )
            },
        )
    };
    let mut s = String::from(
        "<table><tr><th class=\"l\">key</th><th>calibrated</th><th>std error</th>\
         <th>95 % interval</th><th>plant-model default (paper Table 1)</th></tr>",
    );
    let mut row = |key: &str, val: String, quality: String, default: String| {
        let _ = write!(
            s,
            "<tr><td class=\"l\"><code>{key}</code></td><td>{val}</td>{quality}<td>{default}</td></tr>"
        );
    };
    row(
        "kappa1_n_per_rpm2",
        opt(p.kappa1_n_per_rpm2),
        qual(q.kappa1_n_per_rpm2),
        num(v.kappa1_n_per_rpm2),
    );
    row(
        "kappa2_nm_per_rpm2",
        opt(p.kappa2_nm_per_rpm2),
        qual(q.kappa2_nm_per_rpm2),
        num(v.kappa2_nm_per_rpm2),
    );
    row(
        "pwm_slope_pct_per_rpm",
        opt(p.pwm_slope_pct_per_rpm),
        qual(q.pwm_slope_pct_per_rpm),
        num(law.slope),
    );
    row(
        "pwm_intercept_pct",
        opt(p.pwm_intercept_pct),
        qual(q.pwm_intercept_pct),
        num(law.intercept),
    );
    row(
        "rpm_min",
        opt(p.rpm_min),
        "<td></td><td>lowest steady point</td>".into(),
        num(motor.rpm_min),
    );
    row(
        "rpm_max",
        opt(p.rpm_max),
        "<td></td><td>highest steady point</td>".into(),
        num(motor.rpm_max),
    );
    let tau_q = q.motor_time_constant_s.map_or_else(
        || "<td></td><td></td>".to_owned(),
        |t| {
            format!(
                "<td>spread {}</td><td>{}</td>",
                num(t.spread_s),
                t.ci95_s
                    .map_or_else(String::new, |c| format!("[{}, {}]", num(c[0]), num(c[1])))
            )
        },
    );
    row(
        "motor_time_constant_s",
        opt(p.motor_time_constant_s),
        tau_q,
        num(motor.time_constant_secs),
    );
    let inertia = p.inertia_diag_kg_m2.map_or_else(
        || "<i>not measured</i>".to_owned(),
        |j| format!("[{}, {}, {}]", num(j[0]), num(j[1]), num(j[2])),
    );
    let inertia_q = q.inertia_diag_kg_m2.map_or_else(
        || "<td></td><td></td>".to_owned(),
        |i| {
            format!(
                "<td>[{}, {}, {}]</td><td></td>",
                num(i.std_kg_m2[0]),
                num(i.std_kg_m2[1]),
                num(i.std_kg_m2[2])
            )
        },
    );
    let j = v.inertia_diag_kg_m2;
    row(
        "inertia_diag_kg_m2",
        inertia,
        inertia_q,
        format!("[{}, {}, {}]", num(j[0]), num(j[1]), num(j[2])),
    );
    row(
        "mass_kg",
        p.mass_kg.map_or_else(|| "<i>not given</i>".to_owned(), num),
        "<td></td><td>given</td>".into(),
        num(v.mass_kg),
    );
    row(
        "arm_length_m",
        p.arm_length_m
            .map_or_else(|| "<i>not given</i>".to_owned(), num),
        "<td></td><td>given</td>".into(),
        num(v.arm_length_m),
    );
    s.push_str("</table>");
    s.push_str(
        "<p>Missing keys are filled from plant-model's defaults by the reader. The defaults for \
         rpm_min, rpm_max and the time constant are plant-model's, not the paper's table.</p>",
    );
    s
}

fn log_section(cal: &Calibration, s: &mut String) {
    for (li, log) in cal.logs.iter().enumerate() {
        let sel = &log.selection;
        let kept = sel.kept().count();
        let rejected: Vec<_> = sel.rejected().collect();
        let _ = write!(
            s,
            "<h3>{}</h3><p>{} log, {} rows (median interval {} s), thrust column <code>{}</code>; \
             {} row(s) kept, {} rejected, {} operating point(s). Speed from optical / \
             electrical / none: {} / {} / {} rows. SHA-256 <code>{}</code>.</p>",
            esc(&log.name),
            match sel.form {
                LogForm::Steps => "Step",
                LogForm::Continuous => "Continuous",
            },
            sel.rows.len(),
            num(sel.median_dt_s),
            esc(&log.thrust_header),
            kept,
            rejected.len(),
            log.points.len(),
            log.speed_sources[0],
            log.speed_sources[1],
            log.speed_sources[2],
            esc(&log.sha256),
        );
        if sel.form == LogForm::Continuous {
            let mut chart = Chart::new(
                &format!("{}: rotor speed, kept and rejected rows", log.name),
                "time (s)",
                "rotor speed w (rpm)",
            );
            chart.y_from_zero = true;
            chart.marks.push(Mark::Points {
                xy: rejected.iter().map(|r| (r.time_s, r.rpm)).collect(),
                color: REJECTED,
                radius: 1.6,
                label: "rejected".into(),
                titles: Vec::new(),
            });
            chart.marks.push(Mark::Points {
                xy: sel.kept().map(|r| (r.time_s, r.rpm)).collect(),
                color: KEPT,
                radius: 1.6,
                label: "kept".into(),
                titles: Vec::new(),
            });
            chart.marks.push(Mark::Points {
                xy: log.points.iter().map(|p| (p.time_s, p.rpm)).collect(),
                color: FIT,
                radius: 3.5,
                label: "plateau mean (fitted point)".into(),
                titles: Vec::new(),
            });
            s.push_str(&chart.render(1080.0, 300.0));
        }
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for r in &rejected {
            if let Some(why) = &r.rejection {
                *counts.entry(reason_key(why)).or_default() += 1;
            }
        }
        if !counts.is_empty() {
            s.push_str("<table><tr><th class=\"l\">rejection</th><th>rows</th></tr>");
            for (k, n) in &counts {
                let _ = write!(s, "<tr><td class=\"l\">{k}</td><td>{n}</td></tr>");
            }
            s.push_str("</table>");
            let _ = write!(
                s,
                "<details><summary>Rejected rows of {} ({}{})</summary><table><tr><th>line</th>\
                 <th>time (s)</th><th>ESC (µs)</th><th>w (rpm)</th><th class=\"l\">reason</th></tr>",
                esc(&log.name),
                rejected.len(),
                if rejected.len() > MAX_LISTED_REJECTIONS {
                    format!(", first {MAX_LISTED_REJECTIONS} listed")
                } else {
                    String::new()
                }
            );
            for r in rejected.iter().take(MAX_LISTED_REJECTIONS) {
                let _ = write!(
                    s,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
                    r.line,
                    num(r.time_s),
                    num(r.esc_us),
                    num(r.rpm),
                    esc(&r.rejection.map(|x| x.to_string()).unwrap_or_default())
                );
            }
            s.push_str("</table></details>");
        }
        let _ = write!(
            s,
            "<details><summary>Operating points of {} ({})</summary><table><tr><th>lines</th>\
             <th>rows</th><th>ESC (µs)</th><th>duty (%)</th><th>w (rpm)</th><th>thrust (N)</th>\
             <th>torque (N·m)</th></tr>",
            esc(&log.name),
            log.points.len()
        );
        for p in log.points.iter().filter(|p| p.log == li) {
            let _ = write!(
                s,
                "<tr><td>{}–{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                p.lines[0],
                p.lines[1],
                p.rows,
                num(p.esc_us),
                num(p.duty_pct),
                num(p.rpm),
                num(p.thrust_n),
                p.torque_nm.map_or_else(String::new, num)
            );
        }
        s.push_str("</table></details>");
    }
}

fn tau_section(cal: &Calibration, s: &mut String) {
    s.push_str("<h2>Motor time constant</h2>");
    let Some(t) = &cal.time_constant else {
        s.push_str("<p>Not measured: no continuous log.</p>");
        return;
    };
    let _ = write!(
        s,
        "<p class=\"note\">{}</p><p>{}</p>",
        esc(&t.note),
        esc(METHOD)
    );
    s.push_str(
        "<table><tr><th class=\"l\">steps</th><th>n</th><th>mean (s)</th><th>spread (s)</th>\
         <th>95 % interval of the mean (s)</th><th>min (s)</th><th>max (s)</th></tr>",
    );
    for (name, summary) in [("rise", t.rise), ("fall", t.fall), ("all", t.all)] {
        match summary {
            Some(x) => {
                let _ = write!(
                    s,
                    "<tr><td class=\"l\">{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
                     <td>{}</td><td>{}</td></tr>",
                    x.steps,
                    num(x.mean_s),
                    num(x.std_s),
                    x.ci95_s.map_or_else(String::new, |c| format!(
                        "[{}, {}]",
                        num(c[0]),
                        num(c[1])
                    )),
                    num(x.min_s),
                    num(x.max_s)
                );
            }
            None => {
                let _ = write!(
                    s,
                    "<tr><td class=\"l\">{name}</td><td>0</td><td colspan=\"5\">none resolved</td></tr>"
                );
            }
        }
    }
    s.push_str("</table><div class=\"plots\">");
    for step in t
        .steps
        .iter()
        .filter(|x| !x.fitted.is_empty())
        .take(MAX_DRAWN_STEPS)
    {
        let mut c = Chart::new(
            &format!(
                "{} line {}: {} → {} µs",
                step.log,
                step.line,
                num(step.esc_from_us),
                num(step.esc_to_us)
            ),
            "time since the step's first row (s)",
            "w (rpm)",
        );
        if step.direction == Direction::Rise {
            c.legend = Corner::BottomRight;
        }
        c.marks.push(Mark::Points {
            xy: step
                .t_s
                .iter()
                .copied()
                .zip(step.rpm.iter().copied())
                .collect(),
            color: KEPT,
            radius: 2.5,
            label: "rows".into(),
            titles: Vec::new(),
        });
        c.marks.push(Mark::Line {
            xy: step
                .t_s
                .iter()
                .copied()
                .zip(step.fitted.iter().copied())
                .collect(),
            color: FIT,
            label: format!("τ = {} ms", num(step.tau_s * 1e3)),
        });
        s.push_str(&c.render(350.0, 240.0));
    }
    s.push_str(
        "</div><details><summary>Every step</summary><table><tr><th class=\"l\">log</th>\
         <th>line</th><th>ESC (µs)</th><th>dir</th><th>w before → after (rpm)</th><th>rows</th>\
         <th>τ (ms)</th><th>± (ms)</th><th class=\"l\">verdict</th></tr>",
    );
    for st in &t.steps {
        let _ = write!(
            s,
            "<tr><td class=\"l\">{}</td><td>{}</td><td>{} → {}</td><td>{}</td><td>{} → {}</td>\
             <td>{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
            esc(&st.log),
            st.line,
            num(st.esc_from_us),
            num(st.esc_to_us),
            match st.direction {
                Direction::Rise => "rise",
                Direction::Fall => "fall",
            },
            num(st.rpm_before),
            num(st.rpm_final),
            st.rows,
            num(st.tau_s * 1e3),
            num(st.tau_std_error_s * 1e3),
            esc(st.reason.as_deref().unwrap_or("resolved"))
        );
    }
    s.push_str("</table></details>");
}

fn inertia_section(cal: &Calibration, s: &mut String) {
    s.push_str("<h2>Moments of inertia (bifilar pendulum)</h2>");
    let Some(est) = &cal.inertia else {
        s.push_str("<p>Not measured.</p>");
        return;
    };
    let _ = write!(
        s,
        "<p>J = m g d² T² / (16 π² L), first-order uncertainty from the inputs' standard \
         uncertainties; the period is the mean of the repeated measurements with its standard \
         error. Source <code>{}</code>, SHA-256 <code>{}</code>.</p><table><tr><th>axis</th>\
         <th>periods</th><th>T (s)</th><th>± (s)</th><th>m (kg)</th><th>d (m)</th><th>L (m)</th>\
         <th>J (kg·m²)</th><th>± (kg·m²)</th><th class=\"l\">largest share of the variance</th></tr>",
        esc(&est.source),
        esc(&est.sha256)
    );
    for (k, axis) in est.axes.iter().enumerate() {
        let name = ["x", "y", "z"][k];
        let Some(a) = axis else {
            let _ = write!(
                s,
                "<tr><td>{name}</td><td colspan=\"9\">not measured</td></tr>"
            );
            continue;
        };
        let (share_i, share) = a
            .inertia
            .variance_shares
            .iter()
            .enumerate()
            .fold((0, 0.0), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
        let _ = write!(
            s,
            "<tr><td>{name}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td class=\"l\">{} ({:.0} %)</td></tr>",
            a.periods.periods_s.len(),
            num(a.period_s.value),
            num(a.period_s.std),
            num(a.setup.mass_kg.value),
            num(a.setup.wire_separation_m.value),
            num(a.setup.wire_length_m.value),
            num(a.inertia.inertia_kg_m2),
            num(a.inertia.std_kg_m2),
            crate::bifilar::INPUTS[share_i],
            100.0 * share
        );
    }
    s.push_str("</table>");
}

/// The report page.
pub fn html(cal: &Calibration) -> String {
    let mut s = String::with_capacity(64 * 1024);
    let _ = write!(
        s,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>hilrig \
         calibration</title><style>{STYLE}</style></head><body><h1>hilrig calibration</h1>\
         <p>{} {}; duty convention: {} µs PWM period{}{}.</p>",
        esc(&cal.profile.provenance.tool),
        esc(&cal.profile.provenance.tool_version),
        num(cal.options.duty.pwm_period_us),
        cal.options.duty.remap.map_or_else(String::new, |r| format!(
            ", stand pulses {}–{} µs mapped onto {}–{} µs",
            num(r.stand_us[0]),
            num(r.stand_us[1]),
            num(r.rig_us[0]),
            num(r.rig_us[1])
        )),
        cal.options
            .poles
            .map_or_else(String::new, |p| format!("; {p}-pole motor"))
    );
    for n in &cal.notes {
        let _ = write!(s, "<p class=\"note\">{}</p>", esc(n));
    }
    s.push_str("<h2>Profile</h2>");
    s.push_str(&profile_table(cal));

    s.push_str(
        "<h2>Fits</h2><table><tr><th class=\"l\">key</th><th>estimate</th><th>std error</th>\
         <th>95 % interval</th><th>classical SE</th><th>HC3 SE</th><th>R²</th><th>points</th>\
         <th>dof</th></tr>",
    );
    fit_table_row(
        &mut s,
        "kappa1_n_per_rpm2",
        &cal.thrust.coefficient,
        cal.thrust.r_squared,
        cal.thrust.x.len(),
        cal.thrust.dof,
    );
    if let Some(t) = &cal.torque {
        fit_table_row(
            &mut s,
            "kappa2_nm_per_rpm2",
            &t.coefficient,
            t.r_squared,
            t.x.len(),
            t.dof,
        );
    }
    fit_table_row(
        &mut s,
        "pwm_slope_pct_per_rpm",
        &cal.pwm.slope,
        cal.pwm.r_squared,
        cal.pwm.x.len(),
        cal.pwm.dof,
    );
    fit_table_row(
        &mut s,
        "pwm_intercept_pct",
        &cal.pwm.intercept,
        cal.pwm.r_squared,
        cal.pwm.x.len(),
        cal.pwm.dof,
    );
    let _ = write!(
        s,
        "</table><p>Least squares by QR (no normal equations). The standard error is the larger \
         of the classical σ̂²(XᵀX)⁻¹, computed as σ̂²R⁻¹R⁻ᵀ, and the HC3 \
         heteroscedasticity-consistent estimate (errors on a stand grow with speed); 95 % \
         intervals with Student's t on n − p degrees of freedom. R² is 1 − RSS/TSS about the \
         mean, also for the fits through the origin. Usable range {}–{} rpm (ESC {}–{} µs): the \
         slowest and fastest steady points.</p>",
        num(cal.range.rpm_min),
        num(cal.range.rpm_max),
        num(cal.range.esc_at_min_us),
        num(cal.range.esc_at_max_us)
    );
    s.push_str("<h3>Thrust, f = κ1 w²</h3>");
    let points: Vec<&SteadyPoint> = cal.logs.iter().flat_map(|l| &l.points).collect();
    let torque_points: Vec<&SteadyPoint> = points
        .iter()
        .copied()
        .filter(|p| p.torque_nm.is_some())
        .collect();
    s.push_str(&proportional_plots(
        cal,
        &points,
        &cal.thrust,
        "κ1",
        "thrust (gf)",
        1.0 / crate::stand::ThrustUnit::Gf.newtons(),
        "gf",
    ));
    if let Some(t) = &cal.torque {
        s.push_str("<h3>Reaction torque, |τ| = κ2 w²</h3>");
        s.push_str(&proportional_plots(
            cal,
            &torque_points,
            t,
            "κ2",
            "|torque| (mN·m)",
            1e3,
            "mN·m",
        ));
    }
    s.push_str("<h3>PWM law, Pw = a·w + b</h3>");
    s.push_str(&line_plots(&cal.pwm));

    tau_section(cal, &mut s);
    inertia_section(cal, &mut s);

    s.push_str("<h2>Logs and row selection</h2>");
    s.push_str(
        "<p>Rows with rotor speed 0 are rejected. Step logs keep every other row. Continuous \
         logs keep a row when its ESC signal has been constant for at least settle_s, at least \
         min_window_rows rows of its plateau fall in the last window_s, and the mean speed of \
         that window's second half is within speed_band_pct of its first half; the kept rows \
         of each plateau are averaged into one operating point.</p>",
    );
    let _ = write!(
        s,
        "<p>Options: settle_s {}, window_s {}, min_window_rows {}, speed_band_pct {}, \
         signal_tolerance_us {}.</p>",
        cal.options.selection.settle_s,
        cal.options.selection.window_s,
        cal.options.selection.min_window_rows,
        cal.options.selection.speed_band_pct,
        cal.options.selection.signal_tolerance_us
    );
    log_section(cal, &mut s);
    s.push_str("</body></html>\n");
    s
}
