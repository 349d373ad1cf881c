//! The fleet catalog's migrations on a real PostgreSQL (a throwaway cluster this test starts):
//! a fresh database, one written by the previous schema, a second run, and a schema newer than
//! this build.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_fleet::cluster::Cluster;
use rig_fleet::schema::{MIGRATIONS, migrate, version};
use rig_fleet::{Db, FleetError};

#[test]
fn a_fresh_database_migrates_to_the_newest_schema_and_a_second_run_changes_nothing() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::connect(&pg.url()).unwrap();
    assert_eq!(version(&mut db).unwrap(), 0);
    let newest = MIGRATIONS.len() as i32;
    assert_eq!(migrate(&mut db, MIGRATIONS.len()).unwrap(), newest);
    assert_eq!(migrate(&mut db, MIGRATIONS.len()).unwrap(), newest);
    assert_eq!(version(&mut db).unwrap(), newest);
    // Db::open migrates too, and finds nothing to do.
    let mut again = Db::open(&pg.url()).unwrap();
    assert_eq!(version(&mut again).unwrap(), newest);
}

#[test]
fn a_database_of_the_previous_schema_keeps_its_batches_through_the_upgrade() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::connect(&pg.url()).unwrap();
    let previous = MIGRATIONS.len() - 1;
    assert_eq!(migrate(&mut db, previous).unwrap(), previous as i32);
    // A batch as the previous schema wrote it.
    db.run(|c| {
        c.batch_execute(
            "INSERT INTO fleet_batches VALUES ('b1', 'old', 'virtual', '{}', 1, 3);
             INSERT INTO fleet_slots VALUES ('b1', 0, 'clf', 'paper-exp1', 7, 0, '{}', 'virtual');
             INSERT INTO fleet_attempts (trial_id, batch_id, slot, attempt, status, board_class)
                 VALUES ('t1', 'b1', 0, 1, 'queued', 'virtual');",
        )
    })
    .unwrap();
    assert_eq!(
        migrate(&mut db, MIGRATIONS.len()).unwrap(),
        MIGRATIONS.len() as i32
    );
    let row = db
        .run(|c| {
            c.query_one(
                "SELECT a.status, s.seed, a.mcap FROM fleet_attempts a
                 JOIN fleet_slots s USING (batch_id, slot) WHERE a.trial_id = 't1'",
                &[],
            )
        })
        .unwrap();
    assert_eq!(row.get::<_, String>(0), "queued");
    assert_eq!(row.get::<_, i64>(1), 7);
    assert_eq!(row.get::<_, Option<String>>(2), None);
    let workers: i64 = db
        .run(|c| c.query_one("SELECT COUNT(*) FROM fleet_workers", &[]))
        .unwrap()
        .get(0);
    assert_eq!(workers, 0);
}

#[test]
fn a_schema_newer_than_this_build_is_refused_and_left_alone() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::open(&pg.url()).unwrap();
    db.run(|c| c.batch_execute("UPDATE hilrig_schema SET version = 99"))
        .unwrap();
    let err = Db::open(&pg.url()).err().expect("refused");
    assert!(
        matches!(err, FleetError::SchemaTooNew { found: 99, .. }),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains("version 99") && text.contains("upgrade rig-server"),
        "{text}"
    );
    assert_eq!(version(&mut db).unwrap(), 99);
}

#[test]
fn a_catalog_that_is_not_there_says_where_it_looked_without_the_password() {
    let err = Db::open("postgres://rig:hunter2@127.0.0.1:1/hilrig")
        .err()
        .expect("nothing listens on port 1");
    let text = err.to_string();
    assert!(text.contains("127.0.0.1:1"), "{text}");
    assert!(!text.contains("hunter2"), "{text}");
    assert!(err.is_connection(), "{text}");
    let err = Db::open("postgres://rig:hunter2@[bad")
        .err()
        .expect("bad URL");
    assert!(!err.to_string().contains("hunter2"), "{err}");
}
