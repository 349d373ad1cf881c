//! The trial worker: one std::thread (the engine blocks and paces in real time, so it must not
//! share tokio's workers) that takes queued trials from the catalog one at a time.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::RecvTimeoutError;
use std::time::Duration;

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;

use rig_catalog::catalog::{Catalog, CatalogStatus, TrialRow};
use rig_core::abort::{Abort, AbortCode, panic_message};
use rig_core::config::TrialSpec;
use rig_core::engine::{LiveSample, TrialControl, TrialReport};

use super::state::{LinkState, Running, Shared, lock};

/// How often the worker looks at the catalog without being kicked (another process may queue).
const POLL: Duration = Duration::from_millis(500);

/// What the live WebSocket carries, one JSON object per message.
#[derive(Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LiveMessage<'a> {
    /// A trial took the board.
    Started {
        /// Trial id.
        trial_id: &'a str,
        /// Board.
        board: &'a str,
        /// Controller.
        controller: &'a str,
        /// Scenario.
        scenario: &'a str,
        /// Control rate, Hz.
        rate_hz: f64,
        /// Planned length, s.
        duration_s: f64,
    },
    /// One decimated sample (~50 Hz of simulated time).
    Sample {
        /// Trial id.
        trial_id: &'a str,
        /// The sample.
        #[serde(flatten)]
        sample: &'a LiveSample,
    },
    /// A trial ended.
    Finished {
        /// Trial id.
        trial_id: &'a str,
        /// How.
        status: CatalogStatus,
        /// Why it was aborted.
        abort_reason: Option<&'a str>,
        /// Why it was aborted, as a stable code.
        abort_code: Option<AbortCode>,
        /// Its metrics.
        report: Option<&'a TrialReport>,
    },
    /// The operator pressed the emergency stop.
    Estop {
        /// The trial it stopped.
        stopped_trial: Option<&'a str>,
        /// Queued trials it holds (they stay queued until a release and a resume).
        queued: u64,
    },
    /// The emergency stop was released; the queue stays held until it is resumed.
    EstopReleased {
        /// Queued trials waiting for a resume.
        queued: u64,
    },
    /// The queue was held or let go.
    Queue {
        /// Held.
        paused: bool,
        /// Why, when held.
        reason: Option<&'a str>,
    },
}

impl LiveMessage<'_> {
    /// Serialised once, shared by every viewer.
    pub fn to_text(&self) -> Option<Utf8Bytes> {
        serde_json::to_string(self).ok().map(Utf8Bytes::from)
    }
}

/// Serialise and broadcast the samples the trial thread hands over, until every sender is gone.
pub fn forward_samples(
    samples: std::sync::mpsc::Receiver<(Arc<str>, LiveSample)>,
    live: tokio::sync::broadcast::Sender<Utf8Bytes>,
    foxglove: Option<Arc<super::foxglove_live::FoxgloveLive>>,
) {
    for (trial_id, sample) in samples {
        if let Some(f) = &foxglove {
            f.sample(&trial_id, &sample);
        }
        let msg = LiveMessage::Sample {
            trial_id: &trial_id,
            sample: &sample,
        };
        if let Some(text) = msg.to_text() {
            let _ = live.send(text);
        }
    }
}

/// Run until `shared.shutdown`. The worker has a catalog connection of its own: handlers'
/// reads (a hundred clients listing trials) never keep it from taking the next trial or
/// recording the last one.
pub fn run(shared: Arc<Shared>, kick: std::sync::mpsc::Receiver<()>) {
    let catalog = loop {
        match shared.catalog_at.open() {
            Ok(c) => break c,
            Err(e) => {
                tracing::error!("the trial worker cannot open the catalog (trying again): {e}");
                if shared.shutdown.load(Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(POLL);
            }
        }
    };
    let catalog = &catalog;
    while !shared.shutdown.load(Ordering::Relaxed) {
        match take_next(&shared, catalog) {
            Some((row, ctl)) => {
                // A panic in the trial (the engine, a board adapter, the recorder) must not take
                // the worker with it: the engine's guard has told the board to disarm while
                // unwinding; here the trial is recorded as aborted and the worker goes on.
                let flown = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    fly(&shared, catalog, &row, &ctl);
                }));
                if let Err(panic) = flown {
                    let what = panic_message(panic.as_ref());
                    finish_failed(
                        &shared,
                        catalog,
                        &row.id,
                        &Abort::new(
                            AbortCode::Panic,
                            format!(
                                "the trial's thread panicked: {what}; the board was told to disarm"
                            ),
                        ),
                    );
                }
                *lock(&shared.running) = None;
                shared.desk.set_flying(None);
            }
            None => match kick.recv_timeout(POLL) {
                Ok(()) | Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            },
        }
    }
}

/// Under the `running` lock, so an emergency stop sees either no trial or this one with its
/// control installed, never one in between.
fn take_next(shared: &Shared, catalog: &Catalog) -> Option<(TrialRow, Arc<TrialControl>)> {
    let mut running = lock(&shared.running);
    if shared.estop_latched() || shared.paused.load(Ordering::SeqCst) {
        // Queued work stays queued: nothing flies while the emergency stop is latched or the
        // queue is held.
        return None;
    }
    let owned: Vec<String> = lock(&shared.batch_locks)
        .iter()
        .map(|l| l.batch_id().to_string())
        .collect();
    let owned: Vec<&str> = owned.iter().map(String::as_str).collect();
    let row = match catalog.start_next(&owned) {
        Ok(r) => r?,
        Err(e) => {
            tracing::error!("taking the next queued trial: {e}");
            return None;
        }
    };
    let ctl = Arc::new(TrialControl::with_estop(shared.desk.latch()));
    shared.desk.set_flying(Some(&row.id));
    *running = Some(Running {
        id: row.id.clone(),
        ctl: Arc::clone(&ctl),
    });
    let mut b = lock(&shared.board);
    b.board = row.board.clone();
    b.link = LinkState::Opening;
    b.running_trial = Some(row.id.clone());
    b.progress = None;
    b.failsafe = false;
    b.board_estop = false;
    Some((row, ctl))
}

/// A queued trial checked again before it flies: its configuration under today's rules, its
/// board still allowed, room on the disk for its archive.
fn admit(shared: &Shared, row: &TrialRow) -> Result<TrialSpec, Abort> {
    // Only possible if the rules changed since it was queued (a resumed queue).
    let spec = row.config.check().map_err(|e| {
        let message = format!("configuration no longer valid: {e}");
        Abort::new(AbortCode::Config, message)
    })?;
    if !shared.allowed_boards.allows(&spec.board) {
        let message = format!(
            "board {} is not allowed on this rig any more (rig-server serve --allow-board)",
            spec.board
        );
        return Err(Abort::new(AbortCode::BoardOpen, message));
    }
    shared
        .limits
        .check_disk(&spec, &shared.mcap_dir)
        .map_err(|e| Abort::new(AbortCode::Resources, e))?;
    Ok(spec)
}

fn fly(shared: &Shared, catalog: &Catalog, row: &TrialRow, ctl: &TrialControl) {
    let id = row.id.as_str();
    let spec = match admit(shared, row) {
        Ok(spec) => spec,
        Err(a) => {
            finish_failed(shared, catalog, id, &a);
            return;
        }
    };
    shared.broadcast(&LiveMessage::Started {
        trial_id: id,
        board: &row.board,
        controller: &row.controller,
        scenario: &row.scenario,
        rate_hz: spec.rate_hz,
        duration_s: spec.duration_s,
    });
    // Real-time trials run under SCHED_FIFO, as `rig-server trial` runs them.
    let _realtime = (spec.timing == rig_core::config::Timing::RealTime).then(|| {
        let g = rig_host::pacing::realtime_while();
        tracing::info!("trial {id}: {}", g.note);
        g
    });
    let trial_id: Arc<str> = Arc::from(id);
    // The trial thread never waits for a viewer or a handler: the board panel is updated only
    // when its lock is free (it is read once a second), and the sample is handed to the live
    // forwarder through a bounded queue (a full queue drops it; viewers skip anyway).
    let mut on_sample = |s: &LiveSample| {
        if let Ok(mut b) = shared.board.try_lock() {
            b.link = LinkState::Up;
            b.armed = s.armed;
            b.failsafe = s.failsafe;
            b.board_estop = s.estop;
            b.last_rtt_us = s.rtt_us;
            b.last_lateness_us = Some(s.lateness_us);
            b.progress = Some((s.k, s.periods));
        }
        let _ = shared.samples.try_send((Arc::clone(&trial_id), s.clone()));
    };
    // The board watch closes the port first when this is the watched board.
    let _port = shared.lease_port(&spec.board);
    let result = rig_host::trial::run(
        &spec,
        id,
        &shared.mcap_dir,
        &shared.board_opts,
        ctl,
        Some(&mut on_sample),
    );
    if let Some(seen) = ctl.estop_seen.get() {
        lock(&shared.board).estop_seen_unix_ms = seen
            .duration_since(std::time::UNIX_EPOCH)
            .ok()
            .map(|d| d.as_secs_f64() * 1e3);
    }
    match result {
        Ok(outcome) => {
            let r = &outcome.report;
            // Board state first: whoever sees the trial finished in the catalog must also see
            // the board disarmed.
            lock(&shared.board).after_trial(r);
            if let Err(e) = catalog.finish(&outcome) {
                tracing::error!("recording trial {id}: {e}");
            }
            shared.broadcast(&LiveMessage::Finished {
                trial_id: id,
                status: r.status.into(),
                abort_reason: r.abort_reason.as_deref(),
                abort_code: r.abort_code,
                report: Some(r),
            });
        }
        Err(e) => finish_failed(
            shared,
            catalog,
            id,
            &Abort::new(AbortCode::Archive, format!("{e:#}")),
        ),
    }
}

fn finish_failed(shared: &Shared, catalog: &Catalog, id: &str, abort: &Abort) {
    let reason = abort.message.as_str();
    tracing::error!("trial {id}: {abort}");
    {
        let mut b = lock(&shared.board);
        b.link = LinkState::Lost;
        b.armed = false;
        b.running_trial = None;
    }
    if let Err(e) = catalog.abort(id, abort) {
        tracing::error!("recording trial {id}: {e}");
    }
    shared.broadcast(&LiveMessage::Finished {
        trial_id: id,
        status: CatalogStatus::Aborted,
        abort_reason: Some(reason),
        abort_code: Some(abort.code),
        report: None,
    });
}
