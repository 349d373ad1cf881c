//! The emergency stop and the queue hold.
//!
//! - A press ([`press`]: `POST /api/estop` answered by the front door's own thread, the
//!   local socket [`SOCKET`] for `rig-server estop press`, the watcher below) sets the latch
//!   flag first, without the async runtime, the catalog or any lock a request holds (the
//!   running trial sees it at its next period and sends `EmergencyStop` to the board); then a
//!   thread of its own tells an idle physical board the last trial flew, and persists the
//!   latch in the catalog, so it outlives a restart, a crash or `kill -9`.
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

use super::desk::{AFTER_QUEUE, Desk, IdleBoard, Recorded, ToBoard, ToRecord};
use super::error::ApiError;
use super::error::ErrorBody;
use super::message::LiveMessage;
use super::state::{LiveHub, Queue, Shared};

/// How often the watcher reads the catalog's latch.
pub const WATCH: Duration = Duration::from_millis(200);

/// How long an idle board has to acknowledge a command.
pub const IDLE_ACK: Duration = Duration::from_millis(500);

/// What `POST /api/estop` did.
#[derive(Serialize, utoipa::ToSchema)]
pub struct EstopResult {
    estop_latched: bool,
    stopped_trial: Option<String>,
    /// Queued trials held by the latch (they stay queued); `null` when the catalog did not
    /// say in time.
    queued: Option<u64>,
    /// Whether the latch reached the catalog by the time of this answer (it holds across a
    /// restart only then; `GET /api/board`'s `estop` shows when it does).
    persisted: bool,
    /// With no trial running, a physical board (serial or TCP) is told directly; `None` when
    /// there is no such board (a virtual or QEMU board exists only during a trial).
    idle_board: Option<IdleBoard>,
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
    if let Some(w) = &shared.panel.watch {
        return Some(w.spec().clone());
    }
    let name = shared.panel.update(|b| b.board.clone());
    match BoardSpec::parse(&name) {
        Ok(spec @ (BoardSpec::Serial { .. } | BoardSpec::Tcp { .. }))
            if shared.queue.allowed_boards.allows(&spec) =>
        {
            Some(spec)
        }
        _ => None,
    }
}

/// `POST /api/estop` on the router. The front door (`super::door`) answers the same path
/// itself, on its own thread, before a request reaches the router; this handler serves what
/// comes another way (a test's router, a future listener).
#[utoipa::path(post, path = "/api/estop", tag = "rig",
    responses((status = 200, description = "Latched: the running trial disarms, nothing arms until a person releases it", body = EstopResult)))]
pub async fn press_api(State(shared): State<Arc<Shared>>) -> Result<Json<EstopResult>, ApiError> {
    // First, before anything else: the flag every trial checks each period.
    shared.desk.latch_now();
    let result = tokio::task::spawn_blocking(move || {
        press(&shared, "api", "emergency stop from the dashboard")
    })
    .await
    .map_err(|e| ApiError::internal("running the emergency stop", &e))?;
    Ok(Json(result))
}

/// How long a press's answer waits for the catalog to hold the latch (the trial has the latch
/// already; the answer says whether the catalog has it yet, `GET /api/board` says when).
pub const PERSIST_WAIT: Duration = Duration::from_millis(20);

/// Start the after-work threads of `shared`'s desk.
pub fn start_desk(shared: &Arc<Shared>) -> std::io::Result<()> {
    let (to_board, boards) = std::sync::mpsc::sync_channel::<ToBoard>(AFTER_QUEUE);
    let for_board = Arc::clone(shared);
    Queue::thread("estop-board", move |turn| {
        for job in boards {
            // Under `running`, so no trial opens the port meanwhile; the board watch hands the
            // port over first.
            let _running = for_board.queue.running(turn);
            let _port = for_board.panel.lease_port(&job.spec);
            let told = tell_idle_board(
                &job.spec,
                &for_board.rig.board_opts,
                protocol::Command::EmergencyStop,
                "acknowledged the emergency stop and latched it",
            );
            let _ = job.done.try_send(told);
        }
    })?;
    let (to_record, records) = std::sync::mpsc::sync_channel::<ToRecord>(AFTER_QUEUE);
    let for_record = Arc::clone(shared);
    std::thread::Builder::new()
        .name("estop-record".into())
        .spawn(move || record(&for_record, &records))?;
    let _ = shared.desk.board.set(to_board);
    let _ = shared.desk.record.set(to_record);
    Ok(())
}

/// Press the emergency stop: latch first, then the idle board (with no trial flying), then a
/// bounded wait for the catalog. Called from threads that may block: the front door's, the
/// local socket's, the blocking pool.
pub fn press(shared: &Shared, by: &'static str, note: &'static str) -> EstopResult {
    let desk = &shared.desk;
    desk.latch_now();
    let stopped_trial = desk.flying();
    let idle_board = if stopped_trial.is_none() {
        idle_physical_board(shared).map(|spec| {
            let board = spec.to_string();
            let (done, told) = std::sync::mpsc::sync_channel(1);
            let sent = desk
                .board
                .get()
                .is_some_and(|tx| tx.try_send(ToBoard { spec, done }).is_ok());
            let answer = sent
                .then(|| {
                    told.recv_timeout(IDLE_ACK + Duration::from_millis(100))
                        .ok()
                })
                .flatten();
            answer.unwrap_or_else(|| IdleBoard {
                detail: format!("{board} did not acknowledge in time"),
                board,
                acknowledged: false,
            })
        })
    } else {
        None
    };
    let (done, recorded) = std::sync::mpsc::sync_channel(1);
    // A catalog still busy with an earlier press will not answer this one in time.
    let wait = if desk.recording.load(Ordering::SeqCst) {
        Duration::ZERO
    } else {
        PERSIST_WAIT
    };
    let sent = desk
        .record
        .get()
        .is_some_and(|tx| tx.try_send(ToRecord { by, note, done }).is_ok());
    if !sent {
        tracing::error!(
            "the emergency stop's recording thread is not taking presses; latched in memory \
             only"
        );
    }
    let recorded = sent.then(|| recorded.recv_timeout(wait).ok()).flatten();
    EstopResult {
        estop_latched: true,
        stopped_trial,
        queued: recorded.as_ref().and_then(|r| r.queued),
        persisted: recorded.is_some_and(|r| r.persisted),
        idle_board,
    }
}

/// The recording thread: each press into the catalog (a connection of its own), then to the
/// viewers.
fn record(shared: &Shared, presses: &std::sync::mpsc::Receiver<ToRecord>) {
    let mut catalog: Option<Catalog> = None;
    for press in presses {
        shared.desk.recording.store(true, Ordering::SeqCst);
        if catalog.is_none() {
            match shared.queue.catalog_at.open() {
                Ok(c) => catalog = Some(c),
                Err(e) => tracing::error!(
                    "the emergency stop cannot open the catalog to record the latch: {e}"
                ),
            }
        }
        let (persisted, queued) = match &catalog {
            None => (false, None),
            Some(c) => match c.set_estop_latch(true, press.by, press.note) {
                Ok(l) => {
                    shared.panel.update(|b| b.estop = Some(l));
                    (true, c.queued().ok())
                }
                Err(e) => {
                    // Still latched in memory: nothing arms while this server runs.
                    tracing::error!("the emergency stop could not be persisted: {e}");
                    (false, None)
                }
            },
        };
        let stopped_trial = shared.desk.flying();
        tracing::warn!(
            "emergency stop ({}): trial {stopped_trial:?} stopped, {} queued trial(s) held{}",
            press.by,
            queued.map_or("?".into(), |q| q.to_string()),
            if persisted {
                ""
            } else {
                "; NOT recorded in the catalog (held in memory while this server runs)"
            }
        );
        shared.live.broadcast(&LiveMessage::Estop {
            stopped_trial: stopped_trial.as_deref(),
            queued: queued.unwrap_or(0),
        });
        let _ = press.done.try_send(Recorded { persisted, queued });
        shared.desk.recording.store(false, Ordering::SeqCst);
    }
}

/// The local path for `rig-server estop press` on the same machine: a Unix socket in the data
/// directory, [`SOCKET`], owner-only. A line `press` latches through `press` and is
/// answered with the result's JSON on one line; `status` with `{"estop_latched": …}`.
pub const SOCKET: &str = "estop.sock";

/// Listen on `DATA_DIR/estop.sock` on a thread of its own. A socket file left by a server
/// that is gone is replaced (one server per data directory holds the catalog).
pub fn serve_local(shared: &Arc<Shared>) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::net::UnixListener;
    let path = shared.rig.data_dir.join(SOCKET);
    if path.exists() {
        std::fs::remove_file(&path)
            .map_err(|e| anyhow::anyhow!("removing the stale {}: {e}", path.display()))?;
    }
    let listener = UnixListener::bind(&path)
        .map_err(|e| anyhow::anyhow!("listening on {}: {e}", path.display()))?;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
        .map_err(|e| anyhow::anyhow!("making {} owner-only: {e}", path.display()))?;
    let shared = Arc::clone(shared);
    std::thread::Builder::new()
        .name("estop-local".into())
        .spawn(move || {
            for conn in listener.incoming() {
                match conn {
                    Ok(c) => local_press(&shared, c),
                    Err(e) => {
                        tracing::warn!("the e-stop socket: {e}");
                        std::thread::sleep(Duration::from_millis(10));
                    }
                }
            }
        })?;
    Ok(())
}

/// One request on the local socket: a line of at most 64 bytes within a second.
fn local_press(shared: &Shared, conn: std::os::unix::net::UnixStream) {
    use std::io::{BufRead, Read, Write};
    let _ = conn.set_read_timeout(Some(Duration::from_secs(1)));
    let _ = conn.set_write_timeout(Some(Duration::from_secs(1)));
    let mut line = String::new();
    let mut reader = std::io::BufReader::new((&conn).take(64));
    if reader.read_line(&mut line).is_err() {
        return;
    }
    let answer = match line.trim() {
        "press" => serde_json::to_value(press(
            shared,
            "cli",
            "rig-server estop press (local socket)",
        ))
        .unwrap_or_default(),
        "status" => serde_json::json!({ "estop_latched": shared.estop_latched() }),
        other => serde_json::json!({
            "error": format!("unknown request {other:?}: press or status")
        }),
    };
    let _ = writeln!(&conn, "{answer}");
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
pub async fn release(State(shared): State<Arc<Shared>>) -> Result<Json<ReleaseResult>, ApiError> {
    let for_release = Arc::clone(&shared);
    let result = shared
        .queue
        .operator("releasing the emergency stop", move |queue, turn| {
            release_on(&for_release, queue, turn)
        })
        .await?;
    tracing::warn!(
        "emergency stop released on the dashboard; {} queued trial(s) held until resumed",
        result.queued
    );
    shared.live.broadcast(&LiveMessage::EstopReleased {
        queued: result.queued,
    });
    Ok(Json(result))
}

/// The release, under `running` (so no trial starts meanwhile), the catalog first: if it cannot
/// record the release, the latch stays.
fn release_on(
    shared: &Shared,
    queue: &Queue,
    turn: &mut super::state::Turn,
) -> Result<ReleaseResult, ApiError> {
    let mut running = queue.running(turn);
    if let Some(r) = running.as_ref() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "trial {} is still stopping; release the emergency stop once it has ended",
                r.id
            ),
        ));
    }
    let (latch, queued) = {
        let catalog = running.catalog();
        let l = catalog.set_estop_latch(false, "api", "released on the dashboard")?;
        (l, catalog.queued()?)
    };
    shared.panel.update(|b| b.estop = Some(latch));
    if queued > 0 {
        queue.pause("the emergency stop was released; resume to fly the queued trials");
    }
    shared.desk.clear();
    let board = idle_physical_board(shared).map(|spec| {
        let _port = shared.panel.lease_port(&spec);
        tell_idle_board(
            &spec,
            &shared.rig.board_opts,
            protocol::Command::ClearEmergencyStop,
            "cleared its emergency-stop latch",
        )
    });
    drop(running);
    Ok(ReleaseResult {
        estop_latched: false,
        queue_paused: queue.paused(),
        queued,
        board,
    })
}

/// What the queue is doing.
#[derive(Serialize, utoipa::ToSchema)]
pub struct QueueResult {
    queue_paused: bool,
    queued: u64,
}

async fn queue_result(queue: &Arc<Queue>) -> Result<QueueResult, ApiError> {
    let queued = queue
        .blocking("counting the queue", |q, t| Ok(q.catalog(t).queued()?))
        .await?;
    Ok(QueueResult {
        queue_paused: queue.paused(),
        queued,
    })
}

/// `POST /api/queue/resume`: fly what is queued. Refused while the emergency stop is latched.
#[utoipa::path(post, path = "/api/queue/resume", tag = "rig",
    responses(
        (status = 200, body = QueueResult),
        (status = 409, description = "The emergency stop is latched", body = ErrorBody),
    ))]
pub async fn resume(
    State(queue): State<Arc<Queue>>,
    State(desk): State<Arc<Desk>>,
    State(live): State<Arc<LiveHub>>,
) -> Result<Json<QueueResult>, ApiError> {
    if desk.latched() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "the emergency stop is latched; release it (POST /api/estop/release) before \
             resuming the queue",
        ));
    }
    queue.unpause();
    live.broadcast(&LiveMessage::Queue {
        paused: false,
        reason: None,
    });
    Ok(Json(queue_result(&queue).await?))
}

/// `POST /api/queue/pause`: hold queued trials (the running one flies on).
#[utoipa::path(post, path = "/api/queue/pause", tag = "rig",
    responses((status = 200, body = QueueResult)))]
pub async fn pause(
    State(queue): State<Arc<Queue>>,
    State(live): State<Arc<LiveHub>>,
) -> Result<Json<QueueResult>, ApiError> {
    let why = "held by the operator";
    queue.pause(why);
    live.broadcast(&LiveMessage::Queue {
        paused: true,
        reason: Some(why),
    });
    Ok(Json(queue_result(&queue).await?))
}

/// Follow the catalog's latch: a press from another process (`rig-server estop press`) latches
/// this server too, and stops its trial; a release there, newer than what this server last
/// saw, releases it and holds the queue. Runs until shutdown.
pub fn watch(shared: &Shared) {
    let catalog = match shared.queue.catalog_at.open() {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("the emergency-stop watcher cannot open the catalog: {e}");
            return;
        }
    };
    while !shared.queue.shutting_down() {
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
    let seen = shared.panel.update(|b| b.estop.clone());
    let newer = seen
        .as_ref()
        .is_none_or(|s| stored.changed_ms > s.changed_ms);
    let latched = shared.estop_latched();
    if stored.latched && !latched {
        shared.desk.latch_now();
        tracing::warn!(
            "emergency stop latched by {} ({}); nothing arms until it is released",
            stored.by,
            stored.note
        );
        shared.panel.update(|b| b.estop = Some(stored));
        let flying = shared.desk.flying();
        shared.live.broadcast(&LiveMessage::Estop {
            stopped_trial: flying.as_deref(),
            queued: catalog.queued().unwrap_or(0),
        });
    } else if !stored.latched && latched && newer {
        let queued = catalog.queued().unwrap_or(0);
        if queued > 0 {
            shared
                .queue
                .pause("the emergency stop was released; resume to fly the queued trials");
        }
        shared.desk.clear();
        tracing::warn!("emergency stop released by {} ({})", stored.by, stored.note);
        shared.panel.update(|b| b.estop = Some(stored));
        shared
            .live
            .broadcast(&LiveMessage::EstopReleased { queued });
    }
}
