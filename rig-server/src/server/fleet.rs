//! The fleet on the dashboard (`serve --catalog postgres://…`): `GET /api/fleet` (the workers,
//! their heartbeats, what they fly, whether they acknowledged the e-stop; the newest batches),
//! the fleet's e-stop for every worker (`POST /api/fleet/estop`, `…/estop/release`) or one
//! (`POST /api/fleet/workers/{name}/estop`, `…/estop/release`), a fleet batch's report
//! (`GET /api/fleet/batches/{id}/report`) and each trial's archive from wherever the fleet keeps
//! it (`GET /api/fleet/trials/{id}/mcap`). A server without a catalog answers 404 naming the
//! flag.
//!
//! Each request opens its own connection on a blocking thread (the page asks every two seconds;
//! the server's own trial is never behind it).

use std::sync::Arc;

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, Request, State};
use axum::http::StatusCode;
use axum::response::Response;
use rig_catalog::batch::BatchError;
use rig_fleet::FleetError;
use serde::Serialize;

use super::error::{ApiError, ErrorBody};
use super::state::Rig;

/// One worker (`GET /api/fleet`).
#[derive(Serialize, utoipa::ToSchema)]
pub struct FleetWorker {
    name: String,
    board: String,
    /// Extra classes it claims, comma-separated.
    tags: String,
    slots: i32,
    host: String,
    /// `up` or `stopped`.
    state: String,
    /// Seconds since its last heartbeat.
    heartbeat_age_s: f64,
    /// The trials it holds now.
    flying: Vec<String>,
    estop_latched: bool,
    /// Whether its own e-stop (not the whole fleet's) is latched.
    estop_own: bool,
    /// Whether it acknowledged the latest e-stop change that concerns it.
    estop_acknowledged: bool,
}

/// One batch queued for the fleet.
#[derive(Serialize, utoipa::ToSchema)]
pub struct FleetBatch {
    batch_id: String,
    name: String,
    created_ms: i64,
    total: i64,
    /// Slots with a completed or crashed attempt.
    finished: i64,
    /// Attempts flying now.
    flying: i64,
}

/// A rig that keeps its own catalog in the fleet's database, in a schema of its own.
#[derive(Serialize, utoipa::ToSchema)]
pub struct FleetRig {
    schema: String,
    /// Trials in its catalog.
    trials: i64,
    /// Of which queued.
    queued: i64,
    /// The trial it flies now.
    running: Option<String>,
    /// Its own e-stop latch.
    estop_latched: bool,
    /// When its last trial ended, ms since the Unix epoch.
    last_finished_ms: Option<i64>,
    /// Why its catalog could not be read.
    error: Option<String>,
}

/// `GET /api/fleet`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct Fleet {
    /// The catalog, its password hidden.
    catalog: String,
    /// The e-stop for every worker is latched.
    estop_latched: bool,
    workers: Vec<FleetWorker>,
    /// The ten newest.
    batches: Vec<FleetBatch>,
    /// Rigs whose own catalog is in this database (`serve --catalog`), by schema.
    rigs: Vec<FleetRig>,
}

impl From<rig_fleet::overview::Overview> for Fleet {
    fn from(o: rig_fleet::overview::Overview) -> Self {
        Self {
            catalog: o.catalog,
            estop_latched: o.estop_latched,
            workers: o
                .workers
                .into_iter()
                .map(|w| FleetWorker {
                    name: w.name,
                    board: w.board,
                    tags: w.tags,
                    slots: w.slots,
                    host: w.host,
                    state: w.state,
                    heartbeat_age_s: w.heartbeat_age_s,
                    flying: w.flying,
                    estop_latched: w.estop_latched,
                    estop_own: w.estop_own,
                    estop_acknowledged: w.estop_acknowledged,
                })
                .collect(),
            batches: o
                .batches
                .into_iter()
                .map(|b| FleetBatch {
                    batch_id: b.batch_id,
                    name: b.name,
                    created_ms: b.created_ms,
                    total: b.total,
                    finished: b.finished,
                    flying: b.flying,
                })
                .collect(),
            rigs: o
                .rigs
                .into_iter()
                .map(|r| FleetRig {
                    schema: r.schema,
                    trials: r.trials,
                    queued: r.queued,
                    running: r.running,
                    estop_latched: r.estop_latched,
                    last_finished_ms: r.last_finished_ms,
                    error: r.error,
                })
                .collect(),
        }
    }
}

/// Run `f` on a fresh connection to the fleet's catalog, off the async threads.
async fn with_fleet<T: Send + 'static>(
    rig: &Rig,
    what: &'static str,
    f: impl FnOnce(&mut rig_fleet::Db) -> Result<T, rig_fleet::FleetError> + Send + 'static,
) -> Result<T, ApiError> {
    let Some(url) = rig.fleet_catalog.clone() else {
        return Err(ApiError::not_found(
            "this server shows no fleet: start it with --catalog postgres://… (or HILRIG_CATALOG)",
        ));
    };
    let joined = tokio::task::spawn_blocking(move || {
        let mut db = rig_fleet::Db::open(&url)?;
        f(&mut db)
    })
    .await
    .map_err(|e| ApiError::internal(what, &e))?;
    joined.map_err(|e| {
        if let FleetError::NotFound(_)
        | FleetError::Missing(_)
        | FleetError::Batch(BatchError::NotFound(_)) = e
        {
            ApiError::not_found(e.to_string())
        } else if e.is_connection() {
            ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("the fleet's catalog cannot be reached: {e}"),
            )
        } else {
            ApiError::internal(what, &e)
        }
    })
}

/// `GET /api/fleet`.
#[utoipa::path(get, path = "/api/fleet", tag = "fleet",
    responses((status = 200, description = "The fleet's workers and newest batches", body = Fleet),
              (status = 404, description = "This server was started without --catalog"),
              (status = 503, description = "The fleet's catalog cannot be reached")))]
pub async fn get_fleet(State(rig): State<Arc<Rig>>) -> Result<Json<Fleet>, ApiError> {
    let o = with_fleet(&rig, "reading the fleet", |db| {
        rig_fleet::overview::overview(db)
    })
    .await?;
    Ok(Json(o.into()))
}

/// `POST /api/fleet/estop`: latch the e-stop of every worker of the fleet.
#[utoipa::path(post, path = "/api/fleet/estop", tag = "fleet",
    responses((status = 200, description = "Latched; the workers acknowledge within ~0.1 s (GET /api/fleet)", body = Fleet),
              (status = 404, description = "This server was started without --catalog"),
              (status = 503, description = "The fleet's catalog cannot be reached")))]
pub async fn press(State(rig): State<Arc<Rig>>) -> Result<Json<Fleet>, ApiError> {
    set(rig, None, true).await
}

/// `POST /api/fleet/estop/release`: release the fleet's e-stop for every worker.
#[utoipa::path(post, path = "/api/fleet/estop/release", tag = "fleet",
    responses((status = 200, description = "Released", body = Fleet),
              (status = 404, description = "This server was started without --catalog"),
              (status = 503, description = "The fleet's catalog cannot be reached")))]
pub async fn release(State(rig): State<Arc<Rig>>) -> Result<Json<Fleet>, ApiError> {
    set(rig, None, false).await
}

async fn set(
    rig: Arc<Rig>,
    worker: Option<String>,
    latched: bool,
) -> Result<Json<Fleet>, ApiError> {
    let o = with_fleet(&rig, "the fleet's e-stop", move |db| {
        if let Some(name) = &worker {
            // The CLI may latch a name before its worker first starts; the page acts on the
            // workers it lists.
            let known = db
                .run(|c| c.query_opt("SELECT 1 FROM fleet_workers WHERE name = $1", &[name]))?
                .is_some();
            if !known {
                return Err(FleetError::Missing(format!("worker {name}")));
            }
        }
        let note = match (latched, worker.is_some()) {
            (true, false) => "dashboard: press",
            (false, false) => "dashboard: release",
            (true, true) => "dashboard: press for this worker",
            (false, true) => "dashboard: release for this worker",
        };
        rig_fleet::estop::set(db, worker.as_deref(), latched, "dashboard", note)?;
        rig_fleet::overview::overview(db)
    })
    .await?;
    Ok(Json(o.into()))
}

/// A worker's name from the path: what `--name` allows on the command line, within reason.
fn worker_name(p: Result<Path<String>, PathRejection>) -> Result<String, ApiError> {
    let Ok(Path(name)) = p else {
        return Err(ApiError::bad_request(
            "the worker name in the path is not readable",
        ));
    };
    match rig_fleet::worker::name_error(&name) {
        None => Ok(name),
        Some(e) => Err(ApiError::bad_request(e)),
    }
}

/// `POST /api/fleet/workers/{name}/estop`: latch one worker's e-stop (its trials abort, it claims
/// nothing) while the rest of the fleet flies on.
#[utoipa::path(post, path = "/api/fleet/workers/{name}/estop", tag = "fleet",
    params(("name" = String, Path, description = "A worker's name (GET /api/fleet lists them)")),
    responses((status = 200, description = "Latched; the worker acknowledges within ~0.1 s (GET /api/fleet)", body = Fleet),
              (status = 400, description = "Not a worker name", body = ErrorBody),
              (status = 404, description = "No such worker, or this server was started without --catalog", body = ErrorBody),
              (status = 503, description = "The fleet's catalog cannot be reached", body = ErrorBody)))]
pub async fn press_worker(
    State(rig): State<Arc<Rig>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Json<Fleet>, ApiError> {
    let name = worker_name(p)?;
    set(rig, Some(name), true).await
}

/// `POST /api/fleet/workers/{name}/estop/release`: release one worker's own e-stop (the whole
/// fleet's, if latched, still holds it).
#[utoipa::path(post, path = "/api/fleet/workers/{name}/estop/release", tag = "fleet",
    params(("name" = String, Path, description = "A worker's name (GET /api/fleet lists them)")),
    responses((status = 200, description = "Released", body = Fleet),
              (status = 400, description = "Not a worker name", body = ErrorBody),
              (status = 404, description = "No such worker, or this server was started without --catalog", body = ErrorBody),
              (status = 503, description = "The fleet's catalog cannot be reached", body = ErrorBody)))]
pub async fn release_worker(
    State(rig): State<Arc<Rig>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Json<Fleet>, ApiError> {
    let name = worker_name(p)?;
    set(rig, Some(name), false).await
}

/// `GET /api/fleet/batches/{id}/report`: the report of a fleet batch as it stands, built as one
/// rig's is (`rig-server report --catalog URL`), each trial's archive linked through
/// `/api/fleet/trials/{id}/mcap`.
#[utoipa::path(get, path = "/api/fleet/batches/{id}/report", tag = "fleet",
    params(("id" = String, Path, description = "Batch id (1–64 characters of a–z, 0–9 and -)")),
    responses((status = 200, description = "The statistical report as it stands", content_type = "text/html", body = String),
              (status = 400, description = "Not a batch id", body = ErrorBody),
              (status = 404, description = "No such batch, or this server was started without --catalog", body = ErrorBody),
              (status = 503, description = "The fleet's catalog cannot be reached", body = ErrorBody)))]
pub async fn batch_report(
    State(rig): State<Arc<Rig>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = super::batches::batch_id(p)?;
    let here = rig.data_dir.clone();
    let html = with_fleet(&rig, "the fleet batch's report", move |db| {
        let mut report = rig_catalog::batch::build_report(db, &id, &here, false)?;
        for t in &mut report.trials {
            if t.mcap.is_some() {
                t.mcap = Some(format!("/api/fleet/trials/{}/mcap", t.trial_id));
            }
        }
        Ok(rig_catalog::batch::html::render(&report))
    })
    .await?;
    Ok(super::batches::report_page(html))
}

/// `GET /api/fleet/trials/{id}/mcap`: a fleet trial's archive, from the bucket, the shared path
/// or this machine, as a download.
#[utoipa::path(get, path = "/api/fleet/trials/{id}/mcap", tag = "fleet",
    params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)")),
    responses((status = 200, description = "The trial's MCAP archive (opens in Foxglove); Range requests are served",
               content_type = "application/octet-stream", body = Vec<u8>),
              (status = 400, description = "Not a trial id", body = ErrorBody),
              (status = 404, description = "The fleet names no archive for the trial (none yet, its upload failed, or no such trial), or this server was started without --catalog", body = ErrorBody),
              (status = 503, description = "The fleet's catalog cannot be reached", body = ErrorBody)))]
pub async fn trial_mcap(
    State(rig): State<Arc<Rig>>,
    p: Result<Path<String>, PathRejection>,
    req: Request,
) -> Result<Response, ApiError> {
    let id = super::api::trial_id(p)?;
    let trial = id.clone();
    let dir = tempfile::Builder::new()
        .prefix(".fleet-archive-")
        .tempdir_in(&rig.data_dir)
        .map_err(|e| ApiError::internal("a directory for the fleet's archive", &e))?;
    let file = dir.path().join(format!("{id}.mcap"));
    let to = file.clone();
    with_fleet(&rig, "the fleet trial's archive", move |db| {
        let location: Option<String> = db
            .run(|c| {
                c.query_opt(
                    "SELECT mcap FROM fleet_attempts WHERE trial_id = $1",
                    &[&trial],
                )
            })?
            .and_then(|r| r.get(0));
        let location =
            location.ok_or_else(|| FleetError::Missing(format!("archive for trial {trial}")))?;
        rig_fleet::archive::fetch(&location, &to).map(drop)
    })
    .await?;
    // ServeFile opens the file before it answers; the body reads the open file, so the
    // directory may go once the answer is made.
    let resp = super::api::serve_archive(&file, &id, req).await;
    drop(dir);
    Ok(resp)
}
