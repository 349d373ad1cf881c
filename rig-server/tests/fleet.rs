//! The fleet end to end, through the real binary and a real PostgreSQL this test starts: four
//! `rig-server worker` processes fly a batch that `rig-server batch --on-fleet` queued; the
//! report equals the same batch flown on one rig; workers killed with SIGKILL and the database
//! restarted mid-batch lose no trial and count none twice.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;

use rig_fleet::cluster::Cluster;
use rig_fleet::{Db, queue};

const BIN: &str = env!("CARGO_BIN_EXE_rig-server");

/// 2 controllers × 1 scenario × `seeds` seeds of short trials on the virtual board.
fn plan(dir: &Path, seeds: u64) -> PathBuf {
    let path = dir.join("plan.toml");
    std::fs::write(
        &path,
        format!(
            r#"
name = "fleet-test"
board = "virtual"
seeds = {seeds}
[base]
sensors = "realistic"
duration_s = 0.3
[[controllers]]
controller = "clf"
[[controllers]]
controller = "pid"
[[scenarios]]
scenario = "paper-exp1"
"#
        ),
    )
    .unwrap();
    path
}

/// [`plan`] with 300 s trials: a worker is still flying whatever the test does meanwhile.
fn long_plan(dir: &Path, seeds: u64) -> PathBuf {
    let path = plan(dir, seeds);
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("duration_s = 0.3", "duration_s = 300");
    std::fs::write(&path, text).unwrap();
    path
}

struct Worker {
    name: String,
    child: Child,
    log: PathBuf,
}

impl Worker {
    fn start(url: &str, name: &str, dir: &Path, lease_s: f64) -> Self {
        Self::start_with(url, name, dir, lease_s, &[], &[])
    }

    fn start_with(
        url: &str,
        name: &str,
        dir: &Path,
        lease_s: f64,
        args: &[&str],
        env: &[(String, String)],
    ) -> Self {
        let log = dir.join(format!("{name}.log"));
        let board: &[&str] = if args.contains(&"--board") {
            &[]
        } else {
            &["--board", "virtual"]
        };
        let child = Command::new(BIN)
            .args(["worker", "--catalog", url, "--name", name])
            .args(board)
            .arg("--data-dir")
            .arg(dir.join(name))
            .args(["--lease-s", &lease_s.to_string()])
            .args(args)
            .envs(env.iter().map(|(k, v)| (k, v)))
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        Self {
            name: name.into(),
            child,
            log,
        }
    }

    fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// `rig-server batch … --quiet` with `args`, started (not waited for).
fn batch(args: &[&str], plan: &Path, out: &Path, data_dir: &Path) -> Child {
    Command::new(BIN)
        .arg("batch")
        .arg(plan)
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--data-dir")
        .arg(data_dir)
        .arg("--quiet")
        .env("RUST_LOG", "warn")
        // As `cargo xtask test` and many shells set it: it must not stop a fleet batch.
        .env("HILRIG_QEMU_ELF", "/nonexistent/rig.elf")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `rig-server batch PLAN --on-fleet` into `dir/out`, started (not waited for).
fn on_fleet(url: &str, plan: &Path, dir: &Path) -> Child {
    batch(
        &["--on-fleet", "--catalog", url],
        plan,
        &dir.join("out"),
        dir,
    )
}

/// Wait for a batch command; its last line of stdout as JSON.
fn result_of(child: Child, limit: Duration) -> Value {
    let deadline = Instant::now() + limit;
    let pid = child.id();
    let waiter = std::thread::spawn(move || child.wait_with_output().unwrap());
    while !waiter.is_finished() {
        assert!(
            Instant::now() < deadline,
            "batch {pid} still running after {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = waiter.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no output; stderr: {stderr}"));
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}; stderr: {stderr}"))
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// (scenario, controller, metric) → the values of the group, in slot order.
fn group_values(r: &Value) -> Vec<(String, Vec<f64>)> {
    let mut out = Vec::new();
    for g in r["groups"].as_array().unwrap() {
        for m in g["metrics"].as_array().unwrap() {
            let key = format!("{} {} {}", g["scenario"], g["controller"], m["metric"]);
            let values = m["values"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            out.push((key, values));
        }
    }
    out
}

/// Every slot of the batch has exactly one completed or crashed attempt, and no attempt is
/// left queued or running.
fn each_slot_counted_once(db: &mut Db, batch_id: &str, slots: usize) {
    let trials = queue::trials(db, batch_id).unwrap();
    let mut finished = vec![0; slots];
    for t in &trials {
        match t.status.map(|s| s.name()) {
            Some("completed" | "crashed") => finished[t.slot as usize] += 1,
            Some("aborted") => {}
            other => panic!("attempt {} of slot {} left {other:?}", t.attempt, t.slot),
        }
    }
    let wrong: Vec<(usize, i32)> = finished
        .iter()
        .enumerate()
        .filter(|(_, n)| **n != 1)
        .map(|(i, n)| (i, *n))
        .collect();
    assert!(
        wrong.is_empty(),
        "slots not counted exactly once: {wrong:?}"
    );
}

#[test]
fn four_workers_fly_a_400_trial_batch_each_trial_once_and_report_as_one_rig() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let plan = plan(dir.path(), 200);
    let workers: Vec<Worker> = (0..4)
        .map(|i| Worker::start(&url, &format!("w{i}"), dir.path(), 10.0))
        .collect();
    let t0 = Instant::now();
    let fleet = result_of(
        batch(
            &["--on-fleet", "--catalog", &url],
            &plan,
            &dir.path().join("fleet"),
            dir.path(),
        ),
        Duration::from_secs(600),
    );
    let fleet_s = t0.elapsed().as_secs_f64();
    assert_eq!(fleet["trials"], 400, "{fleet}");
    assert_eq!(fleet["completed"], 400, "{fleet}");
    assert_eq!(fleet["reruns"], 0, "{fleet}");
    let batch_id = fleet["batch_id"].as_str().unwrap();
    let mut db = Db::open(&url).unwrap();
    each_slot_counted_once(&mut db, batch_id, 400);

    // Every worker flew some; every archive the report links is there.
    let r = report(&dir.path().join("fleet"));
    for w in &workers {
        let n = r["trials"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["worker"] == w.name.as_str())
            .count();
        assert!(
            n > 0,
            "worker {} flew nothing; its log:\n{}",
            w.name,
            w.log()
        );
    }
    assert_eq!(
        r["workers"].as_array().unwrap().len(),
        4,
        "{}",
        r["workers"]
    );
    assert!(!r["worker_effects"].as_array().unwrap().is_empty());
    for t in r["trials"].as_array().unwrap() {
        let href = t["mcap"]
            .as_str()
            .unwrap_or_else(|| panic!("no archive: {t}"));
        assert!(dir.path().join("fleet").join(href).is_file(), "{href}");
    }
    drop(workers);

    // The same plan on one rig: the same figures, group by group.
    let t0 = Instant::now();
    let local = result_of(
        batch(
            &[],
            &plan,
            &dir.path().join("local"),
            &dir.path().join("rig"),
        ),
        Duration::from_secs(600),
    );
    let local_s = t0.elapsed().as_secs_f64();
    assert_eq!(local["completed"], 400, "{local}");
    let (a, b) = (
        group_values(&r),
        group_values(&report(&dir.path().join("local"))),
    );
    assert_eq!(a.len(), b.len());
    for ((ka, va), (kb, vb)) in a.iter().zip(&b) {
        assert_eq!(ka, kb);
        assert_eq!(va, vb, "{ka}: the fleet's figures differ from one rig's");
    }
    let sentences = |r: &Value| -> Vec<String> {
        r["comparisons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["sentence"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(sentences(&r), sentences(&report(&dir.path().join("local"))));
    eprintln!("400 trials: 4 workers {fleet_s:.1} s, one rig {local_s:.1} s");
}

#[test]
fn killed_workers_and_a_restarted_database_lose_no_trial_and_count_none_twice() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let slots = 120;
    let plan = plan(dir.path(), slots as u64 / 2);
    let mut workers: Vec<Worker> = (0..4)
        .map(|i| Worker::start(&url, &format!("k{i}"), dir.path(), 1.0))
        .collect();
    let child = on_fleet(&url, &plan, dir.path());
    // Points in the batch (finished slots) at which to kill a worker and restart the database;
    // they move from run to run, and the run says where they were.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos() as usize;
    let kill_at = [10 + nanos % 25, 45 + (nanos / 7) % 25];
    let restart_at = 30 + (nanos / 13) % 10;
    eprintln!("kill a worker at {kill_at:?} finished trials, restart PostgreSQL at {restart_at}");
    let mut db = Db::open(&url).unwrap();
    let mut child = child;
    let queued_by = Instant::now() + Duration::from_secs(30);
    let batch_id = loop {
        let row = db
            .run(|c| c.query_opt("SELECT batch_id FROM fleet_batches", &[]))
            .unwrap();
        if let Some(r) = row {
            break r.get::<_, String>(0);
        }
        if let Some(exit) = child.try_wait().unwrap() {
            panic!(
                "the batch command ended ({exit}) before queueing: {:?}",
                result_of(child, Duration::from_secs(1))
            );
        }
        assert!(Instant::now() < queued_by, "the batch was never queued");
        std::thread::sleep(Duration::from_millis(50));
    };
    let (mut killed, mut restarted) = (0, false);
    let deadline = Instant::now() + Duration::from_secs(300);
    while killed < 2 || !restarted {
        assert!(Instant::now() < deadline, "the batch stalled");
        let done = match queue::status(&mut db, &batch_id) {
            Ok(s) => s.done as usize,
            Err(_) => continue,
        };
        if killed < 2 && done >= kill_at[killed] {
            workers[killed].kill9();
            eprintln!("killed {} at {done}", workers[killed].name);
            killed += 1;
        }
        if !restarted && done >= restart_at {
            pg.stop().unwrap();
            std::thread::sleep(Duration::from_millis(500));
            pg.start_again().unwrap();
            eprintln!("restarted PostgreSQL at {done}");
            restarted = true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let result = result_of(child, Duration::from_secs(300));
    assert_eq!(result["completed"], slots, "{result}");
    assert_eq!(result["pending"], 0, "{result}");
    let mut db = Db::open(&url).unwrap();
    each_slot_counted_once(&mut db, &batch_id, slots);
    // The follower's aggregate count and the exact one agree, aborted attempts and all.
    let exact = queue::status(&mut db, &batch_id).unwrap();
    let mut counted = queue::progress(&mut db, &batch_id).unwrap();
    counted.eta_s = exact.eta_s;
    assert_eq!(counted, exact);
    // What the killed workers held was marked aborted with the reason, and flown again.
    let trials = queue::trials(&mut db, &batch_id).unwrap();
    for t in trials
        .iter()
        .filter(|t| t.status.map(|s| s.name()) == Some("aborted"))
    {
        let why = t.abort_reason.as_deref().unwrap_or("");
        assert!(
            why.contains("lease lost") || why.contains("interrupted"),
            "{why}"
        );
    }
    // Every completed trial's archive reads back.
    for t in trials
        .iter()
        .filter(|t| t.status.map(|s| s.name()) == Some("completed"))
    {
        let w = t.worker.as_deref().unwrap();
        let path = dir
            .path()
            .join(w)
            .join("trials")
            .join(format!("{}.mcap", t.trial_id));
        hilrig_archive::read_trial(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
    for w in &workers[2..] {
        let log = w.log();
        assert!(!log.contains("panicked"), "{}:\n{log}", w.name);
    }
}

fn estop_cli(url: &str, action: &str) -> (i32, String) {
    finished(Command::new(BIN).args(["estop", action, "--catalog", url]))
}

/// `cmd` run to its end: exit code, standard output then standard error.
fn finished(cmd: &mut Command) -> (i32, String) {
    let out = cmd.env("RUST_LOG", "warn").output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code().unwrap_or(-1), text)
}

fn running(db: &mut Db, batch_id: &str) -> Vec<rig_catalog::batch::BatchTrial> {
    queue::trials(db, batch_id)
        .unwrap()
        .into_iter()
        .filter(|t| t.status.map(|s| s.name()) == Some("running"))
        .collect()
}

#[test]
fn a_fleet_estop_reaches_every_worker_within_100_ms_and_holds_until_released() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    // Long trials, so that all four are flying when the stop is pressed.
    let plan_path = long_plan(dir.path(), 4);
    let _workers: Vec<Worker> = (0..4)
        .map(|i| Worker::start(&url, &format!("e{i}"), dir.path(), 10.0))
        .collect();
    let mut follower = on_fleet(&url, &plan_path, dir.path());
    let mut db = Db::open(&url).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let batch_id = loop {
        assert!(Instant::now() < deadline, "four trials never flew at once");
        let row = db
            .run(|c| c.query_opt("SELECT batch_id FROM fleet_batches", &[]))
            .unwrap();
        if let Some(r) = row {
            let id: String = r.get(0);
            if running(&mut db, &id).len() == 4 {
                break id;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(300));
    let flying: Vec<String> = running(&mut db, &batch_id)
        .into_iter()
        .map(|t| t.trial_id)
        .collect();
    assert_eq!(flying.len(), 4);

    let (code, text) = estop_cli(&url, "press");
    assert_eq!(code, 0, "{text}");
    let ms: Vec<f64> = text
        .lines()
        .filter_map(|l| l.split("acknowledged in ").nth(1))
        .map(|rest| rest.trim_end_matches(" ms").parse().unwrap())
        .collect();
    assert_eq!(ms.len(), 4, "every worker acknowledged: {text}");
    assert!(
        ms.iter().all(|m| *m < 100.0),
        "acknowledged within 100 ms: {text}"
    );
    eprintln!("fleet e-stop acknowledged in {ms:?} ms");

    // The trials in flight stop as emergency stops, and nothing is claimed while it holds.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let trials = queue::trials(&mut db, &batch_id).unwrap();
        let stopped = trials
            .iter()
            .filter(|t| flying.contains(&t.trial_id))
            .filter(|t| t.status.map(|s| s.name()) == Some("aborted"))
            .count();
        if stopped == 4 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the trials in flight did not stop: {trials:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let codes: Vec<String> = db
        .run(|c| {
            c.query(
                "SELECT abort_code FROM fleet_attempts WHERE trial_id = ANY($1)",
                &[&flying],
            )
        })
        .unwrap()
        .iter()
        .map(|r| r.get(0))
        .collect();
    assert!(codes.iter().all(|c| c == "emergency_stop"), "{codes:?}");
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        running(&mut db, &batch_id).is_empty(),
        "a trial flew while latched"
    );
    let (code, text) = estop_cli(&url, "status");
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("LATCHED"), "{text}");

    // A person releases it: the workers fly again.
    let (code, text) = estop_cli(&url, "release");
    assert_eq!(code, 0, "{text}");
    let deadline = Instant::now() + Duration::from_secs(10);
    while running(&mut db, &batch_id).is_empty() {
        assert!(Instant::now() < deadline, "nothing flew after the release");
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = follower.kill();
    let _ = follower.wait();
}

/// The rig's own latch (`rig-server estop press --data-dir`, the local dashboard's button)
/// reaches a worker's trials while the fleet's catalog is frozen: the worker follows its data
/// directory's latch on a thread that never waits for the catalog.
#[test]
fn a_workers_local_estop_reaches_its_trials_with_the_fleet_catalog_frozen() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let plan_path = long_plan(dir.path(), 1);
    let worker = Worker::start(&url, "frozen-0", dir.path(), 10.0);
    let mut follower = on_fleet(&url, &plan_path, dir.path());
    let mut db = Db::open(&url).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(Instant::now() < deadline, "the trial never flew");
        let row = db
            .run(|c| c.query_opt("SELECT batch_id FROM fleet_batches", &[]))
            .unwrap();
        if let Some(r) = row
            && running(&mut db, &r.get::<_, String>(0)).len() == 1
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(db);
    pg.freeze().unwrap();
    // Long enough for the worker's next look at the fleet's latch to be stuck on the server.
    std::thread::sleep(Duration::from_millis(500));
    let data_dir = dir.path().join(&worker.name);
    let pressed = Instant::now();
    let (code, text) = finished(
        Command::new(BIN)
            .args(["estop", "press", "--data-dir"])
            .arg(&data_dir),
    );
    assert_eq!(code, 0, "{text}");
    let deadline = pressed + Duration::from_secs(2);
    while !worker.log().contains("emergency stop latched") {
        if Instant::now() > deadline {
            let _ = pg.thaw();
            panic!(
                "the local e-stop did not reach the worker's trials within 2 s of the press:\n{}",
                worker.log()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "local e-stop reached the trials {:.0} ms after the press, the catalog frozen",
        pressed.elapsed().as_secs_f64() * 1e3
    );
    pg.thaw().unwrap();
    let (code, text) = finished(
        Command::new(BIN)
            .args(["estop", "release", "--data-dir"])
            .arg(&data_dir),
    );
    assert_eq!(code, 0, "{text}");
    let _ = follower.kill();
    let _ = follower.wait();
}

/// moto's S3-compatible server (`HILRIG_S3_SERVER`, or where `cargo xtask provision` puts it)
/// on a free loopback port, with one bucket.
struct S3 {
    child: Child,
    port: u16,
}

impl S3 {
    const BUCKET: &str = "hilrig-test";

    fn start() -> Self {
        let exe = std::env::var_os("HILRIG_S3_SERVER").map_or_else(
            || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/moto/bin/moto_server"),
            PathBuf::from,
        );
        assert!(
            exe.exists(),
            "the S3-compatible server is not installed at {} (run `cargo xtask provision`, or \
             set HILRIG_S3_SERVER to a moto_server)",
            exe.display()
        );
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new(&exe)
            .args(["-H", "127.0.0.1", "-p", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let s3 = Self { child, port };
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(answer) = s3.request("PUT", &format!("/{}", Self::BUCKET)) {
                assert!(
                    answer.starts_with("HTTP/1.1 200"),
                    "creating the bucket: {answer}"
                );
                break;
            }
            assert!(Instant::now() < deadline, "moto_server did not start");
            std::thread::sleep(Duration::from_millis(100));
        }
        s3
    }

    fn request(&self, method: &str, path: &str) -> std::io::Result<String> {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(("127.0.0.1", self.port))?;
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{}\r\nContent-Length: 0\r\n\
             Connection: close\r\n\r\n",
            self.port
        )?;
        let mut answer = String::new();
        s.read_to_string(&mut answer)?;
        Ok(answer)
    }

    /// What a worker or the report needs to reach it.
    fn env(&self) -> Vec<(String, String)> {
        [
            ("AWS_ENDPOINT", format!("http://127.0.0.1:{}", self.port)),
            ("AWS_ALLOW_HTTP", "true".into()),
            ("AWS_ACCESS_KEY_ID", "hilrig".into()),
            ("AWS_SECRET_ACCESS_KEY", "hilrig-secret".into()),
            ("AWS_DEFAULT_REGION", "us-east-1".into()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }
}

impl Drop for S3 {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn mcaps_in(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| {
        d.flatten()
            .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
            .count()
    })
}

#[test]
fn archives_go_to_an_s3_bucket_and_the_report_fetches_them_back() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let s3 = S3::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let store = format!("s3://{}/lab1", S3::BUCKET);
    let _workers: Vec<Worker> = (0..2)
        .map(|i| {
            let args = ["--archive-store", store.as_str()];
            Worker::start_with(&url, &format!("s{i}"), dir.path(), 10.0, &args, &s3.env())
        })
        .collect();
    let plan = plan(dir.path(), 10);
    let result = result_of(on_fleet(&url, &plan, dir.path()), Duration::from_secs(300));
    assert_eq!(result["completed"], 20, "{result}");
    let batch_id = result["batch_id"].as_str().unwrap();
    let mut db = Db::open(&url).unwrap();
    let recorded: Vec<(String, String)> = db
        .run(|c| {
            c.query(
                "SELECT trial_id, mcap FROM fleet_attempts WHERE batch_id = $1",
                &[&batch_id],
            )
        })
        .unwrap()
        .iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    assert_eq!(recorded.len(), 20);
    for (id, at) in &recorded {
        assert_eq!(at, &format!("{store}/trials/{id}.mcap"));
    }
    // Uploaded, checked, and the workers' copies gone.
    for i in 0..2 {
        assert_eq!(mcaps_in(&dir.path().join(format!("s{i}/trials"))), 0);
    }
    // The report, read anywhere: every archive fetched from the bucket, linked and readable.
    let out = dir.path().join("fetched");
    let status = Command::new(BIN)
        .args([
            "report",
            batch_id,
            "--catalog",
            &url,
            "--fetch-archives",
            "--out",
        ])
        .arg(&out)
        .envs(s3.env())
        .status()
        .unwrap();
    assert!(status.success());
    let r = report(&out);
    for t in r["trials"].as_array().unwrap() {
        let href = t["mcap"]
            .as_str()
            .unwrap_or_else(|| panic!("no archive: {t}"));
        assert_eq!(
            href,
            format!("trials/{}.mcap", t["trial_id"].as_str().unwrap())
        );
        hilrig_archive::read_trial(out.join(href)).unwrap();
    }
    // The dashboard serves the same batch's report, and each archive from the bucket.
    let server_dir = dir.path().join("server");
    let (mut server, base) = serve_with(&["--catalog", &url], &server_dir, &s3.env());
    let (head, html) = http_get(&base, &format!("/api/fleet/batches/{batch_id}/report"));
    assert!(head.contains(" 200 "), "{head}");
    let html = String::from_utf8_lossy(&html);
    for (id, _) in &recorded {
        assert!(
            html.contains(&format!("/api/fleet/trials/{id}/mcap")),
            "{id}: {html}"
        );
    }
    let (id, _) = &recorded[0];
    let (head, bytes) = http_get(&base, &format!("/api/fleet/trials/{id}/mcap"));
    assert!(head.contains(" 200 "), "{head}");
    assert!(head.contains("application/octet-stream"), "{head}");
    let served = dir.path().join("served.mcap");
    std::fs::write(&served, &bytes).unwrap();
    let trial = hilrig_archive::read_trial(&served).unwrap();
    assert!(
        !trial.periods.is_empty(),
        "the served archive holds no periods"
    );
    let left: Vec<_> = std::fs::read_dir(&server_dir)
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(".fleet-archive-")
        })
        .collect();
    assert!(left.is_empty(), "fetched copies left behind: {left:?}");
    let _ = server.kill();
    let _ = server.wait();
}

/// `GET path` from a server on loopback (HTTP/1.0: the answer is whole, never chunked): the
/// status line and headers, and the body.
fn http_get(base: &str, path: &str) -> (String, Vec<u8>) {
    use std::io::{Read, Write};
    let host = base.trim_start_matches("http://");
    let mut s = std::net::TcpStream::connect(host).unwrap();
    write!(s, "GET {path} HTTP/1.0\r\nHost: {host}\r\n\r\n").unwrap();
    let mut answer = Vec::new();
    s.read_to_end(&mut answer).unwrap();
    let split = answer
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("an HTTP answer");
    let head = String::from_utf8_lossy(&answer[..split]).into_owned();
    (head, answer[split + 4..].to_vec())
}

#[test]
fn an_archive_that_cannot_be_uploaded_stays_on_the_rig_unnamed_until_the_store_takes_it() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let s3 = S3::start();
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    // A bucket nobody made (yet).
    let args = [
        "--archive-store",
        "s3://no-such-bucket/x",
        "--archive-retry-s",
        "1",
    ];
    let w = Worker::start_with(&url, "u0", dir.path(), 10.0, &args, &s3.env());
    let plan = plan(dir.path(), 1);
    let result = result_of(on_fleet(&url, &plan, dir.path()), Duration::from_secs(120));
    assert_eq!(result["completed"], 2, "{result}");
    let mut db = Db::open(&url).unwrap();
    let named: i64 = db
        .run(|c| c.query_one("SELECT COUNT(mcap) FROM fleet_attempts", &[]))
        .unwrap()
        .get(0);
    assert_eq!(named, 0, "the catalog names no archive it could not store");
    assert_eq!(
        mcaps_in(&dir.path().join("u0/trials")),
        2,
        "the files stay on the rig"
    );
    let log = w.log();
    assert!(log.contains("after 3 tries; the file stays here"), "{log}");
    // The store comes back: the worker's next try stores both, the catalog names them, the
    // rig's copies go, and each reads back from the bucket.
    let made = s3.request("PUT", "/no-such-bucket").unwrap();
    assert!(made.starts_with("HTTP/1.1 200"), "{made}");
    let deadline = Instant::now() + Duration::from_secs(30);
    let stored = loop {
        let rows: Vec<(String, Option<String>)> = db
            .run(|c| c.query("SELECT trial_id, mcap FROM fleet_attempts", &[]))
            .unwrap()
            .iter()
            .map(|r| (r.get(0), r.get(1)))
            .collect();
        if rows.iter().all(|(_, m)| m.is_some()) {
            break rows;
        }
        assert!(
            Instant::now() < deadline,
            "never stored: {rows:?}\n{}",
            w.log()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(
        mcaps_in(&dir.path().join("u0/trials")),
        0,
        "the rig's copies go"
    );
    let fetched = dir.path().join("fetched");
    let status = Command::new(BIN)
        .args([
            "report",
            result["batch_id"].as_str().unwrap(),
            "--catalog",
            &url,
        ])
        .arg("--fetch-archives")
        .arg("--out")
        .arg(&fetched)
        .envs(s3.env())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    for (id, at) in &stored {
        assert_eq!(
            at.as_deref(),
            Some(format!("s3://no-such-bucket/x/trials/{id}.mcap").as_str())
        );
        hilrig_archive::read_trial(fetched.join("trials").join(format!("{id}.mcap"))).unwrap();
    }
    assert!(
        w.log().contains("archive stored on a later try"),
        "{}",
        w.log()
    );
}

#[test]
fn a_plan_for_a_class_of_bench_is_flown_by_the_tagged_workers_each_on_its_own_board() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let tagged = |board: &'static str| -> Vec<&'static str> {
        vec!["--board", board, "--tags", "bench,lab-a"]
    };
    let benches = [
        Worker::start_with(&url, "bench-v", dir.path(), 10.0, &tagged("virtual"), &[]),
        Worker::start_with(
            &url,
            "bench-p",
            dir.path(),
            10.0,
            &tagged("in-process"),
            &[],
        ),
    ];
    // A compute node flying the plan's own board, but no bench.
    let compute = Worker::start(&url, "compute", dir.path(), 10.0);
    let path = plan(dir.path(), 4);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, format!("worker_class = \"bench\"\n{text}")).unwrap();
    let result = result_of(on_fleet(&url, &path, dir.path()), Duration::from_secs(120));
    assert_eq!(result["completed"], 8, "{result}");
    assert_eq!(result["board"], "workers tagged bench", "{result}");
    let r = report(Path::new(result["report_dir"].as_str().unwrap()));
    let mut flown_by: Vec<String> = r["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["worker"].as_str().unwrap_or("none").to_string())
        .collect();
    flown_by.sort();
    flown_by.dedup();
    assert!(
        flown_by.iter().all(|w| w.starts_with("bench-")),
        "a worker outside the class flew: {flown_by:?}"
    );
    assert!(
        compute.log().lines().all(|l| !l.contains(" completed on ")),
        "{}",
        compute.log()
    );
    // Each bench flew its own board, whatever the plan's.
    let mut flown = 0;
    for (w, board) in benches.iter().zip(["virtual", "in-process"]) {
        for line in w.log().lines().filter(|l| l.contains(" completed on ")) {
            assert!(line.contains(&format!(" completed on {board} ")), "{line}");
            flown += 1;
        }
    }
    assert_eq!(flown, 8, "every trial's line in a bench's log");
    // A tag that is a board is refused by name.
    let out = Command::new(BIN)
        .args(["worker", "--catalog", &url, "--tags", "virtual"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--tags virtual") && err.contains("is a board"),
        "{err}"
    );
}

async fn fleet_view(app: &axum::Router) -> Value {
    let (s, v) = common::get(app, "/api/fleet").await;
    assert_eq!(s, axum::http::StatusCode::OK, "{v}");
    v
}

async fn post(app: &axum::Router, uri: &str) -> Value {
    let req = axum::http::Request::post(uri)
        .body(axum::body::Body::empty())
        .unwrap();
    let (s, _, b) = common::send(app, req).await;
    let v: Value = serde_json::from_slice(&b).unwrap_or(Value::Null);
    assert_eq!(s, axum::http::StatusCode::OK, "{uri}: {v}");
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_the_fleet_and_stops_every_worker() {
    use rig_server::server::{AppState, ServerConfig, app};
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let _workers: Vec<Worker> = (0..2)
        .map(|i| Worker::start(&url, &format!("d{i}"), dir.path(), 10.0))
        .collect();
    let mut config = ServerConfig::new(dir.path().join("server"));
    config.fleet_catalog = Some(url.clone());
    let server = app(AppState::start(config).unwrap());
    // Both workers appear, up, with a fresh heartbeat.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let f = fleet_view(&server).await;
        let up: Vec<&Value> = f["workers"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| w["state"] == "up" && w["heartbeat_age_s"].as_f64().unwrap() < 10.0)
            .collect();
        if up.len() == 2 {
            assert_eq!(f["estop_latched"], false);
            break;
        }
        assert!(Instant::now() < deadline, "the workers never showed: {f}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // The page's fleet stop: latched, and each worker acknowledges it.
    let t0 = Instant::now();
    let f = post(&server, "/api/fleet/estop").await;
    assert_eq!(f["estop_latched"], true, "{f}");
    loop {
        let f = fleet_view(&server).await;
        let acked = f["workers"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|w| w["estop_latched"] == true && w["estop_acknowledged"] == true)
            .count();
        if acked == 2 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "not acknowledged: {f}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let f = post(&server, "/api/fleet/estop/release").await;
    assert_eq!(f["estop_latched"], false, "{f}");
    // One worker's stop: it latches and acknowledges, the other flies on.
    let worker = |f: &Value, name: &str| -> Value {
        f["workers"]
            .as_array()
            .unwrap()
            .iter()
            .find(|w| w["name"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("no worker {name}: {f}"))
    };
    let t0 = Instant::now();
    let f = post(&server, "/api/fleet/workers/d0/estop").await;
    assert_eq!(
        f["estop_latched"], false,
        "the fleet's own latch is untouched: {f}"
    );
    assert_eq!(worker(&f, "d0")["estop_own"], true, "{f}");
    loop {
        let f = fleet_view(&server).await;
        let (d0, d1) = (worker(&f, "d0"), worker(&f, "d1"));
        assert_eq!(d1["estop_latched"], false, "the other worker is held: {f}");
        if d0["estop_latched"] == true && d0["estop_acknowledged"] == true {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(2),
            "d0 never acknowledged: {f}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let f = post(&server, "/api/fleet/workers/d0/estop/release").await;
    assert_eq!(worker(&f, "d0")["estop_own"], false, "{f}");
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        let d0 = worker(&fleet_view(&server).await, "d0");
        if d0["estop_latched"] == false && d0["estop_acknowledged"] == true {
            break;
        }
        assert!(Instant::now() < deadline, "d0 never released: {d0}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A worker the fleet has never seen, and a batch it does not hold: 404s that say what.
    for (uri, said) in [
        ("/api/fleet/workers/nobody/estop", "names no worker nobody"),
        ("/api/fleet/batches/b-none/report", "no batch b-none"),
        (
            "/api/fleet/trials/t-none/mcap",
            "names no archive for trial t-none",
        ),
    ] {
        let method = if uri.ends_with("estop") {
            "POST"
        } else {
            "GET"
        };
        let req = axum::http::Request::builder()
            .method(method)
            .uri(uri)
            .body(axum::body::Body::empty())
            .unwrap();
        let (s, _, b) = common::send(&server, req).await;
        let text = String::from_utf8_lossy(&b);
        assert_eq!(s, axum::http::StatusCode::NOT_FOUND, "{uri}: {text}");
        assert!(text.contains(said), "{uri}: {text}");
    }
    // A server started without a catalog shows no fleet, and says how to show one.
    let plain = app(AppState::start(ServerConfig::new(dir.path().join("plain"))).unwrap());
    let (s, v) = common::get(&plain, "/api/fleet").await;
    assert_eq!(s, axum::http::StatusCode::NOT_FOUND);
    assert!(v["error"].as_str().unwrap().contains("--catalog"), "{v}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_ids_and_names_on_the_fleet_routes_get_a_4xx_and_change_nothing() {
    use axum::http::StatusCode;
    use rig_server::server::{AppState, ServerConfig, app};
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().join("server"));
    config.fleet_catalog = Some(url.clone());
    let server = app(AppState::start(config).unwrap());
    let send = |method: &'static str, uri: String| {
        let server = server.clone();
        async move {
            let req = axum::http::Request::builder()
                .method(method)
                .uri(&uri)
                .body(axum::body::Body::empty())
                .unwrap();
            let (s, _, b) = common::send(&server, req).await;
            (uri, s, String::from_utf8_lossy(&b).into_owned())
        }
    };
    let long = "a".repeat(300);
    let ids = [
        "..",
        "..%2F..%2Fetc%2Fpasswd",
        "%2e%2e%2f%2e%2e%2fpasswd",
        "A",
        "t%27%3B%20DROP%20TABLE%20fleet_attempts%3B%20--",
        "%00",
        long.as_str(),
    ];
    for id in ids {
        for route in ["/api/fleet/trials/ID/mcap", "/api/fleet/batches/ID/report"] {
            let (uri, s, body) = send("GET", route.replace("ID", id)).await;
            assert!(
                s == StatusCode::BAD_REQUEST || s == StatusCode::NOT_FOUND,
                "{uri}: {s} {body}"
            );
        }
    }
    let long_name = "w".repeat(200);
    let names = [
        "%2A",
        "a%27%3B%20DROP%20TABLE%20fleet_workers%3B%20--",
        "%00",
        long_name.as_str(),
    ];
    for name in names {
        for tail in ["estop", "estop/release"] {
            let (uri, s, body) = send("POST", format!("/api/fleet/workers/{name}/{tail}")).await;
            assert!(
                s == StatusCode::BAD_REQUEST || s == StatusCode::NOT_FOUND,
                "{uri}: {s} {body}"
            );
        }
    }
    // Nothing was latched, every table is there, and no file was left in the data directory.
    tokio::task::spawn_blocking(move || {
        let mut db = Db::open(&url).unwrap();
        let latched: i64 = db
            .run(|c| c.query_one("SELECT COUNT(*) FROM fleet_estop WHERE latched", &[]))
            .unwrap()
            .get(0);
        assert_eq!(latched, 0);
        for table in ["fleet_attempts", "fleet_workers", "fleet_batches"] {
            db.run(|c| c.query_one(&format!("SELECT COUNT(*) FROM {table}"), &[]))
                .unwrap();
        }
    })
    .await
    .unwrap();
    let left: Vec<_> = std::fs::read_dir(dir.path().join("server"))
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(".fleet-archive-")
        })
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

/// The page as Chromium renders it (headless, after 5 s of virtual time: the page's own
/// requests have answered), as HTML.
fn rendered(url: &str) -> String {
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    assert!(
        Path::new(&chromium).exists(),
        "no Chromium at {chromium} (Debian's `chromium`, which `cargo xtask provision` installs)"
    );
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(&chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=5000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(url)
        .stderr(Stdio::null())
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `rig-server serve` on a free port with `args`; its base URL.
fn serve(args: &[&str], data_dir: &Path) -> (Child, String) {
    serve_with(args, data_dir, &[])
}

/// [`serve`] with more environment.
fn serve_with(args: &[&str], data_dir: &Path, env: &[(String, String)]) -> (Child, String) {
    use std::io::BufRead;
    let mut child = Command::new(BIN)
        .args(["serve", "--bind", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir)
        .args(args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut lines = std::io::BufReader::new(stdout).lines();
    let base = loop {
        let line = lines
            .next()
            .expect("the server said where it listens")
            .unwrap();
        if let Some(url) = line.strip_prefix("LISTENING ") {
            break url.trim_end_matches('/').to_string();
        }
    };
    // Keep reading so the server never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (child, base)
}

#[test]
fn the_page_shows_the_fleet_and_its_estop_in_a_real_browser() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let _workers: Vec<Worker> = (0..2)
        .map(|i| Worker::start(&url, &format!("page{i}"), dir.path(), 10.0))
        .collect();
    let (mut server, base) = serve(&["--catalog", &url], &dir.path().join("server"));
    let rows = |html: &str| -> Vec<String> {
        html.split("<tr data-worker=")
            .skip(1)
            .map(|r| r.split("</tr>").next().unwrap_or("").to_string())
            .collect()
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    let html = loop {
        let html = rendered(&format!("{base}/#/fleet"));
        if rows(&html)
            .iter()
            .filter(|r| r.contains(r#"data-state="up""#))
            .count()
            == 2
        {
            break html;
        }
        assert!(
            Instant::now() < deadline,
            "the page never showed two workers up:\n{html}"
        );
    };
    assert!(html.contains(r#"id="nav-fleet""#) && !html.contains(r#"id="nav-fleet" hidden"#));
    for name in ["page0", "page1"] {
        assert!(
            html.contains(&format!(r#"data-worker-estop="{name}""#)),
            "no stop for {name}: {html}"
        );
    }
    // Stopped from the API (as the page's button does): the page says so, worker by worker.
    let (code, text) = estop_cli(&url, "press");
    assert_eq!(code, 0, "{text}");
    let html = rendered(&format!("{base}/#/fleet"));
    assert!(html.contains("LATCHED for every worker"), "{html}");
    let latched = rows(&html)
        .iter()
        .filter(|r| r.contains(">latched<"))
        .count();
    assert_eq!(latched, 2, "{html}");
    // A rig without a fleet shows neither the view's link nor an error.
    let (mut plain, plain_base) = serve(&[], &dir.path().join("plain"));
    let html = rendered(&format!("{plain_base}/#/"));
    // The page ran (its start-up marks the body) and asked: no link, and no error shown.
    assert!(html.contains(r#"data-ready="true""#), "{html}");
    assert!(html.contains(r#"id="nav-fleet" hidden"#), "{html}");
    assert!(
        html.contains(r#"<span id="fleet-msg" class="hint"></span>"#),
        "{html}"
    );
    for c in [&mut server, &mut plain] {
        let _ = c.kill();
        let _ = c.wait();
    }
}

#[test]
fn a_worker_killed_and_started_again_gives_up_what_it_held_and_a_live_namesake_is_refused() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    // Long trials, so that the worker is flying when it is killed.
    let plan_path = long_plan(dir.path(), 1);
    let mut first = Worker::start(&url, "again", dir.path(), 30.0);
    let mut follower = on_fleet(&url, &plan_path, dir.path());
    let mut db = Db::open(&url).unwrap();
    let held = first_running_attempt(&mut db);
    // A second live worker of that name is refused, naming the first.
    let (code, text) = {
        let out = Command::new(BIN)
            .args(["worker", "--catalog", &url, "--name", "again", "--data-dir"])
            .arg(dir.path().join("rival"))
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    assert_ne!(code, Some(0));
    assert!(text.contains("a worker named again is up"), "{text}");
    // Killed, and started again at once (as systemd would), well inside its 30 s lease.
    first.kill9();
    let _second = Worker::start(&url, "again", dir.path(), 30.0);
    let deadline = Instant::now() + Duration::from_secs(15);
    let why = loop {
        let (state, why) = attempt_state(&mut db, &held);
        if state == "aborted" {
            break why.unwrap_or_default();
        }
        assert!(Instant::now() < deadline, "the old claim was not given up");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(why.contains("interrupted: worker again restarted"), "{why}");
    // And the slot flies again, under a new attempt.
    let deadline = Instant::now() + Duration::from_secs(15);
    let batch_id = db_batch(&mut db);
    while running(&mut db, &batch_id).is_empty() {
        assert!(Instant::now() < deadline, "the slot was not flown again");
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = follower.kill();
    let _ = follower.wait();
}

/// The trial id of the first attempt that is `running`, waited for up to 30 s.
fn first_running_attempt(db: &mut Db) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let row = db
            .run(|c| {
                c.query_opt(
                    "SELECT trial_id FROM fleet_attempts WHERE status = 'running' LIMIT 1",
                    &[],
                )
            })
            .unwrap();
        if let Some(r) = row {
            return r.get::<_, String>(0);
        }
        assert!(Instant::now() < deadline, "nothing flew");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// An attempt's status and abort reason.
fn attempt_state(db: &mut Db, trial_id: &str) -> (String, Option<String>) {
    let row = db
        .run(|c| {
            c.query_one(
                "SELECT status, abort_reason FROM fleet_attempts WHERE trial_id = $1",
                &[&trial_id],
            )
        })
        .unwrap();
    (row.get(0), row.get(1))
}

fn db_batch(db: &mut Db) -> String {
    db.run(|c| c.query_one("SELECT batch_id FROM fleet_batches", &[]))
        .unwrap()
        .get(0)
}

/// SIGTERM — what systemd's unit, `podman stop` and Kubernetes send — stops a worker as the
/// docs promise: the trial in flight ends aborted at once (the engine disarms the board), its
/// slot is queued again for another worker, and the worker exits 0 well inside the unit's
/// 15 s stop timeout, not killed by the signal.
#[test]
fn sigterm_stops_a_worker_its_trial_aborted_and_queued_again() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let mut worker = Worker::start(&url, "term", dir.path(), 30.0);
    let mut follower = on_fleet(&url, &long_plan(dir.path(), 1), dir.path());
    let mut db = Db::open(&url).unwrap();
    let held = first_running_attempt(&mut db);
    std::thread::sleep(Duration::from_millis(500));
    let t0 = Instant::now();
    // SAFETY: kill(2) on the pid of a child we spawned; no memory is touched.
    assert_eq!(
        unsafe { libc::kill(worker.child.id() as i32, libc::SIGTERM) },
        0
    );
    let status = loop {
        if let Some(s) = worker.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the worker was still running 10 s after SIGTERM; its log:\n{}",
            worker.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let took = t0.elapsed();
    assert_eq!(
        status.code(),
        Some(0),
        "{status:?}; its log:\n{}",
        worker.log()
    );
    let (state, why) = attempt_state(&mut db, &held);
    assert_eq!(state, "aborted", "{why:?}");
    assert!(
        why.as_deref().unwrap_or("").contains("shutting down"),
        "{why:?}"
    );
    let batch_id = db_batch(&mut db);
    let queued = queue::trials(&mut db, &batch_id)
        .unwrap()
        .into_iter()
        .filter(|t| t.status.map(|s| s.name()) == Some("queued"))
        .count();
    assert!(queued >= 1, "the stopped trial's slot was not queued again");
    eprintln!("SIGTERM to a worker: exited 0 after {took:?}, its trial aborted and queued again");
    let _ = follower.kill();
    let _ = follower.wait();
}

/// A worker started from the fleet's image, as the Kubernetes manifest runs it: user 999,
/// read-only root file system with nothing but its data volume and /tmp writable, every capability
/// dropped, the catalog's password from a mounted file. Stopped (SIGTERM, then SIGKILL after
/// `--time 15`, the manifest's grace period) when dropped.
struct Container {
    name: String,
}

impl Container {
    fn start(image: &str, url: &str, dir: &Path, worker: &str, board: &[&str]) -> Self {
        let name = format!("hilrig-test-{}-{worker}", std::process::id());
        let store = dir.join("store");
        let opts: Vec<String> = std::env::var("HILRIG_PODMAN_ARGS")
            .unwrap_or_default()
            .split_whitespace()
            .map(String::from)
            .collect();
        let secret = dir.join("catalog-password");
        let status = Command::new("podman")
            .arg("run")
            .args(&opts)
            .args(["--detach", "--name", &name, "--network", "host"])
            .args([
                "--user",
                "999:999",
                "--read-only",
                "--read-only-tmpfs=false",
            ])
            // The manifest's in-memory /tmp.
            .args(["--tmpfs", "/tmp:rw,size=64m,mode=1777"])
            .args(["--cap-drop", "ALL", "--security-opt", "no-new-privileges"])
            .args(["-e", &format!("HILRIG_CATALOG={url}")])
            .args([
                "-e",
                "HILRIG_CATALOG_PASSWORD_FILE=/run/secrets/hilrig/password",
            ])
            .args(["-e", "RUST_LOG=info"])
            .arg("-v")
            .arg(format!(
                "{}:/run/secrets/hilrig/password:ro",
                secret.display()
            ))
            .arg("-v")
            .arg(format!("{}:{}", store.display(), store.display()))
            .arg(image)
            .args(["--name", worker])
            .args(board)
            .args(["--archive-store", &format!("file://{}", store.display())])
            .status()
            .unwrap();
        assert!(status.success(), "podman run {name}: {status}");
        Self { name }
    }

    fn logs(&self) -> String {
        let out = Command::new("podman")
            .args(["logs", &self.name])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
    }

    /// `podman stop`: the worker's exit code and how long it took to go.
    fn stop(&self) -> (i64, Duration) {
        let t0 = Instant::now();
        let status = Command::new("podman")
            .args(["stop", "--time", "15", &self.name])
            .status()
            .unwrap();
        assert!(status.success(), "podman stop {}", self.name);
        let took = t0.elapsed();
        let out = Command::new("podman")
            .args(["inspect", "--format", "{{.State.ExitCode}}", &self.name])
            .output()
            .unwrap();
        let code = String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .unwrap_or(-1);
        (code, took)
    }
}

impl Drop for Container {
    fn drop(&mut self) {
        let _ = Command::new("podman")
            .args(["rm", "--force", "--time", "0", &self.name])
            .output();
    }
}

/// The worker's image (`deploy/Containerfile`), built and run by `cargo xtask container`: a
/// compute worker on its virtual board and one on QEMU, each in its container as the manifest
/// runs it, fly the batches `batch --on-fleet` queues; their archives land in the shared path
/// and read back; each stops on `podman stop` by itself, within the grace period.
#[test]
#[ignore = "needs podman and the worker's image: `cargo xtask container` builds it and runs this"]
fn a_worker_in_its_container_flies_virtual_and_qemu_trials_and_stops_when_told() {
    let image = std::env::var("HILRIG_WORKER_IMAGE")
        .expect("HILRIG_WORKER_IMAGE: the image `cargo xtask container` builds");
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    std::fs::create_dir_all(&store).unwrap();
    // The container's user (999) writes there, as it would to a shared mount.
    std::fs::set_permissions(&store, std::os::unix::fs::PermissionsExt::from_mode(0o777)).unwrap();
    std::fs::write(dir.path().join("catalog-password"), "not-asked-by-trust\n").unwrap();
    let virt = Container::start(
        &image,
        &url,
        dir.path(),
        "ctr-virtual",
        &["--board", "virtual", "--slots", "2"],
    );
    let qemu = Container::start(&image, &url, dir.path(), "ctr-qemu", &["--board", "qemu"]);

    let mut checks = Vec::new();
    for (board, seeds, worker, container) in [
        ("virtual", 10, "ctr-virtual", &virt),
        ("qemu", 2, "ctr-qemu", &qemu),
    ] {
        let sub = dir.path().join(board);
        std::fs::create_dir_all(&sub).unwrap();
        let plan = plan(&sub, seeds);
        let text = std::fs::read_to_string(&plan)
            .unwrap()
            .replace("board = \"virtual\"", &format!("board = \"{board}\""));
        std::fs::write(&plan, text).unwrap();
        let result = result_of(on_fleet(&url, &plan, &sub), Duration::from_secs(300));
        assert_eq!(
            result["completed"],
            2 * seeds,
            "{board}: {result}\n{worker}'s log:\n{}",
            container.logs()
        );
        let r = report(&sub.join("out"));
        for t in r["trials"].as_array().unwrap() {
            assert_eq!(t["worker"], worker, "{t}");
            let id = t["trial_id"].as_str().unwrap();
            let mcap = store.join("trials").join(format!("{id}.mcap"));
            let trial = hilrig_archive::read_trial(&mcap)
                .unwrap_or_else(|e| panic!("{}: {e}", mcap.display()));
            assert!(!trial.periods.is_empty(), "{id}: no periods");
        }
        checks.push(format!("{board}: {} trials by {worker}", 2 * seeds));
    }
    for c in [&virt, &qemu] {
        let (code, took) = c.stop();
        assert_eq!(
            code,
            0,
            "{} exited {code} on SIGTERM; its log:\n{}",
            c.name,
            c.logs()
        );
        assert!(
            took < Duration::from_secs(10),
            "{} took {took:?} to stop",
            c.name
        );
        checks.push(format!("{} stopped in {:.1} s", c.name, took.as_secs_f64()));
    }
    eprintln!("container: {}", checks.join("; "));
}

/// `POST path` with a JSON body to a server on loopback; the status line and the body.
fn http_post(base: &str, path: &str, body: &Value) -> (String, Value) {
    use std::io::{Read, Write};
    let host = base.trim_start_matches("http://");
    let body = body.to_string();
    let mut s = std::net::TcpStream::connect(host).unwrap();
    write!(
        s,
        "POST {path} HTTP/1.0\r\nHost: {host}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut answer = Vec::new();
    s.read_to_end(&mut answer).unwrap();
    let text = String::from_utf8_lossy(&answer).into_owned();
    let (head, rest) = text.split_once("\r\n\r\n").expect("an HTTP answer");
    let status = head.lines().next().unwrap_or("").to_string();
    (status, serde_json::from_str(rest).unwrap_or(Value::Null))
}

fn get_json(base: &str, path: &str) -> Value {
    let (head, body) = http_get(base, path);
    assert!(
        head.starts_with("HTTP/1.0 200") || head.starts_with("HTTP/1.1 200"),
        "{head}"
    );
    serde_json::from_slice(&body).unwrap()
}

/// Wait up to `limit` for `f` to say yes.
fn eventually(limit: Duration, mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    f()
}

/// A command of `rig-server` run to its end: exit code, standard output and error.
fn rig(args: &[&str], data_dir: &Path) -> (i32, String) {
    finished(Command::new(BIN).args(args).arg("--data-dir").arg(data_dir))
}

#[test]
fn a_rig_keeps_its_own_catalog_in_postgresql_and_every_command_on_its_data_dir_finds_it() {
    let pg = Cluster::start().expect("throwaway PostgreSQL");
    let url = pg.url();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("rig");
    let args = ["--catalog", url.as_str(), "--catalog-schema", "rig_bench"];
    let (mut server, base) = serve(&args, &data);
    let (status, t) = http_post(
        &base,
        "/api/trials",
        &serde_json::json!({"board": "in-process", "duration_s": 0.3}),
    );
    assert!(status.contains(" 20"), "{status}: {t}");
    let id = t["id"].as_str().expect("the new trial's id").to_string();
    assert!(
        eventually(Duration::from_secs(20), || get_json(
            &base,
            &format!("/api/trials/{id}")
        )["status"]
            == "completed"),
        "the trial completed"
    );
    // The trial is in the rig's schema of the database, and the data directory holds no SQLite
    // catalog beside it.
    let mut db = Db::connect(&url).unwrap();
    let (status, has_mcap): (String, bool) = db
        .run(|c| {
            let row = c.query_one(
                "SELECT status, mcap IS NOT NULL FROM rig_bench.trials WHERE id = $1",
                &[&id],
            )?;
            Ok((row.get(0), row.get(1)))
        })
        .unwrap();
    assert_eq!((status.as_str(), has_mcap), ("completed", true));
    assert!(!data.join("catalog.sqlite").exists());
    // `rig-server estop press` on the data directory reaches the running server (its local
    // socket), which records the latch in its schema.
    let (code, out) = rig(&["estop", "press"], &data);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("LATCHED by the running server"), "{out}");
    assert!(
        eventually(
            Duration::from_secs(5),
            || get_json(&base, "/api/board")["estop_latched"] == true
        ),
        "the server latched from the command line's press"
    );
    assert!(
        eventually(Duration::from_secs(5), || {
            let (code, out) = rig(&["estop", "status"], &data);
            code == 0 && out.contains("LATCHED") && out.contains("schema rig_bench")
        }),
        "the latch reached the rig's schema"
    );
    // The fleet view in the same database lists the rig, its trial and its latch.
    let fleet = get_json(&base, "/api/fleet");
    let listed = fleet["rigs"]
        .as_array()
        .and_then(|r| r.iter().find(|r| r["schema"] == "rig_bench"))
        .unwrap_or_else(|| panic!("rig_bench in the fleet view: {fleet}"));
    assert_eq!(
        (
            &listed["trials"],
            &listed["estop_latched"],
            &listed["error"]
        ),
        (&serde_json::json!(1), &Value::Bool(true), &Value::Null),
        "{listed}"
    );
    // A second server on the same schema would fly the same queue: refused.
    let (code, out) = rig(
        &[
            "serve",
            "--bind",
            "127.0.0.1:0",
            "--catalog",
            &url,
            "--catalog-schema",
            "rig_bench",
        ],
        &tmp.path().join("other"),
    );
    assert_ne!(code, 0);
    assert!(out.contains("in use by another rig-server"), "{out}");
    // The data directory without its catalog is refused, naming what to give.
    let (code, out) = rig(&["serve", "--bind", "127.0.0.1:0"], &data);
    assert_ne!(code, 0);
    assert!(out.contains("--catalog-schema rig_bench"), "{out}");
    // Restarted, the server finds its trial and its latch in the database.
    let _ = Command::new("kill").arg(server.id().to_string()).status();
    let _ = server.wait();
    let (mut server, base) = serve(&args, &data);
    let trials = get_json(&base, "/api/trials");
    assert!(
        trials.to_string().contains(&id),
        "the trial is listed after the restart: {trials}"
    );
    assert_eq!(get_json(&base, "/api/board")["estop_latched"], true);
    let (code, out) = rig(&["estop", "release"], &data);
    assert_eq!(code, 0, "{out}");
    let _ = server.kill();
    let _ = server.wait();
}
