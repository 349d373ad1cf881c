//! Torque and hover thrust → rotor speeds (the inverse of paper eq. 21, '+' layout), clamped to
//! the rotor limits, → PWM duty through the calibrated law of eq. 22.

use protocol::VehicleParams;

use crate::Real;
use crate::defaults::GRAVITY_M_S2;
use crate::params::{ParamError, check_vehicle};
use crate::vec3::Vec3;

/// Wire units per percent of duty: `Actuators::pwm` is duty × 65535 and `Pw` is duty × 100.
const WIRE_PER_PERCENT: f32 = 65535.0 / 100.0;

/// The mixer and PWM law for one vehicle; every division is done once, here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer<T> {
    thrust_hover_n: T,
    inv_kappa1: T,
    inv_arm_kappa1: T,
    inv_kappa2: T,
    rpm_min: T,
    rpm_max: T,
    rpm_min_sq: T,
    rpm_max_sq: T,
    wire_per_rpm: T,
    wire_at_zero_rpm: T,
    pwm_stop: u16,
}

/// What the mixer made of one torque command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixOutput<T> {
    /// Commanded rotor speeds, rpm, after clamping.
    pub rpm: [T; 4],
    /// PWM commands, wire units (duty × 65535).
    pub pwm: [u16; 4],
    /// At least one rotor was clamped (or the command was not finite).
    pub saturated: bool,
}

/// `round(x)` for the wire, saturating at both ends; NaN → 0.
#[inline(always)]
fn wire_units(x: f32) -> u16 {
    // `as` saturates and maps NaN to 0; +0.5 rounds half up, which is round() for x ≥ 0.
    (x + 0.5) as u16
}

impl<T: Real> Mixer<T> {
    /// A mixer for `vehicle`, or the first parameter that is out of range.
    pub fn new(vehicle: &VehicleParams) -> Result<Self, ParamError> {
        check_vehicle(vehicle)?;
        Ok(Self::new_unchecked(vehicle))
    }

    /// [`Mixer::new`] for parameters known to pass [`check_vehicle`] (the defaults).
    pub(crate) fn new_unchecked(vehicle: &VehicleParams) -> Self {
        let c = T::from_f32;
        let kappa1 = c(vehicle.kappa1);
        let wire_per_rpm = c(vehicle.pwm_slope * WIRE_PER_PERCENT);
        let wire_at_zero_rpm = c(vehicle.pwm_intercept * WIRE_PER_PERCENT);
        Self {
            thrust_hover_n: c(vehicle.mass_kg) * c(GRAVITY_M_S2),
            inv_kappa1: T::one() / kappa1,
            inv_arm_kappa1: T::one() / (c(vehicle.arm_m) * kappa1),
            inv_kappa2: T::one() / c(vehicle.kappa2),
            rpm_min: c(vehicle.rpm_min),
            rpm_max: c(vehicle.rpm_max),
            rpm_min_sq: c(vehicle.rpm_min) * c(vehicle.rpm_min),
            rpm_max_sq: c(vehicle.rpm_max) * c(vehicle.rpm_max),
            wire_per_rpm,
            wire_at_zero_rpm,
            pwm_stop: wire_units(wire_at_zero_rpm.as_f32()),
        }
    }

    /// Hover thrust `m g`, N.
    pub fn thrust_hover_n(&self) -> T {
        self.thrust_hover_n
    }

    /// The PWM law at 0 rpm (the ESC's stop point): what a disarmed board outputs.
    pub fn pwm_stop(&self) -> u16 {
        self.pwm_stop
    }

    /// eq. (22): `Pw = slope·w + intercept` in %, as wire units.
    #[inline]
    pub fn pwm_for_rpm(&self, rpm: T) -> u16 {
        wire_units((self.wire_per_rpm * rpm + self.wire_at_zero_rpm).as_f32())
    }

    /// Squared rotor speeds that give `thrust_n` and `torque_body_nm` exactly (inverse of
    /// eq. 21), before any clamping; they may be negative.
    #[inline]
    pub fn rotor_speeds_sq(&self, thrust_n: T, torque_body_nm: Vec3<T>) -> [T; 4] {
        let quarter = T::from_f32(0.25);
        let half = T::from_f32(0.5);
        // eq. (21) as sums and differences of u_i = w_i²:
        //   S = fT/κ1 = Σu,  A = τ1/(lκ1) = u4 − u2,  B = τ2/(lκ1) = u3 − u1,
        //   C = τ3/κ2 = (u2 + u4) − (u1 + u3).
        let s = thrust_n * self.inv_kappa1 * quarter;
        let a = torque_body_nm[0] * self.inv_arm_kappa1 * half;
        let b = torque_body_nm[1] * self.inv_arm_kappa1 * half;
        let c = torque_body_nm[2] * self.inv_kappa2 * quarter;
        [s - c - b, s + c - a, s - c + b, s + c + a]
    }

    /// Mix a torque command at hover thrust; clamp each rotor to `[rpm_min, rpm_max]`.
    #[inline]
    pub fn mix(&self, torque_body_nm: Vec3<T>) -> MixOutput<T> {
        let speeds_sq = self.rotor_speeds_sq(self.thrust_hover_n, torque_body_nm);
        let mut saturated = false;
        let mut rpm = [T::zero(); 4];
        let mut pwm = [0u16; 4];
        for ((w_sq, w), out) in speeds_sq.iter().zip(rpm.iter_mut()).zip(pwm.iter_mut()) {
            // Compare squares so only in-range rotors pay for a square root; NaN lands in the
            // last arm (every comparison is false) and is clamped to rpm_min.
            *w = if *w_sq >= self.rpm_min_sq && *w_sq <= self.rpm_max_sq {
                w_sq.square_root()
            } else if *w_sq > self.rpm_max_sq {
                saturated = true;
                self.rpm_max
            } else {
                saturated = true;
                self.rpm_min
            };
            *out = self.pwm_for_rpm(*w);
        }
        MixOutput {
            rpm,
            pwm,
            saturated,
        }
    }
}

/// eq. (21): thrust (N) and body torque (N·m) of rotor speeds `rpm`, motors 1–4.
pub fn forward<T: Real>(vehicle: &VehicleParams, rpm: [T; 4]) -> (T, Vec3<T>) {
    let c = T::from_f32;
    let u = rpm.map(|w| w * w);
    let kappa1 = c(vehicle.kappa1);
    let arm_kappa1 = c(vehicle.arm_m) * kappa1;
    let thrust = kappa1 * (u[0] + u[1] + u[2] + u[3]);
    let torque = [
        arm_kappa1 * (u[3] - u[1]),
        arm_kappa1 * (u[2] - u[0]),
        c(vehicle.kappa2) * (-u[0] + u[1] - u[2] + u[3]),
    ];
    (thrust, torque)
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;
    use crate::defaults;

    #[test]
    fn hover_speed_is_the_papers() {
        let m = Mixer::<f64>::new(&defaults::vehicle()).unwrap();
        let out = m.mix([0.0; 3]);
        // docs/controller.md §4: w_h = sqrt(m g / 4κ1), the fixture's "hover_rpm" (g = 9.81; the
        // parameters are f32 on the wire, hence 1e-6).
        let hover_rpm = crate::fixture::get().parameters.hover_rpm;
        for w in out.rpm {
            assert_relative_eq!(w, hover_rpm, max_relative = 1e-6);
        }
        assert!(!out.saturated);
    }

    #[test]
    fn round_trip_through_eq_21() {
        let v = defaults::vehicle();
        let m = Mixer::<f64>::new(&v).unwrap();
        for torque in [[0.0, 0.0, 0.0], [0.05, -0.03, 0.002], [-0.1, 0.1, -0.004]] {
            let out = m.mix(torque);
            assert!(!out.saturated);
            let (thrust, back) = forward(&v, out.rpm);
            assert_relative_eq!(thrust, m.thrust_hover_n(), max_relative = 1e-9);
            for i in 0..3 {
                assert_relative_eq!(back[i], torque[i], epsilon = 1e-12, max_relative = 1e-9);
            }
        }
    }

    #[test]
    fn sign_of_each_axis_follows_eq_21() {
        let m = Mixer::<f64>::new(&defaults::vehicle()).unwrap();
        let roll = m.mix([0.05, 0.0, 0.0]).rpm;
        assert!(roll[3] > roll[1] && roll[0] == roll[2]);
        let pitch = m.mix([0.0, 0.05, 0.0]).rpm;
        assert!(pitch[2] > pitch[0] && pitch[1] == pitch[3]);
        let yaw = m.mix([0.0, 0.0, 0.002]).rpm;
        assert!(yaw[1] > yaw[0] && yaw[3] > yaw[2]);
    }

    #[test]
    fn large_torque_saturates_and_clamps_to_the_rotor_limits() {
        let v = defaults::vehicle();
        let m = Mixer::<f32>::new(&v).unwrap();
        // docs/controller.md §4: about 0.17 N·m is the most roll torque at hover thrust.
        let out = m.mix([1.0, 0.0, 0.0]);
        assert!(out.saturated);
        assert_eq!(out.rpm[3], v.rpm_max);
        assert_eq!(out.rpm[1], v.rpm_min);
        assert!(!m.mix([0.1, 0.0, 0.0]).saturated);
        let nan = m.mix([f32::NAN, 0.0, 0.0]);
        assert!(nan.saturated);
        assert!(nan.rpm.iter().all(|w| w.is_finite()));
    }

    #[test]
    fn pwm_law_is_eq_22_in_wire_units() {
        let v = defaults::vehicle();
        let m = Mixer::<f32>::new(&v).unwrap();
        // Pw = 0.001008 w + 5.004 %, wire = round(Pw / 100 · 65535).
        let wire = |rpm: f64| ((0.001008 * rpm + 5.004) / 100.0 * 65535.0).round() as u16;
        for rpm in [0.0, 1000.0, 12230.2, 20000.0] {
            let got = m.pwm_for_rpm(rpm as f32);
            assert!(
                got.abs_diff(wire(rpm)) <= 1,
                "{rpm}: {got} vs {}",
                wire(rpm)
            );
        }
        assert_eq!(m.pwm_stop(), 3279); // 5.004 % of 65535 = 3279.37
        // An offset of ΔPw = 0.4 % is Δw ≈ 396.8 rpm (docs/controller.md §4).
        let dw = 0.4 / 0.001008;
        assert_relative_eq!(dw, 396.825, max_relative = 1e-4);
        // Saturating at both ends instead of wrapping.
        let extreme = Mixer::<f32>::new(&VehicleParams {
            pwm_slope: 1.0,
            ..v
        })
        .unwrap();
        assert_eq!(extreme.pwm_for_rpm(20000.0), u16::MAX);
    }
}
