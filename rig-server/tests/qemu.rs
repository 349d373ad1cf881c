//! The real STM32 image under QEMU (`netduinoplus2`, an STM32F405) as a board. These tests need
//! `qemu-system-arm` and the image that `cargo xtask firmware` builds; `cargo xtask test` provides
//! both, and without them the tests fail with a message naming the missing piece.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::PathBuf;
use std::time::{Duration, Instant};

use hilrig_archive::read_trial;
use protocol::{BoardFrame, Command, EstimatorConfig, EstimatorMode, HostFrame, State};
use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialStatus};
use rig_core::session::Session;
use rig_host::boards::{BoardOptions, default_qemu_elf};
use rig_host::qemu::{QemuBoard, QemuOptions, UsartRx, ccr_from_pwm};

fn elf() -> PathBuf {
    let elf = default_qemu_elf();
    assert!(
        elf.is_file(),
        "{} is missing: build it with `cargo xtask firmware` (or set HILRIG_QEMU_ELF)",
        elf.display()
    );
    elf
}

fn options() -> BoardOptions {
    BoardOptions {
        qemu_elf: elf(),
        ..BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"))
    }
}

/// Fly `spec` as trial `id` into `dir`: it completes with every period answered.
fn fly_whole(
    spec: &rig_core::config::TrialSpec,
    id: &str,
    dir: &std::path::Path,
    opts: &BoardOptions,
) -> rig_host::trial::TrialOutcome {
    let out = rig_host::trial::run(spec, id, dir, opts, &TrialControl::default(), None).unwrap();
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{id}: {:?}",
        out.report
    );
    assert_eq!(out.report.frames_received, out.report.periods, "{id}");
    out
}

#[test]
fn qemu_and_virtual_boards_fly_the_same_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let opts = options();
    let mut runs = Vec::new();
    for board in ["qemu", "virtual"] {
        let spec = TrialConfig {
            board: Some(board.into()),
            controller: Some("clf-no-attenuation".into()),
            scenario: Some("paper-exp2".into()),
            sensors: Some(rig_core::config::Sensors::Ideal),
            actuators: Some(rig_core::config::Actuators::Realistic),
            estimator: Some(rig_core::config::Estimator::Madgwick),
            seed: Some(7),
            ..TrialConfig::default()
        }
        .check()
        .unwrap();
        let out = fly_whole(&spec, &format!("same-{board}"), dir.path(), &opts);
        let hello = out.report.hello.unwrap();
        assert_eq!(hello.board.name(), board, "the board says what it is");
        let archive = read_trial(&out.mcap).unwrap();
        let hello_meta = &archive.other_metadata[rig_host::trial::HELLO_RECORD_NAME];
        assert_eq!(
            hello_meta["board"], board,
            "the archive keeps the board's Hello"
        );
        runs.push(archive);
    }
    let (q, v) = (&runs[0], &runs[1]);
    assert_eq!(q.periods.len(), 3500);
    assert_eq!(q.periods.len(), v.periods.len());
    let mut worst_q = 0.0f64;
    let mut worst_pwm = 0i32;
    for (a, b) in q.periods.iter().zip(&v.periods) {
        for i in 0..4 {
            worst_q = worst_q.max((a.truth.q[i] - b.truth.q[i]).abs());
        }
        let (Some(pa), Some(pb)) = (&a.actuators, &b.actuators) else {
            panic!("period {} unanswered", a.k);
        };
        for i in 0..4 {
            worst_pwm = worst_pwm.max((i32::from(pa.pwm[i]) - i32::from(pb.pwm[i])).abs());
        }
    }
    // Both boards run the same f32 core; the Cortex-M4F and x86-64 may round a libm call
    // differently, so allow a few f32 ulps in the attitude and one PWM count — no more.
    assert!(worst_q < 1e-5, "attitudes differ by {worst_q}");
    assert!(worst_pwm <= 1, "PWM differs by {worst_pwm} counts");
}

/// The same trial with USART1 buffered (the default) and byte by byte (how the board ran
/// before the buffer): the same image fed the same bytes computes the same thing, so the two
/// archives agree bit for bit in every period's state and answer. Only timing may differ.
#[test]
fn buffered_and_direct_usart_fly_bit_identical_trajectories() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for rx in [UsartRx::Buffered, UsartRx::Direct] {
        let spec = TrialConfig {
            board: Some("qemu".into()),
            controller: Some("clf".into()),
            scenario: Some("paper-exp1".into()),
            sensors: Some(rig_core::config::Sensors::Realistic),
            seed: Some(11),
            duration_s: Some(1.0),
            ..TrialConfig::default()
        }
        .check()
        .unwrap();
        let opts = BoardOptions {
            qemu_usart_rx: rx,
            ..options()
        };
        let out = fly_whole(&spec, &format!("rx-{rx:?}"), dir.path(), &opts);
        runs.push(read_trial(&out.mcap).unwrap());
    }
    let (b, d) = (&runs[0], &runs[1]);
    assert_eq!(b.periods.len(), 1000);
    assert_eq!(b.periods.len(), d.periods.len());
    for (x, y) in b.periods.iter().zip(&d.periods) {
        let bits = |q: &[f64; 4]| q.map(f64::to_bits);
        assert_eq!(bits(&x.truth.q), bits(&y.truth.q), "period {}", x.k);
        let (Some(ax), Some(ay)) = (&x.actuators, &y.actuators) else {
            panic!("period {} unanswered", x.k);
        };
        assert_eq!(ax.pwm, ay.pwm, "period {}", x.k);
    }
}

/// QEMU's mux chardev, in front of USART1, takes Ctrl-A as its escape character unless told
/// otherwise: `01 78` (Ctrl-A x) would quit QEMU, `01 74` would stamp the time into the image's
/// output. A frame can hold any byte, so every escape sequence must reach the image as data.
#[test]
fn the_buffered_usarts_escape_sequences_are_data() {
    let mut qemu = QemuBoard::launch(&elf(), &QemuOptions::default()).unwrap();
    let mut link = qemu.link().unwrap();
    let mut session = Session::new(&mut link);
    session.handshake(Duration::from_secs(5)).unwrap();
    // Every command the mux knows, then a delimiter so the image's decoder starts afresh.
    let mut noise = Vec::new();
    for c in *b"hxsbtc?\x01" {
        noise.extend([0x01, c]);
    }
    noise.push(0);
    session.send_raw(&noise).unwrap();
    let ack = Duration::from_secs(1);
    session.command(Command::Arm, ack).unwrap();
    session.command(Command::Disarm, ack).unwrap();
    let status = qemu.hmp("info status").unwrap();
    assert!(status.contains("running"), "{status}");
}

#[test]
fn tim3_compare_registers_equal_the_reported_pwm() {
    let mut qemu = QemuBoard::launch(&elf(), &QemuOptions::default()).unwrap();
    let mut link = qemu.link().unwrap();
    let mut session = Session::new(&mut link);
    let hello = session.handshake(Duration::from_secs(5)).unwrap();
    assert_eq!(hello.board, protocol::BoardKind::Qemu);
    let ack = Duration::from_secs(1);
    session
        .command(
            Command::SetEstimator(EstimatorConfig {
                mode: EstimatorMode::Truth,
                gain: 0.1,
            }),
            ack,
        )
        .unwrap();
    session.command(Command::Arm, ack).unwrap();
    let mut checked = 0;
    let mut distinct = std::collections::BTreeSet::new();
    for k in 0..300u16 {
        // Sweep the attitude so the PWM moves across its range.
        let angle = 0.2 * (f32::from(k) * 0.05).sin();
        let q = [-(angle / 2.0).cos(), (angle / 2.0).sin(), 0.0, 0.0];
        let frame = HostFrame::State(State {
            seq: k,
            t_us: u32::from(k) * 1000,
            q,
            omega_rad_s: [0.0; 3],
        });
        session.send(&frame).unwrap();
        let deadline = Instant::now() + Duration::from_secs(1);
        let reply = loop {
            match session.next_frame(deadline).unwrap() {
                Some(BoardFrame::Actuators(a)) if a.seq == k => break a,
                Some(_) => continue,
                None => panic!("no answer to period {k}"),
            }
        };
        if k % 10 == 0 {
            // The image writes its compare registers before it answers: the read-back is the
            // timers' truth for this period.
            let ccr = qemu.read_tim3_ccr().unwrap();
            let expected = reply.pwm.map(ccr_from_pwm);
            assert_eq!(
                ccr, expected,
                "period {k}: TIM3 CCR1-4 vs reported PWM {:?}",
                reply.pwm
            );
            distinct.insert(ccr);
            checked += 1;
        }
    }
    assert_eq!(checked, 30);
    assert!(
        distinct.len() >= 5,
        "the sweep should move the PWM: {distinct:?}"
    );
    session.command(Command::Disarm, ack).unwrap();
    let ccr = qemu.read_tim3_ccr().unwrap();
    assert!(
        ccr.iter().all(|&c| c == ccr[0]),
        "disarmed outputs are all at the stop value: {ccr:?}"
    );
}

/// Under `-icount shift=0` the image's `cycles` field counts guest instructions of one control
/// step (estimator + controller + mixer): a count, not a time, so it barely varies from period to
/// period, and the step fits the budget of issue 5 (≤ 2,000). Were the option lost on the way to
/// QEMU, the field would read host time — thousands to tens of thousands, and scattered.
#[test]
fn a_control_step_under_icount_is_a_steady_count_within_budget() {
    let dir = tempfile::tempdir().unwrap();
    let opts = BoardOptions {
        qemu_icount_shift: Some(0),
        ..options()
    };
    let spec = TrialConfig {
        board: Some("qemu".into()),
        controller: Some("clf".into()),
        scenario: Some("paper-exp1".into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        duration_s: Some(0.5),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let out = rig_host::trial::run(
        &spec,
        "icount",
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
    let archive = read_trial(&out.mcap).unwrap();
    let steps = archive.armed_step_cycles();
    assert!(steps.len() >= 400, "{} armed periods", steps.len());
    let (lo, mid, hi) = (
        steps[steps.len() / 100],
        steps[steps.len() / 2],
        steps[steps.len() * 99 / 100],
    );
    assert!(
        (200..=2000).contains(&mid),
        "median {mid} instructions per step"
    );
    assert!(
        hi - lo <= mid / 4,
        "a count should not scatter like a clock: p1 {lo}, p50 {mid}, p99 {hi}"
    );
}

/// A calibrated vehicle reaches the STM32 image: told through `SetVehicle`, its mixer commands
/// the profile's PWM for the profile's hover speed (with Table 1 it would be ~2 % duty off).
#[test]
fn a_vehicle_profile_sets_the_stm32_images_mixer() {
    let profile = rig_core::vehicle::VehicleProfile::from_toml(
        "name = \"bench-quad\"\nkappa1_n_per_rpm2 = 7.0e-9\npwm_slope_pct_per_rpm = 0.0011\n\
         pwm_intercept_pct = 4.0\n",
    )
    .unwrap();
    let spec = TrialConfig {
        board: Some("qemu".into()),
        controller: Some("clf-no-attenuation".into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some(rig_core::config::Sensors::Ideal),
        estimator: Some(rig_core::config::Estimator::Truth),
        duration_s: Some(0.3),
        vehicle: Some(profile),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = rig_host::trial::run(
        &spec,
        "qemu-vehicle",
        dir.path(),
        &options(),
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
    let hover_rpm = (0.308f64 * 9.81 / (4.0 * 7.0e-9)).sqrt();
    let hover_pwm = 0.0011 * hover_rpm + 4.0;
    let archive = read_trial(&out.mcap).unwrap();
    let last = archive.periods.last().unwrap();
    for rpm in last.truth.rotor_rpm {
        assert!(
            (rpm - hover_rpm).abs() < 0.01 * hover_rpm,
            "rotor at {rpm}, hover {hover_rpm}"
        );
    }
    for p in last.actuators.as_ref().unwrap().pwm_pct {
        assert!(
            (p - hover_pwm).abs() < 0.3,
            "the image commands {p} %, the profile's hover is {hover_pwm} %"
        );
    }
}

/// `qemu:ELF` flies an image the operator names, not only the shipped one: here the shipped
/// image copied elsewhere (the default image path pointed at nothing, so only the named one can
/// have flown), against a missing one, which is an abort naming the path.
#[test]
fn a_named_image_flies_under_qemu_and_a_missing_one_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let elf_copy = dir.path().join("users-firmware.elf");
    std::fs::copy(elf(), &elf_copy).unwrap();
    let opts = BoardOptions {
        qemu_elf: dir.path().join("no-such-default.elf"),
        ..options()
    };
    let fly = |board: String| {
        let spec = TrialConfig {
            board: Some(board),
            scenario: Some("paper-exp2".into()),
            duration_s: Some(1.0),
            ..TrialConfig::default()
        }
        .check()
        .unwrap();
        rig_host::trial::run(
            &spec,
            &rig_host::trial::new_trial_id(),
            dir.path(),
            &opts,
            &TrialControl::default(),
            None,
        )
        .unwrap()
        .report
    };
    let r = fly(format!("qemu:{}", elf_copy.display()));
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert_eq!(r.frames_received, r.periods);
    assert_eq!(r.hello.unwrap().board.name(), "qemu");
    let r = fly(format!("qemu:{}", dir.path().join("typo.elf").display()));
    assert_eq!(r.status, TrialStatus::Aborted);
    let reason = r.abort_reason.unwrap();
    assert!(reason.contains("typo.elf not found"), "{reason}");
}
