//! One trial: handshake, configuration, arm, the control periods (lockstep or real time),
//! disarm, metrics. A plain blocking function over a [`Link`] and a [`Clock`]; the CLI, the
//! server and batches wrap it.
//!
//! The rooms: `setup` (what the board is told before the first period), `flight` (the
//! control period as named steps: pace, send, await the reply, account for it, actuate, record),
//! `record` (the archive's and the viewers' records of a period), `report` (what a trial
//! measured). The steps read time only through the [`Clock`], so `engine/tests.rs` runs the
//! real-time branch on a [`crate::clock::ManualClock`] against a scripted link: misses, late
//! replies, silence, corruption and the e-stop's timing, deterministically and without processes.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use hilrig_archive::{EventRecord, PeriodRecord};
use plant_model::Plant;
use protocol::{BoardFrame, Command, Hello, Status};

use crate::abort::{Abort, AbortCode};
use crate::clock::{Clock, WallClock};
use crate::config::{Timing, TrialSpec};
use crate::link::Link;
use crate::session::Session;

mod flight;
mod record;
mod report;
mod setup;
#[cfg(test)]
mod tests;

pub use report::{BoardController, BoardParam, TrialReport, TrialStatus};
pub use setup::board_vehicle;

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
    /// When the trial first saw the emergency-stop latch and told the board (wall clock): how
    /// late a press reached the trial is this less the press's own time.
    pub estop_seen: std::sync::OnceLock<std::time::SystemTime>,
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
            estop_seen: std::sync::OnceLock::new(),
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

const HELLO_TIMEOUT: Duration = Duration::from_secs(2);
const ACK_TIMEOUT: Duration = Duration::from_millis(500);
/// Lockstep: how long one reply may take before it is a miss.
const LOCKSTEP_REPLY_TIMEOUT: Duration = Duration::from_millis(200);
/// Lockstep: consecutive misses that mean the board stopped answering.
const LOCKSTEP_MAX_MISSES: u32 = 3;
/// Real time: silence that means the board stopped answering.
const REALTIME_SILENCE: Duration = Duration::from_millis(250);
/// Real time: the share of a period the rig waits for the reply; the rest is the plant's and
/// the recorder's.
const REALTIME_REPLY_SHARE: f64 = 0.9;
/// Live viewers get one sample per this much simulated time.
const LIVE_PERIOD_S: f64 = 0.02;

fn ns(secs: f64) -> u64 {
    (secs * 1e9).round().max(0.0) as u64
}

/// Room for one value a period. For a real-time trial every page of it is written once here,
/// before the first period: otherwise each page's first write, every half second at 1 kHz,
/// is a page fault in the trial thread, which waits on the process's address-space lock
/// whenever another thread of the server is mapping or unmapping memory.
fn per_period(spec: &TrialSpec) -> Vec<f64> {
    let n = usize::try_from(spec.periods()).unwrap_or(usize::MAX);
    let mut v = Vec::with_capacity(n);
    if spec.timing == Timing::RealTime {
        v.resize(n, 0.0);
        v.clear();
    }
    v
}

/// A trial in progress: what it reports to, what it has found so far.
struct Trial<'a> {
    spec: &'a TrialSpec,
    ctl: &'a TrialControl,
    sink: &'a mut dyn TrialSink,
    clock: &'a dyn Clock,
    started: Instant,
    report: TrialReport,
    rtts: Vec<f64>,
    lateness: Vec<f64>,
    last_status: Status,
}

impl Trial<'_> {
    fn wall_ns(&self) -> u64 {
        let elapsed = self.clock.now().saturating_duration_since(self.started);
        u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX)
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

    /// Simulation time at the end of what has flown.
    fn t_flown(&self) -> f64 {
        self.report.periods as f64 * self.spec.dt_s()
    }
}

fn estop_latched(ctl: &TrialControl) -> bool {
    ctl.estop.load(Ordering::SeqCst)
}

/// Run one trial over `link` on the wall clock. Never panics on anything the board says; every
/// way out ends with the board told to disarm (when the link still works) and a report.
pub fn run_trial(
    spec: &TrialSpec,
    link: &mut dyn Link,
    ctl: &TrialControl,
    sink: &mut dyn TrialSink,
) -> TrialReport {
    run_trial_on(spec, link, &WallClock, ctl, sink)
}

/// [`run_trial`] with the time read from `clock` (tests run real-time trials on a manual one).
pub fn run_trial_on(
    spec: &TrialSpec,
    link: &mut dyn Link,
    clock: &dyn Clock,
    ctl: &TrialControl,
    sink: &mut dyn TrialSink,
) -> TrialReport {
    let mut trial = Trial {
        spec,
        ctl,
        sink,
        clock,
        started: clock.now(),
        report: TrialReport::empty(spec),
        rtts: per_period(spec),
        lateness: per_period(spec),
        last_status: Status::default(),
    };
    let mut session = Session::new(link);
    let Some(plant) = prepare(&mut trial, &mut session) else {
        return trial.report;
    };

    // A panic while flying (the plant, a sink, a fault model) is caught here, while the link
    // is still ours, so the board is told to disarm before anything else unwinds.
    let flown = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        flight::fly(&mut trial, &mut session, plant);
    }));
    if let Err(panic) = flown {
        // Disarm first: recording the abort goes through the sink, which may be what panicked.
        let _ = session.command(Command::Disarm, ACK_TIMEOUT);
        let what = crate::abort::panic_message(panic.as_ref());
        let t = trial.t_flown();
        trial.abort(t, AbortCode::Panic, format!("the trial panicked: {what}"));
    }

    // Disarm whatever happened, if the link still works.
    if session.command(Command::Disarm, ACK_TIMEOUT).is_ok() {
        let t = trial.t_flown();
        trial.event(t, "disarmed", "end of trial");
    }
    let frames = std::mem::take(&mut session.side_frames);
    let t = trial.t_flown();
    trial.side_frames(t, frames);
    trial.report.rx_bad_frames = u64::from(session.rx_stats().bad_frames());
    link_figures(&mut trial);
    trial.report
}

/// Everything before arming: the e-stop, the plant, the handshake, the board's configuration.
/// `None` when the trial ends here (the report says why).
fn prepare(trial: &mut Trial<'_>, session: &mut Session<'_>) -> Option<Plant> {
    let spec = trial.spec;
    if estop_latched(trial.ctl) {
        let _ = trial.ctl.estop_seen.set(std::time::SystemTime::now());
        trial.abort(
            0.0,
            AbortCode::EmergencyStop,
            "the emergency stop is latched; release it before a trial",
        );
        return None;
    }
    let plant = match Plant::new(crate::plant_config(spec), spec.seed) {
        Ok(p) => p,
        Err(e) => {
            trial.abort(0.0, AbortCode::Plant, format!("plant configuration: {e}"));
            return None;
        }
    };
    greet(trial, session)?;
    if let Err(e) = setup::configure(session, spec, &plant) {
        let message = format!("configuring the board: {e}");
        trial.abort(0.0, AbortCode::Configure, message);
        return None;
    }
    match setup::set_board_params(session, spec) {
        Ok(None) => {}
        Ok(Some(c)) => {
            let detail = serde_json::to_string(&c).unwrap_or_default();
            trial.event(0.0, "board_controller", detail);
            trial.report.board_controller = Some(c);
        }
        Err(e) => {
            let message = format!("configuring the board's controller: {e}");
            trial.abort(0.0, AbortCode::Configure, message);
            return None;
        }
    }
    Some(plant)
}

/// The handshake: the board's `Hello`, the protocol version spoken, the controller offered.
fn greet(trial: &mut Trial<'_>, session: &mut Session<'_>) -> Option<()> {
    let h = match session.handshake(HELLO_TIMEOUT) {
        Ok(h) => h,
        Err(e) => {
            trial.abort(0.0, AbortCode::Handshake, e.to_string());
            return None;
        }
    };
    trial.event(0.0, "hello", format!("{h:?}"));
    trial.sink.hello(&h);
    let controller = trial.spec.controller;
    if !h.offers(controller) {
        let message = format!("the board does not offer controller {}", controller.name());
        trial.abort(0.0, AbortCode::ControllerNotOffered, message);
        return None;
    }
    trial.report.hello = Some(h);
    trial.report.protocol_version = Some(session.version);
    let detail = format!(
        "speaking protocol version {} with the board (its Hello's; this rig speaks versions \
         {}–{})",
        session.version,
        protocol::OLDEST_PROTOCOL_VERSION,
        protocol::PROTOCOL_VERSION
    );
    trial.event(0.0, "protocol", detail);
    Some(())
}

/// Round-trip and lateness quantiles into the report.
fn link_figures(trial: &mut Trial<'_>) {
    let mut r = std::mem::take(&mut trial.rtts);
    r.sort_by(f64::total_cmp);
    trial.report.rtt_us_p50 = report::percentile(&r, 0.5);
    trial.report.rtt_us_p99 = report::percentile(&r, 0.99);
    let mut l = std::mem::take(&mut trial.lateness);
    l.sort_by(f64::total_cmp);
    trial.report.lateness_us_p50 = report::percentile(&l, 0.5);
    trial.report.lateness_us_p99 = report::percentile(&l, 0.99);
    trial.report.lateness_us_max = l.last().copied();
}
