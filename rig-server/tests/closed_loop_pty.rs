//! The closed loop through the virtual board over a pseudo-terminal, bytes and all: the same
//! verdicts as in one process (tests/tests/workspace/closed_loop.rs), now with a second process, a pty and
//! the serial-port code in between.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

#[path = "skip/mod.rs"]
mod skip;

use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialReport, TrialStatus};
use rig_host::boards::BoardOptions;

/// The tests that move the kernel's work-queue mask take turns.
static MASK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn mask_turn() -> std::sync::MutexGuard<'static, ()> {
    MASK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn fly(controller: &str, scenario: &str) -> TrialReport {
    let spec = TrialConfig {
        board: Some("virtual".into()),
        controller: Some(controller.into()),
        scenario: Some(scenario.into()),
        sensors: Some(rig_core::config::Sensors::Ideal),
        actuators: Some(rig_core::config::Actuators::Ideal),
        estimator: Some(rig_core::config::Estimator::Truth),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let opts = BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"));
    let dir = tempfile::tempdir().unwrap();
    rig_host::trial::run(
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

/// `pin_cpu` changes where the trial runs, not what it computes: the same seed flies the same
/// trajectory pinned and unpinned, the archive says what was pinned, and the kernel's
/// work-queue mask is what it was before.
#[test]
fn a_pinned_trial_flies_the_same_trajectory_and_gives_the_cpus_back() {
    let _turn = mask_turn();
    const WQ: &str = "/sys/devices/virtual/workqueue/cpumask";
    let mask_before = std::fs::read_to_string(WQ).ok();
    let opts = BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"));
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for pin in [None, Some(0)] {
        let spec = TrialConfig {
            board: Some("virtual".into()),
            controller: Some("clf".into()),
            scenario: Some("paper-exp1".into()),
            sensors: Some(rig_core::config::Sensors::Realistic),
            seed: Some(11),
            duration_s: Some(1.0),
            pin_cpu: pin,
            ..TrialConfig::default()
        }
        .check()
        .unwrap();
        let id = format!("pin-{}", pin.is_some());
        let out = rig_host::trial::run(
            &spec,
            &id,
            dir.path(),
            &opts,
            &TrialControl::default(),
            None,
        )
        .unwrap();
        assert_eq!(
            out.report.status,
            TrialStatus::Completed,
            "{:?}",
            out.report
        );
        assert_eq!(
            out.report.host_tuning.iter().any(|n| n.contains("pinned")),
            pin.is_some(),
            "the report says what the host did: {:?}",
            out.report.host_tuning
        );
        runs.push(hilrig_archive::read_trial(&out.mcap).unwrap());
    }
    let (free, pinned) = (&runs[0], &runs[1]);
    assert_eq!(free.periods.len(), pinned.periods.len());
    for (a, b) in free.periods.iter().zip(&pinned.periods) {
        assert_eq!(a.truth.q, b.truth.q, "period {}", a.k);
    }
    let pinned_note = |a: &hilrig_archive::TrialArchive| {
        a.events
            .iter()
            .find(|e| e.kind == "host_tuning" && e.detail.contains("pinned"))
            .map(|e| e.detail.clone())
    };
    let note = pinned_note(pinned).expect("the archive says the trial was pinned");
    assert!(note.contains("CPU 0"), "{note}");
    assert_eq!(pinned_note(free), None);
    assert_eq!(
        std::fs::read_to_string(WQ).ok(),
        mask_before,
        "the work-queue mask is restored"
    );
}

/// A rig killed mid-trial cannot restore the work-queue mask it moved; the next pinned trial
/// finds the value it kept under /run/hilrig and writes it back first.
#[test]
fn a_mask_left_moved_by_a_killed_rig_is_restored_by_the_next_pinned_trial() {
    let _turn = mask_turn();
    const WQ: &str = "/sys/devices/virtual/workqueue/cpumask";
    let Ok(before) = std::fs::read_to_string(WQ) else {
        skip::skipped(&format!("no {WQ} on this kernel"));
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let mut rig = std::process::Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args([
            "trial",
            "--board",
            "virtual",
            "--pin-cpu",
            "0",
            "--duration-s",
            "3600",
        ])
        .arg("--out")
        .arg(dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let kept = std::path::PathBuf::from(format!("/run/hilrig/wq-cpumask.{}", rig.id()));
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    // The rig keeps the old mask first, then moves it: wait for both, or the kill can land in
    // between (the mask not yet moved, nothing to recover).
    let moved = || std::fs::read_to_string(WQ).is_ok_and(|m| m.trim() == "1");
    while !(kept.exists() && moved()) {
        if std::time::Instant::now() > deadline || rig.try_wait().unwrap().is_some() {
            let _ = rig.kill();
            let _ = rig.wait();
            // Not root: the rig may not move the mask, and says so; nothing to recover.
            assert_eq!(std::fs::read_to_string(WQ).unwrap(), before);
            skip::skipped(&format!("the rig did not move {WQ} (not root?)"));
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    rig.kill().unwrap();
    rig.wait().unwrap();
    assert_eq!(
        std::fs::read_to_string(WQ).unwrap().trim(),
        "1",
        "left moved to CPU 0"
    );

    let spec = TrialConfig {
        board: Some("in-process".into()),
        duration_s: Some(0.1),
        pin_cpu: Some(0),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let out = rig_host::trial::run(
        &spec,
        "after-kill",
        dir.path(),
        &BoardOptions::default(),
        &TrialControl::default(),
        None,
    )
    .unwrap();
    assert_eq!(out.report.status, TrialStatus::Completed);
    assert!(!kept.exists(), "the kept value is used up");
    assert_eq!(std::fs::read_to_string(WQ).unwrap(), before, "restored");
}

/// A calibrated vehicle reaches both sides: the plant hovers at the profile's rotor speed, and
/// the board (told through `SetVehicle`) commands the profile's PWM for it. With Table 1 on
/// either side the two would disagree by ~1800 rpm or ~2 % duty.
#[test]
fn a_vehicle_profile_sets_the_plant_and_the_boards_mixer() {
    let profile = rig_core::vehicle::VehicleProfile::from_toml(
        r#"
        name = "bench-quad"
        kappa1_n_per_rpm2 = 7.0e-9
        pwm_slope_pct_per_rpm = 0.0011
        pwm_intercept_pct = 4.0
        [provenance]
        files = ["stand-run-1.csv"]
        "#,
    )
    .unwrap();
    let spec = TrialConfig {
        board: Some("virtual".into()),
        controller: Some("clf-no-attenuation".into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some(rig_core::config::Sensors::Ideal),
        estimator: Some(rig_core::config::Estimator::Truth),
        duration_s: Some(0.4),
        vehicle: Some(profile),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let hover_rpm = (0.308f64 * 9.81 / (4.0 * 7.0e-9)).sqrt();
    let hover_pwm = 0.0011 * hover_rpm + 4.0;
    let opts = BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"));
    let dir = tempfile::tempdir().unwrap();
    let outcome = rig_host::trial::run(
        &spec,
        "vehicle",
        dir.path(),
        &opts,
        &TrialControl::default(),
        None,
    )
    .unwrap();
    assert_eq!(
        outcome.report.status,
        TrialStatus::Completed,
        "{:?}",
        outcome.report
    );
    let archive = hilrig_archive::read_trial(&outcome.mcap).unwrap();
    assert!(archive.metadata.config_json.contains("stand-run-1.csv"));
    assert_eq!(
        archive.metadata.extra.get("vehicle").map(String::as_str),
        Some("bench-quad")
    );
    // Before the onset (0.5 s), after the rotors settle: hovering on the profile's numbers.
    let late = &archive.periods[archive.periods.len() - 1];
    for rpm in late.truth.rotor_rpm {
        assert!(
            (rpm - hover_rpm).abs() < 0.01 * hover_rpm,
            "rotor at {rpm}, hover {hover_rpm}"
        );
    }
    let pwm = late.actuators.as_ref().unwrap().pwm_pct;
    for p in pwm {
        assert!(
            (p - hover_pwm).abs() < 0.3,
            "board commands {p} %, the profile's hover is {hover_pwm} %"
        );
    }
}
