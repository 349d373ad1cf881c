//! Kruskal–Wallis H test: do k ≥ 2 groups come from one distribution? The rank analogue of a
//! one-way ANOVA, which the fleet's report uses to ask whether the rig that flew a trial matters.
//!
//! H = 12 / (N (N + 1)) · Σ R_i² / n_i − 3 (N + 1), with R_i the sum of group i's mid-ranks in the
//! pooled sample, divided by the tie correction 1 − Σ(t³ − t)/(N³ − N); p = P(χ²_{k−1} ≥ H).
//! As scipy's `kruskal`, which the reference test matches.

use statrs::distribution::{ChiSquared, ContinuousCDF};

use crate::{Result, StatsError};

/// The outcome of a Kruskal–Wallis test.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct KruskalWallis {
    /// H, tie-corrected.
    pub h: f64,
    /// Degrees of freedom, k − 1.
    pub df: usize,
    /// P(χ²_{k−1} ≥ H).
    pub p_value: f64,
}

/// Kruskal–Wallis over `groups` (at least two, each with at least one finite value). When every
/// pooled value is identical H is 0/0; the test then says nothing differs (H = 0, p = 1).
pub fn kruskal_wallis(groups: &[&[f64]]) -> Result<KruskalWallis> {
    if groups.len() < 2 {
        return Err(StatsError::TooFewSamples {
            needed: 2,
            got: groups.len(),
        });
    }
    let mut pooled: Vec<(f64, usize)> = Vec::new();
    for (g, values) in groups.iter().enumerate() {
        if values.is_empty() {
            return Err(StatsError::TooFewSamples { needed: 1, got: 0 });
        }
        for (index, &v) in values.iter().enumerate() {
            if !v.is_finite() {
                return Err(StatsError::NonFinite { index, value: v });
            }
            pooled.push((v, g));
        }
    }
    pooled.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
    let n = pooled.len() as f64;
    let mut rank_sums = vec![0.0; groups.len()];
    let mut tie_term = 0.0;
    let mut start = 0;
    while let Some(&(value, _)) = pooled.get(start) {
        let len = pooled[start..].iter().take_while(|p| p.0 == value).count();
        let mid_rank = start as f64 + (len as f64 + 1.0) / 2.0;
        for &(_, g) in &pooled[start..start + len] {
            rank_sums[g] += mid_rank;
        }
        let t = len as f64;
        tie_term += t * t * t - t;
        start += len;
    }
    let df = groups.len() - 1;
    let correction = 1.0 - tie_term / (n * n * n - n);
    if correction <= 0.0 {
        return Ok(KruskalWallis {
            h: 0.0,
            df,
            p_value: 1.0,
        });
    }
    let sum: f64 = rank_sums
        .iter()
        .zip(groups)
        .map(|(r, g)| r * r / g.len() as f64)
        .sum();
    let h = (12.0 / (n * (n + 1.0)) * sum - 3.0 * (n + 1.0)) / correction;
    let h = h.max(0.0);
    let chi2 = ChiSquared::new(df as f64).map_err(|_| StatsError::InvalidParameter {
        name: "df",
        value: df as f64,
        reason: "at least 1",
    })?;
    Ok(KruskalWallis {
        h,
        df,
        p_value: chi2.sf(h).clamp(0.0, 1.0),
    })
}
