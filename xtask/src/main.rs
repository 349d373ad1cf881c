//! `cargo xtask <task>`: the project's developer tasks, in Rust so they run wherever cargo does.
//!
//! - `test`: provision what the suite needs, then fmt check, firmware build, host tests (built
//!   through clippy, warnings denied: see `lint`).
//! - `firmware`: build the STM32 image (hardware and QEMU flavours).
//! - `fuzz [SECONDS]`: build (and optionally run) the protocol decoder's fuzz target.
//! - `sdk-c`: build the C SDK and its two example boards (host program and STM32F405 image).
//! - `container`: build the fleet's worker image with podman and fly trials with it.

#![forbid(unsafe_code)]

mod container;
mod lint;

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

const TARGET: &str = "thumbv7em-none-eabihf";
/// Debian packages the suite needs and what each one provides: a program on `PATH`, or (an
/// absolute path) a file.
const DEBIAN_PACKAGES: &[(&str, &str)] = &[
    ("qemu-system-arm", "qemu-system-arm"),
    ("chromium", "chromium"),
    ("gcc-arm-none-eabi", "arm-none-eabi-gcc"),
    // The C library of the STM32 C board (`math.h`); only a Recommends of the compiler.
    (
        "libnewlib-arm-none-eabi",
        "/usr/lib/arm-none-eabi/include/math.h",
    ),
    ("make", "make"),
    ("gcc", "cc"),
    // The fleet's tests start a throwaway PostgreSQL (initdb, pg_ctl), which Debian keeps
    // under /usr/lib/postgresql/VERSION/bin rather than on PATH.
    ("postgresql", POSTGRES_SERVER),
    // `systemd-analyze verify` checks the bench worker's unit (tests/tests/deploy.rs).
    ("systemd", "/usr/bin/systemd-analyze"),
];

/// Stands for "PostgreSQL's initdb, on PATH or under /usr/lib/postgresql/*/bin" in
/// [`DEBIAN_PACKAGES`].
const POSTGRES_SERVER: &str = "@initdb";

type Result<T = ()> = std::result::Result<T, String>;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let started = Instant::now();
    let result = match args.first().map(String::as_str) {
        Some("test") => test(),
        Some("firmware") => firmware().map(|_| ()),
        Some("fuzz") => fuzz(args.get(1).map(String::as_str)),
        Some("sdk-c") => sdk_c().map(|_| ()),
        Some("provision") => provision(),
        Some("container") => container::container(),
        Some("betaflight") => match (args.get(1).map(String::as_str), args.get(2)) {
            (Some("--src"), Some(dir)) => betaflight(Path::new(dir)).map(|_| ()),
            _ => Err("usage: cargo xtask betaflight --src BETAFLIGHT_SOURCE_DIR".into()),
        },
        _ => {
            eprintln!(
                "usage: cargo xtask <test | firmware | sdk-c | fuzz [SECONDS] | provision | \
                 betaflight --src DIR | container>"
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
    if program == POSTGRES_SERVER {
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

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Install what the suite needs where we can; name what is missing where we cannot.
fn provision() -> Result {
    provision_system()?;
    python_tools()?;
    Ok(())
}

/// The STM32 target and the Debian packages.
fn provision_system() -> Result {
    let installed = Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map_err(|e| format!("rustup is needed to add the {TARGET} target: {e}"))?;
    if !String::from_utf8_lossy(&installed.stdout).contains(TARGET) {
        run(Command::new("rustup").args(["target", "add", TARGET])).map_err(|e| {
            format!("the Rust target {TARGET} is missing and could not be added: {e}")
        })?;
    }
    apt_install(DEBIAN_PACKAGES)
}

/// The test programs from PyPI, each in its virtual environment under `target/`.
struct PythonTools {
    schemathesis: PathBuf,
    moto_server: PathBuf,
    kubernetes_validate: PathBuf,
}

fn python_tools() -> Result<PythonTools> {
    Ok(PythonTools {
        schemathesis: schemathesis()?,
        moto_server: moto_server()?,
        kubernetes_validate: kubernetes_validate()?,
    })
}

/// Install, from Debian's packages, those of `packages` (package, the program that shows it is
/// there) that are missing; without root, name them.
fn apt_install(packages: &[(&str, &str)]) -> Result {
    let missing: Vec<&str> = packages
        .iter()
        .filter(|(_, program)| !have(program))
        .map(|(package, _)| *package)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    if !is_root() || !have("apt-get") {
        return Err(format!(
            "missing programs from the Debian packages {}; install them (apt-get install {}) \
             or run as root so xtask can",
            missing.join(", "),
            missing.join(" ")
        ));
    }
    run(Command::new("apt-get").args(["update", "-qq"]))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-qq", "--no-install-recommends"])
        .args(&missing)
        .env("DEBIAN_FRONTEND", "noninteractive"))
    .map_err(|e| format!("could not install {}: {e}", missing.join(", ")))
}

/// The schemathesis version the API fuzz test runs (PyPI).
const SCHEMATHESIS: &str = "schemathesis==4.32.5";

/// schemathesis in a virtual environment of its own under `target/`: the API fuzz test
/// (`rig-server/tests/reliability/openapi_fuzz.rs`) runs its `st` on the served OpenAPI document.
fn schemathesis() -> Result<PathBuf> {
    python_tool("schemathesis", SCHEMATHESIS, "st")
}

/// The S3-compatible server the fleet's archive tests start (moto's server mode, PyPI).
const MOTO: &str = "moto[server]==5.1.22";

/// moto's S3-compatible server in a virtual environment of its own under `target/`: the fleet's
/// archive tests (`rig-server/tests/fleet.rs`) start its `moto_server` on a loopback port.
fn moto_server() -> Result<PathBuf> {
    python_tool("moto", MOTO, "moto_server")
}

/// The Kubernetes manifests' validator, with the API's schemas (PyPI).
const KUBERNETES_VALIDATE: &str = "kubernetes-validate==1.37.0";

/// kubernetes-validate in a virtual environment of its own under `target/`: the deployment test
/// (`tests/tests/deploy.rs`) runs it on `deploy/k8s/`.
fn kubernetes_validate() -> Result<PathBuf> {
    python_tool(
        "kubernetes-validate",
        KUBERNETES_VALIDATE,
        "kubernetes-validate",
    )
}

/// `spec` from PyPI in `target/NAME` (made again when the pin changes); the path of its `bin`.
fn python_tool(name: &str, spec: &str, bin: &str) -> Result<PathBuf> {
    let venv = root().join("target").join(name);
    let exe = venv.join("bin").join(bin);
    let pinned = venv.join("pinned");
    if exe.is_file() && std::fs::read_to_string(&pinned).is_ok_and(|p| p == spec) {
        return Ok(exe);
    }
    let python = ["python3", "python"]
        .into_iter()
        .find(|p| have(p))
        .ok_or_else(|| format!("{name} needs Python 3 (with its venv module) on PATH"))?;
    run(Command::new(python)
        .args(["-m", "venv", "--clear"])
        .arg(&venv))
    .map_err(|e| format!("could not make a Python virtual environment for {name}: {e}"))?;
    run(Command::new(venv.join("bin/pip")).args([
        "install",
        "--quiet",
        "--disable-pip-version-check",
        spec,
    ]))
    .map_err(|e| format!("could not install {spec} from PyPI: {e}"))?;
    std::fs::write(&pinned, spec).map_err(|e| format!("{}: {e}", pinned.display()))?;
    Ok(exe)
}

/// The QEMU images a test run flies.
struct Images {
    /// The rig's own (`--board qemu`).
    rig: PathBuf,
    /// The controller template's, its law as the board's own (`--board qemu:ELF`).
    template: PathBuf,
}

/// Build the STM32 image, hardware and QEMU flavours, and the controller template's image for
/// QEMU (a user's controller crate on the firmware library).
fn firmware() -> Result<Images> {
    let dir = root().join("firmware/stm32");
    let target_dir = root().join("target/stm32");
    for features in [&[][..], &["--features", "qemu"][..]] {
        let flavour = if features.is_empty() { "hw" } else { "qemu" };
        run(Command::new(cargo())
            .current_dir(&dir)
            .args(["build", "--release", "--locked"])
            .args(features)
            .env("CARGO_TARGET_DIR", target_dir.join(flavour)))?;
    }
    run(Command::new(cargo())
        .current_dir(root().join("firmware/examples/controller-template/stm32"))
        .args(["build", "--release", "--locked", "--features", "qemu"])
        .env("CARGO_TARGET_DIR", target_dir.join("template")))?;
    let images = Images {
        rig: target_dir.join(format!("qemu/{TARGET}/release/firmware-stm32")),
        template: target_dir.join(format!("template/{TARGET}/release/template-stm32")),
    };
    for elf in [&images.rig, &images.template] {
        if !elf.exists() {
            return Err(format!(
                "the firmware build did not produce {}",
                elf.display()
            ));
        }
    }
    Ok(images)
}

/// What the tests fly that the workspace's test build does not make: the firmware images and
/// the C SDK's boards.
struct Boards {
    images: Images,
    c_boards: CBoards,
}

/// The firmware's lints and images, the C SDK's boards, and the published crates' dry run.
/// These are mostly one crate or one C file at a time, so they run beside the workspace's test
/// build and take the core it leaves idle; their output goes to `target/xtask-boards.log`.
fn boards(root: &Path) -> Result<Boards> {
    let log = root.join("target/xtask-boards.log");
    std::fs::create_dir_all(root.join("target")).map_err(|e| format!("target/: {e}"))?;
    std::fs::write(&log, "").map_err(|e| format!("{}: {e}", log.display()))?;
    LOG.with(|l| *l.borrow_mut() = Some(log));
    lint::lint_targets(root)?;
    let images = firmware()?;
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

fn test() -> Result {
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
    let Boards { images, c_boards } = boards?;
    let python = python
        .join()
        .map_err(|_| "installing the test programs from PyPI panicked")??;
    let mut tests = lint::linted_cargo(&root)?;
    // A Betaflight SITL binary built here earlier (`cargo xtask betaflight`) flies the
    // Betaflight tests; without one they say they were skipped.
    let sitl = betaflight_elf();
    if std::env::var_os("HILRIG_BETAFLIGHT_ELF").is_none() && sitl.is_file() {
        eprintln!("xtask: Betaflight tests fly {}", sitl.display());
        tests.env("HILRIG_BETAFLIGHT_ELF", &sitl);
    }
    run(tests
        .args(["test", "--workspace", "--locked"])
        .env("HILRIG_SCHEMATHESIS", &python.schemathesis)
        .env("HILRIG_S3_SERVER", &python.moto_server)
        .env("HILRIG_KUBERNETES_VALIDATE", &python.kubernetes_validate)
        .env("HILRIG_QEMU_ELF", &images.rig)
        .env("HILRIG_TEMPLATE_STM32_ELF", &images.template)
        .env("HILRIG_C_BOARD", &c_boards.host)
        .env("HILRIG_C_STM32_ELF", &c_boards.stm32))?;
    // The soak judges real-time deadlines: it runs alone, once everything else is done. It is
    // selected from the whole workspace, not with `-p rig-server`: a single package resolves its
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
    browser(&root)
}

/// `cargo publish --dry-run` verifies each crate against the others through a local overlay
/// registry. Cargo takes registry crates to be immutable: it unpacks the overlay's crates under
/// `$CARGO_HOME/registry/src` once, and reuses what it compiled of them from the target
/// directory without looking at their sources again, so a second dry run (same names, same
/// versions) would build against the first run's code. So: our crates' unpacked copies are
/// removed (crates.io's own directory holds none of them), and the dry run gets a target
/// directory of its own, emptied first, which this returns.
fn forget_packaged_sources(root: &Path) -> Result<PathBuf> {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let verify_dir = target.join("publish-dry-run");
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

/// The C SDK's example boards, built.
struct CBoards {
    /// The host board program (`--board exec:`).
    host: PathBuf,
    /// The STM32F405 image (`--board qemu:`).
    stm32: PathBuf,
}

/// Build `libhilrig.a` for the host and for the STM32, and the example boards on each (their
/// Makefiles, with Debian's `cc` and `arm-none-eabi-gcc`), into `target/sdk-c/`.
fn sdk_c() -> Result<CBoards> {
    let root = root();
    run(Command::new(cargo()).current_dir(&root).args([
        "build",
        "-p",
        "hilrig-board-sdk",
        "--release",
        "--locked",
    ]))?;
    run(Command::new("make")
        .current_dir(root.join("sdk/c/examples/host"))
        .arg("PROFILE=release"))?;
    // Its Makefile builds the library for the target itself. The second build is the one whose
    // `cycles` counts the SDK's instructions per period (for the trial_speed bench).
    let stm32 = root.join("sdk/c/examples/stm32f405");
    run(Command::new("make").current_dir(&stm32))?;
    run(Command::new("make")
        .current_dir(&stm32)
        .arg("HILRIG_CYCLES_SDK=1"))?;
    let boards = CBoards {
        host: root.join("target/sdk-c/host/pd_board"),
        stm32: root.join("target/sdk-c/stm32f405/pd_board.elf"),
    };
    for p in [&boards.host, &boards.stm32] {
        if !p.is_file() {
            return Err(format!("the C SDK build did not produce {}", p.display()));
        }
    }
    Ok(boards)
}

/// The dashboard in headless Chromium, driven by playwright-core, and a trial's archive opened
/// in Foxglove Studio with the shipped layout (tests/browser). Uses the rig-server binary the
/// integration tests just built.
fn browser(root: &Path) -> Result {
    for program in ["node", "npm"] {
        if !have(program) {
            return Err(format!(
                "the browser tests need {program} (Node.js 18 or newer with npm) on PATH"
            ));
        }
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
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
        ])
        .env("HILRIG_BIN", &bin)
        .env("HILRIG_ARTIFACTS", target.join("browser-artifacts")))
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
