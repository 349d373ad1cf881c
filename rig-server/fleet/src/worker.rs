//! A fleet worker: `--slots` threads that each claim, fly and record one trial at a time, and a
//! heartbeat that renews their leases. Every thread has its own connection, so a database
//! restart costs each a reconnect and no claim.
//!
//! A worker that comes back under the same name marks aborted what it held before (it no
//! longer flies it), so the slot is queued again at once instead of when the lease lapses. Two
//! live workers of one name would renew each other's leases: the second is refused.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rig_catalog::catalog::{Catalog, now_ms};
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::{BoardSpec, TrialConfig};
use rig_core::engine::TrialControl;
use rig_host::boards::BoardOptions;
use rig_host::trial::TrialOutcome;

use crate::archive::ArchiveStore;
use crate::estop;
use crate::queue::{self, Claim};
use crate::{Db, FleetError, WORK_CHANNEL};
use rig_catalog::queue::{Flown, Kept, Queue as _};

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct WorkerOptions {
    /// Its name in the catalog (unique among live workers).
    pub name: String,
    /// The board it flies.
    pub board: BoardSpec,
    /// Extra classes of trial it claims.
    pub tags: Vec<String>,
    /// Trials at once (host boards only).
    pub slots: usize,
    /// Where its archives go (`DIR/trials`) and whose e-stop latch it follows.
    pub data_dir: PathBuf,
    /// How long a claim holds without renewal.
    pub lease: Duration,
    /// How to start boards.
    pub board_opts: BoardOptions,
    /// Where archives go (`s3://…`, `file:///…`; `None`: `DATA_DIR/trials`).
    pub archive_store: Option<String>,
    /// How often archives whose upload failed are tried again (a store elsewhere only).
    pub archive_retry: Duration,
}

/// Longest worker name.
pub const MAX_NAME_LEN: usize = 128;

/// Why `name` cannot be a worker's name, if it cannot: 1–128 characters, none of them a control
/// character or white space, and not `*` (the fleet's e-stop for every worker is kept under it).
pub fn name_error(name: &str) -> Option<String> {
    if name.is_empty() || name.chars().count() > MAX_NAME_LEN {
        return Some(format!("a worker's name is 1–{MAX_NAME_LEN} characters"));
    }
    if name.contains('*') {
        return Some(format!(
            "{name:?}: a worker's name has no '*' (it stands for every worker)"
        ));
    }
    if name.chars().any(|c| c.is_control() || c.is_whitespace()) {
        return Some(format!(
            "{name:?}: a worker's name has no control characters or spaces"
        ));
    }
    None
}

/// This host's name, as the kernel has it.
pub fn host_name() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
}

/// Default of [`WorkerOptions::archive_retry`].
pub const ARCHIVE_RETRY: Duration = Duration::from_secs(60);

impl WorkerOptions {
    /// The classes of trial this worker claims.
    pub fn classes(&self) -> Vec<String> {
        let mut c = vec![queue::board_class(&self.board)];
        c.extend(self.tags.iter().cloned());
        c
    }
}

/// Register the worker: refuse a name that is live elsewhere, mark aborted what this name held
/// before, record board, tags and host. Returns the trial ids it marked aborted.
pub fn register(db: &mut Db, o: &WorkerOptions) -> Result<Vec<String>, FleetError> {
    let secs = o.lease.as_secs_f64();
    let live = db.run(|c| {
        c.query_opt(
            "SELECT host, pid, extract(epoch FROM now() - heartbeat)::float8 FROM fleet_workers
             WHERE name = $1 AND state = 'up' AND heartbeat > now() - make_interval(secs => $2)",
            &[&o.name, &secs],
        )
    })?;
    let host = host_name().unwrap_or_else(|| "unknown".into());
    if let Some(r) = live {
        let (at, pid): (String, i32) = (r.get(0), r.get(1));
        // The same name on this host, its process gone (killed, then started again by its
        // supervisor within the lease): that worker is this one's past, not a rival.
        let gone = at == host && !std::path::Path::new(&format!("/proc/{pid}")).exists();
        if !gone {
            return Err(FleetError::NameTaken {
                name: o.name.clone(),
                host: at,
                pid,
                age_s: r.get(2),
            });
        }
    }
    let abandoned = abandon(db, &o.name, "restarted")?;
    let board = o.board.to_string();
    let tags = o.tags.join(",");
    let slots = o.slots as i32;
    let pid = std::process::id() as i32;
    db.run(|c| {
        c.execute(
            "INSERT INTO fleet_workers (name, board, tags, slots, host, pid, started_ms, heartbeat,
                                        state)
             VALUES ($1, $2, $3, $4, $5, $6, $7, now(), 'up')
             ON CONFLICT (name) DO UPDATE SET board = $2, tags = $3, slots = $4, host = $5,
                 pid = $6, started_ms = $7, heartbeat = now(), state = 'up'",
            &[&o.name, &board, &tags, &slots, &host, &pid, &now_ms()],
        )
    })?;
    Ok(abandoned)
}

/// Mark aborted every attempt `worker` holds (it is starting again, or stopping without
/// them), queueing each slot's next attempt. Returns their trial ids.
pub fn abandon(db: &mut Db, worker: &str, why: &str) -> Result<Vec<String>, FleetError> {
    let held = db.run(|c| {
        c.query(
            "SELECT trial_id, batch_id, slot, attempt FROM fleet_attempts
             WHERE worker = $1 AND status = 'running'",
            &[&worker],
        )
    })?;
    let mut ids = Vec::new();
    for r in held {
        let claim = Claim {
            trial_id: r.get(0),
            batch_id: r.get(1),
            slot: r.get::<_, i32>(2) as u32,
            attempt: r.get::<_, i32>(3) as u32,
            config: Default::default(),
            class: String::new(),
        };
        let abort = Abort::new(
            AbortCode::Interrupted,
            format!("interrupted: worker {worker} {why} while flying it"),
        );
        if queue::finish(db, worker, &claim, Err(&abort), None)? {
            ids.push(claim.trial_id);
        }
    }
    Ok(ids)
}

/// What a worker on `board` flies for `claim`: the planned configuration, on the worker's own
/// board when it was claimed for one of the worker's tags (the plan named a class of bench, and
/// each bench flies its own board).
pub fn config_for(claim: &Claim, board: &BoardSpec) -> TrialConfig {
    let mut config = claim.config.clone();
    if claim.class != queue::board_class(board) {
        config.board = Some(board.to_string());
    }
    config
}

/// Run the worker until `ctl.stop` is set: the heartbeat and `slots` flying threads. Trials in
/// flight when it stops end aborted (the engine disarms the board) and are queued again.
pub fn run(url: &str, o: &WorkerOptions, ctl: &Arc<TrialControl>) -> Result<(), FleetError> {
    let mut db = Db::open(url)?;
    for id in register(&mut db, o)? {
        tracing::warn!(
            "worker {}: trial {id} was ours before a restart; queued again",
            o.name
        );
    }
    let mcap_dir =
        std::path::absolute(o.data_dir.join("trials")).map_err(|source| FleetError::Io {
            path: o.data_dir.clone(),
            source,
        })?;
    std::fs::create_dir_all(&mcap_dir).map_err(|source| FleetError::Io {
        path: mcap_dir.clone(),
        source,
    })?;
    // The e-stop's state before the first claim: the fleet's latch and the data directory's.
    let local = Catalog::open(&o.data_dir).map_err(|e| latch_error(o, e))?;
    let (fleet, _) = estop::holds(&mut db, &o.name)?;
    ctl.estop
        .store(fleet || estop::local_latched(&local), Ordering::SeqCst);
    drop(local);
    eprintln!(
        "worker {}: flying {} ({} at a time) for {}; classes {}",
        o.name,
        o.board,
        o.slots,
        db.url(),
        o.classes().join(", ")
    );
    let archive = ArchiveStore::parse(o.archive_store.as_deref())?;
    let done = Arc::new(AtomicBool::new(false));
    let result = std::thread::scope(|s| {
        let beat = s.spawn(|| heartbeat(url, o, &done));
        let uploads = s.spawn(|| retry_uploads(url, o, &archive, &mcap_dir, &done));
        let stop = s.spawn(|| estop::follow(url, &o.name, &o.data_dir, ctl, &done));
        let slots: Vec<_> = (0..o.slots)
            .map(|i| {
                let slot = Slot {
                    url,
                    o,
                    ctl,
                    mcap_dir: &mcap_dir,
                    archive: &archive,
                    index: i,
                };
                s.spawn(move || {
                    let r = slot.work();
                    if let Err(e) = &r {
                        // One slot failing stops the worker (its supervisor starts it again),
                        // rather than leaving it up with fewer slots than it says.
                        tracing::error!("worker {} slot {i}: {e}; stopping the worker", o.name);
                        ctl.stop.store(true, Ordering::SeqCst);
                    }
                    r
                })
            })
            .collect();
        let mut result = Ok(());
        for h in slots {
            let r = h.join().unwrap_or(Err(FleetError::SlotPanicked));
            if result.is_ok() {
                result = r;
            }
        }
        done.store(true, Ordering::SeqCst);
        let _ = beat.join();
        let _ = stop.join();
        let _ = uploads.join();
        result
    });
    let _ = db.run(|c| {
        c.execute(
            "UPDATE fleet_workers SET state = 'stopped' WHERE name = $1 AND pid = $2",
            &[&o.name, &(std::process::id() as i32)],
        )
    });
    result
}

fn latch_error(o: &WorkerOptions, e: rig_catalog::catalog::CatalogError) -> FleetError {
    FleetError::Latch {
        dir: o.data_dir.clone(),
        message: e.to_string(),
    }
}

/// Renew the worker's leases every third of a lease until `done`.
fn heartbeat(url: &str, o: &WorkerOptions, done: &AtomicBool) {
    every(url, o.lease / 3, done, |db| {
        if let Err(e) = queue::renew(db, &o.name, o.lease) {
            tracing::warn!("worker {}: heartbeat: {e}", o.name);
        }
    });
}

/// Run `f` on a connection of its own every `period` until `done`, connecting again after a
/// failure (a pass without a connection is skipped).
fn every(url: &str, period: Duration, done: &AtomicBool, mut f: impl FnMut(&mut Db)) {
    let mut db: Option<Db> = None;
    while !done.load(Ordering::SeqCst) {
        if db.is_none() {
            db = Db::connect(url).ok();
        }
        if let Some(d) = db.as_mut() {
            f(d);
        }
        let until = Instant::now() + period;
        while !done.load(Ordering::SeqCst) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Archives still on this rig because their upload failed: every `o.archive_retry` (and once
/// at the start, for what a previous run left), each file in `mcap_dir` whose attempt is this
/// worker's, finished, and names no archive is uploaded again; once the store holds it, the
/// catalog names it and the local copy goes. A trial in flight is `running` and never touched;
/// files of trials the fleet does not know (a local dashboard's) are left alone.
fn retry_uploads(
    url: &str,
    o: &WorkerOptions,
    archive: &ArchiveStore,
    mcap_dir: &Path,
    done: &AtomicBool,
) {
    if matches!(archive, ArchiveStore::Local) {
        return;
    }
    every(url, o.archive_retry, done, |db| {
        if let Err(e) = upload_left_behind(db, o, archive, mcap_dir) {
            tracing::warn!("worker {}: trying failed uploads again: {e}", o.name);
        }
    });
}

/// One pass of `retry_uploads`; the number of archives it stored.
pub fn upload_left_behind(
    db: &mut Db,
    o: &WorkerOptions,
    archive: &ArchiveStore,
    mcap_dir: &Path,
) -> Result<usize, FleetError> {
    let on_disk: Vec<String> = std::fs::read_dir(mcap_dir)
        .map_err(|source| FleetError::Io {
            path: mcap_dir.to_path_buf(),
            source,
        })?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_suffix(".mcap").map(str::to_string)
        })
        .collect();
    if on_disk.is_empty() {
        return Ok(0);
    }
    let waiting: Vec<String> = db
        .run(|c| {
            c.query(
                "SELECT trial_id FROM fleet_attempts
                 WHERE worker = $1 AND mcap IS NULL AND trial_id = ANY($2)
                   AND status IN ('completed', 'crashed', 'aborted')
                 ORDER BY trial_id",
                &[&o.name, &on_disk],
            )
        })?
        .iter()
        .map(|r| r.get(0))
        .collect();
    let mut stored = 0;
    for id in waiting {
        let file = mcap_dir.join(format!("{id}.mcap"));
        match archive.keep(&file, &id) {
            Ok(at) => {
                db.run(|c| {
                    c.execute(
                        "UPDATE fleet_attempts SET mcap = $2 WHERE trial_id = $1 AND mcap IS NULL",
                        &[&id, &at],
                    )
                })?;
                eprintln!(
                    "worker {}: trial {id}'s archive stored on a later try: {at}",
                    o.name
                );
                stored += 1;
            }
            // The store is still away: the next pass tries again.
            Err(e) => {
                tracing::warn!("worker {}: trial {id}: {e}", o.name);
                break;
            }
        }
    }
    Ok(stored)
}

/// One flying thread of a worker.
struct Slot<'a> {
    url: &'a str,
    o: &'a WorkerOptions,
    ctl: &'a Arc<TrialControl>,
    mcap_dir: &'a std::path::Path,
    archive: &'a ArchiveStore,
    index: usize,
}

impl Slot<'_> {
    fn stopped(&self) -> bool {
        self.ctl.stop.load(Ordering::SeqCst)
    }

    /// Whether an e-stop holds the worker ([`estop::follow`] keeps the flag).
    fn held_by_estop(&self) -> bool {
        self.ctl.estop.load(Ordering::SeqCst)
    }

    fn work(&self) -> Result<(), FleetError> {
        let mut db = Db::connect(self.url)?;
        db.listen(WORK_CHANNEL)?;
        let mut queue = FleetQueue {
            db,
            worker: &self.o.name,
            classes: self.o.classes(),
            lease: self.o.lease,
            archive: self.archive,
        };
        let mut told = false;
        while !self.stopped() {
            if self.held_by_estop() {
                if !told {
                    eprintln!(
                        "worker {}: an emergency stop is latched (the fleet's, or the one in {}); \
                         claiming nothing until a person releases it",
                        self.o.name,
                        self.o.data_dir.display()
                    );
                    told = true;
                }
                std::thread::sleep(Duration::from_millis(200));
                continue;
            }
            told = false;
            let claimed = match queue.claim() {
                Ok(c) => c,
                Err(e) if e.is_connection() => {
                    tracing::warn!("worker {} slot {}: {e}", self.o.name, self.index);
                    std::thread::sleep(Duration::from_millis(500));
                    continue;
                }
                Err(e) => return Err(e),
            };
            match claimed {
                Some(claim) => self.fly_and_record(&mut queue, claim)?,
                None => {
                    // Woken by a new batch or a requeued attempt; else look again in a second.
                    if let Err(e) = queue.db.wait(Duration::from_secs(1))
                        && !e.is_connection()
                    {
                        return Err(e);
                    }
                }
            }
        }
        Ok(())
    }

    fn fly_and_record(&self, queue: &mut FleetQueue<'_>, claim: Claim) -> Result<(), FleetError> {
        let started = Instant::now();
        let config = config_for(&claim, &self.o.board);
        let ended = rig_catalog::queue::fly_claim(queue, claim, |claim| self.fly(claim, &config))?;
        let (claim, status) = (&ended.claim, ended.describe());
        match &ended.kept {
            Kept::Recorded => eprintln!(
                "worker {}: trial {} (batch {} slot {} attempt {}) {status} on {} in {:.1} s",
                self.o.name,
                claim.trial_id,
                claim.batch_id,
                claim.slot,
                claim.attempt,
                config.board.as_deref().unwrap_or("in-process"),
                started.elapsed().as_secs_f64()
            ),
            Kept::Discarded => eprintln!(
                "worker {}: trial {} {status}, but its lease had lapsed and the slot was given \
                 to another; this result is discarded",
                self.o.name, claim.trial_id
            ),
            Kept::Unrecorded(e) => eprintln!(
                "worker {}: trial {} {status}, but the catalog stayed away ({e}); the result is \
                 dropped and the slot is flown again once the lease lapses",
                self.o.name, claim.trial_id
            ),
        }
        Ok(())
    }

    /// Fly the claimed attempt, with `config` ([`config_for`] it), as every queue's trials fly.
    fn fly(&self, claim: &Claim, config: &TrialConfig) -> Result<TrialOutcome, Abort> {
        let claimed = rig_host::trial::Claimed {
            id: &claim.trial_id,
            config,
        };
        let flight = rig_host::trial::Flight {
            mcap_dir: self.mcap_dir,
            board_opts: &self.o.board_opts,
            ctl: self.ctl,
        };
        rig_host::trial::fly_claimed(claimed, flight, |_| Ok(()), None)
    }
}

/// The fleet's leased queue as one of a worker's flying threads claims from it: attempts of
/// the worker's classes, held under its name while its heartbeat renews the lease; lapsed
/// leases are reaped before each claim. A finished trial's result is asked again for three
/// leases while the catalog is away (a lease that lapsed meanwhile makes the write a no-op,
/// never a second count).
pub struct FleetQueue<'a> {
    /// The thread's own connection.
    pub db: Db,
    /// The worker's name.
    pub worker: &'a str,
    /// The classes it claims.
    pub classes: Vec<String>,
    /// How long a claim holds without renewal.
    pub lease: Duration,
    /// Where its archives go.
    pub archive: &'a ArchiveStore,
}

impl rig_catalog::queue::Queue for FleetQueue<'_> {
    type Claim = Claim;
    type Error = FleetError;

    fn claim(&mut self) -> Result<Option<Claim>, FleetError> {
        for id in queue::reap(&mut self.db)? {
            tracing::warn!(
                "worker {}: trial {id} lost its lease; queued again",
                self.worker
            );
        }
        queue::claim(&mut self.db, self.worker, &self.classes, self.lease)
    }

    fn keep_archive(&mut self, claim: &Claim, outcome: &TrialOutcome) -> Option<String> {
        match self.archive.keep(&outcome.mcap, &claim.trial_id) {
            Ok(at) => Some(at),
            Err(e) => {
                eprintln!("worker {}: trial {}: {e}", self.worker, claim.trial_id);
                None
            }
        }
    }

    fn finish(
        &mut self,
        claim: &Claim,
        flown: &Flown,
        archive: Option<&str>,
    ) -> Result<bool, FleetError> {
        queue::finish(&mut self.db, self.worker, claim, flown.as_ref(), archive)
    }

    fn is_transient(e: &FleetError) -> bool {
        e.is_connection()
    }

    fn patience(&self) -> Duration {
        self.lease * 3
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

    use super::*;

    fn claim(class: &str, board: &str) -> Claim {
        Claim {
            trial_id: "t1".into(),
            batch_id: "b1".into(),
            slot: 0,
            attempt: 1,
            config: TrialConfig {
                board: Some(board.into()),
                ..TrialConfig::default()
            },
            class: class.into(),
        }
    }

    #[test]
    fn a_workers_name_is_printable_bounded_and_not_every_worker() {
        for ok in ["bench-2", "compute-1.lab", "hilrig-worker-0"] {
            assert_eq!(name_error(ok), None, "{ok}");
        }
        for bad in ["", "*", "bench*", "a b", "nul\0", "tab\t", &"w".repeat(129)] {
            assert!(name_error(bad).is_some(), "{bad:?}");
        }
    }

    #[test]
    fn a_trial_claimed_for_a_tag_flies_on_the_workers_own_board() {
        let bench = BoardSpec::parse("tcp:127.0.0.1:7000").unwrap();
        let flown = config_for(&claim("bench", "virtual"), &bench);
        assert_eq!(flown.board.as_deref(), Some("tcp:127.0.0.1:7000"));
        // Claimed for its board: the plan's board, untouched.
        let virt = BoardSpec::parse("virtual").unwrap();
        let flown = config_for(&claim("virtual", "virtual"), &virt);
        assert_eq!(flown.board.as_deref(), Some("virtual"));
        let flown = config_for(&claim("tcp:127.0.0.1:7000", "tcp:127.0.0.1:7000"), &bench);
        assert_eq!(flown.board.as_deref(), Some("tcp:127.0.0.1:7000"));
    }
}
