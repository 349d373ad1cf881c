//! One control period without the link: estimator → controller → mixer → PWM.

use protocol::{ClfParams, ControllerKind, PidParams, SensorScale, VehicleParams};

use crate::clf::{ClfController, ClfGains};
use crate::controller::{ClfLaw, ControlInput, Controller, NoController, PidLaw};
use crate::estimator::{Madgwick, flip_to_negative_hemisphere};
use crate::mixer::{MixOutput, Mixer};
use crate::params::{self, ParamError};
use crate::pid::{Pid, PidGains};
use crate::vec3::{Vec3, from_f32};
use crate::{Real, defaults};

/// ±32768 counts = ± full scale.
const COUNTS_FULL_SCALE: f32 = 32768.0;

/// What one control step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Control<T> {
    /// Commanded body torque τ, N·m, before the mixer clamps anything.
    pub torque_nm: Vec3<T>,
    /// The adaptive estimate d̂ (zero for the PID), N·m.
    pub dhat_nm: Vec3<T>,
    /// Rotor speeds, PWM and saturation.
    pub mix: MixOutput<T>,
}

/// Estimator, the paper's three controllers, an optional law of the board's own (`U`, offered
/// as `ControllerKind::Board`), mixer and their parameters, generic over the float type.
#[derive(Debug, Clone, Copy)]
pub struct FlightCore<T, U = NoController> {
    controller: ControllerKind,
    inertia_kg_m2: Vec3<T>,
    mixer: Mixer<T>,
    gyro_rad_s_per_count: T,
    accel_g_per_count: T,
    estimator_gain_rad_s: T,
    madgwick: Madgwick<T>,
    clf: ClfLaw<T>,
    pid: PidLaw<T>,
    user: U,
}

impl<T: Real> Default for FlightCore<T> {
    fn default() -> Self {
        Self::new()
    }
}

/// The controller was not offered: `ControllerKind::Board` on a core without a law of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotOffered;

fn gyro_scale<T: Real>(s: &SensorScale) -> T {
    T::from_f32(f32::from(s.gyro_dps) * (core::f32::consts::PI / 180.0) / COUNTS_FULL_SCALE)
}

fn accel_scale<T: Real>(s: &SensorScale) -> T {
    T::from_f32(f32::from(s.accel_g) / COUNTS_FULL_SCALE)
}

impl<T: Real> FlightCore<T> {
    /// Everything at [`crate::defaults`], the paper's controllers only.
    pub fn new() -> Self {
        Self::with_controller(NoController)
    }
}

impl<T: Real, U: Controller<T>> FlightCore<T, U> {
    /// Everything at [`crate::defaults`], with `user` as the board's own law.
    pub fn with_controller(user: U) -> Self {
        let vehicle = defaults::vehicle();
        let scale = defaults::sensor_scale();
        Self {
            controller: defaults::CONTROLLER,
            inertia_kg_m2: from_f32(vehicle.inertia_kg_m2),
            mixer: Mixer::new_unchecked(&vehicle),
            gyro_rad_s_per_count: gyro_scale(&scale),
            accel_g_per_count: accel_scale(&scale),
            estimator_gain_rad_s: T::from_f32(defaults::estimator().gain),
            madgwick: Madgwick::new(),
            clf: ClfLaw {
                state: ClfController::new(),
                gains: params::clf_gains_unchecked(&defaults::clf()),
                attenuate: true,
            },
            pid: PidLaw {
                state: Pid::new(),
                gains: params::pid_gains_unchecked(&defaults::pid()),
            },
            user,
        }
    }

    /// Whether this core offers `kind`: the paper's three always, `Board` with a law of its
    /// own.
    pub fn offers(&self, kind: ControllerKind) -> bool {
        kind != ControllerKind::Board || U::OFFERED
    }

    /// Bit set for `Hello::controllers`.
    pub fn offered_bits(&self) -> u8 {
        ControllerKind::ALL
            .iter()
            .filter(|k| self.offers(**k))
            .fold(0, |bits, k| bits | k.bit())
    }

    /// The running controller.
    pub fn controller(&self) -> ControllerKind {
        self.controller
    }

    /// Switch controller; the new one starts from a clean state (no stale integrator or d̂).
    /// A controller this core does not offer leaves the running one.
    pub fn select_controller(&mut self, kind: ControllerKind) -> Result<(), NotOffered> {
        if !self.offers(kind) {
            return Err(NotOffered);
        }
        self.controller = kind;
        self.reset_controllers();
        Ok(())
    }

    /// The board's own law.
    pub fn user_controller(&self) -> &U {
        &self.user
    }

    /// Protocol version 2: the board's own law and how many parameters it has, or `None`
    /// without one.
    pub fn describe_user_controller(&self) -> Option<protocol::ControllerInfo> {
        U::OFFERED.then(|| protocol::ControllerInfo {
            name: protocol::short_string(U::NAME),
            params: u8::try_from(U::PARAMS.len()).unwrap_or(u8::MAX),
        })
    }

    /// Protocol version 2: parameter `index` of the board's own law, with its current value.
    pub fn describe_user_param(&self, index: u8) -> Option<protocol::ParamInfo> {
        let spec = U::PARAMS.get(usize::from(index))?;
        Some(protocol::ParamInfo {
            index,
            name: protocol::short_string(spec.name),
            unit: protocol::short_string(spec.unit),
            min: spec.min,
            max: spec.max,
            default: spec.default,
            value: self.user.param(usize::from(index)),
        })
    }

    /// Protocol version 2: set parameter `index` of the board's own law, if its spec accepts
    /// `value`; otherwise nothing changes.
    pub fn set_user_param(&mut self, index: u8, value: f32) -> Result<(), protocol::NackReason> {
        let spec = U::PARAMS
            .get(usize::from(index))
            .ok_or(protocol::NackReason::UnknownParam(index))?;
        if !spec.accepts(value) {
            return Err(protocol::NackReason::ParamOutOfRange(index));
        }
        self.user.set_param(usize::from(index), value);
        Ok(())
    }

    /// Replace the CLF gains atomically: all of `p` or, on error, none of it.
    pub fn set_clf(&mut self, p: &ClfParams) -> Result<(), ParamError> {
        self.clf.gains = params::clf_gains(p)?;
        Ok(())
    }

    /// Replace the PID gains atomically.
    pub fn set_pid(&mut self, p: &PidParams) -> Result<(), ParamError> {
        self.pid.gains = params::pid_gains(p)?;
        Ok(())
    }

    /// Replace the vehicle (CLF's J, mixer, PWM law) atomically.
    pub fn set_vehicle(&mut self, v: &VehicleParams) -> Result<(), ParamError> {
        self.mixer = Mixer::new(v)?;
        self.inertia_kg_m2 = from_f32(v.inertia_kg_m2);
        Ok(())
    }

    /// Replace the IMU full scale.
    pub fn set_sensor_scale(&mut self, s: &SensorScale) -> Result<(), ParamError> {
        params::check_sensor_scale(s)?;
        self.gyro_rad_s_per_count = gyro_scale(s);
        self.accel_g_per_count = accel_scale(s);
        Ok(())
    }

    /// Replace Madgwick's β, rad/s.
    pub fn set_estimator_gain(&mut self, gain_rad_s: f32) -> Result<(), ParamError> {
        params::check_estimator(&protocol::EstimatorConfig {
            mode: protocol::EstimatorMode::Madgwick,
            gain: gain_rad_s,
        })?;
        self.estimator_gain_rad_s = T::from_f32(gain_rad_s);
        Ok(())
    }

    /// The mixer and PWM law in use.
    pub fn mixer(&self) -> &Mixer<T> {
        &self.mixer
    }

    /// The CLF gains in use.
    pub fn clf_gains(&self) -> &ClfGains<T> {
        &self.clf.gains
    }

    /// The PID gains in use.
    pub fn pid_gains(&self) -> &PidGains<T> {
        &self.pid.gains
    }

    /// Forget the attitude estimate.
    pub fn reset_estimator(&mut self) {
        self.madgwick.reset();
    }

    /// Zero d̂, the PID's integrators and the board's own law's state; the next sample is a
    /// first sample.
    pub fn reset_controllers(&mut self) {
        self.clf.reset();
        self.pid.reset();
        self.user.reset();
    }

    /// Feed one IMU sample to the estimator; returns the body rate in rad/s.
    pub fn update_estimator(
        &mut self,
        gyro_counts: [i16; 3],
        accel_counts: [i16; 3],
        dt_s: Option<T>,
    ) -> Vec3<T> {
        let counts = |c: i16| T::from_f32(f32::from(c));
        let gyro_rad_s = gyro_counts.map(|c| counts(c) * self.gyro_rad_s_per_count);
        let accel_g = accel_counts.map(|c| counts(c) * self.accel_g_per_count);
        self.madgwick
            .update(gyro_rad_s, accel_g, self.estimator_gain_rad_s, dt_s);
        gyro_rad_s
    }

    /// The attitude estimate, r0 ≤ 0.
    pub fn estimate(&self) -> [T; 4] {
        self.madgwick.estimate()
    }

    /// Run the selected controller at `(q, Ω)` and mix its torque at hover thrust. `q` may be
    /// in either hemisphere; it is flipped to r0 ≤ 0 first (q* = (−1, 0, 0, 0)).
    pub fn control(&mut self, q: [T; 4], omega_body_rad_s: Vec3<T>, dt_s: Option<T>) -> Control<T> {
        let input = ControlInput {
            q: flip_to_negative_hemisphere(q),
            omega_rad_s: omega_body_rad_s,
            dt_s,
            inertia_kg_m2: self.inertia_kg_m2,
        };
        let out = match self.controller {
            ControllerKind::Clf | ControllerKind::ClfNoAttenuation => {
                self.clf.attenuate = self.controller == ControllerKind::Clf;
                self.clf.step(&input)
            }
            ControllerKind::Pid => self.pid.step(&input),
            ControllerKind::Board => self.user.step(&input),
        };
        let (torque_nm, dhat_nm) = (out.torque_nm, out.dhat_nm);
        Control {
            torque_nm,
            dhat_nm,
            mix: self.mixer.mix(torque_nm),
        }
    }

    /// One whole period from raw IMU counts: estimator, controller, mixer.
    pub fn step_imu(
        &mut self,
        gyro_counts: [i16; 3],
        accel_counts: [i16; 3],
        dt_s: Option<T>,
    ) -> Control<T> {
        let omega = self.update_estimator(gyro_counts, accel_counts, dt_s);
        let q = self.estimate();
        self.control(q, omega, dt_s)
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;

    #[test]
    fn counts_scale_to_the_configured_full_scale() {
        let mut core = FlightCore::<f64>::new();
        let w = core.update_estimator([16384, -32768, 0], [0, 0, 2048], None);
        assert_relative_eq!(w[0], 1000f64.to_radians(), max_relative = 1e-6);
        assert_relative_eq!(w[1], -2000f64.to_radians(), max_relative = 1e-6);
        core.set_sensor_scale(&SensorScale {
            gyro_dps: 500,
            accel_g: 4,
        })
        .unwrap();
        let w = core.update_estimator([16384, 0, 0], [0, 0, 8192], None);
        assert_relative_eq!(w[0], 250f64.to_radians(), max_relative = 1e-6);
    }

    #[test]
    fn level_and_still_hovers_with_every_controller() {
        let hover = crate::fixture::get().parameters.hover_rpm; // docs/controller.md §4, §13
        for kind in ControllerKind::PAPER {
            let mut core = FlightCore::<f64>::new();
            core.select_controller(kind).unwrap();
            let out = core.step_imu([0; 3], [0, 0, 2048], None);
            for w in out.mix.rpm {
                assert_relative_eq!(w, hover, max_relative = 1e-6);
            }
            assert_eq!(out.torque_nm, [0.0; 3], "{kind:?}");
        }
    }

    #[test]
    fn q_and_minus_q_give_the_same_torque() {
        let mut core = FlightCore::<f64>::new();
        let q = [0.96, 0.2, -0.15, 0.1];
        let a = core.control(q, [0.5, -0.3, 0.2], None).torque_nm;
        core.reset_controllers();
        let b = core
            .control(q.map(|x| -x), [0.5, -0.3, 0.2], None)
            .torque_nm;
        assert_eq!(a, b);
    }

    #[test]
    fn rejected_gains_leave_the_running_ones() {
        let mut core = FlightCore::<f32>::new();
        let before = *core.clf_gains();
        let bad = ClfParams {
            beta: f32::NAN,
            alpha: 1.0,
            ..defaults::clf()
        };
        assert!(core.set_clf(&bad).is_err());
        assert_eq!(*core.clf_gains(), before);
        let pid_before = *core.pid_gains();
        let bad = PidParams {
            kp1: [1.0, 1.0, 1.0],
            ki2: [-1.0; 3],
            ..defaults::pid()
        };
        assert!(core.set_pid(&bad).is_err());
        assert_eq!(*core.pid_gains(), pid_before);
        let mixer_before = *core.mixer();
        let bad = VehicleParams {
            pwm_slope: 0.002,
            rpm_max: -5.0,
            ..defaults::vehicle()
        };
        assert!(core.set_vehicle(&bad).is_err());
        assert_eq!(*core.mixer(), mixer_before);
    }
}
