//! Madgwick's attitude filter for gyro + accelerometer (Madgwick 2010, "An efficient orientation
//! filter for inertial and inertial/magnetic sensor arrays", IMU form).
//!
//! Written here rather than taken from a crate: the filter is thirty lines, the board needs it in
//! `f32` without allocation and the tests need it in `f64`, and the conventions must be the
//! paper's (scalar first, body → world, `q' = ½ q ⊗ (0, Ω)`, accelerometer +1 g on z when level).

use crate::Real;
use crate::vec3::Vec3;

/// Madgwick filter state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Madgwick<T> {
    q: [T; 4],
    initialized: bool,
}

impl<T: Real> Default for Madgwick<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real> Madgwick<T> {
    /// Not yet initialised: the first sample sets the attitude from the accelerometer.
    pub fn new() -> Self {
        Self {
            q: [T::one(), T::zero(), T::zero(), T::zero()],
            initialized: false,
        }
    }

    /// Forget the attitude; the next sample initialises it again.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// The estimate as the filter holds it (either hemisphere).
    pub fn quaternion(&self) -> [T; 4] {
        self.q
    }

    /// The estimate in the r0 ≤ 0 hemisphere, where the CLF's q* = (−1, 0, 0, 0) lives.
    pub fn estimate(&self) -> [T; 4] {
        flip_to_negative_hemisphere(self.q)
    }

    /// One sample: `gyro_rad_s` in body axes, `accel` in any unit (only its direction is used),
    /// `beta_rad_s` Madgwick's gain, `dt_s` the time since the previous sample (`None`: no
    /// integration, as for the first sample or after a gap).
    pub fn update(&mut self, gyro_rad_s: Vec3<T>, accel: Vec3<T>, beta_rad_s: T, dt_s: Option<T>) {
        let a_norm_sq = accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2];
        if !self.initialized {
            if let Some(q) = from_gravity(accel, a_norm_sq) {
                self.q = q;
            }
            self.initialized = true;
            return;
        }
        let Some(dt) = dt_s else { return };
        let half = T::from_f32(0.5);
        let two = T::from_f32(2.0);
        let [q0, q1, q2, q3] = self.q;
        let [gx, gy, gz] = gyro_rad_s;

        // q' = ½ q ⊗ (0, Ω)
        let mut dq = [
            half * (-q1 * gx - q2 * gy - q3 * gz),
            half * (q0 * gx + q2 * gz - q3 * gy),
            half * (q0 * gy - q1 * gz + q3 * gx),
            half * (q0 * gz + q1 * gy - q2 * gx),
        ];

        if a_norm_sq > T::zero() {
            let inv_a = T::one() / a_norm_sq.square_root();
            let [ax, ay, az] = accel.map(|x| x * inv_a);
            // Madgwick eq. (25)–(26): f = R(q)ᵀ e_z − â, gradient Jᵀ f.
            let f0 = two * (q1 * q3 - q0 * q2) - ax;
            let f1 = two * (q0 * q1 + q2 * q3) - ay;
            let f2 = T::one() - two * (q1 * q1 + q2 * q2) - az;
            let grad = [
                -two * q2 * f0 + two * q1 * f1,
                two * q3 * f0 + two * q0 * f1 - two * two * q1 * f2,
                -two * q0 * f0 + two * q3 * f1 - two * two * q2 * f2,
                two * q1 * f0 + two * q2 * f1,
            ];
            let g_norm_sq = grad.iter().fold(T::zero(), |s, g| s + *g * *g);
            if g_norm_sq > T::zero() {
                let k = beta_rad_s / g_norm_sq.square_root();
                for (d, g) in dq.iter_mut().zip(grad) {
                    *d = *d - k * g;
                }
            }
        }

        let mut q = [q0, q1, q2, q3];
        for (qi, d) in q.iter_mut().zip(dq) {
            *qi = *qi + d * dt;
        }
        let n_sq = q.iter().fold(T::zero(), |s, x| s + *x * *x);
        let inv_n = T::one() / n_sq.square_root();
        self.q = q.map(|x| x * inv_n);
    }
}

/// `q` or `−q`, whichever has r0 ≤ 0.
pub fn flip_to_negative_hemisphere<T: Real>(q: [T; 4]) -> [T; 4] {
    if q[0] > T::zero() { q.map(|x| -x) } else { q }
}

/// The attitude with zero yaw whose accelerometer reading points along `accel`: the shortest
/// rotation taking `â` to world z, `q ∝ (1 + âz, ây, −âx, 0)`.
fn from_gravity<T: Real>(accel: Vec3<T>, a_norm_sq: T) -> Option<[T; 4]> {
    if a_norm_sq <= T::zero() || !a_norm_sq.is_finite() {
        return None;
    }
    let inv_a = T::one() / a_norm_sq.square_root();
    let [ax, ay, az] = accel.map(|x| x * inv_a);
    let w = T::one() + az;
    if w <= T::from_f32(1e-6) {
        // Upside down: a roll of π.
        return Some([T::zero(), T::one(), T::zero(), T::zero()]);
    }
    let q = [w, ay, -ax, T::zero()];
    let inv_n = T::one() / (w * w + ay * ay + ax * ax).square_root();
    Some(q.map(|x| x * inv_n))
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;
    use crate::pid::euler_zyx;

    /// Accelerometer reading `R(q)ᵀ e_z` at attitude `q` (R of docs/controller.md §2).
    fn gravity_in_body(q: [f64; 4]) -> [f64; 3] {
        let [q0, q1, q2, q3] = q;
        [
            2.0 * (q1 * q3 - q0 * q2),
            2.0 * (q0 * q1 + q2 * q3),
            1.0 - 2.0 * (q1 * q1 + q2 * q2),
        ]
    }

    fn from_euler(roll: f64, pitch: f64) -> [f64; 4] {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        [cp * cr, cp * sr, sp * cr, -sp * sr]
    }

    #[test]
    fn first_sample_initialises_from_gravity() {
        for (roll, pitch) in [
            (0.0, 0.0),
            (0.3, 0.0),
            (0.0, -0.4),
            (0.2, 0.25),
            (-1.0, 0.5),
        ] {
            let mut f = Madgwick::<f64>::new();
            let a = gravity_in_body(from_euler(roll, pitch));
            f.update([0.0; 3], a.map(|x| x * 2048.0), 0.1, Some(1e-3));
            let got = euler_zyx(f.quaternion());
            assert_relative_eq!(got[0], roll, epsilon = 1e-9);
            assert_relative_eq!(got[1], pitch, epsilon = 1e-9);
            assert!(f.estimate()[0] <= 0.0);
        }
        let mut f = Madgwick::<f64>::new();
        f.update([0.0; 3], [0.0, 0.0, -1.0], 0.1, None);
        assert_relative_eq!(euler_zyx(f.quaternion())[0].abs(), core::f64::consts::PI);
    }

    #[test]
    fn gyro_only_integration_follows_the_kinematics() {
        // β = 0: pure q' = ½ q ⊗ (0, Ω). A constant yaw rate for 1 s gives yaw = rate.
        let mut f = Madgwick::<f64>::new();
        f.update([0.0; 3], [0.0, 0.0, 1.0], 0.0, None);
        let rate = 0.5;
        for _ in 0..1000 {
            f.update([0.0, 0.0, rate], [0.0, 0.0, 1.0], 0.0, Some(1e-3));
        }
        assert_relative_eq!(euler_zyx(f.quaternion())[2], rate, max_relative = 1e-6);
        // A roll rate: the sign convention of body rates (right-handed, body axes).
        let mut f = Madgwick::<f64>::new();
        f.update([0.0; 3], [0.0, 0.0, 1.0], 0.0, None);
        for _ in 0..200 {
            f.update([0.5, 0.0, 0.0], [0.0, 0.0, 1.0], 0.0, Some(1e-3));
        }
        assert_relative_eq!(euler_zyx(f.quaternion())[0], 0.1, max_relative = 1e-6);
    }

    #[test]
    fn accelerometer_pulls_a_wrong_estimate_to_the_true_tilt() {
        // Start level, then hold the board at 20° roll: with β = 0.1 rad/s the error shrinks at
        // about β per second, so 0.35 rad is gone well within 10 s at 1 kHz.
        let truth = from_euler(0.35, -0.1);
        let mut f = Madgwick::<f32>::new();
        f.update([0.0; 3], [0.0, 0.0, 1.0], 0.1, None);
        let a = gravity_in_body(truth).map(|x| x as f32);
        for _ in 0..10_000 {
            f.update([0.0; 3], a, 0.1, Some(1e-3));
        }
        let got = euler_zyx(f.quaternion().map(f64::from));
        assert_relative_eq!(got[0], 0.35, epsilon = 2e-3);
        assert_relative_eq!(got[1], -0.1, epsilon = 2e-3);
        let n: f32 = f.quaternion().iter().map(|x| x * x).sum();
        assert_relative_eq!(n, 1.0, epsilon = 1e-5);
    }

    #[test]
    fn no_dt_and_zero_accel_do_no_harm() {
        let mut f = Madgwick::<f32>::new();
        f.update([0.0; 3], [0.0; 3], 0.1, None);
        assert_eq!(f.quaternion(), [1.0, 0.0, 0.0, 0.0]);
        f.update([1.0, 0.0, 0.0], [0.0; 3], 0.1, None);
        assert_eq!(f.quaternion(), [1.0, 0.0, 0.0, 0.0]);
        f.update([1.0, 0.0, 0.0], [0.0; 3], 0.1, Some(1e-3));
        assert!(f.quaternion().iter().all(|x| x.is_finite()));
        assert!(f.quaternion()[1] > 0.0);
        assert_eq!(f.estimate(), f.quaternion().map(|x| -x));
    }
}
