//! Batches from the dashboard: `POST /api/batches` queues a plan's trials in the catalog, where
//! the one trial worker flies them among single trials, one at a time; the other routes read
//! progress and write the statistical report.

use std::sync::Arc;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use rig_catalog::batch::runner::BatchLock;
use rig_catalog::batch::{BatchError, BatchStatus, Plan, batch_dir};

use super::api::parse_json;
use super::error::ApiError;
use super::error::ErrorBody;
use super::state::{Archive, Queue, Rig};

impl From<BatchError> for ApiError {
    fn from(e: BatchError) -> Self {
        match e {
            BatchError::NotFound(id) => ApiError::not_found(format!("no batch {id}")),
            BatchError::Plan(errs) => {
                let names: Vec<&str> = errs.0.iter().map(|f| f.field.as_str()).collect();
                ApiError::invalid(format!("invalid batch plan: {}", names.join(", ")), errs.0)
            }
            BatchError::Busy { batch_id, .. } => ApiError::new(
                StatusCode::CONFLICT,
                format!("batch {batch_id} is being run by another process"),
            ),
            // A catalog that does not answer is a 503 with its reason, as for the trials.
            BatchError::Catalog(e) => ApiError::from(e),
            other => ApiError::internal("the batch store", &other),
        }
    }
}

/// A checked batch id from the path; it names a directory, so never build a path from anything
/// else.
pub fn batch_id(p: Result<Path<String>, PathRejection>) -> Result<String, ApiError> {
    let Ok(Path(id)) = p else {
        return Err(ApiError::bad_request(
            "the batch id in the path is not readable",
        ));
    };
    // Batch ids (`b<secs>-<hex>`) use the trial ids' alphabet: no `/`, no `.`.
    if rig_host::trial::valid_trial_id(&id) {
        Ok(id)
    } else {
        Err(ApiError::bad_request(format!(
            "{id:?} is not a batch id (1–64 characters of a–z, 0–9 and -)"
        )))
    }
}

/// `POST /api/batches`: check the plan (every bad field at once, 422) and queue its trials;
/// 201 with the batch's status.
#[utoipa::path(post, path = "/api/batches", tag = "batches",
    request_body(content = Plan, content_type = "application/json"),
    responses(
        (status = 201, description = "Its trials are queued", body = BatchStatus),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 403, description = "A board the operator did not allow", body = ErrorBody),
        (status = 415, description = "Not application/json", body = ErrorBody),
        (status = 422, description = "Bad fields, each named", body = ErrorBody),
        (status = 429, description = "The queue would be over its limit", body = ErrorBody),
    ))]
pub async fn create_batch(
    State(queue): State<Arc<Queue>>,
    State(rig): State<Arc<Rig>>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let limits = queue.limits.clone();
    let queued = queue
        .blocking("counting the queue", |q, t| Ok(q.catalog(t).queued()?))
        .await?;
    // Parsing and expanding take CPU in proportion to the plan: off the async workers, so a
    // large plan cannot hold up the e-stop. The queue cap is checked on the plan's size before
    // anything is expanded.
    let (plan, slots) = tokio::task::spawn_blocking(move || {
        let plan: Plan = parse_json(&headers, &body, "batch plan")?;
        // A plan too big or malformed in its size is a 422 naming the field; only a plan this
        // rig could fly meets the queue's cap (429).
        let n = plan.checked_size().map_err(BatchError::from)?;
        limits.check_queue(queued, n)?;
        // Checked here, so a bad plan is a 422 whatever `create` does with it.
        let slots = plan.expand().map_err(BatchError::from)?;
        Ok::<_, ApiError>((plan, slots))
    })
    .await
    .map_err(|e| ApiError::internal("checking the batch plan", &e))??;
    check_boards_and_limits(&queue, &plan, &slots)?;
    let n = slots.len() as u64;
    let data_dir = rig.data_dir.clone();
    let status = queue
        .blocking("queuing a batch", move |q, t| {
            // Queuing never touches the emergency stop: a latched stop holds the batch queued.
            // The catalog's lock is held from the count to the insert, so two plans at once
            // cannot both pass the cap (the count and the insert are one step of this server).
            let (id, status) = {
                let mut catalog = q.catalog(t);
                q.limits.check_queue(catalog.queued()?, n)?;
                q.limits.check_catalog(catalog.total()?, n)?;
                let mut store = catalog.batches();
                let id = store.create(&plan)?;
                let status = store.status(&id)?;
                (id, status)
            };
            // Held while the server lives, so `rig-server batch --resume` elsewhere cannot fly
            // the same trials; a fresh id, so nobody else can hold it yet. Until it is held,
            // the worker leaves the batch's trials queued.
            match BatchLock::acquire(&data_dir, &id) {
                Ok(l) => q.batch_locks(t).push(l),
                Err(e) => tracing::warn!("batch {id}: {e}"),
            }
            Ok(status)
        })
        .await?;
    queue.kick();
    let location = HeaderValue::from_str(&format!("/api/batches/{}", status.batch_id))
        .unwrap_or_else(|_| HeaderValue::from_static("/api/batches"));
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(status),
    )
        .into_response())
}

/// The plan's boards allowed here, and each (controller, scenario)'s trials within this
/// rig's limits (each pair reported once: its slots all have the same length).
fn check_boards_and_limits(
    queue: &Queue,
    plan: &Plan,
    slots: &[rig_catalog::batch::plan::Slot],
) -> Result<(), ApiError> {
    let boards = plan.boards().map_err(BatchError::from)?;
    for (i, board) in boards.iter().enumerate() {
        let field = if i == 0 {
            "board"
        } else {
            "controllers[].board"
        };
        queue.allowed_boards.check(board, field)?;
    }
    let mut over = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for slot in slots {
        if !seen.insert((slot.controller.clone(), slot.scenario.clone())) {
            continue;
        }
        if let Ok(spec) = slot.config.check() {
            let prefix = format!("{} × {}: ", slot.controller, slot.scenario);
            over.extend(queue.limits.check_trial(&spec, &prefix));
        }
    }
    if over.is_empty() {
        return Ok(());
    }
    let names: Vec<&str> = over.iter().map(|f| f.field.as_str()).collect();
    Err(ApiError::invalid(
        format!("batch over this rig's limits: {}", names.join(", ")),
        over,
    ))
}

/// `GET /api/batches`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct BatchList {
    batches: Vec<BatchStatus>,
}

/// `GET /api/batches`: every batch with its progress, newest first.
#[utoipa::path(get, path = "/api/batches", tag = "batches",
    responses((status = 200, description = "Newest first", body = BatchList)))]
pub async fn list_batches(
    State(queue): State<Arc<Queue>>,
) -> Result<Json<impl Serialize>, ApiError> {
    let batches = queue
        .blocking("listing batches", |q, t| {
            let store = q.batches(t);
            Ok(store
                .batch_ids()?
                .iter()
                .map(|id| store.status(id))
                .collect::<Result<_, _>>()?)
        })
        .await?;
    Ok(Json(BatchList { batches }))
}

/// `GET /api/batches/{id}`: progress (done/total, failures, ETA).
#[utoipa::path(get, path = "/api/batches/{id}", tag = "batches", params(("id" = String, Path, description = "Batch id (1–64 characters of a–z, 0–9 and -)")),
    responses(
        (status = 200, body = BatchStatus),
        (status = 400, description = "Not a batch id", body = ErrorBody),
        (status = 404, description = "No such batch", body = ErrorBody),
    ))]
pub async fn get_batch(
    State(queue): State<Arc<Queue>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Json<BatchStatus>, ApiError> {
    let id = batch_id(p)?;
    Ok(Json(
        queue
            .blocking("reading a batch", move |q, t| {
                Ok(q.batches(t).status(&id)?)
            })
            .await?,
    ))
}

/// `GET /api/batches/{id}/report`: write the report of the batch as it stands into
/// `DIR/batches/<id>/report/` (HTML, JSON, CSV, as `rig-server report`) and serve the HTML,
/// its MCAP links pointing at `/api/trials/<id>/mcap`.
#[utoipa::path(get, path = "/api/batches/{id}/report", tag = "batches", params(("id" = String, Path, description = "Batch id (1–64 characters of a–z, 0–9 and -)")),
    responses(
        (status = 200, description = "The statistical report as it stands", content_type = "text/html", body = String),
        (status = 400, description = "Not a batch id", body = ErrorBody),
        (status = 404, description = "No such batch", body = ErrorBody),
    ))]
pub async fn batch_report(
    State(queue): State<Arc<Queue>>,
    State(rig): State<Arc<Rig>>,
    State(archive): State<Arc<Archive>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = batch_id(p)?;
    // 404 before anything touches the disk.
    {
        let id = id.clone();
        queue
            .blocking("reading a batch", move |q, t| {
                Ok(q.batches(t).status(&id)?)
            })
            .await?;
    }
    let data_dir = rig.data_dir.clone();
    let at = queue.catalog_at.clone();
    // Bootstrap resampling takes a while on a big batch: on the archive reader (off the async
    // workers, out of a real-time trial's way), on a store of its own so progress requests are
    // not held behind it.
    let html = archive
        .reader
        .run(move || -> Result<String, BatchError> {
            let mut store = at.batches(&data_dir)?;
            let out = batch_dir(&data_dir, &id).join("report");
            let mut report = rig_catalog::batch::write_report(&mut store, &id, &out, false)?;
            // The files on disk link each MCAP relative to the report directory; served from
            // `/api/batches/<id>/report`, the same page links through the API instead.
            for t in &mut report.trials {
                if t.mcap.is_some() {
                    t.mcap = Some(t.mcap_api.clone());
                }
            }
            Ok(rig_catalog::batch::html::render(&report))
        })
        .await?
        .map_err(|e| ApiError::internal("writing the batch report", &e))??;
    Ok(report_page(html))
}

/// A batch report as served: the document's policy, its one inline script allowed by its hash
/// (the sortable tables), nothing else.
pub fn report_page(html: String) -> Response {
    static POLICY: std::sync::OnceLock<HeaderValue> = std::sync::OnceLock::new();
    let policy = POLICY.get_or_init(|| {
        use base64::Engine as _;
        use sha2::Digest as _;
        let hash = base64::engine::general_purpose::STANDARD.encode(sha2::Sha256::digest(
            rig_catalog::batch::html::SCRIPT.as_bytes(),
        ));
        HeaderValue::from_str(&format!(
            "default-src 'none'; style-src 'unsafe-inline'; script-src 'sha256-{hash}'; \
             object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
        ))
        .unwrap_or_else(|_| HeaderValue::from_static("default-src 'none'"))
    });
    (
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/html; charset=utf-8"),
            ),
            (header::CONTENT_SECURITY_POLICY, policy.clone()),
        ],
        html,
    )
        .into_response()
}
