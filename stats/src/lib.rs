#![doc = include_str!("../README.md")]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod bootstrap;
mod descriptive;
mod effect;
mod error;
mod holm;
mod kruskal;
mod mann_whitney;
mod proportion;
mod report;
mod welch;

pub use bootstrap::{
    BootstrapCi, BootstrapConfig, BootstrapStatistic, CiMethod, DEFAULT_RESAMPLES,
    bootstrap_ci_mean, bootstrap_ci_median_diff,
};
pub use descriptive::{iqm, mean, median, std_dev};
pub use effect::{cliffs_delta, cohens_d};
pub use error::{Result, StatsError};
pub use holm::holm;
pub use kruskal::{KruskalWallis, kruskal_wallis};
pub use mann_whitney::{EXACT_MAX_CELLS, MannWhitney, MwuMethod, mann_whitney, mann_whitney_with};
pub use proportion::{FailureRate, Z_95, failure_rate, wilson};
pub use report::{
    ALPHA, Comparison, Labels, Summary, Verdict, compare, describe_comparison, summarize, verdict,
};
pub use welch::{WelchTest, welch};
