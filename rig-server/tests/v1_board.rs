//! A frozen protocol version 1 board, `tests/v1-board/board.py`, written in Python from
//! `protocol/README.md` alone, flies real trials through the `rig-server trial` CLI: the README
//! is a sufficient specification of a board, and a board that knows none of the frames added
//! after version 1 still flies against today's host.
//!
//! The board offers only its own law (`--controller board`), a quaternion PD towards level; one
//! trial flies it on the host's `State` frames (`--estimator truth`), one on its own attitude
//! estimate from `Imu` frames with realistic sensors. Both take well under a second of wall
//! time each (3 s of simulated time at 1 kHz).

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn board_py() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/v1-board/board.py")
}

/// `python3` must be there: without it this test cannot prove anything, so it fails (it does
/// not skip) and says why.
fn require_python3() {
    let out = Command::new("python3").arg("--version").output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "python3 is missing or broken (`python3 --version` exited with {}): the protocol \
             version 1 board (tests/v1-board/board.py) needs it; install Python 3",
            o.status
        ),
        Err(e) => panic!(
            "python3 is missing ({e}): the protocol version 1 board (tests/v1-board/board.py) \
             needs it; install Python 3"
        ),
    }
}

/// One trial of the board with `args` added to the command line; the CLI's JSON result and the
/// `board_stderr` lines of the trial's archive.
fn fly(args: &[&str]) -> (Value, Vec<String>) {
    require_python3();
    let dir = tempfile::tempdir().unwrap();
    let py = board_py();
    let board = format!(
        "exec:python3 {}",
        shlex::try_quote(py.to_str().unwrap()).unwrap()
    );
    let out = Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args(["trial", "--board", &board, "--controller", "board"])
        .args(["--duration-s", "3", "--seed", "1", "--json", "--out"])
        .arg(dir.path())
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stdout.lines().last().unwrap_or_default();
    let report: Value = serde_json::from_str(last).unwrap_or_else(|e| {
        panic!(
            "no JSON result ({e}); exit {}\n{stdout}\n{stderr}",
            out.status
        )
    });
    let mcap = report["mcap"].as_str().expect("mcap path in the result");
    let archive = hilrig_archive::read_trial(Path::new(mcap)).unwrap();
    let said = archive
        .events
        .iter()
        .filter(|e| e.kind == "board_stderr")
        .map(|e| e.detail.clone())
        .collect();
    (report, said)
}

/// What every trial of the board must show, whatever its estimator.
fn check_flight(r: &Value, said: &[String], peak_bound_deg: f64) {
    assert_eq!(r["status"], "completed", "{r:#}\nboard said: {said:#?}");
    assert!(r["abort_reason"].is_null(), "{r:#}");
    assert_eq!(r["crashed"], false, "{r:#}");
    assert_eq!(r["controller"], "board", "{r:#}");
    // The board's Hello: protocol version 1, offering its own law (bit 3) only.
    assert_eq!(r["hello"]["protocol_version"], 1, "{r:#}");
    assert_eq!(r["hello"]["controllers"], 8, "{r:#}");
    // The rig spoke the board's version, and says so.
    assert_eq!(r["protocol_version"], 1, "{r:#}");
    // Every period of the 3 s flown (1 kHz by default) and answered: one Actuators per frame.
    let periods = (3.0 * r["rate_hz"].as_f64().unwrap()).round();
    assert_eq!(r["periods"].as_f64(), Some(periods), "{r:#}");
    assert_eq!(r["frames_sent"], r["periods"], "{r:#}");
    assert_eq!(r["frames_received"], r["periods"], "{r:#}");
    assert_eq!(
        r["rx_bad_frames"], 0,
        "the board's frames all decode: {r:#}"
    );
    let peak = r["peak_error_deg"].as_f64().unwrap();
    assert!(
        peak.is_finite() && peak < peak_bound_deg,
        "peak attitude error {peak}° ≥ {peak_bound_deg}°: {r:#}"
    );
    // It logs on stderr (never stdout) and exits when the rig closes the link.
    assert!(
        said.iter().any(|l| l.contains("link closed")),
        "board_stderr events: {said:#?}"
    );
}

#[test]
fn the_v1_board_flies_the_default_scenario_on_the_true_state() {
    let (r, said) = fly(&["--estimator", "truth"]);
    // Measured: peak 1.36°, RMS 0.35° (paper-exp1, seeds 1–5 alike); 3° leaves margin.
    check_flight(&r, &said, 3.0);
}

#[test]
fn the_v1_board_flies_the_default_scenario_on_its_own_estimate_from_imu_frames() {
    let (r, said) = fly(&["--estimator", "madgwick", "--sensors", "realistic"]);
    // Measured: peak 1.65–1.80°, RMS 0.9–1.14° over seeds 1–5 (gyro bias and noise; the
    // board's complementary filter is not the rig's Madgwick); 4° leaves margin.
    check_flight(&r, &said, 4.0);
}

#[test]
fn parameters_for_a_v1_board_are_refused_before_anything_it_cannot_decode_is_sent() {
    let (r, said) = fly(&["--estimator", "truth", "--param", "omega_n=15"]);
    assert_eq!(r["status"], "aborted", "{r:#}");
    assert_eq!(r["abort_code"], "configure", "{r:#}");
    let why = r["abort_reason"].as_str().unwrap();
    assert!(
        why.contains("protocol version 1") && why.contains("params need version 2"),
        "{why}"
    );
    assert_eq!(r["periods"], 0, "{r:#}");
    // It was never sent a frame it could not decode: its counters, logged at the end, say so.
    assert!(
        said.iter()
            .any(|l| l.contains("link closed") && l.contains("malformed 0, frames_ok")),
        "board_stderr events: {said:#?}"
    );
    assert!(
        !said.iter().any(|l| l.contains("malformed frame")),
        "board_stderr events: {said:#?}"
    );
}
