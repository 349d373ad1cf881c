//! The control period's steps, deterministically: a [`ScriptedLink`] (the in-process board,
//! each answer delayed, lost or garbled by a script) on a [`ManualClock`] that only the link and
//! the engine's waits move. Real-time trials here take milliseconds of wall time and give the
//! same figures on every run, however loaded the machine is.

#![allow(clippy::unwrap_used)] // test code

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hilrig_archive::{EventRecord, PeriodRecord};
use protocol::Status;

use super::{TrialControl, TrialReport, TrialSink, TrialStatus, run_trial_on};
use crate::abort::AbortCode;
use crate::clock::ManualClock;
use crate::config::{LinkFaultsConfig, TrialConfig, TrialSpec};
use crate::link::scripted::{Answer, Script, ScriptedLink};

fn spec(timing: &str, duration_s: f64, faults: Option<LinkFaultsConfig>) -> TrialSpec {
    TrialConfig {
        board: Some("in-process".into()),
        controller: Some("clf".into()),
        scenario: Some("paper-exp1".into()),
        timing: Some(timing.parse().unwrap()),
        duration_s: Some(duration_s),
        link_faults: faults.unwrap_or_default(),
        ..TrialConfig::default()
    }
    .check()
    .unwrap()
}

/// Keeps every period's link record and every event.
#[derive(Default)]
struct Keep {
    periods: Vec<PeriodRecord>,
    events: Vec<EventRecord>,
}

impl TrialSink for Keep {
    fn wants_periods(&self) -> bool {
        true
    }
    fn period(&mut self, record: PeriodRecord) {
        self.periods.push(record);
    }
    fn event(&mut self, record: EventRecord) {
        self.events.push(record);
    }
}

struct Flown {
    report: TrialReport,
    sink: Keep,
    link: ScriptedLink,
    clock: Arc<ManualClock>,
}

fn fly(spec: &TrialSpec, ctl: &TrialControl, script: Script) -> Flown {
    fly_on(Arc::new(ManualClock::new()), spec, ctl, script)
}

fn fly_on(clock: Arc<ManualClock>, spec: &TrialSpec, ctl: &TrialControl, script: Script) -> Flown {
    let mut link = ScriptedLink::new(clock.clone(), script);
    let mut sink = Keep::default();
    let report = run_trial_on(spec, &mut link, clock.as_ref(), ctl, &mut sink);
    Flown {
        report,
        sink,
        link,
        clock,
    }
}

fn after_us(us: u64) -> Answer {
    Answer::After(Duration::from_micros(us))
}

#[test]
fn real_time_with_prompt_answers_has_no_miss_and_the_scripted_round_trip() {
    let s = spec("realtime", 1.0, None);
    let f = fly(&s, &TrialControl::default(), Box::new(|_, _| after_us(300)));
    let r = &f.report;
    assert_eq!(r.status, TrialStatus::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.periods, 1000);
    assert_eq!(r.deadline_misses, 0);
    assert_eq!(r.frames_received, 1000);
    assert_eq!(r.rtt_us_p50, Some(300.0));
    assert_eq!(r.rtt_us_p99, Some(300.0));
    // Every period started on its deadline: the clock only moves when the rig waits.
    assert_eq!(r.lateness_us_max, Some(0.0));
    // One second of simulation took one second of the (manual) wall clock.
    assert!((0.999..=1.001).contains(&f.clock.elapsed().as_secs_f64()));
    assert!((0.999..=1.001).contains(&r.realtime_factor));
    assert!(r.peak_error_deg < 5.0, "{}", r.peak_error_deg);
}

#[test]
fn an_answer_past_nine_tenths_of_the_period_is_a_miss_and_is_not_taken_late() {
    let s = spec("realtime", 1.0, None);
    // Every tenth answer takes 950 µs, past the 900 µs the rig waits at 1 kHz; 899 µs is in.
    let script = Box::new(|seq: u16, _| match seq % 10 {
        0 => after_us(950),
        5 => after_us(899),
        _ => after_us(200),
    });
    let f = fly(&s, &TrialControl::default(), script);
    let r = &f.report;
    assert_eq!(r.status, TrialStatus::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.deadline_misses, 100);
    assert_eq!(r.frames_received, 900);
    assert_eq!(r.rtt_us_p99, Some(899.0));
    for p in &f.sink.periods {
        assert_eq!(p.link.missed, p.k % 10 == 0, "period {}", p.k);
        if let Some(a) = &p.actuators {
            assert_eq!(
                u64::from(a.seq),
                p.k,
                "a late answer was taken for period {}",
                p.k
            );
        }
    }
}

#[test]
fn real_time_silence_ends_the_trial_250_ms_after_the_last_answer() {
    let s = spec("realtime", 2.0, None);
    let script = Box::new(|seq: u16, _| {
        if seq < 100 {
            after_us(300)
        } else {
            Answer::Lost
        }
    });
    let f = fly(&s, &TrialControl::default(), script);
    let r = &f.report;
    assert_eq!(
        r.abort_code,
        Some(AbortCode::BoardSilent),
        "{:?}",
        r.abort_reason
    );
    // Last answer at 99.3 ms; period k gives up at k + 0.9 ms: silent past 250 ms at k = 349.
    assert_eq!(r.periods, 349);
    assert_eq!(r.deadline_misses, 250);
    assert!(
        r.abort_reason
            .as_deref()
            .unwrap()
            .contains("no reply for 250 ms")
    );
    assert!(f.sink.events.iter().any(|e| e.kind == "failsafe"));
    // The board was told to disarm at the end all the same.
    assert!(!f.link.board().is_armed());
}

#[test]
fn lockstep_silence_is_three_unanswered_frames() {
    let s = spec("lockstep", 1.0, None);
    let script = Box::new(|seq: u16, _| if seq < 10 { after_us(50) } else { Answer::Lost });
    let f = fly(&s, &TrialControl::default(), script);
    let r = &f.report;
    assert_eq!(
        r.abort_code,
        Some(AbortCode::BoardSilent),
        "{:?}",
        r.abort_reason
    );
    assert_eq!(r.periods, 12);
    assert_eq!(r.deadline_misses, 3);
    let why = r.abort_reason.as_deref().unwrap();
    assert!(
        why.contains("3 frames in a row unanswered within 200 ms"),
        "{why}"
    );
    // Each miss waited out the lockstep reply timeout on the clock, nothing more.
    assert!(f.clock.elapsed() >= Duration::from_millis(600));
    assert!(f.clock.elapsed() < Duration::from_millis(700));
}

#[test]
fn a_garbled_answer_is_dropped_by_the_rig_and_counted() {
    let s = spec("realtime", 0.5, None);
    let script = Box::new(|seq: u16, _| {
        if seq % 50 == 7 {
            Answer::Garbled(Duration::from_micros(100))
        } else {
            after_us(100)
        }
    });
    let f = fly(&s, &TrialControl::default(), script);
    let r = &f.report;
    assert_eq!(r.status, TrialStatus::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.deadline_misses, 10);
    assert_eq!(r.rx_bad_frames, 10);
    assert_eq!(r.frames_received, 490);
}

#[test]
fn corrupted_sensor_frames_are_counted_not_waited_for_and_the_board_sees_each() {
    let faults = LinkFaultsConfig {
        corrupt_pct: Some(5.0),
        ..LinkFaultsConfig::default()
    };
    let s = spec("realtime", 1.0, Some(faults));
    let f = fly(&s, &TrialControl::default(), Box::new(|_, _| after_us(300)));
    let r = &f.report;
    assert_eq!(r.status, TrialStatus::Completed, "{:?}", r.abort_reason);
    assert!(
        (20..=80).contains(&r.frames_corrupt),
        "{}",
        r.frames_corrupt
    );
    assert_eq!(r.frames_sent + r.frames_corrupt, 1000);
    // A corrupted frame is not a miss: the rig knows the board cannot answer it.
    assert_eq!(r.deadline_misses, 0);
    assert_eq!(r.frames_received, r.frames_sent);
    assert_eq!(f.link.sensor_frames(), r.frames_sent);
    assert_eq!(
        u64::from(f.link.board().link_stats().crc_errors),
        r.frames_corrupt
    );
}

#[test]
fn an_emergency_stop_during_period_k_reaches_the_board_before_period_k_plus_one() {
    let s = spec("realtime", 2.0, None);
    let latch = Arc::new(AtomicBool::new(false));
    let ctl = TrialControl::with_estop(latch.clone());
    let press = latch.clone();
    // The operator presses while the board works on period 500.
    let script = Box::new(move |seq: u16, _| {
        if seq == 500 {
            press.store(true, Ordering::SeqCst);
        }
        after_us(300)
    });
    let f = fly(&s, &ctl, script);
    let r = &f.report;
    assert_eq!(
        r.abort_code,
        Some(AbortCode::EmergencyStop),
        "{:?}",
        r.abort_reason
    );
    assert_eq!(r.periods, 501, "period 500 completes, 501 is never sent");
    assert_eq!(f.link.sensor_frames(), 501);
    let board = f.link.board();
    assert!(board.status().has(Status::ESTOP_LATCHED));
    assert!(!board.is_armed());
    let estop = f.sink.events.iter().find(|e| e.kind == "estop").unwrap();
    assert_eq!(estop.t_sim_ns, 501_000_000);
}

#[test]
fn an_operator_stop_ends_the_trial_with_its_own_code() {
    let s = spec("realtime", 1.0, None);
    let ctl = Arc::new(TrialControl::default());
    let stop = ctl.clone();
    let script = Box::new(move |seq: u16, _| {
        if seq == 20 {
            stop.stop.store(true, Ordering::SeqCst);
        }
        after_us(300)
    });
    let f = fly(&s, &ctl, script);
    assert_eq!(f.report.abort_code, Some(AbortCode::OperatorStop));
    assert_eq!(f.report.periods, 21);
    assert!(!f.link.board().is_armed());
}

#[test]
fn a_stalled_host_shows_as_lateness_of_the_next_period_and_one_miss() {
    let s = spec("realtime", 0.5, None);
    let clock = Arc::new(ManualClock::new());
    let stall = clock.clone();
    // While sending period 100 the host is descheduled for 1.6 ms.
    let script = Box::new(move |seq: u16, _| {
        if seq == 100 {
            stall.advance(Duration::from_micros(1600));
        }
        after_us(300)
    });
    let f = fly_on(clock, &s, &TrialControl::default(), script);
    let r = &f.report;
    assert_eq!(r.status, TrialStatus::Completed, "{:?}", r.abort_reason);
    assert_eq!(r.deadline_misses, 1);
    assert!(f.sink.periods[100].link.missed);
    let late = f.sink.periods[101].link.lateness_us;
    assert!(
        (late - 600.0).abs() < 1.0,
        "period 101 started {late} µs late"
    );
    assert!(f.sink.periods[102].link.lateness_us.abs() < 1.0);
    assert!((r.lateness_us_max.unwrap() - 600.0).abs() < 1.0);
}

#[test]
fn an_injected_transport_delay_is_waited_out_before_the_send_and_is_in_the_round_trip() {
    let faults = LinkFaultsConfig {
        delay_us: Some(500.0),
        ..LinkFaultsConfig::default()
    };
    let s = spec("realtime", 0.2, Some(faults));
    let f = fly(&s, &TrialControl::default(), Box::new(|_, _| after_us(100)));
    let r = &f.report;
    assert_eq!(r.deadline_misses, 0);
    let rtt = r.rtt_us_p50.unwrap();
    assert!((rtt - 600.0).abs() < 1.0, "round trip {rtt} µs");
    assert!(r.lateness_us_max.unwrap() < 1.0);
}
