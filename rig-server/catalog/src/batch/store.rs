//! Batches in the catalog. The catalog's `batches` and `trials` tables hold the batch and its
//! queued trials; two tables of this module add the plan's slots and which trial is which
//! attempt at which slot:
//!
//! - `batch_slots(batch_id, slot, controller, scenario, seed, repeat, config_json)`: the plan,
//!   expanded; written once, in one transaction.
//! - `batch_attempts(trial_id, batch_id, slot, attempt)`: written *before* the trial is queued,
//!   with the trial id chosen up front, so a `kill -9` between the two leaves an attempt whose
//!   trial is missing, and the resume queues it under that same id: no slot is queued twice.
//!
//! A slot is done when one of its attempts completed or crashed. An attempt that was aborted
//! (the rig was killed mid-trial, or the run stopped) is kept, with its partial MCAP, and on
//! resume the slot gets a new attempt, at most [`MAX_ATTEMPTS`] in all.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::catalog::{Catalog, CatalogStatus, NewTrial, now_ms};
use crate::db::{DbError, Row, params};
use rig_core::config::TrialConfig;
use rig_core::engine::TrialReport;
use rig_host::trial::TrialOutcome;

use super::BatchError;
use super::plan::{Plan, Slot};
pub use super::status::{BatchStatus, summarize_status};

/// Attempts per slot before an aborted slot is left aborted (a board that cannot fly a trial
/// should not be retried all night).
pub const MAX_ATTEMPTS: u32 = 3;

/// Why a trial of a batch was marked aborted at a resume.
pub const INTERRUPTED: &str = "interrupted: the batch runner stopped while the trial was running";

/// One attempt at a slot, with what the catalog knows of its trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BatchTrial {
    /// Trial id (and MCAP file stem).
    pub trial_id: String,
    /// Slot in the plan.
    pub slot: u32,
    /// Attempt at that slot (1-based).
    pub attempt: u32,
    /// Controller label.
    pub controller: String,
    /// Scenario label.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Repeat (0-based).
    pub repeat: u32,
    /// Catalog status; `None`: the attempt was recorded but its trial never queued.
    pub status: Option<CatalogStatus>,
    /// Why it was aborted.
    pub abort_reason: Option<String>,
    /// Metrics, once finished.
    pub report: Option<TrialReport>,
    /// Started, ms since the Unix epoch.
    pub started_ms: Option<i64>,
    /// Finished, ms since the Unix epoch.
    pub finished_ms: Option<i64>,
    /// The fleet worker that flew it (`None` on a single rig).
    pub worker: Option<String>,
}

/// The catalog opened for batches.
pub struct BatchStore {
    catalog: Catalog,
    data_dir: PathBuf,
}

fn enqueue(
    catalog: &Catalog,
    batch_id: &str,
    trial_id: &str,
    config: &TrialConfig,
) -> Result<(), BatchError> {
    let spec = config
        .check()
        .map_err(|e| BatchError::Json(format!("slot configuration of trial {trial_id}: {e}")))?;
    catalog.enqueue(&NewTrial {
        id: trial_id,
        config,
        spec: &spec,
        batch_id: Some(batch_id),
    })?;
    Ok(())
}

fn config_json(c: &TrialConfig) -> Result<String, BatchError> {
    serde_json::to_string(c).map_err(|e| BatchError::Json(e.to_string()))
}

impl BatchStore {
    /// Open `data_dir/catalog.sqlite` (creating it).
    pub fn open(data_dir: &Path) -> Result<Self, BatchError> {
        std::fs::create_dir_all(data_dir).map_err(|e| BatchError::io(data_dir, e))?;
        let catalog = Catalog::open(data_dir)?;
        Ok(Self::with_catalog(catalog, data_dir))
    }

    /// Batches in `catalog` (either backend), their archives under `data_dir/trials`.
    pub fn with_catalog(catalog: Catalog, data_dir: &Path) -> Self {
        Self {
            catalog,
            data_dir: data_dir.to_path_buf(),
        }
    }

    /// The data directory.
    pub fn data_dir(&self) -> &Path {
        &self.data_dir
    }

    /// Where the trials' MCAP files go (the server's `mcap_dir` too).
    pub fn mcap_dir(&self) -> PathBuf {
        self.data_dir.join("trials")
    }

    /// The catalog.
    pub fn catalog(&self) -> &Catalog {
        &self.catalog
    }

    fn sql(&self, source: DbError) -> BatchError {
        BatchError::Catalog(self.catalog.err(source))
    }

    fn query(&self, sql: &str, params: &[crate::db::Value]) -> Result<Vec<Row>, BatchError> {
        self.catalog
            .db()
            .query(sql, params)
            .map_err(|e| self.sql(e))
    }

    /// Column 0 of every row, as text.
    fn first_column(
        &self,
        sql: &str,
        params: &[crate::db::Value],
    ) -> Result<Vec<String>, BatchError> {
        self.query(sql, params)?
            .iter()
            .map(|r| r.get(0).map_err(|e| self.sql(e)))
            .collect()
    }

    /// Record a new batch, its slots and its queued trials; returns the batch id.
    pub fn create(&mut self, plan: &Plan) -> Result<String, BatchError> {
        let slots = plan.expand()?;
        if let Some(class) = &plan.worker_class {
            return Err(BatchError::Plan(super::PlanErrors(vec![
                rig_core::config::FieldError {
                    field: "worker_class".into(),
                    message: format!(
                        "{class:?} names a class of fleet workers; this rig flies its own board \
                         ({}): queue the plan for a fleet (`rig-server batch PLAN --on-fleet`), \
                         or drop worker_class",
                        plan.board
                    ),
                },
            ])));
        }
        let plan = plan.resolved();
        let id = new_batch_id();
        let json = serde_json::to_string(&plan).map_err(|e| BatchError::Json(e.to_string()))?;
        self.catalog.create_batch(&id, &plan.name, &json)?;
        self.write_slots(&id, &slots)?;
        self.queue_missing(&id)?;
        Ok(id)
    }

    /// The plan a batch was created with.
    pub fn plan(&self, batch_id: &str) -> Result<Plan, BatchError> {
        let json = self
            .first_column(
                "SELECT config_json FROM batches WHERE id = ?1",
                params![batch_id],
            )?
            .into_iter()
            .next()
            .ok_or_else(|| BatchError::NotFound(batch_id.into()))?;
        serde_json::from_str(&json)
            .map_err(|e| BatchError::Json(format!("plan of batch {batch_id}: {e}")))
    }

    /// The newest batch created from exactly this plan that still has work to do.
    pub fn unfinished_with_plan(&self, plan: &Plan) -> Result<Option<String>, BatchError> {
        let json =
            serde_json::to_string(&plan.resolved()).map_err(|e| BatchError::Json(e.to_string()))?;
        let ids = self.first_column(
            "SELECT id FROM batches WHERE config_json = ?1 ORDER BY created_ms DESC",
            params![json],
        )?;
        for id in ids {
            let s = self.status(&id)?;
            if s.done < s.total {
                return Ok(Some(id));
            }
        }
        Ok(None)
    }

    fn write_slots(&mut self, batch_id: &str, slots: &[Slot]) -> Result<(), BatchError> {
        let rows: Vec<(&Slot, String)> = slots
            .iter()
            .map(|s| config_json(&s.config).map(|j| (s, j)))
            .collect::<Result<_, _>>()?;
        const INSERT: &str = "INSERT INTO batch_slots (batch_id, slot, controller, scenario, \
            seed, repeat, config_json) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) ON CONFLICT DO NOTHING";
        self.catalog
            .in_transaction(|catalog| -> Result<(), BatchError> {
                for (s, json) in &rows {
                    // Signed 64-bit on both backends; the seed's bit pattern round-trips.
                    let values = params![
                        batch_id,
                        s.index,
                        s.controller.as_str(),
                        s.scenario.as_str(),
                        s.seed as i64,
                        s.repeat,
                        json.as_str()
                    ];
                    catalog
                        .db()
                        .execute(INSERT, values)
                        .map_err(|e| BatchError::Catalog(catalog.err(e)))?;
                }
                Ok(())
            })
    }

    /// Make the batch runnable again after whatever stopped it: trials of this batch left
    /// `running` are marked aborted (the caller holds the batch's [`super::runner::BatchLock`],
    /// so nobody is flying them), and every slot without a result gets a queued attempt.
    /// Returns the ids of the trials it marked aborted.
    pub fn resume(&mut self, batch_id: &str) -> Result<Vec<String>, BatchError> {
        let plan = self.plan(batch_id)?;
        let n_slots: i64 = self
            .query(
                "SELECT COUNT(*) FROM batch_slots WHERE batch_id = ?1",
                params![batch_id],
            )?
            .first()
            .map_or(Ok(0), |r| r.get(0))
            .map_err(|e| self.sql(e))?;
        if n_slots == 0 {
            // Killed between creating the batch and writing its slots.
            let slots = plan.expand()?;
            self.write_slots(batch_id, &slots)?;
        }
        let code = rig_core::abort::AbortCode::Interrupted.name();
        let interrupted = self.first_column(
            "UPDATE trials SET status = 'aborted', abort_reason = ?2, finished_ms = ?3,
             abort_code = ?4 WHERE batch_id = ?1 AND status = 'running' RETURNING id",
            params![batch_id, INTERRUPTED, now_ms(), code],
        )?;
        self.queue_missing(batch_id)?;
        Ok(interrupted)
    }

    /// Queue an attempt for every slot that has no result, nothing queued or flying, and
    /// attempts left; and queue attempts recorded without their trial.
    fn queue_missing(&mut self, batch_id: &str) -> Result<(), BatchError> {
        let slots = self.slot_configs(batch_id)?;
        let mut by_slot: BTreeMap<u32, Vec<BatchTrial>> = BTreeMap::new();
        for t in self.trials(batch_id)? {
            by_slot.entry(t.slot).or_default().push(t);
        }
        // One transaction on the catalog's connection for every attempt and trial row.
        let catalog = &self.catalog;
        catalog.in_transaction(|catalog| -> Result<(), BatchError> {
            for (slot, config) in slots {
                let attempts = by_slot.remove(&slot).unwrap_or_default();
                for orphan in attempts.iter().filter(|t| t.status.is_none()) {
                    enqueue(catalog, batch_id, &orphan.trial_id, &config)?;
                }
                let has_result_or_pending = attempts.iter().any(|t| {
                    matches!(
                        t.status,
                        None | Some(
                            CatalogStatus::Completed
                                | CatalogStatus::Crashed
                                | CatalogStatus::Queued
                                | CatalogStatus::Running
                        )
                    )
                });
                let next = attempts.iter().map(|t| t.attempt).max().unwrap_or(0) + 1;
                if !has_result_or_pending && next <= MAX_ATTEMPTS {
                    let trial_id = rig_host::trial::new_trial_id();
                    catalog.record_attempt(&trial_id, batch_id, slot, next)?;
                    enqueue(catalog, batch_id, &trial_id, &config)?;
                }
            }
            Ok(())
        })
    }

    fn slot_configs(&self, batch_id: &str) -> Result<Vec<(u32, TrialConfig)>, BatchError> {
        let raw: Vec<(u32, String)> = self
            .query(
                "SELECT slot, config_json FROM batch_slots WHERE batch_id = ?1 ORDER BY slot",
                params![batch_id],
            )?
            .iter()
            .map(|r| Ok((r.get(0)?, r.get(1)?)))
            .collect::<Result<_, DbError>>()
            .map_err(|e| self.sql(e))?;
        raw.into_iter()
            .map(|(slot, json)| {
                serde_json::from_str(&json)
                    .map(|c| (slot, c))
                    .map_err(|e| BatchError::Json(format!("slot {slot} of batch {batch_id}: {e}")))
            })
            .collect()
    }

    /// Take the oldest queued trial of this batch and mark it running (atomic, so two runners,
    /// or a runner and the server's worker, never take the same trial).
    pub fn claim_next(&self, batch_id: &str) -> Result<Option<(String, TrialConfig)>, BatchError> {
        let row: Option<(String, String)> = self
            .query(
                "UPDATE trials SET status = 'running', started_ms = ?1 WHERE id =
                 (SELECT id FROM trials WHERE status = 'queued' AND batch_id = ?2
                  ORDER BY created_ms, seq LIMIT 1)
                 RETURNING id, config_json",
                params![now_ms(), batch_id],
            )?
            .first()
            .map(|r| Ok((r.get(0)?, r.get(1)?)))
            .transpose()
            .map_err(|e: DbError| self.sql(e))?;
        row.map(|(id, json)| {
            serde_json::from_str(&json)
                .map(|c| (id.clone(), c))
                .map_err(|e| BatchError::Json(format!("configuration of trial {id}: {e}")))
        })
        .transpose()
    }

    /// Record how a trial ended.
    pub fn finish(&self, outcome: &TrialOutcome) -> Result<(), BatchError> {
        Ok(self.catalog.finish(outcome)?)
    }

    /// Mark a trial aborted (it failed before producing a report).
    pub fn abort(&self, trial_id: &str, abort: &rig_core::abort::Abort) -> Result<(), BatchError> {
        self.catalog.abort(trial_id, abort)?;
        Ok(())
    }

    /// Every attempt of a batch, in slot then attempt order.
    pub fn trials(&self, batch_id: &str) -> Result<Vec<BatchTrial>, BatchError> {
        let rows: Vec<AttemptRow> = self
            .query(
                "SELECT a.trial_id, a.slot, a.attempt, s.controller, s.scenario, s.seed, s.repeat,
                        t.status, t.abort_reason, t.report_json, t.started_ms, t.finished_ms
                 FROM batch_attempts a
                 JOIN batch_slots s ON s.batch_id = a.batch_id AND s.slot = a.slot
                 LEFT JOIN trials t ON t.id = a.trial_id
                 WHERE a.batch_id = ?1 ORDER BY a.slot, a.attempt",
                params![batch_id],
            )?
            .iter()
            .map(AttemptRow::read)
            .collect::<Result<_, _>>()
            .map_err(|e| self.sql(e))?;
        rows.into_iter().map(AttemptRow::parse).collect()
    }

    /// The trial id of every attempt of a batch.
    pub fn attempt_ids(&self, batch_id: &str) -> Result<Vec<String>, BatchError> {
        self.first_column(
            "SELECT trial_id FROM batch_attempts WHERE batch_id = ?1 ORDER BY slot, attempt",
            params![batch_id],
        )
    }

    /// Ids of every batch, newest first.
    pub fn batch_ids(&self) -> Result<Vec<String>, BatchError> {
        self.first_column(
            "SELECT id FROM batches ORDER BY created_ms DESC, seq DESC",
            &[],
        )
    }

    /// Progress of a batch.
    pub fn status(&self, batch_id: &str) -> Result<BatchStatus, BatchError> {
        let (name, created_ms): (String, i64) = self
            .query(
                "SELECT name, created_ms FROM batches WHERE id = ?1",
                params![batch_id],
            )?
            .first()
            .map(|r| Ok((r.get(0)?, r.get(1)?)))
            .transpose()
            .map_err(|e: DbError| self.sql(e))?
            .ok_or_else(|| BatchError::NotFound(batch_id.into()))?;
        let plan = self.plan(batch_id)?;
        let total = plan
            .seeds
            .len()
            .saturating_mul(u64::from(plan.repeats))
            .saturating_mul(plan.controllers.len() as u64)
            .saturating_mul(plan.scenarios.len() as u64);
        let trials = self.trials(batch_id)?;
        Ok(summarize_status(
            batch_id,
            name,
            plan.board,
            created_ms,
            total,
            &trials,
            now_ms(),
        ))
    }
}

/// A fresh batch id: sortable by time, safe in paths and URLs.
pub fn new_batch_id() -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let rand: u32 = rand::random();
    format!("b{}-{:08x}", now.as_secs(), rand)
}

/// One attempt as the query reads it, before its report is parsed.
struct AttemptRow {
    trial_id: String,
    slot: u32,
    attempt: u32,
    controller: String,
    scenario: String,
    seed: i64,
    repeat: u32,
    status: Option<String>,
    abort_reason: Option<String>,
    report_json: Option<String>,
    started_ms: Option<i64>,
    finished_ms: Option<i64>,
}

impl AttemptRow {
    fn read(r: &Row) -> Result<Self, DbError> {
        Ok(Self {
            trial_id: r.get(0)?,
            slot: r.get(1)?,
            attempt: r.get(2)?,
            controller: r.get(3)?,
            scenario: r.get(4)?,
            seed: r.get(5)?,
            repeat: r.get(6)?,
            status: r.get(7)?,
            abort_reason: r.get(8)?,
            report_json: r.get(9)?,
            started_ms: r.get(10)?,
            finished_ms: r.get(11)?,
        })
    }

    fn parse(self) -> Result<BatchTrial, BatchError> {
        let report = match &self.report_json {
            Some(j) => Some(serde_json::from_str(j).map_err(|e| {
                BatchError::Json(format!("report of trial {}: {e}", self.trial_id))
            })?),
            None => None,
        };
        Ok(BatchTrial {
            status: self
                .status
                .as_deref()
                .map(|s| CatalogStatus::from_name(s).unwrap_or(CatalogStatus::Aborted)),
            trial_id: self.trial_id,
            slot: self.slot,
            attempt: self.attempt,
            controller: self.controller,
            scenario: self.scenario,
            seed: self.seed as u64,
            repeat: self.repeat,
            abort_reason: self.abort_reason,
            report,
            started_ms: self.started_ms,
            finished_ms: self.finished_ms,
            worker: None,
        })
    }
}

#[cfg(test)]
#[path = "store_tests.rs"]
mod tests;
