//! JSON handlers for trials, the emergency stop and the board panel.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde::de::DeserializeOwned;
use tower::ServiceExt;

use rig_catalog::catalog::{CatalogStatus, NewTrial, TrialFilter, TrialRow};
use rig_core::abort::{Abort, AbortCode};
use rig_core::config::{FieldError, TrialConfig};

use super::desk::Desk;
use super::error::ApiError;
use super::error::ErrorBody;
use super::state::{Archive, BoardState, Panel, Queue, Turn};
use super::sync::lock;

/// A checked trial id from the path; never build a path from anything else.
pub fn trial_id(p: Result<Path<String>, PathRejection>) -> Result<String, ApiError> {
    let Ok(Path(id)) = p else {
        return Err(ApiError::bad_request(
            "the trial id in the path is not readable",
        ));
    };
    if rig_host::trial::valid_trial_id(&id) {
        Ok(id)
    } else {
        Err(ApiError::bad_request(format!(
            "{id:?} is not a trial id (1–64 characters of a–z, 0–9 and -)"
        )))
    }
}

/// The row of a trial, or 404 (on the blocking pool, see [`Queue::blocking`]).
pub async fn find(queue: &Arc<Queue>, id: &str) -> Result<TrialRow, ApiError> {
    let id = id.to_string();
    queue
        .blocking("reading a trial", move |q, t| {
            q.catalog(t)
                .get(&id)?
                .ok_or_else(|| ApiError::not_found(format!("no trial {id}")))
        })
        .await
}

/// Parse the body of `POST /api/trials`, naming the field on a type error or an unknown field.
pub fn parse_config(headers: &HeaderMap, body: &[u8]) -> Result<TrialConfig, ApiError> {
    parse_json(headers, body, "trial configuration")
}

/// The longest error text quoted from the parser, in characters.
const MAX_ERROR_TEXT: usize = 400;

/// `text` cut to about `max` characters by its middle (a quoted value), an ellipsis saying so:
/// its start names the problem, its end what is allowed.
fn clip(text: String, max: usize) -> String {
    let n = text.chars().count();
    if n <= max {
        return text;
    }
    let head: String = text.chars().take(max / 2).collect();
    let tail: String = text.chars().skip(n - max / 2).collect();
    format!("{head}…{tail}")
}

/// Parse a JSON body; `what` names it in errors ("trial configuration", "batch plan"). A type
/// error or an unknown field is a 422 naming the field; anything not JSON is a 400 or 415.
pub fn parse_json<T: DeserializeOwned>(
    headers: &HeaderMap,
    body: &[u8],
    what: &str,
) -> Result<T, ApiError> {
    let is_json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| {
            v.trim_start()
                .to_ascii_lowercase()
                .starts_with("application/json")
        });
    if !is_json {
        // Also keeps a cross-site form post from starting motors: JSON needs a CORS preflight.
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            format!("send the {what} as Content-Type: application/json"),
        ));
    }
    let de = &mut serde_json::Deserializer::from_slice(body);
    match serde_path_to_error::deserialize::<_, T>(&mut *de) {
        // Only whitespace may follow the value: not a second document, not garbage.
        Ok(c) => match de.end() {
            Ok(()) => Ok(c),
            Err(e) => Err(ApiError::bad_request(format!("malformed JSON: {e}"))),
        },
        Err(e) => {
            let path = e.path().to_string();
            let inner = e.into_inner();
            if inner.is_syntax() || inner.is_eof() || inner.is_io() {
                return Err(ApiError::bad_request(format!("malformed JSON: {inner}")));
            }
            // A value quoted back (an unknown variant of a megabyte) is cut short.
            let text = clip(inner.to_string(), MAX_ERROR_TEXT);
            // For an unknown key the path ends at the struct holding it; name the key itself.
            // (Plan entries parse their configuration from a map, so the key may sit in the
            // message after a prefix rather than at its start.)
            let key = text
                .split_once("unknown field `")
                .and_then(|(_, r)| r.split_once('`'))
                .map(|(key, _)| key);
            let field = match key {
                Some(key) if path == "." => key.to_string(),
                Some(key) if !path.ends_with(key) => format!("{path}.{key}"),
                _ => path,
            };
            Err(ApiError::invalid(
                format!("invalid {what}: {field}: {text}"),
                vec![FieldError {
                    field,
                    message: text,
                }],
            ))
        }
    }
}

/// `POST /api/trials`: check and queue; 201 with the row.
#[utoipa::path(post, path = "/api/trials", tag = "trials",
    request_body(content = TrialConfig, content_type = "application/json"),
    responses(
        (status = 201, description = "Queued", body = TrialRow),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 403, description = "A board the operator did not allow, or another origin", body = ErrorBody),
        (status = 415, description = "Not application/json", body = ErrorBody),
        (status = 422, description = "Bad fields, each named", body = ErrorBody),
        (status = 429, description = "The queue is full", body = ErrorBody),
    ))]
pub async fn create_trial(
    State(queue): State<Arc<Queue>>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    // Parsing and checking take CPU in proportion to the body: off the async workers, so a
    // large body cannot hold up the e-stop.
    let (config, spec) = tokio::task::spawn_blocking(move || {
        let config = parse_config(&headers, &body)?;
        let spec = config.check().map_err(|e| {
            let names: Vec<&str> = e.0.iter().map(|f| f.field.as_str()).collect();
            ApiError::invalid(
                format!("invalid trial configuration: {}", names.join(", ")),
                e.0,
            )
        })?;
        Ok::<_, ApiError>((config, spec))
    })
    .await
    .map_err(|e| ApiError::internal("checking the trial", &e))??;
    queue.allowed_boards.check(&spec.board, "board")?;
    let over = queue.limits.check_trial(&spec, "");
    if !over.is_empty() {
        let names: Vec<&str> = over.iter().map(|f| f.field.as_str()).collect();
        return Err(ApiError::invalid(
            format!("trial over this rig's limits: {}", names.join(", ")),
            over,
        ));
    }
    let id = rig_host::trial::new_trial_id();
    // Queuing never touches the emergency stop: a latched stop holds the new trial queued.
    let row = {
        let id = id.clone();
        queue
            .blocking("queuing a trial", move |q, t| {
                let catalog = q.catalog(t);
                q.limits.check_queue(catalog.queued()?, 1)?;
                q.limits.check_catalog(catalog.total()?, 1)?;
                catalog.enqueue(&NewTrial {
                    id: &id,
                    config: &config,
                    spec: &spec,
                    batch_id: None,
                })?;
                catalog
                    .get(&id)?
                    .ok_or_else(|| ApiError::internal("queuing the trial", &"row vanished"))
            })
            .await?
    };
    queue.kick();
    let location = HeaderValue::from_str(&format!("/api/trials/{id}"))
        .unwrap_or_else(|_| HeaderValue::from_static("/api/trials"));
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(row),
    )
        .into_response())
}

/// `GET /api/trials`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct TrialList {
    trials: Vec<TrialRow>,
}

/// `GET /api/trials?status=&controller=&scenario=&board=&batch_id=&limit=&offset=`.
#[utoipa::path(get, path = "/api/trials", tag = "trials", params(TrialFilter),
    responses(
        (status = 200, description = "Newest first", body = TrialList),
        (status = 400, description = "A bad query", body = ErrorBody),
    ))]
pub async fn list_trials(
    State(queue): State<Arc<Queue>>,
    q: Result<Query<TrialFilter>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(filter) = q.map_err(|e| {
        let statuses: Vec<&str> = CatalogStatus::ALL.iter().map(|s| s.name()).collect();
        ApiError::bad_request(format!(
            "{} (filters: status={}, controller, scenario, board, batch_id, limit, offset)",
            e.body_text(),
            statuses.join("|")
        ))
    })?;
    // A thousand rows are read and serialised on the blocking pool: a long list never holds an
    // async worker.
    let body = queue
        .blocking("listing trials", move |q, t| {
            let trials = q.catalog(t).list(&filter)?;
            serde_json::to_vec(&TrialList { trials })
                .map_err(|e| ApiError::internal("writing the trial list", &e))
        })
        .await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        body,
    )
        .into_response())
}

/// `GET /api/trials/{id}`.
#[utoipa::path(get, path = "/api/trials/{id}", tag = "trials", params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)")),
    responses(
        (status = 200, body = TrialRow),
        (status = 400, description = "Not a trial id", body = ErrorBody),
        (status = 404, description = "No such trial", body = ErrorBody),
    ))]
pub async fn get_trial(
    State(queue): State<Arc<Queue>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Json<TrialRow>, ApiError> {
    let id = trial_id(p)?;
    Ok(Json(find(&queue, &id).await?))
}

/// `GET /api/trials/{id}/mcap`: the archive as a download.
#[utoipa::path(get, path = "/api/trials/{id}/mcap", tag = "trials", params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)")),
    responses(
        (status = 200, description = "The trial's MCAP archive (opens in Foxglove); Range requests are served",
         content_type = "application/octet-stream", body = Vec<u8>),
        (status = 400, description = "Not a trial id", body = ErrorBody),
        (status = 404, description = "No such trial, or no archive yet", body = ErrorBody),
    ))]
pub async fn trial_mcap(
    State(queue): State<Arc<Queue>>,
    State(archive): State<Arc<Archive>>,
    p: Result<Path<String>, PathRejection>,
    req: Request,
) -> Result<Response, ApiError> {
    let id = trial_id(p)?;
    let row = find(&queue, &id).await?;
    if !row.has_mcap {
        return Err(ApiError::not_found(format!(
            "trial {id} has no archive (it is {})",
            row.status.name()
        )));
    }
    let path = archive.mcap_dir.join(format!("{id}.mcap"));
    if !path.is_file() {
        return Err(ApiError::not_found(format!(
            "the archive of trial {id} is gone from disk"
        )));
    }
    Ok(serve_archive(&path, &id, req).await)
}

/// Trial `id`'s archive at `path` as a download: streamed, Range requests answered.
pub async fn serve_archive(path: &std::path::Path, id: &str, req: Request) -> Response {
    // ServeFile streams the file and answers range requests.
    let served = tower_http::services::ServeFile::new(path)
        .oneshot(req)
        .await;
    // ServeFile reports I/O errors as responses; its error type is Infallible.
    let mut resp = served.unwrap_or_else(|never| match never {});
    if resp.status().is_success() {
        // MCAP has no registered media type; octet-stream makes browsers download it.
        let h = resp.headers_mut();
        h.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/octet-stream"),
        );
        if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{id}.mcap\"")) {
            h.insert(header::CONTENT_DISPOSITION, v);
        }
    }
    resp.into_response()
}

/// `POST /api/trials/{id}/stop`: a running trial is told to stop (202); a queued one is
/// cancelled (200); a finished one is a 409.
#[utoipa::path(post, path = "/api/trials/{id}/stop", tag = "trials", params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)")),
    responses(
        (status = 200, description = "A queued trial, cancelled", body = TrialRow),
        (status = 202, description = "The running trial is told to stop: it disarms at its next period", body = TrialRow),
        (status = 400, description = "Not a trial id", body = ErrorBody),
        (status = 404, description = "No such trial", body = ErrorBody),
        (status = 409, description = "Already finished", body = ErrorBody),
    ))]
pub async fn stop_trial(
    State(queue): State<Arc<Queue>>,
    p: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let id = trial_id(p)?;
    queue
        .blocking("stopping a trial", move |q, t| stop_on(q, t, &id))
        .await
}

fn stop_on(queue: &Queue, turn: &mut Turn, id: &str) -> Result<Response, ApiError> {
    // Held to the end, so the worker cannot start a queued trial while it is being cancelled.
    let mut running = queue.running(turn);
    let flying = running
        .as_ref()
        .filter(|r| r.id == id)
        .inspect(|r| r.ctl.stop.store(true, Ordering::Relaxed))
        .is_some();
    let catalog = running.catalog();
    let row = catalog
        .get(id)?
        .ok_or_else(|| ApiError::not_found(format!("no trial {id}")))?;
    match row.status {
        // The worker records the end before it lets go of the trial: finished is finished.
        CatalogStatus::Queued | CatalogStatus::Running if flying => {
            Ok((StatusCode::ACCEPTED, Json(row)).into_response())
        }
        CatalogStatus::Queued => {
            catalog.abort(
                id,
                &Abort::new(AbortCode::OperatorStop, "stopped before it started"),
            )?;
            let row = catalog.get(id)?.unwrap_or(row);
            Ok((StatusCode::OK, Json(row)).into_response())
        }
        status => Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("trial {id} is already {}", status.name()),
        )),
    }
}

/// Longest delay an injected disturbance may wait before it starts, s.
const INJECT_MAX_DELAY_S: f64 = 60.0;

/// `POST /api/trials/{id}/inject`: add a disturbance to the running trial at its next period.
/// The body is one event of a schedule (`{"kind": "torque-pulse", "start_s": 0,
/// "duration_s": 0.2, "torque_body_nm": [0.01, 0, 0]}`), its `start_s` counted from the
/// period it lands in. Recorded as an `inject` event in the trial's archive.
#[utoipa::path(post, path = "/api/trials/{id}/inject", tag = "trials", params(("id" = String, Path, description = "Trial id (1–64 characters of a–z, 0–9 and -)")),
    request_body(content = plant_model::Event, content_type = "application/json"),
    responses(
        (status = 202, description = "Lands at the trial's next period", body = Object),
        (status = 400, description = "Not a trial id, or not JSON", body = ErrorBody),
        (status = 404, description = "No such trial", body = ErrorBody),
        (status = 409, description = "The trial is not running", body = ErrorBody),
        (status = 415, description = "Not application/json", body = ErrorBody),
        (status = 422, description = "A bad disturbance, its field named", body = ErrorBody),
        (status = 429, description = "Too many disturbances wait for the next period", body = ErrorBody),
    ))]
pub async fn inject(
    State(queue): State<Arc<Queue>>,
    p: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let id = trial_id(p)?;
    // The trial first (404, 409), the body after: as for every route with an id.
    let is_running = {
        let id = id.clone();
        queue
            .blocking("finding the running trial", move |q, t| {
                Ok(q.running(t).as_ref().is_some_and(|r| r.id == id))
            })
            .await?
    };
    if !is_running {
        return Err(not_running(&queue, &id).await);
    }
    let event: plant_model::Event = parse_json(&headers, &body, "disturbance")?;
    let (start, _) = event.window();
    if !(start.is_finite() && (0.0..=INJECT_MAX_DELAY_S).contains(&start)) {
        return Err(ApiError::invalid(
            "invalid disturbance: start_s",
            vec![FieldError {
                field: "start_s".into(),
                message: format!(
                    "{start} s: an injected disturbance starts 0–{INJECT_MAX_DELAY_S} s after \
                     the period it lands in"
                ),
            }],
        ));
    }
    if let Err(e) = event.validate(f64::INFINITY) {
        return Err(ApiError::invalid(
            format!("invalid disturbance: {e}"),
            vec![FieldError {
                field: event.kind().into(),
                message: e.to_string(),
            }],
        ));
    }
    let landed = {
        let id = id.clone();
        queue
            .blocking("injecting a disturbance", move |q, t| {
                let running = q.running(t);
                let Some(r) = running.as_ref().filter(|r| r.id == id) else {
                    return Ok(None);
                };
                let mut pending = lock(&r.ctl.inject);
                if pending.len() >= rig_core::engine::MAX_PENDING_INJECTIONS {
                    return Err(ApiError::new(
                        StatusCode::TOO_MANY_REQUESTS,
                        format!(
                            "{} disturbances are already waiting for trial {id}'s next period",
                            pending.len()
                        ),
                    ));
                }
                let kind = event.kind();
                pending.push(event);
                Ok(Some(kind))
            })
            .await?
    };
    match landed {
        Some(kind) => Ok((
            StatusCode::ACCEPTED,
            Json(serde_json::json!({ "trial_id": id, "injected": kind })),
        )
            .into_response()),
        // It ended while the body was read.
        None => Err(not_running(&queue, &id).await),
    }
}

/// Why a disturbance cannot go into trial `id`: unknown (404) or not running (409).
async fn not_running(queue: &Arc<Queue>, id: &str) -> ApiError {
    match find(queue, id).await {
        Err(e) => e,
        Ok(row) => ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "trial {id} is {}: a disturbance goes only into a running trial",
                row.status.name()
            ),
        ),
    }
}

/// `GET /api/board`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct BoardPanel {
    #[serde(flatten)]
    board: BoardState,
    /// The emergency stop is latched: nothing arms until a person releases it
    /// (`POST /api/estop/release`, `rig-server estop release`); kept across restarts.
    estop_latched: bool,
    /// The queue is held: queued trials wait for `POST /api/queue/resume` (after a restart that
    /// found work queued, after a release of the emergency stop, or on request).
    queue_paused: bool,
    /// Queued trials; `null` when the catalog did not answer (`catalog_error` says why).
    queued: Option<u64>,
    /// Why the catalog could not be read for this answer, when it could not.
    catalog_error: Option<String>,
    /// The watched board (`serve --watch-board`), as last seen while no trial ran.
    watch: Option<super::board_watch::WatchState>,
}

/// How long the board panel waits for the queue's count: the panel answers, without it, when
/// the catalog does not.
const BOARD_PANEL_WAIT: std::time::Duration = std::time::Duration::from_millis(500);

/// `GET /api/board`.
#[utoipa::path(get, path = "/api/board", tag = "rig",
    responses((status = 200, description = "The board, its link and the latch", body = BoardPanel)))]
pub async fn board(
    State(panel): State<Arc<Panel>>,
    State(queue): State<Arc<Queue>>,
    State(desk): State<Arc<Desk>>,
) -> Result<Json<impl Serialize>, ApiError> {
    let mut board = panel.get();
    board.paused_reason = queue.held_because();
    // The panel shows the latch and the board whatever the catalog is doing: a catalog that
    // does not answer leaves only the queue's count unknown.
    let (queued, catalog_error) = match queue
        .blocking_for(BOARD_PANEL_WAIT, "counting the queue", |q, t| {
            Ok(q.catalog(t).queued()?)
        })
        .await
    {
        Ok(q) => (Some(q), None),
        Err(e) => (None, Some(e.message)),
    };
    Ok(Json(BoardPanel {
        board,
        catalog_error,
        estop_latched: desk.latched(),
        queue_paused: queue.paused(),
        queued,
        watch: panel.watch.as_ref().map(|w| w.state()),
    }))
}

/// Unknown `/api/...` path.
pub async fn api_not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::not_found(format!("no API route {}", uri.path()))
}
