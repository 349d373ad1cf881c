//! The template's controller flies on the rig as `--board exec:` with `--controller board`,
//! through the rig's own trial code: it holds the paper's Experiment 2, the board offers the
//! paper's three controllers beside it, and asking a board without a law of its own for
//! `board` is refused before arming.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_core::abort::AbortCode;
use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialReport, TrialStatus};
use rig_host::boards::BoardOptions;

fn fly(board: &str, controller: &str) -> TrialReport {
    fly_with(board, controller, &[])
}

fn fly_with(board: &str, controller: &str, params: &[(&str, f64)]) -> TrialReport {
    let spec = TrialConfig {
        board: Some(board.into()),
        controller: Some(controller.into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        params: params.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    rig_host::trial::run(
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

#[test]
fn the_rig_sets_the_gains_the_template_announces_by_name() {
    let r = fly(&template_board(), "board");
    assert_eq!(r.protocol_version, Some(2));
    let c = r.board_controller.as_ref().unwrap();
    assert_eq!(c.name, "quat-pd");
    let names: Vec<(&str, &str, f32)> = c
        .params
        .iter()
        .map(|p| (p.name.as_str(), p.unit.as_str(), p.value))
        .collect();
    assert_eq!(names, [("omega_n", "rad/s", 12.0), ("zeta", "", 0.8)]);

    // A softer law, set by name, flies measurably worse: the value reached the law.
    let soft = fly_with(&template_board(), "board", &[("omega_n", 4.0)]);
    assert_eq!(soft.status, TrialStatus::Completed, "{soft:?}");
    let c = soft.board_controller.as_ref().unwrap();
    assert_eq!(c.params[0].value, 4.0);
    assert_eq!(c.params[1].value, 0.8, "the unnamed one gets its default");
    assert!(
        soft.peak_error_deg > 1.5 * r.peak_error_deg,
        "ω_n 4: {}°, ω_n 12: {}°",
        soft.peak_error_deg,
        r.peak_error_deg
    );

    // A name the board does not have, and a value outside its range, are refused before arming,
    // naming the parameter and what the board allows.
    let typo = fly_with(&template_board(), "board", &[("omgea_n", 4.0)]);
    assert_eq!(typo.abort_code, Some(AbortCode::Configure), "{typo:?}");
    let why = typo.abort_reason.unwrap();
    assert!(
        why.contains("params.omgea_n") && why.contains("omega_n (rad/s, 0.5–100, default 12)"),
        "{why}"
    );
    assert_eq!(typo.periods, 0);
    let wild = fly_with(&template_board(), "board", &[("zeta", 50.0)]);
    let why = wild.abort_reason.unwrap();
    assert!(why.contains("params.zeta") && why.contains("0–5"), "{why}");
}

/// The template's STM32 image (`stm32/`, built by `cargo xtask firmware`).
fn template_image() -> std::path::PathBuf {
    let elf = std::env::var_os("HILRIG_TEMPLATE_STM32_ELF")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../../target/stm32/template/thumbv7em-none-eabihf/release/template-stm32")
        });
    assert!(
        elf.is_file(),
        "{} is missing: build it with `cargo xtask firmware` (or name it in \
         HILRIG_TEMPLATE_STM32_ELF)",
        elf.display()
    );
    elf
}

#[test]
fn the_same_law_in_the_stm32_image_flies_the_same_trajectory_under_qemu() {
    let board = format!("qemu:{}", template_image().display());
    let params = [("omega_n", 10.0)];
    let m4 = fly_with(&board, "board", &params);
    assert_eq!(m4.status, TrialStatus::Completed, "{m4:?}");
    assert_eq!(m4.hello.unwrap().board.name(), "qemu");
    assert_eq!(m4.protocol_version, Some(2));
    assert_eq!(m4.board_controller.as_ref().unwrap().params[0].value, 10.0);
    let host = fly_with(&template_board(), "board", &params);
    assert_eq!(host.status, TrialStatus::Completed, "{host:?}");
    // The same f32 code on the Cortex-M4F and on the host, the same frames in: the same flight.
    assert_eq!(m4.periods, host.periods);
    assert_eq!(m4.peak_error_deg, host.peak_error_deg, "{m4:?}\n{host:?}");
    assert_eq!(m4.rms_error_deg, host.rms_error_deg);
}
