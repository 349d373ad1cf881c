//! The hilrig host adapters: what a trial runs on.
//!
//! - [`link`]: serial ports (and ptys), TCP, pipes — the [`rig_core::link::Link`]s to boards
//!   outside this process.
//! - [`boards`]: opening a board and starting what stands behind it (the virtual board, an
//!   `exec:` program, QEMU with an STM32 image, Betaflight SITL behind its bridge).
//! - [`qemu`]: the QEMU board; [`affinity`]: the host tuning of a trial (CPU pinning, idle
//!   polling, IRQ affinity); [`pacing`]: real-time scheduling priority and the real-time flag.
//! - [`trial`]: one trial end to end, archived to MCAP.

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod affinity;
pub mod boards;
pub mod error;
pub mod link;
pub mod pacing;
pub mod qemu;
pub mod trial;
