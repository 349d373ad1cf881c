//! How fast the rig flies trials, in one run so the ratios are honest on a noisy machine:
//! lockstep against the virtual board on its pipes (free, pinned with its board to one CPU, and
//! with both ends' spin against none, alternated), against a board program on a pty (`exec:`, the path a serial port takes), lockstep in
//! process with and without the MCAP archive, real time at 1 kHz against the virtual board and
//! against the same program on a pty (lateness, misses), and the QEMU board when its image is
//! built: USART1 buffered against byte by byte (the path before the buffer), alternated, in
//! lockstep and as a 3.5 s trial timed with its start-up. Beside them, the floor a pty sets: a
//! bare ping-pong of one `Imu` frame's bytes out and one `Actuators` frame's bytes back, both
//! ends blocked in `read`, nothing else — no lockstep trial over a pty can beat it. Every row runs under the host
//! tuning its trial gets (`rig_host::affinity`). Prints a table and writes
//! `bench/trial_speed.json` at the repository root.
//!
//! `cargo bench -p hilrig-server --bench trial_speed` (all rows, writes the JSON);
//! `cargo bench -p hilrig-server --bench trial_speed -- pty` (only rows whose name has "pty").

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::Instant;

use rig_core::config::{TrialConfig, TrialSpec};
use rig_core::engine::{NullSink, TrialControl, TrialReport, run_trial};
use rig_core::link::InProcessLink;
use rig_host::boards::{self, BoardOptions};

fn spec(board: &str, timing: Option<&str>, duration_s: f64) -> TrialSpec {
    TrialConfig {
        board: Some(board.into()),
        controller: Some("clf".into()),
        scenario: Some("paper-exp1".into()),
        sensors: Some(rig_core::config::Sensors::Realistic),
        timing: timing.map(|t| t.parse().expect("a timing")),
        duration_s: Some(duration_s),
        ..TrialConfig::default()
    }
    .check()
    .expect("bench config")
}

fn options() -> BoardOptions {
    BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"))
}

/// The highest-numbered CPU, the one pinned rows use.
fn last_cpu() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from) - 1
}

/// `spec` with the virtual board's program started as an `exec:` board: on a pty the rig makes,
/// where the built-in virtual board has pipes.
fn on_a_pty(mut spec: TrialSpec) -> TrialSpec {
    spec.board = rig_core::config::BoardSpec::Exec {
        program: env!("CARGO_BIN_EXE_rig-server").into(),
        args: vec!["board-virtual".into()],
    };
    spec
}

/// A trial as `trial::run` flies it (host tuning included), without the archive.
fn over_board(spec: &TrialSpec, opts: &BoardOptions) -> anyhow::Result<TrialReport> {
    let tuning = rig_host::affinity::tune(spec);
    for note in &tuning.notes {
        eprintln!("  {}: {note}", spec.board);
    }
    let mut board = boards::open(&spec.board, opts)?;
    Ok(run_trial(
        spec,
        board.link.as_mut(),
        &TrialControl::default(),
        &mut NullSink,
    ))
}

/// A trial against the virtual board started as before `exec:` boards: it opens the pty itself
/// (`board-virtual --pty`, holding the master) and the rig opens the slave it names.
fn over_own_pty(spec: &TrialSpec) -> anyhow::Result<TrialReport> {
    use std::io::BufRead;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args(["board-virtual", "--pty"])
        .stdout(std::process::Stdio::piped())
        .spawn()?;
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().expect("piped stdout")).read_line(&mut line)?;
    let path = line
        .trim()
        .strip_prefix("PTY ")
        .ok_or_else(|| anyhow::anyhow!("the virtual board said {line:?}"))?;
    let mut link = rig_host::link::SerialLink::open(path, 921_600)?;
    let tuning = rig_host::affinity::tune(spec);
    for note in &tuning.notes {
        eprintln!("  own pty: {note}");
    }
    let r = run_trial(spec, &mut link, &TrialControl::default(), &mut NullSink);
    drop(link);
    let _ = child.wait();
    Ok(r)
}

/// A QEMU trial under `-icount shift=0` (`opts`), archived: the image's `cycles` of the armed
/// periods are guest instructions. Prints and returns their p50 and max.
fn icount_instructions(
    spec: &TrialSpec,
    id: &str,
    what: &str,
    dir: &std::path::Path,
    opts: &BoardOptions,
) -> anyhow::Result<Option<serde_json::Value>> {
    let out = rig_host::trial::run(spec, id, dir, opts, &TrialControl::default(), None)?;
    let c = hilrig_archive::read_trial(&out.mcap)?.armed_step_cycles();
    let (Some(mid), Some(max)) = (c.get(c.len() / 2), c.last()) else {
        return Ok(None);
    };
    println!(
        "{what}: {mid} instructions (p50), {max} max, over {} periods",
        c.len()
    );
    Ok(Some(
        serde_json::json!({"p50": mid, "max": max, "periods": c.len()}),
    ))
}

/// Round trips per second over a raw pty, as 1 kHz periods: `out` bytes from the master to a
/// thread that answers each with `back` bytes on the slave. Both ends block in `read`, as the rig
/// and the virtual board do.
fn pty_floor(round_trips: u64, out: usize, back: usize) -> anyhow::Result<TrialReport> {
    // The virtual board's own pty, raw at both ends.
    let pty = firmware_virtual::pty::Pty::open()?;
    let mut slave = firmware_virtual::pty::open_tty(pty.slave_path())?;
    let (mut from_slave, mut to_slave, _slave_held) = pty.into_parts()?;
    let answer = std::thread::spawn(move || -> std::io::Result<()> {
        let (mut got, mut buf) = (vec![0u8; out], vec![0u8; back]);
        for _ in 0..round_trips {
            slave.read_exact(&mut got)?;
            slave.write_all(&buf)?;
            buf[0] = buf[0].wrapping_add(1);
        }
        Ok(())
    });
    let (frame, mut reply) = (vec![0x55u8; out], vec![0u8; back]);
    let mut rtt = Vec::with_capacity(round_trips as usize);
    let start = Instant::now();
    for _ in 0..round_trips {
        let t = Instant::now();
        to_slave.write_all(&frame)?;
        from_slave.read_exact(&mut reply)?;
        rtt.push(t.elapsed().as_secs_f64() * 1e6);
    }
    let wall = start.elapsed().as_secs_f64();
    answer.join().expect("answering thread")?;
    rtt.sort_by(f64::total_cmp);
    let pct = |q: f64| rtt.get(((rtt.len() as f64 - 1.0) * q) as usize).copied();
    Ok(TrialReport {
        periods: round_trips,
        wall_s: wall,
        realtime_factor: round_trips as f64 / 1000.0 / wall,
        rtt_us_p50: pct(0.5),
        rtt_us_p99: pct(0.99),
        lateness_us_p50: Some(0.0),
        lateness_us_p99: Some(0.0),
        lateness_us_max: Some(0.0),
        ..TrialReport::empty(&spec("in-process", None, 1.0))
    })
}

/// The median of `v`.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The rig's image under QEMU with USART1 buffered (the default) against byte by byte (the path
/// before the buffer), alternated three times so that a noisy neighbour hits both alike: a
/// 5 s lockstep trial each (rows), and a 3.5 s trial as the CLI flies it — QEMU started, the
/// handshake, every period archived — timed from before the board is opened to the archive
/// closed (× real time including start-up). Returns the medians and their ratios.
fn qemu_rows(
    opts: &BoardOptions,
    dir: &std::path::Path,
    rows: &mut Vec<(String, TrialReport)>,
) -> anyhow::Result<serde_json::Value> {
    use rig_host::qemu::UsartRx;
    let (mut lockstep, mut cli) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
    for run in 1..=3 {
        for (i, (rx, what)) in [
            (
                UsartRx::Direct,
                "USART1 byte by byte (the path before the buffer)",
            ),
            (UsartRx::Buffered, "USART1 buffered"),
        ]
        .into_iter()
        .enumerate()
        {
            let o = BoardOptions {
                qemu_usart_rx: rx,
                ..opts.clone()
            };
            let r = over_board(&spec("qemu", None, 5.0), &o)?;
            lockstep[i].push(r.realtime_factor);
            rows.push((
                format!("lockstep, STM32 image under QEMU, {what}, run {run}"),
                r,
            ));
            let s = spec("qemu", None, 3.5);
            let t = Instant::now();
            let out = rig_host::trial::run(
                &s,
                &format!("bench-qemu-cli-{i}-{run}"),
                dir,
                &o,
                &TrialControl::default(),
                None,
            )?;
            let factor = 3.5 / t.elapsed().as_secs_f64();
            println!(
                "QEMU, {what}, run {run}: 3.5 s trial as the CLI flies it, {factor:.2}× real \
                 time including start-up ({:?})",
                out.report.status
            );
            cli[i].push(factor);
        }
    }
    let [direct, buffered] = lockstep.map(median);
    let [cli_direct, cli_buffered] = cli.map(median);
    println!(
        "QEMU lockstep, median × real time of 3 alternated runs: byte by byte {direct:.2}, \
         buffered {buffered:.2} ({:.2}×); a 3.5 s trial including start-up: {cli_direct:.2} \
         against {cli_buffered:.2} ({:.2}×)",
        buffered / direct,
        cli_buffered / cli_direct
    );
    Ok(serde_json::json!({
        "lockstep_realtime_factor_median": {"direct": direct, "buffered": buffered},
        "lockstep_buffered_over_direct": buffered / direct,
        "trial_3_5_s_with_startup_realtime_factor_median":
            {"direct": cli_direct, "buffered": cli_buffered},
        "trial_with_startup_buffered_over_direct": cli_buffered / cli_direct,
    }))
}

fn main() -> anyhow::Result<()> {
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let wanted = |name: &str| filter.as_deref().is_none_or(|f| name.contains(f));
    let opts = options();
    let dir = tempfile::tempdir()?;
    let mut rows: Vec<(String, TrialReport)> = Vec::new();
    let mut exec_vs_own = None;
    let mut spin_vs_none = None;
    let mut qemu = None;

    let name = "lockstep, in process, no recording";
    if wanted(name) {
        let s = spec("in-process", None, 60.0);
        let mut link = InProcessLink::new(rig_core::link::in_process_info());
        rows.push((
            name.into(),
            run_trial(&s, &mut link, &TrialControl::default(), &mut NullSink),
        ));
    }

    let name = "lockstep, in process, MCAP + zstd";
    if wanted(name) {
        let s = spec("in-process", None, 30.0);
        let out = rig_host::trial::run(
            &s,
            "bench-mcap",
            dir.path(),
            &opts,
            &TrialControl::default(),
            None,
        )?;
        rows.push((name.into(), out.report));
    }

    let name = "pty floor: bare ping-pong, Imu bytes out, Actuators bytes back";
    if wanted(name) {
        // Wire sizes are fixed (protocol/tests/protocol/sizes.rs): 23 bytes out, 48 back. Under the host
        // tuning a default virtual-board trial gets (idle polling), so the ratio is fair.
        let _tuning = rig_host::affinity::tune(&spec("virtual", None, 1.0));
        rows.push((name.into(), pty_floor(20_000, 23, 48)?));
    }

    let name = "pty floor, pinned to one CPU with the kernel's unbound work";
    if wanted(name) {
        let mut s = spec("virtual", None, 1.0);
        s.pin_cpu = Some(last_cpu());
        let _tuning = rig_host::affinity::tune(&s);
        rows.push((name.into(), pty_floor(20_000, 23, 48)?));
    }

    let name = "lockstep, virtual board (pipes)";
    if wanted(name) {
        let s = spec("virtual", None, 20.0);
        rows.push((name.into(), over_board(&s, &opts)?));
    }

    // Both ends of the pipes spinning before they sleep (the default) against both sleeping
    // at once (the path before the spin), alternated three times; the ratio of the medians.
    let name = "lockstep, virtual board (pipes): spin vs no spin";
    if wanted(name) {
        let s = spec("virtual", None, 10.0);
        let still = BoardOptions {
            pipe_spin: std::time::Duration::ZERO,
            ..opts.clone()
        };
        let (mut spun, mut slept) = (Vec::new(), Vec::new());
        for run in 1..=3 {
            let r = over_board(&s, &still)?;
            slept.push(r.realtime_factor);
            rows.push((
                format!("lockstep, virtual board (pipes), no spin (the path before it), run {run}"),
                r,
            ));
            let r = over_board(&s, &opts)?;
            spun.push(r.realtime_factor);
            rows.push((
                format!(
                    "lockstep, virtual board (pipes), both ends spin {} µs, run {run}",
                    opts.pipe_spin.as_micros()
                ),
                r,
            ));
        }
        let ratio = median(spun) / median(slept);
        println!(
            "virtual board, spin / no spin, median × real time of 3 alternated runs each: {ratio:.3}"
        );
        spin_vs_none = Some(ratio);
    }

    let name = "lockstep, the virtual board's program on a pty (exec:)";
    if wanted(name) {
        let s = on_a_pty(spec("virtual", None, 20.0));
        rows.push((name.into(), over_board(&s, &opts)?));
    }

    // A board program on a pty the rig makes (`exec:`, how the virtual board runs now) against
    // the virtual board on a pty it opens itself (how it ran before `exec:`), alternated three
    // times so that a noisy neighbour hits both alike; the ratio of the medians is the figure.
    let name = "lockstep, board program (exec:) vs the board's own pty";
    if wanted(name) {
        let own = spec("virtual", None, 10.0);
        let exec = on_a_pty(own.clone());
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for run in 1..=3 {
            let r = over_own_pty(&own)?;
            a.push(r.realtime_factor);
            rows.push((format!("lockstep, virtual board on the pty it opens itself (board-virtual --pty, the path before exec:), run {run}"), r));
            let r = over_board(&exec, &opts)?;
            b.push(r.realtime_factor);
            rows.push((format!("lockstep, the virtual board as exec:PROGRAM board-virtual (pty made by the rig), run {run}"), r));
        }
        let ratio = median(b) / median(a);
        println!("exec: board / own pty, median × real time of 3 alternated runs each: {ratio:.3}");
        exec_vs_own = Some(ratio);
    }

    let name = "lockstep, virtual board (pipes), pinned to one CPU (pin_cpu)";
    if wanted(name) {
        let mut s = spec("virtual", None, 20.0);
        s.pin_cpu = Some(last_cpu());
        rows.push((name.into(), over_board(&s, &opts)?));
    }

    for (name, s) in [
        (
            "real time 1 kHz, virtual board (pipes)",
            spec("virtual", Some("realtime"), 10.0),
        ),
        (
            "real time 1 kHz, the virtual board's program as exec: (a pty, normal scheduling)",
            on_a_pty(spec("virtual", Some("realtime"), 10.0)),
        ),
    ] {
        if !wanted(name) {
            continue;
        }
        // On a thread of its own, as the CLI asks for SCHED_FIFO only for a real-time trial:
        // a FIFO main thread would also run the rows after this one.
        let o = opts.clone();
        let r = std::thread::spawn(move || {
            eprintln!("{}", rig_host::pacing::raise_to_realtime());
            over_board(&s, &o)
        })
        .join()
        .map_err(|_| anyhow::anyhow!("the real-time row panicked"))??;
        rows.push((name.into(), r));
    }

    let mut instructions = None;
    let name = "lockstep, STM32 image under QEMU";
    if wanted(name) && opts.qemu_elf.is_file() {
        qemu = Some(qemu_rows(&opts, dir.path(), &mut rows)?);
        // Under -icount shift=0 the image's cycle field counts guest instructions of
        // estimator + controller + mixer (firmware/stm32/README.md).
        let icount = BoardOptions {
            qemu_icount_shift: Some(0),
            ..opts.clone()
        };
        instructions = icount_instructions(
            &spec("qemu", None, 2.0),
            "bench-icount",
            "STM32 image, Madgwick + clf + mixer",
            dir.path(),
            &icount,
        )?;
    } else if wanted(name) {
        eprintln!(
            "QEMU row skipped: {} not built (cargo xtask firmware)",
            opts.qemu_elf.display()
        );
    }

    // The C SDK's example image under -icount shift=0: its `cycles` counts guest instructions
    // of the C control step, and in its measurement build (HILRIG_CYCLES_SDK=1) those of the
    // previous period's SDK calls: decoding, failsafe checks, encoding the answer.
    let mut c_instructions = serde_json::Map::new();
    let name = "C SDK image under QEMU -icount";
    if wanted(name) {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        let icount = BoardOptions {
            qemu_icount_shift: Some(0),
            ..opts.clone()
        };
        for (key, elf, what) in [
            (
                "c_control_step",
                "target/sdk-c/stm32f405/pd_board.elf",
                "C PD image, filter + PD law + mixer",
            ),
            (
                "c_sdk_per_period",
                "target/sdk-c/stm32f405-sdk-cycles/pd_board.elf",
                "C PD image, SDK calls per period (poll, reply, tx_take, outputs)",
            ),
        ] {
            let elf = root.join(elf);
            if !elf.is_file() {
                eprintln!(
                    "{what}: skipped, {} not built (cargo xtask sdk-c)",
                    elf.display()
                );
                continue;
            }
            let mut s = spec("qemu", None, 2.0);
            s.board = rig_core::config::BoardSpec::QemuElf {
                elf: elf.display().to_string(),
            };
            s.controller = protocol::ControllerKind::Board;
            if let Some(v) =
                icount_instructions(&s, &format!("bench-{key}"), what, dir.path(), &icount)?
            {
                c_instructions.insert(key.into(), v);
            }
        }
    }

    let Some(base) = rows.first().map(|(_, r)| r.realtime_factor) else {
        anyhow::bail!("no row matches {filter:?}");
    };
    println!(
        "| path | periods | × real time | ratio to in-process | rtt p50 µs | rtt p99 µs | lateness p50/p99/max µs | misses |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut json = Vec::new();
    for (name, r) in &rows {
        let f = |v: Option<f64>| v.map(|x| format!("{x:.0}")).unwrap_or_else(|| "–".into());
        println!(
            "| {name} | {} | {} | {:.3} | {} | {} | {}/{}/{} | {} |",
            r.periods,
            // Below 10× the fraction matters (QEMU runs near real time).
            if r.realtime_factor < 10.0 {
                format!("{:.2}", r.realtime_factor)
            } else {
                format!("{:.0}", r.realtime_factor)
            },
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
    if filter.is_some() {
        // A partial run is not a baseline: keep the committed results whole.
        return Ok(());
    }
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bench");
    std::fs::create_dir_all(&out)?;
    let doc = serde_json::json!({"paths": json, "stm32_instructions_per_step": instructions,
        "exec_over_own_pty_median_ratio": exec_vs_own, "qemu_usart_rx": qemu,
        "virtual_pipe_spin_over_none_median_ratio": spin_vs_none,
        "c_sdk_image_instructions": c_instructions});
    std::fs::write(
        out.join("trial_speed.json"),
        serde_json::to_string_pretty(&doc)?,
    )?;
    Ok(())
}
