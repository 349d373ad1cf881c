//! What the live WebSocket carries (and what the Foxglove server is told).

use axum::extract::ws::Utf8Bytes;
use serde::Serialize;

use rig_catalog::catalog::CatalogStatus;
use rig_core::abort::AbortCode;
use rig_core::engine::{LiveSample, TrialReport};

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
