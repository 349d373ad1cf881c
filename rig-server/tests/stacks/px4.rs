//! PX4 through `rig-server board-px4`, in lockstep: against the in-repo stand-in
//! (`hilrig_autopilot::px4::peer`, launched by the bridge as its "PX4 binary"), and against
//! PX4 SITL itself where `HILRIG_PX4_BIN` names its `px4` binary.

use std::path::PathBuf;
use std::sync::RwLock;
use std::sync::atomic::Ordering;
use std::time::Duration;

use hilrig_autopilot::px4::peer::{self, Behaviour, Peer, Seen};
use rig_core::engine::{TrialControl, TrialStatus};

use crate::{axis_pulses, fly, mean_pwm, skip, worst_estimate_deg};

/// The real PX4 is heavy on two cores, and the HITL test judges real-time deadlines: each of
/// those runs alone ([`alone`]). The stand-in's lockstep trials are light (most of one is the
/// bridge stepping the stand-in at PX4's 250 Hz of wall time until it is ready to arm), and
/// each bridge takes the first free PX4 instance's ports: they run beside each other
/// ([`beside_others`]).
static PX4_TRIALS: RwLock<()> = RwLock::new(());

fn alone() -> std::sync::RwLockWriteGuard<'static, ()> {
    PX4_TRIALS.write().unwrap_or_else(|e| e.into_inner())
}

fn beside_others() -> std::sync::RwLockReadGuard<'static, ()> {
    PX4_TRIALS.read().unwrap_or_else(|e| e.into_inner())
}

/// The real PX4, if named.
fn real_px4() -> Option<PathBuf> {
    match std::env::var_os("HILRIG_PX4_BIN") {
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(p.is_file(), "HILRIG_PX4_BIN={} is not a file", p.display());
            Some(p)
        }
        None => {
            skip::skipped(
                "no PX4 SITL binary (set HILRIG_PX4_BIN to build/px4_sitl_default/bin/px4, or \
                 build one with `cargo xtask px4 --src PX4_SOURCE_DIR`)",
            );
            None
        }
    }
}

/// A stand-in "PX4 build" in a new directory and the stand-in watching for its launch.
fn stand_in(b: Behaviour) -> (tempfile::TempDir, PathBuf, Peer) {
    let dir = tempfile::tempdir().unwrap();
    let bin = peer::launcher(dir.path()).unwrap();
    let p = Peer::watch(dir.path(), b);
    (dir, bin, p)
}

fn board(bin: &std::path::Path) -> String {
    format!("px4:{}", bin.display())
}

/// Every answered period after the first is armed, no failsafe or abort event.
fn armed_throughout(out: &rig_host::trial::TrialOutcome, a: &hilrig_archive::TrialArchive) {
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{:?}\nevents: {:#?}",
        out.report,
        a.events
    );
    assert!(!out.report.crashed, "{:?}", out.report);
    let answered: Vec<_> = a
        .periods
        .iter()
        .filter_map(|p| p.actuators.as_ref())
        .collect();
    assert!(
        answered.iter().skip(1).all(|x| x.armed && !x.failsafe),
        "disarmed or failsafe while flying: {:#?}",
        a.events
    );
    assert!(
        !a.events
            .iter()
            .any(|e| e.kind == "failsafe" || e.kind == "abort"),
        "{:?}",
        a.events
    );
}

fn holds_the_paper_experiment(bin: &std::path::Path, what: &str) {
    let (out, a) = fly(
        serde_json::json!({"board": board(bin), "scenario": "paper-exp2"}),
        &TrialControl::default(),
    );
    let r = &out.report;
    eprintln!(
        "{what} paper-exp2: peak {:.3}° rms {:.3}°, est peak {:?}, answered {}/{}, misses {}, \
         {:.1}× real time",
        r.peak_error_deg,
        r.rms_error_deg,
        r.peak_error_est_deg,
        r.frames_received,
        r.frames_sent,
        r.deadline_misses,
        r.realtime_factor
    );
    armed_throughout(&out, &a);
    assert_eq!(r.board_controller.as_ref().unwrap().name, "px4");
    assert_eq!(r.rate_hz, 250.0);
    assert_eq!(r.deadline_misses, 0, "lockstep: every step answered");
    assert!(r.peak_error_deg < 10.0, "{}", r.peak_error_deg);
    // What PX4 believes (ATTITUDE_QUATERNION) is the plant's attitude: a flipped axis, a wrong
    // quaternion order or a wrong quarter turn would read tens of degrees off.
    let worst = worst_estimate_deg(&a, 2.0);
    assert!(
        worst < 5.0,
        "{what}'s estimate differs from the truth by {worst:.2}°"
    );
}

#[test]
fn the_stand_in_flies_the_paper_experiment_armed_throughout_and_its_estimate_agrees() {
    let _one = beside_others();
    let (_dir, bin, p) = stand_in(Behaviour::default());
    holds_the_paper_experiment(&bin, "stand-in");
    let seen = p.seen.clone();
    p.finish().unwrap();
    // The bridge set the stand's parameters and the mixer before start-up, armed it once and
    // disarmed it (forced) at the end.
    let startup = Seen::lock(&seen.startup).clone();
    assert!(
        startup.contains(&("MIXER".into(), "quad_+".into())),
        "{startup:?}"
    );
    assert!(
        startup.contains(&("COM_DISARM_PRFLT".into(), "-1".into())),
        "{startup:?}"
    );
    let arming = Seen::lock(&seen.arming).clone();
    let arms = arming.iter().filter(|a| a.0).count();
    assert_eq!(arms, 1, "{arming:?}");
    assert_eq!(arming.last(), Some(&(false, true)), "{arming:?}");
    assert!(!seen.armed.load(Ordering::SeqCst));
}

#[test]
fn px4_flies_the_paper_experiment_armed_throughout_and_its_estimate_agrees() {
    let Some(bin) = real_px4() else { return };
    let _one = alone();
    holds_the_paper_experiment(&bin, "PX4");
}

/// Motors: '+' 1 front (+x), 2 right (−y), 3 rear (−x), 4 left (+y), 1 and 3 counter-clockwise;
/// X 1 rear right, 2 front right, 3 rear left, 4 front left, 1 and 4 counter-clockwise. A +x
/// torque (right side down) is countered by the right motors, +y (nose down) by the front
/// ones, +z by the counter-clockwise ones.
fn counters_each_axis(bin: &std::path::Path, frame: &str) {
    let (out, a) = fly(
        serde_json::json!({"board": board(bin), "schedule": axis_pulses(),
                           "vehicle": {"frame": frame}}),
        &TrialControl::default(),
    );
    assert_eq!(
        out.report.status,
        TrialStatus::Completed,
        "{:?}",
        out.report
    );
    assert!(!out.report.crashed, "{:?}", out.report);
    let roll = mean_pwm(&a, 1.0, 1.5);
    let pitch = mean_pwm(&a, 2.5, 3.0);
    let yaw = mean_pwm(&a, 4.0, 4.5);
    eprintln!("{frame}: roll {roll:?} pitch {pitch:?} yaw {yaw:?}");
    let above = |what: &str, m: [f64; 4], up: &[usize], down: &[usize]| {
        for &u in up {
            for &d in down {
                assert!(
                    m[u] > m[d] + 50.0,
                    "{frame} {what}: motor {} must run above motor {}: {m:?}",
                    u + 1,
                    d + 1
                );
            }
        }
    };
    if frame == "x" {
        above("+x torque", roll, &[0, 1], &[2, 3]);
        above("+y torque", pitch, &[1, 3], &[0, 2]);
        above("+z torque", yaw, &[0, 3], &[1, 2]);
    } else {
        above("+x torque", roll, &[1], &[3]);
        above("+y torque", pitch, &[0], &[2]);
        above("+z torque", yaw, &[0, 2], &[1, 3]);
    }
    assert!(out.report.peak_error_deg < 10.0, "{:?}", out.report);
}

#[test]
fn on_the_stand_in_a_torque_on_each_axis_is_countered_by_the_motors_that_oppose_it() {
    let _one = beside_others();
    for frame in ["plus", "x"] {
        let (_dir, bin, p) = stand_in(Behaviour::default());
        counters_each_axis(&bin, frame);
        let mixer = if frame == "x" { "quad_x" } else { "quad_+" };
        let startup = Seen::lock(&p.seen.startup).clone();
        assert!(
            startup.contains(&("MIXER".into(), mixer.into())),
            "{startup:?}"
        );
        p.finish().unwrap();
    }
}

#[test]
fn on_px4_a_torque_on_each_axis_is_countered_by_the_motors_that_oppose_it() {
    let Some(bin) = real_px4() else { return };
    let _one = alone();
    for frame in ["plus", "x"] {
        counters_each_axis(&bin, frame);
    }
}

#[test]
fn a_px4_that_connects_late_still_flies_from_its_first_answer() {
    let _one = beside_others();
    let (_dir, bin, p) = stand_in(Behaviour {
        connect_delay: Duration::from_secs(3),
        ..Behaviour::default()
    });
    let (out, a) = fly(
        serde_json::json!({"board": board(&bin), "duration_s": 2.0}),
        &TrialControl::default(),
    );
    armed_throughout(&out, &a);
    // The rig listened before it started PX4: nothing was refused.
    assert_eq!(p.seen.refused_connects.load(Ordering::SeqCst), 0);
    p.finish().unwrap();
}

#[test]
fn a_px4_that_stops_answering_is_a_miss_then_a_clear_error() {
    let _one = beside_others();
    let (_dir, bin, p) = stand_in(Behaviour {
        silent_after_armed_us: Some(1_000_000),
        ..Behaviour::default()
    });
    let (out, a) = fly(
        serde_json::json!({"board": board(&bin), "duration_s": 5.0}),
        &TrialControl::default(),
    );
    let r = &out.report;
    assert_eq!(r.status, TrialStatus::Aborted, "{r:?}");
    assert!(r.deadline_misses >= 1, "{r:?}");
    let why = r.abort_reason.clone().unwrap();
    assert!(why.contains("stopped answering"), "{why}");
    assert!(
        a.events
            .iter()
            .any(|e| e.detail.contains("PX4 stopped answering")),
        "the bridge says so: {:?}",
        a.events
    );
    // About a second of flight, then the end.
    assert!(r.periods > 200 && r.periods < 400, "{r:?}");
    p.finish().unwrap();
}

#[test]
fn an_emergency_stop_disarms_px4_and_its_motors_stop() {
    let _one = beside_others();
    let (_dir, bin, p) = stand_in(Behaviour::default());
    let ctl = TrialControl::default();
    let seen = p.seen.clone();
    std::thread::scope(|s| {
        let latch = ctl.estop.clone();
        let seen = seen.clone();
        s.spawn(move || {
            // Once the stand-in has flown a while, armed.
            while seen.outputs.lock().map_or(0, |o| o.len()) < 300 {
                std::thread::sleep(Duration::from_millis(10));
            }
            latch.store(true, Ordering::SeqCst);
        });
        let (out, _a) = fly(
            serde_json::json!({"board": board(&bin), "duration_s": 30.0}),
            &ctl,
        );
        assert_eq!(out.report.status, TrialStatus::Aborted, "{:?}", out.report);
        assert_eq!(
            out.report.abort_code,
            Some(rig_core::abort::AbortCode::EmergencyStop)
        );
        assert!(out.report.periods < 7500);
    });
    p.finish().unwrap();
    let arming = Seen::lock(&seen.arming).clone();
    assert!(
        arming.contains(&(false, true)),
        "a forced disarm: {arming:?}"
    );
    assert!(!seen.armed.load(Ordering::SeqCst));
}

/// A board in HITL mode on a MAVLink link in real time: the stand-in streaming its outputs at
/// `rate` Hz on its own clock, the rig at the same rate.
fn hitl_at(rate: f64) {
    use hilrig_autopilot::px4::peer::hitl::HitlPeer;
    let p = HitlPeer::listen(rate, true).unwrap();
    let (out, a) = fly(
        serde_json::json!({"board": format!("mavlink:{}", p.board), "scenario": "paper-exp2",
                           "rate_hz": rate, "duration_s": 3.0}),
        &TrialControl::default(),
    );
    let r = &out.report;
    eprintln!(
        "HITL stand-in at {rate} Hz: answered {}/{}, misses {}, round trip p50 {:?} p99 {:?} µs, \
         peak {:.3}°",
        r.frames_received,
        r.frames_sent,
        r.deadline_misses,
        r.rtt_us_p50,
        r.rtt_us_p99,
        r.peak_error_deg
    );
    assert_eq!(
        r.status,
        TrialStatus::Completed,
        "{r:?}\nevents: {:#?}",
        a.events
    );
    assert_eq!(r.board_controller.as_ref().unwrap().name, "px4");
    // Two free clocks at the same rate: a period is answered when a new output comes within
    // the bridge's 0.75 of it; the stand-in's stream is bursty on a loaded host (here 89–96 %
    // answered at 250 Hz, 50–88 % at 1 kHz). The rest are counted as misses, and the vehicle
    // is held all the same.
    assert!(r.frames_received * 10 >= r.frames_sent * 3, "{r:?}");
    assert!(r.peak_error_deg < 10.0, "{r:?}");
    let seen = p.seen.clone();
    p.finish().unwrap();
    assert!(Seen::lock(&seen.arming).contains(&(true, false)));
    assert!(!seen.armed.load(Ordering::SeqCst), "disarmed at the end");
    // The rig's parameters went to the board over MAVLink, and the hover thrust.
    let sets = Seen::lock(&seen.param_sets).clone();
    assert!(sets.contains(&("COM_DISARM_LAND".into(), -1.0)), "{sets:?}");
    assert!(sets.iter().any(|(n, _)| n == "MPC_THR_HOVER"), "{sets:?}");
}

#[test]
fn a_hitl_board_on_a_mavlink_link_flies_in_real_time_at_250_hz_and_1_khz() {
    let _one = alone();
    hitl_at(250.0);
    hitl_at(1000.0);
}

#[test]
fn a_px4_that_disarms_itself_disarms_the_board_and_says_why() {
    let _one = beside_others();
    let (_dir, bin, p) = stand_in(Behaviour {
        disarm_after_armed_us: Some(1_000_000),
        ..Behaviour::default()
    });
    let (out, a) = fly(
        serde_json::json!({"board": board(&bin), "duration_s": 3.0}),
        &TrialControl::default(),
    );
    eprintln!("{:?}", out.report);
    assert!(
        a.events
            .iter()
            .any(|e| e.detail.contains("PX4 disarmed itself")
                && e.detail.contains("Disarmed by the stand-in")),
        "{:#?}",
        a.events
    );
    // From then on the board says disarmed and drives the stop PWM.
    let late: Vec<_> = a
        .periods
        .iter()
        .filter(|p| p.t_sim_ns > 1_500_000_000)
        .filter_map(|p| p.actuators.as_ref())
        .collect();
    assert!(
        late.iter().all(|x| !x.armed),
        "still armed after PX4 disarmed"
    );
    p.finish().unwrap();
}

#[test]
fn on_px4_an_emergency_stop_disarms_it_at_once() {
    let Some(bin) = real_px4() else { return };
    let _one = alone();
    let ctl = TrialControl::default();
    let (out, a) = std::thread::scope(|s| {
        let latch = ctl.estop.clone();
        s.spawn(move || {
            // PX4's start (~9 s here) and a little flight.
            std::thread::sleep(Duration::from_secs(14));
            latch.store(true, Ordering::SeqCst);
        });
        fly(
            serde_json::json!({"board": board(&bin), "duration_s": 600.0}),
            &ctl,
        )
    });
    assert_eq!(out.report.status, TrialStatus::Aborted, "{:?}", out.report);
    assert_eq!(
        out.report.abort_code,
        Some(rig_core::abort::AbortCode::EmergencyStop)
    );
    let said: Vec<&str> = a.events.iter().map(|e| e.detail.as_str()).collect();
    eprintln!("{said:#?}");
    // The bridge told PX4 at the e-stop, and PX4's heartbeat said disarmed before it ended.
    assert!(
        said.iter()
            .any(|d| d.contains("emergency stop: PX4 disarmed")),
        "{said:#?}"
    );
    assert!(
        said.iter().any(|d| d.contains("PX4 reports disarmed")),
        "{said:#?}"
    );
}

/// The PX4 processes this test process started (through the rig and the bridge): PX4's main
/// process runs in a `hilrig-px4-*` directory, in the group of a bridge whose parent is us.
fn our_px4_pids() -> Vec<nix::unistd::Pid> {
    let stat_field = |pid: i32, n: usize| -> Option<i32> {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
        stat.rsplit_once(')')?
            .1
            .split_whitespace()
            .nth(n)?
            .parse()
            .ok()
    };
    let me = std::process::id() as i32;
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<i32>().ok())
        .filter(|&pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let cwd = std::fs::read_link(format!("/proc/{pid}/cwd")).unwrap_or_default();
            let in_px4_dir = cwd
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("hilrig-px4-"));
            let is_px4 = cmd
                .split(|b| *b == 0)
                .next()
                .is_some_and(|a| a.ends_with(b"bin/px4"));
            let ours = stat_field(pid, 2)
                .and_then(|group| stat_field(group, 1))
                .is_some_and(|parent| parent == me);
            in_px4_dir && is_px4 && ours
        })
        .map(nix::unistd::Pid::from_raw)
        .collect()
}

#[test]
fn a_hung_px4_is_missed_then_named_and_the_trial_ends() {
    let Some(bin) = real_px4() else { return };
    let _one = alone();
    let (out, a) = std::thread::scope(|s| {
        s.spawn(|| {
            // Once PX4 has started and flown a little, stop it (SIGSTOP): a PX4 that hangs.
            let deadline = std::time::Instant::now() + Duration::from_secs(60);
            let pids = loop {
                let p = our_px4_pids();
                if !p.is_empty() || std::time::Instant::now() > deadline {
                    break p;
                }
                std::thread::sleep(Duration::from_millis(100));
            };
            std::thread::sleep(Duration::from_secs(13));
            for pid in pids {
                let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP);
            }
        });
        fly(
            serde_json::json!({"board": board(&bin), "duration_s": 600.0}),
            &TrialControl::default(),
        )
    });
    let r = &out.report;
    assert_eq!(r.status, TrialStatus::Aborted, "{r:?}");
    assert!(r.deadline_misses >= 1, "{r:?}");
    assert!(
        r.abort_reason
            .clone()
            .unwrap()
            .contains("stopped answering"),
        "{r:?}"
    );
    assert!(
        a.events
            .iter()
            .any(|e| e.detail.contains("PX4 stopped answering")),
        "{:#?}",
        a.events
    );
    // The bridge ended the stopped PX4 with its group.
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        our_px4_pids().is_empty(),
        "a stopped PX4 outlived its trial"
    );
}
