//! `cargo xtask test`: the whole suite, as CI runs it.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::provision::{provision_system, python_tools};
use crate::{
    CBoards, Images, LOG, Result, betaflight_elf, cargo, firmware, have, lint, root, run, sdk_c,
};

/// What the tests fly that the workspace's test build does not make: the firmware images and
/// the C SDK's boards.
pub(crate) struct Boards {
    images: Images,
    c_boards: CBoards,
}

/// The firmware's lints and images, the C SDK's boards, and the published crates' dry run.
/// These are mostly one crate or one C file at a time, which alone would leave a core idle, so
/// they run beside the workspace's test build; their output goes to `target/xtask-boards.log`.
pub(crate) fn boards(root: &Path) -> Result<Boards> {
    let log = root.join("target/xtask-boards.log");
    std::fs::create_dir_all(root.join("target")).map_err(|e| format!("target/: {e}"))?;
    std::fs::write(&log, "").map_err(|e| format!("{}: {e}", log.display()))?;
    LOG.with(|l| *l.borrow_mut() = Some(log));
    lint::lint_targets(root)?;
    let images = firmware(true)?;
    let c_boards = sdk_c()?;
    // The crates a user's Rust firmware depends on by version package and build as published.
    let verify_dir = forget_packaged_sources(root)?;
    run(Command::new(cargo())
        .current_dir(root)
        .args([
            "publish",
            "--dry-run",
            "--allow-dirty",
            "--locked",
            "-p",
            "hilrig-protocol",
            "-p",
            "hilrig-firmware-core",
            "-p",
            "hilrig-board-sdk",
        ])
        .env("CARGO_TARGET_DIR", &verify_dir))?;
    Ok(Boards { images, c_boards })
}

pub(crate) fn test() -> Result {
    provision_system()?;
    // PyPI's downloads wait on the network, not the CPU: they go on while the firmware and the
    // workspace compile, and the tests wait for them.
    let python = std::thread::spawn(python_tools);
    let root = root();
    lint::fmt(&root)?;
    let boards = {
        let root = root.clone();
        std::thread::spawn(move || boards(&root))
    };
    // The workspace is linted by its test build, warnings denied; then every target clippy
    // would check is built, so a lint in a bench or an example fails here too.
    let built = run(lint::linted_cargo(&root)?.args([
        "test",
        "--workspace",
        "--all-targets",
        "--locked",
        "--no-run",
    ]));
    let boards = boards
        .join()
        .map_err(|_| "building the firmware and the C boards panicked")?;
    built?;
    // The API docs build with every intra-doc link resolved, so a renamed item cannot leave
    // a doc pointing at nothing, and none points from a public item's doc to a private one
    // (which the built docs cannot show).
    run(Command::new(cargo())
        .current_dir(&root)
        .args(["doc", "--workspace", "--no-deps", "--locked"])
        .env(
            "RUSTDOCFLAGS",
            "-D rustdoc::broken_intra_doc_links -D rustdoc::private_intra_doc_links",
        ))?;
    let Boards { images, c_boards } = boards?;
    let python = python
        .join()
        .map_err(|_| "installing the test programs from PyPI panicked")??;
    let mut tests = lint::linted_cargo(&root)?;
    stack_binaries(&mut tests);
    // A test that cannot run here writes why into this file; the summary below counts them.
    let skips = target_dir(&root).join("test-skips.txt");
    let _ = std::fs::remove_file(&skips);
    tests
        .env("HILRIG_SKIPS", &skips)
        .env("HILRIG_SCHEMATHESIS", &python.schemathesis)
        .env("HILRIG_S3_SERVER", &python.moto_server)
        .env("HILRIG_KUBERNETES_VALIDATE", &python.kubernetes_validate)
        .env("HILRIG_MCAP_PYTHON", &python.mcap_python)
        .env("HILRIG_QEMU_ELF", &images.rig)
        .env("HILRIG_TEMPLATE_STM32_ELF", &images.template)
        .env("HILRIG_C_BOARD", &c_boards.host)
        .env("HILRIG_C_SDK_LIB", &c_boards.host_lib)
        .env("HILRIG_C_STM32_ELF", &c_boards.stm32);
    // One test binary at a time, as cargo runs them. Two at once (the reliability and fleet
    // targets beside the rest) saved ~30 s of ~170 on 2 cores, but starved QEMU long enough
    // (over the 200 ms lockstep reply timeout) to cost a period of a trial compared bit for
    // bit: the suite's timing tests want the machine as cargo leaves it.
    run(tests.args(["test", "--workspace", "--locked"]))?;
    // The soak judges real-time deadlines: it runs alone, once everything else is done. It is
    // selected from the whole workspace, not with `-p hilrig-server`: a single package resolves its
    // dependencies' features differently, and cargo would build them all a second time.
    run(lint::linted_cargo(&root)?.args([
        "test",
        "--workspace",
        "--locked",
        "--test",
        "reliability",
        "soak",
        "--",
        "--ignored",
        "--test-threads=1",
    ]))?;
    browser(&root)?;
    say_skips(&skips);
    Ok(())
}

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
}

/// The tests that said they were skipped (cargo counted them as passed): how many, and why.
fn say_skips(skips: &Path) {
    let text = std::fs::read_to_string(skips).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    eprintln!(
        "xtask: {} test(s) skipped (counted by cargo as passed, here as skipped){}",
        lines.len(),
        if lines.is_empty() { "" } else { ":" }
    );
    for l in lines {
        let (test, why) = l.split_once('\t').unwrap_or((l, ""));
        eprintln!("  skipped: {test}: {why}");
    }
}

/// `cargo publish --dry-run` verifies each crate against the others through a local overlay
/// registry. Cargo takes registry crates to be immutable: it unpacks the overlay's crates under
/// `$CARGO_HOME/registry/src` once, and reuses what it compiled of them from the target
/// directory without looking at their sources again, so a second dry run (same names, same
/// versions) would build against the first run's code. So: our crates' unpacked copies are
/// removed (crates.io's own directory holds none of them), and the dry run gets a target
/// directory of its own, emptied first, which this returns.
pub(crate) fn forget_packaged_sources(root: &Path) -> Result<PathBuf> {
    let verify_dir = target_dir(root).join("publish-dry-run");
    if verify_dir.exists() {
        std::fs::remove_dir_all(&verify_dir)
            .map_err(|e| format!("removing {}: {e}", verify_dir.display()))?;
    }
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .ok_or("neither CARGO_HOME nor HOME is set")?;
    let Ok(registries) = std::fs::read_dir(home.join("registry/src")) else {
        return Ok(verify_dir);
    };
    for registry in registries.flatten() {
        let Ok(crates) = std::fs::read_dir(registry.path()) else {
            continue;
        };
        for krate in crates.flatten() {
            let name = krate.file_name().to_string_lossy().into_owned();
            if [
                "hilrig-protocol-",
                "hilrig-firmware-core-",
                "hilrig-board-sdk-",
            ]
            .iter()
            .any(|p| name.starts_with(p))
            {
                std::fs::remove_dir_all(krate.path())
                    .map_err(|e| format!("removing {}: {e}", krate.path().display()))?;
            }
        }
    }
    Ok(verify_dir)
}

/// The dashboard in headless Chromium, driven by playwright-core, a trial's archive and a live
/// trial opened in Foxglove Studio with the shipped layout, and Foxglove live joined by the
/// protocol's own client library (tests/browser). Uses the rig-server binary the
/// integration tests just built.
pub(crate) fn browser(root: &Path) -> Result {
    for program in ["node", "npm"] {
        if !have(program) {
            return Err(format!(
                "the browser tests need {program} (Node.js 18 or newer with npm) on PATH"
            ));
        }
    }
    let target = target_dir(root);
    let bin = target.join("debug/rig-server");
    if !bin.is_file() {
        return Err(format!("{} was not built by the test run", bin.display()));
    }
    let dir = root.join("tests/browser");
    run(Command::new("npm").current_dir(&dir).args([
        "ci",
        "--no-audit",
        "--no-fund",
        "--loglevel=error",
    ]))
    .map_err(|e| format!("installing playwright-core from npm: {e}"))?;
    run(Command::new("node")
        .current_dir(&dir)
        .args([
            "--test",
            "--test-concurrency=1",
            "dashboard.test.mjs",
            "foxglove.test.mjs",
            "report.test.mjs",
            "foxglove_live.test.mjs",
        ])
        .env("HILRIG_BIN", &bin)
        .env("HILRIG_ARTIFACTS", target.join("browser-artifacts")))
}

/// SITL binaries built here earlier (`cargo xtask betaflight`, `px4`, `ardupilot`) fly the
/// stacks' tests; without them those tests say they were skipped.
fn stack_binaries(tests: &mut Command) {
    let sitl = betaflight_elf();
    if std::env::var_os("HILRIG_BETAFLIGHT_ELF").is_none() && sitl.is_file() {
        eprintln!("xtask: Betaflight tests fly {}", sitl.display());
        tests.env("HILRIG_BETAFLIGHT_ELF", &sitl);
    }
    let px4 = crate::px4::px4_bin();
    if std::env::var_os("HILRIG_PX4_BIN").is_none() && px4.is_file() {
        eprintln!("xtask: PX4 tests fly {}", px4.display());
        tests.env("HILRIG_PX4_BIN", &px4);
    }
    let arducopter = crate::ardupilot::arducopter_bin();
    if std::env::var_os("HILRIG_ARDUPILOT_BIN").is_none() && arducopter.is_file() {
        eprintln!("xtask: ArduPilot tests fly {}", arducopter.display());
        tests.env("HILRIG_ARDUPILOT_BIN", &arducopter);
    }
}
