//! Holm–Bonferroni step-down adjustment across the comparisons of one report.

use crate::{Result, StatsError};

/// Holm-adjusted p-values, in the input order (statsmodels `multipletests(method="holm")`).
///
/// With p sorted ascending, p̃_(i) = min(1, max_{j ≤ i} (m − j + 1)·p_(j)); rejecting p̃ < α
/// controls the family-wise error rate at α. An empty input gives an empty output.
pub fn holm(p_values: &[f64]) -> Result<Vec<f64>> {
    if let Some(index) = p_values.iter().position(|p| !(0.0..=1.0).contains(p)) {
        return Err(StatsError::InvalidProbability {
            index,
            value: p_values[index],
        });
    }
    let m = p_values.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p_values[i].total_cmp(&p_values[j]));
    let mut adjusted = vec![0.0; m];
    let mut running_max: f64 = 0.0;
    for (rank, &i) in order.iter().enumerate() {
        running_max = running_max.max((m - rank) as f64 * p_values[i]);
        adjusted[i] = running_max.min(1.0);
    }
    Ok(adjusted)
}
