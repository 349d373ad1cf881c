//! The trial worker: one std::thread (the engine blocks and paces in real time, so it must not
//! share tokio's workers) that takes queued trials from the catalog one at a time.

use std::sync::Arc;
use std::sync::mpsc::RecvTimeoutError;
use std::time::Duration;

use rig_catalog::catalog::{CatalogStatus, TrialRow};
use rig_catalog::queue::{self, Ended, Flown, Kept, Queue as _, RigQueue};
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::TrialSpec;
use rig_core::engine::{LiveSample, TrialControl};

use super::message::LiveMessage;
use super::state::{BoardState, LinkState, Running, Shared, Turn};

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
    let mut queue = RigQueue {
        catalog: &catalog,
        batches: Vec::new(),
    };
    while !shared.queue.shutting_down() {
        match take_next(shared, &mut queue, turn) {
            Some((row, ctl)) => {
                let id = row.id.clone();
                // A panic in the trial is recorded as its abort by `fly_claim`, and the worker
                // goes on to the next.
                match queue::fly_claim(&mut queue, row, |row| fly(shared, row, &ctl)) {
                    Ok(ended) => announce(shared, &ended),
                    Err(e) => tracing::error!("recording trial {id}: {e}"),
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
    queue: &mut RigQueue<'_>,
    turn: &mut Turn,
) -> Option<(TrialRow, Arc<TrialControl>)> {
    let mut running = shared.queue.running(turn);
    if shared.estop_latched() || shared.queue.paused() {
        // Queued work stays queued: nothing flies while the emergency stop is latched or the
        // queue is held.
        return None;
    }
    queue.batches = running
        .batch_locks()
        .iter()
        .map(|l| l.batch_id().to_string())
        .collect();
    let row = match queue.claim() {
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

/// Fly a claimed trial with the dashboard's checks, live view and board panel; the panel shows
/// the board's state after the trial before the catalog records it (whoever sees the trial
/// finished there must also see the board disarmed).
fn fly(shared: &Shared, row: &TrialRow, ctl: &TrialControl) -> Flown {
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
    match &result {
        Ok(outcome) => shared.panel.update(|b| b.after_trial(&outcome.report)),
        Err(_) => shared.panel.update(board_lost),
    }
    result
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

fn board_lost(b: &mut BoardState) {
    b.link = LinkState::Lost;
    b.armed = false;
    b.running_trial = None;
}

/// Tell the live viewers how a trial ended, once the catalog has it.
fn announce(shared: &Shared, ended: &Ended<TrialRow>) {
    let id = ended.claim.id.as_str();
    if let Kept::Unrecorded(e) = &ended.kept {
        tracing::error!("recording trial {id}: {e}");
    }
    match &ended.flown {
        Ok(outcome) => {
            let r = &outcome.report;
            shared.live.broadcast(&LiveMessage::Finished {
                trial_id: id,
                status: r.status.into(),
                abort_reason: r.abort_reason.as_deref(),
                abort_code: r.abort_code,
                report: Some(r),
            });
        }
        Err(abort) => {
            tracing::error!("trial {id}: {abort}");
            // `fly` set the panel of every other abort; a panicked trial's is set here, after
            // the catalog took its abort.
            if abort.code == AbortCode::Panic {
                shared.panel.update(board_lost);
            }
            shared.live.broadcast(&LiveMessage::Finished {
                trial_id: id,
                status: CatalogStatus::Aborted,
                abort_reason: Some(abort.message.as_str()),
                abort_code: Some(abort.code),
                report: None,
            });
        }
    }
}
