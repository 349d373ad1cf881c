//! The API's error: a status and a message that tells the client what it did wrong (and, for a
//! trial configuration, every bad field), never internal detail.

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use rig_core::config::FieldError;

/// An API error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// What went wrong.
    pub message: String,
    /// The bad fields of a configuration, if that was the problem.
    pub fields: Vec<FieldError>,
}

/// The body of every error answer under `/api`.
#[derive(Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// What went wrong, for people.
    pub error: String,
    /// The bad fields of a configuration or plan, each with what is allowed (422 only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fields: Vec<FieldError>,
}

impl ApiError {
    /// An error with no field list.
    pub fn new(status: StatusCode, message: impl Into<String>) -> Self {
        Self {
            status,
            message: message.into(),
            fields: Vec::new(),
        }
    }

    /// 400.
    pub fn bad_request(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, message)
    }

    /// 404.
    pub fn not_found(message: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, message)
    }

    /// 422 naming the bad fields.
    pub fn invalid(message: impl Into<String>, fields: Vec<FieldError>) -> Self {
        Self {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            message: message.into(),
            fields,
        }
    }

    /// 500: logged here, and the client only learns that the server failed.
    pub fn internal(what: &str, err: &dyn std::fmt::Display) -> Self {
        tracing::error!("{what}: {err}");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("{what} failed on the server"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: self.message,
            fields: self.fields,
        };
        let mut resp = (self.status, Json(body)).into_response();
        if self.status == StatusCode::SERVICE_UNAVAILABLE {
            resp.headers_mut().insert(
                axum::http::header::RETRY_AFTER,
                axum::http::HeaderValue::from_static("1"),
            );
        }
        resp
    }
}

impl From<super::reader::Busy> for ApiError {
    fn from(e: super::reader::Busy) -> Self {
        Self::new(StatusCode::SERVICE_UNAVAILABLE, e.to_string())
    }
}

impl From<rig_catalog::catalog::CatalogError> for ApiError {
    fn from(e: rig_catalog::catalog::CatalogError) -> Self {
        use rig_catalog::catalog::CatalogError;
        use rig_catalog::db::DbError;
        match &e {
            // A database that does not answer is the service's state, not the server's bug:
            // 503 with the reason, and the client may try again.
            CatalogError::Db {
                source: DbError::Unresponsive(why),
                ..
            } => Self::new(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("the trial catalog is not answering: {why}"),
            ),
            _ => Self::internal("the trial catalog", &e),
        }
    }
}

/// Largest request body the API reads (a trial with a schedule of [`rig_core::config::MAX_EVENTS`]
/// events is ~80 KiB).
pub const MAX_BODY: usize = 1 << 20;

/// Middleware: an error answer under `/api` that is not already the API's JSON (axum's own
/// 405, 413, extractor rejections, a file server's 416, `/api/` itself) becomes
/// `{"error": ...}` with the same status and the headers that explain it (`Allow`,
/// `Content-Range`, `Retry-After`). The page's answers are left alone.
pub async fn json_errors(req: axum::extract::Request, next: axum::middleware::Next) -> Response {
    use axum::http::header;
    let api = req.uri().path().starts_with("/api");
    let resp = next.run(req).await;
    let status = resp.status();
    if !api || !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, 4096)
        .await
        .ok()
        .map(|b| String::from_utf8_lossy(&b).trim().to_string())
        .filter(|t| !t.is_empty());
    let allow = parts
        .headers
        .get(header::ALLOW)
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let message = match (status, allow) {
        (StatusCode::METHOD_NOT_ALLOWED, Some(allow)) => {
            format!("this route takes {allow} only")
        }
        (StatusCode::PAYLOAD_TOO_LARGE, _) => {
            format!("the request body is over {} KiB", MAX_BODY >> 10)
        }
        (_, _) => text.unwrap_or_else(|| {
            status
                .canonical_reason()
                .unwrap_or("request refused")
                .to_string()
        }),
    };
    let mut out = ApiError::new(status, message).into_response();
    for h in [header::ALLOW, header::CONTENT_RANGE, header::RETRY_AFTER] {
        if let Some(v) = parts.headers.get(&h) {
            out.headers_mut().insert(h, v.clone());
        }
    }
    out
}
