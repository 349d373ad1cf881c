//! Per-group summaries, pairwise comparisons and the sentence that goes into a batch report.

use serde::{Deserialize, Serialize};

use crate::bootstrap::{BootstrapCi, BootstrapConfig, bootstrap_ci_mean, bootstrap_ci_median_diff};
use crate::descriptive::{check, iqm_sorted, mean_var, median_sorted};
use crate::effect::{cliffs_delta, cohens_d};
use crate::mann_whitney::{MannWhitney, mann_whitney};
use crate::welch::{WelchTest, welch};
use crate::{Result, StatsError};

/// Significance level of the report's verdicts (applied to Holm-adjusted p-values).
pub const ALPHA: f64 = 0.05;

/// One metric of one controller in one scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of observations.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: f64,
    /// Median (mean of the two middle values for even n).
    pub median: f64,
    /// Sample standard deviation (n − 1).
    pub std_dev: f64,
    /// Interquartile mean (⌊n/4⌋ trimmed from each end).
    pub iqm: f64,
    /// Percentile bootstrap interval of the mean.
    pub mean_ci: BootstrapCi,
}

/// Summarises one group. Needs n ≥ 2 (the standard deviation is undefined for one value).
pub fn summarize(values: &[f64], config: &BootstrapConfig) -> Result<Summary> {
    check(values, 2)?;
    let mut sorted = values.to_vec();
    sorted.sort_unstable_by(f64::total_cmp);
    let (mean, var) = mean_var(values);
    Ok(Summary {
        n: values.len(),
        mean,
        median: median_sorted(&sorted),
        std_dev: var.sqrt(),
        iqm: iqm_sorted(&sorted),
        mean_ci: bootstrap_ci_mean(values, config)?,
    })
}

/// Everything the report says about group a against group b (differences are a − b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Size of group a.
    pub n_a: usize,
    /// Size of group b.
    pub n_b: usize,
    /// median(a).
    pub median_a: f64,
    /// median(b).
    pub median_b: f64,
    /// Percentile bootstrap interval of median(a) − median(b); `estimate` is the observed one.
    pub median_difference: BootstrapCi,
    /// Welch's t-test; `None` only when both groups are constant (zero variance).
    pub welch: Option<WelchTest>,
    /// Mann–Whitney U test (auto method). Its p-value is the one to Holm-adjust and decide on.
    pub mann_whitney: MannWhitney,
    /// Cohen's d (pooled SD); `None` only when both groups are constant.
    pub cohens_d: Option<f64>,
    /// Cliff's δ, P(a > b) − P(a < b).
    pub cliffs_delta: f64,
}

/// Compares group a with group b. Needs n ≥ 2 per group.
pub fn compare(a: &[f64], b: &[f64], config: &BootstrapConfig) -> Result<Comparison> {
    check(a, 2)?;
    check(b, 2)?;
    let median_difference = bootstrap_ci_median_diff(a, b, config)?;
    let mut sorted_a = a.to_vec();
    sorted_a.sort_unstable_by(f64::total_cmp);
    let mut sorted_b = b.to_vec();
    sorted_b.sort_unstable_by(f64::total_cmp);
    Ok(Comparison {
        n_a: a.len(),
        n_b: b.len(),
        median_a: median_sorted(&sorted_a),
        median_b: median_sorted(&sorted_b),
        median_difference,
        welch: zero_variance_as_none(welch(a, b))?,
        mann_whitney: mann_whitney(a, b)?,
        cohens_d: zero_variance_as_none(cohens_d(a, b))?,
        cliffs_delta: cliffs_delta(a, b)?,
    })
}

fn zero_variance_as_none<T>(r: Result<T>) -> Result<Option<T>> {
    match r {
        Ok(v) => Ok(Some(v)),
        Err(StatsError::ZeroVariance) => Ok(None),
        Err(e) => Err(e),
    }
}

/// The direction the report states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    /// a tends to be lower than b.
    Lower,
    /// a tends to be higher than b.
    Higher,
    /// The adjusted p-value is not below α.
    NoClearDifference,
}

/// Lower / higher when the Holm-adjusted Mann–Whitney p is below `alpha`, the direction taken
/// from the sign of Cliff's δ (the quantity the U test is about: P(a > b) vs P(a < b)).
pub fn verdict(comparison: &Comparison, p_adjusted: f64, alpha: f64) -> Verdict {
    if p_adjusted < alpha && comparison.cliffs_delta < 0.0 {
        Verdict::Lower
    } else if p_adjusted < alpha && comparison.cliffs_delta > 0.0 {
        Verdict::Higher
    } else {
        Verdict::NoClearDifference
    }
}

/// Names for the report sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Labels<'a> {
    /// Name of group a, e.g. "clf".
    pub a: &'a str,
    /// Name of group b, e.g. "pid".
    pub b: &'a str,
    /// The metric, e.g. "peak error".
    pub metric: &'a str,
    /// The scenario, e.g. "paper-exp1".
    pub scenario: &'a str,
    /// Unit appended to every value as given: "°" gives "−55°", " ms" gives "−55 ms".
    pub unit: &'a str,
}

/// One plain sentence for the report, decided at [`ALPHA`] on `p_holm`, the Holm-adjusted
/// Mann–Whitney p-value of this comparison among all comparisons of the report:
///
/// "clf has a lower peak error than pid in paper-exp1: median difference −55°, 95 % CI [−60°,
/// −50°], Holm-adjusted p = 0.0012 (Mann–Whitney U), Cliff's δ = −1.00."
pub fn describe_comparison(labels: &Labels<'_>, comparison: &Comparison, p_holm: f64) -> String {
    let Labels {
        a,
        b,
        metric,
        scenario,
        unit,
    } = *labels;
    let head = match verdict(comparison, p_holm, ALPHA) {
        Verdict::Lower => format!("{a} has a lower {metric} than {b} in {scenario}"),
        Verdict::Higher => format!("{a} has a higher {metric} than {b} in {scenario}"),
        Verdict::NoClearDifference => {
            format!("{a} and {b} show no clear difference in {metric} in {scenario}")
        }
    };
    let ci = &comparison.median_difference;
    format!(
        "{head}: median difference {}{unit}, {} % CI [{}{unit}, {}{unit}], Holm-adjusted {} \
         (Mann–Whitney U), Cliff's δ = {}.",
        significant(ci.estimate, 3),
        percent(ci.confidence),
        significant(ci.lo, 3),
        significant(ci.hi, 3),
        p_text(p_holm),
        minus(format!("{:.2}", comparison.cliffs_delta)),
    )
}

fn percent(fraction: f64) -> String {
    let pct = fraction * 100.0;
    if (pct - pct.round()).abs() < 1e-9 {
        format!("{pct:.0}")
    } else {
        format!("{pct}")
    }
}

fn p_text(p: f64) -> String {
    if p < 1e-4 {
        "p < 0.0001".to_owned()
    } else {
        format!("p = {}", significant(p, 2))
    }
}

/// `x` rounded to `digits` significant digits, at most 6 decimals, typographic minus.
fn significant(x: f64, digits: i32) -> String {
    if x == 0.0 || !x.is_finite() {
        return minus(format!("{x}"));
    }
    let magnitude = x.abs().log10().floor() as i32;
    let decimals = (digits - 1 - magnitude).clamp(0, 6) as usize;
    minus(format!("{x:.decimals$}"))
}

fn minus(s: String) -> String {
    // "-0.00" would read as a negative zero; drop the sign when nothing non-zero is printed.
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().any(|c| c.is_ascii_digit() && c != '0') => {
            format!("−{rest}")
        }
        Some(rest) => rest.to_owned(),
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits_and_minus() {
        assert_eq!(significant(-55.04, 3), "−55.0");
        assert_eq!(significant(0.012345, 2), "0.012");
        assert_eq!(significant(1234.5, 3), "1234");
        assert_eq!(percent(0.95), "95");
        assert_eq!(percent(0.975), "97.5");
        assert_eq!(minus("-0.00".to_owned()), "0.00");
        assert_eq!(p_text(0.00001), "p < 0.0001");
        assert_eq!(p_text(0.0123), "p = 0.012");
    }
}
