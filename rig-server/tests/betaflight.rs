//! Stock Betaflight SITL as a board (`--board betaflight:ELF`), flown through the rig's bridge
//! in real time. Needs a SITL binary: `HILRIG_BETAFLIGHT_ELF` (or `cargo xtask betaflight
//! --src DIR`, which builds one where `cargo xtask test` finds it). Without one, each test says
//! it was skipped and why, like the tests that need a physical board.
//!
//! Betaflight's simulator ports are fixed, so these trials run one at a time.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

#[path = "skip/mod.rs"]
mod skip;

use std::net::UdpSocket;
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::Ordering;
use std::time::Duration;

use hilrig_archive::read_trial;
use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialStatus};
use rig_host::boards::BoardOptions;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn sitl() -> Option<PathBuf> {
    match std::env::var_os("HILRIG_BETAFLIGHT_ELF") {
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(
                p.is_file(),
                "HILRIG_BETAFLIGHT_ELF={} is not a file",
                p.display()
            );
            Some(p)
        }
        None => {
            skip::skipped(
                "no Betaflight SITL binary (set HILRIG_BETAFLIGHT_ELF, or build one with \
                 `cargo xtask betaflight --src BETAFLIGHT_SOURCE_DIR`)",
            );
            None
        }
    }
}

fn options() -> BoardOptions {
    BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"))
}

/// Nothing is left behind: the port SITL sends motor packets to is free again.
fn assert_ports_free() {
    let mut last = None;
    for _ in 0..50 {
        match UdpSocket::bind("127.0.0.1:9002") {
            Ok(_) => return,
            Err(e) => last = Some(e),
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("UDP 9002 still held after the trial: {last:?}");
}

fn fly(
    cfg: serde_json::Value,
    ctl: &TrialControl,
) -> (rig_host::trial::TrialOutcome, hilrig_archive::TrialArchive) {
    let spec: TrialConfig = serde_json::from_value(cfg).unwrap();
    let spec = spec.check().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = rig_host::trial::run(&spec, "bf", dir.path(), &options(), ctl, None).unwrap();
    let archive = read_trial(&out.mcap).unwrap();
    assert_ports_free();
    (out, archive)
}

/// Mean PWM of each motor over [from, to) s of simulation time, answered periods only.
fn mean_pwm(a: &hilrig_archive::TrialArchive, from: f64, to: f64) -> [f64; 4] {
    let mut sum = [0.0; 4];
    let mut n = 0.0;
    for p in &a.periods {
        let t = p.t_sim_ns as f64 * 1e-9;
        if let (true, Some(r)) = (t >= from && t < to, &p.actuators) {
            for (s, v) in sum.iter_mut().zip(r.pwm) {
                *s += f64::from(v);
            }
            n += 1.0;
        }
    }
    assert!(n > 100.0, "only {n} answered periods in [{from}, {to})");
    sum.map(|s| s / n)
}

#[test]
fn betaflight_holds_the_paper_experiment_armed_throughout_and_its_estimate_agrees() {
    let Some(elf) = sitl() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, a) = fly(
        serde_json::json!({
            "board": format!("betaflight:{}", elf.display()),
            "scenario": "paper-exp2",
            "sensors": "realistic",
        }),
        &TrialControl::default(),
    );
    let r = &out.report;
    eprintln!(
        "betaflight paper-exp2: peak {:.3}° rms {:.3}°, est peak {:?}, answered {}/{}, rtt p50 {:?} p99 {:?} µs",
        r.peak_error_deg,
        r.rms_error_deg,
        r.peak_error_est_deg,
        r.frames_received,
        r.frames_sent,
        r.rtt_us_p50,
        r.rtt_us_p99
    );
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert!(!r.crashed);
    assert_eq!(r.board_controller.as_ref().unwrap().name, "betaflight");
    // Real time on a shared machine: nearly every period answered (a SITL whose PID loop runs at
    // 4 kHz, as `cargo xtask betaflight` builds it: 98.7–99.9 % in 30 s trials here; at its
    // default 1 kHz 52–99 %, the phase of two free clocks), every one armed when answered.
    assert!(
        r.frames_received * 100 >= r.frames_sent * 95,
        "{} of {} answered",
        r.frames_received,
        r.frames_sent
    );
    let answered: Vec<_> = a
        .periods
        .iter()
        .filter_map(|p| p.actuators.as_ref())
        .collect();
    assert!(answered.iter().skip(1).all(|x| x.armed && !x.failsafe));
    assert!(
        !a.events
            .iter()
            .any(|e| e.kind == "failsafe" || e.kind == "abort"),
        "{:?}",
        a.events
    );
    // Betaflight holds the attitude against the paper's disturbance...
    assert!(r.peak_error_deg < 10.0, "{}", r.peak_error_deg);
    // ...and what it believes (MSP attitude) is the plant's attitude, within its own filter's
    // lag: a flipped axis would read the tilt with the wrong sign.
    let mut worst: f64 = 0.0;
    for p in a.periods.iter().skip(500) {
        if let Some(x) = &p.actuators {
            let q = p.truth.q;
            let e = x.q_est;
            let e = e.map(f64::from);
            let dot = (q[0] * e[0] + q[1] * e[1] + q[2] * e[2] + q[3] * e[3]).abs();
            worst = worst.max(2.0 * dot.min(1.0).acos().to_degrees());
        }
    }
    assert!(
        worst < 3.0,
        "Betaflight's estimate differs from the truth by {worst:.2}°"
    );
}

/// A 5 s trial on `elf` with a torque pulse about x (0.5–1.5 s), y (2–3 s) and z (3.5–4.5 s),
/// on `vehicle` (a `vehicle` table, or null for the paper's).
fn fly_axis_pulses(
    elf: &std::path::Path,
    vehicle: serde_json::Value,
) -> (rig_host::trial::TrialOutcome, hilrig_archive::TrialArchive) {
    let pulse = |start: f64, torque: [f64; 3]| {
        serde_json::json!({"kind": "torque-pulse", "start_s": start, "duration_s": 1.0,
                           "torque_body_nm": torque})
    };
    let mut cfg = serde_json::json!({
        "board": format!("betaflight:{}", elf.display()),
        "schedule": {
            "name": "axes", "onset_s": 0.5, "duration_s": 5.0,
            "events": [
                pulse(0.5, [0.01, 0.0, 0.0]),
                pulse(2.0, [0.0, 0.01, 0.0]),
                pulse(3.5, [0.0, 0.0, 0.005]),
            ],
        },
    });
    if !vehicle.is_null() {
        cfg["vehicle"] = vehicle;
    }
    fly(cfg, &TrialControl::default())
}

#[test]
fn a_torque_on_each_axis_is_countered_by_the_motors_that_oppose_it() {
    let Some(elf) = sitl() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, a) = fly_axis_pulses(&elf, serde_json::json!(null));
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{:?}",
        out.report
    );
    // Motors: 1 front (+x), 2 right (−y), 3 rear (−x), 4 left (+y); 1 and 3 spin
    // counter-clockwise. Second half of each pulse, once Betaflight has answered it.
    let roll = mean_pwm(&a, 1.0, 1.5);
    assert!(
        roll[1] > roll[3] + 50.0,
        "+x torque: right motor must speed up: {roll:?}"
    );
    let pitch = mean_pwm(&a, 2.5, 3.0);
    assert!(
        pitch[0] > pitch[2] + 50.0,
        "+y torque: front motor must speed up: {pitch:?}"
    );
    let yaw = mean_pwm(&a, 4.0, 4.5);
    assert!(
        yaw[0] + yaw[2] > yaw[1] + yaw[3] + 50.0,
        "+z torque: the counter-clockwise pair (front, rear) must speed up: {yaw:?}"
    );
}

#[test]
fn on_an_x_frame_a_torque_on_each_axis_is_countered_by_the_quadx_motors_that_oppose_it() {
    let Some(elf) = sitl() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, a) = fly_axis_pulses(&elf, serde_json::json!({"frame": "x"}));
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{:?}",
        out.report
    );
    assert!(!out.report.crashed, "{:?}", out.report);
    // QUADX order: 1 rear right, 2 front right, 3 rear left, 4 front left; 1 and 4 spin
    // counter-clockwise. A +x torque (right wing down) is countered by the right pair, +y (nose
    // down) by the front pair, +z by the counter-clockwise pair: each motor of the pair above
    // each of the other two (a '+' mixer on this frame moves one motor of each pair only).
    let each_above = |what: &str, m: [f64; 4], up: [usize; 2], down: [usize; 2]| {
        for u in up {
            for d in down {
                assert!(
                    m[u] > m[d] + 150.0,
                    "{what}: motor {} must run above motor {}: {m:?}",
                    u + 1,
                    d + 1
                );
            }
        }
    };
    let roll = mean_pwm(&a, 1.0, 1.5);
    let pitch = mean_pwm(&a, 2.5, 3.0);
    let yaw = mean_pwm(&a, 4.0, 4.5);
    eprintln!("x frame: roll {roll:?} pitch {pitch:?} yaw {yaw:?}");
    each_above("+x torque", roll, [0, 1], [2, 3]);
    each_above("+y torque", pitch, [1, 3], [0, 2]);
    each_above("+z torque", yaw, [0, 3], [1, 2]);
    // And the attitude held through all three.
    assert!(out.report.peak_error_deg < 10.0, "{:?}", out.report);
}

#[test]
fn held_tilted_betaflight_sees_the_tilt_and_pushes_back_on_both_axes() {
    let Some(elf) = sitl() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // 10° right wing down and 10° nose down (14° about (1, 1, 0)/√2), held for 3 s.
    let half = 14f64.to_radians() / 2.0;
    let s = std::f64::consts::FRAC_1_SQRT_2 * half.sin();
    let (out, a) = fly(
        serde_json::json!({
            "board": format!("betaflight:{}", elf.display()),
            "estimator": "truth",
            "schedule": {
                "name": "held", "onset_s": 3.0, "duration_s": 3.2, "hold_until_s": 3.0,
                "initial_attitude": {"quaternion": [half.cos(), s, s, 0.0]},
                "events": [],
            },
        }),
        &TrialControl::default(),
    );
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{:?}",
        out.report
    );
    // Its estimate leans the way the vehicle does, on both axes (Betaflight's filter closes in
    // over seconds: 6° of the 10° after 4 s, measured)...
    let late: Vec<_> = a
        .periods
        .iter()
        .filter(|p| (2_000_000_000..3_000_000_000).contains(&p.t_sim_ns))
        .filter_map(|p| p.actuators.as_ref().map(|x| (p, x)))
        .collect();
    assert!(
        late.len() > 500,
        "{} of 1000 periods answered in 2–3 s: {:?}",
        late.len(),
        out.report
    );
    for (p, x) in &late {
        let [w, qx, qy, qz] = x.q_est.map(f64::from);
        let roll = (2.0 * (w * qx + qy * qz)).atan2(1.0 - 2.0 * (qx * qx + qy * qy));
        let pitch = (2.0 * (w * qy - qz * qx)).clamp(-1.0, 1.0).asin();
        let (roll, pitch) = (roll.to_degrees(), pitch.to_degrees());
        assert!(
            roll > 2.0 && pitch > 2.0 && roll < 12.0 && pitch < 12.0,
            "at {} ns Betaflight estimates roll {roll:.2}°, pitch {pitch:.2}° for {:?}",
            p.t_sim_ns,
            p.truth.euler_deg
        );
    }
    // ...and it pushes back: −x lifts the right wing, −y the nose.
    let (_, last) = late.last().unwrap();
    assert!(
        last.torque_nm[0] < -0.01 && last.torque_nm[1] < -0.01,
        "Betaflight's torque {:?} does not oppose the tilt",
        last.torque_nm
    );
}

#[test]
fn a_cli_line_betaflight_refuses_and_an_emergency_stop_both_end_the_trial_cleanly() {
    let Some(elf) = sitl() else { return };
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (out, _) = fly(
        serde_json::json!({
            "board": format!("betaflight:{}", elf.display()),
            "betaflight_cli": ["set p_rol = 60"],
        }),
        &TrialControl::default(),
    );
    assert_eq!(out.report.status, TrialStatus::Aborted);
    let why = out.report.abort_reason.unwrap();
    assert!(why.contains("p_rol"), "{why}");

    let ctl = TrialControl::default();
    std::thread::scope(|s| {
        let latch = ctl.estop.clone();
        s.spawn(move || {
            // Boot (~4 s) and a little flight.
            std::thread::sleep(Duration::from_secs(7));
            latch.store(true, Ordering::SeqCst);
        });
        let (out, a) = fly(
            serde_json::json!({
                "board": format!("betaflight:{}", elf.display()),
                "duration_s": 20.0,
            }),
            &ctl,
        );
        assert_eq!(out.report.status, TrialStatus::Aborted, "{:?}", out.report);
        assert_eq!(
            out.report.abort_code,
            Some(rig_core::abort::AbortCode::EmergencyStop)
        );
        assert!(out.report.periods < 20_000);
        assert!(
            a.events
                .iter()
                .any(|e| e.detail.contains("SITL stopped") || e.kind == "estop"),
            "{:?}",
            a.events
        );
    });
}
