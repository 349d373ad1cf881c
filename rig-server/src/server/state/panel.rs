//! The board panel (`GET /api/board`): what the rig knows of the board, updated by the trial
//! thread only when its lock is free and by the e-stop's threads; its lock is innermost, held
//! only to copy or update, never while taking another lock or waiting.

use std::sync::{Arc, Mutex};

use serde::Serialize;

use rig_core::abort::AbortCode;
use rig_core::engine::TrialReport;

use super::lock;
use crate::server::board_watch::BoardWatch;

/// The board panel and the watch on an idle bench board.
pub struct Panel {
    board: Mutex<BoardState>,
    /// The watch on an idle physical board (`serve --watch-board`).
    pub watch: Option<Arc<BoardWatch>>,
}

impl Panel {
    /// A panel starting from `board`.
    pub fn new(board: BoardState, watch: Option<Arc<BoardWatch>>) -> Self {
        Self {
            board: Mutex::new(board),
            watch,
        }
    }

    /// A copy of the panel.
    pub fn get(&self) -> BoardState {
        lock(&self.board).clone()
    }

    /// Change the panel (innermost: `f` must not take another lock or wait).
    pub fn update<R>(&self, f: impl FnOnce(&mut BoardState) -> R) -> R {
        f(&mut lock(&self.board))
    }

    /// Take the port of `spec` from the board watch while the guard lives (nothing when it is
    /// not the watched board). Blocks up to [`crate::server::board_watch::HAND_OVER`].
    pub fn lease_port(
        &self,
        spec: &rig_core::config::BoardSpec,
    ) -> Option<crate::server::board_watch::PortLease<'_>> {
        self.watch
            .as_deref()
            .filter(|w| w.watches(spec))
            .map(BoardWatch::lease)
    }

    /// Change the panel if nobody else holds it (the trial thread never waits for a reader).
    pub fn try_update(&self, f: impl FnOnce(&mut BoardState)) {
        if let Ok(mut b) = self.board.try_lock() {
            f(&mut b);
        }
    }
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
    /// Why the queue is held, while it is (the queue's, copied in when the panel is read).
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

impl Default for BoardState {
    fn default() -> Self {
        Self::new()
    }
}

impl BoardState {
    /// The panel of a rig that has flown nothing.
    pub fn new() -> Self {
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
