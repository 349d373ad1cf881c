//! The bridge's main loop: start SITL, wait until it would arm, then serve the rig until the
//! link closes.

use std::fs::File;
use std::io::Read;
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

use firmware_core::LinkMachine;
use nix::poll::{PollFd, PollFlags};

use super::{Bridge, MSP_SILENT, READY_STABLE, READY_TIMEOUT, RigIo, SensorScale, default_vehicle};
use crate::betaflight::fdm::channel;
use crate::betaflight::msp;
use crate::betaflight::sitl::Sitl;
use crate::betaflight::timing::Timing;
use crate::error::{Context, Result, bail};

/// Run the bridge: start SITL, wait until it would arm, then serve the rig on `input`/`output`
/// until the link closes.
pub fn serve(sitl: Sitl, input: File, output: File) -> Result<()> {
    let mut io = RigIo {
        output,
        started: Instant::now(),
        failed: None,
    };
    let mut m = LinkMachine::new(Bridge::new(sitl, input));
    let mut boot = Boot::default();
    let mut buf = [0u8; 512];
    loop {
        if !m.flight().ready {
            boot.watch(m.flight_mut())?;
            if m.flight().ready {
                m.boot(&mut io);
            }
        }
        if read_from_rig(&mut m, &mut io, &mut buf)? {
            break;
        }
        m.poll(&mut io);
        check(&mut m, &mut io)?;
    }
    let b = m.flight_mut();
    let _ = b.disarm_sitl();
    eprintln!(
        "betaflight: link closed; {} samples answered, {} not; {}",
        b.answered,
        b.unanswered,
        b.timing.summary()
    );
    Ok(())
}

/// The first error of SITL's side or of the rig's link, which ends the bridge.
fn check(m: &mut LinkMachine<Bridge>, io: &mut RigIo) -> Result<()> {
    if let Some(e) = m.flight_mut().fatal.take() {
        return Err(e);
    }
    match io.failed.take() {
        Some(e) => Err(e).context("writing to the rig"),
        None => Ok(()),
    }
}

impl Bridge {
    /// A bridge to `sitl`, not yet ready: RC centred, throttle low, disarmed, angle mode.
    fn new(sitl: Sitl, input: File) -> Self {
        let now = Instant::now();
        let mut channels = [1500u16; 16];
        channels[channel::THROTTLE] = 1000;
        channels[channel::ARM] = 1000;
        channels[channel::ANGLE] = 2000;
        Self {
            frame: sitl.frame,
            sitl: Some(sitl),
            input,
            msp: msp::Parser::default(),
            status: None,
            attitude: None,
            ready: false,
            armed: false,
            vehicle: default_vehicle(),
            scale: SensorScale {
                gyro_dps: 2000,
                accel_g: 16,
            },
            channels,
            fdm_sent: 0,
            last_frame: None,
            dt: 1e-3,
            q_mag: [1.0, 0.0, 0.0, 0.0],
            next_idle: now,
            next_rc: now,
            next_status: now,
            next_attitude: now,
            started: now,
            answered: 0,
            unanswered: 0,
            timing: Timing::default(),
            fatal: None,
        }
    }
}

/// Waiting for Betaflight to be ready to arm.
struct Boot {
    /// The arming-disable flags last logged.
    last_flags: Option<u32>,
    /// Since when Betaflight has reported no arming-disable flag (they come and go at boot).
    clear_since: Option<Instant>,
    /// Since when SITL has been expected to answer MSP.
    msp_since: Instant,
}

impl Default for Boot {
    fn default() -> Self {
        Self {
            last_flags: None,
            clear_since: None,
            msp_since: Instant::now(),
        }
    }
}

impl Boot {
    /// One look at the boot: log the flags when they change; ready (and say Hello) once none
    /// has been set for [`READY_STABLE`]; start SITL again if MSP stays silent; give up, naming
    /// the flags still set, after [`READY_TIMEOUT`].
    fn watch(&mut self, b: &mut Bridge) -> Result<()> {
        if let Some(st) = b.status {
            if self.last_flags != Some(st.arming_disable) {
                self.last_flags = Some(st.arming_disable);
                eprintln!(
                    "betaflight: arming-disable flags: {}",
                    if st.arming_disable == 0 {
                        "none".to_string()
                    } else {
                        msp::flag_names(st.arming_disable).join(", ")
                    }
                );
            }
            if st.arming_disable != 0 {
                self.clear_since = None;
            } else if self.clear_since.get_or_insert_with(Instant::now).elapsed() >= READY_STABLE {
                b.ready = true;
                eprintln!(
                    "betaflight: ready to arm after {:.1} s",
                    b.started.elapsed().as_secs_f64()
                );
            }
        }
        if b.status.is_none() && self.msp_since.elapsed() > MSP_SILENT {
            eprintln!(
                "betaflight: no MSP answer {} s after SITL started; starting it again",
                MSP_SILENT.as_secs()
            );
            if let Some(s) = b.sitl.as_mut() {
                s.restart()?;
            }
            b.msp = msp::Parser::default();
            self.msp_since = Instant::now();
        }
        if !b.ready && b.started.elapsed() > READY_TIMEOUT {
            let flags = b
                .status
                .map(|s| msp::flag_names(s.arming_disable).join(", "))
                .unwrap_or_else(|| "no MSP status received".into());
            let said = b
                .sitl
                .as_ref()
                .map(|s| crate::betaflight::sitl::log_tail(s.dir(), 5))
                .unwrap_or_default();
            bail!(
                "betaflight: not ready to arm after {} s; arming-disable flags still set: \
                 {flags}; SITL said last: {said}",
                READY_TIMEOUT.as_secs()
            );
        }
        Ok(())
    }
}

/// Everything the rig has sent, before the periodic work: after the bridge was descheduled,
/// the failsafe must see the frames that came meanwhile. Waits up to the next periodic work for
/// the first bytes. Until Betaflight would arm, the bridge is still booting: what the rig sends
/// is read and dropped, unanswered. True once the link has closed.
fn read_from_rig(m: &mut LinkMachine<Bridge>, io: &mut RigIo, buf: &mut [u8]) -> Result<bool> {
    let mut timeout = {
        let due = m
            .failsafe_due_us()
            .map(|us| io.started + Duration::from_micros(us));
        m.flight().wake_in(due)
    };
    loop {
        let readable = {
            let mut fds = [PollFd::new(m.flight().input.as_fd(), PollFlags::POLLIN)];
            let t = nix::sys::time::TimeSpec::from_duration(timeout);
            nix::poll::ppoll(&mut fds, Some(t), None).context("waiting for the rig")? > 0
        };
        if !readable {
            return Ok(false);
        }
        let n = match m.flight_mut().input.read(buf) {
            Ok(n) => n,
            // A pty whose other end has gone reads EIO.
            Err(e) if e.raw_os_error() == Some(nix::libc::EIO) => 0,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e).context("reading from the rig"),
        };
        if n == 0 {
            return Ok(true);
        }
        if m.flight().ready {
            m.on_bytes(&buf[..n], io);
        }
        // While the rig streams, frames keep coming and this loop keeps reading: the RC
        // packets, MSP polls and the failsafe run between them (a trial without RC is an RX
        // loss to Betaflight, which then disarms).
        m.poll(io);
        check(m, io)?;
        timeout = Duration::ZERO;
    }
}
