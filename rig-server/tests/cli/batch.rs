//! `rig-server batch` and `rig-server report` end to end, through the real binary: a small batch
//! and its report, and a batch killed with SIGKILL mid-trial and resumed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use rig_catalog::batch::BatchStore;
use rig_catalog::batch::store::INTERRUPTED;
use rig_catalog::catalog::CatalogStatus;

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
        html.contains("<svg") && html.contains("<script>"),
        "inline figures and the inline sorting script"
    );
    for external in ["<script src", "<link", "<img", "@import", "url("] {
        assert!(!html.contains(external), "self-contained: {external}");
    }
    assert!(html.contains("<section id=summary>"), "the summary");
    assert!(html.contains("<table class='sortable comparisons'>"));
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

    // The catalog named by --catalog (a rig's directory; a fleet's URL takes the same flag), its
    // archives copied next to the report.
    let fetched = dir.path().join("fetched");
    let out = rig()
        .args(["report", &batch_id, "--fetch-archives", "--catalog"])
        .arg(&data)
        .arg("--out")
        .arg(&fetched)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let copied: Value =
        serde_json::from_slice(&std::fs::read(fetched.join("report.json")).unwrap()).unwrap();
    assert_eq!(copied["comparisons"], report["comparisons"]);
    for t in copied["trials"].as_array().unwrap() {
        let id = t["trial_id"].as_str().unwrap();
        assert_eq!(t["mcap"], format!("trials/{id}.mcap"), "{t}");
        assert!(fetched.join("trials").join(format!("{id}.mcap")).is_file());
    }
    // A directory that holds no catalog is refused by name, and nothing is written.
    let nowhere = dir.path().join("no-catalog-here");
    let out = rig()
        .args(["report", &batch_id, "--catalog"])
        .arg(&nowhere)
        .arg("--out")
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--catalog") && err.contains("holds no catalog.sqlite"),
        "{err}"
    );
    assert!(!dir.path().join("never").exists());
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
                .is_some_and(|s| rig_catalog::catalog::now_ms() - s > 150)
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

/// A steady-step log in the RCbenchmark software's format (BOM, trailing commas, `µ` and `·`),
/// from a known rotor and ESC: κ1, κ2 and the PWM law `Pw = a·w + b` at a 2500 µs PWM period.
fn stand_log(kappa1: f64, kappa2: f64, a: f64, b: f64) -> String {
    let mut s = String::from(
        "\u{feff}Time (s),ESC signal (µs),Servo 1 (µs),Servo 2 (µs),Servo 3 (µs),AccX (g),AccY (g),\
         AccZ (g),Torque (N·m),Thrust (gf),Voltage (V),Current (A),Motor Electrical Speed (RPM),\
         Motor Optical Speed (RPM),Electrical Power (W),Mechanical Power (W),Motor Efficiency (%),\
         Propeller Mech. Efficiency (gf/W),Overall Efficiency (gf/W),Vibration (g),App message,\n",
    );
    let mut t = 0.0;
    let mut jitter = 0u32;
    for pulse in (1100..=1900).step_by(50) {
        for _ in 0..3 {
            // A small, deterministic wobble so the fits have residuals.
            jitter = jitter.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            let e = f64::from(jitter >> 16) / 65536.0 - 0.5;
            let duty = 100.0 * f64::from(pulse) / 2500.0;
            let w = (duty - b) / a * (1.0 + 0.002 * e);
            let thrust_gf = kappa1 * w * w / 9.80665 * 1000.0 * (1.0 + 0.004 * e);
            let torque = -kappa2 * w * w * (1.0 - 0.004 * e);
            s.push_str(&format!(
                "{t:.3},{pulse},,,,0.01,0.02,-1.0,{torque:.6e},{thrust_gf:.3},12.1,3.2,{:.1},0,30,20,66,4.1,2.7,0.3,,\n",
                w * 7.0
            ));
            t += 0.7;
        }
    }
    s
}

#[test]
fn a_stand_calibration_becomes_a_profile_that_flies() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("stand.csv");
    std::fs::write(&log, stand_log(6.0e-9, 5.5e-11, 0.0025, 20.0)).unwrap();
    let profile = dir.path().join("bench-quad.toml");
    let out = rig()
        .args(["calibrate", "stand"])
        .arg(&log)
        .args(["--poles", "14", "--pwm-period-us", "2500", "--out"])
        .arg(&profile)
        .arg("--report")
        .arg(dir.path().join("report"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(dir.path().join("report/calibration.html").is_file());
    let text = std::fs::read_to_string(&profile).unwrap();
    let p = rig_core::vehicle::VehicleProfile::from_toml(&text).unwrap();
    let near = |got: Option<f64>, want: f64, tol: f64, what: &str| {
        let got = got.unwrap_or_else(|| panic!("{what} missing from {text}"));
        assert!(
            (got - want).abs() <= tol * want.abs(),
            "{what}: {got} vs {want}"
        );
    };
    near(p.kappa1_n_per_rpm2, 6.0e-9, 0.01, "kappa1");
    near(p.kappa2_nm_per_rpm2, 5.5e-11, 0.01, "kappa2");
    near(p.pwm_slope_pct_per_rpm, 0.0025, 0.01, "pwm slope");
    near(p.pwm_intercept_pct, 20.0, 0.02, "pwm intercept");
    assert!(
        text.contains("stand.csv"),
        "provenance names the log: {text}"
    );

    // The profile flies: the archive records it, and the trial hovers on its numbers.
    let out = rig()
        .args([
            "trial",
            "--board",
            "in-process",
            "--duration-s",
            "0.3",
            "--json",
            "--out",
        ])
        .arg(dir.path().join("trials"))
        .arg("--vehicle")
        .arg(&profile)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = last_json_line(&out.stdout);
    assert_eq!(v["status"], "completed", "{v}");
    let archive = hilrig_archive::read_trial(v["mcap"].as_str().unwrap()).unwrap();
    assert_eq!(
        archive.metadata.extra.get("vehicle").map(String::as_str),
        Some("bench-quad")
    );
    assert!(archive.metadata.config_json.contains("stand.csv"));

    // And a batch: every trial of the plan flies the profile.
    let plan_file = dir.path().join("plan.toml");
    std::fs::write(&plan_file, plan("")).unwrap();
    let data = dir.path().join("data");
    let out = batch_cmd(&plan_file, &data, 2)
        .arg("--vehicle")
        .arg(&profile)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let store = BatchStore::open(&data).unwrap();
    let id = last_json_line(&out.stdout)["batch_id"]
        .as_str()
        .unwrap()
        .to_string();
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 10);
    for t in &trials {
        let row = store.catalog().get(&t.trial_id).unwrap().unwrap();
        let v = row
            .config
            .vehicle
            .as_ref()
            .expect("the trial carries the profile");
        assert_eq!(v.name.as_deref(), Some("bench-quad"));
        assert_eq!(row.status, CatalogStatus::Completed, "{row:?}");
    }

    // A log it cannot read is an error naming the file and the column.
    let bad = dir.path().join("bad.csv");
    std::fs::write(
        &bad,
        "Time (s),ESC signal (µs),Thrust (lb-ish),\n0,1000,1,\n",
    )
    .unwrap();
    let out = rig()
        .args(["calibrate", "stand"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("never.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(msg.contains("bad.csv") && msg.contains("Thrust"), "{msg}");
    assert!(
        !dir.path().join("never.toml").exists(),
        "nothing written on an error"
    );
}

#[test]
fn bifilar_periods_give_j_with_its_uncertainty() {
    let out = rig()
        .args([
            "calibrate",
            "bifilar",
            "--pendulum-mass-kg",
            "0.308",
            "--pendulum-mass-std-kg",
            "0.001",
            "--wire-separation-m",
            "0.2",
            "--wire-length-m",
            "0.8",
            "--period-s",
            "1.0",
            "--axis",
            "z",
            "--timing-std-s",
            "0.01",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = last_json_line(&out.stdout);
    // m g d² T² / (16 π² L) = 0.308 · 9.81 · 0.04 · 1 / (16 π² · 0.8)
    let want = 0.308 * 9.81 * 0.04 / (16.0 * std::f64::consts::PI.powi(2) * 0.8);
    let j = v["jz"]["kg_m2"].as_f64().unwrap();
    assert!((j - want).abs() < 1e-12, "{j} vs {want}");
    let std = v["jz"]["std_kg_m2"].as_f64().unwrap();
    // σ_J/J from σ_m/m and 2 σ_T/T: sqrt((1/308)² + (0.02)²).
    let rel = ((0.001f64 / 0.308).powi(2) + 0.02f64.powi(2)).sqrt();
    assert!((std / j - rel).abs() < 1e-6, "{} vs {rel}", std / j);
}

/// The CLI explains itself: the choices of a flag are listed (and completed), the environment
/// variables a flag reads are shown, and the manual pages come from the same definitions.
#[test]
fn the_cli_lists_its_choices_completes_them_and_writes_its_manual() {
    let bin = env!("CARGO_BIN_EXE_rig-server");
    // Unset, so the help shows the variables' names and not the values this run has.
    let help = Command::new(bin)
        .args(["trial", "--help"])
        .env_remove("HILRIG_QEMU_ELF")
        .env_remove("HILRIG_OUT")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    for want in [
        "[possible values: clf, clf-no-attenuation, pid, board]",
        "[possible values: paper-exp1, paper-exp2, const-torque, random-attitude]",
        "[env: HILRIG_QEMU_ELF=]",
        "[env: HILRIG_OUT=]",
        "--param <NAME=VALUE>",
    ] {
        assert!(
            help.contains(want),
            "`trial --help` lacks {want:?}:\n{help}"
        );
    }
    let wrong = Command::new(bin)
        .args(["trial", "--controller", "lqr"])
        .output()
        .unwrap();
    assert!(!wrong.status.success());
    assert!(
        String::from_utf8_lossy(&wrong.stderr).contains("possible values: clf"),
        "{wrong:?}"
    );
    let bash = Command::new(bin)
        .args(["completions", "bash"])
        .output()
        .unwrap();
    assert!(bash.status.success());
    let bash = String::from_utf8_lossy(&bash.stdout);
    assert!(
        bash.contains("complete -F _rig-server") || bash.contains("_rig__server"),
        "{bash}"
    );
    assert!(bash.contains("clf-no-attenuation") && bash.contains("paper-exp2"));
    let dir = tempfile::tempdir().unwrap();
    let man = Command::new(bin)
        .args(["man", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(man.status.success(), "{man:?}");
    let trial = std::fs::read_to_string(dir.path().join("rig-server-trial.1")).unwrap();
    assert!(
        trial.contains("HILRIG_QEMU_ELF") && trial.contains("paper\\-exp2"),
        "{trial}"
    );
    assert!(dir.path().join("rig-server.1").is_file());
    assert!(
        !dir.path().join("rig-server-board-virtual.1").exists(),
        "hidden commands have no page"
    );
}
