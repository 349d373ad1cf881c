//! The board loop, on one thread: bytes in, the board's answers out, the failsafe polled every
//! millisecond in between.
//!
//! After each burst of traffic the loop spins (zero-timeout `poll`) for a short while before it
//! blocks again. In lockstep the next frame follows the answer within microseconds, and waking a
//! sleeping thread on an idle VM costs tens of them: with a reader thread and a blocking wait per
//! direction, the round trip over a pty was ~86 µs; spinning through the gap removes the wake-ups.

use std::io::{self, BufWriter, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

use anyhow::Result;
use firmware_core::{Board, BoardInfo, BoardIo};

/// How often the failsafe is checked when no bytes arrive, ms.
const POLL_PERIOD_MS: u16 = 1;

/// How long to keep spinning after the last byte before blocking again.
const SPIN: Duration = Duration::from_micros(300);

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

/// Run a board on `reader`/`writer` until the link closes (EOF, or EIO on a pty hangup).
///
/// `keepalive` is a pty slave descriptor held open (with a deadline) until the peer has had
/// time to open the device: without it, the master would read a hangup before anyone connected.
pub fn serve(
    info: BoardInfo,
    mut reader: impl Read + AsFd,
    writer: impl Write,
    keepalive: Option<(OwnedFd, Duration)>,
) -> Result<()> {
    let mut io = HostIo {
        out: BufWriter::new(writer),
        started: Instant::now(),
        failed: None,
    };
    let mut keepalive = keepalive.map(|(fd, grace)| (fd, Instant::now() + grace));
    let mut board = Board::new(info);
    board.boot(&mut io);
    let mut buf = [0u8; 512];
    let mut last_bytes: Option<Instant> = None;

    loop {
        if !io.flush() {
            break;
        }
        let spinning = last_bytes.is_some_and(|t| t.elapsed() < SPIN);
        let timeout = if spinning {
            PollTimeout::ZERO
        } else {
            PollTimeout::from(POLL_PERIOD_MS)
        };
        let ready = {
            let mut fds = [PollFd::new(reader.as_fd(), PollFlags::POLLIN)];
            match poll(&mut fds, timeout) {
                Ok(n) => n > 0,
                Err(Errno::EINTR) => false,
                Err(_) => break,
            }
        };
        if ready {
            match reader.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    // The peer is there: from now on a hangup means it left.
                    keepalive = None;
                    last_bytes = Some(Instant::now());
                    board.on_bytes(&buf[..n], &mut io);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(_) => break,
            }
        } else if spinning {
            std::hint::spin_loop();
        }
        if keepalive
            .as_ref()
            .is_some_and(|(_, deadline)| Instant::now() >= *deadline)
        {
            keepalive = None;
        }
        board.poll(&mut io);
    }
    let stats = board.link_stats();
    eprintln!(
        "firmware-virtual: link closed ({} good frames, {} bad)",
        stats.frames_ok,
        stats.bad_frames()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use protocol::{BoardFrame, Decoder};

    use super::*;

    #[test]
    fn eof_ends_the_loop_after_the_hello() {
        let mut out = Vec::new();
        serve(
            BoardInfo {
                kind: protocol::BoardKind::Virtual,
                firmware_version: [0, 1, 0],
                build_hash: 0,
            },
            // Reads EOF at once, and polls readable.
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
