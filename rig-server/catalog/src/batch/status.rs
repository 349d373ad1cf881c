//! Progress of a batch: slot outcomes counted from its attempts, and an ETA from the pace so far.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::catalog::CatalogStatus;

use super::store::BatchTrial;

/// Progress of a batch (`GET /api/batches/{id}`, the CLI's last line).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BatchStatus {
    /// Batch id.
    pub batch_id: String,
    /// Plan name.
    pub name: String,
    /// Board.
    pub board: String,
    /// Created, ms since the Unix epoch.
    pub created_ms: i64,
    /// Planned trials (slots).
    pub total: u64,
    /// Slots finished: completed + crashed + aborted.
    pub done: u64,
    /// Slots whose trial ran to its end.
    pub completed: u64,
    /// Slots whose vehicle crashed.
    pub crashed: u64,
    /// Slots whose every attempt was aborted.
    pub aborted: u64,
    /// Slots queued or flying.
    pub pending: u64,
    /// Crashed + aborted.
    pub failures: u64,
    /// Aborted attempts that were flown again.
    pub reruns: u64,
    /// Estimated seconds to finish, from the pace so far; `None` before the first trial or
    /// when nothing is pending.
    pub eta_s: Option<f64>,
}

/// Slot outcomes as counted, by [`summarize_status`] here or by a database's aggregate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlotCounts {
    /// Planned slots.
    pub total: u64,
    /// Slots with a completed attempt.
    pub completed: u64,
    /// Slots with a crashed attempt and no completed one.
    pub crashed: u64,
    /// Slots whose every attempt was aborted, none pending.
    pub aborted: u64,
    /// Aborted attempts that were flown again.
    pub reruns: u64,
    /// When the first attempt started, ms since the Unix epoch.
    pub first_start_ms: Option<i64>,
    /// Attempts that finished (any outcome).
    pub finished: u64,
}

impl BatchStatus {
    /// The status from the counts: done, pending, failures and the ETA derived (the ETA from
    /// the pace so far: finished attempts over the wall time since the first one started,
    /// parallel runs included, since the window covers them all).
    pub fn from_counts(
        batch_id: &str,
        name: String,
        board: String,
        created_ms: i64,
        c: SlotCounts,
        now_ms: i64,
    ) -> Self {
        let done = c.completed + c.crashed + c.aborted;
        let pending = c.total.saturating_sub(done);
        let eta_s = match c.first_start_ms {
            Some(t0) if c.finished > 0 && pending > 0 => {
                let elapsed_s = (now_ms - t0).max(1) as f64 / 1000.0;
                Some(pending as f64 * elapsed_s / c.finished as f64)
            }
            _ => None,
        };
        Self {
            batch_id: batch_id.into(),
            name,
            board,
            created_ms,
            total: c.total,
            done,
            completed: c.completed,
            crashed: c.crashed,
            aborted: c.aborted,
            pending,
            failures: c.crashed + c.aborted,
            reruns: c.reruns,
            eta_s,
        }
    }
}

/// Slot outcomes from the attempts (pure, so the counting is tested without SQLite).
pub fn summarize_status(
    batch_id: &str,
    name: String,
    board: String,
    created_ms: i64,
    total: u64,
    trials: &[BatchTrial],
    now_ms: i64,
) -> BatchStatus {
    let mut by_slot: BTreeMap<u32, Vec<&BatchTrial>> = BTreeMap::new();
    for t in trials {
        by_slot.entry(t.slot).or_default().push(t);
    }
    let (mut completed, mut crashed, mut aborted, mut reruns) = (0, 0, 0, 0);
    for attempts in by_slot.values() {
        let has = |s: CatalogStatus| attempts.iter().any(|t| t.status == Some(s));
        let n_aborted = attempts
            .iter()
            .filter(|t| t.status == Some(CatalogStatus::Aborted))
            .count() as u64;
        if has(CatalogStatus::Completed) {
            completed += 1;
            reruns += n_aborted;
        } else if has(CatalogStatus::Crashed) {
            crashed += 1;
            reruns += n_aborted;
        } else if has(CatalogStatus::Queued)
            || has(CatalogStatus::Running)
            || attempts.iter().any(|t| t.status.is_none())
        {
            reruns += n_aborted;
        } else if n_aborted > 0 {
            aborted += 1;
            reruns += n_aborted - 1;
        }
    }
    let counts = SlotCounts {
        total,
        completed,
        crashed,
        aborted,
        reruns,
        first_start_ms: trials.iter().filter_map(|t| t.started_ms).min(),
        finished: trials.iter().filter(|t| t.finished_ms.is_some()).count() as u64,
    };
    BatchStatus::from_counts(batch_id, name, board, created_ms, counts, now_ms)
}
