//! Opening a board: the link to it, and whatever process stands behind it.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::os::fd::OwnedFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crate::error::{Doing, HostError, Result};
use hilrig_archive::{EventRecord, RecorderHandle, event_kind};

use crate::link::{InProcessLink, Link, PIPE_SPIN, PipeLink, SerialLink, TcpLink};
use rig_core::config::BoardSpec;

mod bridges;
use bridges::{open_ardupilot, open_betaflight, open_mavlink, open_px4};

/// How to start the boards that the rig starts itself.
#[derive(Debug, Clone)]
pub struct BoardOptions {
    /// Program and arguments that run the virtual board (a board program like any `exec:` one).
    pub virtual_board: Vec<String>,
    /// The `rig-server` binary, which also runs the server's helpers (`archive-series`).
    pub rig_binary: PathBuf,
    /// The STM32 image built with the `qemu` feature.
    pub qemu_elf: PathBuf,
    /// Run QEMU with `-icount shift=N` (then the image's `cycles` count instructions).
    pub qemu_icount_shift: Option<u8>,
    /// How the rig's image (`--board qemu`) receives on USART1; a named image (`qemu:ELF`)
    /// always gets [`UsartRx::Direct`](crate::qemu::UsartRx::Direct).
    pub qemu_usart_rx: crate::qemu::UsartRx,
    /// Give a spawned virtual board SCHED_FIFO (a real-time trial: the board stands in for a
    /// microcontroller that nothing else on the host preempts). Needs root or CAP_SYS_NICE;
    /// refused, the board runs under the normal scheduler and the trial says so in its log.
    pub realtime_board: bool,
    /// How long a lockstep wait on the virtual board's pipes spins, on both ends, before it
    /// sleeps ([`PIPE_SPIN`]; zero sleeps at once). A real-time trial never spins.
    pub pipe_spin: Duration,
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
            qemu_usart_rx: crate::qemu::UsartRx::default(),
            realtime_board: false,
            pipe_spin: PIPE_SPIN,
        }
    }
}

/// `HILRIG_QEMU_ELF`, or where `cargo xtask firmware` puts the QEMU build.
pub fn default_qemu_elf() -> PathBuf {
    if let Some(p) = std::env::var_os("HILRIG_QEMU_ELF") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../target/stm32/qemu/thumbv7em-none-eabihf/release/firmware-stm32")
}

/// An open board: its link and whatever stands behind it. Dropped in field order: the link
/// closes first (a board program reads its end of the pty hang up and exits), then QEMU and the
/// board program are ended.
pub struct OpenBoard {
    /// The byte link.
    pub link: Box<dyn Link>,
    /// Kept alive for the trial (QEMU is killed when this drops).
    pub qemu: Option<crate::qemu::QemuBoard>,
    process: Option<BoardProcess>,
}

impl OpenBoard {
    /// The process id of the board's process, if the rig started one.
    pub fn pid(&self) -> Option<u32> {
        self.process.as_ref().map(|p| p.child.id())
    }

    /// Relay the board program's standard error into the trial's archive from now on (lines
    /// already captured first). Boards without a program of their own have nothing to relay.
    pub fn relay_stderr(&mut self, to: RecorderHandle) {
        if let Some(p) = &self.process {
            p.stderr.relay(to);
        }
    }

    /// If the board program has exited, or exits within `wait`: how, and its last lines on
    /// standard error — what an aborted trial quotes.
    pub fn exit_note(&mut self, wait: Duration) -> Option<String> {
        self.process.as_mut().and_then(|p| p.exit_note(wait))
    }
}

/// Open `spec`.
pub fn open(spec: &BoardSpec, opts: &BoardOptions) -> Result<OpenBoard> {
    match spec {
        BoardSpec::InProcess => Ok(OpenBoard {
            link: Box::new(InProcessLink::new(rig_core::link::in_process_info())),
            qemu: None,
            process: None,
        }),
        BoardSpec::Virtual => {
            let (program, args) = opts
                .virtual_board
                .split_first()
                .ok_or_else(|| HostError::Failed("no virtual board program configured".into()))?;
            // A spin at SCHED_FIFO would hold its CPU from everything else.
            let spin = if opts.realtime_board {
                Duration::ZERO
            } else {
                opts.pipe_spin
            };
            spawn_program(program, args, Wire::Pipes { spin }, opts.realtime_board)
                .doing("starting the virtual board")
        }
        BoardSpec::Exec { program, args } => spawn_program(program, args, Wire::Pty, false),
        BoardSpec::Betaflight { elf, cli, frame } => open_betaflight(elf, cli, *frame, opts),
        BoardSpec::Px4 { bin, params, frame } => open_px4(bin, params, *frame, opts),
        BoardSpec::Mavlink {
            address,
            params,
            frame,
        } => open_mavlink(address, params, *frame, opts),
        BoardSpec::Ardupilot { bin, params, frame } => open_ardupilot(bin, params, *frame, opts),
        BoardSpec::Serial { path, baud } => Ok(OpenBoard {
            link: Box::new(SerialLink::open(path, *baud)?),
            qemu: None,
            process: None,
        }),
        BoardSpec::Tcp { addr } => Ok(OpenBoard {
            link: Box::new(TcpLink::connect(addr)?),
            qemu: None,
            process: None,
        }),
        BoardSpec::Qemu => launch_qemu(&opts.qemu_elf, opts.qemu_usart_rx, opts),
        BoardSpec::QemuElf { elf } => {
            // Checked here: QEMU's own message would point at the shipped image's build.
            if !Path::new(elf).is_file() {
                return Err(HostError::Failed(format!(
                    "firmware image {elf} not found (or not a file)"
                )));
            }
            launch_qemu(Path::new(elf), crate::qemu::UsartRx::Direct, opts)
        }
    }
}

fn launch_qemu(
    elf: &Path,
    usart_rx: crate::qemu::UsartRx,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let q = crate::qemu::QemuBoard::launch(
        elf,
        &crate::qemu::QemuOptions {
            icount_shift: opts.qemu_icount_shift,
            usart_rx,
            ..crate::qemu::QemuOptions::default()
        },
    )
    .doing_with(|| format!("starting the QEMU board with {}", elf.display()))?;
    let link = q.link()?;
    Ok(OpenBoard {
        link: Box::new(link),
        qemu: Some(q),
        process: None,
    })
}

/// Open `spec`, send `command` and wait `ack` for its Ack: telling an idle physical board to
/// latch or clear its emergency stop (the server's e-stop, `rig-server estop --board`).
pub fn tell(
    spec: &BoardSpec,
    opts: &BoardOptions,
    command: protocol::Command,
    ack: Duration,
) -> Result<()> {
    let mut board = open(spec, opts)?;
    rig_core::session::Session::new(board.link.as_mut()).command(command, ack)?;
    Ok(())
}

/// Lines of a board program's standard error kept for an abort's message.
const STDERR_TAIL_LINES: usize = 8;
/// Lines relayed into one trial's archive; a program that says more has the rest counted.
const STDERR_RELAY_LINES: u64 = 10_000;
/// A longer line is cut (the rest is counted in the note that says so).
const STDERR_LINE_BYTES: usize = 1_000;
/// How long a board program has to exit by itself after its link closed, before it is killed.
const EXIT_GRACE: Duration = Duration::from_millis(500);

/// A board program's standard error: the last lines, and where they are relayed.
#[derive(Default)]
struct StderrState {
    tail: VecDeque<String>,
    relay: Option<RecorderHandle>,
    relayed: u64,
    dropped: u64,
    /// The pipe reached EOF: every line the program wrote is in.
    closed: bool,
}

/// Shared between the thread that reads the pipe and the trial.
#[derive(Clone)]
struct StderrLog {
    state: Arc<Mutex<StderrState>>,
    /// Signalled when `closed` is set.
    closed: Arc<Condvar>,
    /// The simulation time of the period in flight (µs), to stamp relayed lines with.
    sim_time_us: Arc<AtomicU64>,
    /// When the program started (wall times in the archive count from the trial's start).
    started: Instant,
}

impl StderrLog {
    fn new() -> Self {
        Self {
            state: Arc::default(),
            closed: Arc::default(),
            sim_time_us: Arc::default(),
            started: Instant::now(),
        }
    }

    fn wall_ns(&self) -> u64 {
        u64::try_from(self.started.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, StderrState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn send(&self, state: &mut StderrState, line: &str) {
        let Some(to) = &state.relay else { return };
        if state.relayed >= STDERR_RELAY_LINES {
            state.dropped += 1;
            return;
        }
        state.relayed += 1;
        let _ = to.event(self.event(line.to_string()));
    }

    /// A `board_stderr` event at the period in flight.
    fn event(&self, detail: String) -> EventRecord {
        EventRecord {
            t_sim_ns: self
                .sim_time_us
                .load(Ordering::Relaxed)
                .saturating_mul(1000),
            wall_ns: self.wall_ns(),
            kind: event_kind::BOARD_STDERR.into(),
            detail,
        }
    }

    fn line(&self, line: String) {
        tracing::debug!(target: "hilrig::board", "{line}");
        let mut s = self.lock();
        self.send(&mut s, &line);
        if s.tail.len() == STDERR_TAIL_LINES {
            s.tail.pop_front();
        }
        s.tail.push_back(line);
    }

    fn relay(&self, to: RecorderHandle) {
        let mut s = self.lock();
        s.relay = Some(to);
        let earlier: Vec<String> = s.tail.iter().cloned().collect();
        for line in &earlier {
            self.send(&mut s, line);
        }
    }

    fn finish(&self) {
        let mut s = self.lock();
        if s.dropped > 0
            && let Some(to) = &s.relay
        {
            let _ = to.event(self.event(format!(
                "({} more lines on the board's standard error were not archived: the limit \
                     is {STDERR_RELAY_LINES} a trial)",
                s.dropped
            )));
        }
        s.relay = None;
    }

    fn close(&self) {
        self.lock().closed = true;
        self.closed.notify_all();
    }

    /// The last lines, once the pipe has closed or `wait` has passed (a child of the program
    /// may hold the pipe open after the program itself has exited).
    fn tail(&self, wait: Duration) -> Vec<String> {
        let s = self
            .closed
            .wait_timeout_while(self.lock(), wait, |s| !s.closed)
            .map_or_else(|e| e.into_inner().0, |(s, _)| s);
        s.tail.iter().cloned().collect()
    }
}

/// Read `pipe` line by line into `log` until the program closes it.
fn drain_stderr(pipe: std::process::ChildStderr, log: StderrLog) {
    std::thread::Builder::new()
        .name("board-stderr".into())
        .spawn(move || {
            let mut reader = BufReader::new(pipe);
            let mut buf = Vec::new();
            loop {
                buf.clear();
                match reader.read_until(b'\n', &mut buf) {
                    Ok(0) | Err(_) => {
                        log.close();
                        break;
                    }
                    Ok(n) => {
                        let text = String::from_utf8_lossy(&buf[..n.min(STDERR_LINE_BYTES)]);
                        let mut line = text.trim_end().to_string();
                        if n > STDERR_LINE_BYTES {
                            line.push_str(&format!(" … ({} bytes cut)", n - STDERR_LINE_BYTES));
                        }
                        log.line(line);
                    }
                }
            }
        })
        .map(drop)
        .unwrap_or_else(|e| tracing::warn!("no thread to read the board's standard error: {e}"));
}

/// A board program the rig started, in a process group of its own.
struct BoardProcess {
    child: Child,
    /// How the trial names it.
    what: String,
    stderr: StderrLog,
    /// How it ended, once known.
    exit: Option<std::process::ExitStatus>,
}

impl BoardProcess {
    fn exit_note(&mut self, wait: Duration) -> Option<String> {
        let deadline = Instant::now() + wait;
        while self.exit.is_none() {
            match self.child.try_wait() {
                Ok(Some(status)) => self.exit = Some(status),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                _ => return None,
            }
        }
        let status = self.exit?;
        let tail = self.stderr.tail(Duration::from_millis(200));
        let said = if tail.is_empty() {
            "it wrote nothing on standard error".to_string()
        } else {
            format!("its last lines on standard error: «{}»", tail.join("» «"))
        };
        Some(format!("{} exited ({status}); {said}", self.what))
    }
}

impl Drop for BoardProcess {
    fn drop(&mut self) {
        // The link is closed by now (`OpenBoard`'s field order): a well-behaved program has
        // read the hangup and is on its way out.
        let deadline = Instant::now() + EXIT_GRACE;
        while self.exit.is_none() && Instant::now() < deadline {
            match self.child.try_wait() {
                Ok(Some(status)) => self.exit = Some(status),
                Ok(None) => std::thread::sleep(Duration::from_millis(2)),
                Err(_) => break,
            }
        }
        if self.exit.is_none() {
            tracing::warn!(
                "{} did not exit within {} ms of its link closing; killed",
                self.what,
                EXIT_GRACE.as_millis()
            );
        }
        // The whole group, so that nothing the program started outlives the trial.
        if let Ok(pid) = i32::try_from(self.child.id()) {
            let _ = nix::sys::signal::killpg(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGKILL,
            );
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.stderr.finish();
    }
}

/// The link to a board program: its pty or pipes, with the period's simulation time shared
/// with the thread that stamps its standard-error lines.
struct ProgramLink {
    wire: Box<dyn Link + Send>,
    sim_time_us: Arc<AtomicU64>,
    what: String,
}

impl Link for ProgramLink {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.wire.send(bytes)
    }
    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> std::io::Result<usize> {
        self.wire.recv(buf, deadline)
    }
    fn describe(&self) -> String {
        format!("{} ({})", self.what, self.wire.describe())
    }
    fn set_sim_time_us(&mut self, t_us: u64) {
        self.sim_time_us.store(t_us, Ordering::Relaxed);
    }
}

/// What a board program's standard input and output are joined to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Wire {
    /// The master side of a new raw pseudo-terminal, the rig on the slave side exactly as on a
    /// serial port: `isatty` is true and every byte crosses untouched. What `exec:` programs
    /// are promised.
    Pty,
    /// Two pipes. The virtual board's: a pty's bytes cross in a kernel worker of the normal
    /// scheduling class, which a loaded host makes a real-time trial wait for
    /// (docs/reliability.md, "The virtual board's link"). Both ends' waits spin for up to
    /// `spin` before they sleep ([`PipeLink`]).
    Pipes {
        /// Zero: no spin.
        spin: Duration,
    },
}

/// The rig's end of `wire` and the program's standard input and output.
fn wire_up(wire: Wire) -> Result<(Box<dyn Link + Send>, File, File)> {
    match wire {
        Wire::Pty => {
            let pty = firmware_virtual::pty::Pty::open()
                .map_err(|e| HostError::Failed(format!("opening a pseudo-terminal: {e:#}")))?;
            let slave_path = pty.slave_path().display().to_string();
            // The rig's end first: the program can never read a hangup before the rig is there.
            let link = SerialLink::open(&slave_path, 921_600)?;
            let (master_in, master_out, slave) = pty
                .into_parts()
                .map_err(|e| HostError::Failed(format!("splitting the pty: {e:#}")))?;
            drop(slave);
            Ok((Box::new(link), master_in, master_out))
        }
        Wire::Pipes { spin } => {
            let pipe =
                || std::io::pipe().map_err(|e| HostError::Failed(format!("opening a pipe: {e}")));
            let (board_stdin, to_board) = pipe()?;
            let (from_board, board_stdout) = pipe()?;
            let link = PipeLink::new(
                File::from(OwnedFd::from(to_board)),
                File::from(OwnedFd::from(from_board)),
                "pipes".into(),
                spin,
            );
            Ok((
                Box::new(link),
                File::from(OwnedFd::from(board_stdin)),
                File::from(OwnedFd::from(board_stdout)),
            ))
        }
    }
}

/// Start `program args` with its standard input and output on `wire`; its standard error is
/// captured. On pipes the program is told their spin in [`firmware_virtual::SPIN_ENV`]. With
/// `realtime`, the program (ours: the virtual board) gets SCHED_FIFO one step below the trial
/// thread.
fn spawn_program(program: &str, args: &[String], wire: Wire, realtime: bool) -> Result<OpenBoard> {
    let what = format!(
        "board program {}",
        shlex::try_join(std::iter::once(program).chain(args.iter().map(String::as_str)))
            .unwrap_or_else(|_| program.to_string())
    );
    let (link, board_in, board_out) = wire_up(wire)?;
    let mut cmd = Command::new(program);
    if let Wire::Pipes { spin } = wire {
        cmd.env(firmware_virtual::SPIN_ENV, spin.as_micros().to_string());
    }
    cmd.args(args)
        .stdin(Stdio::from(board_in))
        .stdout(Stdio::from(board_out))
        .stderr(Stdio::piped())
        .process_group(0);
    let mut child = cmd.spawn().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            HostError::Failed(format!("{what}: {program} not found"))
        } else {
            HostError::Failed(format!("{what}: could not start it: {e}"))
        }
    })?;
    // The rig keeps no copy of the program's ends: when the program exits, the rig's read
    // hangs up.
    drop(cmd);
    if realtime {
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
    let stderr = StderrLog::new();
    if let Some(pipe) = child.stderr.take() {
        drain_stderr(pipe, stderr.clone());
    }
    let sim_time_us = Arc::clone(&stderr.sim_time_us);
    Ok(OpenBoard {
        link: Box::new(ProgramLink {
            wire: link,
            sim_time_us,
            what: what.clone(),
        }),
        qemu: None,
        process: Some(BoardProcess {
            child,
            what,
            stderr,
            exit: None,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spin a spawned virtual board is told (its stderr line), with a real-time trial's
    /// options or a lockstep one's.
    fn spin_told(realtime_board: bool) -> String {
        let opts = BoardOptions {
            virtual_board: vec![
                "sh".into(),
                "-c".into(),
                format!("echo spin=${} >&2", firmware_virtual::SPIN_ENV),
            ],
            realtime_board,
            ..BoardOptions::with_rig_binary("rig-server")
        };
        let mut board = open(&BoardSpec::Virtual, &opts).expect("sh starts");
        board.exit_note(Duration::from_secs(5)).unwrap_or_default()
    }

    /// Both ends of the pipes spin in lockstep; in real time neither does, since a spin at
    /// SCHED_FIFO would hold its CPU from everything else.
    #[test]
    fn a_lockstep_virtual_board_is_told_to_spin_and_a_real_time_one_is_not() {
        let lockstep = spin_told(false);
        assert!(
            lockstep.contains(&format!("spin={}", PIPE_SPIN.as_micros())),
            "{lockstep}"
        );
        let realtime = spin_told(true);
        assert!(realtime.contains("spin=0"), "{realtime}");
    }
}
