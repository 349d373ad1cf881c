//! The board's link state machine without the control law: the same answers, flags and safety
//! rules as `firmware_core::Board`, with the estimator and controller left to the caller, who
//! sees samples and commands as events and answers samples with a reply.
//!
//! Main-loop context only: nothing here is touched by the receive interrupt except through
//! [`RxRing`].

use core::fmt::Write as _;

use firmware_core::defaults::{self, GRAVITY_M_S2};
use firmware_core::{MAX_FRAME_GAP_US, Mixer, params};
use heapless::Deque;
use protocol::{
    Actuators, BoardFrame, BoardKind, Command, CommandFrame, ControllerKind, Decoder,
    EstimatorConfig, EstimatorMode, Hello, HostFrame, Log, LogLevel, NackReason, Outcome, QuatVec,
    SensorScale, Status, VehicleParams,
};

mod event;
mod tx;

pub use event::Event;
use tx::TxBuffer;

use crate::ring::RxRing;
use crate::types::*;

/// The message set the SDK speaks: version 1. Its boards announce it in `Hello`, so a host
/// never sends them the version-2 commands (a board's own parameters), which the SDK does not
/// answer, as a version-1 board that cannot decode them would not.
pub const HILRIG_PROTOCOL_VERSION: u8 = 1;

/// Events waiting for `hilrig_poll`. Decoding stops while one waits, so two are the most there
/// can be: a failsafe trip and the sample that found it.
const EVENT_QUEUE: usize = 4;

/// ±32768 counts = ± full scale.
const COUNTS_FULL_SCALE: f32 = 32768.0;

const IDENTITY: [f32; 4] = [1.0, 0.0, 0.0, 0.0];

/// The sample whose answer the application owes.
#[derive(Clone, Copy)]
struct Pending {
    seq: u16,
}

/// Everything the main loop owns.
pub struct Machine {
    hello: Hello,
    decoder: Decoder<HostFrame>,
    tx: TxBuffer,
    events: Deque<Event, EVENT_QUEUE>,
    pending: Option<Pending>,
    controller: ControllerKind,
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
    pwm_stop: u16,
    gyro_rad_s_per_count: f32,
    accel_m_s2_per_count: f32,
    /// The last attitude estimate the application replied to an IMU sample with, identity after
    /// a reset; the answers the SDK makes itself carry it, as the Rust board's carry its
    /// filter's estimate.
    q_est: [f32; 4],
    unanswered: u32,
    ignored: u32,
}

fn gyro_scale(s: &SensorScale) -> f32 {
    f32::from(s.gyro_dps) * (core::f32::consts::PI / 180.0) / COUNTS_FULL_SCALE
}

fn accel_scale(s: &SensorScale) -> f32 {
    f32::from(s.accel_g) * GRAVITY_M_S2 / COUNTS_FULL_SCALE
}

fn all_finite(a: &[f32]) -> bool {
    a.iter().all(|x| x.is_finite())
}

fn nack(e: params::ParamError) -> NackReason {
    NackReason::InvalidParameter(e.param())
}

/// The board's identity as `hilrig_info_t` gives it, checked.
pub fn hello_from_info(info: &hilrig_info_t) -> Option<(Hello, ControllerKind)> {
    let board = match info.board_kind {
        0 => BoardKind::Virtual,
        1 => BoardKind::Qemu,
        2 => BoardKind::Stm32,
        _ => return None,
    };
    let all = ControllerKind::ALL.iter().fold(0, |bits, k| bits | k.bit());
    if info.controllers == 0 || info.controllers & !all != 0 {
        return None;
    }
    let first = ControllerKind::ALL
        .into_iter()
        .find(|k| info.controllers & k.bit() != 0)?;
    let hello = Hello {
        protocol_version: HILRIG_PROTOCOL_VERSION,
        firmware_version: info.firmware_version,
        build_hash: info.build_hash,
        board,
        controllers: info.controllers,
    };
    Some((hello, first))
}

impl Machine {
    /// Disarmed, the defaults of `firmware_core::defaults`, the `Hello` queued.
    pub fn new(hello: Hello, controller: ControllerKind) -> Self {
        let scale = defaults::sensor_scale();
        // The defaults pass the vehicle check; 0 would only be seen if they stopped passing.
        let pwm_stop = Mixer::<f32>::new(&defaults::vehicle()).map_or(0, |m| m.pwm_stop());
        let mut m = Self {
            hello,
            decoder: Decoder::new(),
            tx: TxBuffer::new(),
            events: Deque::new(),
            pending: None,
            controller,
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
            pwm: [pwm_stop; 4],
            pwm_stop,
            gyro_rad_s_per_count: gyro_scale(&scale),
            accel_m_s2_per_count: accel_scale(&scale),
            q_est: IDENTITY,
            unanswered: 0,
            ignored: 0,
        };
        m.send_hello();
        m
    }

    pub fn is_armed(&self) -> bool {
        self.armed
    }

    pub fn pwm_stop(&self) -> u16 {
        self.pwm_stop
    }

    /// What the motor outputs should be driven to now.
    pub fn pwm(&self) -> [u16; 4] {
        self.pwm
    }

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
        Status::new(flags, self.controller)
    }

    pub fn stats(&self, rx: &RxRing) -> hilrig_stats_t {
        let link = self.decoder.stats();
        hilrig_stats_t {
            frames_ok: link.frames_ok,
            frames_bad: link.bad_frames(),
            crc_errors: link.crc_errors,
            rx_dropped_bytes: rx.dropped(),
            tx_dropped_frames: self.tx.dropped_frames,
            unanswered_samples: self.unanswered,
            ignored_samples: self.ignored,
        }
    }

    pub fn tx_take(&mut self, out: &mut [u8]) -> usize {
        self.tx.take(out)
    }

    /// A log line from the application.
    pub fn log(&mut self, level: LogLevel, text: &str) -> bool {
        self.tx.send(&BoardFrame::Log(Log::new(level, text)))
    }

    /// One step of the main loop; `Some` is the next event for the application.
    pub fn poll(&mut self, rx: &RxRing, now_us: u64) -> Option<Event> {
        if let Some(p) = self.pending.take() {
            // The host counts on one answer per frame.
            self.unanswered = self.unanswered.wrapping_add(1);
            self.pwm = [self.pwm_stop; 4];
            self.saturated = false;
            self.send_actuators(p.seq, [0.0; 3], [0.0; 3], 0, self.q_est);
        }
        if self.events.is_empty() {
            rx.drain(|byte| {
                if let Outcome::Frame(frame) = self.decoder.push(byte) {
                    self.on_frame(frame, now_us);
                }
                // Stop at the first event: a sample's answer must go out before anything
                // decoded after it, and the queue stays short.
                self.events.is_empty()
            });
            if rx.is_empty() {
                self.check_failsafe(now_us);
            }
        }
        let event = self.events.pop_front()?;
        if let Event::Imu(hilrig_imu_t { seq, .. }) | Event::State(hilrig_state_t { seq, .. }) =
            event
        {
            self.pending = Some(Pending { seq });
        }
        Some(event)
    }

    /// The application's answer to the sample it was given.
    pub fn reply(&mut self, r: &hilrig_reply_t) -> Result<(), i32> {
        let Some(p) = self.pending.take() else {
            return Err(HILRIG_ERR_NO_SAMPLE);
        };
        let mut finite = all_finite(&r.q_est);
        let mut torque_nm = [0.0; 3];
        let mut dhat_nm = [0.0; 3];
        self.saturated = false;
        if finite && self.armed {
            if all_finite(&r.torque_nm) && all_finite(&r.dhat_nm) {
                torque_nm = r.torque_nm;
                dhat_nm = r.dhat_nm;
                self.saturated = r.saturated;
                self.pwm = r.pwm;
            } else {
                finite = false;
            }
        }
        if !finite {
            self.trip_non_finite();
        } else if self.estimator_mode == EstimatorMode::Madgwick {
            // The board's own estimate (truth mode leaves it where the mode change put it).
            self.q_est = r.q_est;
        }
        if !self.armed {
            self.pwm = [self.pwm_stop; 4];
        }
        self.send_actuators(p.seq, torque_nm, dhat_nm, r.cycles, r.q_est);
        Ok(())
    }

    fn push_event(&mut self, event: Event) {
        // The queue never holds more than two (see EVENT_QUEUE); a full one drops the event
        // rather than stall the link.
        let _ = self.events.push_back(event);
    }

    fn send(&mut self, frame: &BoardFrame) {
        self.tx.send(frame);
    }

    fn log_fmt(&mut self, level: LogLevel, args: core::fmt::Arguments<'_>) {
        let mut line = Log::new(level, "");
        // Truncation is fine: the text is for a human.
        let _ = line.text.write_fmt(args);
        self.send(&BoardFrame::Log(line));
    }

    fn send_hello(&mut self) {
        let hello = self.hello;
        self.send(&BoardFrame::Hello(hello));
    }

    fn send_actuators(
        &mut self,
        seq: u16,
        torque_nm: [f32; 3],
        dhat_nm: [f32; 3],
        cycles: u16,
        q: [f32; 4],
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
        self.send(&BoardFrame::Actuators(frame));
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.saturated = false;
        self.pwm = [self.pwm_stop; 4];
    }

    fn failsafe_timeout_ms(&self) -> u16 {
        u16::try_from(self.failsafe_timeout_us / 1000).unwrap_or(u16::MAX)
    }

    fn check_failsafe(&mut self, now_us: u64) {
        if self.armed && now_us.saturating_sub(self.last_valid_frame_us) > self.failsafe_timeout_us
        {
            self.disarm();
            self.failsafe_tripped = true;
            let ms = self.failsafe_timeout_ms();
            self.log_fmt(
                LogLevel::Warn,
                format_args!("failsafe: no valid frame for {ms} ms, disarmed"),
            );
            self.push_event(Event::Failsafe(ms));
        }
    }

    fn trip_non_finite(&mut self) {
        let news = self.armed || !self.non_finite;
        self.disarm();
        self.non_finite = true;
        self.q_est = IDENTITY;
        if news {
            self.log_fmt(
                LogLevel::Error,
                format_args!("non-finite number in the board's state, disarmed"),
            );
            self.push_event(Event::NonFinite);
        }
    }

    /// Time since the previous frame, or 0 for a first sample.
    fn frame_dt_s(&mut self, t_us: u32) -> f32 {
        let gap_us = self.last_t_us.map(|prev| t_us.wrapping_sub(prev));
        self.last_t_us = Some(t_us);
        match gap_us {
            Some(gap) if gap > 0 && gap <= MAX_FRAME_GAP_US => gap as f32 * 1e-6,
            _ => 0.0,
        }
    }

    fn on_frame(&mut self, frame: HostFrame, now_us: u64) {
        match frame {
            HostFrame::Imu(f) => {
                self.check_failsafe(now_us);
                if self.estimator_mode != EstimatorMode::Madgwick {
                    return self.ignore_sample(f.seq);
                }
                self.last_valid_frame_us = now_us;
                let dt_s = self.frame_dt_s(f.t_us);
                let g = self.gyro_rad_s_per_count;
                let a = self.accel_m_s2_per_count;
                let imu = hilrig_imu_t {
                    seq: f.seq,
                    t_us: f.t_us,
                    gyro_counts: f.gyro,
                    accel_counts: f.accel,
                    gyro_rad_s: f.gyro.map(|c| f32::from(c) * g),
                    accel_m_s2: f.accel.map(|c| f32::from(c) * a),
                    dt_s,
                };
                self.push_event(Event::Imu(imu));
            }
            HostFrame::State(f) => {
                self.check_failsafe(now_us);
                if self.estimator_mode != EstimatorMode::Truth {
                    return self.ignore_sample(f.seq);
                }
                self.last_valid_frame_us = now_us;
                let dt_s = self.frame_dt_s(f.t_us);
                if !(all_finite(&f.q) && all_finite(&f.omega_rad_s)) {
                    // Answered here: the application never sees a non-finite state.
                    self.saturated = false;
                    self.trip_non_finite();
                    self.send_actuators(f.seq, [0.0; 3], [0.0; 3], 0, f.q);
                    return;
                }
                let state = hilrig_state_t {
                    seq: f.seq,
                    t_us: f.t_us,
                    q: f.q,
                    omega_rad_s: f.omega_rad_s,
                    dt_s,
                };
                self.push_event(Event::State(state));
            }
            HostFrame::Command(c) => self.on_command(c, now_us),
        }
    }

    /// A sample of the kind the estimator mode does not use: answered (the host counts on one
    /// answer per frame) but not acted on, and it does not feed the failsafe.
    fn ignore_sample(&mut self, seq: u16) {
        self.ignored = self.ignored.wrapping_add(1);
        if !self.wrong_kind_warned {
            self.wrong_kind_warned = true;
            self.log_fmt(
                LogLevel::Warn,
                format_args!("ignoring frames of the kind the estimator mode does not use"),
            );
        }
        self.send_actuators(seq, [0.0; 3], [0.0; 3], 0, self.q_est);
    }

    fn on_command(&mut self, frame: CommandFrame, now_us: u64) {
        if matches!(
            frame.command,
            Command::DescribeController | Command::DescribeParam(_) | Command::SetParam { .. }
        ) {
            // Not in version 1: no answer, as from a board that could not decode the frame.
            return;
        }
        let result = self.apply(frame.command, now_us);
        let answer = match result {
            Ok(_) => BoardFrame::Ack { id: frame.id },
            Err(reason) => BoardFrame::Nack {
                id: frame.id,
                reason,
            },
        };
        // The answer first, so a host waiting for it is not held up by the event's Log line.
        self.send(&answer);
        if let Ok(Some((level, text))) = result {
            self.log_fmt(level, format_args!("{text}"));
        }
        if result.is_ok() && frame.command == Command::Ping {
            self.send_hello();
        }
    }

    /// `Arm`: refused while the e-stop is latched; a repeated Arm (a host retrying) is
    /// acknowledged and changes nothing.
    fn arm(&mut self, now_us: u64) -> Result<(), NackReason> {
        if self.estop_latched {
            return Err(NackReason::EstopLatched);
        }
        if !self.armed {
            if self.non_finite {
                self.q_est = IDENTITY;
                self.non_finite = false;
            }
            self.failsafe_tripped = false;
            self.armed = true;
            // The timeout counts from the arm, not from a frame before it.
            self.last_valid_frame_us = now_us;
            self.push_event(Event::Arm);
        }
        Ok(())
    }

    /// `SetVehicle`, disarmed only; it disarms, as the stop point may have moved with the PWM
    /// law.
    fn set_vehicle(&mut self, v: &VehicleParams) -> Result<(), NackReason> {
        if self.armed {
            return Err(NackReason::Armed);
        }
        let mixer = Mixer::<f32>::new(v).map_err(nack)?;
        self.pwm_stop = mixer.pwm_stop();
        self.disarm();
        self.push_event(Event::SetVehicle(event::vehicle(v, self.pwm_stop)));
        Ok(())
    }

    /// `SetSensorScale`, disarmed only.
    fn set_sensor_scale(&mut self, s: &SensorScale) -> Result<(), NackReason> {
        if self.armed {
            return Err(NackReason::Armed);
        }
        params::check_sensor_scale(s).map_err(nack)?;
        self.gyro_rad_s_per_count = gyro_scale(s);
        self.accel_m_s2_per_count = accel_scale(s);
        self.push_event(Event::SetSensorScale(hilrig_sensor_scale_t {
            gyro_dps: s.gyro_dps,
            accel_g: s.accel_g,
        }));
        Ok(())
    }

    /// `SetEstimator`, disarmed only: a new mode starts its estimate afresh.
    fn set_estimator(&mut self, cfg: &EstimatorConfig) -> Result<(), NackReason> {
        if self.armed {
            return Err(NackReason::Armed);
        }
        params::check_estimator(cfg).map_err(nack)?;
        if cfg.mode != self.estimator_mode {
            self.q_est = IDENTITY;
            self.last_t_us = None;
        }
        self.estimator_mode = cfg.mode;
        self.wrong_kind_warned = false;
        self.push_event(Event::SetEstimator(event::estimator(cfg)));
        Ok(())
    }

    /// Carry out `command`; `Ok(Some(..))` is a line to log after the `Ack`.
    fn apply(
        &mut self,
        command: Command,
        now_us: u64,
    ) -> Result<Option<(LogLevel, &'static str)>, NackReason> {
        match command {
            Command::Ping => {}
            Command::Arm => self.arm(now_us)?,
            Command::Disarm => {
                self.disarm();
                self.push_event(Event::Disarm);
            }
            Command::EmergencyStop => {
                self.disarm();
                self.push_event(Event::EmergencyStop);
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
                    self.push_event(Event::EmergencyStopCleared);
                    return Ok(Some((LogLevel::Info, "emergency stop cleared; Arm to fly")));
                }
            }
            Command::Reset => {
                self.disarm();
                self.q_est = IDENTITY;
                self.last_t_us = None;
                self.push_event(Event::Reset);
            }
            Command::SelectController(kind) => {
                if self.hello.controllers & kind.bit() == 0 {
                    return Err(NackReason::UnknownController);
                }
                self.controller = kind;
                self.push_event(Event::SelectController(kind as u8));
            }
            Command::SetClf(p) => {
                params::clf_gains::<f32>(&p).map_err(nack)?;
                self.push_event(Event::SetClf(event::clf(&p)));
            }
            Command::SetPid(p) => {
                params::pid_gains::<f32>(&p).map_err(nack)?;
                self.push_event(Event::SetPid(event::pid(&p)));
            }
            Command::SetVehicle(v) => self.set_vehicle(&v)?,
            Command::SetSensorScale(s) => self.set_sensor_scale(&s)?,
            Command::SetEstimator(cfg) => self.set_estimator(&cfg)?,
            Command::SetFailsafe { timeout_ms } => {
                params::check_failsafe_ms(timeout_ms).map_err(nack)?;
                self.failsafe_timeout_us = u64::from(timeout_ms) * 1000;
                self.push_event(Event::SetFailsafe(timeout_ms));
            }
            // Version 2, never reaches here (see `on_command`).
            Command::DescribeController | Command::DescribeParam(_) | Command::SetParam { .. } => {}
        }
        Ok(None)
    }
}
