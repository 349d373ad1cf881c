//! Summarising one batch of 1,000 trials: 3 controllers × 2 scenarios (≈167 trials each) × 6
//! metrics, 10,000 bootstrap resamples per interval, all pairwise tests, Holm across the report.

use criterion::{Criterion, criterion_group, criterion_main};
use hilrig_stats::{
    BootstrapConfig, Comparison, FailureRate, Labels, Summary, bootstrap_ci_mean,
    bootstrap_ci_median_diff, compare, describe_comparison, failure_rate, holm, summarize,
};
use rand::SeedableRng;
use rand_distr::{Distribution, LogNormal};
use std::hint::black_box;

const CONTROLLERS: [&str; 3] = ["clf-iss", "clf", "pid"];
const SCENARIOS: [&str; 2] = ["paper-exp1", "gust"];
const METRICS: usize = 6;
const TRIALS: usize = 1_000;

/// metrics[controller][scenario][metric] = one value per trial; crashed[controller][scenario].
struct Batch {
    metrics: Vec<Vec<Vec<Vec<f64>>>>,
    crashed: Vec<Vec<Vec<bool>>>,
}

fn batch() -> Batch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
    let groups = CONTROLLERS.len() * SCENARIOS.len();
    let mut metrics = vec![vec![vec![Vec::new(); METRICS]; SCENARIOS.len()]; CONTROLLERS.len()];
    let mut crashed = vec![vec![Vec::new(); SCENARIOS.len()]; CONTROLLERS.len()];
    for trial in 0..TRIALS {
        let group = trial % groups;
        let (c, s) = (group / SCENARIOS.len(), group % SCENARIOS.len());
        for (m, values) in metrics[c][s].iter_mut().enumerate() {
            let dist = LogNormal::new(1.0 + 0.3 * c as f64 + 0.1 * m as f64, 0.4)
                .expect("bench data are valid");
            values.push(dist.sample(&mut rng));
        }
        crashed[c][s].push(trial % 37 == c);
    }
    Batch { metrics, crashed }
}

struct Report {
    summaries: Vec<Summary>,
    failures: Vec<FailureRate>,
    comparisons: Vec<Comparison>,
    sentences: Vec<String>,
}

fn report(batch: &Batch) -> Report {
    let mut summaries = Vec::new();
    let mut failures = Vec::new();
    let mut comparisons = Vec::new();
    let mut seed = 0;
    for (c, per_scenario) in batch.metrics.iter().enumerate() {
        for (s, per_metric) in per_scenario.iter().enumerate() {
            failures.push(failure_rate(&batch.crashed[c][s]).expect("bench data are valid"));
            for values in per_metric {
                seed += 1;
                summaries.push(
                    summarize(values, &BootstrapConfig::with_seed(seed))
                        .expect("bench data are valid"),
                );
            }
        }
    }
    let mut labels = Vec::new();
    for s in 0..SCENARIOS.len() {
        for m in 0..METRICS {
            for a in 0..CONTROLLERS.len() {
                for b in a + 1..CONTROLLERS.len() {
                    seed += 1;
                    let cfg = BootstrapConfig::with_seed(seed);
                    let (xa, xb) = (&batch.metrics[a][s][m], &batch.metrics[b][s][m]);
                    comparisons.push(compare(xa, xb, &cfg).expect("bench data are valid"));
                    labels.push((a, b, s));
                }
            }
        }
    }
    let p: Vec<f64> = comparisons
        .iter()
        .map(|c| c.mann_whitney.p_two_sided)
        .collect();
    let adjusted = holm(&p).expect("bench data are valid");
    let sentences = comparisons
        .iter()
        .zip(&labels)
        .zip(&adjusted)
        .map(|((cmp, &(a, b, s)), &p_holm)| {
            let labels = Labels {
                a: CONTROLLERS[a],
                b: CONTROLLERS[b],
                metric: "peak error",
                scenario: SCENARIOS[s],
                unit: "°",
            };
            describe_comparison(&labels, cmp, p_holm)
        })
        .collect();
    Report {
        summaries,
        failures,
        comparisons,
        sentences,
    }
}

fn bench(c: &mut Criterion) {
    let batch = batch();
    let sample = report(&batch);
    assert_eq!(sample.summaries.len(), 36);
    assert_eq!(sample.comparisons.len(), 36);
    assert_eq!(sample.failures.len(), 6);
    println!("e.g.: {}", sample.sentences[0]);
    let mut group = c.benchmark_group("batch_report");
    group.sample_size(10);
    group.bench_function("1000_trials_3x2x6_10k_resamples", |b| {
        b.iter(|| black_box(report(black_box(&batch))));
    });
    group.finish();
}

/// The two resampling kernels alone, one group of 167 values, 10,000 resamples.
fn kernels(c: &mut Criterion) {
    let batch = batch();
    let (a, b) = (&batch.metrics[0][0][0], &batch.metrics[1][0][0]);
    let cfg = BootstrapConfig::with_seed(1);
    c.bench_function("bootstrap_ci_mean_n167", |bench| {
        bench.iter(|| bootstrap_ci_mean(black_box(a), &cfg).expect("bench data are valid"));
    });
    c.bench_function("bootstrap_ci_median_diff_n167", |bench| {
        bench.iter(|| {
            bootstrap_ci_median_diff(black_box(a), black_box(b), &cfg)
                .expect("bench data are valid")
        });
    });
}

criterion_group!(benches, bench, kernels);
criterion_main!(benches);
