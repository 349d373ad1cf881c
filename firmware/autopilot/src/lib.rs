//! Third-party flight stacks in the loop (Betaflight, PX4, ArduPilot): board programs that speak
//! the hilrig protocol to the rig and the stacks' own interfaces to them.
//!
//! - [`gcs`]: a small blocking MAVLink ground station (heartbeat, commands with retries and
//!   their acks, arming with the stack's reason when it refuses, modes, parameters, the
//!   attitude estimate, status text), used by both stacks' bridges.
//! - [`betaflight`]: stock Betaflight's SITL build over its simulator interface, in real time
//!   (`rig-server board-betaflight`, for `--board betaflight:ELF`).
//! - [`error`]: the Betaflight and ArduPilot bridges' error, with what the bridge was doing.
//! - [`ardupilot`]: ArduCopter SITL in lockstep over its JSON physics interface
//!   (`rig-server board-ardupilot`, for `--board ardupilot:PATH`).
//! - [`frames`]: the rig's body and world frames against the stacks', and their motor orders.
//! - [`px4`]: PX4 SITL in lockstep over its MAVLink simulator interface
//!   (`rig-server board-px4`, `--board px4:PATH`).

#![deny(unsafe_code)]

pub mod ardupilot;
pub mod betaflight;
pub mod error;
pub mod frames;
pub mod gcs;
pub mod px4;
