//! Waiting on a pipe: a read that spins before it sleeps. A read that finds nothing yields the
//! CPU and tries again until the spin has passed, then waits in `ppoll`. A pipe has no kernel
//! worker between its ends (a pty has: there, spinning keeps a core from it), so in lockstep,
//! where the next frame follows the reply within microseconds, it is read without a wake-up.
//! Both ends of the virtual board's pipes wait this way: the board on its stdin, the rig in its
//! `PipeLink`.

use std::fs::File;
use std::io::{self, Read};
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::fcntl::{FcntlArg, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;

/// Make reads of `file` return at once when it is empty (a spinning read needs it).
pub fn set_nonblocking(file: &File) -> io::Result<()> {
    let flags = OFlag::from_bits_retain(fcntl(file, FcntlArg::F_GETFL)?);
    fcntl(file, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK))?;
    Ok(())
}

/// Read what `file` has: `Some(n)` bytes (0 once the writer is gone), or `None` when `deadline`
/// passes first. With a `spin` (then `file` must be non-blocking: [`set_nonblocking`]) the wait
/// spins for up to `spin` first; without one it goes to `ppoll` at once, so the read after it
/// never finds the pipe empty.
pub fn read_spinning(
    file: &mut File,
    buf: &mut [u8],
    spin: Duration,
    deadline: Option<Instant>,
) -> io::Result<Option<usize>> {
    let spin_until = (!spin.is_zero()).then(|| Instant::now() + spin);
    let mut try_read = spin_until.is_some();
    loop {
        if try_read {
            match file.read(buf) {
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                done => return done.map(Some),
            }
        }
        try_read = true;
        let left = match deadline {
            Some(d) => match d.checked_duration_since(Instant::now()) {
                Some(left) if !left.is_zero() => Some(left),
                _ => return Ok(None),
            },
            None => None,
        };
        if spin_until.is_some_and(|until| Instant::now() < until) {
            std::thread::yield_now();
            continue;
        }
        let mut fds = [PollFd::new(file.as_fd(), PollFlags::POLLIN)];
        match ppoll(&mut fds, left.map(TimeSpec::from_duration), None) {
            Ok(0) | Err(Errno::EINTR) => try_read = false,
            // Readable, or the writer is gone (then the read says 0).
            Ok(_) => {}
            Err(e) => return Err(e.into()),
        }
    }
}
