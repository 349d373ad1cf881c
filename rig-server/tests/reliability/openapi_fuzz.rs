//! Every operation of the served OpenAPI document, run by schemathesis (from PyPI; `cargo xtask
//! provision` installs it under `target/schemathesis`) with input it generates from the
//! document — boundary values and random bodies, valid and not — against a real `rig-server
//! serve`: no answer may be a 5xx, every answer must be one the document lists (status, media
//! type, schema), and the server must still be up and answering at the end.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use super::kill::{RigServer, http};

/// The schemathesis CLI: `HILRIG_SCHEMATHESIS`, or where `cargo xtask provision` puts it.
fn schemathesis() -> PathBuf {
    if let Some(p) = std::env::var_os("HILRIG_SCHEMATHESIS") {
        return PathBuf::from(p);
    }
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/schemathesis/bin/st")
}

#[test]
fn every_operation_of_the_openapi_document_survives_generated_input_without_a_5xx() {
    let st = schemathesis();
    assert!(
        st.exists(),
        "schemathesis is not installed at {} (run `cargo xtask provision`, or set \
         HILRIG_SCHEMATHESIS to its `st`)",
        st.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("server.log");
    let rig = RigServer::start(&dir.path().join("data"), &[], &log);
    let url = format!("http://{}/api/openapi.json", rig.addr);
    let t = Instant::now();
    let out = Command::new(&st)
        .args(["run", &url])
        // No 5xx; and every answer is one the document lists, of its media type and schema.
        .args([
            "--checks",
            "not_a_server_error,status_code_conformance,content_type_conformance,\
             response_schema_conformance",
        ])
        .args(["--phases", "examples,coverage,fuzzing"])
        .args(["--max-examples", "60"])
        .args(["--workers", "2"])
        .args(["--request-timeout", "30"])
        .args(["--suppress-health-check", "all"])
        .args(["--seed", "1"])
        .arg("--no-color")
        .current_dir(dir.path())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!(
        "schemathesis: {:.0} s; the end of its output:\n{}",
        t.elapsed().as_secs_f64(),
        tail(&text, 25)
    );
    assert!(
        out.status.success(),
        "schemathesis found a server error (or could not run): {}\n{}\n{}",
        out.status,
        tail(&text, 120),
        rig.log_tail()
    );
    // It tested something: every operation of the document, and a good many cases.
    let count = |label: &str| -> Option<(u32, u32)> {
        let line = text.lines().find(|l| l.trim_start().starts_with(label))?;
        let (a, b) = line.split_once(':')?.1.trim().split_once('/')?;
        Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
    };
    let selected = count("Selected:");
    let tested = text
        .lines()
        .find_map(|l| l.trim_start().strip_prefix("Tested:"))
        .and_then(|n| n.trim().parse::<u32>().ok());
    let cases = text
        .lines()
        .find_map(|l| l.trim_start().split_once(" generated, "))
        .and_then(|(n, _)| n.trim().parse::<u32>().ok());
    assert!(
        matches!(selected, Some((a, b)) if a == b && a >= 19)
            && tested == selected.map(|s| s.0)
            && cases.is_some_and(|n| n >= 2000),
        "not every operation was tested, or too few cases (selected {selected:?}, tested \
         {tested:?}, cases {cases:?}):\n{}",
        tail(&text, 40)
    );
    let (status, _) = http(rig.addr, "GET", "/api/board", None).unwrap();
    assert_eq!(status, 200, "the server is not answering after the run");
}

fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}
