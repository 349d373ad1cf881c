//! An in-repo stand-in for ArduCopter SITL (tests only, feature `testing`), written from the
//! JSON interface's published description and ArduPilot's MAVLink behaviour alone.
//!
//! Like SITL it waits for a GCS on its MAVLink port (TCP 5760 + 10·instance) before it starts;
//! then it sends a servo packet to UDP 9002 + 10·instance, waits for the JSON state, counts
//! `frame_count` up by one per state it takes (and only then), sends the same packet again
//! after a second of silence, and runs its clock by the states' `timestamp`. It flies a simple
//! attitude loop (PID to level, heading held from the arming) through the motor table of its
//! `FRAME_TYPE` (6 `PLUSREV`, 18 `BF_X_REV`), so a closed loop through it means something.
//! Its MAVLink (heartbeat, `SYS_STATUS` with the pre-arm bit after a boot time, `ATTITUDE`,
//! answers to arming, modes, message intervals, parameters, RC override) is handled between
//! physics steps, as SITL's main loop does: a vehicle that is not fed answers nothing.
//!
//! [`FakeSitl`] is the program the bridge starts in its place: a script that records how it was
//! started (directory, pid, arguments) and sleeps; [`Peer::start`] then plays SITL on the
//! instance the arguments name.

use std::collections::BTreeMap;
use std::io;
use std::net::{Ipv4Addr, SocketAddrV4, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::json::{Servo, State};
use super::sitl::{self, ports};

mod mav;

/// How the stand-in behaves.
#[derive(Debug, Clone)]
pub struct PeerOptions {
    /// SITL's instance (`-I`).
    pub instance: u16,
    /// `FRAME_TYPE` (6 or 18).
    pub frame_type: u8,
    /// Parameters from the defaults file.
    pub params: BTreeMap<String, f64>,
    /// How long it waits before it opens its MAVLink port (a start-up race).
    pub mavlink_delay: Duration,
    /// SITL's time until its pre-arm checks pass, s.
    pub boot_s: f64,
}

impl PeerOptions {
    /// The options a launch of [`FakeSitl`] asks for: its instance and its defaults file.
    pub fn from_launch(launch: &Launch) -> io::Result<Self> {
        let arg = |name: &str| {
            launch
                .args
                .iter()
                .position(|a| a == name)
                .and_then(|i| launch.args.get(i + 1))
        };
        let bad = |what: String| io::Error::new(io::ErrorKind::InvalidInput, what);
        let instance = arg("-I")
            .and_then(|n| n.parse().ok())
            .ok_or_else(|| bad(format!("no -I N in {:?}", launch.args)))?;
        let defaults = arg("--defaults").ok_or_else(|| bad("no --defaults".into()))?;
        let text = std::fs::read_to_string(launch.cwd.join(defaults))?;
        let mut params = BTreeMap::new();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("");
            let mut words = line.split_whitespace();
            if let (Some(n), Some(v)) = (words.next(), words.next())
                && let Ok(v) = v.parse::<f64>()
            {
                params.insert(n.to_string(), v);
            }
        }
        Ok(Self {
            instance,
            frame_type: params.get("FRAME_TYPE").map_or(1, |v| *v as u8),
            params,
            mavlink_delay: Duration::ZERO,
            boot_s: 2.0,
        })
    }
}

/// What the stand-in has seen and done.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// A GCS connected.
    pub gcs_connected: bool,
    /// Armed now.
    pub armed: bool,
    /// Arm commands accepted.
    pub arms: u32,
    /// Disarm commands, and how many of them forced (param2 21196).
    pub disarms: (u32, u32),
    /// Its mode (custom mode number).
    pub mode: u32,
    /// States taken.
    pub states: u64,
    /// The last state taken.
    pub last_state: Option<State>,
    /// Its clock, s.
    pub sim_s: f64,
    /// Servo packets sent again after silence.
    pub resends: u32,
    /// RC throttle from the override, µs.
    pub throttle_us: u16,
    /// The servo outputs of its last packet.
    pub pwm: [u16; 4],
    /// What it found wrong in what it was sent.
    pub errors: Vec<String>,
}

/// The stand-in, running.
pub struct Peer {
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    silent: Arc<AtomicBool>,
    recount: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Peer {
    /// Start playing SITL.
    pub fn start(opts: PeerOptions) -> io::Result<Self> {
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let silent = Arc::new(AtomicBool::new(false));
        let recount = Arc::new(AtomicBool::new(false));
        let thread = {
            let flags = [stop.clone(), silent.clone(), recount.clone()];
            let seen = seen.clone();
            std::thread::spawn(move || {
                if let Err(e) = run(&opts, &seen, &flags) {
                    lock(&seen).errors.push(format!("the peer stopped: {e}"));
                }
            })
        };
        Ok(Self {
            seen,
            stop,
            silent,
            recount,
            thread: Some(thread),
        })
    }

    /// What it has seen so far.
    pub fn seen(&self) -> Seen {
        lock(&self.seen).clone()
    }

    /// Stop answering from now on (no servo packet, no MAVLink): a hung SITL.
    pub fn go_silent(&self) {
        self.silent.store(true, Ordering::SeqCst);
    }

    /// Count `frame_count` from 0 again at the next packet, as a restarted SITL does.
    pub fn recount(&self) {
        self.recount.store(true, Ordering::SeqCst);
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn lock(seen: &Mutex<Seen>) -> MutexGuard<'_, Seen> {
    seen.lock().unwrap_or_else(|e| e.into_inner())
}

/// The attitude loop's state.
struct Control {
    integral: [f64; 3],
    yaw_hold: Option<f64>,
    last_ts: Option<f64>,
    /// When it armed (its clock), for the arming delay and the spool-up.
    armed_at: Option<f64>,
}

/// ArduCopter's arming delay: motors stopped for this long after arming, s.
const ARMING_DELAY_S: f64 = 2.0;
/// Its spool-up after that (`MOT_SPOOL_TIME`), s.
const SPOOL_S: f64 = 0.5;

/// Motor table of `FRAME_TYPE`: per output, (angle clockwise from the front in degrees, yaw
/// factor: +1 for a counter-clockwise propeller).
fn motor_table(frame_type: u8) -> [(f64, f64); 4] {
    match frame_type {
        6 => [(90.0, -1.0), (-90.0, -1.0), (0.0, 1.0), (180.0, 1.0)],
        18 => [(135.0, 1.0), (45.0, -1.0), (-135.0, -1.0), (-45.0, 1.0)],
        // Quad X.
        _ => [(45.0, 1.0), (-135.0, 1.0), (-45.0, -1.0), (135.0, -1.0)],
    }
}

/// Roll, pitch, yaw (rad) of a body → NED quaternion.
pub fn euler(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [
        (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)),
        (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin(),
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
    ]
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

impl Control {
    /// Motor outputs (µs) for state `s`, armed at RC throttle `throttle_us`.
    fn outputs(&mut self, s: &State, armed: bool, throttle_us: u16, o: &PeerOptions) -> [u16; 4] {
        let dt = self
            .last_ts
            .map_or(0.0, |t| (s.timestamp_s - t).clamp(0.0, 0.1));
        self.last_ts = Some(s.timestamp_s);
        if !armed {
            self.integral = [0.0; 3];
            self.yaw_hold = None;
            self.armed_at = None;
            return [1000; 4];
        }
        let since = s.timestamp_s - *self.armed_at.get_or_insert(s.timestamp_s);
        if since < ARMING_DELAY_S {
            return [1000; 4];
        }
        let spool = ((since - ARMING_DELAY_S) / SPOOL_S).min(1.0);
        let e = euler(s.quaternion);
        let hold = *self.yaw_hold.get_or_insert(e[2]);
        let err = [e[0], e[1], wrap(e[2] - hold)];
        let (kp, ki, kd) = (
            [600.0, 600.0, 400.0],
            [300.0, 300.0, 150.0],
            [50.0, 50.0, 120.0],
        );
        let mut u = [0.0; 3];
        for k in 0..3 {
            self.integral[k] = (self.integral[k] + err[k] * dt).clamp(-0.5, 0.5);
            u[k] = -kp[k] * err[k] - ki[k] * self.integral[k] - kd[k] * s.gyro[k];
        }
        let hover = o.params.get("MOT_THST_HOVER").copied().unwrap_or(0.5);
        let stick = (f64::from(throttle_us) - 1000.0) / 500.0;
        let base = 1000.0 + spool * 1000.0 * hover.sqrt() * stick.clamp(0.1, 2.0);
        motor_table(o.frame_type).map(|(angle, yaw)| {
            let (sn, cs) = f64::to_radians(angle).sin_cos();
            let out = base + spool * (-sn * u[0] + cs * u[1] + yaw * u[2]);
            out.clamp(1000.0, 2000.0).round() as u16
        })
    }
}

/// The next datagram within a second (SITL's resend period), as text; `None` on silence or
/// a stop.
fn await_state(sock: &UdpSocket, buf: &mut [u8], stop: &AtomicBool) -> io::Result<Option<String>> {
    let sent = Instant::now();
    loop {
        match sock.recv_from(buf) {
            Ok((n, _)) => return Ok(Some(String::from_utf8_lossy(&buf[..n]).into_owned())),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                if stop.load(Ordering::SeqCst) || sent.elapsed() > Duration::from_secs(1) {
                    return Ok(None);
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// Play SITL until `stop` (`flags`: stop, go silent, count from 0 again).
fn run(o: &PeerOptions, seen: &Mutex<Seen>, flags: &[Arc<AtomicBool>; 3]) -> io::Result<()> {
    let [stop, silent, recount] = flags;
    let (json_port, mav_port, _) = ports(o.instance);
    let mut mav = mav::Mav::listen(mav_port, o.mavlink_delay, stop)?;
    let Some(link) = mav.as_mut() else {
        return Ok(());
    };
    lock(seen).gcs_connected = true;
    let sock = UdpSocket::bind(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0))?;
    sock.set_read_timeout(Some(Duration::from_millis(50)))?;
    let to = SocketAddrV4::new(Ipv4Addr::LOCALHOST, json_port);
    let mut servo = Servo {
        frame_rate: 1200,
        frame_count: 0,
        pwm: [0; 32],
        channels: 16,
    };
    let mut ctl = Control {
        integral: [0.0; 3],
        yaw_hold: None,
        last_ts: None,
        armed_at: None,
    };
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::SeqCst) {
        if silent.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        if recount.swap(false, Ordering::SeqCst) {
            servo.frame_count = 0;
        }
        sock.send_to(&servo.encode(), to)?;
        let text = await_state(&sock, &mut buf, stop)?;
        let Some(text) = text else {
            lock(seen).resends += 1;
            continue;
        };
        let state = match State::parse(&text) {
            Ok(s) => s,
            Err(e) => {
                lock(seen).errors.push(e);
                continue;
            }
        };
        let (armed, throttle) = link.step(state.timestamp_s, &state, o, seen);
        let pwm = ctl.outputs(&state, armed, throttle, o);
        servo.pwm[..4].copy_from_slice(&pwm);
        servo.frame_count = servo.frame_count.wrapping_add(1);
        let mut s = lock(seen);
        if s.last_state
            .is_some_and(|l| state.timestamp_s < l.timestamp_s)
        {
            s.errors.push(format!(
                "time went back to {} s (a physics reset)",
                state.timestamp_s
            ));
        }
        s.states += 1;
        s.sim_s = state.timestamp_s;
        s.last_state = Some(state);
        s.pwm = pwm;
    }
    Ok(())
}

/// The program the bridge starts instead of SITL: records its launch and sleeps.
pub struct FakeSitl {
    dir: tempfile::TempDir,
}

/// How [`FakeSitl`] was started.
#[derive(Debug, Clone)]
pub struct Launch {
    /// Its working directory.
    pub cwd: PathBuf,
    /// Its process id (its process group's too).
    pub pid: i32,
    /// Its arguments.
    pub args: Vec<String>,
}

impl FakeSitl {
    /// Write the program in a new directory.
    pub fn new() -> io::Result<Self> {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir()?;
        let launch = dir.path().join("launch");
        let script = format!(
            "#!/bin/sh\nprintf '%s\\n' \"$PWD\" \"$$\" \"$@\" > '{0}.tmp' && mv '{0}.tmp' '{0}'\n\
             exec sleep 600\n",
            launch.display()
        );
        let path = dir.path().join("arducopter");
        std::fs::write(&path, script)?;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))?;
        Ok(Self { dir })
    }

    /// The program's path.
    pub fn path(&self) -> PathBuf {
        self.dir.path().join("arducopter")
    }

    /// The next launch, within `timeout` (its record is taken, so the next call waits for
    /// another).
    pub fn wait_launch(&self, timeout: Duration) -> io::Result<Launch> {
        let file = self.dir.path().join("launch");
        let until = Instant::now() + timeout;
        loop {
            if let Ok(text) = std::fs::read_to_string(&file) {
                std::fs::remove_file(&file)?;
                let mut lines = text.lines().map(str::to_string);
                let cwd = PathBuf::from(lines.next().unwrap_or_default());
                let pid = lines.next().and_then(|p| p.parse().ok()).unwrap_or(0);
                return Ok(Launch {
                    cwd,
                    pid,
                    args: lines.collect(),
                });
            }
            if Instant::now() > until {
                return Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    "the bridge did not start SITL",
                ));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Whether process `pid` is gone.
pub fn gone(pid: i32) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None).is_err()
}

/// The defaults file in a launch's directory, as text (to check what the bridge wrote).
pub fn defaults_of(launch: &Launch) -> io::Result<String> {
    std::fs::read_to_string(launch.cwd.join(sitl::DEFAULTS_FILE))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::ardupilot::frames::Frame;
    use crate::ardupilot::stack::Stack;

    /// A stack started against the stand-in (whose MAVLink port opens late: a start-up race),
    /// ready.
    pub(crate) fn stack_and_peer(frame: Frame) -> (Stack, Launch, Peer) {
        let fake = Arc::new(FakeSitl::new().unwrap());
        // SITL dies with the thread that started it (PR_SET_PDEATHSIG): the stack starts on
        // this one, the stand-in on another.
        let playing = {
            let fake = fake.clone();
            std::thread::spawn(move || {
                let launch = fake.wait_launch(Duration::from_secs(10)).unwrap();
                let mut opts = PeerOptions::from_launch(&launch).unwrap();
                opts.mavlink_delay = Duration::from_millis(300);
                (launch, Peer::start(opts).unwrap())
            })
        };
        let stack = Stack::start(&fake.path(), frame, 0.5, &[]).unwrap();
        let (launch, peer) = playing.join().unwrap();
        (stack, launch, peer)
    }

    #[test]
    fn a_tilted_vehicle_gets_the_motors_that_right_it() {
        let o = PeerOptions {
            instance: 0,
            frame_type: 6,
            params: BTreeMap::new(),
            mavlink_delay: Duration::ZERO,
            boot_s: 0.0,
        };
        let mut c = Control {
            integral: [0.0; 3],
            yaw_hold: Some(0.0),
            last_ts: None,
            armed_at: Some(-10.0),
        };
        // Rolled right wing down by 0.1 rad (FRD +x).
        let a: f64 = 0.05;
        let s = State {
            quaternion: [a.cos(), a.sin(), 0.0, 0.0],
            ..State::default()
        };
        let pwm = c.outputs(&s, true, 1500, &o);
        // PLUSREV: 1 right, 2 left: the right motor lifts the right wing.
        assert!(pwm[0] > pwm[1] + 20, "{pwm:?}");
        assert_eq!(c.outputs(&s, false, 1500, &o), [1000; 4]);
    }

    /// The stack against the stand-in: start-up (SITL waits for its GCS), readiness, arming,
    /// a tilt answered by the right motor, a forced disarm, silence, and the process group
    /// ended.
    #[test]
    fn the_stack_boots_arms_flies_and_disarms_against_the_stand_in() {
        use crate::ardupilot::stack::{Reply, state};
        let (mut stack, launch, peer) = stack_and_peer(Frame::Plus);
        assert!(defaults_of(&launch).unwrap().contains("FRAME_TYPE 6"));
        let seen = peer.seen();
        assert!(
            seen.sim_s >= 2.0 + 1.0,
            "ready before its checks passed: {seen:?}"
        );
        assert_eq!(seen.mode, 0, "STABILIZE");
        assert!(seen.errors.is_empty(), "{:?}", seen.errors);

        stack
            .arm(Duration::from_millis(150), Duration::from_millis(300))
            .unwrap();
        assert!(peer.seen().armed);
        while stack.spooling() {
            stack.finish_spool(Duration::from_millis(100));
        }
        // Right wing down 6°: ArduPilot's output 1 (right) must lift it.
        let a = 3f64.to_radians();
        let q = [a.cos(), a.sin(), 0.0, 0.0];
        let mut last = None;
        for _ in 0..50 {
            stack.ts += 0.001;
            let s = state(
                stack.ts,
                q,
                [0.0; 3],
                crate::ardupilot::frames::specific_force(q),
            );
            if let Reply::Answer(servo) = stack.exchange(&s, Duration::from_millis(150)).unwrap() {
                last = Some(servo);
            }
        }
        let pwm = last.unwrap().pwm;
        let rig = Frame::Plus.rig_motors_from_ardupilot(&pwm);
        // The rig's order: front, right, rear, left.
        assert!(rig[1] > rig[3] + 20, "{pwm:?}");

        assert!(stack.disarm(Duration::from_millis(300)));
        let seen = peer.seen();
        assert!(!seen.armed && seen.disarms.1 >= 1, "{seen:?}");

        peer.go_silent();
        std::thread::sleep(Duration::from_millis(50));
        let s = state(
            stack.ts + 0.001,
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 3],
            [0.0, 0.0, 9.8],
        );
        let r = stack.exchange(&s, Duration::from_millis(150)).unwrap();
        assert_ne!(r, Reply::Answer(last.unwrap()));
        assert!(!matches!(r, Reply::Answer(_)), "{r:?}");
        stack.stop();
        assert!(gone(launch.pid), "SITL's process group outlived the stack");
    }
}
