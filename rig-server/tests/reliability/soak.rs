//! Soak (docs/reliability.md, "Soak"): a real-time trial on the virtual board under 50 live
//! viewers and an API client that never lets up, against the real `rig-server serve`.
//!
//! One server flies the same trial three times: with nobody watching (the baseline), then with
//! 50 WebSocket viewers on `/api/live` (10 of them connect and never read) and a client sending
//! `GET /api/board`, `/api/trials`, `/api/presets` and `/api/trials/{baseline}/series` one after
//! another on fresh connections, 50 a second, then with nobody again (a second baseline, so that a change in
//! the machine's other load over the run counts against the reference, not against the server).
//! Should the loaded trial end early, more trials keep the load on for its planned length. The
//! server's resident memory (`VmRSS`) and open file descriptors are sampled from `/proc` at
//! start, every 2 s and at the end. The test checks:
//!
//! - the fds return to within [`FD_SLACK`] of the idle start once the viewers have gone, and
//!   stay under one per viewer plus [`FD_SLACK_LOADED`] while they are there;
//! - the end RSS is at most [`RSS_GROWTH_MIB`] above the start;
//! - every trial completes, and the loaded one misses at most [`miss_allowance`] more deadlines
//!   than the worse baseline;
//! - every reading viewer saw the loaded trial end, and each got its samples or was told it
//!   skipped some; every API request was answered 200.
//!
//! The viewers and the API client run at nice 19: in service they are browsers on other
//! machines, and here their own CPU on the rig's two cores is not the server's doing.
//!
//! `HILRIG_SOAK_S` sets each trial's length (default 15; the long form is 600). It judges
//! deadlines, so it must have the machine to itself: it is `#[ignore]`d in the parallel test
//! run and `cargo xtask test` runs it alone afterwards.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::kill::{RigServer, http, http_json};

/// Live viewers during the loaded trial.
const VIEWERS: usize = 50;
/// Of which this many connect and never read a frame.
const SILENT: usize = 10;
/// Open fds the idle server may have gained by the end: the catalog's WAL and shared-memory
/// files, a socket still closing. A leak of one per viewer or per request is far more (50, or
/// thousands).
const FD_SLACK: u64 = 5;
/// Beyond one socket per viewer while the load runs: the board's pty and pipes, the trial's
/// MCAP file, the API client's connection, SQLite's files.
const FD_SLACK_LOADED: u64 = 24;
/// End RSS over start. The first trials bring the allocator, SQLite's page cache and the
/// engine's buffers to their working size: 26–39 MiB in the runs measured, most of it gained
/// while the series requests ran and not given back. A per-message leak of the loaded
/// trial's traffic (40 readers × 50 Hz × ~0.5 KiB, ≥ 1 MiB/s) outgrows the rest within a
/// minute.
const RSS_GROWTH_MIB: u64 = 64;
/// The API client starts a request this often at most (50 a second: 25 times what the
/// dashboard asks while a trial flies, and a series among every four). Unpaced, a client on the
/// rig's own two cores goes as fast as the server answers — ~600 requests a second once
/// finished trials' series are kept — and the load it puts on the machine is then its own
/// speed, not the server's behaviour (docs/log/2026-12-15-series-in-a-child-process.md).
const HAMMER_EVERY: Duration = Duration::from_millis(20);
/// Most requests the API client sends.
const MAX_REQUESTS: u64 = 1_000_000;
/// Between the sampler's readings.
const SAMPLE_EVERY: Duration = Duration::from_secs(2);
/// The most CPU the VM's other tenants may use during the loaded trial for its deadline misses
/// to be judged (two CI runs here failed the bound with them at 17 % and 34 %).
const OTHERS_MAX_PCT: f64 = 15.0;

/// Extra deadline misses the loaded trial may have over the worse baseline: 10, plus one per
/// period the hypervisor took from the VM while it flew (`steal_ms`, both cores summed, so as
/// if all of it was the trial's core). A miss is a reply later than 0.9 of a period (0.9 ms at
/// 1 kHz). On pipes the loaded trial missed 0–3 in nine runs here, its baselines 0–1; a single
/// stall of the VM (25 ms with 60 ms stolen) made 33. Over a pty the same server missed 52–93
/// more than its baselines (the tty layer's kernel worker, docs/log/2026-12-23-tty-path.md),
/// and a server whose viewers or requests hold up the control loop misses 5–46 % and crashes.
fn miss_allowance(steal_ms: u64, period_ms: f64) -> u64 {
    10 + (steal_ms as f64 / period_ms).ceil() as u64
}

fn soak_s() -> f64 {
    std::env::var("HILRIG_SOAK_S")
        .ok()
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .unwrap_or_else(|_| panic!("HILRIG_SOAK_S={v:?} is not a number"))
        })
        .unwrap_or(15.0)
}

/// Lower the calling thread to nice 19 (Linux keeps a nice value per thread).
fn nice_this_thread() {
    // SAFETY: plain integer arguments; `who = 0` is the calling thread.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 19);
    }
}

#[derive(Debug, Clone)]
struct Sample {
    t_s: f64,
    phase: &'static str,
    rss_kib: u64,
    fds: u64,
}

/// `VmRSS` of `pid`, KiB.
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or_else(|| panic!("no VmRSS in /proc/{pid}/status"))
}

/// Open file descriptors of `pid`.
fn fds(pid: u32) -> u64 {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .count() as u64
}

/// CPU time, clock ticks: the whole machine (every tenant of the VM) from `/proc/stat`, and
/// this test's share (the server with its reaped boards, and this process).
#[derive(Debug, Clone, Copy)]
struct Cpu {
    total: u64,
    busy: u64,
    steal: u64,
    ours: u64,
}

/// The sum of `n` numeric fields of a `/proc/…/stat` line from field `first` (1-based: utime is
/// 14, minflt 10).
pub fn proc_ticks(stat: &str, first: usize, n: usize) -> u64 {
    // Fields after the parenthesised command name, which may hold spaces, start at 3.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    rest.split_whitespace()
        .skip(first - 3)
        .take(n)
        .filter_map(|v| v.parse::<u64>().ok())
        .sum()
}

impl Cpu {
    fn now(server: u32) -> Self {
        let stat = std::fs::read_to_string("/proc/stat").unwrap();
        let v: Vec<u64> = stat
            .lines()
            .next()
            .unwrap_or("")
            .split_whitespace()
            .skip(1)
            .filter_map(|x| x.parse().ok())
            .collect();
        let f = |i: usize| v.get(i).copied().unwrap_or(0);
        // user nice system idle iowait irq softirq steal
        let server = std::fs::read_to_string(format!("/proc/{server}/stat")).unwrap_or_default();
        let me = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
        Self {
            total: (0..8).map(f).sum(),
            busy: f(0) + f(1) + f(2) + f(5) + f(6),
            steal: f(7),
            ours: proc_ticks(&server, 14, 4) + proc_ticks(&me, 14, 4),
        }
    }

    /// What the machine's CPU time since `before` went to, besides us.
    fn since(self, before: Self) -> Share {
        let total = self.total.saturating_sub(before.total).max(1) as f64;
        let busy = self.busy.saturating_sub(before.busy);
        let ours = self.ours.saturating_sub(before.ours);
        let steal = self.steal.saturating_sub(before.steal);
        Share {
            others_pct: 100.0 * busy.saturating_sub(ours) as f64 / total,
            steal_pct: 100.0 * steal as f64 / total,
            // /proc/stat counts in USER_HZ, 100 a second on Linux.
            steal_ms: steal * 10,
        }
    }
}

/// A phase's CPU besides the server's and the test's own.
#[derive(Clone, Copy)]
struct Share {
    /// The VM's other tenants, % of both cores.
    others_pct: f64,
    /// Taken by the hypervisor, % of both cores.
    steal_pct: f64,
    /// Taken by the hypervisor, summed over both cores.
    steal_ms: u64,
}

struct Sampler {
    pid: u32,
    t0: Instant,
    phase: Mutex<&'static str>,
    samples: Mutex<Vec<Sample>>,
}

impl Sampler {
    fn take(&self) -> Sample {
        let s = Sample {
            t_s: self.t0.elapsed().as_secs_f64(),
            phase: *self.phase.lock().unwrap(),
            rss_kib: rss_kib(self.pid),
            fds: fds(self.pid),
        };
        self.samples.lock().unwrap().push(s.clone());
        s
    }

    fn enter(&self, phase: &'static str) -> Sample {
        *self.phase.lock().unwrap() = phase;
        self.take()
    }

    fn max_in(&self, phase: &str) -> (u64, u64) {
        let samples = self.samples.lock().unwrap();
        let of = samples.iter().filter(|s| s.phase == phase);
        (
            of.clone().map(|s| s.rss_kib).max().unwrap_or(0),
            of.map(|s| s.fds).max().unwrap_or(0),
        )
    }
}

/// Queue a real-time trial on the virtual board and wait for it to end; its row.
fn fly(addr: SocketAddr, secs: f64) -> Value {
    // clf-no-attenuation: a wide stability margin, so a stall the machine causes shows as
    // misses rather than tipping a marginal controller (the printed clf sits in a saturated
    // limit cycle at 1 kHz) into a crash.
    let config = json!({"board": "virtual", "controller": "clf-no-attenuation",
        "timing": "realtime", "duration_s": secs});
    let (code, row) = http_json(addr, "POST", "/api/trials", Some(&config));
    assert_eq!(code, 201, "{row}");
    let id = row["id"].as_str().unwrap().to_string();
    let deadline = Instant::now() + Duration::from_secs_f64(secs + 60.0);
    loop {
        std::thread::sleep(Duration::from_millis(250));
        let (code, row) = http_json(addr, "GET", &format!("/api/trials/{id}"), None);
        assert_eq!(code, 200, "{row}");
        if matches!(
            row["status"].as_str(),
            Some("completed" | "crashed" | "aborted")
        ) {
            return row;
        }
        assert!(
            Instant::now() < deadline,
            "trial {id} still {} {secs} + 60 s after it was queued",
            row["status"]
        );
    }
}

#[derive(Default)]
struct Viewer {
    messages: AtomicU64,
    samples: AtomicU64,
    lagged_notices: AtomicU64,
    skipped: AtomicU64,
    saw_finished: AtomicBool,
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A viewer that reads every frame until `stop`.
async fn read_live(mut ws: Socket, v: Arc<Viewer>, mut stop: tokio::sync::watch::Receiver<bool>) {
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            msg = ws.next() => {
                let text = match msg {
                    None | Some(Err(_)) => return,
                    Some(Ok(Message::Text(text))) => text,
                    Some(Ok(_)) => continue,
                };
                v.messages.fetch_add(1, Ordering::Relaxed);
                // The tag comes first in every live message.
                if text.starts_with(r#"{"type":"sample""#) {
                    v.samples.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let m: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
                match m["type"].as_str() {
                    Some("lagged") => {
                        v.lagged_notices.fetch_add(1, Ordering::Relaxed);
                        let n = m["skipped"].as_u64().unwrap_or(0);
                        v.skipped.fetch_add(n, Ordering::Relaxed);
                    }
                    Some("finished") => v.saw_finished.store(true, Ordering::Relaxed),
                    _ => {}
                }
            }
        }
    }
}

/// What the API client did.
#[derive(Debug, Default)]
struct Hammer {
    requests: u64,
    by_route: BTreeMap<String, u64>,
    errors: u64,
    slowest_ms: u128,
}

/// Request after request, until `stop`, [`MAX_REQUESTS`] or `until`.
fn hammer(addr: SocketAddr, baseline_id: &str, stop: &AtomicBool, until: Instant) -> Hammer {
    nice_this_thread();
    let paths = [
        ("/api/board", "/api/board".to_string()),
        ("/api/trials", "/api/trials?limit=100".to_string()),
        ("/api/presets", "/api/presets".to_string()),
        (
            "/api/trials/{id}/series",
            format!("/api/trials/{baseline_id}/series"),
        ),
    ];
    let mut h = Hammer::default();
    while !stop.load(Ordering::Relaxed) && h.requests < MAX_REQUESTS && Instant::now() < until {
        let (route, path) = &paths[(h.requests % paths.len() as u64) as usize];
        let t = Instant::now();
        match http(addr, "GET", path, None) {
            Ok((code, _)) => *h.by_route.entry(format!("{route} {code}")).or_default() += 1,
            Err(_) => h.errors += 1,
        }
        h.slowest_ms = h.slowest_ms.max(t.elapsed().as_millis());
        h.requests += 1;
        if let Some(rest) = HAMMER_EVERY.checked_sub(t.elapsed()) {
            std::thread::sleep(rest);
        }
    }
    h
}

fn report_f64(row: &Value, k: &str) -> f64 {
    row["report"][k].as_f64().unwrap_or(f64::NAN)
}

fn periods(row: &Value) -> u64 {
    row["report"]["periods"].as_u64().unwrap_or(0)
}

fn misses(row: &Value) -> u64 {
    row["report"]["deadline_misses"]
        .as_u64()
        .unwrap_or(u64::MAX)
}

#[test]
#[ignore = "needs the machine to itself: `cargo xtask test` runs it alone after the other tests \
            (cargo test --workspace --test reliability soak -- --ignored)"]
fn soak_50_viewers_and_an_api_client_leave_memory_fds_and_deadlines_bounded() {
    let secs = soak_s();
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let log = dir.path().join("server.log");
    let server = RigServer::start(&data, &[], &log);
    let addr = server.addr;
    let sampler = Arc::new(Sampler {
        pid: server.pid(),
        t0: Instant::now(),
        phase: Mutex::new("start"),
        samples: Mutex::new(Vec::new()),
    });
    let start = sampler.take();

    let stop_sampling = Arc::new(AtomicBool::new(false));
    let sampling = {
        let sampler = Arc::clone(&sampler);
        let stop = Arc::clone(&stop_sampling);
        std::thread::spawn(move || {
            let mut next = Instant::now() + SAMPLE_EVERY;
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
                if Instant::now() >= next {
                    sampler.take();
                    next += SAMPLE_EVERY;
                }
            }
        })
    };

    // The baseline: nobody watching, nobody asking.
    sampler.enter("baseline");
    let cpu0 = Cpu::now(server.pid());
    let baseline = fly(addr, secs);
    let cpu_baseline = Cpu::now(server.pid()).since(cpu0);
    let baseline_id = baseline["id"].as_str().unwrap().to_string();
    let after_baseline = sampler.enter("idle");

    // 50 viewers, 10 of which never read.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .on_thread_start(nice_this_thread)
        .enable_all()
        .build()
        .unwrap();
    let (stop_viewers, stop_rx) = tokio::sync::watch::channel(false);
    let viewers: Vec<Arc<Viewer>> = (0..VIEWERS - SILENT)
        .map(|_| Arc::new(Viewer::default()))
        .collect();
    let tasks = rt.block_on(async {
        let mut tasks = Vec::new();
        for i in 0..VIEWERS {
            let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/live"))
                .await
                .unwrap();
            let mut stop = stop_rx.clone();
            tasks.push(if let Some(v) = viewers.get(i) {
                tokio::spawn(read_live(ws, Arc::clone(v), stop))
            } else {
                // Holds the socket open and never reads it.
                tokio::spawn(async move {
                    let _ = stop.changed().await;
                    drop(ws);
                })
            });
        }
        tasks
    });
    let connected = sampler.enter("loaded");
    assert!(
        connected.fds >= start.fds + VIEWERS as u64,
        "the server holds a socket per viewer: {connected:?} vs {start:?}"
    );

    let stop_hammer = Arc::new(AtomicBool::new(false));
    let hammering = {
        let stop = Arc::clone(&stop_hammer);
        let id = baseline_id.clone();
        let until = Instant::now() + Duration::from_secs_f64(secs + 120.0);
        std::thread::spawn(move || hammer(addr, &id, &stop, until))
    };
    let loaded_started = Instant::now();
    let cpu0 = Cpu::now(server.pid());
    let loaded = fly(addr, secs);
    let cpu_loaded = Cpu::now(server.pid()).since(cpu0);
    let first_wall = loaded_started.elapsed().as_secs_f64();
    // Should the loaded trial end early (it crashed: the check below fails), the load goes on
    // for its planned length anyway, with more trials, so memory and fds are still soaked.
    let load_until = loaded_started + Duration::from_secs_f64(secs);
    let mut loaded_periods = periods(&loaded);
    let mut loaded_trials = 1;
    while load_until.saturating_duration_since(Instant::now()) > Duration::from_secs(1) {
        let left = load_until - Instant::now();
        loaded_periods += periods(&fly(addr, left.as_secs_f64()));
        loaded_trials += 1;
    }
    let loaded_wall = loaded_started.elapsed().as_secs_f64();
    let ended = sampler.take();
    stop_hammer.store(true, Ordering::Relaxed);
    let hammer = hammering.join().unwrap();
    // The last messages of the trial reach the viewers before they go.
    std::thread::sleep(Duration::from_millis(500));
    let _ = stop_viewers.send(true);
    rt.block_on(async {
        for t in tasks {
            t.await.unwrap();
        }
    });
    drop(rt);
    let (rss_peak, fds_peak) = sampler.max_in("loaded");
    sampler.enter("after");
    // The server notices a closed socket at its next read or write; give it a few seconds.
    let deadline = Instant::now() + Duration::from_secs(10);
    while fds(server.pid()) > start.fds + FD_SLACK && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    let after = sampler.take();

    // The second baseline.
    sampler.enter("baseline 2");
    let cpu0 = Cpu::now(server.pid());
    let baseline2 = fly(addr, secs);
    let cpu_baseline2 = Cpu::now(server.pid()).since(cpu0);
    let end = sampler.enter("end");
    stop_sampling.store(true, Ordering::Relaxed);
    sampling.join().unwrap();
    let (_, board) = http_json(addr, "GET", "/api/board", None);
    drop(server);

    // The figures first, so that a failed check still shows them.
    let got: Vec<u64> = viewers
        .iter()
        .map(|v| v.messages.load(Ordering::Relaxed))
        .collect();
    let samples: Vec<u64> = viewers
        .iter()
        .map(|v| v.samples.load(Ordering::Relaxed))
        .collect();
    let lagged: u64 = viewers
        .iter()
        .map(|v| v.lagged_notices.load(Ordering::Relaxed))
        .sum();
    let skipped: u64 = viewers
        .iter()
        .map(|v| v.skipped.load(Ordering::Relaxed))
        .sum();
    let mib = |kib: u64| kib as f64 / 1024.0;
    println!(
        "soak: {secs} s real-time trials on the virtual board (1 kHz), {VIEWERS} viewers \
         ({SILENT} never reading), one API client"
    );
    println!("{:>26} {:>9} {:>5}", "server", "RSS MiB", "fds");
    for (what, rss, fd) in [
        ("start (idle)", start.rss_kib, start.fds),
        (
            "after the baseline",
            after_baseline.rss_kib,
            after_baseline.fds,
        ),
        ("viewers connected", connected.rss_kib, connected.fds),
        ("peak while loaded", rss_peak, fds_peak),
        ("loaded trial ended", ended.rss_kib, ended.fds),
        ("viewers gone", after.rss_kib, after.fds),
        ("end (after baseline 2)", end.rss_kib, end.fds),
    ] {
        println!("{what:>26} {:>9.1} {fd:>5}", mib(rss));
    }
    println!(
        "{:>26} {:>9} {:>7} {:>11} {:>11} {:>10} {:>10} {:>7} {:>6}  status",
        "trial",
        "periods",
        "misses",
        "late p99",
        "late max",
        "rtt p50",
        "rtt p99",
        "others",
        "steal"
    );
    for (what, r, share) in [
        ("baseline (no viewers)", &baseline, cpu_baseline),
        ("loaded", &loaded, cpu_loaded),
        ("baseline 2 (no viewers)", &baseline2, cpu_baseline2),
    ] {
        println!(
            "{what:>26} {:>9} {:>7} {:>9.1}µs {:>9.1}µs {:>8.1}µs {:>8.1}µs {:>6.0}% {:>5.1}%  {}{}",
            periods(r),
            misses(r),
            report_f64(r, "lateness_us_p99"),
            report_f64(r, "lateness_us_max"),
            report_f64(r, "rtt_us_p50"),
            report_f64(r, "rtt_us_p99"),
            share.others_pct,
            share.steal_pct,
            r["status"].as_str().unwrap_or("?"),
            r["abort_code"]
                .as_str()
                .map(|c| format!(" ({c})"))
                .unwrap_or_default()
        );
    }
    println!(
        "(others: CPU the machine's other tenants used, % of both cores; steal: taken by the \
         hypervisor)"
    );
    println!(
        "viewers: messages per reading viewer {}..{} (mean {:.0}), samples {}..{}, {lagged} \
         lagged notices, {skipped} messages skipped",
        got.iter().min().unwrap_or(&0),
        got.iter().max().unwrap_or(&0),
        got.iter().sum::<u64>() as f64 / got.len().max(1) as f64,
        samples.iter().min().unwrap_or(&0),
        samples.iter().max().unwrap_or(&0),
    );
    if loaded_trials > 1 {
        println!(
            "the loaded trial ended after {first_wall:.1} s; {} more trials kept the load on \
             for {loaded_wall:.0} s",
            loaded_trials - 1
        );
    }
    println!(
        "API client: {} requests in {loaded_wall:.1} s ({:.0}/s), {} errors, slowest {} ms: {:?}",
        hammer.requests,
        hammer.requests as f64 / loaded_wall,
        hammer.errors,
        hammer.slowest_ms,
        hammer.by_route
    );
    let trace: Vec<String> = sampler
        .samples
        .lock()
        .unwrap()
        .iter()
        .map(|s| {
            format!(
                "{:.0}s {} {:.1}MiB/{}",
                s.t_s,
                s.phase,
                mib(s.rss_kib),
                s.fds
            )
        })
        .collect();
    println!("samples: {}", trace.join(", "));

    assert!(
        after.fds <= start.fds + FD_SLACK && end.fds <= start.fds + FD_SLACK,
        "open fds {} once the viewers had gone and {} at the end, {} at the start \
         (+{FD_SLACK} allowed)",
        after.fds,
        end.fds,
        start.fds
    );
    assert!(
        fds_peak <= start.fds + VIEWERS as u64 + FD_SLACK_LOADED,
        "open fds peaked at {fds_peak} under {VIEWERS} viewers, {} at the start",
        start.fds
    );
    assert!(
        end.rss_kib <= start.rss_kib + RSS_GROWTH_MIB * 1024,
        "RSS {:.1} MiB at the end, {:.1} MiB at the start (+{RSS_GROWTH_MIB} MiB allowed)",
        mib(end.rss_kib),
        mib(start.rss_kib)
    );
    assert!(board["running_trial"].is_null(), "{board}");
    for (what, r) in [
        ("baseline", &baseline),
        ("baseline 2", &baseline2),
        ("loaded", &loaded),
    ] {
        assert_eq!(
            r["status"], "completed",
            "the {what} trial: {}",
            r["report"]
        );
    }
    let reference = misses(&baseline).max(misses(&baseline2));
    let rate_hz = loaded["report"]["rate_hz"]
        .as_f64()
        .expect("the loaded trial's report names its rate");
    let allowance = miss_allowance(cpu_loaded.steal_ms, 1000.0 / rate_hz);
    let others_loaded = cpu_loaded.others_pct;
    if others_loaded > OTHERS_MAX_PCT {
        // The VM's neighbours and the load together fill both cores: what the bound would then
        // measure is the neighbours. Memory, fds and the viewers are still judged below.
        eprintln!(
            "deadline misses not judged: the VM's other tenants used {others_loaded:.0} % of \
             the CPU during the loaded trial (the bound needs at most {OTHERS_MAX_PCT} %); {} \
             misses with viewers, {} and {} without (+{allowance} would be allowed)",
            misses(&loaded),
            misses(&baseline),
            misses(&baseline2)
        );
    } else {
        assert!(
            misses(&loaded) <= reference + allowance,
            "{} deadline misses with viewers, {} and {} without (+{allowance} allowed)",
            misses(&loaded),
            misses(&baseline),
            misses(&baseline2)
        );
    }
    // The readers were really fed: each saw the trial end, and got its samples or was told it
    // skipped some (one sample per 20 ms of trial).
    let expected = (loaded_periods / 20) as f64;
    for (i, v) in viewers.iter().enumerate() {
        assert!(
            v.saw_finished.load(Ordering::Relaxed),
            "viewer {i} never saw the trial finish"
        );
        let s = v.samples.load(Ordering::Relaxed) as f64;
        assert!(
            s >= 0.95 * expected || v.skipped.load(Ordering::Relaxed) > 0,
            "viewer {i} got {s} of {expected} samples and was not told it lagged"
        );
    }
    assert!(hammer.requests > 0 && hammer.errors == 0, "{hammer:?}");
    assert!(
        hammer.by_route.keys().all(|k| k.ends_with(" 200")),
        "{hammer:?}"
    );
}
