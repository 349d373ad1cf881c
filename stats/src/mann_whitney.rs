//! Mann–Whitney U (Wilcoxon rank-sum) test, two-sided.
//!
//! Follows scipy `mannwhitneyu(alternative="two-sided")`: U_a = R_a − n_a(n_a + 1)/2 from
//! average ranks, and the p-value is 2·P(U ≥ max(U_a, U_b)) under the null, clipped to 1.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

use crate::descriptive::check;
use crate::{Result, StatsError};

/// Largest n_a·n_b for which the exact null distribution is enumerated.
pub const EXACT_MAX_CELLS: usize = 1 << 20;

/// Which null distribution to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MwuMethod {
    /// Exact when there are no ties and min(n_a, n_b) ≤ 8 (scipy's `method="auto"` rule),
    /// otherwise asymptotic.
    Auto,
    /// The exact permutation distribution of U; an error with ties or too large groups.
    Exact,
    /// Normal approximation with tie and continuity correction.
    Asymptotic,
}

/// Result of a two-sided Mann–Whitney U test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MannWhitney {
    /// U of the first group: the number of pairs (a_i, b_j) with a_i > b_j, ties counting ½.
    pub u_a: f64,
    /// U of the second group, n_a·n_b − U_a.
    pub u_b: f64,
    /// Two-sided p-value.
    pub p_two_sided: f64,
    /// The distribution actually used: [`MwuMethod::Exact`] or [`MwuMethod::Asymptotic`].
    pub method: MwuMethod,
    /// Whether any value occurs more than once in the pooled sample.
    pub has_ties: bool,
}

/// Two-sided Mann–Whitney U test with [`MwuMethod::Auto`]. Needs n ≥ 1 per group.
pub fn mann_whitney(a: &[f64], b: &[f64]) -> Result<MannWhitney> {
    mann_whitney_with(a, b, MwuMethod::Auto)
}

/// Two-sided Mann–Whitney U test with an explicit choice of null distribution.
///
/// Asymptotic: z = (max(U_a, U_b) − n_a n_b/2 − ½) / σ with
/// σ² = n_a n_b/12 · ((n + 1) − Σ(t³ − t)/(n(n − 1))), t the sizes of tie groups, p = 2·(1 − Φ(z)).
/// When every pooled value is identical σ = 0 and U sits exactly at its null mean; p is then 1,
/// the exact permutation p-value of a degenerate distribution (scipy gives the same).
pub fn mann_whitney_with(a: &[f64], b: &[f64], method: MwuMethod) -> Result<MannWhitney> {
    check(a, 1)?;
    check(b, 1)?;
    let (n_a, n_b) = (a.len(), b.len());
    let ranks = rank_sum(a, b);
    let cells = n_a as f64 * n_b as f64;
    let u_a = ranks.rank_sum_a - n_a as f64 * (n_a as f64 + 1.0) / 2.0;
    let u_b = cells - u_a;
    let u = u_a.max(u_b);
    let has_ties = ranks.tie_term > 0.0;

    let exact = match method {
        MwuMethod::Asymptotic => None,
        MwuMethod::Auto if has_ties || n_a.min(n_b) > 8 => None,
        MwuMethod::Auto => exact_sf(u, n_a, n_b),
        MwuMethod::Exact if has_ties => return Err(StatsError::ExactWithTies),
        MwuMethod::Exact => {
            Some(exact_sf(u, n_a, n_b).ok_or(StatsError::ExactTooLarge { n1: n_a, n2: n_b })?)
        }
    };
    let (p_one_sided, used) = match exact {
        Some(sf) => (sf, MwuMethod::Exact),
        None => (
            asymptotic_sf(u, n_a, n_b, ranks.tie_term),
            MwuMethod::Asymptotic,
        ),
    };
    Ok(MannWhitney {
        u_a,
        u_b,
        p_two_sided: (2.0 * p_one_sided).clamp(0.0, 1.0),
        method: used,
        has_ties,
    })
}

struct RankSum {
    rank_sum_a: f64,
    /// Σ(t³ − t) over tie groups of the pooled sample.
    tie_term: f64,
}

/// Average (mid-)ranks of the pooled sample, 1-based.
fn rank_sum(a: &[f64], b: &[f64]) -> RankSum {
    let mut pooled: Vec<(f64, bool)> = a
        .iter()
        .map(|&v| (v, true))
        .chain(b.iter().map(|&v| (v, false)))
        .collect();
    pooled.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
    let mut rank_sum_a = 0.0;
    let mut tie_term = 0.0;
    let mut start = 0;
    while let Some(&(value, _)) = pooled.get(start) {
        let len = pooled[start..].iter().take_while(|p| p.0 == value).count();
        // Ranks start+1 ..= start+len share their mean.
        let mid_rank = start as f64 + (len as f64 + 1.0) / 2.0;
        let in_a = pooled[start..start + len].iter().filter(|p| p.1).count();
        rank_sum_a += mid_rank * in_a as f64;
        let t = len as f64;
        tie_term += t * t * t - t;
        start += len;
    }
    RankSum {
        rank_sum_a,
        tie_term,
    }
}

fn asymptotic_sf(u: f64, n_a: usize, n_b: usize, tie_term: f64) -> f64 {
    let (n_a, n_b) = (n_a as f64, n_b as f64);
    let n = n_a + n_b;
    let mu = n_a * n_b / 2.0;
    let var = n_a * n_b / 12.0 * ((n + 1.0) - tie_term / (n * (n - 1.0)));
    // U ≥ μ always (u is the larger of the two), so with the continuity correction the numerator
    // is ≥ −½; σ = 0 only when all values tie, where U = μ exactly.
    if var <= 0.0 {
        return 1.0;
    }
    let z = (u - mu - 0.5) / var.sqrt();
    match Normal::new(0.0, 1.0) {
        Ok(normal) => normal.sf(z),
        Err(_) => f64::NAN,
    }
}

/// P(U ≥ u) under the null for untied data, or `None` if the distribution is too large.
///
/// The number of arrangements with U = k is the coefficient of q^k in the Gaussian binomial
/// [m + n choose m]_q = Π_{i=1..m} (1 − q^{n+i}) / (1 − q^i), m = min(n_a, n_b). Built one factor
/// at a time in exact i128 arithmetic: after factor i the polynomial is [n + i choose i]_q.
fn exact_sf(u: f64, n_a: usize, n_b: usize) -> Option<f64> {
    let (m, n) = (n_a.min(n_b), n_a.max(n_b));
    if m.checked_mul(n)? > EXACT_MAX_CELLS {
        return None;
    }
    let mut coeffs: Vec<i128> = vec![0; m * n + m + 1];
    coeffs[0] = 1;
    for i in 1..=m {
        let shift = n + i;
        let degree = (i - 1) * n + shift;
        for j in (shift..=degree).rev() {
            coeffs[j] = coeffs[j].checked_sub(coeffs[j - shift])?;
        }
        for j in i..=degree {
            coeffs[j] = coeffs[j].checked_add(coeffs[j - i])?;
        }
    }
    coeffs.truncate(m * n + 1);
    let total: i128 = coeffs
        .iter()
        .try_fold(0i128, |acc, &c| acc.checked_add(c))?;
    // Without ties U is an integer; round guards against its float representation.
    let from = (u.round().max(0.0) as usize).min(coeffs.len());
    let tail: i128 = coeffs[from..]
        .iter()
        .try_fold(0i128, |acc, &c| acc.checked_add(c))?;
    Some(tail as f64 / total as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_binomial_counts_match_brute_force() {
        // Enumerate all C(7, 3) ways to give 3 of 7 ranks to group a; U_a = R_a − 6.
        let mut counts = [0usize; 13];
        for mask in 0u32..(1 << 7) {
            if mask.count_ones() == 3 {
                let r: u32 = (0..7).filter(|k| mask & (1 << k) != 0).map(|k| k + 1).sum();
                counts[(r - 6) as usize] += 1;
            }
        }
        for u in 0..=12usize {
            let tail: usize = counts[u..].iter().sum();
            let sf = exact_sf(u as f64, 3, 4).unwrap();
            approx::assert_relative_eq!(sf, tail as f64 / 35.0, epsilon = 1e-15);
        }
    }

    #[test]
    fn all_identical_gives_p_one() {
        let r = mann_whitney(&[2.0, 2.0, 2.0], &[2.0, 2.0]).unwrap();
        assert_eq!(r.p_two_sided, 1.0);
        assert_eq!(r.u_a, 3.0);
        assert_eq!(r.method, MwuMethod::Asymptotic);
    }

    #[test]
    fn exact_refuses_ties() {
        assert_eq!(
            mann_whitney_with(&[1.0, 2.0], &[2.0, 3.0], MwuMethod::Exact),
            Err(StatsError::ExactWithTies)
        );
    }
}
