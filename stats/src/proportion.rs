//! Failure (crash) rate with a Wilson score interval.

use serde::{Deserialize, Serialize};

use crate::{Result, StatsError};

/// Φ⁻¹(0.975), the z of a two-sided 95 % interval.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `successes` out of `trials`:
/// (p̂ + z²/2n ± z·√(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), clamped to [0, 1]
/// (statsmodels `proportion_confint(method="wilson")`). Unlike the Wald interval it stays
/// informative at 0 or n successes, which is the common case for crash counts.
pub fn wilson(successes: u64, trials: u64, z: f64) -> Result<(f64, f64)> {
    if trials == 0 {
        return Err(StatsError::TooFewSamples { needed: 1, got: 0 });
    }
    if successes > trials {
        return Err(StatsError::CountExceedsTrials { successes, trials });
    }
    if !(z.is_finite() && z > 0.0) {
        return Err(StatsError::InvalidParameter {
            name: "z",
            value: z,
            reason: "must be finite and > 0",
        });
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = z * z;
    let denom = 1.0 + z2 / n;
    let center = (p + z2 / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    Ok(((center - half).max(0.0), (center + half).min(1.0)))
}

/// Failure rate of a batch of trials with its 95 % Wilson interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailureRate {
    /// Trials that failed (crashed).
    pub failures: u64,
    /// Trials run.
    pub trials: u64,
    /// failures / trials.
    pub rate: f64,
    /// Lower end of the 95 % Wilson interval.
    pub wilson_lo: f64,
    /// Upper end of the 95 % Wilson interval.
    pub wilson_hi: f64,
}

/// Failure rate and 95 % Wilson interval from one flag per trial (`true` = crashed). Needs ≥ 1
/// trial.
pub fn failure_rate(crashed: &[bool]) -> Result<FailureRate> {
    let failures = crashed.iter().filter(|&&c| c).count() as u64;
    let trials = crashed.len() as u64;
    let (wilson_lo, wilson_hi) = wilson(failures, trials, Z_95)?;
    Ok(FailureRate {
        failures,
        trials,
        rate: failures as f64 / trials as f64,
        wilson_lo,
        wilson_hi,
    })
}
