//! `rig-server batch` flown to its end, for the benches that time it.

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

/// `BIN batch PLAN ARGS --data-dir DIR --out DIR/report --quiet` to the end; its wall time in
/// seconds. Every trial of the batch must have completed.
pub fn run_batch(bin: &str, plan: impl AsRef<OsStr>, args: &[&str], data_dir: &Path) -> f64 {
    let t0 = Instant::now();
    let out = Command::new(bin)
        .arg("batch")
        .arg(plan)
        .args(args)
        .arg("--data-dir")
        .arg(data_dir)
        .arg("--out")
        .arg(data_dir.join("report"))
        .arg("--quiet")
        .env("RUST_LOG", "warn")
        .stderr(Stdio::null())
        .output()
        .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    let line = String::from_utf8_lossy(&out.stdout)
        .lines()
        .last()
        .unwrap_or("")
        .to_string();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["completed"], v["trials"], "{line}");
    secs
}
