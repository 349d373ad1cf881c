//! The e-stop's desk: the latch, the id of the trial on the board and the channels to the
//! e-stop's own threads. It depends on nothing else of the server, so a press reaches it from
//! any thread (the front door's, the local socket's, the blocking pool) with nothing between.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use serde::Serialize;

use rig_core::config::BoardSpec;

use super::sync::lock;

/// What telling an idle board came to.
#[derive(Serialize, utoipa::ToSchema)]
pub struct IdleBoard {
    /// The board.
    pub board: String,
    /// It acknowledged.
    pub acknowledged: bool,
    /// What came of it.
    pub detail: String,
}

/// Presses waiting for each after-work thread; more are latched and answered all the same.
pub const AFTER_QUEUE: usize = 64;

/// The emergency stop's own path, shared by the front door's thread, the local socket's
/// thread, the router's handler and the trial worker. `super::estop::press` sets the latch the trial reads
/// each period, and answers, without the async runtime, the catalog, the network or any lock a
/// request holds across a wait (it copies the id of the trial on the board and, with none,
/// the name of the last board). What comes after the latch runs on two threads of its own
/// (`super::estop::start_desk`): one tells an idle physical board (the press waits for its
/// acknowledgement, up to `super::estop::IDLE_ACK`); one writes the latch to the catalog on a connection of
/// its own and tells the viewers (the press waits up to `super::estop::PERSIST_WAIT`). Their failing never
/// un-presses anything.
pub struct Desk {
    /// The emergency-stop latch every trial the worker flies is handed and checks each period
    /// and before arming; only a release clears it.
    latch: Arc<AtomicBool>,
    flying: Mutex<Option<Arc<str>>>,
    /// The recording thread is on an earlier press (a slow catalog): a press does not wait.
    pub recording: AtomicBool,
    /// To the thread that tells an idle board.
    pub board: OnceLock<std::sync::mpsc::SyncSender<ToBoard>>,
    /// To the thread that records a press.
    pub record: OnceLock<std::sync::mpsc::SyncSender<ToRecord>>,
}

/// Tell this idle board.
pub struct ToBoard {
    /// The board.
    pub spec: BoardSpec,
    /// Where the answer goes.
    pub done: std::sync::mpsc::SyncSender<IdleBoard>,
}

/// Record one press.
pub struct ToRecord {
    /// Who pressed.
    pub by: &'static str,
    /// Why.
    pub note: &'static str,
    /// Where the answer goes.
    pub done: std::sync::mpsc::SyncSender<Recorded>,
}

/// What recording a press came to.
pub struct Recorded {
    /// The catalog holds the latch.
    pub persisted: bool,
    /// Queued trials the latch holds, when the catalog said.
    pub queued: Option<u64>,
}

impl Desk {
    /// A desk whose latch starts `latched` (as the catalog last recorded it).
    pub fn new(latched: bool) -> Self {
        Self {
            latch: Arc::new(AtomicBool::new(latched)),
            flying: Mutex::new(None),
            recording: AtomicBool::new(false),
            board: OnceLock::new(),
            record: OnceLock::new(),
        }
    }

    /// Set the latch: the running trial sees it at its next period.
    pub fn latch_now(&self) {
        self.latch.store(true, Ordering::SeqCst);
    }

    /// Clear the latch (a person released it).
    pub fn clear(&self) {
        self.latch.store(false, Ordering::SeqCst);
    }

    /// Whether it is latched.
    pub fn latched(&self) -> bool {
        self.latch.load(Ordering::SeqCst)
    }

    /// The latch itself, for a trial's controls.
    pub fn latch(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.latch)
    }

    /// The trial worker says which trial is on the board (`None` once it has ended).
    pub fn set_flying(&self, id: Option<&str>) {
        *lock(&self.flying) = id.map(Arc::from);
    }

    /// The trial on the board.
    pub fn flying(&self) -> Option<String> {
        lock(&self.flying).as_deref().map(str::to_string)
    }
}
