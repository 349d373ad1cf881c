//! Every statistic against reference values from established packages.
//!
//! Literals: scipy 1.17.1 / numpy 2.4.6 / statsmodels 0.15.0 via stats/reference/make_reference.py
//! (the data sets below are copied from that script).

use approx::assert_relative_eq;
use hilrig_stats::*;

// Peak attitude error in degrees; unequal sizes, ties within and across the groups.
const PEAK_CLF: [f64; 12] = [3.1, 2.7, 4.0, 3.3, 2.9, 3.1, 5.2, 3.8, 2.5, 3.1, 4.4, 3.0];
const PEAK_PID: [f64; 9] = [58.2, 61.0, 55.3, 49.9, 63.4, 57.7, 60.1, 52.8, 3.0];
// Overlapping integer-valued groups with many ties.
const TIES_A: [f64; 10] = [1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 4.0, 5.0, 6.0, 7.0];
const TIES_B: [f64; 13] = [
    2.0, 3.0, 4.0, 4.0, 5.0, 6.0, 6.0, 7.0, 8.0, 9.0, 10.0, 10.0, 11.0,
];
// Small, no ties.
const SMALL_A: [f64; 5] = [1.2, 3.4, 0.5, 2.2, 4.1];
const SMALL_B: [f64; 7] = [2.9, 5.5, 6.1, 3.8, 7.0, 4.6, 5.1];
// numpy default_rng(20240611): normal(0.6, 1, 6) and normal(0, 1, 30), rounded to 4 decimals.
const LOPSIDED_A: [f64; 6] = [0.3888, 0.0823, 0.7496, -1.1899, 0.8845, 0.2783];
const LOPSIDED_B: [f64; 30] = [
    -0.7261, 0.0985, -1.9515, -0.1584, -0.7313, 0.4097, 0.4424, -0.9279, -0.9332, -1.47, -0.7877,
    0.3194, 0.8573, 0.2288, 0.0348, -0.8674, 0.1958, -0.8157, 0.2396, -0.2026, 0.856, 0.2025,
    1.3688, -0.4082, 0.7559, 0.2252, 1.6966, -1.9621, 0.8743, -1.0237,
];
// Same generator, then normal(10, 2, 40) and normal(11, 3, 55) rounded to 2 decimals (ties).
const LARGE_A: [f64; 40] = [
    8.26, 9.96, 6.98, 7.61, 8.99, 9.36, 6.19, 8.25, 9.71, 9.74, 8.68, 9.99, 8.97, 12.35, 8.38,
    10.12, 9.02, 11.71, 8.06, 11.75, 7.61, 7.27, 8.9, 10.18, 6.96, 8.99, 9.99, 9.93, 11.75, 11.57,
    10.67, 11.83, 11.88, 7.78, 14.37, 9.9, 8.79, 11.2, 9.02, 11.25,
];
const LARGE_B: [f64; 55] = [
    7.4, 13.18, 7.21, 12.13, 10.36, 9.5, 11.46, 9.27, 8.68, 12.18, 16.79, 8.01, 14.47, 14.24, 7.64,
    11.57, 12.57, 8.27, 14.24, 13.63, 16.1, 12.17, 13.84, 16.44, 11.61, 9.5, 6.65, 11.86, 7.2,
    14.29, 11.44, 13.43, 11.49, 14.71, 9.63, 11.15, 15.2, 7.23, 11.58, 13.93, 7.81, 8.9, 7.25,
    14.54, 10.43, 10.05, 6.76, 7.81, 13.78, 10.43, 9.8, 13.38, 8.28, 15.84, 9.9,
];
// One constant group, the other not.
const FLAT_A: [f64; 4] = [2.0, 2.0, 2.0, 2.0];
const FLAT_B: [f64; 5] = [1.0, 2.0, 3.0, 4.0, 5.0];

/// Floating-point agreement with scipy: both sides compute the same closed forms.
const TIGHT: f64 = 1e-10;

#[test]
fn descriptive_matches_numpy_and_scipy_trim_mean() {
    // (data, numpy mean, numpy median, numpy std(ddof=1), scipy trim_mean(x, 0.25))
    let cases: [(&[f64], f64, f64, f64, f64); 7] = [
        (
            &PEAK_CLF,
            3.4250000000000003,
            3.1,
            0.7829141367062838,
            3.233333333333333,
        ),
        (
            &PEAK_PID,
            51.266666666666666,
            57.7,
            18.572829617481553,
            56.82000000000001,
        ),
        (&TIES_A, 3.6, 3.0, 1.8973665961010278, 3.3333333333333335),
        (
            &TIES_B,
            6.538461538461538,
            6.0,
            2.904461643041174,
            6.428571428571429,
        ),
        (&SMALL_A, 2.28, 2.2, 1.4923136399564267, 2.266666666666667),
        (
            &LARGE_A,
            9.597999999999999,
            9.535,
            1.7484706870833562,
            9.464500000000001,
        ),
        (
            &LARGE_B,
            11.221999999999996,
            11.46,
            2.8556210973887715,
            11.20896551724138,
        ),
    ];
    for (data, mean_ref, median_ref, sd_ref, iqm_ref) in cases {
        assert_relative_eq!(mean(data).unwrap(), mean_ref, max_relative = TIGHT);
        assert_relative_eq!(median(data).unwrap(), median_ref, max_relative = TIGHT);
        assert_relative_eq!(std_dev(data).unwrap(), sd_ref, max_relative = TIGHT);
        assert_relative_eq!(iqm(data).unwrap(), iqm_ref, max_relative = TIGHT);
        let s = summarize(data, &BootstrapConfig::with_seed(1)).unwrap();
        assert_eq!(s.n, data.len());
        assert_relative_eq!(s.mean, mean_ref, max_relative = TIGHT);
        assert_relative_eq!(s.median, median_ref, max_relative = TIGHT);
        assert_relative_eq!(s.std_dev, sd_ref, max_relative = TIGHT);
        assert_relative_eq!(s.iqm, iqm_ref, max_relative = TIGHT);
    }
}

struct PairRef {
    a: &'static [f64],
    b: &'static [f64],
    welch_t: f64,
    welch_df: f64,
    welch_p: f64,
    u_a: f64,
    p_asymptotic: f64,
    /// `None` when the data have ties (scipy's exact method ignores ties).
    p_exact: Option<f64>,
    cohen_d: f64,
    cliff: f64,
}

// scipy ttest_ind(equal_var=False); mannwhitneyu(alternative='two-sided', method='asymptotic',
// use_continuity=True) and method='exact'; Cohen's d from numpy var(ddof=1); Cliff's δ as
// 2·U1/(n1 n2) − 1 from scipy's U1. (The FLAT pair's t is −√2; kept as scipy printed it.)
#[allow(clippy::approx_constant)]
const PAIRS: [PairRef; 6] = [
    PairRef {
        a: &PEAK_CLF,
        b: &PEAK_PID,
        welch_t: -7.722542032630694,
        welch_df: 8.021327096001773,
        welch_p: 5.544302533009562e-05,
        u_a: 8.5,
        p_asymptotic: 0.001359024813611508,
        p_exact: None,
        cohen_d: -3.964880723069645,
        cliff: -0.8425925925925926,
    },
    PairRef {
        a: &TIES_A,
        b: &TIES_B,
        welch_t: -2.9254500066883353,
        welch_df: 20.56761240841644,
        welch_p: 0.00820168285989809,
        u_a: 26.5,
        p_asymptotic: 0.0177232073005427,
        p_exact: None,
        cohen_d: -1.1648672189981681,
        cliff: -0.5923076923076923,
    },
    PairRef {
        a: &SMALL_A,
        b: &SMALL_B,
        welch_t: -3.2083741646872483,
        welch_df: 8.325566481013126,
        welch_p: 0.011819323512102724,
        u_a: 3.0,
        p_asymptotic: 0.022990394092464894,
        p_exact: Some(0.01767676767676768),
        cohen_d: -1.9049412735411488,
        cliff: -0.8285714285714285,
    },
    PairRef {
        a: &LOPSIDED_A,
        b: &LOPSIDED_B,
        welch_t: 0.9782940485729482,
        welch_df: 8.26591544996288,
        welch_p: 0.3556894883047762,
        u_a: 113.0,
        p_asymptotic: 0.33954138362994113,
        p_exact: Some(0.3486994504546687),
        cohen_d: 0.3832415369171094,
        cliff: 0.25555555555555554,
    },
    PairRef {
        a: &LARGE_A,
        b: &LARGE_B,
        welch_t: -3.426025492941168,
        welch_df: 90.66393333134536,
        welch_p: 0.000922211033450662,
        u_a: 748.0,
        p_asymptotic: 0.008057484157858709,
        p_exact: None,
        cohen_d: -0.6620610951602858,
        cliff: -0.31999999999999995,
    },
    PairRef {
        a: &FLAT_A,
        b: &FLAT_B,
        welch_t: -1.414213562373095,
        welch_df: 4.0,
        welch_p: 0.2301996410804989,
        u_a: 6.0,
        p_asymptotic: 0.3476544801333189,
        p_exact: None,
        cohen_d: -0.8366600265340756,
        cliff: -0.4,
    },
];

#[test]
fn welch_matches_scipy() {
    for (i, r) in PAIRS.iter().enumerate() {
        let w = welch(r.a, r.b).unwrap();
        assert_relative_eq!(w.t, r.welch_t, max_relative = TIGHT);
        assert_relative_eq!(w.df, r.welch_df, max_relative = TIGHT);
        // statrs' regularised incomplete beta against scipy's stdtr: agree to ~1e-9 relative.
        assert_relative_eq!(w.p_two_sided, r.welch_p, max_relative = 1e-8);
        assert!(w.p_two_sided > 0.0, "pair {i}");
    }
}

#[test]
fn mann_whitney_matches_scipy() {
    for (i, r) in PAIRS.iter().enumerate() {
        let asym = mann_whitney_with(r.a, r.b, MwuMethod::Asymptotic).unwrap();
        assert_eq!(asym.u_a, r.u_a, "pair {i}");
        assert_eq!(asym.u_a + asym.u_b, (r.a.len() * r.b.len()) as f64);
        assert_eq!(asym.method, MwuMethod::Asymptotic);
        assert_relative_eq!(asym.p_two_sided, r.p_asymptotic, max_relative = 1e-9);
        let auto = mann_whitney(r.a, r.b).unwrap();
        match r.p_exact {
            Some(p_exact) => {
                assert!(!asym.has_ties, "pair {i}");
                let exact = mann_whitney_with(r.a, r.b, MwuMethod::Exact).unwrap();
                assert_eq!(exact.method, MwuMethod::Exact);
                assert_relative_eq!(exact.p_two_sided, p_exact, max_relative = TIGHT);
                // scipy's auto rule picks the exact test here too (min n ≤ 8, no ties).
                assert_eq!(auto.method, MwuMethod::Exact);
                assert_relative_eq!(auto.p_two_sided, p_exact, max_relative = TIGHT);
            }
            None => {
                assert!(asym.has_ties, "pair {i}");
                assert_eq!(
                    mann_whitney_with(r.a, r.b, MwuMethod::Exact),
                    Err(StatsError::ExactWithTies)
                );
                assert_eq!(auto.method, MwuMethod::Asymptotic);
                assert_eq!(auto.p_two_sided, asym.p_two_sided);
            }
        }
    }
}

#[test]
fn kruskal_wallis_matches_scipy() {
    // scipy 1.17.1 via stats/reference/make_reference.py
    let cases: [(&[&[f64]], f64, f64); 4] = [
        (
            &[&TIES_A, &TIES_B, &SMALL_A],
            9.412456281662676,
            0.009038806471066573,
        ),
        (
            &[&PEAK_CLF, &PEAK_PID],
            10.489866087585973,
            0.0012003107087666188,
        ),
        (
            &[&SMALL_A, &SMALL_B, &FLAT_A],
            9.46055437100213,
            0.00882402480897445,
        ),
        (
            &[&LARGE_A, &LARGE_B, &LOPSIDED_A, &LOPSIDED_B],
            81.51649953155902,
            1.4511516620188645e-17,
        ),
    ];
    for (i, (groups, h, p)) in cases.iter().enumerate() {
        let k = kruskal_wallis(groups).unwrap();
        assert_eq!(k.df, groups.len() - 1, "case {i}");
        assert_relative_eq!(k.h, *h, max_relative = TIGHT);
        assert_relative_eq!(k.p_value, *p, max_relative = 1e-9);
    }
    // Nothing to rank apart: no difference, not a NaN.
    let flat = kruskal_wallis(&[&FLAT_A, &FLAT_A]).unwrap();
    assert_eq!((flat.h, flat.p_value), (0.0, 1.0));
    assert!(kruskal_wallis(&[&FLAT_B]).is_err());
    assert!(kruskal_wallis(&[&FLAT_B, &[]]).is_err());
    assert!(kruskal_wallis(&[&FLAT_B, &[f64::NAN]]).is_err());
}

#[test]
fn effect_sizes_match_reference() {
    for r in &PAIRS {
        assert_relative_eq!(cohens_d(r.a, r.b).unwrap(), r.cohen_d, max_relative = TIGHT);
        assert_relative_eq!(
            cliffs_delta(r.a, r.b).unwrap(),
            r.cliff,
            max_relative = TIGHT
        );
        // Antisymmetry: swapping the groups flips the sign.
        assert_relative_eq!(
            cliffs_delta(r.b, r.a).unwrap(),
            -r.cliff,
            max_relative = TIGHT
        );
    }
}

#[test]
fn wilson_matches_statsmodels() {
    // statsmodels proportion_confint(k, n, alpha=0.05, method='wilson'): (k, n, lo, hi)
    let cases = [
        (0, 10, 0.0, 0.27753279986288926),
        (3, 10, 0.10779126740630104, 0.6032218525388546),
        (10, 10, 0.7224672001371106, 1.0),
        (1, 200, 0.0008831687156009797, 0.027773704397892937),
        (17, 50, 0.22436949222500085, 0.47846173949767395),
    ];
    for (k, n, lo_ref, hi_ref) in cases {
        let (lo, hi) = wilson(k, n, Z_95).unwrap();
        assert_relative_eq!(lo, lo_ref, epsilon = 1e-15, max_relative = TIGHT);
        assert_relative_eq!(hi, hi_ref, epsilon = 1e-15, max_relative = TIGHT);
    }
    // scipy norm.isf(0.025)
    assert_relative_eq!(Z_95, 1.9599639845400545, max_relative = 1e-15);
}

#[test]
fn failure_rate_counts_flags() {
    let mut crashed = [false; 10];
    crashed[2] = true;
    crashed[7] = true;
    crashed[9] = true;
    let f = failure_rate(&crashed).unwrap();
    assert_eq!((f.failures, f.trials), (3, 10));
    assert_relative_eq!(f.rate, 0.3);
    // statsmodels proportion_confint(3, 10, method='wilson')
    assert_relative_eq!(f.wilson_lo, 0.10779126740630104, max_relative = TIGHT);
    assert_relative_eq!(f.wilson_hi, 0.6032218525388546, max_relative = TIGHT);
}

#[test]
fn holm_matches_statsmodels() {
    // statsmodels multipletests(p, method='holm')[1]
    let cases: [(&[f64], &[f64]); 3] = [
        (
            &[0.01, 0.04, 0.03, 0.005, 0.2, 0.04],
            &[0.05, 0.12, 0.12, 0.03, 0.2, 0.12],
        ),
        (&[0.5, 0.9, 0.001], &[1.0, 1.0, 0.003]),
        (&[0.02], &[0.02]),
    ];
    for (p, adjusted_ref) in cases {
        let adjusted = holm(p).unwrap();
        assert_eq!(adjusted.len(), adjusted_ref.len());
        for (got, want) in adjusted.iter().zip(adjusted_ref) {
            assert_relative_eq!(*got, *want, max_relative = 1e-12);
        }
    }
}

#[test]
fn bootstrap_agrees_with_scipy_percentile_bootstrap() {
    // scipy.stats.bootstrap(method='percentile', n_resamples=10000, rng=default_rng(1)). Both are
    // Monte Carlo estimates with different RNGs; with 10,000 resamples the endpoints' sampling
    // error is a few percent of the interval width, so compare to 10 % of the width.
    let mean_ci = bootstrap_ci_mean(&LARGE_A, &BootstrapConfig::with_seed(7)).unwrap();
    let (lo_ref, hi_ref) = (9.0785, 10.14725625);
    let tol = 0.1 * (hi_ref - lo_ref);
    assert!((mean_ci.lo - lo_ref).abs() < tol, "{mean_ci:?}");
    assert!((mean_ci.hi - hi_ref).abs() < tol, "{mean_ci:?}");
    assert_eq!(mean_ci.estimate, mean(&LARGE_A).unwrap());

    let diff =
        bootstrap_ci_median_diff(&LARGE_A, &LARGE_B, &BootstrapConfig::with_seed(7)).unwrap();
    let (lo_ref, hi_ref) = (-2.99, -0.1748750000000008);
    let tol = 0.1 * (hi_ref - lo_ref);
    assert!((diff.lo - lo_ref).abs() < tol, "{diff:?}");
    assert!((diff.hi - hi_ref).abs() < tol, "{diff:?}");
    // numpy median(LARGE_A) − median(LARGE_B)
    assert_relative_eq!(diff.estimate, 9.535 - 11.46, max_relative = TIGHT);
}
