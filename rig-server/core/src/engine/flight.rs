//! The flight: arm, then the control period as named steps over the [`Link`](crate::link::Link)
//! and the [`Clock`] —
//!
//! 1. [`Flight::halt`]: the operator's e-stop and stop, checked before anything else;
//! 2. [`Flight::inject`]: disturbances injected from outside start now;
//! 3. [`Flight::pace`]: real time waits for the period's absolute deadline (lateness);
//! 4. [`Flight::send`]: the sensor frame, through the link faults;
//! 5. [`Flight::await_reply`]: the board's answer to this period, until its deadline;
//! 6. [`Flight::account`]: answered, or a miss; silence ends the trial;
//! 7. [`Flight::actuate`]: the plant integrates the period, the new command taking effect
//!    after the transport delay;
//! 8. [`Flight::record`]: metrics, the archive's record, the live sample; a crash ends it.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use plant_model::{ActuatorInput, ImuSample, MetricsAccumulator, Plant, StepInfo, Truth};
use protocol::{
    Actuators, BoardFrame, Command, EstimatorMode, HostFrame, Imu, MAX_WIRE, NackReason, State,
    Status,
};

use super::record::{self, pwm_to_pct};
use super::{
    ACK_TIMEOUT, LIVE_PERIOD_S, LOCKSTEP_MAX_MISSES, LOCKSTEP_REPLY_TIMEOUT, REALTIME_REPLY_SHARE,
    REALTIME_SILENCE, Trial, TrialStatus, estop_latched,
};
use crate::abort::AbortCode;
use crate::clock::Clock;
use crate::config::Timing;
use crate::faults::{FaultInjector, FrameFate};
use crate::session::{Session, SessionError};

/// Why the flight stops before its last period.
pub(super) struct Halt;

/// What a flight carries from one period to the next.
pub(super) struct Flight<'c> {
    clock: &'c dyn Clock,
    dt: f64,
    realtime: bool,
    truth_mode: bool,
    ideal_actuators: bool,
    plant: Plant,
    faults: FaultInjector,
    metrics: MetricsAccumulator,
    /// The same metrics on the board's own estimate, as a flight log records it.
    metrics_est: MetricsAccumulator,
    input: ActuatorInput,
    consecutive_misses: u32,
    last_reply: Instant,
    next_live: f64,
    pub(super) last_rtt: Option<f64>,
    buf: [u8; MAX_WIRE],
    /// When period 0 went out (real time counts its deadlines from here).
    t0: Instant,
}

/// One period's sensor frame as it went out.
pub(super) struct Sent {
    pub(super) seq: u16,
    pub(super) imu: ImuSample,
    pub(super) truth: Truth,
    pub(super) fate: FrameFate,
    /// Injected transport delay, µs.
    pub(super) delay_us: f64,
    pub(super) sent_at: Instant,
}

/// The board's answer to a period, as the rig took it.
pub(super) struct Answer {
    pub(super) reply: Option<Actuators>,
    pub(super) rtt_us: Option<f64>,
}

/// One period's facts, as the record step takes them.
pub(super) struct Period {
    pub(super) k: u64,
    /// Simulation time of its start, s.
    pub(super) t: f64,
    /// How late it started, µs (0 in lockstep).
    pub(super) lateness_us: f64,
    pub(super) sent: Sent,
    pub(super) answer: Answer,
    pub(super) actuated: Actuated,
}

/// What the plant did over a period.
pub(super) struct Actuated {
    /// The step that covers the end of the period (the rest after the held command, or all).
    pub(super) step: StepInfo,
    pub(super) after: Truth,
    pub(super) torque_cmd: [f64; 3],
    pub(super) saturated: bool,
}

/// Arm, fly every period, put the metrics in the report.
pub(super) fn fly(trial: &mut Trial<'_>, session: &mut Session<'_>, plant: Plant) {
    if arm(trial, session).is_err() {
        return;
    }
    trial.started = trial.clock.now();
    let mut flight = Flight::new(trial, plant);
    for k in 0..trial.spec.periods() {
        if flight.period(trial, session, k).is_err() {
            break;
        }
    }
    flight.finish(trial);
}

/// The last look before the motors may spin, and the arming command.
fn arm(trial: &mut Trial<'_>, session: &mut Session<'_>) -> Result<(), Halt> {
    if estop_latched(trial.ctl) {
        let _ = trial.ctl.estop_seen.set(std::time::SystemTime::now());
        let _ = session.command(Command::EmergencyStop, ACK_TIMEOUT);
        trial.abort(
            0.0,
            AbortCode::EmergencyStop,
            "emergency stop before arming",
        );
        return Err(Halt);
    }
    match session.command(Command::Arm, ACK_TIMEOUT) {
        Ok(()) => {}
        Err(SessionError::Refused {
            nack: NackReason::EstopLatched,
            ..
        }) => {
            trial.abort(
                0.0,
                AbortCode::EmergencyStop,
                "the board's own emergency stop is latched: a person releases it \
                 (the dashboard's release, or `rig-server estop release --board BOARD`)",
            );
            return Err(Halt);
        }
        Err(e) => {
            trial.abort(0.0, AbortCode::Arm, format!("arming: {e}"));
            return Err(Halt);
        }
    }
    trial.event(0.0, "armed", "armed by the rig");
    Ok(())
}

impl<'c> Flight<'c> {
    /// The flight of `trial`, its period 0 going out at `trial.started`.
    fn new(trial: &Trial<'c>, plant: Plant) -> Self {
        let spec = trial.spec;
        let input = if spec.ideal_actuators {
            ActuatorInput::Torque([0.0; 3])
        } else {
            ActuatorInput::Pwm([plant.hover_pwm_pct(); 4])
        };
        Self {
            clock: trial.clock,
            dt: spec.dt_s(),
            realtime: spec.timing == Timing::RealTime,
            truth_mode: spec.estimator == EstimatorMode::Truth,
            ideal_actuators: spec.ideal_actuators,
            plant,
            faults: FaultInjector::new(spec.link_faults, spec.seed),
            metrics: MetricsAccumulator::new(spec.scenario.onset_s),
            metrics_est: MetricsAccumulator::new(spec.scenario.onset_s),
            input,
            consecutive_misses: 0,
            last_reply: trial.started,
            next_live: 0.0,
            last_rtt: None,
            buf: [0u8; MAX_WIRE],
            t0: trial.started,
        }
    }

    /// Period `k`, every step in order.
    fn period(
        &mut self,
        trial: &mut Trial<'_>,
        session: &mut Session<'_>,
        k: u64,
    ) -> Result<(), Halt> {
        let t = k as f64 * self.dt;
        self.halt(trial, session, t)?;
        self.inject(trial, t);
        let lateness_us = self.pace(t);
        trial.lateness.push(lateness_us);
        let sent = self.send(trial, session, k, t)?;
        let answer = self.await_reply(trial, session, &sent, t)?;
        self.account(trial, session, &sent, &answer, t)?;
        let actuated = self.actuate(&sent, &answer);
        trial.report.periods = k + 1;
        let period = Period {
            k,
            t,
            lateness_us,
            sent,
            answer,
            actuated,
        };
        self.record(trial, &period)
    }

    /// Step 1: the operator's emergency stop goes straight to the board, ahead of anything
    /// else; a stop (or the rig shutting down) ends the trial.
    fn halt(&self, trial: &mut Trial<'_>, session: &mut Session<'_>, t: f64) -> Result<(), Halt> {
        if estop_latched(trial.ctl) {
            let _ = trial.ctl.estop_seen.set(std::time::SystemTime::now());
            let _ = session.command(Command::EmergencyStop, ACK_TIMEOUT);
            trial.event(t, "estop", "emergency stop from the operator");
            trial.abort(t, AbortCode::EmergencyStop, "emergency stop");
            return Err(Halt);
        }
        if trial.ctl.stop.load(Ordering::Relaxed) {
            if trial.ctl.shutting_down.load(Ordering::Relaxed) {
                trial.abort(t, AbortCode::Shutdown, "rig-server is shutting down");
            } else {
                trial.abort(t, AbortCode::OperatorStop, "stopped by the operator");
            }
            return Err(Halt);
        }
        Ok(())
    }

    /// Step 2: disturbances injected from outside start now (their `start_s` count from
    /// here). Taken only when the lock is free: the trial never waits for it.
    fn inject(&mut self, trial: &mut Trial<'_>, t: f64) {
        let Ok(mut pending) = trial.ctl.inject.try_lock() else {
            return;
        };
        for e in pending.drain(..) {
            let e = e.delayed(t);
            self.plant.inject(&e);
            let json = serde_json::to_string(&e).unwrap_or_default();
            trial.event(t, "inject", format!("injected {}: {json}", e.kind()));
        }
    }

    /// Step 3, real time: wait for the period's absolute deadline (sleep, then spin the last
    /// stretch); how late it was, µs. Lockstep does not wait.
    fn pace(&self, t: f64) -> f64 {
        if !self.realtime {
            return 0.0;
        }
        let due = self.t0 + Duration::from_secs_f64(t);
        self.clock.wait_until(due);
        self.clock
            .now()
            .saturating_duration_since(due)
            .as_secs_f64()
            * 1e6
    }

    /// Step 4: the period's sensor frame (`Imu`, or `State` for the truth estimator), through
    /// the link faults (dropped, corrupted, delayed) and onto the link.
    fn send(
        &mut self,
        trial: &mut Trial<'_>,
        session: &mut Session<'_>,
        k: u64,
        t: f64,
    ) -> Result<Sent, Halt> {
        let seq = k as u16;
        let t_us_full = (t * 1e6).round() as u64;
        if !self.realtime {
            session.set_sim_time_us(t_us_full);
        }
        let t_us = t_us_full as u32;
        let imu = self.plant.sample_imu();
        let truth = self.plant.truth();
        let frame = if self.truth_mode {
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
        let n = Session::encode(&frame, &mut self.buf);
        let fate = self.faults.apply(&mut self.buf[..n]);
        let delay_us = self.faults.delay_us();
        let sent_at = self.clock.now();
        let sent = Sent {
            seq,
            imu,
            truth,
            fate,
            delay_us,
            sent_at,
        };
        match fate {
            FrameFate::Dropped => trial.report.frames_dropped += 1,
            FrameFate::Corrupted => trial.report.frames_corrupt += 1,
            FrameFate::Sent => trial.report.frames_sent += 1,
        }
        if fate == FrameFate::Dropped {
            return Ok(sent);
        }
        if self.realtime && delay_us > 0.0 {
            let until = sent_at + Duration::from_secs_f64(delay_us * 1e-6);
            self.clock.wait_until(until);
        }
        if let Err(e) = session.send_raw(&self.buf[..n]) {
            trial.abort(t, AbortCode::LinkLost, e.to_string());
            return Err(Halt);
        }
        Ok(sent)
    }

    /// Step 5: the answer to this period — in real time until [`REALTIME_REPLY_SHARE`] of the
    /// period, in lockstep until [`LOCKSTEP_REPLY_TIMEOUT`]. A frame the board never got (dropped,
    /// corrupted) is not waited for.
    fn await_reply(
        &mut self,
        trial: &mut Trial<'_>,
        session: &mut Session<'_>,
        sent: &Sent,
        t: f64,
    ) -> Result<Answer, Halt> {
        let mut reply = None;
        if sent.fate == FrameFate::Sent {
            let deadline = if self.realtime {
                self.t0 + Duration::from_secs_f64(t + self.dt * REALTIME_REPLY_SHARE)
            } else {
                sent.sent_at + LOCKSTEP_REPLY_TIMEOUT
            };
            match wait_reply(session, sent.seq, deadline) {
                Ok(r) => reply = r,
                Err(e) => {
                    trial.abort(t, AbortCode::LinkLost, e.to_string());
                    return Err(Halt);
                }
            }
        }
        let frames = std::mem::take(&mut session.side_frames);
        trial.side_frames(t, frames);
        let now = self.clock.now();
        let rtt_us = reply.map(|_| now.saturating_duration_since(sent.sent_at).as_secs_f64() * 1e6);
        Ok(Answer { reply, rtt_us })
    }

    /// Step 6: an answer resets the silence count and its status edges become events; a sent
    /// frame without one is a miss, and too long a silence ends the trial (the rig holds the
    /// last command meanwhile).
    fn account(
        &mut self,
        trial: &mut Trial<'_>,
        session: &Session<'_>,
        sent: &Sent,
        answer: &Answer,
        t: f64,
    ) -> Result<(), Halt> {
        if let Some(r) = &answer.reply {
            trial.report.frames_received += 1;
            self.consecutive_misses = 0;
            self.last_reply = self.clock.now();
            trial.status_events(t, r.status);
            if let Some(v) = answer.rtt_us {
                trial.rtts.push(v);
                self.last_rtt = Some(v);
            }
            return Ok(());
        }
        if sent.fate != FrameFate::Sent {
            return Ok(());
        }
        trial.report.deadline_misses += 1;
        self.consecutive_misses += 1;
        let silent_for = self.clock.now().saturating_duration_since(self.last_reply);
        let silent = if self.realtime {
            silent_for > REALTIME_SILENCE
        } else {
            self.consecutive_misses >= LOCKSTEP_MAX_MISSES
        };
        if !silent {
            return Ok(());
        }
        let how = if self.realtime {
            format!("no reply for {} ms", REALTIME_SILENCE.as_millis())
        } else {
            format!(
                "{} frames in a row unanswered within {} ms",
                self.consecutive_misses,
                LOCKSTEP_REPLY_TIMEOUT.as_millis()
            )
        };
        let failsafe = "the board stopped answering; the rig holds the last PWM";
        trial.event(t, "failsafe", failsafe);
        let message = format!(
            "the board stopped answering ({how} on {})",
            session.describe()
        );
        trial.abort(t, AbortCode::BoardSilent, message);
        Err(Halt)
    }

    /// Step 7: integrate the period. The new command takes effect after the transport delay —
    /// the round trip in real time, the injected delay in lockstep (simulated time stays
    /// exact); the previous command holds until then (a zero-length step is a no-op).
    fn actuate(&mut self, sent: &Sent, answer: &Answer) -> Actuated {
        let dt = self.dt;
        let effect_s = if self.realtime {
            answer.rtt_us.unwrap_or(0.0) * 1e-6 + sent.delay_us * 1e-6
        } else {
            sent.delay_us * 1e-6
        }
        .clamp(0.0, dt);
        let reply = answer.reply;
        let new_input = reply.as_ref().map(|r| {
            if self.ideal_actuators {
                ActuatorInput::Torque(r.torque_nm.map(f64::from))
            } else {
                ActuatorInput::Pwm(r.pwm.map(pwm_to_pct))
            }
        });
        let (held_s, rest_s) = if new_input.is_some() {
            (effect_s, dt - effect_s)
        } else {
            (0.0, dt)
        };
        let held = self.plant.step(self.input, held_s);
        if let Some(ni) = new_input {
            self.input = ni;
        }
        let rest = self.plant.step(self.input, rest_s);
        let torque_cmd = reply
            .map(|r| r.torque_nm.map(f64::from))
            .unwrap_or([0.0; 3]);
        Actuated {
            step: if rest_s > 0.0 { rest } else { held },
            after: self.plant.truth(),
            torque_cmd,
            saturated: held.saturated
                || rest.saturated
                || reply.is_some_and(|r| r.status.has(Status::SATURATED)),
        }
    }

    /// Step 8: the metrics (true attitude and the board's estimate), the archive's record, the
    /// live sample every [`LIVE_PERIOD_S`]; an archive that failed or a crash ends the trial.
    fn record(&mut self, trial: &mut Trial<'_>, p: &Period) -> Result<(), Halt> {
        let (dt, t, a) = (self.dt, p.t, &p.actuated);
        let after = &a.after;
        let (q, omega) = (after.q, after.omega_rad_s);
        self.metrics
            .push(after.time_s, q, omega, a.torque_cmd, a.saturated, dt);
        if let Some(r) = &p.answer.reply {
            // The estimate the board formed from the sample of time t (the reply to period k).
            let q_est = r.q_est.to_quat().map(f64::from);
            self.metrics_est
                .push(t, q_est, [0.0; 3], a.torque_cmd, a.saturated, dt);
        }
        if trial.sink.wants_periods() {
            let rec = record::period(p, trial.wall_ns(), &trial.report);
            trial.sink.period(rec);
        }
        if t >= self.next_live {
            self.next_live = t + LIVE_PERIOD_S;
            let sample = record::live(trial, self, p);
            trial.sink.live(&sample);
        }
        if let Some(e) = trial.sink.failure() {
            trial.abort(t, AbortCode::Archive, format!("the archive failed: {e}"));
            return Err(Halt);
        }
        if self.metrics.crashed() {
            let what = "attitude beyond 60° or non-finite state";
            trial.event(after.time_s, "crash", what);
            trial.report.status = TrialStatus::Crashed;
            return Err(Halt);
        }
        Ok(())
    }

    /// After the last period: wall time, the speed, the metrics into the report.
    fn finish(self, trial: &mut Trial<'_>) {
        let r = &mut trial.report;
        let wall = self
            .clock
            .now()
            .saturating_duration_since(trial.started)
            .as_secs_f64();
        r.wall_s = wall;
        r.realtime_factor = if wall > 0.0 {
            r.periods as f64 * self.dt / wall
        } else {
            0.0
        };
        let m = self.metrics.finish();
        r.peak_error_deg = m.peak_error_deg;
        // Settling at the onset itself comes out as a rounding residue of the time difference.
        let settled = |s: Option<f64>| s.map(|s| if s.abs() < 1e-9 { 0.0 } else { s });
        r.settle_time_s = settled(m.settle_time_s);
        r.rms_error_deg = m.rms_error_deg;
        let e = self.metrics_est.finish();
        if e.samples > 0 {
            r.peak_error_est_deg = Some(e.peak_error_deg);
            r.rms_error_est_deg = Some(e.rms_error_deg);
            r.settle_time_est_s = settled(e.settle_time_s);
        }
        r.effort = m.effort;
        r.max_torque_nm = m.max_torque_nm;
        r.saturated_s = m.saturated_s;
        r.crashed = m.crashed;
        if m.crashed && r.status == TrialStatus::Completed {
            r.status = TrialStatus::Crashed;
        }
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
