//! The closed loop through the virtual board over a pseudo-terminal, bytes and all: the same
//! verdicts as in one process (tests/tests/closed_loop.rs), now with a second process, a pty and
//! the serial-port code in between.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_server::boards::BoardOptions;
use rig_server::config::TrialConfig;
use rig_server::engine::{TrialControl, TrialReport, TrialStatus};

fn fly(controller: &str, scenario: &str) -> TrialReport {
    let spec = TrialConfig {
        board: Some("virtual".into()),
        controller: Some(controller.into()),
        scenario: Some(scenario.into()),
        sensors: Some("ideal".into()),
        actuators: Some("ideal".into()),
        estimator: Some("truth".into()),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let opts = BoardOptions {
        virtual_board: vec![
            env!("CARGO_BIN_EXE_rig-server").into(),
            "board-virtual".into(),
        ],
        ..BoardOptions::default()
    };
    let dir = tempfile::tempdir().unwrap();
    rig_server::trial::run(
        &spec,
        "pty",
        dir.path(),
        &opts,
        &TrialControl::default(),
        None,
    )
    .unwrap()
    .report
}

#[test]
fn clf_without_attenuation_holds_attitude_through_paper_exp2_over_a_pty() {
    let r = fly("clf-no-attenuation", "paper-exp2");
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert_eq!(r.frames_received, r.periods);
    assert_eq!(r.rx_bad_frames, 0, "a raw pty passes every byte untouched");
    assert!(
        r.peak_error_deg > 0.05 && r.peak_error_deg < 2.0,
        "{}",
        r.peak_error_deg
    );
    assert!(r.settle_time_s.is_some_and(|s| s < 2.0), "{r:?}");
}

#[test]
fn pid_does_not_recover_within_2_s_in_paper_exp1_over_a_pty() {
    let r = fly("pid", "paper-exp1");
    assert_ne!(r.status, TrialStatus::Aborted, "{r:?}");
    assert!(r.settle_time_s.is_none_or(|s| s > 2.0), "{r:?}");
    assert!(r.peak_error_deg > 10.0, "{}", r.peak_error_deg);
}
