//! The HTML report is self-contained and shows the data, the fits, the residuals, the rejected
//! rows and the profile beside Table 1.

use crate::common::{Spec, make_log};
use hilrig_calibrate::bifilar::{BifilarSetup, Measured, inertia_from_periods, parse_periods};
use hilrig_calibrate::stand::parse_log;
use hilrig_calibrate::{Options, UserValues, calibrate, report};

fn options() -> Options {
    let mut o = Options::default();
    o.duty.pwm_period_us = Some(2500.0);
    o
}

#[test]
fn report_of_a_continuous_log_with_inertia() {
    let log = parse_log(&make_log(&Spec::continuous(5)), "runs/<cont & co>.csv").unwrap();
    let table = parse_periods("x,1.12\nx,1.13\ny,1.09\ny,1.1\nz,1.4\nz,1.41\n", "p.csv").unwrap();
    let setup = BifilarSetup::new(
        Measured::new(0.308, 0.001),
        Measured::new(0.21, 0.001),
        Measured::new(0.85, 0.005),
    );
    let est = inertia_from_periods(&table, &[setup; 3], 0.0).unwrap();
    let cal = calibrate(&[log], Some(est), &UserValues::default(), &options()).unwrap();
    let html = report::html(&cal);
    if let Ok(dir) = std::env::var("CALIBRATE_REPORT_DIR") {
        std::fs::write(format!("{dir}/continuous.html"), &html).unwrap();
    }

    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.trim_end().ends_with("</html>"));
    // Self-contained: nothing loaded from anywhere.
    for needle in ["<script", "src=", "href=", "<link", "@import", "url("] {
        assert!(!html.contains(needle), "found {needle}");
    }
    // Plots: thrust, torque, PWM law (data and residuals each), the time series, step
    // responses.
    let svgs = html.matches("<svg").count();
    assert_eq!(svgs, html.matches("</svg>").count());
    assert!(svgs >= 8, "{svgs} plots");
    for title in [
        "κ1: data and fit",
        "κ1: residuals",
        "κ2: data and fit",
        "κ2: residuals",
        "PWM law: data and fit",
        "PWM law: residuals",
        "rotor speed, kept and rejected rows",
    ] {
        assert!(html.contains(title), "no plot {title}");
    }
    // One circle per fitted point in each residual plot, at least.
    assert!(html.matches("<circle").count() > 3 * 16);
    // Each fitted point says where it came from.
    assert!(html.contains("<title>point 1: w = "));
    assert!(html.contains("— runs/&lt;cont &amp; co&gt;.csv lines "));
    // The file name is escaped.
    assert!(html.contains("runs/&lt;cont &amp; co&gt;.csv"));
    assert!(!html.contains("<cont & co>"));
    // Rejected rows with their reasons.
    assert!(html.contains("ESC signal changed too recently"));
    assert!(html.contains("rotor speed 0"));
    assert!(html.contains("ESC signal constant for 0.0"));
    // The profile beside Table 1: plant-model's defaults.
    assert!(html.contains("paper Table 1"));
    for default in ["5.050e-9", "4.700e-11", "1.008e-3", "5.004", "1.040e-3"] {
        assert!(html.contains(default), "Table 1 value {default}");
    }
    assert!(html.contains("kappa1_n_per_rpm2"));
    // The time constant, its method and its resolution limit.
    assert!(html.contains("Motor time constant"));
    assert!(html.contains("resolve time constants above about"));
    assert!(html.contains("golden-section"));
    // The inertia table.
    assert!(html.contains("J = m g d² T² / (16 π² L)"));
    assert!(html.contains("wire separation"));
}

#[test]
fn report_of_a_step_log() {
    let log = parse_log(&make_log(&Spec::steps(1)), "steps.csv").unwrap();
    let cal = calibrate(&[log], None, &UserValues::default(), &options()).unwrap();
    let html = report::html(&cal);
    if let Ok(dir) = std::env::var("CALIBRATE_REPORT_DIR") {
        std::fs::write(format!("{dir}/steps.html"), &html).unwrap();
    }
    assert_eq!(html.matches("<svg").count(), 6);
    assert!(html.contains("Not measured: no continuous log."));
    assert!(html.contains("<i>not measured</i>"));
    assert!(html.contains("rotor speed 0 (stopped, or no speed sensor)"));
}
