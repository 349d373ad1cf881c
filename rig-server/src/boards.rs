//! Opening a board: the link to it, and whatever process stands behind it.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};

use firmware_core::BoardInfo;
use protocol::BoardKind;

use crate::config::BoardSpec;
use crate::link::{InProcessLink, Link, SerialLink, TcpLink};

/// How to start the boards that the rig starts itself.
#[derive(Debug, Clone)]
pub struct BoardOptions {
    /// Program and arguments that run the virtual board; `--pty` is appended.
    pub virtual_board: Vec<String>,
    /// The `rig-server` binary, which also runs the server's helpers (`archive-series`).
    pub rig_binary: PathBuf,
    /// The STM32 image built with the `qemu` feature.
    pub qemu_elf: PathBuf,
    /// Run QEMU with `-icount shift=N` (then the image's `cycles` count instructions).
    pub qemu_icount_shift: Option<u8>,
    /// Give a spawned virtual board SCHED_FIFO (a real-time trial: the board stands in for a
    /// microcontroller that nothing else on the host preempts). Needs root or CAP_SYS_NICE;
    /// refused, the board runs under the normal scheduler and the trial says so in its log.
    pub realtime_board: bool,
}

impl Default for BoardOptions {
    fn default() -> Self {
        let exe = std::env::current_exe()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|_| "rig-server".into());
        Self::with_rig_binary(&exe)
    }
}

impl BoardOptions {
    /// Defaults, with the virtual board run by the `rig-server` binary at `exe` (tests and
    /// benches name theirs with `env!("CARGO_BIN_EXE_rig-server")`).
    pub fn with_rig_binary(exe: &str) -> Self {
        Self {
            virtual_board: vec![exe.into(), "board-virtual".into()],
            rig_binary: exe.into(),
            qemu_elf: default_qemu_elf(),
            qemu_icount_shift: None,
            realtime_board: false,
        }
    }
}

/// `HILRIG_QEMU_ELF`, or where `cargo xtask firmware` puts the QEMU build.
pub fn default_qemu_elf() -> PathBuf {
    if let Some(p) = std::env::var_os("HILRIG_QEMU_ELF") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../target/stm32/qemu/thumbv7em-none-eabihf/release/firmware-stm32")
}

/// An open board: its link and the process behind it, killed on drop.
pub struct OpenBoard {
    /// The byte link.
    pub link: Box<dyn Link>,
    child: Option<Child>,
    /// Kept alive for the trial (QEMU is killed when this drops).
    pub qemu: Option<crate::qemu::QemuBoard>,
}

impl OpenBoard {
    /// The process id of the board's process, if the rig started one.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }
}

impl Drop for OpenBoard {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The info an in-process board reports.
pub fn in_process_info() -> BoardInfo {
    BoardInfo {
        kind: BoardKind::Virtual,
        firmware_version: firmware_core::FIRMWARE_VERSION,
        build_hash: 0,
    }
}

/// Open `spec`.
pub fn open(spec: &BoardSpec, opts: &BoardOptions) -> anyhow::Result<OpenBoard> {
    match spec {
        BoardSpec::InProcess => Ok(OpenBoard {
            link: Box::new(InProcessLink::new(in_process_info())),
            child: None,
            qemu: None,
        }),
        BoardSpec::Virtual => spawn_virtual(opts),
        BoardSpec::Serial { path, baud } => Ok(OpenBoard {
            link: Box::new(SerialLink::open(path, *baud)?),
            child: None,
            qemu: None,
        }),
        BoardSpec::Tcp { addr } => Ok(OpenBoard {
            link: Box::new(TcpLink::connect(addr)?),
            child: None,
            qemu: None,
        }),
        BoardSpec::Qemu => {
            let q = crate::qemu::QemuBoard::launch(
                &opts.qemu_elf,
                &crate::qemu::QemuOptions {
                    icount_shift: opts.qemu_icount_shift,
                    ..crate::qemu::QemuOptions::default()
                },
            )
            .with_context(|| format!("starting the QEMU board with {}", opts.qemu_elf.display()))?;
            let link = q.link()?;
            Ok(OpenBoard {
                link: Box::new(link),
                child: None,
                qemu: Some(q),
            })
        }
    }
}

/// Open `spec`, send `command` and wait `ack` for its Ack: telling an idle physical board to
/// latch or clear its emergency stop (the server's e-stop, `rig-server estop --board`).
pub fn tell(
    spec: &BoardSpec,
    opts: &BoardOptions,
    command: protocol::Command,
    ack: Duration,
) -> anyhow::Result<()> {
    let mut board = open(spec, opts)?;
    crate::session::Session::new(board.link.as_mut()).command(command, ack)?;
    Ok(())
}

fn spawn_virtual(opts: &BoardOptions) -> anyhow::Result<OpenBoard> {
    let (program, args) = opts
        .virtual_board
        .split_first()
        .ok_or_else(|| anyhow!("no virtual board program configured"))?;
    let mut child = Command::new(program)
        .args(args)
        .arg("--pty")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .with_context(|| format!("starting the virtual board ({program})"))?;
    if opts.realtime_board {
        // One step below the trial thread's priority (50): the board answers within the period.
        // SAFETY: sched_param is plain data; sched_setscheduler only reads it, for a child we
        // just spawned.
        let rc = unsafe {
            let param = libc::sched_param { sched_priority: 49 };
            libc::sched_setscheduler(child.id() as libc::pid_t, libc::SCHED_FIFO, &param)
        };
        if rc != 0 {
            tracing::warn!(
                "the virtual board runs under the normal scheduler: SCHED_FIFO refused ({})",
                std::io::Error::last_os_error()
            );
        }
    }
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("virtual board has no stdout"))?;
    // Its first line names the pty; read it on a thread so a silent child cannot hang us.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let mut reader = BufReader::new(stdout);
        let _ = tx.send(reader.read_line(&mut line).map(|_| line));
        // Keep draining so the child never blocks on a full pipe.
        let mut sink = String::new();
        while matches!(reader.read_line(&mut sink), Ok(n) if n > 0) {
            sink.clear();
        }
    });
    let deadline = Instant::now() + Duration::from_secs(5);
    let line = loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(Ok(l)) => break l,
            Ok(Err(e)) => bail!("reading the virtual board's pty line: {e}"),
            Err(_) if Instant::now() > deadline => {
                let _ = child.kill();
                bail!("the virtual board printed no PTY line within 5 s");
            }
            Err(_) => {
                if let Ok(Some(status)) = child.try_wait() {
                    bail!("the virtual board exited with {status} before naming its pty");
                }
            }
        }
    };
    let path = line
        .trim()
        .strip_prefix("PTY ")
        .ok_or_else(|| anyhow!("the virtual board said {line:?}, expected `PTY /dev/pts/N`"))?
        .to_string();
    let link = SerialLink::open(&path, 921_600)?;
    Ok(OpenBoard {
        link: Box::new(link),
        child: Some(child),
        qemu: None,
    })
}
