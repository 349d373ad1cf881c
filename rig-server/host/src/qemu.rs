//! `--board qemu`: the STM32F405 image under `qemu-system-arm -M netduinoplus2`.
//!
//! USART1 (the machine's first `-serial`) is QEMU's `stdio` chardev on two pipes: the image's
//! every transmitted byte is one `write` on QEMU's side, which a pipe takes ~30 % more cheaply
//! per lockstep round trip than a TCP socket with `nodelay=on` (a segment and a loopback softirq
//! per byte; without `nodelay` Nagle costs ~44 ms per round trip), and a pty chardev is ~4×
//! slower still.
//!
//! Receive goes through a `mux` chardev in front of the pipe ([`UsartRx::Buffered`]). QEMU's
//! USART holds one byte and accepts the next only once the image has read DR, so on the bare
//! pipe every byte of a host frame waited for a round of QEMU's main loop after the image's
//! read. The mux keeps up to 32 bytes of its own: the main loop reads the frame from the pipe
//! without waiting for the image, and each DR read is handed the next byte on the spot. The
//! mux's escape character (Ctrl-A, which would make `01 78` in a frame quit QEMU) is set
//! outside the byte range with `-echr 256`, so every byte is data. A QMP socket beside it reads TIM3's compare registers while the image runs,
//! which is how tests check that the PWM an `Actuators` frame reports is what the timer holds.
//!
//! QMP is an unauthenticated monitor that can read and write guest memory and run host-side
//! commands, so it is a Unix socket in a directory of mode 0700 that this process creates afresh
//! for each board (and removes when the board is dropped): no other local user can reach it,
//! and there is no window in which another process could take its address first.
//!
//! Blocking std I/O only: the lockstep engine drives one board from one thread.

use std::fs::File;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::error::{Doing, HostError, Result, fail};

use crate::link::{Link, PipeLink};

/// TIM3_CCR1 on the STM32F405 (TIM3 at 0x4000_0400, CCR1 at offset 0x34); CCR2–4 follow.
pub const TIM3_CCR1_ADDR: u32 = 0x4000_0434;
/// TIM3_ARR.
pub const TIM3_ARR_ADDR: u32 = 0x4000_042c;
/// Timer ticks per PWM period (`ARR + 1`): 84 MHz / 10 kHz. Must match `firmware/stm32/src/pwm.rs`.
pub const PWM_PERIOD_TICKS: u32 = 8400;

/// The TIM3 compare value the image writes for a duty of `pwm / 65535` (nearest tick); the same
/// integer function as `firmware/stm32/src/pwm.rs`.
pub fn ccr_from_pwm(pwm: u16) -> u32 {
    (u32::from(pwm) * PWM_PERIOD_TICKS + 65535 / 2) / 65535
}

/// How QEMU hands the host's bytes to the image's USART1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum UsartRx {
    /// Through a `mux` chardev's 32-byte buffer: QEMU takes a frame off the pipe without
    /// waiting for the image, and the next byte is in DR as soon as the image has read the last.
    /// The image's receive interrupt must read until SR shows RXNE clear (the rig's image and
    /// the firmware library do): QEMU 7.2's USART lowers its interrupt line after a DR read even
    /// when that read brought the next byte in, so a handler that reads DR once per interrupt
    /// stalls with a byte in DR.
    #[default]
    Buffered,
    /// Straight from the pipe, one byte per round of QEMU's main loop after each DR read: any
    /// receive handler works. How the QEMU board ran before the buffer, and what a named image
    /// (`--board qemu:ELF`) gets, whose handler the rig cannot know.
    Direct,
}

impl UsartRx {
    /// The arguments that give USART1 its chardev on QEMU's stdin and stdout.
    fn args(self) -> Vec<&'static str> {
        // `signal=off`: a byte 0x03 is data, not Ctrl-C.
        match self {
            Self::Buffered => vec![
                "-echr",
                "256",
                "-chardev",
                "stdio,id=s0,signal=off,mux=on",
                "-serial",
                "chardev:s0",
            ],
            Self::Direct => vec![
                "-chardev",
                "stdio,id=s0,signal=off",
                "-serial",
                "chardev:s0",
            ],
        }
    }
}

/// How to start QEMU.
#[derive(Debug, Clone)]
pub struct QemuOptions {
    /// The emulator binary (looked up on `PATH` when bare).
    pub qemu: PathBuf,
    /// `-icount shift=N`: the guest clock advances 2^N ns per instruction, so the image's
    /// `cycles` telemetry counts instructions (N = 0). `None`: the guest clock is host time.
    pub icount_shift: Option<u8>,
    /// How long QEMU has to open its sockets and the image to send its boot frame.
    pub startup_timeout: Duration,
    /// Read timeout of the QMP socket.
    pub qmp_timeout: Duration,
    /// How USART1 receives.
    pub usart_rx: UsartRx,
    /// Further arguments, appended last (e.g. `-d unimp` while bringing up a peripheral).
    pub extra_args: Vec<String>,
}

impl Default for QemuOptions {
    fn default() -> Self {
        Self {
            qemu: PathBuf::from("qemu-system-arm"),
            icount_shift: None,
            startup_timeout: Duration::from_secs(10),
            qmp_timeout: Duration::from_secs(5),
            usart_rx: UsartRx::default(),
            extra_args: Vec::new(),
        }
    }
}

/// A running QEMU with the image; killed on drop.
pub struct QemuBoard {
    child: Process,
    /// QEMU's stdin: bytes to USART1.
    usart_tx: File,
    /// QEMU's stdout: bytes from USART1.
    usart_rx: File,
    qmp: Qmp,
    boot_frame: Vec<u8>,
    stderr: Arc<Mutex<String>>,
    /// Holds the QMP socket. Declared last: dropped after QEMU is killed.
    monitor_dir: MonitorDir,
}

impl QemuBoard {
    /// Start QEMU with `elf`, connect to USART1 and QMP, and wait for the image's first frame
    /// (its `Hello`), which [`QemuBoard::boot_frame`] keeps for the caller's decoder.
    pub fn launch(elf: &Path, opts: &QemuOptions) -> Result<Self> {
        if !elf.is_file() {
            fail!(
                "firmware image {} not found: build it with `cargo xtask firmware`",
                elf.display()
            );
        }
        // Before QEMU starts, so that every early return from here on removes it.
        let monitor_dir = MonitorDir::create()?;
        let qmp_socket = monitor_dir.socket();
        let mut cmd = Command::new(&opts.qemu);
        cmd.args(["-M", "netduinoplus2", "-nographic", "-monitor", "none"])
            .arg("-kernel")
            .arg(elf)
            .args(opts.usart_rx.args())
            // `wait=off`: QEMU runs the image without waiting for us to connect.
            .arg("-qmp")
            .arg(format!(
                "unix:{},server=on,wait=off",
                qemu_option_value(&qmp_socket)?
            ));
        if let Some(shift) = opts.icount_shift {
            cmd.arg("-icount").arg(format!("shift={shift}"));
        }
        cmd.args(&opts.extra_args);
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let child = cmd.spawn().map_err(|e| {
            if e.kind() == ErrorKind::NotFound {
                HostError::Failed(format!(
                    "{} not found: install the Debian package qemu-system-arm",
                    opts.qemu.display()
                ))
            } else {
                HostError::from(e).while_doing(format!("starting {}", opts.qemu.display()))
            }
        })?;
        // From here on every early return kills QEMU (`Process`'s drop).
        let mut child = Process(child);
        let stderr = Arc::new(Mutex::new(String::new()));
        if let Some(pipe) = child.0.stderr.take() {
            drain_into(pipe, Arc::clone(&stderr));
        }
        let deadline = Instant::now() + opts.startup_timeout;
        let (Some(tx), Some(rx)) = (child.0.stdin.take(), child.0.stdout.take()) else {
            fail!("QEMU started without the USART1 pipes");
        };
        let usart_tx = File::from(std::os::fd::OwnedFd::from(tx));
        let usart_rx = File::from(std::os::fd::OwnedFd::from(rx));
        let qmp = connect(&mut child.0, &qmp_socket, deadline, &stderr)
            .and_then(|s| Qmp::handshake(s, opts.qmp_timeout))
            .doing("QMP socket")?;
        let mut board = Self {
            child,
            usart_tx,
            usart_rx,
            qmp,
            boot_frame: Vec::new(),
            stderr,
            monitor_dir,
        };
        board.boot_frame = board
            .read_frame(deadline)
            .doing_with(|| format!("the image {} sent no boot frame", elf.display()))?;
        Ok(board)
    }

    /// A link on USART1 (its own handles on the two pipes): write host frames, read board
    /// frames.
    pub fn link(&self) -> Result<PipeLink> {
        let tx = self
            .usart_tx
            .try_clone()
            .doing("duplicating QEMU's stdin")?;
        let rx = self
            .usart_rx
            .try_clone()
            .doing("duplicating QEMU's stdout")?;
        // No spin: the image answers a frame in hundreds of microseconds, byte by byte.
        Ok(PipeLink::new(
            tx,
            rx,
            "qemu netduinoplus2 USART1".into(),
            Duration::ZERO,
        ))
    }

    /// The image's first frame, delimiter included: feed it to the board-frame decoder.
    pub fn boot_frame(&self) -> &[u8] {
        &self.boot_frame
    }

    /// QEMU's process id.
    pub fn pid(&self) -> u32 {
        self.child.0.id()
    }

    /// The QMP socket (QEMU takes one client; this board is connected to it).
    pub fn qmp_socket(&self) -> PathBuf {
        self.monitor_dir.socket()
    }

    /// TIM3 CCR1–CCR4 as the emulated timer holds them. In lockstep, read after an
    /// `Actuators` frame and before the next host frame: the image writes the compare values
    /// before it sends the frame, and nothing changes them until the next frame arrives.
    pub fn read_tim3_ccr(&mut self) -> Result<[u32; 4]> {
        let words = self.read_words(TIM3_CCR1_ADDR, 4)?;
        words
            .try_into()
            .map_err(|w: Vec<u32>| HostError::Failed(format!("expected 4 words, got {}", w.len())))
    }

    /// `count` 32-bit words of guest physical memory from `addr` (QMP `xp /Nwx`).
    pub fn read_words(&mut self, addr: u32, count: usize) -> Result<Vec<u32>> {
        let out = self.qmp.hmp(&format!("xp /{count}wx {addr:#x}"))?;
        let words = parse_xp_words(&out, addr)?;
        if words.len() != count {
            fail!("xp printed {} words, wanted {count}: {out:?}", words.len());
        }
        Ok(words)
    }

    /// A human-monitor command through QMP; returns its text output.
    pub fn hmp(&mut self, command_line: &str) -> Result<String> {
        self.qmp.hmp(command_line)
    }

    /// What QEMU wrote to stderr so far (last 8 KiB).
    pub fn stderr(&self) -> String {
        self.stderr.lock().map(|s| s.clone()).unwrap_or_default()
    }

    fn read_frame(&mut self, deadline: Instant) -> Result<Vec<u8>> {
        let mut link = self.link()?;
        let mut frame = Vec::new();
        let mut byte = [0u8; 1];
        loop {
            match link.recv(&mut byte, deadline) {
                Ok(0) => fail!("no frame before the startup timeout"),
                Ok(_) if byte[0] == 0 && frame.is_empty() => {} // a lone delimiter
                Ok(_) => {
                    frame.push(byte[0]);
                    if byte[0] == 0 {
                        return Ok(frame);
                    }
                }
                Err(e) if e.kind() == ErrorKind::BrokenPipe => {
                    fail!("QEMU closed USART1; stderr: {}", self.stderr())
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// The QEMU process, killed and reaped on drop.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A directory of mode 0700 under the temporary directory, made by this process for one board's
/// QMP socket, and removed (with the socket) on drop.
struct MonitorDir {
    path: PathBuf,
}

/// `sun_path` holds 108 bytes, the terminating NUL included.
const MAX_SOCKET_PATH: usize = 107;

impl MonitorDir {
    const SOCKET: &str = "qmp.sock";

    fn create() -> Result<Self> {
        Self::create_in(&std::env::temp_dir())
    }

    fn create_in(base: &Path) -> Result<Self> {
        static NEXT: AtomicU32 = AtomicU32::new(0);
        let pid = std::process::id();
        // `mkdir` fails on a name that exists, so a directory someone else made beforehand is
        // never used; a few such names are skipped, more are an error.
        for _ in 0..16 {
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            let path = base.join(format!("hilrig-qmp-{pid}-{n}"));
            match std::fs::DirBuilder::new().mode(0o700).create(&path) {
                Ok(()) => {
                    let dir = Self { path };
                    // Exactly 0700 whatever the umask.
                    std::fs::set_permissions(&dir.path, std::fs::Permissions::from_mode(0o700))
                        .doing_with(|| format!("setting the mode of {}", dir.path.display()))?;
                    let socket = dir.socket();
                    if socket.as_os_str().len() > MAX_SOCKET_PATH {
                        fail!(
                            "the QMP socket path {} is longer than a Unix socket allows: set TMPDIR \
                         to a shorter directory",
                            socket.display()
                        );
                    }
                    return Ok(dir);
                }
                Err(e) if e.kind() == ErrorKind::AlreadyExists => continue,
                Err(e) => {
                    return Err(
                        HostError::from(e).while_doing(format!("creating {}", path.display()))
                    );
                }
            }
        }
        fail!(
            "could not create a private directory for QEMU's monitor in {}: the names are taken",
            base.display()
        )
    }

    fn socket(&self) -> PathBuf {
        self.path.join(Self::SOCKET)
    }
}

impl Drop for MonitorDir {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.path) {
            tracing::warn!("removing {}: {e}", self.path.display());
        }
    }
}

/// `path` as a value in a QEMU option list, where a comma is written `,,`.
fn qemu_option_value(path: &Path) -> Result<String> {
    let text = path
        .to_str()
        .ok_or_else(|| HostError::Failed(format!("{} is not UTF-8", path.display())))?;
    Ok(text.replace(',', ",,"))
}

fn connect(
    child: &mut Child,
    socket: &Path,
    deadline: Instant,
    stderr: &Mutex<String>,
) -> Result<UnixStream> {
    loop {
        if let Some(status) = child.try_wait()? {
            // Let the drain thread catch up with QEMU's last words.
            std::thread::sleep(Duration::from_millis(50));
            let err = stderr.lock().map(|s| s.clone()).unwrap_or_default();
            fail!("qemu-system-arm exited ({status}): {}", err.trim());
        }
        match UnixStream::connect(socket) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() >= deadline => {
                return Err(HostError::from(e)
                    .while_doing(format!("QEMU did not open {}", socket.display())));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

fn drain_into(mut pipe: impl Read + Send + 'static, sink: Arc<Mutex<String>>) {
    const KEEP: usize = 8192;
    std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        while let Ok(n @ 1..) = pipe.read(&mut buf) {
            let Ok(mut s) = sink.lock() else { return };
            s.push_str(&String::from_utf8_lossy(&buf[..n]));
            if s.len() > KEEP {
                let cut = s.len() - KEEP;
                let cut = (cut..s.len())
                    .find(|&i| s.is_char_boundary(i))
                    .unwrap_or(s.len());
                s.drain(..cut);
            }
        }
    });
}

/// The QEMU Machine Protocol: one JSON object per line, asynchronous events interleaved.
struct Qmp {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Qmp {
    fn handshake(stream: UnixStream, timeout: Duration) -> Result<Self> {
        stream.set_read_timeout(Some(timeout))?;
        let writer = stream.try_clone()?;
        let mut qmp = Self {
            reader: BufReader::new(stream),
            writer,
        };
        let greeting = qmp.read_message()?;
        if greeting.get("QMP").is_none() {
            fail!("not a QMP greeting: {greeting}");
        }
        qmp.execute(&serde_json::json!({ "execute": "qmp_capabilities" }))?;
        Ok(qmp)
    }

    fn hmp(&mut self, command_line: &str) -> Result<String> {
        let reply = self.execute(&serde_json::json!({
            "execute": "human-monitor-command",
            "arguments": { "command-line": command_line },
        }))?;
        reply
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| HostError::Failed(format!("human-monitor-command returned {reply}")))
    }

    /// Send a command; return its `return` value, skipping events.
    fn execute(&mut self, command: &serde_json::Value) -> Result<serde_json::Value> {
        let mut line = serde_json::to_vec(command)?;
        line.push(b'\n');
        self.writer.write_all(&line).doing("writing to QMP")?;
        loop {
            let msg = self.read_message()?;
            if let Some(ret) = parse_reply(&msg)? {
                return Ok(ret);
            }
        }
    }

    fn read_message(&mut self) -> Result<serde_json::Value> {
        let mut line = String::new();
        let n = self.reader.read_line(&mut line).doing("reading from QMP")?;
        if n == 0 {
            fail!("QMP closed");
        }
        serde_json::from_str(&line).doing_with(|| format!("QMP sent {line:?}"))
    }
}

/// `Some(return value)` for a reply, `None` for an event, an error for `{"error": ...}`.
fn parse_reply(msg: &serde_json::Value) -> Result<Option<serde_json::Value>> {
    if let Some(ret) = msg.get("return") {
        return Ok(Some(ret.clone()));
    }
    if let Some(err) = msg.get("error") {
        let class = err.get("class").and_then(|c| c.as_str()).unwrap_or("?");
        let desc = err.get("desc").and_then(|d| d.as_str()).unwrap_or("?");
        fail!("QMP error {class}: {desc}");
    }
    if msg.get("event").is_some() {
        return Ok(None);
    }
    fail!("unexpected QMP message {msg}")
}

/// The words of `xp /Nwx ADDR` output: lines `00000000ADDR: 0xWORD 0xWORD ...`, one per 16
/// bytes. Checks that the first line starts at `addr` and lines are contiguous.
fn parse_xp_words(text: &str, addr: u32) -> Result<Vec<u32>> {
    let mut words = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
        let (at, rest) = line
            .split_once(':')
            .ok_or_else(|| HostError::Failed(format!("xp line without an address: {line:?}")))?;
        let at = u64::from_str_radix(at.trim(), 16).doing_with(|| format!("xp address {at:?}"))?;
        let expected = u64::from(addr) + 4 * words.len() as u64;
        if at != expected {
            fail!("xp line at {at:#x}, expected {expected:#x}: {text:?}");
        }
        for word in rest.split_whitespace() {
            let hex = word
                .strip_prefix("0x")
                .ok_or_else(|| HostError::Failed(format!("xp word {word:?} is not hex")))?;
            words.push(u32::from_str_radix(hex, 16).doing_with(|| format!("xp word {word:?}"))?);
        }
    }
    if words.is_empty() {
        fail!("xp printed no words: {text:?}");
    }
    Ok(words)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ccr_matches_the_firmware_formula() {
        // The same points firmware/stm32/src/pwm.rs asserts at compile time.
        assert_eq!(ccr_from_pwm(0), 0);
        assert_eq!(ccr_from_pwm(65535), PWM_PERIOD_TICKS);
        assert_eq!(ccr_from_pwm(32768), 4200);
        // Paper's hover, Pw ≈ 17.3 % (docs/controller.md §4): 0.173 × 65535 = 11337.6 → 11338.
        assert_eq!(ccr_from_pwm(11338), 1453);
        // Monotone, and never more than one tick per step.
        for pwm in 1..=u16::MAX {
            let d = ccr_from_pwm(pwm) - ccr_from_pwm(pwm - 1);
            assert!(d <= 1, "step at {pwm}");
        }
    }

    #[test]
    fn parses_xp_output() {
        let text = "0000000040000434: 0x000005ad 0x000005ae 0x00000000 0x000020d0\r\n";
        let words = parse_xp_words(text, TIM3_CCR1_ADDR).unwrap();
        assert_eq!(words, [0x5ad, 0x5ae, 0, 0x20d0]);
    }

    #[test]
    fn parses_multiline_xp_output() {
        let text = "0000000040000430: 0x00000001 0x00000002 0x00000003 0x00000004\r\n\
                    0000000040000440: 0x00000005\r\n";
        assert_eq!(parse_xp_words(text, 0x4000_0430).unwrap(), [1, 2, 3, 4, 5]);
    }

    #[test]
    fn rejects_xp_output_for_another_address_or_garbage() {
        let text = "0000000040000438: 0x00000000\r\n";
        assert!(parse_xp_words(text, TIM3_CCR1_ADDR).is_err());
        assert!(parse_xp_words("Cannot access memory\r\n", TIM3_CCR1_ADDR).is_err());
        assert!(parse_xp_words("", TIM3_CCR1_ADDR).is_err());
        assert!(parse_xp_words("0000000040000434: 12\r\n", TIM3_CCR1_ADDR).is_err());
    }

    #[test]
    fn qmp_replies_events_and_errors() {
        let ret: serde_json::Value = serde_json::from_str(r#"{"return": "text\r\n"}"#).unwrap();
        assert_eq!(
            parse_reply(&ret).unwrap(),
            Some(serde_json::json!("text\r\n"))
        );
        let event: serde_json::Value = serde_json::from_str(
            r#"{"timestamp": {"seconds": 1, "microseconds": 2}, "event": "STOP"}"#,
        )
        .unwrap();
        assert_eq!(parse_reply(&event).unwrap(), None);
        let err: serde_json::Value =
            serde_json::from_str(r#"{"error": {"class": "GenericError", "desc": "bad"}}"#).unwrap();
        let msg = parse_reply(&err).unwrap_err().to_string();
        assert!(msg.contains("GenericError") && msg.contains("bad"), "{msg}");
    }

    #[test]
    fn missing_qemu_says_what_to_install() {
        let elf = std::env::current_exe().unwrap(); // any existing file
        let opts = QemuOptions {
            qemu: PathBuf::from("/nonexistent/qemu-system-arm"),
            ..QemuOptions::default()
        };
        let err = QemuBoard::launch(&elf, &opts).err().unwrap().to_string();
        assert!(
            err.contains("install the Debian package qemu-system-arm"),
            "{err}"
        );
    }

    #[test]
    fn missing_image_says_how_to_build_it() {
        let err = QemuBoard::launch(Path::new("/nonexistent.elf"), &QemuOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("cargo xtask firmware"), "{err}");
    }

    /// The image `cargo xtask firmware` builds with `--features qemu`, or `$HILRIG_QEMU_ELF`.
    fn qemu_elf() -> PathBuf {
        crate::boards::default_qemu_elf()
    }

    /// Needs qemu-system-arm and the built image; fails (does not skip) without them, because CI
    /// installs both and a silently skipped emulator test would hide a broken image.
    fn launch_test_board() -> QemuBoard {
        let status = Command::new("qemu-system-arm").arg("--version").output();
        assert!(
            status.is_ok_and(|o| o.status.success()),
            "qemu-system-arm is not installed: install the Debian package qemu-system-arm \
             (apt-get install qemu-system-arm)"
        );
        let elf = qemu_elf();
        assert!(
            elf.is_file(),
            "{} missing: run `cargo xtask firmware` (or set HILRIG_QEMU_ELF)",
            elf.display()
        );
        QemuBoard::launch(&elf, &QemuOptions::default()).unwrap()
    }

    #[test]
    fn image_boots_and_tim3_reads_back_through_qmp() {
        let mut board = launch_test_board();
        let frame = board.boot_frame();
        assert!(
            frame.len() > 3 && frame.ends_with(&[0]),
            "boot frame {frame:02x?}"
        );
        // The image configured TIM3 for 10 kHz, and the compare values are a duty's.
        assert_eq!(
            board.read_words(TIM3_ARR_ADDR, 1).unwrap(),
            [PWM_PERIOD_TICKS - 1]
        );
        let ccr = board.read_tim3_ccr().unwrap();
        assert!(ccr.iter().all(|&c| c <= PWM_PERIOD_TICKS), "{ccr:?}");
        let status = board.hmp("info status").unwrap();
        assert!(status.contains("running"), "{status}");
    }

    /// The socket inodes (`socket:[N]`) among the open descriptors of process `pid`.
    fn socket_inodes(pid: u32) -> std::collections::BTreeSet<u64> {
        std::fs::read_dir(format!("/proc/{pid}/fd"))
            .unwrap()
            .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
            .filter_map(|target| {
                let target = target.to_str()?;
                target
                    .strip_prefix("socket:[")?
                    .strip_suffix(']')?
                    .parse()
                    .ok()
            })
            .collect()
    }

    /// The inodes of the TCP sockets (any state) in the network namespace of process `pid`.
    fn tcp_inodes(pid: u32) -> std::collections::BTreeSet<u64> {
        let mut inodes = std::collections::BTreeSet::new();
        for table in ["tcp", "tcp6"] {
            let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else {
                continue; // no IPv6
            };
            for line in text.lines().skip(1) {
                // sl local rem st queues timer retrnsmt uid timeout inode ...
                if let Some(inode) = line.split_whitespace().nth(9) {
                    inodes.insert(inode.parse().unwrap());
                }
            }
        }
        inodes
    }

    /// A TCP monitor on loopback is open to every local user; QEMU must hold no TCP socket.
    #[test]
    fn qemu_opens_no_tcp_socket() {
        let board = launch_test_board();
        let pid = board.pid();
        let sockets = socket_inodes(pid);
        assert!(!sockets.is_empty(), "QEMU holds its QMP socket");
        let tcp_sockets = tcp_inodes(pid);
        let tcp: Vec<_> = sockets.intersection(&tcp_sockets).collect();
        assert!(tcp.is_empty(), "QEMU has TCP sockets open: inodes {tcp:?}");
    }

    #[test]
    fn qmp_socket_is_alone_in_a_private_directory_removed_on_drop() {
        use std::os::unix::fs::{FileTypeExt, MetadataExt};
        let mut board = launch_test_board();
        let socket = board.qmp_socket();
        let dir = socket.parent().unwrap().to_path_buf();
        let meta = std::fs::symlink_metadata(&dir).unwrap();
        assert!(meta.is_dir(), "{}", dir.display());
        assert_eq!(meta.mode() & 0o7777, 0o700, "mode of {}", dir.display());
        let me = std::fs::metadata("/proc/self").unwrap().uid();
        assert_eq!(meta.uid(), me, "{} belongs to this user", dir.display());
        let entries: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap())
            .collect();
        assert_eq!(entries.len(), 1, "{entries:?}");
        assert_eq!(entries[0].path(), socket);
        assert!(entries[0].file_type().unwrap().is_socket(), "{entries:?}");
        // The board's own connection is the one QEMU serves.
        assert!(board.hmp("info status").unwrap().contains("running"));
        drop(board);
        assert!(!dir.exists(), "{} left behind", dir.display());
    }

    #[test]
    fn monitor_dirs_are_fresh_private_and_removed() {
        use std::os::unix::fs::MetadataExt;
        let a = MonitorDir::create().unwrap();
        let b = MonitorDir::create().unwrap();
        assert_ne!(a.path, b.path);
        for d in [&a, &b] {
            let meta = std::fs::symlink_metadata(&d.path).unwrap();
            assert!(meta.is_dir());
            assert_eq!(meta.mode() & 0o7777, 0o700, "{}", d.path.display());
            assert!(d.path.starts_with(std::env::temp_dir()));
            assert_eq!(d.socket().parent(), Some(d.path.as_path()));
        }
        std::fs::write(a.path.join("left-over"), b"x").unwrap();
        let (pa, pb) = (a.path.clone(), b.path.clone());
        drop(a);
        drop(b);
        assert!(!pa.exists() && !pb.exists());
    }

    #[test]
    fn directories_made_beforehand_are_skipped() {
        use std::os::unix::fs::PermissionsExt;
        let base = tempfile::tempdir().unwrap();
        // The names the next `create_in` would try first, made world-writable as another user
        // could make them.
        let next = {
            let probe = MonitorDir::create_in(base.path()).unwrap();
            let name = probe.path.file_name().unwrap().to_str().unwrap();
            name.rsplit('-').next().unwrap().parse::<u32>().unwrap() + 1
        };
        let squatted: Vec<PathBuf> = (next..next + 4)
            .map(|n| {
                let p = base
                    .path()
                    .join(format!("hilrig-qmp-{}-{n}", std::process::id()));
                std::fs::create_dir(&p).unwrap();
                std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o777)).unwrap();
                p
            })
            .collect();
        let dir = MonitorDir::create_in(base.path()).unwrap();
        assert!(!squatted.contains(&dir.path), "{}", dir.path.display());
        drop(dir);
        for p in &squatted {
            let mode = std::fs::metadata(p).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o777, "{} is left as it was", p.display());
        }
    }

    #[test]
    fn commas_in_the_socket_path_are_escaped_for_qemu() {
        assert_eq!(
            qemu_option_value(Path::new("/tmp/a,b/qmp.sock")).unwrap(),
            "/tmp/a,,b/qmp.sock"
        );
    }
}
