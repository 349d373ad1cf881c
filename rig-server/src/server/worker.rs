//! The trial worker: one std::thread (the engine blocks and paces in real time, so it must not
//! share tokio's workers) that takes queued trials from the catalog one at a time.

use std::sync::Arc;
use std::sync::mpsc::RecvTimeoutError;
use std::time::Duration;

use rig_catalog::catalog::{Catalog, CatalogStatus, TrialRow};
use rig_core::abort::{Abort, AbortCode, panic_message};
use rig_core::config::TrialSpec;
use rig_core::engine::{LiveSample, TrialControl};

use super::message::LiveMessage;
use super::state::{LinkState, Running, Shared, Turn};

/// How often the worker looks at the catalog without being kicked (another process may queue).
const POLL: Duration = Duration::from_millis(500);

/// Run until the queue shuts down. The worker has a catalog connection of its own: handlers'
/// reads (a hundred clients listing trials) never keep it from taking the next trial or
/// recording the last one.
pub fn run(shared: &Shared, kick: &std::sync::mpsc::Receiver<()>, turn: &mut Turn) {
    let catalog = loop {
        match shared.queue.catalog_at.open() {
            Ok(c) => break c,
            Err(e) => {
                tracing::error!("the trial worker cannot open the catalog (trying again): {e}");
                if shared.queue.shutting_down() {
                    return;
                }
                std::thread::sleep(POLL);
            }
        }
    };
    let catalog = &catalog;
    while !shared.queue.shutting_down() {
        match take_next(shared, catalog, turn) {
            Some((row, ctl)) => {
                // A panic in the trial (the engine, a board adapter, the recorder) must not take
                // the worker with it: the engine's guard has told the board to disarm while
                // unwinding; here the trial is recorded as aborted and the worker goes on.
                let flown = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    fly(shared, catalog, &row, &ctl);
                }));
                if let Err(panic) = flown {
                    let what = panic_message(panic.as_ref());
                    finish_failed(
                        shared,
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
                *shared.queue.running(turn) = None;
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
fn take_next(
    shared: &Shared,
    catalog: &Catalog,
    turn: &mut Turn,
) -> Option<(TrialRow, Arc<TrialControl>)> {
    let mut running = shared.queue.running(turn);
    if shared.estop_latched() || shared.queue.paused() {
        // Queued work stays queued: nothing flies while the emergency stop is latched or the
        // queue is held.
        return None;
    }
    let owned: Vec<String> = running
        .batch_locks()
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
    shared.panel.update(|b| {
        b.board = row.board.clone();
        b.link = LinkState::Opening;
        b.running_trial = Some(row.id.clone());
        b.progress = None;
        b.failsafe = false;
        b.board_estop = false;
    });
    Some((row, ctl))
}

/// This rig's checks of a queued trial before it flies (its configuration is checked again by
/// `fly_claimed`): its board still allowed, room on the disk for its archive.
fn admit(shared: &Shared, spec: &TrialSpec) -> Result<(), Abort> {
    if !shared.queue.allowed_boards.allows(&spec.board) {
        let message = format!(
            "board {} is not allowed on this rig any more (rig-server serve --allow-board)",
            spec.board
        );
        return Err(Abort::new(AbortCode::BoardOpen, message));
    }
    shared
        .queue
        .limits
        .check_disk(spec, &shared.archive.mcap_dir)
        .map_err(|e| Abort::new(AbortCode::Resources, e))
}

fn fly(shared: &Shared, catalog: &Catalog, row: &TrialRow, ctl: &TrialControl) {
    let id = row.id.as_str();
    let trial_id: Arc<str> = Arc::from(id);
    // The trial thread never waits for a viewer or a handler: the board panel is updated only
    // when its lock is free (it is read once a second), and the sample is handed to the live
    // forwarder through a bounded queue (a full queue drops it; viewers skip anyway).
    let mut on_sample = |s: &LiveSample| {
        shared.panel.try_update(|b| {
            b.link = LinkState::Up;
            b.armed = s.armed;
            b.failsafe = s.failsafe;
            b.board_estop = s.estop;
            b.last_rtt_us = s.rtt_us;
            b.last_lateness_us = Some(s.lateness_us);
            b.progress = Some((s.k, s.periods));
        });
        shared.live.sample(&trial_id, s);
    };
    let claimed = rig_host::trial::Claimed {
        id,
        config: &row.config,
    };
    let flight = rig_host::trial::Flight {
        mcap_dir: &shared.archive.mcap_dir,
        board_opts: &shared.rig.board_opts,
        ctl,
    };
    let result = rig_host::trial::fly_claimed(
        claimed,
        flight,
        |spec| {
            admit(shared, spec)?;
            shared.live.broadcast(&LiveMessage::Started {
                trial_id: id,
                board: &row.board,
                controller: &row.controller,
                scenario: &row.scenario,
                rate_hz: spec.rate_hz,
                duration_s: spec.duration_s,
            });
            // The board watch closes the port first when this is the watched board.
            Ok(shared.panel.lease_port(&spec.board))
        },
        Some(&mut on_sample),
    );
    stamp_estop_seen(shared, ctl);
    match result {
        Ok(outcome) => {
            let r = &outcome.report;
            // Board state first: whoever sees the trial finished in the catalog must also see
            // the board disarmed.
            shared.panel.update(|b| b.after_trial(r));
            if let Err(e) = catalog.finish(&outcome) {
                tracing::error!("recording trial {id}: {e}");
            }
            shared.live.broadcast(&LiveMessage::Finished {
                trial_id: id,
                status: r.status.into(),
                abort_reason: r.abort_reason.as_deref(),
                abort_code: r.abort_code,
                report: Some(r),
            });
        }
        Err(abort) => finish_failed(shared, catalog, id, &abort),
    }
}

/// When the trial saw the e-stop and told its board, on the panel.
fn stamp_estop_seen(shared: &Shared, ctl: &TrialControl) {
    if let Some(seen) = ctl.estop_seen.get() {
        let ms = seen
            .duration_since(std::time::UNIX_EPOCH)
            .ok()
            .map(|d| d.as_secs_f64() * 1e3);
        shared.panel.update(|b| b.estop_seen_unix_ms = ms);
    }
}

fn finish_failed(shared: &Shared, catalog: &Catalog, id: &str, abort: &Abort) {
    let reason = abort.message.as_str();
    tracing::error!("trial {id}: {abort}");
    shared.panel.update(|b| {
        b.link = LinkState::Lost;
        b.armed = false;
        b.running_trial = None;
    });
    if let Err(e) = catalog.abort(id, abort) {
        tracing::error!("recording trial {id}: {e}");
    }
    shared.live.broadcast(&LiveMessage::Finished {
        trial_id: id,
        status: CatalogStatus::Aborted,
        abort_reason: Some(reason),
        abort_code: Some(abort.code),
        report: None,
    });
}
