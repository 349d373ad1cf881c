//! Stopping on a signal: the motors come first. A SIGTERM stops and disarms the running trial
//! at its next period even while an HTTP client holds a request open, the server is gone within
//! its drain time, and a second signal exits at once.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rig_catalog::catalog::{Catalog, CatalogStatus};
use rig_core::abort::AbortCode;

/// The server's drain time after a stop signal, plus room for a loaded 2-core machine.
const EXIT_WITHIN: Duration = Duration::from_secs(6);

/// A running `rig-server serve` on a data directory of its own.
pub struct Server {
    pub child: Child,
    pub addr: SocketAddr,
}

impl Server {
    pub fn start(data: &std::path::Path) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_rig-server"))
            .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
            .arg(data)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .trim()
            .strip_prefix("LISTENING http://")
            .unwrap_or_else(|| panic!("no LISTENING line: {line:?}"))
            .parse()
            .unwrap();
        Self { child, addr }
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on the pid of a child we spawned; no memory is touched.
        let rc = unsafe { libc::kill(self.child.id() as i32, sig) };
        assert_eq!(rc, 0, "kill({sig})");
    }

    /// Wait for the process to end, at most `within`; its exit code and how long it took.
    fn wait_exit(&mut self, within: Duration) -> (Option<i32>, Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return (status.code(), t0.elapsed());
            }
            if t0.elapsed() > within {
                let _ = self.child.kill();
                panic!("rig-server still running {within:?} after the stop signal");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One HTTP/1.1 request; the status and the body as JSON.
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> (u16, serde_json::Value) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let body = body.unwrap_or("");
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let status = raw
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let json = raw
        .split_once("\r\n\r\n")
        .and_then(|(_, b)| serde_json::from_str(b).ok())
        .unwrap_or(serde_json::Value::Null);
    (status, json)
}

/// Queue a long real-time trial on the virtual board and wait until it is armed.
fn fly_long_trial(server: &Server) -> String {
    let (s, v) = http(
        server.addr,
        "POST",
        "/api/trials",
        Some(r#"{"board": "virtual", "timing": "realtime", "duration_s": 30}"#),
    );
    assert_eq!(s, 201, "{v}");
    let id = v["id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let (_, b) = http(server.addr, "GET", "/api/board", None);
        if b["armed"] == true && b["running_trial"] == id.as_str() {
            return id;
        }
        assert!(Instant::now() < deadline, "the trial never armed: {b}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A client that sent the headers of a big request and then nothing: a server that waits for
/// every client before stopping the motors waits for this one forever.
fn slow_client(addr: SocketAddr) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "POST /api/trials HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: 100000\r\n\r\n{{\"board\":"
    )
    .unwrap();
    s
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64
}

/// The archive was closed, and its last abort was followed by the board's disarm.
fn closed_after_a_disarm(archive: &hilrig_archive::TrialArchive) {
    assert!(!archive.truncated, "the archive was closed");
    let kinds: Vec<&str> = archive.events.iter().map(|e| e.kind.as_str()).collect();
    let abort = kinds.iter().rposition(|k| *k == "abort").unwrap();
    let disarmed = kinds.iter().rposition(|k| *k == "disarmed").unwrap();
    assert!(abort < disarmed, "the board was told to disarm: {kinds:?}");
}

#[test]
fn sigterm_disarms_the_trial_first_even_with_a_client_holding_a_request() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path());
    let id = fly_long_trial(&server);
    let _held = slow_client(server.addr);
    std::thread::sleep(Duration::from_millis(300));
    let signalled_ms = now_ms();
    server.signal(libc::SIGTERM);
    let (code, took) = server.wait_exit(EXIT_WITHIN);
    assert_eq!(code, Some(0), "a first signal is a clean stop");
    eprintln!("SIGTERM with a client holding a request: exited after {took:?}");

    let row = Catalog::open(dir.path())
        .unwrap()
        .get(&id)
        .unwrap()
        .unwrap();
    assert_eq!(row.status, CatalogStatus::Aborted, "{row:?}");
    assert_eq!(row.abort_code, Some(AbortCode::Shutdown), "{row:?}");
    let report = row.report.unwrap();
    // The trial ended at the signal, not at the drain deadline or the end of its 30 s: its wall
    // clock started after it was taken, so started + wall is an upper bound on its end.
    let ended_by_ms = row.started_ms.unwrap() + (report.wall_s * 1000.0) as i64;
    assert!(
        ended_by_ms <= signalled_ms + 150,
        "the trial flew {} ms past the signal",
        ended_by_ms - signalled_ms
    );
    let archive =
        hilrig_archive::read_trial(dir.path().join("trials").join(format!("{id}.mcap"))).unwrap();
    closed_after_a_disarm(&archive);
}

#[test]
fn a_second_signal_exits_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let mut server = Server::start(dir.path());
    fly_long_trial(&server);
    // The held request keeps the first signal's drain going (3 s), so the second comes while
    // the server would still be waiting; give the server time to take the request first.
    let _held = slow_client(server.addr);
    std::thread::sleep(Duration::from_millis(500));
    server.signal(libc::SIGTERM);
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        server.child.try_wait().unwrap().is_none(),
        "the server ended before the second signal: the held request did not hold the drain"
    );
    let t0 = Instant::now();
    server.signal(libc::SIGINT);
    let (code, _) = server.wait_exit(EXIT_WITHIN);
    let took = t0.elapsed();
    assert_eq!(code, Some(130), "the second signal's exit");
    assert!(took < Duration::from_secs(1), "took {took:?}");
}

/// `rig-server trial` (no server) on SIGTERM, as systemd, `podman stop` or a supervisor sends
/// it: the trial ends aborted at the signal with the board told to disarm, the archive is
/// closed, the report is printed, and the command exits 3 (an aborted trial) rather than being
/// killed by the signal.
#[test]
fn sigterm_stops_a_command_line_trial_with_the_board_disarmed() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args(["trial", "--board", "virtual", "--timing", "realtime"])
        .args(["--duration-s", "30", "--json", "--out"])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A line on stderr names the trial as it starts; give it a second to arm and fly.
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    while !seen.lines().any(|l| l.starts_with("trial ")) {
        assert!(
            stderr.read_line(&mut seen).unwrap() > 0,
            "no trial line: {seen}"
        );
    }
    std::thread::sleep(Duration::from_secs(1));
    let signalled = Instant::now();
    // SAFETY: kill(2) on the pid of a child we spawned; no memory is touched.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let drain = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = stderr.read_to_string(&mut rest);
        rest
    });
    let out = loop {
        if child.try_wait().unwrap().is_some() {
            break child.wait_with_output().unwrap();
        }
        if signalled.elapsed() > EXIT_WITHIN {
            let _ = child.kill();
            panic!("`rig-server trial` still running {EXIT_WITHIN:?} after SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let took = signalled.elapsed();
    let log = drain.join().unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{:?}; stderr:\n{log}",
        out.status
    );
    eprintln!("SIGTERM to `rig-server trial`: exited after {took:?}");
    // The report is flattened into the outcome's JSON line.
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["status"], "aborted", "{report}");
    // A person's Ctrl-C and a supervisor's SIGTERM look alike to the command: the operator's stop.
    assert_eq!(report["abort_code"], "operator_stop", "{report}");
    let flown = report["wall_s"].as_f64().unwrap();
    assert!(flown < 5.0, "the trial flew {flown} s of its 30");
    let archive = hilrig_archive::read_trial(report["mcap"].as_str().unwrap()).unwrap();
    closed_after_a_disarm(&archive);
}
