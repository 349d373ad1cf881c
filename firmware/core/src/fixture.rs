//! The committed checkpoint fixture, `tests/fixtures/checkpoints.json`
//! (docs/controller.md §13), parsed for the unit tests. Test-only: the library stays `no_std`.

use std::collections::BTreeMap;
use std::string::String;
use std::sync::LazyLock;
use std::vec::Vec;

use serde::Deserialize;

/// The fixture as committed; every test reads its reference values from here.
pub(crate) const TEXT: &str = include_str!("../tests/fixtures/checkpoints.json");

/// The whole file. Unknown fields are refused, so a renamed key fails loudly.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Fixture {
    pub parameters: Parameters,
    pub states: Vec<State>,
}

/// `"parameters"`: the vehicle and CLF gains the states were computed with, and the disturbance
/// torques of the paper's pulses at hover.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Parameters {
    /// diag(J), kg·m².
    #[serde(rename = "J")]
    pub inertia_kg_m2: [f64; 3],
    pub alpha: f64,
    pub beta: f64,
    #[serde(rename = "Gamma")]
    pub gamma: [f64; 3],
    #[serde(rename = "Lambda")]
    pub lambda: [f64; 3],
    pub hover_rpm: f64,
    /// Body torque (N·m) at hover of ΔPw = +0.4 on motor 4 and −0.4 on motor 2.
    pub d_exp1_pair: [f64; 3],
    /// The same for ±0.5.
    pub d_exp2_pair: [f64; 3],
    /// +0.4 on motor 4 alone.
    pub d_exp1_single: [f64; 3],
    /// +0.5 on motor 4 alone.
    pub d_exp2_single: [f64; 3],
    /// Reference initial attitudes (scalar first, r0 ≤ 0), keyed "1"–"5".
    pub rand_init_q0: BTreeMap<String, [f64; 4]>,
    /// Their geodesic angles from q*, degrees.
    pub rand_init_angle_deg: BTreeMap<String, f64>,
}

/// One checkpoint state `x = (q, Ω)` with an adaptive estimate `d̂`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct State {
    pub name: String,
    pub q: [f64; 4],
    #[serde(rename = "Omega")]
    pub omega: [f64; 3],
    pub dhat: [f64; 3],
    /// ρ⁻¹ as printed.
    pub clf: Expected,
    /// ρ ≡ 0 (`clf-no-attenuation`).
    pub clf_norho: Expected,
    /// ρ⁻¹ grouped.
    pub clf_grouped: Expected,
}

/// One variant's reference values at one state.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Expected {
    #[serde(rename = "V")]
    pub v: f64,
    #[serde(rename = "LfV")]
    pub lf_v: f64,
    #[serde(rename = "LgV")]
    pub lg_v: [f64; 3],
    pub rho_inv: f64,
    pub omega: f64,
    pub p: f64,
    pub k: [f64; 3],
    pub tau: [f64; 3],
    pub dhat_dot: [f64; 3],
}

static PARSED: LazyLock<Fixture> = LazyLock::new(|| {
    serde_json::from_str(TEXT).unwrap_or_else(|e| panic!("tests/fixtures/checkpoints.json: {e}"))
});

/// The parsed fixture (parsed once per test binary).
pub(crate) fn get() -> &'static Fixture {
    &PARSED
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;

    use super::*;
    use crate::defaults;
    use crate::mixer::forward;

    /// An `f32` parameter as the board holds it, against the fixture's `f64`.
    fn same(board: f32, fixture: f64, what: &str) {
        assert!(
            approx::relative_eq!(f64::from(board), fixture, max_relative = 1e-7),
            "{what}: board boots with {board:e}, fixture says {fixture:e}"
        );
    }

    #[test]
    fn fixture_parameters_are_the_boot_defaults() {
        let p = &get().parameters;
        let clf = defaults::clf();
        let vehicle = defaults::vehicle();
        same(clf.alpha, p.alpha, "alpha");
        same(clf.beta, p.beta, "beta");
        for i in 0..3 {
            same(clf.gamma[i], p.gamma[i], "Gamma");
            same(clf.lambda[i], p.lambda[i], "Lambda");
            same(vehicle.inertia_kg_m2[i], p.inertia_kg_m2[i], "J");
        }
        // w_h = sqrt(m g / 4κ1) (docs/controller.md §4).
        let m_g = f64::from(vehicle.mass_kg) * f64::from(defaults::GRAVITY_M_S2);
        let w_h = (m_g / (4.0 * f64::from(vehicle.kappa1))).sqrt();
        assert_relative_eq!(w_h, p.hover_rpm, max_relative = 1e-6);
    }

    #[test]
    fn pulse_torques_follow_from_eq_21_and_22() {
        // ΔPw on a motor is Δw = ΔPw / slope about hover (eq. 22), then eq. 21
        // (docs/controller.md §4, §12).
        let p = &get().parameters;
        let v = defaults::vehicle();
        let w_h = p.hover_rpm;
        let slope = f64::from(v.pwm_slope);
        let (_, hover) = forward(&v, [w_h; 4]);
        let cases = [
            ([0.0, -0.4, 0.0, 0.4], p.d_exp1_pair, "d_exp1_pair"),
            ([0.0, -0.5, 0.0, 0.5], p.d_exp2_pair, "d_exp2_pair"),
            ([0.0, 0.0, 0.0, 0.4], p.d_exp1_single, "d_exp1_single"),
            ([0.0, 0.0, 0.0, 0.5], p.d_exp2_single, "d_exp2_single"),
        ];
        for (delta_pw, want, what) in cases {
            let rpm: [f64; 4] = core::array::from_fn(|i| w_h + delta_pw[i] / slope);
            let (_, torque) = forward(&v, rpm);
            for i in 0..3 {
                let got = torque[i] - hover[i];
                assert!(
                    approx::relative_eq!(got, want[i], epsilon = 1e-12, max_relative = 1e-6),
                    "{what}[{i}]: {got:e} against {:e}",
                    want[i]
                );
            }
        }
    }

    #[test]
    fn random_initial_attitudes_are_unit_and_their_angles_agree() {
        let p = &get().parameters;
        assert_eq!(p.rand_init_q0.len(), 5);
        for (key, q) in &p.rand_init_q0 {
            let n: f64 = q.iter().map(|x| x * x).sum();
            assert_relative_eq!(n, 1.0, max_relative = 1e-12);
            assert!(q[0] <= 0.0, "{key}: r0 > 0");
            // Geodesic angle from q*, 2·atan2(|r|, |r0|) (docs/controller.md §2).
            let r = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
            let angle_deg = (2.0 * r.atan2(q[0].abs())).to_degrees();
            let Some(want) = p.rand_init_angle_deg.get(key) else {
                panic!("no rand_init_angle_deg for {key}");
            };
            assert_relative_eq!(angle_deg, *want, max_relative = 1e-12);
        }
    }
}
