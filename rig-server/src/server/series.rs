//! `GET /api/trials/{id}/series`: a finished trial's time series read back from its MCAP file and
//! decimated for the page's figures (the paper's Fig. 8 panels and an overlay of two trials).

use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use hilrig_archive::PeriodRecord;

use super::api::{find, trial_id};
use super::error::ApiError;
use super::error::ErrorBody;
use super::state::{Archive, Queue, Rig};
use super::sync::lock;

/// Points per channel when the client does not say.
pub const DEFAULT_POINTS: usize = 2000;
/// Most points per channel a client may ask for.
pub const MAX_POINTS: usize = 20_000;

/// Query of the series endpoint.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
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
    /// Roll, pitch, yaw of the board's own estimate, deg (`None` where it did not answer).
    pub euler_est_deg: [Vec<Option<f64>>; 3],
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

/// Thins a stream of periods to at most `max_points` evenly spaced ones, in memory for at most
/// `2 × max_points`. It starts at the stride the expected length needs (exact for a finished
/// trial, whose report counts its periods) and keeps every `stride`-th period; should the stream
/// run longer, each time the kept ones reach twice the budget it drops every other one and
/// doubles the stride.
pub struct Decimator<T> {
    max_points: usize,
    stride: usize,
    seen: usize,
    kept: Vec<T>,
    last: Option<T>,
}

impl<T> Decimator<T> {
    /// Room for `max_points` (at least 1), for a stream of about `expected` items.
    pub fn new(max_points: usize, expected: usize) -> Self {
        let max_points = max_points.max(1);
        Self {
            max_points,
            stride: expected.div_ceil(max_points).max(1),
            seen: 0,
            kept: Vec::new(),
            last: None,
        }
    }

    /// The next period.
    pub fn push(&mut self, p: T) {
        if self.seen.is_multiple_of(self.stride) {
            self.kept.push(p);
            self.last = None;
            if self.kept.len() >= 2 * self.max_points {
                // An even count: the newest sits at an odd position and leaves the kept ones,
                // but stays the last period seen.
                let mut all = std::mem::take(&mut self.kept);
                self.last = all.pop();
                self.kept = all.into_iter().step_by(2).collect();
                self.stride *= 2;
            }
        } else {
            self.last = Some(p);
        }
        self.seen += 1;
    }

    /// Periods seen, the stride of the result, and the result: every `stride`-th period (at most
    /// `max_points` of them) and the last, so the figure reaches the end.
    pub fn finish(self) -> (usize, usize, Vec<T>) {
        let factor = self.kept.len().div_ceil(self.max_points).max(1);
        let stride = self.stride * factor;
        let kept_last = self.last.is_none();
        let n_kept = self.kept.len();
        let mut out: Vec<T> = Vec::with_capacity(self.max_points + 1);
        let mut tail = None;
        for (i, p) in self.kept.into_iter().enumerate() {
            if i % factor == 0 {
                out.push(p);
            } else if kept_last && i + 1 == n_kept {
                tail = Some(p);
            }
        }
        out.extend(tail.or(self.last));
        (self.seen, stride, out)
    }
}

/// The series of the trial archived in `path`, read as a stream: the file's periods are never
/// all in memory at once.
pub fn read_series(
    trial_id: &str,
    path: &std::path::Path,
    max_points: usize,
    expected_periods: usize,
) -> Result<Series, hilrig_archive::ArchiveError> {
    let mut d = Decimator::new(max_points, expected_periods);
    let a = hilrig_archive::read_trial_periods(path, |p| d.push(p))?;
    let (n, stride, picked) = d.finish();
    let picked: Vec<&PeriodRecord> = picked.iter().collect();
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
    let euler_est_deg = std::array::from_fn(|i| {
        picked
            .iter()
            .map(|p| p.actuators.as_ref().map(|a| a.euler_est_deg[i]))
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
    Ok(Series {
        trial_id: trial_id.to_string(),
        periods: n,
        stride,
        truncated: a.truncated,
        t_s,
        euler_deg,
        euler_est_deg,
        omega_rad_s,
        torque_nm,
        disturbance_torque_nm,
        pwm_pct,
        rtt_us,
        events,
    })
}

/// The series of one archive as JSON, for the child process the handler starts
/// (`rig-server archive-series`).
pub fn series_json(
    trial_id: &str,
    path: &std::path::Path,
    max_points: usize,
    expected_periods: usize,
) -> anyhow::Result<Vec<u8>> {
    let series = read_series(trial_id, path, max_points, expected_periods)?;
    Ok(serde_json::to_vec(&series)?)
}

/// The handler. The archive is decoded and the answer serialised in a child process
/// (`rig-server archive-series`), not on a thread of the server: the decode's memory is the
/// child's and goes back to the system when it ends, a bad file cannot take the server down, and
/// its allocations share no allocator or address-space lock with the trial thread. The child runs
/// at nice 19 while a real-time trial flies, at nice 10 otherwise (so figures load promptly
/// while a batch keeps both CPUs busy). Answers for finished trials are kept
/// ([`crate::server::state::archive::SeriesCache`]).
/// (`SCHED_IDLE` for the child was measured and is worse: on this kernel a real-time trial's
/// round-trip p99 doubled, 0.45 → 0.92 ms.)
#[utoipa::path(get, path = "/api/trials/{id}/series", tag = "trials", params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)"), SeriesQuery),
    description = "The archive's time series, decimated for plotting (min/max kept per bucket), and its events.",
    responses(
        (status = 200, description = "Channels and events", body = Object),
        (status = 400, description = "Not a trial id, or a bad query", body = ErrorBody),
        (status = 404, description = "No such trial, or no archive yet", body = ErrorBody),
    ))]
pub async fn trial_series(
    State(queue): State<std::sync::Arc<Queue>>,
    State(archive): State<std::sync::Arc<Archive>>,
    State(rig): State<std::sync::Arc<Rig>>,
    p: Result<Path<String>, PathRejection>,
    q: Result<Query<SeriesQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let id = trial_id(p)?;
    let Query(q) =
        q.map_err(|e| ApiError::bad_request(format!("{} (query: max_points)", e.body_text())))?;
    let max_points = q.max_points.unwrap_or(DEFAULT_POINTS);
    if !(10..=MAX_POINTS).contains(&max_points) {
        return Err(ApiError::bad_request(format!(
            "max_points = {max_points} is outside 10–{MAX_POINTS}"
        )));
    }
    let row = find(&queue, &id).await?;
    if !row.has_mcap {
        return Err(ApiError::not_found(format!(
            "trial {id} has no archive yet (it is {})",
            row.status.name()
        )));
    }
    let path = archive.mcap_dir.join(format!("{id}.mcap"));
    let expected = row.report.as_ref().map_or_else(
        || (row.rate_hz * row.duration_s).round() as usize,
        |r| r.periods as usize,
    );
    let finished = row.status.is_final();
    if finished && let Some(body) = lock(&archive.series_cache).get(&id, max_points) {
        return Ok(json_response(body));
    }
    // Admitted (running or waiting), then running: beyond both bounds a request is refused.
    let Ok(_admitted) = archive.series_admitted.try_acquire() else {
        return Err(super::reader::Busy.into());
    };
    let _running = archive
        .series_running
        .acquire()
        .await
        .map_err(|e| ApiError::internal("reading the archive", &e))?;
    // The child lowers its own priority: no code runs between fork and exec here, so the
    // spawn is a `posix_spawn` (no copy of the server's page tables, no hold on its memory map
    // that the trial thread could wait behind).
    let nice = if rig_host::pacing::realtime_flying() {
        19
    } else {
        10
    };
    let mut cmd = tokio::process::Command::new(&rig.board_opts.rig_binary);
    cmd.arg("archive-series")
        .args(["--trial-id", &id])
        .args(["--max-points", &max_points.to_string()])
        .args(["--expected", &expected.to_string()])
        .args(["--nice", &nice.to_string()])
        .arg(&path)
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true);
    let out = cmd
        .output()
        .await
        .map_err(|e| ApiError::internal("starting the archive reader", &e))?;
    if !out.status.success() {
        let why = String::from_utf8_lossy(&out.stderr);
        return Err(ApiError::internal(
            "reading the archive",
            &format!("{} ({})", why.trim(), out.status),
        ));
    }
    let body = axum::body::Bytes::from(out.stdout);
    if finished {
        lock(&archive.series_cache).put(&id, max_points, body.clone());
    }
    Ok(json_response(body))
}

fn json_response(body: axum::body::Bytes) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        body,
    )
        .into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn any_length_thins_to_evenly_spaced_points_within_budget_first_and_last_kept() {
        for max in [1usize, 10, 37, 2000] {
            for n in [
                0usize, 1, 2, 9, 10, 11, 73, 1999, 2000, 2001, 4000, 4001, 100_003,
            ] {
                // No hint (a stream longer than expected), an exact one, and one too long.
                for hint in [0, n, 3 * n] {
                    let mut d = Decimator::new(max, hint);
                    (0..n as u64).for_each(|k| d.push(k));
                    let (seen, stride, out) = d.finish();
                    assert_eq!(seen, n);
                    let ks = out;
                    if n == 0 {
                        assert!(ks.is_empty());
                        continue;
                    }
                    let case = format!(
                        "n {n}, max {max}, hint {hint}: stride {stride}, {} points",
                        ks.len()
                    );
                    assert_eq!(ks[0], 0, "{case}");
                    assert_eq!(
                        *ks.last().unwrap(),
                        n as u64 - 1,
                        "{case}: last period kept"
                    );
                    let body = if (n - 1) % stride == 0 {
                        &ks[..]
                    } else {
                        &ks[..ks.len() - 1]
                    };
                    assert!(body.len() <= max, "{case}");
                    for (i, k) in body.iter().enumerate() {
                        assert_eq!(*k, (i * stride) as u64, "{case}: evenly spaced");
                    }
                    let exact = n.div_ceil(max).max(1);
                    if hint == n {
                        assert_eq!(
                            stride, exact,
                            "{case}: an exact hint gives the exact stride"
                        );
                    } else if hint < n {
                        assert!(
                            stride <= 2 * exact,
                            "{case}: never much coarser than needed"
                        );
                    }
                }
            }
        }
    }
}
