//! `rig-server`: the hilrig host. Without a subcommand it serves the dashboard.

#![forbid(unsafe_code)]

mod batch_cmd;
mod calibrate_cmd;
mod fleet_cmd;
mod tools;
mod trial_args;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use batch_cmd::{BatchArgs, ReportArgs, batch, report};
use rig_core::engine::{TrialControl, TrialStatus};
use rig_host::boards::BoardOptions;
use trial_args::TrialArgs;

/// hilrig: a hardware-in-the-loop rig for quadrotor attitude controllers.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Serve the dashboard and the JSON API (the default).
    Serve(rig_server::server::ServeArgs),
    /// Run one trial and archive it to MCAP.
    Trial(Box<TrialArgs>),
    /// Run a batch plan (or resume one): many seeded trials, then the statistical report.
    Batch(BatchArgs),
    /// The plant from the bench: thrust-stand logs and bifilar periods into a vehicle profile.
    #[command(subcommand)]
    Calibrate(calibrate_cmd::CalibrateCmd),
    /// Write the report (HTML, JSON, CSV) of a batch in the catalog.
    Report(ReportArgs),
    /// Fly trials queued in a fleet's catalog (PostgreSQL), as one of a lab's rigs.
    Worker(fleet_cmd::WorkerArgs),
    /// Draw Fig. 8-style panels from trial archives (one, or several overlaid).
    Figure(tools::FigureArgs),
    /// Flash an image to a physical board through a debug probe.
    Flash(tools::FlashArgs),
    /// List the attached debug probes.
    Probes(tools::ProbesArgs),
    /// The emergency-stop latch of a data directory: press it, release it, or show it. A
    /// server and batches on the same data directory follow it within a fraction of a second.
    Estop(EstopArgs),
    /// Print a completion script for a shell: `rig-server completions bash >
    /// ~/.local/share/bash-completion/completions/rig-server`.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Write the manual pages (rig-server.1 and one per command) into a directory.
    Man {
        /// Where (created if missing).
        #[arg(long, default_value = "man")]
        out: PathBuf,
    },
    /// Run the virtual board (firmware/core on the host) on a pty, TCP or stdio.
    #[command(hide = true)]
    BoardVirtual(firmware_virtual::Args),
    /// Run the Betaflight bridge: a board program that flies Betaflight SITL (what
    /// `--board betaflight:ELF` starts).
    #[command(hide = true)]
    BoardBetaflight(hilrig_autopilot::betaflight::Args),
    /// Run the PX4 bridge: a board program that flies PX4 SITL in lockstep (what
    /// `--board px4:PX4_BIN` starts).
    #[command(hide = true)]
    BoardPx4(hilrig_autopilot::px4::Args),
    /// Run the ArduPilot bridge: a board program that flies ArduCopter SITL in lockstep (what
    /// `--board ardupilot:PATH` starts).
    #[command(hide = true)]
    BoardArdupilot(hilrig_autopilot::ardupilot::Args),
    /// Print a trial's decimated series as JSON (the server runs this for `/series`).
    #[command(hide = true)]
    ArchiveSeries(ArchiveSeriesArgs),
}

#[derive(Args)]
struct ArchiveSeriesArgs {
    /// The trial's MCAP file.
    path: PathBuf,
    /// Its id.
    #[arg(long)]
    trial_id: String,
    /// Points per channel.
    #[arg(long)]
    max_points: usize,
    /// Periods the file should hold.
    #[arg(long)]
    expected: usize,
    /// Run at this nice value (0–19).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    nice: i32,
}

fn archive_series(a: ArchiveSeriesArgs) -> anyhow::Result<ExitCode> {
    use std::io::Write;
    rig_host::pacing::set_nice(a.nice);
    let json = rig_server::server::series_json(&a.trial_id, &a.path, a.max_points, a.expected)?;
    let mut out = std::io::stdout().lock();
    out.write_all(&json)?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

#[derive(Args)]
struct EstopArgs {
    /// What to do.
    #[arg(value_enum)]
    action: EstopAction,
    /// Catalog whose latch it is (default: the platform's data directory).
    #[arg(long, env = "HILRIG_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// A physical board to tell as well (serial:PATH[@BAUD] or tcp:HOST:PORT): EmergencyStop on
    /// press, ClearEmergencyStop on release. The only way the rig clears a board's own latch.
    #[arg(long)]
    board: Option<String>,
    /// The fleet's latch instead, in its catalog (postgres://…): every worker's, or the one
    /// --worker names. A press waits for each live worker to acknowledge it.
    #[arg(long, value_name = "URL", conflicts_with_all = ["data_dir", "board"])]
    catalog: Option<String>,
    /// With --catalog: only this worker.
    #[arg(long, requires = "catalog")]
    worker: Option<String>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EstopAction {
    /// Latch it: running trials stop and disarm, nothing arms until a release.
    Press,
    /// Release it (a server on the data directory still holds its queue until resumed).
    Release,
    /// Show it.
    Status,
}

/// A vehicle profile file; its name defaults to the file's stem.
fn read_vehicle(path: &std::path::Path) -> anyhow::Result<rig_core::vehicle::VehicleProfile> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut p = rig_core::vehicle::VehicleProfile::from_toml(&text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if p.name.is_none() {
        p.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    }
    Ok(p)
}

/// `rig-server man`: the pages of the command and of every visible subcommand.
fn man_pages(out: &std::path::Path) -> anyhow::Result<ExitCode> {
    use clap::CommandFactory;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    clap_mangen::generate_to(Cli::command().name("rig-server"), out)
        .with_context(|| format!("writing manual pages into {}", out.display()))?;
    eprintln!(
        "manual pages in {} (man -l {}/rig-server.1)",
        out.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        // Log lines hide the progress bars while they print (rig_catalog::progress).
        .with_writer(rig_catalog::progress::LogWriter)
        .init();
    let result = match cli.command {
        Some(Cmd::Trial(args)) => trial(*args),
        Some(Cmd::Batch(args)) => batch(args),
        Some(Cmd::Report(args)) => report(args),
        Some(Cmd::Worker(args)) => fleet_cmd::worker(args),
        Some(Cmd::Figure(args)) => tools::figure(args),
        Some(Cmd::Flash(args)) => tools::flash(args),
        Some(Cmd::Probes(args)) => tools::probes(args),
        Some(Cmd::Estop(args)) => estop(args),
        Some(Cmd::Completions { shell }) => {
            use clap::CommandFactory;
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "rig-server",
                &mut std::io::stdout(),
            );
            Ok(ExitCode::SUCCESS)
        }
        Some(Cmd::Man { out }) => man_pages(&out),
        Some(Cmd::Calibrate(cmd)) => calibrate_cmd::run(cmd),
        Some(Cmd::ArchiveSeries(args)) => archive_series(args),
        Some(Cmd::BoardVirtual(args)) => firmware_virtual::run(args)
            .map(|()| ExitCode::SUCCESS)
            .map_err(Into::into),
        Some(Cmd::BoardBetaflight(args)) => hilrig_autopilot::betaflight::run(args)
            .map(|()| ExitCode::SUCCESS)
            .map_err(Into::into),
        Some(Cmd::BoardPx4(args)) => hilrig_autopilot::px4::run(args)
            .map(|()| ExitCode::SUCCESS)
            .map_err(Into::into),
        Some(Cmd::BoardArdupilot(args)) => hilrig_autopilot::ardupilot::run(args)
            .map(|()| ExitCode::SUCCESS)
            .map_err(Into::into),
        Some(Cmd::Serve(args)) => rig_server::server::serve(args).map(|()| ExitCode::SUCCESS),
        None => default_job(),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `serve` with its defaults (and its environment variables).
fn default_job() -> anyhow::Result<ExitCode> {
    #[derive(Parser)]
    struct ServeOnly {
        #[command(flatten)]
        args: rig_server::server::ServeArgs,
    }
    rig_server::server::serve(ServeOnly::parse_from(["rig-server"]).args)
        .map(|()| ExitCode::SUCCESS)
}

/// SIGINT (Ctrl-C), SIGTERM (systemd, `podman stop`, Kubernetes) and SIGHUP stop the command's
/// trials: the engine disarms the board at its next period and the command ends as it would
/// have. A second signal exits at once. `shutdown`: the abort says the rig shut down (a
/// worker's, whose trial another worker then flies) rather than that the operator stopped it.
pub(crate) fn stop_on_signal(ctl: &Arc<TrialControl>, shutdown: bool) {
    use std::sync::atomic::{AtomicU32, Ordering};
    let ctl = Arc::clone(ctl);
    let signals = AtomicU32::new(0);
    let _ = ctrlc::set_handler(move || {
        if signals.fetch_add(1, Ordering::SeqCst) > 0 {
            eprintln!("second stop signal: exiting now");
            std::process::exit(130);
        }
        eprintln!("stopping: disarming the board");
        ctl.shutting_down.store(shutdown, Ordering::SeqCst);
        ctl.stop.store(true, Ordering::SeqCst);
    });
}

fn trial(args: TrialArgs) -> anyhow::Result<ExitCode> {
    let spec = args
        .to_config()?
        .check()
        .map_err(|e| anyhow::anyhow!("invalid trial configuration: {e}"))?;
    let mut opts = BoardOptions::default();
    if let Some(elf) = &args.qemu_elf {
        opts.qemu_elf = elf.clone();
    }
    let ctl = Arc::new(TrialControl::default());
    stop_on_signal(&ctl, false);
    if spec.timing == rig_core::config::Timing::RealTime {
        eprintln!("{}", rig_host::pacing::raise_to_realtime());
    }
    let id = rig_host::trial::new_trial_id();
    eprintln!(
        "trial {id}: {} on {} — {} at {} Hz, seed {}",
        spec.controller.name(),
        spec.board,
        spec.scenario_name,
        spec.rate_hz,
        spec.seed
    );
    // A bar for a trial that takes more than a few seconds (none for a quick one, none when
    // standard error is not a terminal).
    let started = std::time::Instant::now();
    let mut bar: Option<indicatif::ProgressBar> = None;
    let mut progress = |s: &rig_core::engine::LiveSample| {
        if bar.is_none() && started.elapsed() >= std::time::Duration::from_secs(2) {
            let b = rig_catalog::progress::bar(s.periods);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} periods · {msg} · {elapsed_precise} elapsed · ETA {eta}",
            ) {
                b.set_style(style);
            }
            bar = Some(b);
        }
        if let Some(b) = &bar {
            b.set_position(s.k);
            b.set_message(format!("t = {:.2} s", s.t_s));
        }
    };
    let outcome = rig_host::trial::run(&spec, &id, &args.out, &opts, &ctl, Some(&mut progress));
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let outcome = outcome?;
    let r = &outcome.report;
    eprintln!(
        "trial {id}: {:?}{} — peak error {:.2}°, settle {}, {} periods at {:.0}× real time; MCAP: {}",
        r.status,
        r.abort_reason
            .as_deref()
            .map(|s| format!(" ({s})"))
            .unwrap_or_default(),
        r.peak_error_deg,
        r.settle_time_s
            .map(|s| format!("{s:.3} s"))
            .unwrap_or_else(|| "never".into()),
        r.periods,
        r.realtime_factor,
        outcome.mcap.display()
    );
    if args.json {
        println!("{}", serde_json::to_string(&outcome)?);
    }
    Ok(if r.status == TrialStatus::Aborted {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

/// Press through the local socket of a server running on `data_dir`
/// (`DATA_DIR/estop.sock`), saying what it did; false when no server answers there.
fn press_running_server(data_dir: &std::path::Path) -> bool {
    use std::io::{BufRead, Write};
    let path = data_dir.join(rig_server::server::ESTOP_SOCKET);
    let asked = || -> Option<serde_json::Value> {
        let conn = std::os::unix::net::UnixStream::connect(&path).ok()?;
        conn.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .ok()?;
        writeln!(&conn, "press").ok()?;
        let mut line = String::new();
        std::io::BufReader::new(&conn).read_line(&mut line).ok()?;
        serde_json::from_str(&line).ok()
    };
    let Some(answer) = asked() else {
        return false;
    };
    println!(
        "emergency stop LATCHED by the running server on {} ({})",
        data_dir.display(),
        match answer["stopped_trial"].as_str() {
            Some(t) => format!("trial {t} stopped"),
            None => "no trial was flying".into(),
        }
    );
    if answer["persisted"] != true {
        println!(
            "note: the server has not recorded the latch in its catalog yet; it holds in \
             memory, and `rig-server estop status` shows when the catalog has it"
        );
    }
    true
}

fn estop(args: EstopArgs) -> anyhow::Result<ExitCode> {
    if let Some(url) = &args.catalog {
        let action = match args.action {
            EstopAction::Press => Some(true),
            EstopAction::Release => Some(false),
            EstopAction::Status => None,
        };
        return fleet_cmd::estop(url, args.worker.as_deref(), action);
    }
    let data_dir = args
        .data_dir
        .clone()
        .unwrap_or_else(rig_server::server::default_data_dir);
    std::fs::create_dir_all(&data_dir)
        .with_context(|| format!("creating {}", data_dir.display()))?;
    // The server on this data directory latches and tells its trial; it records the latch
    // in the catalog itself, and a frozen catalog does not hold this command up.
    if matches!(args.action, EstopAction::Press)
        && press_running_server(&data_dir)
        && args.board.is_none()
    {
        return Ok(ExitCode::SUCCESS);
    }
    let catalog = rig_fleet::own_catalog::CatalogAt::of_data_dir(&data_dir)?.open()?;
    let latch = match args.action {
        EstopAction::Press => catalog.set_estop_latch(true, "cli", "rig-server estop press")?,
        EstopAction::Release => {
            catalog.set_estop_latch(false, "cli", "rig-server estop release")?
        }
        EstopAction::Status => catalog.estop_latch()?,
    };
    println!(
        "emergency stop {} in {} (last changed by {}{})",
        if latch.latched { "LATCHED" } else { "released" },
        catalog.location(),
        if latch.by.is_empty() {
            "nobody"
        } else {
            &latch.by
        },
        if latch.note.is_empty() {
            String::new()
        } else {
            format!(": {}", latch.note)
        }
    );
    if let Some(board) = &args.board {
        let spec = rig_core::config::BoardSpec::parse(board)
            .map_err(|e| anyhow::anyhow!("--board: {e}"))?;
        if !matches!(
            spec,
            rig_core::config::BoardSpec::Serial { .. } | rig_core::config::BoardSpec::Tcp { .. }
        ) {
            anyhow::bail!(
                "--board: {spec} is opened per trial and keeps no latch; name a serial or TCP board"
            );
        }
        let command = match args.action {
            EstopAction::Press => protocol::Command::EmergencyStop,
            EstopAction::Release => protocol::Command::ClearEmergencyStop,
            EstopAction::Status => return Ok(ExitCode::SUCCESS),
        };
        rig_host::boards::tell(
            &spec,
            &BoardOptions::default(),
            command,
            std::time::Duration::from_millis(500),
        )
        .with_context(|| format!("telling {spec}"))?;
        println!("{spec} acknowledged");
    }
    Ok(ExitCode::SUCCESS)
}
