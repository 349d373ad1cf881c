//! Byte links between the rig and a board outside this process: serial ports (and the virtual
//! board's pty), TCP, pipes (the QEMU board's USART1). Each is a blocking [`Link`] driven by the
//! trial thread.
use std::io::{self, Read, Write};
use std::net::TcpStream;
use std::os::fd::{AsRawFd, BorrowedFd};
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios;
use serialport::SerialPort;

pub use rig_core::link::{InProcessLink, Link};

fn remaining(deadline: Instant) -> Option<Duration> {
    let left = deadline.saturating_duration_since(Instant::now());
    (!left.is_zero()).then_some(left)
}

/// The link `name` is gone: its other end closed.
fn closed(name: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::BrokenPipe,
        format!("{name}: the other end closed"),
    )
}

/// An I/O error of the link `name`, kind kept, the link named.
fn named(name: &str, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{name}: {e}"))
}

/// A serial port (a physical board, or the virtual board's pseudo-terminal).
///
/// Long waits (lockstep's, the handshake's) are one plain blocking `read` with the termios
/// inter-byte timer as its timeout (`VMIN = 0`, `VTIME` = 100 ms): on a pty that is ~10 µs less
/// per round trip than waiting in `poll` first, and ~3× faster than spinning on non-blocking
/// reads, which keeps a core from the kernel worker that carries the bytes across (see
/// firmware/virtual/src/link.rs for the numbers). Waits shorter than `VTIME`'s 100 ms step —
/// real time's, where a reply is not waited for past its period — spin for up to `SPIN` and
/// then go through `poll` with the exact time left: between real-time periods both vCPUs go
/// idle, and waking a halted vCPU costs more than the spin (rtt p50 ~75 µs spinning, ~130 µs
/// without, on the CI VM). The spin is short because the trial thread spins at `SCHED_FIFO`
/// and holds its CPU meanwhile: the pty's bytes cross in a kernel worker of the normal class,
/// which must then share the other CPU with everything else (docs/reliability.md, "The reply
/// wait's spin").
pub struct SerialLink {
    port: serialport::TTYPort,
    name: String,
}

/// `VTIME`'s unit and the step a long wait re-checks its deadline at.
const VTIME_STEP: Duration = Duration::from_millis(100);

/// How long a short wait spins before it blocks: a reply comes at ~75 µs (p50) here. 100 µs
/// against the former 300 µs, seven soaks each: median misses 9 against 21 unloaded, 47 against
/// 89 with 50 viewers and an API client (docs/log/2026-12-23-reply-wait-spin.md).
const SPIN: Duration = Duration::from_micros(100);

impl SerialLink {
    /// Open `path` at `baud`, 8N1, no flow control.
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(10))
            .open_native()
            .map_err(|e| {
                io::Error::other(format!("opening serial port {path} at {baud} baud: {e}"))
            })?;
        let name = format!("serial {path} @ {baud}");
        let link = Self { port, name };
        let mut t = termios::tcgetattr(link.fd())
            .map_err(|e| io::Error::other(format!("{}: tcgetattr: {e}", link.name)))?;
        t.control_chars[termios::SpecialCharacterIndices::VMIN as usize] = 0;
        t.control_chars[termios::SpecialCharacterIndices::VTIME as usize] = 1;
        termios::tcsetattr(link.fd(), termios::SetArg::TCSANOW, &t)
            .map_err(|e| io::Error::other(format!("{}: tcsetattr: {e}", link.name)))?;
        Ok(link)
    }

    fn fd(&self) -> BorrowedFd<'_> {
        // SAFETY: the descriptor belongs to `self.port`, which outlives the borrow.
        unsafe { BorrowedFd::borrow_raw(self.port.as_raw_fd()) }
    }

    /// After a `read` of 0: the port hung up (a pty whose other end closed), or `VTIME` passed.
    fn hung_up(&self) -> bool {
        let mut fds = [PollFd::new(self.fd(), PollFlags::POLLIN)];
        matches!(poll(&mut fds, PollTimeout::ZERO), Ok(n) if n > 0)
            && fds[0].revents().is_some_and(|r| {
                r.intersects(PollFlags::POLLHUP | PollFlags::POLLERR | PollFlags::POLLNVAL)
            })
    }
}

impl Link for SerialLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        // Straight to write(2): the port's own `write` polls for writability first, a syscall
        // per frame that a blocking descriptor does not need.
        let mut rest = bytes;
        while !rest.is_empty() {
            match nix::unistd::write(self.fd(), rest) {
                Ok(0) => return Err(closed(&self.name)),
                Ok(n) => rest = &rest[n..],
                Err(Errno::EINTR) => {}
                Err(e) => return Err(named(&self.name, e.into())),
            }
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize> {
        loop {
            let Some(left) = remaining(deadline) else {
                return Ok(0);
            };
            if left >= VTIME_STEP {
                match nix::unistd::read(self.fd(), buf) {
                    Ok(0) if self.hung_up() => return Err(closed(&self.name)),
                    Ok(0) | Err(Errno::EINTR) => continue,
                    Ok(n) => return Ok(n),
                    Err(e) => return Err(named(&self.name, e.into())),
                }
            }
            let spin_until = Instant::now() + SPIN.min(left);
            while Instant::now() < spin_until {
                let mut fds = [PollFd::new(self.fd(), PollFlags::POLLIN)];
                if !matches!(poll(&mut fds, PollTimeout::ZERO), Ok(n) if n > 0) {
                    std::hint::spin_loop();
                    continue;
                }
                // Readable (or hung up): this read does not wait.
                match nix::unistd::read(self.fd(), buf) {
                    Ok(0) => return Err(closed(&self.name)),
                    Ok(n) => return Ok(n),
                    Err(Errno::EINTR) => continue,
                    Err(e) => return Err(named(&self.name, e.into())),
                }
            }
            let Some(left) = remaining(deadline) else {
                return Ok(0);
            };
            self.port
                .set_timeout(left)
                .map_err(|e| named(&self.name, io::Error::other(e)))?;
            match self.port.read(buf) {
                // A pty whose other end closed reads 0 (EOF) at once: the board is gone.
                Ok(0) => return Err(closed(&self.name)),
                Ok(n) => return Ok(n),
                Err(e) if e.kind() == io::ErrorKind::TimedOut => return Ok(0),
                // A signal (the server's SIGTERM handler, a profiler's) is not the board's
                // doing: wait out what is left of the deadline.
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(named(&self.name, e)),
            }
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

/// How long connecting to one address of a TCP board may take.
pub const TCP_CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// A TCP stream (a board behind a TCP bridge, or the virtual board's `--tcp`).
pub struct TcpLink {
    stream: TcpStream,
    name: String,
}

impl TcpLink {
    /// Connect to `addr` (each address it resolves to, for at most [`TCP_CONNECT_TIMEOUT`])
    /// with Nagle off: Nagle would hold every frame for tens of ms. The timeout keeps a board
    /// that is switched off from holding a trial, or an emergency stop, for the kernel's
    /// two-minute SYN retries.
    pub fn connect(addr: &str) -> io::Result<Self> {
        use std::net::ToSocketAddrs;
        let fail =
            |e: io::Error| io::Error::new(e.kind(), format!("connecting to tcp:{addr}: {e}"));
        let mut last = io::Error::new(io::ErrorKind::NotFound, "the name resolves to no address");
        for a in addr.to_socket_addrs().map_err(fail)? {
            match TcpStream::connect_timeout(&a, TCP_CONNECT_TIMEOUT) {
                Ok(stream) => return Self::from_stream(stream, format!("tcp:{addr}")),
                Err(e) => last = e,
            }
        }
        Err(fail(last))
    }

    /// Wrap a connected stream.
    pub fn from_stream(stream: TcpStream, name: String) -> io::Result<Self> {
        stream.set_nodelay(true)?;
        Ok(Self { stream, name })
    }
}

impl Link for TcpLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.stream.write_all(bytes)
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize> {
        loop {
            let Some(left) = remaining(deadline) else {
                return Ok(0);
            };
            self.stream.set_read_timeout(Some(left))?;
            match self.stream.read(buf) {
                Ok(0) => return Err(closed(&self.name)),
                Ok(n) => return Ok(n),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(0);
                }
                // A socket with a receive timeout is never restarted after a signal.
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(named(&self.name, e)),
            }
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

/// A pair of pipes: the virtual board's standard input and output, and the QEMU board's USART1
/// on the emulator's stdin and stdout (its `stdio` chardev). Each byte the image transmits is one
/// `write` on QEMU's side, which a pipe takes far more cheaply than a TCP socket with `nodelay`
/// (a segment, and the loopback's softirq, per byte): in a development probe the QEMU board's
/// lockstep round trip was ~30 % shorter.
///
/// With a `spin` (lockstep against the virtual board, which spins likewise) a wait reads
/// without blocking, yielding between tries, for up to `spin` before it sleeps in `ppoll`
/// ([`firmware_virtual::pipe`]): a round trip of a few microseconds instead of ~15
/// (docs/log/2026-12-25-pipe-spin.md).
pub struct PipeLink {
    tx: std::fs::File,
    rx: std::fs::File,
    name: String,
    spin: Duration,
}

/// How long a lockstep wait on the virtual board's pipes spins before it sleeps: longer than a
/// period's work on either side, recorded trials included.
pub const PIPE_SPIN: Duration = Duration::from_micros(50);

impl PipeLink {
    /// Writes go to `tx`, reads come from `rx`; each wait spins for up to `spin` first (none if
    /// `rx` cannot be made non-blocking).
    pub fn new(tx: std::fs::File, rx: std::fs::File, name: String, spin: Duration) -> Self {
        let spin = if spin.is_zero() || firmware_virtual::pipe::set_nonblocking(&rx).is_err() {
            Duration::ZERO
        } else {
            spin
        };
        Self { tx, rx, name, spin }
    }
}

impl Link for PipeLink {
    fn send(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.tx.write_all(bytes).map_err(|e| named(&self.name, e))
    }

    fn recv(&mut self, buf: &mut [u8], deadline: Instant) -> io::Result<usize> {
        match firmware_virtual::pipe::read_spinning(&mut self.rx, buf, self.spin, Some(deadline)) {
            Ok(None) => Ok(0),
            Ok(Some(0)) => Err(closed(&self.name)),
            Ok(Some(n)) => Ok(n),
            Err(e) => Err(named(&self.name, e)),
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::thread::JoinHandleExt;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    extern "C" fn ignore(_: libc::c_int) {}

    /// Run `recv` on a thread while signals without `SA_RESTART` hit it every 2 ms for 60 ms,
    /// then have `reply` send a byte: the wait must end with that byte, not with `EINTR`.
    fn survives_signals(mut link: impl Link + 'static, reply: impl FnOnce()) {
        use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
        let action = SigAction::new(
            SigHandler::Handler(ignore),
            SaFlags::empty(),
            SigSet::empty(),
        );
        // SAFETY: the handler does nothing, so it is async-signal-safe.
        unsafe { sigaction(Signal::SIGUSR1, &action) }.expect("sigaction");
        let waiting = Arc::new(AtomicBool::new(true));
        let flag = waiting.clone();
        let reader = std::thread::spawn(move || {
            let mut buf = [0u8; 8];
            // Under VTIME's step, so the short-wait path (spin, then the port's poll) is taken.
            let got = link.recv(&mut buf, Instant::now() + Duration::from_millis(90));
            flag.store(false, Ordering::SeqCst);
            got.map(|n| buf[..n].to_vec())
        });
        let thread = reader.as_pthread_t();
        let start = Instant::now();
        let mut hits = 0;
        while start.elapsed() < Duration::from_millis(60) && waiting.load(Ordering::SeqCst) {
            // SAFETY: `thread` is joinable until the join below, so the id is valid.
            assert_eq!(unsafe { libc::pthread_kill(thread, libc::SIGUSR1) }, 0);
            hits += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
        reply();
        let got = reader.join().expect("the reader panicked");
        assert!(hits > 10, "only {hits} signals were sent");
        assert_eq!(got.expect("recv failed under signals"), b"x");
    }

    #[test]
    fn a_serial_wait_outlasts_signals() {
        let pty = firmware_virtual::pty::Pty::open().unwrap();
        let link = SerialLink::open(&pty.slave_path().display().to_string(), 921_600).unwrap();
        let (_master_in, mut master_out, _slave) = pty.into_parts().unwrap();
        survives_signals(link, move || master_out.write_all(b"x").unwrap());
    }

    /// A pipe link on fresh pipes, waits spinning for `spin`, and the board's ends.
    fn pipes(spin: Duration) -> (PipeLink, std::fs::File, std::fs::File) {
        let (board_in, to_board) = std::io::pipe().unwrap();
        let (from_board, board_out) = std::io::pipe().unwrap();
        let link = PipeLink::new(
            std::fs::File::from(std::os::fd::OwnedFd::from(to_board)),
            std::fs::File::from(std::os::fd::OwnedFd::from(from_board)),
            "pipes".into(),
            spin,
        );
        (
            link,
            std::fs::File::from(std::os::fd::OwnedFd::from(board_in)),
            std::fs::File::from(std::os::fd::OwnedFd::from(board_out)),
        )
    }

    #[test]
    fn a_pipe_wait_outlasts_signals_spinning_or_not() {
        for spin in [Duration::ZERO, PIPE_SPIN] {
            let (link, _board_in, mut board_out) = pipes(spin);
            survives_signals(link, move || board_out.write_all(b"x").unwrap());
        }
    }

    /// Spinning or not, a pipe wait takes bytes that come after the spin, ends empty at its
    /// deadline, and says the board is gone when its end closes.
    #[test]
    fn a_pipe_wait_gets_late_bytes_keeps_its_deadline_and_sees_the_board_leave() {
        for spin in [Duration::ZERO, PIPE_SPIN] {
            let (mut link, mut board_in, mut board_out) = pipes(spin);
            link.send(b"ping").unwrap();
            let mut buf = [0u8; 8];
            board_in.read_exact(&mut buf[..4]).unwrap();
            assert_eq!(&buf[..4], b"ping");

            let late = std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                board_out.write_all(b"pong").unwrap();
                board_out
            });
            let n = link
                .recv(&mut buf, Instant::now() + Duration::from_secs(5))
                .unwrap();
            assert_eq!(&buf[..n], b"pong", "spin {spin:?}");
            let board_out = late.join().unwrap();

            let start = Instant::now();
            let n = link
                .recv(&mut buf, start + Duration::from_millis(30))
                .unwrap();
            let waited = start.elapsed();
            assert_eq!(n, 0, "spin {spin:?}");
            assert!(
                waited >= Duration::from_millis(30) && waited < Duration::from_secs(1),
                "spin {spin:?}: waited {waited:?} for a 30 ms deadline"
            );

            drop(board_out);
            let err = link
                .recv(&mut buf, Instant::now() + Duration::from_secs(5))
                .unwrap_err();
            assert_eq!(
                err.kind(),
                io::ErrorKind::BrokenPipe,
                "spin {spin:?}: {err}"
            );
        }
    }

    #[test]
    fn a_tcp_wait_outlasts_signals() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let link = TcpLink::connect(&addr.to_string()).unwrap();
        let (mut peer, _) = listener.accept().unwrap();
        survives_signals(link, move || peer.write_all(b"x").unwrap());
    }
}
