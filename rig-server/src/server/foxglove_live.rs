//! Live in Foxglove: `rig-server serve --foxglove 127.0.0.1:8765` runs a Foxglove WebSocket
//! server fed from the same live samples as the page, decimated to the rate the operator sets.
//!
//! It answers both names of the protocol: `foxglove.sdk.v1` (and `v1.1`), which current Foxglove
//! asks for, and `foxglove.websocket.v1`, which the `@foxglove/ws-protocol` client library,
//! Lichtblick and Foxglove Studio 1.x ask for. The server is the `foxglove` crate's, which knows
//! only the first; it listens on a loopback port of its own, and [`front`], on the operator's
//! address, renames the second to the first on the way in and back on the way out. The suite
//! joins it with `@foxglove/ws-protocol`'s `FoxgloveClient` under both names and with Foxglove
//! Studio 1.48 (tests/browser).
//!
//! Channels, as in every trial's archive: `/foxglove/tf` (`foxglove.FrameTransforms`: world →
//! body, world → body_est), `/foxglove/scene` (`foxglove.SceneUpdate`: the quadrotor, rotors
//! coloured by command, the disturbance as an arrow), `/foxglove/log` (`foxglove.Log`: trial
//! started, finished, e-stop), and `/hilrig/live` (JSON: the live sample itself — Euler angles,
//! rates, torque, disturbance, PWM, round trip — for Plot panels).
//!
//! What it may do: it only publishes. It advertises no capability (clients cannot publish,
//! call services or set parameters), binds loopback only (it has no token check; reach it from
//! another machine through an SSH tunnel), and it runs on its own runtime (one thread): the
//! trial thread hands samples to the live forwarder through a bounded queue and never waits for
//! it.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use anyhow::{Context as _, bail};
use foxglove::schemas::{FrameTransforms, Log, SceneUpdate};
use foxglove::{Channel, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use hilrig_archive::foxglove::{
    LOG_TOPIC, SCENE_TOPIC, TF_TOPIC, VizFrame, frame_messages, log_message,
};

use rig_core::engine::LiveSample;

use super::message::LiveMessage;

pub mod front;

/// The live sample's own channel.
pub const LIVE_TOPIC: &str = "/hilrig/live";
/// The fastest rate the live samples come at, Hz (one per 20 ms of simulated time).
pub const MAX_HZ: f64 = 50.0;
/// Arm length the 3D view draws (the live samples do not carry the vehicle), m.
const ARM_M: f64 = 0.115;

/// Where and how fast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FoxgloveConfig {
    /// Loopback address; port 0 picks one.
    pub addr: SocketAddr,
    /// Messages per second of simulated time on each channel, (0, 50].
    pub hz: f64,
}

impl FoxgloveConfig {
    /// Loopback only, and a rate the live samples can give.
    pub fn check(&self) -> anyhow::Result<()> {
        if !self.addr.ip().is_loopback() {
            bail!(
                "--foxglove {}: the Foxglove server has no token check, so it binds loopback \
                 only (127.0.0.1 or [::1]); from another machine, tunnel to it (ssh -L 8765:127.0.0.1:8765)",
                self.addr
            );
        }
        if !(self.hz.is_finite() && self.hz > 0.0 && self.hz <= MAX_HZ) {
            bail!(
                "--foxglove-hz {}: must be in (0, {MAX_HZ}] (the live samples come at {MAX_HZ} Hz)",
                self.hz
            );
        }
        Ok(())
    }
}

/// The running server and its channels.
pub struct FoxgloveLive {
    /// The door's and the server's tasks; shut down with this.
    rt: Option<tokio::runtime::Runtime>,
    /// The server and the channels hold the context weakly: it lives as long as this does.
    _ctx: Arc<Context>,
    _server: WebSocketServerHandle,
    port: u16,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    log: Channel<Log>,
    live: Arc<RawChannel>,
    gap_s: f64,
    /// The trial the last frame was of, and when (simulated time, s) the next one is due.
    next: Mutex<(Option<Arc<str>>, f64)>,
}

impl FoxgloveLive {
    /// Start the server. Call from a thread outside any async runtime (it starts its own).
    pub fn start(config: FoxgloveConfig) -> anyhow::Result<Self> {
        config.check()?;
        let ctx = Context::new();
        let tf = ctx.channel_builder(TF_TOPIC).build::<FrameTransforms>();
        let scene = ctx.channel_builder(SCENE_TOPIC).build::<SceneUpdate>();
        let log = ctx.channel_builder(LOG_TOPIC).build::<Log>();
        let live = ctx
            .channel_builder(LIVE_TOPIC)
            .message_encoding("json")
            .schema(Schema::new(
                "hilrig.LiveSample",
                "jsonschema",
                LIVE_SCHEMA.as_bytes(),
            ))
            .build_raw()
            .context("creating the live channel")?;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove")
            .enable_all()
            .build()
            .context("starting the Foxglove server's runtime")?;
        // The door first: the operator's address, refused at once when taken.
        let door = std::net::TcpListener::bind(config.addr)
            .with_context(|| format!("starting the Foxglove server on {}", config.addr))?;
        door.set_nonblocking(true)?;
        let port = door.local_addr()?.port();
        // The crate's server behind it, on a loopback port of its own.
        let server = WebSocketServer::new()
            .name("hilrig")
            .context(&ctx)
            .tokio_runtime(rt.handle())
            .bind(config.addr.ip().to_string(), 0)
            .start_blocking()
            .with_context(|| format!("starting the Foxglove server on {}", config.addr))?;
        let inner = SocketAddr::new(config.addr.ip(), server.port());
        {
            let _in_rt = rt.enter();
            let door = tokio::net::TcpListener::from_std(door)?;
            rt.spawn(front::run(door, inner));
        }
        Ok(Self {
            rt: Some(rt),
            _ctx: ctx,
            _server: server,
            port,
            tf,
            scene,
            log,
            live,
            gap_s: 1.0 / config.hz,
            next: Mutex::new((None, 0.0)),
        })
    }

    /// The port it listens on (the door's).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// One live sample of trial `trial_id`: published when its rate says one is due.
    pub fn sample(&self, trial_id: &Arc<str>, s: &LiveSample) {
        {
            let mut next = self
                .next
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let same = next.0.as_ref() == Some(trial_id);
            // 1 µs of slack: samples come every 20 ms exactly, give or take rounding.
            if same && s.t_s + 1e-6 < next.1 {
                return;
            }
            *next = (Some(Arc::clone(trial_id)), s.t_s + self.gap_s);
        }
        let t_ns = (s.t_s * 1e9).round() as u64;
        let frame = VizFrame {
            t_ns,
            q: s.q,
            q_est: s.q_est,
            pwm: s.pwm,
            disturbance_nm: s.disturbance_nm,
        };
        let (tf, scene) = frame_messages(&frame, ARM_M);
        self.tf.log(&tf);
        self.scene.log(&scene);
        let msg = LiveMessage::Sample {
            trial_id,
            sample: s,
        };
        if let Ok(json) = serde_json::to_vec(&msg) {
            self.live.log(&json);
        }
    }

    /// A message of the page's live feed, as a log line where it is one.
    pub fn message(&self, msg: &LiveMessage<'_>) {
        let (kind, text) = match msg {
            LiveMessage::Started {
                trial_id,
                board,
                controller,
                scenario,
                ..
            } => (
                "started",
                format!("trial {trial_id}: {controller} · {scenario} on {board}"),
            ),
            LiveMessage::Finished {
                trial_id,
                status,
                abort_reason,
                ..
            } => (
                if abort_reason.is_some() {
                    "abort"
                } else {
                    "finished"
                },
                format!(
                    "trial {trial_id}: {}{}",
                    status.name(),
                    abort_reason.map(|r| format!(" ({r})")).unwrap_or_default()
                ),
            ),
            LiveMessage::Estop { stopped_trial, .. } => (
                "estop",
                format!(
                    "emergency stop{}",
                    stopped_trial
                        .map(|t| format!(" (stopped {t})"))
                        .unwrap_or_default()
                ),
            ),
            LiveMessage::EstopReleased { .. } => {
                ("estop_released", "emergency stop released".into())
            }
            _ => return,
        };
        self.log.log(&log_message(0, kind, &text));
    }
}

impl Drop for FoxgloveLive {
    fn drop(&mut self) {
        // Without waiting: the last holder may be on an async runtime's thread.
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

/// The JSON schema of `/hilrig/live` messages (Foxglove shows the fields). One type per field:
/// Foxglove Studio 1.x refuses a schema with a union type (`["number","null"]`) and then shows
/// no field of the channel; a null `rtt_us` is a gap in a plot.
const LIVE_SCHEMA: &str = r#"{"type":"object","properties":{
"type":{"type":"string"},"trial_id":{"type":"string"},"t_s":{"type":"number"},
"k":{"type":"integer"},"periods":{"type":"integer"},
"euler_deg":{"type":"array","items":{"type":"number"}},
"omega_rad_s":{"type":"array","items":{"type":"number"}},
"torque_nm":{"type":"array","items":{"type":"number"}},
"disturbance_nm":{"type":"array","items":{"type":"number"}},
"pwm_pct":{"type":"array","items":{"type":"number"}},
"rtt_us":{"type":"number","description":"null until a round trip is measured"},"lateness_us":{"type":"number"},
"armed":{"type":"boolean"},"failsafe":{"type":"boolean"},"estop":{"type":"boolean"}}}"#;
