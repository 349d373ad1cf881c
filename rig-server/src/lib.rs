#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod abort;
pub mod affinity;
pub mod batch;
pub mod boards;
pub mod catalog;
pub mod config;
pub mod engine;
pub mod faults;
pub mod flash;
pub mod link;
pub mod pacing;
pub mod progress;
pub mod qemu;
pub mod server;
pub mod session;
pub mod trial;
pub mod vehicle;

/// The rig's version, recorded in every archive.
pub const RIG_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The plant for a trial spec.
pub fn plant_config(spec: &config::TrialSpec) -> plant_model::PlantConfig {
    let mut c = plant_model::PlantConfig {
        scenario: spec.scenario.clone(),
        ..plant_model::PlantConfig::default()
    };
    c.sensors = match spec.sensors {
        config::SensorPreset::Ideal => plant_model::SensorParams::ideal(),
        config::SensorPreset::Realistic => plant_model::SensorParams::realistic(),
    };
    if let Some(v) = &spec.vehicle {
        v.apply(&mut c);
    }
    // The trial's own lag wins over the profile's.
    if let Some(tau) = spec.motor_time_constant_s {
        c.motors.time_constant_secs = tau;
    }
    c.actuator_model = if spec.ideal_actuators {
        plant_model::ActuatorModel::Ideal
    } else {
        plant_model::ActuatorModel::Realistic
    };
    c
}
