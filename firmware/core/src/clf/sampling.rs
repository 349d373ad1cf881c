//! What the control rate does to the CLF controllers near q* (docs/controller.md §11): the
//! printed ρ⁻¹ makes the rate loop so stiff that a zero-order hold at 1 kHz is past its limit.

use super::*;
use crate::defaults;

/// The boot gains (Experiment 1) in `f64`, with the given ρ⁻¹ form and δ.
fn gains(rho: Attenuation, delta: f64) -> ClfGains<f64> {
    ClfGains {
        delta,
        rho,
        ..crate::params::clf_gains_unchecked(&defaults::clf())
    }
}

fn inertia_kg_m2() -> Vec3<f64> {
    defaults::vehicle().inertia_kg_m2.map(f64::from)
}

/// `K_i = −k_i / Ω_i` at q* for a small rate about axis `i` alone.
fn rate_gain(att: Attenuation, delta: f64, axis: usize) -> f64 {
    let eps = 1e-4;
    let mut w = [0.0; 3];
    w[axis] = eps;
    let t = clf_terms(
        &gains(att, delta),
        att,
        inertia_kg_m2(),
        [-1.0, 0.0, 0.0, 0.0],
        w,
    );
    -t.k[axis] / eps
}

/// ‖Ω‖ after `periods` periods at `rate_hz` from `omega0` at q*, or infinity once it passes
/// 10³ rad/s: torque held over each period (ideal actuators), d̂ adapting, the rigid body
/// integrated with 20 Euler substeps per period.
fn fly(att: Attenuation, rate_hz: f64, periods: usize, omega0: Vec3<f64>) -> f64 {
    let g = gains(att, 0.12);
    let j = inertia_kg_m2();
    let dt = 1.0 / rate_hz;
    let h = dt / 20.0;
    let mut ctl = ClfController::<f64>::new();
    let mut q = [-1.0, 0.0, 0.0, 0.0];
    let mut w = omega0;
    for _ in 0..periods {
        let (tau, _) = ctl.step(&g, att, j, q, w, Some(dt));
        for _ in 0..20 {
            let gyro = cross(w, hadamard(j, w));
            let dw: Vec3<f64> = core::array::from_fn(|i| (tau[i] - gyro[i]) / j[i]);
            // q' = ½ q ⊗ (0, Ω)
            let [a, b, c, d] = q;
            let [x, y, z] = w;
            let dq = [
                0.5 * (-b * x - c * y - d * z),
                0.5 * (a * x + c * z - d * y),
                0.5 * (a * y - b * z + d * x),
                0.5 * (a * z + b * y - c * x),
            ];
            w = add(w, scale(h, dw));
            for k in 0..4 {
                q[k] += h * dq[k];
            }
            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            q = q.map(|x| x / n);
        }
        if !w.iter().all(|x| x.is_finite()) || dot(w, w).sqrt() > 1e3 {
            return f64::INFINITY;
        }
    }
    dot(w, w).sqrt()
}

#[test]
fn printed_rate_gain_is_about_2_06_whatever_delta() {
    // ω ≈ (β/2 J_iΓ_i + β)Ω², |L_gV|² = β²Ω²: p and so K = pβ do not depend on δ (§11).
    for axis in 0..3 {
        let k = rate_gain(Attenuation::Printed, 0.12, axis);
        assert!((2.05..2.12).contains(&k), "axis {axis}: K = {k}");
        let k_exp2 = rate_gain(Attenuation::Printed, 0.5, axis);
        assert!((k - k_exp2).abs() < 1e-3, "axis {axis}: {k} vs {k_exp2}");
    }
}

#[test]
fn printed_gain_breaks_the_zero_order_hold_bound_at_1_khz_in_pitch_only() {
    // Rate loop under a ZOH: Ω_{k+1} = (1 − K T / J_i) Ω_k, stable iff K < 2 J_i / T.
    let j = inertia_kg_m2();
    let bound = |axis: usize, rate_hz: f64| 2.0 * j[axis] * rate_hz;
    let k: [f64; 3] = core::array::from_fn(|i| rate_gain(Attenuation::Printed, 0.12, i));
    assert!(
        k[0] < bound(0, 1000.0),
        "roll {} vs {}",
        k[0],
        bound(0, 1000.0)
    );
    assert!(
        k[1] > bound(1, 1000.0),
        "pitch {} vs {}",
        k[1],
        bound(1, 1000.0)
    );
    assert!(
        k[2] < bound(2, 1000.0),
        "yaw {} vs {}",
        k[2],
        bound(2, 1000.0)
    );
    for axis in 0..3 {
        assert!(k[axis] < bound(axis, 2000.0));
        // The other two forms are far inside the 1 kHz bound, at either δ.
        for delta in [0.12, 0.5] {
            for att in [Attenuation::Grouped, Attenuation::Off] {
                let k = rate_gain(att, delta, axis);
                assert!(k < 0.6 * bound(axis, 1000.0), "{att:?} δ {delta}: {k}");
            }
        }
    }
}

#[test]
fn printed_clf_diverges_at_1_khz_and_settles_at_2_khz() {
    let pitch = [0.0, 0.01, 0.0];
    assert_eq!(fly(Attenuation::Printed, 1000.0, 400, pitch), f64::INFINITY);
    assert!(fly(Attenuation::Printed, 2000.0, 800, pitch) < 1e-5);
    for att in [Attenuation::Grouped, Attenuation::Off] {
        assert!(fly(att, 1000.0, 400, pitch) < 1e-4, "{att:?}");
    }
    // Roll alone is inside the bound at 1 kHz, barely: the pole 1 − K T/J₁ ≈ −0.985 decays.
    assert!(fly(Attenuation::Printed, 1000.0, 400, [0.01, 0.0, 0.0]) < 1e-3);
}
