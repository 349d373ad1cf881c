//! A self-contained HTML report: the data, the fits and their residuals, the rejected rows,
//! the step responses, and the profile beside the paper's Table 1 (plant-model's defaults).
//!
//! Plots are inline SVG drawn by hand; the page loads nothing.

use std::fmt::Write as _;

use plant_model::{MotorParams, PwmLaw, VehicleParams};

use crate::calibration::Calibration;
use crate::profile::{FitQuality, Profile};
use crate::svg::{esc, num};

mod fits;
mod sections;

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

/// The report page.
pub fn html(cal: &Calibration) -> String {
    let mut s = String::with_capacity(64 * 1024);
    page_head(cal, &mut s);
    s.push_str("<h2>Profile</h2>");
    s.push_str(&profile_table(cal));
    fits::fit_table(cal, &mut s);
    fits::fit_plots(cal, &mut s);
    sections::tau_section(cal, &mut s);
    sections::inertia_section(cal, &mut s);
    sections::selection_section(cal, &mut s);
    s.push_str("</body></html>\n");
    s
}

/// The document head, the title, the tool and the duty convention, and the calibration's
/// notes.
fn page_head(cal: &Calibration, s: &mut String) {
    let _ = write!(
        s,
        "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>hilrig \
         calibration</title><style>{STYLE}</style></head><body><h1>hilrig calibration</h1>\
         <p>{} {}; duty: {}{}.</p>",
        esc(&cal.profile.provenance.tool),
        esc(&cal.profile.provenance.tool_version),
        esc(&cal.duty.describe()),
        cal.options
            .poles
            .map_or_else(String::new, |p| format!("; {p}-pole motor"))
    );
    for n in &cal.notes {
        let _ = write!(s, "<p class=\"note\">{}</p>", esc(n));
    }
}

/// The profile beside plant-model's defaults, with each value's uncertainty.
fn profile_table(cal: &Calibration) -> String {
    let p = &cal.profile;
    let mut s = String::from(
        "<table><tr><th class=\"l\">key</th><th>calibrated</th><th>std error</th>\
         <th>95 % interval</th><th>plant-model default (paper Table 1)</th></tr>",
    );
    fitted_rows(&mut s, p);
    motor_rows(&mut s, p);
    vehicle_rows(&mut s, p);
    s.push_str("</table>");
    s.push_str(
        "<p>Missing keys are filled from plant-model's defaults by the reader. The defaults for \
         rpm_min, rpm_max and the time constant are plant-model's, not the paper's table.</p>",
    );
    s
}

/// One row of the profile table; `quality` is two cells.
fn profile_row(s: &mut String, key: &str, val: String, quality: String, default: String) {
    let _ = write!(
        s,
        "<tr><td class=\"l\"><code>{key}</code></td><td>{val}</td>{quality}<td>{default}</td></tr>"
    );
}

/// A measured value, or a note that it was not measured.
fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "<i>not measured</i>".to_owned(), num)
}

/// A fitted value's standard error and 95 % interval cells (empty without a fit).
fn fit_quality_cells(f: Option<FitQuality>) -> String {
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
}

/// The rows of the fitted keys: κ1, κ2 and the PWM law.
fn fitted_rows(s: &mut String, p: &Profile) {
    let v = VehicleParams::default();
    let law = PwmLaw::default();
    let q = &p.quality;
    profile_row(
        s,
        "kappa1_n_per_rpm2",
        opt(p.kappa1_n_per_rpm2),
        fit_quality_cells(q.kappa1_n_per_rpm2),
        num(v.kappa1_n_per_rpm2),
    );
    profile_row(
        s,
        "kappa2_nm_per_rpm2",
        opt(p.kappa2_nm_per_rpm2),
        fit_quality_cells(q.kappa2_nm_per_rpm2),
        num(v.kappa2_nm_per_rpm2),
    );
    profile_row(
        s,
        "pwm_slope_pct_per_rpm",
        opt(p.pwm_slope_pct_per_rpm),
        fit_quality_cells(q.pwm_slope_pct_per_rpm),
        num(law.slope),
    );
    profile_row(
        s,
        "pwm_intercept_pct",
        opt(p.pwm_intercept_pct),
        fit_quality_cells(q.pwm_intercept_pct),
        num(law.intercept),
    );
}

/// The rows of the motor's keys: the rotor range and the time constant.
fn motor_rows(s: &mut String, p: &Profile) {
    let motor = MotorParams::default();
    let q = &p.quality;
    profile_row(
        s,
        "rpm_min",
        opt(p.rpm_min),
        "<td></td><td>lowest steady point</td>".into(),
        num(motor.rpm_min),
    );
    profile_row(
        s,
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
    profile_row(
        s,
        "motor_time_constant_s",
        opt(p.motor_time_constant_s),
        tau_q,
        num(motor.time_constant_s),
    );
}

/// The rows of the vehicle's keys: the moments of inertia, and the given mass and arm length.
fn vehicle_rows(s: &mut String, p: &Profile) {
    let v = VehicleParams::default();
    let q = &p.quality;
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
    profile_row(
        s,
        "inertia_diag_kg_m2",
        inertia,
        inertia_q,
        format!("[{}, {}, {}]", num(j[0]), num(j[1]), num(j[2])),
    );
    profile_row(
        s,
        "mass_kg",
        p.mass_kg.map_or_else(|| "<i>not given</i>".to_owned(), num),
        "<td></td><td>given</td>".into(),
        num(v.mass_kg),
    );
    profile_row(
        s,
        "arm_length_m",
        p.arm_length_m
            .map_or_else(|| "<i>not given</i>".to_owned(), num),
        "<td></td><td>given</td>".into(),
        num(v.arm_length_m),
    );
}
