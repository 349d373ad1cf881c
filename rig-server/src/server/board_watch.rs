//! The bench PC's view of its board while no trial runs: `serve --watch-board
//! serial:/dev/ttyACM0@921600` keeps watch on one physical board on the server's own runtime
//! (`tokio-serial`): present or absent, its `Hello` (kind, firmware version, build), whether it
//! acknowledged the disarm, whether it holds the emergency-stop latch — in `GET /api/board`
//! (`watch`) and on the page, updated within about a second of a plug or an unplug.
//!
//! What it does to the board: on every connection it says `Ping` (the board answers `Hello`),
//! then `Disarm` — an idle board must be disarmed, and its `Ack` is how the rig knows it is —
//! and, while the server's emergency stop is latched, `EmergencyStop`, so a board plugged in
//! after the press latches too. Then a `Ping` each second. It never arms, never clears a latch,
//! never sends a sensor frame.
//!
//! It gives the port up to anyone else who needs it: a trial or an idle e-stop takes a
//! [`PortLease`] first, the watcher closes the port within [`HAND_OVER`], and opens it again
//! only when every lease has ended (the port is opened exclusively, so two holders are never
//! possible: the second open fails with "busy").

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use protocol::{BoardFrame, Command, CommandFrame, Decoder, Hello, HostFrame, MAX_WIRE};
use serde::Serialize;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_serial::{SerialPortBuilderExt, SerialStream};

use rig_core::config::BoardSpec;

use super::desk::Desk;
use super::sync::lock;

/// How long a trial or an e-stop waits for the watcher to close the port.
pub const HAND_OVER: Duration = Duration::from_secs(1);
/// How often the watcher looks for the device and pings the board.
const EVERY: Duration = Duration::from_millis(100);
/// Pings of a connected board, one per this.
const PING_EVERY: Duration = Duration::from_secs(1);
/// How long a board has to answer a `Ping` or a command.
const ANSWER: Duration = Duration::from_millis(500);

/// What the watcher last saw (`GET /api/board` → `watch`).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct WatchState {
    /// The watched board (`serial:/dev/ttyACM0@921600`).
    pub board: String,
    /// The device exists.
    pub present: bool,
    /// It answered the last `Ping`.
    pub answering: bool,
    /// Its last `Hello`.
    #[schema(value_type = Option<Object>)]
    pub hello: Option<Hello>,
    /// It acknowledged `Disarm` on this connection (`None`: not asked yet, or no answer).
    pub disarmed: Option<bool>,
    /// It acknowledged `EmergencyStop` (sent while the server's stop is latched); `None`:
    /// not asked (the server's stop is not latched — the protocol has no way to read a
    /// board's latch without changing it).
    pub board_latched: Option<bool>,
    /// A trial or an idle e-stop has the port: the watcher stands aside.
    pub in_use: bool,
    /// What happened last, for people.
    pub detail: String,
    /// When `present`, `answering` or `in_use` last changed, ms since the Unix epoch.
    pub changed_ms: i64,
}

/// The watch on one board.
pub struct BoardWatch {
    spec: BoardSpec,
    path: String,
    baud: u32,
    /// Leases held: while any is, the watcher keeps the port closed.
    wanted: AtomicUsize,
    /// The watcher has the port open.
    open: AtomicBool,
    state: Mutex<WatchState>,
}

/// While held, the watcher leaves the port alone.
pub struct PortLease<'a> {
    watch: &'a BoardWatch,
}

impl Drop for PortLease<'_> {
    fn drop(&mut self) {
        self.watch.wanted.fetch_sub(1, Ordering::SeqCst);
    }
}

impl BoardWatch {
    /// A watch on `spec`, which must be a `serial:` board.
    pub fn new(spec: BoardSpec) -> anyhow::Result<Self> {
        let BoardSpec::Serial { path, baud } = &spec else {
            anyhow::bail!(
                "--watch-board {spec}: only a serial board (serial:/dev/ttyACM0@921600) is watched"
            );
        };
        let (path, baud) = (path.clone(), *baud);
        Ok(Self {
            state: Mutex::new(WatchState {
                board: spec.to_string(),
                present: false,
                answering: false,
                hello: None,
                disarmed: None,
                board_latched: None,
                in_use: false,
                detail: "not looked at yet".into(),
                changed_ms: rig_catalog::catalog::now_ms(),
            }),
            spec,
            path,
            baud,
            wanted: AtomicUsize::new(0),
            open: AtomicBool::new(false),
        })
    }

    /// The watched board.
    pub fn spec(&self) -> &BoardSpec {
        &self.spec
    }

    /// What the watcher last saw.
    pub fn state(&self) -> WatchState {
        lock(&self.state).clone()
    }

    /// Take the port from the watcher (blocking; call off the async workers): returns once
    /// the watcher has closed it, or after [`HAND_OVER`] (the open that follows then says
    /// what is wrong).
    pub fn lease(&self) -> PortLease<'_> {
        self.wanted.fetch_add(1, Ordering::SeqCst);
        let until = Instant::now() + HAND_OVER;
        while self.open.load(Ordering::SeqCst) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        PortLease { watch: self }
    }

    /// Whether `spec` is the watched board.
    pub fn watches(&self, spec: &BoardSpec) -> bool {
        matches!(spec, BoardSpec::Serial { path, .. } if *path == self.path)
    }

    fn wanted(&self) -> bool {
        self.wanted.load(Ordering::SeqCst) > 0
    }

    fn update(&self, f: impl FnOnce(&mut WatchState)) {
        let mut s = lock(&self.state);
        let before = (s.present, s.answering, s.in_use);
        f(&mut s);
        if (s.present, s.answering, s.in_use) != before {
            s.changed_ms = rig_catalog::catalog::now_ms();
            tracing::info!("board watch: {} — {}", s.board, s.detail);
        }
    }
}

/// Watch until the server shuts down. Runs on the server's runtime.
pub async fn run(shutdown: Arc<AtomicBool>, desk: Arc<Desk>, watch: Arc<BoardWatch>) {
    while !shutdown.load(Ordering::Relaxed) {
        if watch.wanted() {
            watch.update(|s| {
                s.in_use = true;
                s.detail = "in use by a trial or an emergency stop".into();
            });
            tokio::time::sleep(EVERY).await;
            continue;
        }
        if !Path::new(&watch.path).exists() {
            watch.update(|s| {
                *s = WatchState {
                    present: false,
                    answering: false,
                    disarmed: None,
                    board_latched: None,
                    in_use: false,
                    detail: format!("{} is not there (unplugged?)", watch.path),
                    ..s.clone()
                };
            });
            tokio::time::sleep(EVERY).await;
            continue;
        }
        let port = tokio_serial::new(&watch.path, watch.baud).open_native_async();
        match port {
            Err(e) => {
                watch.update(|s| {
                    s.present = true;
                    s.answering = false;
                    s.in_use = false;
                    s.detail = format!("{} is there but does not open: {e}", watch.path);
                });
                tokio::time::sleep(PING_EVERY).await;
            }
            Ok(port) => {
                watch.open.store(true, Ordering::SeqCst);
                let why = connected(&shutdown, &desk, &watch, port).await;
                watch.open.store(false, Ordering::SeqCst);
                watch.update(|s| s.detail = why);
            }
        }
    }
}

/// One connection, until the board goes, a lease is wanted or the server stops; why it ended.
async fn connected(
    shutdown: &AtomicBool,
    desk: &Desk,
    watch: &BoardWatch,
    port: SerialStream,
) -> String {
    let mut link = Link::new(port);
    watch.update(|s| {
        s.present = true;
        s.in_use = false;
        s.disarmed = None;
        s.board_latched = None;
    });
    let mut greeted = false;
    let mut latch_told = false;
    loop {
        if watch.wanted() {
            return "port handed to a trial or an emergency stop".into();
        }
        if shutdown.load(Ordering::Relaxed) {
            return "server stopping".into();
        }
        if !Path::new(&watch.path).exists() {
            watch.update(|s| s.answering = false);
            return format!("{} went away (unplugged)", watch.path);
        }
        // A board may also acknowledge the Ping; the Hello is what it is waited for.
        match link
            .ask(Command::Ping, |f, _| matches!(f, BoardFrame::Hello(_)))
            .await
        {
            Err(e) => {
                watch.update(|s| s.answering = false);
                return format!("the link failed: {e}");
            }
            Ok(None) => watch.update(|s| {
                s.answering = false;
                s.detail = "present, not answering Ping".into();
            }),
            Ok(Some(BoardFrame::Hello(h))) => {
                watch.update(|s| {
                    s.answering = true;
                    s.hello = Some(h);
                    s.detail =
                        format!("answering: {:?} firmware {:?}", h.board, h.firmware_version);
                });
                if !greeted {
                    greeted = true;
                    let acked = link.command(Command::Disarm).await;
                    watch.update(|s| s.disarmed = acked.ok().flatten());
                }
                let latched = desk.latched();
                if latched && !latch_told {
                    let acked = link.command(Command::EmergencyStop).await;
                    latch_told = acked.as_ref().is_ok_and(|a| *a == Some(true));
                    watch.update(|s| s.board_latched = acked.ok().flatten());
                } else if !latched {
                    // Released by a person (the release tells the board itself, through a lease).
                    latch_told = false;
                    watch.update(|s| s.board_latched = None);
                }
            }
            Ok(Some(_)) => {}
        }
        let until = Instant::now() + PING_EVERY;
        while Instant::now() < until {
            if watch.wanted() || shutdown.load(Ordering::Relaxed) {
                break;
            }
            tokio::time::sleep(EVERY.min(until - Instant::now())).await;
        }
    }
}

/// The protocol over the async serial stream: one command at a time.
struct Link {
    port: SerialStream,
    decoder: Decoder<BoardFrame>,
    next_id: u16,
}

impl Link {
    fn new(port: SerialStream) -> Self {
        Self {
            port,
            decoder: Decoder::new(),
            next_id: 1,
        }
    }

    /// Send `command` (with id `id`); the first answer `wanted(frame, id)` accepts within
    /// [`ANSWER`], or `None`.
    async fn ask(
        &mut self,
        command: Command,
        wanted: impl Fn(&BoardFrame, u16) -> bool,
    ) -> std::io::Result<Option<BoardFrame>> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode(&HostFrame::Command(CommandFrame { id, command }), &mut buf)
            .unwrap_or(0);
        self.port.write_all(&buf[..n]).await?;
        let deadline = tokio::time::Instant::now() + ANSWER;
        let mut chunk = [0u8; 256];
        loop {
            let read = tokio::time::timeout_at(deadline, self.port.read(&mut chunk)).await;
            let got = match read {
                Err(_) => return Ok(None),
                Ok(Err(e)) => return Err(e),
                Ok(Ok(0)) => {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        "the port closed",
                    ));
                }
                Ok(Ok(n)) => n,
            };
            let mut found = None;
            self.decoder.feed(&chunk[..got], |f| {
                if let Ok(f) = f
                    && found.is_none()
                    && wanted(&f, id)
                {
                    found = Some(f);
                }
            });
            if found.is_some() {
                return Ok(found);
            }
        }
    }

    /// Send `command`: `Some(true)` on its `Ack`, `Some(false)` on a `Nack`, `None` unanswered.
    async fn command(&mut self, command: Command) -> std::io::Result<Option<bool>> {
        let answer = |f: &BoardFrame, id: u16| matches!(f, BoardFrame::Ack { id: a } | BoardFrame::Nack { id: a, .. } if *a == id);
        Ok(match self.ask(command, answer).await? {
            Some(BoardFrame::Ack { .. }) => Some(true),
            Some(BoardFrame::Nack { .. }) => Some(false),
            _ => None,
        })
    }
}
