//! Frames from the host to the board: sensor samples, the true state, and commands with
//! their parameters.

use serde::{Deserialize, Serialize};

use super::fixed;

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
    /// with a [`BoardFrame::Controller`](super::board::BoardFrame::Controller), then `Ack`; `Nack(UnknownController)` on a board
    /// without one.
    DescribeController,
    /// Version 2. Describe parameter `index` (from 0) of the board's own controller: answered
    /// with a [`BoardFrame::Param`](super::board::BoardFrame::Param), then `Ack`; `Nack(UnknownParam(index))` past the last.
    DescribeParam(u8),
    /// Version 2. Set parameter `index` of the board's own controller. Refused with
    /// `Nack(UnknownParam(index))` or `Nack(ParamOutOfRange(index))` (a value outside the
    /// announced range, or not finite); nothing changes then.
    SetParam {
        /// Which parameter, as [`ParamInfo::index`](super::board::ParamInfo::index).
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

    /// Bit in [`Hello::controllers`](super::board::Hello::controllers).
    pub const fn bit(self) -> u8 {
        1 << (self as u8)
    }

    pub(super) fn from_bits(bits: u8) -> Option<Self> {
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
