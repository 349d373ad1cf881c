//! The C SDK's example boards (sdk/c/examples): one controller written in C, built as a host
//! program flown over `--board exec:` and as an STM32F405 image flown over `--board qemu:ELF`.
//! Both complete the paper's Experiment 2 with a bounded error and fly the same trajectory.
//! `cargo xtask test` builds them (`cargo xtask sdk-c`) and names them in `HILRIG_C_BOARD` and
//! `HILRIG_C_STM32_ELF`; without them these tests fail, naming the command that builds them.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::path::PathBuf;

use rig_core::config::TrialConfig;
use rig_core::engine::{TrialControl, TrialReport, TrialStatus};
use rig_host::boards::BoardOptions;

fn built(var: &str, default: &str) -> PathBuf {
    let path = std::env::var_os(var).map_or_else(
        || {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("..")
                .join(default)
        },
        PathBuf::from,
    );
    assert!(
        path.is_file(),
        "{} is missing: build it with `cargo xtask sdk-c` (or name it in {var})",
        path.display()
    );
    path
}

fn fly(board: String, estimator: &str) -> TrialReport {
    let spec = TrialConfig {
        board: Some(board),
        // The example offers its own law only.
        controller: Some("board".into()),
        scenario: Some("paper-exp2".into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        estimator: Some(estimator.parse().unwrap()),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"));
    rig_host::trial::run(
        &spec,
        &rig_host::trial::new_trial_id(),
        dir.path(),
        &opts,
        &TrialControl::default(),
        None,
    )
    .unwrap()
    .report
}

#[test]
fn the_c_board_flies_experiment_2_as_a_host_program_and_as_an_stm32_image_alike() {
    let host = built("HILRIG_C_BOARD", "target/sdk-c/host/pd_board");
    let elf = built("HILRIG_C_STM32_ELF", "target/sdk-c/stm32f405/pd_board.elf");
    for estimator in ["madgwick", "truth"] {
        let on_host = fly(format!("exec:{}", host.display()), estimator);
        let on_stm32 = fly(format!("qemu:{}", elf.display()), estimator);
        for (name, r) in [("exec", &on_host), ("qemu", &on_stm32)] {
            assert_eq!(
                r.status,
                TrialStatus::Completed,
                "{name} {estimator}: {r:?}"
            );
            assert_eq!(r.periods, 3500, "{name}");
            assert_eq!(r.frames_received, r.periods, "{name}: one answer a period");
            assert_eq!(r.rx_bad_frames, 0, "{name}");
            assert!(!r.crashed, "{name}");
            // A PD law without disturbance attenuation: a few degrees under the paper's
            // 0.1 N·m step, recovered within half a second.
            assert!(
                r.peak_error_deg > 0.5 && r.peak_error_deg < 6.0,
                "{name} {estimator}: peak {}°",
                r.peak_error_deg
            );
            assert!(
                r.settle_time_s.is_some_and(|s| s < 0.5),
                "{name} {estimator}: {r:?}"
            );
        }
        assert_eq!(on_stm32.hello.unwrap().board.name(), "qemu");
        // The same C on x86-64 and on the Cortex-M4F, lockstep on the same seed.
        assert!(
            (on_host.peak_error_deg - on_stm32.peak_error_deg).abs() < 1e-3
                && (on_host.rms_error_deg - on_stm32.rms_error_deg).abs() < 1e-3,
            "{estimator}: host {} / {} °, stm32 {} / {} °",
            on_host.peak_error_deg,
            on_host.rms_error_deg,
            on_stm32.peak_error_deg,
            on_stm32.rms_error_deg
        );
    }
}

/// A batch compares the C board with the paper's controllers: its entry names its own board, the
/// others fly on the plan's, and the report groups, summarises and compares them by label.
#[test]
fn a_batch_compares_the_c_board_with_the_papers_controllers() {
    let host = built("HILRIG_C_BOARD", "target/sdk-c/host/pd_board");
    let dir = tempfile::tempdir().unwrap();
    let plan = format!(
        r#"
name = "c-pd-vs-paper"
board = "in-process"
seeds = 3
[base]
sensors = "realistic"
duration_s = 1.5
[[controllers]]
controller = "clf"
[[controllers]]
name = "C PD (exec)"
controller = "board"
board = "exec:{}"
[[scenarios]]
scenario = "paper-exp2"
"#,
        host.display()
    );
    let plan_file = dir.path().join("plan.toml");
    std::fs::write(&plan_file, plan).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .arg("batch")
        .arg(&plan_file)
        .arg("--data-dir")
        .arg(dir.path().join("data"))
        .arg("--quiet")
        .env_remove("HILRIG_DATA_DIR")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("in-process, exec:"),
        "the batch names both boards: {stderr}"
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let result: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(result["trials"], 6, "{result}");
    assert_eq!(result["aborted"], 0, "{result}");
    let report_dir = std::path::PathBuf::from(result["report_dir"].as_str().unwrap());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(report_dir.join("report.json")).unwrap()).unwrap();
    let labels: Vec<&str> = report["groups"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["controller"].as_str().unwrap())
        .collect();
    assert_eq!(labels, ["clf", "C PD (exec)"], "{}", report["groups"]);
    let peak = &report["comparisons"][0];
    assert_eq!(peak["metric"], "peak_error_deg");
    assert_eq!(
        (peak["a"].as_str(), peak["b"].as_str()),
        (Some("clf"), Some("C PD (exec)"))
    );
    // The CLF with disturbance attenuation holds the paper's step better than a plain PD law:
    // seed by seed, not only on average.
    let mut peaks: std::collections::BTreeMap<(u64, String), f64> = Default::default();
    for t in report["trials"].as_array().unwrap() {
        peaks.insert(
            (
                t["seed"].as_u64().unwrap(),
                t["controller"].as_str().unwrap().to_string(),
            ),
            t["metrics"]["peak_error_deg"].as_f64().unwrap(),
        );
    }
    for seed in 1..=3 {
        let clf = peaks[&(seed, "clf".to_string())];
        let pd = peaks[&(seed, "C PD (exec)".to_string())];
        assert!(clf < pd, "seed {seed}: clf {clf}°, C PD {pd}°");
    }
}
