//! Which rig flew what, and whether it mattered: for a batch flown by a fleet, each worker's
//! count of trials and outcomes, and per scenario × controller × metric a Kruskal–Wallis test
//! across the workers (Holm-adjusted over all of them). On identical virtual boards the worker
//! should never matter; on a lab's benches a worker that does is a bench to look at before
//! believing a comparison between controllers.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::catalog::CatalogStatus;
use rig_core::engine::TrialReport;

use super::report::METRICS;
use super::store::BatchTrial;

/// One worker's share of the batch.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct WorkerRow {
    /// The worker.
    pub worker: String,
    /// Attempts it flew (any outcome).
    pub attempts: u64,
    /// Of which completed.
    pub completed: u64,
    /// Crashed.
    pub crashed: u64,
    /// Aborted (its own failures, its lease lost, an e-stop).
    pub aborted: u64,
}

/// Does the worker matter for one metric of one scenario × controller group?
#[derive(Debug, Clone, Serialize)]
pub struct WorkerEffect {
    /// Scenario label.
    pub scenario: String,
    /// Controller label.
    pub controller: String,
    /// Metric key.
    pub metric: &'static str,
    /// Workers with at least one result in the group.
    pub workers: usize,
    /// Kruskal–Wallis H.
    pub h: f64,
    /// Its p-value.
    pub p_value: f64,
    /// Holm-adjusted over every worker test of the report.
    pub p_holm: f64,
    /// One plain sentence.
    pub sentence: String,
}

/// Each worker's counts, by name; empty when no attempt names a worker (a single rig).
pub fn rows(attempts: &[BatchTrial]) -> Vec<WorkerRow> {
    let mut by: BTreeMap<&str, WorkerRow> = BTreeMap::new();
    for t in attempts {
        let Some(w) = t.worker.as_deref() else {
            continue;
        };
        let Some(status) = t.status.filter(|s| s.is_final()) else {
            continue;
        };
        let row = by.entry(w).or_insert_with(|| WorkerRow {
            worker: w.to_string(),
            attempts: 0,
            completed: 0,
            crashed: 0,
            aborted: 0,
        });
        row.attempts += 1;
        match status {
            CatalogStatus::Completed => row.completed += 1,
            CatalogStatus::Crashed => row.crashed += 1,
            _ => row.aborted += 1,
        }
    }
    by.into_values().collect()
}

/// The worker tests, for groups whose results come from two workers or more.
pub fn effects(
    results: &BTreeMap<u32, (&BatchTrial, &TrialReport)>,
    scenarios: &[String],
    controllers: &[String],
) -> Vec<WorkerEffect> {
    let mut out = Vec::new();
    for s in scenarios {
        for c in controllers {
            let mine: Vec<&(&BatchTrial, &TrialReport)> = results
                .values()
                .filter(|(t, _)| &t.scenario == s && &t.controller == c && t.worker.is_some())
                .collect();
            for m in &METRICS {
                let mut by: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
                for (t, r) in &mine {
                    if let (Some(w), Some(v)) = (t.worker.as_deref(), m.of(r)) {
                        by.entry(w).or_default().push(v);
                    }
                }
                if by.len() < 2 {
                    continue;
                }
                let groups: Vec<&[f64]> = by.values().map(Vec::as_slice).collect();
                let Ok(k) = hilrig_stats::kruskal_wallis(&groups) else {
                    continue;
                };
                out.push(WorkerEffect {
                    scenario: s.clone(),
                    controller: c.clone(),
                    metric: m.key,
                    workers: by.len(),
                    h: k.h,
                    p_value: k.p_value,
                    p_holm: k.p_value,
                    sentence: String::new(),
                });
            }
        }
    }
    adjust(&mut out);
    out
}

/// Holm over every worker test, then the sentences.
fn adjust(effects: &mut [WorkerEffect]) {
    let ps: Vec<f64> = effects.iter().map(|e| e.p_value).collect();
    if let Ok(adjusted) = hilrig_stats::holm(&ps) {
        for (e, p) in effects.iter_mut().zip(adjusted) {
            e.p_holm = p;
        }
    }
    for e in effects.iter_mut() {
        let label = METRICS
            .iter()
            .find(|m| m.key == e.metric)
            .map_or(e.metric, |m| m.label);
        let verdict = if e.p_holm < hilrig_stats::ALPHA {
            "differs between the rigs that flew it: look at those benches before trusting a \
             comparison of controllers on this metric"
        } else {
            "shows no difference between the rigs that flew it"
        };
        e.sentence = format!(
            "In {}, {}'s {label} {verdict} (Kruskal–Wallis over {} workers, H = {:.2}, \
             Holm-adjusted p = {:.3}).",
            e.scenario, e.controller, e.workers, e.h, e.p_holm
        );
    }
}
