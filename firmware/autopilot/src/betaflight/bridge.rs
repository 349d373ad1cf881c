//! The board side: the hilrig protocol on the rig's link, Betaflight SITL behind it.
//!
//! Each `Imu` or `State` frame becomes one flight-dynamics packet; the motor packet SITL sends
//! back becomes the `Actuators` answer. SITL runs on the wall clock, so the bridge never waits
//! long for it: it answers with the freshest motor packet that came within 0.75 of a period
//! (or late, since the last answer), and answers nothing when none came — the rig counts that
//! period as a miss and holds the previous command. Between trials, and before the first, the
//! bridge feeds SITL a level, still vehicle at 1 kHz itself, as a simulator does, and RC at
//! 100 Hz throughout.

use std::fs::File;
use std::io::Write;
use std::os::fd::AsFd;
use std::time::{Duration, Instant};

use crate::error::{BridgeError, Context, Result, bail};
use firmware_core::BoardIo;
use firmware_core::link::{self, Answer, Applied, Disarm, Flight, Output, Sample, Step};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use protocol::{
    BoardFrame, Command, ControllerInfo, ControllerKind, Hello, Log, LogLevel, NackReason,
    SensorScale, VehicleParams, short_string,
};

use crate::betaflight::fdm::{self, Fdm, channel};
use crate::betaflight::msp;
use crate::betaflight::sitl::Sitl;
use crate::betaflight::timing::Timing;

mod convert;
mod serve;

use convert::{default_vehicle, integrate};
pub use convert::{estimate_quat, hello, hover_throttle_us, pwm_counts, rotor_rpm, torque};
pub use serve::serve;

const IDLE_PERIOD: Duration = Duration::from_millis(1);
/// Without a host frame for this long, the bridge feeds SITL itself.
const IDLE_AFTER: Duration = Duration::from_millis(20);
const RC_PERIOD: Duration = Duration::from_millis(10);
const STATUS_PERIOD: Duration = Duration::from_millis(50);
const ATTITUDE_PERIOD: Duration = Duration::from_millis(10);
/// How long Betaflight may take from start until it would arm (its boot grace is ~4 s).
const READY_TIMEOUT: Duration = Duration::from_secs(30);
/// How long the bridge waits for a first MSP answer before it starts SITL again (it answers
/// within ~0.1 s when it answers at all).
const MSP_SILENT: Duration = Duration::from_secs(5);
/// How long Betaflight must report no arming-disable flag before the bridge calls it ready.
const READY_STABLE: Duration = Duration::from_millis(500);
/// How long Betaflight may take to arm once AUX1 is high (the rig waits 500 ms for the Ack).
const ARM_TIMEOUT: Duration = Duration::from_millis(400);
/// The step between two flight-dynamics timestamps, s. Stock SITL sets its clock's rate to
/// (step of the timestamps) / (wall time between two packets' arrival) when the step is under
/// 20 ms, and keeps the rate it had (1 from the start) otherwise. Packets that reach it in a
/// burst (its receiving thread was descheduled) would run its clock many times too fast, and
/// 150 ms of its time without an RC packet is an RX loss that disarms it (measured: in 60 s
/// trials it disarmed after 5–23 s). With steps of 25 ms its clock is the wall clock: the rig's
/// real-time trial is paced on the wall clock too.
const FDM_TIME_STEP_S: f64 = 0.025;
/// How long after a sample the bridge waits for SITL's motor packet, in periods (the rig waits
/// until 0.9 of the period from its start).
const REPLY_BUDGET: f64 = 0.75;
/// A warning when Betaflight's PID loop runs no faster than the rig's frames come (its period,
/// as `MSP_STATUS` gives it, at least 0.8 of the rig's): SITL answers a flight-dynamics packet at
/// its next PID run, so at one run per frame the answer comes at whatever phase the two clocks
/// happen to have. Measured here with SITL's default 1 kHz virtual gyro and 1 kHz frames: 52–99 %
/// of periods answered from one trial to the next; with its gyro at 4 kHz (`cargo xtask
/// betaflight` builds it so) 99.9 %.
fn slow_pid_warning(pid_period_us: u16, frame_period_s: f64) -> Option<String> {
    let frame_us = frame_period_s * 1e6;
    (pid_period_us > 0 && f64::from(pid_period_us) >= 0.8 * frame_us).then(|| {
        format!(
            "Betaflight's PID loop runs every {pid_period_us} µs, no faster than the rig's \
             frames ({frame_us:.0} µs): its answers come at the phase of two free clocks and \
             many miss their period. Build SITL with its gyro at 4 kHz: `cargo xtask \
             betaflight --src DIR` does (-DVIRTUAL_GYRO_SAMPLE_RATE_HZ=4000)"
        )
    })
}

/// The bridge's [`Flight`]: Betaflight SITL behind the rig's link machine.
struct Bridge {
    sitl: Option<Sitl>,
    /// The vehicle's frame (Betaflight's mixer, the motors' order).
    frame: fdm::Frame,
    /// The rig's link, only to see whether a frame waits behind the one being answered.
    input: File,
    msp: msp::Parser,
    status: Option<msp::Status>,
    attitude: Option<msp::Attitude>,
    ready: bool,
    /// Whether the bridge has armed Betaflight (AUX1 high, throttle at hover).
    armed: bool,
    vehicle: VehicleParams,
    scale: SensorScale,
    channels: [u16; 16],
    /// Flight-dynamics packets sent ([`FDM_TIME_STEP_S`] apart in their timestamps).
    fdm_sent: u64,
    last_frame: Option<Instant>,
    dt: f64,
    q_mag: [f64; 4],
    next_idle: Instant,
    next_rc: Instant,
    next_status: Instant,
    next_attitude: Instant,
    started: Instant,
    answered: u64,
    unanswered: u64,
    timing: Timing,
    /// The first error from SITL's side; the main loop ends the bridge with it.
    fatal: Option<BridgeError>,
}

/// The rig's end of the link: encoded frames out, the bridge's clock.
struct RigIo {
    output: File,
    started: Instant,
    /// The first failed write; the main loop ends the bridge with it.
    failed: Option<std::io::Error>,
}

impl BoardIo for RigIo {
    fn send(&mut self, bytes: &[u8]) {
        if self.failed.is_none()
            && let Err(e) = self.output.write_all(bytes)
        {
            self.failed = Some(e);
        }
    }
    fn set_pwm(&mut self, _pwm: [u16; 4]) {}
    fn now_us(&self) -> u64 {
        u64::try_from(self.started.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

impl Bridge {
    fn say(&mut self, io: &mut impl BoardIo, level: LogLevel, text: &str) {
        eprintln!("betaflight: {text}");
        link::send(io, &BoardFrame::Log(Log::new(level, text)));
    }

    /// Keep the first error of SITL's side for the main loop.
    fn keep(&mut self, r: Result<()>) {
        if let Err(e) = r
            && self.fatal.is_none()
        {
            self.fatal = Some(e);
        }
    }

    fn sitl(&mut self) -> Option<&mut Sitl> {
        self.sitl.as_mut()
    }

    fn send_rc(&mut self) -> Result<()> {
        let t = self.started.elapsed().as_secs_f64();
        let bytes = fdm::encode_rc(t, &self.channels);
        if let Some(s) = self.sitl() {
            s.send_rc(&bytes).context("sending RC to SITL")?;
        }
        self.next_rc = Instant::now() + RC_PERIOD;
        Ok(())
    }

    /// Send a packet, stamped with the next timestamp (the caller's is replaced).
    fn send_fdm(&mut self, packet: &Fdm) -> Result<()> {
        self.fdm_sent += 1;
        let packet = Fdm {
            time_s: self.fdm_sent as f64 * FDM_TIME_STEP_S,
            ..*packet
        };
        let bytes = packet.encode();
        if let Some(s) = self.sitl() {
            s.send_state(&bytes)
                .context("sending flight dynamics to SITL")?;
        }
        Ok(())
    }

    fn idle_fdm(&mut self) -> Result<()> {
        let level = [1.0, 0.0, 0.0, 0.0];
        let p = Fdm::from_rig(0.0, level, [0.0; 3], fdm::specific_force(level, fdm::G));
        self.send_fdm(&p)?;
        self.next_idle = Instant::now() + IDLE_PERIOD;
        Ok(())
    }

    /// Take every motor packet waiting; the newest one is kept.
    fn drain_motors(&mut self) -> Result<Option<[f32; 4]>> {
        let Some(s) = self.sitl.as_mut() else {
            return Ok(None);
        };
        let mut buf = [0u8; 64];
        let mut newest = None;
        loop {
            match s.motors.recv(&mut buf) {
                Ok(n) => {
                    if let Some(m) = fdm::decode_servo(&buf[..n]) {
                        newest = Some(self.frame.rig_motors_from_betaflight(m));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
                Err(e) => return Err(e).context("reading motor packets"),
            }
        }
        Ok(newest)
    }

    fn poll_msp(&mut self) -> Result<()> {
        let now = Instant::now();
        let armed = self.armed;
        let Some(s) = self.sitl.as_mut() else {
            return Ok(());
        };
        if now >= self.next_status {
            s.msp_request(&msp::request(msp::MSP_STATUS))
                .context("writing to Betaflight's MSP port")?;
            self.next_status = now + STATUS_PERIOD;
        }
        if armed && now >= self.next_attitude {
            s.msp_request(&msp::request(msp::MSP_ATTITUDE))
                .context("writing to Betaflight's MSP port")?;
            self.next_attitude = now + ATTITUDE_PERIOD;
        }
        let bytes = s.msp_read().context("reading Betaflight's MSP port")?;
        for reply in self.msp.feed(&bytes) {
            match reply.command {
                msp::MSP_STATUS => self.status = msp::Status::parse(&reply.payload),
                msp::MSP_ATTITUDE => self.attitude = msp::Attitude::parse(&reply.payload),
                _ => {}
            }
        }
        Ok(())
    }

    /// The periodic work: idle packets, RC, MSP, SITL's health.
    fn tick(&mut self) -> Result<()> {
        let now = Instant::now();
        let feeding = self.last_frame.is_some_and(|t| now - t < IDLE_AFTER);
        if !feeding && now >= self.next_idle {
            self.idle_fdm()?;
        }
        if now >= self.next_rc {
            self.send_rc()?;
        }
        self.poll_msp()?;
        if let Some(s) = self.sitl.as_mut()
            && let Some(how) = s.exited()
        {
            bail!(
                "Betaflight SITL exited ({how}); it said: {}",
                crate::betaflight::sitl::log_tail(s.dir(), 5)
            );
        }
        Ok(())
    }

    /// How long the main loop may sleep waiting for the rig: until the next RC packet, status
    /// poll or idle packet (only while the bridge feeds SITL itself), or `due` (the failsafe).
    fn wake_in(&self, due: Option<Instant>) -> Duration {
        let now = Instant::now();
        let feeding = self.last_frame.is_some_and(|t| now - t < IDLE_AFTER);
        let mut next = self.next_rc.min(self.next_status);
        if !feeding {
            next = next.min(self.next_idle);
        } else if let Some(t) = self.last_frame {
            // Back to idle packets when the rig goes quiet.
            next = next.min(t + IDLE_AFTER);
        }
        if let Some(due) = due {
            next = next.min(due);
        }
        next.saturating_duration_since(now)
    }

    fn disarm_sitl(&mut self) -> Result<()> {
        self.channels[channel::ARM] = 1000;
        self.channels[channel::THROTTLE] = 1000;
        self.armed = false;
        self.send_rc()
    }

    /// AUX1 high until Betaflight reports itself armed; `Ok(false)` when it did not within
    /// [`ARM_TIMEOUT`] (AUX1 is low again).
    fn arm_sitl(&mut self) -> Result<bool> {
        self.channels[channel::THROTTLE] = 1000;
        self.channels[channel::ARM] = 2000;
        self.send_rc()?;
        let until = Instant::now() + ARM_TIMEOUT;
        self.next_status = Instant::now();
        self.status = None;
        while Instant::now() < until {
            self.tick_idle_only()?;
            if self.status.is_some_and(|s| s.armed) {
                self.channels[channel::THROTTLE] = hover_throttle_us(&self.vehicle);
                self.armed = true;
                self.q_mag = [1.0, 0.0, 0.0, 0.0];
                self.send_rc()?;
                eprintln!(
                    "betaflight: armed; throttle {} µs (hover)",
                    self.channels[channel::THROTTLE]
                );
                return Ok(true);
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        self.channels[channel::ARM] = 1000;
        self.send_rc()?;
        Ok(false)
    }

    /// [`Bridge::tick`] while the rig waits for an answer (no host frames are read).
    fn tick_idle_only(&mut self) -> Result<()> {
        let now = Instant::now();
        if now >= self.next_idle {
            self.idle_fdm()?;
        }
        if now >= self.next_rc {
            self.send_rc()?;
        }
        self.poll_msp()
    }

    /// Body rate, specific force and (for a `State`) the attitude of a sample.
    fn motion(&self, sample: Sample) -> ([f64; 3], [f64; 3], Option<[f64; 4]>) {
        match sample {
            Sample::Imu { gyro, accel } => {
                let g = f64::from(self.scale.gyro_dps) / 32768.0 * std::f64::consts::PI / 180.0;
                let a = f64::from(self.scale.accel_g) / 32768.0 * fdm::G;
                (
                    gyro.map(|c| f64::from(c) * g),
                    accel.map(|c| f64::from(c) * a),
                    None,
                )
            }
            Sample::State { q, omega_rad_s } => {
                let q = q.map(f64::from);
                (
                    omega_rad_s.map(f64::from),
                    fdm::specific_force(q, fdm::G),
                    Some(q),
                )
            }
        }
    }

    /// Send the sample to SITL and wait for its motors; `None` when none came in time.
    fn fly(&mut self, step: &Step, sample: Sample) -> Result<Option<[f32; 4]>> {
        let now = Instant::now();
        if let Some(d) = step.dt_s.map(f64::from)
            && d < 0.1
        {
            self.dt = d;
        }
        self.last_frame = Some(now);
        let (omega, accel, q) = self.motion(sample);
        let q_mag = match q {
            Some(q) => q,
            None => {
                self.q_mag = integrate(self.q_mag, omega, self.dt);
                self.q_mag
            }
        };
        // A frame already waiting behind this one means this one is stale (the bridge was
        // descheduled): it is not sent to SITL, and answered with what there is.
        let behind = {
            let mut fds = [PollFd::new(self.input.as_fd(), PollFlags::POLLIN)];
            poll(&mut fds, PollTimeout::ZERO).context("looking for the next frame")? > 0
        };
        // Packets that came after the last answer's wait: late, but newer than that answer.
        let late = self.drain_motors()?;
        if self.sitl.is_some() && !behind {
            self.send_fdm(&Fdm::from_rig(0.0, q_mag, omega, accel))?;
        }
        let fdm_at = Instant::now();
        let budget = if behind { 0.0 } else { self.dt * REPLY_BUDGET };
        let fresh = self.await_motors(now + Duration::from_secs_f64(budget))?;
        if step.armed {
            match (behind, fresh, late) {
                (true, ..) => self.timing.stale(),
                (false, Some(_), _) => self.timing.fresh(fdm_at.elapsed()),
                (false, None, Some(_)) => self.timing.late(),
                (false, None, None) => self.timing.unanswered(),
            }
        }
        if self.sitl.is_none() {
            // Stopped by the emergency stop: the stop outputs.
            return Ok(Some([0.0; 4]));
        }
        let motors = fresh.or(late);
        if motors.is_some() && step.armed {
            self.timing.answered(now.elapsed());
        }
        Ok(motors)
    }

    /// The newest motor packet SITL sends before `deadline`, if any.
    fn await_motors(&mut self, deadline: Instant) -> Result<Option<[f32; 4]>> {
        let mut fresh = None;
        while fresh.is_none() && self.sitl.is_some() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let ready = {
                let s = self.sitl.as_ref().map(|s| s.motors.as_fd());
                let Some(fd) = s else { break };
                let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
                // ppoll: waits shorter than a millisecond, without spinning a core that SITL
                // and the rig's control loop need.
                let timeout = nix::sys::time::TimeSpec::from_duration(left);
                nix::poll::ppoll(&mut fds, Some(timeout), None)
                    .context("waiting for a motor packet")?
                    > 0
            };
            if ready {
                fresh = self.drain_motors()?;
            }
        }
        Ok(fresh)
    }

    /// Motor outputs `m` (0..1) as the answer's PWM and torque, with Betaflight's own attitude
    /// estimate.
    fn output(&self, m: [f32; 4]) -> Output {
        let v = self.vehicle;
        let w = rotor_rpm(&v, m);
        let tau = torque(&v, self.frame, w);
        Output {
            pwm: w.map(|x| pwm_counts(&v, x)),
            torque_nm: tau.map(|x| x as f32),
            dhat_nm: [0.0; 3],
            q_est: self.estimate(),
            saturated: m.iter().any(|&x| x >= 0.999),
        }
    }
}

impl Flight for Bridge {
    fn hello(&self) -> Hello {
        hello()
    }

    fn controller(&self) -> ControllerKind {
        ControllerKind::Board
    }

    fn accepts(&self, _sample: &Sample) -> bool {
        true
    }

    fn stop_pwm(&self) -> [u16; 4] {
        self.output([0.0; 4]).pwm
    }

    fn estimate(&self) -> [f32; 4] {
        self.attitude
            .map(|a| estimate_quat(&a).map(|x| x as f32))
            .unwrap_or([1.0, 0.0, 0.0, 0.0])
    }

    fn arm(&mut self, _after_non_finite: bool, io: &mut impl BoardIo) -> Result<(), NackReason> {
        if self.sitl.is_none() {
            self.say(
                io,
                LogLevel::Error,
                "Betaflight was stopped by the emergency stop; a new trial starts it again",
            );
            return Err(NackReason::NotReady);
        }
        match self.arm_sitl() {
            Ok(true) => {}
            Ok(false) => {
                let flags = self
                    .status
                    .map(|s| msp::flag_names(s.arming_disable).join(", "))
                    .unwrap_or_else(|| "no MSP status".into());
                self.say(
                    io,
                    LogLevel::Error,
                    &format!("Betaflight did not arm; flags: {flags}"),
                );
                return Err(NackReason::NotReady);
            }
            Err(e) => {
                self.keep(Err(e));
                return Err(NackReason::NotReady);
            }
        }
        let pid_us = self.status.map_or(0, |s| s.pid_period_us);
        if let Some(w) = slow_pid_warning(pid_us, self.dt) {
            // The whole line in the trial's log; the short form on the wire.
            eprintln!("betaflight: {w}");
            let short = format!("PID every {pid_us} us: no faster than frames");
            link::send(io, &BoardFrame::Log(Log::new(LogLevel::Warn, &short)));
        }
        Ok(())
    }

    fn disarm(&mut self, why: Disarm, _io: &mut impl BoardIo) {
        let r = self.disarm_sitl();
        self.keep(r);
        if why == Disarm::EmergencyStop
            && let Some(mut s) = self.sitl.take()
        {
            s.stop();
            eprintln!("betaflight: emergency stop: disarmed and SITL stopped");
        }
    }

    fn step(&mut self, step: &Step, sample: Sample, _io: &mut impl BoardIo) -> Answer {
        match self.fly(step, sample) {
            Ok(Some(m)) => {
                self.answered += 1;
                Answer::Output(self.output(m))
            }
            Ok(None) => {
                self.unanswered += 1;
                Answer::Miss
            }
            Err(e) => {
                self.keep(Err(e));
                Answer::Miss
            }
        }
    }

    fn command(
        &mut self,
        command: Command,
        _armed: bool,
        io: &mut impl BoardIo,
    ) -> Result<Applied, NackReason> {
        match command {
            Command::SelectController(ControllerKind::Board) => {}
            Command::SelectController(_) => return Err(NackReason::UnknownController),
            Command::SetVehicle(v) => self.vehicle = v,
            Command::SetSensorScale(s) => self.scale = s,
            Command::DescribeController => link::send(
                io,
                &BoardFrame::Controller(ControllerInfo {
                    name: short_string("betaflight"),
                    params: 0,
                }),
            ),
            Command::DescribeParam(i) | Command::SetParam { index: i, .. } => {
                return Err(NackReason::UnknownParam(i));
            }
            // Gains of the rig's own laws and its estimator: Betaflight has its own. The rest
            // is the link machine's.
            _ => {}
        }
        Ok(Applied::default())
    }

    fn poll(&mut self, _now_us: u64, _io: &mut impl BoardIo) {
        let r = self.tick();
        self.keep(r);
    }

    fn still_armed(&mut self, io: &mut impl BoardIo) -> bool {
        match self.status {
            Some(st) if self.armed && !st.armed && self.last_frame.is_some() => {
                let flags = msp::flag_names(st.arming_disable).join(", ");
                self.say(
                    io,
                    LogLevel::Warn,
                    &format!("Betaflight disarmed itself (flags: {flags})"),
                );
                self.armed = false;
                false
            }
            _ => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::betaflight::fdm::Frame;

    #[test]
    fn a_pid_loop_no_faster_than_the_frames_is_named_and_a_faster_one_is_not() {
        let w = slow_pid_warning(1000, 1e-3).expect("a 1 kHz PID at 1 kHz frames");
        assert!(
            w.contains("every 1000 µs") && w.contains("VIRTUAL_GYRO_SAMPLE_RATE_HZ"),
            "{w}"
        );
        assert!(slow_pid_warning(850, 1e-3).is_some());
        assert_eq!(slow_pid_warning(250, 1e-3), None);
        // Frames at 250 Hz: a 1 kHz PID answers each within its period.
        assert_eq!(slow_pid_warning(1000, 4e-3), None);
        // No status yet: nothing said.
        assert_eq!(slow_pid_warning(0, 1e-3), None);
    }

    #[test]
    fn the_default_vehicle_hovers_at_a_throttle_inside_the_stick_range() {
        let v = default_vehicle();
        let us = hover_throttle_us(&v);
        // Hover is 12 230 rpm of 17 300: motor 0.707, throttle 1690 µs.
        assert!((1680..=1700).contains(&us), "{us}");
    }

    #[test]
    fn a_stopped_motor_sends_the_pwm_laws_stop_value() {
        let mut v = default_vehicle();
        v.pwm_slope = 0.001_008;
        assert_eq!(pwm_counts(&v, 0.0), 3277);
        assert_eq!(pwm_counts(&v, 1.0e9), 65535);
    }

    #[test]
    fn a_faster_left_motor_rolls_right_wing_down_and_front_rear_yaw_one_way() {
        let v = default_vehicle();
        let h = 12_000.0;
        // Rig order: front, right, rear, left.
        let t = torque(&v, Frame::Plus, [h, h, h, h + 100.0]);
        assert!(t[0] > 0.0 && t[1].abs() < 1e-12, "{t:?}");
        let t = torque(&v, Frame::Plus, [h, h, h + 100.0, h]);
        assert!(t[1] > 0.0, "rear faster pitches nose down (+y): {t:?}");
        let t = torque(&v, Frame::Plus, [h + 100.0, h, h + 100.0, h]);
        assert!(t[2] < 0.0, "front and rear spin counter-clockwise: {t:?}");
    }

    #[test]
    fn on_an_x_frame_each_pair_turns_the_body_the_way_quadx_mixes_it() {
        let v = default_vehicle();
        let h = 12_000.0;
        // Rig order on X = Betaflight's QUADX: rear right, front right, rear left, front left.
        let t = torque(&v, Frame::X, [h, h, h + 100.0, h + 100.0]);
        assert!(
            t[0] > 0.0 && t[1].abs() < 1e-9 && t[2].abs() < 1e-9,
            "left pair: {t:?}"
        );
        let t = torque(&v, Frame::X, [h + 100.0, h, h + 100.0, h]);
        assert!(
            t[1] > 0.0 && t[0].abs() < 1e-9,
            "rear pair pitches nose down: {t:?}"
        );
        let t = torque(&v, Frame::X, [h + 100.0, h, h, h + 100.0]);
        assert!(
            t[2] < 0.0,
            "rear right and front left spin counter-clockwise: {t:?}"
        );
        // Betaflight's QUADX rows for roll, pitch, yaw are these signs, motor by motor.
        for (i, (roll, pitch, yaw)) in [
            (-1.0, 1.0, -1.0),
            (-1.0, -1.0, 1.0),
            (1.0, 1.0, 1.0),
            (1.0, -1.0, -1.0),
        ]
        .into_iter()
        .enumerate()
        {
            let mut w = [h; 4];
            w[i] += 100.0;
            let base = torque(&v, Frame::X, [h; 4]);
            let t = torque(&v, Frame::X, w);
            let d: Vec<f64> = (0..3).map(|k| t[k] - base[k]).collect();
            assert_eq!(
                [d[0].signum(), d[1].signum(), d[2].signum()],
                [roll, pitch, yaw],
                "motor {}",
                i + 1
            );
        }
    }

    #[test]
    fn betaflights_estimate_becomes_the_same_rotation_as_its_euler_angles() {
        let level = estimate_quat(&msp::Attitude {
            roll_deg: 0.0,
            pitch_deg: 0.0,
            heading_deg: 0.0,
        });
        assert!((level[0] - 1.0).abs() < 1e-12);
        // 10° right wing down: a rotation about the rig's +x by +10°.
        let r = estimate_quat(&msp::Attitude {
            roll_deg: 10.0,
            pitch_deg: 0.0,
            heading_deg: 0.0,
        });
        assert!((r[1] - (5f64).to_radians().sin()).abs() < 1e-12, "{r:?}");
        // 10° nose down: about the rig's +y (left) by +10°.
        let p = estimate_quat(&msp::Attitude {
            roll_deg: 0.0,
            pitch_deg: 10.0,
            heading_deg: 0.0,
        });
        assert!((p[2] - (5f64).to_radians().sin()).abs() < 1e-12, "{p:?}");
        // Heading 90° (east, clockwise) is the rig's yaw −90°.
        let y = estimate_quat(&msp::Attitude {
            roll_deg: 0.0,
            pitch_deg: 0.0,
            heading_deg: 90.0,
        });
        assert!((y[3] + (45f64).to_radians().sin()).abs() < 1e-12, "{y:?}");
    }

    #[test]
    fn integrating_a_rate_turns_the_magnetometers_attitude() {
        let mut q = [1.0, 0.0, 0.0, 0.0];
        for _ in 0..1000 {
            q = integrate(q, [0.0, 0.0, 1.0], 1e-3);
        }
        // 1 rad about z.
        assert!((q[3] - 0.5f64.sin()).abs() < 1e-9, "{q:?}");
    }
}
