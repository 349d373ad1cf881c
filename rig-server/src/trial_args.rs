//! `rig-server trial`'s arguments: the trial's settings (one definition, [`TrialConfig`]'s clap
//! form) and what only the command line has (files, output, the `--param` pairs).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use rig_core::config::TrialConfig;

use crate::read_vehicle;

#[derive(Args)]
pub struct TrialArgs {
    /// Trial configuration file (TOML); flags override it, field by field.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Directory for the MCAP file.
    #[arg(long, env = "HILRIG_OUT", default_value = "hilrig-data/trials")]
    pub out: PathBuf,
    /// Print the result as one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// The trial's settings: the same fields as the TOML file and the API's body.
    #[command(flatten)]
    pub trial: TrialConfig,
    /// Disturbance schedule file (TOML) instead of a preset.
    #[arg(long)]
    pub schedule: Option<PathBuf>,
    /// A parameter of the board's own controller (`--controller board`), by name:
    /// `--param omega_n=15`; repeat for more. On a hilrig board, a name it announces (unnamed
    /// ones get its defaults; one it does not have is an error that lists the ones it has); on
    /// a px4, mavlink or ardupilot board, the stack's own (`--param ATC_RAT_RLL_P=0.15`).
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_param)]
    pub params: Vec<(String, f64)>,
    /// The QEMU image (default: the one `cargo xtask firmware` builds).
    #[arg(long, env = "HILRIG_QEMU_ELF")]
    pub qemu_elf: Option<PathBuf>,
    /// A vehicle profile (TOML, as `rig-server calibrate` writes): sets the plant and the board.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
}

impl TrialArgs {
    pub fn to_config(&self) -> anyhow::Result<TrialConfig> {
        let base = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                TrialConfig::from_toml(&text)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
            }
            None => TrialConfig::default(),
        };
        let schedule = match &self.schedule {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                Some(toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?)
            }
            None => None,
        };
        let mut over = self.trial.clone();
        over.schedule = schedule;
        if let Some(p) = &self.vehicle {
            over.vehicle = Some(read_vehicle(p)?);
        }
        over.params = self.params.iter().cloned().collect();
        Ok(over.over(base))
    }
}

/// `NAME=VALUE` of `--param`.
fn parse_param(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?} is not NAME=VALUE"))?;
    let value: f64 = value
        .trim()
        .parse()
        .map_err(|_| format!("{:?} (of {}) is not a number", value.trim(), name.trim()))?;
    Ok((name.trim().to_string(), value))
}
