//! Small fixed-size vector and quaternion helpers on plain `[f64; N]` arrays.
//!
//! Plain arrays keep the per-period path free of allocation and let the compiler keep the RK4
//! state in registers; the plant integrates ~40 right-hand sides per control period.

/// Quaternion `(r0, r1, r2, r3)`, scalar first, as in the paper's `q = (r0, r)`.
pub type Quat = [f64; 4];
/// A 3-vector.
pub type Vec3 = [f64; 3];

/// The hover attitude of every preset: the paper's desired attitude `q* = (−1, 0, 0, 0)`.
pub const Q_HOVER: Quat = [-1.0, 0.0, 0.0, 0.0];

#[inline]
pub(crate) fn add3(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub(crate) fn sub3(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn scale3(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub(crate) fn dot3(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross3(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub(crate) fn norm3(a: Vec3) -> f64 {
    dot3(a, a).sqrt()
}

#[inline]
pub(crate) fn is_finite3(a: Vec3) -> bool {
    a.iter().all(|x| x.is_finite())
}

#[inline]
pub(crate) fn is_finite4(a: Quat) -> bool {
    a.iter().all(|x| x.is_finite())
}

/// `q ⊗ p` (Hamilton product, scalar first).
#[inline]
pub fn quat_mul(q: Quat, p: Quat) -> Quat {
    let [a, b, c, d] = q;
    let [e, f, g, h] = p;
    [
        a * e - b * f - c * g - d * h,
        a * f + b * e + c * h - d * g,
        a * g - b * h + c * e + d * f,
        a * h + b * g - c * f + d * e,
    ]
}

/// Euclidean norm of a quaternion.
#[inline]
pub fn quat_norm(q: Quat) -> f64 {
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt()
}

/// Kinematics `q' = ½ q ⊗ (0, Ω)` (eq. 13; Ω in body axes).
#[inline]
pub(crate) fn quat_rate(q: Quat, omega_body_rad_s: Vec3) -> Quat {
    let [a, b, c, d] = q;
    let [x, y, z] = omega_body_rad_s;
    [
        0.5 * (-b * x - c * y - d * z),
        0.5 * (a * x + c * z - d * y),
        0.5 * (a * y - b * z + d * x),
        0.5 * (a * z + b * y - c * x),
    ]
}

/// `R(q) = I + 2 r0 S(r) + 2 S(r)²` applied to a body vector: world components.
pub fn rotate_body_to_world(q: Quat, v_body: Vec3) -> Vec3 {
    let r0 = q[0];
    let r = [q[1], q[2], q[3]];
    let rxv = cross3(r, v_body);
    let rxrxv = cross3(r, rxv);
    add3(v_body, add3(scale3(rxv, 2.0 * r0), scale3(rxrxv, 2.0)))
}

/// `R(q)ᵀ e_z`: the world's up axis seen in body axes (third row of `R`).
#[inline]
pub(crate) fn world_up_in_body(q: Quat) -> Vec3 {
    let [w, x, y, z] = q;
    [
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    ]
}

/// Geodesic attitude error from the hover attitude, `2·atan2(|r|, |r0|)`, in degrees.
///
/// `q` and `−q` give the same value, so it is the rotation angle to `q* = (−1, 0, 0, 0)`.
pub fn attitude_error_deg(q: Quat) -> f64 {
    let r_norm = norm3([q[1], q[2], q[3]]);
    (2.0 * r_norm.atan2(q[0].abs())).to_degrees()
}

/// Euler angles ZYX (`R = Rz(yaw) Ry(pitch) Rx(roll)`) in degrees: `[roll, pitch, yaw]`.
pub fn euler_zyx_deg(q: Quat) -> Vec3 {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    // Clamped: rounding can push |sin(pitch)| a hair past 1 at gimbal lock.
    let pitch = (2.0 * (w * y - x * z)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()]
}

/// Quaternion for a rotation of `angle_rad` about the unit `axis`, in the `r0 ≤ 0` hemisphere
/// that the paper's controllers expect.
pub fn quat_from_axis_angle(axis: Vec3, angle_rad: f64) -> Quat {
    let (s, c) = (0.5 * angle_rad).sin_cos();
    let q = [c, axis[0] * s, axis[1] * s, axis[2] * s];
    if q[0] > 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn rotation_matches_the_papers_matrix_form() {
        // R(q) = I + 2 r0 S(r) + 2 S(r)², written out element by element.
        let q = {
            let n = quat_norm([0.3, -0.5, 0.7, 0.2]);
            [0.3 / n, -0.5 / n, 0.7 / n, 0.2 / n]
        };
        let (r0, r) = (q[0], [q[1], q[2], q[3]]);
        #[rustfmt::skip]
        let s = [
            [0.0, -r[2], r[1]],
            [r[2], 0.0, -r[0]],
            [-r[1], r[0], 0.0],
        ];
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let s2: f64 = (0..3).map(|k| s[i][k] * s[k][j]).sum();
                m[i][j] = f64::from(u8::from(i == j)) + 2.0 * r0 * s[i][j] + 2.0 * s2;
            }
        }
        let v = [0.4, -1.1, 2.3];
        let got = rotate_body_to_world(q, v);
        for i in 0..3 {
            let want: f64 = (0..3).map(|j| m[i][j] * v[j]).sum();
            assert_relative_eq!(got[i], want, epsilon = 1e-14);
        }
        let up = world_up_in_body(q);
        for j in 0..3 {
            assert_relative_eq!(up[j], m[2][j], epsilon = 1e-14);
        }
    }

    #[test]
    fn euler_angles_of_a_known_rotation() {
        // Rz(30°) Ry(−20°) Rx(10°) composed as quaternions.
        let rx = quat_from_axis_angle([1.0, 0.0, 0.0], 10f64.to_radians());
        let ry = quat_from_axis_angle([0.0, 1.0, 0.0], (-20f64).to_radians());
        let rz = quat_from_axis_angle([0.0, 0.0, 1.0], 30f64.to_radians());
        let q = quat_mul(rz, quat_mul(ry, rx));
        let e = euler_zyx_deg(q);
        assert_relative_eq!(e[0], 10.0, epsilon = 1e-12);
        assert_relative_eq!(e[1], -20.0, epsilon = 1e-12);
        assert_relative_eq!(e[2], 30.0, epsilon = 1e-12);
        let neg = euler_zyx_deg([-q[0], -q[1], -q[2], -q[3]]);
        assert_relative_eq!(neg[0], 10.0, epsilon = 1e-12);
    }

    #[test]
    fn attitude_error_is_the_rotation_angle_for_both_signs() {
        let axis = {
            let n = norm3([1.0, 2.0, -2.0]);
            [1.0 / n, 2.0 / n, -2.0 / n]
        };
        let q = quat_from_axis_angle(axis, 25f64.to_radians());
        assert!(q[0] <= 0.0);
        assert_relative_eq!(attitude_error_deg(q), 25.0, epsilon = 1e-12);
        assert_relative_eq!(
            attitude_error_deg([-q[0], -q[1], -q[2], -q[3]]),
            25.0,
            epsilon = 1e-12
        );
        assert_eq!(attitude_error_deg(Q_HOVER), 0.0);
    }

    #[test]
    fn quat_rate_is_half_q_times_pure_omega() {
        let q = [0.5, 0.5, -0.5, 0.5];
        let w = [0.3, -0.7, 1.9];
        let p = quat_mul(q, [0.0, w[0], w[1], w[2]]);
        let got = quat_rate(q, w);
        for i in 0..4 {
            assert_relative_eq!(got[i], 0.5 * p[i], epsilon = 1e-15);
        }
    }
}
