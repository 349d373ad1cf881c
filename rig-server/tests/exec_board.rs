//! `--board exec:PROGRAM ARGS`: any program that speaks the protocol on its standard input and
//! output is a board. The virtual board named as such a program flies the trajectory the
//! in-process board flies; a program that dies, hangs or never was is an abort that says so and
//! quotes what the program said; its standard error lands in the trial's archive; and nothing
//! it started outlives the trial.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::time::{Duration, Instant};

use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialStatus};
use rig_host::boards::BoardOptions;
use rig_host::trial::TrialOutcome;

fn fly(board: &str, scenario: &str, dir: &std::path::Path) -> TrialOutcome {
    let spec = TrialConfig {
        board: Some(board.into()),
        controller: Some("clf".into()),
        scenario: Some(scenario.into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        duration_s: Some(1.5),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let opts = BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"));
    rig_host::trial::run(
        &spec,
        &rig_host::trial::new_trial_id(),
        dir,
        &opts,
        &TrialControl::default(),
        None,
    )
    .unwrap()
}

fn quoted(program: &str) -> String {
    shlex::try_quote(program).unwrap().into_owned()
}

#[test]
fn the_virtual_board_as_a_board_program_flies_the_in_process_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let exe = quoted(env!("CARGO_BIN_EXE_rig-server"));
    let exec = fly(
        &format!("exec:{exe} board-virtual"),
        "paper-exp2",
        dir.path(),
    );
    let inproc = fly("in-process", "paper-exp2", dir.path());
    assert_eq!(
        exec.report.status,
        TrialStatus::Completed,
        "{:?}",
        exec.report
    );
    assert_eq!(exec.report.periods, 1500);
    assert_eq!(exec.report.frames_received, exec.report.periods);
    assert_eq!(
        exec.report.rx_bad_frames, 0,
        "a raw pty passes every byte untouched"
    );
    // Lockstep on the same seed: the same numbers to the last bit, a second process and a pty
    // in between or not.
    assert_eq!(exec.report.peak_error_deg, inproc.report.peak_error_deg);
    assert_eq!(exec.report.rms_error_deg, inproc.report.rms_error_deg);
    assert!(exec.board.starts_with("exec:"), "{}", exec.board);
    // The program's standard error is in the archive: the virtual board says how its link
    // closed when the trial ends.
    let archive = hilrig_archive::read_trial(&exec.mcap).unwrap();
    let said: Vec<&str> = archive
        .events
        .iter()
        .filter(|e| e.kind == "board_stderr")
        .map(|e| e.detail.as_str())
        .collect();
    assert!(
        said.iter().any(|l| l.contains("link closed")),
        "board_stderr events: {said:?}"
    );
}

#[test]
fn a_board_program_that_exits_early_is_an_abort_that_quotes_its_last_words() {
    let dir = tempfile::tempdir().unwrap();
    let out = fly(
        "exec:sh -c 'echo probing the IMU >&2; echo no IMU on SPI1 >&2; exit 3'",
        "paper-exp2",
        dir.path(),
    );
    let r = &out.report;
    assert_eq!(r.status, TrialStatus::Aborted, "{r:?}");
    let reason = r.abort_reason.as_deref().unwrap();
    assert!(reason.contains("exit status: 3"), "{reason}");
    assert!(
        reason.contains("«probing the IMU» «no IMU on SPI1»"),
        "{reason}"
    );
    let archive = hilrig_archive::read_trial(&out.mcap).unwrap();
    assert!(
        archive
            .events
            .iter()
            .any(|e| e.kind == "board_stderr" && e.detail == "no IMU on SPI1"),
        "{:?}",
        archive.events
    );
}

#[test]
fn a_missing_program_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let r = fly(
        "exec:/nonexistent/fc-board --fast",
        "paper-exp2",
        dir.path(),
    )
    .report;
    assert_eq!(r.status, TrialStatus::Aborted);
    let reason = r.abort_reason.unwrap();
    assert!(
        reason.contains("/nonexistent/fc-board not found"),
        "{reason}"
    );
}

/// A program that never answers is ended with its trial, and so is everything it started: the
/// program below starts a `sleep` in the background whose pid it writes to a file.
#[test]
fn a_silent_program_and_its_children_are_ended_with_the_trial() {
    let dir = tempfile::tempdir().unwrap();
    let pids = dir.path().join("pids");
    let script = format!(
        "sleep 300 & echo $! > {}; echo $$ >> {}; exec sleep 300",
        quoted(&pids.display().to_string()),
        quoted(&pids.display().to_string())
    );
    let t = Instant::now();
    let r = fly(
        &format!("exec:sh -c {}", quoted(&script)),
        "paper-exp2",
        dir.path(),
    )
    .report;
    assert_eq!(r.status, TrialStatus::Aborted, "{r:?}");
    assert!(
        r.abort_reason.as_deref().unwrap().contains("no Hello"),
        "{r:?}"
    );
    assert!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    let text = std::fs::read_to_string(&pids).unwrap();
    for pid in text.split_whitespace() {
        let alive = |pid: &str| {
            std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .is_ok_and(|s| s.split_whitespace().nth(2).is_none_or(|st| st != "Z"))
        };
        let deadline = Instant::now() + Duration::from_secs(2);
        while alive(pid) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(!alive(pid), "process {pid} outlived its trial");
    }
}
