//! Which board a trial flies against, as written (`virtual`, `qemu:ELF`, `exec:"PROGRAM ARGS"`,
//! `betaflight:ELF`, `px4:PX4_BIN`, `mavlink:LINK`, `ardupilot:ARDUCOPTER`, `serial:PATH@BAUD`,
//! `tcp:HOST:PORT`) and printed back.

use std::fmt;

use serde::Serialize;

use super::Timing;

/// Which board a trial flies against.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub enum BoardSpec {
    /// `firmware/virtual` spawned on a pseudo-terminal.
    Virtual,
    /// `firmware/core` in this process, behind an in-memory byte link.
    InProcess,
    /// The shipped STM32 image under QEMU.
    Qemu,
    /// Any STM32F405 image under QEMU (`qemu:ELF`): the user's own firmware.
    QemuElf {
        /// The image.
        elf: String,
    },
    /// Any program that speaks the protocol on its standard input and output (`exec:PATH ARGS`),
    /// which the rig connects to a raw pseudo-terminal: the user's own board program.
    Exec {
        /// The program (looked up on `PATH` when it has no `/`).
        program: String,
        /// Its arguments.
        args: Vec<String>,
    },
    /// Betaflight's SITL build (`betaflight:ELF`), behind the rig's bridge: stock Betaflight
    /// flying the plant in real time (docs/betaflight.md).
    Betaflight {
        /// The SITL binary.
        elf: String,
        /// The trial's Betaflight CLI lines (`betaflight_cli`), after the bridge's own.
        cli: Vec<String>,
        /// The vehicle's frame, which sets Betaflight's mixer (`vehicle.frame`).
        frame: plant_model::Frame,
    },
    /// PX4's SITL build (`px4:PATH`, the `px4` binary of a posix build), behind the rig's
    /// bridge: stock PX4 flying the plant in lockstep over its simulator interface
    /// (docs/px4.md).
    Px4 {
        /// The binary.
        bin: String,
        /// PX4 parameters by name, set before its modules start (the trial's `params`), each
        /// value as written back (`6.5`).
        params: Vec<(String, String)>,
        /// The vehicle's frame, which sets PX4's mixer (`vehicle.frame`).
        frame: plant_model::Frame,
    },
    /// A board running PX4 in HITL mode (`SYS_HITL` 1) on a MAVLink link
    /// (`mavlink:serial:PATH@BAUD` or `mavlink:tcp:HOST:PORT`), behind the PX4 bridge, in real
    /// time at the board's own rate (docs/px4.md).
    Mavlink {
        /// The link as written after `mavlink:` (`serial:/dev/ttyACM0@921600`, `tcp:HOST:PORT`).
        address: String,
        /// PX4 parameters by name, set over MAVLink before the trial (the trial's `params`).
        params: Vec<(String, String)>,
        /// The vehicle's frame (the board's airframe must mix for it).
        frame: plant_model::Frame,
    },
    /// ArduCopter's SITL build (`ardupilot:PATH`), behind the rig's bridge: stock ArduPilot
    /// flying the plant in lockstep over its JSON physics interface (docs/ardupilot.md).
    Ardupilot {
        /// The SITL binary (`arducopter`).
        bin: String,
        /// ArduPilot parameters by name, written after the bridge's own into SITL's defaults
        /// (the trial's `params`, and the older `ardupilot_params` lines before them).
        params: Vec<(String, String)>,
        /// The vehicle's frame, which sets ArduPilot's `FRAME_TYPE` (`vehicle.frame`).
        frame: plant_model::Frame,
    },
    /// A serial port.
    Serial {
        /// Device path.
        path: String,
        /// Baud rate.
        baud: u32,
    },
    /// A TCP endpoint.
    Tcp {
        /// `host:port`.
        addr: String,
    },
}

impl BoardSpec {
    /// Parse the `board` field.
    pub fn parse(s: &str) -> Result<Self, String> {
        let allowed = "allowed: virtual, in-process, qemu, qemu:ELF, exec:PROGRAM [ARGS...], \
                       betaflight:SITL_ELF, px4:PX4_BIN, mavlink:serial:PATH@BAUD, \
                       mavlink:tcp:HOST:PORT, ardupilot:ARDUCOPTER_SITL, serial:PATH[@BAUD], \
                       tcp:HOST:PORT";
        match s {
            "virtual" => Ok(Self::Virtual),
            "in-process" => Ok(Self::InProcess),
            "qemu" => Ok(Self::Qemu),
            _ => {
                if let Some(elf) = s.strip_prefix("qemu:") {
                    if elf.trim().is_empty() {
                        return Err(format!("{s:?} names no image; {allowed}"));
                    }
                    Ok(Self::QemuElf { elf: elf.into() })
                } else if let Some(board) = Self::parse_stack(s, allowed) {
                    board
                } else if let Some(command) = s.strip_prefix("exec:") {
                    let words = shlex::split(command).ok_or_else(|| {
                        format!("{s:?}: unbalanced quotes or a trailing backslash in the command")
                    })?;
                    let Some((program, args)) = words.split_first() else {
                        return Err(format!("{s:?} names no program; {allowed}"));
                    };
                    if words.iter().any(|w| w.contains('\0')) {
                        return Err(format!("{s:?}: a NUL byte in the command"));
                    }
                    Ok(Self::Exec {
                        program: program.clone(),
                        args: args.to_vec(),
                    })
                } else if let Some(rest) = s.strip_prefix("serial:") {
                    let (path, baud) = match rest.rsplit_once('@') {
                        Some((p, b)) => (
                            p,
                            b.parse::<u32>()
                                .map_err(|_| format!("baud rate {b:?} is not a number"))?,
                        ),
                        None => (rest, 921_600),
                    };
                    if path.is_empty() {
                        return Err(format!("{s:?} names no device; {allowed}"));
                    }
                    Ok(Self::Serial {
                        path: path.into(),
                        baud,
                    })
                } else if let Some(addr) = s.strip_prefix("tcp:") {
                    match addr.rsplit_once(':') {
                        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {
                            Ok(Self::Tcp { addr: addr.into() })
                        }
                        _ => Err(format!("{s:?} is not tcp:HOST:PORT")),
                    }
                } else {
                    Err(format!("unknown board {s:?}; {allowed}"))
                }
            }
        }
    }

    /// The flight stacks' boards (`betaflight:`, `mavlink:`, `px4:`, `ardupilot:`), or `None`
    /// when `s` names none of them.
    fn parse_stack(s: &str, allowed: &str) -> Option<Result<Self, String>> {
        let board = if let Some(elf) = s.strip_prefix("betaflight:") {
            if elf.trim().is_empty() {
                return Some(Err(format!("{s:?} names no SITL binary; {allowed}")));
            }
            Ok(Self::Betaflight {
                elf: elf.into(),
                cli: Vec::new(),
                frame: plant_model::Frame::Plus,
            })
        } else if let Some(rest) = s.strip_prefix("mavlink:") {
            match Self::parse(rest) {
                Ok(Self::Serial { path, baud }) => Ok(Self::Mavlink {
                    address: format!("serial:{path}@{baud}"),
                    params: Vec::new(),
                    frame: plant_model::Frame::Plus,
                }),
                Ok(Self::Tcp { addr }) => Ok(Self::Mavlink {
                    address: format!("tcp:{addr}"),
                    params: Vec::new(),
                    frame: plant_model::Frame::Plus,
                }),
                _ => Err(format!(
                    "{s:?}: a MAVLink board is mavlink:serial:PATH@BAUD or \
                     mavlink:tcp:HOST:PORT"
                )),
            }
        } else if let Some(bin) = s.strip_prefix("px4:") {
            if bin.trim().is_empty() {
                return Some(Err(format!("{s:?} names no PX4 binary; {allowed}")));
            }
            Ok(Self::Px4 {
                bin: bin.into(),
                params: Vec::new(),
                frame: plant_model::Frame::Plus,
            })
        } else if let Some(bin) = s.strip_prefix("ardupilot:") {
            if bin.trim().is_empty() {
                return Some(Err(format!("{s:?} names no SITL binary; {allowed}")));
            }
            Ok(Self::Ardupilot {
                bin: bin.into(),
                params: Vec::new(),
                frame: plant_model::Frame::Plus,
            })
        } else {
            return None;
        };
        Some(board)
    }

    /// Whether the board's clock is ours to pace (lockstep is exact).
    pub fn default_timing(&self) -> Timing {
        match self {
            Self::Virtual
            | Self::InProcess
            | Self::Qemu
            | Self::QemuElf { .. }
            | Self::Exec { .. }
            | Self::Px4 { .. }
            | Self::Ardupilot { .. } => Timing::Lockstep,
            Self::Serial { .. }
            | Self::Tcp { .. }
            | Self::Betaflight { .. }
            | Self::Mavlink { .. } => Timing::RealTime,
        }
    }
}

impl fmt::Display for BoardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Virtual => write!(f, "virtual"),
            Self::InProcess => write!(f, "in-process"),
            Self::Qemu => write!(f, "qemu"),
            Self::QemuElf { elf } => write!(f, "qemu:{elf}"),
            Self::Exec { program, args } => {
                // Quoted so that the text parses back to the same words.
                let words =
                    std::iter::once(program.as_str()).chain(args.iter().map(String::as_str));
                match shlex::try_join(words) {
                    Ok(line) => write!(f, "exec:{line}"),
                    Err(_) => write!(f, "exec:{program} {}", args.join(" ")),
                }
            }
            Self::Betaflight { elf, .. } => write!(f, "betaflight:{elf}"),
            Self::Px4 { bin, .. } => write!(f, "px4:{bin}"),
            Self::Mavlink { address, .. } => write!(f, "mavlink:{address}"),
            Self::Ardupilot { bin, .. } => write!(f, "ardupilot:{bin}"),
            Self::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
            Self::Tcp { addr } => write!(f, "tcp:{addr}"),
        }
    }
}
