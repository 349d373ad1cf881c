#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod disturbances;
mod error;
mod events;
mod math;
mod metrics;
mod plant;
mod scenario;
mod sensors;
mod vehicle;

pub use error::ConfigError;
pub use events::{Axis, Event, EventProblem, ImuSensor, MotorOffset, Schedule};
pub use math::{
    Q_HOVER, Quat, Vec3, attitude_error_deg, euler_zyx_deg, quat_from_axis_angle, quat_mul,
    quat_norm, rotate_body_to_world,
};
pub use metrics::{CRASH_TILT_DEG, Metrics, MetricsAccumulator, SETTLE_BAND_DEG};
pub use plant::{ActuatorInput, ActuatorModel, Plant, PlantConfig, StepInfo, Truth};
pub use scenario::{
    InitialAttitude, PRESET_AFTER_ONSET_S, PRESET_ONSET_S, PRESETS, Scenario, ScheduleError,
    UnknownPreset, random_attitude,
};
pub use sensors::{ImuSample, STANDARD_GRAVITY_M_S2, SensorParams};
pub use vehicle::{Frame, Mixer, MotorParams, PwmLaw, VehicleParams, pwm_offset_torque_at_hover};
