//! Stock ArduCopter in the loop: a board program that speaks the hilrig protocol to the rig on
//! standard input and output and drives ArduCopter's SITL build over its JSON physics
//! interface, in lockstep.
//!
//! `rig-server` runs it for `--board ardupilot:PATH` (`rig-server board-ardupilot --sitl
//! PATH`), on a raw pseudo-terminal like any `exec:` board. It starts SITL as a free instance in
//! a private directory with its own defaults file, connects a GCS to SITL's MAVLink port, feeds
//! it a still vehicle until its pre-arm checks pass, puts it in STABILIZE and only then says
//! `Hello`. The link rules are the board's link machine ([`firmware_core::link`]); this module
//! is the [`Flight`](firmware_core::link::Flight) behind it. See `docs/ardupilot.md`.

pub mod bridge;
pub mod frames;
pub mod json;
#[cfg(feature = "testing")]
pub mod peer;
pub mod sitl;
pub mod stack;

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use clap::Parser;
use firmware_core::BoardIo;
use firmware_core::link::LinkMachine;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

use crate::error::{BridgeError, Context, Result};

/// ArduCopter SITL as a hilrig board, on standard input and output.
#[derive(Debug, Clone, Parser)]
#[command(version, about)]
pub struct Args {
    /// ArduCopter's SITL binary (`./waf copter`: build/sitl/bin/arducopter).
    #[arg(long, value_name = "ARDUCOPTER")]
    pub sitl: PathBuf,
    /// One ArduPilot parameter (repeatable), after the bridge's own in SITL's defaults file.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<sitl::Param>,
    /// The vehicle's frame: ArduPilot's `FRAME_TYPE` and the motors' order.
    #[arg(long, value_enum, default_value_t = frames::Frame::Plus)]
    pub frame: frames::Frame,
}

/// The board's hardware here: the rig's link on standard output, no PWM pins, a clock that
/// stands still while the bridge answers a sample (in lockstep SITL computes on the rig's
/// time, and the failsafe is about the rig's silence).
struct StdIo {
    out: File,
    started: Instant,
    busy_us: Arc<AtomicU64>,
    failed: Option<io::Error>,
}

impl BoardIo for StdIo {
    fn send(&mut self, bytes: &[u8]) {
        if self.failed.is_none()
            && let Err(e) = self.out.write_all(bytes)
        {
            self.failed = Some(e);
        }
    }
    fn set_pwm(&mut self, _pwm: [u16; 4]) {}
    fn now_us(&self) -> u64 {
        let wall = u64::try_from(self.started.elapsed().as_micros()).unwrap_or(u64::MAX);
        wall.saturating_sub(self.busy_us.load(Ordering::Relaxed))
    }
}

/// Start SITL, wait until it would arm, then serve the rig on standard input and output until
/// the link closes.
pub fn run(args: Args) -> Result<()> {
    let hover = frames::hover_thrust(&frames::default_vehicle());
    let stack = stack::Stack::start(&args.sitl, args.frame, hover, &args.params)?;
    // The descriptors themselves: Rust's stdout is line-buffered, frames have no newline.
    let input = File::from(
        io::stdin()
            .as_fd()
            .try_clone_to_owned()
            .context("duplicating standard input")?,
    );
    let out = File::from(
        io::stdout()
            .as_fd()
            .try_clone_to_owned()
            .context("duplicating standard output")?,
    );
    serve(bridge::ArduPilot::new(stack), input, out)
}

/// The board loop: bytes from the rig into the link machine, its poll every millisecond.
pub fn serve(flight: bridge::ArduPilot, mut input: File, out: File) -> Result<()> {
    let mut io = StdIo {
        out,
        started: Instant::now(),
        busy_us: flight.busy_us.clone(),
        failed: None,
    };
    let mut machine = LinkMachine::new(flight);
    // What the rig sent while SITL booted (Pings, every 250 ms) is stale: answered now, each
    // would be an `Ack` with an id the trial's session, which counts from 1 again, gives a
    // later command. The rig takes the `Hello` of the boot instead.
    let dropped = drain(&mut input)?;
    if dropped > 0 {
        eprintln!("ardupilot: dropped {dropped} bytes the rig sent while SITL booted");
    }
    machine.boot(&mut io);
    let mut buf = [0u8; 512];
    let result = loop {
        let ready = {
            let mut fds = [PollFd::new(input.as_fd(), PollFlags::POLLIN)];
            match poll(&mut fds, PollTimeout::from(1u8)) {
                Ok(n) => n > 0,
                Err(nix::errno::Errno::EINTR) => false,
                Err(e) => break Err(e).context("waiting for the rig"),
            }
        };
        if ready {
            match input.read(&mut buf) {
                // A pty whose other end closed reads EIO.
                Ok(0) => break Ok(()),
                Err(e) if e.raw_os_error() == Some(libc_eio()) => break Ok(()),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => break Err(e).context("reading from the rig"),
                Ok(n) => machine.on_bytes(&buf[..n], &mut io),
            }
        }
        machine.poll(&mut io);
        if let Some(e) = io.failed.take() {
            break Err(e).context("writing to the rig");
        }
        if let Some(f) = machine.flight_mut().fault.take() {
            break Err(BridgeError::Failed(f));
        }
    };
    eprintln!("ardupilot: the rig's link closed; disarming and stopping SITL");
    machine.flight_mut().shut_down();
    result
}

/// Read and drop whatever is waiting on `input`; how many bytes.
fn drain(input: &mut File) -> Result<usize> {
    let mut buf = [0u8; 512];
    let mut dropped = 0;
    loop {
        let mut fds = [PollFd::new(input.as_fd(), PollFlags::POLLIN)];
        if poll(&mut fds, PollTimeout::ZERO).context("looking at the rig's link")? == 0 {
            return Ok(dropped);
        }
        match input.read(&mut buf) {
            Ok(0) => return Ok(dropped),
            Ok(n) => dropped += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            // A hangup is found by the loop that follows.
            Err(_) => return Ok(dropped),
        }
    }
}

const fn libc_eio() -> i32 {
    nix::errno::Errno::EIO as i32
}
