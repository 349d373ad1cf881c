//! Who may drive the rig. On loopback without a token anyone local may (but only through a
//! loopback `Host`, so a web page elsewhere cannot reach in by DNS rebinding); with a token every
//! API call and the WebSocket must present it as `Authorization: Bearer` or the login cookie.

use std::net::SocketAddr;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::AppState;
use super::error::ApiError;

/// Name of the login cookie.
pub const COOKIE: &str = "hilrig_token";

/// Shortest token accepted: a guessable token on an open port would drive real motors.
pub const MIN_TOKEN_LEN: usize = 16;

/// Why the server refuses to start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BindError {
    /// Not loopback and no token.
    #[error(
        "refusing to listen on {addr} without a token: this page drives real motors; \
         pass --token (or set HILRIG_TOKEN), or bind 127.0.0.1"
    )]
    NeedsToken {
        /// The address asked for.
        addr: SocketAddr,
    },
    /// The token is too short or has characters a cookie cannot carry.
    #[error(
        "the token must be at least {MIN_TOKEN_LEN} printable ASCII characters without spaces, \
         quotes, commas, semicolons or backslashes"
    )]
    BadToken,
}

/// Whether the server may listen on `addr` with `token`.
pub fn check_bind(addr: &SocketAddr, token: Option<&str>) -> Result<(), BindError> {
    if let Some(t) = token {
        let cookie_safe = t
            .bytes()
            .all(|b| b.is_ascii_graphic() && !matches!(b, b'"' | b',' | b';' | b'\\'));
        if t.len() < MIN_TOKEN_LEN || !cookie_safe {
            return Err(BindError::BadToken);
        }
        return Ok(());
    }
    if addr.ip().is_loopback() {
        Ok(())
    } else {
        Err(BindError::NeedsToken { addr: *addr })
    }
}

/// Compares without stopping at the first differing byte, so timing does not leak the token.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

fn presented(headers: &HeaderMap, token: &str) -> bool {
    let bearer = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .is_some_and(|v| same(v.trim().as_bytes(), token.as_bytes()));
    bearer
        || headers
            .get_all(header::COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(';'))
            .filter_map(|kv| kv.trim().split_once('='))
            .any(|(k, v)| k == COOKIE && same(v.as_bytes(), token.as_bytes()))
}

fn loopback_host(headers: &HeaderMap) -> bool {
    let Some(host) = headers.get(header::HOST) else {
        // Only non-browser clients omit Host; browsers (the rebinding risk) always send it.
        return true;
    };
    let Ok(host) = host.to_str() else {
        return false;
    };
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(h, _)| h)
    };
    name == "localhost"
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Middleware on `/api`: 401 without the token, 403 for a foreign `Host` on an open server.
pub async fn require(State(state): State<AppState>, req: Request, next: Next) -> Response {
    match state.token() {
        Some(token) => {
            if !presented(req.headers(), token) {
                return ApiError::new(
                    StatusCode::UNAUTHORIZED,
                    "this rig needs its token: Authorization: Bearer TOKEN, or log in",
                )
                .into_response();
            }
        }
        None => {
            if !loopback_host(req.headers()) {
                return ApiError::new(
                    StatusCode::FORBIDDEN,
                    "this rig serves loopback only; open it as http://127.0.0.1:PORT",
                )
                .into_response();
            }
        }
    }
    next.run(req).await
}

/// The login form.
#[derive(Deserialize)]
pub struct Login {
    /// The token.
    pub token: String,
}

/// `POST /api/login` (form `token=...`): sets the cookie and sends the browser to the page.
pub async fn login(State(state): State<AppState>, form: axum::Form<Login>) -> Response {
    let Some(token) = state.token() else {
        return (StatusCode::SEE_OTHER, [(header::LOCATION, "/")]).into_response();
    };
    if !same(form.token.as_bytes(), token.as_bytes()) {
        return ApiError::new(StatusCode::UNAUTHORIZED, "wrong token").into_response();
    }
    let cookie = format!("{COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict");
    let Ok(cookie) = HeaderValue::from_str(&cookie) else {
        return ApiError::new(StatusCode::BAD_REQUEST, "token cannot be a cookie").into_response();
    };
    (
        StatusCode::SEE_OTHER,
        [
            (header::SET_COOKIE, cookie),
            (header::LOCATION, HeaderValue::from_static("/")),
        ],
    )
        .into_response()
}

/// `POST /api/logout`: clears the cookie.
pub async fn logout() -> Response {
    let cookie = format!("{COOKIE}=; Path=/; HttpOnly; SameSite=Strict; Max-Age=0");
    match HeaderValue::from_str(&cookie) {
        Ok(v) => (StatusCode::NO_CONTENT, [(header::SET_COOKIE, v)]).into_response(),
        Err(_) => StatusCode::NO_CONTENT.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_needs_no_token_but_anything_else_does() {
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let lo6: SocketAddr = "[::1]:8080".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let lan: SocketAddr = "192.168.1.20:8080".parse().unwrap();
        assert_eq!(check_bind(&lo, None), Ok(()));
        assert_eq!(check_bind(&lo6, None), Ok(()));
        assert_eq!(
            check_bind(&any, None),
            Err(BindError::NeedsToken { addr: any })
        );
        assert_eq!(
            check_bind(&lan, None),
            Err(BindError::NeedsToken { addr: lan })
        );
        assert!(
            check_bind(&any, None)
                .unwrap_err()
                .to_string()
                .contains("--token")
        );
        assert_eq!(check_bind(&any, Some("0123456789abcdef")), Ok(()));
        assert_eq!(check_bind(&any, Some("short")), Err(BindError::BadToken));
        assert_eq!(
            check_bind(&any, Some("0123456789abcdef;x")),
            Err(BindError::BadToken)
        );
    }

    #[test]
    fn token_is_read_from_bearer_or_cookie() {
        let t = "0123456789abcdef";
        let mut h = HeaderMap::new();
        assert!(!presented(&h, t));
        h.insert(
            header::AUTHORIZATION,
            HeaderValue::from_static("Bearer 0123456789abcdef"),
        );
        assert!(presented(&h, t));
        h.insert(
            header::AUTHORIZATION,
            HeaderValue::from_static("Bearer 0123456789abcdeX"),
        );
        assert!(!presented(&h, t));
        h.remove(header::AUTHORIZATION);
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("a=b; hilrig_token=0123456789abcdef"),
        );
        assert!(presented(&h, t));
    }

    #[test]
    fn only_loopback_hosts_pass_without_a_token() {
        let mut h = HeaderMap::new();
        for (host, ok) in [
            ("127.0.0.1:8080", true),
            ("localhost:8080", true),
            ("[::1]:8080", true),
            ("localhost", true),
            ("evil.example:8080", false),
            ("10.0.0.1", false),
        ] {
            h.insert(header::HOST, HeaderValue::from_static(host));
            assert_eq!(loopback_host(&h), ok, "{host}");
        }
    }
}
