//! A log as the stand writes it calibrates without duty options: standard 1000–2000 µs pulses
//! are servo PWM, taken at 400 Hz — the profile `pwm_period_us = 2500` gives — and the mapping
//! is written out; pulses that fit the rig's own period are taken at it; pulses that say
//! neither are refused once, naming the option to give. A log whose ESC column is a throttle
//! in % is fitted in %, mapped to pulses by the ESC's endpoints (1000–2000 µs unless given) and
//! gives the profile of the same data logged in µs.

use crate::common::{SMALL_MOTOR, Spec, Truth, make_log};
use hilrig_calibrate::duty::{PeriodBasis, RIG_PWM_PERIOD_US, SERVO_PWM_PERIOD_US};
use hilrig_calibrate::fit::Estimate;
use hilrig_calibrate::stand::EscUnit;
use hilrig_calibrate::stand::{Log, parse_log, read_log};
use hilrig_calibrate::{CalibrateError, Calibration, Options, Profile, UserValues, calibrate};

fn fixture(name: &str) -> Log {
    read_log(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("fixture")
}

fn run(logs: &[Log], period_us: Option<f64>) -> Calibration {
    let mut options = Options::default();
    options.duty.pwm_period_us = period_us;
    calibrate(logs, None, &UserValues::default(), &options).expect("calibrate")
}

/// The profile without the provenance lines that say where the period came from.
fn without_basis(p: &Profile) -> Profile {
    let mut p = p.clone();
    p.provenance.pwm_period_from = None;
    p.provenance.pwm_mapping = None;
    p
}

#[track_caller]
fn assert_covers(what: &str, e: &Estimate, truth: f64, max_rel: f64) {
    assert!(
        e.covers(truth) || ((e.value - truth) / truth).abs() < max_rel,
        "{what}: {:e}, 95 % [{:e}, {:e}], truth {truth:e}",
        e.value,
        e.ci95[0],
        e.ci95[1]
    );
}

/// No options and `pwm_period_us = 2500` give one profile; the fits recover the truth.
#[track_caller]
fn assert_servo_default(name: &str, pwm_tolerance: f64) -> Calibration {
    let log = fixture(name);
    let lo = log
        .samples
        .iter()
        .map(|s| s.esc)
        .fold(f64::INFINITY, f64::min);
    let hi = log.samples.iter().map(|s| s.esc).fold(0.0, f64::max);
    assert_eq!((lo, hi), (1000.0, 2000.0), "{name}: standard ESC pulses");
    let plain = run(std::slice::from_ref(&log), None);
    let given = run(&[log], Some(2500.0));
    assert_eq!(without_basis(&plain.profile), without_basis(&given.profile));
    let (a, b) = (&plain.profile, &given.profile);
    assert_eq!(a.kappa1_n_per_rpm2, b.kappa1_n_per_rpm2);
    assert_eq!(a.kappa2_nm_per_rpm2, b.kappa2_nm_per_rpm2);
    assert_eq!(a.provenance.pwm_period_us, Some(SERVO_PWM_PERIOD_US));
    assert_eq!(
        a.provenance.pwm_period_from.as_deref(),
        Some("servo-pwm-default")
    );
    assert_eq!(b.provenance.pwm_period_from.as_deref(), Some("given"));
    assert_eq!(plain.duty.basis, PeriodBasis::ServoPwmDefault);

    let t = SMALL_MOTOR;
    assert_covers("κ1", &plain.thrust.coefficient, t.kappa1, 2e-3);
    let torque = plain.torque.as_ref().expect("torque");
    assert_covers("κ2", &torque.coefficient, t.kappa2, 1e-2);
    assert_covers("slope", &plain.pwm.slope, t.pwm_slope, pwm_tolerance);
    assert_covers(
        "intercept",
        &plain.pwm.intercept,
        t.pwm_intercept,
        pwm_tolerance,
    );
    // The law as logged, in µs, is the rig's law at 400 Hz times 25.
    let ratio = plain.stand_pwm.slope.value / plain.pwm.slope.value;
    assert!((ratio - 25.0).abs() < 1e-9, "{ratio}");
    plain
}

#[test]
fn a_servo_pwm_step_log_needs_no_flags() {
    let cal = assert_servo_default("servo-pwm-steps.csv", 0.0);
    assert_eq!(cal.thrust.x.len(), 19);
    let words = cal.duty.describe();
    for part in [
        "Pw = 100 · pulse / 2500 µs = 0.04 · pulse %",
        "(1000–2000 µs) are servo PWM",
        "400 Hz",
        "--pwm-period-us",
        "--remap 1000,2000,5,25",
    ] {
        assert!(words.contains(part), "{part} in {words}");
    }
    let text = cal.profile.to_toml().unwrap();
    assert!(
        text.contains("are the duty in % of a 2500 µs PWM period (400 Hz)"),
        "{text}"
    );
    assert!(
        text.contains("pwm_period_from = \"servo-pwm-default\""),
        "{text}"
    );
    assert!(
        text.contains("pwm_mapping = \"Pw = 100 · pulse / 2500 µs"),
        "{text}"
    );
    let html = hilrig_calibrate::report::html(&cal);
    assert!(html.contains("duty: Pw = 100 · pulse / 2500 µs"));
    assert!(html.contains("Fitted as logged, pulse = "));
}

#[test]
fn a_servo_pwm_sweep_needs_no_flags() {
    let cal = assert_servo_default("servo-pwm-sweep.csv", 0.0);
    let tau = cal
        .profile
        .motor_time_constant_s
        .expect("τ from a continuous log");
    assert!((tau / SMALL_MOTOR.tau_s - 1.0).abs() < 0.1, "τ {tau}");
}

#[test]
fn a_servo_pwm_ramp_needs_no_flags() {
    // The signal changes every few rows: each row is an operating point, and the motor's lag
    // behind the ramp (τ × 40 µs/s) leaves the PWM law a little off the steady truth.
    let cal = assert_servo_default("servo-pwm-ramp.csv", 5e-3);
    assert!(cal.thrust.x.len() > 900, "{}", cal.thrust.x.len());
}

#[test]
fn logs_of_both_forms_together_need_no_flags() {
    let logs = [
        fixture("servo-pwm-steps.csv"),
        fixture("servo-pwm-sweep.csv"),
    ];
    let plain = run(&logs, None);
    let given = run(&logs, Some(2500.0));
    assert_eq!(without_basis(&plain.profile), without_basis(&given.profile));
}

/// A motor driven by Multishot (5–25 µs at the rig's 10 kHz), the paper's PWM law.
const MULTISHOT_MOTOR: Truth = Truth {
    pwm_slope: 1.008e-3,
    pwm_intercept: 5.004,
    period_us: 100.0,
    stop_below_us: 5.5,
    ..SMALL_MOTOR
};

#[test]
fn pulses_that_fit_the_rigs_period_are_taken_at_it() {
    let spec = Spec {
        truth: MULTISHOT_MOTOR,
        levels: (5..=25).map(f64::from).collect(),
        ..Spec::steps(41)
    };
    let log = parse_log(&make_log(&spec), "multishot.csv").unwrap();
    let cal = run(&[log], None);
    assert_eq!(cal.duty.basis, PeriodBasis::RigDefault);
    assert_eq!(cal.duty.pwm_period_us, RIG_PWM_PERIOD_US);
    assert_eq!(cal.profile.provenance.pwm_period_us, Some(100.0));
    // Duty % = pulse µs at 10 kHz.
    assert!(cal.logs[0].points.iter().all(|p| p.duty_pct == p.esc));
    assert_covers("slope", &cal.pwm.slope, MULTISHOT_MOTOR.pwm_slope, 0.0);
    assert_covers("intercept", &cal.pwm.intercept, 5.004, 0.0);
    assert!(
        cal.duty
            .describe()
            .contains("fit the rig's own 100 µs period")
    );
}

/// A motor on OneShot125 (125–250 µs), which the rig would drive at 2 kHz.
const ONESHOT_MOTOR: Truth = Truth {
    pwm_slope: 6.87e-4,
    pwm_intercept: 21.0,
    period_us: 500.0,
    stop_below_us: 128.0,
    ..SMALL_MOTOR
};

#[test]
fn pulses_that_say_no_period_are_refused_once_naming_the_option() {
    let spec = Spec {
        truth: ONESHOT_MOTOR,
        levels: (0..14).map(|k| 125.0 + 10.0 * f64::from(k)).collect(),
        ..Spec::steps(42)
    };
    let text = make_log(&spec);
    let log = parse_log(&text, "oneshot.csv").unwrap();
    let err = calibrate(
        std::slice::from_ref(&log),
        None,
        &UserValues::default(),
        &Options::default(),
    )
    .unwrap_err();
    assert!(
        matches!(err, CalibrateError::PwmPeriodNeeded { line: 2, .. }),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with(
            "oneshot.csv: line 2: ESC signal 125 µs (the logs' pulses span 125–255 µs)"
        ),
        "{msg}"
    );
    assert_eq!(msg.matches("--pwm-period-us").count(), 1, "{msg}");
    assert!(msg.contains("servo PWM (800–2200 µs"), "{msg}");
    // Given, it calibrates.
    let cal = run(&[log], Some(500.0));
    assert_covers("slope", &cal.pwm.slope, ONESHOT_MOTOR.pwm_slope, 0.0);
    assert_eq!(cal.duty.basis, PeriodBasis::Given);
}

#[test]
fn logs_of_the_rigs_pulses_and_servo_pulses_are_refused() {
    let multishot = Spec {
        truth: MULTISHOT_MOTOR,
        levels: (5..=25).map(f64::from).collect(),
        ..Spec::steps(43)
    };
    let a = parse_log(&make_log(&multishot), "multishot.csv").unwrap();
    let b = parse_log(&make_log(&Spec::steps(44)), "servo.csv").unwrap();
    let err = calibrate(&[a, b], None, &UserValues::default(), &Options::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("servo.csv: line 2: ESC signal 1000 µs (the logs' pulses span 5–2000 µs)"),
        "{msg}"
    );
}

#[test]
fn a_remap_without_a_period_maps_onto_the_rigs_period() {
    let mut options = Options::default();
    options.duty.remap = Some(hilrig_calibrate::duty::PulseRemap {
        stand_us: [1000.0, 2000.0],
        rig_us: [5.0, 25.0],
    });
    let cal = calibrate(
        &[fixture("servo-pwm-steps.csv")],
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap();
    assert_eq!(cal.duty.pwm_period_us, RIG_PWM_PERIOD_US);
    let (k, c) = cal.duty.line();
    assert!(
        (k - 0.02).abs() < 1e-12 && (c + 15.0).abs() < 1e-9,
        "{k}, {c}"
    );
    let words = cal.duty.describe();
    assert!(
        words.contains("the stand's 1000–2000 µs mapped onto the rig's 5–25 µs"),
        "{words}"
    );
    assert!(words.contains("Pw = 0.02 · pulse − 15 %"), "{words}");
}

#[test]
fn the_forms_are_what_their_names_say() {
    // The sweep is a continuous log, the steps and the ramp step logs (a row per signal).
    let forms: Vec<_> = [
        "servo-pwm-steps.csv",
        "servo-pwm-sweep.csv",
        "servo-pwm-ramp.csv",
    ]
    .iter()
    .map(|n| run(&[fixture(n)], None).logs[0].selection.form)
    .collect();
    use hilrig_calibrate::select::LogForm::{Continuous, Steps};
    assert_eq!(forms, [Steps, Continuous, Steps]);
}

/// `text` (a log with `ESC signal (µs)` second) with that column as a throttle in %: 1000 µs is
/// 0 %, 2000 µs 100 %, written as short as it goes (exact: the pulses are whole µs).
fn as_throttle(text: &str) -> String {
    text.split('\n')
        .enumerate()
        .map(|(i, line)| {
            if i == 0 {
                assert!(line.contains("ESC signal (µs)"), "{line}");
                return line.replace("ESC signal (µs)", "ESC signal (%)");
            }
            if line.trim().is_empty() {
                return line.to_owned();
            }
            let mut cells: Vec<String> = line.split(',').map(str::to_owned).collect();
            let pulse: i64 = cells[1].parse().expect("whole µs");
            let tenths = pulse - 1000;
            cells[1] = if tenths % 10 == 0 {
                (tenths / 10).to_string()
            } else {
                format!("{:.1}", tenths as f64 / 10.0)
            };
            cells.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn fixture_text(name: &str) -> String {
    std::fs::read_to_string(format!(
        "{}/tests/fixtures/{name}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .expect("fixture")
}

/// The profile's TOML as a table without what names the inputs and the unit they carry.
fn comparable(p: &Profile) -> toml::Table {
    let mut p = p.clone();
    p.provenance.inputs.clear();
    p.provenance.pwm_mapping = None;
    p.provenance.esc_unit = None;
    p.provenance.throttle_range_us = None;
    toml::from_str(&p.to_toml().expect("TOML")).expect("reads back")
}

/// `a` and `b` alike: equal, floats to 1e-10 relative (fits in % and µs differ in the last
/// bits of their arithmetic).
#[track_caller]
fn assert_alike(at: &str, a: &toml::Value, b: &toml::Value) {
    use toml::Value::{Array, Float, Table};
    match (a, b) {
        (Float(x), Float(y)) => assert!(
            x == y || (x - y).abs() <= 1e-10 * x.abs().max(y.abs()),
            "{at}: {x:e} vs {y:e}"
        ),
        (Table(x), Table(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, v) in x {
                assert_alike(&format!("{at}.{k}"), v, &y[k]);
            }
        }
        (Array(x), Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (k, (u, v)) in x.iter().zip(y).enumerate() {
                assert_alike(&format!("{at}[{k}]"), u, v);
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// The % fixture is the µs fixture's column converted, and both give one profile.
#[track_caller]
fn assert_throttle_log_matches(us_name: &str, pct_name: &str) -> (Calibration, Calibration) {
    let pct_text = fixture_text(pct_name);
    assert_eq!(pct_text, as_throttle(&fixture_text(us_name)), "{pct_name}");
    let us = run(&[fixture(us_name)], None);
    let pct_log = fixture(pct_name);
    assert_eq!(pct_log.esc_unit, EscUnit::Percent);
    assert_eq!(pct_log.esc_header, "ESC signal (%)");
    let pct = run(&[pct_log], None);
    assert_eq!(pct.duty.esc_unit, EscUnit::Percent);
    assert_eq!(pct.duty.basis, PeriodBasis::ServoPwmDefault);
    assert_eq!(pct.duty.pwm_period_us, SERVO_PWM_PERIOD_US);
    assert_eq!(pct.duty.logged, [0.0, 100.0]);
    assert_eq!(pct.duty.logged_us, us.duty.logged_us);
    // The same rows are kept: the fits that do not involve the signal are identical.
    assert_eq!(pct.thrust.coefficient, us.thrust.coefficient);
    let (t_pct, t_us) = (
        pct.torque.as_ref().expect("present"),
        us.torque.as_ref().expect("present"),
    );
    assert_eq!(t_pct.coefficient, t_us.coefficient);
    let four = |x: f64| format!("{x:.4e}");
    assert_eq!(
        four(pct.profile.kappa1_n_per_rpm2.expect("present")),
        four(us.profile.kappa1_n_per_rpm2.expect("present"))
    );
    assert_eq!(
        four(pct.profile.kappa2_nm_per_rpm2.expect("present")),
        four(us.profile.kappa2_nm_per_rpm2.expect("present"))
    );
    assert_eq!(
        pct.profile.motor_time_constant_s,
        us.profile.motor_time_constant_s
    );
    // Fitted in %: throttle = (pulse − 1000) / 10, so the law as logged is the µs law so
    // mapped; the rig's law is the same.
    let a = (
        us.stand_pwm.slope.value / 10.0,
        (us.stand_pwm.intercept.value - 1000.0) / 10.0,
    );
    let b = (pct.stand_pwm.slope.value, pct.stand_pwm.intercept.value);
    assert!(
        (a.0 / b.0 - 1.0).abs() < 1e-10 && (a.1 - b.1).abs() < 1e-9,
        "{a:?} vs {b:?}"
    );
    assert_alike(
        "profile",
        &comparable(&us.profile).into(),
        &comparable(&pct.profile).into(),
    );
    let prov = &pct.profile.provenance;
    assert_eq!(prov.esc_unit.as_deref(), Some("percent"));
    assert_eq!(prov.throttle_range_us, Some([1000.0, 2000.0]));
    assert_eq!(us.profile.provenance.esc_unit.as_deref(), Some("us"));
    assert_eq!(us.profile.provenance.throttle_range_us, None);
    eprintln!(
        "{pct_name}: κ1 {:.6e} (µs log {:.6e}), κ2 {:.6e} ({:.6e}), Pw slope {:.6e} ({:.6e}), \
         intercept {:.6} ({:.6})",
        pct.profile.kappa1_n_per_rpm2.expect("present"),
        us.profile.kappa1_n_per_rpm2.expect("present"),
        pct.profile.kappa2_nm_per_rpm2.expect("present"),
        us.profile.kappa2_nm_per_rpm2.expect("present"),
        pct.profile.pwm_slope_pct_per_rpm.expect("present"),
        us.profile.pwm_slope_pct_per_rpm.expect("present"),
        pct.profile.pwm_intercept_pct.expect("present"),
        us.profile.pwm_intercept_pct.expect("present"),
    );
    (us, pct)
}

#[test]
fn a_throttle_step_log_gives_the_profile_of_its_pulse_log() {
    let (_, pct) = assert_throttle_log_matches("servo-pwm-steps.csv", "throttle-pct-steps.csv");
    let words = pct.duty.describe();
    for part in [
        "throttle → pulse by the ESC's endpoints, 1000 µs at 0 % and 2000 µs at 100 % (the \
         default; --throttle-range-us LO,HI",
        "pulse = 1000 + 10 · throttle µs",
        "Pw = 100 · pulse / 2500 µs = 0.4 · throttle + 40 %, the throttle as logged",
        "the logged throttle (0–100 %, pulses 1000–2000 µs) are servo PWM",
        "--throttle-range-us 5,25",
    ] {
        assert!(words.contains(part), "{part} in {words}");
    }
    let html = hilrig_calibrate::report::html(&pct);
    assert!(html.contains("Fitted as logged, throttle = "), "report");
    assert!(html.contains("<th>ESC (%)</th>"), "report");
    let text = pct.profile.to_toml().unwrap();
    assert!(text.contains("esc_unit = \"percent\""), "{text}");
    assert!(
        text.contains("throttle_range_us = [1000.0, 2000.0]"),
        "{text}"
    );
}

#[test]
fn a_throttle_sweep_gives_the_profile_of_its_pulse_sweep() {
    let (_, pct) = assert_throttle_log_matches("servo-pwm-sweep.csv", "throttle-pct-sweep.csv");
    assert!(pct.profile.motor_time_constant_s.is_some());
}

#[test]
fn the_throttle_range_maps_the_throttle_and_is_refused_for_pulses() {
    // An ESC calibrated to 1100–1900 µs: 50 % is 1500 µs either way, the slope is 8 µs per %.
    let mut options = Options::default();
    options.duty.throttle_range_us = Some([1100.0, 1900.0]);
    let log = fixture("throttle-pct-steps.csv");
    let cal = calibrate(
        std::slice::from_ref(&log),
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap();
    assert_eq!(cal.duty.pulse_us(50.0), 1500.0);
    assert_eq!(cal.duty.logged_us, [1100.0, 1900.0]);
    let (k, c) = cal.duty.line();
    assert!(
        (k - 0.32).abs() < 1e-12 && (c - 44.0).abs() < 1e-9,
        "{k}, {c}"
    );
    assert!(
        cal.duty
            .describe()
            .contains("1100 µs at 0 % and 1900 µs at 100 % (as given)")
    );
    // Onto the board's Multishot: 0–100 % is 5–25 µs at its own 100 µs period.
    options.duty.throttle_range_us = Some([5.0, 25.0]);
    let cal = calibrate(&[log], None, &UserValues::default(), &options).unwrap();
    assert_eq!(cal.duty.basis, PeriodBasis::RigDefault);
    assert_eq!(cal.duty.pwm_period_us, RIG_PWM_PERIOD_US);
    // A pulse log has no throttle to map.
    options.duty.throttle_range_us = Some([1000.0, 2000.0]);
    let err = calibrate(
        &[fixture("servo-pwm-steps.csv")],
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("column `ESC signal (µs)` is the pulse in µs"),
        "{msg}"
    );
    assert!(msg.contains("--throttle-range-us"), "{msg}");
    // Nor is a backwards range taken.
    options.duty.throttle_range_us = Some([2000.0, 1000.0]);
    let err = calibrate(
        &[fixture("throttle-pct-steps.csv")],
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap_err();
    assert!(err.to_string().contains("throttle_range_us"), "{err}");
}

#[test]
fn logs_of_a_throttle_and_of_pulses_are_not_fitted_together() {
    let err = calibrate(
        &[
            fixture("servo-pwm-steps.csv"),
            fixture("throttle-pct-sweep.csv"),
        ],
        None,
        &UserValues::default(),
        &Options::default(),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("as `ESC signal (µs)`") && msg.contains("as `ESC signal (%)`"),
        "{msg}"
    );
}
