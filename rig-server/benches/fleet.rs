//! The fleet's throughput: a 2,000-trial virtual-board batch flown by 1, 2 and 4 workers on a
//! throwaway PostgreSQL, against the same plan flown by one rig (in-process and virtual boards)
//! in the same run; and the queue's own cost per trial (claim + result, nothing flown). Prints a
//! table and writes `bench/fleet.json`.
//!
//! `cargo bench -p hilrig-server --bench fleet` (about five minutes on two cores). `HILRIG_FLEET_SEEDS`
//! changes the size (trials = 2 × seeds).

#![allow(clippy::unwrap_used)] // a bench: a failed unwrap is a failed run

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rig_catalog::batch::Plan;
use rig_core::abort::{Abort, AbortCode};
use rig_fleet::cluster::Cluster;
use rig_fleet::{Db, queue};

const BIN: &str = env!("CARGO_BIN_EXE_rig-server");

#[path = "common/batch.rs"]
mod batch;

fn plan_text(board: &str, seeds: u64) -> String {
    format!(
        "name = 'fleet-bench'\nboard = '{board}'\nseeds = {seeds}\n[base]\nsensors = 'realistic'\n\
         duration_s = 0.3\n[[controllers]]\ncontroller = 'clf'\n[[controllers]]\ncontroller = 'pid'\n\
         [[scenarios]]\nscenario = 'paper-exp1'\n"
    )
}

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Claim and record `n` attempts on one connection without flying them: µs per trial to queue,
/// and to claim + record over the whole batch, its first 10 % and its last 10 % (a queue whose
/// claims slow down as it drains shows here).
fn queue_cost(url: &str, n: u64) -> [f64; 4] {
    let mut db = Db::open(url).unwrap();
    let plan = Plan::from_toml(&plan_text("virtual", n / 2)).unwrap();
    let t0 = Instant::now();
    queue::create_batch(&mut db, &plan, 1).unwrap();
    let create_us = t0.elapsed().as_secs_f64() * 1e6 / n as f64;
    let classes = vec!["virtual".to_string()];
    let abort = Abort::new(AbortCode::OperatorStop, "bench");
    let mut each = Vec::with_capacity(n as usize);
    loop {
        let t = Instant::now();
        let Some(c) = queue::claim(&mut db, "bench", &classes, Duration::from_secs(60)).unwrap()
        else {
            break;
        };
        assert!(queue::finish(&mut db, "bench", &c, Err(&abort), None).unwrap());
        each.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let tenth = (each.len() / 10).max(1);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    [
        create_us,
        mean(&each),
        mean(&each[..tenth]),
        mean(&each[each.len() - tenth..]),
    ]
}

fn main() {
    let seeds: u64 = std::env::var("HILRIG_FLEET_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let trials = 2 * seeds;
    let pg = Cluster::start().unwrap();
    let url = pg.url();
    let tmp = tempfile::tempdir().unwrap();
    let mut rows: Vec<(String, f64)> = Vec::new();
    for board in ["in-process", "virtual"] {
        let plan = tmp.path().join(format!("{board}.toml"));
        std::fs::write(&plan, plan_text(board, seeds)).unwrap();
        let dir = tmp.path().join(format!("rig-{board}"));
        let s = batch::run_batch(BIN, &plan, &[], &dir);
        rows.push((format!("one rig, {board} board, all cores"), s));
    }
    let archive_bytes = dir_bytes(&tmp.path().join("rig-virtual/trials")) as f64 / trials as f64;
    let plan = tmp.path().join("virtual.toml");
    for workers in [1usize, 2, 4] {
        let mut children: Vec<_> = (0..workers)
            .map(|i| {
                Command::new(BIN)
                    .args(["worker", "--catalog", &url, "--board", "virtual"])
                    .args(["--name", &format!("n{workers}-{i}")])
                    .arg("--data-dir")
                    .arg(tmp.path().join(format!("w{workers}-{i}")))
                    .env("RUST_LOG", "warn")
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let s = batch::run_batch(
            BIN,
            &plan,
            &["--on-fleet", "--catalog", &url],
            &tmp.path().join(format!("f{workers}")),
        );
        for c in &mut children {
            let _ = c.kill();
            let _ = c.wait();
        }
        rows.push((format!("fleet, {workers} worker(s), virtual board"), s));
    }
    let [create_us, claim_finish_us, first_us, last_us] = queue_cost(&url, trials);
    let baseline = rows[0].1;
    println!(
        "{trials} trials of 0.3 s (lockstep), {} CPUs",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "{:<44} {:>8} {:>10} {:>14}",
        "run", "wall s", "trials/s", "vs one rig in-process"
    );
    let mut json_rows = Vec::new();
    for (name, s) in &rows {
        let tps = trials as f64 / s;
        println!("{name:<44} {s:>8.1} {tps:>10.1} {:>14.2}", baseline / s);
        json_rows.push(serde_json::json!({
            "run": name, "wall_s": s, "trials_per_s": tps, "speed_vs_one_rig_in_process": baseline / s
        }));
    }
    println!(
        "queue per trial: create {create_us:.0} µs, claim + result {claim_finish_us:.0} µs \
         (first 10 % {first_us:.0} µs, last 10 % {last_us:.0} µs; one connection, nothing flown)"
    );
    println!("archive per trial: {archive_bytes:.0} bytes");
    let json = serde_json::json!({
        "trials": trials,
        "trial_duration_s": 0.3,
        "runs": json_rows,
        "queue_create_us_per_trial": create_us,
        "queue_claim_and_result_us_per_trial": claim_finish_us,
        "queue_claim_and_result_us_first_tenth": first_us,
        "queue_claim_and_result_us_last_tenth": last_us,
        "archive_bytes_per_trial": archive_bytes,
    });
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/fleet.json");
    std::fs::write(&out, serde_json::to_string_pretty(&json).unwrap() + "\n").unwrap();
    println!("wrote {}", out.display());
}
