//! `firmware-virtual`: the virtual board as a program of its own.

#![forbid(unsafe_code)]

use clap::Parser;

fn main() -> anyhow::Result<()> {
    firmware_virtual::run(firmware_virtual::Args::parse())
}
