//! Trial configuration: one raw serde struct (TOML file, JSON body of `POST /api/trials`, CLI
//! flags over it), converted once into the checked [`TrialSpec`]. Every bad value is reported
//! with the field it came from and what is allowed, all at once.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use protocol::{ClfParams, ControllerKind, EstimatorMode, PidParams, RhoForm};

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
    /// `serial:/dev/ttyACM0@921600`, `tcp:HOST:PORT`.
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
    #[arg(long, value_parser = ["ideal", "realistic"])]
    pub sensors: Option<String>,
    /// Actuators: `realistic` (PWM → ESC → rotors) or `ideal` (commanded torque applied
    /// directly).
    #[arg(long, value_parser = ["ideal", "realistic"])]
    pub actuators: Option<String>,
    /// Estimator on the board: `madgwick` on IMU frames, or the true state (`truth`).
    #[arg(long, value_parser = ["madgwick", "truth"])]
    pub estimator: Option<String>,
    /// ESC + rotor first-order time constant, s (realistic actuators; 0 = ideal lag).
    #[arg(long)]
    pub motor_time_constant_s: Option<f64>,
    /// `lockstep` or `realtime`; default lockstep for the boards the rig runs, realtime for
    /// serial and TCP.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    pub timing: Option<String>,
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
    /// Parameters of the board's own controller (`controller = "board"`), by the names the
    /// board announces (protocol version 2): `params = { omega_n = 15.0 }`, or
    /// `--param omega_n=15`. Those left out are set to the board's announced defaults.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    #[arg(skip)]
    pub params: BTreeMap<String, f64>,
    /// Betaflight CLI commands for a `betaflight:` board, one per entry, applied after the
    /// bridge's own (mixer, modes) and saved before SITL starts: a PID tune, rates, filters
    /// (`["set p_roll = 60", "set angle_limit = 45"]`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[arg(long = "betaflight-cli", value_name = "LINE")]
    pub betaflight_cli: Vec<String>,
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
    #[arg(long = "clf-rho", id = "clf_rho", value_parser = ["printed", "grouped"])]
    pub rho: Option<String>,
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

/// Which board a trial flies against.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum BoardSpec {
    /// `firmware/virtual` spawned on a pseudo-terminal.
    Virtual,
    /// `firmware/core` in this process, behind an in-memory byte link.
    InProcess,
    /// The shipped STM32 image under QEMU.
    Qemu,
    /// Any STM32F405 image under QEMU (`qemu:ELF`): the user's own firmware.
    QemuElf {
        /// The image.
        elf: String,
    },
    /// Any program that speaks the protocol on its standard input and output (`exec:PATH ARGS`),
    /// which the rig connects to a raw pseudo-terminal: the user's own board program.
    Exec {
        /// The program (looked up on `PATH` when it has no `/`).
        program: String,
        /// Its arguments.
        args: Vec<String>,
    },
    /// Betaflight's SITL build (`betaflight:ELF`), behind the rig's bridge: stock Betaflight
    /// flying the plant in real time (docs/betaflight.md).
    Betaflight {
        /// The SITL binary.
        elf: String,
        /// The trial's Betaflight CLI lines (`betaflight_cli`), after the bridge's own.
        cli: Vec<String>,
    },
    /// A serial port.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
    /// A TCP endpoint.
    Tcp {
        /// `host:port`.
        addr: String,
    },
}

impl BoardSpec {
    /// Parse the `board` field.
    pub fn parse(s: &str) -> Result<Self, String> {
        let allowed = "allowed: virtual, in-process, qemu, qemu:ELF, exec:PROGRAM [ARGS...], \
                       betaflight:SITL_ELF, serial:PATH[@BAUD], tcp:HOST:PORT";
        match s {
            "virtual" => Ok(Self::Virtual),
            "in-process" => Ok(Self::InProcess),
            "qemu" => Ok(Self::Qemu),
            _ => {
                if let Some(elf) = s.strip_prefix("qemu:") {
                    if elf.trim().is_empty() {
                        return Err(format!("{s:?} names no image; {allowed}"));
                    }
                    Ok(Self::QemuElf { elf: elf.into() })
                } else if let Some(elf) = s.strip_prefix("betaflight:") {
                    if elf.trim().is_empty() {
                        return Err(format!("{s:?} names no SITL binary; {allowed}"));
                    }
                    Ok(Self::Betaflight {
                        elf: elf.into(),
                        cli: Vec::new(),
                    })
                } else if let Some(command) = s.strip_prefix("exec:") {
                    let words = shlex::split(command).ok_or_else(|| {
                        format!("{s:?}: unbalanced quotes or a trailing backslash in the command")
                    })?;
                    let Some((program, args)) = words.split_first() else {
                        return Err(format!("{s:?} names no program; {allowed}"));
                    };
                    if words.iter().any(|w| w.contains('\0')) {
                        return Err(format!("{s:?}: a NUL byte in the command"));
                    }
                    Ok(Self::Exec {
                        program: program.clone(),
                        args: args.to_vec(),
                    })
                } else if let Some(rest) = s.strip_prefix("serial:") {
                    let (path, baud) = match rest.rsplit_once('@') {
                        Some((p, b)) => (
                            p,
                            b.parse::<u32>()
                                .map_err(|_| format!("baud rate {b:?} is not a number"))?,
                        ),
                        None => (rest, 921_600),
                    };
                    if path.is_empty() {
                        return Err(format!("{s:?} names no device; {allowed}"));
                    }
                    Ok(Self::Serial {
                        path: path.into(),
                        baud,
                    })
                } else if let Some(addr) = s.strip_prefix("tcp:") {
                    match addr.rsplit_once(':') {
                        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {
                            Ok(Self::Tcp { addr: addr.into() })
                        }
                        _ => Err(format!("{s:?} is not tcp:HOST:PORT")),
                    }
                } else {
                    Err(format!("unknown board {s:?}; {allowed}"))
                }
            }
        }
    }

    /// Whether the board's clock is ours to pace (lockstep is exact).
    pub fn default_timing(&self) -> Timing {
        match self {
            Self::Virtual
            | Self::InProcess
            | Self::Qemu
            | Self::QemuElf { .. }
            | Self::Exec { .. } => Timing::Lockstep,
            Self::Serial { .. } | Self::Tcp { .. } | Self::Betaflight { .. } => Timing::RealTime,
        }
    }
}

impl fmt::Display for BoardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Virtual => write!(f, "virtual"),
            Self::InProcess => write!(f, "in-process"),
            Self::Qemu => write!(f, "qemu"),
            Self::QemuElf { elf } => write!(f, "qemu:{elf}"),
            Self::Exec { program, args } => {
                // Quoted so that the text parses back to the same words.
                let words =
                    std::iter::once(program.as_str()).chain(args.iter().map(String::as_str));
                match shlex::try_join(words) {
                    Ok(line) => write!(f, "exec:{line}"),
                    Err(_) => write!(f, "exec:{program} {}", args.join(" ")),
                }
            }
            Self::Betaflight { elf, .. } => write!(f, "betaflight:{elf}"),
            Self::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
            Self::Tcp { addr } => write!(f, "tcp:{addr}"),
        }
    }
}

/// How the rig paces periods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Wait for every reply; simulated time is exact.
    Lockstep,
    /// Absolute deadlines on the wall clock; a late reply is a miss.
    #[serde(rename = "realtime")]
    RealTime,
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
    pub fn dt_secs(&self) -> f64 {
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

struct Checker(Vec<FieldError>);

impl Checker {
    fn bad(&mut self, field: &str, message: impl Into<String>) {
        self.0.push(FieldError {
            field: field.into(),
            message: message.into(),
        });
    }

    fn choice<T: Copy>(
        &mut self,
        field: &str,
        value: Option<&str>,
        default: T,
        options: &[(&str, T)],
    ) -> T {
        let Some(v) = value else { return default };
        if let Some((_, t)) = options.iter().find(|(name, _)| *name == v) {
            return *t;
        }
        let names: Vec<&str> = options.iter().map(|(n, _)| *n).collect();
        self.bad(field, format!("{v:?} is not one of {}", names.join(", ")));
        default
    }

    fn positive3(
        &mut self,
        field: &str,
        v: Option<[f32; 3]>,
        default: [f32; 3],
        allow_zero: bool,
    ) -> [f32; 3] {
        let Some(v) = v else { return default };
        if v.iter()
            .all(|x| x.is_finite() && (*x > 0.0 || (allow_zero && *x == 0.0)))
        {
            v
        } else {
            let what = if allow_zero {
                "finite and ≥ 0"
            } else {
                "finite and > 0"
            };
            self.bad(field, format!("{v:?}: every element must be {what}"));
            default
        }
    }

    fn positive(&mut self, field: &str, v: Option<f32>, default: f32, allow_zero: bool) -> f32 {
        self.positive3(field, v.map(|x| [x; 3]), [default; 3], allow_zero)[0]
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
            link_faults: self.link_faults.over(base.link_faults),
            vehicle: self.vehicle.or(base.vehicle),
        }
    }

    /// Check every field; all errors at once.
    pub fn check(&self) -> Result<TrialSpec, ConfigErrors> {
        let mut c = Checker(Vec::new());
        let board = match self.board.as_deref().map(BoardSpec::parse) {
            None => BoardSpec::Virtual,
            Some(Ok(b)) => b,
            Some(Err(e)) => {
                c.bad("board", e);
                BoardSpec::Virtual
            }
        };
        let controllers: Vec<(&str, ControllerKind)> =
            ControllerKind::ALL.iter().map(|k| (k.name(), *k)).collect();
        let betaflight = matches!(board, BoardSpec::Betaflight { .. });
        let controller = c.choice(
            "controller",
            self.controller.as_deref(),
            if betaflight {
                ControllerKind::Board
            } else {
                ControllerKind::Clf
            },
            &controllers,
        );
        if betaflight && controller != ControllerKind::Board {
            c.bad(
                "controller",
                format!(
                    "{}: a betaflight board flies Betaflight's own controller; use board \
                     (the default for it)",
                    controller.name()
                ),
            );
        }
        let board = check_betaflight_cli(&mut c, board, &self.betaflight_cli);

        let d = firmware_core::defaults::clf();
        let clf = ClfParams {
            alpha: c.positive("clf.alpha", self.clf.alpha, d.alpha, false),
            beta: c.positive("clf.beta", self.clf.beta, d.beta, false),
            delta: c.positive("clf.delta", self.clf.delta, d.delta, true),
            gamma: c.positive3("clf.gamma", self.clf.gamma, d.gamma, false),
            lambda: c.positive3("clf.lambda", self.clf.lambda, d.lambda, true),
            rho: c.choice(
                "clf.rho",
                self.clf.rho.as_deref(),
                d.rho,
                &[("printed", RhoForm::Printed), ("grouped", RhoForm::Grouped)],
            ),
        };
        let p = firmware_core::defaults::pid();
        let pid = PidParams {
            kp1: c.positive3("pid.kp1", self.pid.kp1, p.kp1, true),
            ki1: c.positive3("pid.ki1", self.pid.ki1, p.ki1, true),
            kd1: c.positive3("pid.kd1", self.pid.kd1, p.kd1, true),
            kp2: c.positive3("pid.kp2", self.pid.kp2, p.kp2, true),
            ki2: c.positive3("pid.ki2", self.pid.ki2, p.ki2, true),
        };

        let seed = self.seed.unwrap_or(1);
        let (scenario_name, scenario) = match (&self.scenario, &self.schedule) {
            (Some(_), Some(_)) => {
                c.bad(
                    "schedule",
                    "give either scenario (a preset) or schedule, not both",
                );
                default_scenario()
            }
            (_, Some(s)) if s.events.len() > MAX_EVENTS => {
                c.bad(
                    "schedule.events",
                    format!(
                        "{} events; a schedule holds at most {MAX_EVENTS}",
                        s.events.len()
                    ),
                );
                default_scenario()
            }
            (_, Some(s)) => match s.validate() {
                Ok(()) => ("schedule".to_string(), s.clone()),
                Err(e) => {
                    c.bad("schedule", e.to_string());
                    default_scenario()
                }
            },
            (Some(name), None) => match plant_model::Scenario::preset(name) {
                Ok(s) => (name.clone(), s),
                Err(e) => {
                    c.bad("scenario", e.to_string());
                    default_scenario()
                }
            },
            (None, None) => default_scenario(),
        };

        let rate_hz = self.rate_hz.unwrap_or(1000.0);
        if !(rate_hz.is_finite() && (RATE_HZ_RANGE.0..=RATE_HZ_RANGE.1).contains(&rate_hz)) {
            c.bad(
                "rate_hz",
                format!(
                    "{rate_hz} is outside {}–{} Hz",
                    RATE_HZ_RANGE.0, RATE_HZ_RANGE.1
                ),
            );
        }
        let duration_s = self.duration_s.unwrap_or(scenario.duration_secs);
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 3600.0) {
            c.bad(
                "duration_s",
                format!("{duration_s} s is outside (0, 3600] s"),
            );
        }
        let sensors = c.choice(
            "sensors",
            self.sensors.as_deref(),
            SensorPreset::Ideal,
            &[
                ("ideal", SensorPreset::Ideal),
                ("realistic", SensorPreset::Realistic),
            ],
        );
        let ideal_actuators = c.choice(
            "actuators",
            self.actuators.as_deref(),
            false,
            &[("ideal", true), ("realistic", false)],
        );
        let estimator = c.choice(
            "estimator",
            self.estimator.as_deref(),
            EstimatorMode::Madgwick,
            &[
                ("madgwick", EstimatorMode::Madgwick),
                ("truth", EstimatorMode::Truth),
            ],
        );
        if let Some(tau) = self.motor_time_constant_s
            && !(tau.is_finite() && (0.0..=1.0).contains(&tau))
        {
            c.bad(
                "motor_time_constant_s",
                format!("{tau} s is outside [0, 1] s"),
            );
        }
        let timing = c.choice(
            "timing",
            self.timing.as_deref(),
            board.default_timing(),
            &[
                ("lockstep", Timing::Lockstep),
                ("realtime", Timing::RealTime),
            ],
        );
        // Lockstep gains 2–3× from it; in real time on the CI VM it halves the median round trip
        // but raises missed replies (~0.5 % → ~0.8 %, the host preempting vCPUs that never
        // idle), so there it is the user's call.
        let poll_idle = self
            .poll_idle
            .unwrap_or(timing == Timing::Lockstep && board != BoardSpec::InProcess);
        if let Some(cpu) = self.pin_cpu {
            let cpus = std::thread::available_parallelism().map_or(1, usize::from);
            if timing != Timing::Lockstep {
                c.bad(
                    "pin_cpu",
                    "only for lockstep trials: in real time the rig's spinning thread would \
                     starve a board on its CPU",
                );
            } else if matches!(board, BoardSpec::Qemu | BoardSpec::QemuElf { .. }) {
                c.bad(
                    "pin_cpu",
                    "not with the qemu board: QEMU's I/O and vCPU threads need a CPU each \
                     (3× slower on one)",
                );
            } else if cpu >= cpus {
                c.bad(
                    "pin_cpu",
                    format!(
                        "CPU {cpu} does not exist here: this machine has CPUs 0–{}",
                        cpus - 1
                    ),
                );
            }
        }
        let f = self.link_faults.resolve();
        for (name, v, max) in [
            ("link_faults.drop_pct", f.drop_pct, 100.0),
            ("link_faults.corrupt_pct", f.corrupt_pct, 100.0),
            ("link_faults.delay_us", f.delay_us, 1e6),
            ("link_faults.jitter_us", f.jitter_us, 1e6),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                c.bad(name, format!("{v} is outside [0, {max}]"));
            }
        }
        if f.drop_pct + f.corrupt_pct > 100.0 {
            c.bad("link_faults", "drop_pct + corrupt_pct exceeds 100");
        }

        if betaflight {
            if timing != Timing::RealTime {
                c.bad(
                    "timing",
                    "a betaflight board runs on the wall clock (stock SITL): realtime only",
                );
            }
            if ideal_actuators {
                c.bad(
                    "actuators",
                    "a betaflight board commands motors, not torques: realistic only",
                );
            }
        }
        let params = check_params(&mut c, &self.params, controller);

        let vehicle = match &self.vehicle {
            None => None,
            Some(p) => match p.check("vehicle.") {
                Ok(v) => Some(v),
                Err(errs) => {
                    c.0.extend(errs);
                    None
                }
            },
        };

        if !c.0.is_empty() {
            return Err(ConfigErrors(c.0));
        }
        Ok(TrialSpec {
            board,
            controller,
            clf,
            pid,
            params,
            scenario_name,
            scenario,
            seed,
            rate_hz,
            duration_s,
            sensors,
            ideal_actuators,
            estimator,
            motor_time_constant_s: self.motor_time_constant_s,
            timing,
            pin_cpu: self.pin_cpu,
            poll_idle,
            link_faults: f,
            vehicle,
        })
    }
}

/// Longest Betaflight CLI line, and most lines, a trial may give.
const BETAFLIGHT_CLI_MAX: (usize, usize) = (200, 200);

/// A `betaflight:` board with the trial's CLI lines; lines for any other board are an error.
fn check_betaflight_cli(c: &mut Checker, board: BoardSpec, lines: &[String]) -> BoardSpec {
    match board {
        BoardSpec::Betaflight { elf, .. } => {
            if lines.len() > BETAFLIGHT_CLI_MAX.1 {
                c.bad(
                    "betaflight_cli",
                    format!("{} lines; at most {}", lines.len(), BETAFLIGHT_CLI_MAX.1),
                );
            }
            for (i, line) in lines.iter().enumerate() {
                let field = format!("betaflight_cli[{i}]");
                let word = line.split_whitespace().next().unwrap_or("");
                if line.trim().is_empty() {
                    c.bad(&field, "an empty line");
                } else if line.len() > BETAFLIGHT_CLI_MAX.0 || line.contains(['\n', '\r', '\0']) {
                    c.bad(
                        &field,
                        format!(
                            "one Betaflight CLI command of at most {} characters, without \
                             line breaks",
                            BETAFLIGHT_CLI_MAX.0
                        ),
                    );
                } else if ["save", "exit", "defaults", "bl", "dfu", "msc"]
                    .contains(&word.to_ascii_lowercase().as_str())
                {
                    c.bad(
                        &field,
                        format!(
                            "{word:?} is the rig's to give (it saves last); allowed: set, \
                                 mixer, aux, rateprofile, profile, feature, map and the like"
                        ),
                    );
                }
            }
            BoardSpec::Betaflight {
                elf,
                cli: lines.to_vec(),
            }
        }
        other => {
            if !lines.is_empty() {
                c.bad(
                    "betaflight_cli",
                    format!("only for a betaflight:SITL_ELF board, not {other}"),
                );
            }
            other
        }
    }
}

/// Names and values of a board controller's parameters; their ranges are the board's, checked
/// when it has announced them.
fn check_params(
    c: &mut Checker,
    params: &BTreeMap<String, f64>,
    controller: ControllerKind,
) -> BTreeMap<String, f32> {
    let mut out = BTreeMap::new();
    if params.is_empty() {
        return out;
    }
    if controller != ControllerKind::Board {
        c.bad(
            "params",
            format!(
                "parameters are for the board's own controller (controller = \"board\"), not \
                 {}: its gains are set in [clf] and [pid]",
                controller.name()
            ),
        );
        return out;
    }
    if params.len() > usize::from(u8::MAX) {
        c.bad(
            "params",
            format!("{} parameters; a board announces at most 255", params.len()),
        );
        return out;
    }
    for (name, v) in params {
        let field = format!("params.{name}");
        let name_ok = !name.is_empty()
            && name.len() <= protocol::NAME_MAX
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if !name_ok {
            c.bad(
                &field,
                format!(
                    "a parameter name is 1–{} letters, digits, '_', '-' or '.'",
                    protocol::NAME_MAX
                ),
            );
        } else if !(v.is_finite() && v.abs() <= f64::from(f32::MAX)) {
            c.bad(&field, format!("{v} is not a finite 32-bit float"));
        } else {
            out.insert(name.clone(), *v as f32);
        }
    }
    out
}

fn default_scenario() -> (String, plant_model::Scenario) {
    let name = "paper-exp1";
    match plant_model::Scenario::preset(name) {
        Ok(s) => (name.into(), s),
        Err(_) => (name.into(), plant_model::Scenario::default()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses_and_checks() {
        let text = include_str!("../../../docs/examples/trial.toml");
        let spec = TrialConfig::from_toml(text).unwrap().check().unwrap();
        assert_eq!(spec.rate_hz, 2000.0);
        assert_eq!(spec.controller, ControllerKind::Clf);
        assert_eq!(spec.link_faults.corrupt_pct, 0.5);
        assert_eq!(spec.periods(), 7000, "paper-exp1 lasts 3.5 s");
    }

    #[test]
    fn params_are_for_the_boards_own_controller_and_each_bad_one_is_named() {
        let cfg = |controller: &str, params: &[(&str, f64)]| TrialConfig {
            controller: Some(controller.into()),
            params: params.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            ..TrialConfig::default()
        };
        let errs = cfg("clf", &[("omega_n", 1.0)]).check().unwrap_err().0;
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert_eq!(errs[0].field, "params");
        assert!(
            errs[0].message.contains("controller = \"board\""),
            "{errs:?}"
        );

        let bad = [("", 1.0), ("a b", 1.0), ("k", f64::NAN), ("big", 1e300)];
        let errs = cfg("board", &bad).check().unwrap_err().0;
        let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
        assert_eq!(fields, ["params.", "params.a b", "params.big", "params.k"]);

        let spec = cfg("board", &[("omega_n", 15.0)]).check().unwrap();
        assert_eq!(spec.params.get("omega_n"), Some(&15.0));
        // Flags over a file: per name.
        let file = cfg("board", &[("omega_n", 15.0), ("zeta", 0.7)]);
        let flags = TrialConfig {
            params: [("zeta".to_string(), 0.9)].into(),
            ..TrialConfig::default()
        };
        let merged = flags.over(file).check().unwrap();
        assert_eq!(
            merged.params.into_iter().collect::<Vec<_>>(),
            [("omega_n".to_string(), 15.0), ("zeta".to_string(), 0.9)]
        );
    }

    #[test]
    fn every_bad_field_is_named_at_once() {
        let cfg = TrialConfig {
            rate_hz: Some(100.0),
            controller: Some("lqr".into()),
            scenario: Some("paper-exp9".into()),
            clf: ClfConfig {
                gamma: Some([30.0, -1.0, 50.0]),
                ..ClfConfig::default()
            },
            link_faults: LinkFaultsConfig {
                drop_pct: Some(150.0),
                ..LinkFaultsConfig::default()
            },
            ..TrialConfig::default()
        };
        let errs = cfg.check().unwrap_err().0;
        let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
        for f in [
            "rate_hz",
            "controller",
            "scenario",
            "clf.gamma",
            "link_faults.drop_pct",
        ] {
            assert!(fields.contains(&f), "{f} missing from {fields:?}");
        }
        let scenario = errs.iter().find(|e| e.field == "scenario").unwrap();
        assert!(
            scenario.message.contains("paper-exp2"),
            "an unknown preset lists the presets: {}",
            scenario.message
        );
        let controller = errs.iter().find(|e| e.field == "controller").unwrap();
        assert!(
            controller.message.contains("clf-no-attenuation"),
            "{}",
            controller.message
        );
    }

    #[test]
    fn unknown_fields_are_refused_by_name() {
        let e = TrialConfig::from_toml("rate_hz = 1000\nrate = 5\n").unwrap_err();
        assert!(e.contains("rate"), "{e}");
    }

    #[test]
    fn boards_parse_with_clear_errors() {
        assert_eq!(
            BoardSpec::parse("serial:/dev/ttyACM0@115200").unwrap(),
            BoardSpec::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 115_200
            }
        );
        assert_eq!(
            BoardSpec::parse("serial:/dev/ttyACM0").unwrap(),
            BoardSpec::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 921_600
            }
        );
        assert!(
            BoardSpec::parse("tcp:localhost")
                .unwrap_err()
                .contains("tcp:HOST:PORT")
        );
        assert!(BoardSpec::parse("usb").unwrap_err().contains("allowed"));
        assert_eq!(
            BoardSpec::parse("qemu").unwrap().default_timing(),
            Timing::Lockstep
        );
        assert_eq!(
            BoardSpec::parse("tcp:h:1").unwrap().default_timing(),
            Timing::RealTime
        );
    }

    #[test]
    fn exec_boards_parse_shell_words_and_print_back_to_the_same_board() {
        let b = BoardSpec::parse("exec:./board --gain '1.5 2' \"a b\"").unwrap();
        assert_eq!(
            b,
            BoardSpec::Exec {
                program: "./board".into(),
                args: vec!["--gain".into(), "1.5 2".into(), "a b".into()],
            }
        );
        assert_eq!(BoardSpec::parse(&b.to_string()).unwrap(), b, "{b}");
        assert_eq!(b.default_timing(), Timing::Lockstep);
        for (bad, says) in [
            ("exec:", "names no program"),
            ("exec:   ", "names no program"),
            ("exec:./b 'open", "unbalanced quotes"),
            ("qemu:", "names no image"),
        ] {
            let e = BoardSpec::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
        let q = BoardSpec::parse("qemu:/srv/fw.elf").unwrap();
        assert_eq!(
            q,
            BoardSpec::QemuElf {
                elf: "/srv/fw.elf".into()
            }
        );
        assert_eq!(q.to_string(), "qemu:/srv/fw.elf");
    }

    #[test]
    fn a_betaflight_board_flies_its_own_controller_in_real_time_with_its_cli_lines() {
        let cfg = |extra: &str| {
            TrialConfig::from_toml(&format!("board = \"betaflight:/opt/bf.elf\"\n{extra}")).unwrap()
        };
        let spec = cfg("betaflight_cli = [\"set p_roll = 60\"]")
            .check()
            .unwrap();
        assert_eq!(spec.controller, ControllerKind::Board);
        assert_eq!(spec.timing, Timing::RealTime);
        assert_eq!(
            spec.board,
            BoardSpec::Betaflight {
                elf: "/opt/bf.elf".into(),
                cli: vec!["set p_roll = 60".into()],
            }
        );
        assert_eq!(spec.board.to_string(), "betaflight:/opt/bf.elf");
        for (extra, field, says) in [
            ("timing = \"lockstep\"", "timing", "realtime only"),
            (
                "controller = \"clf\"",
                "controller",
                "Betaflight's own controller",
            ),
            ("actuators = \"ideal\"", "actuators", "realistic only"),
            (
                "betaflight_cli = [\"save\"]",
                "betaflight_cli[0]",
                "the rig's to give",
            ),
            ("betaflight_cli = [\"\"]", "betaflight_cli[0]", "empty"),
            (
                "betaflight_cli = [\"set a = 1\\nsave\"]",
                "betaflight_cli[0]",
                "line breaks",
            ),
        ] {
            let e = cfg(extra).check().unwrap_err();
            let hit = e.0.iter().find(|f| f.field == field);
            assert!(
                hit.is_some_and(|f| f.message.contains(says)),
                "{extra}: {e:?}"
            );
        }
        let other = TrialConfig::from_toml("betaflight_cli = [\"set p_roll = 60\"]").unwrap();
        let e = other.check().unwrap_err();
        assert!(e.0.iter().any(|f| f.field == "betaflight_cli"), "{e:?}");
        assert!(
            BoardSpec::parse("betaflight:")
                .unwrap_err()
                .contains("names no SITL")
        );
    }

    #[test]
    fn pinning_is_for_lockstep_on_a_cpu_that_exists_and_not_for_qemu() {
        let cfg = |board: &str, timing: &str, cpu: usize| TrialConfig {
            board: Some(board.into()),
            timing: Some(timing.into()),
            pin_cpu: Some(cpu),
            ..TrialConfig::default()
        };
        let message = |c: TrialConfig| {
            let errs = c.check().unwrap_err().0;
            assert_eq!(errs.len(), 1, "{errs:?}");
            assert_eq!(errs[0].field, "pin_cpu");
            errs[0].message.clone()
        };
        assert_eq!(
            cfg("virtual", "lockstep", 0).check().unwrap().pin_cpu,
            Some(0)
        );
        assert!(message(cfg("virtual", "realtime", 0)).contains("lockstep"));
        assert!(message(cfg("qemu", "lockstep", 0)).contains("QEMU"));
        let cpus = std::thread::available_parallelism().unwrap().get();
        let m = message(cfg("virtual", "lockstep", cpus));
        assert!(m.contains(&format!("0–{}", cpus - 1)), "{m}");
    }

    #[test]
    fn idle_polling_defaults_to_lockstep_trials_with_a_board_outside_the_process() {
        let poll = |board: &str, timing: Option<&str>, set: Option<bool>| {
            TrialConfig {
                board: Some(board.into()),
                timing: timing.map(str::to_string),
                poll_idle: set,
                ..TrialConfig::default()
            }
            .check()
            .unwrap()
            .poll_idle
        };
        assert!(poll("virtual", None, None));
        assert!(poll("qemu", None, None));
        assert!(!poll("in-process", None, None), "no wake-ups to speed up");
        assert!(!poll("virtual", Some("realtime"), None));
        assert!(
            !poll("serial:/dev/ttyACM0", None, None),
            "real time by default"
        );
        assert!(
            poll("virtual", Some("realtime"), Some(true)),
            "the user's call"
        );
        assert!(!poll("virtual", None, Some(false)));
    }

    #[test]
    fn flags_override_the_file() {
        let file = TrialConfig {
            rate_hz: Some(2000.0),
            seed: Some(3),
            ..TrialConfig::default()
        };
        let flags = TrialConfig {
            seed: Some(9),
            ..TrialConfig::default()
        };
        let merged = flags.over(file);
        assert_eq!((merged.rate_hz, merged.seed), (Some(2000.0), Some(9)));
    }

    /// The flags of `rig-server trial` are the clap form of the same struct.
    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        trial: TrialConfig,
    }

    fn flags(args: &[&str]) -> TrialConfig {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("trial").chain(args.iter().copied()))
            .unwrap()
            .trial
    }

    #[test]
    fn the_flags_and_the_toml_file_are_one_definition() {
        let from_flags = flags(&[
            "--board",
            "in-process",
            "--controller",
            "clf-no-attenuation",
            "--rate-hz",
            "500",
            "--timing",
            "lockstep",
            "--clf-delta",
            "0.2",
            "--clf-rho",
            "grouped",
            "--drop-pct",
            "5",
            "--betaflight-cli",
            "set p_roll = 60",
        ]);
        let from_toml = TrialConfig::from_toml(
            r#"
            board = "in-process"
            controller = "clf-no-attenuation"
            rate_hz = 500.0
            timing = "lockstep"
            betaflight_cli = ["set p_roll = 60"]
            clf = { delta = 0.2, rho = "grouped" }
            link_faults = { drop_pct = 5.0 }
            "#,
        )
        .unwrap();
        assert_eq!(from_flags, from_toml);
        // And the API's JSON body is the serde form of the same struct.
        let json = serde_json::to_string(&from_toml).unwrap();
        assert_eq!(
            serde_json::from_str::<TrialConfig>(&json).unwrap(),
            from_flags
        );
    }

    #[test]
    fn a_flag_overrides_a_file_field_by_field_link_faults_too() {
        let file = TrialConfig::from_toml(
            "link_faults = { drop_pct = 5.0, delay_us = 300.0 }\nclf = { alpha = 2.0, delta = 0.1 }",
        )
        .unwrap();
        // An explicit 0 is a value, not "unset": it turns the file's delay off.
        let merged = flags(&["--delay-us", "0", "--clf-delta", "0.3"]).over(file);
        assert_eq!(merged.link_faults.drop_pct, Some(5.0));
        assert_eq!(merged.link_faults.delay_us, Some(0.0));
        assert_eq!(merged.clf.alpha, Some(2.0));
        assert_eq!(merged.clf.delta, Some(0.3));
        let spec = merged.check().unwrap();
        assert_eq!(spec.link_faults.drop_pct, 5.0);
        assert_eq!(spec.link_faults.delay_us, 0.0);
    }

    #[test]
    fn a_bad_flag_value_is_refused_with_the_allowed_ones() {
        use clap::Parser;
        let err = Cli::try_parse_from(["trial", "--sensors", "perfect"])
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("ideal") && err.contains("realistic"), "{err}");
        let err = Cli::try_parse_from(["trial", "--controller", "lqr"])
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("clf-no-attenuation"), "{err}");
    }
}
