//! The frames. Host → board: [`HostFrame`]; board → host: [`BoardFrame`].
//!
//! Bodies are postcard. The two frames sent every control period ([`Imu`] and [`Actuators`]) use
//! fixed-width little-endian integers instead of postcard's varints, so their size on the wire
//! does not depend on the data: the link budget is a constant, not a distribution.

use serde::{Deserialize, Serialize};

use crate::codec::{DecodeError, WireFrame};

/// Fixed-width little-endian encodings for postcard (which would otherwise use varints).
mod fixed {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub mod u16le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &u16, s: S) -> Result<S::Ok, S::Error> {
            v.to_le_bytes().serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u16, D::Error> {
            <[u8; 2]>::deserialize(d).map(u16::from_le_bytes)
        }
    }
    pub mod u32le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &u32, s: S) -> Result<S::Ok, S::Error> {
            v.to_le_bytes().serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
            <[u8; 4]>::deserialize(d).map(u32::from_le_bytes)
        }
    }
    pub mod i16x3le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &[i16; 3], s: S) -> Result<S::Ok, S::Error> {
            v.map(i16::to_le_bytes).serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[i16; 3], D::Error> {
            <[[u8; 2]; 3]>::deserialize(d).map(|a| a.map(i16::from_le_bytes))
        }
    }
    pub mod u16x4le {
        use super::*;
        pub fn serialize<S: Serializer>(v: &[u16; 4], s: S) -> Result<S::Ok, S::Error> {
            v.map(u16::to_le_bytes).serialize(s)
        }
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u16; 4], D::Error> {
            <[[u8; 2]; 4]>::deserialize(d).map(|a| a.map(u16::from_le_bytes))
        }
    }
}

/// Frame kinds: the low five bits of the header byte.
#[allow(missing_docs)]
pub mod kind {
    pub const IMU: u8 = 0x01;
    pub const STATE: u8 = 0x02;
    pub const COMMAND: u8 = 0x03;
    pub const ACTUATORS: u8 = 0x11;
    pub const ACK: u8 = 0x12;
    pub const NACK: u8 = 0x13;
    pub const HELLO: u8 = 0x14;
    pub const LOG: u8 = 0x15;
    pub const CONTROLLER: u8 = 0x16;
    pub const PARAM: u8 = 0x17;
}

// ---------------------------------------------------------------------------------------------
// host → board

/// One IMU sample, as a real sensor would deliver it: raw signed 16-bit counts.
///
/// Counts are scaled by the full scale the board was configured with ([`SensorScale`]).
/// Axes are body axes (x forward, y left, z up; the accelerometer reads +1 g on z when level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Imu {
    /// Control period index, wrapping; the answer carries the same number.
    #[serde(with = "fixed::u16le")]
    pub seq: u16,
    /// Simulation time in microseconds, wrapping after 71 minutes; the board takes dt from it.
    #[serde(with = "fixed::u32le")]
    pub t_us: u32,
    /// Angular rate, counts.
    #[serde(with = "fixed::i16x3le")]
    pub gyro: [i16; 3],
    /// Specific force, counts.
    #[serde(with = "fixed::i16x3le")]
    pub accel: [i16; 3],
}

/// The true state, for trials that bypass the board's estimator (`--estimator truth`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Control period index, wrapping.
    #[serde(with = "fixed::u16le")]
    pub seq: u16,
    /// Simulation time in microseconds, wrapping.
    #[serde(with = "fixed::u32le")]
    pub t_us: u32,
    /// Attitude quaternion, scalar first, body → world.
    pub q: [f32; 4],
    /// Body angular rate, rad/s.
    pub omega_rad_s: [f32; 3],
}

/// A command with the identifier its `Ack`/`Nack` will carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandFrame {
    /// Chosen by the host; echoed in the answer.
    pub id: u16,
    /// What to do.
    pub command: Command,
}

/// Everything the host can ask of a board besides flying.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// Answered with `Ack` and a `Hello`.
    Ping,
    /// Arm: outputs follow the controller. Refused while the emergency stop is latched.
    Arm,
    /// Disarm: the stop PWM (the PWM law at 0 rpm) on every output.
    Disarm,
    /// Disarm at once and latch until [`Command::ClearEmergencyStop`].
    EmergencyStop,
    /// Unlatch the emergency stop (the board stays disarmed until `Arm`).
    ClearEmergencyStop,
    /// Reset estimator, integrators and the adaptive estimate; disarm.
    Reset,
    /// Select the running controller.
    SelectController(ControllerKind),
    /// Parameters of `clf` and `clf-no-attenuation`.
    SetClf(ClfParams),
    /// Parameters of `pid`.
    SetPid(PidParams),
    /// The vehicle and its actuators as the board models them (mixer and PWM law).
    SetVehicle(VehicleParams),
    /// Full scale of the IMU counts.
    SetSensorScale(SensorScale),
    /// Which estimator feeds the controller.
    SetEstimator(EstimatorConfig),
    /// Disarm after this long without a valid `Imu`/`State` frame.
    SetFailsafe {
        /// Timeout, ms (1–1000).
        timeout_ms: u16,
    },
    /// Version 2. Describe the board's own controller ([`ControllerKind::Board`]): answered
    /// with a [`BoardFrame::Controller`], then `Ack`; `Nack(UnknownController)` on a board
    /// without one.
    DescribeController,
    /// Version 2. Describe parameter `index` (from 0) of the board's own controller: answered
    /// with a [`BoardFrame::Param`], then `Ack`; `Nack(UnknownParam(index))` past the last.
    DescribeParam(u8),
    /// Version 2. Set parameter `index` of the board's own controller. Refused with
    /// `Nack(UnknownParam(index))` or `Nack(ParamOutOfRange(index))` (a value outside the
    /// announced range, or not finite); nothing changes then.
    SetParam {
        /// Which parameter, as [`ParamInfo::index`].
        index: u8,
        /// Its new value, in the announced unit.
        value: f32,
    },
}

/// The controllers a board offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum ControllerKind {
    /// CLF-based robust adaptive controller (paper eq. 5–7, 17–20).
    Clf = 0,
    /// The same with ρ ≡ 0 (no disturbance attenuation).
    ClfNoAttenuation = 1,
    /// Cascaded PID (paper eq. 23).
    Pid = 2,
    /// The board's own control law: a user's controller, whatever it is. Added after the first
    /// boards were written; a board that does not offer it never receives it, so those boards
    /// are unchanged.
    Board = 3,
}

impl ControllerKind {
    /// Every kind, in wire order.
    pub const ALL: [ControllerKind; 4] =
        [Self::Clf, Self::ClfNoAttenuation, Self::Pid, Self::Board];

    /// The paper's three controllers (what the rig's own firmware implements).
    pub const PAPER: [ControllerKind; 3] = [Self::Clf, Self::ClfNoAttenuation, Self::Pid];

    /// The name used in configuration files, the CLI and the API.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Clf => "clf",
            Self::ClfNoAttenuation => "clf-no-attenuation",
            Self::Pid => "pid",
            Self::Board => "board",
        }
    }

    /// Inverse of [`ControllerKind::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Bit in [`Hello::controllers`].
    pub const fn bit(self) -> u8 {
        1 << (self as u8)
    }

    fn from_bits(bits: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u8 == bits)
    }
}

/// Which form of ρ⁻¹ the `clf` controller uses (eq. 5–7; docs/controller.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RhoForm {
    /// `ρ⁻¹ = δ|r0 + 1| + ‖Ω‖`, as printed in the paper.
    Printed,
    /// `ρ⁻¹ = δ(|r0 + 1| + ‖Ω‖)`.
    Grouped,
}

/// Parameters of the CLF controllers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClfParams {
    /// α of eq. 17.
    pub alpha: f32,
    /// β of eq. 17.
    pub beta: f32,
    /// δ of ρ⁻¹.
    pub delta: f32,
    /// Γ = diag(gamma) of eq. 17.
    pub gamma: [f32; 3],
    /// Λ = diag(lambda) of eq. 20; zero turns adaptation off.
    pub lambda: [f32; 3],
    /// Which ρ⁻¹.
    pub rho: RhoForm,
}

/// Parameters of the cascaded PID (eq. 23), SI units (rad, rad/s, N·m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidParams {
    /// Inner (rate) loop proportional gain.
    pub kp1: [f32; 3],
    /// Inner loop integral gain.
    pub ki1: [f32; 3],
    /// Inner loop derivative gain.
    pub kd1: [f32; 3],
    /// Outer (angle) loop proportional gain.
    pub kp2: [f32; 3],
    /// Outer loop integral gain.
    pub ki2: [f32; 3],
}

/// The vehicle as the board's controller and mixer see it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleParams {
    /// Principal moments of inertia, kg·m².
    pub inertia_kg_m2: [f32; 3],
    /// Mass, kg (hover thrust).
    pub mass_kg: f32,
    /// Arm length, m.
    pub arm_m: f32,
    /// Thrust coefficient κ1, N/rpm².
    pub kappa1: f32,
    /// Yaw-torque coefficient κ2, N·m/rpm².
    pub kappa2: f32,
    /// Slowest commanded rotor speed, rpm.
    pub rpm_min: f32,
    /// Fastest commanded rotor speed, rpm.
    pub rpm_max: f32,
    /// PWM law slope, % duty per rpm (eq. 22).
    pub pwm_slope: f32,
    /// PWM law intercept, % duty (eq. 22).
    pub pwm_intercept: f32,
}

/// Full scale of the IMU's raw counts (±32768 counts = ± full scale).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorScale {
    /// Gyro full scale, degrees per second (e.g. 2000).
    pub gyro_dps: u16,
    /// Accelerometer full scale, g (e.g. 16).
    pub accel_g: u8,
}

/// Which estimator feeds the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EstimatorMode {
    /// Madgwick filter on `Imu` frames.
    Madgwick,
    /// The host's `State` frames, used as they are.
    Truth,
}

/// Estimator selection and its gain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimatorConfig {
    /// Which estimator.
    pub mode: EstimatorMode,
    /// Madgwick's β (rad/s); ignored in truth mode.
    pub gain: f32,
}

/// A frame from the host.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum HostFrame {
    /// IMU sample.
    Imu(Imu),
    /// True state.
    State(State),
    /// Command.
    Command(CommandFrame),
}

// ---------------------------------------------------------------------------------------------
// board → host

/// Status bits of an [`Actuators`] frame. Bits 6–7 hold the running [`ControllerKind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Status(pub u8);

impl Status {
    /// Outputs follow the controller.
    pub const ARMED: u8 = 1 << 0;
    /// Disarmed by the link timeout since the last arm.
    pub const FAILSAFE: u8 = 1 << 1;
    /// At least one rotor command was clamped this period.
    pub const SATURATED: u8 = 1 << 2;
    /// Emergency stop latched.
    pub const ESTOP_LATCHED: u8 = 1 << 3;
    /// Disarmed because a non-finite number appeared in the board's state.
    pub const NON_FINITE: u8 = 1 << 4;
    /// The estimator is in truth mode.
    pub const TRUTH: u8 = 1 << 5;
    const CONTROLLER_SHIFT: u8 = 6;

    /// Status from flag bits and the running controller.
    pub const fn new(flags: u8, controller: ControllerKind) -> Self {
        Self((flags & 0x3f) | ((controller as u8) << Self::CONTROLLER_SHIFT))
    }
    /// Whether every bit of `flag` is set.
    pub const fn has(self, flag: u8) -> bool {
        self.0 & flag == flag
    }
    /// The running controller, if the bits name one.
    pub fn controller(self) -> Option<ControllerKind> {
        ControllerKind::from_bits(self.0 >> Self::CONTROLLER_SHIFT)
    }
}

/// The board's answer to one `Imu`/`State` frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Actuators {
    /// The sequence number of the frame this answers.
    #[serde(with = "fixed::u16le")]
    pub seq: u16,
    /// PWM commands, motors 1–4: duty as a fraction of 65535 (the paper's `Pw` is 100× this).
    #[serde(with = "fixed::u16x4le")]
    pub pwm: [u16; 4],
    /// Status bits.
    pub status: Status,
    /// Commanded body torque τ, N·m.
    pub torque_nm: [f32; 3],
    /// Adaptive disturbance estimate d̂, N·m.
    pub dhat_nm: [f32; 3],
    /// Estimated attitude (see [`QuatVec`]).
    pub q_est: QuatVec,
    /// CPU cycles of the control step, saturating; 0 where the board cannot measure.
    #[serde(with = "fixed::u16le")]
    pub cycles: u16,
}

/// A unit quaternion in the r0 ≤ 0 hemisphere, sent as its vector part in 1/32767 units.
///
/// The scalar part is implied: `r0 = −sqrt(1 − |r|²)`. Resolution 3e-5, about 0.004°.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct QuatVec(#[serde(with = "fixed::i16x3le")] pub [i16; 3]);

impl QuatVec {
    /// Quantise `q` (scalar first), flipping it into the r0 ≤ 0 hemisphere first.
    pub fn from_quat(q: [f32; 4]) -> Self {
        let sign = if q[0] > 0.0 { -1.0 } else { 1.0 };
        let quant = |x: f32| {
            // `f32::round` lives in std; libm's is the same round-half-away-from-zero.
            let v = libm::roundf(x * sign * 32767.0);
            v.clamp(-32767.0, 32767.0) as i16
        };
        Self([quant(q[1]), quant(q[2]), quant(q[3])])
    }

    /// The quaternion, scalar first, r0 ≤ 0.
    pub fn to_quat(self) -> [f32; 4] {
        let r = self.0.map(|c| f32::from(c) / 32767.0);
        let n2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
        let r0 = -sqrt_f32((1.0 - n2).max(0.0));
        [r0, r[0], r[1], r[2]]
    }
}

/// Square root without std (Newton iterations from a bit-level guess; exact to f32 rounding for
/// the values a unit quaternion produces).
fn sqrt_f32(x: f32) -> f32 {
    if x <= 0.0 {
        return 0.0;
    }
    let mut y = f32::from_bits((x.to_bits() >> 1) + 0x1fbd_1df5);
    for _ in 0..4 {
        y = 0.5 * (y + x / y);
    }
    y
}

/// Which board answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoardKind {
    /// `firmware/virtual` on the host.
    Virtual,
    /// The STM32 image under QEMU.
    Qemu,
    /// The STM32 image on a physical board.
    Stm32,
}

impl BoardKind {
    /// Lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Virtual => "virtual",
            Self::Qemu => "qemu",
            Self::Stm32 => "stm32",
        }
    }
}

/// Sent at boot and in answer to `Ping`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// [`crate::PROTOCOL_VERSION`] of the firmware.
    pub protocol_version: u8,
    /// Firmware version, major.minor.patch.
    pub firmware_version: [u8; 3],
    /// First 32 bits of the firmware's build hash (git commit), 0 when unknown.
    pub build_hash: u32,
    /// Which board.
    pub board: BoardKind,
    /// Bit set of [`ControllerKind::bit`].
    pub controllers: u8,
}

impl Hello {
    /// The controllers this board offers.
    pub fn offers(&self, kind: ControllerKind) -> bool {
        self.controllers & kind.bit() != 0
    }
}

/// Which parameter a `Nack` refuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum ParamId {
    ClfAlpha,
    ClfBeta,
    ClfDelta,
    ClfGamma,
    ClfLambda,
    PidKp1,
    PidKi1,
    PidKd1,
    PidKp2,
    PidKi2,
    Inertia,
    Mass,
    Arm,
    Kappa1,
    Kappa2,
    RpmMin,
    RpmMax,
    PwmSlope,
    PwmIntercept,
    GyroScale,
    AccelScale,
    EstimatorGain,
    FailsafeTimeout,
}

impl ParamId {
    /// The parameter's name in configuration files.
    pub const fn name(self) -> &'static str {
        match self {
            Self::ClfAlpha => "alpha",
            Self::ClfBeta => "beta",
            Self::ClfDelta => "delta",
            Self::ClfGamma => "gamma",
            Self::ClfLambda => "lambda",
            Self::PidKp1 => "kp1",
            Self::PidKi1 => "ki1",
            Self::PidKd1 => "kd1",
            Self::PidKp2 => "kp2",
            Self::PidKi2 => "ki2",
            Self::Inertia => "inertia_kg_m2",
            Self::Mass => "mass_kg",
            Self::Arm => "arm_m",
            Self::Kappa1 => "kappa1",
            Self::Kappa2 => "kappa2",
            Self::RpmMin => "rpm_min",
            Self::RpmMax => "rpm_max",
            Self::PwmSlope => "pwm_slope",
            Self::PwmIntercept => "pwm_intercept",
            Self::GyroScale => "gyro_dps",
            Self::AccelScale => "accel_g",
            Self::EstimatorGain => "estimator_gain",
            Self::FailsafeTimeout => "failsafe_timeout_ms",
        }
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum NackReason {
    /// A parameter was non-finite or out of range; nothing was changed.
    InvalidParameter(ParamId),
    /// The board does not offer that controller.
    UnknownController,
    /// `Arm` while the emergency stop is latched.
    EstopLatched,
    /// The command cannot be applied while armed (disarm first).
    Armed,
    /// Version 2: the board's own controller has no parameter of this index.
    UnknownParam(u8),
    /// Version 2: the value is not finite or outside the parameter's announced range.
    ParamOutOfRange(u8),
}

/// Severity of a [`Log`] line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum LogLevel {
    Info,
    Warn,
    Error,
}

/// Longest [`Log`] text, bytes.
pub const LOG_TEXT_MAX: usize = 64;

/// A short line of text from the board (events: failsafe, emergency stop, non-finite state).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Log {
    /// Severity.
    pub level: LogLevel,
    /// The text, truncated at a character boundary to [`LOG_TEXT_MAX`] bytes.
    pub text: heapless::String<LOG_TEXT_MAX>,
}

/// `text` truncated at a character boundary to `N` bytes.
pub fn short_string<const N: usize>(text: &str) -> heapless::String<N> {
    let mut s = heapless::String::new();
    for c in text.chars() {
        if s.push(c).is_err() {
            break;
        }
    }
    s
}

impl Log {
    /// A log line, truncated to fit.
    pub fn new(level: LogLevel, text: &str) -> Self {
        Self {
            level,
            text: short_string(text),
        }
    }
}

/// Longest controller or parameter name, bytes.
pub const NAME_MAX: usize = 16;
/// Longest unit, bytes.
pub const UNIT_MAX: usize = 8;

/// Version 2: the board's own controller, in answer to [`Command::DescribeController`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerInfo {
    /// Its name (for the operator: the rig still selects it as `board`).
    pub name: heapless::String<NAME_MAX>,
    /// How many parameters it has; [`Command::DescribeParam`] takes 0 to `params − 1`.
    pub params: u8,
}

/// Version 2: one parameter of the board's own controller, in answer to
/// [`Command::DescribeParam`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamInfo {
    /// Its index, as [`Command::SetParam`] names it.
    pub index: u8,
    /// Its name, as a trial's `params` table and `--param NAME=VALUE` name it (lower case,
    /// digits and `_`).
    pub name: heapless::String<NAME_MAX>,
    /// Its unit (`rad/s`, `N·m`, empty when dimensionless).
    pub unit: heapless::String<UNIT_MAX>,
    /// Smallest value the board accepts.
    pub min: f32,
    /// Largest value the board accepts.
    pub max: f32,
    /// The value it starts with.
    pub default: f32,
    /// The value it has now.
    pub value: f32,
}

/// A frame from a board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum BoardFrame {
    /// Answer to one `Imu`/`State` frame.
    Actuators(Actuators),
    /// Command accepted.
    Ack {
        /// The command's id.
        id: u16,
    },
    /// Command refused; nothing changed.
    Nack {
        /// The command's id.
        id: u16,
        /// Why.
        reason: NackReason,
    },
    /// Boot or ping answer.
    Hello(Hello),
    /// Text.
    Log(Log),
    /// Version 2: the board's own controller.
    Controller(ControllerInfo),
    /// Version 2: one of its parameters.
    Param(ParamInfo),
}

// ---------------------------------------------------------------------------------------------
// header kinds ↔ bodies

/// Serialize `body` into `out`, postcard.
fn put<T: Serialize>(body: &T, out: &mut [u8]) -> Result<usize, postcard::Error> {
    postcard::to_slice(body, out).map(|s| s.len())
}

/// Deserialize a whole body: trailing bytes are an error, as a short body is.
fn take<'a, T: Deserialize<'a>>(body: &'a [u8]) -> Result<T, DecodeError> {
    match postcard::take_from_bytes(body) {
        Ok((v, [])) => Ok(v),
        _ => Err(DecodeError::Malformed),
    }
}

#[derive(Serialize, Deserialize)]
struct AckBody {
    id: u16,
}
#[derive(Serialize, Deserialize)]
struct NackBody {
    id: u16,
    reason: NackReason,
}

impl WireFrame for HostFrame {
    fn kind(&self) -> u8 {
        match self {
            Self::Imu(_) => kind::IMU,
            Self::State(_) => kind::STATE,
            Self::Command(_) => kind::COMMAND,
        }
    }
    fn encode_body(&self, out: &mut [u8]) -> Result<usize, postcard::Error> {
        match self {
            Self::Imu(f) => put(f, out),
            Self::State(f) => put(f, out),
            Self::Command(f) => put(f, out),
        }
    }
    fn decode_body(k: u8, body: &[u8]) -> Result<Self, DecodeError> {
        match k {
            kind::IMU => take(body).map(Self::Imu),
            kind::STATE => take(body).map(Self::State),
            kind::COMMAND => take(body).map(Self::Command),
            other => Err(DecodeError::UnknownKind(other)),
        }
    }
}

impl WireFrame for BoardFrame {
    fn kind(&self) -> u8 {
        match self {
            Self::Actuators(_) => kind::ACTUATORS,
            Self::Ack { .. } => kind::ACK,
            Self::Nack { .. } => kind::NACK,
            Self::Hello(_) => kind::HELLO,
            Self::Log(_) => kind::LOG,
            Self::Controller(_) => kind::CONTROLLER,
            Self::Param(_) => kind::PARAM,
        }
    }
    fn encode_body(&self, out: &mut [u8]) -> Result<usize, postcard::Error> {
        match self {
            Self::Actuators(f) => put(f, out),
            Self::Ack { id } => put(&AckBody { id: *id }, out),
            Self::Nack { id, reason } => put(
                &NackBody {
                    id: *id,
                    reason: *reason,
                },
                out,
            ),
            Self::Hello(f) => put(f, out),
            Self::Log(f) => put(f, out),
            Self::Controller(f) => put(f, out),
            Self::Param(f) => put(f, out),
        }
    }
    fn decode_body(k: u8, body: &[u8]) -> Result<Self, DecodeError> {
        match k {
            kind::ACTUATORS => take(body).map(Self::Actuators),
            kind::ACK => take::<AckBody>(body).map(|b| Self::Ack { id: b.id }),
            kind::NACK => take::<NackBody>(body).map(|b| Self::Nack {
                id: b.id,
                reason: b.reason,
            }),
            kind::HELLO => take(body).map(Self::Hello),
            kind::LOG => take(body).map(Self::Log),
            kind::CONTROLLER => take(body).map(Self::Controller),
            kind::PARAM => take(body).map(Self::Param),
            other => Err(DecodeError::UnknownKind(other)),
        }
    }
}
