//! Degenerate input: empty, one value, non-finite values, all-identical values.

use hilrig_stats::*;

const TOO_FEW_0: StatsError = StatsError::TooFewSamples { needed: 1, got: 0 };

#[test]
fn empty_groups_are_too_few_samples() {
    let cfg = BootstrapConfig::with_seed(1);
    assert_eq!(mean(&[]), Err(TOO_FEW_0));
    assert_eq!(median(&[]), Err(TOO_FEW_0));
    assert_eq!(iqm(&[]), Err(TOO_FEW_0));
    assert_eq!(bootstrap_ci_mean(&[], &cfg), Err(TOO_FEW_0));
    assert_eq!(bootstrap_ci_median_diff(&[1.0], &[], &cfg), Err(TOO_FEW_0));
    assert_eq!(mann_whitney(&[], &[1.0]), Err(TOO_FEW_0));
    assert_eq!(cliffs_delta(&[1.0], &[]), Err(TOO_FEW_0));
    assert_eq!(failure_rate(&[]).map(|f| f.trials), Err(TOO_FEW_0));
    assert_eq!(wilson(0, 0, Z_95), Err(TOO_FEW_0));
    assert_eq!(holm(&[]), Ok(vec![]));
}

#[test]
fn single_values_where_spread_is_needed() {
    let too_few = StatsError::TooFewSamples { needed: 2, got: 1 };
    let cfg = BootstrapConfig::with_seed(1);
    assert_eq!(std_dev(&[3.0]), Err(too_few.clone()));
    assert_eq!(summarize(&[3.0], &cfg).map(|s| s.n), Err(too_few.clone()));
    assert_eq!(
        welch(&[3.0], &[1.0, 2.0]).map(|w| w.t),
        Err(too_few.clone())
    );
    assert_eq!(cohens_d(&[1.0, 2.0], &[3.0]), Err(too_few.clone()));
    assert_eq!(
        compare(&[1.0, 2.0], &[3.0], &cfg).map(|c| c.n_b),
        Err(too_few)
    );
    // Statistics defined for one value stay defined.
    assert_eq!(median(&[3.0]), Ok(3.0));
    assert_eq!(iqm(&[3.0]), Ok(3.0));
    assert_eq!(cliffs_delta(&[3.0], &[1.0]), Ok(1.0));
    let ci = bootstrap_ci_mean(&[3.0], &cfg).unwrap();
    assert_eq!((ci.lo, ci.hi), (3.0, 3.0));
    // One value each: U = 1, the only arrangement more extreme than itself, exact p = 2·½ → 1.
    let mw = mann_whitney(&[3.0], &[1.0]).unwrap();
    assert_eq!(
        (mw.u_a, mw.p_two_sided, mw.method),
        (1.0, 1.0, MwuMethod::Exact)
    );
}

#[test]
fn non_finite_values_are_rejected_with_their_index() {
    let cfg = BootstrapConfig::with_seed(1);
    let bad = [1.0, 2.0, f64::NAN, 4.0];
    for err in [
        mean(&bad).err(),
        summarize(&bad, &cfg).err(),
        compare(&[1.0, 2.0], &bad, &cfg).err(),
        welch(&bad, &[1.0, 2.0]).err(),
        mann_whitney(&[1.0, 2.0], &bad).err(),
    ] {
        assert!(
            matches!(err, Some(StatsError::NonFinite { index: 2, .. })),
            "{err:?}"
        );
    }
    assert!(matches!(
        cliffs_delta(&[f64::NEG_INFINITY], &[1.0]),
        Err(StatsError::NonFinite { index: 0, .. })
    ));
}

#[test]
fn invalid_counts_and_probabilities() {
    assert_eq!(
        wilson(11, 10, Z_95),
        Err(StatsError::CountExceedsTrials {
            successes: 11,
            trials: 10
        })
    );
    assert!(matches!(
        wilson(1, 10, 0.0),
        Err(StatsError::InvalidParameter { name: "z", .. })
    ));
    assert!(matches!(
        holm(&[0.1, 1.5]),
        Err(StatsError::InvalidProbability { index: 1, .. })
    ));
    assert!(matches!(
        holm(&[f64::NAN]),
        Err(StatsError::InvalidProbability { index: 0, .. })
    ));
}

#[test]
fn zero_variance_behaviour() {
    let cfg = BootstrapConfig::with_seed(1);
    let same = [0.3; 8];
    let other = [0.7; 5];
    // One group: exact value, zero spread, a zero-width interval.
    let s = summarize(&same, &cfg).unwrap();
    assert_eq!((s.mean, s.median, s.std_dev, s.iqm), (0.3, 0.3, 0.0, 0.3));
    assert_eq!((s.mean_ci.lo, s.mean_ci.hi), (0.3, 0.3));

    // Two constant groups: variance-scaled statistics are undefined, rank statistics are not.
    assert_eq!(welch(&same, &other), Err(StatsError::ZeroVariance));
    assert_eq!(cohens_d(&same, &other), Err(StatsError::ZeroVariance));
    assert_eq!(cliffs_delta(&same, &other), Ok(-1.0));
    let c = compare(&same, &other, &cfg).unwrap();
    assert_eq!(c.welch, None);
    assert_eq!(c.cohens_d, None);
    assert_eq!(c.cliffs_delta, -1.0);
    assert_eq!(c.median_difference.estimate, 0.3 - 0.7);
    assert_eq!(
        (c.median_difference.lo, c.median_difference.hi),
        (0.3 - 0.7, 0.3 - 0.7)
    );
    // Two constant, distinct groups are perfectly separated: the rank test sees it.
    assert!(c.mann_whitney.p_two_sided < 0.001, "{:?}", c.mann_whitney);

    // All values identical across both groups: U at its null mean, p = 1, δ = 0.
    let c = compare(&same, &same[..3], &cfg).unwrap();
    assert_eq!(c.mann_whitney.p_two_sided, 1.0);
    assert_eq!(c.cliffs_delta, 0.0);
    assert_eq!(c.welch, None);
}

#[test]
fn results_round_trip_through_json() {
    let cfg = BootstrapConfig::with_seed(5);
    let c = compare(&[1.0, 2.0, 3.5, 4.0], &[2.0, 5.0, 6.0], &cfg).unwrap();
    let json = serde_json::to_string(&c).unwrap();
    let back: Comparison = serde_json::from_str(&json).unwrap();
    assert_eq!(back, c);
    let s = summarize(&[1.0, 2.0, 3.5], &cfg).unwrap();
    let back: Summary = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
}
