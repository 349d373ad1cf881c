//! The fleet's commands: `worker`, and the fleet form of `batch` (`--catalog postgres://…`). docs/fleet.md tells how a lab runs them.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Args;

use rig_catalog::batch::{BatchResult, Plan};
use rig_core::config::BoardSpec;
use rig_core::engine::TrialControl;
use rig_fleet::worker::WorkerOptions;
use rig_fleet::{Db, queue};
use rig_host::boards::BoardOptions;

/// Fly trials queued in a fleet catalog, as one of the lab's rigs.
#[derive(Args)]
pub struct WorkerArgs {
    /// The fleet's catalog: postgres://USER@HOST:PORT/DATABASE (the password from PGPASSWORD
    /// or the file HILRIG_CATALOG_PASSWORD_FILE names, never on the command line).
    #[arg(long, env = "HILRIG_CATALOG", value_name = "URL")]
    catalog: String,
    /// This worker's name, unique among the live workers (default: the host name).
    #[arg(long)]
    name: Option<String>,
    /// The board it flies: `virtual`, `in-process`, `qemu`, or a bench's own board
    /// (serial:PATH[@BAUD], tcp:HOST:PORT, ...), which then flies only the trials planned on it.
    #[arg(long, default_value = "virtual")]
    board: String,
    /// Classes of bench it also belongs to, comma-separated (a plan's `worker_class = "bench"`
    /// goes to every worker tagged `bench`, each flying its own --board).
    #[arg(long, value_delimiter = ',')]
    tags: Vec<String>,
    /// Trials at once (in-process and virtual boards only).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=64))]
    slots: u16,
    /// Where its MCAP files go (DATA_DIR/trials) and whose e-stop latch it follows.
    #[arg(long, env = "HILRIG_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Seconds a claim holds without a heartbeat; a worker silent that long loses its trial
    /// to another.
    #[arg(long, default_value_t = 10.0)]
    lease_s: f64,
    /// The QEMU image (default: the one `cargo xtask firmware` builds).
    #[arg(long, env = "HILRIG_QEMU_ELF")]
    qemu_elf: Option<PathBuf>,
    /// Where the archives go, for every rig to read: s3://BUCKET/PREFIX (endpoint and keys
    /// from AWS_ENDPOINT, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_DEFAULT_REGION,
    /// AWS_ALLOW_HTTP) or file:///SHARED/PATH (default: DATA_DIR/trials on this rig).
    #[arg(long, env = "HILRIG_ARCHIVE_STORE", value_name = "URL")]
    archive_store: Option<String>,
    /// Seconds between tries of the uploads that failed (their files wait on this rig; the
    /// catalog names them once stored).
    #[arg(long, default_value_t = rig_fleet::worker::ARCHIVE_RETRY.as_secs_f64())]
    archive_retry_s: f64,
}

/// Warn when a password came on the command line, where every user of the host can read it.
pub fn warn_on_password(url: &str) {
    if rig_fleet::redact(url) != url && std::env::var_os("HILRIG_CATALOG").is_none() {
        tracing::warn!(
            "the catalog URL carries a password, which any user of this host can read in the \
             process list; give it in PGPASSWORD or HILRIG_CATALOG_PASSWORD_FILE instead"
        );
    }
}

fn worker_options(a: &WorkerArgs) -> anyhow::Result<WorkerOptions> {
    let board = BoardSpec::parse(&a.board).map_err(|e| anyhow::anyhow!("--board: {e}"))?;
    let parallel = rig_catalog::batch::runner::parallel(&board);
    if a.slots > 1 && !parallel {
        anyhow::bail!(
            "--slots {}: a {board} board flies one trial at a time; only in-process and \
             virtual boards take more than one slot",
            a.slots
        );
    }
    if !(a.lease_s.is_finite() && (1.0..=600.0).contains(&a.lease_s)) {
        anyhow::bail!("--lease-s {}: give 1 to 600 seconds", a.lease_s);
    }
    for t in a.tags.iter().filter(|t| !t.is_empty()) {
        if let Some(e) = rig_catalog::batch::plan::class_error(t) {
            anyhow::bail!("--tags: {e}");
        }
        if ["virtual", "in-process", "qemu"].contains(&t.as_str()) {
            anyhow::bail!(
                "--tags {t}: {t} is a board, not a class of bench; a worker flies {t} trials \
                 when its --board is {t}"
            );
        }
    }
    if !(a.archive_retry_s.is_finite() && (0.5..=86_400.0).contains(&a.archive_retry_s)) {
        anyhow::bail!(
            "--archive-retry-s {}: give 0.5 to 86400 seconds",
            a.archive_retry_s
        );
    }
    let mut board_opts = BoardOptions::default();
    if let Some(elf) = &a.qemu_elf {
        board_opts.qemu_elf = elf.clone();
    }
    let name = a
        .name
        .clone()
        .or_else(rig_fleet::worker::host_name)
        .unwrap_or_else(|| "worker".into());
    if let Some(e) = rig_fleet::worker::name_error(&name) {
        anyhow::bail!("--name: {e}");
    }
    Ok(WorkerOptions {
        name,
        board,
        tags: a.tags.iter().filter(|t| !t.is_empty()).cloned().collect(),
        slots: usize::from(a.slots),
        data_dir: a
            .data_dir
            .clone()
            .unwrap_or_else(rig_server::server::default_data_dir),
        lease: Duration::from_secs_f64(a.lease_s),
        board_opts,
        archive_store: a.archive_store.clone(),
        archive_retry: Duration::from_secs_f64(a.archive_retry_s),
    })
}

/// `rig-server worker`.
pub fn worker(a: WorkerArgs) -> anyhow::Result<ExitCode> {
    warn_on_password(&a.catalog);
    let o = worker_options(&a)?;
    let ctl = Arc::new(TrialControl::default());
    crate::stop_on_signal(&ctl, true);
    rig_fleet::worker::run(&a.catalog, &o, &ctl)?;
    eprintln!("worker {}: stopped", o.name);
    Ok(ExitCode::SUCCESS)
}

/// The fleet's catalog for `batch --on-fleet` and `report --catalog`: the flag, else
/// `HILRIG_CATALOG`.
pub fn catalog_url(arg: Option<&str>) -> anyhow::Result<String> {
    let url = match arg {
        Some(u) => u.to_string(),
        None => std::env::var("HILRIG_CATALOG").map_err(|_| {
            anyhow::anyhow!(
                "--on-fleet: give the fleet's catalog with --catalog URL or HILRIG_CATALOG"
            )
        })?,
    };
    warn_on_password(&url);
    Ok(url)
}

/// `rig-server batch PLAN --on-fleet`: queue the plan in the fleet's catalog, follow its
/// progress, write the report, print the same JSON line as a batch on one rig.
pub fn batch(
    plan: &Plan,
    url: &str,
    out: Option<PathBuf>,
    data_dir: PathBuf,
    quiet: bool,
) -> anyhow::Result<ExitCode> {
    let mut db = Db::open(url)?;
    let batch_id = queue::create_batch(&mut db, plan, rig_catalog::batch::store::MAX_ATTEMPTS)?;
    let total = plan.trial_count().unwrap_or(0);
    eprintln!(
        "batch {batch_id} ({}): {total} trials queued on the fleet at {}; Ctrl-C stops \
         following it (the fleet flies on); `rig-server report {batch_id} --catalog URL --out DIR` \
         reads it back",
        plan.name,
        db.url()
    );
    follow_and_report(&mut db, &batch_id, out, &data_dir, quiet)
}

fn follow_and_report(
    db: &mut Db,
    batch_id: &str,
    out: Option<PathBuf>,
    data_dir: &std::path::Path,
    quiet: bool,
) -> anyhow::Result<ExitCode> {
    let ctl = Arc::new(TrialControl::default());
    crate::stop_on_signal(&ctl, false);
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        rig_catalog::progress::bar(0)
    };
    let status =
        rig_fleet::watch::follow(db, batch_id, &ctl.stop, Duration::from_millis(250), |s| {
            bar.set_length(s.total);
            bar.set_position(s.done);
            bar.set_message(format!("{} failures", s.failures));
            if bar.is_hidden() && !quiet {
                eprintln!("batch {batch_id}: {} of {} done", s.done, s.total);
            }
        })?;
    bar.finish_and_clear();
    if ctl.stop.load(Ordering::SeqCst) && status.pending > 0 {
        eprintln!(
            "batch {batch_id}: stopped following with {} trials pending; the fleet flies them",
            status.pending
        );
    }
    let report_dir =
        out.unwrap_or_else(|| rig_catalog::batch::batch_dir(data_dir, batch_id).join("report"));
    let catalog = PathBuf::from(db.url());
    rig_catalog::batch::write_report(db, batch_id, &report_dir, false)?;
    crate::batch_cmd::batch_done(BatchResult::new(&status, Vec::new(), report_dir, catalog))
}

/// `rig-server estop press|release|status --catalog URL [--worker NAME]`: change the fleet's
/// latch (`Some(latched)`) or show it, then each live worker's acknowledgement. A press waits
/// up to 2 s for every worker; exit status 4 names those that did not acknowledge.
pub fn estop(url: &str, worker: Option<&str>, action: Option<bool>) -> anyhow::Result<ExitCode> {
    if let Some(e) = worker.and_then(rig_fleet::worker::name_error) {
        anyhow::bail!("--worker: {e}");
    }
    let mut db = Db::open(url)?;
    if let Some(latched) = action {
        let note = if latched {
            "rig-server estop press"
        } else {
            "rig-server estop release"
        };
        rig_fleet::estop::set(&mut db, worker, latched, "cli", note)?;
    }
    let whom = worker.map_or("every worker".to_string(), |w| format!("worker {w}"));
    let deadline = std::time::Instant::now() + Duration::from_secs(2);
    let acks = loop {
        let acks: Vec<_> = rig_fleet::estop::acknowledgements(&mut db)?
            .into_iter()
            .filter(|a| worker.is_none_or(|w| w == a.worker))
            .collect();
        if action.is_none()
            || acks.iter().all(|a| a.acknowledged)
            || std::time::Instant::now() > deadline
        {
            break acks;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let (held, seq) = rig_fleet::estop::holds(&mut db, worker.unwrap_or("*"))?;
    println!(
        "fleet emergency stop for {whom} {} in {} (change {seq})",
        if held { "LATCHED" } else { "released" },
        db.url()
    );
    let mut missing = Vec::new();
    for a in &acks {
        let state = if a.latched { "latched" } else { "released" };
        match (a.acknowledged, a.ack_ms) {
            (true, Some(ms)) => println!("  {}: {state}, acknowledged in {ms:.0} ms", a.worker),
            (true, None) => println!("  {}: {state}", a.worker),
            (false, _) => {
                println!("  {}: {state}, NOT acknowledged", a.worker);
                missing.push(a.worker.clone());
            }
        }
    }
    if !missing.is_empty() {
        eprintln!(
            "not acknowledged by {}: check those rigs (their local e-stop and power)",
            missing.join(", ")
        );
        return Ok(ExitCode::from(4));
    }
    Ok(ExitCode::SUCCESS)
}
