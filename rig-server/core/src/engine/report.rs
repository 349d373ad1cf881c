//! What a trial measured: its outcome, metrics and link figures, the board's own controller as
//! it announced itself.

use serde::{Deserialize, Serialize};

use protocol::Hello;

use crate::abort::{Abort, AbortCode};
use crate::config::TrialSpec;

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialStatus {
    /// Ran to its end.
    Completed,
    /// The vehicle crashed (|roll| or |pitch| > 60°, or a non-finite state): a result.
    Crashed,
    /// Stopped early: user stop, emergency stop, lost link, board silent, setup failure.
    Aborted,
}

/// A board's own controller, as it announced itself (protocol version 2).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BoardController {
    /// Its name.
    pub name: String,
    /// Its parameters in index order, with the values the trial flew.
    pub params: Vec<BoardParam>,
}

/// One parameter of a board's own controller.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct BoardParam {
    /// Name.
    pub name: String,
    /// Unit, empty when dimensionless.
    pub unit: String,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// The board's default.
    pub default: f32,
    /// The value flown.
    pub value: f32,
}

impl BoardParam {
    pub(super) fn from_info(p: &protocol::ParamInfo) -> Self {
        Self {
            name: p.name.to_string(),
            unit: p.unit.to_string(),
            min: p.min,
            max: p.max,
            default: p.default,
            value: p.value,
        }
    }

    /// `omega_n (rad/s, 0.1–200, default 12)`.
    pub fn describe(&self) -> String {
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!("{}, ", self.unit)
        };
        format!(
            "{} ({unit}{}–{}, default {})",
            self.name, self.min, self.max, self.default
        )
    }
}

/// Everything a trial measured (the CLI's JSON line, the catalog's row).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrialReport {
    /// Outcome.
    pub status: TrialStatus,
    /// Why it was aborted, for people.
    pub abort_reason: Option<String>,
    /// Why it was aborted, for programs (absent in reports written before codes existed).
    #[serde(default)]
    pub abort_code: Option<AbortCode>,
    /// Controller name.
    pub controller: String,
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Periods flown.
    pub periods: u64,
    /// Peak geodesic attitude error after onset, deg.
    pub peak_error_deg: f64,
    /// Time from onset until the error stays within 2°, s.
    pub settle_time_s: Option<f64>,
    /// RMS attitude error after onset, deg.
    pub rms_error_deg: f64,
    /// Peak error of the board's own attitude estimate (`q_est` of its answers) after onset,
    /// deg: the measure a flight log gives. `None` when no answer carried one.
    #[serde(default)]
    pub peak_error_est_deg: Option<f64>,
    /// RMS error of the board's estimate after onset, deg.
    #[serde(default)]
    pub rms_error_est_deg: Option<f64>,
    /// Settling time of the board's estimate into the 2° band, s.
    #[serde(default)]
    pub settle_time_est_s: Option<f64>,
    /// Σ‖τ‖²·T after onset.
    pub effort: f64,
    /// Largest ‖τ‖, N·m.
    pub max_torque_nm: f64,
    /// Time with a rotor saturated, s.
    pub saturated_s: f64,
    /// Whether it crashed.
    pub crashed: bool,
    /// Host → board period frames handed to the link (dropped ones excluded).
    pub frames_sent: u64,
    /// Matching answers received.
    pub frames_received: u64,
    /// Host → board frames deliberately corrupted.
    pub frames_corrupt: u64,
    /// Host → board frames deliberately dropped.
    pub frames_dropped: u64,
    /// Periods whose answer did not arrive in time.
    pub deadline_misses: u64,
    /// Round trip, median, µs.
    pub rtt_us_p50: Option<f64>,
    /// Round trip, 99th percentile, µs.
    pub rtt_us_p99: Option<f64>,
    /// Lateness of the period start, 99th percentile, µs (0 in lockstep).
    pub lateness_us_p99: Option<f64>,
    /// Lateness, median, µs.
    pub lateness_us_p50: Option<f64>,
    /// Lateness, largest, µs.
    pub lateness_us_max: Option<f64>,
    /// Wall time of the control loop, s.
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub realtime_factor: f64,
    /// The board's greeting.
    pub hello: Option<Hello>,
    /// The protocol version the rig spoke with the board (the one its `Hello` announced).
    #[serde(default)]
    pub protocol_version: Option<u8>,
    /// The board's own controller as it described itself (protocol version 2, `--controller
    /// board`), with every parameter's value as set for the trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_controller: Option<BoardController>,
    /// Bad frames the rig heard from the board.
    pub rx_bad_frames: u64,
    /// What the host did for the trial (idle polling, CPU pin) or could not do, one line each:
    /// speeds are only comparable between trials with the same notes.
    #[serde(default)]
    pub host_tuning: Vec<String>,
}

impl TrialReport {
    /// The report of a trial that never flew.
    pub fn aborted(spec: &TrialSpec, abort: Abort) -> Self {
        let mut r = Self::empty(spec);
        r.set_abort(abort);
        r
    }

    /// Mark the report aborted.
    pub fn set_abort(&mut self, abort: Abort) {
        self.status = TrialStatus::Aborted;
        self.abort_reason = Some(abort.message);
        self.abort_code = Some(abort.code);
    }

    /// A report with nothing flown yet.
    pub fn empty(spec: &TrialSpec) -> Self {
        Self {
            status: TrialStatus::Completed,
            abort_reason: None,
            abort_code: None,
            controller: spec.controller.name().into(),
            scenario: spec.scenario_name.clone(),
            seed: spec.seed,
            rate_hz: spec.rate_hz,
            periods: 0,
            peak_error_deg: 0.0,
            settle_time_s: None,
            rms_error_deg: 0.0,
            peak_error_est_deg: None,
            rms_error_est_deg: None,
            settle_time_est_s: None,
            effort: 0.0,
            max_torque_nm: 0.0,
            saturated_s: 0.0,
            crashed: false,
            frames_sent: 0,
            frames_received: 0,
            frames_corrupt: 0,
            frames_dropped: 0,
            deadline_misses: 0,
            rtt_us_p50: None,
            rtt_us_p99: None,
            lateness_us_p99: None,
            lateness_us_p50: None,
            lateness_us_max: None,
            wall_s: 0.0,
            realtime_factor: 0.0,
            hello: None,
            protocol_version: None,
            board_controller: None,
            rx_bad_frames: 0,
            host_tuning: Vec::new(),
        }
    }
}

/// The `p` quantile of `sorted` (nearest rank), `None` when empty.
pub(crate) fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted.get(idx).copied()
}
