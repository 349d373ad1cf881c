//! Wire sizes are part of the contract: the link budget of issue 2.
use protocol::*;

fn wire_len<F: WireFrame>(f: &F) -> usize {
    let mut buf = [0u8; MAX_WIRE];
    encode(f, &mut buf).expect("every frame fits MAX_WIRE")
}

#[test]
fn imu_frame_fits_24_bytes_whatever_the_data() {
    for v in [0i16, 1, -1, 127, i16::MIN, i16::MAX] {
        let f = HostFrame::Imu(Imu {
            seq: u16::MAX,
            t_us: u32::MAX,
            gyro: [v; 3],
            accel: [v; 3],
        });
        assert_eq!(wire_len(&f), 23, "value {v}");
    }
}

#[test]
fn actuators_frame_fits_48_bytes_whatever_the_data() {
    for v in [0.0f32, f32::MAX, f32::NAN] {
        let f = BoardFrame::Actuators(Actuators {
            seq: u16::MAX,
            pwm: [u16::MAX; 4],
            status: Status(0xff),
            torque_nm: [v; 3],
            dhat_nm: [v; 3],
            q_est: QuatVec([i16::MIN; 3]),
            cycles: u16::MAX,
        });
        assert_eq!(wire_len(&f), 48);
    }
}

#[test]
fn every_command_fits_max_wire() {
    let cmd = Command::SetPid(PidParams {
        kp1: [f32::MAX; 3],
        ki1: [1.0; 3],
        kd1: [1.0; 3],
        kp2: [1.0; 3],
        ki2: [1.0; 3],
    });
    let n = wire_len(&HostFrame::Command(CommandFrame {
        id: u16::MAX,
        command: cmd,
    }));
    assert!(n <= MAX_WIRE, "{n}");
    let log = BoardFrame::Log(Log::new(LogLevel::Error, &"x".repeat(200)));
    assert!(wire_len(&log) <= MAX_WIRE);
}

/// Shortest and longest wire length of every frame type and command: the README's tables.
#[test]
fn wire_lengths_match_the_readme_tables() {
    let cmd =
        |id: u16, command: Command| wire_len(&HostFrame::Command(CommandFrame { id, command }));
    // Each command at its smallest (id 0, varints 0) and largest (id and varints at u16::MAX).
    let f = 1.0f32;
    let clf = ClfParams {
        alpha: f,
        beta: f,
        delta: f,
        gamma: [f; 3],
        lambda: [f; 3],
        rho: RhoForm::Grouped,
    };
    let pid = PidParams {
        kp1: [f; 3],
        ki1: [f; 3],
        kd1: [f; 3],
        kp2: [f; 3],
        ki2: [f; 3],
    };
    let vehicle = VehicleParams {
        inertia_kg_m2: [f; 3],
        mass_kg: f,
        arm_m: f,
        kappa1: f,
        kappa2: f,
        rpm_min: f,
        rpm_max: f,
        pwm_slope: f,
        pwm_intercept: f,
    };
    let est = EstimatorConfig {
        mode: EstimatorMode::Truth,
        gain: f,
    };
    let scale = |v: u16| {
        Command::SetSensorScale(SensorScale {
            gyro_dps: v,
            accel_g: u8::MAX,
        })
    };
    let commands: [(Command, Command, usize, usize); 13] = [
        (Command::Ping, Command::Ping, 7, 9),
        (Command::Arm, Command::Arm, 7, 9),
        (Command::Disarm, Command::Disarm, 7, 9),
        (Command::EmergencyStop, Command::EmergencyStop, 7, 9),
        (
            Command::ClearEmergencyStop,
            Command::ClearEmergencyStop,
            7,
            9,
        ),
        (Command::Reset, Command::Reset, 7, 9),
        (
            Command::SelectController(ControllerKind::Clf),
            Command::SelectController(ControllerKind::Pid),
            8,
            10,
        ),
        (Command::SetClf(clf), Command::SetClf(clf), 44, 46),
        (Command::SetPid(pid), Command::SetPid(pid), 67, 69),
        (
            Command::SetVehicle(vehicle),
            Command::SetVehicle(vehicle),
            51,
            53,
        ),
        (scale(0), scale(u16::MAX), 9, 13),
        (
            Command::SetEstimator(est),
            Command::SetEstimator(est),
            12,
            14,
        ),
        (
            Command::SetFailsafe { timeout_ms: 0 },
            Command::SetFailsafe {
                timeout_ms: u16::MAX,
            },
            8,
            12,
        ),
    ];
    for (small, large, min, max) in commands {
        assert_eq!(cmd(0, small), min, "{small:?}");
        assert_eq!(cmd(u16::MAX, large), max, "{large:?}");
    }

    assert_eq!(wire_len(&BoardFrame::Ack { id: 0 }), 6);
    assert_eq!(wire_len(&BoardFrame::Ack { id: u16::MAX }), 8);
    let nack = |id, reason| wire_len(&BoardFrame::Nack { id, reason });
    assert_eq!(nack(0, NackReason::Armed), 7);
    assert_eq!(
        nack(
            u16::MAX,
            NackReason::InvalidParameter(ParamId::FailsafeTimeout)
        ),
        10
    );
    let hello = |build_hash| {
        wire_len(&BoardFrame::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: [255; 3],
            build_hash,
            board: BoardKind::Stm32,
            controllers: 0xff,
        }))
    };
    assert_eq!(hello(0), 12);
    assert_eq!(hello(u32::MAX), 16);
    assert_eq!(wire_len(&BoardFrame::Log(Log::new(LogLevel::Info, ""))), 7);
    let full = "é".repeat(LOG_TEXT_MAX / 2);
    assert_eq!(
        wire_len(&BoardFrame::Log(Log::new(LogLevel::Error, &full))),
        71
    );
}
