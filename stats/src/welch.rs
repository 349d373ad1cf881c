//! Welch's unequal-variance t-test.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::descriptive::{check, mean_var};
use crate::{Result, StatsError};

/// Welch's t-test of mean(a) = mean(b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WelchTest {
    /// mean(a) − mean(b).
    pub mean_difference: f64,
    /// t = (x̄_a − x̄_b) / √(s_a²/n_a + s_b²/n_b).
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p-value, 2·P(T_df ≥ |t|).
    pub p_two_sided: f64,
}

/// Welch's t-test (scipy `ttest_ind(a, b, equal_var=False)`). Needs n ≥ 2 per group.
///
/// One constant group is fine (its variance term is zero); both constant is
/// [`StatsError::ZeroVariance`], because t is then 0/0 or ±∞ and no p-value means anything.
pub fn welch(a: &[f64], b: &[f64]) -> Result<WelchTest> {
    check(a, 2)?;
    check(b, 2)?;
    let (mean_a, var_a) = mean_var(a);
    let (mean_b, var_b) = mean_var(b);
    let se2_a = var_a / a.len() as f64;
    let se2_b = var_b / b.len() as f64;
    let se2 = se2_a + se2_b;
    if se2 == 0.0 {
        return Err(StatsError::ZeroVariance);
    }
    let mean_difference = mean_a - mean_b;
    let t = mean_difference / se2.sqrt();
    let df =
        se2 * se2 / (se2_a * se2_a / (a.len() - 1) as f64 + se2_b * se2_b / (b.len() - 1) as f64);
    let dist = StudentsT::new(0.0, 1.0, df).map_err(|_| StatsError::InvalidParameter {
        name: "df",
        value: df,
        reason: "Welch-Satterthwaite degrees of freedom must be positive",
    })?;
    let p_two_sided = (2.0 * dist.sf(t.abs())).min(1.0);
    Ok(WelchTest {
        mean_difference,
        t,
        df,
        p_two_sided,
    })
}
