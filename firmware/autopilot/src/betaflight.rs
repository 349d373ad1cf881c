//! Stock Betaflight in the loop: a board program that speaks the hilrig protocol to the rig and
//! Betaflight's simulator interface to its SITL build.
//!
//! `rig-server` runs it for `--board betaflight:ELF` (`rig-server board-betaflight --sitl ELF`),
//! on a raw pseudo-terminal like any `exec:` board. It provisions Betaflight's configuration in
//! a private directory, starts SITL, feeds it a still vehicle until its arming-disable flags
//! clear, and only then says `Hello`. See `docs/betaflight.md`.

pub mod bridge;
pub mod fdm;
pub mod msp;
pub mod sched;
pub mod sitl;
pub mod timing;

use std::io;
use std::os::fd::AsFd;
use std::path::PathBuf;

use crate::error::{Context, Result};
use clap::Parser;

/// Betaflight SITL as a hilrig board, on standard input and output.
#[derive(Debug, Clone, Parser)]
#[command(version, about)]
pub struct Args {
    /// Betaflight's SITL binary (`make TARGET=SITL`: obj/main/betaflight_SITL.elf).
    #[arg(long, value_name = "ELF")]
    pub sitl: PathBuf,
    /// One Betaflight CLI command (repeatable), after the rig's own and before `save`: the
    /// trial's `betaflight_cli` (e.g. `set p_roll = 60`).
    #[arg(long = "cli", value_name = "LINE")]
    pub cli: Vec<String>,
    /// The vehicle's frame: Betaflight's mixer (`QUADP` for plus, `QUADX` for x) and the
    /// motors' order.
    #[arg(long, value_enum, default_value_t = fdm::Frame::Plus)]
    pub frame: fdm::Frame,
}

/// Run the bridge on standard input and output until the link closes.
pub fn run(args: Args) -> Result<()> {
    let sitl = sitl::Sitl::start(&args.sitl, args.frame, &args.cli)?;
    eprintln!("betaflight: SITL running in {}", sitl.dir().display());
    // The descriptors themselves: Rust's stdout is line-buffered, frames have no newline.
    let input = std::fs::File::from(
        io::stdin()
            .as_fd()
            .try_clone_to_owned()
            .context("duplicating standard input")?,
    );
    let output = std::fs::File::from(
        io::stdout()
            .as_fd()
            .try_clone_to_owned()
            .context("duplicating standard output")?,
    );
    bridge::serve(sitl, input, output)
}
