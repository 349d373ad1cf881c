//! The C example board (`examples/host/pd_board.c` with `examples/common/pd.c`) built against
//! the static library and flown over pipes from here with the `protocol` crate.
//!
//! How it is built: cargo builds an integration test's package as an rlib for the test binary,
//! and leaves the staticlib it makes alongside under a hashed name no test can know. So the
//! test asks cargo itself, `cargo build -p hilrig-board-sdk --lib --message-format=json` (cargo
//! holds no lock while tests run; it is a no-op when the library is fresh), takes the `.a` path
//! from the artifact message, and compiles the C with `cc -std=c11 -Wall -Wextra -Werror`
//! (`$CC` if set) into the test's scratch directory. `-p` resolves the dependencies' features
//! for this package alone, so in a workspace-wide test run that build compiles a dozen crates
//! again; `cargo xtask test`, which has just built the library for the host board, names it in
//! `HILRIG_C_SDK_LIB` instead.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use firmware_core::{Mixer, defaults};
use protocol::{
    BoardFrame, Command, CommandFrame, ControllerKind, Decoder, EstimatorConfig, EstimatorMode,
    HostFrame, Imu, MAX_WIRE, SensorScale, Status, encode,
};

const TIMEOUT: Duration = Duration::from_secs(20);

fn staticlib() -> PathBuf {
    if let Some(lib) = std::env::var_os("HILRIG_C_SDK_LIB") {
        let lib = PathBuf::from(lib);
        assert!(
            lib.is_file(),
            "HILRIG_C_SDK_LIB names {}, which is not there",
            lib.display()
        );
        return lib;
    }
    let out = Process::new(env!("CARGO"))
        .args([
            "build",
            "-p",
            "hilrig-board-sdk",
            "--lib",
            "--message-format=json-render-diagnostics",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(Stdio::inherit())
        .output()
        .expect("running cargo build");
    assert!(
        out.status.success(),
        "cargo build -p hilrig-board-sdk failed"
    );
    let stdout = String::from_utf8(out.stdout).expect("cargo's JSON is UTF-8");
    stdout
        .lines()
        .filter(|l| l.contains("\"compiler-artifact\"") && l.contains("\"staticlib\""))
        .flat_map(|l| l.split('"'))
        .find(|s| s.ends_with("libhilrig.a"))
        .map(PathBuf::from)
        .expect("cargo reported no libhilrig.a")
}

fn build_board() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lib = staticlib();
    let exe = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pd_board");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let status = Process::new(&cc)
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-O2", "-I"])
        .arg(dir.join("include"))
        .arg("-I")
        .arg(dir.join("examples/common"))
        .arg("-o")
        .arg(&exe)
        .arg(dir.join("examples/host/pd_board.c"))
        .arg(dir.join("examples/common/pd.c"))
        .arg(&lib)
        .args(["-lm", "-lpthread", "-ldl"])
        .status()
        .unwrap_or_else(|e| panic!("running {cc}: {e}"));
    assert!(status.success(), "{cc} failed on the example board");
    exe
}

/// What the board sends, decoded on a thread so a silent board fails the test instead of
/// hanging it.
struct Link {
    frames: mpsc::Receiver<BoardFrame>,
}

impl Link {
    fn next(&self) -> BoardFrame {
        self.frames
            .recv_timeout(TIMEOUT)
            .expect("the board did not answer in time")
    }
}

/// The host's end of the board's stdin.
struct Host {
    stdin: std::process::ChildStdin,
    id: u16,
}

impl Host {
    fn send(&mut self, frame: &HostFrame) {
        self.stdin
            .write_all(&wire(frame))
            .expect("writing to the board");
    }

    /// Send `c` with a fresh id; returns the id.
    fn command(&mut self, c: Command) -> u16 {
        self.id += 1;
        let frame = HostFrame::Command(CommandFrame {
            id: self.id,
            command: c,
        });
        self.send(&frame);
        self.id
    }
}

fn wire(frame: &HostFrame) -> Vec<u8> {
    let mut buf = [0u8; MAX_WIRE];
    let n = encode(frame, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

#[test]
fn the_c_example_board_flies_a_level_still_vehicle() {
    let exe = build_board();
    let mut child = Process::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting pd_board");
    let to_board = child.stdin.take().expect("stdin");
    let mut from_board = child.stdout.take().expect("stdout");
    let (tx, rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        let mut decoder = Decoder::<BoardFrame>::new();
        let mut buf = [0u8; 512];
        loop {
            match from_board.read(&mut buf) {
                Ok(0) | Err(_) => return decoder.stats().bad_frames(),
                Ok(n) => decoder.feed(&buf[..n], |f| {
                    if let Ok(f) = f {
                        let _ = tx.send(f);
                    }
                }),
            }
        }
    });
    let link = Link { frames: rx };
    let mut host = Host {
        stdin: to_board,
        id: 0,
    };
    // Hello at boot, and again after the Ping's Ack.
    let BoardFrame::Hello(hello) = link.next() else {
        panic!("no Hello at boot")
    };
    assert!(hello.offers(ControllerKind::Board));
    let ping = host.command(Command::Ping);
    assert_eq!(link.next(), BoardFrame::Ack { id: ping });
    assert_eq!(link.next(), BoardFrame::Hello(hello));

    // Configure as a trial would, then arm.
    let vehicle = defaults::vehicle();
    let scale = SensorScale {
        gyro_dps: 2000,
        accel_g: 16,
    };
    for c in [
        Command::SetVehicle(vehicle),
        Command::SetSensorScale(scale),
        Command::SetEstimator(EstimatorConfig {
            mode: EstimatorMode::Madgwick,
            gain: 0.1,
        }),
        // Lock-step over pipes on a shared machine: give the failsafe room.
        Command::SetFailsafe { timeout_ms: 1000 },
        Command::SelectController(ControllerKind::Board),
        Command::Reset,
    ] {
        let i = host.command(c);
        assert_eq!(link.next(), BoardFrame::Ack { id: i }, "{c:?}");
    }
    let arm = host.command(Command::Arm);
    assert_eq!(link.next(), BoardFrame::Ack { id: arm });

    // 200 samples of a level, still vehicle at 250 Hz: every one answered, armed, at hover.
    let hover = Mixer::<f32>::new(&vehicle).unwrap().mix([0.0; 3]).pwm;
    let start = Instant::now();
    for seq in 0..200u16 {
        let imu = Imu {
            seq,
            t_us: 10_000 + u32::from(seq) * 4_000,
            gyro: [0; 3],
            accel: [0, 0, 2048],
        };
        host.send(&HostFrame::Imu(imu));
        let BoardFrame::Actuators(a) = link.next() else {
            panic!("sample {seq}: not an Actuators frame")
        };
        assert_eq!(a.seq, seq);
        assert!(a.status.has(Status::ARMED), "sample {seq}: {:?}", a.status);
        let bad = Status::FAILSAFE | Status::SATURATED | Status::NON_FINITE | Status::ESTOP_LATCHED;
        assert_eq!(a.status.0 & bad, 0, "sample {seq}");
        assert_eq!(a.status.controller(), Some(ControllerKind::Board));
        for (p, h) in a.pwm.iter().zip(hover) {
            assert!(
                p.abs_diff(h) <= 2,
                "sample {seq}: {:?} vs hover {hover:?}",
                a.pwm
            );
        }
        assert!(
            a.torque_nm.iter().all(|t| t.abs() < 1e-6),
            "{:?}",
            a.torque_nm
        );
        assert_eq!(a.q_est.0, [0, 0, 0], "level");
    }
    assert!(start.elapsed() < TIMEOUT);

    // Rolled 0.2 rad to the left (after a reset, so the filter starts from the accelerometer):
    // the PD law pushes back with about J·wn²·0.2 = 0.03 N·m, the right motor (2) faster.
    let reset = host.command(Command::Reset);
    assert_eq!(link.next(), BoardFrame::Ack { id: reset });
    let arm = host.command(Command::Arm);
    assert_eq!(link.next(), BoardFrame::Ack { id: arm });
    let roll: f32 = 0.2;
    for seq in 200..220u16 {
        let imu = Imu {
            seq,
            t_us: 10_000 + u32::from(seq) * 4_000,
            gyro: [0; 3],
            accel: [
                0,
                (2048.0 * roll.sin()) as i16,
                (2048.0 * roll.cos()) as i16,
            ],
        };
        host.send(&HostFrame::Imu(imu));
        let BoardFrame::Actuators(a) = link.next() else {
            panic!("sample {seq}: not an Actuators frame")
        };
        assert_eq!(a.seq, seq);
        assert!(
            (-0.04..-0.02).contains(&a.torque_nm[0]),
            "roll torque {:?}",
            a.torque_nm
        );
        assert!(a.pwm[1] > a.pwm[3] && a.pwm[0] == a.pwm[2], "{:?}", a.pwm);
        let q = a.q_est.to_quat();
        assert!(
            (q[1].abs() - (roll / 2.0).sin()).abs() < 2e-3,
            "estimate {q:?}"
        );
    }

    // End of input: the board sends what it has and exits 0.
    drop(host);
    let deadline = Instant::now() + TIMEOUT;
    let status = loop {
        if let Some(s) = child.try_wait().expect("waiting for pd_board") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "pd_board did not exit at end of input"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(status.success(), "pd_board exited with {status}");
    assert_eq!(
        reader.join().expect("reader"),
        0,
        "the board sent a bad frame"
    );
    assert!(
        link.frames.try_recv().is_err(),
        "nothing after the last answer"
    );
}
