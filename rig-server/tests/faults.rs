//! Link faults, as a user at the bench meets them: a serial port that vanishes, corrupted frames,
//! a board that stops answering. Every trial must end with a readable archive and nothing hung.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use std::time::Duration;

use hilrig_archive::{EventRecord, PeriodRecord, Recorder, TrialMetadata, read_trial};
use rig_core::config::{BoardSpec, LinkFaultsConfig, TrialConfig};
use rig_core::engine::{NullSink, TrialControl, TrialSink, TrialStatus, run_trial};
use rig_core::link::InProcessLink;
use rig_host::boards::{self, BoardOptions};
use rig_host::trial::ArchiveSink;

fn options() -> BoardOptions {
    BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"))
}

fn metadata(id: &str) -> TrialMetadata {
    TrialMetadata {
        trial_id: id.into(),
        rig_version: "test".into(),
        seed: 1,
        host: "test".into(),
        config_json: "{}".into(),
        hello_json: String::new(),
        extra: Default::default(),
    }
}

/// A sink that passes everything on and sends `signal` to `pid` when the trial has flown
/// `at_period` periods: the fault lands mid-trial however fast or slow the machine is.
struct SignalAt<S> {
    inner: S,
    pid: u32,
    signal: i32,
    at_period: u64,
    seen: u64,
}

impl<S: TrialSink> TrialSink for SignalAt<S> {
    fn wants_periods(&self) -> bool {
        true
    }
    fn period(&mut self, record: PeriodRecord) {
        self.seen += 1;
        if self.seen == self.at_period {
            // SAFETY: kill(2) with a pid we spawned; no memory is touched.
            unsafe {
                libc::kill(self.pid as i32, self.signal);
            }
        }
        self.inner.period(record);
    }
    fn event(&mut self, record: EventRecord) {
        self.inner.event(record);
    }
    fn failure(&self) -> Option<String> {
        self.inner.failure()
    }
}

fn fly_virtual_with(
    signal: i32,
    timing: &str,
    dir: &std::path::Path,
) -> (rig_core::engine::TrialReport, hilrig_archive::TrialArchive) {
    let spec = TrialConfig {
        board: Some("virtual".into()),
        controller: Some("clf-no-attenuation".into()),
        timing: Some(timing.parse().unwrap()),
        duration_s: Some(20.0),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let mut board = boards::open(&BoardSpec::Virtual, &options()).unwrap();
    let pid = board.pid().expect("the rig started the virtual board");
    let path = dir.join(format!("fault-{signal}.mcap"));
    let recorder = Recorder::create(&path, &metadata("fault")).unwrap();
    let mut sink = SignalAt {
        inner: ArchiveSink {
            recorder: recorder.handle(),
            live: None,
            error: None,
        },
        pid,
        signal,
        at_period: 600,
        seen: 0,
    };
    let report = run_trial(
        &spec,
        board.link.as_mut(),
        &TrialControl::default(),
        &mut sink,
    );
    if signal == libc::SIGSTOP {
        // SAFETY: as above.
        unsafe {
            libc::kill(pid as i32, libc::SIGKILL);
        }
    }
    recorder.finish().unwrap();
    drop(board);
    (report, read_trial(&path).unwrap())
}

#[test]
fn a_vanished_port_aborts_the_trial_keeps_its_data_and_the_next_trial_runs() {
    let dir = tempfile::tempdir().unwrap();
    // Real time, so the trial is surely running when the board's process dies and its pty closes.
    let (report, archive) = fly_virtual_with(libc::SIGKILL, "realtime", dir.path());
    assert_eq!(report.status, TrialStatus::Aborted, "{report:?}");
    let reason = report.abort_reason.unwrap();
    assert!(reason.contains("link lost"), "{reason}");
    assert!(
        report.periods > 100 && report.periods < 20_000,
        "{}",
        report.periods
    );
    assert!(!archive.truncated, "finished archive has its footer");
    assert_eq!(
        archive.periods.len() as u64,
        report.periods,
        "every flown period archived"
    );
    assert!(
        archive
            .events
            .iter()
            .any(|e| e.kind == "abort" && e.detail.contains("link lost"))
    );

    let spec = TrialConfig {
        board: Some("virtual".into()),
        duration_s: Some(0.5),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let next = rig_host::trial::run(
        &spec,
        "next",
        dir.path(),
        &options(),
        &TrialControl::default(),
        None,
    )
    .unwrap();
    assert_eq!(
        next.report.status,
        TrialStatus::Completed,
        "{:?}",
        next.report
    );
}

#[test]
fn a_silent_board_is_a_failsafe_and_an_abort_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let started = std::time::Instant::now();
    let (report, archive) = fly_virtual_with(libc::SIGSTOP, "lockstep", dir.path());
    assert_eq!(report.status, TrialStatus::Aborted, "{report:?}");
    assert!(report.abort_reason.unwrap().contains("stopped answering"));
    assert!(
        archive.events.iter().any(|e| e.kind == "failsafe"),
        "failsafe event recorded"
    );
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "took {:?}",
        started.elapsed()
    );
}

#[test]
fn one_percent_corrupted_frames_complete_and_are_counted_exactly() {
    let spec = TrialConfig {
        board: Some("in-process".into()),
        link_faults: LinkFaultsConfig {
            corrupt_pct: Some(1.0),
            ..LinkFaultsConfig::default()
        },
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let mut link = InProcessLink::new(rig_core::link::in_process_info());
    let r = run_trial(&spec, &mut link, &TrialControl::default(), &mut NullSink);
    assert_eq!(r.status, TrialStatus::Completed, "{r:?}");
    assert!(
        r.frames_corrupt > 10 && r.frames_corrupt < 80,
        "{}",
        r.frames_corrupt
    );
    assert_eq!(r.frames_sent + r.frames_corrupt, r.periods);
    assert_eq!(
        r.frames_received, r.frames_sent,
        "every intact frame answered"
    );
    // The board saw exactly the injected corruptions as bad frames, each once.
    let board_stats = link.board().link_stats();
    assert_eq!(
        u64::from(board_stats.bad_frames()),
        r.frames_corrupt,
        "{board_stats:?}"
    );
}

#[test]
fn dropped_frames_and_delay_are_counted_and_seeded() {
    let cfg = TrialConfig {
        board: Some("in-process".into()),
        link_faults: LinkFaultsConfig {
            drop_pct: Some(5.0),
            delay_us: Some(300.0),
            jitter_us: Some(200.0),
            ..LinkFaultsConfig::default()
        },
        ..TrialConfig::default()
    };
    let spec = cfg.check().unwrap();
    let fly = || {
        let mut link = InProcessLink::new(rig_core::link::in_process_info());
        run_trial(&spec, &mut link, &TrialControl::default(), &mut NullSink)
    };
    let (a, b) = (fly(), fly());
    assert_eq!(a.status, TrialStatus::Completed);
    assert!(a.frames_dropped > 100, "{}", a.frames_dropped);
    assert_eq!(a.frames_dropped + a.frames_sent, a.periods);
    assert_eq!(
        (a.frames_dropped, a.peak_error_deg),
        (b.frames_dropped, b.peak_error_deg),
        "same seed, same faults"
    );
}

/// A sink that panics at one period, standing in for any bug in the loop's path.
struct PanickingSink {
    at: u64,
    seen: u64,
}

impl rig_core::engine::TrialSink for PanickingSink {
    fn wants_periods(&self) -> bool {
        true
    }
    fn period(&mut self, _: hilrig_archive::PeriodRecord) {
        self.seen += 1;
        if self.seen == self.at {
            panic!("a bug at period {}", self.at);
        }
    }
    fn event(&mut self, _: hilrig_archive::EventRecord) {}
}

#[test]
fn a_panic_mid_trial_disarms_the_board_and_reports_it() {
    let spec = TrialConfig {
        board: Some("in-process".into()),
        duration_s: Some(1.0),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let mut link = InProcessLink::new(rig_core::link::in_process_info());
    let mut sink = PanickingSink { at: 200, seen: 0 };
    // The panic is expected; keep its message out of the test output.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let report = run_trial(&spec, &mut link, &TrialControl::default(), &mut sink);
    std::panic::set_hook(hook);
    assert_eq!(report.status, TrialStatus::Aborted);
    assert_eq!(
        report.abort_code,
        Some(rig_core::abort::AbortCode::Panic),
        "{report:?}"
    );
    assert!(
        report
            .abort_reason
            .as_deref()
            .is_some_and(|r| r.contains("a bug at period 200")),
        "{:?}",
        report.abort_reason
    );
    assert!(
        report.periods < 400,
        "stopped at the panic: {}",
        report.periods
    );
    assert!(!link.board().is_armed(), "the board was left armed");
    let stop = link.board().core().mixer().pwm_stop();
    assert_eq!(
        link.board().pwm(),
        [stop; 4],
        "outputs not at the stop value"
    );
}

#[test]
fn a_board_whose_own_stop_is_latched_is_not_cleared_and_never_armed() {
    let spec = TrialConfig {
        board: Some("in-process".into()),
        duration_s: Some(0.5),
        ..TrialConfig::default()
    }
    .check()
    .unwrap();
    let mut link = InProcessLink::new(rig_core::link::in_process_info());
    // Someone else latched it (its own button, another rig, `rig-server estop press --board`).
    {
        let mut session = rig_core::session::Session::new(&mut link);
        session.handshake(Duration::from_secs(1)).unwrap();
        session
            .command(protocol::Command::EmergencyStop, Duration::from_millis(500))
            .unwrap();
    }
    let report = run_trial(&spec, &mut link, &TrialControl::default(), &mut NullSink);
    assert_eq!(report.status, TrialStatus::Aborted);
    assert_eq!(
        report.abort_code,
        Some(rig_core::abort::AbortCode::EmergencyStop)
    );
    assert!(
        report
            .abort_reason
            .as_deref()
            .unwrap()
            .contains("board's own"),
        "{:?}",
        report.abort_reason
    );
    assert_eq!(report.frames_sent, 0, "no period was flown");
    assert!(!link.board().is_armed());
    assert!(
        link.board().status().has(protocol::Status::ESTOP_LATCHED),
        "the trial cleared the board's latch"
    );
}
