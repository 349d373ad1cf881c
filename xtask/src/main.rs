//! `cargo xtask <task>`: the project's developer tasks, in Rust so they run wherever cargo does.
//!
//! - `test`: provision what the suite needs, check formatting, then build the workspace's tests
//!   (through clippy, warnings denied: see `lint`) while the firmware and the C boards build
//!   beside them; run the tests, then the soak alone, then the browser tests (see
//!   `suite`).
//! - `firmware`: build the STM32 image (hardware and QEMU flavours).
//! - `fuzz [SECONDS]`: build (and optionally run) the protocol decoder's fuzz target.
//! - `sdk-c`: build the C SDK and its two example boards (host program and STM32F405 image).
//! - `container`: build the fleet's worker image with podman and fly trials with it.
//! - `betaflight --src DIR`, `ardupilot --src DIR`: build the stacks' SITL binaries from the
//!   user's source trees, offline, into target/.

#![forbid(unsafe_code)]

mod ardupilot;
mod container;
mod lint;
mod provision;
mod px4;
mod suite;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

const TARGET: &str = "thumbv7em-none-eabihf";
type Result<T = ()> = std::result::Result<T, String>;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let started = Instant::now();
    let result = match args.first().map(String::as_str) {
        Some("test") => suite::test(),
        Some("firmware") => firmware(false).map(|_| ()),
        Some("fuzz") => fuzz(args.get(1).map(String::as_str)),
        Some("sdk-c") => sdk_c().map(|_| ()),
        Some("provision") => provision::provision(),
        Some("container") => container::container(),
        Some("betaflight") => match (args.get(1).map(String::as_str), args.get(2)) {
            (Some("--src"), Some(dir)) => betaflight(Path::new(dir)).map(|_| ()),
            _ => Err("usage: cargo xtask betaflight --src BETAFLIGHT_SOURCE_DIR".into()),
        },
        Some("px4") => match (
            args.get(1).map(String::as_str),
            args.get(2),
            args.get(3),
            args.get(4),
        ) {
            (Some("--src"), Some(dir), None, None) => px4::px4(Path::new(dir), None).map(|_| ()),
            (Some("--src"), Some(dir), Some(v), Some(venv)) if v == "--venv" => {
                px4::px4(Path::new(dir), Some(Path::new(venv))).map(|_| ())
            }
            _ => Err("usage: cargo xtask px4 --src PX4_SOURCE_DIR [--venv PYTHON_VENV]".into()),
        },
        Some("ardupilot") => match (args.get(1).map(String::as_str), args.get(2)) {
            (Some("--src"), Some(dir)) => ardupilot::ardupilot(Path::new(dir)).map(|_| ()),
            _ => Err("usage: cargo xtask ardupilot --src ARDUPILOT_SOURCE_DIR".into()),
        },
        _ => {
            eprintln!(
                "usage: cargo xtask <test | firmware | sdk-c | fuzz [SECONDS] | provision | \
                 betaflight --src DIR | px4 --src DIR [--venv DIR] | ardupilot --src DIR | container>"
            );
            return ExitCode::from(2);
        }
    };
    let secs = started.elapsed().as_secs_f64();
    match result {
        Ok(()) => {
            eprintln!("xtask: done in {:.0} s ({:.1} min)", secs, secs / 60.0);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("xtask: FAILED after {secs:.0} s: {e}");
            ExitCode::FAILURE
        }
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".into())
}

thread_local! {
    /// Where [`run`] sends the output of the commands this thread runs; `None`: the terminal.
    static LOG: std::cell::RefCell<Option<PathBuf>> = const { std::cell::RefCell::new(None) };
}

/// Run a command to completion, echoing it; an error names it. On a thread that has a log
/// ([`LOG`]), the command's output is appended to that file, and an error ends with its tail.
fn run(cmd: &mut Command) -> Result {
    let shown = format!("{cmd:?}").replace('"', "");
    eprintln!("xtask: $ {shown}");
    let log = LOG.with(|l| l.borrow().clone());
    if let Some(path) = &log {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let err = file
            .try_clone()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        cmd.stdout(file).stderr(err);
    }
    let t = Instant::now();
    let status = cmd
        .status()
        .map_err(|e| format!("could not start `{shown}`: {e}"))?;
    eprintln!(
        "xtask:   ({:.0} s: {})",
        t.elapsed().as_secs_f64(),
        brief(cmd)
    );
    if status.success() {
        return Ok(());
    }
    let tail = log.map_or_else(String::new, |path| {
        let text = std::fs::read_to_string(&path).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        let from = lines.len().saturating_sub(40);
        format!(
            "\n--- the last lines of {} ---\n{}",
            path.display(),
            lines[from..].join("\n")
        )
    });
    Err(format!("`{shown}` failed with {status}{tail}"))
}

/// A command as a line names it: its program's file name and first three arguments.
fn brief(cmd: &Command) -> String {
    let program = Path::new(cmd.get_program());
    let name = program.file_name().unwrap_or(program.as_os_str());
    std::iter::once(name)
        .chain(cmd.get_args().take(3))
        .map(|a| a.to_string_lossy())
        .collect::<Vec<_>>()
        .join(" ")
}

fn have(program: &str) -> bool {
    if program == provision::POSTGRES_SERVER {
        let under_lib = std::fs::read_dir("/usr/lib/postgresql").is_ok_and(|dirs| {
            dirs.flatten()
                .any(|d| d.path().join("bin/initdb").is_file())
        });
        return under_lib || have("initdb");
    }
    if program.starts_with('/') {
        return Path::new(program).exists();
    }
    Command::new("sh")
        .args(["-c", &format!("command -v {program}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// The QEMU images a test run flies.
struct Images {
    /// The rig's own (`--board qemu`).
    rig: PathBuf,
    /// The controller template's, its law as the board's own (`--board qemu:ELF`).
    template: PathBuf,
}

/// Build the STM32 image, hardware and QEMU flavours, and the controller template's image for
/// QEMU (a user's controller crate on the firmware library). With `lint`, the image's own crate
/// is compiled through clippy, warnings denied, as the workspace's tests are (`lint`).
///
/// The three builds share one target directory, `target/stm32/build`: they differ in the
/// image's crate alone, so the PAC, `cortex-m` and the rig's crates compile once, not three
/// times. Each image is then copied where it has always been read from, `target/stm32/hw/`,
/// `qemu/` and `template/` (`…/thumbv7em-none-eabihf/release/`), since the shared directory
/// keeps only the last build's binary under its name.
fn firmware(lint: bool) -> Result<Images> {
    let root = root();
    let stm32 = root.join("target/stm32");
    let build_dir = stm32.join("build");
    let built = |name: &str| build_dir.join(format!("{TARGET}/release/{name}"));
    let kept = |flavour: &str, name: &str| stm32.join(format!("{flavour}/{TARGET}/release/{name}"));
    let cargo_in = |dir: PathBuf, lint: bool| -> Result<Command> {
        let mut cmd = if lint {
            lint::linted_cargo(&dir)?
        } else {
            let mut cmd = Command::new(cargo());
            cmd.current_dir(&dir);
            cmd
        };
        cmd.args(["build", "--release", "--locked"])
            .env("CARGO_TARGET_DIR", &build_dir);
        Ok(cmd)
    };
    for (flavour, features) in [("hw", &[][..]), ("qemu", &["--features", "qemu"][..])] {
        run(cargo_in(root.join("firmware/stm32"), lint)?.args(features))?;
        copy_image(&built("firmware-stm32"), &kept(flavour, "firmware-stm32"))?;
    }
    let template = root.join("firmware/examples/controller-template/stm32");
    run(cargo_in(template, false)?.args(["--features", "qemu"]))?;
    copy_image(
        &built("template-stm32"),
        &kept("template", "template-stm32"),
    )?;
    Ok(Images {
        rig: kept("qemu", "firmware-stm32"),
        template: kept("template", "template-stm32"),
    })
}

/// Copy a built image to where it is kept, replacing what was there.
fn copy_image(from: &Path, to: &Path) -> Result {
    if !from.is_file() {
        return Err(format!(
            "the firmware build did not produce {}",
            from.display()
        ));
    }
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    // Written beside its place and renamed over it: a reader never sees half an image.
    let part = to.with_extension("part");
    std::fs::copy(from, &part)
        .map_err(|e| format!("copying {} to {}: {e}", from.display(), part.display()))?;
    std::fs::rename(&part, to).map_err(|e| format!("{}: {e}", to.display()))
}

/// The C SDK's example boards, built.
struct CBoards {
    /// The host board program (`--board exec:`).
    host: PathBuf,
    /// The STM32F405 image (`--board qemu:`).
    stm32: PathBuf,
    /// The host's `libhilrig.a` the host board links (release).
    host_lib: PathBuf,
}

/// Build `libhilrig.a` for the host and for the STM32, and the example boards on each (their
/// Makefiles, with Debian's `cc` and `arm-none-eabi-gcc`), into `target/sdk-c/`.
fn sdk_c() -> Result<CBoards> {
    let root = root();
    // A target directory of its own, so this can build while the workspace's tests do (cargo
    // locks a target directory for the whole of a build); both Makefiles follow the variable.
    let target_dir = root.join("target/sdk-c/cargo");
    run(Command::new(cargo())
        .current_dir(&root)
        .args(["build", "-p", "hilrig-board-sdk", "--release", "--locked"])
        .env("CARGO_TARGET_DIR", &target_dir))?;
    run(Command::new("make")
        .current_dir(root.join("sdk/c/examples/host"))
        .arg("PROFILE=release")
        .env("CARGO_TARGET_DIR", &target_dir))?;
    // Its Makefile builds the library for the target itself. The second build is the one whose
    // `cycles` counts the SDK's instructions per period (for the trial_speed bench).
    let stm32 = root.join("sdk/c/examples/stm32f405");
    run(Command::new("make")
        .current_dir(&stm32)
        .env("CARGO_TARGET_DIR", &target_dir))?;
    run(Command::new("make")
        .current_dir(&stm32)
        .arg("HILRIG_CYCLES_SDK=1")
        .env("CARGO_TARGET_DIR", &target_dir))?;
    let boards = CBoards {
        host_lib: target_dir.join("release/libhilrig.a"),
        host: root.join("target/sdk-c/host/pd_board"),
        stm32: root.join("target/sdk-c/stm32f405/pd_board.elf"),
    };
    for p in [&boards.host, &boards.stm32, &boards.host_lib] {
        if !p.is_file() {
            return Err(format!("the C SDK build did not produce {}", p.display()));
        }
    }
    Ok(boards)
}

fn fuzz(seconds: Option<&str>) -> Result {
    let dir = root().join("protocol/fuzz");
    if !have("cargo-fuzz") {
        run(Command::new(cargo()).args(["install", "cargo-fuzz", "--locked"]))
            .map_err(|e| format!("cargo-fuzz is needed (cargo install cargo-fuzz): {e}"))?;
    }
    run(Command::new("cargo")
        .current_dir(&dir)
        .args(["+nightly", "fuzz", "build", "decoder"]))?;
    if let Some(secs) = seconds {
        run(Command::new("cargo").current_dir(&dir).args([
            "+nightly",
            "fuzz",
            "run",
            "decoder",
            "--",
            &format!("-max_total_time={secs}"),
        ]))?;
    }
    Ok(())
}

/// Where `cargo xtask betaflight` puts Betaflight's SITL binary.
fn betaflight_elf() -> PathBuf {
    root().join("target/betaflight/betaflight_SITL.elf")
}

/// The rate of SITL's virtual gyro, and so of its PID loop, that `cargo xtask betaflight` builds:
/// SITL answers each flight-dynamics packet at its next PID run, and at its default 1 kHz, one
/// run per 1 kHz frame, the answer lands at the phase of two free-running clocks: 52–99 % of
/// periods answered from one trial to the next. At 4 kHz it answers within 250 µs, whatever
/// the phase (99.9 %, docs/betaflight.md). Real boards sample their gyro at 4–8 kHz.
const BETAFLIGHT_GYRO_HZ: u32 = 4000;

/// Build Betaflight's SITL target from a source tree the user supplies (Betaflight is GPL and
/// not part of this repository), with the host's gcc: `make TARGET=SITL`, its source unchanged,
/// its virtual gyro at [`BETAFLIGHT_GYRO_HZ`] through the define its header leaves open. The
/// submodule stamp variable is cleared, so make does not try to update submodules SITL does not
/// use.
fn betaflight(src: &Path) -> Result<PathBuf> {
    if !src.join("Makefile").is_file() || !src.join("src/main").is_dir() {
        return Err(format!(
            "{} is not a Betaflight source tree (no Makefile and src/main); clone \
             https://github.com/betaflight/betaflight and name its directory",
            src.display()
        ));
    }
    for (package, program) in [("make", "make"), ("gcc", "cc")] {
        if !have(program) {
            return Err(format!("{program} is needed (Debian package {package})"));
        }
    }
    let jobs = std::thread::available_parallelism().map_or(1, usize::from);
    run(Command::new("make").current_dir(src).args([
        "TARGET=SITL",
        "AUTOHYDRATE_STAMPS=",
        &format!("EXTRA_FLAGS=-DVIRTUAL_GYRO_SAMPLE_RATE_HZ={BETAFLIGHT_GYRO_HZ}"),
        &format!("-j{jobs}"),
    ]))?;
    let built = src.join("obj/main/betaflight_SITL.elf");
    if !built.is_file() {
        return Err(format!("make succeeded but left no {}", built.display()));
    }
    let out = betaflight_elf();
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    }
    std::fs::copy(&built, &out).map_err(|e| format!("copying to {}: {e}", out.display()))?;
    eprintln!(
        "xtask: Betaflight SITL at {}\nxtask: fly it: rig-server trial --board betaflight:{}",
        out.display(),
        out.display()
    );
    Ok(out)
}
