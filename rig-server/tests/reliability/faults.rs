//! A real-time trial's thread takes no page faults while it flies. Each one would wait on the
//! process's address-space lock, which any other thread mapping or unmapping memory holds, so
//! a fault is a way for the rest of the process to hold up a period (docs/reliability.md, "Page
//! faults and locked memory").

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::soak::proc_ticks;

/// A thread's state (field 3: `Z` once its process has exited) and its minor faults so far
/// (field 10), from its `/proc/PID/task/TID/stat`.
fn state_and_minor_faults(stat: &str) -> (&str, u64) {
    let state = stat
        .rsplit_once(')')
        .map_or("", |(_, rest)| rest.trim_start());
    (&state[..state.len().min(1)], proc_ticks(stat, 10, 1))
}

/// The fewest faults the main thread of process `pid` took in any `window` while the process
/// ran, sampled every 100 ms; `None` if it ran for less than one window.
fn fewest_faults_in_a_window(pid: u32, window: Duration) -> Option<u64> {
    let mut samples: Vec<(Instant, u64)> = Vec::new();
    while let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/stat")) {
        let (state, faults) = state_and_minor_faults(&stat);
        if state == "Z" {
            break;
        }
        samples.push((Instant::now(), faults));
        std::thread::sleep(Duration::from_millis(100));
    }
    samples
        .iter()
        .enumerate()
        .filter_map(|(i, (t0, f0))| {
            let (_, f1) = samples[i..].iter().find(|(t, _)| *t - *t0 >= window)?;
            Some(f1 - f0)
        })
        .min()
}

#[test]
fn a_real_time_trial_takes_no_page_faults_while_it_flies() {
    let out = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rig-server"))
        .args([
            "trial",
            "--board",
            "virtual",
            "--timing",
            "realtime",
            "--duration-s",
            "6",
        ])
        .args([
            "--controller",
            "clf-no-attenuation",
            "--scenario",
            "paper-exp1",
            "--out",
        ])
        .arg(out.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // `rig-server trial` flies on its main thread. Its setup (the board's process, the
    // handshake, the progress bar two seconds in) faults, and so does its end; somewhere in the
    // 6 s of flight there are 2 s without a fault. Sampled until the process has exited (it is
    // reaped after, so its /proc entry stays readable until then).
    let fewest = fewest_faults_in_a_window(child.id(), Duration::from_secs(2));
    let status = child.wait().unwrap();
    assert!(status.success(), "the trial did not complete: {status}");
    let fewest = fewest.expect("the trial ran for less than 2 s");
    // Before the per-period buffers were written ahead of the flight, every 2 s of flight took
    // ~8 faults: two buffers of 8 KB a second, one fault per new 4 KiB page.
    assert!(
        fewest <= 2,
        "the trial thread took at least {fewest} page faults in every 2 s of its flight"
    );
}
