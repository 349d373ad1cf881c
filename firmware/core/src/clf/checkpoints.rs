//! The four checkpoint states of the committed fixture
//! `firmware/core/tests/fixtures/checkpoints.json` (docs/controller.md §13): every
//! reference value and every gain below is read from it, so changing either the fixture or the
//! controller alone fails these tests.

use approx::assert_relative_eq;

use super::*;
use crate::fixture::{self, Expected, State};

/// δ of the checkpoints: Experiment 1's (docs/controller.md §12). The fixture holds no δ; its
/// ρ⁻¹ values fix it, which `fixture_delta_is_experiment_1s` checks.
const DELTA: f64 = 0.12;

fn checkpoints() -> &'static [State] {
    &fixture::get().states
}

fn inertia_kg_m2() -> [f64; 3] {
    fixture::get().parameters.inertia_kg_m2
}

fn gains<T: Real>(rho: Attenuation) -> ClfGains<T> {
    let p = &fixture::get().parameters;
    let c = |x: f64| T::from(x).unwrap_or_else(T::nan);
    ClfGains {
        alpha: c(p.alpha),
        beta: c(p.beta),
        delta: c(DELTA),
        gamma: p.gamma.map(c),
        lambda: p.lambda.map(c),
        rho,
    }
}

fn variants(cp: &State) -> [(Attenuation, &Expected); 3] {
    [
        (Attenuation::Printed, &cp.clf),
        (Attenuation::Off, &cp.clf_norho),
        (Attenuation::Grouped, &cp.clf_grouped),
    ]
}

const F64_REL: f64 = 1e-9;

fn close(got: f64, want: f64, max_relative: f64, what: &str) {
    assert!(
        approx::relative_eq!(got, want, max_relative = max_relative),
        "{what}: got {got:e}, want {want:e}"
    );
}

#[test]
fn fixture_holds_the_four_states() {
    let names: std::vec::Vec<&str> = checkpoints().iter().map(|cp| cp.name.as_str()).collect();
    assert_eq!(names.len(), 4, "{names:?}");
    for cp in checkpoints() {
        let n: f64 = cp.q.iter().map(|x| x * x).sum();
        assert_relative_eq!(n, 1.0, max_relative = 1e-12);
    }
}

#[test]
fn fixture_delta_is_experiment_1s() {
    // Printed: ρ⁻¹ − ‖Ω‖ = δ|r0 + 1|; grouped: ρ⁻¹ = δ(|r0 + 1| + ‖Ω‖) (docs/controller.md §6).
    for cp in checkpoints() {
        let r0_plus_1 = (cp.q[0] + 1.0).abs();
        let omega_norm = dot(cp.omega, cp.omega).sqrt();
        let grouped = cp.clf_grouped.rho_inv / (r0_plus_1 + omega_norm);
        close(grouped, DELTA, 1e-12, &cp.name);
        let printed = (cp.clf.rho_inv - omega_norm) / r0_plus_1;
        close(printed, DELTA, 1e-9, &cp.name);
        assert_eq!(cp.clf_norho.rho_inv, 0.0);
    }
}

#[test]
fn f64_matches_every_checkpoint_term_to_1e_9() {
    for cp in checkpoints() {
        for (att, want) in variants(cp) {
            let g = gains::<f64>(att);
            let got = clf_terms(&g, att, inertia_kg_m2(), cp.q, cp.omega);
            let at = |term: &str| std::format!("{} {att:?} {term}", cp.name);
            close(got.v, want.v, F64_REL, &at("V"));
            close(got.lf_v, want.lf_v, F64_REL, &at("LfV"));
            close(got.rho_inv, want.rho_inv, F64_REL, &at("rho_inv"));
            close(got.omega, want.omega, F64_REL, &at("omega"));
            close(got.p, want.p, F64_REL, &at("p"));
            for i in 0..3 {
                close(got.lg_v[i], want.lg_v[i], F64_REL, &at("LgV"));
                close(got.k[i], want.k[i], F64_REL, &at("k"));
            }
        }
    }
}

#[test]
fn f64_tau_and_adaptation_match_checkpoints() {
    for cp in checkpoints() {
        for (att, want) in variants(cp) {
            let g = gains::<f64>(att);
            let mut ctl = ClfController::<f64>::new();
            ctl.set_dhat_nm(cp.dhat);
            let (tau, _) = ctl.step(&g, att, inertia_kg_m2(), cp.q, cp.omega, None);
            for (i, (got, want)) in tau.iter().zip(want.tau).enumerate() {
                let at = std::format!("{} {att:?} tau[{i}]", cp.name);
                close(*got, want, F64_REL, &at);
            }
            // The next period integrates d̂' = Λ L_gVᵀ over T with L_gV of this period
            // (eq. 20; docs/controller.md §7, §10).
            let dt_s = 1e-3;
            ctl.step(&g, att, inertia_kg_m2(), cp.q, cp.omega, Some(dt_s));
            for i in 0..3 {
                let want_dhat = cp.dhat[i] + dt_s * want.dhat_dot[i];
                let at = std::format!("{} {att:?} dhat[{i}]", cp.name);
                close(ctl.dhat_nm()[i], want_dhat, F64_REL, &at);
            }
        }
    }
}

#[test]
fn f32_tau_matches_checkpoints_to_1e_4() {
    for cp in checkpoints() {
        for (att, want) in variants(cp) {
            let g = gains::<f32>(att);
            let mut ctl = ClfController::<f32>::new();
            ctl.set_dhat_nm(cp.dhat.map(|x| x as f32));
            let (tau, _) = ctl.step(
                &g,
                att,
                inertia_kg_m2().map(|x| x as f32),
                cp.q.map(|x| x as f32),
                cp.omega.map(|x| x as f32),
                None,
            );
            for (i, (got, want)) in tau.iter().zip(want.tau).enumerate() {
                let at = std::format!("{} {att:?} f32 tau[{i}]", cp.name);
                close(f64::from(*got), want, 1e-4, &at);
            }
        }
    }
}

#[test]
fn sontag_identity_holds_where_lgv_is_nonzero() {
    // ω + L_gV·k = −sqrt(ω² + |L_gV|⁴): the property the p formula is built on (eq. 5).
    for cp in checkpoints() {
        for (att, _) in variants(cp) {
            let t = clf_terms(&gains::<f64>(att), att, inertia_kg_m2(), cp.q, cp.omega);
            let lg2 = dot(t.lg_v, t.lg_v);
            let lhs = t.omega + dot(t.lg_v, t.k);
            let rhs = -(t.omega * t.omega + lg2 * lg2).sqrt();
            assert_relative_eq!(lhs, rhs, max_relative = 1e-12);
        }
    }
}

#[test]
fn zero_lgv_gives_zero_feedback_and_lambda_zero_freezes_dhat() {
    let mut g = gains::<f64>(Attenuation::Printed);
    // At q* with Ω = 0, e = 0 so L_gV = 0: p is defined as 0, not 0/0.
    let t = clf_terms(
        &g,
        Attenuation::Printed,
        inertia_kg_m2(),
        [-1.0, 0.0, 0.0, 0.0],
        [0.0; 3],
    );
    assert_eq!(t.p, 0.0);
    assert_eq!(t.k, [0.0; 3]);
    assert_eq!(t.v, 0.0);

    g.lambda = [0.0; 3];
    let mut ctl = ClfController::<f64>::new();
    let cp = &checkpoints()[0];
    for _ in 0..3 {
        ctl.step(
            &g,
            Attenuation::Printed,
            inertia_kg_m2(),
            cp.q,
            cp.omega,
            Some(1e-3),
        );
    }
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
}

#[test]
fn first_sample_after_reset_does_not_integrate() {
    let g = gains::<f64>(Attenuation::Printed);
    let cp = &checkpoints()[0];
    let mut ctl = ClfController::<f64>::new();
    // A dt on the very first sample has no L_gV(x_{k−1}) to integrate.
    ctl.step(
        &g,
        Attenuation::Printed,
        inertia_kg_m2(),
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
    ctl.step(
        &g,
        Attenuation::Printed,
        inertia_kg_m2(),
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_relative_eq!(
        ctl.dhat_nm()[0],
        1e-3 * cp.clf.dhat_dot[0],
        max_relative = 1e-12
    );
    ctl.reset();
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
    ctl.step(
        &g,
        Attenuation::Printed,
        inertia_kg_m2(),
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
}
