//! `template-board`: the rig's virtual board with [`controller_template::QuatPd`] as the board's
//! own controller. The rig runs it as `--board exec:PATH` (its stdin and stdout are the link).

#![forbid(unsafe_code)]

use clap::Parser;

fn main() -> anyhow::Result<()> {
    firmware_virtual::run_with(
        firmware_virtual::Args::parse(),
        controller_template::QuatPd::default(),
    )?;
    Ok(())
}
