//! A log as the stand writes it calibrates without duty options: standard 1000–2000 µs pulses
//! are servo PWM, taken at 400 Hz — the profile `pwm_period_us = 2500` gives — and the mapping
//! is written out; pulses that fit the rig's own period are taken at it; pulses that say
//! neither are refused once, naming the option to give.

mod common;

use common::{SMALL_MOTOR, Spec, Truth, make_log};
use hilrig_calibrate::duty::{PeriodBasis, RIG_PWM_PERIOD_US, SERVO_PWM_PERIOD_US};
use hilrig_calibrate::fit::Estimate;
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
        .map(|s| s.esc_us)
        .fold(f64::INFINITY, f64::min);
    let hi = log.samples.iter().map(|s| s.esc_us).fold(0.0, f64::max);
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
    assert!(cal.logs[0].points.iter().all(|p| p.duty_pct == p.esc_us));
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
