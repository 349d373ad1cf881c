//! Who may drive the rig. On loopback without a token anyone local may (but only through a
//! loopback `Host`, so a web page elsewhere cannot reach in by DNS rebinding); with a token every
//! API call and the WebSocket must present it as `Authorization: Bearer` or the login cookie.

use std::net::SocketAddr;

use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};
use axum_extra::extract::cookie::{Cookie, CookieJar, SameSite};
use axum_extra::headers::authorization::Bearer;
use axum_extra::headers::{Authorization, HeaderMapExt};
use hmac::{Hmac, KeyInit, Mac};
use serde::Deserialize;
use sha2::Sha256;
use subtle::ConstantTimeEq;

use super::error::ApiError;
use super::error::ErrorBody;
use super::state::Access;

/// Name of the login cookie.
pub const COOKIE: &str = "hilrig_token";

/// Logins tried in a burst before the rate limit holds them to one a second.
pub const LOGINS_BURST: u32 = 10;

/// The login's rate limit: [`LOGINS_BURST`] at once, then one a second, for all clients
/// together.
pub fn login_limiter() -> governor::DefaultDirectRateLimiter {
    use std::num::NonZeroU32;
    let one = NonZeroU32::MIN;
    let burst = NonZeroU32::new(LOGINS_BURST).unwrap_or(one);
    governor::RateLimiter::direct(governor::Quota::per_second(one).allow_burst(burst))
}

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

/// Equal in constant time (for equal lengths; a length difference shows, a token's content
/// does not).
fn same(a: &[u8], b: &[u8]) -> bool {
    a.ct_eq(b).into()
}

/// The login cookie's value: an HMAC of a fixed label keyed by the token, so the cookie never
/// carries the token itself (a leaked cookie does not give the bearer token), it outlives a
/// restart, and changing the token ends every session.
pub fn session_value(token: &str) -> String {
    let Ok(mut mac) = Hmac::<Sha256>::new_from_slice(token.as_bytes()) else {
        // HMAC takes keys of any length; this branch cannot be reached.
        return String::new();
    };
    mac.update(b"hilrig dashboard session v1");
    mac.finalize()
        .into_bytes()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn presented(headers: &HeaderMap, token: &str) -> bool {
    let bearer = headers
        .typed_get::<Authorization<Bearer>>()
        .is_some_and(|a| same(a.token().as_bytes(), token.as_bytes()));
    bearer
        || CookieJar::from_headers(headers)
            .get(COOKIE)
            .is_some_and(|c| same(c.value().as_bytes(), session_value(token).as_bytes()))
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

/// 401 without the token, 403 for a foreign `Host` on an open server.
fn token_rule(token: Option<&str>, headers: &HeaderMap) -> Result<(), ApiError> {
    match token {
        Some(token) if !presented(headers, token) => Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "this rig needs its token: Authorization: Bearer TOKEN, or log in",
        )),
        None if !loopback_host(headers) => Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "this rig serves loopback only; open it as http://127.0.0.1:PORT",
        )),
        _ => Ok(()),
    }
}

/// Every rule an API call obeys, for a request read outside the router (the front door's
/// e-stop): the same-origin rule, then the token (or loopback `Host`).
pub fn admit(token: Option<&str>, method: &Method, headers: &HeaderMap) -> Result<(), ApiError> {
    if let Some(why) = cross_origin_refusal(method, headers) {
        return Err(ApiError::new(StatusCode::FORBIDDEN, why));
    }
    token_rule(token, headers)
}

/// Middleware on `/api`: [`token_rule`].
pub async fn require(
    State(access): State<std::sync::Arc<Access>>,
    req: Request,
    next: Next,
) -> Response {
    if let Err(e) = token_rule(access.token.as_deref(), req.headers()) {
        return e.into_response();
    }
    next.run(req).await
}

/// Why a request from a browser page is refused, if it is: a request that changes state, or a
/// WebSocket upgrade, must come from the rig's own page. `Sec-Fetch-Site: cross-site` or
/// `same-site`, or an `Origin` other than the one the request is addressed to, is refused.
/// Clients that send neither header (curl, scripts) are not browsers and keep the other rules.
pub fn cross_origin_refusal(method: &Method, headers: &HeaderMap) -> Option<String> {
    let changes_state = !matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS);
    let upgrade = headers
        .get(header::UPGRADE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("websocket"));
    if !changes_state && !upgrade {
        return None;
    }
    if let Some(site) = headers.get("sec-fetch-site") {
        let site = site.to_str().unwrap_or("unreadable");
        if site.eq_ignore_ascii_case("cross-site") || site.eq_ignore_ascii_case("same-site") {
            return Some(format!(
                "refused by the same-origin rule: Sec-Fetch-Site is {site}; this rig takes \
                 commands only from its own page"
            ));
        }
    }
    let origin = headers.get(header::ORIGIN)?;
    let origin = origin.to_str().unwrap_or("unreadable");
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    let own = host.is_some_and(|host| {
        ["http://", "https://"].iter().any(|scheme| {
            origin.len() == scheme.len() + host.len()
                && origin[..scheme.len()].eq_ignore_ascii_case(scheme)
                && origin[scheme.len()..].eq_ignore_ascii_case(host)
        })
    });
    if own {
        None
    } else {
        Some(format!(
            "refused by the same-origin rule: Origin {origin} is not this rig's page (http://{}); \
             other pages may not drive the rig",
            host.unwrap_or("?")
        ))
    }
}

/// Whether a GET of `path` makes the server work for it: a batch report is written to disk
/// and its statistics run; a series decodes an archive in a child process. Such GETs are held
/// to the same-origin rule as a POST is, so another page cannot make the rig do the work.
pub fn get_runs_work(path: &str) -> bool {
    path.starts_with("/api/") && (path.ends_with("/report") || path.ends_with("/series"))
}

/// Middleware on every route: [`cross_origin_refusal`] as a 403 (a GET that runs work,
/// [`get_runs_work`], counted as a change).
pub async fn same_origin(req: Request, next: Next) -> Response {
    let method = if req.method() == Method::GET && get_runs_work(req.uri().path()) {
        &Method::POST
    } else {
        req.method()
    };
    if let Some(why) = cross_origin_refusal(method, req.headers()) {
        return ApiError::new(StatusCode::FORBIDDEN, why).into_response();
    }
    next.run(req).await
}

/// Whether the browser reached us over TLS (directly or through a proxy that says so): the
/// cookie is then `Secure`.
fn over_tls(headers: &HeaderMap) -> bool {
    headers
        .get("x-forwarded-proto")
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("https"))
}

/// The login form.
#[derive(Deserialize, utoipa::ToSchema)]
pub struct Login {
    /// The token.
    pub token: String,
}

/// `POST /api/login` (form `token=...`): sets the session cookie and sends the browser to the
/// page.
#[utoipa::path(post, path = "/api/login", tag = "auth",
    request_body(content = Login, content_type = "application/x-www-form-urlencoded"),
    responses(
        (status = 303, description = "The cookie is set (or the server has no token); to the page"),
        (status = 401, description = "Wrong token", body = ErrorBody),
        (status = 415, description = "Not a form", body = ErrorBody),
        (status = 422, description = "No token field", body = ErrorBody),
    ))]
pub async fn login(
    State(access): State<std::sync::Arc<Access>>,
    headers: HeaderMap,
    jar: CookieJar,
    form: axum::Form<Login>,
) -> Response {
    let Some(token) = access.token.as_deref() else {
        return Redirect::to("/").into_response();
    };
    if access.logins.check().is_err() {
        let mut refused = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            format!(
                "more than {LOGINS_BURST} logins in a row; one more each second (a token is not \
                 guessed by trying)"
            ),
        )
        .into_response();
        refused.headers_mut().insert(
            header::RETRY_AFTER,
            axum::http::HeaderValue::from_static("1"),
        );
        return refused;
    }
    if !same(form.token.as_bytes(), token.as_bytes()) {
        return ApiError::new(StatusCode::UNAUTHORIZED, "wrong token").into_response();
    }
    let cookie = Cookie::build((COOKIE, session_value(token)))
        .path("/")
        .http_only(true)
        .same_site(SameSite::Strict)
        .secure(over_tls(&headers));
    (jar.add(cookie), Redirect::to("/")).into_response()
}

/// `POST /api/logout`: clears the cookie.
#[utoipa::path(post, path = "/api/logout", tag = "auth",
    responses((status = 204, description = "The cookie is cleared")))]
pub async fn logout(jar: CookieJar) -> Response {
    let gone = Cookie::build((COOKIE, ""))
        .path("/")
        .http_only(true)
        .same_site(SameSite::Strict);
    (StatusCode::NO_CONTENT, jar.remove(gone)).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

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
        // The raw token is not a session.
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("a=b; hilrig_token=0123456789abcdef"),
        );
        assert!(!presented(&h, t));
        let session = session_value(t);
        assert_eq!(session.len(), 64);
        assert!(!session.contains(t));
        assert_ne!(session, session_value("0123456789abcdeX"));
        h.insert(
            header::COOKIE,
            HeaderValue::from_str(&format!("a=b; hilrig_token={session}")).unwrap(),
        );
        assert!(presented(&h, t));
    }

    #[test]
    fn browsers_on_other_origins_may_not_change_anything() {
        let post = Method::POST;
        let mut h = HeaderMap::new();
        h.insert(header::HOST, HeaderValue::from_static("127.0.0.1:8080"));
        // curl: neither header.
        assert_eq!(cross_origin_refusal(&post, &h), None);
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://127.0.0.1:8080"),
        );
        assert_eq!(cross_origin_refusal(&post, &h), None);
        h.insert("sec-fetch-site", HeaderValue::from_static("same-origin"));
        assert_eq!(cross_origin_refusal(&post, &h), None);
        for (origin, site) in [
            ("http://evil.example", "cross-site"),
            ("http://127.0.0.1:9999", "same-site"),
            ("null", "cross-site"),
        ] {
            h.insert(header::ORIGIN, HeaderValue::from_str(origin).unwrap());
            h.insert("sec-fetch-site", HeaderValue::from_static("same-origin"));
            let why = cross_origin_refusal(&post, &h).unwrap();
            assert!(why.contains("Origin"), "{why}");
            h.remove(header::ORIGIN);
            h.insert("sec-fetch-site", HeaderValue::from_str(site).unwrap());
            let why = cross_origin_refusal(&post, &h).unwrap();
            assert!(why.contains("Sec-Fetch-Site"), "{why}");
        }
        // A GET reads; only a WebSocket upgrade among GETs is held to the rule.
        h.insert(
            header::ORIGIN,
            HeaderValue::from_static("http://evil.example"),
        );
        h.remove("sec-fetch-site");
        assert_eq!(cross_origin_refusal(&Method::GET, &h), None);
        h.insert(header::UPGRADE, HeaderValue::from_static("websocket"));
        assert!(cross_origin_refusal(&Method::GET, &h).is_some());
    }

    #[test]
    fn gets_that_run_work_are_named() {
        for path in [
            "/api/batches/b1-ab/report",
            "/api/fleet/batches/b1-ab/report",
            "/api/trials/t1-ab/series",
        ] {
            assert!(get_runs_work(path), "{path}");
        }
        for path in [
            "/api/trials",
            "/api/board",
            "/api/trials/t1-ab/mcap",
            "/report",
        ] {
            assert!(!get_runs_work(path), "{path}");
        }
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
