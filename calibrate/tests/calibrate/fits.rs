//! The fits recover known parameters from synthetic logs within their stated 95 % intervals,
//! and the intervals are tight enough to be useful.

use crate::common::{Form, SMALL_MOTOR, Spec, make_log};
use hilrig_calibrate::fit::Estimate;
use hilrig_calibrate::select::{LogForm, Rejection};
use hilrig_calibrate::stand::{ThrustUnit, parse_log};
use hilrig_calibrate::{CalibrateError, Calibration, Options, UserValues, calibrate};

fn options_400hz() -> Options {
    let mut o = Options::default();
    o.duty.pwm_period_us = Some(SMALL_MOTOR.period_us);
    o
}

fn run(spec: &Spec, options: &Options) -> Calibration {
    let text = make_log(spec);
    let log = parse_log(&text, "synthetic.csv").expect("parse");
    calibrate(&[log], None, &UserValues::default(), options).expect("calibrate")
}

#[track_caller]
fn assert_recovers(name: &str, e: &Estimate, truth: f64, max_rel_half_width: f64) {
    assert!(
        e.covers(truth),
        "{name}: truth {truth:e} outside the 95 % interval [{:e}, {:e}] (estimate {:e})",
        e.ci95[0],
        e.ci95[1],
        e.value
    );
    let w = e.relative_half_width();
    assert!(
        w > 0.0 && w < max_rel_half_width,
        "{name}: half-width {:.3} % of the value, expected below {:.3} %",
        100.0 * w,
        100.0 * max_rel_half_width
    );
}

#[track_caller]
fn assert_all_fits(cal: &Calibration) {
    let t = SMALL_MOTOR;
    assert_recovers("κ1", &cal.thrust.coefficient, t.kappa1, 0.01);
    let torque = cal.torque.as_ref().expect("torque fit");
    assert_recovers("κ2", &torque.coefficient, t.kappa2, 0.03);
    assert_recovers("PWM slope", &cal.pwm.slope, t.pwm_slope, 0.01);
    assert_recovers("PWM intercept", &cal.pwm.intercept, t.pwm_intercept, 0.03);
    assert!(cal.thrust.r_squared > 0.999, "R² {}", cal.thrust.r_squared);
}

#[test]
fn step_log_in_gf_with_bom_recovers_the_truth() {
    let spec = Spec {
        bom: true,
        ..Spec::steps(1)
    };
    let text = make_log(&spec);
    assert!(text.starts_with('\u{feff}'));
    assert!(
        text.lines().all(|l| l.ends_with(',')),
        "every line ends with a comma"
    );
    let cal = run(&spec, &options_400hz());
    assert_eq!(cal.logs[0].selection.form, LogForm::Steps);
    // 20 rows, the 1000 µs row stopped: 19 points.
    assert_eq!(cal.thrust.x.len(), 19);
    let rejected: Vec<_> = cal.logs[0].selection.rejected().collect();
    assert_eq!(rejected.len(), 1);
    assert_eq!(rejected[0].rejection, Some(Rejection::NoSpeed));
    assert_eq!(rejected[0].line, 2);
    assert_all_fits(&cal);
    // The logged torque is negative (reaction); κ2 comes out positive.
    assert_eq!(cal.logs[0].torque_sign, Some(-1.0));
    // The usable range is the slowest and fastest spinning steps.
    let (lo, hi) = (SMALL_MOTOR.rpm(1100.0), SMALL_MOTOR.rpm(2000.0));
    assert!(
        (cal.range.rpm_min / lo - 1.0).abs() < 0.01,
        "{:?}",
        cal.range
    );
    assert!(
        (cal.range.rpm_max / hi - 1.0).abs() < 0.01,
        "{:?}",
        cal.range
    );
    assert!((16_000.0..17_500.0).contains(&lo) && (42_000.0..44_000.0).contains(&hi));
    // Thrust at the top is within the small motor's 19–146 gf.
    let top_gf = SMALL_MOTOR.kappa1 * hi * hi / 9.806_65e-3;
    assert!((140.0..150.0).contains(&top_gf), "{top_gf}");
    // Step logs give no time constant, and say so.
    assert!(cal.time_constant.is_none());
    assert!(cal.profile.motor_time_constant_s.is_none());
    assert!(
        cal.notes.iter().any(|n| n.contains("continuous log")),
        "{:?}",
        cal.notes
    );
}

#[test]
fn thrust_in_kgf_and_newtons_is_converted() {
    for (unit, expect) in [
        ("kgf", ThrustUnit::Kgf),
        ("N", ThrustUnit::N),
        ("gf", ThrustUnit::Gf),
    ] {
        let spec = Spec {
            thrust_unit: unit,
            exponent_torque: unit == "N",
            ..Spec::steps(7)
        };
        let text = make_log(&spec);
        if unit == "N" {
            assert!(text.contains("e-3,"), "torque cells in exponent form");
        }
        let log = parse_log(&text, "u.csv").expect("parse");
        assert_eq!(log.thrust_unit, expect);
        let cal = calibrate(&[log], None, &UserValues::default(), &options_400hz()).unwrap();
        assert_all_fits(&cal);
    }
}

#[test]
fn several_rows_per_step_pass_through_as_points() {
    let spec = Spec {
        form: Form::Steps {
            rows: 3,
            gap_s: 1.0,
        },
        ..Spec::steps(3)
    };
    let cal = run(&spec, &options_400hz());
    assert_eq!(cal.logs[0].selection.form, LogForm::Steps);
    assert_eq!(cal.thrust.x.len(), 3 * 19);
    assert_eq!(cal.logs[0].selection.rejected().count(), 3);
    assert_all_fits(&cal);
}

#[test]
fn optical_zero_falls_back_to_electrical_over_pole_pairs() {
    let spec = Spec {
        optical: false,
        poles: 14,
        ..Spec::steps(13)
    };
    let text = make_log(&spec);
    assert!(
        text.lines().nth(5).unwrap().contains(",0.0,"),
        "optical reads 0"
    );
    let mut options = options_400hz();
    options.poles = Some(14);
    let cal = run(&spec, &options);
    assert_all_fits(&cal);
    assert_eq!(cal.logs[0].speed_sources, [0, 19, 1]);
    assert_eq!(cal.profile.provenance.poles, Some(14));

    // Without the pole count the electrical speed is 7× the rotor's: κ1 off by 49×, and the
    // calibration says why it might be.
    let cal = run(&spec, &options_400hz());
    let ratio = SMALL_MOTOR.kappa1 / cal.thrust.coefficient.value;
    assert!((ratio / 49.0 - 1.0).abs() < 0.02, "{ratio}");
    assert!(
        cal.notes.iter().any(|n| n.contains("poles")),
        "{:?}",
        cal.notes
    );
}

#[test]
fn optical_speed_is_preferred_where_non_zero() {
    // With both columns filled, the electrical one holds 7× the speed; the fits must use the
    // optical one even without `poles`.
    let cal = run(&Spec::steps(12), &options_400hz());
    assert_eq!(cal.logs[0].speed_sources, [19, 0, 1]);
    assert_all_fits(&cal);
}

#[test]
fn continuous_log_recovers_the_fits_and_the_time_constant() {
    let spec = Spec {
        bom: true,
        thrust_unit: "kgf",
        ..Spec::continuous(5)
    };
    let cal = run(&spec, &options_400hz());
    let log = &cal.logs[0];
    assert_eq!(log.selection.form, LogForm::Continuous);
    assert!(
        log.selection.rows.len() > 1000,
        "{}",
        log.selection.rows.len()
    );
    // 18 plateaus, the first and last stopped: 16 operating points, one per spinning plateau.
    assert_eq!(log.selection.plateaus.len(), 18);
    assert_eq!(log.points.len(), 16);
    // Rows right after each change are rejected as transient, with the time since the change.
    let transient = log
        .selection
        .rejected()
        .filter(|r| matches!(r.rejection, Some(Rejection::Transient { since_change_s, .. }) if since_change_s < 0.5))
        .count();
    assert!(transient >= 16 * 20, "{transient} transient rows");
    // No kept row is within settle_s of a change.
    for r in log.selection.kept() {
        let p = log.selection.plateaus[r.plateau];
        let start = log.selection.rows[p.first].time_s;
        assert!(r.time_s - start >= 0.5 || p.first == 0);
    }
    assert_all_fits(&cal);

    let tau = cal.time_constant.as_ref().expect("time constant");
    assert!(
        (0.010..=0.0125).contains(&tau.resolution_limit_s),
        "{}",
        tau.resolution_limit_s
    );
    assert!(tau.note.contains("resolve"), "{}", tau.note);
    let truth = SMALL_MOTOR.tau_s;
    for (name, summary) in [("rise", tau.rise), ("fall", tau.fall), ("all", tau.all)] {
        let s = summary.unwrap_or_else(|| panic!("{name}: no resolved step"));
        let ci = s.ci95_s.expect("interval");
        assert!(
            ci[0] <= truth && truth <= ci[1],
            "{name}: τ = {truth} outside [{}, {}] (mean {}, sd {}, n {})",
            ci[0],
            ci[1],
            s.mean_s,
            s.std_s,
            s.steps
        );
        assert!(
            (ci[1] - ci[0]) / 2.0 < 0.15 * truth,
            "{name}: interval {ci:?} too wide"
        );
    }
    // Rises: 10 spinning-to-spinning steps up; falls: 5 (the stops are not first-order).
    assert_eq!(tau.rise.map(|s| s.steps), Some(10));
    assert_eq!(tau.fall.map(|s| s.steps), Some(5));
    let p = cal.profile.motor_time_constant_s.expect("τ in the profile");
    assert!((p / truth - 1.0).abs() < 0.1, "{p}");
}

#[test]
fn a_motor_faster_than_the_log_resolves_is_reported_as_below_the_limit() {
    let spec = Spec {
        truth: crate::common::Truth {
            tau_s: 0.002,
            ..SMALL_MOTOR
        },
        ..Spec::continuous(9)
    };
    let cal = run(&spec, &options_400hz());
    let tau = cal.time_constant.as_ref().unwrap();
    assert!(!tau.steps.is_empty());
    assert!(tau.all.is_none(), "{:?}", tau.all);
    assert!(tau.steps.iter().all(|s| !s.resolved));
    assert!(cal.profile.motor_time_constant_s.is_none());
    assert!(tau.note.contains("No step was resolved"), "{}", tau.note);
    // The other fits are unaffected.
    assert_all_fits(&cal);
}

#[test]
fn intervals_cover_the_truth_about_95_percent_of_the_time() {
    const RUNS: u64 = 200;
    let mut covered = [0u32; 4];
    for seed in 0..RUNS {
        let cal = run(&Spec::steps(1000 + seed), &options_400hz());
        let t = SMALL_MOTOR;
        let checks = [
            cal.thrust.coefficient.covers(t.kappa1),
            cal.torque.as_ref().unwrap().coefficient.covers(t.kappa2),
            cal.pwm.slope.covers(t.pwm_slope),
            cal.pwm.intercept.covers(t.pwm_intercept),
        ];
        for (c, ok) in covered.iter_mut().zip(checks) {
            *c += u32::from(ok);
        }
    }
    for (name, c) in ["κ1", "κ2", "slope", "intercept"].iter().zip(covered) {
        let rate = f64::from(c) / RUNS as f64;
        // Binomial sd at 95 % over 200 runs is 1.5 %; ±3 sd.
        assert!((0.90..=0.995).contains(&rate), "{name}: coverage {rate}");
    }
}

#[test]
fn the_rig_default_period_refuses_standard_esc_pulses() {
    // Given explicitly: without a period the servo pulses are taken at 400 Hz (no_flags.rs).
    let text = make_log(&Spec::steps(2));
    let log = parse_log(&text, "std-pwm.csv").unwrap();
    let mut options = Options::default();
    options.duty.pwm_period_us = Some(hilrig_calibrate::duty::RIG_PWM_PERIOD_US);
    let err = calibrate(&[log], None, &UserValues::default(), &options).unwrap_err();
    assert!(
        matches!(err, CalibrateError::DutyOutOfRange { line: 3, .. }),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with("std-pwm.csv: line 3: ESC signal 1100 µs"),
        "{msg}"
    );
    assert!(msg.contains("100 µs PWM period"), "{msg}");
    assert!(msg.contains("2500 µs for 400 Hz"), "{msg}");
}

#[test]
fn a_pulse_remap_gives_the_rigs_multishot_duty() {
    use hilrig_calibrate::duty::PulseRemap;
    let mut options = Options::default(); // 100 µs, the rig's 10 kHz
    options.duty.remap = Some(PulseRemap {
        stand_us: [1000.0, 2000.0],
        rig_us: [5.0, 25.0],
    });
    let cal = run(&Spec::steps(4), &options);
    // Duty at 400 Hz is d = esc/25; remapped it is 5 + (esc − 1000)/50 = d/2 − 15.
    let t = SMALL_MOTOR;
    assert_recovers("slope", &cal.pwm.slope, t.pwm_slope / 2.0, 0.01);
    assert_recovers(
        "intercept",
        &cal.pwm.intercept,
        t.pwm_intercept / 2.0 - 15.0,
        0.05,
    );
    assert!(cal.pwm.y.iter().all(|d| (5.0..=25.0).contains(d)));
    assert_eq!(cal.profile.provenance.remap_rig_us, Some([5.0, 25.0]));
}

#[test]
fn logs_are_combined() {
    let a = parse_log(&make_log(&Spec::steps(21)), "a.csv").unwrap();
    let b = parse_log(&make_log(&Spec::continuous(22)), "b.csv").unwrap();
    let cal = calibrate(&[a, b], None, &UserValues::default(), &options_400hz()).unwrap();
    assert_eq!(cal.thrust.x.len(), 19 + 16);
    assert_eq!(cal.profile.provenance.inputs.len(), 2);
    assert!(cal.time_constant.is_some());
    assert_all_fits(&cal);
}
