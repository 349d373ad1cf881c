//! `rig-server batch` (on this rig or, with `--on-fleet`, queued for a fleet) and
//! `rig-server report`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use clap::Args;

use rig_catalog::batch::{
    BatchCatalog, BatchResult, BatchStore, Plan, RunOptions, Seeds, batch_dir,
};
use rig_catalog::catalog::CATALOG_FILE;
use rig_core::engine::TrialControl;
use rig_fleet::Db;
use rig_fleet::own_catalog::{CatalogAt, POINTER_FILE};
use rig_host::boards::BoardOptions;

use crate::{fleet_cmd, read_vehicle, stop_on_signal};

#[derive(Args)]
pub struct BatchArgs {
    /// The plan: a TOML file, or `paper` (Experiments 1 and 2, three controllers). Optional
    /// with --resume.
    plan: Option<String>,
    /// Seeds 1..=N instead of the plan's (default for `paper`: 10).
    #[arg(long)]
    seeds: Option<u64>,
    /// Catalog, MCAP files and reports (default: the platform's data directory).
    #[arg(long, env = "HILRIG_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Resume this batch (its own plan; PLAN must be omitted or describe the same plan).
    #[arg(long, value_name = "BATCH_ID")]
    resume: Option<String>,
    /// Start a new batch even if an unfinished one has exactly this plan (default: resume it).
    #[arg(long, conflicts_with = "resume")]
    fresh: bool,
    /// A vehicle profile (TOML, as `rig-server calibrate` writes) for every trial of the plan.
    #[arg(long, value_name = "FILE", conflicts_with = "resume")]
    vehicle: Option<PathBuf>,
    /// Trials at once on in-process and virtual boards (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Where to write the report (default: DATA_DIR/batches/<id>/report).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// The QEMU image (default: the one `cargo xtask firmware` builds).
    #[arg(long, env = "HILRIG_QEMU_ELF")]
    qemu_elf: Option<PathBuf>,
    /// Queue the batch for the fleet's workers instead of flying it here, follow it, and write
    /// the report (docs/fleet.md).
    /// (`--qemu-elf`, which may come from HILRIG_QEMU_ELF, is the workers' business and ignored.)
    #[arg(long, conflicts_with_all = ["resume", "fresh", "jobs"])]
    on_fleet: bool,
    /// The fleet's catalog, postgres://USER@HOST:PORT/DATABASE (default: HILRIG_CATALOG).
    #[arg(long, value_name = "URL", requires = "on_fleet")]
    catalog: Option<String>,
}

#[derive(Args)]
pub struct ReportArgs {
    /// The batch id (`rig-server batch` prints it).
    batch_id: String,
    /// Catalog and MCAP files (default: the platform's data directory).
    #[arg(long, env = "HILRIG_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Directory for report.html, report.json and report.csv.
    #[arg(long)]
    out: PathBuf,
    /// The catalog that holds the batch: a fleet's (postgres://USER@HOST:PORT/DATABASE) or a
    /// rig's data directory (default: --data-dir's).
    #[arg(long, value_name = "URL|DIR")]
    catalog: Option<String>,
    /// Copy every trial's archive into OUT/trials (from the bucket, the shared path or the rig's
    /// data directory) and link the report to those copies.
    #[arg(long)]
    fetch_archives: bool,
}

pub fn load_plan(arg: &str, seeds: Option<u64>) -> anyhow::Result<Plan> {
    let mut plan = if arg == "paper" {
        Plan::paper(10)
    } else {
        let text = std::fs::read_to_string(arg).with_context(|| format!("reading {arg}"))?;
        Plan::from_toml(&text).map_err(|e| anyhow::anyhow!("{arg}: {e}"))?
    };
    if let Some(n) = seeds {
        plan.seeds = Seeds::Count(n);
    }
    plan.expand()?;
    Ok(plan)
}

pub fn batch(args: BatchArgs) -> anyhow::Result<ExitCode> {
    let data_dir = args
        .data_dir
        .clone()
        .unwrap_or_else(rig_server::server::default_data_dir);
    if args.on_fleet {
        let url = fleet_cmd::catalog_url(args.catalog.as_deref())?;
        let Some(plan) = plan_of(&args)? else {
            anyhow::bail!("--on-fleet: give a plan (a TOML file or `paper`)");
        };
        return fleet_cmd::batch(&plan, &url, args.out.clone(), data_dir, args.quiet);
    }
    // The data directory's catalog, wherever it is (its SQLite file, or the database its
    // pointer file names).
    let at = CatalogAt::of_data_dir(&data_dir)?;
    let mut store = at.batches(&data_dir)?;
    let batch_id = batch_to_fly(&args, &mut store)?;
    eprintln!(
        "batch {batch_id}: data in {}; resume with `rig-server batch --resume {batch_id} --data-dir {}`",
        data_dir.display(),
        data_dir.display()
    );
    let mut opts = RunOptions {
        jobs: args.jobs,
        board_opts: BoardOptions::default(),
        progress: !args.quiet,
    };
    if let Some(elf) = &args.qemu_elf {
        opts.board_opts.qemu_elf = elf.clone();
    }
    let latch = store.catalog().estop_latch()?;
    if latch.latched {
        anyhow::bail!(
            "the emergency stop is latched in {} (by {}: {}); a person releases it with \
             `rig-server estop release --data-dir {}` or on the dashboard",
            data_dir.display(),
            latch.by,
            latch.note,
            data_dir.display()
        );
    }
    let ctl = Arc::new(TrialControl::default());
    stop_on_signal(&ctl, false);
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let follower = rig_catalog::catalog::follow_latch(
        at.open()?,
        Arc::clone(&ctl.estop),
        Arc::clone(&done),
        std::time::Duration::from_millis(200),
    )?;
    let catalog = std::path::PathBuf::from(store.catalog().location());
    let flown = rig_catalog::batch::runner::run(store, &batch_id, &opts, &ctl);
    done.store(true, std::sync::atomic::Ordering::SeqCst);
    let _ = follower.join();
    let (status, interrupted) = flown?;
    if ctl.estop.load(std::sync::atomic::Ordering::SeqCst) {
        eprintln!(
            "batch {batch_id}: the emergency stop was pressed; its queued trials wait for a \
             release and `rig-server batch --resume {batch_id}`"
        );
    }
    let report_dir = args
        .out
        .clone()
        .unwrap_or_else(|| batch_dir(&data_dir, &batch_id).join("report"));
    let mut store = at.batches(&data_dir)?;
    rig_catalog::batch::write_report(&mut store, &batch_id, &report_dir, false)?;
    batch_done(BatchResult::new(&status, interrupted, report_dir, catalog))
}

/// A batch's last words, on one rig or the fleet: the counts and the report on stderr, the
/// JSON line on stdout; exit status 3 when a slot is aborted or pending.
pub fn batch_done(r: BatchResult) -> anyhow::Result<ExitCode> {
    eprintln!(
        "batch {}: {} completed, {} crashed, {} aborted, {} pending of {}; report: {}",
        r.batch_id,
        r.completed,
        r.crashed,
        r.aborted,
        r.pending,
        r.trials,
        r.report_dir.join("report.html").display()
    );
    println!("{}", serde_json::to_string(&r)?);
    Ok(if r.aborted > 0 || r.pending > 0 {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

/// The batch to fly: the one named by `--resume` (whose plan PLAN, if given, must be), an
/// unfinished one with the same plan (unless `--fresh`), or a new one.
fn batch_to_fly(args: &BatchArgs, store: &mut BatchStore) -> anyhow::Result<String> {
    let plan = plan_of(args)?;
    Ok(match (&args.resume, &plan) {
        (Some(id), plan) => {
            let stored = store.plan(id)?;
            if let Some(p) = plan
                && p.resolved() != stored
            {
                anyhow::bail!(
                    "batch {id} was created from a different plan; omit PLAN to resume it"
                );
            }
            id.clone()
        }
        (None, Some(plan)) => match (args.fresh, store.unfinished_with_plan(plan)?) {
            (false, Some(id)) => {
                eprintln!(
                    "resuming unfinished batch {id} with the same plan (--fresh starts a new one)"
                );
                id
            }
            _ => store.create(plan)?,
        },
        (None, None) => anyhow::bail!("give a plan (a TOML file or `paper`) or --resume BATCH_ID"),
    })
}

/// The plan named on the command line, with its seeds and vehicle as the flags give them.
fn plan_of(args: &BatchArgs) -> anyhow::Result<Option<Plan>> {
    args.plan
        .as_deref()
        .map(|p| load_plan(p, args.seeds))
        .transpose()?
        .map(|mut plan| -> anyhow::Result<Plan> {
            if let Some(v) = &args.vehicle {
                plan.base.vehicle = Some(read_vehicle(v)?);
                plan.expand()?;
            }
            Ok(plan)
        })
        .transpose()
}

pub fn report(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let data_dir = args
        .data_dir
        .clone()
        .unwrap_or_else(rig_server::server::default_data_dir);
    let mut catalog = open_batch_catalog(args.catalog.as_deref(), &data_dir)?;
    let report = rig_catalog::batch::write_report(
        catalog.as_mut(),
        &args.batch_id,
        &args.out,
        args.fetch_archives,
    )
    .with_context(|| {
        format!(
            "the report of batch {} in the {}",
            args.batch_id,
            catalog.describe()
        )
    })?;
    for r in &report.comparisons {
        eprintln!("{}", r.sentence);
    }
    eprintln!("report: {}", args.out.join("report.html").display());
    Ok(ExitCode::SUCCESS)
}

/// The catalog `rig-server report` reads: a fleet's (`postgres://…`, `postgresql://…`), or a
/// rig's data directory (its `catalog.sqlite`, or the file itself).
pub fn open_batch_catalog(
    catalog: Option<&str>,
    data_dir: &std::path::Path,
) -> anyhow::Result<Box<dyn BatchCatalog>> {
    let local = |dir: &std::path::Path| -> anyhow::Result<Box<dyn BatchCatalog>> {
        let dir = if dir.file_name() == Some(std::ffi::OsStr::new(CATALOG_FILE)) {
            dir.parent().unwrap_or(std::path::Path::new("."))
        } else {
            dir
        };
        if !dir.join(CATALOG_FILE).is_file() && !dir.join(POINTER_FILE).is_file() {
            anyhow::bail!(
                "--catalog: {} holds no {CATALOG_FILE} (nor {POINTER_FILE}); name a rig's data \
                 directory or a fleet's postgres://USER@HOST:PORT/DATABASE",
                dir.display()
            );
        }
        Ok(Box::new(CatalogAt::of_data_dir(dir)?.batches(dir)?))
    };
    match catalog {
        Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
            fleet_cmd::warn_on_password(url);
            Ok(Box::new(Db::open(url)?))
        }
        Some(path) => local(std::path::Path::new(
            path.strip_prefix("sqlite://").unwrap_or(path),
        )),
        None => Ok(Box::new(
            CatalogAt::of_data_dir(data_dir)?.batches(data_dir)?,
        )),
    }
}
