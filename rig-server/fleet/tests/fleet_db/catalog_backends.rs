//! The rig's own catalog on PostgreSQL: every check `rig-catalog` runs on its SQLite file
//! (`rig_catalog::conformance`), here on a real PostgreSQL (a throwaway cluster this test
//! starts), each in a schema of its own, as a rig's catalog would be.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use rig_catalog::conformance::{self, Backend};
use rig_catalog::db::Db;
use rig_catalog::schema::MIGRATIONS;
use rig_fleet::cluster::Cluster;

/// A fresh schema per database asked for, in one cluster.
struct Schemas<'a> {
    pg: &'a Cluster,
    n: u32,
}

impl Schemas<'_> {
    fn schema(&self) -> String {
        format!("rig_check_{}", self.n)
    }

    fn connect(&self) -> postgres::Client {
        let mut c = postgres::Client::connect(&self.pg.url(), postgres::NoTls).unwrap();
        c.batch_execute(&format!("SET search_path TO {}", self.schema()))
            .unwrap();
        c
    }
}

impl Backend for Schemas<'_> {
    fn empty(&mut self) -> Db {
        self.n += 1;
        let mut c = postgres::Client::connect(&self.pg.url(), postgres::NoTls).unwrap();
        c.batch_execute(&format!("CREATE SCHEMA {}", self.schema()))
            .unwrap();
        Db::postgres(self.connect()).unwrap()
    }

    fn reopen(&mut self) -> Db {
        Db::postgres(self.connect()).unwrap()
    }

    fn tables(&mut self) -> Vec<String> {
        self.connect()
            .query(
                "SELECT table_name::text FROM information_schema.tables
                 WHERE table_schema = $1 ORDER BY 1",
                &[&self.schema()],
            )
            .unwrap()
            .iter()
            .map(|r| r.get(0))
            .collect()
    }
}

/// One named check of the catalog.
type Check<'a> = (&'static str, &'a dyn Fn(&mut Schemas<'_>));

#[test]
fn every_catalog_check_passes_on_postgresql() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut b = Schemas { pg: &pg, n: 0 };
    let data = tempfile::tempdir().unwrap();
    let previous = &MIGRATIONS[..MIGRATIONS.len() - 1];
    let checks: [Check<'_>; 5] = [
        (
            "a fresh catalog migrates, a second open changes nothing",
            &|b| conformance::a_fresh_catalog_migrates_and_a_second_open_changes_nothing(b),
        ),
        ("the previous schema's rows survive the upgrade", &|b| {
            conformance::a_catalog_of_the_previous_schema_keeps_its_rows_through_the_upgrade(
                b, previous,
            )
        }),
        ("a newer schema is refused and left alone", &|b| {
            conformance::a_catalog_newer_than_this_build_is_refused_and_left_alone(b)
        }),
        ("the queue, the rows and the latch", &|b| {
            conformance::the_queue_rows_and_latch_behave_alike(b)
        }),
        ("a batch planned, claimed and resumed", &|b| {
            conformance::a_batch_is_planned_claimed_and_resumed_alike(b, data.path())
        }),
    ];
    for (what, check) in checks {
        eprintln!("catalog check on PostgreSQL: {what}");
        check(&mut b);
    }
}

#[test]
fn two_catalogs_migrating_one_database_at_once_apply_each_migration_once() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let opened: Vec<_> = (0..4)
        .map(|_| {
            let url = url.clone();
            std::thread::spawn(move || {
                let c = postgres::Client::connect(&url, postgres::NoTls).unwrap();
                rig_catalog::catalog::Catalog::from_db(Db::postgres(c).unwrap(), "race")
                    .map(|c| c.schema_version().unwrap())
            })
        })
        .collect();
    for t in opened {
        assert_eq!(t.join().unwrap().unwrap(), MIGRATIONS.len() as i64);
    }
    let mut c = postgres::Client::connect(&url, postgres::NoTls).unwrap();
    let rows: i64 = c
        .query_one("SELECT COUNT(*) FROM rig_catalog_schema", &[])
        .unwrap()
        .get(0);
    assert_eq!(rows, 1);
    let latches: i64 = c
        .query_one("SELECT COUNT(*) FROM estop", &[])
        .unwrap()
        .get(0);
    assert_eq!(latches, 1, "the latch's row was inserted once");
}
