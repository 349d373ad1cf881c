//! `kill -9` of the server during a batch, ten times at seeded random points
//! (docs/reliability.md, "Kill -9 during a batch").
//!
//! The real `rig-server serve --resume-queue` flies a batch of short in-process trials. Ten times
//! the test waits 100–700 ms after the server is listening, SIGKILLs it, checks the catalog with
//! the server dead, and starts it again on the same data directory. After every kill:
//!
//! - `PRAGMA integrity_check` says `ok`;
//! - every trial completed before an earlier kill is still completed, with the same
//!   `finished_ms` (not lost, not flown again), and no slot has two results;
//! - at most one trial was left `running` (the worker flies one at a time).
//!
//! In one round the emergency stop is pressed just before the kill: after the restart the board
//! panel says it is latched and nothing flies for a second; then it is released and the queue
//! resumed. At the end the batch completes with one result per slot, the only extra attempts
//! being those a kill (or the emergency stop) interrupted, and every MCAP file reads back.
//!
//! `HILRIG_KILL_SEED` (decimal or `0x` hex) picks the waits and the emergency-stop round.
//!
//! [`RigServer`] and [`http`] are shared with the soak test.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use rig_catalog::batch::{BatchStore, BatchTrial};
use rig_catalog::catalog::{CATALOG_FILE, CatalogStatus, TrialFilter, TrialRow};
use rig_core::abort::AbortCode;

/// The real `rig-server serve` as a child process, bound to a free port on 127.0.0.1. Killed
/// (SIGKILL) when dropped.
pub struct RigServer {
    child: Child,
    /// Where it listens.
    pub addr: SocketAddr,
    log: PathBuf,
}

impl RigServer {
    /// Start `rig-server serve` on `data_dir` with `extra` arguments; its stderr is appended to
    /// `log`. Returns once it printed its `LISTENING` line.
    pub fn start(data_dir: &Path, extra: &[&str], log: &Path) -> Self {
        Self::start_wrapped(&[], data_dir, extra, log)
    }

    /// [`RigServer::start`] under `wrapper` (a program and its arguments that run the server,
    /// e.g. `prlimit --nofile=1024:1024 --`).
    pub fn start_wrapped(wrapper: &[&str], data_dir: &Path, extra: &[&str], log: &Path) -> Self {
        let stderr = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .unwrap();
        // HILRIG_SERVER_BIN: another build of the server, to measure it against this one in
        // the same run (docs/reliability.md).
        let bin = std::env::var_os("HILRIG_SERVER_BIN")
            .unwrap_or_else(|| env!("CARGO_BIN_EXE_rig-server").into());
        let mut cmd = match wrapper {
            [] => Command::new(bin),
            [program, args @ ..] => {
                let mut c = Command::new(program);
                c.args(args).arg(bin);
                c
            }
        };
        let mut child = cmd
            .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
            .arg(data_dir)
            .args(extra)
            .env_remove("HILRIG_DATA_DIR")
            .env_remove("HILRIG_TOKEN")
            .env_remove("HILRIG_BIND")
            .env_remove("HILRIG_ALLOW_BOARD")
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            // Read to the end, so the server never blocks on a full pipe.
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(addr) = line.strip_prefix("LISTENING http://") {
                    let _ = tx.send(addr.to_string());
                }
            }
        });
        let addr = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(a) => a.parse().unwrap(),
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("no LISTENING line within 30 s\n{}", log_tail(log));
            }
        };
        Self {
            child,
            addr,
            log: log.to_path_buf(),
        }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL, and reap it.
    pub fn kill9(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// The end of its stderr, for failure messages.
    pub fn log_tail(&self) -> String {
        log_tail(&self.log)
    }
}

impl Drop for RigServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn log_tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let from = lines.len().saturating_sub(30);
    format!(
        "server log ({}):\n{}",
        log.display(),
        lines[from..].join("\n")
    )
}

/// One HTTP/1.1 request on a fresh connection (`Connection: close`) to `addr`, which is always
/// the server on 127.0.0.1; the status and the body. Bounded by a 5 s connect and 120 s read and
/// write timeouts (the series of a ten-minute trial takes a while in a debug build).
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&Value>,
) -> std::io::Result<(u16, Vec<u8>)> {
    http_within(addr, method, path, body, Duration::from_secs(120))
}

/// [`http`] with read and write timeouts of `within`.
pub fn http_within(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&Value>,
    within: Duration,
) -> std::io::Result<(u16, Vec<u8>)> {
    use std::io::{Error, ErrorKind};
    assert!(addr.ip().is_loopback(), "requests go to 127.0.0.1 only");
    let mut s = TcpStream::connect_timeout(&addr, within.min(Duration::from_secs(5)))?;
    s.set_read_timeout(Some(within))?;
    s.set_write_timeout(Some(within))?;
    let body = body.map(Value::to_string).unwrap_or_default();
    let content_type = if body.is_empty() {
        ""
    } else {
        "Content-Type: application/json\r\n"
    };
    // One write, as a browser sends it: written piecemeal, Nagle's algorithm would hold the
    // rest of the head for the server's delayed acknowledgement (40 ms).
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{content_type}Content-Length: {}\r\n\
         Connection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(request.as_bytes())?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw)?;
    let bad = |why: &str| Error::new(ErrorKind::InvalidData, why.to_string());
    let end = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .ok_or_else(|| bad("no end of the response head"))?;
    let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| bad("no status code"))?;
    let mut rest = &raw[end + 4..];
    if !head.contains("transfer-encoding: chunked") {
        return Ok((status, rest.to_vec()));
    }
    let mut out = Vec::new();
    loop {
        let line_end = rest
            .windows(2)
            .position(|w| w == b"\r\n")
            .ok_or_else(|| bad("bad chunk"))?;
        let size_text = String::from_utf8_lossy(&rest[..line_end]);
        let size = usize::from_str_radix(size_text.split(';').next().unwrap_or("").trim(), 16)
            .map_err(|_| bad("bad chunk size"))?;
        rest = &rest[line_end + 2..];
        if size == 0 {
            return Ok((status, out));
        }
        let chunk = rest.get(..size).ok_or_else(|| bad("short chunk"))?;
        out.extend_from_slice(chunk);
        rest = rest.get(size + 2..).ok_or_else(|| bad("short chunk"))?;
    }
}

/// [`http`], which must succeed, with the body as JSON (`Null` when it is not).
pub fn http_json(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let (status, bytes) =
        http(addr, method, path, body).unwrap_or_else(|e| panic!("{method} {path}: {e}"));
    (
        status,
        serde_json::from_slice(&bytes).unwrap_or(Value::Null),
    )
}

/// SplitMix64: a seeded, dependency-free stream of waits.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `lo..=hi` (the modulo bias is immaterial here).
    fn range(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo + 1)
    }
}

fn seed_from_env() -> u64 {
    let v = std::env::var("HILRIG_KILL_SEED").unwrap_or_default();
    let v = v.trim();
    if v.is_empty() {
        return 0x6b69_6c6c_0000_0001;
    }
    match v.strip_prefix("0x") {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => v.parse(),
    }
    .unwrap_or_else(|_| panic!("HILRIG_KILL_SEED={v:?} is not a number"))
}

/// Kills.
const KILLS: usize = 10;
/// Seeds per controller; two controllers, one scenario: 2 × this many slots. Lockstep
/// in-process trials of 0.5 s take ~20 ms each in a debug build on the 2-core machine, so the
/// ten kill rounds (~4 s of flying) finish a third to a half of them.
const SEEDS: u64 = 200;

/// `PRAGMA integrity_check` on the catalog (with the server dead): `ok`, or what is wrong
/// (a file too damaged to query says so in the error).
fn integrity_check(data: &Path) -> String {
    let check = || -> rusqlite::Result<Vec<String>> {
        let conn = rusqlite::Connection::open(data.join(CATALOG_FILE))?;
        let mut st = conn.prepare("PRAGMA integrity_check")?;
        st.query_map([], |r| r.get(0))?.collect()
    };
    match check() {
        Ok(rows) => rows.join("; "),
        Err(e) => format!("the check failed: {e}"),
    }
}

/// The batch as the catalog holds it: attempts (slot order) and their trial rows by id.
struct Snapshot {
    attempts: Vec<BatchTrial>,
    rows: BTreeMap<String, TrialRow>,
}

impl Snapshot {
    fn read(data: &Path, batch_id: &str) -> Self {
        let store = BatchStore::open(data).unwrap();
        let attempts = store.trials(batch_id).unwrap();
        let rows = store
            .catalog()
            .list(&TrialFilter {
                batch_id: Some(batch_id.to_string()),
                limit: Some(1000),
                ..TrialFilter::default()
            })
            .unwrap()
            .into_iter()
            .map(|r| (r.id.clone(), r))
            .collect::<BTreeMap<_, _>>();
        assert!(rows.len() < 1000, "the listing was cut at its limit");
        Self { attempts, rows }
    }

    fn with_status(&self, s: CatalogStatus) -> impl Iterator<Item = &BatchTrial> {
        self.attempts.iter().filter(move |t| t.status == Some(s))
    }

    /// Attempts that ended with a result (ran to their end, or the vehicle crashed).
    fn results(&self) -> impl Iterator<Item = &BatchTrial> {
        self.attempts.iter().filter(|t| {
            matches!(
                t.status,
                Some(CatalogStatus::Completed | CatalogStatus::Crashed)
            )
        })
    }
}

/// The checks after every kill: nothing completed earlier was lost or flown again, no slot has
/// two results, and every aborted attempt is one a kill or the emergency stop interrupted.
/// Adds the newly finished trials to `finished`.
fn check_after_kill(
    snap: &Snapshot,
    finished: &mut BTreeMap<String, (u32, Option<i64>)>,
    interrupted: &BTreeSet<String>,
    round: usize,
) {
    for (id, (slot, finished_ms)) in finished.iter() {
        let t = snap
            .attempts
            .iter()
            .find(|t| &t.trial_id == id)
            .unwrap_or_else(|| panic!("kill {round}: trial {id} (slot {slot}) is gone"));
        assert!(
            matches!(
                t.status,
                Some(CatalogStatus::Completed | CatalogStatus::Crashed)
            ),
            "kill {round}: trial {id} finished before, now {:?}",
            t.status
        );
        assert_eq!(
            &t.finished_ms, finished_ms,
            "kill {round}: trial {id} finished again (flown twice)"
        );
    }
    let mut per_slot: BTreeMap<u32, Vec<&str>> = BTreeMap::new();
    for t in snap.results() {
        per_slot.entry(t.slot).or_default().push(&t.trial_id);
    }
    for (slot, ids) in &per_slot {
        assert_eq!(
            ids.len(),
            1,
            "kill {round}: slot {slot} has two results: {ids:?}"
        );
    }
    for t in snap.with_status(CatalogStatus::Aborted) {
        let code = snap.rows.get(&t.trial_id).and_then(|r| r.abort_code);
        assert!(
            interrupted.contains(&t.trial_id)
                && matches!(
                    code,
                    Some(AbortCode::Interrupted | AbortCode::EmergencyStop)
                ),
            "kill {round}: trial {} aborted ({code:?}: {:?}), but no kill or emergency stop \
             interrupted it",
            t.trial_id,
            t.abort_reason
        );
    }
    for t in snap.results() {
        finished
            .entry(t.trial_id.clone())
            .or_insert((t.slot, t.finished_ms));
    }
}

/// Statuses of the batch's trials, through the API.
fn api_statuses(addr: SocketAddr, batch_id: &str) -> BTreeMap<String, (String, Value)> {
    let (code, v) = http_json(
        addr,
        "GET",
        &format!("/api/trials?batch_id={batch_id}&limit=1000"),
        None,
    );
    assert_eq!(code, 200, "{v}");
    v["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["id"].as_str().unwrap().to_string(),
                (
                    t["status"].as_str().unwrap().to_string(),
                    t["finished_ms"].clone(),
                ),
            )
        })
        .collect()
}

struct Round {
    wait_ms: u64,
    estop: bool,
    results_at_kill: usize,
    running_at_kill: Option<String>,
    check_ms: u128,
}

#[test]
fn kill_9_during_a_batch_loses_nothing_and_flies_nothing_twice() {
    let test_start = Instant::now();
    let seed = seed_from_env();
    let mut rng = SplitMix(seed);
    // Not the first or the last round, so kills land before and after it.
    let estop_round = rng.range(1, KILLS as u64 - 2) as usize;
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let log = dir.path().join("server.log");
    let serve_args = ["--resume-queue"];

    let mut server = RigServer::start(&data, &serve_args, &log);
    let plan = json!({
        "name": "kill-9",
        "board": "in-process",
        "seeds": SEEDS,
        "base": {"duration_s": 0.5},
        "controllers": [{"controller": "clf"}, {"controller": "pid"}],
        "scenarios": [{"scenario": "paper-exp1"}],
    });
    let (code, created) = http_json(server.addr, "POST", "/api/batches", Some(&plan));
    assert_eq!(code, 201, "{created}");
    let batch_id = created["batch_id"].as_str().unwrap().to_string();
    let total = created["total"].as_u64().unwrap();
    assert_eq!(total, 2 * SEEDS);

    // Trials that ended with a result: slot and finished_ms, as first seen.
    let mut finished: BTreeMap<String, (u32, Option<i64>)> = BTreeMap::new();
    // Trials a kill or the emergency stop interrupted: the only ones that may end aborted.
    let mut interrupted: BTreeSet<String> = BTreeSet::new();
    let mut rounds = Vec::new();
    for round in 1..=KILLS {
        let wait_ms = rng.range(100, 700);
        std::thread::sleep(Duration::from_millis(wait_ms));
        let estop = round == estop_round;
        if estop {
            let (code, v) = http_json(server.addr, "POST", "/api/estop", None);
            assert_eq!(code, 200, "{v}");
            // The answer waits for the catalog a bounded time; the kill comes once the board
            // panel says the catalog holds the latch.
            let deadline = Instant::now() + Duration::from_secs(10);
            let mut persisted = v["persisted"] == true;
            while !persisted {
                let (_, b) = http_json(server.addr, "GET", "/api/board", None);
                persisted = b["estop"]["latched"] == true;
                assert!(
                    Instant::now() < deadline,
                    "the latch never reached the catalog: {b}"
                );
                std::thread::sleep(Duration::from_millis(10));
            }
            if let Some(id) = v["stopped_trial"].as_str() {
                interrupted.insert(id.to_string());
            }
        }
        server.kill9();

        let checked = Instant::now();
        let integrity = integrity_check(&data);
        assert_eq!(integrity, "ok", "kill {round}: PRAGMA integrity_check");
        let snap = Snapshot::read(&data, &batch_id);
        let running: Vec<&BatchTrial> = snap.with_status(CatalogStatus::Running).collect();
        assert!(
            running.len() <= 1,
            "kill {round}: {} trials running at once",
            running.len()
        );
        interrupted.extend(running.iter().map(|t| t.trial_id.clone()));
        check_after_kill(&snap, &mut finished, &interrupted, round);
        let results = snap.results().count();
        assert!(
            (results as u64) < total,
            "kill {round} came after the batch had finished: make it longer (SEEDS)"
        );
        rounds.push(Round {
            wait_ms,
            estop,
            results_at_kill: results,
            running_at_kill: running.first().map(|t| t.trial_id.clone()),
            check_ms: checked.elapsed().as_millis(),
        });
        drop(snap);

        server = RigServer::start(&data, &serve_args, &log);
        if estop {
            let (_, board) = http_json(server.addr, "GET", "/api/board", None);
            assert_eq!(
                board["estop_latched"], true,
                "the latch survives kill -9: {board}"
            );
            let before = api_statuses(server.addr, &batch_id);
            std::thread::sleep(Duration::from_secs(1));
            let after = api_statuses(server.addr, &batch_id);
            let (_, board) = http_json(server.addr, "GET", "/api/board", None);
            assert_eq!(board["estop_latched"], true, "{board}");
            assert!(board["running_trial"].is_null(), "{board}");
            assert!(board["queued"].as_u64().unwrap() > 0, "{board}");
            assert_eq!(before, after, "nothing flies while the latch is set");
            assert!(
                after.values().all(|(s, _)| s != "running"),
                "nothing flies while the latch is set"
            );

            let (code, v) = http_json(server.addr, "POST", "/api/estop/release", None);
            assert_eq!(code, 200, "{v}");
            assert_eq!(v["estop_latched"], false, "{v}");
            assert_eq!(
                v["queue_paused"], true,
                "a release holds the queue until it is resumed: {v}"
            );
            let (code, v) = http_json(server.addr, "POST", "/api/queue/resume", None);
            assert_eq!(code, 200, "{v}");
            assert_eq!(v["queue_paused"], false, "{v}");
        }
    }

    // Let it finish.
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        let (code, s) = http_json(
            server.addr,
            "GET",
            &format!("/api/batches/{batch_id}"),
            None,
        );
        assert_eq!(code, 200, "{s}");
        if s["done"] == s["total"] {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the batch did not finish within 60 s of the last restart: {s}\n{}",
            server.log_tail()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    server.kill9();

    assert_eq!(
        integrity_check(&data),
        "ok",
        "PRAGMA integrity_check at the end"
    );
    let snap = Snapshot::read(&data, &batch_id);
    check_after_kill(&snap, &mut finished, &interrupted, KILLS + 1);
    let mut per_slot: BTreeMap<u32, Vec<&BatchTrial>> = BTreeMap::new();
    for t in &snap.attempts {
        per_slot.entry(t.slot).or_default().push(t);
    }
    assert_eq!(per_slot.len() as u64, total, "every slot has an attempt");
    for (slot, attempts) in &per_slot {
        let results = attempts
            .iter()
            .filter(|t| {
                matches!(
                    t.status,
                    Some(CatalogStatus::Completed | CatalogStatus::Crashed)
                )
            })
            .count();
        assert_eq!(results, 1, "slot {slot}: {attempts:?}");
        // Anything else is an aborted attempt (checked above to be an interrupted one).
        assert!(
            attempts
                .iter()
                .all(|t| t.status.is_some_and(CatalogStatus::is_final)),
            "slot {slot}: {attempts:?}"
        );
    }
    let aborted: Vec<&BatchTrial> = snap.with_status(CatalogStatus::Aborted).collect();
    assert!(
        aborted.len() <= KILLS,
        "{} aborted attempts for {KILLS} kills",
        aborted.len()
    );
    assert_eq!(status["reruns"].as_u64().unwrap(), aborted.len() as u64);
    assert_eq!(
        status["completed"].as_u64().unwrap() + status["crashed"].as_u64().unwrap(),
        total
    );

    // Every MCAP file reads back: whole for a finished trial; for an interrupted one, whatever
    // it holds up to the kill (or nothing, if the kill fell between creating the file and
    // writing its header).
    let mcap_dir = data.join("trials");
    let mut files: BTreeSet<String> = std::fs::read_dir(&mcap_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let read_start = Instant::now();
    let (mut truncated, mut whole, mut empty, mut absent, mut periods_read) = (0, 0, 0, 0, 0u64);
    for t in &snap.attempts {
        let name = format!("{}.mcap", t.trial_id);
        let path = mcap_dir.join(&name);
        let present = files.remove(&name);
        if t.status == Some(CatalogStatus::Aborted) {
            if !present {
                absent += 1;
                continue;
            }
            if std::fs::metadata(&path).unwrap().len() == 0 {
                empty += 1;
                continue;
            }
            let a = hilrig_archive::read_trial(&path)
                .unwrap_or_else(|e| panic!("interrupted trial {}: {e}", t.trial_id));
            if a.truncated {
                truncated += 1;
            } else {
                whole += 1;
            }
            continue;
        }
        assert!(present, "trial {} has no MCAP file", t.trial_id);
        let a = hilrig_archive::read_trial(&path)
            .unwrap_or_else(|e| panic!("trial {}: {e}", t.trial_id));
        let report = t.report.as_ref().unwrap();
        assert!(!a.truncated, "trial {}: the file has no footer", t.trial_id);
        assert_eq!(
            a.periods.len() as u64,
            report.periods,
            "trial {}",
            t.trial_id
        );
        assert_eq!(
            a.recorded_periods(),
            Some(report.periods),
            "trial {}",
            t.trial_id
        );
        periods_read += report.periods;
    }
    assert!(files.is_empty(), "MCAP files of no attempt: {files:?}");
    let read_s = read_start.elapsed().as_secs_f64();

    println!(
        "kill -9: seed {seed:#x}, {KILLS} kills, batch {batch_id} of {total} in-process trials \
         (lockstep, 0.5 s, 1 kHz); emergency stop in round {estop_round}"
    );
    println!(
        "{:>5} {:>8} {:>6} {:>16} {:>10} {:>9}",
        "kill", "wait ms", "estop", "results at kill", "mid-trial", "check ms"
    );
    for (i, r) in rounds.iter().enumerate() {
        println!(
            "{:>5} {:>8} {:>6} {:>16} {:>10} {:>9}",
            i + 1,
            r.wait_ms,
            if r.estop { "yes" } else { "" },
            r.results_at_kill,
            if r.running_at_kill.is_some() {
                "yes"
            } else {
                "no"
            },
            r.check_ms
        );
    }
    let mid_trial = rounds
        .iter()
        .filter(|r| r.running_at_kill.is_some())
        .count();
    let estop_aborts = aborted
        .iter()
        .filter(|t| {
            snap.rows.get(&t.trial_id).and_then(|r| r.abort_code) == Some(AbortCode::EmergencyStop)
        })
        .count();
    println!(
        "end: {} attempts for {total} slots, {} results, {} aborted ({} by a kill mid-trial, {} \
         by the emergency stop), {mid_trial} of {KILLS} kills mid-trial; integrity_check ok \
         after every kill",
        snap.attempts.len(),
        snap.results().count(),
        aborted.len(),
        aborted.len() - estop_aborts,
        estop_aborts,
    );
    println!(
        "MCAP: {} finished files read back whole ({periods_read} periods) in {read_s:.1} s; \
         {} interrupted attempts: {truncated} files truncated, {whole} whole, {empty} empty, \
         {absent} never created; total {:.1} s",
        snap.results().count(),
        aborted.len(),
        test_start.elapsed().as_secs_f64()
    );
}
