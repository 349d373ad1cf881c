//! The four checkpoint states of `controller-checkpoints.json` (in /work/shared/design/, not part
//! of the build): every value below is copied from that file.

use approx::assert_relative_eq;

use super::*;

/// One variant's reference values at one state.
struct Expected {
    v: f64,
    lf_v: f64,
    lg_v: [f64; 3],
    rho_inv: f64,
    omega: f64,
    p: f64,
    k: [f64; 3],
    tau: [f64; 3],
    dhat_dot: [f64; 3],
}

struct Checkpoint {
    name: &'static str,
    q: [f64; 4],
    omega: [f64; 3],
    dhat: [f64; 3],
    printed: Expected,
    off: Expected,
    grouped: Expected,
}

// controller-checkpoints.json, "parameters"
const ALPHA: f64 = 0.26;
const BETA: f64 = 0.26;
const DELTA: f64 = 0.12;
const GAMMA: [f64; 3] = [30.0, 30.0, 50.0];
const LAMBDA: [f64; 3] = [0.5, 0.5, 0.5];
const INERTIA_KG_M2: [f64; 3] = [0.00104, 0.000975, 0.0016];

// controller-checkpoints.json, "states"
#[rustfmt::skip]
const CHECKPOINTS: [Checkpoint; 4] = [
    Checkpoint {
        name: "S1 moderate error",
        q: [-0.9621023987294832, 0.20254787341673333, -0.15191090506254998, 0.10127393670836667],
        omega: [0.5, -0.3, 0.2],
        dhat: [0.001, -0.0005, 0.0002],
        printed: Expected {
            v: 0.031128695012816773, lf_v: -0.06810813899972257,
            lg_v: [-1.4498734126505202, 1.10690505948789, -1.2645611772087666],
            rho_inv: 0.6209891124493596, omega: 1.310220065114256, p: 1.300715893297461,
            k: [1.8858733911039596, -1.4397690032472699, 1.6448348212423898],
            tau: [1.8848733911039597, -1.43926900324727, 1.6446348212423898],
            dhat_dot: [-0.7249367063252601, 0.553452529743945, -0.6322805886043833],
        },
        off: Expected {
            v: 0.031128695012816773, lf_v: -0.06810813899972257,
            lg_v: [-1.4498734126505202, 1.10690505948789, -1.2645611772087666],
            rho_inv: 0.0, omega: -0.06810813899972257, p: 0.9862706687527342,
            k: [1.4299676203016374, -1.0917079932669063, 1.247199597924435],
            tau: [1.4289676203016375, -1.0912079932669063, 1.246999597924435],
            dhat_dot: [-0.7249367063252601, 0.553452529743945, -0.6322805886043833],
        },
        grouped: Expected {
            v: 0.031128695012816773, lf_v: -0.06810813899972257,
            lg_v: [-1.4498734126505202, 1.10690505948789, -1.2645611772087666],
            rho_inv: 0.07852068018808973, omega: 0.10617393123268185, p: 1.021783862806476,
            k: [1.4814572561584562, -1.1310177274435682, 1.292108204403478],
            tau: [1.4804572561584564, -1.1305177274435683, 1.291908204403478],
            dhat_dot: [-0.7249367063252601, 0.553452529743945, -0.6322805886043833],
        },
    },
    Checkpoint {
        name: "S2 near sliding surface (omega<0 branch)",
        q: [-0.9996373346126617, 0.010001374033143188, 0.020002748066286376, -0.015002061049714781],
        omega: [0.295, 0.605, -0.745],
        dhat: [0.0005, 0.0, -0.0001],
        printed: Expected {
            v: 0.0001885979190507852, lf_v: -0.006854376783992333,
            lg_v: [-0.0013107174585168713, 0.001278565082966261, 0.001326793646292155],
            rho_inv: 1.0040729018866676, omega: -0.004583952736319306, p: 0.0005577161252512641,
            k: [7.310082622632139e-07, -7.130763639535041e-07, -7.399742114180569e-07],
            tau: [-0.0004992689917377368, -7.130763639535041e-07, 9.926002578858194e-05],
            dhat_dot: [-0.0006553587292584356, 0.0006392825414831305, 0.0006633968231460775],
        },
        off: Expected {
            v: 0.0001885979190507852, lf_v: -0.006854376783992333,
            lg_v: [-0.0013107174585168713, 0.001278565082966261, 0.001326793646292155],
            rho_inv: 0.0, omega: -0.006854376783992333, p: 0.00037297990445471745,
            k: [4.888712724447527e-07, -4.768790824838939e-07, -4.948673674251741e-07],
            tau: [-0.0004995111287275552, -4.768790824838939e-07, 9.950513263257483e-05],
            dhat_dot: [-0.0006553587292584356, 0.0006392825414831305, 0.0006633968231460775],
        },
        grouped: Expected {
            v: 0.0001885979190507852, lf_v: -0.006854376783992333,
            lg_v: [-0.0013107174585168713, 0.001278565082966261, 0.001326793646292155],
            rho_inv: 0.12052704569130304, omega: -0.006581839299494612, p: 0.00038842406379070363,
            k: [5.091142017185462e-07, -4.966254453466532e-07, -5.153585799044843e-07],
            tau: [-0.0004994908857982815, -4.966254453466532e-07, 9.948464142009552e-05],
            dhat_dot: [-0.0006553587292584356, 0.0006392825414831305, 0.0006633968231460775],
        },
    },
    Checkpoint {
        name: "S3 large error r0>0",
        q: [0.2996257016633534, 0.4993761694389223, -0.5992514033267068, 0.5493137863828146],
        omega: [2.0, -1.5, 3.0],
        dhat: [-0.002, 0.001, 0.0],
        printed: Expected {
            v: 0.8575047915910975, lf_v: -0.5391649453266903,
            lg_v: [-3.3751341216235944, 4.284160945948313, -6.36107922297659],
            rho_inv: 4.0610799221529295, omega: 33.48892742494714, p: 1.5849245069194298,
            k: [5.349332783501218, -6.7900716748206085, 10.081830350951602],
            tau: [5.351332783501218, -6.791071674820609, 10.081830350951602],
            dhat_dot: [-1.6875670608117972, 2.1420804729741567, -3.180539611488295],
        },
        off: Expected {
            v: 0.8575047915910975, lf_v: -0.5391649453266903,
            lg_v: [-3.3751341216235944, 4.284160945948313, -6.36107922297659],
            rho_inv: 0.0, omega: -0.5391649453266903, p: 0.9923500471060877,
            k: [3.3493145045825377, -4.25138731652187, 6.312417266566375],
            tau: [3.3513145045825374, -4.252387316521871, 6.312417266566375],
            dhat_dot: [-1.6875670608117972, 2.1420804729741567, -3.180539611488295],
        },
        grouped: Expected {
            v: 0.8575047915910975, lf_v: -0.5391649453266903,
            lg_v: [-3.3751341216235944, 4.284160945948313, -6.36107922297659],
            rho_inv: 0.6245700647540017, omega: 4.694154334903113, p: 1.0690924500794072,
            k: [3.6083304074331766, -4.5801641222383935, 6.800581771641255],
            tau: [3.6103304074331763, -4.581164122238394, 6.800581771641255],
            dhat_dot: [-1.6875670608117972, 2.1420804729741567, -3.180539611488295],
        },
    },
    Checkpoint {
        name: "S4 small error, large rate (omega>0)",
        q: [-0.9996373346126617, 0.010001374033143188, 0.020002748066286376, -0.015002061049714781],
        omega: [-0.6, -1.1, 0.7],
        dhat: [0.0, 0.0, 0.0],
        printed: Expected {
            v: 0.0011018332258916042, lf_v: 0.0298585242503454,
            lg_v: [-0.23401071745851687, -0.4420214349170338, 0.37702679364629216],
            rho_inv: 1.435313529287213, omega: 0.9288429146051959, p: 4.937965477972404,
            k: [1.1555368442857104, 2.1826865861441385, -1.861745291296016],
            tau: [1.1555368442857104, 2.1826865861441385, -1.861745291296016],
            dhat_dot: [-0.11700535872925844, -0.2210107174585169, 0.18851339682314608],
        },
        off: Expected {
            v: 0.0011018332258916042, lf_v: 0.0298585242503454,
            lg_v: [-0.23401071745851687, -0.4420214349170338, 0.37702679364629216],
            rho_inv: 0.0, omega: 0.0298585242503454, p: 1.0790051764859618,
            k: [0.2524987754909335, 0.4769434163932321, -0.40681386201825376],
            tau: [0.2524987754909335, 0.4769434163932321, -0.40681386201825376],
            dhat_dot: [-0.11700535872925844, -0.2210107174585169, 0.18851339682314608],
        },
        grouped: Expected {
            v: 0.0011018332258916042, lf_v: 0.0298585242503454,
            lg_v: [-0.23401071745851687, -0.4420214349170338, 0.37702679364629216],
            rho_inv: 0.17227592097936847, omega: 0.13776063806332478, p: 1.411034853666826,
            k: [0.3301972784655473, 0.6237076507357572, -0.5319979466011685],
            tau: [0.3301972784655473, 0.6237076507357572, -0.5319979466011685],
            dhat_dot: [-0.11700535872925844, -0.2210107174585169, 0.18851339682314608],
        },
    },
];

fn gains<T: Real>(rho: Attenuation) -> ClfGains<T> {
    let c = |x: f64| T::from(x).unwrap_or_else(T::nan);
    ClfGains {
        alpha: c(ALPHA),
        beta: c(BETA),
        delta: c(DELTA),
        gamma: GAMMA.map(c),
        lambda: LAMBDA.map(c),
        rho,
    }
}

fn variants(cp: &Checkpoint) -> [(Attenuation, &Expected); 3] {
    [
        (Attenuation::Printed, &cp.printed),
        (Attenuation::Off, &cp.off),
        (Attenuation::Grouped, &cp.grouped),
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
fn f64_matches_every_checkpoint_term_to_1e_9() {
    for cp in &CHECKPOINTS {
        for (att, want) in variants(cp) {
            let g = gains::<f64>(att);
            let got = clf_terms(&g, att, INERTIA_KG_M2, cp.q, cp.omega);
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
    for cp in &CHECKPOINTS {
        for (att, want) in variants(cp) {
            let g = gains::<f64>(att);
            let mut ctl = ClfController::<f64>::new();
            ctl.set_dhat_nm(cp.dhat);
            let (tau, _) = ctl.step(&g, att, INERTIA_KG_M2, cp.q, cp.omega, None);
            for (got, want) in tau.iter().zip(want.tau) {
                assert_relative_eq!(*got, want, max_relative = F64_REL);
            }
            // The next period integrates d̂' = Λ L_gVᵀ over T with L_gV of this period (eq. 20).
            let dt_secs = 1e-3;
            ctl.step(&g, att, INERTIA_KG_M2, cp.q, cp.omega, Some(dt_secs));
            for i in 0..3 {
                let want_dhat = cp.dhat[i] + dt_secs * want.dhat_dot[i];
                assert_relative_eq!(ctl.dhat_nm()[i], want_dhat, max_relative = F64_REL);
            }
        }
    }
}

#[test]
fn f32_tau_matches_checkpoints_to_1e_4() {
    for cp in &CHECKPOINTS {
        for (att, want) in variants(cp) {
            let g = gains::<f32>(att);
            let mut ctl = ClfController::<f32>::new();
            ctl.set_dhat_nm(cp.dhat.map(|x| x as f32));
            let (tau, _) = ctl.step(
                &g,
                att,
                INERTIA_KG_M2.map(|x| x as f32),
                cp.q.map(|x| x as f32),
                cp.omega.map(|x| x as f32),
                None,
            );
            for (got, want) in tau.iter().zip(want.tau) {
                assert_relative_eq!(f64::from(*got), want, max_relative = 1e-4);
            }
        }
    }
}

#[test]
fn sontag_identity_holds_where_lgv_is_nonzero() {
    // ω + L_gV·k = −sqrt(ω² + |L_gV|⁴): the property the p formula is built on (eq. 5).
    for cp in &CHECKPOINTS {
        for (att, _) in variants(cp) {
            let t = clf_terms(&gains::<f64>(att), att, INERTIA_KG_M2, cp.q, cp.omega);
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
        INERTIA_KG_M2,
        [-1.0, 0.0, 0.0, 0.0],
        [0.0; 3],
    );
    assert_eq!(t.p, 0.0);
    assert_eq!(t.k, [0.0; 3]);
    assert_eq!(t.v, 0.0);

    g.lambda = [0.0; 3];
    let mut ctl = ClfController::<f64>::new();
    let cp = &CHECKPOINTS[0];
    for _ in 0..3 {
        ctl.step(
            &g,
            Attenuation::Printed,
            INERTIA_KG_M2,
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
    let cp = &CHECKPOINTS[0];
    let mut ctl = ClfController::<f64>::new();
    // A dt on the very first sample has no L_gV(x_{k−1}) to integrate.
    ctl.step(
        &g,
        Attenuation::Printed,
        INERTIA_KG_M2,
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
    ctl.step(
        &g,
        Attenuation::Printed,
        INERTIA_KG_M2,
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_relative_eq!(
        ctl.dhat_nm()[0],
        1e-3 * cp.printed.dhat_dot[0],
        max_relative = 1e-12
    );
    ctl.reset();
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
    ctl.step(
        &g,
        Attenuation::Printed,
        INERTIA_KG_M2,
        cp.q,
        cp.omega,
        Some(1e-3),
    );
    assert_eq!(ctl.dhat_nm(), [0.0; 3]);
}
