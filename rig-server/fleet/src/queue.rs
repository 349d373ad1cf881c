//! The fleet's queue: batches written as queued attempts, claimed by workers under a lease,
//! finished fenced by that claim, and read back as the single rig's batch status and report.
//!
//! The rules that keep every trial counted once:
//! - an attempt is claimed by one worker: `FOR UPDATE SKIP LOCKED` on the oldest queued attempt
//!   of a class the worker flies, in the transaction that marks it `running` under the worker's
//!   name with a lease;
//! - a result is written only while the attempt is still `running` under that worker's name, so
//!   a worker whose lease lapsed (and whose attempt was marked aborted and queued again) cannot
//!   write over the attempt that replaced it: its result is discarded and it says so;
//! - an attempt ends once: `completed` or `crashed` ends its slot; `aborted` queues the slot's
//!   next attempt under a new trial id, up to the batch's limit.

use std::time::Duration;

use postgres::Transaction;

use rig_catalog::batch::status::SlotCounts;
use rig_catalog::batch::store::new_batch_id;
use rig_catalog::batch::{BatchStatus, BatchTrial, Plan};
use rig_catalog::catalog::{CatalogStatus, now_ms};
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::{BoardSpec, TrialConfig};
use rig_host::trial::{TrialOutcome, new_trial_id};

use crate::{Db, FleetError, WORK_CHANNEL};

/// A batch as the fleet holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FleetBatch {
    /// Batch id.
    pub batch_id: String,
    /// Plan name.
    pub name: String,
    /// The plan's board.
    pub board: String,
    /// Created, ms since the Unix epoch.
    pub created_ms: i64,
}

/// An attempt a worker holds.
#[derive(Debug, Clone)]
pub struct Claim {
    /// The attempt's trial id (and MCAP stem).
    pub trial_id: String,
    /// Its batch.
    pub batch_id: String,
    /// Slot in the plan.
    pub slot: u32,
    /// Attempt at the slot (1-based).
    pub attempt: u32,
    /// What to fly.
    pub config: TrialConfig,
    /// The class it was claimed under: its board's, or the plan's `worker_class`.
    pub class: String,
}

/// The class of worker that may fly a trial on `board`: `in-process`, `virtual` and `qemu`
/// (the shipped image) are started by any worker that names that board; any other board is
/// flown only by a worker whose `--board` is exactly it.
pub fn board_class(board: &BoardSpec) -> String {
    match board {
        BoardSpec::InProcess => "in-process".into(),
        BoardSpec::Virtual => "virtual".into(),
        BoardSpec::Qemu => "qemu".into(),
        other => other.to_string(),
    }
}

fn json<T: serde::Serialize>(v: &T) -> Result<String, FleetError> {
    serde_json::to_string(v).map_err(|e| FleetError::Json(e.to_string()))
}

/// Queue `plan` for the fleet: its batch, its slots and each slot's first attempt, in one
/// transaction, then a `NOTIFY` that wakes idle workers. Returns the batch id.
pub fn create_batch(db: &mut Db, plan: &Plan, max_attempts: u32) -> Result<String, FleetError> {
    let slots = plan
        .expand()
        .map_err(rig_catalog::batch::BatchError::from)?;
    let resolved = plan.resolved();
    let plan_json = json(&resolved)?;
    let batch_id = new_batch_id();
    let mut cols = SlotColumns::default();
    for s in &slots {
        let board = s.config.check().map_err(|e| {
            FleetError::Json(format!("slot {} of the plan does not check: {e}", s.index))
        })?;
        cols.slot.push(s.index as i32);
        cols.controller.push(s.controller.clone());
        cols.scenario.push(s.scenario.clone());
        // BIGINT is signed; the seed's bit pattern round-trips.
        cols.seed.push(s.seed as i64);
        cols.repeat.push(s.repeat as i32);
        cols.config.push(json(&s.config)?);
        cols.class.push(match &plan.worker_class {
            Some(class) => class.clone(),
            None => board_class(&board.board),
        });
        cols.trial.push(new_trial_id());
    }
    let max = i32::try_from(max_attempts.max(1)).unwrap_or(i32::MAX);
    // What the batch flies on, as its status and report say it.
    let board = match &plan.worker_class {
        Some(class) => format!("workers tagged {class}"),
        None => resolved.board.clone(),
    };
    db.run(|c| {
        let mut tx = c.transaction()?;
        tx.execute(
            "INSERT INTO fleet_batches (batch_id, name, board, plan_json, created_ms, max_attempts)
             VALUES ($1, $2, $3, $4, $5, $6)",
            &[
                &batch_id,
                &resolved.name,
                &board,
                &plan_json,
                &now_ms(),
                &max,
            ],
        )?;
        cols.insert(&mut tx, &batch_id)?;
        tx.batch_execute(&format!("NOTIFY {WORK_CHANNEL}"))?;
        tx.commit()?;
        // Fresh statistics, or the planner takes a big new batch for a few rows and sorts
        // every queued attempt on each claim (8 ms instead of 0.3 ms at 2,000 attempts).
        c.batch_execute("ANALYZE fleet_slots, fleet_attempts")
    })?;
    Ok(batch_id)
}

/// A plan's slots as columns, for one `INSERT … SELECT FROM unnest(…)` per table.
#[derive(Default)]
struct SlotColumns {
    slot: Vec<i32>,
    controller: Vec<String>,
    scenario: Vec<String>,
    seed: Vec<i64>,
    repeat: Vec<i32>,
    config: Vec<String>,
    class: Vec<String>,
    trial: Vec<String>,
}

impl SlotColumns {
    fn insert(&self, tx: &mut Transaction<'_>, batch_id: &str) -> Result<(), postgres::Error> {
        tx.execute(
            "INSERT INTO fleet_slots (batch_id, slot, controller, scenario, seed, repeat,
                                      config_json, board_class)
             SELECT $1, * FROM unnest($2::int[], $3::text[], $4::text[], $5::bigint[],
                                      $6::int[], $7::text[], $8::text[])",
            &[
                &batch_id,
                &self.slot,
                &self.controller,
                &self.scenario,
                &self.seed,
                &self.repeat,
                &self.config,
                &self.class,
            ],
        )?;
        tx.execute(
            "INSERT INTO fleet_attempts (trial_id, batch_id, slot, attempt, status, board_class)
             SELECT t, $1, s, 1, 'queued', c FROM unnest($2::text[], $3::int[], $4::text[])
                 AS u(t, s, c)",
            &[&batch_id, &self.trial, &self.slot, &self.class],
        )?;
        Ok(())
    }
}

fn lease_s(lease: Duration) -> f64 {
    lease.as_secs_f64().max(0.001)
}

/// Claim the oldest queued attempt of a class in `classes` for `worker`, under a lease of
/// `lease`; `None` when there is none.
pub fn claim(
    db: &mut Db,
    worker: &str,
    classes: &[String],
    lease: Duration,
) -> Result<Option<Claim>, FleetError> {
    let secs = lease_s(lease);
    let row = db.run(|c| {
        c.query_opt(
            "UPDATE fleet_attempts a
             SET status = 'running', worker = $2, started_ms = $3,
                 lease_until = now() + make_interval(secs => $4)
             FROM fleet_slots s
             WHERE s.batch_id = a.batch_id AND s.slot = a.slot AND a.status = 'queued' AND a.trial_id = (
                 SELECT q.trial_id FROM fleet_attempts q
                 WHERE q.status = 'queued' AND q.board_class = ANY($1)
                 ORDER BY q.batch_id, q.slot
                 LIMIT 1 FOR UPDATE SKIP LOCKED)
             RETURNING a.trial_id, a.batch_id, a.slot, a.attempt, s.config_json, a.board_class",
            &[&classes, &worker, &now_ms(), &secs],
        )
    })?;
    let Some(row) = row else { return Ok(None) };
    let trial_id: String = row.get(0);
    let config_json: String = row.get(4);
    let config = serde_json::from_str(&config_json)
        .map_err(|e| FleetError::Json(format!("configuration of trial {trial_id}: {e}")))?;
    Ok(Some(Claim {
        trial_id,
        batch_id: row.get(1),
        slot: row.get::<_, i32>(2) as u32,
        attempt: row.get::<_, i32>(3) as u32,
        config,
        class: row.get(5),
    }))
}

/// Renew every lease `worker` holds, and its heartbeat; the number of attempts renewed.
pub fn renew(db: &mut Db, worker: &str, lease: Duration) -> Result<u64, FleetError> {
    let secs = lease_s(lease);
    db.run(|c| {
        c.execute(
            "UPDATE fleet_workers SET heartbeat = now() WHERE name = $1",
            &[&worker],
        )?;
        c.execute(
            "UPDATE fleet_attempts SET lease_until = now() + make_interval(secs => $2)
             WHERE worker = $1 AND status = 'running'",
            &[&worker, &secs],
        )
    })
}

/// Queue the slot's next attempt after attempt `attempt` was aborted, unless the batch's
/// limit is reached. Returns whether it queued one.
fn queue_next(
    tx: &mut Transaction<'_>,
    batch_id: &str,
    slot: i32,
    attempt: i32,
) -> Result<bool, postgres::Error> {
    let n = tx.execute(
        "INSERT INTO fleet_attempts (trial_id, batch_id, slot, attempt, status, board_class)
         SELECT $1, $2, $3, $4 + 1, 'queued', s.board_class
         FROM fleet_batches b JOIN fleet_slots s ON s.batch_id = b.batch_id AND s.slot = $3
         WHERE b.batch_id = $2 AND b.max_attempts > $4
         ON CONFLICT (batch_id, slot, attempt) DO NOTHING",
        &[&new_trial_id(), &batch_id, &slot, &attempt],
    )?;
    if n > 0 {
        tx.batch_execute(&format!("NOTIFY {WORK_CHANNEL}"))?;
    }
    Ok(n > 0)
}

/// Mark aborted every running attempt whose lease has lapsed, queueing each slot's next
/// attempt; the trial ids it marked. Any worker and the batch's watcher call it.
pub fn reap(db: &mut Db) -> Result<Vec<String>, FleetError> {
    db.run(|c| {
        let mut tx = c.transaction()?;
        let lost = tx.query(
            "UPDATE fleet_attempts SET status = 'aborted', abort_code = $1, finished_ms = $2,
                 abort_reason = 'lease lost: worker ' || worker || ' stopped renewing its claim '
                     || '(killed, powered off, or cut off from the catalog)'
             WHERE status = 'running' AND lease_until < now()
             RETURNING trial_id, batch_id, slot, attempt",
            &[&AbortCode::LeaseLost.name(), &now_ms()],
        )?;
        let mut ids = Vec::with_capacity(lost.len());
        for r in &lost {
            let batch_id: String = r.get(1);
            queue_next(&mut tx, &batch_id, r.get(2), r.get(3))?;
            ids.push(r.get(0));
        }
        tx.commit()?;
        Ok(ids)
    })
}

/// How a claimed attempt ended: its outcome, or why it could not be flown.
pub type Flown<'a> = Result<&'a TrialOutcome, &'a Abort>;

/// Write how `claim` ended and where its archive is, if `worker` still holds it; false when it
/// does not (its lease lapsed and the attempt was given to another): the result is then
/// discarded.
pub fn finish(
    db: &mut Db,
    worker: &str,
    claim: &Claim,
    flown: Flown<'_>,
    archive: Option<&str>,
) -> Result<bool, FleetError> {
    let (status, code, reason, report, mcap) = match flown {
        Ok(o) => (
            CatalogStatus::from(o.report.status),
            o.report.abort_code.map(AbortCode::name),
            o.report.abort_reason.clone(),
            Some(json(&o.report)?),
            archive.map(str::to_string),
        ),
        Err(a) => (
            CatalogStatus::Aborted,
            Some(a.code.name()),
            Some(a.message.clone()),
            None,
            None,
        ),
    };
    let status = status.name();
    db.run(|c| {
        let mut tx = c.transaction()?;
        let held = tx.query_opt(
            "UPDATE fleet_attempts SET status = $3, abort_code = $4, abort_reason = $5,
                 report_json = $6, mcap = $7, finished_ms = $8, lease_until = NULL
             WHERE trial_id = $1 AND worker = $2 AND status = 'running'
             RETURNING slot, attempt",
            &[
                &claim.trial_id,
                &worker,
                &status,
                &code,
                &reason,
                &report,
                &mcap,
                &now_ms(),
            ],
        )?;
        let Some(row) = held else { return Ok(false) };
        if status == CatalogStatus::Aborted.name() {
            queue_next(&mut tx, &claim.batch_id, row.get(0), row.get(1))?;
        }
        tx.commit()?;
        Ok(true)
    })
}

/// The batch, or [`FleetError::NotFound`].
pub fn batch(db: &mut Db, batch_id: &str) -> Result<FleetBatch, FleetError> {
    let row = db.run(|c| {
        c.query_opt(
            "SELECT name, board, created_ms FROM fleet_batches WHERE batch_id = $1",
            &[&batch_id],
        )
    })?;
    let row = row.ok_or_else(|| FleetError::NotFound(batch_id.into()))?;
    Ok(FleetBatch {
        batch_id: batch_id.into(),
        name: row.get(0),
        board: row.get(1),
        created_ms: row.get(2),
    })
}

/// The plan the batch was queued with.
pub fn plan(db: &mut Db, batch_id: &str) -> Result<Plan, FleetError> {
    let row = db.run(|c| {
        c.query_opt(
            "SELECT plan_json FROM fleet_batches WHERE batch_id = $1",
            &[&batch_id],
        )
    })?;
    let json: String = row
        .ok_or_else(|| FleetError::NotFound(batch_id.into()))?
        .get(0);
    serde_json::from_str(&json).map_err(|e| FleetError::Json(format!("plan of {batch_id}: {e}")))
}

/// Every attempt of the batch, in slot then attempt order, as a single rig lists them.
pub fn trials(db: &mut Db, batch_id: &str) -> Result<Vec<BatchTrial>, FleetError> {
    attempts(db, batch_id, true)
}

/// The attempts, with their reports or without (progress needs only their states).
fn attempts(
    db: &mut Db,
    batch_id: &str,
    with_reports: bool,
) -> Result<Vec<BatchTrial>, FleetError> {
    let rows = db.run(|c| {
        c.query(
            "SELECT a.trial_id, a.slot, a.attempt, s.controller, s.scenario, s.seed, s.repeat,
                    a.status, a.abort_reason, CASE WHEN $2 THEN a.report_json END,
                    a.started_ms, a.finished_ms, a.worker
             FROM fleet_attempts a
             JOIN fleet_slots s ON s.batch_id = a.batch_id AND s.slot = a.slot
             WHERE a.batch_id = $1 ORDER BY a.slot, a.attempt",
            &[&batch_id, &with_reports],
        )
    })?;
    rows.iter().map(attempt_of).collect()
}

fn attempt_of(r: &postgres::Row) -> Result<BatchTrial, FleetError> {
    let trial_id: String = r.get(0);
    let report = r
        .get::<_, Option<String>>(9)
        .map(|j| serde_json::from_str(&j))
        .transpose()
        .map_err(|e| FleetError::Json(format!("report of trial {trial_id}: {e}")))?;
    let status: String = r.get(7);
    Ok(BatchTrial {
        slot: r.get::<_, i32>(1) as u32,
        attempt: r.get::<_, i32>(2) as u32,
        controller: r.get(3),
        scenario: r.get(4),
        seed: r.get::<_, i64>(5) as u64,
        repeat: r.get::<_, i32>(6) as u32,
        status: Some(CatalogStatus::from_name(&status).unwrap_or(CatalogStatus::Aborted)),
        abort_reason: r.get(8),
        report,
        started_ms: r.get(10),
        finished_ms: r.get(11),
        worker: r.get(12),
        trial_id,
    })
}

/// Progress of the batch, counted as a single rig counts it.
pub fn status(db: &mut Db, batch_id: &str) -> Result<BatchStatus, FleetError> {
    let b = batch(db, batch_id)?;
    let total: i64 = db
        .run(|c| {
            c.query_one(
                "SELECT COUNT(*) FROM fleet_slots WHERE batch_id = $1",
                &[&batch_id],
            )
        })?
        .get(0);
    let trials = attempts(db, batch_id, false)?;
    Ok(rig_catalog::batch::store::summarize_status(
        batch_id,
        b.name,
        b.board,
        b.created_ms,
        total.max(0) as u64,
        &trials,
        now_ms(),
    ))
}

/// [`status`] counted by the database: one aggregate row however large the batch, for the
/// follower's polls. The rules are [`summarize_status`](rig_catalog::batch::store::summarize_status)'s
/// (a slot is completed, else crashed, else pending while an attempt is queued or flying, else
/// aborted; reruns are the aborted attempts beyond each aborted slot's last), and a test holds
/// the two equal.
pub fn progress(db: &mut Db, batch_id: &str) -> Result<BatchStatus, FleetError> {
    let b = batch(db, batch_id)?;
    let row = db.run(|c| {
        c.query_one(
            "WITH per_slot AS (
                 SELECT s.slot,
                        COALESCE(bool_or(a.status = 'completed'), false) AS completed,
                        COALESCE(bool_or(a.status = 'crashed'), false) AS crashed,
                        COALESCE(bool_or(a.status IN ('queued', 'running')), false) AS pending,
                        count(a.trial_id) FILTER (WHERE a.status = 'aborted') AS aborted
                 FROM fleet_slots s
                 LEFT JOIN fleet_attempts a ON a.batch_id = s.batch_id AND a.slot = s.slot
                 WHERE s.batch_id = $1 GROUP BY s.slot)
             SELECT count(*),
                    count(*) FILTER (WHERE completed),
                    count(*) FILTER (WHERE NOT completed AND crashed),
                    count(*) FILTER (WHERE NOT completed AND NOT crashed AND NOT pending
                                     AND aborted > 0),
                    COALESCE(sum(CASE WHEN NOT completed AND NOT crashed AND NOT pending
                                      AND aborted > 0 THEN aborted - 1 ELSE aborted END), 0)::bigint,
                    (SELECT min(started_ms) FROM fleet_attempts WHERE batch_id = $1),
                    (SELECT count(finished_ms) FROM fleet_attempts WHERE batch_id = $1)
             FROM per_slot",
            &[&batch_id],
        )
    })?;
    let count = |i: usize| row.get::<_, i64>(i).max(0) as u64;
    let counts = SlotCounts {
        total: count(0),
        completed: count(1),
        crashed: count(2),
        aborted: count(3),
        reruns: count(4),
        first_start_ms: row.get(5),
        finished: count(6),
    };
    Ok(BatchStatus::from_counts(
        batch_id,
        b.name,
        b.board,
        b.created_ms,
        counts,
        now_ms(),
    ))
}
