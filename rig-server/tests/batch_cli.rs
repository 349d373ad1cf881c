//! `rig-server batch` and `rig-server report` end to end, through the real binary: a small batch
//! and its report, and a batch killed with SIGKILL mid-trial and resumed.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use rig_server::batch::BatchStore;
use rig_server::batch::store::INTERRUPTED;
use rig_server::catalog::CatalogStatus;

/// The first 8 bytes of every MCAP file (MCAP spec, "Magic").
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// 2 controllers × 1 scenario × 5 seeds, short trials.
fn plan(extra_base: &str) -> String {
    format!(
        r#"
name = "clf-vs-pid-test"
board = "in-process"
seeds = 5
[base]
sensors = "realistic"
rate_hz = 1000
duration_s = 0.7
{extra_base}
[[controllers]]
controller = "clf"
clf = {{ delta = 0.12 }}
[[controllers]]
controller = "pid"
[[scenarios]]
scenario = "paper-exp1"
"#
    )
}

fn rig() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rig-server"));
    c.env_remove("HILRIG_DATA_DIR").env("RUST_LOG", "warn");
    c
}

fn last_json_line(stdout: &[u8]) -> Value {
    let text = String::from_utf8_lossy(stdout);
    let line = text.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last stdout line {line:?}: {e}"))
}

fn batch_cmd(plan_file: &Path, data: &Path, jobs: u32) -> Command {
    let mut c = rig();
    c.arg("batch")
        .arg(plan_file)
        .arg("--data-dir")
        .arg(data)
        .args(["--jobs", &jobs.to_string(), "--quiet"]);
    c
}

#[test]
fn a_small_batch_runs_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let plan_file = dir.path().join("plan.toml");
    std::fs::write(&plan_file, plan("")).unwrap();
    let data = dir.path().join("data");

    let out = batch_cmd(&plan_file, &data, 2).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let result = last_json_line(&out.stdout);
    assert_eq!(result["trials"], 10);
    assert_eq!(
        result["completed"].as_u64().unwrap() + result["crashed"].as_u64().unwrap(),
        10
    );
    assert_eq!(result["aborted"], 0);
    let batch_id = result["batch_id"].as_str().unwrap().to_string();
    let report_dir = PathBuf::from(result["report_dir"].as_str().unwrap());
    assert_eq!(
        report_dir,
        data.join("batches").join(&batch_id).join("report")
    );

    let report: Value =
        serde_json::from_slice(&std::fs::read(report_dir.join("report.json")).unwrap()).unwrap();
    let trials = report["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 10);
    let mut seeds: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for t in trials {
        seeds
            .entry(t["controller"].as_str().unwrap())
            .or_default()
            .push(t["seed"].as_u64().unwrap());
        // Each trial links to its MCAP, relative to the report.
        let href = t["mcap"].as_str().unwrap();
        let bytes = std::fs::read(report_dir.join(href)).unwrap();
        assert!(bytes.starts_with(MCAP_MAGIC), "{href}");
    }
    assert_eq!(seeds["clf"], [1, 2, 3, 4, 5]);
    assert_eq!(seeds["pid"], [1, 2, 3, 4, 5]);
    let groups = report["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2);
    for g in groups {
        let peak = &g["metrics"][0];
        assert_eq!(peak["metric"], "peak_error_deg");
        assert_eq!(peak["summary"]["n"], 5);
        assert_eq!(peak["summary"]["mean_ci"]["resamples"], 10_000);
    }
    // One pair × nine metrics (six of the truth, three of the board's estimate).
    let comparisons = report["comparisons"].as_array().unwrap();
    assert_eq!(comparisons.len(), 9);
    assert!(
        comparisons
            .iter()
            .any(|c| c["metric"] == "peak_error_est_deg"),
        "the estimate's peak is compared too"
    );
    let peak = &comparisons[0];
    assert_eq!(
        (peak["a"].as_str(), peak["b"].as_str()),
        (Some("clf"), Some("pid"))
    );
    assert!(
        peak["p_holm"].as_f64().unwrap()
            >= peak["comparison"]["mann_whitney"]["p_two_sided"]
                .as_f64()
                .unwrap()
    );
    let sentence = peak["sentence"].as_str().unwrap();
    assert!(
        sentence.contains("peak error") && sentence.contains("in paper-exp1"),
        "{sentence}"
    );

    let html = std::fs::read_to_string(report_dir.join("report.html")).unwrap();
    assert!(
        html.contains("<svg") && !html.contains("<script"),
        "self-contained, no scripts"
    );
    assert!(html.contains(sentence.split(':').next().unwrap()));
    let csv = std::fs::read_to_string(report_dir.join("report.csv")).unwrap();
    assert!(csv.starts_with(
        "section,scenario,metric,controller,controller_b,trial_id,seed,statistic,value\n"
    ));
    assert_eq!(
        csv.lines()
            .filter(|l| l.starts_with("trial,") && l.contains(",status="))
            .count(),
        10
    );

    // `rig-server report` elsewhere: the same numbers (seeded bootstrap), links still resolve.
    let elsewhere = dir.path().join("out");
    let out = rig()
        .args(["report", &batch_id, "--out"])
        .arg(&elsewhere)
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["report.html", "report.json", "report.csv"] {
        assert!(elsewhere.join(f).is_file(), "{f}");
    }
    let again: Value =
        serde_json::from_slice(&std::fs::read(elsewhere.join("report.json")).unwrap()).unwrap();
    assert_eq!(again["comparisons"], report["comparisons"]);
    assert_eq!(again["groups"], report["groups"]);
    let href = again["trials"][0]["mcap"].as_str().unwrap();
    assert!(elsewhere.join(href).is_file(), "{href}");
}

#[test]
fn a_batch_killed_mid_trial_resumes_without_losing_or_repeating_trials() {
    let dir = tempfile::tempdir().unwrap();
    let plan_file = dir.path().join("plan.toml");
    // Real-time pacing makes each trial take its 0.7 s, so the kill lands inside one.
    std::fs::write(&plan_file, plan("timing = \"realtime\"")).unwrap();
    let data = dir.path().join("data");

    let mut child = batch_cmd(&plan_file, &data, 1)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    let (batch_id, victim) = loop {
        assert!(Instant::now() < deadline, "the batch never got going");
        std::thread::sleep(Duration::from_millis(50));
        let Ok(store) = BatchStore::open(&data) else {
            continue;
        };
        let Some(id) = store.batch_ids().unwrap().into_iter().next() else {
            continue;
        };
        let trials = store.trials(&id).unwrap();
        let completed = trials
            .iter()
            .filter(|t| t.status == Some(CatalogStatus::Completed))
            .count();
        let running = trials
            .iter()
            .find(|t| t.status == Some(CatalogStatus::Running));
        if let Some(r) = running
            && completed >= 3
            && r.started_ms
                .is_some_and(|s| rig_server::catalog::now_ms() - s > 150)
            && data
                .join("trials")
                .join(format!("{}.mcap", r.trial_id))
                .exists()
        {
            break (id, r.trial_id.clone());
        }
    };
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let store = BatchStore::open(&data).unwrap();
    let before = store.trials(&batch_id).unwrap();
    let victim_row = before.iter().find(|t| t.trial_id == victim).unwrap();
    assert_eq!(
        victim_row.status,
        Some(CatalogStatus::Running),
        "the kill landed mid-trial"
    );
    let finished_before: Vec<_> = before
        .iter()
        .filter(|t| t.status == Some(CatalogStatus::Completed))
        .map(|t| (t.trial_id.clone(), t.finished_ms))
        .collect();
    assert!(finished_before.len() >= 3);
    drop(store);

    // The same command again: it finds the unfinished batch with this plan and resumes it.
    let out = batch_cmd(&plan_file, &data, 2).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let result = last_json_line(&out.stdout);
    assert_eq!(result["batch_id"], batch_id.as_str());
    assert_eq!(result["trials"], 10);
    assert_eq!(result["completed"], 10);
    assert_eq!(result["aborted"], 0);
    assert_eq!(result["reruns"], 1);
    assert_eq!(result["interrupted"], serde_json::json!([victim]));

    let store = BatchStore::open(&data).unwrap();
    let after = store.trials(&batch_id).unwrap();
    assert_eq!(after.len(), 11, "ten slots, one of them flown twice");
    let mut per_slot: BTreeMap<u32, Vec<_>> = BTreeMap::new();
    for t in &after {
        per_slot.entry(t.slot).or_default().push(t);
    }
    assert_eq!(per_slot.len(), 10);
    for (slot, attempts) in &per_slot {
        let done = attempts
            .iter()
            .filter(|t| t.status == Some(CatalogStatus::Completed))
            .count();
        assert_eq!(done, 1, "slot {slot} completed exactly once: {attempts:?}");
    }
    // Trials finished before the kill are untouched.
    for (id, finished_ms) in &finished_before {
        let t = after.iter().find(|t| &t.trial_id == id).unwrap();
        assert_eq!(t.status, Some(CatalogStatus::Completed));
        assert_eq!(&t.finished_ms, finished_ms, "trial {id} was not run again");
        assert_eq!(per_slot[&t.slot].len(), 1);
    }
    // The interrupted one: aborted, its partial MCAP kept, its slot flown again.
    let v = after.iter().find(|t| t.trial_id == victim).unwrap();
    assert_eq!(v.status, Some(CatalogStatus::Aborted));
    assert_eq!(v.abort_reason.as_deref(), Some(INTERRUPTED));
    assert!(data.join("trials").join(format!("{victim}.mcap")).is_file());
    let retry = per_slot[&v.slot]
        .iter()
        .find(|t| t.trial_id != victim)
        .unwrap();
    assert_eq!(
        (retry.attempt, retry.status),
        (2, Some(CatalogStatus::Completed))
    );

    // The report lists the aborted attempt with a link to its partial file.
    let report: Value = serde_json::from_slice(
        &std::fs::read(Path::new(result["report_dir"].as_str().unwrap()).join("report.json"))
            .unwrap(),
    )
    .unwrap();
    let listed = report["trials"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["trial_id"] == victim.as_str())
        .unwrap();
    assert_eq!(listed["status"], "aborted");
    assert!(listed["mcap"].is_string());
    assert_eq!(report["groups"][0]["metrics"][0]["summary"]["n"], 5);
}
