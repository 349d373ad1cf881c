//! The trial catalog: one SQLite file beside the trials' MCAP files. It holds every trial's
//! configuration, status, times, metrics and the board's `Hello`, and it *is* the queue: a trial
//! is `queued` until the worker takes it, so a restart resumes what was waiting.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OptionalExtension, params};
use serde::{Deserialize, Serialize};

use rig_core::abort::{Abort, AbortCode};
use rig_core::config::TrialConfig;
use rig_core::engine::{TrialReport, TrialStatus};
use rig_host::trial::TrialOutcome;

mod latch;
mod row;

pub use latch::{EstopLatch, follow_latch};
use row::{ROW_COLUMNS, RawRow};

/// File name of the catalog inside the data directory.
pub const CATALOG_FILE: &str = "catalog.sqlite";

/// Numbered migrations; `PRAGMA user_version` is the count applied. Append, never edit.
const MIGRATIONS: &[&str] = &[
    // 1: trials and batches.
    "CREATE TABLE batches (
        id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        created_ms INTEGER NOT NULL,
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
        seed INTEGER NOT NULL,
        rate_hz REAL NOT NULL,
        duration_s REAL NOT NULL,
        created_ms INTEGER NOT NULL,
        started_ms INTEGER,
        finished_ms INTEGER,
        report_json TEXT,
        hello_json TEXT,
        mcap TEXT,
        peak_error_deg REAL,
        settle_time_s REAL,
        rms_error_deg REAL,
        deadline_misses INTEGER
    );
    CREATE INDEX trials_status ON trials(status, created_ms);
    CREATE INDEX trials_created ON trials(created_ms);
    CREATE INDEX trials_batch ON trials(batch_id);",
    // 2: typed abort reasons; the emergency-stop latch, one row, kept across restarts.
    "ALTER TABLE trials ADD COLUMN abort_code TEXT;
    CREATE TABLE estop (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        latched INTEGER NOT NULL,
        changed_ms INTEGER NOT NULL,
        by TEXT NOT NULL,
        note TEXT NOT NULL
    );
    INSERT INTO estop (id, latched, changed_ms, by, note) VALUES (1, 0, 0, '', '');",
];

/// A catalog error.
#[derive(Debug, thiserror::Error)]
pub enum CatalogError {
    /// SQLite failed.
    #[error("trial catalog {path}: {source}")]
    Sqlite {
        /// The catalog file.
        path: PathBuf,
        /// What SQLite said.
        source: rusqlite::Error,
    },
    /// The file was written by a newer rig-server.
    #[error("trial catalog {path} has schema version {found}; this rig-server knows up to {known}")]
    TooNew {
        /// The catalog file.
        path: PathBuf,
        /// Its `user_version`.
        found: i64,
        /// The newest this build knows.
        known: usize,
    },
    /// A thread watching the catalog could not be started.
    #[error("starting a thread to watch the catalog: {0}")]
    Thread(std::io::Error),
    /// A stored JSON column did not parse.
    #[error("trial catalog {path}: column {column} of trial {id}: {source}")]
    BadJson {
        /// The catalog file.
        path: PathBuf,
        /// The trial.
        id: String,
        /// The column.
        column: &'static str,
        /// The parse error.
        source: serde_json::Error,
    },
}

/// Where a trial is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum CatalogStatus {
    /// Waiting for the board.
    Queued,
    /// Flying.
    Running,
    /// Ran to its end.
    Completed,
    /// The vehicle crashed.
    Crashed,
    /// Stopped early or never flown.
    Aborted,
}

impl CatalogStatus {
    /// Every status.
    pub const ALL: [CatalogStatus; 5] = [
        Self::Queued,
        Self::Running,
        Self::Completed,
        Self::Crashed,
        Self::Aborted,
    ];

    /// Lower-case name (the column value and the API's).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Completed => "completed",
            Self::Crashed => "crashed",
            Self::Aborted => "aborted",
        }
    }

    /// Inverse of [`CatalogStatus::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// Whether the trial will not change any more.
    pub const fn is_final(self) -> bool {
        matches!(self, Self::Completed | Self::Crashed | Self::Aborted)
    }
}

impl From<TrialStatus> for CatalogStatus {
    fn from(s: TrialStatus) -> Self {
        match s {
            TrialStatus::Completed => Self::Completed,
            TrialStatus::Crashed => Self::Crashed,
            TrialStatus::Aborted => Self::Aborted,
        }
    }
}

/// One trial as the catalog holds it (and the API returns it).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TrialRow {
    /// Trial id.
    pub id: String,
    /// Batch it belongs to.
    pub batch_id: Option<String>,
    /// Status.
    pub status: CatalogStatus,
    /// Why it was aborted, for people.
    pub abort_reason: Option<String>,
    /// Why it was aborted, for programs (`emergency_stop`, `board_silent`, ...).
    pub abort_code: Option<AbortCode>,
    /// The configuration as submitted.
    pub config: TrialConfig,
    /// Board name (`virtual`, `serial:/dev/ttyACM0@921600`, ...).
    pub board: String,
    /// Controller name.
    pub controller: String,
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Planned length, s.
    pub duration_s: f64,
    /// Queued at, ms since the Unix epoch.
    pub created_ms: i64,
    /// Started at, ms since the Unix epoch.
    pub started_ms: Option<i64>,
    /// Finished at, ms since the Unix epoch.
    pub finished_ms: Option<i64>,
    /// Metrics, once finished (the fields of `rig-server trial --json`).
    #[schema(value_type = Option<Object>)]
    pub report: Option<TrialReport>,
    /// Whether an MCAP file was written.
    pub has_mcap: bool,
}

/// What a new trial is.
#[derive(Debug, Clone)]
pub struct NewTrial<'a> {
    /// Its id ([`rig_host::trial::new_trial_id`]).
    pub id: &'a str,
    /// The configuration as submitted (re-checked when it runs).
    pub config: &'a TrialConfig,
    /// The checked spec, for the summary columns.
    pub spec: &'a rig_core::config::TrialSpec,
    /// Batch.
    pub batch_id: Option<&'a str>,
}

/// A filter for [`Catalog::list`]; `None` matches anything.
#[derive(Debug, Clone, Default, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrialFilter {
    /// Status.
    pub status: Option<CatalogStatus>,
    /// Controller name.
    pub controller: Option<String>,
    /// Scenario name.
    pub scenario: Option<String>,
    /// Board name.
    pub board: Option<String>,
    /// Batch id.
    pub batch_id: Option<String>,
    /// At most this many, newest first (default 100, at most 1000).
    pub limit: Option<u32>,
    /// Skip this many.
    pub offset: Option<u32>,
}

/// The open catalog.
pub struct Catalog {
    conn: Connection,
    path: PathBuf,
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    i64::try_from(d.as_millis()).unwrap_or(i64::MAX)
}

impl Catalog {
    /// Open (or create) `dir/catalog.sqlite` and bring its schema up to date.
    pub fn open(dir: &Path) -> Result<Self, CatalogError> {
        let path = dir.join(CATALOG_FILE);
        let err = |source| CatalogError::Sqlite {
            path: path.clone(),
            source,
        };
        let conn = Connection::open(&path).map_err(err)?;
        // WAL lets a batch tool read while the server writes; the busy timeout covers the rest.
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(err)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(err)?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(err)?;
        let mut c = Self { conn, path };
        c.migrate()?;
        Ok(c)
    }

    /// The catalog file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn sql(&self, source: rusqlite::Error) -> CatalogError {
        CatalogError::Sqlite {
            path: self.path.clone(),
            source,
        }
    }

    /// The schema version (number of migrations applied).
    pub fn schema_version(&self) -> Result<i64, CatalogError> {
        self.conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(|e| self.sql(e))
    }

    fn migrate(&mut self) -> Result<(), CatalogError> {
        let found = self.schema_version()?;
        let Ok(applied) = usize::try_from(found) else {
            return Err(CatalogError::TooNew {
                path: self.path.clone(),
                found,
                known: MIGRATIONS.len(),
            });
        };
        if applied > MIGRATIONS.len() {
            return Err(CatalogError::TooNew {
                path: self.path.clone(),
                found,
                known: MIGRATIONS.len(),
            });
        }
        for (i, sql) in MIGRATIONS.iter().enumerate().skip(applied) {
            let path = self.path.clone();
            let err = |source| CatalogError::Sqlite {
                path: path.clone(),
                source,
            };
            let tx = self.conn.transaction().map_err(err)?;
            tx.execute_batch(sql).map_err(err)?;
            tx.pragma_update(None, "user_version", (i + 1) as i64)
                .map_err(err)?;
            tx.commit().map_err(err)?;
        }
        Ok(())
    }

    /// Trials left `running` by a rig-server that died are marked aborted; returns their ids.
    pub fn recover_unfinished(&self) -> Result<Vec<String>, CatalogError> {
        let ids: Vec<String> = {
            let mut st = self
                .conn
                .prepare("SELECT id FROM trials WHERE status = 'running' ORDER BY created_ms")
                .map_err(|e| self.sql(e))?;
            st.query_map([], |r| r.get(0))
                .and_then(Iterator::collect)
                .map_err(|e| self.sql(e))?
        };
        self.conn
            .execute(
                "UPDATE trials SET status = 'aborted', finished_ms = ?1,
                 abort_reason = 'rig-server stopped while the trial was running', abort_code = ?2
                 WHERE status = 'running'",
                params![now_ms(), AbortCode::Interrupted.name()],
            )
            .map_err(|e| self.sql(e))?;
        Ok(ids)
    }

    /// Queue a trial.
    pub fn enqueue(&self, t: &NewTrial<'_>) -> Result<(), CatalogError> {
        let config_json =
            serde_json::to_string(t.config).map_err(|source| CatalogError::BadJson {
                path: self.path.clone(),
                id: t.id.into(),
                column: "config_json",
                source,
            })?;
        self.conn
            .execute(
                "INSERT INTO trials (id, batch_id, status, config_json, board, controller, scenario,
                 seed, rate_hz, duration_s, created_ms) VALUES (?1, ?2, 'queued', ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
                params![
                    t.id,
                    t.batch_id,
                    config_json,
                    t.spec.board.to_string(),
                    t.spec.controller.name(),
                    t.spec.scenario_name,
                    // SQLite integers are signed; the bit pattern round-trips.
                    t.spec.seed as i64,
                    t.spec.rate_hz,
                    t.spec.duration_s,
                    now_ms(),
                ],
            )
            .map_err(|e| self.sql(e))?;
        Ok(())
    }

    /// Run `f` in one transaction on this connection: many inserts cost one commit (queuing
    /// ten thousand trials one commit each takes ~15 s of the catalog; in one, a fraction of a
    /// second). Rolled back if `f` fails.
    pub fn in_transaction<T, E: From<CatalogError>>(
        &self,
        f: impl FnOnce(&Self) -> Result<T, E>,
    ) -> Result<T, E> {
        let tx = self.conn.unchecked_transaction().map_err(|e| self.sql(e))?;
        let out = f(self)?;
        tx.commit().map_err(|e| self.sql(e))?;
        Ok(out)
    }

    /// Record attempt `attempt` of a batch's slot as trial `trial_id` (the batch tables live in
    /// the same file; see `batch::store`).
    pub fn record_attempt(
        &self,
        trial_id: &str,
        batch_id: &str,
        slot: u32,
        attempt: u32,
    ) -> Result<(), CatalogError> {
        self.conn
            .execute(
                "INSERT INTO batch_attempts (trial_id, batch_id, slot, attempt) VALUES (?1, ?2, ?3, ?4)",
                params![trial_id, batch_id, slot, attempt],
            )
            .map_err(|e| self.sql(e))?;
        Ok(())
    }

    /// Create a batch (for the batch runner; trials then name it in [`NewTrial::batch_id`]).
    pub fn create_batch(
        &self,
        id: &str,
        name: &str,
        config_json: &str,
    ) -> Result<(), CatalogError> {
        self.conn
            .execute(
                "INSERT INTO batches (id, name, created_ms, config_json) VALUES (?1, ?2, ?3, ?4)",
                params![id, name, now_ms(), config_json],
            )
            .map_err(|e| self.sql(e))?;
        Ok(())
    }

    /// Take the oldest queued trial that is either no batch's or one of `batches`' (those this
    /// process holds the lock of), and mark it running. Trials of a batch another process runs
    /// are that process's to fly.
    pub fn start_next(&self, batches: &[&str]) -> Result<Option<TrialRow>, CatalogError> {
        let owned = serde_json::json!(batches).to_string();
        let id: Option<String> = self
            .conn
            .query_row(
                "UPDATE trials SET status = 'running', started_ms = ?1 WHERE id =
                 (SELECT id FROM trials WHERE status = 'queued'
                  AND (batch_id IS NULL OR batch_id IN (SELECT value FROM json_each(?2)))
                  ORDER BY created_ms, rowid LIMIT 1)
                 RETURNING id",
                params![now_ms(), owned],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.sql(e))?;
        match id {
            Some(id) => self.get(&id),
            None => Ok(None),
        }
    }

    /// Record how a trial ended.
    pub fn finish(&self, outcome: &TrialOutcome) -> Result<(), CatalogError> {
        let r = &outcome.report;
        let bad = |column, source| CatalogError::BadJson {
            path: self.path.clone(),
            id: outcome.trial_id.clone(),
            column,
            source,
        };
        let report_json = serde_json::to_string(r).map_err(|e| bad("report_json", e))?;
        let hello_json = match &r.hello {
            Some(h) => Some(serde_json::to_string(h).map_err(|e| bad("hello_json", e))?),
            None => None,
        };
        let mcap = outcome
            .mcap
            .file_name()
            .map(|n| n.to_string_lossy().into_owned());
        self.conn
            .execute(
                "UPDATE trials SET status = ?2, abort_reason = ?3, finished_ms = ?4, report_json = ?5,
                 hello_json = ?6, mcap = ?7, peak_error_deg = ?8, settle_time_s = ?9,
                 rms_error_deg = ?10, deadline_misses = ?11, abort_code = ?12 WHERE id = ?1",
                params![
                    outcome.trial_id,
                    CatalogStatus::from(r.status).name(),
                    r.abort_reason,
                    now_ms(),
                    report_json,
                    hello_json,
                    mcap,
                    r.peak_error_deg,
                    r.settle_time_s,
                    r.rms_error_deg,
                    r.deadline_misses as i64,
                    r.abort_code.map(AbortCode::name),
                ],
            )
            .map_err(|e| self.sql(e))?;
        Ok(())
    }

    /// Mark a queued or running trial aborted (a run that failed before it produced a report,
    /// or a queued trial cancelled); false if it was neither.
    pub fn abort(&self, id: &str, abort: &Abort) -> Result<bool, CatalogError> {
        let n = self
            .conn
            .execute(
                "UPDATE trials SET status = 'aborted', abort_reason = ?2, abort_code = ?3,
                 finished_ms = ?4 WHERE id = ?1 AND status IN ('queued', 'running')",
                params![id, abort.message, abort.code.name(), now_ms()],
            )
            .map_err(|e| self.sql(e))?;
        Ok(n > 0)
    }

    /// Number of queued trials.
    pub fn queued(&self) -> Result<u64, CatalogError> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM trials WHERE status = 'queued'",
                [],
                |r| r.get::<_, i64>(0),
            )
            .map(|n| n.max(0) as u64)
            .map_err(|e| self.sql(e))
    }

    /// The newest finished trial that has a `Hello` (what the board said last).
    pub fn last_hello(&self) -> Result<Option<(String, serde_json::Value)>, CatalogError> {
        let row: Option<(String, String)> = self
            .conn
            .query_row(
                "SELECT board, hello_json FROM trials WHERE hello_json IS NOT NULL
                 ORDER BY finished_ms DESC LIMIT 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(|e| self.sql(e))?;
        Ok(row.and_then(|(b, h)| serde_json::from_str(&h).ok().map(|v| (b, v))))
    }

    /// One trial.
    pub fn get(&self, id: &str) -> Result<Option<TrialRow>, CatalogError> {
        let sql = format!("SELECT {ROW_COLUMNS} FROM trials WHERE id = ?1");
        let raw = self
            .conn
            .query_row(&sql, params![id], RawRow::read)
            .optional()
            .map_err(|e| self.sql(e))?;
        raw.map(|r| r.parse(&self.path)).transpose()
    }

    /// Trials matching `f`, newest first.
    pub fn list(&self, f: &TrialFilter) -> Result<Vec<TrialRow>, CatalogError> {
        let sql = format!(
            "SELECT {ROW_COLUMNS} FROM trials WHERE (?1 IS NULL OR status = ?1)
             AND (?2 IS NULL OR controller = ?2) AND (?3 IS NULL OR scenario = ?3)
             AND (?4 IS NULL OR board = ?4) AND (?5 IS NULL OR batch_id = ?5)
             ORDER BY created_ms DESC, rowid DESC LIMIT ?6 OFFSET ?7"
        );
        let mut st = self.conn.prepare(&sql).map_err(|e| self.sql(e))?;
        let raws: Vec<RawRow> = st
            .query_map(
                params![
                    f.status.map(CatalogStatus::name),
                    f.controller,
                    f.scenario,
                    f.board,
                    f.batch_id,
                    f.limit.unwrap_or(100).min(1000),
                    f.offset.unwrap_or(0),
                ],
                RawRow::read,
            )
            .and_then(Iterator::collect)
            .map_err(|e| self.sql(e))?;
        raws.into_iter().map(|r| r.parse(&self.path)).collect()
    }
}

#[cfg(test)]
mod tests {
    //! The SQLite catalog's migrations, as `rig-fleet`'s are tested on PostgreSQL: a fresh file,
    //! one written by the previous schema, a second open, and a file newer than this build.
    #![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

    use super::*;

    #[test]
    fn a_fresh_catalog_migrates_to_the_newest_schema_and_a_second_open_changes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let c = Catalog::open(dir.path()).unwrap();
        assert_eq!(c.schema_version().unwrap(), MIGRATIONS.len() as i64);
        assert!(!c.estop_latch().unwrap().latched);
        drop(c);
        let again = Catalog::open(dir.path()).unwrap();
        assert_eq!(again.schema_version().unwrap(), MIGRATIONS.len() as i64);
    }

    #[test]
    fn a_catalog_of_the_previous_schema_keeps_its_trials_through_the_upgrade() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CATALOG_FILE);
        let previous = MIGRATIONS.len() - 1;
        {
            let conn = Connection::open(&path).unwrap();
            for m in &MIGRATIONS[..previous] {
                conn.execute_batch(m).unwrap();
            }
            conn.pragma_update(None, "user_version", previous as i64)
                .unwrap();
            // A trial as the previous schema wrote it: finished, with its report.
            conn.execute(
                "INSERT INTO trials (id, status, abort_reason, config_json, board, controller,
                 scenario, seed, rate_hz, duration_s, created_ms, finished_ms)
                 VALUES ('t1', 'aborted', 'old reason', '{}', 'virtual', 'clf', 'paper-exp1',
                 -1, 1000.0, 2.0, 5, 6)",
                [],
            )
            .unwrap();
        }
        let c = Catalog::open(dir.path()).unwrap();
        assert_eq!(c.schema_version().unwrap(), MIGRATIONS.len() as i64);
        let (status, reason, seed, code): (String, String, i64, Option<String>) = c
            .conn
            .query_row(
                "SELECT status, abort_reason, seed, abort_code FROM trials WHERE id = 't1'",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
            )
            .unwrap();
        assert_eq!(
            (status.as_str(), reason.as_str(), seed as u64, code),
            ("aborted", "old reason", u64::MAX, None)
        );
        // What the upgrade added works: the latch is there, released.
        assert!(!c.estop_latch().unwrap().latched);
        c.set_estop_latch(true, "test", "after the upgrade")
            .unwrap();
        assert!(c.estop_latch().unwrap().latched);
    }

    #[test]
    fn a_catalog_newer_than_this_build_is_refused_and_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(CATALOG_FILE);
        {
            let conn = Connection::open(&path).unwrap();
            conn.pragma_update(None, "user_version", 99_i64).unwrap();
        }
        let e = Catalog::open(dir.path()).err().expect("refused");
        let text = e.to_string();
        assert!(
            text.contains("schema version 99") && text.contains(&MIGRATIONS.len().to_string()),
            "{text}"
        );
        let conn = Connection::open(&path).unwrap();
        let v: i64 = conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .unwrap();
        assert_eq!(v, 99);
        let tables: i64 = conn
            .query_row("SELECT COUNT(*) FROM sqlite_master", [], |r| r.get(0))
            .unwrap();
        assert_eq!(tables, 0, "nothing was written");
    }
}
