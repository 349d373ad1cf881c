//! The statistics of a batch: per scenario and metric, a summary per controller and every
//! pairwise comparison, Holm-corrected across the whole report. Pure: attempts in, a
//! serialisable [`BatchReport`] out; [`super::html`] and [`super::csv`] render it.

use std::collections::BTreeMap;

use serde::Serialize;

use hilrig_stats::{BootstrapConfig, Comparison, FailureRate, Labels, Summary, Verdict};

use crate::catalog::CatalogStatus;
use rig_core::engine::TrialReport;

use super::plan::Plan;
use super::store::{BatchStatus, BatchTrial};

/// A metric of a trial the report summarises.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Metric {
    /// Key in JSON and CSV (the [`TrialReport`] field).
    pub key: &'static str,
    /// Words for the sentence ("peak error").
    pub label: &'static str,
    /// Unit as appended to numbers ("°", " s").
    pub unit: &'static str,
    #[serde(skip)]
    get: fn(&TrialReport) -> Option<f64>,
}

impl Metric {
    /// The metric's value in one trial; `None` for a settle time that never came.
    pub fn of(&self, r: &TrialReport) -> Option<f64> {
        (self.get)(r).filter(|v| v.is_finite())
    }
}

/// Every metric of the report, in display order.
pub const METRICS: [Metric; 9] = [
    Metric {
        key: "peak_error_deg",
        label: "peak error",
        unit: "°",
        get: |r| Some(r.peak_error_deg),
    },
    Metric {
        key: "settle_time_s",
        label: "settle time",
        unit: " s",
        get: |r| r.settle_time_s,
    },
    Metric {
        key: "rms_error_deg",
        label: "RMS error",
        unit: "°",
        get: |r| Some(r.rms_error_deg),
    },
    Metric {
        key: "effort",
        label: "control effort",
        unit: " N²·m²·s",
        get: |r| Some(r.effort),
    },
    Metric {
        key: "max_torque_nm",
        label: "peak torque",
        unit: " N·m",
        get: |r| Some(r.max_torque_nm),
    },
    Metric {
        key: "saturated_s",
        label: "saturation time",
        unit: " s",
        get: |r| Some(r.saturated_s),
    },
    // The same trajectory as the board saw it (its own estimate), as a flight log measures it.
    Metric {
        key: "peak_error_est_deg",
        label: "peak error as the board saw it",
        unit: "°",
        get: |r| r.peak_error_est_deg,
    },
    Metric {
        key: "settle_time_est_s",
        label: "settle time as the board saw it",
        unit: " s",
        get: |r| r.settle_time_est_s,
    },
    Metric {
        key: "rms_error_est_deg",
        label: "RMS error as the board saw it",
        unit: "°",
        get: |r| r.rms_error_est_deg,
    },
];

/// One controller's numbers for one metric in one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct MetricSummary {
    /// Metric key.
    pub metric: &'static str,
    /// The values, in slot order (crashed trials included: a crash is a result).
    pub values: Vec<f64>,
    /// n, mean, median, SD, IQM and the mean's 95 % bootstrap interval; `None` below n = 2.
    pub summary: Option<Summary>,
    /// Why there is no summary.
    pub note: Option<String>,
}

/// One controller in one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct Group {
    /// Scenario label.
    pub scenario: String,
    /// Controller label.
    pub controller: String,
    /// Slots with a result (completed or crashed).
    pub trials: usize,
    /// Crash rate with its 95 % Wilson interval; `None` without results.
    pub crash_rate: Option<FailureRate>,
    /// Per metric, in [`METRICS`] order.
    pub metrics: Vec<MetricSummary>,
}

/// Controller `a` against controller `b` on one metric in one scenario (differences a − b).
#[derive(Debug, Clone, Serialize)]
pub struct ComparisonRow {
    /// Scenario label.
    pub scenario: String,
    /// Metric key.
    pub metric: &'static str,
    /// First controller.
    pub a: String,
    /// Second controller.
    pub b: String,
    /// Everything `hilrig_stats::compare` gives; `None` when a group is too small.
    pub comparison: Option<Comparison>,
    /// Mann–Whitney p, Holm-adjusted across every comparison of the report.
    pub p_holm: Option<f64>,
    /// The verdict at α = 0.05 on `p_holm`.
    pub verdict: Option<Verdict>,
    /// One plain sentence.
    pub sentence: String,
}

/// One attempt, as the report lists it.
#[derive(Debug, Clone, Serialize)]
pub struct TrialEntry {
    /// Trial id.
    pub trial_id: String,
    /// Slot in the plan.
    pub slot: u32,
    /// Attempt at the slot.
    pub attempt: u32,
    /// Controller label.
    pub controller: String,
    /// Scenario label.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Repeat.
    pub repeat: u32,
    /// Status (`queued` for an attempt not yet flown).
    pub status: CatalogStatus,
    /// Why it was aborted.
    pub abort_reason: Option<String>,
    /// Metrics by key (absent when not measured).
    pub metrics: std::collections::BTreeMap<&'static str, f64>,
    /// Link to the MCAP file relative to the report, when the file exists.
    pub mcap: Option<String>,
    /// The same file through the dashboard's API.
    pub mcap_api: String,
    /// The fleet worker that flew it (absent on a single rig).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worker: Option<String>,
}

/// A whole batch report (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct BatchReport {
    /// Batch id.
    pub batch_id: String,
    /// Plan name.
    pub name: String,
    /// Board.
    pub board: String,
    /// Seed every summary's bootstrap seed derives from.
    pub batch_seed: u64,
    /// Bootstrap resamples per interval.
    pub resamples: u32,
    /// Progress when the report was made.
    pub status: BatchStatus,
    /// Controller labels, plan order.
    pub controllers: Vec<String>,
    /// Scenario labels, plan order.
    pub scenarios: Vec<String>,
    /// The metrics.
    pub metrics: Vec<Metric>,
    /// Scenario-major, then controller.
    pub groups: Vec<Group>,
    /// Scenario-major, then metric, then pair.
    pub comparisons: Vec<ComparisonRow>,
    /// Every attempt.
    pub trials: Vec<TrialEntry>,
    /// Each fleet worker's share (absent on a single rig).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub workers: Vec<super::workers::WorkerRow>,
    /// Whether the worker mattered, per scenario × controller × metric (absent on a single rig).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub worker_effects: Vec<super::workers::WorkerEffect>,
    /// The summary: per scenario × metric, the winner and how sure (scenario-major).
    pub winners: Vec<super::winners::Winner>,
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// 64-bit FNV-1a, continuing from `h`.
fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// FNV-1a over the batch seed and the parts, 0-separated: a seed that is stable across Rust
/// versions and platforms (unlike `DefaultHasher`), so a report is reproducible anywhere.
pub fn derived_seed(batch_seed: u64, parts: &[&str]) -> u64 {
    let mut h = fnv1a(FNV_OFFSET, &batch_seed.to_le_bytes());
    for p in parts {
        h = fnv1a(fnv1a(h, &[0]), p.as_bytes());
    }
    h
}

/// Build the report. `mcap_href` gives the link to a trial's MCAP file, if it exists.
pub fn build(
    plan: &Plan,
    status: BatchStatus,
    attempts: &[BatchTrial],
    mcap_href: &dyn Fn(&str) -> Option<String>,
) -> BatchReport {
    let controllers = plan.controller_labels();
    let scenarios = plan.scenario_labels();
    let results = slot_results(attempts);
    let groups = summarize_groups(plan, &results, &scenarios, &controllers);
    let mut rows = compare_groups(plan, &groups, &scenarios, &controllers);
    holm_verdicts(&mut rows);
    let trials = attempts.iter().map(|t| trial_entry(t, mcap_href)).collect();
    let workers = super::workers::rows(attempts);
    let worker_effects = super::workers::effects(&results, &scenarios, &controllers);
    let winners = super::winners::summarize(&scenarios, &rows, &groups);
    BatchReport {
        batch_id: status.batch_id.clone(),
        name: plan.name.clone(),
        board: plan.board.clone(),
        batch_seed: plan.batch_seed,
        resamples: hilrig_stats::DEFAULT_RESAMPLES,
        status,
        controllers,
        scenarios,
        metrics: METRICS.to_vec(),
        groups,
        comparisons: rows,
        trials,
        workers,
        worker_effects,
        winners,
    }
}

/// Each slot's result: its completed or crashed attempt (the last, should there be two).
fn slot_results(attempts: &[BatchTrial]) -> BTreeMap<u32, (&BatchTrial, &TrialReport)> {
    let mut results = BTreeMap::new();
    for t in attempts {
        if let (Some(CatalogStatus::Completed | CatalogStatus::Crashed), Some(r)) =
            (t.status, &t.report)
        {
            results.insert(t.slot, (t, r));
        }
    }
    results
}

/// One group per scenario × controller: its crash rate and each metric's summary.
fn summarize_groups(
    plan: &Plan,
    results: &BTreeMap<u32, (&BatchTrial, &TrialReport)>,
    scenarios: &[String],
    controllers: &[String],
) -> Vec<Group> {
    let pairs: Vec<(&String, &String)> = scenarios
        .iter()
        .flat_map(|s| controllers.iter().map(move |c| (s, c)))
        .collect();
    par_map(&pairs, |&(s, c)| {
        let mine: Vec<(&BatchTrial, &TrialReport)> = results
            .values()
            .filter(|(t, _)| &t.scenario == s && &t.controller == c)
            .copied()
            .collect();
        let crashed: Vec<bool> = mine
            .iter()
            .map(|(t, _)| t.status == Some(CatalogStatus::Crashed))
            .collect();
        let metrics = METRICS
            .iter()
            .map(|m| {
                let values: Vec<f64> = mine.iter().filter_map(|(_, r)| m.of(r)).collect();
                let seed = derived_seed(plan.batch_seed, &["summary", s, c, m.key]);
                let config = BootstrapConfig::with_seed(seed);
                let (summary, note) = match hilrig_stats::summarize(&values, &config) {
                    Ok(x) => (Some(x), None),
                    Err(e) => (None, Some(e.to_string())),
                };
                MetricSummary {
                    metric: m.key,
                    values,
                    summary,
                    note,
                }
            })
            .collect();
        Group {
            scenario: s.clone(),
            controller: c.clone(),
            trials: mine.len(),
            crash_rate: hilrig_stats::failure_rate(&crashed).ok(),
            metrics,
        }
    })
}

/// `f` of every item, in order, on as many threads as the machine has cores (at most one an
/// item): each of the report's bootstraps is seeded by its own labels, so which thread draws
/// it changes nothing.
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let f = &f;
    std::thread::scope(|scope| {
        let handles: Vec<_> = items
            .chunks(items.len().div_ceil(threads))
            .map(|chunk| scope.spawn(move || chunk.iter().map(f).collect::<Vec<R>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| {
                h.join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            })
            .collect()
    })
}

/// Every pair of controllers, per scenario and metric; the verdicts come after Holm.
fn compare_groups(
    plan: &Plan,
    groups: &[Group],
    scenarios: &[String],
    controllers: &[String],
) -> Vec<ComparisonRow> {
    let values = |s: &str, c: &str, mi: usize| -> &[f64] {
        groups
            .iter()
            .find(|g| g.scenario == s && g.controller == c)
            .and_then(|g| g.metrics.get(mi))
            .map_or(&[], |m| m.values.as_slice())
    };
    let mut jobs = Vec::new();
    for s in scenarios {
        for mi in 0..METRICS.len() {
            for (i, a) in controllers.iter().enumerate() {
                for b in &controllers[i + 1..] {
                    jobs.push((s, mi, a, b));
                }
            }
        }
    }
    par_map(&jobs, |&(s, mi, a, b)| {
        let m = &METRICS[mi];
        let seed = derived_seed(plan.batch_seed, &["compare", s, m.key, a, b]);
        let config = BootstrapConfig::with_seed(seed);
        let comparison = hilrig_stats::compare(values(s, a, mi), values(s, b, mi), &config);
        let (comparison, sentence) = match comparison {
            Ok(c) => (Some(c), String::new()),
            Err(e) => (
                None,
                format!("{a} and {b}, {} in {s}: not compared ({e}).", m.label),
            ),
        };
        ComparisonRow {
            scenario: s.clone(),
            metric: m.key,
            a: a.clone(),
            b: b.clone(),
            comparison,
            p_holm: None,
            verdict: None,
            sentence,
        }
    })
}

/// Holm across every comparison of the report, on the Mann–Whitney p (what the verdict uses):
/// each compared row gets its adjusted p, its verdict and its sentence.
fn holm_verdicts(rows: &mut [ComparisonRow]) {
    let raw_p: Vec<(usize, f64)> = rows
        .iter()
        .enumerate()
        .filter_map(|(i, r)| {
            r.comparison
                .as_ref()
                .map(|c| (i, c.mann_whitney.p_two_sided))
        })
        .collect();
    let ps: Vec<f64> = raw_p.iter().map(|(_, p)| *p).collect();
    let Ok(adjusted) = hilrig_stats::holm(&ps) else {
        return;
    };
    for ((i, _), p) in raw_p.iter().zip(adjusted) {
        let Some(row) = rows.get_mut(*i) else {
            continue;
        };
        let Some(c) = &row.comparison else { continue };
        let m = METRICS
            .iter()
            .find(|m| m.key == row.metric)
            .unwrap_or(&METRICS[0]);
        let labels = Labels {
            a: &row.a,
            b: &row.b,
            metric: m.label,
            scenario: &row.scenario,
            unit: m.unit,
        };
        row.sentence = hilrig_stats::describe_comparison(&labels, c, p);
        row.verdict = Some(hilrig_stats::verdict(c, p, hilrig_stats::ALPHA));
        row.p_holm = Some(p);
    }
}

/// A trial of the batch as the report lists it.
fn trial_entry(t: &BatchTrial, mcap_href: &dyn Fn(&str) -> Option<String>) -> TrialEntry {
    TrialEntry {
        trial_id: t.trial_id.clone(),
        slot: t.slot,
        attempt: t.attempt,
        controller: t.controller.clone(),
        scenario: t.scenario.clone(),
        seed: t.seed,
        repeat: t.repeat,
        status: t.status.unwrap_or(CatalogStatus::Queued),
        abort_reason: t.abort_reason.clone(),
        metrics: t
            .report
            .as_ref()
            .map(|r| {
                METRICS
                    .iter()
                    .filter_map(|m| m.of(r).map(|v| (m.key, v)))
                    .collect()
            })
            .unwrap_or_default(),
        mcap: mcap_href(&t.trial_id),
        mcap_api: format!("/api/trials/{}/mcap", t.trial_id),
        worker: t.worker.clone(),
    }
}

#[cfg(test)]
#[path = "report_tests.rs"]
mod tests;
