//! The headers every response of the dashboard server carries, through the whole router
//! (`server::app`), no socket: the page's files under the page's Content-Security-Policy, and
//! the API, the batch report and 404s under the script-free one, none of them frameable.
#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use crate::common;

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderMap, Request, StatusCode, header};

use common::send;
use rig_host::boards::BoardOptions;
use rig_server::server::{AppState, ServerConfig, app};

fn server() -> (Router, AppState, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let state = AppState::start(ServerConfig {
        board_opts: BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server")),
        ..ServerConfig::new(dir.path().to_path_buf())
    })
    .unwrap();
    (app(state.clone()), state, dir)
}

/// The directives of a policy, trimmed.
fn directives(h: &HeaderMap, what: &str) -> Vec<String> {
    let csp = h
        .get(header::CONTENT_SECURITY_POLICY)
        .unwrap_or_else(|| panic!("{what}: no Content-Security-Policy"));
    csp.to_str()
        .unwrap()
        .split(';')
        .map(|d| d.trim().to_owned())
        .filter(|d| !d.is_empty())
        .collect()
}

fn assert_common(h: &HeaderMap, what: &str) {
    let one = |name: header::HeaderName| {
        let values: Vec<_> = h.get_all(&name).iter().collect();
        assert_eq!(values.len(), 1, "{what}: {name} {values:?}");
        values[0].to_str().unwrap().to_owned()
    };
    assert_eq!(one(header::X_FRAME_OPTIONS), "DENY", "{what}");
    assert_eq!(one(header::X_CONTENT_TYPE_OPTIONS), "nosniff", "{what}");
    assert_eq!(one(header::REFERRER_POLICY), "no-referrer", "{what}");
    let csp = directives(h, what);
    for d in [
        "frame-ancestors 'none'",
        "base-uri 'none'",
        "object-src 'none'",
    ] {
        assert!(
            csp.iter().any(|c| c == d),
            "{what}: {d} missing from {csp:?}"
        );
    }
}

#[tokio::test]
async fn the_page_and_its_files_carry_the_page_policy() {
    let (app, _state, _dir) = server();
    for uri in [
        "/",
        "/app.js",
        "/charts.js",
        "/js/api.js",
        "/js/batches.js",
        "/js/board.js",
        "/js/dom.js",
        "/js/form.js",
        "/js/live.js",
        "/js/state.js",
        "/js/trial.js",
        "/js/trials.js",
        "/style.css",
        "/vendor/uPlot.iife.min.js",
        "/vendor/uPlot.min.css",
    ] {
        let (s, h, _) = send(&app, Request::get(uri).body(Body::empty()).unwrap()).await;
        assert_eq!(s, StatusCode::OK, "{uri}");
        assert_common(&h, uri);
        let csp = directives(&h, uri);
        for d in [
            "default-src 'none'",
            "script-src 'self'",
            "style-src 'self'",
            "connect-src 'self'",
            "form-action 'self'",
        ] {
            assert!(
                csp.iter().any(|c| c == d),
                "{uri}: {d} missing from {csp:?}"
            );
        }
        assert!(!csp.iter().any(|c| c.contains("unsafe")), "{uri}: {csp:?}");
    }
}

/// Fails until `server::app` layers `assets::security_headers()` over the whole router.
#[tokio::test]
async fn api_responses_and_not_found_carry_the_headers_and_run_no_script() {
    let (app, _state, _dir) = server();
    let requests = [
        Request::get("/api/presets").body(Body::empty()).unwrap(),
        Request::get("/api/board").body(Body::empty()).unwrap(),
        Request::get("/api/trials/no-such-trial")
            .body(Body::empty())
            .unwrap(),
        Request::get("/api/no-such-route")
            .body(Body::empty())
            .unwrap(),
        Request::get("/no-such-page").body(Body::empty()).unwrap(),
        Request::post("/api/logout").body(Body::empty()).unwrap(),
    ];
    for req in requests {
        let what = format!("{} {}", req.method(), req.uri());
        let (_, h, _) = send(&app, req).await;
        assert_common(&h, &what);
        let csp = directives(&h, &what);
        assert!(
            csp.iter().any(|c| c == "default-src 'none'"),
            "{what}: {csp:?}"
        );
        assert!(
            !csp.iter().any(|c| c.starts_with("script-src")),
            "{what}: {csp:?}"
        );
    }
}
