//! Flying a batch's queued trials: in parallel on every core for boards that live on this host
//! (in-process, virtual), one at a time for QEMU and physical boards (whose pacing is real time
//! and whose one board cannot fly two trials).

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

use crate::catalog::CatalogStatus;
use rig_core::abort::Abort;
use rig_core::config::BoardSpec;
use rig_core::engine::TrialControl;
use rig_host::boards::BoardOptions;
use rig_host::trial::TrialOutcome;

use super::BatchError;
use super::store::{BatchStatus, BatchStore};
use crate::queue::{self, BatchClaim, BatchQueue, Kept};

/// How to run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Trials at once on a host board; default: the available cores. Ignored (1) for QEMU,
    /// serial and TCP boards.
    pub jobs: Option<usize>,
    /// How to start boards.
    pub board_opts: BoardOptions,
    /// Draw a progress bar on stderr (hidden anyway when stderr is not a terminal).
    pub progress: bool,
}

/// An exclusive `flock` on `DIR/batches/<id>/lock`, held while a process runs the batch. The
/// kernel drops it when the process dies, even by `kill -9`, so a resume knows that trials left
/// `running` are nobody's.
pub struct BatchLock {
    _file: File,
    batch_id: String,
}

impl BatchLock {
    /// Take the lock or fail at once with [`BatchError::Busy`].
    pub fn acquire(data_dir: &Path, batch_id: &str) -> Result<Self, BatchError> {
        use std::os::fd::AsRawFd;
        let dir = batch_dir(data_dir, batch_id);
        std::fs::create_dir_all(&dir).map_err(|e| BatchError::io(&dir, e))?;
        let path = dir.join("lock");
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| BatchError::io(&path, e))?;
        // SAFETY: flock on a file descriptor we own, open for the duration of the call.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            return Err(BatchError::Busy {
                batch_id: batch_id.into(),
                path,
            });
        }
        Ok(Self {
            _file: file,
            batch_id: batch_id.into(),
        })
    }

    /// The batch this lock holds.
    pub fn batch_id(&self) -> &str {
        &self.batch_id
    }
}

/// `DIR/batches/<id>`.
pub fn batch_dir(data_dir: &Path, batch_id: &str) -> PathBuf {
    data_dir.join("batches").join(batch_id)
}

/// Whether trials of this board may fly at once.
pub fn parallel(board: &BoardSpec) -> bool {
    matches!(board, BoardSpec::InProcess | BoardSpec::Virtual)
}

/// Resume and fly every queued trial of the batch, until none is left or `ctl.stop` is set
/// (the running trials then end aborted, their slots stay for the next resume). Returns the
/// batch's status at the end and the trials this resume found interrupted.
pub fn run(
    store: BatchStore,
    batch_id: &str,
    opts: &RunOptions,
    ctl: &TrialControl,
) -> Result<(BatchStatus, Vec<String>), BatchError> {
    let _lock = BatchLock::acquire(store.data_dir(), batch_id)?;
    let mut store = store;
    let interrupted = store.resume(batch_id)?;
    for id in &interrupted {
        tracing::warn!(
            "batch {batch_id}: trial {id} was interrupted; marked aborted, its slot queued again"
        );
    }
    let plan = store.plan(batch_id)?;
    let boards = plan.boards()?;
    let board = boards
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    let start = store.status(batch_id)?;
    let jobs = if boards.iter().all(parallel) {
        opts.jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1)
    } else {
        1
    };
    let mcap_dir = store.mcap_dir();
    std::fs::create_dir_all(&mcap_dir).map_err(|e| BatchError::io(&mcap_dir, e))?;
    eprintln!(
        "batch {batch_id} ({}): {} of {} trials to fly on {board}, {jobs} at a time",
        plan.name, start.pending, start.total
    );
    let flying = Flying {
        batch_id,
        opts,
        ctl,
        mcap_dir: &mcap_dir,
        store: Mutex::new(store),
        bar: progress_bar(opts.progress, &start),
        failures: AtomicU64::new(start.failures),
    };
    let results: Vec<Result<(), BatchError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..jobs).map(|_| s.spawn(|| flying.work())).collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or(Err(BatchError::WorkerPanicked)))
            .collect()
    });
    flying.bar.finish_and_clear();
    for r in results {
        r?;
    }
    let store = flying
        .store
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    Ok((store.status(batch_id)?, interrupted))
}

/// The batch's bar (hidden without `progress`), at the trials already done.
fn progress_bar(progress: bool, start: &BatchStatus) -> ProgressBar {
    let bar = if progress {
        crate::progress::bar(start.total)
    } else {
        ProgressBar::hidden()
    };
    if let Ok(style) = ProgressStyle::with_template(
        "{bar:40} {pos}/{len} trials · {msg} · {elapsed_precise} elapsed · ETA {eta}",
    ) {
        bar.set_style(style);
    }
    bar.set_position(start.done);
    bar.set_message(format!("{} failures", start.failures));
    bar
}

/// What the batch's worker threads share while they fly.
struct Flying<'a> {
    batch_id: &'a str,
    opts: &'a RunOptions,
    ctl: &'a TrialControl,
    mcap_dir: &'a Path,
    store: Mutex<BatchStore>,
    bar: ProgressBar,
    failures: AtomicU64,
}

impl Flying<'_> {
    /// One worker: claim the next queued trial, fly it, record it; until none is left, a stop
    /// or an emergency stop (which ends the batch's flying; its queued trials stay for a
    /// resume).
    fn work(&self) -> Result<(), BatchError> {
        let ctl = self.ctl;
        let mut queue = BatchQueue {
            store: &self.store,
            batch_id: self.batch_id,
        };
        while !ctl.stop.load(Ordering::Relaxed) && !ctl.estop.load(Ordering::SeqCst) {
            let Some(ended) = queue::fly_next(&mut queue, |c| self.fly(c))? else {
                return Ok(());
            };
            if let Kept::Unrecorded(e) = &ended.kept {
                return Err(BatchError::Unrecorded {
                    trial_id: ended.claim.id,
                    message: e.clone(),
                });
            }
            let status = ended.status();
            if status != CatalogStatus::Completed {
                let n = self.failures.fetch_add(1, Ordering::Relaxed) + 1;
                self.bar.set_message(format!("{n} failures"));
            }
            self.bar.inc(1);
            if self.bar.is_hidden() {
                eprintln!(
                    "batch {}: trial {} {}",
                    self.batch_id,
                    ended.claim.id,
                    status.name()
                );
            }
        }
        Ok(())
    }

    /// One claimed trial, as every queue's trials fly.
    fn fly(&self, claim: &BatchClaim) -> Result<TrialOutcome, Abort> {
        let flight = rig_host::trial::Flight {
            mcap_dir: self.mcap_dir,
            board_opts: &self.opts.board_opts,
            ctl: self.ctl,
        };
        let claimed = rig_host::trial::Claimed {
            id: &claim.id,
            config: &claim.config,
        };
        rig_host::trial::fly_claimed(claimed, flight, |_| Ok(()), None)
    }
}
