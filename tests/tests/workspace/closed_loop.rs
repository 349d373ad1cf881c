//! Closed loop in one process: plant-model + firmware-core behind the in-process byte link,
//! ideal sensors and actuators, truth estimator — the paper's experiments, judged by the
//! metrics every part of hilrig shares.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_core::config::TrialConfig;
use rig_core::engine::{NullSink, TrialControl, TrialReport, TrialStatus, run_trial};
use rig_core::link::InProcessLink;

fn fly(controller: &str, scenario: &str, rate_hz: f64) -> TrialReport {
    let spec = TrialConfig {
        board: Some("in-process".into()),
        controller: Some(controller.into()),
        scenario: Some(scenario.into()),
        sensors: Some(rig_core::config::Sensors::Ideal),
        actuators: Some(rig_core::config::Actuators::Ideal),
        estimator: Some(rig_core::config::Estimator::Truth),
        rate_hz: Some(rate_hz),
        ..TrialConfig::default()
    }
    .check()
    .expect("valid config");
    let mut link = InProcessLink::new(rig_core::link::in_process_info());
    run_trial(&spec, &mut link, &TrialControl::default(), &mut NullSink)
}

#[test]
fn clf_without_attenuation_holds_attitude_through_paper_exp2() {
    let r = fly("clf-no-attenuation", "paper-exp2", 1000.0);
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert!(!r.crashed);
    assert_eq!(r.frames_received, r.periods, "every period answered");
    // The 100 ms pulse of ~1.4e-2 N·m against a rate gain β = 0.26 N·m·s/rad and Γ = 30: the
    // quasi-static tilt is 2·d/(βΓ) ≈ 0.2°, so the vehicle barely moves — but it must move.
    assert!(
        r.peak_error_deg > 0.05 && r.peak_error_deg < 2.0,
        "peak {}",
        r.peak_error_deg
    );
    let settle = r.settle_time_s.expect("settles within 2°");
    assert!(settle < 2.0, "settle {settle}");
}

#[test]
fn pid_with_the_papers_gains_does_not_recover_within_2_s_in_paper_exp1() {
    let r = fly("pid", "paper-exp1", 1000.0);
    assert_ne!(r.status, TrialStatus::Aborted, "{r:?}");
    // As the paper reports: the soft SI gains leave the vehicle far off level 2 s after onset.
    match r.settle_time_s {
        None => {}
        Some(s) => assert!(s > 2.0, "PID settled in {s} s, the paper says it does not"),
    }
    assert!(r.peak_error_deg > 10.0, "peak {}", r.peak_error_deg);
}

#[test]
fn identical_seeds_give_identical_trials() {
    let a = fly("clf", "paper-exp1", 2000.0);
    let b = fly("clf", "paper-exp1", 2000.0);
    assert_eq!(a.peak_error_deg, b.peak_error_deg);
    assert_eq!(a.rms_error_deg, b.rms_error_deg);
    assert_eq!(a.effort, b.effort);
}

/// The board's own estimate is measured beside the truth, as the paper's flight log measured it.
#[test]
fn the_estimate_is_measured_beside_the_truth() {
    // Truth estimator: the board's estimate is the state it was sent, quantised to i16 on the
    // wire, so both measures agree to a small fraction of a degree.
    let r = fly("clf", "paper-exp1", 1000.0);
    let est = r.peak_error_est_deg.expect("answers carry an estimate");
    assert!(
        (est - r.peak_error_deg).abs() < 0.05,
        "truth {} vs estimate {est}",
        r.peak_error_deg
    );
    assert!(r.rms_error_est_deg.is_some());
    // Madgwick on realistic sensors: the estimate's tilt error (gyro bias) differs from the
    // truth's, and the report keeps both.
    let spec = TrialConfig {
        board: Some("in-process".into()),
        controller: Some("clf".into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let mut link = InProcessLink::new(rig_core::link::in_process_info());
    let r = run_trial(&spec, &mut link, &TrialControl::default(), &mut NullSink);
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    let est = r.peak_error_est_deg.unwrap();
    assert!(est.is_finite() && est > 0.0);
    assert!(
        (est - r.peak_error_deg).abs() > 1e-3,
        "the estimate is not the truth: {est} vs {}",
        r.peak_error_deg
    );
    eprintln!(
        "paper-exp2, clf, realistic sensors: peak {:.3}° true, {est:.3}° as the board saw it",
        r.peak_error_deg
    );
}
