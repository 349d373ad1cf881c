//! The types and constants of the C interface (`include/hilrig.h` is generated from this file and
//! `lib.rs`).
#![allow(non_camel_case_types)]

/// Success.
pub const HILRIG_OK: i32 = 0;
/// A pointer argument was NULL.
pub const HILRIG_ERR_NULL: i32 = -1;
/// The board storage was not set up by `hilrig_init` (or was overwritten).
pub const HILRIG_ERR_NOT_INITIALISED: i32 = -2;
/// `hilrig_reply` with no sample event waiting for its answer.
pub const HILRIG_ERR_NO_SAMPLE: i32 = -3;
/// An argument is out of range (board kind, controller set, log level).
pub const HILRIG_ERR_INVALID: i32 = -4;
/// The board storage is not aligned to 8 bytes.
pub const HILRIG_ERR_MISALIGNED: i32 = -5;
/// The transmit buffer had no room for the frame; it was dropped and counted.
pub const HILRIG_ERR_TX_FULL: i32 = -6;

/// 64-bit words of `hilrig_board_t`.
pub const HILRIG_BOARD_WORDS: usize = 256;

/// Bytes the receive ring holds (5.5 ms of a 921 600 baud link): call `hilrig_poll` at least
/// this often, or `hilrig_rx_push` starts dropping.
pub const HILRIG_RX_CAPACITY: usize = 512;

/// Bytes of encoded frames the transmit buffer holds (ten `Actuators` frames): call
/// `hilrig_tx_take` after every `hilrig_poll` loop, or frames are dropped.
pub const HILRIG_TX_CAPACITY: usize = 480;

/// Longest `hilrig_log` text in bytes; longer text is cut (at a UTF-8 character boundary).
pub const HILRIG_LOG_TEXT_MAX: usize = 64;

/// Controller index 0 (`clf`) in `hilrig_info_t.controllers` and the status byte.
pub const HILRIG_CONTROLLER_CLF: u8 = 0;
/// Controller index 1 (`clf-no-attenuation`).
pub const HILRIG_CONTROLLER_CLF_NO_ATTENUATION: u8 = 1;
/// Controller index 2 (`pid`).
pub const HILRIG_CONTROLLER_PID: u8 = 2;
/// Controller index 3 (`board`): the board's own law, whatever it is (`--controller board`).
pub const HILRIG_CONTROLLER_BOARD: u8 = 3;

/// Estimator mode 0: the board estimates attitude from `HILRIG_EVENT_IMU` samples.
pub const HILRIG_ESTIMATOR_IMU: u8 = 0;
/// Estimator mode 1 (truth): the host sends the true state as `HILRIG_EVENT_STATE` samples.
pub const HILRIG_ESTIMATOR_TRUTH: u8 = 1;

/// Storage for one board, allocated by the caller (it may be `static`). Opaque: only the
/// `hilrig_*` functions touch it. Set it up with `hilrig_init` before anything else.
#[repr(C)]
pub struct hilrig_board_t {
    /// Do not read or write.
    pub opaque: [u64; HILRIG_BOARD_WORDS],
}

/// Who the board is, for the `Hello` frame.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct hilrig_info_t {
    /// 0 virtual, 1 qemu, 2 stm32.
    pub board_kind: u8,
    /// Firmware version, major, minor, patch.
    pub firmware_version: [u8; 3],
    /// First 32 bits of the firmware's git commit, 0 when unknown.
    pub build_hash: u32,
    /// Controllers offered, bit i = controller index i (`1u << HILRIG_CONTROLLER_PID`, ...).
    /// At least one, bits 0-2 only. The board boots with the lowest one.
    pub controllers: u8,
}

/// What `hilrig_poll` reports.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum hilrig_event_kind_t {
    /// Nothing (`hilrig_poll` returned false).
    HILRIG_EVENT_NONE = 0,
    /// An IMU sample (`data.imu`): run the estimator and controller, then `hilrig_reply`.
    HILRIG_EVENT_IMU = 1,
    /// The true state (`data.state`, truth mode): run the controller, then `hilrig_reply`.
    HILRIG_EVENT_STATE = 2,
    /// Armed: reset integrators and adaptive estimates, outputs follow the replies.
    HILRIG_EVENT_ARM = 3,
    /// Disarmed by the host: outputs at `hilrig_pwm_stop`.
    HILRIG_EVENT_DISARM = 4,
    /// Emergency stop: disarmed, and `Arm` is refused until the host clears it.
    HILRIG_EVENT_EMERGENCY_STOP = 5,
    /// The emergency stop latch was released (still disarmed).
    HILRIG_EVENT_EMERGENCY_STOP_CLEARED = 6,
    /// Reset: disarmed; forget the attitude estimate, integrators and adaptive estimates.
    HILRIG_EVENT_RESET = 7,
    /// Disarmed by the link timeout (`data.failsafe.timeout_ms` without a valid sample).
    HILRIG_EVENT_FAILSAFE = 8,
    /// Disarmed because a number in a sample or a reply was NaN or infinite: reset the
    /// estimator and controllers, they may hold it.
    HILRIG_EVENT_NON_FINITE = 9,
    /// The host selected a controller (`data.controller`); start it from a clean state.
    HILRIG_EVENT_SELECT_CONTROLLER = 10,
    /// New CLF parameters (`data.clf`), already checked.
    HILRIG_EVENT_SET_CLF = 11,
    /// New PID gains (`data.pid`), already checked.
    HILRIG_EVENT_SET_PID = 12,
    /// New vehicle (`data.vehicle`), already checked; the board is disarmed and the stop PWM
    /// may have moved.
    HILRIG_EVENT_SET_VEHICLE = 13,
    /// New IMU full scale (`data.sensor_scale`); the SI fields of IMU events use it.
    HILRIG_EVENT_SET_SENSOR_SCALE = 14,
    /// New estimator configuration (`data.estimator`); a mode change forgets the estimate.
    HILRIG_EVENT_SET_ESTIMATOR = 15,
    /// New failsafe timeout (`data.failsafe`).
    HILRIG_EVENT_SET_FAILSAFE = 16,
}

/// One IMU sample: raw counts and the same in SI units.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_imu_t {
    /// Control period index (wrapping); the reply answers it.
    pub seq: u16,
    /// Host time, µs (wrapping).
    pub t_us: u32,
    /// Angular rate, counts of the gyro full scale.
    pub gyro_counts: [i16; 3],
    /// Specific force, counts of the accelerometer full scale.
    pub accel_counts: [i16; 3],
    /// Angular rate, rad/s, body axes.
    pub gyro_rad_s: [f32; 3],
    /// Specific force, m/s² (+9.81 on z when level and still).
    pub accel_m_s2: [f32; 3],
    /// Seconds since the previous sample; 0 for a first sample (after boot, `Reset`, an
    /// estimator mode change, time that did not advance, or a gap over 100 ms): do not
    /// integrate or differentiate across it.
    pub dt_s: f32,
}

/// The true state (truth mode).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_state_t {
    /// Control period index (wrapping).
    pub seq: u16,
    /// Host time, µs (wrapping).
    pub t_us: u32,
    /// Attitude quaternion w, x, y, z, body to world (finite: a non-finite state is answered
    /// by the SDK and reported as `HILRIG_EVENT_NON_FINITE` instead).
    pub q: [f32; 4],
    /// Body angular rate, rad/s.
    pub omega_rad_s: [f32; 3],
    /// As `hilrig_imu_t.dt_s`.
    pub dt_s: f32,
}

/// Parameters of the CLF controllers.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_clf_t {
    /// α.
    pub alpha: f32,
    /// β.
    pub beta: f32,
    /// δ.
    pub delta: f32,
    /// Γ diagonal.
    pub gamma: [f32; 3],
    /// Λ diagonal (0: no adaptation).
    pub lambda: [f32; 3],
    /// Form of ρ⁻¹: 0 printed `δ|r0+1| + |Ω|`, 1 grouped `δ(|r0+1| + |Ω|)`.
    pub rho: u8,
}

/// Gains of the cascaded PID, SI units.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_pid_t {
    /// Rate loop proportional gain.
    pub kp1: [f32; 3],
    /// Rate loop integral gain.
    pub ki1: [f32; 3],
    /// Rate loop derivative gain.
    pub kd1: [f32; 3],
    /// Angle loop proportional gain.
    pub kp2: [f32; 3],
    /// Angle loop integral gain.
    pub ki2: [f32; 3],
}

/// The vehicle and its PWM law.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_vehicle_t {
    /// Principal moments of inertia, kg·m².
    pub inertia_kg_m2: [f32; 3],
    /// Mass, kg.
    pub mass_kg: f32,
    /// Arm length (rotor to centre), m.
    pub arm_m: f32,
    /// Thrust coefficient, N/rpm².
    pub kappa1: f32,
    /// Yaw torque coefficient, N·m/rpm².
    pub kappa2: f32,
    /// Slowest rotor speed, rpm.
    pub rpm_min: f32,
    /// Fastest rotor speed, rpm.
    pub rpm_max: f32,
    /// PWM law: duty % = pwm_slope · rpm + pwm_intercept.
    pub pwm_slope: f32,
    /// PWM law intercept, % duty.
    pub pwm_intercept: f32,
    /// The stop PWM of this law (duty at 0 rpm, fraction of 65535), what `hilrig_pwm_stop`
    /// now returns.
    pub pwm_stop: u16,
}

/// IMU full scale: ±32768 counts = ± full scale.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct hilrig_sensor_scale_t {
    /// Gyro full scale, °/s.
    pub gyro_dps: u16,
    /// Accelerometer full scale, g.
    pub accel_g: u8,
}

/// Estimator configuration.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_estimator_t {
    /// `HILRIG_ESTIMATOR_IMU` or `HILRIG_ESTIMATOR_TRUTH`.
    pub mode: u8,
    /// Filter gain, rad/s (Madgwick's β on the Rust board; use as you see fit).
    pub gain: f32,
}

/// Failsafe timeout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct hilrig_failsafe_t {
    /// Milliseconds without a valid sample after which an armed board disarms.
    pub timeout_ms: u16,
}

/// The event's data; which member is meaningful depends on `hilrig_event_t.kind`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union hilrig_event_data_t {
    /// `HILRIG_EVENT_IMU`.
    pub imu: hilrig_imu_t,
    /// `HILRIG_EVENT_STATE`.
    pub state: hilrig_state_t,
    /// `HILRIG_EVENT_SELECT_CONTROLLER`: controller index.
    pub controller: u8,
    /// `HILRIG_EVENT_SET_CLF`.
    pub clf: hilrig_clf_t,
    /// `HILRIG_EVENT_SET_PID`.
    pub pid: hilrig_pid_t,
    /// `HILRIG_EVENT_SET_VEHICLE`.
    pub vehicle: hilrig_vehicle_t,
    /// `HILRIG_EVENT_SET_SENSOR_SCALE`.
    pub sensor_scale: hilrig_sensor_scale_t,
    /// `HILRIG_EVENT_SET_ESTIMATOR`.
    pub estimator: hilrig_estimator_t,
    /// `HILRIG_EVENT_SET_FAILSAFE` and `HILRIG_EVENT_FAILSAFE`.
    pub failsafe: hilrig_failsafe_t,
}

/// One event from `hilrig_poll`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct hilrig_event_t {
    /// What happened; selects the member of `data`.
    pub kind: hilrig_event_kind_t,
    /// Its data (all zero for events without data).
    pub data: hilrig_event_data_t,
}

/// The answer to the last sample event.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct hilrig_reply_t {
    /// Motor commands 1-4, duty as a fraction of 65535 (ignored while disarmed: the SDK sends
    /// the stop PWM).
    pub pwm: [u16; 4],
    /// Commanded body torque, N·m (sent as 0 while disarmed).
    pub torque_nm: [f32; 3],
    /// Disturbance estimate, N·m, or 0 (sent as 0 while disarmed).
    pub dhat_nm: [f32; 3],
    /// Attitude estimate w, x, y, z (either hemisphere).
    pub q_est: [f32; 4],
    /// CPU cycles of the control step, saturating; 0 when not measured.
    pub cycles: u16,
    /// At least one motor command was clamped.
    pub saturated: bool,
}

/// Counters, all wrapping at 2³².
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct hilrig_stats_t {
    /// Frames received intact.
    pub frames_ok: u32,
    /// Frames dropped: bad CRC, bad COBS, oversize, unknown kind, other version, malformed.
    pub frames_bad: u32,
    /// Of those, CRC mismatches.
    pub crc_errors: u32,
    /// Bytes `hilrig_rx_push` refused because the receive ring was full.
    pub rx_dropped_bytes: u32,
    /// Frames not sent because the transmit buffer was full.
    pub tx_dropped_frames: u32,
    /// Sample events not answered by `hilrig_reply` before the next `hilrig_poll` (the SDK
    /// answered them with the stop PWM).
    pub unanswered_samples: u32,
    /// Samples of the kind the estimator mode does not use (answered, not reported).
    pub ignored_samples: u32,
}
