//! One RK4 substep of the body's rotation (eq. (13)), and the rotor loads it integrates.

use crate::math::{Quat, Vec3, add3, cross3, quat_norm, quat_rate, scale3};

/// Attitude and body rate, what RK4 integrates.
#[derive(Debug, Clone, Copy)]
pub(super) struct BodyState {
    pub(super) q: Quat,
    pub(super) omega: Vec3,
}

/// Total thrust and body torque of the rotors at one instant.
#[derive(Debug, Clone, Copy)]
pub(super) struct Load {
    pub(super) thrust_n: f64,
    pub(super) torque_nm: Vec3,
}

/// The rotors' load at the three times an RK4 substep evaluates.
#[derive(Debug, Clone, Copy)]
pub(super) struct SubstepLoads {
    pub(super) start: Load,
    pub(super) mid: Load,
    pub(super) end: Load,
}

/// Simpson averages over a period's substeps, summed ([`super::StepInfo`]'s torques and thrust).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Averages {
    pub(super) actuator: Vec3,
    pub(super) disturbance: Vec3,
    pub(super) thrust: f64,
}

impl Averages {
    pub(super) fn add(&mut self, l: &SubstepLoads, d: Vec3) {
        for (axis, d_axis) in d.iter().enumerate() {
            self.actuator[axis] +=
                (l.start.torque_nm[axis] + 4.0 * l.mid.torque_nm[axis] + l.end.torque_nm[axis])
                    / 6.0;
            self.disturbance[axis] += d_axis;
        }
        self.thrust += (l.start.thrust_n + 4.0 * l.mid.thrust_n + l.end.thrust_n) / 6.0;
    }
}

/// Right-hand side of eq. (13): `(q', Ω')`.
#[inline(always)]
fn rhs(q: Quat, omega: Vec3, inertia: Vec3, inv_inertia: Vec3, torque: Vec3) -> (Quat, Vec3) {
    let j_omega = [
        inertia[0] * omega[0],
        inertia[1] * omega[1],
        inertia[2] * omega[2],
    ];
    let gyroscopic = cross3(omega, j_omega);
    let domega = [
        (torque[0] - gyroscopic[0]) * inv_inertia[0],
        (torque[1] - gyroscopic[1]) * inv_inertia[1],
        (torque[2] - gyroscopic[2]) * inv_inertia[2],
    ];
    (quat_rate(q, omega), domega)
}

#[inline(always)]
fn axpy4(q: Quat, h: f64, d: Quat) -> Quat {
    [
        q[0] + h * d[0],
        q[1] + h * d[1],
        q[2] + h * d[2],
        q[3] + h * d[3],
    ]
}

/// One classical RK4 substep of eq. (13) under the rotor `loads` plus the disturbance `d`,
/// the quaternion renormalised after it.
#[inline(always)]
pub(super) fn rk4(
    s: BodyState,
    inertia: Vec3,
    inv_inertia: Vec3,
    loads: &SubstepLoads,
    d: Vec3,
    h: f64,
) -> BodyState {
    let (q, omega) = (s.q, s.omega);
    let (k1q, k1w) = rhs(
        q,
        omega,
        inertia,
        inv_inertia,
        add3(loads.start.torque_nm, d),
    );
    let (k2q, k2w) = rhs(
        axpy4(q, 0.5 * h, k1q),
        add3(omega, scale3(k1w, 0.5 * h)),
        inertia,
        inv_inertia,
        add3(loads.mid.torque_nm, d),
    );
    let (k3q, k3w) = rhs(
        axpy4(q, 0.5 * h, k2q),
        add3(omega, scale3(k2w, 0.5 * h)),
        inertia,
        inv_inertia,
        add3(loads.mid.torque_nm, d),
    );
    let (k4q, k4w) = rhs(
        axpy4(q, h, k3q),
        add3(omega, scale3(k3w, h)),
        inertia,
        inv_inertia,
        add3(loads.end.torque_nm, d),
    );
    let h6 = h / 6.0;
    let mut q = q;
    let mut omega = omega;
    for k in 0..4 {
        q[k] += h6 * (k1q[k] + 2.0 * k2q[k] + 2.0 * k3q[k] + k4q[k]);
    }
    for k in 0..3 {
        omega[k] += h6 * (k1w[k] + 2.0 * k2w[k] + 2.0 * k3w[k] + k4w[k]);
    }
    let inv_norm = 1.0 / quat_norm(q);
    BodyState {
        q: q.map(|x| x * inv_norm),
        omega,
    }
}
