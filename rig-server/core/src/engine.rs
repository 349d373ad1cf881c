//! One trial: handshake, configuration, arm, the control periods (lockstep or real time),
//! disarm, metrics. A plain blocking function over a [`Link`]; the CLI, the server and batches
//! wrap it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use hilrig_archive::{
    ActuatorsRecord, DisturbanceRecord, EventRecord, ImuRecord, LinkRecord, PeriodRecord,
    TruthRecord,
};
use plant_model::{ActuatorInput, MetricsAccumulator, Plant};
use protocol::{
    Actuators, BoardFrame, Command, ControllerKind, EstimatorConfig, EstimatorMode, Hello,
    HostFrame, Imu, MAX_WIRE, NackReason, State, Status,
};

use crate::abort::{Abort, AbortCode};
use crate::config::{Timing, TrialSpec};
use crate::faults::{FaultInjector, FrameFate};
use crate::link::Link;
use crate::session::{Session, SessionError};

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialStatus {
    /// Ran to its end.
    Completed,
    /// The vehicle crashed (|roll| or |pitch| > 60°, or a non-finite state): a result.
    Crashed,
    /// Stopped early: user stop, emergency stop, lost link, board silent, setup failure.
    Aborted,
}

/// Flags the outside world sets to end a trial; checked every period.
#[derive(Debug, Default)]
pub struct TrialControl {
    /// End the trial, disarm the board.
    pub stop: AtomicBool,
    /// With `stop`: the rig is shutting down (the abort says so rather than blaming the operator).
    pub shutting_down: AtomicBool,
    /// Send an emergency stop to the board at once and end the trial; while it is set no trial
    /// arms. Shared: the server hands every trial its one latch, which only a person releases.
    pub estop: Arc<AtomicBool>,
    /// Disturbances to add at the next period (`POST /api/trials/{id}/inject`), their times
    /// counted from then. The trial takes them only when the lock is free: it never waits.
    pub inject: std::sync::Mutex<Vec<plant_model::Event>>,
}

/// Most disturbances waiting to be injected into one trial at a time.
pub const MAX_PENDING_INJECTIONS: usize = 16;

impl TrialControl {
    /// Controls whose emergency stop is `latch`.
    pub fn with_estop(latch: Arc<AtomicBool>) -> Self {
        Self {
            stop: AtomicBool::new(false),
            shutting_down: AtomicBool::new(false),
            estop: latch,
            inject: std::sync::Mutex::new(Vec::new()),
        }
    }
}

/// A decimated live sample for viewers (~50 Hz).
#[derive(Debug, Clone, Serialize)]
pub struct LiveSample {
    /// Simulation time, s.
    pub t_s: f64,
    /// Period index.
    pub k: u64,
    /// Periods in the trial.
    pub periods: u64,
    /// True Euler angles (roll, pitch, yaw), deg.
    pub euler_deg: [f64; 3],
    /// True attitude, body → world, `[w, x, y, z]`.
    pub q: [f64; 4],
    /// The board's estimate in its last answer.
    pub q_est: Option<[f64; 4]>,
    /// Its PWM commands (duty × 65535) in its last answer.
    pub pwm: Option<[u16; 4]>,
    /// True body rates, rad/s.
    pub omega_rad_s: [f64; 3],
    /// Commanded torque, N·m.
    pub torque_nm: [f64; 3],
    /// Disturbance torque the plant applied over the period, N·m.
    pub disturbance_nm: [f64; 3],
    /// PWM commands, % duty.
    pub pwm_pct: [f64; 4],
    /// Last round trip, µs.
    pub rtt_us: Option<f64>,
    /// Lateness of this period's send, µs.
    pub lateness_us: f64,
    /// Board armed.
    pub armed: bool,
    /// The board's failsafe is active (its status flag in the last answer).
    pub failsafe: bool,
    /// The board's own emergency-stop latch is set (its status flag in the last answer).
    pub estop: bool,
}

/// Where a trial's records go.
pub trait TrialSink {
    /// Whether to build a [`PeriodRecord`] every period (false: only events).
    fn wants_periods(&self) -> bool;
    /// One period.
    fn period(&mut self, record: PeriodRecord);
    /// One event.
    fn event(&mut self, record: EventRecord);
    /// One live sample (already decimated).
    fn live(&mut self, _sample: &LiveSample) {}
    /// The board's greeting, once the handshake is done.
    fn hello(&mut self, _hello: &Hello) {}
    /// Why the sink can no longer keep records, if it cannot (the trial stops).
    fn failure(&self) -> Option<String> {
        None
    }
}

/// A sink that keeps nothing.
pub struct NullSink;

impl TrialSink for NullSink {
    fn wants_periods(&self) -> bool {
        false
    }
    fn period(&mut self, _: PeriodRecord) {}
    fn event(&mut self, _: EventRecord) {}
}

/// A board's own controller, as it announced itself (protocol version 2).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BoardController {
    /// Its name.
    pub name: String,
    /// Its parameters in index order, with the values the trial flew.
    pub params: Vec<BoardParam>,
}

/// One parameter of a board's own controller.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BoardParam {
    /// Name.
    pub name: String,
    /// Unit, empty when dimensionless.
    pub unit: String,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// The board's default.
    pub default: f32,
    /// The value flown.
    pub value: f32,
}

impl BoardParam {
    fn from_info(p: &protocol::ParamInfo) -> Self {
        Self {
            name: p.name.to_string(),
            unit: p.unit.to_string(),
            min: p.min,
            max: p.max,
            default: p.default,
            value: p.value,
        }
    }

    /// `omega_n (rad/s, 0.1–200, default 12)`.
    pub fn describe(&self) -> String {
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!("{}, ", self.unit)
        };
        format!(
            "{} ({unit}{}–{}, default {})",
            self.name, self.min, self.max, self.default
        )
    }
}

/// Everything a trial measured (the CLI's JSON line, the catalog's row).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrialReport {
    /// Outcome.
    pub status: TrialStatus,
    /// Why it was aborted, for people.
    pub abort_reason: Option<String>,
    /// Why it was aborted, for programs (absent in reports written before codes existed).
    #[serde(default)]
    pub abort_code: Option<AbortCode>,
    /// Controller name.
    pub controller: String,
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Periods flown.
    pub periods: u64,
    /// Peak geodesic attitude error after onset, deg.
    pub peak_error_deg: f64,
    /// Time from onset until the error stays within 2°, s.
    pub settle_time_s: Option<f64>,
    /// RMS attitude error after onset, deg.
    pub rms_error_deg: f64,
    /// Peak error of the board's own attitude estimate (`q_est` of its answers) after onset,
    /// deg: the measure a flight log gives. `None` when no answer carried one.
    #[serde(default)]
    pub peak_error_est_deg: Option<f64>,
    /// RMS error of the board's estimate after onset, deg.
    #[serde(default)]
    pub rms_error_est_deg: Option<f64>,
    /// Settling time of the board's estimate into the 2° band, s.
    #[serde(default)]
    pub settle_time_est_s: Option<f64>,
    /// Σ‖τ‖²·T after onset.
    pub effort: f64,
    /// Largest ‖τ‖, N·m.
    pub max_torque_nm: f64,
    /// Time with a rotor saturated, s.
    pub saturated_s: f64,
    /// Whether it crashed.
    pub crashed: bool,
    /// Host → board period frames handed to the link (dropped ones excluded).
    pub frames_sent: u64,
    /// Matching answers received.
    pub frames_received: u64,
    /// Host → board frames deliberately corrupted.
    pub frames_corrupt: u64,
    /// Host → board frames deliberately dropped.
    pub frames_dropped: u64,
    /// Periods whose answer did not arrive in time.
    pub deadline_misses: u64,
    /// Round trip, median, µs.
    pub rtt_us_p50: Option<f64>,
    /// Round trip, 99th percentile, µs.
    pub rtt_us_p99: Option<f64>,
    /// Lateness of the period start, 99th percentile, µs (0 in lockstep).
    pub lateness_us_p99: Option<f64>,
    /// Lateness, median, µs.
    pub lateness_us_p50: Option<f64>,
    /// Lateness, largest, µs.
    pub lateness_us_max: Option<f64>,
    /// Wall time of the control loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// The board's greeting.
    pub hello: Option<Hello>,
    /// The protocol version the rig spoke with the board (the one its `Hello` announced).
    #[serde(default)]
    pub protocol_version: Option<u8>,
    /// The board's own controller as it described itself (protocol version 2, `--controller
    /// board`), with every parameter's value as set for the trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_controller: Option<BoardController>,
    /// Bad frames the rig heard from the board.
    pub rx_bad_frames: u64,
    /// What the host did for the trial (idle polling, CPU pin) or could not do, one line each:
    /// speeds are only comparable between trials with the same notes.
    #[serde(default)]
    pub host_tuning: Vec<String>,
}

const HELLO_TIMEOUT: Duration = Duration::from_secs(2);
const ACK_TIMEOUT: Duration = Duration::from_millis(500);
/// Lockstep: how long one reply may take before it is a miss.
const LOCKSTEP_REPLY_TIMEOUT: Duration = Duration::from_millis(200);
/// Lockstep: consecutive misses that mean the board stopped answering.
const LOCKSTEP_MAX_MISSES: u32 = 3;
/// Real time: silence that means the board stopped answering.
const REALTIME_SILENCE: Duration = Duration::from_millis(250);
/// Live viewers get one sample per this much simulated time.
const LIVE_PERIOD_S: f64 = 0.02;

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted.get(idx).copied()
}

fn pwm_to_pct(pwm: u16) -> f64 {
    f64::from(pwm) / 65535.0 * 100.0
}

fn ns(secs: f64) -> u64 {
    (secs * 1e9).round().max(0.0) as u64
}

struct Loop<'a> {
    spec: &'a TrialSpec,
    ctl: &'a TrialControl,
    sink: &'a mut dyn TrialSink,
    started: Instant,
    report: TrialReport,
    rtts: Vec<f64>,
    lateness: Vec<f64>,
    last_status: Status,
}

impl Loop<'_> {
    fn wall_ns(&self) -> u64 {
        u64::try_from(self.started.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    fn event(&mut self, t_sim_s: f64, kind: &str, detail: impl Into<String>) {
        let wall_ns = self.wall_ns();
        self.sink.event(EventRecord {
            t_sim_ns: ns(t_sim_s),
            wall_ns,
            kind: kind.into(),
            detail: detail.into(),
        });
    }

    fn abort(&mut self, t_sim_s: f64, code: AbortCode, message: impl Into<String>) {
        let a = Abort::new(code, message);
        self.event(t_sim_s, "abort", a.to_string());
        self.report.set_abort(a);
    }

    /// Status edges become events.
    fn status_events(&mut self, t: f64, s: Status) {
        let before = self.last_status;
        for (flag, on, off) in [
            (Status::ARMED, "armed", "disarmed"),
            (Status::FAILSAFE, "failsafe", "failsafe_cleared"),
            (Status::ESTOP_LATCHED, "estop", "estop_cleared"),
            (Status::NON_FINITE, "non_finite", "non_finite_cleared"),
        ] {
            match (before.has(flag), s.has(flag)) {
                (false, true) => self.event(t, on, "board status"),
                (true, false) => self.event(t, off, "board status"),
                _ => {}
            }
        }
        self.last_status = s;
    }

    fn side_frames(&mut self, t: f64, frames: Vec<BoardFrame>) {
        for f in frames {
            match f {
                BoardFrame::Log(l) => self.event(t, "log", format!("{:?}: {}", l.level, l.text)),
                BoardFrame::Hello(h) => self.event(t, "hello", format!("{h:?}")),
                _ => {}
            }
        }
    }
}

/// The vehicle as the board should model it: the plant's own parameters, i.e. a board whose
/// calibration is right. (A mis-calibrated board is a trial of its own: change the plant.)
pub fn board_vehicle(c: &plant_model::PlantConfig) -> protocol::VehicleParams {
    let v = &c.vehicle;
    protocol::VehicleParams {
        inertia_kg_m2: v.inertia_diag_kg_m2.map(|x| x as f32),
        mass_kg: v.mass_kg as f32,
        arm_m: v.arm_length_m as f32,
        kappa1: v.kappa1_n_per_rpm2 as f32,
        kappa2: v.kappa2_nm_per_rpm2 as f32,
        rpm_min: c.motors.rpm_min as f32,
        rpm_max: c.motors.rpm_max as f32,
        pwm_slope: c.pwm_law.slope as f32,
        pwm_intercept: c.pwm_law.intercept as f32,
    }
}

fn estop_latched(ctl: &TrialControl) -> bool {
    ctl.estop.load(Ordering::SeqCst)
}

/// Configure the board for `spec`. Its own emergency-stop latch is left as it is: only the
/// operator's release clears it, so a board latched by an e-stop refuses to arm and the trial
/// says why.
fn configure(
    session: &mut Session<'_>,
    spec: &TrialSpec,
    plant: &Plant,
) -> Result<(), SessionError> {
    let s = &plant.config().sensors;
    let sensors = (
        s.gyro_full_scale_dps.round() as u16,
        s.accel_full_scale_g.round() as u8,
    );
    let cmds = [
        Command::Disarm,
        Command::SetVehicle(board_vehicle(plant.config())),
        Command::SetSensorScale(protocol::SensorScale {
            gyro_dps: sensors.0,
            accel_g: sensors.1,
        }),
        Command::SetEstimator(EstimatorConfig {
            mode: spec.estimator,
            gain: firmware_core::defaults::estimator().gain,
        }),
        Command::SetClf(spec.clf),
        Command::SetPid(spec.pid),
        Command::SelectController(spec.controller),
        Command::Reset,
    ];
    for c in cmds {
        session.command(c, ACK_TIMEOUT)?;
    }
    Ok(())
}

/// Why the board's own controller's parameters could not be set.
#[derive(Debug, thiserror::Error)]
enum ParamsError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(
        "the board speaks protocol version {0}, which cannot set its controller's parameters \
         (params need version 2); fly it without params"
    )]
    TooOld(u8),
    #[error("params.{name}: {message}")]
    Field { name: String, message: String },
}

/// Protocol version 2, `--controller board`: ask the board for its controller and parameters,
/// set each to the trial's value or the announced default (so a trial never inherits the last
/// one's), and read back what was set.
fn set_board_params(
    session: &mut Session<'_>,
    spec: &TrialSpec,
) -> Result<Option<BoardController>, ParamsError> {
    if spec.controller != ControllerKind::Board {
        return Ok(None);
    }
    if session.version < 2 {
        return match spec.params.is_empty() {
            true => Ok(None),
            false => Err(ParamsError::TooOld(session.version)),
        };
    }
    let (info, announced) = crate::session::describe_board_controller(session, ACK_TIMEOUT)?;
    let described: Vec<BoardParam> = announced.iter().map(BoardParam::from_info).collect();
    let list = || {
        if described.is_empty() {
            "it announces none".to_string()
        } else {
            let all: Vec<String> = described.iter().map(BoardParam::describe).collect();
            format!("it has {}", all.join(", "))
        }
    };
    for name in spec.params.keys() {
        if !described.iter().any(|p| &p.name == name) {
            return Err(ParamsError::Field {
                name: name.clone(),
                message: format!(
                    "the board's controller {} has no such parameter; {}",
                    info.name,
                    list()
                ),
            });
        }
    }
    let mut params = Vec::with_capacity(described.len());
    for (p, wire) in described.iter().zip(&announced) {
        let value = spec.params.get(&p.name).copied().unwrap_or(p.default);
        if !(value.is_finite() && p.min <= value && value <= p.max) {
            return Err(ParamsError::Field {
                name: p.name.clone(),
                message: format!("{value} is outside the board's range for {}", p.describe()),
            });
        }
        session.command(
            Command::SetParam {
                index: wire.index,
                value,
            },
            ACK_TIMEOUT,
        )?;
        params.push(BoardParam { value, ..p.clone() });
    }
    Ok(Some(BoardController {
        name: info.name.to_string(),
        params,
    }))
}

/// Run one trial over `link`. Never panics on anything the board says; every way out ends with
/// the board told to disarm (when the link still works) and a report.
pub fn run_trial(
    spec: &TrialSpec,
    link: &mut dyn Link,
    ctl: &TrialControl,
    sink: &mut dyn TrialSink,
) -> TrialReport {
    let report = TrialReport::empty(spec);
    let mut lp = Loop {
        spec,
        ctl,
        sink,
        started: Instant::now(),
        report,
        rtts: Vec::with_capacity(spec.periods() as usize),
        lateness: Vec::with_capacity(spec.periods() as usize),
        last_status: Status::default(),
    };
    let mut session = Session::new(link);
    if estop_latched(ctl) {
        lp.abort(
            0.0,
            AbortCode::EmergencyStop,
            "the emergency stop is latched; release it before a trial",
        );
        return lp.report;
    }

    let plant = match Plant::new(crate::plant_config(spec), spec.seed) {
        Ok(p) => p,
        Err(e) => {
            lp.abort(0.0, AbortCode::Plant, format!("plant configuration: {e}"));
            return lp.report;
        }
    };

    match session.handshake(HELLO_TIMEOUT) {
        Ok(h) => {
            lp.event(0.0, "hello", format!("{h:?}"));
            lp.sink.hello(&h);
            if !h.offers(spec.controller) {
                lp.abort(
                    0.0,
                    AbortCode::ControllerNotOffered,
                    format!(
                        "the board does not offer controller {}",
                        spec.controller.name()
                    ),
                );
                return lp.report;
            }
            lp.report.hello = Some(h);
            lp.report.protocol_version = Some(session.version);
            lp.event(
                0.0,
                "protocol",
                format!(
                    "speaking protocol version {} with the board (its Hello's; this rig speaks \
                     versions {}–{})",
                    session.version,
                    protocol::OLDEST_PROTOCOL_VERSION,
                    protocol::PROTOCOL_VERSION
                ),
            );
        }
        Err(e) => {
            lp.abort(0.0, AbortCode::Handshake, e.to_string());
            return lp.report;
        }
    }
    if let Err(e) = configure(&mut session, spec, &plant) {
        lp.abort(
            0.0,
            AbortCode::Configure,
            format!("configuring the board: {e}"),
        );
        return lp.report;
    }
    match set_board_params(&mut session, spec) {
        Ok(None) => {}
        Ok(Some(c)) => {
            let detail = serde_json::to_string(&c).unwrap_or_default();
            lp.event(0.0, "board_controller", detail);
            lp.report.board_controller = Some(c);
        }
        Err(e) => {
            lp.abort(
                0.0,
                AbortCode::Configure,
                format!("configuring the board's controller: {e}"),
            );
            return lp.report;
        }
    }

    // A panic while flying (the plant, a sink, a fault model) is caught here, while the link
    // is still ours, so the board is told to disarm before anything else unwinds.
    let flown = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        fly(&mut lp, &mut session, plant);
    }));
    if let Err(panic) = flown {
        // Disarm first: recording the abort goes through the sink, which may be what panicked.
        let _ = session.command(Command::Disarm, ACK_TIMEOUT);
        let what = crate::abort::panic_message(panic.as_ref());
        let t = lp.report.periods as f64 * spec.dt_secs();
        lp.abort(t, AbortCode::Panic, format!("the trial panicked: {what}"));
    }

    // Disarm whatever happened, if the link still works.
    if session.command(Command::Disarm, ACK_TIMEOUT).is_ok() {
        let t = lp.report.periods as f64 * spec.dt_secs();
        lp.event(t, "disarmed", "end of trial");
    }
    let frames = std::mem::take(&mut session.side_frames);
    let t = lp.report.periods as f64 * spec.dt_secs();
    lp.side_frames(t, frames);
    lp.report.rx_bad_frames = u64::from(session.rx_stats().bad_frames());

    let mut r = std::mem::take(&mut lp.rtts);
    r.sort_by(f64::total_cmp);
    lp.report.rtt_us_p50 = percentile(&r, 0.5);
    lp.report.rtt_us_p99 = percentile(&r, 0.99);
    let mut l = std::mem::take(&mut lp.lateness);
    l.sort_by(f64::total_cmp);
    lp.report.lateness_us_p50 = percentile(&l, 0.5);
    lp.report.lateness_us_p99 = percentile(&l, 0.99);
    lp.report.lateness_us_max = l.last().copied();
    lp.report
}

fn fly(lp: &mut Loop<'_>, session: &mut Session<'_>, mut plant: Plant) {
    let spec = lp.spec;
    let dt = spec.dt_secs();
    let periods = spec.periods();
    let realtime = spec.timing == Timing::RealTime;
    let truth_mode = spec.estimator == EstimatorMode::Truth;
    let mut faults = FaultInjector::new(spec.link_faults, spec.seed);
    let mut metrics = MetricsAccumulator::new(spec.scenario.onset_secs);
    // The same metrics on the board's own estimate, as a flight log records it.
    let mut metrics_est = MetricsAccumulator::new(spec.scenario.onset_secs);
    let mut input = if spec.ideal_actuators {
        ActuatorInput::Torque([0.0; 3])
    } else {
        ActuatorInput::Pwm([plant.hover_pwm_pct(); 4])
    };
    let mut consecutive_misses = 0u32;
    let mut last_reply = Instant::now();
    let mut next_live = 0.0f64;
    let mut last_rtt = None;
    let mut buf = [0u8; MAX_WIRE];

    // The last look before the motors may spin.
    if estop_latched(lp.ctl) {
        let _ = session.command(Command::EmergencyStop, ACK_TIMEOUT);
        lp.abort(
            0.0,
            AbortCode::EmergencyStop,
            "emergency stop before arming",
        );
        return;
    }
    match session.command(Command::Arm, ACK_TIMEOUT) {
        Ok(()) => {}
        Err(SessionError::Refused {
            nack: NackReason::EstopLatched,
            ..
        }) => {
            lp.abort(
                0.0,
                AbortCode::EmergencyStop,
                "the board's own emergency stop is latched: a person releases it \
                 (the dashboard's release, or `rig-server estop release --board BOARD`)",
            );
            return;
        }
        Err(e) => {
            lp.abort(0.0, AbortCode::Arm, format!("arming: {e}"));
            return;
        }
    }
    lp.event(0.0, "armed", "armed by the rig");
    lp.started = Instant::now();
    let t0 = lp.started;

    for k in 0..periods {
        let t = k as f64 * dt;
        if estop_latched(lp.ctl) {
            // Straight to the board, ahead of anything else.
            let _ = session.command(Command::EmergencyStop, ACK_TIMEOUT);
            lp.event(t, "estop", "emergency stop from the operator");
            lp.abort(t, AbortCode::EmergencyStop, "emergency stop");
            break;
        }
        if lp.ctl.stop.load(Ordering::Relaxed) {
            if lp.ctl.shutting_down.load(Ordering::Relaxed) {
                lp.abort(t, AbortCode::Shutdown, "rig-server is shutting down");
            } else {
                lp.abort(t, AbortCode::OperatorStop, "stopped by the operator");
            }
            break;
        }

        // Disturbances injected from outside start now (their start_secs count from here).
        if let Ok(mut pending) = lp.ctl.inject.try_lock()
            && !pending.is_empty()
        {
            for e in pending.drain(..) {
                let e = e.delayed(t);
                plant.inject(&e);
                lp.event(
                    t,
                    "inject",
                    format!(
                        "injected {}: {}",
                        e.kind(),
                        serde_json::to_string(&e).unwrap_or_default()
                    ),
                );
            }
        }

        // Pace (real time): absolute deadline, sleep then spin the last stretch.
        let lateness_us = if realtime {
            let due = t0 + Duration::from_secs_f64(t);
            crate::clock::wait_until(due);
            Instant::now().saturating_duration_since(due).as_secs_f64() * 1e6
        } else {
            0.0
        };
        lp.lateness.push(lateness_us);

        let seq = k as u16;
        let t_us_full = (t * 1e6).round() as u64;
        if !realtime {
            session.set_sim_time_us(t_us_full);
        }
        let t_us = t_us_full as u32;
        let imu = plant.sample_imu();
        let truth = plant.truth();
        let frame = if truth_mode {
            HostFrame::State(State {
                seq,
                t_us,
                q: truth.q.map(|v| v as f32),
                omega_rad_s: truth.omega_rad_s.map(|v| v as f32),
            })
        } else {
            HostFrame::Imu(Imu {
                seq,
                t_us,
                gyro: imu.gyro_counts,
                accel: imu.accel_counts,
            })
        };
        let n = Session::encode(&frame, &mut buf);
        let fate = faults.apply(&mut buf[..n]);
        let delay_us = faults.delay_us();
        let sent_at = Instant::now();
        let mut reply: Option<Actuators> = None;
        match fate {
            FrameFate::Dropped => lp.report.frames_dropped += 1,
            FrameFate::Sent | FrameFate::Corrupted => {
                if fate == FrameFate::Corrupted {
                    lp.report.frames_corrupt += 1;
                } else {
                    lp.report.frames_sent += 1;
                }
                if realtime && delay_us > 0.0 {
                    crate::clock::wait_until(sent_at + Duration::from_secs_f64(delay_us * 1e-6));
                }
                if let Err(e) = session.send_raw(&buf[..n]) {
                    lp.abort(t, AbortCode::LinkLost, e.to_string());
                    break;
                }
                if fate == FrameFate::Sent {
                    let deadline = if realtime {
                        // Leave the rest of the period for the plant and the recorder.
                        t0 + Duration::from_secs_f64(t + dt * 0.9)
                    } else {
                        sent_at + LOCKSTEP_REPLY_TIMEOUT
                    };
                    match wait_reply(session, seq, deadline) {
                        Ok(r) => reply = r,
                        Err(e) => {
                            lp.abort(t, AbortCode::LinkLost, e.to_string());
                            break;
                        }
                    }
                }
            }
        }
        let frames = std::mem::take(&mut session.side_frames);
        lp.side_frames(t, frames);

        let rtt_us = reply.map(|_| sent_at.elapsed().as_secs_f64() * 1e6);
        if let Some(r) = &reply {
            lp.report.frames_received += 1;
            consecutive_misses = 0;
            last_reply = Instant::now();
            lp.status_events(t, r.status);
            if let Some(v) = rtt_us {
                lp.rtts.push(v);
                last_rtt = Some(v);
            }
        } else if fate == FrameFate::Sent {
            lp.report.deadline_misses += 1;
            consecutive_misses += 1;
            let silent = if realtime {
                last_reply.elapsed() > REALTIME_SILENCE
            } else {
                consecutive_misses >= LOCKSTEP_MAX_MISSES
            };
            if silent {
                lp.event(
                    t,
                    "failsafe",
                    "the board stopped answering; the rig holds the last PWM",
                );
                lp.abort(
                    t,
                    AbortCode::BoardSilent,
                    format!(
                        "the board stopped answering ({} on {})",
                        if realtime {
                            format!("no reply for {} ms", REALTIME_SILENCE.as_millis())
                        } else {
                            format!(
                                "{consecutive_misses} frames in a row unanswered within {} ms",
                                LOCKSTEP_REPLY_TIMEOUT.as_millis()
                            )
                        },
                        session.describe()
                    ),
                );
                break;
            }
        }

        // The new command takes effect after the transport delay: the round trip in real time,
        // the injected delay in lockstep (simulated time stays exact).
        let effect_s = if realtime {
            rtt_us.unwrap_or(0.0) * 1e-6 + delay_us * 1e-6
        } else {
            delay_us * 1e-6
        }
        .clamp(0.0, dt);
        let new_input = reply.as_ref().map(|r| {
            if spec.ideal_actuators {
                ActuatorInput::Torque(r.torque_nm.map(f64::from))
            } else {
                ActuatorInput::Pwm(r.pwm.map(pwm_to_pct))
            }
        });
        // The previous command holds until the new one takes effect (a zero-length step is a
        // no-op in the plant).
        let (held_s, rest_s) = if new_input.is_some() {
            (effect_s, dt - effect_s)
        } else {
            (0.0, dt)
        };
        let held = plant.step(input, held_s);
        if let Some(ni) = new_input {
            input = ni;
        }
        let rest = plant.step(input, rest_s);
        let step = if rest_s > 0.0 { rest } else { held };
        let after = plant.truth();
        let torque_cmd = reply
            .map(|r| r.torque_nm.map(f64::from))
            .unwrap_or([0.0; 3]);
        let saturated = held.saturated
            || rest.saturated
            || reply.is_some_and(|r| r.status.has(Status::SATURATED));
        metrics.push(
            after.time_secs,
            after.q,
            after.omega_rad_s,
            torque_cmd,
            saturated,
            dt,
        );
        if let Some(r) = &reply {
            // The estimate the board formed from the sample of time t (the reply to period k).
            metrics_est.push(
                t,
                r.q_est.to_quat().map(f64::from),
                [0.0; 3],
                torque_cmd,
                saturated,
                dt,
            );
        }
        lp.report.periods = k + 1;

        if lp.sink.wants_periods() {
            let rec = PeriodRecord {
                k,
                t_sim_ns: ns(t),
                wall_ns: lp.wall_ns(),
                truth: TruthRecord {
                    q: truth.q,
                    euler_deg: truth.euler_deg,
                    omega_rad_s: truth.omega_rad_s,
                    rotor_rpm: truth.rotor_rpm,
                },
                imu: ImuRecord {
                    gyro_counts: imu.gyro_counts,
                    accel_counts: imu.accel_counts,
                    gyro_rad_s: imu.gyro_rad_s,
                    accel_m_s2: imu.accel_m_s2,
                },
                actuators: reply.map(|r| actuators_record(&r)),
                disturbance: DisturbanceRecord {
                    torque_nm: step.disturbance_torque_nm,
                    pwm_offset_pct: step.pwm_offset_pct,
                    active: step.disturbance_torque_nm.iter().any(|v| *v != 0.0)
                        || step.pwm_offset_pct.iter().any(|v| *v != 0.0),
                },
                applied_torque_nm: step.actuator_torque_nm,
                link: LinkRecord {
                    rtt_us,
                    lateness_us,
                    missed: reply.is_none(),
                    frames_sent: lp.report.frames_sent,
                    frames_received: lp.report.frames_received,
                    frames_corrupt: lp.report.frames_corrupt,
                    frames_dropped: lp.report.frames_dropped,
                    deadline_misses: lp.report.deadline_misses,
                },
            };
            lp.sink.period(rec);
        }
        if t >= next_live {
            next_live = t + LIVE_PERIOD_S;
            let sample = LiveSample {
                t_s: t,
                k,
                periods,
                euler_deg: truth.euler_deg,
                omega_rad_s: truth.omega_rad_s,
                q: truth.q,
                q_est: reply.map(|r| r.q_est.to_quat().map(f64::from)),
                pwm: reply.map(|r| r.pwm),
                torque_nm: torque_cmd,
                disturbance_nm: step.disturbance_torque_nm,
                pwm_pct: reply.map(|r| r.pwm.map(pwm_to_pct)).unwrap_or([0.0; 4]),
                rtt_us: last_rtt,
                lateness_us,
                armed: lp.last_status.has(Status::ARMED),
                failsafe: lp.last_status.has(Status::FAILSAFE),
                estop: lp.last_status.has(Status::ESTOP_LATCHED),
            };
            lp.sink.live(&sample);
        }
        if let Some(e) = lp.sink.failure() {
            lp.abort(t, AbortCode::Archive, format!("the archive failed: {e}"));
            break;
        }
        if metrics.crashed() {
            lp.event(
                after.time_secs,
                "crash",
                "attitude beyond 60° or non-finite state",
            );
            lp.report.status = TrialStatus::Crashed;
            break;
        }
    }
    let wall = lp.started.elapsed().as_secs_f64();
    lp.report.wall_s = wall;
    lp.report.realtime_factor = if wall > 0.0 {
        lp.report.periods as f64 * dt / wall
    } else {
        0.0
    };
    let m = metrics.finish();
    lp.report.peak_error_deg = m.peak_error_deg;
    // Settling at the onset itself comes out as a rounding residue of the time difference.
    let settled = |s: Option<f64>| s.map(|s| if s.abs() < 1e-9 { 0.0 } else { s });
    lp.report.settle_time_s = settled(m.settle_time_s);
    lp.report.rms_error_deg = m.rms_error_deg;
    let e = metrics_est.finish();
    if e.samples > 0 {
        lp.report.peak_error_est_deg = Some(e.peak_error_deg);
        lp.report.rms_error_est_deg = Some(e.rms_error_deg);
        lp.report.settle_time_est_s = settled(e.settle_time_s);
    }
    lp.report.effort = m.effort;
    lp.report.max_torque_nm = m.max_torque_nm;
    lp.report.saturated_s = m.saturated_s;
    lp.report.crashed = m.crashed;
    if m.crashed && lp.report.status == TrialStatus::Completed {
        lp.report.status = TrialStatus::Crashed;
    }
}

fn actuators_record(r: &Actuators) -> ActuatorsRecord {
    let q = r.q_est.to_quat();
    let qd = q.map(f64::from);
    ActuatorsRecord {
        seq: r.seq,
        pwm: r.pwm,
        pwm_pct: r.pwm.map(pwm_to_pct),
        armed: r.status.has(Status::ARMED),
        failsafe: r.status.has(Status::FAILSAFE),
        saturated: r.status.has(Status::SATURATED),
        estop: r.status.has(Status::ESTOP_LATCHED),
        non_finite: r.status.has(Status::NON_FINITE),
        controller: r.status.controller().map(|c| c as u8).unwrap_or(u8::MAX),
        torque_nm: r.torque_nm,
        dhat_nm: r.dhat_nm,
        q_est: q,
        euler_est_deg: plant_model::euler_zyx_deg(qd),
        cycles: r.cycles,
    }
}

/// Wait for the answer to `seq`; stale answers are skipped, other frames kept aside.
fn wait_reply(
    session: &mut Session<'_>,
    seq: u16,
    deadline: Instant,
) -> Result<Option<Actuators>, SessionError> {
    while let Some(frame) = session.next_frame(deadline)? {
        match frame {
            BoardFrame::Actuators(a) if a.seq == seq => return Ok(Some(a)),
            BoardFrame::Actuators(_) => {}
            other => session.side_frames.push(other),
        }
    }
    Ok(None)
}

impl TrialReport {
    /// The report of a trial that never flew.
    pub fn aborted(spec: &TrialSpec, abort: Abort) -> Self {
        let mut r = Self::empty(spec);
        r.set_abort(abort);
        r
    }

    /// Mark the report aborted.
    pub fn set_abort(&mut self, abort: Abort) {
        self.status = TrialStatus::Aborted;
        self.abort_reason = Some(abort.message);
        self.abort_code = Some(abort.code);
    }

    /// A report with nothing flown yet.
    pub fn empty(spec: &TrialSpec) -> Self {
        Self {
            status: TrialStatus::Completed,
            abort_reason: None,
            abort_code: None,
            controller: spec.controller.name().into(),
            scenario: spec.scenario_name.clone(),
            seed: spec.seed,
            rate_hz: spec.rate_hz,
            periods: 0,
            peak_error_deg: 0.0,
            settle_time_s: None,
            rms_error_deg: 0.0,
            peak_error_est_deg: None,
            rms_error_est_deg: None,
            settle_time_est_s: None,
            effort: 0.0,
            max_torque_nm: 0.0,
            saturated_s: 0.0,
            crashed: false,
            frames_sent: 0,
            frames_received: 0,
            frames_corrupt: 0,
            frames_dropped: 0,
            deadline_misses: 0,
            rtt_us_p50: None,
            rtt_us_p99: None,
            lateness_us_p99: None,
            lateness_us_p50: None,
            lateness_us_max: None,
            wall_s: 0.0,
            realtime_factor: 0.0,
            hello: None,
            protocol_version: None,
            board_controller: None,
            rx_bad_frames: 0,
            host_tuning: Vec::new(),
        }
    }
}
