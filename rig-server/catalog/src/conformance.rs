//! What every catalog backend must do, as checks a backend's tests call with a [`Backend`] of
//! their own: the SQLite file in this crate's tests, PostgreSQL in `rig-fleet`'s (which starts
//! a throwaway cluster). Each check panics, naming what differed, when the backend falls short.
//! Not for production code.
#![allow(clippy::unwrap_used, clippy::missing_panics_doc)] // checks: a failed unwrap fails them

use std::path::Path;

use crate::batch::{BatchStore, Plan};
use crate::catalog::{Catalog, CatalogError, CatalogStatus, NewTrial, TrialFilter};
use crate::db::{Db, params};
use crate::schema::{self, MIGRATIONS};
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::TrialConfig;

/// Empty databases to check, and the way back to the last one.
pub trait Backend {
    /// A connection to a new, empty database (or schema).
    fn empty(&mut self) -> Db;
    /// A second connection to the database the last [`Backend::empty`] made.
    fn reopen(&mut self) -> Db;
    /// Names of the tables in the last database, sorted.
    fn tables(&mut self) -> Vec<String>;
}

/// A trial's configuration as the previous release stored it: its schedule's times spelt
/// `_secs`.
const PREVIOUS_SPELLING: &str = r#"{"board": "in-process", "schedule": {"name": "custom",
    "onset_secs": 0.5, "duration_secs": 1.0, "hold_until_secs": 0.25, "events": [{"kind":
    "torque-pulse", "start_secs": 0.5, "duration_secs": 0.1, "torque_body_nm": [0.01, 0, 0]}]}}"#;

fn catalog(db: Db) -> Catalog {
    Catalog::from_db(db, "conformance").unwrap()
}

fn config() -> (TrialConfig, rig_core::config::TrialSpec) {
    let cfg = TrialConfig {
        board: Some("in-process".into()),
        duration_s: Some(0.2),
        seed: Some(u64::MAX),
        ..TrialConfig::default()
    };
    let spec = cfg.check().unwrap();
    (cfg, spec)
}

fn try_enqueue(c: &Catalog, id: &str, batch_id: Option<&str>) -> Result<(), CatalogError> {
    let (cfg, spec) = config();
    c.enqueue(&NewTrial {
        id,
        config: &cfg,
        spec: &spec,
        batch_id,
    })
}

fn enqueue(c: &Catalog, id: &str, batch_id: Option<&str>) {
    try_enqueue(c, id, batch_id).unwrap();
}

/// A fresh database migrates to the newest schema, with the latch released; opening it again
/// changes nothing.
pub fn a_fresh_catalog_migrates_and_a_second_open_changes_nothing(b: &mut dyn Backend) {
    let c = catalog(b.empty());
    assert_eq!(c.schema_version().unwrap(), MIGRATIONS.len() as i64);
    assert!(!c.estop_latch().unwrap().latched);
    let tables = b.tables();
    for t in [
        "batch_attempts",
        "batch_slots",
        "batches",
        "estop",
        "trials",
    ] {
        assert!(tables.iter().any(|x| x == t), "{t} missing from {tables:?}");
    }
    drop(c);
    let again = catalog(b.reopen());
    assert_eq!(again.schema_version().unwrap(), MIGRATIONS.len() as i64);
    assert_eq!(b.tables(), tables);
}

/// A database that `previous` (the schema before the newest migration, as the previous
/// release wrote it) made, with rows in it, is brought up to date and keeps them: a trial with
/// the largest seed, a batch with its slot and attempt, two queued trials of one millisecond
/// that leave the queue in the order they were written.
pub fn a_catalog_of_the_previous_schema_keeps_its_rows_through_the_upgrade(
    b: &mut dyn Backend,
    previous: &[&str],
) {
    let db = b.empty();
    for m in previous {
        db.batch(m).unwrap();
    }
    if db.dialect() == crate::db::Dialect::Postgres {
        db.batch("CREATE TABLE rig_catalog_schema (version BIGINT NOT NULL)")
            .unwrap();
    }
    schema::set_version(&db, previous.len()).unwrap();
    db.batch(
        "INSERT INTO batches (id, name, created_ms, config_json) VALUES ('b1', 'old', 4, '{}');
         INSERT INTO trials (id, status, abort_reason, config_json, board, controller, scenario,
             seed, rate_hz, duration_s, created_ms, finished_ms)
         VALUES ('t1', 'aborted', 'old reason', '{}', 'virtual', 'clf', 'paper-exp1',
             -1, 1000.0, 2.0, 5, 6);
         INSERT INTO trials (id, batch_id, status, config_json, board, controller, scenario,
             seed, rate_hz, duration_s, created_ms)
         VALUES ('t2-a', 'b1', 'queued', '{}', 'in-process', 'clf', 'paper-exp1', 1, 1000.0,
             0.2, 7);
         INSERT INTO trials (id, batch_id, status, config_json, board, controller, scenario,
             seed, rate_hz, duration_s, created_ms)
         VALUES ('t2-b', 'b1', 'queued', '{}', 'in-process', 'clf', 'paper-exp1', 2, 1000.0,
             0.2, 7);",
    )
    .unwrap();
    // A trial queued before the seconds fields were all spelt `_s`, with its schedule as the
    // previous release wrote it.
    db.execute(
        "UPDATE trials SET config_json = ?1 WHERE id = 't2-b'",
        crate::db::params![PREVIOUS_SPELLING],
    )
    .unwrap();
    let c = catalog(db);
    let schedule = c.get("t2-b").unwrap().unwrap().config.schedule.unwrap();
    assert_eq!(
        (schedule.onset_s, schedule.duration_s, schedule.hold_until_s),
        (0.5, 1.0, 0.25)
    );
    let events = serde_json::to_value(&schedule.events).unwrap();
    assert_eq!(
        (
            &events[0]["start_s"],
            &events[0]["duration_s"],
            events.as_array().map(Vec::len)
        ),
        (&serde_json::json!(0.5), &serde_json::json!(0.1), Some(1)),
        "{events}"
    );
    assert_eq!(c.schema_version().unwrap(), MIGRATIONS.len() as i64);
    let t1 = c.get("t1").unwrap().unwrap();
    assert_eq!(
        (
            t1.status,
            t1.abort_reason.as_deref(),
            t1.seed,
            t1.abort_code
        ),
        (CatalogStatus::Aborted, Some("old reason"), u64::MAX, None)
    );
    // Queued before the upgrade, flown in order after it; a trial queued now comes last.
    enqueue(&c, "t0-new", None);
    let order: Vec<String> = (0..3)
        .map(|_| c.start_next(&["b1"]).unwrap().unwrap().id)
        .collect();
    assert_eq!(order, ["t2-a", "t2-b", "t0-new"]);
    // What the upgrade added works: the latch, the batch tables.
    assert!(!c.estop_latch().unwrap().latched);
    assert!(
        c.set_estop_latch(true, "test", "after the upgrade")
            .unwrap()
            .latched
    );
    c.record_attempt("t2-a", "b1", 0, 1).unwrap();
}

/// A database whose schema is newer than this build is refused, and left as it was.
pub fn a_catalog_newer_than_this_build_is_refused_and_left_alone(b: &mut dyn Backend) {
    let db = b.empty();
    if db.dialect() == crate::db::Dialect::Postgres {
        db.batch("CREATE TABLE rig_catalog_schema (version BIGINT NOT NULL)")
            .unwrap();
    }
    schema::set_version(&db, 99).unwrap();
    let before = b.tables();
    let e = Catalog::from_db(db, "conformance").err().expect("refused");
    assert!(
        matches!(e, CatalogError::TooNew { found: 99, known, .. } if known == MIGRATIONS.len()),
        "{e}"
    );
    let text = e.to_string();
    assert!(text.contains("schema version 99"), "{text}");
    assert_eq!(b.tables(), before, "nothing was created");
    assert_eq!(schema::version(&b.reopen()).unwrap(), 99);
}

/// The queue, the rows and the latch: oldest first within what this process may fly, a
/// finished trial's report, filters, aborts, the trials a dead server left running, a latch
/// that outlives the connection.
pub fn the_queue_rows_and_latch_behave_alike(b: &mut dyn Backend) {
    let c = catalog(b.empty());
    c.create_batch("bx", "theirs", "{}").unwrap();
    c.in_transaction(|c| -> Result<(), CatalogError> {
        enqueue(c, "t-1", None);
        enqueue(c, "t-2", Some("bx"));
        enqueue(c, "t-3", None);
        Ok(())
    })
    .unwrap();
    assert_eq!(c.queued().unwrap(), 3);
    // A batch another process runs is not ours to fly.
    assert_eq!(c.start_next(&[]).unwrap().unwrap().id, "t-1");
    assert_eq!(c.start_next(&[]).unwrap().unwrap().id, "t-3");
    assert!(c.start_next(&[]).unwrap().is_none());
    let t2 = c.start_next(&["other", "bx"]).unwrap().unwrap();
    assert_eq!((t2.id.as_str(), t2.status), ("t-2", CatalogStatus::Running));
    assert_eq!(t2.seed, u64::MAX);
    assert_eq!(t2.batch_id.as_deref(), Some("bx"));
    // A failed transaction leaves nothing.
    let failed = c.in_transaction(|c| -> Result<(), CatalogError> {
        try_enqueue(c, "t-4", None)?;
        try_enqueue(c, "t-1", None)?; // the id is taken
        Ok(())
    });
    assert!(failed.is_err());
    assert!(c.get("t-4").unwrap().is_none());

    assert!(
        c.abort("t-3", &Abort::new(AbortCode::OperatorStop, "stopped"))
            .unwrap()
    );
    assert!(
        !c.abort("t-3", &Abort::new(AbortCode::OperatorStop, "again"))
            .unwrap()
    );
    let t3 = c.get("t-3").unwrap().unwrap();
    assert_eq!(
        (t3.status, t3.abort_code, t3.abort_reason.as_deref()),
        (
            CatalogStatus::Aborted,
            Some(AbortCode::OperatorStop),
            Some("stopped")
        )
    );
    lists_newest_first(&c);
    let recovered = c.recover_unfinished().unwrap();
    assert_eq!(recovered, ["t-1", "t-2"]);
    assert_eq!(
        c.get("t-1").unwrap().unwrap().abort_code,
        Some(AbortCode::Interrupted)
    );
    c.set_estop_latch(true, "api", "operator").unwrap();
    drop(c);
    let again = catalog(b.reopen());
    let l = again.estop_latch().unwrap();
    assert_eq!(
        (l.latched, l.by.as_str(), l.note.as_str()),
        (true, "api", "operator")
    );
    assert!(
        !again
            .set_estop_latch(false, "cli", "released")
            .unwrap()
            .latched
    );
}

/// After [`the_queue_rows_and_latch_behave_alike`]'s flights: t-1 and t-2 running, t-3 aborted.
fn lists_newest_first(c: &Catalog) {
    let filter = |status| TrialFilter {
        status: Some(status),
        ..TrialFilter::default()
    };
    let running: Vec<String> = c
        .list(&filter(CatalogStatus::Running))
        .unwrap()
        .into_iter()
        .map(|t| t.id)
        .collect();
    assert_eq!(running, ["t-2", "t-1"], "newest first");
    let page = c
        .list(&TrialFilter {
            limit: Some(1),
            offset: Some(1),
            batch_id: None,
            ..TrialFilter::default()
        })
        .unwrap();
    assert_eq!(page.len(), 1);
    assert_eq!(page[0].id, "t-2");
}

/// A batch: its slots and attempts written, claimed in slot order, a trial left running
/// re-queued under a new attempt by the resume, the status counting each slot once.
pub fn a_batch_is_planned_claimed_and_resumed_alike(b: &mut dyn Backend, data_dir: &Path) {
    let plan = Plan::from_toml(
        r#"
name = "conformance"
seeds = [1, 2]
board = "in-process"
[base]
duration_s = 0.2
[[controllers]]
controller = "clf"
[[scenarios]]
scenario = "paper-exp1"
"#,
    )
    .unwrap();
    let mut store = BatchStore::with_catalog(catalog(b.empty()), data_dir);
    let id = store.create(&plan).unwrap();
    assert_eq!(store.batch_ids().unwrap(), std::slice::from_ref(&id));
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 2);
    assert_eq!(trials.iter().map(|t| t.seed).collect::<Vec<_>>(), [1, 2]);
    let (first, _) = store.claim_next(&id).unwrap().unwrap();
    assert_eq!(first, trials[0].trial_id, "slot order");
    // The runner died with the first trial flying.
    let interrupted = store.resume(&id).unwrap();
    assert_eq!(interrupted, std::slice::from_ref(&first));
    let after = store.trials(&id).unwrap();
    assert_eq!(after.len(), 3, "one new attempt for the interrupted slot");
    assert_eq!(
        (after[0].slot, after[0].attempt, after[0].status),
        (0, 1, Some(CatalogStatus::Aborted))
    );
    assert_eq!(
        (after[1].slot, after[1].attempt, after[1].status),
        (0, 2, Some(CatalogStatus::Queued))
    );
    let status = store.status(&id).unwrap();
    assert_eq!((status.total, status.done, status.pending), (2, 0, 2));
    assert_eq!(store.plan(&id).unwrap().name, "conformance");
    assert_eq!(store.unfinished_with_plan(&plan).unwrap(), Some(id.clone()));
    let db = store.catalog().db();
    let slots: i64 = db
        .query_opt(
            "SELECT COUNT(*) FROM batch_slots WHERE batch_id = ?1",
            params![id.as_str()],
        )
        .unwrap()
        .unwrap()
        .get(0)
        .unwrap();
    assert_eq!(slots, 2);
}
