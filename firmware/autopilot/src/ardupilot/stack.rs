//! ArduCopter SITL driven in lockstep: the JSON exchange, feeding it a still vehicle between
//! the rig's frames, and its GCS link (arming, mode, RC override, its estimate).

use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavMessage, RC_CHANNELS_OVERRIDE_DATA};

use super::frames::{self, Frame};
use super::json::{Servo, State};
use super::sitl::{Param, Sitl, claim_instance};
use crate::error::{BridgeError, Result};
use crate::gcs::{Gcs, GcsError};

/// ArduCopter's STABILIZE mode number.
pub const STABILIZE: u32 = 0;
/// RC throttle low (arming), µs.
pub const THROTTLE_LOW_US: u16 = 1000;
/// RC throttle at mid stick, which ArduCopter's STABILIZE flies at `MOT_THST_HOVER`, µs.
pub const THROTTLE_HOVER_US: u16 = 1500;
/// Sticks centred, µs.
const CENTRE_US: u16 = 1500;
/// How often (SITL's time) the RC override is sent again: ArduPilot drops an override it has
/// not heard for `RC_OVERRIDE_TIME` (3 s).
const RC_PERIOD_S: f64 = 0.1;
/// ArduCopter's arming delay (2 s, motors stopped) and spool-up (`MOT_SPOOL_TIME`, 0.5 s),
/// with a margin: SITL's time the bridge feeds it after arming before the rig's Arm is answered.
pub const SPOOL_S: f64 = 3.0;
/// The step of SITL's clock while the bridge feeds it a still vehicle itself, s.
pub const IDLE_STEP_S: f64 = 0.001;
/// How long SITL may take from start until its pre-arm checks pass (EKF start, gyro
/// calibration, GPS fix), wall time.
const READY_TIMEOUT: Duration = Duration::from_secs(120);
/// How long the pre-arm checks must have passed before the bridge calls SITL ready (SITL's
/// time).
const READY_STABLE_S: f64 = 1.0;
/// How close ArduPilot's estimate must come to the still vehicle fed before the bridge calls
/// it ready, degrees.
const READY_ATTITUDE_DEG: f64 = 0.5;
/// How long (SITL's time) after the pre-arm checks pass the bridge waits for that at most.
const SETTLE_MAX_S: f64 = 60.0;
/// How long SITL may take to open its MAVLink port.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the estimate is asked for.
const ATTITUDE_INTERVAL: Duration = Duration::from_millis(4);
/// MAVLink id of `ATTITUDE`.
const ATTITUDE_ID: u32 = 30;
/// MAVLink id of `SYS_STATUS`.
const SYS_STATUS_ID: u32 = 1;
/// How often `SYS_STATUS` is asked for.
const SYS_STATUS_INTERVAL: Duration = Duration::from_millis(250);

/// How one exchange went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// SITL answered the state with its next servo packet.
    Answer(Servo),
    /// The state went out; no next packet came in time.
    Late,
    /// SITL had asked for nothing in time: no state went out.
    Unasked,
}

/// ArduCopter SITL and the bridge's links to it.
pub struct Stack {
    /// The process; `None` once stopped.
    pub sitl: Option<Sitl>,
    /// Its GCS link.
    pub gcs: Arc<Gcs>,
    /// The vehicle's frame.
    pub frame: Frame,
    /// SITL's clock: the last timestamp sent, s.
    pub ts: f64,
    /// The servo packet SITL waits on an answer to.
    pending: Option<Servo>,
    /// The attitude the JSON states carry (FLU → NWU).
    pub q_feed: [f64; 4],
    next_rc_ts: f64,
    /// RC throttle, µs.
    pub throttle_us: u16,
    /// Servo packets answered.
    pub exchanges: u64,
    /// SITL's time at which ArduCopter's arming delay and spool-up are over, while they last.
    spool_until: Option<f64>,
}

/// `what` failed because of `e` (a GCS error), as the bridge's error.
fn gcs_err(what: &str, e: GcsError) -> BridgeError {
    BridgeError::Failed(format!("ardupilot: {what}: {e}"))
}

impl Stack {
    /// Start SITL, connect its GCS link, feed it a still vehicle until its pre-arm checks pass,
    /// and put it in STABILIZE.
    pub fn start(
        bin: &std::path::Path,
        frame: Frame,
        hover: f64,
        params: &[Param],
    ) -> Result<Self> {
        let (instance, sock) = claim_instance()?;
        let mut sitl = Sitl::start(bin, frame, hover, params, instance, sock)?;
        eprintln!(
            "ardupilot: SITL instance {instance} in {} (JSON UDP {}, MAVLink {})",
            sitl.dir().display(),
            super::sitl::ports(instance).0,
            sitl.mavlink_addr()
        );
        let gcs = connect(&mut sitl)?;
        let mut stack = Self {
            sitl: Some(sitl),
            gcs: Arc::new(gcs),
            frame,
            ts: 0.0,
            pending: None,
            q_feed: [1.0, 0.0, 0.0, 0.0],
            next_rc_ts: 0.0,
            throttle_us: THROTTLE_LOW_US,
            exchanges: 0,
            spool_until: None,
        };
        // SITL streams nothing to a new link unless asked: SYS_STATUS carries the pre-arm
        // checks' bit, ATTITUDE its estimate.
        for (id, every) in [
            (SYS_STATUS_ID, SYS_STATUS_INTERVAL),
            (ATTITUDE_ID, ATTITUDE_INTERVAL),
        ] {
            let asked =
                stack.while_feeding(|g| g.set_message_interval(id, every, Duration::from_secs(10)));
            asked.map_err(|e| gcs_err(&format!("asking for message {id} every {every:?}"), e))?;
        }
        stack.wait_ready()?;
        let ok = stack.while_feeding(|g| g.set_mode(STABILIZE, 0, Duration::from_secs(5)));
        ok.map_err(|e| gcs_err("selecting STABILIZE", e))?;
        Ok(stack)
    }

    /// Feed still states until the pre-arm checks have passed for [`READY_STABLE_S`] and
    /// ArduPilot's estimate agrees with the still vehicle it is fed within
    /// [`READY_ATTITUDE_DEG`] (its EKF's heading settles over tens of seconds after the GPS
    /// origin is set), or [`SETTLE_MAX_S`] more of SITL's time have gone by.
    fn wait_ready(&mut self) -> Result<()> {
        let until = Instant::now() + READY_TIMEOUT;
        let mut ok_since: Option<f64> = None;
        let mut heard = 0;
        while Instant::now() < until {
            self.feed_idle(Duration::from_millis(20))?;
            // What ArduPilot says while it boots (its pre-arm failures among it) goes to the
            // trial's log.
            for t in self.gcs.status_texts_since(heard) {
                eprintln!("ardupilot: at {:.1} s ArduPilot said: {}", self.ts, t.text);
                heard = t.seq;
            }
            let ok = self.gcs.sys_status().and_then(|s| s.prearm_ok()) == Some(true)
                && self.gcs.vehicle().is_some();
            let off = self.estimate_error_deg();
            match (ok, ok_since) {
                (false, _) => ok_since = None,
                (true, None) => ok_since = Some(self.ts),
                (true, Some(t)) => {
                    let settled = off.is_some_and(|d| d < READY_ATTITUDE_DEG);
                    let long = self.ts - t >= SETTLE_MAX_S;
                    if self.ts - t >= READY_STABLE_S && (settled || long) {
                        eprintln!(
                            "ardupilot: ready at {:.1} s of SITL's time (pre-arm checks pass \
                             since {t:.1} s; its estimate {} from the vehicle fed)",
                            self.ts,
                            off.map_or("unknown".into(), |d| format!("{d:.2}° away"))
                        );
                        return Ok(());
                    }
                }
            }
        }
        let said: Vec<String> = self
            .gcs
            .status_texts()
            .iter()
            .rev()
            .take(3)
            .map(|t| t.text.clone())
            .collect();
        Err(BridgeError::Failed(format!(
            "ardupilot: pre-arm checks not passed after {} s ({:.1} s of SITL's time, {} \
             exchanges); it said: {}",
            READY_TIMEOUT.as_secs(),
            self.ts,
            self.exchanges,
            if said.is_empty() {
                "nothing".to_string()
            } else {
                said.join(" / ")
            }
        )))
    }

    /// The angle between ArduPilot's estimate and the attitude fed, degrees.
    pub fn estimate_error_deg(&self) -> Option<f64> {
        let e = self.gcs.attitude()?.q.map(f64::from);
        let q = self.q_feed;
        let dot = (q[0] * e[0] + q[1] * e[1] + q[2] * e[2] + q[3] * e[3]).abs();
        Some(2.0 * dot.min(1.0).acos().to_degrees())
    }

    /// One lockstep exchange: answer the packet SITL waits on with `state` and take the next
    /// one, all before `wait` is up.
    pub fn exchange(&mut self, state: &State, wait: Duration) -> Result<Reply> {
        let deadline = Instant::now() + wait;
        let Some(sitl) = self.sitl.as_mut() else {
            return Ok(Reply::Unasked);
        };
        if self.pending.is_none() {
            self.pending = sitl.json.recv(deadline)?;
        }
        let Some(asked) = self.pending else {
            return Ok(Reply::Unasked);
        };
        sitl.json.send(state)?;
        loop {
            match sitl.json.recv(deadline)? {
                None => {
                    self.pending = None;
                    return Ok(Reply::Late);
                }
                // A new count: SITL took the state and stepped (a restarted SITL counts from 0).
                Some(s) if s.frame_count != asked.frame_count => {
                    self.pending = Some(s);
                    self.exchanges += 1;
                    return Ok(Reply::Answer(s));
                }
                // The same packet again: SITL did not take the state; send it again.
                Some(_) => sitl.json.send(state)?,
            }
        }
    }

    /// A still vehicle at the feed's attitude, one idle step on.
    fn still_state(&mut self) -> State {
        self.ts += IDLE_STEP_S;
        let q = self.q_feed;
        state(self.ts, q, [0.0; 3], frames::specific_force(q))
    }

    /// Feed SITL still states for about `budget` (wall time), sending RC when due.
    pub fn feed_idle(&mut self, budget: Duration) -> Result<()> {
        let until = Instant::now() + budget;
        while Instant::now() < until {
            if let Some(sitl) = self.sitl.as_mut()
                && let Some(how) = sitl.exited()
            {
                return Err(BridgeError::Failed(format!("ardupilot: {how}")));
            }
            let s = self.still_state();
            self.rc_if_due();
            let left = until.saturating_duration_since(Instant::now());
            if self.exchange(&s, left.max(Duration::from_millis(1)))? == Reply::Unasked {
                // Nothing was sent: the step did not happen.
                self.ts -= IDLE_STEP_S;
            }
        }
        Ok(())
    }

    /// Run `f` on the GCS link while feeding SITL (in lockstep it stands still otherwise, and
    /// answers nothing).
    pub fn while_feeding<T: Send>(&mut self, f: impl FnOnce(&Gcs) -> T + Send) -> T {
        let gcs = Arc::clone(&self.gcs);
        std::thread::scope(|s| {
            let job = s.spawn(move || f(&gcs));
            while !job.is_finished() {
                if let Err(e) = self.feed_idle(Duration::from_millis(2)) {
                    eprintln!("ardupilot: feeding SITL: {e}");
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            match job.join() {
                Ok(v) => v,
                Err(p) => std::panic::resume_unwind(p),
            }
        })
    }

    /// Send the RC override (sticks centred, the throttle) now.
    pub fn send_rc(&mut self) {
        self.next_rc_ts = self.ts + RC_PERIOD_S;
        let Some(v) = self.gcs.vehicle() else {
            return;
        };
        let rc = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: CENTRE_US,
            chan2_raw: CENTRE_US,
            chan3_raw: self.throttle_us,
            chan4_raw: CENTRE_US,
            target_system: v.system,
            target_component: v.component,
            ..RC_CHANNELS_OVERRIDE_DATA::DEFAULT
        });
        if let Err(e) = self.gcs.send(&rc) {
            eprintln!("ardupilot: RC override: {e}");
        }
    }

    /// [`Stack::send_rc`] when its period (SITL's time) is up.
    pub fn rc_if_due(&mut self) {
        if self.ts >= self.next_rc_ts {
            self.send_rc();
        }
    }

    /// Arm: throttle low, `MAV_CMD_COMPONENT_ARM_DISARM`, then the throttle to hover, and feed
    /// SITL through ArduCopter's arming delay (its motors stay stopped for 2 s after arming)
    /// and its spool-up ([`SPOOL_S`] of SITL's time in all) for up to `spool_wall` of wall
    /// time; what is left of it [`Stack::finish_spool`] feeds before the next samples. A
    /// refusal quotes ArduPilot.
    pub fn arm(
        &mut self,
        timeout: Duration,
        spool_wall: Duration,
    ) -> std::result::Result<(), GcsError> {
        self.throttle_us = THROTTLE_LOW_US;
        self.send_rc();
        self.while_feeding(|g| g.arm(timeout))?;
        self.throttle_us = THROTTLE_HOVER_US;
        self.send_rc();
        self.spool_until = Some(self.ts + SPOOL_S);
        self.finish_spool(spool_wall);
        Ok(())
    }

    /// Whether ArduCopter is still in its arming delay or spool-up.
    pub fn spooling(&self) -> bool {
        self.spool_until.is_some()
    }

    /// Feed SITL the vehicle held at the feed's attitude until its arming delay and spool-up
    /// are over, for up to `wall`. In lockstep the rig's plant waits meanwhile, so the first
    /// sample the rig's plant moves on from meets motors at hover.
    pub fn finish_spool(&mut self, wall: Duration) {
        let Some(until) = self.spool_until else {
            return;
        };
        let stop = Instant::now() + wall;
        while self.ts < until && Instant::now() < stop {
            if let Err(e) = self.feed_idle(Duration::from_millis(1)) {
                eprintln!("ardupilot: feeding SITL through its spool-up: {e}");
                self.spool_until = None;
                return;
            }
        }
        if self.ts >= until {
            self.spool_until = None;
        }
    }

    /// Disarm at once (forced, as an e-stop must), throttle low, and feed SITL until it says
    /// it is disarmed or `wait` is up; whether it did.
    pub fn disarm(&mut self, wait: Duration) -> bool {
        self.spool_until = None;
        self.throttle_us = THROTTLE_LOW_US;
        self.send_rc();
        if let Err(e) = self.gcs.disarm_now() {
            eprintln!("ardupilot: disarm: {e}");
        }
        let r = self.while_feeding(|g| g.wait_heartbeat("disarmed", wait, |v| !v.armed()));
        r.is_ok()
    }

    /// Whether ArduPilot's last heartbeat says armed.
    pub fn armed(&self) -> bool {
        self.gcs.vehicle().is_some_and(|v| v.armed())
    }

    /// End SITL (its process group) now.
    pub fn stop(&mut self) {
        if let Some(mut s) = self.sitl.take() {
            s.stop();
        }
        self.pending = None;
    }
}

/// A JSON state from the rig's quantities: attitude `q` (FLU → NWU), body rates `omega` and
/// specific force `accel` (FLU), at `ts`; on the stand: at the origin, still.
pub fn state(ts: f64, q: [f64; 4], omega: [f64; 3], accel: [f64; 3]) -> State {
    State {
        timestamp_s: ts,
        gyro: frames::frd(omega),
        accel_body: frames::frd(accel),
        position: [0.0; 3],
        velocity: [0.0; 3],
        quaternion: frames::ned_quat(q),
    }
}

/// Connect the GCS to SITL's MAVLink port, retrying until it opens (SITL waits for it before
/// it sends a servo packet).
fn connect(sitl: &mut Sitl) -> Result<Gcs> {
    let addr = format!("tcpout:{}", sitl.mavlink_addr());
    let until = Instant::now() + CONNECT_TIMEOUT;
    loop {
        match Gcs::connect(&addr) {
            Ok(g) => return Ok(g),
            Err(e) => {
                if let Some(how) = sitl.exited() {
                    return Err(BridgeError::Failed(format!("ardupilot: {how}")));
                }
                if Instant::now() > until {
                    return Err(gcs_err(
                        &format!(
                            "SITL's MAVLink port did not open in {} s",
                            CONNECT_TIMEOUT.as_secs()
                        ),
                        e,
                    ));
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_still_level_state_reads_as_sitl_wants_it() {
        let s = state(
            1.5,
            [1.0, 0.0, 0.0, 0.0],
            [0.1, 0.2, 0.3],
            [0.0, 0.0, frames::G],
        );
        assert_eq!(s.gyro, [0.1, -0.2, -0.3]);
        assert_eq!(s.accel_body, [0.0, 0.0, -frames::G]);
        assert_eq!(s.quaternion, [1.0, 0.0, -0.0, -0.0]);
        assert_eq!(s.position, [0.0; 3]);
    }
}
