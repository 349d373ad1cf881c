//! Seeded percentile bootstrap: the mean of one group and the median difference of two.
//!
//! Resampling never allocates per resample. The mean sums drawn values; the median is read off a
//! histogram of drawn *indices into the sorted sample* (a resample's k-th order statistic is the
//! sorted value at the index where the cumulative count first exceeds k), which is O(n) per
//! resample with no selection or sort.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::descriptive::{all_identical, check, mean_var, median_sorted};
use crate::{Result, StatsError};

/// Resamples used unless the caller says otherwise.
pub const DEFAULT_RESAMPLES: u32 = 10_000;

/// How to bootstrap. The RNG is ChaCha8 seeded with `seed` through `SeedableRng::seed_from_u64`,
/// so a seed gives the same interval on every platform and run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BootstrapConfig {
    /// Number of bootstrap resamples (≥ 1; 10,000 by default).
    pub resamples: u32,
    /// Two-sided confidence level in (0, 1), e.g. 0.95.
    pub confidence: f64,
    /// RNG seed.
    pub seed: u64,
}

impl Default for BootstrapConfig {
    fn default() -> Self {
        Self {
            resamples: DEFAULT_RESAMPLES,
            confidence: 0.95,
            seed: 0,
        }
    }
}

impl BootstrapConfig {
    /// 10,000 resamples at 95 % with the given seed.
    pub fn with_seed(seed: u64) -> Self {
        Self {
            seed,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        if self.resamples == 0 {
            return Err(StatsError::InvalidParameter {
                name: "resamples",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(StatsError::InvalidParameter {
                name: "confidence",
                value: self.confidence,
                reason: "must be in (0, 1)",
            });
        }
        Ok(())
    }
}

/// Which statistic an interval is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BootstrapStatistic {
    /// The mean of one group.
    Mean,
    /// median(a) − median(b), the groups resampled independently.
    MedianDifference,
}

/// How the interval is read off the bootstrap distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CiMethod {
    /// The (1 − c)/2 and (1 + c)/2 quantiles of the bootstrap replicates, linearly interpolated
    /// between order statistics (numpy's default `percentile`).
    Percentile,
}

/// A bootstrap confidence interval, with everything needed to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BootstrapCi {
    /// The statistic the interval is for.
    pub statistic: BootstrapStatistic,
    /// How it was computed.
    pub method: CiMethod,
    /// Two-sided confidence level.
    pub confidence: f64,
    /// Number of resamples.
    pub resamples: u32,
    /// RNG seed.
    pub seed: u64,
    /// The statistic on the original sample.
    pub estimate: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// Percentile bootstrap interval of the mean. Needs n ≥ 1; a constant group gives `[x, x]`.
pub fn bootstrap_ci_mean(values: &[f64], config: &BootstrapConfig) -> Result<BootstrapCi> {
    check(values, 1)?;
    config.validate()?;
    let estimate = mean_var(values).0;
    let ci = |lo, hi| BootstrapCi {
        statistic: BootstrapStatistic::Mean,
        method: CiMethod::Percentile,
        confidence: config.confidence,
        resamples: config.resamples,
        seed: config.seed,
        estimate,
        lo,
        hi,
    };
    if all_identical(values) {
        return Ok(ci(estimate, estimate));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut indices = IndexSampler::new(values.len())?;
    let inv_n = 1.0 / values.len() as f64;
    let mut replicates: Vec<f64> = (0..config.resamples)
        .map(|_| {
            let sum: f64 = indices
                .draw(&mut rng)
                .iter()
                .map(|&i| values.get(i as usize).copied().unwrap_or(0.0))
                .sum();
            sum * inv_n
        })
        .collect();
    let (lo, hi) = percentile_interval(&mut replicates, config.confidence);
    Ok(ci(lo, hi))
}

/// Percentile bootstrap interval of median(a) − median(b), resampling each group independently
/// (a first, then b, from one RNG stream). Needs n ≥ 1 per group.
pub fn bootstrap_ci_median_diff(
    a: &[f64],
    b: &[f64],
    config: &BootstrapConfig,
) -> Result<BootstrapCi> {
    check(a, 1)?;
    check(b, 1)?;
    config.validate()?;
    let sorted_a = sorted(a);
    let sorted_b = sorted(b);
    let estimate = median_sorted(&sorted_a) - median_sorted(&sorted_b);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut resampler_a = MedianResampler::new(&sorted_a)?;
    let mut resampler_b = MedianResampler::new(&sorted_b)?;
    let mut replicates: Vec<f64> = (0..config.resamples)
        .map(|_| {
            let median_a = resampler_a.draw(&mut rng);
            median_a - resampler_b.draw(&mut rng)
        })
        .collect();
    let (lo, hi) = percentile_interval(&mut replicates, config.confidence);
    Ok(BootstrapCi {
        statistic: BootstrapStatistic::MedianDifference,
        method: CiMethod::Percentile,
        confidence: config.confidence,
        resamples: config.resamples,
        seed: config.seed,
        estimate,
        lo,
        hi,
    })
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_unstable_by(f64::total_cmp);
    v
}

/// Groups up to this size draw 16-bit words (half the ChaCha output per index); the rejection
/// rate 2¹⁶ mod n / 2¹⁶ stays below 6.25 %.
const NARROW_MAX_N: u32 = 4096;

/// Draws n indices uniformly from 0..n per resample into reused buffers: one bulk ChaCha fill,
/// each word mapped to 0..n by Lemire's multiply-shift, rejecting the 2^bits mod n words that
/// would bias it (a rejected draw is replaced by a fresh 32-bit one), so indices are exactly
/// uniform and no allocation happens per resample.
struct IndexSampler {
    n: u32,
    /// 2¹⁶ mod n (narrow) and 2³² mod n: low halves below these are rejected.
    threshold_16: u32,
    threshold_32: u32,
    words_16: Vec<u16>,
    indices: Vec<u32>,
}

impl IndexSampler {
    fn new(n: usize) -> Result<Self> {
        let Ok(n32) = u32::try_from(n) else {
            return Err(StatsError::InvalidParameter {
                name: "n",
                value: n as f64,
                reason: "bootstrap groups are limited to u32::MAX values",
            });
        };
        if n32 == 0 {
            return Err(StatsError::TooFewSamples { needed: 1, got: 0 });
        }
        let narrow = n32 <= NARROW_MAX_N;
        Ok(Self {
            n: n32,
            threshold_16: (1 << 16) % n32,
            threshold_32: n32.wrapping_neg() % n32,
            words_16: vec![0; if narrow { n } else { 0 }],
            indices: vec![0; n],
        })
    }

    fn draw(&mut self, rng: &mut ChaCha8Rng) -> &[u32] {
        let n = self.n;
        if self.words_16.is_empty() {
            rng.fill(&mut self.indices[..]);
            for word in &mut self.indices {
                *word = lemire_32(*word, n, self.threshold_32, rng);
            }
        } else {
            rng.fill(&mut self.words_16[..]);
            for (index, &word) in self.indices.iter_mut().zip(&self.words_16) {
                let product = u32::from(word) * n;
                *index = if (product & 0xffff) >= self.threshold_16 {
                    product >> 16
                } else {
                    lemire_32(rng.next_u32(), n, self.threshold_32, rng)
                };
            }
        }
        &self.indices
    }
}

fn lemire_32(word: u32, n: u32, threshold: u32, rng: &mut ChaCha8Rng) -> u32 {
    let mut product = u64::from(word) * u64::from(n);
    while (product as u32) < threshold {
        product = u64::from(rng.next_u32()) * u64::from(n);
    }
    (product >> 32) as u32
}

/// Draws the median of a bootstrap resample of a sorted sample, reusing one histogram buffer.
struct MedianResampler<'a> {
    sorted: &'a [f64],
    counts: Vec<u32>,
    indices: IndexSampler,
}

impl<'a> MedianResampler<'a> {
    fn new(sorted: &'a [f64]) -> Result<Self> {
        Ok(Self {
            sorted,
            counts: vec![0; sorted.len()],
            indices: IndexSampler::new(sorted.len())?,
        })
    }

    fn draw(&mut self, rng: &mut ChaCha8Rng) -> f64 {
        let n = self.sorted.len();
        self.counts.fill(0);
        for &i in self.indices.draw(rng) {
            if let Some(c) = self.counts.get_mut(i as usize) {
                *c += 1;
            }
        }
        // 0-based ranks of the two middle order statistics (equal for odd n).
        let (k_lo, k_hi) = ((n - 1) / 2, n / 2);
        let (mut lo, mut hi) = (f64::NAN, f64::NAN);
        let mut seen = 0usize;
        for (&count, &value) in self.counts.iter().zip(self.sorted) {
            seen += count as usize;
            if lo.is_nan() && seen > k_lo {
                lo = value;
            }
            if seen > k_hi {
                hi = value;
                break;
            }
        }
        0.5 * (lo + hi)
    }
}

/// The central `confidence` interval of the replicates (reordered in place), each end linearly
/// interpolated between order statistics at position q·(R − 1) (numpy `percentile`, "linear").
/// Two selections instead of a sort: O(R).
fn percentile_interval(replicates: &mut [f64], confidence: f64) -> (f64, f64) {
    let tail = 0.5 * (1.0 - confidence);
    let lo = quantile_select(replicates, tail);
    let hi = quantile_select(replicates, 1.0 - tail);
    (lo, hi)
}

fn quantile_select(values: &mut [f64], q: f64) -> f64 {
    let Some(last) = values.len().checked_sub(1) else {
        return f64::NAN;
    };
    let h = q * last as f64;
    let below = (h.floor() as usize).min(last);
    let frac = h - below as f64;
    let (_, &mut x0, above) = values.select_nth_unstable_by(below, f64::total_cmp);
    // The next order statistic is the smallest element right of the selected one.
    match above.iter().copied().reduce(f64::min) {
        Some(x1) if frac > 0.0 => x0 + frac * (x1 - x0),
        _ => x0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates_like_numpy() {
        // numpy.percentile([1, 2, 3, 4], [2.5, 97.5]) = [1.075, 3.925]
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        let (lo, hi) = percentile_interval(&mut v, 0.95);
        approx::assert_relative_eq!(lo, 1.075, epsilon = 1e-12);
        approx::assert_relative_eq!(hi, 3.925, epsilon = 1e-12);
    }

    #[test]
    fn histogram_median_matches_sorting_median() {
        let sorted_values: Vec<f64> = (0..11).map(|i| f64::from(i * i)).collect();
        for n in [1usize, 2, 5, 6, 11] {
            let sample = &sorted_values[..n];
            let mut r = MedianResampler::new(sample).unwrap();
            let mut rng_a = ChaCha8Rng::seed_from_u64(3);
            let mut rng_b = ChaCha8Rng::seed_from_u64(3);
            let mut indices = IndexSampler::new(n).unwrap();
            for _ in 0..200 {
                let got = r.draw(&mut rng_a);
                let mut resample: Vec<f64> = indices
                    .draw(&mut rng_b)
                    .iter()
                    .map(|&i| sample[i as usize])
                    .collect();
                resample.sort_unstable_by(f64::total_cmp);
                assert_eq!(got, median_sorted(&resample), "n = {n}");
            }
        }
    }

    #[test]
    fn indices_are_uniform() {
        // 7 does not divide 2³², so a plain multiply-shift would be biased; chi-square over
        // 70,000 draws, 6 degrees of freedom: the 99.9 % critical value is 22.46.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut indices = IndexSampler::new(7).unwrap();
        let mut counts = [0u32; 7];
        for _ in 0..10_000 {
            for &i in indices.draw(&mut rng) {
                counts[i as usize] += 1;
            }
        }
        let expected = 10_000.0;
        let chi2: f64 = counts
            .iter()
            .map(|&c| (f64::from(c) - expected).powi(2) / expected)
            .sum();
        assert!(chi2 < 22.46, "{counts:?} chi2 = {chi2}");
    }

    #[test]
    fn wide_groups_use_32_bit_words_and_stay_uniform() {
        let n = NARROW_MAX_N as usize + 3;
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut indices = IndexSampler::new(n).unwrap();
        assert!(indices.words_16.is_empty());
        let mut counts = vec![0u32; n];
        for _ in 0..100 {
            for &i in indices.draw(&mut rng) {
                counts[i as usize] += 1;
            }
        }
        // Chi-square with n − 1 = 4098 degrees of freedom: mean 4098, sd √8196 ≈ 90.5.
        let chi2: f64 = counts
            .iter()
            .map(|&c| (f64::from(c) - 100.0).powi(2) / 100.0)
            .sum();
        assert!(
            (4098.0 - 4.5 * 90.5..4098.0 + 4.5 * 90.5).contains(&chi2),
            "{chi2}"
        );
    }

    #[test]
    fn config_is_validated() {
        let bad = BootstrapConfig {
            resamples: 0,
            ..BootstrapConfig::default()
        };
        assert!(matches!(
            bootstrap_ci_mean(&[1.0, 2.0], &bad),
            Err(StatsError::InvalidParameter {
                name: "resamples",
                ..
            })
        ));
        let bad = BootstrapConfig {
            confidence: 1.0,
            ..BootstrapConfig::default()
        };
        assert!(matches!(
            bootstrap_ci_median_diff(&[1.0], &[2.0], &bad),
            Err(StatsError::InvalidParameter {
                name: "confidence",
                ..
            })
        ));
    }
}
