//! How fast the rig flies trials, in one run so the ratios are honest on a noisy machine:
//! lockstep against the virtual board over a pty, lockstep in process with and without the MCAP
//! archive, real time at 1 kHz against the virtual board (lateness), and the QEMU board when its
//! image is built. Prints a table and writes `bench/trial_speed.json` at the repository root.
//!
//! `cargo bench -p rig-server --bench trial_speed`

use std::path::PathBuf;

use rig_server::boards::{self, BoardOptions};
use rig_server::config::{TrialConfig, TrialSpec};
use rig_server::engine::{NullSink, TrialControl, TrialReport, run_trial};
use rig_server::link::InProcessLink;

fn spec(board: &str, timing: Option<&str>, duration_s: f64) -> TrialSpec {
    TrialConfig {
        board: Some(board.into()),
        controller: Some("clf".into()),
        scenario: Some("paper-exp1".into()),
        sensors: Some("realistic".into()),
        timing: timing.map(str::to_string),
        duration_s: Some(duration_s),
        ..TrialConfig::default()
    }
    .check()
    .expect("bench config")
}

fn options() -> BoardOptions {
    BoardOptions {
        virtual_board: vec![
            env!("CARGO_BIN_EXE_rig-server").into(),
            "board-virtual".into(),
        ],
        ..BoardOptions::default()
    }
}

fn over_board(spec: &TrialSpec, opts: &BoardOptions) -> anyhow::Result<TrialReport> {
    let mut board = boards::open(&spec.board, opts)?;
    Ok(run_trial(
        spec,
        board.link.as_mut(),
        &TrialControl::default(),
        &mut NullSink,
    ))
}

fn main() -> anyhow::Result<()> {
    let opts = options();
    let dir = tempfile::tempdir()?;
    let mut rows: Vec<(String, TrialReport)> = Vec::new();

    let s = spec("in-process", None, 60.0);
    let mut link = InProcessLink::new(boards::in_process_info());
    rows.push((
        "lockstep, in process, no recording".into(),
        run_trial(&s, &mut link, &TrialControl::default(), &mut NullSink),
    ));

    let s = spec("in-process", None, 30.0);
    let out = rig_server::trial::run(
        &s,
        "bench-mcap",
        dir.path(),
        &opts,
        &TrialControl::default(),
        None,
    )?;
    rows.push(("lockstep, in process, MCAP + zstd".into(), out.report));

    let s = spec("virtual", None, 20.0);
    rows.push((
        "lockstep, virtual board over a pty".into(),
        over_board(&s, &opts)?,
    ));

    eprintln!("{}", rig_server::pacing::try_realtime_priority());
    let s = spec("virtual", Some("realtime"), 10.0);
    rows.push((
        "real time 1 kHz, virtual board over a pty".into(),
        over_board(&s, &opts)?,
    ));

    let mut instructions = None;
    if opts.qemu_elf.is_file() {
        let s = spec("qemu", None, 5.0);
        rows.push((
            "lockstep, STM32 image under QEMU".into(),
            over_board(&s, &opts)?,
        ));
        // Under -icount shift=0 the image's cycle field counts guest instructions of
        // estimator + controller + mixer (firmware/stm32/README.md).
        let icount = BoardOptions {
            qemu_icount_shift: Some(0),
            ..opts.clone()
        };
        let s = spec("qemu", None, 2.0);
        let out = rig_server::trial::run(
            &s,
            "bench-icount",
            dir.path(),
            &icount,
            &TrialControl::default(),
            None,
        )?;
        let archive = hilrig_archive::read_trial(&out.mcap)?;
        let mut c: Vec<u16> = archive
            .periods
            .iter()
            .filter_map(|p| p.actuators.as_ref())
            .filter(|a| a.armed)
            .map(|a| a.cycles)
            .collect();
        c.sort_unstable();
        if let (Some(mid), Some(max)) = (c.get(c.len() / 2), c.last()) {
            println!(
                "STM32 image, Madgwick + clf + mixer: {mid} instructions per step (p50), {max} max, over {} periods",
                c.len()
            );
            instructions = Some(serde_json::json!({"p50": mid, "max": max, "periods": c.len()}));
        }
    } else {
        eprintln!(
            "QEMU row skipped: {} not built (cargo xtask firmware)",
            opts.qemu_elf.display()
        );
    }

    let base = rows[0].1.realtime_factor;
    println!(
        "| path | periods | × real time | ratio to in-process | rtt p50 µs | rtt p99 µs | lateness p50/p99/max µs | misses |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut json = Vec::new();
    for (name, r) in &rows {
        let f = |v: Option<f64>| v.map(|x| format!("{x:.0}")).unwrap_or_else(|| "–".into());
        println!(
            "| {name} | {} | {:.0} | {:.3} | {} | {} | {}/{}/{} | {} |",
            r.periods,
            r.realtime_factor,
            r.realtime_factor / base,
            f(r.rtt_us_p50),
            f(r.rtt_us_p99),
            f(r.lateness_us_p50),
            f(r.lateness_us_p99),
            f(r.lateness_us_max),
            r.deadline_misses
        );
        json.push(serde_json::json!({
            "path": name, "periods": r.periods, "realtime_factor": r.realtime_factor,
            "ratio_to_in_process": r.realtime_factor / base, "rtt_us_p50": r.rtt_us_p50,
            "rtt_us_p99": r.rtt_us_p99, "lateness_us_p50": r.lateness_us_p50,
            "lateness_us_p99": r.lateness_us_p99, "lateness_us_max": r.lateness_us_max,
            "deadline_misses": r.deadline_misses, "status": r.status,
        }));
    }
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bench");
    std::fs::create_dir_all(&out)?;
    let doc = serde_json::json!({"paths": json, "stm32_instructions_per_step": instructions});
    std::fs::write(
        out.join("trial_speed.json"),
        serde_json::to_string_pretty(&doc)?,
    )?;
    Ok(())
}
