//! The Betaflight SITL process: provisioned in a private directory, started, stopped.

use std::fs;
use std::io::{self, Read, Write};
use std::net::{Ipv4Addr, SocketAddrV4, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::error::{BridgeError, Context, Result, bail, ensure};

use crate::betaflight::fdm::{Frame, PORT_MOTORS, PORT_MSP, PORT_RC, PORT_STATE};

/// The configuration lines the bridge always gives Betaflight, after the mixer of the vehicle's
/// frame ([`Frame::betaflight_mixer_line`]) and before the trial's own: ARM on AUX1 and ANGLE
/// on AUX2 (both high from 1700 µs), and no magnetometer — the rig's IMU has none, so
/// Betaflight estimates its attitude from the gyro and accelerometer alone, as every other board
/// does (its SITL would otherwise fuse a perfect synthetic compass, which no board on the bench
/// has).
/// Betaflight's `QUADP` spins front and rear the way the rig's vehicle does, so the yaw needs
/// no reversal (`betaflight/tests` holds a yaw step to its sign).
pub const BASE_CLI: &[&str] = &[
    "set mag_hardware = NONE",
    "aux 0 0 0 1700 2100 0 0",
    "aux 1 1 1 1700 2100 0 0",
];

/// How long provisioning (`--config`, which saves and exits) may take.
const PROVISION_TIMEOUT: Duration = Duration::from_secs(20);
/// How long SITL may take to open its MSP port (it opens it well within a second here).
const MSP_CONNECT_TIMEOUT: Duration = Duration::from_secs(5);
/// How many times SITL is started before the bridge gives up on its MSP port: now and then a
/// start never opens it (measured: one of seven back-to-back 30 s trials here).
const MSP_CONNECT_STARTS: usize = 3;

/// A running SITL and the sockets to it.
pub struct Sitl {
    child: Child,
    elf: PathBuf,
    /// Its working directory (`eeprom.bin`, the configuration file); removed on drop.
    dir: tempfile::TempDir,
    /// Sends flight-dynamics and RC packets.
    pub tx: UdpSocket,
    /// Receives motor packets (bound to the port SITL sends them to).
    pub motors: UdpSocket,
    /// MSP on SITL's first UART.
    pub msp: TcpStream,
    /// The vehicle's frame, which set its mixer.
    pub frame: Frame,
}

/// Bind the port SITL sends motor packets to, or say who holds it.
fn bind_motors() -> Result<UdpSocket> {
    UdpSocket::bind(SocketAddrV4::new(Ipv4Addr::LOCALHOST, PORT_MOTORS)).map_err(|e| {
        if e.kind() == io::ErrorKind::AddrInUse {
            BridgeError::Failed(format!(
                "UDP port {PORT_MOTORS} is in use: another Betaflight SITL trial (or simulator) \
                 runs on this host; Betaflight's simulator ports are fixed, so one at a time"
            ))
        } else {
            BridgeError::Io {
                doing: format!("binding UDP port {PORT_MOTORS}"),
                cause: e,
            }
        }
    })
}

/// SITL's own output, in its working directory.
pub const LOG_FILE: &str = "sitl.log";

fn spawn(elf: &Path, dir: &Path, args: &[&str]) -> Result<Child> {
    // Never our stdout: that is the protocol's link. SITL prints a line per flash word while
    // it saves, so its output goes to a file; what it said last is quoted when it fails.
    let log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(LOG_FILE))
        .context("opening SITL's log file")?;
    let mut cmd = Command::new(elf);
    cmd.args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone().context("duplicating the log file")?)
        // In the bridge's process group, which the rig ends with the trial: SITL cannot
        // outlive it even if the bridge is killed.
        .stderr(log);
    let child = cmd
        .spawn()
        .with_context(|| format!("starting Betaflight SITL {}", elf.display()))?;
    if let Some(prio) = crate::betaflight::sched::below_self(child.id()) {
        eprintln!("betaflight: SITL runs under SCHED_FIFO {prio}, one below the bridge");
    }
    Ok(child)
}

/// Write `cli` (after the frame's mixer and [`BASE_CLI`], then `save`) into `dir/hilrig.cli` and
/// have SITL apply it there (`--config FILE` saves `eeprom.bin` and exits); an error names a line
/// Betaflight refused, or what SITL said.
fn provision(elf: &Path, dir: &Path, frame: Frame, cli: &[String]) -> Result<()> {
    let config = dir.join("hilrig.cli");
    let mut text = String::new();
    for line in std::iter::once(frame.betaflight_mixer_line())
        .chain(BASE_CLI.iter().copied())
        .chain(cli.iter().map(String::as_str))
    {
        ensure!(
            !line.contains('\n') && !line.trim().eq_ignore_ascii_case("save"),
            "betaflight_cli: {line:?}: one Betaflight CLI command per entry, and not `save` \
             (the rig saves last)"
        );
        text.push_str(line);
        text.push('\n');
    }
    text.push_str("save\n");
    fs::write(&config, text).context("writing SITL's configuration file")?;
    eprintln!(
        "betaflight: provisioning in {} ({} lines)",
        dir.display(),
        1 + BASE_CLI.len() + cli.len()
    );
    let mut prov = spawn(elf, dir, &["--config", "hilrig.cli"])?;
    let until = Instant::now() + PROVISION_TIMEOUT;
    let status = loop {
        if let Some(s) = prov.try_wait().context("waiting for provisioning")? {
            break s;
        }
        if Instant::now() > until {
            let _ = prov.kill();
            let _ = prov.wait();
            bail!(
                "betaflight: provisioning did not finish in {} s",
                PROVISION_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let eeprom = dir.join("eeprom.bin");
    ensure!(
        eeprom.is_file() && status.success(),
        "betaflight: provisioning ended ({status}){}; SITL said: {}",
        if eeprom.is_file() {
            ""
        } else {
            " without writing eeprom.bin"
        },
        log_tail(dir, 5)
    );
    // What Betaflight made of each line (it echoes them, with an error for a bad one).
    if let Some(bad) = config_errors(dir) {
        bail!("betaflight_cli: Betaflight refused a line: {bad}");
    }
    Ok(())
}

impl Sitl {
    /// Write `cli` (after [`BASE_CLI`]) as Betaflight's configuration in a new private
    /// directory, let SITL save it (`--config FILE` saves and exits), then start SITL there
    /// and connect to its MSP port.
    pub fn start(elf: &Path, frame: Frame, cli: &[String]) -> Result<Self> {
        ensure!(
            elf.is_file(),
            "betaflight: {} is not a file (build one with `cargo xtask betaflight --src DIR`)",
            elf.display()
        );
        let motors = bind_motors()?;
        motors
            .set_nonblocking(true)
            .context("making the motor socket non-blocking")?;
        let dir = tempfile::Builder::new()
            .prefix("hilrig-betaflight-")
            .tempdir()
            .context("creating SITL's working directory")?;
        let elf: PathBuf = elf.canonicalize().context("resolving the SITL binary")?;
        provision(&elf, dir.path(), frame, cli)?;

        let (child, msp) = start_connected(&elf, dir.path())?;
        let sitl = Self {
            child,
            elf,
            dir,
            tx: UdpSocket::bind(SocketAddrV4::new(Ipv4Addr::LOCALHOST, 0))
                .context("binding the sending socket")?,
            motors,
            msp,
            frame,
        };
        sitl.msp
            .set_nonblocking(true)
            .context("making the MSP socket non-blocking")?;
        sitl.msp.set_nodelay(true).context("setting TCP_NODELAY")?;
        Ok(sitl)
    }

    /// Send a flight-dynamics packet.
    pub fn send_state(&self, bytes: &[u8]) -> io::Result<()> {
        self.tx
            .send_to(bytes, SocketAddrV4::new(Ipv4Addr::LOCALHOST, PORT_STATE))
            .map(drop)
    }

    /// Send an RC packet.
    pub fn send_rc(&self, bytes: &[u8]) -> io::Result<()> {
        self.tx
            .send_to(bytes, SocketAddrV4::new(Ipv4Addr::LOCALHOST, PORT_RC))
            .map(drop)
    }

    /// Write an MSP request (non-blocking; a full socket drops it, the next one follows).
    pub fn msp_request(&mut self, bytes: &[u8]) -> io::Result<()> {
        match self.msp.write(bytes) {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// Read what MSP has sent; `Ok(empty)` when nothing is waiting.
    pub fn msp_read(&mut self) -> io::Result<Vec<u8>> {
        let mut buf = [0u8; 512];
        match self.msp.read(&mut buf) {
            Ok(0) => Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "Betaflight closed its MSP port",
            )),
            Ok(n) => Ok(buf[..n].to_vec()),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(Vec::new()),
            Err(e) => Err(e),
        }
    }

    /// Start SITL again in the same directory, on the configuration already saved: about one
    /// start in forty here never answers MSP at all.
    pub fn restart(&mut self) -> Result<()> {
        let _ = self.msp.shutdown(std::net::Shutdown::Both);
        self.stop();
        (self.child, self.msp) = start_connected(&self.elf, self.dir.path())?;
        self.msp
            .set_nonblocking(true)
            .context("making the MSP socket non-blocking")?;
        self.msp.set_nodelay(true).context("setting TCP_NODELAY")?;
        Ok(())
    }

    /// If SITL has exited: how.
    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// The working directory.
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// Stop SITL now, and reap it.
    pub fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The last `n` lines of SITL's log, flash-write lines left out, joined by " / ".
pub fn log_tail(dir: &Path, n: usize) -> String {
    let text = fs::read_to_string(dir.join(LOG_FILE)).unwrap_or_default();
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.contains("FLASH_ProgramWord"))
        .collect();
    let from = lines.len().saturating_sub(n);
    lines[from..].join(" / ")
}

/// The first configuration line Betaflight's CLI answered with an error, and the error.
fn config_errors(dir: &Path) -> Option<String> {
    let text = fs::read_to_string(dir.join(LOG_FILE)).ok()?;
    let mut last_command = "";
    for line in text.lines() {
        if let Some(cmd) = line.strip_prefix("# ") {
            last_command = cmd;
        }
        let l = line.to_ascii_lowercase();
        if l.contains("###error") || l.contains("invalid name") || l.contains("unknown command") {
            return Some(format!("{last_command:?}: {}", line.trim()));
        }
    }
    None
}

/// Start SITL in `dir` and connect to its MSP port; a start whose port stays shut is stopped
/// and SITL started again, up to [`MSP_CONNECT_STARTS`] times, each said on standard error.
fn start_connected(elf: &Path, dir: &Path) -> Result<(Child, TcpStream)> {
    let mut attempt = 1;
    loop {
        let mut child = spawn(elf, dir, &[])?;
        match connect_msp() {
            Ok(s) => return Ok((child, s)),
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                if attempt == MSP_CONNECT_STARTS {
                    let said = log_tail(dir, 3);
                    return Err(BridgeError::Failed(format!(
                        "{e}, in each of {MSP_CONNECT_STARTS} starts; SITL said last: {said}"
                    )));
                }
                eprintln!(
                    "betaflight: {e}; starting SITL again ({attempt} of {MSP_CONNECT_STARTS} starts failed)"
                );
                attempt += 1;
            }
        }
    }
}

fn connect_msp() -> Result<TcpStream> {
    let until = Instant::now() + MSP_CONNECT_TIMEOUT;
    let addr = SocketAddrV4::new(Ipv4Addr::LOCALHOST, PORT_MSP);
    loop {
        match TcpStream::connect(addr) {
            Ok(s) => return Ok(s),
            Err(e) if Instant::now() > until => {
                return Err(BridgeError::Io {
                    doing: format!(
                        "betaflight: SITL's MSP port {PORT_MSP} did not open in {} s",
                        MSP_CONNECT_TIMEOUT.as_secs()
                    ),
                    cause: e,
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}
