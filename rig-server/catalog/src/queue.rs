//! The one interface every way of flying trials claims from — the dashboard's worker,
//! `rig-server batch` and a fleet worker — and the one way a claim is flown and recorded.
//!
//! A [`Queue`] hands out a claim and takes back how it ended. [`fly_claim`] flies a claim
//! (through the caller's `fly`, which calls `rig_host::trial::fly_claimed`), turns a panic into
//! an aborted trial (the engine's guard has told the board to disarm while unwinding), and
//! records the result, asking again while the database is away, for as long as the queue's
//! [`Queue::patience`]. [`fly_next`] is a claim and its flight.
//!
//! Three queues implement it:
//! - [`RigQueue`]: a rig's catalog (its SQLite file or PostgreSQL database) as the dashboard's
//!   worker sees it: trials of no batch and of the batches this process holds;
//! - [`BatchQueue`]: one batch of that catalog, as `rig-server batch` flies it on every core;
//! - the fleet's leased queue (`rig_fleet`), whose claims hold while their worker renews them.
//!
//! A rig's catalog needs no lease: a trial is held by the process that marked it running, and
//! what a dead process held is ended by the next one's recovery (the dashboard's
//! `recover_unfinished`, a batch's resume under its lock).

use std::sync::Mutex;
use std::time::{Duration, Instant};

use rig_core::abort::{Abort, AbortCode, panic_message};
use rig_core::config::TrialConfig;
use rig_host::trial::TrialOutcome;

use crate::batch::{BatchError, BatchStore};
use crate::catalog::{Catalog, CatalogError, CatalogStatus, TrialRow};

/// How a flown claim ended: its outcome, or why it could not be flown.
pub type Flown = Result<TrialOutcome, Abort>;

/// A queue of trials.
pub trait Queue {
    /// What [`Queue::claim`] hands out.
    type Claim;
    /// What the queue's database says when it fails.
    type Error: std::error::Error;

    /// The oldest queued trial this holder may fly, marked running as its own; `None` when
    /// there is none.
    fn claim(&mut self) -> Result<Option<Self::Claim>, Self::Error>;

    /// Where the trial's archive is kept when it is not left in the rig's own directory (a
    /// fleet's object store); `None` leaves it there.
    fn keep_archive(&mut self, _claim: &Self::Claim, _outcome: &TrialOutcome) -> Option<String> {
        None
    }

    /// Record how `claim` ended, and where its archive is kept. False when the queue no longer
    /// counts the claim as this holder's (its lease lapsed and its slot went to another): the
    /// result is then discarded.
    fn finish(
        &mut self,
        claim: &Self::Claim,
        flown: &Flown,
        archive: Option<&str>,
    ) -> Result<bool, Self::Error>;

    /// Whether `e` is the database being away (restarting, frozen, cut off), so that the same
    /// call may succeed later.
    fn is_transient(e: &Self::Error) -> bool;

    /// How long a finished trial's result is asked again while the database is away.
    fn patience(&self) -> Duration;
}

/// What became of a claim's result.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Kept {
    /// The queue holds it.
    Recorded,
    /// The claim was no longer this holder's; the result is discarded.
    Discarded,
    /// The database stayed away for the queue's whole patience: the result is lost, and the
    /// trial is flown again once the queue sees its holder gone. The last error.
    Unrecorded(String),
}

/// A claim flown and recorded.
#[derive(Debug)]
pub struct Ended<C> {
    /// What was claimed.
    pub claim: C,
    /// How it ended.
    pub flown: Flown,
    /// Where its archive is kept, if not in the rig's own directory.
    pub archive: Option<String>,
    /// What became of the result.
    pub kept: Kept,
}

impl<C> Ended<C> {
    /// How the trial ended, as the catalog says it.
    pub fn status(&self) -> CatalogStatus {
        match &self.flown {
            Ok(o) => CatalogStatus::from(o.report.status),
            Err(_) => CatalogStatus::Aborted,
        }
    }

    /// The status with why it was not completed: `aborted (the board stopped answering)`.
    pub fn describe(&self) -> String {
        let why = match &self.flown {
            Ok(o) => o.report.abort_reason.as_deref(),
            Err(a) => Some(a.message.as_str()),
        };
        match why {
            Some(why) => format!("{} ({why})", self.status().name()),
            None => self.status().name().to_string(),
        }
    }
}

/// Fly `claim` with `fly` and record how it ended in `queue`.
///
/// A panic in `fly` (the engine, a board adapter, the recorder) is the trial's abort
/// ([`AbortCode::Panic`]), not the caller's: the engine's guard has told the board to disarm
/// while unwinding, and the holder goes on to its next claim. An error of the database that is
/// not [`Queue::is_transient`] is returned after the flight; a transient one is asked again
/// every 200 ms for the queue's [`Queue::patience`], then given up as [`Kept::Unrecorded`].
pub fn fly_claim<Q: Queue + ?Sized>(
    queue: &mut Q,
    claim: Q::Claim,
    fly: impl FnOnce(&Q::Claim) -> Flown,
) -> Result<Ended<Q::Claim>, Q::Error> {
    let flown = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| fly(&claim)))
        .unwrap_or_else(|panic| {
            let what = panic_message(panic.as_ref());
            let message =
                format!("the trial's thread panicked: {what}; the board was told to disarm");
            Err(Abort::new(AbortCode::Panic, message))
        });
    let archive = match &flown {
        Ok(o) => queue.keep_archive(&claim, o),
        Err(_) => None,
    };
    let deadline = Instant::now() + queue.patience();
    let kept = loop {
        match queue.finish(&claim, &flown, archive.as_deref()) {
            Ok(true) => break Kept::Recorded,
            Ok(false) => break Kept::Discarded,
            Err(e) if Q::is_transient(&e) => {
                if Instant::now() >= deadline {
                    break Kept::Unrecorded(e.to_string());
                }
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(e) => return Err(e),
        }
    };
    Ok(Ended {
        claim,
        flown,
        archive,
        kept,
    })
}

/// Claim the next trial and [`fly_claim`] it; `None` when the queue has none.
pub fn fly_next<Q: Queue + ?Sized>(
    queue: &mut Q,
    fly: impl FnOnce(&Q::Claim) -> Flown,
) -> Result<Option<Ended<Q::Claim>>, Q::Error> {
    match queue.claim()? {
        Some(claim) => fly_claim(queue, claim, fly).map(Some),
        None => Ok(None),
    }
}

/// How long a rig's catalog is asked again for a finished trial's result: PostgreSQL's
/// restart, or a frozen server's statement timeout and more. A SQLite file is never away.
pub const CATALOG_PATIENCE: Duration = Duration::from_secs(15);

fn catalog_transient(e: &CatalogError) -> bool {
    use crate::db::DbError;
    match e {
        CatalogError::Db { source, .. } => match source {
            DbError::Unresponsive(_) | DbError::Thread(_) => true,
            DbError::Postgres(e) => crate::db::is_connection_error(e),
            _ => false,
        },
        _ => false,
    }
}

fn record(catalog: &Catalog, id: &str, flown: &Flown) -> Result<bool, CatalogError> {
    match flown {
        Ok(outcome) => catalog.finish(outcome).map(|()| true),
        Err(abort) => catalog.abort(id, abort),
    }
}

/// A rig's catalog as the dashboard's worker claims from it: the oldest queued trial of no
/// batch or of one of `batches` (those this process holds the lock of; another process's
/// batches are that process's to fly).
pub struct RigQueue<'a> {
    /// The worker's own connection.
    pub catalog: &'a Catalog,
    /// The batches this process holds.
    pub batches: Vec<String>,
}

impl Queue for RigQueue<'_> {
    type Claim = TrialRow;
    type Error = CatalogError;

    fn claim(&mut self) -> Result<Option<TrialRow>, CatalogError> {
        let batches: Vec<&str> = self.batches.iter().map(String::as_str).collect();
        self.catalog.start_next(&batches)
    }

    fn finish(
        &mut self,
        row: &TrialRow,
        flown: &Flown,
        _archive: Option<&str>,
    ) -> Result<bool, CatalogError> {
        record(self.catalog, &row.id, flown)
    }

    fn is_transient(e: &CatalogError) -> bool {
        catalog_transient(e)
    }

    fn patience(&self) -> Duration {
        CATALOG_PATIENCE
    }
}

/// A trial of a batch a [`BatchQueue`] handed out.
#[derive(Debug, Clone)]
pub struct BatchClaim {
    /// Trial id.
    pub id: String,
    /// Its configuration as queued.
    pub config: TrialConfig,
}

/// One batch of a rig's catalog, shared by the threads that fly it at once.
pub struct BatchQueue<'a> {
    /// The catalog the batch is in.
    pub store: &'a Mutex<BatchStore>,
    /// The batch.
    pub batch_id: &'a str,
}

impl BatchQueue<'_> {
    fn store(&self) -> std::sync::MutexGuard<'_, BatchStore> {
        self.store
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl Queue for BatchQueue<'_> {
    type Claim = BatchClaim;
    type Error = BatchError;

    fn claim(&mut self) -> Result<Option<BatchClaim>, BatchError> {
        let next = self.store().claim_next(self.batch_id)?;
        Ok(next.map(|(id, config)| BatchClaim { id, config }))
    }

    fn finish(
        &mut self,
        claim: &BatchClaim,
        flown: &Flown,
        _archive: Option<&str>,
    ) -> Result<bool, BatchError> {
        Ok(record(self.store().catalog(), &claim.id, flown)?)
    }

    fn is_transient(e: &BatchError) -> bool {
        matches!(e, BatchError::Catalog(e) if catalog_transient(e))
    }

    fn patience(&self) -> Duration {
        CATALOG_PATIENCE
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

    use super::*;
    use rig_core::config::TrialConfig;

    /// A queue in memory: one trial, a finish that fails `failures` times first (transient
    /// or not), and a holder that may have lost its claim.
    struct Memory {
        queued: Option<BatchClaim>,
        failures: u32,
        transient: bool,
        still_ours: bool,
        finished: Vec<(String, Result<CatalogStatus, AbortCode>)>,
        patience: Duration,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("the database said no (transient: {0})")]
    struct Refused(bool);

    impl Memory {
        fn new() -> Self {
            Self {
                queued: Some(BatchClaim {
                    id: "t1".into(),
                    config: TrialConfig::default(),
                }),
                failures: 0,
                transient: true,
                still_ours: true,
                finished: Vec::new(),
                patience: Duration::from_secs(5),
            }
        }
    }

    impl Queue for Memory {
        type Claim = BatchClaim;
        type Error = Refused;
        fn claim(&mut self) -> Result<Option<BatchClaim>, Refused> {
            Ok(self.queued.take())
        }
        fn finish(
            &mut self,
            claim: &BatchClaim,
            flown: &Flown,
            _: Option<&str>,
        ) -> Result<bool, Refused> {
            if self.failures > 0 {
                self.failures -= 1;
                return Err(Refused(self.transient));
            }
            let how = match flown {
                Ok(o) => Ok(CatalogStatus::from(o.report.status)),
                Err(a) => Err(a.code),
            };
            self.finished.push((claim.id.clone(), how));
            Ok(self.still_ours)
        }
        fn is_transient(e: &Refused) -> bool {
            e.0
        }
        fn patience(&self) -> Duration {
            self.patience
        }
    }

    fn refused(_: &BatchClaim) -> Flown {
        Err(Abort::new(AbortCode::BoardOpen, "no board"))
    }

    #[test]
    fn a_panic_in_the_flight_is_the_trials_abort_and_is_recorded() {
        let mut q = Memory::new();
        let hook = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let ended = fly_next(&mut q, |_| panic!("a bug opening the board")).unwrap();
        std::panic::set_hook(hook);
        let ended = ended.unwrap();
        let abort = ended.flown.as_ref().unwrap_err();
        assert_eq!(abort.code, AbortCode::Panic);
        assert!(abort.message.contains("a bug opening the board"), "{abort}");
        assert_eq!(ended.kept, Kept::Recorded);
        assert_eq!(q.finished, [("t1".into(), Err(AbortCode::Panic))]);
        assert!(
            ended
                .describe()
                .starts_with("aborted (the trial's thread panicked")
        );
        // The queue is empty now.
        assert!(fly_next(&mut q, refused).unwrap().is_none());
    }

    #[test]
    fn a_result_is_asked_again_while_the_database_is_away() {
        let mut q = Memory::new();
        q.failures = 2;
        let ended = fly_next(&mut q, refused).unwrap().unwrap();
        assert_eq!(ended.kept, Kept::Recorded);
        assert_eq!(q.finished, [("t1".into(), Err(AbortCode::BoardOpen))]);
    }

    #[test]
    fn past_its_patience_a_result_is_given_up_not_retried_for_ever() {
        let mut q = Memory::new();
        q.failures = u32::MAX;
        q.patience = Duration::from_millis(300);
        let ended = fly_next(&mut q, refused).unwrap().unwrap();
        assert_eq!(
            ended.kept,
            Kept::Unrecorded("the database said no (transient: true)".into())
        );
        assert!(q.finished.is_empty());
    }

    #[test]
    fn a_refusal_that_is_not_the_database_away_is_the_callers_error() {
        let mut q = Memory::new();
        q.failures = 1;
        q.transient = false;
        let e = fly_next(&mut q, refused).unwrap_err();
        assert!(!e.0);
        assert!(q.finished.is_empty());
    }

    #[test]
    fn a_claim_no_longer_the_holders_is_discarded() {
        let mut q = Memory::new();
        q.still_ours = false;
        let ended = fly_next(&mut q, refused).unwrap().unwrap();
        assert_eq!(ended.kept, Kept::Discarded);
    }

    #[test]
    fn a_batch_queue_hands_out_its_batch_once_and_records_what_flew() {
        let dir = tempfile::tempdir().unwrap();
        let mut store = BatchStore::open(dir.path()).unwrap();
        let plan = crate::batch::Plan::from_toml(
            "name = \"q\"\nseeds = 2\n[base]\nduration_s = 0.2\n\
             [[controllers]]\ncontroller = \"clf\"\n[[scenarios]]\nscenario = \"paper-exp1\"\n",
        )
        .unwrap();
        let batch_id = store.create(&plan).unwrap();
        let store = Mutex::new(store);
        let mut q = BatchQueue {
            store: &store,
            batch_id: &batch_id,
        };
        let mut ids = Vec::new();
        while let Some(ended) = fly_next(&mut q, refused).unwrap() {
            assert_eq!(ended.kept, Kept::Recorded);
            ids.push(ended.claim.id);
        }
        assert_eq!(ids.len(), 2);
        assert_ne!(ids[0], ids[1]);
        let store = store.into_inner().unwrap();
        for id in &ids {
            let row = store.catalog().get(id).unwrap().unwrap();
            assert_eq!(row.status, CatalogStatus::Aborted);
            assert_eq!(row.abort_code, Some(AbortCode::BoardOpen));
        }
    }
}
