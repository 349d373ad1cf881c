//! The catalog's tables, as numbered migrations applied in order, the same text on both
//! backends (the dialect both read alike: [`crate::db`]). A migration is never changed in
//! meaning once released; a change is a new one. The schema's version is how many have run:
//! SQLite keeps it in `PRAGMA user_version` (as every catalog file has since the first
//! release), PostgreSQL in the table `rig_catalog_schema`, written in the same transaction as
//! the migrations, under an advisory lock so two processes starting at once apply each one once.
//!
//! - `trials`: every trial, its configuration, status, times, metrics and the board's `Hello`;
//!   the queue is its `queued` rows, in `created_ms, seq` order.
//! - `batches`: a batch's name and resolved plan.
//! - `estop` (version 2): the emergency-stop latch, one row.
//! - `batch_slots`, `batch_attempts` (version 3): a batch's expanded plan and which trial is
//!   which attempt at which slot (`batch::store`); `trials.seq` and `batches.seq`, the order of
//!   rows made in the same millisecond (the queue's order), where SQLite's `rowid` served.
//!
//! Versions 1 and 2 were first written with SQLite's own spellings (`INTEGER`, `REAL`) and an
//! unquoted `by`; they are spelled here so PostgreSQL reads them alike (`BIGINT` and `DOUBLE
//! PRECISION` are SQLite's INTEGER and REAL affinities, `"by"` is the same column), so a SQLite
//! file of either spelling has the same schema. The upgrade test starts from the earlier
//! spelling, verbatim.

use crate::db::{Db, DbError, Dialect, params};

/// Every migration, in order.
pub const MIGRATIONS: &[&str] = &[
    // 1: trials and batches.
    "CREATE TABLE batches (
        id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        created_ms BIGINT NOT NULL,
        config_json TEXT NOT NULL DEFAULT '{}'
    );
    CREATE TABLE trials (
        id TEXT PRIMARY KEY,
        batch_id TEXT REFERENCES batches(id),
        status TEXT NOT NULL,
        abort_reason TEXT,
        config_json TEXT NOT NULL,
        board TEXT NOT NULL,
        controller TEXT NOT NULL,
        scenario TEXT NOT NULL,
        seed BIGINT NOT NULL,
        rate_hz DOUBLE PRECISION NOT NULL,
        duration_s DOUBLE PRECISION NOT NULL,
        created_ms BIGINT NOT NULL,
        started_ms BIGINT,
        finished_ms BIGINT,
        report_json TEXT,
        hello_json TEXT,
        mcap TEXT,
        peak_error_deg DOUBLE PRECISION,
        settle_time_s DOUBLE PRECISION,
        rms_error_deg DOUBLE PRECISION,
        deadline_misses BIGINT
    );
    CREATE INDEX trials_status ON trials(status, created_ms);
    CREATE INDEX trials_created ON trials(created_ms);
    CREATE INDEX trials_batch ON trials(batch_id);",
    // 2: typed abort reasons; the emergency-stop latch, one row, kept across restarts.
    "ALTER TABLE trials ADD COLUMN abort_code TEXT;
    CREATE TABLE estop (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        latched INTEGER NOT NULL,
        changed_ms BIGINT NOT NULL,
        \"by\" TEXT NOT NULL,
        note TEXT NOT NULL
    );
    INSERT INTO estop (id, latched, changed_ms, \"by\", note) VALUES (1, 0, 0, '', '');",
    // 3: the batch tables (a SQLite catalog of an earlier release may have them already: its
    // batch store created them beside the migrations), and the queue's order within a
    // millisecond, numbered for the trials already there in the order they were created.
    "CREATE TABLE IF NOT EXISTS batch_slots (
        batch_id TEXT NOT NULL,
        slot INTEGER NOT NULL,
        controller TEXT NOT NULL,
        scenario TEXT NOT NULL,
        seed BIGINT NOT NULL,
        repeat INTEGER NOT NULL,
        config_json TEXT NOT NULL,
        PRIMARY KEY (batch_id, slot)
    );
    CREATE TABLE IF NOT EXISTS batch_attempts (
        trial_id TEXT PRIMARY KEY,
        batch_id TEXT NOT NULL,
        slot INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        UNIQUE (batch_id, slot, attempt)
    );
    CREATE INDEX IF NOT EXISTS batch_attempts_slot ON batch_attempts(batch_id, slot);
    ALTER TABLE trials ADD COLUMN seq BIGINT;
    UPDATE trials SET seq = numbered.n
        FROM (SELECT id, ROW_NUMBER() OVER (ORDER BY created_ms, id) AS n FROM trials) AS numbered
        WHERE trials.id = numbered.id;
    CREATE INDEX trials_seq ON trials(seq);
    CREATE INDEX trials_queue ON trials(status, created_ms, seq);
    ALTER TABLE batches ADD COLUMN seq BIGINT;
    UPDATE batches SET seq = numbered.n
        FROM (SELECT id, ROW_NUMBER() OVER (ORDER BY created_ms, id) AS n FROM batches) AS numbered
        WHERE batches.id = numbered.id;
    CREATE INDEX batches_seq ON batches(seq);",
];

/// Arbitrary, fixed: the advisory lock that serialises the catalog's migrations on PostgreSQL
/// (the fleet's queue has its own).
const MIGRATION_LOCK: i64 = 0x6869_6c72_6963;

/// Why the schema could not be brought up to date.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    /// The backend failed.
    #[error(transparent)]
    Db(#[from] DbError),
    /// Written by a newer rig-server: left alone.
    #[error("has schema version {found}; this rig-server knows up to {known}")]
    TooNew {
        /// The version found.
        found: i64,
        /// The newest this build knows.
        known: usize,
    },
}

/// The schema's version: how many migrations have run (0: none).
pub fn version(db: &Db) -> Result<i64, DbError> {
    match db.dialect() {
        Dialect::Sqlite => Ok(db
            .query_opt("PRAGMA user_version", &[])?
            .map_or(Ok(0), |r| r.get(0))?),
        Dialect::Postgres => {
            let exists: bool = db
                .query_opt(
                    "SELECT (to_regclass('rig_catalog_schema') IS NOT NULL)::int",
                    &[],
                )?
                .map_or(Ok(false), |r| r.get(0))?;
            if !exists {
                return Ok(0);
            }
            let v: Option<i64> = db
                .query_opt("SELECT version FROM rig_catalog_schema", &[])?
                .map(|r| r.get(0))
                .transpose()?;
            Ok(v.unwrap_or(0))
        }
    }
}

/// Record that `v` migrations have run (for the migration runner and the backends' tests).
pub fn set_version(db: &Db, v: usize) -> Result<(), DbError> {
    match db.dialect() {
        // A pragma takes no parameters; `v` is a count of this build's migrations.
        Dialect::Sqlite => db.batch(&format!("PRAGMA user_version = {v}")),
        Dialect::Postgres => {
            db.execute("DELETE FROM rig_catalog_schema", &[])?;
            db.execute(
                "INSERT INTO rig_catalog_schema (version) VALUES (?1)",
                params![v as i64],
            )?;
            Ok(())
        }
    }
}

/// Apply the first `upto` migrations that have not run (all: [`MIGRATIONS`]`.len()`), in one
/// transaction; refuse a schema newer than this build and change nothing. Returns the version.
pub fn migrate(db: &Db, upto: usize) -> Result<i64, SchemaError> {
    let upto = upto.min(MIGRATIONS.len());
    db.transaction(|db| {
        if db.dialect() == Dialect::Postgres {
            db.execute("SELECT pg_advisory_xact_lock(?1)", params![MIGRATION_LOCK])?;
            db.batch("CREATE TABLE IF NOT EXISTS rig_catalog_schema (version BIGINT NOT NULL)")?;
        }
        let found = version(db)?;
        let applied = usize::try_from(found)
            .ok()
            .filter(|&n| n <= MIGRATIONS.len())
            .ok_or(SchemaError::TooNew {
                found,
                known: MIGRATIONS.len(),
            })?;
        if applied >= upto {
            return Ok(found);
        }
        for m in &MIGRATIONS[applied..upto] {
            db.batch(m)?;
        }
        set_version(db, upto)?;
        Ok(upto as i64)
    })
}
