//! Properties of the seeded bootstrap: determinism, coverage, narrowing with n.

use hilrig_stats::*;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn normal_sample(n: usize, mean: f64, sd: f64, seed: u64) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dist = Normal::new(mean, sd).expect("finite mean, positive sd");
    (0..n).map(|_| dist.sample(&mut rng)).collect()
}

#[test]
fn identical_seeds_give_identical_intervals() {
    let x = normal_sample(50, 1.0, 2.0, 1);
    let y = normal_sample(40, 0.0, 1.0, 2);
    let cfg = BootstrapConfig::with_seed(42);
    assert_eq!(bootstrap_ci_mean(&x, &cfg), bootstrap_ci_mean(&x, &cfg));
    assert_eq!(
        bootstrap_ci_median_diff(&x, &y, &cfg),
        bootstrap_ci_median_diff(&x, &y, &cfg)
    );
    // A different seed moves the Monte Carlo endpoints (so the seed is really used).
    let other = BootstrapConfig::with_seed(43);
    assert_ne!(
        bootstrap_ci_mean(&x, &cfg).unwrap().lo,
        bootstrap_ci_mean(&x, &other).unwrap().lo
    );
}

#[test]
fn mean_interval_covers_the_true_mean_about_95_percent_of_the_time() {
    // 200 independent samples of N(5, 2²), n = 30: a 95 % interval should miss ~10 times. A
    // percentile interval is slightly too narrow at n = 30 (≈ 93–94 %); accept 85–99 %.
    let true_mean = 5.0;
    let runs = 200;
    let config = |seed| BootstrapConfig {
        resamples: 2_000,
        confidence: 0.95,
        seed,
    };
    let covered = (0..runs)
        .filter(|&i| {
            let x = normal_sample(30, true_mean, 2.0, 1_000 + i);
            let ci = bootstrap_ci_mean(&x, &config(i)).unwrap();
            ci.lo <= true_mean && true_mean <= ci.hi
        })
        .count();
    assert!(
        (170..=198).contains(&covered),
        "covered {covered} of {runs}"
    );
}

#[test]
fn interval_narrows_with_n() {
    let cfg = BootstrapConfig::with_seed(9);
    let width = |n| {
        let x = normal_sample(n, 0.0, 1.0, n as u64);
        let ci = bootstrap_ci_mean(&x, &cfg).unwrap();
        assert!(ci.lo < ci.estimate && ci.estimate < ci.hi, "{ci:?}");
        ci.hi - ci.lo
    };
    let (w25, w100, w400) = (width(25), width(100), width(400));
    assert!(w25 > w100 && w100 > w400, "{w25} {w100} {w400}");
    // ∝ 1/√n: quadrupling n about halves the width (2σ·1.96/√n = 0.196 at n = 400).
    assert!((w100 / w400 - 2.0).abs() < 0.4, "{w100} / {w400}");
    assert!((w400 - 0.196).abs() < 0.03, "{w400}");

    let median_width = |n| {
        let x = normal_sample(n, 0.0, 1.0, 7 * n as u64);
        let y = normal_sample(n, 1.0, 1.0, 11 * n as u64);
        let ci = bootstrap_ci_median_diff(&x, &y, &cfg).unwrap();
        ci.hi - ci.lo
    };
    assert!(median_width(25) > median_width(400));
}

#[test]
fn median_difference_interval_covers_a_known_shift() {
    let x = normal_sample(200, 10.0, 1.0, 3);
    let y = normal_sample(200, 12.0, 1.0, 4);
    let ci = bootstrap_ci_median_diff(&x, &y, &BootstrapConfig::with_seed(0)).unwrap();
    assert_eq!(ci.statistic, BootstrapStatistic::MedianDifference);
    assert_eq!(ci.method, CiMethod::Percentile);
    assert!(ci.lo < -2.0 && -2.0 < ci.hi, "{ci:?}");
    assert!(ci.hi - ci.lo < 1.0, "{ci:?}");
}
