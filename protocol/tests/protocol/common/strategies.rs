//! proptest strategies for every frame. Floats come from arbitrary bit patterns (NaN, ±∞,
//! subnormals included): the codec must carry them bit-exactly.
//!
//! The `*_variant` functions are exhaustive matches: adding a variant to a frame enum breaks the
//! build here until a strategy (and a coverage index) exists for it.

use proptest::prelude::*;
use protocol::*;

pub fn f32_bits() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn f32x3() -> impl Strategy<Value = [f32; 3]> {
    prop::array::uniform3(f32_bits())
}

pub fn imu() -> impl Strategy<Value = Imu> {
    (
        any::<u16>(),
        any::<u32>(),
        any::<[i16; 3]>(),
        any::<[i16; 3]>(),
    )
        .prop_map(|(seq, t_us, gyro, accel)| Imu {
            seq,
            t_us,
            gyro,
            accel,
        })
}

pub fn state() -> impl Strategy<Value = State> {
    (
        any::<u16>(),
        any::<u32>(),
        prop::array::uniform4(f32_bits()),
        f32x3(),
    )
        .prop_map(|(seq, t_us, q, omega_rad_s)| State {
            seq,
            t_us,
            q,
            omega_rad_s,
        })
}

pub fn controller_kind() -> impl Strategy<Value = ControllerKind> {
    prop::sample::select(ControllerKind::ALL.to_vec())
}

fn clf() -> impl Strategy<Value = ClfParams> {
    (
        prop::array::uniform3(f32_bits()),
        f32x3(),
        f32x3(),
        prop_oneof![Just(RhoForm::Printed), Just(RhoForm::Grouped)],
    )
        .prop_map(|([alpha, beta, delta], gamma, lambda, rho)| ClfParams {
            alpha,
            beta,
            delta,
            gamma,
            lambda,
            rho,
        })
}

fn pid() -> impl Strategy<Value = PidParams> {
    (f32x3(), f32x3(), f32x3(), f32x3(), f32x3()).prop_map(|(kp1, ki1, kd1, kp2, ki2)| PidParams {
        kp1,
        ki1,
        kd1,
        kp2,
        ki2,
    })
}

fn vehicle() -> impl Strategy<Value = VehicleParams> {
    (f32x3(), prop::array::uniform8(f32_bits())).prop_map(|(inertia_kg_m2, v)| VehicleParams {
        inertia_kg_m2,
        mass_kg: v[0],
        arm_m: v[1],
        kappa1: v[2],
        kappa2: v[3],
        rpm_min: v[4],
        rpm_max: v[5],
        pwm_slope: v[6],
        pwm_intercept: v[7],
    })
}

pub fn command() -> BoxedStrategy<Command> {
    prop_oneof![
        Just(Command::Ping),
        Just(Command::Arm),
        Just(Command::Disarm),
        Just(Command::EmergencyStop),
        Just(Command::ClearEmergencyStop),
        Just(Command::Reset),
        controller_kind().prop_map(Command::SelectController),
        clf().prop_map(Command::SetClf),
        pid().prop_map(Command::SetPid),
        vehicle().prop_map(Command::SetVehicle),
        (any::<u16>(), any::<u8>()).prop_map(|(gyro_dps, accel_g)| {
            Command::SetSensorScale(SensorScale { gyro_dps, accel_g })
        }),
        (
            prop_oneof![Just(EstimatorMode::Madgwick), Just(EstimatorMode::Truth)],
            f32_bits()
        )
            .prop_map(|(mode, gain)| Command::SetEstimator(EstimatorConfig { mode, gain })),
        any::<u16>().prop_map(|timeout_ms| Command::SetFailsafe { timeout_ms }),
        Just(Command::DescribeController),
        any::<u8>().prop_map(Command::DescribeParam),
        (any::<u8>(), f32_bits()).prop_map(|(index, value)| Command::SetParam { index, value }),
    ]
    .boxed()
}

pub const COMMAND_VARIANTS: usize = 16;
pub fn command_variant(c: &Command) -> usize {
    match c {
        Command::Ping => 0,
        Command::Arm => 1,
        Command::Disarm => 2,
        Command::EmergencyStop => 3,
        Command::ClearEmergencyStop => 4,
        Command::Reset => 5,
        Command::SelectController(_) => 6,
        Command::SetClf(_) => 7,
        Command::SetPid(_) => 8,
        Command::SetVehicle(_) => 9,
        Command::SetSensorScale(_) => 10,
        Command::SetEstimator(_) => 11,
        Command::SetFailsafe { .. } => 12,
        Command::DescribeController => 13,
        Command::DescribeParam(_) => 14,
        Command::SetParam { .. } => 15,
    }
}

pub fn host_frame() -> BoxedStrategy<HostFrame> {
    prop_oneof![
        imu().prop_map(HostFrame::Imu),
        state().prop_map(HostFrame::State),
        (any::<u16>(), command())
            .prop_map(|(id, command)| HostFrame::Command(CommandFrame { id, command })),
    ]
    .boxed()
}

pub const HOST_VARIANTS: usize = 3;
pub fn host_variant(f: &HostFrame) -> usize {
    match f {
        HostFrame::Imu(_) => 0,
        HostFrame::State(_) => 1,
        HostFrame::Command(_) => 2,
    }
}

pub fn actuators() -> impl Strategy<Value = Actuators> {
    (
        any::<u16>(),
        any::<[u16; 4]>(),
        any::<u8>(),
        f32x3(),
        f32x3(),
        any::<[i16; 3]>(),
        any::<u16>(),
    )
        .prop_map(
            |(seq, pwm, status, torque_nm, dhat_nm, q, cycles)| Actuators {
                seq,
                pwm,
                status: Status(status),
                torque_nm,
                dhat_nm,
                q_est: QuatVec(q),
                cycles,
            },
        )
}

/// Every `ParamId`, in declaration (= wire) order.
pub const PARAM_IDS: [ParamId; 23] = [
    ParamId::ClfAlpha,
    ParamId::ClfBeta,
    ParamId::ClfDelta,
    ParamId::ClfGamma,
    ParamId::ClfLambda,
    ParamId::PidKp1,
    ParamId::PidKi1,
    ParamId::PidKd1,
    ParamId::PidKp2,
    ParamId::PidKi2,
    ParamId::Inertia,
    ParamId::Mass,
    ParamId::Arm,
    ParamId::Kappa1,
    ParamId::Kappa2,
    ParamId::RpmMin,
    ParamId::RpmMax,
    ParamId::PwmSlope,
    ParamId::PwmIntercept,
    ParamId::GyroScale,
    ParamId::AccelScale,
    ParamId::EstimatorGain,
    ParamId::FailsafeTimeout,
];

/// Breaks the build when `ParamId` grows, so `PARAM_IDS` is updated with it.
pub fn param_index(p: ParamId) -> usize {
    use ParamId::*;
    match p {
        ClfAlpha => 0,
        ClfBeta => 1,
        ClfDelta => 2,
        ClfGamma => 3,
        ClfLambda => 4,
        PidKp1 => 5,
        PidKi1 => 6,
        PidKd1 => 7,
        PidKp2 => 8,
        PidKi2 => 9,
        Inertia => 10,
        Mass => 11,
        Arm => 12,
        Kappa1 => 13,
        Kappa2 => 14,
        RpmMin => 15,
        RpmMax => 16,
        PwmSlope => 17,
        PwmIntercept => 18,
        GyroScale => 19,
        AccelScale => 20,
        EstimatorGain => 21,
        FailsafeTimeout => 22,
    }
}

pub fn nack_reason() -> impl Strategy<Value = NackReason> {
    prop_oneof![
        prop::sample::select(PARAM_IDS.to_vec()).prop_map(NackReason::InvalidParameter),
        Just(NackReason::UnknownController),
        Just(NackReason::EstopLatched),
        Just(NackReason::Armed),
        any::<u8>().prop_map(NackReason::UnknownParam),
        any::<u8>().prop_map(NackReason::ParamOutOfRange),
        Just(NackReason::NotReady),
    ]
}

pub const NACK_VARIANTS: usize = 7;
pub fn nack_variant(r: &NackReason) -> usize {
    match r {
        NackReason::InvalidParameter(_) => 0,
        NackReason::UnknownController => 1,
        NackReason::EstopLatched => 2,
        NackReason::Armed => 3,
        NackReason::UnknownParam(_) => 4,
        NackReason::ParamOutOfRange(_) => 5,
        NackReason::NotReady => 6,
    }
}

pub fn hello() -> impl Strategy<Value = Hello> {
    (
        any::<u8>(),
        any::<[u8; 3]>(),
        any::<u32>(),
        prop_oneof![
            Just(BoardKind::Virtual),
            Just(BoardKind::Qemu),
            Just(BoardKind::Stm32)
        ],
        any::<u8>(),
    )
        .prop_map(
            |(protocol_version, firmware_version, build_hash, board, controllers)| Hello {
                protocol_version,
                firmware_version,
                build_hash,
                board,
                controllers,
            },
        )
}

pub fn log() -> impl Strategy<Value = Log> {
    (
        prop_oneof![
            Just(LogLevel::Info),
            Just(LogLevel::Warn),
            Just(LogLevel::Error)
        ],
        // Longer than LOG_TEXT_MAX and multi-byte characters, so truncation is exercised.
        "\\PC{0,80}",
    )
        .prop_map(|(level, text)| Log::new(level, &text))
}

pub fn board_frame() -> BoxedStrategy<BoardFrame> {
    prop_oneof![
        actuators().prop_map(BoardFrame::Actuators),
        any::<u16>().prop_map(|id| BoardFrame::Ack { id }),
        (any::<u16>(), nack_reason()).prop_map(|(id, reason)| BoardFrame::Nack { id, reason }),
        hello().prop_map(BoardFrame::Hello),
        log().prop_map(BoardFrame::Log),
        controller_info().prop_map(BoardFrame::Controller),
        param_info().prop_map(BoardFrame::Param),
    ]
    .boxed()
}

/// Names longer than NAME_MAX and multi-byte characters, so truncation is exercised.
fn controller_info() -> impl Strategy<Value = ControllerInfo> {
    ("\\PC{0,24}", any::<u8>()).prop_map(|(name, params)| ControllerInfo {
        name: short_string(&name),
        params,
    })
}

fn param_info() -> impl Strategy<Value = ParamInfo> {
    (
        any::<u8>(),
        "\\PC{0,24}",
        "\\PC{0,12}",
        prop::array::uniform4(f32_bits()),
    )
        .prop_map(
            |(index, name, unit, [min, max, default, value])| ParamInfo {
                index,
                name: short_string(&name),
                unit: short_string(&unit),
                min,
                max,
                default,
                value,
            },
        )
}

pub const BOARD_VARIANTS: usize = 7;
pub fn board_variant(f: &BoardFrame) -> usize {
    match f {
        BoardFrame::Actuators(_) => 0,
        BoardFrame::Ack { .. } => 1,
        BoardFrame::Nack { .. } => 2,
        BoardFrame::Hello(_) => 3,
        BoardFrame::Log(_) => 4,
        BoardFrame::Controller(_) => 5,
        BoardFrame::Param(_) => 6,
    }
}
