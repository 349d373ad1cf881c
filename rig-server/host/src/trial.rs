//! One trial end to end: open the board, record to `DIR/<trial-id>.mcap`, run, report.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use hilrig_archive::{EventRecord, PeriodRecord, Recorder, RecorderHandle, TrialMetadata};

use crate::boards::{self, BoardOptions};
use crate::error::Result;
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::TrialSpec;
use rig_core::engine::{self, LiveSample, TrialControl, TrialReport, TrialSink, TrialStatus};

/// The result of one trial (the CLI's last JSON line).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrialOutcome {
    /// Identifier (also the MCAP file's stem).
    pub trial_id: String,
    /// Path of the archive.
    pub mcap: PathBuf,
    /// Board it flew against.
    pub board: String,
    /// Everything measured.
    #[serde(flatten)]
    pub report: TrialReport,
}

/// A fresh trial id: sortable by time, safe in paths and URLs (`[0-9a-z-]`).
pub fn new_trial_id() -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let rand: u32 = rand::random();
    format!(
        "t{}-{:06x}-{:08x}",
        now.as_secs(),
        now.subsec_micros(),
        rand
    )
}

/// Whether `id` could be a trial id (no path tricks).
pub fn valid_trial_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

/// MCAP metadata record holding the board's `Hello`.
pub const HELLO_RECORD_NAME: &str = "hilrig.hello";

/// Records periods and events to the archive and passes live samples on.
pub struct ArchiveSink<'a> {
    /// The recorder.
    pub recorder: RecorderHandle,
    /// Live viewers.
    pub live: Option<&'a mut dyn FnMut(&LiveSample)>,
    /// The first recording error (the trial stops on it: a trial that cannot be archived is lost).
    pub error: Option<String>,
}

impl TrialSink for ArchiveSink<'_> {
    fn wants_periods(&self) -> bool {
        true
    }
    fn period(&mut self, record: PeriodRecord) {
        if let Err(e) = self.recorder.period(record) {
            self.error.get_or_insert(e.to_string());
        }
    }
    fn event(&mut self, record: EventRecord) {
        if let Err(e) = self.recorder.event(record) {
            self.error.get_or_insert(e.to_string());
        }
    }
    fn failure(&self) -> Option<String> {
        self.error.clone()
    }
    fn hello(&mut self, hello: &protocol::Hello) {
        let [major, minor, patch] = hello.firmware_version;
        let map = [
            ("board", hello.board.name().to_string()),
            ("protocol_version", hello.protocol_version.to_string()),
            ("firmware_version", format!("{major}.{minor}.{patch}")),
            ("build_hash", format!("{:08x}", hello.build_hash)),
            ("controllers", format!("{:#04x}", hello.controllers)),
            ("json", serde_json::to_string(hello).unwrap_or_default()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        if let Err(e) = self.recorder.metadata(HELLO_RECORD_NAME, map) {
            self.error.get_or_insert(e.to_string());
        }
    }
    fn live(&mut self, sample: &LiveSample) {
        if let Some(f) = self.live.as_mut() {
            f(sample);
        }
    }
}

fn host_name() -> String {
    std::fs::read_to_string("/etc/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// A trial a queue handed out: its id and its configuration as it was queued.
#[derive(Debug, Clone, Copy)]
pub struct Claimed<'a> {
    /// Trial id.
    pub id: &'a str,
    /// Its configuration as queued.
    pub config: &'a rig_core::config::TrialConfig,
}

/// How this process flies what it claims.
#[derive(Clone, Copy)]
pub struct Flight<'a> {
    /// Where archives go.
    pub mcap_dir: &'a Path,
    /// How boards are started.
    pub board_opts: &'a BoardOptions,
    /// The trial's stop and emergency-stop flags.
    pub ctl: &'a TrialControl,
}

/// The one way a claimed trial flies, whichever queue it came from (the dashboard's worker,
/// `rig-server batch`, a fleet worker): its configuration checked again under today's rules
/// (they may have changed since it was queued), then `admit` (what the caller checks besides:
/// the boards its operator allows, room on the disk; what it returns is held until the trial
/// ends, e.g. the board watch's port), a real-time trial under SCHED_FIFO, then [`run`].
/// Every way it cannot fly is an [`Abort`] with its code.
pub fn fly_claimed<G>(
    claimed: Claimed<'_>,
    flight: Flight<'_>,
    admit: impl FnOnce(&TrialSpec) -> std::result::Result<G, Abort>,
    live: Option<&mut dyn FnMut(&LiveSample)>,
) -> std::result::Result<TrialOutcome, Abort> {
    let spec = claimed.config.check().map_err(|e| {
        let message = format!("configuration no longer valid: {e}");
        Abort::new(AbortCode::Config, message)
    })?;
    let _held = admit(&spec)?;
    let _realtime = (spec.timing == rig_core::config::Timing::RealTime).then(|| {
        let g = crate::pacing::realtime_while();
        tracing::info!("trial {}: {}", claimed.id, g.note);
        g
    });
    run(
        &spec,
        claimed.id,
        flight.mcap_dir,
        flight.board_opts,
        flight.ctl,
        live,
    )
    .map_err(|e| Abort::new(AbortCode::Archive, format!("{e:#}")))
}

/// Run `spec` with the given id, archiving to `out_dir/<id>.mcap`.
pub fn run(
    spec: &TrialSpec,
    trial_id: &str,
    out_dir: &Path,
    opts: &BoardOptions,
    ctl: &TrialControl,
    live: Option<&mut dyn FnMut(&LiveSample)>,
) -> Result<TrialOutcome> {
    std::fs::create_dir_all(out_dir)?;
    let mcap = out_dir.join(format!("{trial_id}.mcap"));
    let board_name = spec.board.to_string();
    // The recorder's thread first, so that it does not share a pinned trial's CPU.
    let recorder = Recorder::create(&mcap, &metadata(spec, trial_id)?)?;
    let mut tuning = crate::affinity::tune(spec);
    for note in &tuning.notes {
        tracing::info!("trial {trial_id}: {note}");
        record_event(&recorder, "host_tuning", note.clone());
    }
    // A real-time trial's virtual board is not preempted by the host's other work either.
    let opts = BoardOptions {
        realtime_board: spec.timing == rig_core::config::Timing::RealTime,
        ..opts.clone()
    };
    let mut report = match boards::open(&spec.board, &opts) {
        Ok(board) => fly(spec, board, &recorder, ctl, live),
        Err(e) => {
            let message = format!("opening board {board_name}: {e:#}");
            let abort = Abort::new(AbortCode::BoardOpen, message);
            record_event(&recorder, "abort", abort.to_string());
            TrialReport::aborted(spec, abort)
        }
    };
    report.host_tuning = std::mem::take(&mut tuning.notes);
    // The pin and the idle-polling request end here, before the archive is closed.
    drop(tuning);
    recorder.finish()?;
    Ok(TrialOutcome {
        trial_id: trial_id.to_string(),
        mcap,
        board: board_name,
        report,
    })
}

/// The engine over the open board; a board program that died is the reason, whatever the
/// link said about it.
fn fly(
    spec: &TrialSpec,
    mut board: boards::OpenBoard,
    recorder: &Recorder,
    ctl: &TrialControl,
    live: Option<&mut dyn FnMut(&LiveSample)>,
) -> TrialReport {
    board.relay_stderr(recorder.handle());
    let mut sink = ArchiveSink {
        recorder: recorder.handle(),
        live,
        error: None,
    };
    let mut report = engine::run_trial(spec, board.link.as_mut(), ctl, &mut sink);
    if report.status == TrialStatus::Aborted
        && let Some(note) = board.exit_note(std::time::Duration::from_millis(300))
    {
        let reason = report.abort_reason.take().unwrap_or_default();
        record_event(
            recorder,
            hilrig_archive::event_kind::BOARD_EXIT,
            note.clone(),
        );
        report.abort_reason = Some(format!("{reason}; {note}"));
    }
    report
}

/// An event at time zero, outside the engine's own (host tuning, the board's exit, an abort
/// before the board opened).
fn record_event(recorder: &Recorder, kind: &str, detail: String) {
    let _ = recorder.event(EventRecord {
        t_sim_ns: 0,
        wall_ns: 0,
        kind: kind.into(),
        detail,
    });
}

/// The archive's metadata record: the configuration, the rig, the host, the board and the
/// vehicle the plant flies (for Foxglove's metadata panel and its 3D scene).
fn metadata(spec: &TrialSpec, trial_id: &str) -> Result<TrialMetadata> {
    let plant = rig_core::plant_config(spec);
    let vehicle_json = serde_json::json!({
        "vehicle": plant.vehicle,
        "motors": plant.motors,
        "pwm_law": plant.pwm_law,
    })
    .to_string();
    let mut extra: BTreeMap<String, String> = [
        ("board".to_string(), spec.board.to_string()),
        ("arm_m".to_string(), plant.vehicle.arm_length_m.to_string()),
        ("vehicle_json".to_string(), vehicle_json),
    ]
    .into_iter()
    .collect();
    if let Some(v) = &spec.vehicle {
        let name = v.profile.name.clone();
        extra.insert(
            "vehicle".into(),
            name.unwrap_or_else(|| "unnamed profile".into()),
        );
    }
    Ok(TrialMetadata {
        trial_id: trial_id.to_string(),
        config_json: serde_json::to_string(spec)?,
        rig_version: rig_core::RIG_VERSION.to_string(),
        seed: spec.seed,
        host: host_name(),
        // The board's Hello arrives after the file is opened; it is also the trial's first
        // event, and the catalog keeps it.
        hello_json: String::new(),
        extra,
    })
}
