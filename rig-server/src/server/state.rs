//! What the handlers and the worker share.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use tokio::sync::broadcast;

use rig_catalog::batch::BatchStore;
use rig_catalog::batch::runner::BatchLock;
use rig_catalog::catalog::Catalog;
use rig_core::abort::AbortCode;
use rig_core::engine::{TrialControl, TrialReport};
use rig_host::boards::BoardOptions;

use super::guard::{BoardAllowList, Limits};
use super::worker::LiveMessage;

/// Live messages buffered per viewer; a viewer further behind skips ahead (the trial never waits).
pub const LIVE_BUFFER: usize = 256;

/// A poisoned lock only means a thread panicked mid-update; the data is still the best we have.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The state of the link to the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LinkState {
    /// No trial; the rig holds no link (boards are opened per trial).
    Idle,
    /// A trial is opening the board.
    Opening,
    /// Periods are flowing.
    Up,
    /// The last trial lost the board.
    Lost,
}

/// Link counters of the last trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkCounters {
    /// Frames sent.
    pub frames_sent: u64,
    /// Answers received.
    pub frames_received: u64,
    /// Frames corrupted on purpose.
    pub frames_corrupt: u64,
    /// Frames dropped on purpose.
    pub frames_dropped: u64,
    /// Late or missing answers.
    pub deadline_misses: u64,
    /// Bad frames heard from the board.
    pub rx_bad_frames: u64,
}

/// The board panel (`GET /api/board`).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct BoardState {
    /// Board of the running or last trial.
    pub board: String,
    /// Link.
    pub link: LinkState,
    /// What the board said it is (kind, firmware version, controllers).
    #[schema(value_type = Option<Object>)]
    pub hello: Option<protocol::Hello>,
    /// Outputs follow the controller.
    pub armed: bool,
    /// The board reports its failsafe active, or the last trial ended because the board
    /// stopped answering (its failsafe disarms it, and a silent board cannot say so).
    pub failsafe: bool,
    /// The board reports its own emergency-stop latch set.
    pub board_estop: bool,
    /// When the emergency-stop latch last changed and who changed it.
    pub estop: Option<rig_catalog::catalog::EstopLatch>,
    /// When the last trial the emergency stop ended saw the latch and told its board (ms
    /// since the Unix epoch): a press's time subtracted from it is how late the trial acted.
    pub estop_seen_unix_ms: Option<f64>,
    /// Why the queue is held, while it is (see [`Shared::paused`]).
    pub paused_reason: Option<String>,
    /// The trial on the board.
    pub running_trial: Option<String>,
    /// Period reached and periods planned of the running trial.
    #[schema(value_type = Option<[u64; 2]>)]
    pub progress: Option<(u64, u64)>,
    /// Last round trip, µs.
    pub last_rtt_us: Option<f64>,
    /// Last period's lateness, µs.
    pub last_lateness_us: Option<f64>,
    /// Counters of the last finished trial.
    #[schema(value_type = Option<Object>)]
    pub counters: Option<LinkCounters>,
}

impl BoardState {
    fn new() -> Self {
        Self {
            board: "virtual".into(),
            link: LinkState::Idle,
            hello: None,
            armed: false,
            failsafe: false,
            board_estop: false,
            estop: None,
            estop_seen_unix_ms: None,
            paused_reason: None,
            running_trial: None,
            progress: None,
            last_rtt_us: None,
            last_lateness_us: None,
            counters: None,
        }
    }

    /// The engine disarmed the board (or could not reach it) at the end of a trial.
    pub fn after_trial(&mut self, r: &TrialReport) {
        if r.hello.is_some() {
            self.hello = r.hello;
        }
        let code = r.abort_code;
        // The flag from the board's last answer (set per sample by the worker), or silence.
        self.failsafe |= code == Some(AbortCode::BoardSilent);
        self.link = if code.is_some_and(AbortCode::loses_the_link) || self.failsafe {
            LinkState::Lost
        } else {
            LinkState::Idle
        };
        self.armed = false;
        self.running_trial = None;
        self.counters = Some(LinkCounters {
            frames_sent: r.frames_sent,
            frames_received: r.frames_received,
            frames_corrupt: r.frames_corrupt,
            frames_dropped: r.frames_dropped,
            deadline_misses: r.deadline_misses,
            rx_bad_frames: r.rx_bad_frames,
        });
    }
}

/// The trial on the board and its flags.
pub struct Running {
    /// Trial id.
    pub id: String,
    /// Its stop and emergency-stop flags.
    pub ctl: Arc<TrialControl>,
}

/// Shared by handlers and the worker. Lock order: `running`, then `catalog`, then `batches`,
/// then `batch_locks`; `board` (the panel) and the desk's `flying` are innermost, held only to
/// copy or update, never while taking another lock or waiting. A press takes only those two.
pub struct Shared {
    /// The catalog (short statements only; held for microseconds).
    pub catalog: Mutex<Catalog>,
    /// The batch tables on the same file (the worker never takes it; trials of a batch are
    /// queued trials like any other, taken when the batch's lock is in `batch_locks`).
    pub batches: Mutex<BatchStore>,
    /// Locks of the batches this server runs (created here or resumed at start), so a CLI
    /// runner on the same data directory refuses them — and the worker takes queued trials of
    /// these batches only, never of one a CLI runner holds.
    pub batch_locks: Mutex<Vec<BatchLock>>,
    /// Where MCAP files go.
    pub mcap_dir: PathBuf,
    /// The data directory.
    pub data_dir: PathBuf,
    /// Where the catalog is, for the threads that open a connection of their own.
    pub catalog_at: rig_fleet::own_catalog::CatalogAt,
    /// API token.
    pub token: Option<String>,
    /// How to start boards.
    pub board_opts: BoardOptions,
    /// The boards clients may ask for.
    pub allowed_boards: BoardAllowList,
    /// Bounds on what clients may queue.
    pub limits: Limits,
    /// The queue is held (its reason in [`BoardState::paused_reason`]).
    pub paused: AtomicBool,
    /// Live messages, serialised once.
    pub live: broadcast::Sender<Utf8Bytes>,
    /// The Foxglove server, when `serve --foxglove` runs one.
    pub foxglove: Option<Arc<super::foxglove_live::FoxgloveLive>>,
    /// Samples from the trial thread to the live forwarder (bounded; never blocks the trial).
    pub samples: std::sync::mpsc::SyncSender<(Arc<str>, rig_core::engine::LiveSample)>,
    /// Board panel.
    pub board: Mutex<BoardState>,
    /// The trial on the board.
    pub running: Mutex<Option<Running>>,
    /// Wakes the worker.
    pub kick: std::sync::mpsc::SyncSender<()>,
    /// Ends the worker.
    pub shutdown: AtomicBool,
    /// Batch reports, one at a time.
    pub reader: super::reader::Reader,
    /// Series requests running or waiting, at most `SERIES_AT_ONCE + SERIES_WAITING`.
    pub series_admitted: tokio::sync::Semaphore,
    /// Series reads running now (child processes), at most `SERIES_AT_ONCE`.
    pub series_running: tokio::sync::Semaphore,
    /// Series answers of finished trials.
    pub series_cache: Mutex<super::series::SeriesCache>,
    /// The watch on an idle physical board (`serve --watch-board`).
    pub watch: Option<Arc<super::board_watch::BoardWatch>>,
    /// The fleet's catalog shown on the page (`serve --catalog`).
    pub fleet_catalog: Option<String>,
    /// Handler calls into the catalog (and the locks beside it) running or waiting on the
    /// blocking pool, at most [`CATALOG_CALLS`]; see [`Shared::blocking`].
    pub catalog_calls: Arc<tokio::sync::Semaphore>,
    /// The emergency stop's own path (see `super::estop`).
    pub desk: super::estop::Desk,
    /// The login's rate limit.
    pub logins: governor::DefaultDirectRateLimiter,
}

/// Handler calls that may wait on the catalog at once; one more is a 503 at once.
pub const CATALOG_CALLS: usize = 16;

/// The longest a handler waits for the catalog before it answers 503 (the database's own
/// timeout, `rig_catalog::db::PG_ANSWER`, comes first; this bounds the wait for the locks).
pub const CATALOG_WAIT: std::time::Duration = std::time::Duration::from_secs(8);

impl Shared {
    /// Take the port of `spec` from the board watch while the guard lives (nothing when it is
    /// not the watched board). Blocks up to [`super::board_watch::HAND_OVER`].
    pub fn lease_port(
        &self,
        spec: &rig_core::config::BoardSpec,
    ) -> Option<super::board_watch::PortLease<'_>> {
        self.watch
            .as_deref()
            .filter(|w| w.watches(spec))
            .map(super::board_watch::BoardWatch::lease)
    }
}

impl Shared {
    /// Run `f` on the blocking pool: everything that takes the catalog, the batch store or the
    /// `running` lock from a handler goes through here, so the async workers never wait on a
    /// database or a lock. At most [`CATALOG_CALLS`] at once (503 beyond); a call not done
    /// within [`CATALOG_WAIT`] is a 503 naming `what` (it finishes, unseen, when it can).
    pub async fn blocking<T: Send + 'static>(
        self: &Arc<Self>,
        what: &'static str,
        f: impl FnOnce(&Shared) -> Result<T, super::error::ApiError> + Send + 'static,
    ) -> Result<T, super::error::ApiError> {
        self.blocking_for(CATALOG_WAIT, what, f).await
    }

    /// [`Shared::blocking`], answering 503 after `wait` instead.
    pub async fn blocking_for<T: Send + 'static>(
        self: &Arc<Self>,
        wait: std::time::Duration,
        what: &'static str,
        f: impl FnOnce(&Shared) -> Result<T, super::error::ApiError> + Send + 'static,
    ) -> Result<T, super::error::ApiError> {
        use super::error::ApiError;
        use axum::http::StatusCode;
        let permit = Arc::clone(&self.catalog_calls)
            .try_acquire_owned()
            .map_err(|_| {
                ApiError::new(
                    StatusCode::SERVICE_UNAVAILABLE,
                    format!(
                        "the trial catalog is busy: {CATALOG_CALLS} requests are waiting on it \
                         ({what}); try again shortly"
                    ),
                )
            })?;
        let shared = Arc::clone(self);
        let task = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            f(&shared)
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

    /// Send to every live viewer; nobody listening is fine.
    pub fn broadcast(&self, msg: &LiveMessage<'_>) {
        if let Some(text) = msg.to_text() {
            let _ = self.live.send(text);
        }
        if let Some(f) = &self.foxglove {
            f.message(msg);
        }
    }

    /// Wake the worker (a full slot means it is already awake).
    pub fn kick(&self) {
        let _ = self.kick.try_send(());
    }

    pub(super) fn new_board_state() -> BoardState {
        BoardState::new()
    }

    /// Whether the emergency stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.desk.latched()
    }

    /// Hold the queue, saying why.
    pub fn pause(&self, why: &str) {
        self.paused.store(true, Ordering::SeqCst);
        lock(&self.board).paused_reason = Some(why.to_string());
    }

    /// Let queued trials fly again.
    pub fn unpause(&self) {
        self.paused.store(false, Ordering::SeqCst);
        lock(&self.board).paused_reason = None;
        self.kick();
    }
}
