//! The board's link state machine: frames in, control steps, frames out, and the safety rules.

use core::fmt::Write as _;

use protocol::{
    Actuators, BoardFrame, BoardKind, Command, CommandFrame, Decoder, EstimatorConfig,
    EstimatorMode, Hello, HostFrame, LinkStats, Log, LogLevel, MAX_WIRE, NackReason, Outcome,
    PROTOCOL_VERSION, QuatVec, Status, encode,
};

use crate::controller::{Controller, NoController};
use crate::estimator::flip_to_negative_hemisphere;
use crate::flight::FlightCore;
use crate::params::{self, ParamError};
use crate::vec3::{Vec3, all_finite};
use crate::{BoardIo, defaults};

/// A gap in frame time longer than this (or time that does not advance) makes the next frame a
/// "first sample": no integration, derivative 0. 100 ms is 25 periods at the slowest rate the
/// rig runs (250 Hz).
pub const MAX_FRAME_GAP_US: u32 = 100_000;

/// Who the board is, for `Hello`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardInfo {
    /// Which board.
    pub kind: BoardKind,
    /// Firmware version, major.minor.patch.
    pub firmware_version: [u8; 3],
    /// First 32 bits of the build's git commit, 0 when unknown.
    pub build_hash: u32,
}

/// One frame's input to the control step.
#[derive(Clone, Copy)]
enum Sample {
    Imu { gyro: [i16; 3], accel: [i16; 3] },
    State { q: [f32; 4], omega_rad_s: Vec3<f32> },
}

/// The flight controller behind a byte link: decoder, [`FlightCore`], failsafe and flags.
///
/// A few hundred bytes; no allocation, no interior references, so it can live in a `static`.
#[derive(Debug, Clone)]
pub struct Board<U = NoController> {
    info: BoardInfo,
    decoder: Decoder<HostFrame>,
    core: FlightCore<f32, U>,
    estimator_mode: EstimatorMode,
    armed: bool,
    failsafe_tripped: bool,
    estop_latched: bool,
    non_finite: bool,
    saturated: bool,
    wrong_kind_warned: bool,
    failsafe_timeout_us: u64,
    last_valid_frame_us: u64,
    last_t_us: Option<u32>,
    pwm: [u16; 4],
}

fn send(io: &mut impl BoardIo, frame: &BoardFrame) {
    let mut wire = [0u8; MAX_WIRE];
    // Every frame fits MAX_WIRE by construction; a failure would be a protocol bug, and a
    // board has nobody to tell but the link it failed on.
    if let Ok(n) = encode(frame, &mut wire)
        && let Some(bytes) = wire.get(..n)
    {
        io.send(bytes);
    }
}

fn log(io: &mut impl BoardIo, level: LogLevel, args: core::fmt::Arguments<'_>) {
    let mut line = Log::new(level, "");
    // Truncation is fine: the text is for a human.
    let _ = line.text.write_fmt(args);
    send(io, &BoardFrame::Log(line));
}

fn nack(e: ParamError) -> NackReason {
    NackReason::InvalidParameter(e.param())
}

impl Board {
    /// Disarmed, paper defaults ([`crate::defaults`]), the stop PWM (the PWM law at 0 rpm); the paper's three
    /// controllers.
    pub fn new(info: BoardInfo) -> Self {
        Self::with_controller(info, NoController)
    }
}

impl<U: Controller<f32>> Board<U> {
    /// [`Board::new`] with `user` as the board's own law, offered as `ControllerKind::Board`
    /// (`--controller board`) beside the paper's three.
    pub fn with_controller(info: BoardInfo, user: U) -> Self {
        let core = FlightCore::with_controller(user);
        let stop = core.mixer().pwm_stop();
        Self {
            info,
            decoder: Decoder::new(),
            core,
            estimator_mode: defaults::estimator().mode,
            armed: false,
            failsafe_tripped: false,
            estop_latched: false,
            non_finite: false,
            saturated: false,
            wrong_kind_warned: false,
            failsafe_timeout_us: u64::from(defaults::FAILSAFE_TIMEOUT_MS) * 1000,
            last_valid_frame_us: 0,
            last_t_us: None,
            pwm: [stop; 4],
        }
    }

    /// Drive the stop PWM and announce the board with `Hello`.
    pub fn boot(&mut self, io: &mut impl BoardIo) {
        io.set_pwm(self.pwm);
        self.send_hello(io);
    }

    /// Feed one byte from the host link.
    pub fn on_byte(&mut self, byte: u8, io: &mut impl BoardIo) {
        // Bad frames are counted by the decoder (see `link_stats`) and otherwise ignored.
        if let Outcome::Frame(frame) = self.decoder.push(byte) {
            self.on_frame(frame, io);
        }
    }

    /// Feed a run of bytes.
    pub fn on_bytes(&mut self, bytes: &[u8], io: &mut impl BoardIo) {
        for &b in bytes {
            self.on_byte(b, io);
        }
    }

    /// Check the link timeout; call often (every millisecond or so) whether bytes arrive or not.
    pub fn poll(&mut self, io: &mut impl BoardIo) {
        let now = io.now_us();
        self.check_failsafe(now, io);
    }

    /// What the outputs are driven to.
    pub fn pwm(&self) -> [u16; 4] {
        self.pwm
    }

    /// Flags and running controller, as the next `Actuators` frame will carry them.
    pub fn status(&self) -> Status {
        let flags = [
            (self.armed, Status::ARMED),
            (self.failsafe_tripped, Status::FAILSAFE),
            (self.saturated, Status::SATURATED),
            (self.estop_latched, Status::ESTOP_LATCHED),
            (self.non_finite, Status::NON_FINITE),
            (self.estimator_mode == EstimatorMode::Truth, Status::TRUTH),
        ]
        .iter()
        .fold(0, |acc, (on, bit)| if *on { acc | bit } else { acc });
        Status::new(flags, self.core.controller())
    }

    /// What the board has heard: good frames and each kind of bad one.
    pub fn link_stats(&self) -> &LinkStats {
        self.decoder.stats()
    }

    /// Whether the outputs follow the controller.
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// The estimator mode in use.
    pub fn estimator_mode(&self) -> EstimatorMode {
        self.estimator_mode
    }

    /// The control core (parameters, estimate).
    pub fn core(&self) -> &FlightCore<f32, U> {
        &self.core
    }

    /// Milliseconds without a valid frame after which an armed board disarms.
    pub fn failsafe_timeout_ms(&self) -> u64 {
        self.failsafe_timeout_us / 1000
    }

    fn on_frame(&mut self, frame: HostFrame, io: &mut impl BoardIo) {
        match frame {
            HostFrame::Imu(f) => self.on_sample(
                f.seq,
                f.t_us,
                Sample::Imu {
                    gyro: f.gyro,
                    accel: f.accel,
                },
                io,
            ),
            HostFrame::State(f) => self.on_sample(
                f.seq,
                f.t_us,
                Sample::State {
                    q: f.q,
                    omega_rad_s: f.omega_rad_s,
                },
                io,
            ),
            HostFrame::Command(c) => self.on_command(c, io),
        }
    }

    fn send_hello(&self, io: &mut impl BoardIo) {
        let controllers = self.core.offered_bits();
        let hello = Hello {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: self.info.firmware_version,
            build_hash: self.info.build_hash,
            board: self.info.kind,
            controllers,
        };
        send(io, &BoardFrame::Hello(hello));
    }

    fn disarm(&mut self, io: &mut impl BoardIo) {
        self.armed = false;
        self.saturated = false;
        self.pwm = [self.core.mixer().pwm_stop(); 4];
        io.set_pwm(self.pwm);
    }

    fn check_failsafe(&mut self, now_us: u64, io: &mut impl BoardIo) {
        if self.armed && now_us.saturating_sub(self.last_valid_frame_us) > self.failsafe_timeout_us
        {
            self.disarm(io);
            self.failsafe_tripped = true;
            log(
                io,
                LogLevel::Warn,
                format_args!(
                    "failsafe: no valid frame for {} ms, disarmed",
                    self.failsafe_timeout_ms()
                ),
            );
        }
    }

    /// Time since the previous frame, or `None` for a first sample.
    fn frame_dt_s(&mut self, t_us: u32) -> Option<f32> {
        let gap_us = self.last_t_us.map(|prev| t_us.wrapping_sub(prev));
        self.last_t_us = Some(t_us);
        match gap_us {
            Some(gap) if gap > 0 && gap <= MAX_FRAME_GAP_US => Some(gap as f32 * 1e-6),
            _ => None,
        }
    }

    fn on_sample(&mut self, seq: u16, t_us: u32, sample: Sample, io: &mut impl BoardIo) {
        let now_us = io.now_us();
        self.check_failsafe(now_us, io);

        let expected = matches!(
            (sample, self.estimator_mode),
            (Sample::Imu { .. }, EstimatorMode::Madgwick)
                | (Sample::State { .. }, EstimatorMode::Truth)
        );
        if !expected {
            // Answered (the host counts on one answer per frame) but not acted on, and it does
            // not feed the failsafe: a host sending the wrong kind is not flying this board.
            if !self.wrong_kind_warned {
                self.wrong_kind_warned = true;
                log(
                    io,
                    LogLevel::Warn,
                    format_args!("ignoring frames of the kind the estimator mode does not use"),
                );
            }
            self.send_actuators(seq, [0.0; 3], [0.0; 3], 0, io);
            return;
        }
        self.last_valid_frame_us = now_us;
        let dt_s = self.frame_dt_s(t_us);

        let start = io.cycles();
        let (q, omega_rad_s) = match sample {
            Sample::Imu { gyro, accel } => {
                let omega = self.core.update_estimator(gyro, accel, dt_s);
                (self.core.estimate(), omega)
            }
            Sample::State { q, omega_rad_s } => (flip_to_negative_hemisphere(q), omega_rad_s),
        };
        let mut finite = all_finite(&q) && all_finite(&omega_rad_s);
        let mut torque_nm = [0.0; 3];
        let mut dhat_nm = [0.0; 3];
        self.saturated = false;
        if finite && self.armed {
            let out = self.core.control(q, omega_rad_s, dt_s);
            if all_finite(&out.torque_nm) && all_finite(&out.dhat_nm) {
                torque_nm = out.torque_nm;
                dhat_nm = out.dhat_nm;
                self.saturated = out.mix.saturated;
                self.pwm = out.mix.pwm;
            } else {
                finite = false;
            }
        }
        let cycles = match (start, io.cycles()) {
            (Some(a), Some(b)) => u16::try_from(b.wrapping_sub(a)).unwrap_or(u16::MAX),
            _ => 0,
        };

        if !finite {
            self.trip_non_finite(io);
        }
        if !self.armed {
            self.pwm = [self.core.mixer().pwm_stop(); 4];
        }
        io.set_pwm(self.pwm);
        self.send_actuators_with_q(seq, torque_nm, dhat_nm, cycles, q, io);
    }

    fn trip_non_finite(&mut self, io: &mut impl BoardIo) {
        let news = self.armed || !self.non_finite;
        self.disarm(io);
        self.non_finite = true;
        // A NaN sticks in a filter or integrator forever; start them clean.
        self.core.reset_estimator();
        self.core.reset_controllers();
        if news {
            log(
                io,
                LogLevel::Error,
                format_args!("non-finite number in the board's state, disarmed"),
            );
        }
    }

    fn send_actuators(
        &self,
        seq: u16,
        torque_nm: Vec3<f32>,
        dhat_nm: Vec3<f32>,
        cycles: u16,
        io: &mut impl BoardIo,
    ) {
        let q = self.core.estimate();
        self.send_actuators_with_q(seq, torque_nm, dhat_nm, cycles, q, io);
    }

    fn send_actuators_with_q(
        &self,
        seq: u16,
        torque_nm: Vec3<f32>,
        dhat_nm: Vec3<f32>,
        cycles: u16,
        q: [f32; 4],
        io: &mut impl BoardIo,
    ) {
        let frame = Actuators {
            seq,
            pwm: self.pwm,
            status: self.status(),
            torque_nm,
            dhat_nm,
            q_est: QuatVec::from_quat(q),
            cycles,
        };
        send(io, &BoardFrame::Actuators(frame));
    }

    /// The answer a version-2 `Describe…` command sends before its `Ack`.
    fn description(&self, command: Command) -> Option<Result<BoardFrame, NackReason>> {
        match command {
            Command::DescribeController => Some(
                self.core
                    .describe_user_controller()
                    .map(BoardFrame::Controller)
                    .ok_or(NackReason::UnknownController),
            ),
            Command::DescribeParam(index) => Some(
                self.core
                    .describe_user_param(index)
                    .map(BoardFrame::Param)
                    .ok_or(NackReason::UnknownParam(index)),
            ),
            _ => None,
        }
    }

    fn on_command(&mut self, frame: CommandFrame, io: &mut impl BoardIo) {
        let result = match self.description(frame.command) {
            Some(Ok(description)) => {
                send(io, &description);
                Ok(None)
            }
            Some(Err(reason)) => Err(reason),
            None => self.apply(frame.command, io),
        };
        let answer = match result {
            Ok(_) => BoardFrame::Ack { id: frame.id },
            Err(reason) => BoardFrame::Nack {
                id: frame.id,
                reason,
            },
        };
        // The answer first, so a host waiting for it is not held up by the event's Log line.
        send(io, &answer);
        if let Ok(Some((level, text))) = result {
            log(io, level, format_args!("{text}"));
        }
        if result.is_ok() && frame.command == Command::Ping {
            self.send_hello(io);
        }
    }

    /// `Arm`: refused while the e-stop is latched. A repeated Arm (a host retrying) must not
    /// reset d̂ in flight, so an armed board changes nothing.
    fn arm(&mut self, io: &mut impl BoardIo) -> Result<(), NackReason> {
        if self.estop_latched {
            return Err(NackReason::EstopLatched);
        }
        if !self.armed {
            if self.non_finite {
                self.core.reset_estimator();
                self.non_finite = false;
            }
            self.failsafe_tripped = false;
            self.core.reset_controllers();
            self.armed = true;
            // The timeout counts from the arm, not from a frame before it.
            self.last_valid_frame_us = io.now_us();
        }
        Ok(())
    }

    /// `SetEstimator`, disarmed only: a new mode starts its estimate afresh.
    fn set_estimator(&mut self, cfg: &EstimatorConfig) -> Result<(), NackReason> {
        if self.armed {
            return Err(NackReason::Armed);
        }
        params::check_estimator(cfg).map_err(nack)?;
        self.core.set_estimator_gain(cfg.gain).map_err(nack)?;
        if cfg.mode != self.estimator_mode {
            self.core.reset_estimator();
            self.last_t_us = None;
        }
        self.estimator_mode = cfg.mode;
        self.wrong_kind_warned = false;
        Ok(())
    }

    /// Carry out `command`; `Ok(Some(..))` is an event to log after the `Ack`.
    fn apply(
        &mut self,
        command: Command,
        io: &mut impl BoardIo,
    ) -> Result<Option<(LogLevel, &'static str)>, NackReason> {
        match command {
            Command::Ping => {}
            Command::Arm => self.arm(io)?,
            Command::Disarm => self.disarm(io),
            Command::EmergencyStop => {
                self.disarm(io);
                if !self.estop_latched {
                    self.estop_latched = true;
                    return Ok(Some((
                        LogLevel::Warn,
                        "emergency stop: disarmed and latched",
                    )));
                }
            }
            Command::ClearEmergencyStop => {
                if self.estop_latched {
                    self.estop_latched = false;
                    return Ok(Some((LogLevel::Info, "emergency stop cleared; Arm to fly")));
                }
            }
            Command::Reset => {
                self.disarm(io);
                self.core.reset_estimator();
                self.core.reset_controllers();
                self.last_t_us = None;
            }
            Command::SelectController(kind) => self
                .core
                .select_controller(kind)
                .map_err(|_| NackReason::UnknownController)?,
            Command::SetClf(p) => self.core.set_clf(&p).map_err(nack)?,
            Command::SetPid(p) => self.core.set_pid(&p).map_err(nack)?,
            Command::SetVehicle(v) => {
                if self.armed {
                    return Err(NackReason::Armed);
                }
                self.core.set_vehicle(&v).map_err(nack)?;
                // The stop point may have moved with the PWM law.
                self.disarm(io);
            }
            Command::SetSensorScale(s) => {
                if self.armed {
                    return Err(NackReason::Armed);
                }
                self.core.set_sensor_scale(&s).map_err(nack)?;
            }
            Command::SetEstimator(cfg) => self.set_estimator(&cfg)?,
            Command::SetFailsafe { timeout_ms } => {
                params::check_failsafe_ms(timeout_ms).map_err(nack)?;
                self.failsafe_timeout_us = u64::from(timeout_ms) * 1000;
            }
            // Answered in `on_command`, before this.
            Command::DescribeController | Command::DescribeParam(_) => {}
            Command::SetParam { index, value } => self.core.set_user_param(index, value)?,
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests;
