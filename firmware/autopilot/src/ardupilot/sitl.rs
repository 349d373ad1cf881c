//! The ArduCopter SITL process: an instance whose ports are free, a private directory with the
//! bridge's defaults file, its own process group, and the JSON socket it talks to.
//!
//! SITL numbers its ports by instance (`-I N` adds 10·N): the JSON physics port 9002, its first
//! serial port (MAVLink, TCP) 5760, RC input 5501. The bridge takes the first instance whose
//! JSON port it can bind — holding that socket is what keeps a second bridge off the instance —
//! and whose MAVLink and RC ports are free.

use std::fs;
use std::io;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, TcpListener, UdpSocket};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::frames::Frame;
use super::json::{Servo, State};
use crate::error::{Context, Result, bail, ensure};

/// SITL's JSON physics port for instance 0.
pub const JSON_PORT: u16 = 9002;
/// SITL's first serial port (MAVLink over TCP) for instance 0.
pub const MAVLINK_PORT: u16 = 5760;
/// SITL's RC input port for instance 0.
pub const RC_PORT: u16 = 5501;
/// Instances tried.
const INSTANCES: u16 = 50;
/// SITL's console output, in its directory.
pub const LOG_FILE: &str = "sitl.log";
/// The defaults file the bridge writes.
pub const DEFAULTS_FILE: &str = "hilrig.parm";
/// Where SITL's simulated home is: 20° N 0° E, 100 m, heading north, a place where ArduPilot's
/// magnetic model has no declination. Its EKF aligns its heading to the compass before the
/// GPS gives it a position, so before it knows the declination; elsewhere its heading starts
/// off by the declination and settles over minutes (measured at 35° S 149° E, 12° of
/// declination: still 3.7° off 20 s later, 0.8° after 300 s).
const HOME: &str = "20,0,100,0";

/// One ArduPilot parameter, `NAME=VALUE`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Its name (upper-case letters, digits, `_`; at most 16).
    pub name: String,
    /// Its value.
    pub value: f64,
}

impl std::str::FromStr for Param {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let (name, value) = s
            .split_once('=')
            .ok_or_else(|| format!("{s:?}: a parameter is NAME=VALUE"))?;
        let name = name.trim();
        let ok = !name.is_empty()
            && name.len() <= 16
            && name
                .chars()
                .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_');
        if !ok {
            return Err(format!(
                "{s:?}: an ArduPilot parameter name is 1 to 16 upper-case letters, digits and _"
            ));
        }
        let value: f64 = value
            .trim()
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| format!("{s:?}: the value is not a finite number"))?;
        Ok(Self {
            name: name.to_string(),
            value,
        })
    }
}

/// The bridge's own parameters for `frame` and a vehicle hovering at `hover` of full thrust,
/// each with why (docs/ardupilot.md lists them).
pub fn base_params(frame: Frame, hover: f64) -> Vec<(&'static str, f64, &'static str)> {
    vec![
        ("FRAME_CLASS", 1.0, "quad"),
        (
            "FRAME_TYPE",
            f64::from(frame.frame_type()),
            "the rig's motor positions and spins",
        ),
        ("MOT_PWM_MIN", 1000.0, "the rig's ESC range"),
        ("MOT_PWM_MAX", 2000.0, "the rig's ESC range"),
        (
            "MOT_THST_EXPO",
            1.0,
            "thrust grows with the square of the output (rotor speed linear in it)",
        ),
        (
            "MOT_THST_HOVER",
            hover.clamp(0.125, 0.6875),
            "mid stick is the vehicle's hover thrust",
        ),
        ("MOT_HOVER_LEARN", 0.0, "a vehicle on a stand never climbs"),
        (
            "DISARM_DELAY",
            0.0,
            "no auto-disarm: on a stand it never takes off",
        ),
        (
            "FS_CRASH_CHECK",
            0.0,
            "the stand holds it: a tilt the rig imposes is not a crash",
        ),
        (
            "FS_THR_ENABLE",
            0.0,
            "RC is the bridge's override; the bridge is the failsafe",
        ),
    ]
}

/// The defaults file: the bridge's lines, then the user's (later lines win).
pub fn defaults_text(frame: Frame, hover: f64, user: &[Param]) -> String {
    let mut text = String::from("# written by hilrig's ArduPilot bridge\n");
    for (name, value, why) in base_params(frame, hover) {
        text.push_str(&format!("{name} {value}  # {why}\n"));
    }
    for p in user {
        text.push_str(&format!("{} {}\n", p.name, p.value));
    }
    text
}

/// SITL's ports for instance `n`: (JSON, MAVLink, RC).
pub fn ports(n: u16) -> (u16, u16, u16) {
    (JSON_PORT + 10 * n, MAVLINK_PORT + 10 * n, RC_PORT + 10 * n)
}

/// The first instance whose JSON port this process can bind and whose other ports are free:
/// the instance and the bound socket.
pub fn claim_instance() -> Result<(u16, UdpSocket)> {
    let lo = Ipv4Addr::LOCALHOST;
    for n in 0..INSTANCES {
        let (json, mav, rc) = ports(n);
        let Ok(sock) = UdpSocket::bind(SocketAddrV4::new(lo, json)) else {
            continue;
        };
        let free = TcpListener::bind(SocketAddrV4::new(lo, mav)).is_ok()
            && UdpSocket::bind(SocketAddrV4::new(lo, rc)).is_ok();
        if free {
            return Ok((n, sock));
        }
    }
    bail!(
        "ardupilot: no free SITL instance among {INSTANCES} (UDP {JSON_PORT}+10·N, TCP \
         {MAVLINK_PORT}+10·N and UDP {RC_PORT}+10·N all taken)"
    )
}

/// The last `n` non-empty lines of SITL's log in `dir`, joined by " / ".
pub fn log_tail(dir: &Path, n: usize) -> String {
    let text = fs::read_to_string(dir.join(LOG_FILE)).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join(" / ")
}

/// A running SITL.
pub struct Sitl {
    child: Child,
    dir: tempfile::TempDir,
    /// Its instance (`-I`).
    pub instance: u16,
    /// The JSON socket, bound to the instance's physics port.
    pub json: JsonLink,
}

impl Sitl {
    /// Start `bin` as instance `instance` (whose JSON port `sock` holds) in a new private
    /// directory, with the bridge's defaults for `frame` and `hover` and the user's `params`.
    /// SITL is killed when the thread that started it ends (`PR_SET_PDEATHSIG`): start it on
    /// the thread that outlives it (the bridge's main thread).
    pub fn start(
        bin: &Path,
        frame: Frame,
        hover: f64,
        params: &[Param],
        instance: u16,
        sock: UdpSocket,
    ) -> Result<Self> {
        ensure!(
            bin.is_file(),
            "ardupilot: {} is not a file (build ArduCopter SITL with `cargo xtask ardupilot \
             --src DIR`)",
            bin.display()
        );
        let bin: PathBuf = bin.canonicalize().context("resolving the SITL binary")?;
        let dir = tempfile::Builder::new()
            .prefix("hilrig-ardupilot-")
            .tempdir()
            .context("creating SITL's directory")?;
        fs::write(
            dir.path().join(DEFAULTS_FILE),
            defaults_text(frame, hover, params),
        )
        .context("writing SITL's defaults file")?;
        let child = spawn(&bin, dir.path(), instance)?;
        Ok(Self {
            child,
            dir,
            instance,
            json: JsonLink::new(sock)?,
        })
    }

    /// The directory SITL runs in.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// SITL's MAVLink address (TCP).
    pub fn mavlink_addr(&self) -> SocketAddr {
        let (_, mav, _) = ports(self.instance);
        SocketAddr::from((Ipv4Addr::LOCALHOST, mav))
    }

    /// If SITL has exited: how, and its last lines.
    pub fn exited(&mut self) -> Option<String> {
        let status = self.child.try_wait().ok().flatten()?;
        Some(format!(
            "ArduPilot SITL exited ({status}); it said: {}",
            log_tail(self.dir(), 4)
        ))
    }

    /// End SITL's whole process group (SIGTERM does not end it: SIGKILL) and reap it.
    pub fn stop(&mut self) {
        let pgid = nix::unistd::Pid::from_raw(self.child.id() as i32);
        let _ = nix::sys::signal::killpg(pgid, nix::sys::signal::Signal::SIGKILL);
        let _ = self.child.wait();
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        self.stop();
    }
}

fn spawn(bin: &Path, dir: &Path, instance: u16) -> Result<Child> {
    let log = fs::File::create(dir.join(LOG_FILE)).context("creating SITL's log file")?;
    let mut cmd = Command::new(bin);
    cmd.args(["--model", "JSON:127.0.0.1", "--speedup", "100", "--wipe"])
        .args(["--home", HOME, "--defaults", DEFAULTS_FILE])
        .args(["-I", &instance.to_string()])
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone().context("duplicating SITL's log file")?)
        .stderr(log)
        // Its own group, so that ending it ends everything it started.
        .process_group(0);
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of the calling (child) process; nothing
    // is allocated between fork and exec. SITL dies with the bridge, however the bridge ends.
    #[allow(unsafe_code)]
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
                .map_err(io::Error::from)
        });
    }
    cmd.spawn()
        .with_context(|| format!("starting ArduPilot SITL {}", bin.display()))
}

/// The JSON socket: servo packets in, states back to whoever sent them.
pub struct JsonLink {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
    /// Datagrams that were not servo packets, and the first one's fault.
    pub strays: (u64, Option<String>),
}

impl JsonLink {
    fn new(sock: UdpSocket) -> Result<Self> {
        sock.set_nonblocking(false)
            .context("making the JSON socket blocking")?;
        Ok(Self {
            sock,
            peer: None,
            strays: (0, None),
        })
    }

    /// The next servo packet before `deadline`, if one comes.
    pub fn recv(&mut self, deadline: Instant) -> Result<Option<Servo>> {
        let mut buf = [0u8; 512];
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.sock
                .set_read_timeout(Some(left.max(Duration::from_micros(50))))
                .context("setting the JSON socket's timeout")?;
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => match Servo::parse(&buf[..n]) {
                    Ok(s) => {
                        self.peer = Some(from);
                        return Ok(Some(s));
                    }
                    Err(e) => {
                        self.strays.0 += 1;
                        self.strays.1.get_or_insert_with(|| e.to_string());
                    }
                },
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e).context("reading SITL's servo packets"),
            }
        }
    }

    /// Send `state` to where the last servo packet came from (nothing before the first).
    pub fn send(&self, state: &State) -> Result<()> {
        if let Some(to) = self.peer {
            self.sock
                .send_to(state.encode().as_bytes(), to)
                .context("sending SITL a JSON state")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parameter_is_an_upper_case_name_and_a_finite_number() {
        let p: Param = "ATC_RAT_RLL_P=0.2".parse().unwrap();
        assert_eq!(p.name, "ATC_RAT_RLL_P");
        assert_eq!(p.value, 0.2);
        for bad in [
            "ATC",
            "atc_rat=1",
            "X=nan",
            "X=",
            "=1",
            "A_VERY_LONG_NAME_OF_17=1",
        ] {
            let e = bad.parse::<Param>().unwrap_err();
            assert!(e.contains(bad), "{e}");
        }
    }

    #[test]
    fn the_defaults_set_the_frame_and_the_users_lines_come_last() {
        let user = vec!["FRAME_TYPE=1".parse().unwrap()];
        let t = defaults_text(Frame::Plus, 0.5, &user);
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines.contains(&"FRAME_TYPE 6  # the rig's motor positions and spins"));
        assert_eq!(lines.last(), Some(&"FRAME_TYPE 1"));
        assert!(defaults_text(Frame::X, 0.5, &[]).contains("FRAME_TYPE 18"));
        // The hover thrust stays inside the range ArduPilot accepts.
        assert!(defaults_text(Frame::X, 0.9, &[]).contains("MOT_THST_HOVER 0.6875"));
    }

    #[test]
    fn instances_move_every_port_by_ten_and_a_held_json_port_is_skipped() {
        assert_eq!(ports(0), (9002, 5760, 5501));
        assert_eq!(ports(3), (9032, 5790, 5531));
        let (a, _held) = claim_instance().unwrap();
        let (b, _also) = claim_instance().unwrap();
        assert_ne!(a, b);
    }
}
