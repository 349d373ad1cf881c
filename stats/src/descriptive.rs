//! Location and spread of one group: mean, median, standard deviation, interquartile mean.

use crate::{Result, StatsError};

/// Rejects NaN / infinite input and groups smaller than `needed`.
pub(crate) fn check(values: &[f64], needed: usize) -> Result<()> {
    if values.len() < needed {
        return Err(StatsError::TooFewSamples {
            needed,
            got: values.len(),
        });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StatsError::NonFinite {
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// True when every value equals the first (also for one value). Zero variance is decided by this
/// exact test, not by a rounded two-pass variance that may come out as 1e-33.
pub(crate) fn all_identical(values: &[f64]) -> bool {
    values
        .first()
        .is_none_or(|first| values.iter().all(|v| v == first))
}

/// Mean and sample variance (n − 1), assuming `check(values, 1)` passed. A constant group has
/// exactly its value as mean and exactly zero variance.
pub(crate) fn mean_var(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if all_identical(values) {
        return (values.first().copied().unwrap_or(0.0), 0.0);
    }
    let mean = values.iter().sum::<f64>() / n;
    // Two-pass: the textbook one-pass formula cancels catastrophically for peak errors ~1e2 with
    // spreads ~1e-2.
    let ss: f64 = values.iter().map(|v| (v - mean) * (v - mean)).sum();
    (
        mean,
        if values.len() > 1 {
            ss / (n - 1.0)
        } else {
            0.0
        },
    )
}

/// Arithmetic mean. Needs n ≥ 1.
pub fn mean(values: &[f64]) -> Result<f64> {
    check(values, 1)?;
    Ok(mean_var(values).0)
}

/// Sample standard deviation with Bessel's correction, √(Σ(x − x̄)² / (n − 1)) (numpy
/// `std(ddof=1)`). Needs n ≥ 2; exactly 0 for a constant group.
pub fn std_dev(values: &[f64]) -> Result<f64> {
    check(values, 2)?;
    Ok(mean_var(values).1.sqrt())
}

/// Median: the middle order statistic, or the mean of the two middle ones for even n (numpy
/// `median`). Needs n ≥ 1. O(n) via `select_nth_unstable` on a copy.
pub fn median(values: &[f64]) -> Result<f64> {
    check(values, 1)?;
    let mut scratch = values.to_vec();
    Ok(median_in_place(&mut scratch))
}

/// Median of a non-empty slice of finite values, reordering it.
pub(crate) fn median_in_place(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    let (below, upper, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    let upper = *upper;
    if n % 2 == 1 {
        return upper;
    }
    // For even n the lower middle is the largest element left of the partition point.
    let lower = below.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    0.5 * (lower + upper)
}

/// Median of an already sorted, non-empty slice.
pub(crate) fn median_sorted(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    match (sorted.get(n.saturating_sub(1) / 2), sorted.get(n / 2)) {
        (Some(lo), Some(hi)) => 0.5 * (lo + hi),
        _ => f64::NAN,
    }
}

/// Interquartile mean: the mean of what is left after removing ⌊n/4⌋ observations from each end
/// of the sorted sample (scipy `trim_mean(x, 0.25)`; no fractional weighting of the boundary
/// observations). Needs n ≥ 1; for n < 4 nothing is trimmed.
pub fn iqm(values: &[f64]) -> Result<f64> {
    check(values, 1)?;
    let mut sorted = values.to_vec();
    sorted.sort_unstable_by(f64::total_cmp);
    Ok(iqm_sorted(&sorted))
}

pub(crate) fn iqm_sorted(sorted: &[f64]) -> f64 {
    let cut = sorted.len() / 4;
    let kept = sorted.get(cut..sorted.len() - cut).unwrap_or(&[]);
    if all_identical(kept) {
        return kept.first().copied().unwrap_or(f64::NAN);
    }
    kept.iter().sum::<f64>() / kept.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn median_of_odd_and_even() {
        assert_eq!(median(&[3.0, 1.0, 2.0]).unwrap(), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]).unwrap(), 2.5);
        assert_eq!(median(&[7.0]).unwrap(), 7.0);
    }

    #[test]
    fn constant_group_has_exact_mean_and_zero_sd() {
        // 0.1 summed ten times is not 1.0 in binary, so a naive mean would be off by an ulp.
        let v = [0.1; 10];
        assert_eq!(mean(&v).unwrap(), 0.1);
        assert_eq!(std_dev(&v).unwrap(), 0.0);
        assert_eq!(iqm(&v).unwrap(), 0.1);
    }

    #[test]
    fn empty_and_single_are_typed_errors() {
        assert_eq!(
            mean(&[]),
            Err(StatsError::TooFewSamples { needed: 1, got: 0 })
        );
        assert_eq!(
            std_dev(&[1.0]),
            Err(StatsError::TooFewSamples { needed: 2, got: 1 })
        );
        assert!(matches!(
            median(&[1.0, f64::NAN]),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            median(&[1.0, f64::INFINITY]),
            Err(StatsError::NonFinite { index: 1, .. })
        ));
    }

    #[test]
    fn iqm_trims_floor_quarter() {
        // n = 9: ⌊9/4⌋ = 2 cut from each end, mean of 3..=7.
        let v: Vec<f64> = (1..=9).map(f64::from).collect();
        assert_relative_eq!(iqm(&v).unwrap(), 5.0);
        // n = 3: nothing trimmed.
        assert_relative_eq!(iqm(&[1.0, 2.0, 9.0]).unwrap(), 4.0);
    }
}
