//! The fleet's emergency stop: latched in the catalog for every worker (scope `*`) or for one
//! (scope = its name), announced with `NOTIFY`, acknowledged by each worker once its trials are
//! told to stop. Like a single rig's latch it holds until a person releases it, and a worker
//! that starts while it is latched claims nothing.
//!
//! Each worker's [`follow`] keeps its e-stop flag: it combines the fleet's latch with the latch
//! of the worker's own data directory (the local dashboard, `rig-server estop press
//! --data-dir`). The data directory's latch is read every 100 ms on a thread that never waits
//! for the fleet's catalog; the fleet's is followed on a thread of its own, woken by the
//! notification and looking again every 100 ms in case one was missed. A worker cut off from
//! the catalog, or whose catalog is frozen, keeps the last fleet state it saw; its local latch
//! still stops it.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rig_catalog::catalog::Catalog;
use rig_core::engine::TrialControl;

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

/// A worker's e-stop thread: set `ctl.estop` while the fleet's latch or the data directory's
/// latch holds `worker`, clear it when both are released, acknowledge each fleet change; until
/// `done`.
///
/// This thread reads the data directory's latch every 100 ms and never waits for the fleet's
/// catalog: the fleet's latch is followed by a thread of its own, which a frozen or cut-off
/// catalog may hold for as long as it likes (it is not waited for at the end either). Both
/// write the flag through one lock, so the flag is always what the latest of each says.
pub fn follow(
    url: &str,
    worker: &str,
    data_dir: &Path,
    ctl: &Arc<TrialControl>,
    done: &Arc<AtomicBool>,
) {
    // Until each latch has been read here, it holds if the flag held at the start (the worker
    // read both before its first claim): no claim slips through before the fleet's first word.
    let held = ctl.estop.load(Ordering::SeqCst);
    let latches = Arc::new(Latches {
        seen: Mutex::new(Seen {
            fleet: held,
            local: held,
            said: held,
        }),
        ctl: Arc::clone(ctl),
        worker: worker.to_string(),
    });
    let local = match Catalog::open(data_dir) {
        Ok(c) => c,
        Err(e) => {
            // Without its local latch the worker must not fly: hold the flag until stopped.
            tracing::error!(
                "worker {worker}: the e-stop latch in {}: {e}",
                data_dir.display()
            );
            latches.set(|s| s.local = true);
            return;
        }
    };
    let fleet = {
        let (url, latches, done) = (url.to_string(), Arc::clone(&latches), Arc::clone(done));
        std::thread::Builder::new()
            .name("fleet-estop".into())
            .spawn(move || follow_fleet(&url, &latches, &done))
    };
    if let Err(e) = fleet {
        // Without the fleet's latch the worker must not fly either.
        tracing::error!("worker {worker}: starting the fleet e-stop's thread: {e}");
        latches.set(|s| s.fleet = true);
    }
    while !done.load(Ordering::SeqCst) {
        let latched = local_latched(&local);
        latches.set(|s| s.local = latched);
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// What each latch said last, and what the worker's log said last.
struct Seen {
    fleet: bool,
    local: bool,
    said: bool,
}

/// The two latches' last word, and the flag they set together.
struct Latches {
    seen: Mutex<Seen>,
    ctl: Arc<TrialControl>,
    worker: String,
}

impl Latches {
    /// Change what a latch said, and set the flag to what both say now.
    fn set(&self, change: impl FnOnce(&mut Seen)) {
        let news = {
            let mut s = self
                .seen
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            change(&mut s);
            let latched = s.fleet || s.local;
            self.ctl.estop.store(latched, Ordering::SeqCst);
            let news = (latched != s.said).then_some(latched);
            s.said = latched;
            news
        };
        match news {
            Some(true) => eprintln!(
                "worker {}: emergency stop latched; the trials in flight are told to stop",
                self.worker
            ),
            Some(false) => eprintln!("worker {}: emergency stop released", self.worker),
            None => {}
        }
    }
}

/// The fleet's latch for `latches.worker`: looked at on each notification and every 100 ms in
/// case one was missed; each change acknowledged once the flag holds it. A worker cut off from
/// the catalog keeps the last state it saw.
fn follow_fleet(url: &str, latches: &Latches, done: &AtomicBool) {
    let worker = latches.worker.as_str();
    let mut db: Option<Db> = None;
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
                    // The flag first, the acknowledgement after: an acknowledged press has
                    // already reached the trials.
                    latches.set(|s| s.fleet = latched);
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
