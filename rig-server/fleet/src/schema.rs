//! The fleet catalog's tables, as numbered migrations applied in order.
//!
//! `hilrig_schema(version)` holds how many have been applied. [`migrate`] takes a transaction
//! and an advisory lock first, so two rigs starting against a fresh database at once apply each
//! migration once; a database whose version is newer than this build is refused, never
//! written. A migration is never edited once released: a change is a new one, and
//! `tests/fleet_db/fleet_schema.rs` upgrades a database written by the previous schema.
//!
//! - `fleet_batches`: one row per batch, with its resolved plan and attempt limit.
//! - `fleet_slots`: one row per planned trial: its configuration and the board class that may
//!   fly it.
//! - `fleet_attempts`: one row per attempt, written `queued` with its trial id before anyone
//!   flies it; then the worker that holds or held it, its lease, its outcome and report. The
//!   queued attempts are the queue. `(batch_id, slot, attempt)` is unique, so a slot never gets
//!   two attempts of the same number.
//! - `fleet_workers` (version 2): the workers, their board, tags and last heartbeat.
//! - `fleet_estop`, `fleet_estop_acks` (version 3): the fleet's emergency stop, for all workers
//!   or one, and what each worker last acknowledged.

use crate::{Db, FleetError};

/// Every migration, in order; the schema's version is how many of them ran.
pub const MIGRATIONS: &[&str] = &[
    // 1: batches, slots, attempts.
    "CREATE TABLE fleet_batches (
        batch_id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        board TEXT NOT NULL,
        plan_json TEXT NOT NULL,
        created_ms BIGINT NOT NULL,
        max_attempts INTEGER NOT NULL CHECK (max_attempts >= 1)
    );
    CREATE TABLE fleet_slots (
        batch_id TEXT NOT NULL REFERENCES fleet_batches (batch_id),
        slot INTEGER NOT NULL,
        controller TEXT NOT NULL,
        scenario TEXT NOT NULL,
        seed BIGINT NOT NULL,
        repeat INTEGER NOT NULL,
        config_json TEXT NOT NULL,
        board_class TEXT NOT NULL,
        PRIMARY KEY (batch_id, slot)
    );
    CREATE TABLE fleet_attempts (
        trial_id TEXT PRIMARY KEY,
        batch_id TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        status TEXT NOT NULL
            CHECK (status IN ('queued', 'running', 'completed', 'crashed', 'aborted')),
        -- The slot's, copied so that a claim reads one index and no join.
        board_class TEXT NOT NULL,
        worker TEXT,
        lease_until TIMESTAMPTZ,
        abort_code TEXT,
        abort_reason TEXT,
        report_json TEXT,
        started_ms BIGINT,
        finished_ms BIGINT,
        UNIQUE (batch_id, slot, attempt),
        FOREIGN KEY (batch_id, slot) REFERENCES fleet_slots (batch_id, slot),
        CHECK (status = 'queued' OR worker IS NOT NULL)
    );
    CREATE INDEX fleet_attempts_queued ON fleet_attempts (batch_id, slot) WHERE status = 'queued';
    CREATE INDEX fleet_attempts_running ON fleet_attempts (lease_until) WHERE status = 'running';",
    // 2: the workers, and where each attempt's archive went.
    "CREATE TABLE fleet_workers (
        name TEXT PRIMARY KEY,
        board TEXT NOT NULL,
        tags TEXT NOT NULL DEFAULT '',
        slots INTEGER NOT NULL,
        host TEXT NOT NULL,
        pid INTEGER NOT NULL,
        started_ms BIGINT NOT NULL,
        heartbeat TIMESTAMPTZ NOT NULL,
        state TEXT NOT NULL CHECK (state IN ('up', 'stopped'))
    );
    ALTER TABLE fleet_attempts ADD COLUMN mcap TEXT;",
    // 3: the fleet's emergency stop, for every worker ('*') or one, and each worker's
    // acknowledgement of the latest change it saw.
    "CREATE SEQUENCE fleet_estop_seq;
    CREATE TABLE fleet_estop (
        scope TEXT PRIMARY KEY,
        latched BOOLEAN NOT NULL,
        changed_by TEXT NOT NULL,
        note TEXT NOT NULL DEFAULT '',
        seq BIGINT NOT NULL,
        changed_at TIMESTAMPTZ NOT NULL
    );
    CREATE TABLE fleet_estop_acks (
        worker TEXT PRIMARY KEY,
        seq BIGINT NOT NULL,
        latched BOOLEAN NOT NULL,
        acked_at TIMESTAMPTZ NOT NULL
    );",
];

/// Arbitrary, fixed: the advisory lock that serialises migrations across rigs.
const MIGRATION_LOCK: i64 = 0x6869_6c72_6967;

/// The schema's version (0: never migrated).
pub fn version(db: &mut Db) -> Result<i32, FleetError> {
    db.run(|c| {
        let exists: bool = c
            .query_one("SELECT to_regclass('hilrig_schema') IS NOT NULL", &[])?
            .get(0);
        if !exists {
            return Ok(0);
        }
        Ok(c.query_opt("SELECT version FROM hilrig_schema", &[])?
            .map_or(0, |r| r.get(0)))
    })
}

/// Apply the migrations up to `upto` (all of them: [`MIGRATIONS`]`.len()`) in one
/// transaction. Returns the version reached.
pub fn migrate(db: &mut Db, upto: usize) -> Result<i32, FleetError> {
    let known = MIGRATIONS.len() as i32;
    let upto = upto.min(MIGRATIONS.len()) as i32;
    let url = db.url().to_string();
    let outcome = db.run(|c| {
        let mut tx = c.transaction()?;
        tx.query_one("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])?;
        tx.batch_execute("CREATE TABLE IF NOT EXISTS hilrig_schema (version INTEGER NOT NULL)")?;
        let found: i32 = tx
            .query_opt("SELECT version FROM hilrig_schema", &[])?
            .map_or(0, |r| r.get(0));
        if found > known {
            return Ok(Err(found));
        }
        for m in MIGRATIONS.iter().take(upto as usize).skip(found as usize) {
            tx.batch_execute(m)?;
        }
        let reached = upto.max(found);
        tx.execute("DELETE FROM hilrig_schema", &[])?;
        tx.execute(
            "INSERT INTO hilrig_schema (version) VALUES ($1)",
            &[&reached],
        )?;
        tx.commit()?;
        Ok(Ok(reached))
    })?;
    outcome.map_err(|found| FleetError::SchemaTooNew { url, found, known })
}
