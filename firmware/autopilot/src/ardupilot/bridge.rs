//! The rig's side: ArduPilot as a [`Flight`] behind the board's link machine.
//!
//! Each sample becomes one JSON state and the servo packet SITL answers it with becomes the
//! sample's motor outputs. Arming, disarming and the e-stop go over the GCS link; while the rig
//! sends no frames the bridge feeds SITL a still vehicle itself, so that its clock and its
//! MAVLink keep going.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use firmware_core::BoardIo;
use firmware_core::link::{self, Answer, Applied, Disarm, Flight, Output, Sample, Step};
use protocol::{
    BoardFrame, Command, ControllerInfo, ControllerKind, EstimatorMode, Hello, LogLevel,
    NackReason, SensorScale, VehicleParams, short_string,
};

use super::frames::{self, G};
use super::stack::{Reply, Stack, state};

/// How long a sample waits for SITL's servo packet (the rig waits 200 ms in lockstep).
pub const REPLY_WAIT: Duration = Duration::from_millis(150);
/// Misses in a row after which the bridge says SITL stopped answering (the rig gives up after
/// three).
pub const MISS_BOUND: u32 = 3;
/// Without a frame from the rig for this long, the bridge feeds SITL itself.
const IDLE_AFTER: Duration = Duration::from_millis(20);
/// How long the arm command may take (SITL answers within a few of its milliseconds).
const ARM_TIMEOUT: Duration = Duration::from_millis(150);
/// How long the spool-up after it may take, wall time (the rig waits 500 ms for the Ack in
/// all; in lockstep SITL runs its 3 s in about 0.2 s here).
const SPOOL_WALL: Duration = Duration::from_millis(300);
/// How long one sample may feed what is left of ArduCopter's spool-up (the rig waits 200 ms
/// for an answer in lockstep).
const SPOOL_PER_SAMPLE: Duration = Duration::from_millis(100);
/// How long setting a parameter may take (the rig waits 500 ms for the Ack).
const PARAM_TIMEOUT: Duration = Duration::from_millis(400);
/// How long a disarm waits for ArduPilot to say it is disarmed.
const DISARM_WAIT: Duration = Duration::from_millis(300);
/// An output at or above this is saturated, µs.
const SATURATED_US: u16 = 1990;

/// ArduPilot behind the link machine.
pub struct ArduPilot {
    /// SITL and its links.
    pub stack: Stack,
    vehicle: VehicleParams,
    scale: SensorScale,
    /// The trial's estimator mode: on `Truth` ArduPilot is fed the true state.
    estimator: EstimatorMode,
    /// After an e-stop or a failsafe the outputs stay stopped until the next arm.
    feed_stopped: bool,
    armed: bool,
    misses: u32,
    last_dt: f64,
    last_frame: Option<Instant>,
    self_disarm_noted: bool,
    /// A fault that ends the bridge (SITL exited).
    pub fault: Option<String>,
    /// Wall time spent answering samples, µs: the board's clock stands still meanwhile (see
    /// [`super::serve`]), so the failsafe counts the rig's silence, not SITL's computing.
    pub busy_us: Arc<AtomicU64>,
}

impl ArduPilot {
    /// Around a started, ready stack.
    pub fn new(stack: Stack) -> Self {
        Self {
            stack,
            vehicle: frames::default_vehicle(),
            scale: SensorScale {
                gyro_dps: 2000,
                accel_g: 16,
            },
            estimator: EstimatorMode::Madgwick,
            feed_stopped: false,
            armed: false,
            misses: 0,
            last_dt: 1e-3,
            last_frame: None,
            self_disarm_noted: false,
            fault: None,
            busy_us: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The rig's sample in SI units, FLU: attitude for the state (the true one on `State`
    /// frames; on `Imu` frames the integral of the gyro from the last one, its tilt pulled
    /// towards the accelerometer's), rates, specific force.
    fn sample_si(&mut self, sample: Sample, dt: f64) -> ([f64; 4], [f64; 3], [f64; 3]) {
        match sample {
            Sample::Imu { gyro, accel } => {
                let g = f64::from(self.scale.gyro_dps) / 32768.0 * std::f64::consts::PI / 180.0;
                let a = f64::from(self.scale.accel_g) / 32768.0 * G;
                let omega = gyro.map(|c| f64::from(c) * g);
                let accel = accel.map(|c| f64::from(c) * a);
                let q = frames::tilt_corrected(self.stack.q_feed, omega, accel, dt);
                (q, omega, accel)
            }
            Sample::State { q, omega_rad_s } => {
                let q = q.map(f64::from);
                (q, omega_rad_s.map(f64::from), frames::specific_force(q))
            }
        }
    }

    /// A miss: said once as a warning, and as an error when SITL has exited or at the bound.
    fn missed(&mut self, io: &mut impl BoardIo) {
        self.misses += 1;
        let exited = self.stack.sitl.as_mut().and_then(|s| s.exited());
        if let Some(how) = exited {
            eprintln!("ardupilot: {how}");
            link::log(io, LogLevel::Error, format_args!("ArduPilot SITL exited"));
            self.fault = Some(how);
        } else if self.misses == 1 {
            link::log(
                io,
                LogLevel::Warn,
                format_args!("no servo packet in {} ms", REPLY_WAIT.as_millis()),
            );
        } else if self.misses == MISS_BOUND {
            let what = format!(
                "ArduPilot SITL stopped answering: no servo packet for {MISS_BOUND} frames in a \
                 row ({} ms each) after {} exchanges",
                REPLY_WAIT.as_millis(),
                self.stack.exchanges
            );
            eprintln!("ardupilot: {what}");
            link::log(io, LogLevel::Error, format_args!("SITL stopped answering"));
        }
    }

    /// The rig's answer for ArduPilot's motor outputs `us` (the rig's order).
    fn output(&self, us: [u16; 4], live: bool) -> Output {
        let v = &self.vehicle;
        let q_est = self.estimate();
        if !live {
            return Output {
                pwm: self.stop_pwm(),
                torque_nm: [0.0; 3],
                dhat_nm: [0.0; 3],
                q_est,
                saturated: false,
            };
        }
        let w = us.map(|u| frames::rotor_rpm(v, u));
        let tau = frames::torque(v, self.stack.frame, w);
        Output {
            pwm: w.map(|x| frames::pwm_counts(v, x)),
            torque_nm: tau.map(|x| x as f32),
            dhat_nm: [0.0; 3],
            q_est,
            saturated: us.iter().any(|&u| u >= SATURATED_US),
        }
    }

    /// ArduPilot disarming itself while the rig has it armed is said once.
    fn watch_self_disarm(&mut self, io: &mut impl BoardIo) {
        if self.armed && !self.self_disarm_noted && !self.stack.armed() {
            self.self_disarm_noted = true;
            let said = self.stack.gcs.status_texts().last().map(|t| t.text.clone());
            let said = said.unwrap_or_default();
            eprintln!("ardupilot: ArduPilot disarmed itself; it said last: {said}");
            link::log(
                io,
                LogLevel::Warn,
                format_args!("ArduPilot disarmed: {said}"),
            );
        }
    }

    /// One sample through SITL: its state out, the servo packet that answers it back.
    fn fly(&mut self, step: &Step, sample: Sample, io: &mut impl BoardIo) -> Answer {
        let dt = step.dt_s.map_or(self.last_dt, f64::from);
        self.last_dt = dt;
        self.last_frame = Some(Instant::now());
        let (q, omega, accel) = self.sample_si(sample, dt);
        self.stack.q_feed = q;
        if self.stack.spooling() {
            self.stack.finish_spool(SPOOL_PER_SAMPLE);
        }
        self.stack.ts += dt;
        let s = state(self.stack.ts, q, omega, accel);
        self.stack.rc_if_due();
        let reply = match self.stack.exchange(&s, REPLY_WAIT) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("ardupilot: {e}");
                self.fault = Some(e.to_string());
                return Answer::Miss;
            }
        };
        let Reply::Answer(servo) = reply else {
            if reply == Reply::Unasked {
                self.stack.ts -= dt;
            }
            self.missed(io);
            return Answer::Miss;
        };
        self.misses = 0;
        self.watch_self_disarm(io);
        let live = step.armed && !self.feed_stopped;
        Answer::Output(self.output(self.stack.frame.rig_motors_from_ardupilot(&servo.pwm), live))
    }

    /// The link closed or the bridge ends: disarm over MAVLink, then stop SITL.
    pub fn shut_down(&mut self) {
        if self.stack.sitl.is_some() && self.stack.armed() {
            self.stack.disarm(DISARM_WAIT);
        }
        self.stack.stop();
    }

    fn set_vehicle(
        &mut self,
        v: VehicleParams,
        armed: bool,
        io: &mut impl BoardIo,
    ) -> Result<Applied, NackReason> {
        if armed {
            return Err(NackReason::Armed);
        }
        let before = frames::hover_thrust(&self.vehicle);
        self.vehicle = v;
        let hover = frames::hover_thrust(&v).clamp(0.125, 0.6875);
        if (hover - before.clamp(0.125, 0.6875)).abs() > 1e-4 {
            let set = self
                .stack
                .while_feeding(|g| g.param_set("MOT_THST_HOVER", hover, PARAM_TIMEOUT));
            if let Err(e) = set {
                eprintln!("ardupilot: MOT_THST_HOVER = {hover:.4}: {e}");
                link::log(io, LogLevel::Warn, format_args!("MOT_THST_HOVER not set"));
            }
        }
        Ok(Applied::default())
    }
}

impl Flight for ArduPilot {
    fn hello(&self) -> Hello {
        firmware_core::stack::hello()
    }

    fn controller(&self) -> ControllerKind {
        ControllerKind::Board
    }

    fn flags(&self) -> u8 {
        link::estimator_flags(self.estimator)
    }

    fn accepts(&self, sample: &Sample) -> bool {
        sample.flies_with(self.estimator)
    }

    fn stop_pwm(&self) -> [u16; 4] {
        [frames::pwm_counts(&self.vehicle, 0.0); 4]
    }

    fn estimate(&self) -> [f32; 4] {
        self.stack
            .gcs
            .attitude()
            .map_or([1.0, 0.0, 0.0, 0.0], |a| a.q)
    }

    fn arm(&mut self, _after_non_finite: bool, io: &mut impl BoardIo) -> Result<(), NackReason> {
        if self.stack.sitl.is_none() {
            link::log(
                io,
                LogLevel::Error,
                format_args!("ArduPilot SITL is not running"),
            );
            return Err(NackReason::NotReady);
        }
        match self.stack.arm(ARM_TIMEOUT, SPOOL_WALL) {
            Ok(()) => {
                self.armed = true;
                self.feed_stopped = false;
                self.self_disarm_noted = false;
                self.misses = 0;
                eprintln!("ardupilot: armed in STABILIZE, throttle at mid stick (hover)");
                Ok(())
            }
            Err(e) => {
                eprintln!("ardupilot: arming refused: {e}");
                link::log(
                    io,
                    LogLevel::Error,
                    format_args!("ArduPilot did not arm: {e}"),
                );
                Err(NackReason::NotReady)
            }
        }
    }

    fn disarm(&mut self, why: Disarm, io: &mut impl BoardIo) {
        self.armed = false;
        if matches!(why, Disarm::EmergencyStop | Disarm::Failsafe) {
            self.feed_stopped = true;
        }
        let done = self.stack.disarm(DISARM_WAIT);
        eprintln!(
            "ardupilot: disarm ({why:?}): ArduPilot {}",
            if done { "disarmed" } else { "did not confirm" }
        );
        if !done && self.stack.sitl.is_some() {
            link::log(
                io,
                LogLevel::Warn,
                format_args!("ArduPilot did not confirm the disarm"),
            );
        }
    }

    fn step(&mut self, step: &Step, sample: Sample, io: &mut impl BoardIo) -> Answer {
        let started = Instant::now();
        let answer = self.fly(step, sample, io);
        let took = u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX);
        self.busy_us.fetch_add(took, Ordering::Relaxed);
        answer
    }

    fn command(
        &mut self,
        command: Command,
        armed: bool,
        io: &mut impl BoardIo,
    ) -> Result<Applied, NackReason> {
        match command {
            Command::SetVehicle(v) => self.set_vehicle(v, armed, io),
            Command::SetSensorScale(s) => {
                self.scale = s;
                Ok(Applied::default())
            }
            Command::SetEstimator(e) => {
                self.estimator = e.mode;
                Ok(Applied::default())
            }
            Command::SelectController(ControllerKind::Board) => Ok(Applied::default()),
            Command::SelectController(_) => Err(NackReason::UnknownController),
            Command::DescribeController => {
                eprintln!("ardupilot: DescribeController: ardupilot, no parameters");
                link::send(
                    io,
                    &BoardFrame::Controller(ControllerInfo {
                        name: short_string("ardupilot"),
                        params: 0,
                    }),
                );
                Ok(Applied::default())
            }
            Command::DescribeParam(i) | Command::SetParam { index: i, .. } => {
                Err(NackReason::UnknownParam(i))
            }
            // ArduPilot has its own gains and estimator; a reset changes nothing of it.
            _ => Ok(Applied::default()),
        }
    }

    fn poll(&mut self, _now_us: u64, _io: &mut impl BoardIo) {
        let idle = self.last_frame.is_none_or(|t| t.elapsed() > IDLE_AFTER);
        if idle
            && self.stack.sitl.is_some()
            && self.fault.is_none()
            && let Err(e) = self.stack.feed_idle(Duration::from_millis(1))
        {
            self.fault = Some(e.to_string());
        }
    }
}

#[cfg(all(test, feature = "testing"))]
mod tests {
    use super::*;
    use crate::ardupilot::frames::Frame;
    use crate::ardupilot::peer::tests::stack_and_peer;
    use firmware_core::link::LinkMachine;
    use protocol::{CommandFrame, HostFrame, Imu, MAX_WIRE};

    /// Like the board program's: the clock stands still while a sample is answered.
    struct TestIo {
        out: Vec<u8>,
        started: Instant,
        busy_us: Arc<AtomicU64>,
    }

    impl TestIo {
        /// The clock of `m`'s bridge, started now.
        fn of(m: &LinkMachine<ArduPilot>) -> Self {
            Self {
                out: Vec::new(),
                started: Instant::now(),
                busy_us: m.flight().busy_us.clone(),
            }
        }
    }

    impl BoardIo for TestIo {
        fn send(&mut self, bytes: &[u8]) {
            self.out.extend_from_slice(bytes);
        }
        fn set_pwm(&mut self, _pwm: [u16; 4]) {}
        fn now_us(&self) -> u64 {
            let wall = self.started.elapsed().as_micros() as u64;
            wall.saturating_sub(self.busy_us.load(Ordering::Relaxed))
        }
    }

    fn wire(frame: &HostFrame) -> Vec<u8> {
        let mut buf = [0u8; MAX_WIRE];
        let n = protocol::encode(frame, &mut buf).expect("a host frame fits the wire");
        buf[..n].to_vec()
    }

    fn command(id: u16, command: Command) -> Vec<u8> {
        wire(&HostFrame::Command(CommandFrame { id, command }))
    }

    /// The link machine around the bridge: armed by the rig, fed level samples, then the rig
    /// goes silent: the failsafe disarms ArduPilot over MAVLink; and a new arm after it works.
    #[test]
    fn the_failsafe_disarms_ardupilot_over_mavlink() {
        let (stack, _launch, peer) = stack_and_peer(Frame::Plus);
        let mut m = LinkMachine::new(ArduPilot::new(stack));
        let mut io = TestIo::of(&m);
        m.boot(&mut io);
        m.on_bytes(&command(1, Command::Arm), &mut io);
        assert!(m.is_armed() && peer.seen().armed, "{:?}", peer.seen());
        let one_g = (32768.0 / 16.0) as i16;
        // The first samples also feed what is left of the arming delay and spool-up (up to
        // 100 ms each): the failsafe does not count that time.
        for seq in 0..200u16 {
            let imu = HostFrame::Imu(Imu {
                seq,
                t_us: u32::from(seq) * 1000,
                gyro: [0; 3],
                accel: [0, 0, one_g],
            });
            m.on_bytes(&wire(&imu), &mut io);
        }
        assert!(m.is_armed());
        // The spool-up is over and the stand-in flies at hover.
        assert!(
            peer.seen().pwm.iter().all(|&p| p > 1500),
            "{:?}",
            peer.seen()
        );
        std::thread::sleep(Duration::from_millis(80));
        m.poll(&mut io);
        assert!(!m.is_armed());
        let seen = peer.seen();
        assert!(!seen.armed && seen.disarms.1 >= 1, "{seen:?}");
        assert!(m.status().has(protocol::Status::FAILSAFE));
        m.flight_mut().shut_down();
    }

    /// On the true state ArduPilot says so in the status byte, as every board does, and flies
    /// `State` samples only; on Madgwick, `Imu` samples only.
    #[test]
    fn the_status_names_truth_and_the_samples_follow_the_estimator() {
        let (stack, _launch, _peer) = stack_and_peer(Frame::Plus);
        let mut m = LinkMachine::new(ArduPilot::new(stack));
        let mut io = TestIo::of(&m);
        m.boot(&mut io);
        assert!(!m.status().has(protocol::Status::TRUTH));
        let truth = protocol::EstimatorConfig {
            mode: EstimatorMode::Truth,
            gain: 0.0,
        };
        m.on_bytes(&command(1, Command::SetEstimator(truth)), &mut io);
        assert!(m.status().has(protocol::Status::TRUTH));
        let imu = Sample::Imu {
            gyro: [0; 3],
            accel: [0, 0, 2048],
        };
        let state = Sample::State {
            q: [1.0, 0.0, 0.0, 0.0],
            omega_rad_s: [0.0; 3],
        };
        assert!(m.flight().accepts(&state) && !m.flight().accepts(&imu));
        let madgwick = protocol::EstimatorConfig {
            mode: EstimatorMode::Madgwick,
            gain: 0.1,
        };
        m.on_bytes(&command(2, Command::SetEstimator(madgwick)), &mut io);
        assert!(!m.status().has(protocol::Status::TRUTH));
        assert!(m.flight().accepts(&imu) && !m.flight().accepts(&state));
        m.flight_mut().shut_down();
    }

    /// The rig's link closes while ArduPilot is armed: the bridge disarms it over MAVLink,
    /// then ends SITL's process group.
    #[test]
    fn a_closed_link_disarms_ardupilot_then_ends_sitl() {
        let (stack, launch, peer) = stack_and_peer(Frame::X);
        assert!(
            crate::ardupilot::peer::defaults_of(&launch)
                .unwrap()
                .contains("FRAME_TYPE 18")
        );
        let mut m = LinkMachine::new(ArduPilot::new(stack));
        let mut io = TestIo::of(&m);
        m.on_bytes(&command(1, Command::Arm), &mut io);
        assert!(peer.seen().armed);
        m.flight_mut().shut_down();
        let seen = peer.seen();
        assert!(!seen.armed && seen.disarms.1 == 1, "{seen:?}");
        assert!(crate::ardupilot::peer::gone(launch.pid));
    }
}
