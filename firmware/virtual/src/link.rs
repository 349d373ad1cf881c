//! The board loop: bytes from a reader thread into the board, its answers out, the failsafe
//! polled every millisecond in between.

use std::io::{self, BufWriter, Read, Write};
use std::os::fd::OwnedFd;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::Result;
use firmware_core::{Board, BoardInfo, BoardIo};

/// How often the failsafe is checked when no bytes arrive.
const POLL_PERIOD: Duration = Duration::from_millis(1);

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

/// Read until EOF or error (a pty master reads EIO on hangup), handing chunks to `tx`.
fn read_loop(mut reader: impl Read, tx: mpsc::SyncSender<Vec<u8>>) {
    let mut buf = [0u8; 512];
    loop {
        match reader.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => {
                if tx.send(buf[..n].to_vec()).is_err() {
                    return;
                }
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(_) => return,
        }
    }
}

/// Run a board on `reader`/`writer` until the link closes.
///
/// `keepalive` is a pty slave descriptor held open (with a deadline) until the peer has had
/// time to open the device: without it, the master would read a hangup before anyone connected.
pub fn serve(
    info: BoardInfo,
    reader: impl Read + Send + 'static,
    writer: impl Write,
    keepalive: Option<(OwnedFd, Duration)>,
) -> Result<()> {
    // Bounded: a host that floods the link is throttled by the reader thread, not buffered.
    let (tx, rx) = mpsc::sync_channel::<Vec<u8>>(64);
    thread::Builder::new()
        .name("link-reader".into())
        .spawn(move || read_loop(reader, tx))?;

    let mut io = HostIo {
        out: BufWriter::new(writer),
        started: Instant::now(),
        failed: None,
    };
    let mut keepalive = keepalive.map(|(fd, grace)| (fd, Instant::now() + grace));
    let mut board = Board::new(info);
    board.boot(&mut io);

    loop {
        if !io.flush() {
            break;
        }
        match rx.recv_timeout(POLL_PERIOD) {
            Ok(bytes) => {
                // The peer is there: from now on a hangup means it left.
                keepalive = None;
                board.on_bytes(&bytes, &mut io);
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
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
    use std::io::Cursor;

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
            Cursor::new(Vec::new()),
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
