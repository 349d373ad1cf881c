//! The emergency stop and the queue hold.
//!
//! - `POST /api/estop` sets the latch flag first, before any lock is taken (the running trial
//!   sees it at its next period and sends `EmergencyStop` to the board), then persists it in the
//!   catalog, so it outlives a restart, a crash or `kill -9`. With no trial running, an allowed
//!   physical board the last trial flew is told directly.
//! - Queued trials stay queued while it is latched; nothing arms.
//! - `POST /api/estop/release` is the only way the server clears it (`rig-server estop release`
//!   is the other, from the command line). Only then is `ClearEmergencyStop` sent to a board; the
//!   queue stays held until `POST /api/queue/resume`, so releasing never starts motors by
//!   itself.
//! - A latch set or released by another process on the same data directory is picked up by a
//!   watcher thread within [`WATCH`].

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::Serialize;

use rig_catalog::catalog::{Catalog, EstopLatch};
use rig_core::config::BoardSpec;
use rig_host::boards::BoardOptions;

use super::AppState;
use super::error::ApiError;
use super::error::ErrorBody;
use super::state::{Shared, lock};
use super::worker::LiveMessage;

/// How often the watcher reads the catalog's latch.
pub const WATCH: Duration = Duration::from_millis(200);

/// How long an idle board has to acknowledge a command.
const IDLE_ACK: Duration = Duration::from_millis(500);

/// What `POST /api/estop` did.
#[derive(Serialize, utoipa::ToSchema)]
pub struct EstopResult {
    estop_latched: bool,
    stopped_trial: Option<String>,
    /// Queued trials held by the latch (they stay queued).
    queued: u64,
    /// Whether the latch reached the catalog (it holds across a restart only then).
    persisted: bool,
    /// With no trial running, a physical board (serial or TCP) is told directly; `None` when
    /// there is no such board (a virtual or QEMU board exists only during a trial).
    idle_board: Option<IdleBoard>,
}

/// What telling an idle board came to.
#[derive(Serialize, utoipa::ToSchema)]
pub struct IdleBoard {
    board: String,
    acknowledged: bool,
    detail: String,
}

/// Open the link to an idle physical board, send `command`, wait for its Ack.
pub fn tell_idle_board(
    spec: &BoardSpec,
    opts: &BoardOptions,
    command: protocol::Command,
    done: &str,
) -> IdleBoard {
    let board = spec.to_string();
    match rig_host::boards::tell(spec, opts, command, IDLE_ACK) {
        Ok(()) => IdleBoard {
            detail: format!("{board} {done}"),
            board,
            acknowledged: true,
        },
        Err(e) => IdleBoard {
            detail: format!("could not tell {board}: {e:#}"),
            board,
            acknowledged: false,
        },
    }
}

/// The watched board (`serve --watch-board`), else the last board if it is a physical one the
/// operator allows (only those are opened idle).
fn idle_physical_board(shared: &Shared) -> Option<BoardSpec> {
    if let Some(w) = &shared.watch {
        return Some(w.spec().clone());
    }
    let name = lock(&shared.board).board.clone();
    match BoardSpec::parse(&name) {
        Ok(spec @ (BoardSpec::Serial { .. } | BoardSpec::Tcp { .. }))
            if shared.allowed_boards.allows(&spec) =>
        {
            Some(spec)
        }
        _ => None,
    }
}

/// `POST /api/estop`.
#[utoipa::path(post, path = "/api/estop", tag = "rig",
    responses((status = 200, description = "Latched: the running trial disarms, nothing arms until a person releases it", body = EstopResult)))]
pub async fn press(State(state): State<AppState>) -> Result<Json<EstopResult>, ApiError> {
    // First, before any lock or await: the flag every trial checks each period.
    state.shared.estop.store(true, Ordering::SeqCst);
    let shared = Arc::clone(&state.shared);
    let result = tokio::task::spawn_blocking(move || {
        let stopped_trial = lock(&shared.running).as_ref().map(|r| r.id.clone());
        let (persisted, queued) = {
            let catalog = lock(&shared.catalog);
            let stored = catalog.set_estop_latch(true, "api", "emergency stop from the dashboard");
            let queued = catalog.queued().unwrap_or(0);
            match stored {
                Ok(l) => {
                    lock(&shared.board).estop = Some(l);
                    (true, queued)
                }
                Err(e) => {
                    // Still latched in memory: nothing arms while this server runs.
                    tracing::error!("the emergency stop could not be persisted: {e}");
                    (false, queued)
                }
            }
        };
        let idle_board = if stopped_trial.is_none() {
            idle_physical_board(&shared).map(|spec| {
                // Under `running`, so no trial opens the port meanwhile; the board watch hands
                // the port over first.
                let _running = lock(&shared.running);
                let _port = shared.lease_port(&spec);
                tell_idle_board(
                    &spec,
                    &shared.board_opts,
                    protocol::Command::EmergencyStop,
                    "acknowledged the emergency stop and latched it",
                )
            })
        } else {
            None
        };
        EstopResult {
            estop_latched: true,
            stopped_trial,
            queued,
            persisted,
            idle_board,
        }
    })
    .await
    .map_err(|e| ApiError::internal("running the emergency stop", &e))?;
    tracing::warn!(
        "emergency stop: trial {:?} stopped, {} queued trial(s) held{}",
        result.stopped_trial,
        result.queued,
        result
            .idle_board
            .as_ref()
            .map(|i| format!("; {}", i.detail))
            .unwrap_or_default()
    );
    state.shared.broadcast(&LiveMessage::Estop {
        stopped_trial: result.stopped_trial.as_deref(),
        queued: result.queued,
    });
    Ok(Json(result))
}

/// What `POST /api/estop/release` did.
#[derive(Serialize, utoipa::ToSchema)]
pub struct ReleaseResult {
    estop_latched: bool,
    /// The queue is held until it is resumed (when anything is queued).
    queue_paused: bool,
    queued: u64,
    /// An allowed physical board told to clear its own latch.
    board: Option<IdleBoard>,
}

/// `POST /api/estop/release`: the person at the rig releases the latch. Refused while the
/// stopped trial is still winding down.
#[utoipa::path(post, path = "/api/estop/release", tag = "rig",
    responses(
        (status = 200, description = "Released; the queue stays paused until resumed", body = ReleaseResult),
        (status = 409, description = "The stopped trial is still winding down", body = ErrorBody),
    ))]
pub async fn release(State(state): State<AppState>) -> Result<Json<ReleaseResult>, ApiError> {
    let shared = Arc::clone(&state.shared);
    let result = tokio::task::spawn_blocking(move || {
        let running = lock(&shared.running);
        if let Some(r) = running.as_ref() {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                format!(
                    "trial {} is still stopping; release the emergency stop once it has ended",
                    r.id
                ),
            ));
        }
        let queued = {
            let catalog = lock(&shared.catalog);
            // The catalog first: if it cannot record the release, the latch stays.
            let l = catalog.set_estop_latch(false, "api", "released on the dashboard")?;
            lock(&shared.board).estop = Some(l);
            catalog.queued()?
        };
        if queued > 0 {
            shared.pause("the emergency stop was released; resume to fly the queued trials");
        }
        shared.estop.store(false, Ordering::SeqCst);
        let board = idle_physical_board(&shared).map(|spec| {
            let _port = shared.lease_port(&spec);
            tell_idle_board(
                &spec,
                &shared.board_opts,
                protocol::Command::ClearEmergencyStop,
                "cleared its emergency-stop latch",
            )
        });
        drop(running);
        Ok(ReleaseResult {
            estop_latched: false,
            queue_paused: shared.paused.load(Ordering::SeqCst),
            queued,
            board,
        })
    })
    .await
    .map_err(|e| ApiError::internal("releasing the emergency stop", &e))??;
    tracing::warn!(
        "emergency stop released on the dashboard; {} queued trial(s) held until resumed",
        result.queued
    );
    state.shared.broadcast(&LiveMessage::EstopReleased {
        queued: result.queued,
    });
    Ok(Json(result))
}

/// What the queue is doing.
#[derive(Serialize, utoipa::ToSchema)]
pub struct QueueResult {
    queue_paused: bool,
    queued: u64,
}

fn queue_result(shared: &Shared) -> Result<QueueResult, ApiError> {
    Ok(QueueResult {
        queue_paused: shared.paused.load(Ordering::SeqCst),
        queued: lock(&shared.catalog).queued()?,
    })
}

/// `POST /api/queue/resume`: fly what is queued. Refused while the emergency stop is latched.
#[utoipa::path(post, path = "/api/queue/resume", tag = "rig",
    responses(
        (status = 200, body = QueueResult),
        (status = 409, description = "The emergency stop is latched", body = ErrorBody),
    ))]
pub async fn resume(State(state): State<AppState>) -> Result<Json<QueueResult>, ApiError> {
    if state.shared.estop_latched() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "the emergency stop is latched; release it (POST /api/estop/release) before \
             resuming the queue",
        ));
    }
    state.shared.unpause();
    state.shared.broadcast(&LiveMessage::Queue {
        paused: false,
        reason: None,
    });
    Ok(Json(queue_result(&state.shared)?))
}

/// `POST /api/queue/pause`: hold queued trials (the running one flies on).
#[utoipa::path(post, path = "/api/queue/pause", tag = "rig",
    responses((status = 200, body = QueueResult)))]
pub async fn pause(State(state): State<AppState>) -> Result<Json<QueueResult>, ApiError> {
    let why = "held by the operator";
    state.shared.pause(why);
    state.shared.broadcast(&LiveMessage::Queue {
        paused: true,
        reason: Some(why),
    });
    Ok(Json(queue_result(&state.shared)?))
}

/// Follow the catalog's latch: a press from another process (`rig-server estop press`) latches
/// this server too, and stops its trial; a release there, newer than what this server last
/// saw, releases it and holds the queue. Runs until shutdown.
pub fn watch(shared: &Shared) {
    let catalog = match shared.catalog_at.open() {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("the emergency-stop watcher cannot open the catalog: {e}");
            return;
        }
    };
    while !shared.shutdown.load(Ordering::SeqCst) {
        std::thread::sleep(WATCH);
        let stored = match catalog.estop_latch() {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!("reading the emergency-stop latch: {e}");
                continue;
            }
        };
        follow(shared, &catalog, stored);
    }
}

fn follow(shared: &Shared, catalog: &Catalog, stored: EstopLatch) {
    let seen = lock(&shared.board).estop.clone();
    let newer = seen
        .as_ref()
        .is_none_or(|s| stored.changed_ms > s.changed_ms);
    let latched = shared.estop_latched();
    if stored.latched && !latched {
        shared.estop.store(true, Ordering::SeqCst);
        tracing::warn!(
            "emergency stop latched by {} ({}); nothing arms until it is released",
            stored.by,
            stored.note
        );
        lock(&shared.board).estop = Some(stored);
        shared.broadcast(&LiveMessage::Estop {
            stopped_trial: lock(&shared.running).as_ref().map(|r| r.id.as_str()),
            queued: catalog.queued().unwrap_or(0),
        });
    } else if !stored.latched && latched && newer {
        let queued = catalog.queued().unwrap_or(0);
        if queued > 0 {
            shared.pause("the emergency stop was released; resume to fly the queued trials");
        }
        shared.estop.store(false, Ordering::SeqCst);
        tracing::warn!("emergency stop released by {} ({})", stored.by, stored.note);
        lock(&shared.board).estop = Some(stored);
        shared.broadcast(&LiveMessage::EstopReleased { queued });
    }
}
