//! The fleet on the dashboard (`serve --catalog postgres://…`): `GET /api/fleet` (the workers,
//! their heartbeats, what they fly, whether they acknowledged the e-stop; the newest batches)
//! and the fleet's e-stop for every worker (`POST /api/fleet/estop`, `…/estop/release`). A
//! server without a catalog answers 404 naming the flag.
//!
//! Each request opens its own connection on a blocking thread (the page asks every two seconds;
//! the server's own trial is never behind it).

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::Serialize;

use super::AppState;
use super::error::ApiError;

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
        }
    }
}

/// Run `f` on a fresh connection to the fleet's catalog, off the async threads.
async fn with_fleet<T: Send + 'static>(
    state: &AppState,
    what: &'static str,
    f: impl FnOnce(&mut rig_fleet::Db) -> Result<T, rig_fleet::FleetError> + Send + 'static,
) -> Result<T, ApiError> {
    let Some(url) = state.shared.fleet_catalog.clone() else {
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
        if e.is_connection() {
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
pub async fn get_fleet(State(state): State<AppState>) -> Result<Json<Fleet>, ApiError> {
    let o = with_fleet(&state, "reading the fleet", |db| {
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
pub async fn press(State(state): State<AppState>) -> Result<Json<Fleet>, ApiError> {
    set(state, true).await
}

/// `POST /api/fleet/estop/release`: release the fleet's e-stop for every worker.
#[utoipa::path(post, path = "/api/fleet/estop/release", tag = "fleet",
    responses((status = 200, description = "Released", body = Fleet),
              (status = 404, description = "This server was started without --catalog"),
              (status = 503, description = "The fleet's catalog cannot be reached")))]
pub async fn release(State(state): State<AppState>) -> Result<Json<Fleet>, ApiError> {
    set(state, false).await
}

async fn set(state: AppState, latched: bool) -> Result<Json<Fleet>, ApiError> {
    let o = with_fleet(&state, "the fleet's e-stop", move |db| {
        let note = if latched {
            "dashboard: press"
        } else {
            "dashboard: release"
        };
        rig_fleet::estop::set(db, None, latched, "dashboard", note)?;
        rig_fleet::overview::overview(db)
    })
    .await?;
    Ok(Json(o.into()))
}
