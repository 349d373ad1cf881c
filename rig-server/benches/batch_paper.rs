//! `rig-server batch paper --seeds 50` as a user runs it (300 trials of 3.5 s in process, their
//! archives, the catalog, the report), against what its trials cost alone in the same run: the
//! same 300 trials flown on every core with nothing recorded, then with their archives
//! (`trial::run`, no catalog, no report). The three alternate three times; the table gives the
//! median trials/s of each and its ratio to the trials alone. Writes `bench/batch_paper.json`.
//!
//! `cargo bench -p hilrig-server --bench batch_paper` (about a minute on two cores).

#![allow(clippy::unwrap_used)] // a bench: a failed unwrap is a failed run

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use rig_catalog::batch::Plan;
use rig_core::config::TrialSpec;
use rig_core::engine::{NullSink, TrialControl, run_trial};
use rig_core::link::InProcessLink;
use rig_host::boards::BoardOptions;

const BIN: &str = env!("CARGO_BIN_EXE_rig-server");

#[path = "common/batch.rs"]
mod batch;
const SEEDS: u64 = 50;
const RUNS: usize = 3;

/// The paper plan's trials, checked as the batch checks them.
fn specs() -> Vec<TrialSpec> {
    Plan::paper(SEEDS)
        .expand()
        .unwrap()
        .into_iter()
        .map(|slot| slot.config.check().unwrap())
        .collect()
}

/// `fly` for every spec, on as many threads as `rig-server batch` uses (one per core); trials/s.
fn on_every_core(specs: &[TrialSpec], fly: impl Fn(usize, &TrialSpec) + Sync) -> f64 {
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = AtomicUsize::new(0);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    fly(i, spec);
                }
            });
        }
    });
    specs.len() as f64 / t0.elapsed().as_secs_f64()
}

fn alone(specs: &[TrialSpec]) -> f64 {
    on_every_core(specs, |_, spec| {
        let mut link = InProcessLink::new(rig_core::link::in_process_info());
        let r = run_trial(spec, &mut link, &TrialControl::default(), &mut NullSink);
        assert_eq!(r.periods, 3_500, "{:?}", r.status);
    })
}

fn archived(specs: &[TrialSpec], dir: &Path) -> f64 {
    let opts = BoardOptions::with_rig_binary(BIN);
    on_every_core(specs, |i, spec| {
        let out = rig_host::trial::run(
            spec,
            &format!("bench-{i}"),
            dir,
            &opts,
            &TrialControl::default(),
            None,
        )
        .unwrap();
        assert_eq!(out.report.periods, 3_500, "{:?}", out.report.status);
    })
}

/// The CLI's batch with its report, in a fresh data directory; trials/s.
fn batch(dir: &Path) -> f64 {
    300.0 / batch::run_batch(BIN, "paper", &["--seeds", &SEEDS.to_string()], dir)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let specs = specs();
    assert_eq!(specs.len(), 300);
    let (mut a, mut r, mut b) = (Vec::new(), Vec::new(), Vec::new());
    for run in 1..=RUNS {
        a.push(alone(&specs));
        let dir = tempfile::tempdir().unwrap();
        r.push(archived(&specs, dir.path()));
        let dir = tempfile::tempdir().unwrap();
        b.push(batch(dir.path()));
        println!(
            "run {run}: trials alone {:.1}/s, with their archives {:.1}/s, the batch {:.1}/s",
            a[run - 1],
            r[run - 1],
            b[run - 1]
        );
    }
    let rows = [
        ("the 300 trials alone, every core, nothing recorded", a),
        ("the same with their archives (trial::run)", r),
        ("`rig-server batch paper --seeds 50`, report included", b),
    ];
    let base = median(rows[0].1.clone());
    println!("| path | trials/s (median of {RUNS}) | runs | ratio to the trials alone |");
    println!("|---|---|---|---|");
    let mut json = Vec::new();
    for (name, runs) in &rows {
        let m = median(runs.clone());
        let list: Vec<String> = runs.iter().map(|x| format!("{x:.1}")).collect();
        println!(
            "| {name} | {m:.1} | {} | {:.2} |",
            list.join(", "),
            m / base
        );
        json.push(serde_json::json!({
            "path": name, "trials_per_s_median": m, "runs": runs, "ratio_to_alone": m / base,
        }));
    }
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bench");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("batch_paper.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "trials": 300, "rows": json })).unwrap(),
    )
    .unwrap();
}
