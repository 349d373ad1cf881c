//! The board loop: one thread reads and answers each burst of bytes; a watchdog thread checks
//! the failsafe in between — within a millisecond of the moment it could trip, and otherwise
//! asleep, so a steady stream of frames costs it one wake-up per failsafe timeout.
//!
//! On a tty a plain blocking `read` is the cheapest wait. Measured round trips over a pty on the
//! 2-core CI VM (a throwaway C ping-pong with this protocol's frame sizes, not in the
//! repository; `trial_speed`'s `pty floor` row is the committed measure of the blocked case):
//! ~20–30 µs with both ends blocked in `read`, ~40 µs when either end waits in `poll` first,
//! ~60 µs when both spin on non-blocking reads — spinning keeps a core from the kernel worker
//! that moves tty bytes from one end to the other. A pipe has no such worker: there the rig asks
//! for a [`Spinning`] read in lockstep ([`crate::pipe`]). The
//! failsafe, the only thing that must happen without bytes, runs on its own thread.

use std::io::{self, BufWriter, Read, Write};
use std::os::fd::OwnedFd;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use crate::error::Result;
use firmware_core::{Board, BoardInfo, BoardIo, Controller};

/// How often the watchdog checks the failsafe once it could trip.
const WATCHDOG_PERIOD: Duration = Duration::from_millis(1);

/// The virtual board's hardware: a byte sink, no PWM pins, a monotonic clock.
struct HostIo<W: Write> {
    out: BufWriter<W>,
    started: Instant,
    /// The first write error: after it the link is gone and the loop ends.
    failed: Option<io::Error>,
}

impl<W: Write> BoardIo for HostIo<W> {
    fn send(&mut self, bytes: &[u8]) {
        if self.failed.is_none()
            && let Err(e) = self.out.write_all(bytes)
        {
            self.failed = Some(e);
        }
    }
    fn set_pwm(&mut self, _pwm: [u16; 4]) {}
    fn now_us(&self) -> u64 {
        u64::try_from(self.started.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

impl<W: Write> HostIo<W> {
    /// Push out what the board said; `false` once the link is gone.
    fn flush(&mut self) -> bool {
        if self.failed.is_none()
            && let Err(e) = self.out.flush()
        {
            self.failed = Some(e);
        }
        self.failed.is_none()
    }
}

/// The board's stdin when it is a pipe and the rig asked for a spin: each read spins for up to
/// `spin` before it sleeps ([`crate::pipe`]).
pub struct Spinning {
    file: std::fs::File,
    spin: Duration,
}

impl Spinning {
    /// `file` set non-blocking, each read spinning for up to `spin`.
    pub fn new(file: std::fs::File, spin: Duration) -> io::Result<Self> {
        crate::pipe::set_nonblocking(&file)?;
        Ok(Self { file, spin })
    }
}

impl Read for Spinning {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        // Without a deadline the wait ends only with bytes or the writer's close.
        crate::pipe::read_spinning(&mut self.file, buf, self.spin, None).map(|n| n.unwrap_or(0))
    }
}

/// What both threads touch.
struct Shared<W: Write, U> {
    board: Board<U>,
    io: HostIo<W>,
    /// The pty slave held open until the peer is in, and until when.
    keepalive: Option<(OwnedFd, Instant)>,
    /// When the reader last handed the board bytes.
    last_bytes: Instant,
    /// The reader has stopped: the watchdog ends too.
    done: bool,
}

/// Run a board on `reader`/`writer` until the link closes (EOF, or EIO on a pty hangup).
///
/// `keepalive` is a pty slave descriptor held open (with a deadline) until the peer has had
/// time to open the device: without it, the master would read a hangup before anyone connected.
/// Dropping it when the deadline passes with nobody there makes the blocked `read` fail, which
/// ends the board.
pub fn serve(
    info: BoardInfo,
    reader: impl Read,
    writer: impl Write + Send,
    keepalive: Option<(OwnedFd, Duration)>,
) -> Result<()> {
    serve_board(Board::new(info), reader, writer, keepalive)
}

/// [`serve`] for a board already built (with a controller of its own, say).
pub fn serve_board<U: Controller<f32> + Send>(
    mut board: Board<U>,
    mut reader: impl Read,
    writer: impl Write + Send,
    keepalive: Option<(OwnedFd, Duration)>,
) -> Result<()> {
    let mut io = HostIo {
        out: BufWriter::new(writer),
        started: Instant::now(),
        failed: None,
    };
    board.boot(&mut io);
    let shared = Mutex::new(Shared {
        board,
        io,
        keepalive: keepalive.map(|(fd, grace)| (fd, Instant::now() + grace)),
        last_bytes: Instant::now(),
        done: false,
    });
    std::thread::scope(|scope| {
        scope.spawn(|| watchdog(&shared));
        pump(&shared, &mut reader);
    });

    let s = shared
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let stats = s.board.link_stats();
    eprintln!(
        "firmware-virtual: link closed ({} good frames, {} bad)",
        stats.frames_ok,
        stats.bad_frames()
    );
    Ok(())
}

fn lock<W: Write, U>(shared: &Mutex<Shared<W, U>>) -> std::sync::MutexGuard<'_, Shared<W, U>> {
    shared
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The board's own clock: polls it (failsafe, watchdog) while no bytes arrive, sleeping until
/// the next time anything can trip, and drops a held keepalive at its deadline.
fn watchdog<W: Write, U: Controller<f32>>(shared: &Mutex<Shared<W, U>>) {
    let mut nap = WATCHDOG_PERIOD;
    loop {
        std::thread::sleep(nap);
        let mut s = lock(shared);
        if s.done {
            break;
        }
        let Shared {
            board,
            io,
            keepalive,
            last_bytes,
            ..
        } = &mut *s;
        board.poll(io);
        // No valid frame can be older than the last bytes: until they are a failsafe
        // timeout old, nothing can trip (a keepalive, when held, is checked as often).
        let quiet_until = *last_bytes + Duration::from_millis(board.failsafe_timeout_ms());
        nap = if keepalive.is_some() {
            WATCHDOG_PERIOD
        } else {
            quiet_until
                .saturating_duration_since(Instant::now())
                .max(WATCHDOG_PERIOD)
        };
        if !io.flush() {
            break;
        }
        if keepalive
            .as_ref()
            .is_some_and(|(_, deadline)| Instant::now() >= *deadline)
        {
            *keepalive = None;
        }
    }
}

/// Bytes from the host into the board until the link closes (or the host stops reading).
fn pump<W: Write, U: Controller<f32>>(shared: &Mutex<Shared<W, U>>, reader: &mut impl Read) {
    let mut buf = [0u8; 512];
    // The Hello.
    let mut open = lock(shared).io.flush();
    while open {
        match reader.read(&mut buf) {
            Ok(0) => open = false,
            Ok(n) => {
                let mut s = lock(shared);
                // The peer is there: from now on a hangup means it left.
                s.keepalive = None;
                s.last_bytes = Instant::now();
                let Shared { board, io, .. } = &mut *s;
                board.on_bytes(&buf[..n], io);
                open = io.flush();
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => open = false,
        }
    }
    lock(shared).done = true;
}

#[cfg(test)]
mod tests {
    use protocol::{BoardFrame, Decoder};

    use super::*;

    /// A spinning read takes bytes that come after its spin and reads the writer's close as
    /// the end, as a blocking one does.
    #[test]
    fn a_spinning_read_gets_late_bytes_and_the_end() {
        let (rx, mut tx) = std::io::pipe().unwrap();
        let file = std::fs::File::from(std::os::fd::OwnedFd::from(rx));
        let mut reader = Spinning::new(file, Duration::from_micros(50)).unwrap();
        let writer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            tx.write_all(b"frame").unwrap();
        });
        let mut buf = [0u8; 16];
        let n = reader.read(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"frame");
        writer.join().unwrap();
        assert_eq!(reader.read(&mut buf).unwrap(), 0, "the writer closed");
    }

    #[test]
    fn eof_ends_the_loop_after_the_hello() {
        let mut out = Vec::new();
        serve(
            BoardInfo {
                kind: protocol::BoardKind::Virtual,
                firmware_version: [0, 1, 0],
                build_hash: 0,
            },
            // Reads EOF at once.
            std::fs::File::open("/dev/null").unwrap(),
            &mut out,
            None,
        )
        .unwrap();
        let mut frames = Vec::new();
        Decoder::<BoardFrame>::new().feed(&out, |f| frames.push(f.unwrap()));
        assert!(
            matches!(frames.as_slice(), [BoardFrame::Hello(_)]),
            "{frames:?}"
        );
    }
}
