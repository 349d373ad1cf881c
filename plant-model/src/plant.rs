//! The plant: a rigid body on a spherical joint at its centre of gravity, driven by four rotors.

use serde::{Deserialize, Serialize};

mod integrate;

use integrate::{Averages, BodyState, Load, SubstepLoads};

use crate::ConfigError;
use crate::disturbances::Disturbances;
use crate::events::TIME_EPS_S;
use crate::math::{
    Quat, Vec3, add3, attitude_error_deg, euler_zyx_deg, is_finite3, is_finite4, quat_norm, scale3,
    world_up_in_body,
};
use crate::scenario::Scenario;
use crate::sensors::{ImuModel, ImuSample, SensorParams};
use crate::vehicle::{Mixer, MotorParams, PwmLaw, VehicleParams};

/// How the board's command becomes a body torque.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActuatorModel {
    /// The commanded body torque acts directly: no lag, no saturation. PWM offsets and motor
    /// losses become the torque they would cause at hover.
    Ideal,
    /// PWM → rotor speed (inverse eq. 22), first-order lag, speed limits, '+' mixer (eq. 21).
    #[default]
    Realistic,
}

/// What the board commands for one period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActuatorInput {
    /// Duty per motor (percent), motors 1..4 at indices 0..3.
    Pwm([f64; 4]),
    /// Body torque the controller asked for (N·m). Under [`ActuatorModel::Realistic`] it is
    /// allocated to rotor speeds at hover thrust by the inverse mixer.
    Torque(Vec3),
}

/// Everything the plant needs. `Default`: Table 1, realistic sensors and actuators, hover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// Rigid body and rotor coefficients.
    pub vehicle: VehicleParams,
    /// ESC/motor lag and limits.
    pub motors: MotorParams,
    /// PWM calibration (eq. 22).
    pub pwm_law: PwmLaw,
    /// IMU error model.
    pub sensors: SensorParams,
    /// Ideal or realistic actuators.
    pub actuator_model: ActuatorModel,
    /// The trial scenario.
    pub scenario: Scenario,
    /// RK4 substeps per control period.
    pub substeps: u32,
    /// Sample interval assumed for the first IMU sample's white noise (s).
    #[serde(alias = "nominal_period_secs")]
    pub nominal_period_s: f64,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            vehicle: VehicleParams::default(),
            motors: MotorParams::default(),
            pwm_law: PwmLaw::default(),
            sensors: SensorParams::default(),
            actuator_model: ActuatorModel::default(),
            scenario: Scenario::default(),
            substeps: 10,
            nominal_period_s: 1e-3,
        }
    }
}

impl PlantConfig {
    /// Parses a (partial) TOML file: `[vehicle]`, `[motors]`, `[pwm_law]`, `[sensors]`,
    /// `[scenario]`, `actuator_model`, `substeps`; validated.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text).map_err(|e| ConfigError::toml(&e))?;
        config.validate()?;
        Ok(config)
    }

    /// Validates every part; field paths are prefixed with the section (`motors.rpm_max`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.vehicle.validate().map_err(|e| e.prefixed("vehicle"))?;
        self.motors.validate().map_err(|e| e.prefixed("motors"))?;
        self.pwm_law.validate().map_err(|e| e.prefixed("pwm_law"))?;
        self.sensors.validate().map_err(|e| e.prefixed("sensors"))?;
        self.scenario.validate()?;
        if !(1..=10_000).contains(&self.substeps) {
            return Err(ConfigError::Invalid {
                field: "substeps".into(),
                reason: format!("{} not in 1..=10000", self.substeps),
            });
        }
        crate::error::positive("nominal_period_s", self.nominal_period_s)?;
        let hover = self.vehicle.hover_rpm();
        if self.actuator_model == ActuatorModel::Realistic
            && !(self.motors.rpm_min..=self.motors.rpm_max).contains(&hover)
        {
            return Err(ConfigError::Invalid {
                field: "motors.rpm_max".into(),
                reason: format!(
                    "hover needs {hover:.1} rpm, outside [{}, {}]",
                    self.motors.rpm_min, self.motors.rpm_max
                ),
            });
        }
        Ok(())
    }
}

/// The true state, for logs and for trials that bypass the board's estimator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// Attitude, body → world, scalar first.
    pub q: Quat,
    /// Body rate (rad/s).
    pub omega_rad_s: Vec3,
    /// `[roll, pitch, yaw]`, ZYX (degrees).
    pub euler_deg: Vec3,
    /// Rotor speeds, motors 1..4 (rpm).
    pub rotor_rpm: [f64; 4],
    /// Trial time (s).
    pub time_s: f64,
}

/// What happened during one [`Plant::step`]. Torques are averages over the step, body axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// External torque that acted on the body (scheduled torques, turbulence and, under the
    /// ideal model, PWM offsets and motor losses converted at hover), N·m.
    pub disturbance_torque_nm: Vec3,
    /// Torque the rotors (or the ideal actuator) produced, N·m.
    pub actuator_torque_nm: Vec3,
    /// Total rotor thrust (N); under the ideal torque model, the hover thrust.
    pub thrust_n: f64,
    /// PWM offsets the schedule added this period (duty percent, motors 1..4).
    pub pwm_offset_pct: [f64; 4],
    /// A rotor command fell outside `[rpm_min, rpm_max]` and was clipped.
    pub saturated: bool,
    /// The vehicle was clamped (scenario `hold_until_s`).
    pub held: bool,
    /// The state is NaN or infinite; the plant no longer integrates.
    pub non_finite: bool,
}

/// The simulated vehicle on its bench.
#[derive(Debug, Clone)]
pub struct Plant {
    config: PlantConfig,
    mixer: Mixer,
    inertia: Vec3,
    inv_inertia: Vec3,
    hover_rpm: f64,
    q: Quat,
    omega: Vec3,
    rotor_rpm: [f64; 4],
    time_s: f64,
    imu: ImuModel,
    disturbances: Disturbances,
    non_finite: bool,
}

/// The rotors' first-order lag factors `e^(−s/T)` over half a substep and a whole one (zero:
/// the rotors are at their command at once).
#[derive(Debug, Clone, Copy)]
struct RotorLag {
    half: f64,
    full: f64,
}

impl RotorLag {
    const NONE: Self = Self {
        half: 0.0,
        full: 0.0,
    };
}

/// What the actuators do over one period ([`Plant::actuation`]).
#[derive(Debug, Clone, Copy)]
struct Actuation {
    /// Rotor speed commands (rpm), held for the period.
    command: [f64; 4],
    /// How the rotors approach them.
    lag: RotorLag,
    /// The ideal actuator's torque, applied as commanded (rotor speeds then only follow).
    ideal_torque: Option<Vec3>,
    /// Torque the ideal model adds for PWM offsets and motor losses, N·m.
    extra_disturbance: Vec3,
    /// A rotor command was clipped.
    saturated: bool,
}

impl Plant {
    /// Validates `config` and sets the vehicle at its initial state (rotors at hover speed).
    pub fn new(config: PlantConfig, seed: u64) -> Result<Self, ConfigError> {
        config.validate()?;
        let q0 = config.scenario.initial_attitude_for_seed(seed);
        // Validation allows a norm 1e-6 off; leave an already-unit quaternion bit for bit alone.
        let n = quat_norm(q0);
        let q = if (n - 1.0).abs() > 4.0 * f64::EPSILON {
            q0.map(|x| x / n)
        } else {
            q0
        };
        let inertia = config.vehicle.inertia_diag_kg_m2;
        let hover_rpm = config.vehicle.hover_rpm();
        let omega = if config.scenario.hold_until_s > 0.0 {
            [0.0; 3]
        } else {
            config.scenario.initial_omega_rad_s
        };
        Ok(Self {
            mixer: Mixer::new(&config.vehicle),
            inertia,
            inv_inertia: inertia.map(|j| 1.0 / j),
            hover_rpm,
            q,
            omega,
            rotor_rpm: [hover_rpm; 4],
            time_s: 0.0,
            imu: ImuModel::new(&config.sensors, seed, config.nominal_period_s),
            disturbances: Disturbances::new(&config.scenario.events, seed),
            non_finite: false,
            config,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &PlantConfig {
        &self.config
    }

    /// The scenario in use.
    pub fn scenario(&self) -> &Scenario {
        &self.config.scenario
    }

    /// Add a disturbance while the trial flies (its times are trial times, as in a schedule).
    /// The caller validates it ([`Event::validate`](crate::events::Event::validate)).
    pub fn inject(&mut self, event: &crate::events::Event) {
        self.disturbances.push(event);
    }

    /// Trial time (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Rotor speed at hover (rpm).
    pub fn hover_rpm(&self) -> f64 {
        self.hover_rpm
    }

    /// Duty (%) that holds a rotor at hover speed.
    pub fn hover_pwm_pct(&self) -> f64 {
        self.config.pwm_law.pwm_from_rpm(self.hover_rpm)
    }

    /// The true state now.
    pub fn truth(&self) -> Truth {
        Truth {
            q: self.q,
            omega_rad_s: self.omega,
            euler_deg: euler_zyx_deg(self.q),
            rotor_rpm: self.rotor_rpm,
            time_s: self.time_s,
        }
    }

    /// Geodesic attitude error now (degrees).
    pub fn attitude_error_deg(&self) -> f64 {
        attitude_error_deg(self.q)
    }

    /// Current total gyro bias (constant, random walk; not faults), rad/s.
    pub fn gyro_bias_rad_s(&self) -> Vec3 {
        self.imu.gyro_bias_rad_s()
    }

    /// One IMU reading of the current state. Advances the sensor RNG: call once per period,
    /// before [`Plant::step`]. The accelerometer senses gravity only (the pivot is at the CG).
    pub fn sample_imu(&mut self) -> ImuSample {
        let g = self.config.vehicle.gravity_m_s2;
        let specific_force = scale3(world_up_in_body(self.q), g);
        let faults = self.disturbances.sensor_faults(self.time_s);
        self.imu
            .sample(self.time_s, self.omega, specific_force, &faults)
    }

    fn held_at(&self, t_s: f64) -> bool {
        t_s + TIME_EPS_S < self.config.scenario.hold_until_s
    }

    /// Rotor speed commands (clipped) and whether any was clipped.
    fn rotor_commands(&self, input: ActuatorInput, offsets: [f64; 4]) -> ([f64; 4], bool) {
        let law = &self.config.pwm_law;
        let mut saturated = false;
        let raw: [f64; 4] = match input {
            ActuatorInput::Pwm(pwm) => {
                std::array::from_fn(|i| law.rpm_from_pwm(pwm[i] + offsets[i]))
            }
            ActuatorInput::Torque(torque) => {
                let w_sq = self
                    .mixer
                    .inverse(self.config.vehicle.hover_thrust_n(), torque);
                // A negative w² is a torque no rotor speeds can give at hover thrust.
                saturated = w_sq.iter().any(|&s| s < 0.0);
                std::array::from_fn(|i| w_sq[i].max(0.0).sqrt() + offsets[i] / law.slope)
            }
        };
        let (lo, hi) = (self.config.motors.rpm_min, self.config.motors.rpm_max);
        let cmd = raw.map(|w| {
            saturated |= w < lo || w > hi;
            w.clamp(lo, hi)
        });
        (cmd, saturated)
    }

    /// Advances the plant by one control period `dt_s` under `input`, with the configured
    /// number of RK4 substeps; the quaternion is renormalised after each substep.
    ///
    /// A period may be split into several calls (a command that takes effect part-way through);
    /// each call evaluates the schedule at its own start. A `dt_s` that is zero, negative or
    /// not finite does nothing and returns zero torques.
    pub fn step(&mut self, input: ActuatorInput, dt_s: f64) -> StepInfo {
        let t0 = self.time_s;
        let offsets = self.disturbances.pwm_offsets(t0);
        let mut info = StepInfo {
            disturbance_torque_nm: [0.0; 3],
            actuator_torque_nm: [0.0; 3],
            thrust_n: 0.0,
            pwm_offset_pct: offsets,
            saturated: false,
            held: self.held_at(t0),
            non_finite: self.non_finite,
        };
        if self.non_finite || !(dt_s.is_finite() && dt_s > 0.0) {
            return info;
        }
        let effectiveness = self.disturbances.motor_effectiveness(t0);
        let turbulence = self.disturbances.turbulence_torque(t0, dt_s);
        let n = self.config.substeps;
        let h = dt_s / f64::from(n);
        let actuation = self.actuation(input, offsets, effectiveness, h);
        info.saturated = actuation.saturated;
        let base_disturbance = add3(turbulence, actuation.extra_disturbance);
        let mut state = BodyState {
            q: self.q,
            omega: self.omega,
        };
        let mut rotor = self.rotor_rpm;
        let mut sums = Averages::default();
        for i in 0..n {
            let t_sub = t0 + f64::from(i) * h;
            let (loads, rotor_end) = self.substep_loads(&actuation, rotor, effectiveness);
            rotor = rotor_end;
            // Scheduled torques at the substep midpoint: exact for ramps, and pulse edges that
            // fall on substep boundaries are honoured exactly.
            let d = add3(
                base_disturbance,
                self.disturbances.scheduled_torque(t_sub + 0.5 * h),
            );
            sums.add(&loads, d);
            if !info.held {
                state = integrate::rk4(state, self.inertia, self.inv_inertia, &loads, d, h);
            }
        }
        let inv_n = 1.0 / f64::from(n);
        info.actuator_torque_nm = scale3(sums.actuator, inv_n);
        info.disturbance_torque_nm = scale3(sums.disturbance, inv_n);
        info.thrust_n = sums.thrust * inv_n;

        self.q = state.q;
        self.omega = state.omega;
        self.rotor_rpm = rotor;
        self.time_s = t0 + dt_s;
        if !self.held_at(self.time_s) && info.held {
            // Released this period: start from the scenario's initial rate.
            self.omega = self.config.scenario.initial_omega_rad_s;
        }
        self.non_finite = !(is_finite4(self.q) && is_finite3(self.omega));
        info.non_finite = self.non_finite;
        info
    }

    /// What the rotors do for the whole period under `input` (the command is held): their
    /// target speeds and first-order lag over half and a whole substep of `h`, or the ideal
    /// actuator's torque, and the torque the ideal model adds for PWM offsets and motor losses.
    fn actuation(
        &self,
        input: ActuatorInput,
        offsets: [f64; 4],
        effectiveness: [f64; 4],
        h: f64,
    ) -> Actuation {
        let law = &self.config.pwm_law;
        match (self.config.actuator_model, input) {
            (ActuatorModel::Ideal, ActuatorInput::Torque(torque)) => {
                let converted = if offsets != [0.0; 4] || effectiveness != [1.0; 4] {
                    let rpm = offsets.map(|o| self.hover_rpm + o / law.slope);
                    self.mixer.torque_of_rpm(rpm, effectiveness).1
                } else {
                    [0.0; 3]
                };
                let w_sq = self
                    .mixer
                    .inverse(self.config.vehicle.hover_thrust_n(), torque);
                Actuation {
                    command: w_sq.map(|s| s.max(0.0).sqrt()),
                    lag: RotorLag::NONE,
                    ideal_torque: Some(torque),
                    extra_disturbance: converted,
                    saturated: false,
                }
            }
            (ActuatorModel::Ideal, ActuatorInput::Pwm(pwm)) => Actuation {
                command: std::array::from_fn(|i| law.rpm_from_pwm(pwm[i] + offsets[i])),
                lag: RotorLag::NONE,
                ideal_torque: None,
                extra_disturbance: [0.0; 3],
                saturated: false,
            },
            (ActuatorModel::Realistic, _) => {
                let (command, saturated) = self.rotor_commands(input, offsets);
                let tau = self.config.motors.time_constant_s;
                let lag = if tau > 0.0 {
                    let half = (-0.5 * h / tau).exp();
                    RotorLag {
                        half,
                        full: half * half,
                    }
                } else {
                    RotorLag::NONE
                };
                Actuation {
                    command,
                    lag,
                    ideal_torque: None,
                    extra_disturbance: [0.0; 3],
                    saturated,
                }
            }
        }
    }

    /// Thrust and torque at the start, middle and end of a substep whose rotors start at
    /// `rotor` (rpm), and the rotor speeds at its end. Rotor speeds follow
    /// `w(s) = c + (w0 − c)·e^(−s/T)` exactly within a period, so the RK4 stages see the rotor
    /// torque at their own times.
    fn substep_loads(
        &self,
        a: &Actuation,
        rotor: [f64; 4],
        effectiveness: [f64; 4],
    ) -> (SubstepLoads, [f64; 4]) {
        let at = |lag: f64| -> [f64; 4] {
            std::array::from_fn(|m| a.command[m] + (rotor[m] - a.command[m]) * lag)
        };
        let (w_mid, w_end) = (at(a.lag.half), at(a.lag.full));
        let loads = match a.ideal_torque {
            Some(torque) => {
                let load = Load {
                    thrust_n: self.config.vehicle.hover_thrust_n(),
                    torque_nm: torque,
                };
                SubstepLoads {
                    start: load,
                    mid: load,
                    end: load,
                }
            }
            None => {
                let load = |w: [f64; 4]| {
                    let (thrust_n, torque_nm) = self.mixer.torque_of_rpm(w, effectiveness);
                    Load {
                        thrust_n,
                        torque_nm,
                    }
                };
                SubstepLoads {
                    start: load(rotor),
                    mid: load(w_mid),
                    end: load(w_end),
                }
            }
        };
        (loads, w_end)
    }
}
