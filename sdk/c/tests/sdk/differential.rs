//! The same byte stream to `firmware_core::Board` and to the SDK through its C functions: every
//! frame they send must be the same, byte for byte. The SDK's samples are answered with the
//! Rust board's own PWM, torque, d̂, estimate and saturation for that frame, so the `Actuators`
//! frames must match too (status byte included).

use std::collections::HashMap;

use crate::common::{CBoard, INFO, decode_all, wire};
use firmware_core::{Board, BoardInfo, BoardIo, FlightCore, defaults};
use hilrig::*;
use hilrig_event_kind_t::*;
use protocol::{
    Actuators, BoardFrame, BoardKind, ClfParams, Command, CommandFrame, ControllerKind,
    EstimatorConfig, EstimatorMode, HostFrame, Imu, LogLevel, NackReason, ParamId, SensorScale,
    State, Status, VehicleParams,
};

#[derive(Default)]
struct FakeIo {
    out: Vec<u8>,
    now_us: u64,
}

impl BoardIo for FakeIo {
    fn send(&mut self, bytes: &[u8]) {
        self.out.extend_from_slice(bytes);
    }
    fn set_pwm(&mut self, _pwm: [u16; 4]) {}
    fn now_us(&self) -> u64 {
        self.now_us
    }
}

/// The two boards side by side.
struct Pair {
    rust: Board,
    io: FakeIo,
    sdk: CBoard,
    now_us: u64,
    /// Every event the SDK reported, with the number of the step that made it.
    events: Vec<(usize, hilrig_event_t)>,
    step: usize,
}

fn cmd(id: u16, command: Command) -> Vec<u8> {
    wire(&HostFrame::Command(CommandFrame { id, command }))
}

fn imu(seq: u16, t_us: u32, gyro: [i16; 3], accel: [i16; 3]) -> Vec<u8> {
    wire(&HostFrame::Imu(Imu {
        seq,
        t_us,
        gyro,
        accel,
    }))
}

fn state(seq: u16, t_us: u32, q: [f32; 4], omega_rad_s: [f32; 3]) -> Vec<u8> {
    wire(&HostFrame::State(State {
        seq,
        t_us,
        q,
        omega_rad_s,
    }))
}

/// The Rust board speaks protocol version 2, the SDK version 1; in version 1's frames they must
/// not differ otherwise.
fn as_v1(frames: Vec<BoardFrame>) -> Vec<BoardFrame> {
    frames
        .into_iter()
        .map(|f| match f {
            BoardFrame::Hello(h) => {
                assert_eq!(h.protocol_version, protocol::PROTOCOL_VERSION);
                BoardFrame::Hello(protocol::Hello {
                    protocol_version: 1,
                    ..h
                })
            }
            other => other,
        })
        .collect()
}

impl Pair {
    fn new() -> Self {
        let mut io = FakeIo {
            now_us: 1_000_000,
            ..FakeIo::default()
        };
        let mut rust = Board::new(BoardInfo {
            kind: BoardKind::Virtual,
            firmware_version: INFO.firmware_version,
            build_hash: INFO.build_hash,
        });
        rust.boot(&mut io);
        let mut sdk = CBoard::new(&INFO);
        let want = as_v1(decode_all(&std::mem::take(&mut io.out)));
        assert_eq!(sdk.take(), want, "boot");
        Self {
            rust,
            io,
            sdk,
            now_us: 1_000_000,
            events: Vec::new(),
            step: 0,
        }
    }

    /// Feed `bytes` at the current time to both boards, let both poll, and compare what they
    /// sent. Returns the frames.
    fn step(&mut self, name: &str, bytes: &[u8]) -> Vec<BoardFrame> {
        self.step += 1;
        self.io.now_us = self.now_us;
        self.rust.on_bytes(bytes, &mut self.io);
        self.rust.poll(&mut self.io);
        let want = as_v1(decode_all(&std::mem::take(&mut self.io.out)));
        let answers: HashMap<u16, Actuators> = want
            .iter()
            .filter_map(|f| match f {
                BoardFrame::Actuators(a) => Some((a.seq, *a)),
                _ => None,
            })
            .collect();

        assert_eq!(self.sdk.push(bytes), bytes.len(), "{name}: ring overflow");
        while let Some(ev) = self.sdk.poll(self.now_us) {
            let seq = match ev.kind {
                // SAFETY: the kind says which member is set.
                HILRIG_EVENT_IMU => Some(unsafe { ev.data.imu.seq }),
                // SAFETY: as above.
                HILRIG_EVENT_STATE => Some(unsafe { ev.data.state.seq }),
                _ => None,
            };
            if let Some(seq) = seq {
                let a = answers.get(&seq).unwrap_or_else(|| {
                    panic!("{name}: the SDK reported sample {seq}, the Rust board answered none")
                });
                let reply = hilrig_reply_t {
                    pwm: a.pwm,
                    torque_nm: a.torque_nm,
                    dhat_nm: a.dhat_nm,
                    q_est: a.q_est.to_quat(),
                    cycles: a.cycles,
                    saturated: a.status.has(Status::SATURATED),
                };
                assert_eq!(self.sdk.reply(&reply), HILRIG_OK, "{name}");
            }
            self.events.push((self.step, ev));
        }
        let got = self.sdk.take();
        assert_eq!(
            got, want,
            "{name}: the SDK and the Rust board sent different frames"
        );
        let stats = self.sdk.stats();
        assert_eq!(stats.frames_ok, self.rust.link_stats().frames_ok, "{name}");
        assert_eq!(
            stats.frames_bad,
            self.rust.link_stats().bad_frames(),
            "{name}"
        );
        assert_eq!(self.sdk.is_armed(), self.rust.is_armed(), "{name}");
        assert_eq!(self.sdk.outputs(), self.rust.pwm(), "{name}");
        assert_eq!(self.sdk.status(), self.rust.status().0, "{name}");
        got
    }

    fn advance_ms(&mut self, ms: u64) {
        self.now_us += ms * 1000;
    }

    /// Kinds of the events the last step reported.
    fn step_events(&self) -> Vec<hilrig_event_kind_t> {
        self.events
            .iter()
            .filter(|(s, _)| *s == self.step)
            .map(|(_, e)| e.kind)
            .collect()
    }

    fn last_event(&self, kind: hilrig_event_kind_t) -> hilrig_event_t {
        self.events
            .iter()
            .rev()
            .find(|(_, e)| e.kind == kind)
            .map(|(_, e)| *e)
            .unwrap_or_else(|| panic!("no {kind:?} event"))
    }
}

fn ack(id: u16) -> BoardFrame {
    BoardFrame::Ack { id }
}

fn nack(id: u16, reason: NackReason) -> BoardFrame {
    BoardFrame::Nack { id, reason }
}

fn is_log(f: &BoardFrame, level: LogLevel, starts: &str) -> bool {
    matches!(f, BoardFrame::Log(l) if l.level == level && l.text.starts_with(starts))
}

/// A level, still vehicle rolled by `tilt` (radians) about x, as ±16 g counts.
fn accel_tilted(tilt: f32, g_counts: f32) -> [i16; 3] {
    [
        0,
        (g_counts * tilt.sin()) as i16,
        (g_counts * tilt.cos()) as i16,
    ]
}

#[test]
fn the_sdk_answers_as_the_rust_board_does() {
    let mut p = Pair::new();
    let mut id = 0u16;
    let mut next = || {
        id += 1;
        id
    };

    // Handshake.
    let i = next();
    let f = p.step("ping", &cmd(i, Command::Ping));
    assert!(matches!(
        f.as_slice(),
        [BoardFrame::Ack { .. }, BoardFrame::Hello(_)]
    ));

    // Configuration, as a trial would send it.
    let vehicle = VehicleParams {
        mass_kg: 0.32,
        pwm_intercept: 5.5,
        ..defaults::vehicle()
    };
    let i = next();
    assert_eq!(
        p.step("vehicle", &cmd(i, Command::SetVehicle(vehicle))),
        [ack(i)]
    );
    // SAFETY: the kind says which member is set.
    let v = unsafe { p.last_event(HILRIG_EVENT_SET_VEHICLE).data.vehicle };
    assert_eq!(v.mass_kg, 0.32);
    assert_eq!(v.pwm_stop, p.rust.pwm()[0]);
    assert_eq!(p.sdk.pwm_stop(), p.rust.pwm()[0]);
    assert_ne!(v.pwm_stop, 3279, "the stop PWM follows the new PWM law");

    let scale = SensorScale {
        gyro_dps: 1000,
        accel_g: 8,
    };
    let i = next();
    assert_eq!(
        p.step("scale", &cmd(i, Command::SetSensorScale(scale))),
        [ack(i)]
    );
    let i = next();
    let est = EstimatorConfig {
        mode: EstimatorMode::Madgwick,
        gain: 0.05,
    };
    assert_eq!(
        p.step("estimator", &cmd(i, Command::SetEstimator(est))),
        [ack(i)]
    );
    // Two commands in one chunk: the SDK stops at the first event and goes on at the next poll.
    let (a, b) = (next(), next());
    let mut two = cmd(a, Command::SelectController(ControllerKind::Pid));
    two.extend(cmd(b, Command::SelectController(ControllerKind::Clf)));
    assert_eq!(p.step("select twice", &two), [ack(a), ack(b)]);
    assert_eq!(
        p.step_events(),
        [
            HILRIG_EVENT_SELECT_CONTROLLER,
            HILRIG_EVENT_SELECT_CONTROLLER
        ]
    );
    let i = next();
    p.step("clf", &cmd(i, Command::SetClf(defaults::clf())));
    let i = next();
    p.step("pid", &cmd(i, Command::SetPid(defaults::pid())));
    let i = next();
    p.step(
        "failsafe 100",
        &cmd(i, Command::SetFailsafe { timeout_ms: 100 }),
    );

    // Fly: arm, then a run of samples, some of them several to a chunk.
    let i = next();
    assert_eq!(p.step("arm", &cmd(i, Command::Arm)), [ack(i)]);
    assert_eq!(p.step_events(), [HILRIG_EVENT_ARM]);
    let i = next();
    assert_eq!(p.step("arm again", &cmd(i, Command::Arm)), [ack(i)]);
    assert!(p.step_events().is_empty(), "a repeated Arm is not news");

    let mut reference = FlightCore::<f32>::new();
    reference.set_sensor_scale(&scale).unwrap();
    let g_counts = 32768.0 / 8.0;
    let mut seq = 0u16;
    let mut t_us = 5_000u32;
    let mut saturated = 0;
    for k in 0..60 {
        let per_chunk = if k % 7 == 3 { 3 } else { 1 };
        let mut bytes = Vec::new();
        let mut sent = Vec::new();
        for _ in 0..per_chunk {
            seq += 1;
            t_us += 4_000;
            // A big tilt early on makes the controllers saturate.
            let tilt = if k < 20 { 1.2 } else { 0.05 };
            let gyro = [(k * 37 % 200) as i16 - 100, 40, -25];
            let accel = accel_tilted(tilt, g_counts);
            bytes.extend(imu(seq, t_us, gyro, accel));
            sent.push((seq, gyro, accel));
        }
        p.advance_ms(4);
        let frames = p.step(&format!("imu {k}"), &bytes);
        assert_eq!(frames.len(), per_chunk, "one answer per sample");
        for f in &frames {
            if let BoardFrame::Actuators(a) = f {
                assert!(a.status.has(Status::ARMED));
                saturated += usize::from(a.status.has(Status::SATURATED));
            }
        }
        // The SI fields are what the Rust board computes from the same counts.
        let n = p.events.len();
        for ((_, ev), (seq, gyro, accel)) in p.events[n - per_chunk..].iter().zip(&sent) {
            assert_eq!(ev.kind, HILRIG_EVENT_IMU);
            // SAFETY: an IMU event.
            let e = unsafe { ev.data.imu };
            assert_eq!(
                (e.seq, e.gyro_counts, e.accel_counts),
                (*seq, *gyro, *accel)
            );
            assert_eq!(
                e.gyro_rad_s,
                reference.update_estimator(*gyro, *accel, None)
            );
            let want = accel.map(|c| f32::from(c) * 8.0 * 9.81 / 32768.0);
            for (g, w) in e.accel_m_s2.iter().zip(want) {
                assert!((g - w).abs() < 1e-4, "{g} vs {w}");
            }
            let first = k == 0 && *seq == 1;
            assert_eq!(e.dt_s, if first { 0.0 } else { 0.004 }, "seq {seq}");
        }
    }
    assert!(saturated > 0, "the tilted part saturates");

    // A State frame while the estimator uses the IMU: answered, not reported, warned once.
    seq += 1;
    let f = p.step(
        "state in imu mode",
        &state(seq, t_us, [1.0, 0.0, 0.0, 0.0], [0.0; 3]),
    );
    assert!(is_log(&f[0], LogLevel::Warn, "ignoring frames"));
    assert!(matches!(f[1], BoardFrame::Actuators(_)));
    assert!(p.step_events().is_empty());
    seq += 1;
    let f = p.step(
        "state again",
        &state(seq, t_us, [1.0, 0.0, 0.0, 0.0], [0.0; 3]),
    );
    assert_eq!(f.len(), 1, "warned once");

    // Emergency stop latch.
    let i = next();
    let f = p.step("e-stop", &cmd(i, Command::EmergencyStop));
    assert_eq!(f[0], ack(i));
    assert!(is_log(&f[1], LogLevel::Warn, "emergency stop"));
    assert_eq!(p.step_events(), [HILRIG_EVENT_EMERGENCY_STOP]);
    let i = next();
    assert_eq!(
        p.step("arm latched", &cmd(i, Command::Arm)),
        [nack(i, NackReason::EstopLatched)]
    );
    let i = next();
    assert_eq!(
        p.step("e-stop again", &cmd(i, Command::EmergencyStop)),
        [ack(i)]
    );
    seq += 1;
    t_us += 4_000;
    p.step(
        "imu latched",
        &imu(seq, t_us, [0; 3], accel_tilted(0.0, g_counts)),
    );
    let i = next();
    let f = p.step("clear", &cmd(i, Command::ClearEmergencyStop));
    assert!(is_log(&f[1], LogLevel::Info, "emergency stop cleared"));
    assert_eq!(p.step_events(), [HILRIG_EVENT_EMERGENCY_STOP_CLEARED]);
    let i = next();
    assert_eq!(
        p.step("clear again", &cmd(i, Command::ClearEmergencyStop)),
        [ack(i)]
    );
    assert!(p.step_events().is_empty());

    // Failsafe: armed, then silence longer than the timeout.
    let i = next();
    p.step("arm 2", &cmd(i, Command::Arm));
    for _ in 0..3 {
        seq += 1;
        t_us += 4_000;
        p.advance_ms(4);
        p.step(
            "imu 2",
            &imu(seq, t_us, [5, -5, 0], accel_tilted(0.02, g_counts)),
        );
    }
    p.advance_ms(100);
    assert!(p.step("silence at the timeout", &[]).is_empty());
    p.advance_ms(1);
    let f = p.step("silence past the timeout", &[]);
    assert!(is_log(&f[0], LogLevel::Warn, "failsafe"));
    assert_eq!(p.step_events(), [HILRIG_EVENT_FAILSAFE]);
    // SAFETY: a failsafe event.
    assert_eq!(
        unsafe { p.last_event(HILRIG_EVENT_FAILSAFE).data.failsafe.timeout_ms },
        100
    );
    seq += 1;
    t_us += 150_000;
    let f = p.step("imu after failsafe", &imu(seq, t_us, [0; 3], [0, 0, 4096]));
    let BoardFrame::Actuators(a) = &f[0] else {
        panic!("{f:?}")
    };
    assert!(a.status.has(Status::FAILSAFE) && !a.status.has(Status::ARMED));
    // SAFETY: an IMU event.
    assert_eq!(
        unsafe { p.last_event(HILRIG_EVENT_IMU).data.imu.dt_s },
        0.0,
        "gap"
    );

    // A failsafe found by a late sample: the trip and the sample in one poll loop.
    let i = next();
    p.step("arm 3", &cmd(i, Command::Arm));
    p.advance_ms(150);
    seq += 1;
    t_us += 4_000;
    let f = p.step("late sample", &imu(seq, t_us, [0; 3], [0, 0, 4096]));
    assert!(is_log(&f[0], LogLevel::Warn, "failsafe"));
    assert_eq!(p.step_events(), [HILRIG_EVENT_FAILSAFE, HILRIG_EVENT_IMU]);

    // Damaged bytes: a command with a bad CRC, garbage, an oversize run, a lone delimiter.
    let i = next();
    let mut bad = cmd(i, Command::Arm);
    bad[2] ^= 0x40;
    assert!(p.step("bad crc", &bad).is_empty());
    assert!(
        p.step("garbage", &[0x07, 0x33, 0x01, 0x00, 0x00])
            .is_empty()
    );
    let mut long = vec![0x55u8; 150];
    long.push(0);
    assert!(p.step("oversize", &long).is_empty());
    assert!(p.sdk.stats().crc_errors >= 1);

    // Non-finite and out-of-range parameters: refused, naming the parameter.
    let i = next();
    let nan_clf = ClfParams {
        alpha: f32::NAN,
        ..defaults::clf()
    };
    assert_eq!(
        p.step("nan clf", &cmd(i, Command::SetClf(nan_clf))),
        [nack(i, NackReason::InvalidParameter(ParamId::ClfAlpha))]
    );
    let i = next();
    let nan_vehicle = VehicleParams {
        kappa2: f32::INFINITY,
        ..defaults::vehicle()
    };
    assert_eq!(
        p.step("inf vehicle", &cmd(i, Command::SetVehicle(nan_vehicle))),
        [nack(i, NackReason::InvalidParameter(ParamId::Kappa2))]
    );
    let i = next();
    let nan_est = EstimatorConfig {
        gain: f32::NAN,
        ..est
    };
    assert_eq!(
        p.step("nan estimator", &cmd(i, Command::SetEstimator(nan_est))),
        [nack(
            i,
            NackReason::InvalidParameter(ParamId::EstimatorGain)
        )]
    );
    let i = next();
    let mut pid = defaults::pid();
    pid.kd1[2] = f32::NAN;
    assert_eq!(
        p.step("nan pid", &cmd(i, Command::SetPid(pid))),
        [nack(i, NackReason::InvalidParameter(ParamId::PidKd1))]
    );
    let i = next();
    p.step(
        "bad scale",
        &cmd(
            i,
            Command::SetSensorScale(SensorScale {
                gyro_dps: 0,
                accel_g: 8,
            }),
        ),
    );
    let i = next();
    p.step(
        "bad failsafe",
        &cmd(i, Command::SetFailsafe { timeout_ms: 0 }),
    );
    assert!(
        p.step_events().is_empty(),
        "a refused command is not reported"
    );

    // What an armed board refuses.
    let i = next();
    p.step("arm 4", &cmd(i, Command::Arm));
    for (name, command) in [
        ("vehicle armed", Command::SetVehicle(vehicle)),
        ("scale armed", Command::SetSensorScale(scale)),
        ("estimator armed", Command::SetEstimator(est)),
    ] {
        let i = next();
        assert_eq!(p.step(name, &cmd(i, command)), [nack(i, NackReason::Armed)]);
    }
    let i = next();
    assert_eq!(
        p.step(
            "failsafe armed",
            &cmd(i, Command::SetFailsafe { timeout_ms: 200 })
        ),
        [ack(i)]
    );

    // Truth mode: State frames, a wrong-kind Imu, a non-finite state, re-arm, reset.
    let i = next();
    p.step("disarm", &cmd(i, Command::Disarm));
    assert_eq!(p.step_events(), [HILRIG_EVENT_DISARM]);
    let truth = EstimatorConfig {
        mode: EstimatorMode::Truth,
        gain: 0.1,
    };
    let i = next();
    p.step("truth", &cmd(i, Command::SetEstimator(truth)));
    let i = next();
    p.step("arm truth", &cmd(i, Command::Arm));
    let q = [0.995, 0.0998, 0.0, 0.0];
    for k in 0..10 {
        seq += 1;
        t_us += 4_000;
        p.advance_ms(4);
        let f = p.step("state", &state(seq, t_us, q, [0.3, -0.1, 0.05]));
        let BoardFrame::Actuators(a) = &f[0] else {
            panic!("{f:?}")
        };
        assert!(a.status.has(Status::TRUTH | Status::ARMED));
        // SAFETY: a state event.
        let e = unsafe { p.last_event(HILRIG_EVENT_STATE).data.state };
        assert_eq!((e.seq, e.q), (seq, q));
        assert_eq!(e.dt_s, if k == 0 { 0.0 } else { 0.004 });
    }
    seq += 1;
    let f = p.step("imu in truth mode", &imu(seq, t_us, [0; 3], [0, 0, 4096]));
    assert!(is_log(&f[0], LogLevel::Warn, "ignoring"));
    seq += 1;
    t_us += 4_000;
    p.advance_ms(4);
    let f = p.step(
        "nan state",
        &state(seq, t_us, [f32::NAN, 0.0, 0.0, 0.0], [0.0; 3]),
    );
    assert!(is_log(&f[0], LogLevel::Error, "non-finite"));
    let BoardFrame::Actuators(a) = &f[1] else {
        panic!("{f:?}")
    };
    assert!(a.status.has(Status::NON_FINITE) && !a.status.has(Status::ARMED));
    assert_eq!(
        p.step_events(),
        [HILRIG_EVENT_NON_FINITE],
        "the state itself is not reported"
    );
    seq += 1;
    t_us += 4_000;
    let f = p.step(
        "nan state again",
        &state(seq, t_us, [0.0; 4], [f32::INFINITY, 0.0, 0.0]),
    );
    assert_eq!(f.len(), 1, "no second log line while disarmed");
    let i = next();
    p.step("arm after nan", &cmd(i, Command::Arm));
    for _ in 0..3 {
        seq += 1;
        t_us += 4_000;
        p.advance_ms(4);
        p.step("state 2", &state(seq, t_us, q, [0.0; 3]));
    }
    let i = next();
    p.step("reset", &cmd(i, Command::Reset));
    assert_eq!(p.step_events(), [HILRIG_EVENT_RESET]);
    seq += 1;
    t_us += 4_000;
    p.step("state after reset", &state(seq, t_us, q, [0.0; 3]));
    // SAFETY: a state event.
    assert_eq!(
        unsafe { p.last_event(HILRIG_EVENT_STATE).data.state.dt_s },
        0.0
    );

    // Back to the IMU, and a ping at the end for the handshake after a mode change.
    let i = next();
    p.step("imu mode", &cmd(i, Command::SetEstimator(est)));
    let i = next();
    p.step("ping 2", &cmd(i, Command::Ping));
    assert_eq!(p.sdk.stats().unanswered_samples, 0);
}
