//! A test that cannot run here (a tool or a board absent) says so: `skipped: TEST: WHY` on
//! stderr and, under `cargo xtask test`, as a line of the file `HILRIG_SKIPS` names, which the
//! suite counts and lists in its summary — a skip is never counted as a pass.

use std::io::Write as _;

/// Record that the running test was skipped, and why.
pub fn skipped(why: &str) {
    let thread = std::thread::current();
    let test = thread.name().unwrap_or("a test");
    eprintln!("skipped: {test}: {why}");
    if let Some(path) = std::env::var_os("HILRIG_SKIPS") {
        // One short line per append: whole, whichever test binary writes it.
        let line = format!("{test}\t{}\n", why.replace(['\n', '\t'], " "));
        let wrote = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .and_then(|mut f| f.write_all(line.as_bytes()));
        assert!(
            wrote.is_ok(),
            "recording a skip in {}: {wrote:?}",
            std::path::Path::new(&path).display()
        );
    }
}
