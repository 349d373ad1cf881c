//! The CLF-based robust adaptive controller (paper eq. 5–7, 17–20; docs/controller.md §5–§7).

use crate::Real;
use crate::vec3::{Vec3, add, cross, dot, hadamard, scale, sub};

/// Which ρ⁻¹ the Sontag-type formula uses (eq. 5–7).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attenuation {
    /// `ρ⁻¹ = δ|r0 + 1| + ‖Ω‖`, as printed in the paper.
    Printed,
    /// `ρ⁻¹ = δ(|r0 + 1| + ‖Ω‖)`.
    Grouped,
    /// `ρ ≡ 0`: the controller `clf-no-attenuation`.
    Off,
}

impl From<protocol::RhoForm> for Attenuation {
    fn from(rho: protocol::RhoForm) -> Self {
        match rho {
            protocol::RhoForm::Printed => Self::Printed,
            protocol::RhoForm::Grouped => Self::Grouped,
        }
    }
}

/// Checked gains of the CLF controller (see [`crate::params::clf_gains`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClfGains<T> {
    /// α of eq. 17.
    pub alpha: T,
    /// β of eq. 17.
    pub beta: T,
    /// δ of ρ⁻¹.
    pub delta: T,
    /// Γ = diag(gamma).
    pub gamma: Vec3<T>,
    /// Λ = diag(lambda) of eq. 20; zero turns adaptation off.
    pub lambda: Vec3<T>,
    /// The ρ⁻¹ form `clf` uses (`clf-no-attenuation` always uses [`Attenuation::Off`]).
    pub rho: Attenuation,
}

/// Every intermediate of one evaluation, for telemetry and the checkpoint tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClfTerms<T> {
    /// `V` (eq. 17).
    pub v: T,
    /// `L_fV` (eq. 18).
    pub lf_v: T,
    /// `L_gV = L_hV = β eᵀ` (eq. 18).
    pub lg_v: Vec3<T>,
    /// `ρ⁻¹(x)`.
    pub rho_inv: T,
    /// `ω = L_fV + |L_hV| ρ⁻¹` (eq. 6).
    pub omega: T,
    /// `p` of the Sontag-type formula (eq. 5).
    pub p: T,
    /// `k(x) = −p L_gVᵀ`.
    pub k: Vec3<T>,
}

/// Evaluate eq. 5–7 and 17–18 at `x = (q, Ω)`, with `q` scalar first in the r0 ≤ 0 hemisphere
/// and `J = diag(inertia_kg_m2)`.
pub fn clf_terms<T: Real>(
    gains: &ClfGains<T>,
    attenuation: Attenuation,
    inertia_kg_m2: Vec3<T>,
    q: [T; 4],
    omega_body_rad_s: Vec3<T>,
) -> ClfTerms<T> {
    let half = T::from_f32(0.5);
    let two = T::from_f32(2.0);
    let r0 = q[0];
    let r = [q[1], q[2], q[3]];
    let w = omega_body_rad_s;

    // e = Ω − Γr
    let e = sub(w, hadamard(gains.gamma, r));
    let j_e = hadamard(inertia_kg_m2, e);
    let r0_plus_1 = r0 + T::one();

    // eq. (17)
    let v = two * gains.alpha * r0_plus_1 + half * gains.beta * dot(e, j_e);

    // eq. (18): (r0 I + S(r)) Ω is the kinematics of r; Ω × JΩ the gyroscopic term.
    let r_dot_2 = add(scale(r0, w), cross(r, w));
    let gyro = cross(w, hadamard(inertia_kg_m2, w));
    let lf_v = -gains.alpha * dot(r, w)
        - half * gains.beta * dot(hadamard(j_e, gains.gamma), r_dot_2)
        - gains.beta * dot(e, gyro);
    let lg_v = scale(gains.beta, e);
    let lg_v_sq = dot(lg_v, lg_v);

    let rho_inv = match attenuation {
        Attenuation::Printed => gains.delta * r0_plus_1.abs() + dot(w, w).square_root(),
        Attenuation::Grouped => gains.delta * (r0_plus_1.abs() + dot(w, w).square_root()),
        Attenuation::Off => T::zero(),
    };
    // eq. (6); |L_hV| only matters when ρ⁻¹ ≠ 0.
    let omega = if rho_inv == T::zero() {
        lf_v
    } else {
        lf_v + lg_v_sq.square_root() * rho_inv
    };

    // eq. (5), rearranged so neither branch cancels (docs/controller.md §6).
    let s = (omega * omega + lg_v_sq * lg_v_sq).square_root();
    // Written with `==` so that a NaN anywhere above stays NaN and the board sees it.
    let p = if lg_v_sq == T::zero() {
        T::zero()
    } else if omega > T::zero() {
        (omega + s) / lg_v_sq
    } else {
        let den = s - omega;
        // den = 0 only when ω = 0 and |L_gV|⁴ underflows; then k ≈ 0 anyway.
        if den == T::zero() {
            T::zero()
        } else {
            lg_v_sq / den
        }
    };
    let k = scale(-p, lg_v);

    ClfTerms {
        v,
        lf_v,
        lg_v,
        rho_inv,
        omega,
        p,
        k,
    }
}

/// The controller's state: the adaptive estimate d̂ of eq. 20.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClfController<T> {
    dhat_nm: Vec3<T>,
    /// `L_gV(x_{k−1})`, to apply `d̂_k = d̂_{k−1} + T Λ L_gV(x_{k−1})ᵀ` once `T` is known.
    lg_v_prev: Option<Vec3<T>>,
}

impl<T: Real> ClfController<T> {
    /// `d̂ = 0`, no previous sample.
    pub fn new() -> Self {
        Self {
            dhat_nm: [T::zero(); 3],
            lg_v_prev: None,
        }
    }

    /// Back to `d̂ = 0` and "first sample".
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// The adaptive estimate d̂, N·m.
    pub fn dhat_nm(&self) -> Vec3<T> {
        self.dhat_nm
    }

    /// Set d̂ (tests and checkpoints); the next step does not integrate.
    pub fn set_dhat_nm(&mut self, dhat_nm: Vec3<T>) {
        self.dhat_nm = dhat_nm;
        self.lg_v_prev = None;
    }

    /// One period: first `d̂_k = d̂_{k−1} + T Λ L_gV(x_{k−1})ᵀ` with `T = dt_s` (skipped on the
    /// first sample or when `dt_s` is `None`), then `τ_k = k(x_k) − d̂_k` (eq. 20).
    pub fn step(
        &mut self,
        gains: &ClfGains<T>,
        attenuation: Attenuation,
        inertia_kg_m2: Vec3<T>,
        q: [T; 4],
        omega_body_rad_s: Vec3<T>,
        dt_s: Option<T>,
    ) -> (Vec3<T>, ClfTerms<T>) {
        if let (Some(dt), Some(lg_v_prev)) = (dt_s, self.lg_v_prev) {
            let increment = scale(dt, hadamard(gains.lambda, lg_v_prev));
            self.dhat_nm = add(self.dhat_nm, increment);
        }
        let terms = clf_terms(gains, attenuation, inertia_kg_m2, q, omega_body_rad_s);
        self.lg_v_prev = Some(terms.lg_v);
        (sub(terms.k, self.dhat_nm), terms)
    }
}

#[cfg(test)]
mod checkpoints;
#[cfg(test)]
mod sampling;
