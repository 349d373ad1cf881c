//! The recorder's files read by the official Python MCAP stack (`mcap` and its protobuf
//! decoder, the descriptor-driven path Foxglove takes): streamed front to back with every
//! chunk's and the data section's checksum checked, opened through the summary with the
//! summary's checksum checked, and every message index followed to its message
//! (`scripts/check_with_python.py`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use hilrig_archive::RecorderOptions;

/// The virtual environment's Python: `HILRIG_MCAP_PYTHON`, or where `cargo xtask provision`
/// puts it.
fn python() -> PathBuf {
    let exe = std::env::var_os("HILRIG_MCAP_PYTHON").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/mcap-python/bin/python"),
        PathBuf::from,
    );
    assert!(
        exe.exists(),
        "Python's MCAP reader is not installed at {} (run `cargo xtask provision`, or set \
         HILRIG_MCAP_PYTHON to a Python with mcap and mcap-protobuf-support)",
        exe.display()
    );
    exe
}

fn check(file: &Path) -> Output {
    Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/check_with_python.py"))
        .arg(file)
        .output()
        .expect("run the Python check")
}

#[test]
fn pythons_mcap_reader_reads_every_message_with_every_checksum_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    // Several chunks, and metadata among them (the recorder's own and one sent mid-trial).
    let options = RecorderOptions {
        chunk_size_bytes: 64 * 1024,
        flush_interval: Duration::from_secs(60),
        ..RecorderOptions::default()
    };
    let summary = crate::common::write_trial(&path, 3_000, &options);
    assert!(summary.chunks >= 10, "{summary:?}");

    let out = check(&path);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let counts: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default()).unwrap();
    assert_eq!(counts["messages"], summary.messages, "{counts}");
    assert_eq!(counts["streamed_messages"], summary.messages, "{counts}");
    // Every message is reached through its chunk's message index, at its log time.
    assert_eq!(counts["indexed_messages"], summary.messages, "{counts}");
    assert_eq!(counts["chunks"], summary.chunks, "{counts}");
    // The rig's seven channels and Foxglove's three.
    assert_eq!(counts["channels"], 10, "{counts}");
    assert_eq!(
        counts["metadata"],
        serde_json::json!(["hilrig.summary", "hilrig.trial"])
    );
    // 1 kHz: the index finds exactly a thousand /imu messages in the first second.
    assert_eq!(counts["imu_in_first_second"], 1_000, "{counts}");

    // The check can fail: one byte changed inside a chunk is a checksum error.
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x55;
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let out = check(&bad);
    assert!(!out.status.success(), "a damaged file passed");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("CRCValidationError"), "{stderr}");
}
