//! The template's controller flies on the rig as `--board exec:` with `--controller board`,
//! through the rig's own trial code: it holds the paper's Experiment 2, the board offers the
//! paper's three controllers beside it, and asking a board without a law of its own for
//! `board` is refused before arming.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_server::abort::AbortCode;
use rig_server::boards::BoardOptions;
use rig_server::config::TrialConfig;
use rig_server::engine::{TrialControl, TrialReport, TrialStatus};

fn fly(board: &str, controller: &str) -> TrialReport {
    let spec = TrialConfig {
        board: Some(board.into()),
        controller: Some(controller.into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some("realistic".into()),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    rig_server::trial::run(
        &spec,
        "template",
        dir.path(),
        &BoardOptions::default(),
        &TrialControl::default(),
        None,
    )
    .unwrap()
    .report
}

fn template_board() -> String {
    format!("exec:{}", env!("CARGO_BIN_EXE_template-board"))
}

#[test]
fn the_templates_controller_holds_experiment_2_as_the_boards_own_law() {
    let r = fly(&template_board(), "board");
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert_eq!(r.controller, "board");
    assert_eq!(r.frames_received, r.periods);
    let hello = r.hello.unwrap();
    assert_eq!(hello.controllers, 0b1111, "the paper's three and its own");
    assert!(!r.crashed);
    assert!(
        r.peak_error_deg > 0.2 && r.peak_error_deg < 8.0,
        "peak {}°",
        r.peak_error_deg
    );
    assert!(r.settle_time_s.is_some_and(|s| s < 1.0), "{r:?}");
    // The same program flies the paper's CLF too (the fourth slot takes nothing away).
    let clf = fly(&template_board(), "clf");
    assert_eq!(clf.status, TrialStatus::Completed, "{clf:?}");
    assert!(clf.peak_error_deg < r.peak_error_deg, "{clf:?}");
}

#[test]
fn a_board_without_a_law_of_its_own_is_not_asked_for_one() {
    let r = fly("in-process", "board");
    assert_eq!(r.status, TrialStatus::Aborted);
    assert_eq!(r.abort_code, Some(AbortCode::ControllerNotOffered), "{r:?}");
    assert!(
        r.abort_reason.as_deref().unwrap().contains("board"),
        "{r:?}"
    );
}
