//! The throwaway cluster the suite's frozen-database tests use: freezing it while clients come
//! and go never fails on a backend that exited in between, and a thawed server answers again.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rig_fleet::Db;
use rig_fleet::cluster::Cluster;

#[test]
fn a_cluster_freezes_and_thaws_while_its_connections_come_and_go() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        // Two clients that open a connection, ask one thing and close it, over and over: their
        // backends start and exit all the time.
        for _ in 0..2 {
            s.spawn(|| {
                while !done.load(Ordering::Relaxed) {
                    if let Ok(mut db) = Db::connect(&url) {
                        let _ = db.run(|c| c.simple_query("SELECT 1"));
                    }
                }
            });
        }
        // Each round's failure is kept, and the server thawed, so the clients can finish.
        let failed = (0..40).find_map(|round| {
            std::thread::sleep(Duration::from_millis(15));
            let frozen = pg.freeze();
            std::thread::sleep(Duration::from_millis(5));
            let thawed = pg.thaw();
            match (frozen, thawed) {
                (Ok(()), Ok(())) => None,
                (Err(e), _) => Some(format!("freeze, round {round}: {e}")),
                (_, Err(e)) => Some(format!("thaw, round {round}: {e}")),
            }
        });
        done.store(true, Ordering::Relaxed);
        if let Some(failed) = failed {
            let _ = pg.thaw();
            panic!("{failed}");
        }
    });
    let mut db = Db::connect(&url).unwrap();
    let rows = db.run(|c| c.simple_query("SELECT 1")).unwrap();
    assert!(!rows.is_empty(), "the thawed server answers");
}
