//! The cascaded PID of paper eq. 23 (gains eq. 25), in discrete time.
//!
//! Each integrator is a rectangle rule on the current sample, `I_k = I_{k−1} + T_k e_k`, and the
//! derivative a backward difference, `(E_k − E_{k−1}) / T_k`. The first sample after a reset
//! has no `T_k`: it neither integrates nor differentiates (derivative term 0).

use num_traits::Float;

use crate::Real;
use crate::vec3::{Vec3, add, hadamard, scale, sub};

/// Checked PID gains (see [`crate::params::pid_gains`]), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains<T> {
    /// Inner (rate) loop proportional gain, N·m/(rad/s).
    pub kp1: Vec3<T>,
    /// Inner loop integral gain, N·m/rad.
    pub ki1: Vec3<T>,
    /// Inner loop derivative gain, N·m/(rad/s²).
    pub kd1: Vec3<T>,
    /// Outer (angle) loop proportional gain, (rad/s)/rad.
    pub kp2: Vec3<T>,
    /// Outer loop integral gain, (rad/s)/(rad·s).
    pub ki2: Vec3<T>,
}

/// ZYX Euler angles (roll, pitch, yaw) of `q` (scalar first, body → world), rad.
///
/// `q` and `−q` give the same angles, so the hemisphere does not matter here.
pub fn euler_zyx<T: Real>(q: [T; 4]) -> Vec3<T> {
    let one = T::one();
    let two = T::from_f32(2.0);
    let [r0, r1, r2, r3] = q;
    let roll = Float::atan2(two * (r0 * r1 + r2 * r3), one - two * (r1 * r1 + r2 * r2));
    // Clamped by hand (NaN passes through to the board's check) and as atan2 rather than asin:
    // libm's asinf computes in f64, which the M4F does in software.
    let s = two * (r0 * r2 - r3 * r1);
    let sin_pitch = if s > one {
        one
    } else if s < -one {
        -one
    } else {
        s
    };
    let cos_pitch = (one - sin_pitch * sin_pitch).square_root();
    let pitch = Float::atan2(sin_pitch, cos_pitch);
    let yaw = Float::atan2(two * (r0 * r3 + r1 * r2), one - two * (r2 * r2 + r3 * r3));
    [roll, pitch, yaw]
}

/// The PID's state: two integrators and the previous rate error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pid<T> {
    angle_integral: Vec3<T>,
    rate_integral: Vec3<T>,
    rate_error_prev: Option<Vec3<T>>,
}

impl<T: Real> Pid<T> {
    /// Integrators at zero, no previous sample.
    pub fn new() -> Self {
        Self {
            angle_integral: [T::zero(); 3],
            rate_integral: [T::zero(); 3],
            rate_error_prev: None,
        }
    }

    /// Back to [`Pid::new`].
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// `∫e` (outer loop) and `∫E` (inner loop).
    pub fn integrals(&self) -> (Vec3<T>, Vec3<T>) {
        (self.angle_integral, self.rate_integral)
    }

    /// One period of eq. 23 for a level reference; returns the body torque, N·m.
    ///
    /// `dt_s` is the time since the previous sample (`None` or ≤ 0: treat as a first sample).
    pub fn step(
        &mut self,
        gains: &PidGains<T>,
        q: [T; 4],
        omega_body_rad_s: Vec3<T>,
        dt_s: Option<T>,
    ) -> Vec3<T> {
        // Reference minus measurement (docs/controller.md §8: the other sign is positive feedback).
        let angle_error = euler_zyx(q).map(|a| -a);
        let dt = match (dt_s, self.rate_error_prev) {
            (Some(dt), Some(_)) if dt > T::zero() => Some(dt),
            _ => None,
        };
        if let Some(dt) = dt {
            self.angle_integral = add(self.angle_integral, scale(dt, angle_error));
        }
        let omega_desired = add(
            hadamard(gains.kp2, angle_error),
            hadamard(gains.ki2, self.angle_integral),
        );
        let rate_error = sub(omega_desired, omega_body_rad_s);
        let derivative = match (dt, self.rate_error_prev) {
            (Some(dt), Some(prev)) => {
                self.rate_integral = add(self.rate_integral, scale(dt, rate_error));
                scale(T::one() / dt, sub(rate_error, prev))
            }
            _ => [T::zero(); 3],
        };
        self.rate_error_prev = Some(rate_error);
        add(
            add(
                hadamard(gains.kp1, rate_error),
                hadamard(gains.ki1, self.rate_integral),
            ),
            hadamard(gains.kd1, derivative),
        )
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;

    fn gains() -> PidGains<f64> {
        PidGains {
            kp1: [1.0, 2.0, 3.0],
            ki1: [0.5, 0.25, 0.125],
            kd1: [0.1, 0.2, 0.3],
            kp2: [2.0, 3.0, 4.0],
            ki2: [0.01, 0.02, 0.03],
        }
    }

    /// `q` for a roll of `angle` rad, in the r0 ≤ 0 hemisphere.
    fn roll(angle: f64) -> [f64; 4] {
        [-(angle / 2.0).cos(), -(angle / 2.0).sin(), 0.0, 0.0]
    }

    #[test]
    fn euler_angles_of_axis_rotations_and_of_q_star() {
        assert_eq!(euler_zyx([-1.0f64, 0.0, 0.0, 0.0]), [0.0; 3]);
        assert_relative_eq!(euler_zyx(roll(0.3))[0], 0.3, max_relative = 1e-12);
        let h = 0.2f64 / 2.0;
        let pitch = euler_zyx([h.cos(), 0.0, h.sin(), 0.0]);
        assert_relative_eq!(pitch[1], 0.2, max_relative = 1e-12);
        let yaw = euler_zyx([-h.cos(), 0.0, 0.0, -h.sin()]);
        assert_relative_eq!(yaw[2], 0.2, max_relative = 1e-12);
    }

    #[test]
    fn discrete_form_by_hand_over_three_samples() {
        let g = gains();
        let mut pid = Pid::<f64>::new();
        let q = roll(0.1);
        let w = [0.2, -0.1, 0.05];
        let e = [-0.1, 0.0, 0.0];

        // k = 0: no dt, so no integration and derivative 0 even though a dt is offered.
        let u0 = pid.step(&g, q, w, Some(0.01));
        let rate_e0: std::vec::Vec<f64> = (0..3).map(|i| g.kp2[i] * e[i] - w[i]).collect();
        for i in 0..3 {
            assert_relative_eq!(u0[i], g.kp1[i] * rate_e0[i], epsilon = 1e-15);
        }
        assert_eq!(pid.integrals(), ([0.0; 3], [0.0; 3]));

        // k = 1 at T = 0.01 with a new rate.
        let dt = 0.01;
        let w1 = [0.1, 0.0, 0.0];
        let u1 = pid.step(&g, q, w1, Some(dt));
        for i in 0..3 {
            let int_e = dt * e[i];
            let rate_e1 = g.kp2[i] * e[i] + g.ki2[i] * int_e - w1[i];
            let int_rate = dt * rate_e1;
            let d = (rate_e1 - rate_e0[i]) / dt;
            let want = g.kp1[i] * rate_e1 + g.ki1[i] * int_rate + g.kd1[i] * d;
            assert_relative_eq!(u1[i], want, epsilon = 1e-12);
            assert_relative_eq!(pid.integrals().0[i], int_e, epsilon = 1e-15);
        }

        // A gap (None) neither integrates nor differentiates.
        let before = pid.integrals();
        let u2 = pid.step(&g, q, w1, None);
        assert_eq!(pid.integrals(), before);
        for i in 0..3 {
            let rate_e = g.kp2[i] * e[i] + g.ki2[i] * before.0[i] - w1[i];
            let want = g.kp1[i] * rate_e + g.ki1[i] * before.1[i];
            assert_relative_eq!(u2[i], want, epsilon = 1e-12);
        }
    }

    #[test]
    fn level_and_still_gives_zero_and_a_roll_gives_restoring_torque() {
        let g = gains();
        let mut pid = Pid::<f64>::new();
        assert_eq!(
            pid.step(&g, [-1.0, 0.0, 0.0, 0.0], [0.0; 3], None),
            [0.0; 3]
        );
        // Positive roll must give negative roll torque (negative feedback).
        pid.reset();
        let u = pid.step(&g, roll(0.2), [0.0; 3], None);
        assert!(u[0] < 0.0, "{u:?}");
    }
}
