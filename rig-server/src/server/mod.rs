//! The dashboard server: the JSON API, the live WebSocket, the embedded page, and the worker
//! thread that flies queued trials one at a time.
//!
//! [`app`] builds the router from an [`AppState`], so the API is tested without a socket.

// Each imports only the modules before it in the order of `SERVER_MODULES`
// (`tests/tests/workspace/architecture.rs`, which checks it).
mod api;
mod assets;
mod auth;
mod batches;
pub mod board_watch;
mod desk;
pub mod door;
mod error;
mod estop;
mod fleet;
pub mod foxglove_live;
pub mod guard;
mod message;
pub mod openapi;
mod presets;
mod reader;
mod run;
mod series;
pub mod state;
mod sync;
mod worker;
mod ws;

pub use series::series_json;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::Context;
use axum::Router;
use axum::routing::{get, post};

use rig_catalog::batch::BatchStore;
use rig_catalog::batch::runner::BatchLock;
use rig_core::config::BoardSpec;
use rig_fleet::own_catalog::CatalogAt;
use rig_host::boards::BoardOptions;

pub use auth::{BindError, COOKIE, check_bind, session_value};
pub use error::ApiError;
pub use estop::SOCKET as ESTOP_SOCKET;
pub use message::LiveMessage;
pub use run::serve;
pub use state::{AppState, BoardState, LIVE_BUFFER, LinkCounters, LinkState};

use guard::{BoardAllowList, Limits};
use state::{Access, Archive, LiveHub, Panel, Queue, Rig, Shared, lock};

/// `rig-server serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0: any free port). Anything but loopback needs --token.
    #[arg(long, env = "HILRIG_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    /// Token every API call and the WebSocket must present (Bearer header or login cookie).
    #[arg(long, env = "HILRIG_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Catalog and MCAP files (default: the platform's data directory, e.g. ~/.local/share/hilrig).
    #[arg(long, env = "HILRIG_DATA_DIR")]
    pub data_dir: Option<PathBuf>,
    /// The STM32 image for `qemu` trials (default: HILRIG_QEMU_ELF or the xtask build).
    #[arg(long, env = "HILRIG_QEMU_ELF")]
    pub qemu_elf: Option<PathBuf>,
    /// A serial port or TCP board clients may ask for, besides virtual, in-process and qemu
    /// (repeatable, or comma-separated in the variable): `serial:/dev/ttyACM0` (any baud),
    /// `tcp:127.0.0.1:5760`. Nothing else is opened for a client.
    #[arg(long = "allow-board", env = "HILRIG_ALLOW_BOARD", value_delimiter = ',',
          value_parser = parse_board)]
    pub allow_board: Vec<BoardSpec>,
    /// Most trials queued at once, single trials and batches together.
    #[arg(long, default_value_t = Limits::default().max_queued)]
    pub max_queued: u64,
    /// Most trials the catalog holds, queued, cancelled and finished together (new ones are
    /// refused beyond, 429).
    #[arg(long, default_value_t = Limits::default().max_catalog_trials)]
    pub max_catalog_trials: u64,
    /// Most control periods in one trial (duration × rate).
    #[arg(long, default_value_t = Limits::default().max_periods)]
    pub max_periods: u64,
    /// Largest archive one trial may write, MiB (estimated before it is queued).
    #[arg(long, default_value_t = Limits::default().max_archive_bytes >> 20)]
    pub max_archive_mib: u64,
    /// Free disk kept beyond a trial's archive, MiB: a trial that would leave less does not start.
    #[arg(long, default_value_t = Limits::default().reserve_disk_bytes >> 20)]
    pub reserve_disk_mib: u64,
    /// Fly trials found queued at start at once, instead of holding the queue until someone
    /// resumes it on the page (for a compute node with no motors).
    #[arg(long)]
    pub resume_queue: bool,
    /// Also serve the live trial to Foxglove (its WebSocket protocol) on this loopback address,
    /// e.g. 127.0.0.1:8765 (port 0: any free port; prints `FOXGLOVE ws://ADDR`). Read-only.
    #[arg(long, env = "HILRIG_FOXGLOVE", value_name = "ADDR")]
    pub foxglove: Option<SocketAddr>,
    /// Messages per second of simulated time on each Foxglove channel, up to 50.
    #[arg(long, default_value_t = foxglove_live::MAX_HZ, value_name = "HZ")]
    pub foxglove_hz: f64,
    /// Keep watch on this physical board while no trial runs (`serial:/dev/ttyACM0@921600`):
    /// present or not, its Hello, disarmed, latched — in GET /api/board and on the page. The
    /// board is also one clients may fly (as with --allow-board).
    #[arg(long, env = "HILRIG_WATCH_BOARD", value_parser = parse_board, value_name = "BOARD")]
    pub watch_board: Option<BoardSpec>,
    /// Keep this rig's catalog (trials, queue, e-stop latch, batches) in PostgreSQL,
    /// postgres://USER@HOST:PORT/DB (the password from PGPASSWORD or
    /// HILRIG_CATALOG_PASSWORD_FILE), in the schema --catalog-schema; and show the fleet in
    /// that database on the page: workers, heartbeats, what they fly, the fleet's e-stop
    /// (docs/fleet.md). Without it: DATA_DIR/catalog.sqlite.
    #[arg(long, env = "HILRIG_CATALOG", value_name = "URL")]
    pub catalog: Option<String>,
    /// This rig's schema in the --catalog database (default: rig_ and the host name); one
    /// rig-server per schema.
    #[arg(
        long,
        env = "HILRIG_CATALOG_SCHEMA",
        value_name = "NAME",
        requires = "catalog"
    )]
    pub catalog_schema: Option<String>,
}

fn parse_board(s: &str) -> Result<BoardSpec, String> {
    BoardSpec::parse(s.trim())
}

/// The platform's data directory for hilrig.
pub fn default_data_dir() -> PathBuf {
    directories::ProjectDirs::from("", "", "hilrig")
        .map(|d| d.data_dir().to_path_buf())
        .unwrap_or_else(|| PathBuf::from("hilrig-data"))
}

/// What the server needs to start.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Catalog and `trials/*.mcap` go here.
    pub data_dir: PathBuf,
    /// API token.
    pub token: Option<String>,
    /// How to start boards.
    pub board_opts: BoardOptions,
    /// The boards clients may ask for.
    pub allowed_boards: BoardAllowList,
    /// Bounds on what clients may queue.
    pub limits: Limits,
    /// Fly what is queued at start without waiting for a resume.
    pub resume_queue: bool,
    /// Serve the live trial to Foxglove too.
    pub foxglove: Option<foxglove_live::FoxgloveConfig>,
    /// Keep watch on this serial board while no trial runs.
    pub watch_board: Option<BoardSpec>,
    /// The fleet shown on the page (a PostgreSQL catalog URL).
    pub fleet_catalog: Option<String>,
    /// Where the rig's own catalog is (default: `data_dir/catalog.sqlite`).
    pub catalog: CatalogAt,
}

impl ServerConfig {
    /// A server on `data_dir` with the defaults: no token, the default boards and limits, the
    /// queue held at start.
    pub fn new(data_dir: PathBuf) -> Self {
        Self {
            catalog: CatalogAt::File(data_dir.clone()),
            data_dir,
            token: None,
            board_opts: BoardOptions::default(),
            allowed_boards: BoardAllowList::default(),
            limits: Limits::default(),
            resume_queue: false,
            foxglove: None,
            watch_board: None,
            fleet_catalog: None,
        }
    }
}

impl AppState {
    /// Open the catalog (marking trials a crash left running as aborted), resume unfinished
    /// batches (as `rig-server batch --resume` does) and start the worker, which flies any
    /// queued trials.
    pub fn start(config: ServerConfig) -> anyhow::Result<Self> {
        let mcap_dir = config.data_dir.join("trials");
        std::fs::create_dir_all(&mcap_dir)
            .with_context(|| format!("creating {}", mcap_dir.display()))?;
        let catalog = config.catalog.open()?;
        let recovered = catalog.recover_unfinished()?;
        for id in &recovered {
            tracing::warn!("trial {id} was running when rig-server stopped; marked aborted");
        }
        let (batches, batch_locks) = resume_batches(&config.catalog, &config.data_dir)?;
        let (board, latch, held) = restored_state(&catalog, config.resume_queue)?;
        // Started from a thread of its own: it runs its own async runtime, which cannot start
        // inside the caller's.
        let foxglove = match config.foxglove {
            None => None,
            Some(fc) => Some(Arc::new(
                std::thread::scope(|s| s.spawn(|| foxglove_live::FoxgloveLive::start(fc)).join())
                    .map_err(|_| anyhow::anyhow!("the Foxglove server's start panicked"))??,
            )),
        };
        let live = LiveHub::start(foxglove).context("starting the live forwarder")?;
        let watch = match config.watch_board {
            None => None,
            Some(spec) => Some(Arc::new(board_watch::BoardWatch::new(spec)?)),
        };
        // The watched board is one clients may fly.
        let allowed_boards = match &watch {
            Some(w) => config.allowed_boards.and(w.spec()),
            None => config.allowed_boards,
        };
        let (queue, kicked) = Queue::new(state::queue::QueueParts {
            catalog,
            batches,
            batch_locks,
            catalog_at: config.catalog,
            limits: config.limits,
            allowed_boards,
            held,
        });
        let archive = Archive::start(mcap_dir).context("starting the report reader")?;
        let shared = Arc::new(Shared {
            queue: Arc::new(queue),
            panel: Arc::new(Panel::new(board, watch.clone())),
            live: Arc::new(live),
            archive: Arc::new(archive),
            desk: Arc::new(desk::Desk::new(latch.latched)),
            rig: Arc::new(Rig {
                data_dir: config.data_dir,
                board_opts: config.board_opts,
                fleet_catalog: config.fleet_catalog,
            }),
            access: Arc::new(Access {
                token: config.token,
                logins: auth::login_limiter(),
            }),
        });
        let handle = spawn_background(&shared, kicked, watch)?;
        Ok(Self {
            shared,
            worker: Arc::new(Mutex::new(Some(handle))),
        })
    }

    /// The data directory.
    pub fn data_dir(&self) -> &Path {
        &self.shared.rig.data_dir
    }

    /// A receiver of the live messages (JSON text), as the WebSocket gets them.
    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<axum::extract::ws::Utf8Bytes> {
        self.shared.live.subscribe()
    }

    /// Tell the running trial to stop (the engine disarms the board at its next period) and
    /// the worker to take nothing more. Returns at once; [`AppState::shutdown`] also waits.
    /// The Foxglove server's port, when it runs.
    pub fn foxglove_port(&self) -> Option<u16> {
        self.shared.live.foxglove.as_ref().map(|f| f.port())
    }

    /// Tell the running trial to stop (shutdown): the engine disarms at its next period.
    pub fn stop_flying(&self) {
        let queue = &self.shared.queue;
        queue.shutdown.store(true, Ordering::SeqCst);
        let shared = Arc::clone(&self.shared);
        // From a thread with a turn of its own (the caller may be on the runtime).
        let told = Queue::thread("stop-flying", move |turn| {
            if let Some(r) = shared.queue.running(turn).as_ref() {
                r.ctl.shutting_down.store(true, Ordering::SeqCst);
                r.ctl.stop.store(true, Ordering::SeqCst);
            }
        });
        if let Ok(t) = told {
            let _ = t.join();
        }
        queue.kick();
    }

    /// Stop the running trial (the engine disarms the board), leave the queue for the next start,
    /// and wait for the worker to exit.
    pub fn shutdown(&self) {
        self.stop_flying();
        if let Some(h) = lock(&self.worker).take() {
            let _ = h.join();
        }
        // Nothing of ours flies any more: a CLI runner (or the next server) may take them.
        let shared = Arc::clone(&self.shared);
        if let Ok(t) = Queue::thread("let-go", move |turn| shared.queue.batch_locks(turn).clear()) {
            let _ = t.join();
        }
    }

    /// Whether the emergency stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.shared.estop_latched()
    }
}

/// The board line as the last process left it (its `Hello`), the e-stop latch (an emergency
/// stop outlives a restart) and whether the queue is held, and why: trials queued before a
/// restart wait until someone resumes them, unless the server was started to resume them.
fn restored_state(
    catalog: &rig_catalog::catalog::Catalog,
    resume_queue: bool,
) -> anyhow::Result<(
    state::BoardState,
    rig_catalog::catalog::EstopLatch,
    Option<String>,
)> {
    let queued = catalog.queued()?;
    if queued > 0 {
        tracing::info!("resuming {queued} queued trial(s)");
    }
    let mut board = BoardState::new();
    if let Ok(Some((name, hello))) = catalog.last_hello() {
        board.board = name;
        board.hello = serde_json::from_value(hello).ok();
    }
    let latch = catalog.estop_latch()?;
    if latch.latched {
        tracing::warn!(
            "the emergency stop is latched (since {} ms, by {}: {}); nothing arms until it is \
             released",
            latch.changed_ms,
            latch.by,
            latch.note
        );
    }
    let mut held = None;
    if queued > 0 && !resume_queue {
        tracing::warn!(
            "{queued} trial(s) were queued when rig-server stopped; the queue is held until \
             someone resumes it (the page's Resume, POST /api/queue/resume)"
        );
        held = Some(format!(
            "rig-server restarted with {queued} trial(s) queued; resume to fly them"
        ));
    }
    board.estop = Some(latch.clone());
    Ok((board, latch, held))
}

/// The server's own threads: the trial worker (its handle is returned), the e-stop watcher
/// and, when a bench board is watched, the watch on a runtime of its own.
fn spawn_background(
    shared: &Arc<Shared>,
    kicked: std::sync::mpsc::Receiver<()>,
    watch: Option<Arc<board_watch::BoardWatch>>,
) -> anyhow::Result<JoinHandle<()>> {
    // The e-stop's own threads first: a press works before anything else is up.
    estop::start_desk(shared).context("starting the emergency stop's thread")?;
    estop::serve_local(shared)?;
    let for_worker = Arc::clone(shared);
    let handle = Queue::thread("trial-worker", move |turn| {
        worker::run(&for_worker, &kicked, turn);
    })
    .context("starting the trial worker thread")?;
    let for_watch = Arc::clone(shared);
    std::thread::Builder::new()
        .name("estop-watch".into())
        .spawn(move || estop::watch(&for_watch))
        .context("starting the emergency-stop watcher")?;
    if let Some(w) = watch {
        // On a runtime of its own: the caller may or may not be inside one.
        let shutdown = Arc::clone(&shared.queue.shutdown);
        let desk = Arc::clone(&shared.desk);
        std::thread::Builder::new()
            .name("board-watch".into())
            .spawn(move || {
                match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt.block_on(board_watch::run(shutdown, desk, w)),
                    Err(e) => tracing::error!("the board watch cannot start its runtime: {e}"),
                }
            })
            .context("starting the board watch")?;
    }
    Ok(handle)
}

/// Every batch with slots left gets its interrupted trials marked aborted and its missing
/// attempts queued; completed slots are untouched. A batch another process is running is left
/// to it.
fn resume_batches(at: &CatalogAt, data_dir: &Path) -> anyhow::Result<(BatchStore, Vec<BatchLock>)> {
    let mut store = at.batches(data_dir)?;
    let mut locks = Vec::new();
    for id in store.batch_ids()? {
        let status = store.status(&id)?;
        if status.done >= status.total {
            continue;
        }
        let held = match BatchLock::acquire(data_dir, &id) {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!("not resuming batch {id}: {e}");
                continue;
            }
        };
        let interrupted = store.resume(&id)?;
        for t in &interrupted {
            tracing::warn!("batch {id}: trial {t} was interrupted; its slot is queued again");
        }
        tracing::info!(
            "resuming batch {id} ({}): {} of {} trials left",
            status.name,
            status.pending,
            status.total
        );
        locks.push(held);
    }
    Ok((store, locks))
}

/// The whole HTTP surface.
pub fn app(state: AppState) -> Router {
    let api = Router::new()
        .route("/trials", post(api::create_trial).get(api::list_trials))
        .route("/trials/{id}", get(api::get_trial))
        .route("/trials/{id}/mcap", get(api::trial_mcap))
        .route("/trials/{id}/series", get(series::trial_series))
        .route("/trials/{id}/stop", post(api::stop_trial))
        .route("/trials/{id}/inject", post(api::inject))
        .route("/estop", post(estop::press_api))
        .route("/estop/release", post(estop::release))
        .route("/queue/resume", post(estop::resume))
        .route("/queue/pause", post(estop::pause))
        .route("/board", get(api::board))
        .route("/presets", get(presets::presets))
        .route(
            "/batches",
            post(batches::create_batch).get(batches::list_batches),
        )
        .route("/batches/{id}", get(batches::get_batch))
        .route("/batches/{id}/report", get(batches::batch_report))
        .route("/live", get(ws::live))
        .route("/openapi.json", get(openapi::openapi_json))
        .route("/fleet", get(fleet::get_fleet))
        .route("/fleet/estop", post(fleet::press))
        .route("/fleet/estop/release", post(fleet::release))
        .route("/fleet/workers/{name}/estop", post(fleet::press_worker))
        .route(
            "/fleet/workers/{name}/estop/release",
            post(fleet::release_worker),
        )
        .route("/fleet/batches/{id}/report", get(fleet::batch_report))
        .route("/fleet/trials/{id}/mcap", get(fleet::trial_mcap))
        .fallback(api::api_not_found)
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require,
        ))
        // Outside the token check: how one gets the cookie.
        .route("/login", post(auth::login))
        .route("/logout", post(auth::logout))
        .layer(axum::extract::DefaultBodyLimit::max(error::MAX_BODY))
        // A body that stalls is cut off, not waited for.
        .layer(tower_http::timeout::RequestBodyTimeoutLayer::new(
            door::BODY_TIMEOUT,
        ));
    Router::new()
        .nest("/api", api)
        .merge(assets::router())
        // Every error under /api is the API's JSON, whoever wrote it (axum, a file server).
        .layer(axum::middleware::from_fn(error::json_errors))
        // Outermost: a page on another origin is refused before anything else runs.
        .layer(axum::middleware::from_fn(auth::same_origin))
        .layer(assets::security_headers())
        // Each request and its answer as a tracing span and events, at debug level:
        // `RUST_LOG=tower_http=debug rig-server serve`.
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}
