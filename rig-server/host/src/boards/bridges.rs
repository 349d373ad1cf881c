//! The flight stacks' bridges as board programs: `rig-server board-betaflight`,
//! `board-px4` and `board-ardupilot`, each of which says `Hello` only once its stack would arm.

use std::time::Duration;

use super::{BoardOptions, OpenBoard, Wire, spawn_program};
use crate::error::{Doing, HostError, Result};

/// How long Betaflight SITL may take from start until it would arm: provisioning, its boot
/// grace time (~4 s) and the rest of its arming checks.
const BETAFLIGHT_READY: Duration = Duration::from_secs(45);

/// How long PX4 SITL may take from start until it would arm: provisioning, its start-up
/// script, its estimator settling (the bridge's own bounds are 30 s and 40 s).
const PX4_READY: Duration = Duration::from_secs(80);

/// How long ArduCopter SITL may take from start until its pre-arm checks pass (in lockstep
/// SITL's clock runs as fast as it computes; its EKF and gyro calibration take some seconds of
/// it), with the bridge's own allowance of 120 s inside it.
const ARDUPILOT_READY: Duration = Duration::from_secs(150);

/// `--frame=plus|x`, as every bridge takes it.
fn frame_arg(frame: plant_model::Frame) -> String {
    let frame = match frame {
        plant_model::Frame::Plus => "plus",
        plant_model::Frame::X => "x",
    };
    format!("--frame={frame}")
}

/// Start the rig's own binary as bridge `args` on a pty and wait up to `ready` for its `Hello`
/// (the trial's own handshake then finds the stack ready); `stack` names it in errors.
fn open_bridge(
    stack: &str,
    args: &[String],
    ready: Duration,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let rig = opts.rig_binary.display().to_string();
    let mut board = spawn_program(&rig, args, Wire::Pty, opts.realtime_board)
        .doing_with(|| format!("starting the {stack} bridge"))?;
    let hello = rig_core::session::Session::new(board.link.as_mut()).handshake(ready);
    match hello {
        Ok(_) => Ok(board),
        Err(e) => {
            let note = board
                .exit_note(Duration::from_millis(500))
                .unwrap_or_else(|| format!("no Hello within {} s ({e})", ready.as_secs()));
            Err(HostError::Failed(format!(
                "{}: {note}",
                stack.to_ascii_lowercase()
            )))
        }
    }
}

/// The Betaflight bridge, flying `elf` with the trial's CLI lines.
pub(super) fn open_betaflight(
    elf: &str,
    cli: &[String],
    frame: plant_model::Frame,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let mut args = vec![
        "board-betaflight".to_string(),
        "--sitl".to_string(),
        elf.to_string(),
        frame_arg(frame),
    ];
    // `--cli=LINE`: a line that starts with '-' stays a value.
    args.extend(cli.iter().map(|l| format!("--cli={l}")));
    open_bridge("Betaflight", &args, BETAFLIGHT_READY, opts)
}

/// The ArduPilot bridge, flying ArduCopter SITL `bin` with the trial's parameters.
pub(super) fn open_ardupilot(
    bin: &str,
    params: &[(String, String)],
    frame: plant_model::Frame,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let mut args = vec![
        "board-ardupilot".to_string(),
        "--sitl".to_string(),
        bin.to_string(),
        frame_arg(frame),
    ];
    args.extend(params.iter().map(|(n, v)| format!("--param={n}={v}")));
    open_bridge("ArduPilot", &args, ARDUPILOT_READY, opts)
}

/// The PX4 bridge, flying PX4 SITL `bin`.
pub(super) fn open_px4(
    bin: &str,
    params: &[(String, String)],
    frame: plant_model::Frame,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    open_px4_bridge(&["--sitl".into(), bin.into()], params, frame, opts)
}

/// The PX4 bridge on a board in HITL mode: `serial:PATH@BAUD` or `tcp:HOST:PORT`, in the
/// MAVLink crate's words for the bridge.
pub(super) fn open_mavlink(
    address: &str,
    params: &[(String, String)],
    frame: plant_model::Frame,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let link = match (
        address.strip_prefix("serial:"),
        address.strip_prefix("tcp:"),
    ) {
        (Some(serial), _) => match serial.rsplit_once('@') {
            Some((path, baud)) => format!("serial:{path}:{baud}"),
            None => format!("serial:{serial}:921600"),
        },
        (None, Some(tcp)) => format!("tcpout:{tcp}"),
        (None, None) => return Err(HostError::Failed(format!("mavlink:{address}: no link"))),
    };
    open_px4_bridge(&["--hitl".into(), link], params, frame, opts)
}

fn open_px4_bridge(
    how: &[String],
    params: &[(String, String)],
    frame: plant_model::Frame,
    opts: &BoardOptions,
) -> Result<OpenBoard> {
    let mut args = vec!["board-px4".to_string()];
    args.extend(how.iter().cloned());
    args.push(frame_arg(frame));
    args.extend(params.iter().map(|(n, v)| format!("--param={n}={v}")));
    open_bridge("PX4", &args, PX4_READY, opts)
}
