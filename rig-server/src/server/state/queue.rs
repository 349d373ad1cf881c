//! The queue: the catalog, the batch store, the batches this server runs and the trial on the
//! board, behind locks that are taken in one order, and the types enforce it.
//!
//! The order is `running` → `catalog` → `batches` → `batch_locks`. A lock is taken either
//! with the thread's [`Turn`] (`&mut`, so no other lock of the queue can be taken while its
//! guard lives) or from the guard of a lock earlier in the order (`&mut` again, so the earlier
//! guard stays held and unused until the later one is let go). A later lock can therefore never
//! be held while an earlier one is taken: the order is checked by the borrow checker, not by a
//! comment. A `Turn` is made only by [`Queue::blocking`] (one per call on the blocking pool)
//! and by [`Queue::thread`] (one per thread the server starts), never in the middle of a
//! thread's work.
//!
//! In order, the borrow checker lets it be:
//!
//! ```no_run
//! # use rig_server::server::state::queue::{Queue, Turn};
//! fn forwards(queue: &Queue, turn: &mut Turn) {
//!     let mut running = queue.running(turn);
//!     let catalog = running.catalog();
//!     drop(catalog);
//! }
//! ```
//!
//! Backwards, it does not compile: the catalog's guard holds the turn.
//!
//! ```compile_fail,E0499
//! # use rig_server::server::state::queue::{Queue, Turn};
//! fn backwards(queue: &Queue, turn: &mut Turn) {
//!     let catalog = queue.catalog(turn);
//!     let running = queue.running(turn);
//!     drop((catalog, running));
//! }
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use axum::http::StatusCode;

use rig_catalog::batch::BatchStore;
use rig_catalog::batch::runner::BatchLock;
use rig_catalog::catalog::Catalog;
use rig_core::engine::TrialControl;
use rig_fleet::own_catalog::CatalogAt;

use super::lock;
use crate::server::error::ApiError;
use crate::server::guard::{BoardAllowList, Limits};

/// Handler calls that may wait on the catalog at once; one more is a 503 at once.
pub const CATALOG_CALLS: usize = 16;

/// Operator calls (a release of the emergency stop) on the blocking pool at once, counted apart
/// from [`CATALOG_CALLS`] so that readers filling those never keep a person from releasing.
pub const OPERATOR_CALLS: usize = 4;

/// The longest a handler waits for the catalog before it answers 503 (the database's own
/// timeout, `rig_catalog::db::PG_ANSWER`, comes first; this bounds the wait for the locks).
pub const CATALOG_WAIT: Duration = Duration::from_secs(8);

/// The trial on the board and its flags.
pub struct Running {
    /// Trial id.
    pub id: String,
    /// Its stop and emergency-stop flags.
    pub ctl: Arc<TrialControl>,
}

/// A thread's right to take the queue's locks (see the module's text). Not `Clone`, not
/// constructible outside this module.
pub struct Turn(());

/// The queue and what decides what enters it.
pub struct Queue {
    running: Mutex<Option<Running>>,
    /// The catalog (short statements only; held for microseconds).
    catalog: Mutex<Catalog>,
    /// The batch tables on the same file.
    batches: Mutex<BatchStore>,
    /// Locks of the batches this server runs (created here or resumed at start), so a CLI
    /// runner on the same data directory refuses them — and the worker takes queued trials of
    /// these batches only, never of one a CLI runner holds.
    batch_locks: Mutex<Vec<BatchLock>>,
    /// Where the catalog is, for the threads that open a connection of their own.
    pub catalog_at: CatalogAt,
    /// Bounds on what clients may queue.
    pub limits: Limits,
    /// The boards clients may ask for.
    pub allowed_boards: BoardAllowList,
    /// Held, and why (innermost: held only to copy or set).
    held: Mutex<Option<String>>,
    /// Wakes the worker.
    kick: std::sync::mpsc::SyncSender<()>,
    /// Ends the worker and the server's other threads.
    pub shutdown: Arc<AtomicBool>,
    /// Calls on the blocking pool running or waiting, at most [`CATALOG_CALLS`].
    calls: Arc<tokio::sync::Semaphore>,
    /// Operator calls running or waiting, at most [`OPERATOR_CALLS`].
    operator_calls: Arc<tokio::sync::Semaphore>,
}

/// What a queue is made of.
pub struct QueueParts {
    /// The handlers' catalog connection.
    pub catalog: Catalog,
    /// The batch tables.
    pub batches: BatchStore,
    /// The batches this server resumed at start.
    pub batch_locks: Vec<BatchLock>,
    /// Where the catalog is.
    pub catalog_at: CatalogAt,
    /// Bounds.
    pub limits: Limits,
    /// Allowed boards.
    pub allowed_boards: BoardAllowList,
    /// Held at start, and why.
    pub held: Option<String>,
}

impl Queue {
    /// The queue, and the receiver its kicks wake.
    pub fn new(p: QueueParts) -> (Self, std::sync::mpsc::Receiver<()>) {
        let (kick, kicked) = std::sync::mpsc::sync_channel(1);
        let queue = Self {
            running: Mutex::new(None),
            catalog: Mutex::new(p.catalog),
            batches: Mutex::new(p.batches),
            batch_locks: Mutex::new(p.batch_locks),
            catalog_at: p.catalog_at,
            limits: p.limits,
            allowed_boards: p.allowed_boards,
            held: Mutex::new(p.held),
            kick,
            shutdown: Arc::new(AtomicBool::new(false)),
            calls: Arc::new(tokio::sync::Semaphore::new(CATALOG_CALLS)),
            operator_calls: Arc::new(tokio::sync::Semaphore::new(OPERATOR_CALLS)),
        };
        (queue, kicked)
    }

    /// The trial on the board (the first lock of the order).
    pub fn running<'a>(&'a self, _: &'a mut Turn) -> RunningGuard<'a> {
        RunningGuard {
            guard: lock(&self.running),
            queue: self,
        }
    }

    /// The catalog.
    pub fn catalog<'a>(&'a self, _: &'a mut Turn) -> CatalogGuard<'a> {
        CatalogGuard {
            guard: lock(&self.catalog),
            queue: self,
        }
    }

    /// The batch store.
    pub fn batches<'a>(&'a self, _: &'a mut Turn) -> BatchesGuard<'a> {
        BatchesGuard {
            guard: lock(&self.batches),
            queue: self,
        }
    }

    /// The batches this server runs (the last lock of the order).
    pub fn batch_locks<'a>(&'a self, _: &'a mut Turn) -> MutexGuard<'a, Vec<BatchLock>> {
        lock(&self.batch_locks)
    }

    /// Start a thread of the server with a turn of its own.
    pub fn thread(
        name: &str,
        f: impl FnOnce(&mut Turn) + Send + 'static,
    ) -> std::io::Result<std::thread::JoinHandle<()>> {
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || f(&mut Turn(())))
    }

    /// Run `f` on the blocking pool with a turn of its own: everything that takes the queue's
    /// locks from a handler goes through here, so the async workers never wait on a database
    /// or a lock. At most [`CATALOG_CALLS`] at once (503 beyond); a call not done within
    /// [`CATALOG_WAIT`] is a 503 naming `what` (it finishes, unseen, when it can).
    pub async fn blocking<T: Send + 'static>(
        self: &Arc<Self>,
        what: &'static str,
        f: impl FnOnce(&Queue, &mut Turn) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        self.blocking_for(CATALOG_WAIT, what, f).await
    }

    /// [`Queue::blocking`] for an operator's call, bounded by [`OPERATOR_CALLS`] of its own.
    pub async fn operator<T: Send + 'static>(
        self: &Arc<Self>,
        what: &'static str,
        f: impl FnOnce(&Queue, &mut Turn) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let permit = Arc::clone(&self.operator_calls)
            .try_acquire_owned()
            .map_err(|_| busy(OPERATOR_CALLS, what))?;
        self.on_pool(permit, CATALOG_WAIT, what, f).await
    }

    /// [`Queue::blocking`], answering 503 after `wait` instead.
    pub async fn blocking_for<T: Send + 'static>(
        self: &Arc<Self>,
        wait: Duration,
        what: &'static str,
        f: impl FnOnce(&Queue, &mut Turn) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let permit = Arc::clone(&self.calls)
            .try_acquire_owned()
            .map_err(|_| busy(CATALOG_CALLS, what))?;
        self.on_pool(permit, wait, what, f).await
    }

    async fn on_pool<T: Send + 'static>(
        self: &Arc<Self>,
        permit: tokio::sync::OwnedSemaphorePermit,
        wait: Duration,
        what: &'static str,
        f: impl FnOnce(&Queue, &mut Turn) -> Result<T, ApiError> + Send + 'static,
    ) -> Result<T, ApiError> {
        let queue = Arc::clone(self);
        let task = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            f(&queue, &mut Turn(()))
        });
        match tokio::time::timeout(wait, task).await {
            Ok(Ok(r)) => r,
            Ok(Err(e)) => Err(ApiError::internal(what, &e)),
            Err(_) => Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!(
                    "the trial catalog did not answer within {:.1} s ({what})",
                    wait.as_secs_f64()
                ),
            )),
        }
    }

    /// Wake the worker (a full slot means it is already awake).
    pub fn kick(&self) {
        let _ = self.kick.try_send(());
    }

    /// Whether the queue is held.
    pub fn paused(&self) -> bool {
        lock(&self.held).is_some()
    }

    /// Why the queue is held, while it is.
    pub fn held_because(&self) -> Option<String> {
        lock(&self.held).clone()
    }

    /// Hold the queue, saying why.
    pub fn pause(&self, why: &str) {
        *lock(&self.held) = Some(why.to_string());
    }

    /// Let queued trials fly again.
    pub fn unpause(&self) {
        *lock(&self.held) = None;
        self.kick();
    }

    /// Whether the server is shutting down.
    pub fn shutting_down(&self) -> bool {
        self.shutdown.load(Ordering::SeqCst)
    }
}

fn busy(calls: usize, what: &str) -> ApiError {
    ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        format!(
            "the trial catalog is busy: {calls} requests are waiting on it ({what}); try again \
             shortly"
        ),
    )
}

/// The `running` lock; the later ones are taken from it.
pub struct RunningGuard<'a> {
    guard: MutexGuard<'a, Option<Running>>,
    queue: &'a Queue,
}

impl RunningGuard<'_> {
    /// The catalog, with the trial on the board held.
    pub fn catalog(&mut self) -> CatalogGuard<'_> {
        CatalogGuard {
            guard: lock(&self.queue.catalog),
            queue: self.queue,
        }
    }

    /// The batches this server runs, with the trial on the board held.
    pub fn batch_locks(&mut self) -> MutexGuard<'_, Vec<BatchLock>> {
        lock(&self.queue.batch_locks)
    }
}

impl std::ops::Deref for RunningGuard<'_> {
    type Target = Option<Running>;
    fn deref(&self) -> &Self::Target {
        &self.guard
    }
}

impl std::ops::DerefMut for RunningGuard<'_> {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.guard
    }
}

/// The `catalog` lock; the later ones are taken from it.
pub struct CatalogGuard<'a> {
    guard: MutexGuard<'a, Catalog>,
    queue: &'a Queue,
}

impl CatalogGuard<'_> {
    /// The batch store, with the catalog held (a count and an insert in one step).
    pub fn batches(&mut self) -> BatchesGuard<'_> {
        BatchesGuard {
            guard: lock(&self.queue.batches),
            queue: self.queue,
        }
    }
}

impl std::ops::Deref for CatalogGuard<'_> {
    type Target = Catalog;
    fn deref(&self) -> &Self::Target {
        &self.guard
    }
}

/// The `batches` lock; `batch_locks` is taken from it.
pub struct BatchesGuard<'a> {
    guard: MutexGuard<'a, BatchStore>,
    queue: &'a Queue,
}

impl BatchesGuard<'_> {
    /// The batches this server runs, with the store held.
    pub fn batch_locks(&mut self) -> MutexGuard<'_, Vec<BatchLock>> {
        lock(&self.queue.batch_locks)
    }
}

impl std::ops::Deref for BatchesGuard<'_> {
    type Target = BatchStore;
    fn deref(&self) -> &Self::Target {
        &self.guard
    }
}

impl std::ops::DerefMut for BatchesGuard<'_> {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.guard
    }
}
