//! The fleet's emergency stop: latched in the catalog for every worker (scope `*`) or for one
//! (scope = its name), announced with `NOTIFY`, acknowledged by each worker once its trials are
//! told to stop. Like a single rig's latch it holds until a person releases it, and a worker
//! that starts while it is latched claims nothing.
//!
//! Each worker has one thread, [`follow`], that is the only writer of its e-stop flag: it
//! combines the fleet's latch with the latch of the worker's own data directory (the local
//! dashboard, `rig-server estop press --data-dir`), wakes on the notification and looks again
//! every 100 ms in case one was missed. A worker cut off from the catalog keeps the last state
//! it saw; its local latch still stops it.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rig_catalog::catalog::Catalog;

use crate::{Db, FleetError};

/// The channel a change of the fleet's e-stop is announced on.
pub const ESTOP_CHANNEL: &str = "hilrig_estop";

/// Scope of a press or release: every worker, or one.
pub fn scope(worker: Option<&str>) -> &str {
    worker.unwrap_or("*")
}

/// Latch (`latched`) or release the fleet's e-stop for `worker` (all when `None`), and
/// announce it. Returns the change's sequence number.
pub fn set(
    db: &mut Db,
    worker: Option<&str>,
    latched: bool,
    by: &str,
    note: &str,
) -> Result<i64, FleetError> {
    let scope = scope(worker);
    db.run(|c| {
        let mut tx = c.transaction()?;
        let seq: i64 = tx
            .query_one(
                "INSERT INTO fleet_estop (scope, latched, changed_by, note, seq, changed_at)
                 VALUES ($1, $2, $3, $4, nextval('fleet_estop_seq'), now())
                 ON CONFLICT (scope) DO UPDATE SET latched = $2, changed_by = $3, note = $4,
                     seq = nextval('fleet_estop_seq'), changed_at = now()
                 RETURNING seq",
                &[&scope, &latched, &by, &note],
            )?
            .get(0);
        tx.batch_execute(&format!("NOTIFY {ESTOP_CHANNEL}"))?;
        tx.commit()?;
        Ok(seq)
    })
}

/// Whether the fleet's e-stop holds `worker`, and the sequence number of the latest change
/// that concerns it (0: none ever).
pub fn holds(db: &mut Db, worker: &str) -> Result<(bool, i64), FleetError> {
    let row = db.run(|c| {
        c.query_one(
            "SELECT COALESCE(bool_or(latched), false), COALESCE(max(seq), 0) FROM fleet_estop
             WHERE scope = '*' OR scope = $1",
            &[&worker],
        )
    })?;
    Ok((row.get(0), row.get(1)))
}

/// Record that `worker` acted on change `seq`.
pub fn acknowledge(db: &mut Db, worker: &str, seq: i64, latched: bool) -> Result<(), FleetError> {
    db.run(|c| {
        c.execute(
            "INSERT INTO fleet_estop_acks (worker, seq, latched, acked_at) VALUES ($1, $2, $3, now())
             ON CONFLICT (worker) DO UPDATE SET seq = $2, latched = $3, acked_at = now()",
            &[&worker, &seq, &latched],
        )
    })?;
    Ok(())
}

/// One live worker's view of the latest e-stop change that concerns it.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerAck {
    /// The worker.
    pub worker: String,
    /// Whether the latch holds it.
    pub latched: bool,
    /// Whether it acknowledged the latest change that concerns it.
    pub acknowledged: bool,
    /// Milliseconds from that change to its acknowledgement, when it acknowledged.
    pub ack_ms: Option<f64>,
}

/// Every live worker (state `up`) and whether it acknowledged the latest change.
pub fn acknowledgements(db: &mut Db) -> Result<Vec<WorkerAck>, FleetError> {
    let rows = db.run(|c| {
        c.query(
            "SELECT w.name, COALESCE(bool_or(e.latched), false), max(e.seq), a.seq,
                    extract(epoch FROM a.acked_at - max(e.changed_at))::float8 * 1000
             FROM fleet_workers w
             LEFT JOIN fleet_estop e ON e.scope = '*' OR e.scope = w.name
             LEFT JOIN fleet_estop_acks a ON a.worker = w.name
             WHERE w.state = 'up'
             GROUP BY w.name, a.seq, a.acked_at ORDER BY w.name",
            &[],
        )
    })?;
    Ok(rows
        .iter()
        .map(|r| {
            let latest: Option<i64> = r.get(2);
            let acked: Option<i64> = r.get(3);
            let acknowledged = match (latest, acked) {
                (None, _) => true,
                (Some(l), Some(a)) => a >= l,
                (Some(_), None) => false,
            };
            WorkerAck {
                worker: r.get(0),
                latched: r.get(1),
                acknowledged,
                ack_ms: if acknowledged && latest.is_some() {
                    r.get(4)
                } else {
                    None
                },
            }
        })
        .collect())
}

/// A worker's e-stop thread: set `flag` while the fleet's latch or the data directory's
/// `local` latch holds `worker`, clear it when both are released, acknowledge each fleet
/// change; until `done`.
pub fn follow(url: &str, worker: &str, data_dir: &Path, flag: &AtomicBool, done: &AtomicBool) {
    let local = match Catalog::open(data_dir) {
        Ok(c) => c,
        Err(e) => {
            // Without its local latch the worker must not fly: hold the flag until stopped.
            tracing::error!(
                "worker {worker}: the e-stop latch in {}: {e}",
                data_dir.display()
            );
            flag.store(true, Ordering::SeqCst);
            return;
        }
    };
    let local = &local;
    let mut db: Option<Db> = None;
    let mut fleet = false;
    let mut acked = -1;
    while !done.load(Ordering::SeqCst) {
        if db.is_none() {
            db = Db::connect(url)
                .and_then(|mut d| d.listen(ESTOP_CHANNEL).map(|()| d))
                .ok();
        }
        if let Some(d) = db.as_mut() {
            match holds(d, worker) {
                Ok((latched, seq)) => {
                    fleet = latched;
                    // The flag first, the acknowledgement after: an acknowledged press has
                    // already reached the trials.
                    flag.store(fleet || local_latched(local), Ordering::SeqCst);
                    if seq != acked && acknowledge(d, worker, seq, latched).is_ok() {
                        acked = seq;
                    }
                }
                Err(e) => {
                    tracing::warn!("worker {worker}: fleet e-stop: {e}");
                    db = None;
                }
            }
        }
        flag.store(fleet || local_latched(local), Ordering::SeqCst);
        match db.as_mut().map(|d| d.wait(Duration::from_millis(100))) {
            Some(Err(_)) => db = None,
            Some(Ok(_)) => {}
            None => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

/// A local latch that cannot be read holds, as a pressed one does.
pub fn local_latched(local: &Catalog) -> bool {
    !matches!(local.estop_latch(), Ok(l) if !l.latched)
}
