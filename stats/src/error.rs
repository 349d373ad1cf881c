//! The one error type of the crate.

/// Why a statistic could not be computed. Degenerate input is reported here, never as a NaN.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StatsError {
    /// The statistic needs more observations than it was given (per group).
    #[error("need at least {needed} samples, got {got}")]
    TooFewSamples {
        /// Minimum number of observations.
        needed: usize,
        /// Number of observations given.
        got: usize,
    },
    /// An input value is NaN or infinite.
    #[error("value {value} at index {index} is not finite")]
    NonFinite {
        /// Position in the input slice.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Every group has zero variance, so a variance-scaled statistic (Welch's t, Cohen's d) is 0/0
    /// or x/0.
    #[error("zero variance in every group: the variance-scaled statistic is undefined")]
    ZeroVariance,
    /// A p-value is outside [0, 1] or NaN.
    #[error("p-value {value} at index {index} is not in [0, 1]")]
    InvalidProbability {
        /// Position in the input slice.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// More successes than trials.
    #[error("{successes} successes out of {trials} trials")]
    CountExceedsTrials {
        /// Successes (or failures) counted.
        successes: u64,
        /// Trials.
        trials: u64,
    },
    /// A confidence level, z or resample count is out of range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// Accepted range.
        reason: &'static str,
    },
    /// The exact Mann-Whitney distribution was requested for data with ties; it assumes none.
    #[error("the exact Mann-Whitney p-value assumes no ties, but the data have ties")]
    ExactWithTies,
    /// The exact Mann-Whitney distribution was requested for groups too large to enumerate.
    #[error("exact Mann-Whitney distribution for n1 = {n1}, n2 = {n2} is too large")]
    ExactTooLarge {
        /// Size of the first group.
        n1: usize,
        /// Size of the second group.
        n2: usize,
    },
}

/// Result alias of the crate.
pub type Result<T> = core::result::Result<T, StatsError>;
