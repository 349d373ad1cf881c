//! Effect sizes: Cohen's d (pooled SD) and Cliff's δ.

use crate::descriptive::{check, mean_var};
use crate::{Result, StatsError};

/// Cohen's d with the pooled standard deviation:
/// d = (x̄_a − x̄_b) / s_p, s_p = √(((n_a − 1)s_a² + (n_b − 1)s_b²) / (n_a + n_b − 2)).
///
/// Needs n ≥ 2 per group; [`StatsError::ZeroVariance`] when both groups are constant (s_p = 0).
pub fn cohens_d(a: &[f64], b: &[f64]) -> Result<f64> {
    check(a, 2)?;
    check(b, 2)?;
    let (mean_a, var_a) = mean_var(a);
    let (mean_b, var_b) = mean_var(b);
    let (n_a, n_b) = (a.len() as f64, b.len() as f64);
    let pooled_var = ((n_a - 1.0) * var_a + (n_b - 1.0) * var_b) / (n_a + n_b - 2.0);
    if pooled_var == 0.0 {
        return Err(StatsError::ZeroVariance);
    }
    Ok((mean_a - mean_b) / pooled_var.sqrt())
}

/// Cliff's δ = (#{a_i > b_j} − #{a_i < b_j}) / (n_a·n_b), in [−1, 1]; ties count for neither.
/// δ = 2·U_a/(n_a·n_b) − 1 with U_a the Mann–Whitney U of `a`. Needs n ≥ 1 per group;
/// O((n_a + n_b) log n_b).
pub fn cliffs_delta(a: &[f64], b: &[f64]) -> Result<f64> {
    check(a, 1)?;
    check(b, 1)?;
    let mut sorted_b = b.to_vec();
    sorted_b.sort_unstable_by(f64::total_cmp);
    let mut dominance: i64 = 0;
    for &x in a {
        let below = sorted_b.partition_point(|&v| v < x);
        let not_above = sorted_b.partition_point(|&v| v <= x);
        dominance += below as i64 - (sorted_b.len() - not_above) as i64;
    }
    Ok(dominance as f64 / (a.len() as f64 * b.len() as f64))
}
