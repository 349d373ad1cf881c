//! The hilrig trial core: everything a trial is, without the devices it runs on.
//!
//! - [`config`]: a trial's settings as a user writes them (TOML, JSON, flags) and the checked
//!   [`config::TrialSpec`]; [`vehicle`]: a calibrated vehicle profile.
//! - [`engine`]: one trial — handshake, configuration, arm, the control periods as named steps,
//!   disarm, metrics — over a [`link::Link`] and a [`clock::Clock`].
//! - [`session`]: the host's side of the protocol conversation (framing, commands, Acks).
//! - [`faults`]: seeded link-fault injection; [`abort`]: why a trial ended early, typed.
//!
//! No serial port, socket, process or file is opened here: those are `rig-host`'s. The in-process
//! link ([`link::InProcessLink`]) runs `firmware_core`'s board behind the same bytes.

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod abort;
pub mod clock;
pub mod config;
pub mod engine;
pub mod faults;
pub mod link;
pub mod session;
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
        c.motors.time_constant_s = tau;
    }
    c.actuator_model = if spec.ideal_actuators {
        plant_model::ActuatorModel::Ideal
    } else {
        plant_model::ActuatorModel::Realistic
    };
    c
}
