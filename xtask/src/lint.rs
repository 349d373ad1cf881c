//! `cargo fmt --check` and clippy with warnings denied.
//!
//! The workspace is linted *as it is built for its tests*: the test build runs each workspace
//! crate through `clippy-driver`, exactly as `cargo clippy` runs its check (cargo's
//! `RUSTC_WORKSPACE_WRAPPER`, clippy's `CLIPPY_ARGS`), but with code generation. `cargo clippy`
//! followed by `cargo test` compiled every dependency twice, once as metadata for the lints and
//! once as code for the tests; this way each is compiled once. The targets are the same as
//! `cargo clippy --workspace --all-targets`: libraries, binaries, tests, examples and benches.
//! Dependencies are never linted (cargo caps their lints), so their builds are shared with a
//! plain `cargo test`; only the workspace's own crates are compiled again by one.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{Result, TARGET, cargo, run};

/// The separator cargo-clippy puts after each of the arguments it hands to clippy-driver.
const CLIPPY_ARG_END: &str = "__CLIPPY_HACKERY__";

/// `clippy-driver` of the toolchain that runs this cargo.
fn clippy_driver() -> Result<PathBuf> {
    let cargo = cargo();
    let beside = Path::new(&cargo).with_file_name("clippy-driver");
    if beside.is_file() {
        return Ok(beside);
    }
    // `cargo` found on PATH (a rustup proxy): ask rustup for the real one.
    let out = Command::new("rustup")
        .args(["which", "clippy-driver"])
        .output()
        .map_err(|e| format!("finding clippy-driver (`rustup which clippy-driver`): {e}"))?;
    let path = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    if out.status.success() && path.is_file() {
        Ok(path)
    } else {
        Err(format!(
            "clippy-driver not found beside {cargo} nor by rustup; install it with \
             `rustup component add clippy`"
        ))
    }
}

/// `cargo` in `root` with the workspace's crates compiled by clippy-driver, warnings denied:
/// for its test build and its test runs, which fail on any warning of rustc or clippy, as
/// `cargo clippy -- -D warnings` does.
pub fn linted_cargo(root: &Path) -> Result<Command> {
    let mut cmd = Command::new(cargo());
    cmd.current_dir(root)
        .env("RUSTC_WORKSPACE_WRAPPER", clippy_driver()?)
        .env(
            "CLIPPY_ARGS",
            format!("-D{CLIPPY_ARG_END}warnings{CLIPPY_ARG_END}"),
        );
    Ok(cmd)
}

/// `cargo fmt --check` of everything: the first step of a test run, seconds long.
pub fn fmt(root: &Path) -> Result {
    run(Command::new(cargo())
        .current_dir(root)
        .args(["fmt", "--all", "--check"]))?;
    for dir in [
        "firmware/stm32",
        "firmware/examples/controller-template/stm32",
    ] {
        run(Command::new(cargo())
            .current_dir(root.join(dir))
            .args(["fmt", "--check"]))?;
    }
    Ok(())
}

/// Clippy, warnings denied, of the crates whose target-only code is linted for the target:
/// firmware-core's (its one `unsafe` block is ARM-only) and the C SDK's panic handler, which
/// exists only there. The workspace itself is linted by its test build and the STM32 image by
/// its own ([`linted_cargo`] both).
pub fn lint_targets(root: &Path) -> Result {
    // Their own target directory: cargo locks one for the whole of a build, and this runs
    // beside the workspace's test build.
    for package in ["hilrig-firmware-core", "hilrig-board-sdk"] {
        run(Command::new(cargo())
            .current_dir(root)
            .args([
                "clippy", "-p", package, "--target", TARGET, "--locked", "--", "-D", "warnings",
            ])
            .env("CARGO_TARGET_DIR", root.join("target/stm32/lint")))?;
    }
    Ok(())
}
