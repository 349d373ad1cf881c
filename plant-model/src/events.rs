//! Disturbance and fault events: the serde form of a schedule, and its validation.

use serde::{Deserialize, Serialize};

use crate::math::Vec3;

mod validate;

/// A schedule: the events of one trial, in any order. Torque events add up; the rest may not
/// overlap where two of them would fight over the same motor, sensor axis or turbulence state.
pub type Schedule = Vec<Event>;

/// A PWM duty offset on one motor.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorOffset {
    /// Motor number as in the paper, 1..=4.
    pub motor: u8,
    /// Added to the board's duty (percentage points; the paper's ΔPw).
    pub delta_pct: f64,
}

/// Which IMU triad a sensor fault hits.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImuSensor {
    /// The gyroscope.
    Gyro,
    /// The accelerometer.
    Accel,
}

/// A body axis.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Axis {
    /// Body x (roll).
    X,
    /// Body y (pitch).
    Y,
    /// Body z (yaw).
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        match self {
            Self::X => 0,
            Self::Y => 1,
            Self::Z => 2,
        }
    }
}

/// One scheduled disturbance or fault. Times are trial time in seconds from the start (not from
/// the onset). In TOML, `kind = "torque-pulse"` and so on.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Event {
    /// Rectangular body-torque pulse.
    TorquePulse {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s), > 0.
        #[serde(alias = "duration_secs")]
        duration_s: f64,
        /// Torque, body axes (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        torque_body_nm: Vec3,
    },
    /// Body torque from `start_s` to the end of the trial.
    TorqueStep {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Torque, body axes (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        torque_body_nm: Vec3,
    },
    /// Constant body torque over a window (default: the whole trial), e.g. a CG offset.
    TorqueConstant {
        /// Start (s), default 0.
        #[serde(default)]
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s); absent = to the end.
        #[serde(default)]
        #[serde(alias = "duration_secs")]
        duration_s: Option<f64>,
        /// Torque, body axes (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        torque_body_nm: Vec3,
    },
    /// Torque rising linearly from 0 at `start_s` to `torque_body_nm` after `duration_s`,
    /// then held to the end.
    TorqueRamp {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Rise time (s), > 0.
        #[serde(alias = "duration_secs")]
        duration_s: f64,
        /// Final torque, body axes (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        torque_body_nm: Vec3,
    },
    /// `amplitude · sin(2π f (t − start) + phase)` over a window (default: to the end).
    TorqueSine {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s); absent = to the end.
        #[serde(default)]
        #[serde(alias = "duration_secs")]
        duration_s: Option<f64>,
        /// Amplitude per body axis (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        amplitude_body_nm: Vec3,
        /// Frequency (Hz), > 0.
        frequency_hz: f64,
        /// Phase at `start_s` (rad).
        #[serde(default)]
        phase_rad: f64,
    },
    /// The paper's pseudo-disturbance: duty offsets added to the board's PWM on chosen motors.
    /// Under the ideal actuator model it becomes the body torque the offsets give at hover.
    PwmOffset {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s), > 0.
        #[serde(alias = "duration_secs")]
        duration_s: f64,
        /// One entry per motor, each motor at most once.
        offsets: Vec<MotorOffset>,
    },
    /// Turbulence torque: per axis a first-order Gauss–Markov process (the Dryden form for a
    /// single gust component, `H(s) = σ·sqrt(2T)/(1 + T s)` with `T = L/V`), seeded, held over
    /// each control period.
    Turbulence {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s); absent = to the end.
        #[serde(default)]
        #[serde(alias = "duration_secs")]
        duration_s: Option<f64>,
        /// RMS torque per body axis (N·m).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        rms_torque_body_nm: Vec3,
        /// Correlation time `T = L/V` (s), > 0.
        #[serde(alias = "correlation_time_secs")]
        correlation_time_s: f64,
    },
    /// From `start_s` on, one rotor gives only a fraction of its thrust and drag torque.
    MotorLoss {
        /// Motor number, 1..=4.
        motor: u8,
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Fraction of thrust left, in [0, 1); default 0 (rotor gone).
        #[serde(default)]
        remaining_thrust_fraction: f64,
    },
    /// A gyro bias that appears at `start_s` and stays.
    GyroBiasStep {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Added bias per axis (dps).
        #[cfg_attr(feature = "openapi", schema(value_type = [f64; 3]))]
        bias_dps: Vec3,
    },
    /// Extra white noise on the gyro and/or accelerometer, per sample.
    NoiseBurst {
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s), > 0.
        #[serde(alias = "duration_secs")]
        duration_s: f64,
        /// Gyro noise standard deviation per sample (dps).
        #[serde(default)]
        gyro_std_dps: f64,
        /// Accelerometer noise standard deviation per sample (mg).
        #[serde(default)]
        accel_std_mg: f64,
    },
    /// One sensor axis keeps repeating its reading from `start_s`.
    StuckAxis {
        /// Gyro or accelerometer.
        sensor: ImuSensor,
        /// The axis.
        axis: Axis,
        /// Start (s).
        #[serde(alias = "start_secs")]
        start_s: f64,
        /// Length (s); absent = to the end.
        #[serde(default)]
        #[serde(alias = "duration_secs")]
        duration_s: Option<f64>,
    },
}

/// Why an event was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EventProblem {
    /// NaN or infinity.
    #[error("{field} = {value} is not finite")]
    NotFinite {
        /// Field name.
        field: String,
        /// Value found.
        value: f64,
    },
    /// Negative where >= 0 is required.
    #[error("{field} = {value} must be >= 0")]
    Negative {
        /// Field name.
        field: String,
        /// Value found.
        value: f64,
    },
    /// Zero or negative where > 0 is required.
    #[error("{field} = {value} must be > 0")]
    NotPositive {
        /// Field name.
        field: String,
        /// Value found.
        value: f64,
    },
    /// Beyond what a bench rig can mean (a torque of 1e308 N·m, a bias of a million °/s).
    #[error("{field} = {value} is beyond ±{limit} {unit}, the most this rig models")]
    OutOfRange {
        /// Field name.
        field: String,
        /// Value found.
        value: f64,
        /// The largest magnitude allowed.
        limit: f64,
        /// Its unit.
        unit: &'static str,
    },
    /// Motor number not in 1..=4.
    #[error("motor {motor} is out of range 1..=4")]
    MotorOutOfRange {
        /// Motor number found.
        motor: u8,
    },
    /// The same motor twice in one event.
    #[error("motor {motor} is listed twice")]
    DuplicateMotor {
        /// Motor number.
        motor: u8,
    },
    /// Begins after the trial is over.
    #[error("starts at {start_s} s, after the trial ends at {end_s} s")]
    StartsAfterEnd {
        /// Event start (s).
        start_s: f64,
        /// Trial end (s).
        end_s: f64,
    },
    /// Overlaps an event it may not overlap.
    #[error("overlaps event {other} ({other_kind}) on the same {what}")]
    Overlaps {
        /// 1-based number of the other event.
        other: usize,
        /// Kind of the other event.
        other_kind: &'static str,
        /// What both act on ("motor 2", "gyro axis x", "turbulence state").
        what: String,
    },
    /// Anything else.
    #[error("{field}: {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// Explanation.
        reason: String,
    },
}

/// Events whose times are closer than this are taken as touching, not overlapping.
pub(crate) const TIME_EPS_S: f64 = 1e-9;

impl Event {
    /// The `kind` tag, as written in TOML.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::TorquePulse { .. } => "torque-pulse",
            Self::TorqueStep { .. } => "torque-step",
            Self::TorqueConstant { .. } => "torque-constant",
            Self::TorqueRamp { .. } => "torque-ramp",
            Self::TorqueSine { .. } => "torque-sine",
            Self::PwmOffset { .. } => "pwm-offset",
            Self::Turbulence { .. } => "turbulence",
            Self::MotorLoss { .. } => "motor-loss",
            Self::GyroBiasStep { .. } => "gyro-bias-step",
            Self::NoiseBurst { .. } => "noise-burst",
            Self::StuckAxis { .. } => "stuck-axis",
        }
    }

    /// The same event, `by` seconds later (an event injected mid-trial: its `start_s` counts
    /// from the moment it is injected).
    pub fn delayed(&self, by: f64) -> Self {
        let mut e = self.clone();
        match &mut e {
            Self::TorquePulse { start_s, .. }
            | Self::TorqueStep { start_s, .. }
            | Self::TorqueConstant { start_s, .. }
            | Self::TorqueRamp { start_s, .. }
            | Self::TorqueSine { start_s, .. }
            | Self::PwmOffset { start_s, .. }
            | Self::Turbulence { start_s, .. }
            | Self::MotorLoss { start_s, .. }
            | Self::GyroBiasStep { start_s, .. }
            | Self::NoiseBurst { start_s, .. }
            | Self::StuckAxis { start_s, .. } => *start_s += by,
        }
        e
    }

    /// `[start, end)` in trial seconds; `end` is infinite for events that last to the end.
    pub fn window(&self) -> (f64, f64) {
        let open =
            |start: f64, duration: Option<f64>| (start, start + duration.unwrap_or(f64::INFINITY));
        match *self {
            Self::TorquePulse {
                start_s,
                duration_s,
                ..
            }
            | Self::PwmOffset {
                start_s,
                duration_s,
                ..
            }
            | Self::NoiseBurst {
                start_s,
                duration_s,
                ..
            } => (start_s, start_s + duration_s),
            Self::TorqueConstant {
                start_s,
                duration_s,
                ..
            }
            | Self::TorqueSine {
                start_s,
                duration_s,
                ..
            }
            | Self::Turbulence {
                start_s,
                duration_s,
                ..
            }
            | Self::StuckAxis {
                start_s,
                duration_s,
                ..
            } => open(start_s, duration_s),
            Self::TorqueStep { start_s, .. }
            | Self::TorqueRamp { start_s, .. }
            | Self::MotorLoss { start_s, .. }
            | Self::GyroBiasStep { start_s, .. } => (start_s, f64::INFINITY),
        }
    }

    /// Whether the event acts at trial time `t_s`.
    #[inline]
    pub fn active_at(&self, t_s: f64) -> bool {
        let (start, end) = self.window();
        t_s + TIME_EPS_S >= start && t_s + TIME_EPS_S < end
    }

    /// What this event holds exclusively, for the overlap check: motors (bit mask), a sensor
    /// axis, or the turbulence state.
    fn resources(&self) -> Resources {
        match self {
            Self::PwmOffset { offsets, .. } => {
                Resources::PwmMotors(offsets.iter().fold(0u8, |mask, o| {
                    mask | (1u8 << (o.motor.saturating_sub(1) & 7))
                }))
            }
            Self::MotorLoss { motor, .. } => Resources::LossMotor(*motor),
            Self::StuckAxis { sensor, axis, .. } => Resources::SensorAxis(*sensor, *axis),
            Self::Turbulence { .. } => Resources::Turbulence,
            _ => Resources::None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Resources {
    None,
    PwmMotors(u8),
    LossMotor(u8),
    SensorAxis(ImuSensor, Axis),
    Turbulence,
}

/// What `a` and `b` would both act on, if they may not share it.
fn clash(a: Resources, b: Resources) -> Option<String> {
    match (a, b) {
        (Resources::PwmMotors(x), Resources::PwmMotors(y)) if x & y != 0 => {
            let motor = (x & y).trailing_zeros() + 1;
            Some(format!("motor {motor}"))
        }
        (Resources::LossMotor(x), Resources::LossMotor(y)) if x == y => Some(format!("motor {x}")),
        (Resources::SensorAxis(s, a), Resources::SensorAxis(t, b)) if s == t && a == b => {
            let name = if s == ImuSensor::Gyro {
                "gyro"
            } else {
                "accel"
            };
            Some(format!("{name} axis {}", ["x", "y", "z"][a.index()]))
        }
        (Resources::Turbulence, Resources::Turbulence) => Some("turbulence state".into()),
        _ => None,
    }
}

/// For event `index` (0-based) of `events`, the first earlier event it must not overlap.
pub(crate) fn overlap(events: &[Event], index: usize) -> Option<EventProblem> {
    let event = events.get(index)?;
    let (s1, e1) = event.window();
    events[..index].iter().enumerate().find_map(|(j, other)| {
        let what = clash(event.resources(), other.resources())?;
        let (s2, e2) = other.window();
        let overlapping = s1 + TIME_EPS_S < e2 && s2 + TIME_EPS_S < e1;
        overlapping.then(|| EventProblem::Overlaps {
            other: j + 1,
            other_kind: other.kind(),
            what,
        })
    })
}
