//! `GET /api/trials/{id}/series`: a finished trial's time series read back from its MCAP file and
//! decimated for the page's figures (the paper's Fig. 8 panels and an overlay of two trials).

use axum::Json;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use serde::{Deserialize, Serialize};

use hilrig_archive::PeriodRecord;

use super::AppState;
use super::api::{find, trial_id};
use super::error::ApiError;

/// Points per channel when the client does not say.
pub const DEFAULT_POINTS: usize = 2000;
/// Most points per channel a client may ask for.
pub const MAX_POINTS: usize = 20_000;

/// Query of the series endpoint.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeriesQuery {
    /// Points per channel (10–20000).
    pub max_points: Option<usize>,
}

/// One event on the time axis.
#[derive(Debug, Serialize, PartialEq)]
pub struct SeriesEvent {
    /// Simulated time, s.
    pub t_s: f64,
    /// Event kind (`armed`, `abort`, `estop`, ...).
    pub kind: String,
    /// Detail.
    pub detail: String,
}

/// The decimated series; every channel has one value per `t_s`, `null` where the board's reply
/// was missed.
#[derive(Debug, Serialize, PartialEq)]
pub struct Series {
    /// Trial id.
    pub trial_id: String,
    /// Periods in the file.
    pub periods: usize,
    /// Every `stride`-th period is kept.
    pub stride: usize,
    /// The file ended before its footer.
    pub truncated: bool,
    /// Simulated time, s.
    pub t_s: Vec<f64>,
    /// True roll, pitch, yaw, deg.
    pub euler_deg: [Vec<f64>; 3],
    /// True body rates, rad/s.
    pub omega_rad_s: [Vec<f64>; 3],
    /// Commanded torque (the board's τ), N·m.
    pub torque_nm: [Vec<Option<f64>>; 3],
    /// Disturbance torque applied by the scenario, N·m.
    pub disturbance_torque_nm: [Vec<f64>; 3],
    /// PWM duty, %.
    pub pwm_pct: [Vec<Option<f64>>; 4],
    /// Round trip, µs.
    pub rtt_us: Vec<Option<f64>>,
    /// Events.
    pub events: Vec<SeriesEvent>,
}

/// Keep every `stride`-th period, and the last so the figure reaches the end.
pub fn decimate(trial_id: &str, a: &hilrig_archive::TrialArchive, max_points: usize) -> Series {
    let n = a.periods.len();
    let stride = n.div_ceil(max_points.max(1)).max(1);
    let mut picked: Vec<&PeriodRecord> = a.periods.iter().step_by(stride).collect();
    if let Some(last) = a.periods.last()
        && n > 1
        && !(n - 1).is_multiple_of(stride)
    {
        picked.push(last);
    }
    let t_s = picked.iter().map(|p| p.t_sim_ns as f64 * 1e-9).collect();
    let ax3 = |f: &dyn Fn(&PeriodRecord) -> [f64; 3]| -> [Vec<f64>; 3] {
        std::array::from_fn(|i| picked.iter().map(|p| f(p)[i]).collect())
    };
    let euler_deg = ax3(&|p| p.truth.euler_deg);
    let omega_rad_s = ax3(&|p| p.truth.omega_rad_s);
    let disturbance_torque_nm = ax3(&|p| p.disturbance.torque_nm);
    let torque_nm = std::array::from_fn(|i| {
        picked
            .iter()
            .map(|p| {
                p.actuators
                    .as_ref()
                    .and_then(|a| a.torque_nm.get(i).map(|v| f64::from(*v)))
            })
            .collect()
    });
    let pwm_pct = std::array::from_fn(|i| {
        picked
            .iter()
            .map(|p| p.actuators.as_ref().and_then(|a| a.pwm_pct.get(i).copied()))
            .collect()
    });
    let rtt_us = picked.iter().map(|p| p.link.rtt_us).collect();
    let events = a
        .events
        .iter()
        .map(|e| SeriesEvent {
            t_s: e.t_sim_ns as f64 * 1e-9,
            kind: e.kind.clone(),
            detail: e.detail.clone(),
        })
        .collect();
    Series {
        trial_id: trial_id.to_string(),
        periods: n,
        stride,
        truncated: a.truncated,
        t_s,
        euler_deg,
        omega_rad_s,
        torque_nm,
        disturbance_torque_nm,
        pwm_pct,
        rtt_us,
        events,
    }
}

/// The handler; the file is read on a blocking thread.
pub async fn trial_series(
    State(state): State<AppState>,
    p: Result<Path<String>, PathRejection>,
    q: Result<Query<SeriesQuery>, QueryRejection>,
) -> Result<Json<Series>, ApiError> {
    let id = trial_id(p)?;
    let Query(q) =
        q.map_err(|e| ApiError::bad_request(format!("{} (query: max_points)", e.body_text())))?;
    let max_points = q.max_points.unwrap_or(DEFAULT_POINTS);
    if !(10..=MAX_POINTS).contains(&max_points) {
        return Err(ApiError::bad_request(format!(
            "max_points = {max_points} is outside 10–{MAX_POINTS}"
        )));
    }
    let row = find(&state, &id)?;
    if !row.has_mcap {
        return Err(ApiError::not_found(format!(
            "trial {id} has no archive yet (it is {})",
            row.status.name()
        )));
    }
    let path = state.shared.mcap_dir.join(format!("{id}.mcap"));
    let read_id = id.clone();
    let series = tokio::task::spawn_blocking(move || {
        hilrig_archive::read_trial(&path).map(|a| decimate(&read_id, &a, max_points))
    })
    .await
    .map_err(|e| ApiError::internal("reading the archive", &e))?
    .map_err(|e| ApiError::internal("reading the archive", &e))?;
    Ok(Json(series))
}
