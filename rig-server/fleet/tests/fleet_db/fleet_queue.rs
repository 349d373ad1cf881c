//! The queue's rules on a real PostgreSQL, without flying anything: one claim per attempt, a
//! lapsed lease gives the slot to another, a late result is discarded, the attempt limit holds.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::time::Duration;

use rig_catalog::batch::Plan;
use rig_catalog::catalog::CatalogStatus;
use rig_core::abort::{Abort, AbortCode};
use rig_fleet::cluster::Cluster;
use rig_fleet::{Db, queue};

fn plan(seeds: u64) -> Plan {
    Plan::from_toml(&format!(
        "name = 'queue'\nboard = 'virtual'\nseeds = {seeds}\n\
         [[controllers]]\ncontroller = 'clf'\n[[scenarios]]\nscenario = 'paper-exp1'\n"
    ))
    .unwrap()
}

/// The follower's aggregate count equals the exact one.
fn same_progress(db: &mut Db, batch: &str) {
    let exact = queue::status(db, batch).unwrap();
    let mut counted = queue::progress(db, batch).unwrap();
    counted.eta_s = exact.eta_s;
    assert_eq!(counted, exact);
}

fn virtual_class() -> Vec<String> {
    vec!["virtual".to_string()]
}

#[test]
fn concurrent_claims_never_take_the_same_attempt() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::open(&pg.url()).unwrap();
    let batch = queue::create_batch(&mut db, &plan(40), 3).unwrap();
    let url = pg.url();
    let claimed: Vec<Vec<String>> = std::thread::scope(|s| {
        let hands: Vec<_> = (0..4)
            .map(|w| {
                let url = &url;
                s.spawn(move || {
                    let mut db = Db::connect(url).unwrap();
                    let mut mine = Vec::new();
                    while let Some(c) = queue::claim(
                        &mut db,
                        &format!("w{w}"),
                        &virtual_class(),
                        Duration::from_secs(30),
                    )
                    .unwrap()
                    {
                        mine.push(format!("{}:{}", c.slot, c.attempt));
                    }
                    mine
                })
            })
            .collect();
        hands.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut all: Vec<String> = claimed.concat();
    let n = all.len();
    all.sort();
    all.dedup();
    assert_eq!(n, 40, "every attempt claimed");
    assert_eq!(all.len(), 40, "and none twice");
    // A worker of another class finds nothing.
    assert!(
        queue::claim(&mut db, "q", &["qemu".into()], Duration::from_secs(1))
            .unwrap()
            .is_none()
    );
    let s = queue::status(&mut db, &batch).unwrap();
    assert_eq!((s.total, s.pending, s.done), (40, 40, 0));
    same_progress(&mut db, &batch);
}

#[test]
fn a_lapsed_lease_queues_the_slot_again_and_the_late_result_is_discarded() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::open(&pg.url()).unwrap();
    let batch = queue::create_batch(&mut db, &plan(1), 3).unwrap();
    let first = queue::claim(
        &mut db,
        "dead",
        &virtual_class(),
        Duration::from_millis(100),
    )
    .unwrap()
    .unwrap();
    assert!(
        queue::reap(&mut db).unwrap().is_empty(),
        "the lease still holds"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(queue::reap(&mut db).unwrap(), vec![first.trial_id.clone()]);
    let second = queue::claim(&mut db, "alive", &virtual_class(), Duration::from_secs(30))
        .unwrap()
        .expect("the slot was queued again");
    assert_eq!((second.slot, second.attempt), (first.slot, 2));
    assert_ne!(second.trial_id, first.trial_id);
    // The dead worker comes back with a result: it no longer holds the attempt.
    let abort = Abort::new(AbortCode::OperatorStop, "late");
    assert!(!queue::finish(&mut db, "dead", &first, Err(&abort), None).unwrap());
    let trials = queue::trials(&mut db, &batch).unwrap();
    assert_eq!(trials.len(), 2);
    assert_eq!(trials[0].status, Some(CatalogStatus::Aborted));
    let reason = trials[0].abort_reason.as_deref().unwrap();
    assert!(reason.contains("lease lost: worker dead"), "{reason}");
    assert_eq!(trials[1].status, Some(CatalogStatus::Running));
    assert_eq!(trials[1].worker.as_deref(), Some("alive"));
    // Renewing keeps the live worker's lease; the dead one renews nothing.
    assert_eq!(
        queue::renew(&mut db, "alive", Duration::from_secs(30)).unwrap(),
        1
    );
    assert_eq!(
        queue::renew(&mut db, "dead", Duration::from_secs(30)).unwrap(),
        0
    );
    let s = queue::status(&mut db, &batch).unwrap();
    assert_eq!((s.pending, s.done, s.reruns), (1, 0, 1));
    same_progress(&mut db, &batch);
}

#[test]
fn a_slot_whose_every_attempt_aborts_ends_aborted_at_the_limit() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::open(&pg.url()).unwrap();
    let batch = queue::create_batch(&mut db, &plan(1), 2).unwrap();
    let abort = Abort::new(AbortCode::BoardOpen, "no board");
    for attempt in 1..=2 {
        let c = queue::claim(&mut db, "w", &virtual_class(), Duration::from_secs(30))
            .unwrap()
            .expect("an attempt is queued");
        assert_eq!(c.attempt, attempt);
        assert!(queue::finish(&mut db, "w", &c, Err(&abort), None).unwrap());
    }
    assert!(
        queue::claim(&mut db, "w", &virtual_class(), Duration::from_secs(30))
            .unwrap()
            .is_none(),
        "no third attempt"
    );
    let s = queue::status(&mut db, &batch).unwrap();
    assert_eq!((s.aborted, s.pending, s.done, s.reruns), (1, 0, 1, 1));
    same_progress(&mut db, &batch);
}

#[test]
fn a_plan_naming_a_worker_class_goes_only_to_workers_tagged_with_it() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let mut db = Db::open(&pg.url()).unwrap();
    let mut tagged = plan(3);
    tagged.worker_class = Some("bench".into());
    let batch = queue::create_batch(&mut db, &tagged, 3).unwrap();
    // A compute node that flies the plan's board but is no bench takes none of it.
    let lease = Duration::from_secs(30);
    assert!(
        queue::claim(&mut db, "compute", &virtual_class(), lease)
            .unwrap()
            .is_none()
    );
    let bench = [
        "serial:/dev/ttyUSB0@921600".to_string(),
        "bench".to_string(),
    ];
    for _ in 0..3 {
        let c = queue::claim(&mut db, "bench-1", &bench, lease)
            .unwrap()
            .expect("a bench claims it");
        assert_eq!(c.class, "bench");
    }
    assert!(
        queue::claim(&mut db, "bench-1", &bench, lease)
            .unwrap()
            .is_none()
    );
    let s = queue::status(&mut db, &batch).unwrap();
    assert_eq!(s.board, "workers tagged bench");
    assert_eq!(queue::plan(&mut db, &batch).unwrap(), tagged.resolved());
}
