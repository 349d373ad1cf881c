//! Trial configuration: one raw serde struct (TOML file, JSON body of `POST /api/trials`, CLI
//! flags over it), converted once into the checked [`TrialSpec`]. Every bad value is reported
//! with the field it came from and what is allowed, all at once.
//!
//! The rooms: this file (the settings as written, their one merge, the checked spec), `board`
//! (which board, parsed from `virtual`, `exec:…`, `serial:…@BAUD`, …), `check` (one check per
//! section, each naming its fields).

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use protocol::{ClfParams, ControllerKind, EstimatorMode, PidParams};

mod board;
mod check;
mod choices;
#[cfg(test)]
mod tests;

pub use board::BoardSpec;
pub use choices::{Actuators, Choice, Estimator, Rho, Sensors, Timing};

/// Most events one disturbance schedule may hold (checking a schedule compares every pair).
pub const MAX_EVENTS: usize = 1000;

/// Lowest and highest control rate the rig runs, Hz.
pub const RATE_HZ_RANGE: (f64, f64) = (250.0, 4000.0);

/// A trial as a user writes it. Every field is optional; defaults are the paper's.
///
/// The one definition of a trial's settings: the TOML file and the API's JSON body are its serde
/// form, the `rig-server trial` flags its clap form (`#[command(flatten)]`, so `--help` lists
/// each choice), presets and batch entries are values of it, [`TrialConfig::over`] is the one
/// merge and [`TrialConfig::check`] the one check, naming the field of each bad value.
#[derive(
    Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema, clap::Args,
)]
#[serde(deny_unknown_fields)]
pub struct TrialConfig {
    /// Board: `virtual` (default), `in-process`, `qemu`, `qemu:ELF` (your STM32F405 image),
    /// `exec:"PROGRAM ARGS"` (your board program on a pty), `betaflight:SITL_ELF`,
    /// `px4:PX4_BIN` (PX4 SITL in lockstep), `mavlink:serial:PATH@BAUD` or
    /// `mavlink:tcp:HOST:PORT` (a board in HITL mode), `ardupilot:ARDUCOPTER_SITL` (ArduCopter
    /// SITL in lockstep), `serial:/dev/ttyACM0@921600`, `tcp:HOST:PORT`.
    #[arg(long)]
    pub board: Option<String>,
    /// Controller (`board`: the board's own law, if it offers one).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(
        ControllerKind::ALL.map(ControllerKind::name)))]
    pub controller: Option<String>,
    /// Scenario preset (see `GET /api/presets`), or a schedule of your own instead.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(plant_model::PRESETS))]
    pub scenario: Option<String>,
    /// A disturbance schedule instead of a preset (same form as a preset's).
    #[arg(skip)]
    pub schedule: Option<plant_model::Scenario>,
    /// Seed of every random process of the trial (sensor noise, turbulence, initial attitude).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Control rate, Hz (250–4000).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Trial length, s; default: the scenario's (onset + 3 s).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Sensors: datasheet noise and bias (`realistic`), or none (`ideal`).
    #[arg(long)]
    pub sensors: Option<Sensors>,
    /// Actuators: `realistic` (PWM → ESC → rotors) or `ideal` (commanded torque applied
    /// directly).
    #[arg(long)]
    pub actuators: Option<Actuators>,
    /// Estimator on the board: `madgwick` on IMU frames, or the true state (`truth`).
    #[arg(long)]
    pub estimator: Option<Estimator>,
    /// ESC + rotor first-order time constant, s (realistic actuators; 0 = ideal lag).
    #[arg(long)]
    pub motor_time_constant_s: Option<f64>,
    /// `lockstep` or `realtime`; default lockstep for the boards the rig runs, realtime for
    /// serial and TCP.
    #[arg(long)]
    pub timing: Option<Timing>,
    /// Lockstep only: run the trial thread, the board it spawns and the kernel's unbound work
    /// queue on this CPU (the last needs root; see `rig-server/host/src/affinity.rs`). Over a pty
    /// on a VM this is ~1.5× faster than the default (~4× without idle polling); unset, the
    /// scheduler places everything.
    #[arg(long, value_name = "CPU")]
    pub pin_cpu: Option<usize>,
    /// Keep idle CPUs polling instead of halting while the trial flies (`/dev/cpu_dma_latency`
    /// = 0; root). Default: on for lockstep trials with a board outside this process (a VM's
    /// halted CPU is slow to wake for every round trip), off in-process and in real time.
    #[arg(long, value_name = "BOOL")]
    pub poll_idle: Option<bool>,
    /// Gains of the CLF controllers; unset fields keep the paper's.
    #[serde(default)]
    #[command(flatten)]
    pub clf: ClfConfig,
    /// Gains of the PID; unset fields keep eq. 25 (TOML and API only).
    #[serde(default)]
    #[arg(skip)]
    pub pid: PidConfig,
    /// Parameters of the board's own controller (`controller = "board"`), by name:
    /// `params = { omega_n = 15.0 }`, or `--param omega_n=15`. On a hilrig board, the names it
    /// announces (protocol version 2; those left out keep its defaults); on a px4, mavlink or
    /// ardupilot board, the stack's own (`MC_ROLLRATE_P`, `ATC_RAT_RLL_P`).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[arg(skip)]
    pub params: BTreeMap<String, f64>,
    /// Betaflight CLI commands for a `betaflight:` board, one per entry, applied after the
    /// bridge's own (mixer, modes) and saved before SITL starts: a PID tune, rates, filters
    /// (`["set p_roll = 60", "set angle_limit = 45"]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[arg(long = "betaflight-cli", value_name = "LINE")]
    pub betaflight_cli: Vec<String>,
    /// ArduPilot parameters for an `ardupilot:` board as `NAME=VALUE` lines
    /// (`["ATC_RAT_RLL_P=0.15"]`): the older spelling of `params`, still read; written before
    /// `params`, a name in both is an error.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[arg(long = "ardupilot-param", value_name = "NAME=VALUE")]
    pub ardupilot_params: Vec<String>,
    /// Faults injected on the host side of the link; unset fields are none.
    #[serde(default)]
    #[command(flatten)]
    pub link_faults: LinkFaultsConfig,
    /// A calibrated vehicle (`rig-server calibrate` writes one; `--vehicle FILE` reads it):
    /// sets the plant and, through `SetVehicle`, the board. Unset keys keep Table 1. A table,
    /// or (from the page's file picker) the profile file's TOML text as one string.
    #[serde(default, deserialize_with = "crate::vehicle::table_or_toml")]
    #[schema(value_type = Option<Value>)]
    #[arg(skip)]
    pub vehicle: Option<crate::vehicle::VehicleProfile>,
}

/// CLF parameter overrides.
#[derive(
    Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema, clap::Args,
)]
#[serde(deny_unknown_fields)]
pub struct ClfConfig {
    /// CLF α (eq. 17).
    #[arg(long = "clf-alpha", id = "clf_alpha")]
    pub alpha: Option<f32>,
    /// CLF β (eq. 17).
    #[arg(long = "clf-beta", id = "clf_beta")]
    pub beta: Option<f32>,
    /// CLF δ of ρ⁻¹.
    #[arg(long = "clf-delta", id = "clf_delta")]
    pub delta: Option<f32>,
    /// Γ diagonal (TOML and API only).
    #[arg(skip)]
    pub gamma: Option<[f32; 3]>,
    /// Λ diagonal, 0 turns adaptation off (TOML and API only).
    #[arg(skip)]
    pub lambda: Option<[f32; 3]>,
    /// CLF ρ⁻¹ form: as printed in the paper, or grouped.
    #[arg(long = "clf-rho", id = "clf_rho")]
    pub rho: Option<Rho>,
}

/// PID gain overrides (SI: rad, rad/s, N·m).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Inner-loop P.
    pub kp1: Option<[f32; 3]>,
    /// Inner-loop I.
    pub ki1: Option<[f32; 3]>,
    /// Inner-loop D.
    pub kd1: Option<[f32; 3]>,
    /// Outer-loop P.
    pub kp2: Option<[f32; 3]>,
    /// Outer-loop I.
    pub ki2: Option<[f32; 3]>,
}

/// Host-side link faults as a user writes them: each unset field is none, and merges field by
/// field (a flag over a file's value).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema, clap::Args,
)]
#[serde(deny_unknown_fields)]
pub struct LinkFaultsConfig {
    /// Drop this percentage of host → board frames.
    #[arg(long)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_pct: Option<f64>,
    /// Corrupt (one byte flipped) this percentage of host → board frames.
    #[arg(long)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corrupt_pct: Option<f64>,
    /// Added transport delay, µs.
    #[arg(long)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_us: Option<f64>,
    /// Uniform jitter added on top of the delay, µs.
    #[arg(long)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter_us: Option<f64>,
}

impl LinkFaultsConfig {
    /// Each unset field of `self` from `base`.
    pub fn over(self, base: Self) -> Self {
        Self {
            drop_pct: self.drop_pct.or(base.drop_pct),
            corrupt_pct: self.corrupt_pct.or(base.corrupt_pct),
            delay_us: self.delay_us.or(base.delay_us),
            jitter_us: self.jitter_us.or(base.jitter_us),
        }
    }

    /// The faults, unset ones none.
    pub fn resolve(self) -> LinkFaults {
        LinkFaults {
            drop_pct: self.drop_pct.unwrap_or(0.0),
            corrupt_pct: self.corrupt_pct.unwrap_or(0.0),
            delay_us: self.delay_us.unwrap_or(0.0),
            jitter_us: self.jitter_us.unwrap_or(0.0),
        }
    }
}

/// Host-side link faults of a checked trial, seeded from the trial seed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LinkFaults {
    /// Host → board frames not sent, percent.
    #[serde(default)]
    pub drop_pct: f64,
    /// Host → board frames with one byte flipped, percent.
    #[serde(default)]
    pub corrupt_pct: f64,
    /// Added transport delay, µs.
    #[serde(default)]
    pub delay_us: f64,
    /// Uniform jitter added on top of the delay, µs.
    #[serde(default)]
    pub jitter_us: f64,
}

/// Sensor preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SensorPreset {
    /// No noise, no bias.
    Ideal,
    /// Datasheet noise and bias.
    Realistic,
}

/// A trial, checked.
#[derive(Debug, Clone, Serialize)]
pub struct TrialSpec {
    /// Board.
    pub board: BoardSpec,
    /// Controller under test.
    pub controller: ControllerKind,
    /// Its CLF parameters (also sent for the other controllers, so switching is defined).
    pub clf: ClfParams,
    /// PID gains.
    pub pid: PidParams,
    /// Parameters of the board's own controller by name; the rest get its defaults.
    pub params: BTreeMap<String, f32>,
    /// Scenario name (preset) or `"schedule"`.
    pub scenario_name: String,
    /// The disturbance schedule.
    pub scenario: plant_model::Scenario,
    /// Seed.
    pub seed: u64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Trial length, s.
    pub duration_s: f64,
    /// Sensors.
    pub sensors: SensorPreset,
    /// Actuator model.
    pub ideal_actuators: bool,
    /// Estimator.
    pub estimator: EstimatorMode,
    /// ESC + rotor time constant, s (None: the plant's default).
    pub motor_time_constant_s: Option<f64>,
    /// Pacing.
    pub timing: Timing,
    /// CPU a lockstep trial runs on (with its board and the unbound kernel work), if pinned.
    pub pin_cpu: Option<usize>,
    /// Idle CPUs poll instead of halting while the trial flies.
    pub poll_idle: bool,
    /// Link faults.
    pub link_faults: LinkFaults,
    /// The calibrated vehicle, if the trial names one (else Table 1).
    pub vehicle: Option<crate::vehicle::Vehicle>,
}

impl TrialSpec {
    /// Number of control periods.
    pub fn periods(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// Control period, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// One bad field.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FieldError {
    /// Dotted path of the field (`clf.gamma`, `rate_hz`).
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

/// Every bad field of a configuration.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
pub struct ConfigErrors(pub Vec<FieldError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, "; ")?;
            }
            write!(f, "{}: {}", e.field, e.message)?;
        }
        Ok(())
    }
}

impl TrialConfig {
    /// Parse TOML.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Fill every unset field of `self` from `base` (CLI flags over a config file).
    pub fn over(self, base: TrialConfig) -> TrialConfig {
        TrialConfig {
            board: self.board.or(base.board),
            controller: self.controller.or(base.controller),
            scenario: self.scenario.or(base.scenario),
            schedule: self.schedule.or(base.schedule),
            seed: self.seed.or(base.seed),
            rate_hz: self.rate_hz.or(base.rate_hz),
            duration_s: self.duration_s.or(base.duration_s),
            sensors: self.sensors.or(base.sensors),
            actuators: self.actuators.or(base.actuators),
            estimator: self.estimator.or(base.estimator),
            motor_time_constant_s: self.motor_time_constant_s.or(base.motor_time_constant_s),
            timing: self.timing.or(base.timing),
            pin_cpu: self.pin_cpu.or(base.pin_cpu),
            poll_idle: self.poll_idle.or(base.poll_idle),
            clf: ClfConfig {
                alpha: self.clf.alpha.or(base.clf.alpha),
                beta: self.clf.beta.or(base.clf.beta),
                delta: self.clf.delta.or(base.clf.delta),
                gamma: self.clf.gamma.or(base.clf.gamma),
                lambda: self.clf.lambda.or(base.clf.lambda),
                rho: self.clf.rho.or(base.clf.rho),
            },
            pid: PidConfig {
                kp1: self.pid.kp1.or(base.pid.kp1),
                ki1: self.pid.ki1.or(base.pid.ki1),
                kd1: self.pid.kd1.or(base.pid.kd1),
                kp2: self.pid.kp2.or(base.pid.kp2),
                ki2: self.pid.ki2.or(base.pid.ki2),
            },
            params: {
                // Per name: the flag (or entry) over the file (or plan base).
                let mut params = base.params;
                params.extend(self.params);
                params
            },
            betaflight_cli: if self.betaflight_cli.is_empty() {
                base.betaflight_cli
            } else {
                self.betaflight_cli
            },
            ardupilot_params: if self.ardupilot_params.is_empty() {
                base.ardupilot_params
            } else {
                self.ardupilot_params
            },
            link_faults: self.link_faults.over(base.link_faults),
            vehicle: self.vehicle.or(base.vehicle),
        }
    }
}
