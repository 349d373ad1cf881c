//! The live hub: what the page's WebSocket viewers and the Foxglove server are sent. The trial
//! thread hands samples over through a bounded queue and never waits; a thread of its own
//! serialises each once and broadcasts it.

use std::sync::Arc;

use axum::extract::ws::Utf8Bytes;
use tokio::sync::broadcast;

use rig_core::engine::LiveSample;

use crate::server::foxglove_live::FoxgloveLive;
use crate::server::message::LiveMessage;

/// Live messages buffered per viewer; a viewer further behind skips ahead (the trial never waits).
pub const LIVE_BUFFER: usize = 256;

/// The live hub.
pub struct LiveHub {
    /// Live messages, serialised once.
    live: broadcast::Sender<Utf8Bytes>,
    /// The Foxglove server, when `serve --foxglove` runs one.
    pub foxglove: Option<Arc<FoxgloveLive>>,
    /// Samples from the trial thread to the forwarder (bounded; never blocks the trial).
    samples: std::sync::mpsc::SyncSender<(Arc<str>, LiveSample)>,
}

impl LiveHub {
    /// The hub, with its forwarder thread started.
    pub fn start(foxglove: Option<Arc<FoxgloveLive>>) -> std::io::Result<Self> {
        let (live, _) = broadcast::channel(LIVE_BUFFER);
        let (samples, to_forward) = std::sync::mpsc::sync_channel(LIVE_BUFFER);
        let forwarded = live.clone();
        let to_foxglove = foxglove.clone();
        std::thread::Builder::new()
            .name("live-forward".into())
            .spawn(move || forward_samples(to_forward, forwarded, to_foxglove))?;
        Ok(Self {
            live,
            foxglove,
            samples,
        })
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

    /// Hand a sample to the forwarder; a full queue drops it (viewers skip anyway).
    pub fn sample(&self, trial_id: &Arc<str>, s: &LiveSample) {
        let _ = self.samples.try_send((Arc::clone(trial_id), s.clone()));
    }

    /// A receiver of the live messages (JSON text), as the WebSocket gets them.
    pub fn subscribe(&self) -> broadcast::Receiver<Utf8Bytes> {
        self.live.subscribe()
    }
}

/// Serialise and broadcast the samples the trial thread hands over, until every sender is gone.
fn forward_samples(
    samples: std::sync::mpsc::Receiver<(Arc<str>, LiveSample)>,
    live: tokio::sync::broadcast::Sender<Utf8Bytes>,
    foxglove: Option<Arc<FoxgloveLive>>,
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
