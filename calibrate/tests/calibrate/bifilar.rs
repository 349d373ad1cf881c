//! The bifilar formula against a hand-computed case, its uncertainty against finite
//! differences, and the period file.

use hilrig_calibrate::bifilar::{
    BifilarSetup, Measured, inertia, inertia_formula, inertia_from_periods, parse_periods,
    read_periods,
};
use hilrig_calibrate::{BifilarError, Options, UserValues, calibrate, stand::parse_log};

fn setup() -> BifilarSetup {
    BifilarSetup::new(
        Measured::new(0.308, 0.001),
        Measured::new(0.21, 0.001),
        Measured::new(0.85, 0.005),
    )
}

#[test]
fn formula_matches_a_hand_computed_case() {
    // m g = 0.308 · 9.81 = 3.02148; · d² = 3.02148 · 0.0441 = 0.133247268;
    // · T² = 0.133247268 · 1.2544 = 0.1671453730; 16 π² L = 157.9136704 · 0.85 = 134.2266198;
    // J = 0.1671453730 / 134.2266198 = 1.245248e-3 kg·m².
    let j = inertia_formula(0.308, 9.81, 0.21, 0.85, 1.12);
    assert!((j - 1.245_248e-3).abs() < 1e-9, "{j}");
    let r = inertia(&setup(), Measured::new(1.12, 0.005)).unwrap();
    assert_eq!(r.inertia_kg_m2, j);
    // (σ/J)² = (0.001/0.308)² + (2·0.001/0.21)² + (0.005/0.85)² + (2·0.005/1.12)²
    //        = 1.0541e-5 + 9.0703e-5 + 3.4602e-5 + 7.9719e-5 = 2.15565e-4 → 1.46822 %.
    assert!(
        (r.std_kg_m2 / j - 0.014_682_2).abs() < 1e-6,
        "{}",
        r.std_kg_m2 / j
    );
    let shares: f64 = r.variance_shares.iter().sum();
    assert!((shares - 1.0).abs() < 1e-12);
    // The wire separation is the largest share here.
    assert!(r.variance_shares[2] > r.variance_shares[4]);
}

#[test]
fn uncertainty_matches_finite_differences() {
    let s = BifilarSetup {
        gravity_m_s2: Measured::new(9.806, 0.002),
        ..setup()
    };
    let period = Measured::new(0.93, 0.004);
    let r = inertia(&s, period).unwrap();
    let x0 = [
        s.mass_kg.value,
        s.gravity_m_s2.value,
        s.wire_separation_m.value,
        s.wire_length_m.value,
        period.value,
    ];
    let sig = [
        s.mass_kg.std,
        s.gravity_m_s2.std,
        s.wire_separation_m.std,
        s.wire_length_m.std,
        period.std,
    ];
    let f = |x: [f64; 5]| inertia_formula(x[0], x[1], x[2], x[3], x[4]);
    let mut var = 0.0;
    for i in 0..5 {
        let h = 1e-6 * x0[i];
        let (mut up, mut down) = (x0, x0);
        up[i] += h;
        down[i] -= h;
        let fd = (f(up) - f(down)) / (2.0 * h);
        assert!(
            (fd - r.partials[i]).abs() <= 1e-6 * r.partials[i].abs(),
            "input {i}: finite difference {fd}, analytic {}",
            r.partials[i]
        );
        var += (fd * sig[i]).powi(2);
    }
    assert!((var.sqrt() / r.std_kg_m2 - 1.0).abs() < 1e-6);
    // And first order is what it says: a 1σ move of the period moves J by ≈ ∂J/∂T σ_T.
    let mut moved = x0;
    moved[4] += sig[4];
    let actual = f(moved) - f(x0);
    assert!((actual / (r.partials[4] * sig[4]) - 1.0).abs() < 0.01);
}

#[test]
fn bad_inputs_are_refused() {
    let e = inertia(
        &BifilarSetup {
            wire_length_m: Measured::new(0.0, 0.001),
            ..setup()
        },
        Measured::new(1.0, 0.01),
    )
    .unwrap_err();
    assert_eq!(e.to_string(), "wire length = 0 must be positive and finite");
    let e = inertia(&setup(), Measured::new(1.0, -0.01)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the uncertainty of period = -0.01 must be finite and ≥ 0"
    );
}

const PERIODS: &str = "\u{feff}axis,period_s,\n\
# timed over 20 swings each\n\
x,1.120,\n\
x,1.126\n\
x,1.114\n\
pitch,1.090\n\
y,1.098\n\
y,1.094\n\
yaw,1.402\n\
z,1.398\n";

#[test]
fn periods_file_gives_mean_and_spread() {
    let table = parse_periods(PERIODS, "periods.csv").unwrap();
    let x = table.axes[0].as_ref().unwrap();
    assert_eq!(x.periods_s, [1.120, 1.126, 1.114]);
    assert_eq!(x.lines, [3, 4, 5]);
    assert!((x.mean_s() - 1.12).abs() < 1e-12);
    assert!((x.std_s() - 0.006).abs() < 1e-12);
    // Standard error of the mean: 0.006/√3.
    let p = x.period(0.0);
    assert!((p.std - 0.006 / 3f64.sqrt()).abs() < 1e-12);
    // With a timing uncertainty too: sqrt((s² + σt²)/n).
    let p = x.period(0.008);
    assert!((p.std - (0.01f64 / 3f64.sqrt())).abs() < 1e-12);

    let setups = [setup(); 3];
    let est = inertia_from_periods(&table, &setups, 0.0).unwrap();
    let ax = est.axes[0].as_ref().unwrap();
    assert_eq!(ax.period_s.value, x.mean_s());
    let direct = inertia(&setup(), ax.period_s).unwrap();
    assert_eq!(ax.inertia, direct);
    let diag = est.diag_kg_m2().unwrap();
    assert!(diag[2] > diag[0] && diag[0] > diag[1]);
    assert!(est.diag_std_kg_m2().unwrap().iter().all(|s| *s > 0.0));
}

#[test]
fn periods_file_errors_name_the_line() {
    let e = parse_periods("x,1.1\nq,1.2\n", "p.csv").unwrap_err();
    assert_eq!(
        e.to_string(),
        "p.csv: line 2: unknown axis `q`; expected x, y or z (or roll, pitch, yaw)"
    );
    let e = parse_periods("x,1.1\ny,-1\n", "p.csv").unwrap_err();
    assert_eq!(
        e.to_string(),
        "p.csv: line 2: period `-1` is not a positive number of seconds"
    );
    let e = parse_periods("x,1.1,3\n", "p.csv").unwrap_err();
    assert!(matches!(e, BifilarError::BadRow { line: 1, .. }), "{e}");
    let e = parse_periods("axis,period_s\n# nothing\n", "p.csv").unwrap_err();
    assert_eq!(
        e,
        BifilarError::NoRows {
            file: "p.csv".into()
        }
    );
    let table = parse_periods("x,1.1\nx,1.2\nz,1.4\n", "p.csv").unwrap();
    let e = inertia_from_periods(&table, &[setup(); 3], 0.0).unwrap_err();
    assert_eq!(
        e.to_string(),
        "p.csv: axis z has a single period and no timing uncertainty; repeat the measurement \
         or give `period_timing_std_s`"
    );
    assert!(inertia_from_periods(&table, &[setup(); 3], 0.002).is_ok());
}

#[test]
fn inertia_reaches_the_profile_only_when_all_axes_were_measured() {
    let log = parse_log(
        &crate::common::make_log(&crate::common::Spec::steps(1)),
        "s.csv",
    )
    .unwrap();
    let mut options = Options::default();
    options.duty.pwm_period_us = Some(2500.0);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("periods.csv");
    std::fs::write(&path, PERIODS).unwrap();
    let table = read_periods(&path).unwrap();
    assert_eq!(
        table.sha256,
        hilrig_calibrate::stand::sha256_hex(PERIODS.as_bytes())
    );
    let est = inertia_from_periods(&table, &[setup(); 3], 0.0).unwrap();
    let cal = calibrate(
        std::slice::from_ref(&log),
        Some(est.clone()),
        &UserValues::default(),
        &options,
    )
    .unwrap();
    assert_eq!(cal.profile.inertia_diag_kg_m2, est.diag_kg_m2());
    let q = cal.profile.quality.inertia_diag_kg_m2.unwrap();
    assert_eq!(Some(q.std_kg_m2), est.diag_std_kg_m2());
    assert!(
        cal.profile
            .provenance
            .inputs
            .iter()
            .any(|i| i.kind == "bifilar-periods" && i.sha256 == table.sha256)
    );

    let partial = parse_periods("x,1.1\nx,1.12\n", "xonly.csv").unwrap();
    let est = inertia_from_periods(&partial, &[setup(); 3], 0.0).unwrap();
    let cal = calibrate(&[log], Some(est), &UserValues::default(), &options).unwrap();
    assert!(cal.profile.inertia_diag_kg_m2.is_none());
    assert!(
        cal.notes
            .iter()
            .any(|n| n.contains("xonly.csv: not all three axes"))
    );
}
