//! The e-stop against everything else the server may be doing (docs/safety.md, "The e-stop's
//! own path"; figures in docs/log/). In each scenario the real `rig-server serve`
//! flies a real-time trial on the virtual board and is pressed [`PRESSES`] times through
//! `POST /api/estop` on a fresh connection: every press is answered, and the trial acts on it
//! (its engine stamps when it saw the latch and told the board), within [`BOUND_MS`].
//!
//! - idle sockets: the server under an open-files limit of 1024 (soft and hard, as
//!   `ulimit -n 1024` sets), 1 100 TCP connections held open that send nothing;
//! - list readers: 100 clients reading `GET /api/trials?limit=1000` of a 1 000-trial catalog
//!   without pause;
//! - series and report readers: 48 clients asking for a trial's series (each at a resolution
//!   not cached) and a batch's report without pause, past what the server runs at once;
//! - a frozen database: the catalog in PostgreSQL, its processes stopped with SIGSTOP, the
//!   dashboard's polls in flight; no request may hang past the catalog's timeouts, and the
//!   server stays up.
//!
//! And the same presses with no load; concurrent batch plans never queue past the cap
//! together; beyond the connection cap requests get a 503 and the e-stop is still answered.

use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use serde_json::{Value, json};

use super::kill::{RigServer, http, http_json, http_within};

/// Presses per scenario.
const PRESSES: usize = 20;

/// One scenario at a time: their loads are each the test, not all of them together.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// When the test began, for the figures' lines.
fn since_start() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// The worst press answer, and the worst delay until the trial acted, allowed.
const BOUND_MS: f64 = 50.0;

fn unix_ms() -> f64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        * 1e3
}

/// p50 and max, ms.
fn summary(v: &[f64]) -> (f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    (s[s.len() / 2], s[s.len() - 1])
}

/// [`http_json`], asked again while the answer is a 503 (a busy server says to retry), for
/// up to 30 s, as a client that reads `Retry-After` would.
fn retried(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (code, v) = http_json(addr, method, path, body);
        if code != 503 || Instant::now() > deadline {
            return (code, v);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Hold the queue and queue `n` 20 s real-time trials on the virtual board, before any load.
fn queue_trials(addr: SocketAddr, n: usize) {
    let (code, v) = http_json(addr, "POST", "/api/queue/pause", None);
    assert_eq!(code, 200, "{v}");
    let trial = json!({"board": "virtual", "timing": "realtime", "duration_s": 20.0});
    for _ in 0..n {
        let (code, v) = retried(addr, "POST", "/api/trials", Some(&trial));
        assert_eq!(code, 201, "{v}");
    }
}

/// Let the queue go and wait until its next trial flies; its id.
fn fly_next(addr: SocketAddr) -> String {
    let (code, v) = retried(addr, "POST", "/api/queue/resume", None);
    assert_eq!(code, 200, "{v}");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, b) = http_json(addr, "GET", "/api/board", None);
        if let Some(id) = b["running_trial"].as_str()
            && b["link"] == "up"
        {
            return id.to_string();
        }
        assert!(Instant::now() < deadline, "no trial flew: {b}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Queue a trial and fly it (no load yet).
fn fly(addr: SocketAddr) -> String {
    queue_trials(addr, 1);
    fly_next(addr)
}

/// How long a press may go unanswered before it counts as never answered.
const UNANSWERED: Duration = Duration::from_secs(10);

/// Press once; the answer's time (`None`: no answer within [`UNANSWERED`]), and with `trial`,
/// how late it acted on the latch (ms; `None`: never within 30 s). A server that does not say
/// when its trial saw the latch (a build before `estop_seen_unix_ms`, measured through
/// `HILRIG_SERVER_BIN`) is timed by when the board panel shows the trial ended.
fn press(addr: SocketAddr, trial: Option<&str>) -> (Option<f64>, Option<f64>) {
    let at = unix_ms();
    let t0 = Instant::now();
    let answered = match http_within(addr, "POST", "/api/estop", None, UNANSWERED) {
        Ok((code, bytes)) => {
            let v: Value = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
            assert_eq!(code, 200, "{v}");
            assert_eq!(v["estop_latched"], true, "{v}");
            if let Some(id) = trial {
                assert_eq!(v["stopped_trial"], id, "{v}");
            }
            Some(t0.elapsed().as_secs_f64() * 1e3)
        }
        Err(_) => None,
    };
    let Some(id) = trial else {
        return (answered, None);
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        if let Ok((_, bytes)) = http_within(addr, "GET", "/api/board", None, UNANSWERED) {
            let b: Value = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
            if b.is_object() && b["running_trial"] != id {
                let ended = b["estop_seen_unix_ms"].as_f64().unwrap_or_else(unix_ms);
                return (answered, Some(ended - at));
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (answered, None)
}

/// Release the latch once the stopped trial has wound down.
fn release(addr: SocketAddr) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (code, v) = http_json(addr, "POST", "/api/estop/release", None);
        if code == 200 {
            return;
        }
        assert!(matches!(code, 409 | 503), "{code} {v}");
        assert!(Instant::now() < deadline, "release refused: {v}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The load's switches: `stop` ends it (also when the test panics: the guard's drop), `hush`
/// holds it while the next trial takes off.
#[derive(Default)]
struct Load {
    stop: Arc<AtomicBool>,
    hush: Arc<AtomicBool>,
}

impl Load {
    /// Whether a load thread should go on, waiting while hushed.
    fn go_on(stop: &AtomicBool, hush: &AtomicBool) -> bool {
        while hush.load(Ordering::Relaxed) && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        !stop.load(Ordering::Relaxed)
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// [`PRESSES`] presses, each stopping one of the trials [`queue_trials`] queued. `first`: a
/// trial already flying when the load began. With `load`, the load is held while each next
/// trial takes off (starting trials under it is not what is measured) and back for 300 ms
/// before the press.
fn presses_with_trials(
    addr: SocketAddr,
    scenario: &str,
    first: Option<String>,
    load: Option<&Load>,
) {
    let mut answered = Vec::new();
    let mut acted = Vec::new();
    let mut flying = first;
    for i in 0..PRESSES {
        let id = flying.take().unwrap_or_else(|| {
            if let Some(l) = load {
                l.hush.store(true, Ordering::Relaxed);
            }
            let id = fly_next(addr);
            if let Some(l) = load {
                l.hush.store(false, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(300));
            }
            id
        });
        let (a, seen) = press(addr, Some(&id));
        // Each press as it comes: a build that stops answering still leaves its figures.
        eprintln!(
            "estop_load {scenario}: press {}: answer {a:?} ms, acted {seen:?} ms",
            i + 1
        );
        answered.push(a);
        acted.push(seen);
        release(addr);
    }
    report(scenario, &answered, &acted);
}

/// `p50 X ms max Y ms`, or how many never came.
fn figure(v: &[Option<f64>]) -> String {
    let got: Vec<f64> = v.iter().flatten().copied().collect();
    let missing = v.len() - got.len();
    if got.is_empty() {
        return format!("none of {} within the timeout", v.len());
    }
    let (p50, max) = summary(&got);
    let never = if missing > 0 {
        format!(" ({missing} of {} never)", v.len())
    } else {
        String::new()
    };
    format!("p50 {p50:.1} ms max {max:.1} ms{never}")
}

/// Print the scenario's figures (docs/log/ quotes them), then hold them to
/// [`BOUND_MS`]: every press answered, every trial acting on it, in time.
fn report(scenario: &str, answered: &[Option<f64>], acted: &[Option<f64>]) {
    let mut line = format!(
        "estop_load {scenario} (at {:.0} s): answer {}",
        since_start(),
        figure(answered)
    );
    if !acted.is_empty() {
        line.push_str(&format!("; trial acted {}", figure(acted)));
    }
    eprintln!("{line}");
    for (what, v) in [("an answer", answered), ("the trial's acting", acted)] {
        for x in v {
            assert!(
                x.is_some_and(|ms| ms <= BOUND_MS),
                "{line}: {what} over {BOUND_MS} ms"
            );
        }
    }
}

fn log_path(dir: &Path) -> std::path::PathBuf {
    dir.join("server.log")
}

/// This process may hold more sockets than the server it floods.
fn raise_own_nofile() {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and setrlimit read and write one rlimit we own.
    unsafe {
        libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim);
        lim.rlim_cur = lim.rlim_max;
        libc::setrlimit(libc::RLIMIT_NOFILE, &lim);
    }
    assert!(
        lim.rlim_cur >= 4096,
        "the test needs an open-files limit of 4096 (hard limit {})",
        lim.rlim_max
    );
}

#[test]
fn the_estop_without_load_is_as_fast_as_before() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let server = RigServer::start(dir.path(), &[], &log_path(dir.path()));
    queue_trials(server.addr, PRESSES + 2);
    presses_with_trials(server.addr, "no load", None, None);
}

/// The server under an open-files limit of 1024, soft and hard (`ulimit -n 1024`), and this
/// process with room for more.
fn under_ulimit_1024() -> (tempfile::TempDir, RigServer) {
    raise_own_nofile();
    let dir = tempfile::tempdir().unwrap();
    let log = log_path(dir.path());
    let server = RigServer::start_wrapped(
        &["prlimit", "--nofile=1024:1024", "--"],
        dir.path(),
        &[],
        &log,
    );
    (dir, server)
}

#[test]
fn the_estop_is_answered_and_acted_on_while_idle_sockets_exhaust_the_server() {
    let _one = one_at_a_time();
    let (_dir, server) = under_ulimit_1024();
    let addr = server.addr;
    queue_trials(addr, PRESSES + 2);
    // The first trial takes off before the flood, as in the field: a trial flying when the
    // sockets come.
    let first = fly_next(addr);
    let idle: Vec<TcpStream> = (0..1100)
        .filter_map(|_| TcpStream::connect_timeout(&addr, Duration::from_secs(2)).ok())
        .collect();
    assert!(idle.len() > 1024, "only {} idle sockets opened", idle.len());
    // Keep the flood going: sockets the door closed are opened again while the presses run.
    let load = Load::default();
    let flood = {
        let stop = Arc::clone(&load.stop);
        std::thread::spawn(move || {
            let mut held = idle;
            while !stop.load(Ordering::Relaxed) {
                held.retain(|s| {
                    let mut b = [0u8; 1];
                    s.set_nonblocking(true).is_ok()
                        && matches!(s.peek(&mut b), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock)
                });
                while held.len() < 1100 {
                    match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
                        Ok(s) => held.push(s),
                        Err(_) => break,
                    }
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            held.len()
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    presses_with_trials(addr, "1100 idle sockets, ulimit -n 1024", Some(first), None);
    load.stop.store(true, Ordering::Relaxed);
    assert!(flood.join().unwrap() > 0);
    assert!(
        !server.log_tail().contains("Too many open files"),
        "{}",
        server.log_tail()
    );
}

/// `n` finished trials in the catalog of `data_dir`, written before the server starts.
fn fill_catalog(data_dir: &Path, n: usize) {
    let catalog = rig_catalog::catalog::Catalog::open(data_dir).unwrap();
    let config: rig_core::config::TrialConfig =
        serde_json::from_value(json!({"board": "virtual", "duration_s": 3.5})).unwrap();
    let spec = config.check().unwrap();
    for i in 0..n {
        let id = format!("filler-{i:04}");
        catalog
            .enqueue(&rig_catalog::catalog::NewTrial {
                id: &id,
                config: &config,
                spec: &spec,
                batch_id: None,
            })
            .unwrap();
        catalog
            .abort(
                &id,
                &rig_core::abort::Abort::new(
                    rig_core::abort::AbortCode::OperatorStop,
                    "a filler trial of the e-stop campaign",
                ),
            )
            .unwrap();
    }
}

#[test]
fn the_estop_is_answered_and_acted_on_while_100_clients_read_long_lists() {
    let _one = one_at_a_time();
    raise_own_nofile();
    let dir = tempfile::tempdir().unwrap();
    fill_catalog(dir.path(), 1000);
    let log = log_path(dir.path());
    let server = RigServer::start(dir.path(), &[], &log);
    let addr = server.addr;
    queue_trials(addr, PRESSES + 2);
    let load = Load::default();
    let served = Arc::new(AtomicU64::new(0));
    let readers: Vec<_> = (0..100)
        .map(|_| {
            let stop = Arc::clone(&load.stop);
            let hush = Arc::clone(&load.hush);
            let served = Arc::clone(&served);
            std::thread::spawn(move || {
                while Load::go_on(&stop, &hush) {
                    if let Ok((200, _)) = http(addr, "GET", "/api/trials?limit=1000", None) {
                        served.fetch_add(1, Ordering::Relaxed);
                    }
                }
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    presses_with_trials(
        addr,
        "100 clients reading 1000-trial lists",
        None,
        Some(&load),
    );
    load.stop.store(true, Ordering::Relaxed);
    for r in readers {
        r.join().unwrap();
    }
    assert!(
        served.load(Ordering::Relaxed) > 100,
        "the list readers were not served: the load was not there"
    );
}

#[test]
fn the_estop_is_answered_and_acted_on_while_series_and_report_readers_are_saturated() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let log = log_path(dir.path());
    let server = RigServer::start(dir.path(), &["--resume-queue"], &log);
    let addr = server.addr;
    // A finished trial with an archive, and a finished batch, to read back.
    let plan = json!({
        "name": "readers",
        "board": "virtual",
        "seeds": 2,
        "base": {"duration_s": 1.0},
        "controllers": [{"controller": "clf"}, {"controller": "pid"}],
        "scenarios": [{"scenario": "paper-exp1"}],
    });
    let (code, v) = http_json(addr, "POST", "/api/batches", Some(&plan));
    assert_eq!(code, 201, "{v}");
    let batch = v["batch_id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, b) = http_json(addr, "GET", &format!("/api/batches/{batch}"), None);
        if b["done"] == b["total"] {
            break;
        }
        assert!(Instant::now() < deadline, "batch {batch} stuck: {b}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let (_, list) = http_json(addr, "GET", "/api/trials?status=completed&limit=1", None);
    let archived = list["trials"][0]["id"].as_str().unwrap().to_string();
    queue_trials(addr, PRESSES + 2);
    let load = Load::default();
    let counts = Arc::new(std::sync::Mutex::new(std::collections::BTreeMap::new()));
    // 24 of each: more than the server runs and queues at once (2 + 16 series, 16 reports).
    let readers: Vec<_> = (0..48)
        .map(|i| {
            let stop = Arc::clone(&load.stop);
            let hush = Arc::clone(&load.hush);
            let counts = Arc::clone(&counts);
            let path = if i % 2 == 0 {
                format!("/api/batches/{batch}/report")
            } else {
                // A different resolution each time: the series cache does not answer it.
                format!("/api/trials/{archived}/series?max_points=")
            };
            std::thread::spawn(move || {
                let mut n = 10 + i;
                while Load::go_on(&stop, &hush) {
                    n = 10 + (n * 7 + 13) % 4000;
                    let uri = if path.ends_with('=') {
                        format!("{path}{n}")
                    } else {
                        path.clone()
                    };
                    if let Ok((code, _)) = http(addr, "GET", &uri, None) {
                        let kind = if path.ends_with('=') {
                            "series"
                        } else {
                            "report"
                        };
                        *counts.lock().unwrap().entry((kind, code)).or_insert(0u64) += 1;
                    }
                }
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(500));
    presses_with_trials(addr, "48 series and report readers", None, Some(&load));
    load.stop.store(true, Ordering::Relaxed);
    for r in readers {
        r.join().unwrap();
    }
    let counts = counts.lock().unwrap().clone();
    eprintln!("estop_load readers: answers by (route, status): {counts:?}");
    for kind in ["series", "report"] {
        assert!(
            counts.get(&(kind, 200)).is_some_and(|n| *n > 0),
            "no {kind} was served: the load was not there ({counts:?})"
        );
    }
    assert!(
        counts.keys().any(|(_, code)| *code == 503),
        "the readers never saturated the server ({counts:?})"
    );
}

#[test]
fn the_estop_is_answered_and_acted_on_with_the_database_frozen() {
    let _one = one_at_a_time();
    let Ok(pg) = rig_fleet::cluster::Cluster::start() else {
        panic!("this test needs PostgreSQL's server programs (cargo xtask test installs them)");
    };
    let dir = tempfile::tempdir().unwrap();
    let log = log_path(dir.path());
    let url = pg.url();
    let server = RigServer::start(dir.path(), &["--catalog", &url], &log);
    let addr = server.addr;
    let id = fly(addr);
    pg.freeze().unwrap();
    // The dashboard's polls, in flight against the frozen catalog: each must be answered
    // (503 with a reason, or the board panel without its queue count), none may hang.
    let load = Load::default();
    let worst_ms = Arc::new(AtomicU64::new(0));
    let pollers: Vec<_> = ["/api/trials?limit=50", "/api/board", "/api/batches"]
        .into_iter()
        .map(|path| {
            let stop = Arc::clone(&load.stop);
            let worst = Arc::clone(&worst_ms);
            std::thread::spawn(move || {
                let mut codes = Vec::new();
                while !stop.load(Ordering::Relaxed) {
                    let t0 = Instant::now();
                    let (code, _) = http(addr, "GET", path, None)
                        .unwrap_or_else(|e| panic!("GET {path} with the catalog frozen: {e}"));
                    worst.fetch_max(t0.elapsed().as_millis() as u64, Ordering::Relaxed);
                    codes.push(code);
                    std::thread::sleep(Duration::from_millis(100));
                }
                codes
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut answered = Vec::new();
    let (a, seen) = press(addr, Some(&id));
    answered.push(a);
    let acted = vec![seen];
    for _ in 1..PRESSES {
        let (a, _) = press(addr, None);
        answered.push(a);
        std::thread::sleep(Duration::from_millis(50));
    }
    report("PostgreSQL frozen (SIGSTOP)", &answered, &acted);
    // The command line's press goes to the server over the data directory's socket, not
    // through the frozen catalog. (A build measured through HILRIG_SERVER_BIN may have no
    // such socket; this command is this build's.)
    if std::env::var_os("HILRIG_SERVER_BIN").is_some() {
        eprintln!("estop_load frozen database: the local press skipped for HILRIG_SERVER_BIN");
        return;
    }
    let t0 = Instant::now();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args(["estop", "press", "--data-dir"])
        .arg(dir.path())
        .env_remove("HILRIG_DATA_DIR")
        .output()
        .unwrap();
    let took = t0.elapsed();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(said.contains("LATCHED by the running server"), "{said}");
    assert!(
        took < Duration::from_secs(2),
        "the local press took {took:?}: {said}"
    );
    eprintln!("estop_load frozen database: `rig-server estop press` answered in {took:?}");
    // Long enough for every catalog timeout to have run out at least once.
    std::thread::sleep(Duration::from_secs(9));
    load.stop.store(true, Ordering::Relaxed);
    let codes: Vec<u16> = pollers
        .into_iter()
        .flat_map(|p| p.join().unwrap())
        .collect();
    let worst = worst_ms.load(Ordering::Relaxed);
    eprintln!(
        "estop_load frozen database: {} dashboard polls, the slowest {worst} ms, statuses {:?}",
        codes.len(),
        codes.iter().collect::<std::collections::BTreeSet<_>>()
    );
    assert!(
        worst <= 10_000,
        "a poll waited {worst} ms on the frozen catalog (timeouts: 5 s for a statement, 8 s for a \
         handler)"
    );
    assert!(
        codes.contains(&503),
        "no poll was told the catalog is not answering: {codes:?}"
    );
    let (code, b) = http_json(addr, "GET", "/api/board", None);
    assert_eq!(code, 200, "{b}");
    assert_eq!(b["estop_latched"], true, "{b}");
    pg.thaw().unwrap();
    // Once the database answers again, the latch reaches it and a release works.
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (code, v) = http_json(addr, "POST", "/api/estop/release", None);
        if code == 200 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no release after the thaw: {code} {v}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    drop(server);
}

#[test]
fn concurrent_batch_plans_never_queue_past_the_cap() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let log = log_path(dir.path());
    let server = RigServer::start(dir.path(), &["--max-queued", "100"], &log);
    let addr = server.addr;
    // Nothing flies: what is queued stays queued.
    let (code, v) = http_json(addr, "POST", "/api/queue/pause", None);
    assert_eq!(code, 200, "{v}");
    // 60 trials each: two together would be over the cap of 100.
    let plan = json!({
        "name": "cap-race",
        "board": "virtual",
        "seeds": 30,
        "base": {"duration_s": 0.3},
        "controllers": [{"controller": "clf"}, {"controller": "pid"}],
        "scenarios": [{"scenario": "paper-exp1"}],
    });
    for round in 0..3 {
        let go = Arc::new(std::sync::Barrier::new(4));
        let posts: Vec<_> = (0..4)
            .map(|_| {
                let go = Arc::clone(&go);
                let plan = plan.clone();
                std::thread::spawn(move || {
                    go.wait();
                    http_json(addr, "POST", "/api/batches", Some(&plan))
                })
            })
            .collect();
        let results: Vec<(u16, Value)> = posts.into_iter().map(|p| p.join().unwrap()).collect();
        let created = results.iter().filter(|(c, _)| *c == 201).count();
        let (_, b) = http_json(addr, "GET", "/api/board", None);
        let queued = b["queued"].as_u64().unwrap();
        assert!(
            queued <= 100,
            "round {round}: {queued} queued against a cap of 100: {results:?}"
        );
        for (code, v) in &results {
            assert!(matches!(code, 201 | 429), "round {round}: {code} {v}");
        }
        assert_eq!(
            created, 1,
            "round {round}: {created} plans of 60 passed a cap of 100 on an empty queue"
        );
        assert_eq!(queued, 60, "round {round}: {results:?}");
        // Empty the queue for the next round: cancel what was queued.
        let (_, list) = http_json(addr, "GET", "/api/trials?status=queued&limit=1000", None);
        for t in list["trials"].as_array().unwrap() {
            let id = t["id"].as_str().unwrap();
            let (code, v) = http_json(addr, "POST", &format!("/api/trials/{id}/stop"), None);
            assert!(matches!(code, 200 | 202), "{code} {v}");
        }
    }
}

/// An upgrade to the live feed, held open: one router slot for as long as it lives.
fn hold_live(addr: SocketAddr) -> Option<TcpStream> {
    use std::io::{Read, Write};
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(10))).ok()?;
    let req = format!(
        "GET /api/live HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n"
    );
    s.write_all(req.as_bytes()).ok()?;
    let mut head = [0u8; 12];
    s.read_exact(&mut head).ok()?;
    head.starts_with(b"HTTP/1.1 101").then_some(s)
}

#[test]
fn beyond_the_connection_cap_requests_get_503_and_the_estop_is_still_answered() {
    let _one = one_at_a_time();
    // An open-files limit of 1024 gives a router cap of 480 connections.
    let (_dir, server) = under_ulimit_1024();
    let addr = server.addr;
    let held: Vec<TcpStream> = (0..480).filter_map(|_| hold_live(addr)).collect();
    assert_eq!(held.len(), 480, "{}", server.log_tail());
    let (code, bytes) = http_within(addr, "GET", "/api/board", None, UNANSWERED).unwrap();
    assert_eq!(code, 503, "{}", String::from_utf8_lossy(&bytes));
    assert!(String::from_utf8_lossy(&bytes).contains("emergency stop is always answered"));
    let (code, v) = http_json(addr, "POST", "/api/estop", None);
    assert_eq!(
        (code, &v["estop_latched"]),
        (200, &Value::Bool(true)),
        "{v}"
    );
    // A head over 16 KiB is refused for its size.
    let long = format!("/api/board?{}", "x".repeat(17 << 10));
    let (code, _) = http_within(addr, "GET", &long, None, UNANSWERED).unwrap();
    assert_eq!(code, 431);
    // The slots come back as the connections close.
    drop(held);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (code, _) = http_within(addr, "GET", "/api/board", None, UNANSWERED).unwrap();
        if code == 200 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the router's slots never came back: {code}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
