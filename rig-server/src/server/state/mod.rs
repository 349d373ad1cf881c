//! What the handlers and the server's threads share, split by job. Each part has the locks its
//! job needs and no other; a handler is handed the parts it uses as axum sub-states
//! ([`axum::extract::FromRef`] of [`AppState`]):
//!
//! - [`Queue`] — the catalog, the batch store, the trial on the board, and what may enter the
//!   queue. Its locks are taken in one order, enforced by its types (see [`queue`]).
//! - [`Panel`] — the board panel; its lock is innermost.
//! - [`LiveHub`] — the live viewers and the Foxglove server; no lock.
//! - [`Archive`] — reads of the archives: reports, series, their bounds and cache.
//! - `Desk` — the emergency stop; it needs none of the others to latch.
//! - [`Rig`] — how the operator set the rig up; read-only.
//! - [`Access`] — the token and the login's rate limit.
//!
//! Modules of `server` import one way (checked by `tests/tests/workspace/architecture.rs`): leaves
//! (errors, guards, the desk, messages) ← this state ← the worker and the e-stop's threads ←
//! the handlers ← the front door and the router.

pub mod archive;
pub mod live;
pub mod panel;
pub mod queue;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use axum::extract::FromRef;

use rig_host::boards::BoardOptions;

pub use super::sync::lock;
pub use archive::Archive;
pub use live::{LIVE_BUFFER, LiveHub};
pub use panel::{BoardState, LinkCounters, LinkState, Panel};
pub use queue::{Queue, Running, Turn};

use super::desk::Desk;

/// How the operator set the rig up (read-only while it runs).
pub struct Rig {
    /// The data directory.
    pub data_dir: PathBuf,
    /// How to start boards.
    pub board_opts: BoardOptions,
    /// The fleet's catalog shown on the page (`serve --catalog`).
    pub fleet_catalog: Option<String>,
}

/// Who may use the API.
pub struct Access {
    /// API token.
    pub token: Option<String>,
    /// The login's rate limit.
    pub logins: governor::DefaultDirectRateLimiter,
}

/// Every part, for the server's own threads (the worker, the e-stop's, the front door).
pub struct Shared {
    /// The queue.
    pub queue: Arc<Queue>,
    /// The board panel.
    pub panel: Arc<Panel>,
    /// The live hub.
    pub live: Arc<LiveHub>,
    /// Archive reads.
    pub archive: Arc<Archive>,
    /// The emergency stop.
    pub desk: Arc<Desk>,
    /// The rig's set-up.
    pub rig: Arc<Rig>,
    /// The token.
    pub access: Arc<Access>,
}

impl Shared {
    /// Whether the emergency stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.desk.latched()
    }
}

/// The handlers' state; clones share one server.
#[derive(Clone)]
pub struct AppState {
    /// Every part.
    pub shared: Arc<Shared>,
    /// The trial worker's thread.
    pub worker: Arc<Mutex<Option<JoinHandle<()>>>>,
}

macro_rules! part {
    ($($t:ty => $field:ident),* $(,)?) => {$(
        impl FromRef<AppState> for Arc<$t> {
            fn from_ref(s: &AppState) -> Self {
                Arc::clone(&s.shared.$field)
            }
        }
    )*};
}

part!(Queue => queue, Panel => panel, LiveHub => live, Archive => archive, Desk => desk,
      Rig => rig, Access => access);

impl FromRef<AppState> for Arc<Shared> {
    fn from_ref(s: &AppState) -> Self {
        Arc::clone(&s.shared)
    }
}
