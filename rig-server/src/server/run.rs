//! `rig-server serve`: the server's configuration from its command line, and the process that
//! serves until a stop signal (the motors first, then HTTP clients).

use std::sync::Arc;

use anyhow::Context;

use rig_host::boards::BoardOptions;

use super::guard::{BoardAllowList, Limits};
use super::{AppState, ServeArgs, ServerConfig, app, check_bind, default_data_dir, foxglove_live};

/// The server's configuration from its command line, each choice said on standard error.
fn server_config(args: &ServeArgs) -> anyhow::Result<ServerConfig> {
    let data_dir = args.data_dir.clone().unwrap_or_else(default_data_dir);
    eprintln!("data directory: {}", data_dir.display());
    let catalog = rig_fleet::own_catalog::CatalogAt::for_server(
        &data_dir,
        args.catalog.as_deref(),
        args.catalog_schema.as_deref(),
    )?;
    eprintln!("catalog: {}", catalog.describe());
    let sqlite = data_dir.join(rig_catalog::catalog::CATALOG_FILE);
    if matches!(catalog, rig_fleet::own_catalog::CatalogAt::Postgres { .. }) && sqlite.is_file() {
        eprintln!(
            "note: {} (this data directory's catalog before --catalog) is left as it was and \
             not shown; its trials and MCAP files are still there",
            sqlite.display()
        );
    }
    let mut board_opts = BoardOptions::default();
    if let Some(elf) = &args.qemu_elf {
        board_opts.qemu_elf = elf.clone();
    }
    let limits = Limits {
        max_queued: args.max_queued,
        max_catalog_trials: args.max_catalog_trials,
        max_periods: args.max_periods,
        max_archive_bytes: args.max_archive_mib.saturating_mul(1 << 20),
        reserve_disk_bytes: args.reserve_disk_mib.saturating_mul(1 << 20),
    };
    let allowed_boards = BoardAllowList::with(&args.allow_board);
    let names: Vec<String> = allowed_boards
        .entries()
        .iter()
        .map(ToString::to_string)
        .collect();
    eprintln!("boards clients may ask for: {}", names.join(", "));
    if let Some(w) = &args.watch_board {
        eprintln!(
            "watching {w} while no trial runs (GET /api/board → watch); clients may fly it too"
        );
    }
    Ok(ServerConfig {
        catalog,
        token: args.token.clone(),
        board_opts,
        allowed_boards,
        limits,
        resume_queue: args.resume_queue,
        watch_board: args.watch_board.clone(),
        fleet_catalog: args.catalog.clone(),
        foxglove: args.foxglove.map(|addr| foxglove_live::FoxgloveConfig {
            addr,
            hz: args.foxglove_hz,
        }),
        ..ServerConfig::new(data_dir)
    })
}

/// How long HTTP clients get to finish after a stop signal, once the trial is told to stop.
const DRAIN: std::time::Duration = std::time::Duration::from_secs(3);

/// Run the server until Ctrl-C / SIGTERM. Prints `LISTENING http://ADDR` on stdout once bound.
///
/// On the first signal the running trial is told to stop before anything else (the engine
/// disarms the board at its next period), then HTTP clients get `DRAIN` to finish; a second
/// signal exits at once.
pub fn serve(args: ServeArgs) -> anyhow::Result<()> {
    check_bind(&args.bind, args.token.as_deref())?;
    // Before anything opens a file: the door's limits follow from it.
    let nofile = super::door::raise_nofile();
    let config = server_config(&args)?;
    // One server per catalog schema; held until this function returns. Then the data
    // directory names the catalog, for `rig-server estop` and the rest.
    let _held = config.catalog.hold_for_server()?;
    config.catalog.remember(&config.data_dir)?;
    let state = AppState::start(config)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        // HTTP work (a series read back from an archive, a report) yields to the trial and to
        // the kernel's tty work that carries the board's replies.
        .on_thread_start(|| {
            rig_host::pacing::set_nice(10);
        })
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let listener = super::door::Door::bind(args.bind)
        .with_context(|| format!("listening on {}", args.bind))?;
    let limits = super::door::DoorLimits::for_nofile(nofile);
    let mut door = super::door::Door::start(
        listener,
        Arc::clone(&state.shared),
        app(state.clone()),
        rt.handle().clone(),
        limits,
    )
    .context("starting the front door's thread")?;
    say_where(&args, &state, &door, nofile);
    let result = rt.block_on(async {
        // Both signals are listened for from here on, so a second one is never lost between
        // the first and the listener that waits for it.
        let mut signals = StopSignals::new().context("listening for SIGINT and SIGTERM")?;
        signals.next().await;
        // The motors first: HTTP clients wait.
        state.stop_flying();
        eprintln!(
            "shutting down: the running trial is told to stop and disarm; a second Ctrl-C or \
             SIGTERM exits at once"
        );
        tokio::spawn(async move {
            signals.next().await;
            eprintln!("second stop signal: exiting now");
            std::process::exit(130);
        });
        Ok::<_, anyhow::Error>(())
    });
    // No new connections; the ones with the router get DRAIN to finish.
    door.close();
    let deadline = std::time::Instant::now() + DRAIN;
    while door.active() > 0 && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    if door.active() > 0 {
        eprintln!(
            "HTTP clients still open after {} s; closing them",
            DRAIN.as_secs()
        );
    }
    state.shutdown();
    // Connections the drain left open are dropped with the runtime, without waiting on them.
    rt.shutdown_background();
    result
}

/// The lines a script reads to find the ports (stdout), and what the operator should know
/// (stderr).
fn say_where(args: &ServeArgs, state: &AppState, door: &super::door::Door, nofile: u64) {
    // One line a script can read to find the port.
    println!("LISTENING http://{}", door.addr());
    let limits = door.limits();
    eprintln!(
        "connections: {} with the router at once, {} sending their request at once (open \
         files: {nofile}); the emergency stop is answered beyond both",
        limits.cap, limits.pending
    );
    if let (Some(port), Some(fx)) = (state.foxglove_port(), args.foxglove) {
        println!("FOXGLOVE ws://{}:{port}", fx.ip());
        eprintln!(
            "Foxglove: open a connection to ws://{}:{port} (Foxglove WebSocket)",
            fx.ip()
        );
    }
    if args.token.is_some() {
        eprintln!("the API needs the token (Bearer header, or log in on the page)");
    }
}

/// SIGINT (Ctrl-C) and SIGTERM, registered once: a signal that comes while nobody awaits is
/// kept for the next [`StopSignals::next`].
struct StopSignals {
    interrupt: tokio::signal::unix::Signal,
    terminate: tokio::signal::unix::Signal,
}

impl StopSignals {
    fn new() -> std::io::Result<Self> {
        use tokio::signal::unix::{SignalKind, signal};
        Ok(Self {
            interrupt: signal(SignalKind::interrupt())?,
            terminate: signal(SignalKind::terminate())?,
        })
    }

    /// The next SIGINT or SIGTERM.
    async fn next(&mut self) {
        tokio::select! {
            _ = self.interrupt.recv() => {}
            _ = self.terminate.recv() => {}
        }
    }
}
