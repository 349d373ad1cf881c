//! A small blocking MAVLink ground station: what the bridges need from a flight stack's GCS link.
//!
//! [`Gcs::connect`] opens a link by the `mavlink` crate's address strings (`tcpout:HOST:PORT`,
//! `udpin:ADDR:PORT`, `udpout:HOST:PORT`, `serial:DEVICE:BAUD`), sends a GCS `HEARTBEAT` at
//! 1 Hz from a thread of its own and reads everything the vehicle sends on another: its
//! heartbeat (system and component, armed, mode), its attitude estimate (`ATTITUDE_QUATERNION`,
//! or `ATTITUDE` where that is all it sends), `COMMAND_ACK`, `PARAM_VALUE` and `STATUSTEXT`.
//! Commands are `COMMAND_LONG` with retries until their `COMMAND_ACK`; a refusal carries the
//! vehicle's own words for it (the `STATUSTEXT` lines it sent meanwhile, e.g. PX4's
//! "Arming denied! …").
//!
//! Attitudes are given in the rig's convention: the quaternion (w, x, y, z) that rotates the
//! body's FLU axes (x forward, y left, z up) into a world with z up and x north (NWU). MAVLink's
//! is FRD body into NED world; the two differ by a half turn about x on both sides, so
//! (w, x, y, z) in MAVLink is (w, x, −y, −z) in the rig's ([`quat_from_ned`]).

use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavParamType, MavResult,
    MavSeverity, MavState, MavType,
};
use mavlink::{Connectable, ConnectionAddress, MavConnection, MavlinkVersion};

mod link;
mod param;

pub use link::SysStatus;
use link::{Shared, State, heartbeat_loop, message_name, read_loop, send};

/// The GCS's MAVLink system id (the one ground stations use).
pub const GCS_SYSTEM_ID: u8 = 255;
/// The GCS's component id (`MAV_COMP_ID_MISSIONPLANNER`).
pub const GCS_COMPONENT_ID: u8 = 190;
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// How long one read blocks, so that the reading thread sees a stop soon.
const READ_TIMEOUT: Duration = Duration::from_millis(100);
/// How many `STATUSTEXT` lines are kept.
const TEXTS_KEPT: usize = 200;
/// How many times a command or parameter is sent before it times out.
const ATTEMPTS: u32 = 3;
/// How long after a refusal the GCS waits for the vehicle to say why.
const REASON_WAIT: Duration = Duration::from_millis(300);

/// The link.
pub type Link = mavlink::Connection<MavMessage>;

/// What went wrong on the GCS link.
#[derive(Debug, thiserror::Error)]
pub enum GcsError {
    /// The address does not parse.
    #[error(
        "MAVLink address {address:?}: {why}; allowed: tcpout:HOST:PORT, udpin:ADDR:PORT, \
         udpout:HOST:PORT, serial:DEVICE:BAUD"
    )]
    Address {
        /// As given.
        address: String,
        /// Why not.
        why: String,
    },
    /// The link could not be opened.
    #[error("opening the MAVLink link {address}: {source}")]
    Connect {
        /// As given.
        address: String,
        /// The system's error.
        source: io::Error,
    },
    /// No answer in time.
    #[error("{what}: no answer within {} ms", after.as_millis())]
    Timeout {
        /// What was asked.
        what: String,
        /// How long the GCS waited.
        after: Duration,
    },
    /// The vehicle answered no.
    #[error("{what}: refused ({result:?}){}", reason.as_ref().map(|r| format!(": {r}")).unwrap_or_default())]
    Refused {
        /// What was asked.
        what: String,
        /// The vehicle's `COMMAND_ACK` result.
        result: MavResult,
        /// What the vehicle said meanwhile (`STATUSTEXT`), if anything.
        reason: Option<String>,
    },
    /// The link closed.
    #[error("the MAVLink link closed: {0}")]
    Closed(String),
    /// A message could not be sent.
    #[error("sending {what}: {why}")]
    Send {
        /// Which message.
        what: String,
        /// The error.
        why: String,
    },
}

/// The vehicle, as its latest heartbeat describes it.
#[derive(Debug, Clone, Copy)]
pub struct Vehicle {
    /// Its system id.
    pub system: u8,
    /// Its autopilot's component id.
    pub component: u8,
    /// Which autopilot it runs.
    pub autopilot: MavAutopilot,
    /// What it is.
    pub mavtype: MavType,
    /// Its base mode (armed, custom mode enabled, …).
    pub base_mode: MavModeFlag,
    /// Its autopilot-specific mode.
    pub custom_mode: u32,
    /// Its state (standby, active, …).
    pub system_status: MavState,
    /// When this heartbeat came.
    pub seen: Instant,
}

impl Vehicle {
    /// Whether it says it is armed.
    pub fn armed(&self) -> bool {
        self.base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
    }
}

/// The vehicle's attitude estimate, in the rig's convention (see the module's docs).
#[derive(Debug, Clone, Copy)]
pub struct Attitude {
    /// (w, x, y, z), body FLU into world NWU, w ≥ 0.
    pub q: [f32; 4],
    /// Body rates, rad/s about FLU axes.
    pub omega: [f32; 3],
    /// The vehicle's time stamp, ms since its boot.
    pub time_boot_ms: u32,
    /// When it came.
    pub at: Instant,
}

/// One `STATUSTEXT` line.
#[derive(Debug, Clone)]
pub struct StatusText {
    /// How serious.
    pub severity: MavSeverity,
    /// The text.
    pub text: String,
    /// Its number among all the lines received (from 1).
    pub seq: u64,
}

/// The vehicle's `HIL_ACTUATOR_CONTROLS`, as the latest one said.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HilControls {
    /// Its 16 outputs.
    pub controls: [f32; 16],
    /// `mode` has the armed flag.
    pub armed: bool,
    /// `flags` bit 0: lockstep.
    pub lockstep: bool,
    /// Its time stamp, µs.
    pub time_usec: u64,
    /// Its number among those received (from 1).
    pub seq: u64,
}

/// A parameter's value as the vehicle reported it (`PARAM_VALUE`), decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamValue {
    /// The value.
    pub value: f64,
    /// Its MAVLink type.
    pub kind: MavParamType,
}

/// A GCS on one MAVLink link.
pub struct Gcs {
    link: Arc<Link>,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    address: String,
}

impl std::fmt::Debug for Gcs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gcs")
            .field("address", &self.address)
            .finish()
    }
}

impl Gcs {
    /// Open the link at `address` and start heartbeating and reading.
    pub fn connect(address: &str) -> Result<Self, GcsError> {
        let parsed = ConnectionAddress::parse_address(address).map_err(|e| GcsError::Address {
            address: address.into(),
            why: e.to_string(),
        })?;
        let (parsed, serial) = match parsed {
            ConnectionAddress::Udp(c) => {
                (ConnectionAddress::Udp(c.read_timeout(READ_TIMEOUT)), false)
            }
            ConnectionAddress::Serial(c) => {
                (ConnectionAddress::Serial(c.timeout(READ_TIMEOUT)), true)
            }
            ConnectionAddress::File(_) => {
                return Err(GcsError::Address {
                    address: address.into(),
                    why: "a file is not a link".into(),
                });
            }
            other => (other, false),
        };
        let link = parsed
            .connect::<MavMessage>()
            .map_err(|source| GcsError::Connect {
                address: address.into(),
                source,
            })?;
        Ok(Self::start(link, serial, address))
    }

    /// A GCS on a TCP stream already open (e.g. accepted by the caller).
    pub fn from_tcp(stream: std::net::TcpStream) -> Result<Self, GcsError> {
        let address = stream
            .peer_addr()
            .map(|a| format!("tcp:{a}"))
            .unwrap_or_else(|_| "tcp".into());
        let opened = (|| {
            stream.set_read_timeout(Some(READ_TIMEOUT))?;
            stream.set_nodelay(true)?;
            mavlink::TcpConfig::from_stream(stream)?.connect::<MavMessage>()
        })();
        let link = opened.map_err(|source| GcsError::Connect {
            address: address.clone(),
            source,
        })?;
        Ok(Self::start(link, false, &address))
    }

    fn start(mut link: Link, serial: bool, address: &str) -> Self {
        link.set_protocol_version(MavlinkVersion::V2);
        link.set_allow_recv_any_version(true);
        let link = Arc::new(link);
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let reader = {
            let (link, shared) = (link.clone(), shared.clone());
            thread::spawn(move || read_loop(&link, &shared, serial))
        };
        let beater = {
            let (link, shared) = (link.clone(), shared.clone());
            thread::spawn(move || heartbeat_loop(&link, &shared))
        };
        Self {
            link,
            shared,
            threads: vec![reader, beater],
            address: address.into(),
        }
    }

    /// The address the link was opened with.
    pub fn address(&self) -> &str {
        &self.address
    }

    /// Send one message from the GCS.
    pub fn send(&self, message: &MavMessage) -> Result<(), GcsError> {
        send(&self.link, message).map_err(|why| GcsError::Send {
            what: message_name(message),
            why,
        })
    }

    /// The vehicle's latest heartbeat, if one came.
    pub fn vehicle(&self) -> Option<Vehicle> {
        self.shared.lock().vehicle
    }

    /// Wait for the vehicle's first heartbeat.
    pub fn wait_vehicle(&self, timeout: Duration) -> Result<Vehicle, GcsError> {
        self.wait_for("the vehicle's heartbeat", timeout, |s| s.vehicle)
    }

    /// Wait until the vehicle's heartbeat satisfies `test`.
    pub fn wait_heartbeat(
        &self,
        what: &str,
        timeout: Duration,
        test: impl Fn(&Vehicle) -> bool,
    ) -> Result<Vehicle, GcsError> {
        self.wait_for(what, timeout, |s| s.vehicle.filter(|v| test(v)))
    }

    /// The latest attitude estimate, if one came.
    pub fn attitude(&self) -> Option<Attitude> {
        self.shared.lock().attitude
    }

    /// The latest `SYS_STATUS`, if one came.
    pub fn sys_status(&self) -> Option<SysStatus> {
        self.shared.lock().sys_status
    }

    /// Every `STATUSTEXT` line kept (the latest `TEXTS_KEPT`).
    pub fn status_texts(&self) -> Vec<StatusText> {
        self.shared.lock().texts.iter().cloned().collect()
    }

    /// The first `HIL_ACTUATOR_CONTROLS` after number `after` to come within `timeout`.
    pub fn hil_controls_after(&self, after: u64, timeout: Duration) -> Option<HilControls> {
        self.wait_for("HIL_ACTUATOR_CONTROLS", timeout, |s| {
            s.hil.filter(|h| h.seq > after)
        })
        .ok()
    }

    /// The lines that came after line number `after`.
    pub fn status_texts_since(&self, after: u64) -> Vec<StatusText> {
        let s = self.shared.lock();
        s.texts.iter().filter(|t| t.seq > after).cloned().collect()
    }

    /// How many `STATUSTEXT` lines have come.
    pub fn status_text_count(&self) -> u64 {
        self.shared.lock().texts_seen
    }

    /// How many messages have come.
    pub fn received(&self) -> u64 {
        self.shared.lock().received
    }

    /// Why the link closed, if it did.
    pub fn closed(&self) -> Option<String> {
        self.shared.lock().closed.clone()
    }

    /// Wait until `pick` finds something in the state, the link closes or the time is up.
    fn wait_for<T>(
        &self,
        what: &str,
        timeout: Duration,
        mut pick: impl FnMut(&State) -> Option<T>,
    ) -> Result<T, GcsError> {
        let deadline = Instant::now() + timeout;
        let mut s = self.shared.lock();
        loop {
            if let Some(found) = pick(&s) {
                return Ok(found);
            }
            if let Some(why) = &s.closed {
                return Err(GcsError::Closed(why.clone()));
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(GcsError::Timeout {
                    what: what.into(),
                    after: timeout,
                });
            }
            s = self
                .shared
                .changed
                .wait_timeout(s, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Send `COMMAND_LONG` `cmd` with `params` to the vehicle (waiting for its heartbeat first)
    /// and wait for its `COMMAND_ACK`, sending it again up to `ATTEMPTS` times in all within
    /// `timeout`. `MAV_RESULT_IN_PROGRESS` waits on for the final answer. Whatever the result,
    /// it is returned; only silence and a closed link are errors.
    pub fn command_long(
        &self,
        cmd: MavCmd,
        params: [f32; 7],
        timeout: Duration,
    ) -> Result<MavResult, GcsError> {
        let what = format!("{cmd:?}");
        let deadline = Instant::now() + timeout;
        let vehicle = self.wait_vehicle(timeout)?;
        let mut in_progress = false;
        for attempt in 0..ATTEMPTS {
            let since = self.shared.lock().acks_seen;
            if !in_progress {
                self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                    param1: params[0],
                    param2: params[1],
                    param3: params[2],
                    param4: params[3],
                    param5: params[4],
                    param6: params[5],
                    param7: params[6],
                    command: cmd,
                    target_system: vehicle.system,
                    target_component: vehicle.component,
                    confirmation: u8::try_from(attempt).unwrap_or(u8::MAX),
                }))?;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let slice = if attempt + 1 == ATTEMPTS {
                left
            } else {
                left / (ATTEMPTS - attempt)
            };
            match self.wait_for(&what, slice, |s| {
                s.acks
                    .iter()
                    .rev()
                    .find(|(c, _, n)| *c == cmd && *n > since)
                    .map(|(_, r, _)| *r)
            }) {
                Ok(MavResult::MAV_RESULT_IN_PROGRESS) => in_progress = true,
                Ok(result) => return Ok(result),
                Err(GcsError::Timeout { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        Err(GcsError::Timeout {
            what,
            after: timeout,
        })
    }

    /// [`command_long`](Self::command_long), with anything but `MAV_RESULT_ACCEPTED` an error that
    /// quotes what the vehicle said meanwhile.
    pub fn command(
        &self,
        cmd: MavCmd,
        params: [f32; 7],
        timeout: Duration,
    ) -> Result<(), GcsError> {
        let since = self.status_text_count();
        match self.command_long(cmd, params, timeout)? {
            MavResult::MAV_RESULT_ACCEPTED => Ok(()),
            result => Err(GcsError::Refused {
                what: format!("{cmd:?}"),
                result,
                reason: self.reason_since(since),
            }),
        }
    }

    /// The `STATUSTEXT` lines since line `since`, waiting a little for one if none came yet.
    fn reason_since(&self, since: u64) -> Option<String> {
        let _ = self.wait_for("a reason", REASON_WAIT, |s| {
            (s.texts_seen > since).then_some(())
        });
        let texts = self.status_texts_since(since);
        (!texts.is_empty()).then(|| {
            texts
                .iter()
                .map(|t| t.text.as_str())
                .collect::<Vec<_>>()
                .join(" / ")
        })
    }

    /// Arm (`MAV_CMD_COMPONENT_ARM_DISARM` 1). A refusal quotes the vehicle's reason.
    pub fn arm(&self, timeout: Duration) -> Result<(), GcsError> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }

    /// Disarm (`MAV_CMD_COMPONENT_ARM_DISARM` 0); `force` (param2 21196) disarms even in flight,
    /// as an e-stop must.
    pub fn disarm(&self, force: bool, timeout: Duration) -> Result<(), GcsError> {
        let magic = if force { 21196.0 } else { 0.0 };
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, magic, 0.0, 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }

    /// Send the disarm command once without waiting for its answer (for an e-stop, which must
    /// not block; the caller stops the actuator feed as well).
    pub fn disarm_now(&self) -> Result<(), GcsError> {
        let Some(v) = self.vehicle() else {
            return Ok(());
        };
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 0.0,
            param2: 21196.0,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            target_system: v.system,
            target_component: v.component,
            ..COMMAND_LONG_DATA::DEFAULT
        }))
    }

    /// Select a mode with `MAV_CMD_DO_SET_MODE`: custom mode enabled, `main` and `sub` as the
    /// autopilot numbers them (PX4: main and sub mode; ArduPilot: the mode number, sub 0).
    pub fn set_mode(&self, main: u32, sub: u32, timeout: Duration) -> Result<(), GcsError> {
        let custom = f32::from(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits());
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [custom, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }

    /// Ask for message `id` every `period` (`MAV_CMD_SET_MESSAGE_INTERVAL`).
    pub fn set_message_interval(
        &self,
        id: u32,
        period: Duration,
        timeout: Duration,
    ) -> Result<(), GcsError> {
        let us = period.as_micros() as f32;
        self.command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
            timeout,
        )
    }
}

impl Drop for Gcs {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A NUL-padded MAVLink name or text (`param_id`, `STATUSTEXT.text`) as a string.
pub fn c_name(bytes: &[u8]) -> String {
    link::c_text(bytes)
}

/// MAVLink's attitude quaternion (w, x, y, z; body FRD into world NED) in the rig's convention
/// (body FLU into world NWU), with w ≥ 0.
pub fn quat_from_ned(q: [f32; 4]) -> [f32; 4] {
    let r = [q[0], q[1], -q[2], -q[3]];
    let n = r.iter().map(|v| v * v).sum::<f32>().sqrt();
    let sign = if r[0] < 0.0 { -1.0 } else { 1.0 };
    if n > 0.0 && n.is_finite() {
        r.map(|v| sign * v / n)
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// The rig's quaternion (body FLU into world NWU) as MAVLink's (body FRD into world NED).
pub fn quat_to_ned(q: [f32; 4]) -> [f32; 4] {
    // The map is its own inverse.
    quat_from_ned(q)
}

/// MAVLink's Euler angles (roll, pitch, yaw in rad, Z-Y-X about FRD/NED axes) as the rig's
/// quaternion.
pub fn quat_from_euler_ned(roll: f32, pitch: f32, yaw: f32) -> [f32; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    quat_from_ned([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])
}

#[cfg(test)]
mod tests {
    use super::link::c_text;
    use super::*;
    use mavlink::dialects::common::{
        ATTITUDE_QUATERNION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, PARAM_VALUE_DATA,
        STATUSTEXT_DATA,
    };
    use mavlink::{MavHeader, UdpConfig, UdpMode};
    use std::net::{TcpListener, UdpSocket};
    use std::sync::atomic::AtomicU32;

    /// How the test vehicle answers commands.
    #[derive(Clone, Copy, PartialEq)]
    enum Answers {
        /// Drops the first try, refuses the second with a reason, accepts from then on.
        DropRefuseAccept,
        /// Never answers.
        Silent,
    }

    /// What the test vehicle saw.
    #[derive(Default)]
    struct Seen {
        gcs_heartbeats: AtomicU32,
        commands: Mutex<Vec<(MavCmd, u8)>>,
    }

    /// A vehicle on a real socket: heartbeats as PX4 (system 1, component 1), sends a fixed
    /// attitude (NED yaw 90°: facing east), and answers as `answers` says. Runs until `stop`.
    fn vehicle(link: Link, answers: Answers, seen: Arc<Seen>, stop: Arc<AtomicBool>) {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let mut armed = false;
        let mut params: Vec<(String, f32, MavParamType)> = vec![
            ("MC_ROLL_P".into(), 6.5, MavParamType::MAV_PARAM_TYPE_REAL32),
            (
                "SYS_HITL".into(),
                f32::from_bits(0),
                MavParamType::MAV_PARAM_TYPE_INT32,
            ),
        ];
        let mut next = Instant::now();
        while !stop.load(Ordering::SeqCst) {
            if Instant::now() >= next {
                let base = if armed {
                    MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                } else {
                    MavModeFlag::empty()
                };
                let _ = link.send(
                    &header,
                    &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                        custom_mode: 0,
                        mavtype: MavType::MAV_TYPE_QUADROTOR,
                        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                        base_mode: base,
                        system_status: MavState::MAV_STATE_STANDBY,
                        mavlink_version: 3,
                    }),
                );
                let _ = link.send(
                    &header,
                    &MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                        q1: h,
                        q4: h,
                        rollspeed: 0.1,
                        pitchspeed: 0.2,
                        yawspeed: 0.3,
                        ..Default::default()
                    }),
                );
                next += Duration::from_millis(50);
            }
            let Ok((from, msg)) = link.recv() else {
                continue;
            };
            let reply = |m: MavMessage| {
                let _ = link.send(&header, &m);
            };
            match msg {
                MavMessage::HEARTBEAT(b) if b.mavtype == MavType::MAV_TYPE_GCS => {
                    assert_eq!(from.system_id, u32::from(GCS_SYSTEM_ID));
                    seen.gcs_heartbeats.fetch_add(1, Ordering::SeqCst);
                }
                MavMessage::COMMAND_LONG(c) => {
                    let mut cmds = seen.commands.lock().unwrap_or_else(|e| e.into_inner());
                    cmds.push((c.command, c.confirmation));
                    let tries = cmds.iter().filter(|(k, _)| *k == c.command).count();
                    let ack = |result| {
                        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                            command: c.command,
                            result,
                        })
                    };
                    match (answers, tries) {
                        (Answers::Silent, _) | (Answers::DropRefuseAccept, 1) => {}
                        (Answers::DropRefuseAccept, 2) => {
                            reply(MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                                severity: MavSeverity::MAV_SEVERITY_CRITICAL,
                                text: "Arming denied! test vehicle".into(),
                            }));
                            reply(ack(MavResult::MAV_RESULT_DENIED));
                        }
                        (Answers::DropRefuseAccept, _) => {
                            if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM {
                                armed = c.param1 > 0.5;
                            }
                            reply(ack(MavResult::MAV_RESULT_ACCEPTED));
                        }
                    }
                }
                MavMessage::PARAM_REQUEST_READ(r) => {
                    let name = c_text(&r.param_id[..]);
                    if let Some((n, v, t)) = params.iter().find(|p| p.0 == name) {
                        reply(param_value(n, *v, *t));
                    }
                }
                MavMessage::PARAM_SET(p) => {
                    let name = c_text(&p.param_id[..]);
                    if let Some(e) = params.iter_mut().find(|e| e.0 == name) {
                        e.1 = p.param_value;
                        reply(param_value(&e.0, e.1, e.2));
                    }
                }
                _ => {}
            }
        }
    }

    fn param_value(name: &str, value: f32, kind: MavParamType) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_count: 2,
            param_index: 0,
            param_id: name.into(),
            param_type: kind,
        })
    }

    struct Peer {
        stop: Arc<AtomicBool>,
        seen: Arc<Seen>,
        thread: Option<JoinHandle<()>>,
    }

    impl Drop for Peer {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    fn spawn(link: Link, answers: Answers) -> Peer {
        let stop = Arc::new(AtomicBool::new(false));
        let seen = Arc::new(Seen::default());
        let thread = {
            let (stop, seen) = (stop.clone(), seen.clone());
            thread::spawn(move || vehicle(link, answers, seen, stop))
        };
        Peer {
            stop,
            seen,
            thread: Some(thread),
        }
    }

    /// A vehicle listening on UDP and a GCS sending to it (`udpout:`), as to PX4's GCS port.
    fn udp_pair(answers: Answers) -> (Gcs, Peer) {
        let socket = UdpSocket::bind("127.0.0.1:0").expect("binding");
        let port = socket.local_addr().expect("address").port();
        let link = UdpConfig::from_socket(socket, UdpMode::Udpin)
            .expect("socket")
            .read_timeout(Duration::from_millis(20))
            .connect::<MavMessage>()
            .expect("vehicle link");
        let peer = spawn(link, answers);
        let gcs = Gcs::connect(&format!("udpout:127.0.0.1:{port}")).expect("GCS");
        (gcs, peer)
    }

    const T: Duration = Duration::from_secs(3);

    #[test]
    fn over_udp_the_gcs_finds_the_vehicle_and_reads_its_attitude_in_the_rigs_frame() {
        let (gcs, peer) = udp_pair(Answers::DropRefuseAccept);
        let v = gcs.wait_vehicle(T).expect("a heartbeat");
        assert_eq!((v.system, v.component), (1, 1));
        assert_eq!(v.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
        assert!(!v.armed());
        let a = gcs
            .wait_for("attitude", T, |s| s.attitude)
            .expect("an attitude");
        // Facing east in NED is yaw −90° about the rig's z up (x north, y west).
        let h = std::f32::consts::FRAC_1_SQRT_2;
        for (got, want) in a.q.iter().zip([h, 0.0, 0.0, -h]) {
            assert!((got - want).abs() < 1e-6, "{:?}", a.q);
        }
        assert_eq!(a.omega, [0.1, -0.2, -0.3]);
        // The GCS heartbeats; the vehicle learns its address from the first.
        assert!(peer.seen.gcs_heartbeats.load(Ordering::SeqCst) >= 1);
    }

    #[test]
    fn a_lost_command_is_sent_again_and_a_refusal_quotes_the_vehicles_reason() {
        let (gcs, peer) = udp_pair(Answers::DropRefuseAccept);
        let err = gcs.arm(T).expect_err("the second try is refused");
        match &err {
            GcsError::Refused { result, reason, .. } => {
                assert_eq!(*result, MavResult::MAV_RESULT_DENIED);
                assert_eq!(reason.as_deref(), Some("Arming denied! test vehicle"));
            }
            other => panic!("{other}"),
        }
        assert!(
            err.to_string().contains("Arming denied! test vehicle"),
            "{err}"
        );
        let tries: Vec<u8> = peer
            .seen
            .commands
            .lock()
            .expect("lock")
            .iter()
            .map(|c| c.1)
            .collect();
        assert_eq!(
            tries,
            [0, 1],
            "the first try unanswered, sent again as confirmation 1"
        );
        gcs.arm(T).expect("armed at the third");
        gcs.wait_heartbeat("armed", T, |v| v.armed())
            .expect("its heartbeat says armed");
        gcs.disarm(true, T).expect("disarmed");
        gcs.wait_heartbeat("disarmed", T, |v| !v.armed())
            .expect("its heartbeat says disarmed");
    }

    #[test]
    fn a_silent_vehicle_times_out_after_three_tries() {
        let (gcs, peer) = udp_pair(Answers::Silent);
        let started = Instant::now();
        let err = gcs
            .set_mode(1, 0, Duration::from_millis(600))
            .expect_err("no answer");
        assert!(matches!(err, GcsError::Timeout { .. }), "{err}");
        assert!(started.elapsed() < Duration::from_millis(900));
        let cmds = peer.seen.commands.lock().expect("lock").clone();
        assert_eq!(
            cmds,
            [0, 1, 2].map(|n| (MavCmd::MAV_CMD_DO_SET_MODE, n)),
            "three tries"
        );
    }

    #[test]
    fn parameters_are_read_and_set_in_px4s_encoding() {
        let (gcs, _peer) = udp_pair(Answers::DropRefuseAccept);
        let p = gcs.param_get("MC_ROLL_P", T).expect("read");
        assert_eq!(p.value, 6.5);
        gcs.param_set("MC_ROLL_P", 7.25, T).expect("set");
        assert_eq!(gcs.param_get("MC_ROLL_P", T).expect("read").value, 7.25);
        // An integer goes byte for byte to PX4: 1 is the bits of 1, not 1.0.
        gcs.param_set("SYS_HITL", 1.0, T).expect("set");
        let p = gcs.param_get("SYS_HITL", T).expect("read");
        assert_eq!((p.value, p.kind), (1.0, MavParamType::MAV_PARAM_TYPE_INT32));
        assert_eq!(encode_param_bits(1.0), 1);
        let err = gcs.param_get("NO_SUCH_PARAM", Duration::from_millis(300));
        assert!(matches!(err, Err(GcsError::Timeout { .. })));
        assert!(gcs.param_get("A_NAME_LONGER_THAN_16", T).is_err());
    }

    fn encode_param_bits(v: f64) -> u32 {
        param::encode_param(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            v,
            MavParamType::MAV_PARAM_TYPE_INT32,
        )
        .to_bits()
    }

    #[test]
    fn over_tcp_a_closed_vehicle_is_a_closed_link() {
        let listener = TcpListener::bind("127.0.0.1:0").expect("binding");
        let port = listener.local_addr().expect("address").port();
        let gcs = Gcs::connect(&format!("tcpout:127.0.0.1:{port}")).expect("GCS");
        let (stream, _) = listener.accept().expect("accepted");
        stream
            .set_read_timeout(Some(Duration::from_millis(20)))
            .expect("timeout");
        let link = mavlink::TcpConfig::from_stream(stream)
            .expect("stream")
            .connect::<MavMessage>()
            .expect("vehicle link");
        let peer = spawn(link, Answers::DropRefuseAccept);
        gcs.wait_vehicle(T).expect("a heartbeat over TCP");
        drop(peer);
        let err = gcs
            .wait_for("closing", T, |_| None::<()>)
            .expect_err("the link closes");
        assert!(matches!(err, GcsError::Closed(_)), "{err}");
        assert!(gcs.closed().is_some());
        assert!(matches!(gcs.arm(T), Err(GcsError::Closed(_))));
    }

    #[test]
    fn bad_addresses_are_refused_by_name() {
        for a in ["nonsense", "file:/tmp/x", "serial:/dev/null"] {
            let err = Gcs::connect(a).expect_err(a);
            assert!(
                matches!(err, GcsError::Address { .. }) && err.to_string().contains("allowed"),
                "{a}: {err}"
            );
        }
    }

    #[test]
    fn the_quaternion_maps_agree_with_the_euler_angles_axis_by_axis() {
        let r = 0.3_f32;
        // Right wing down (FRD roll +) is a positive turn about the rig's x forward.
        let q = quat_from_euler_ned(r, 0.0, 0.0);
        assert!((q[1] - (r / 2.0).sin()).abs() < 1e-6 && q[2] == 0.0 && q[3] == 0.0);
        // Nose up (FRD pitch +) is a negative turn about the rig's y left.
        let q = quat_from_euler_ned(0.0, r, 0.0);
        assert!((q[2] + (r / 2.0).sin()).abs() < 1e-6);
        // Clockwise seen from above (NED yaw +) is a negative turn about the rig's z up.
        let q = quat_from_euler_ned(0.0, 0.0, r);
        assert!((q[3] + (r / 2.0).sin()).abs() < 1e-6);
        // Both forms of the same attitude agree, and the map is its own inverse.
        let (a, b, c) = (0.2_f32, -0.4_f32, 2.5_f32);
        let e = quat_from_euler_ned(a, b, c);
        let back = quat_to_ned(e);
        let again = quat_from_ned(back);
        for i in 0..4 {
            assert!((e[i] - again[i]).abs() < 1e-6);
        }
        assert_eq!(quat_from_ned([0.0; 4]), [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(quat_from_ned([-1.0, 0.0, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0]);
    }
}
