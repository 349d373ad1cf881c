//! `firmware-virtual`: the virtual board as a program of its own.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match firmware_virtual::run(firmware_virtual::Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("firmware-virtual: {e}");
            ExitCode::FAILURE
        }
    }
}
