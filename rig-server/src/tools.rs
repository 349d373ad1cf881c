//! The rig's smaller subcommands: figures from archives, flashing and listing debug probes.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;

use rig_flash::{DEFAULT_CHIP, Phase, ProbeBackend, ProbeRs, ProbeSelector, Progress};

/// Draw the paper's Fig. 8-style panels (Euler angles, rates, torques) from trial archives.
#[derive(Args)]
pub struct FigureArgs {
    /// One MCAP file, or several to overlay.
    #[arg(required = true)]
    mcap: Vec<PathBuf>,
    /// Output image (.png or .svg).
    #[arg(long)]
    out: PathBuf,
    /// Label of each trial in an overlay (default: the file stems).
    #[arg(long)]
    label: Vec<String>,
    /// Title above the panels.
    #[arg(long)]
    title: Option<String>,
    /// Width, px.
    #[arg(long, default_value_t = 1000)]
    width: u32,
    /// Height, px.
    #[arg(long, default_value_t = 900)]
    height: u32,
}

/// Flash an image to a physical board through a debug probe: erase, program, verify, run.
#[derive(Args)]
pub struct FlashArgs {
    /// The ELF image (`cargo xtask firmware` builds firmware/stm32).
    image: PathBuf,
    /// Target chip, as probe-rs names it.
    #[arg(long, env = "HILRIG_CHIP", default_value = DEFAULT_CHIP)]
    chip: String,
    /// Which probe, VID:PID[:SERIAL] in hex, when several are attached.
    #[arg(long, env = "HILRIG_PROBE")]
    probe: Option<String>,
}

/// List the attached debug probes.
#[derive(Args)]
pub struct ProbesArgs {}

pub fn figure(args: FigureArgs) -> anyhow::Result<ExitCode> {
    let archives = args
        .mcap
        .iter()
        .map(|p| hilrig_archive::read_trial(p).with_context(|| format!("reading {}", p.display())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let labels = if args.label.is_empty() {
        args.mcap
            .iter()
            .map(|p| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
            .collect()
    } else {
        args.label.clone()
    };
    let options = hilrig_archive::FigureOptions {
        title: args.title.clone(),
        labels,
        ..hilrig_archive::FigureOptions::default()
    };
    let refs: Vec<&hilrig_archive::TrialArchive> = archives.iter().collect();
    hilrig_archive::render_overlay(
        &refs,
        hilrig_archive::FigureKind::Fig8,
        &options,
        &args.out,
        args.width,
        args.height,
    )
    .with_context(|| format!("drawing {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

pub fn flash(args: FlashArgs) -> anyhow::Result<ExitCode> {
    let selector: Option<ProbeSelector> = args.probe.as_deref().map(str::parse).transpose()?;
    let mut backend = ProbeRs;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:8} [{bar:40}] {bytes}/{total_bytes}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let used = rig_flash::flash(
        &mut backend,
        &args.chip,
        selector.as_ref(),
        &args.image,
        &mut |p| match p {
            Progress::Start(phase, total) => {
                bar.reset();
                bar.set_length(total.unwrap_or(0));
                bar.set_message(match phase {
                    Phase::Erase => "erase",
                    Phase::Program => "program",
                    Phase::Verify => "verify",
                });
            }
            Progress::Advance(_, n) => bar.inc(n),
            Progress::Done(_) => bar.finish(),
        },
    )?;
    eprintln!(
        "flashed {} to {} through {used}; verified, reset and running",
        args.image.display(),
        args.chip
    );
    Ok(ExitCode::SUCCESS)
}

pub fn probes(_args: ProbesArgs) -> anyhow::Result<ExitCode> {
    let probes = ProbeRs.list();
    if probes.is_empty() {
        eprintln!("no debug probes attached");
    }
    for p in probes {
        println!("{p}");
    }
    Ok(ExitCode::SUCCESS)
}
