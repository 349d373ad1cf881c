//! The live WebSocket against a real server bound on 127.0.0.1:0.
// Test helpers too: a panic with the value is the failure report.
#![allow(clippy::unwrap_used)]

use std::time::Duration;

use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use rig_server::server::{AppState, ServerConfig, app};

async fn bound(token: Option<&str>) -> (std::net::SocketAddr, AppState, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let state = AppState::start(ServerConfig {
        token: token.map(str::to_string),
        ..ServerConfig::new(dir.path().to_path_buf())
    })
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let router = app(state.clone());
    tokio::spawn(async move { axum::serve(listener, router).await.unwrap() });
    (addr, state, dir)
}

async fn post_trial(addr: std::net::SocketAddr, body: &Value) {
    // A bare HTTP/1.1 request keeps the test free of an HTTP client crate.
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let body = body.to_string();
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "POST /api/trials HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).await.unwrap();
    assert!(resp.starts_with("HTTP/1.1 201"), "{resp}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_streams_samples_at_50_hz_then_the_final_status() {
    let (addr, _state, _dir) = bound(None).await;
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/api/live"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    assert_eq!(first, Message::Text(r#"{"type":"hello"}"#.into()));

    post_trial(
        addr,
        &json!({"board": "in-process", "duration_s": 1.0, "rate_hz": 1000.0}),
    )
    .await;

    let mut samples: Vec<Value> = Vec::new();
    let mut started = None;
    let finished = loop {
        let msg = tokio::time::timeout(Duration::from_secs(20), ws.next())
            .await
            .expect("a live message within 20 s")
            .unwrap()
            .unwrap();
        let Message::Text(text) = msg else { continue };
        let v: Value = serde_json::from_str(&text).unwrap();
        match v["type"].as_str().unwrap() {
            "started" => started = Some(v),
            "sample" => samples.push(v),
            "finished" => break v,
            "lagged" => panic!("one viewer of a 1 s trial should never lag: {v}"),
            other => panic!("unexpected {other}: {v}"),
        }
    };
    let started = started.expect("a started message");
    assert_eq!(started["trial_id"], finished["trial_id"]);
    assert_eq!(finished["status"], "completed", "{finished}");
    assert_eq!(finished["report"]["periods"], 1000);

    // One sample per 20 ms of simulated time (engine LIVE_PERIOD_S): 50 over 1 s.
    assert!(
        (49..=51).contains(&samples.len()),
        "{} samples",
        samples.len()
    );
    let t: Vec<f64> = samples.iter().map(|s| s["t_s"].as_f64().unwrap()).collect();
    for w in t.windows(2) {
        assert!((w[1] - w[0] - 0.02).abs() < 1.5e-3, "spacing {:?}", w);
    }
    let s = &samples[samples.len() / 2];
    for (k, n) in [
        ("euler_deg", 3),
        ("omega_rad_s", 3),
        ("torque_nm", 3),
        ("pwm_pct", 4),
    ] {
        assert_eq!(s[k].as_array().unwrap().len(), n, "{k}");
    }
    assert_eq!(s["armed"], true);
    assert!(s["rtt_us"].as_f64().unwrap() > 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_needs_the_token_when_one_is_set() {
    let token = "ws-token-0123456789abc";
    let (addr, _state, _dir) = bound(Some(token)).await;
    let err = tokio_tungstenite::connect_async(format!("ws://{addr}/api/live"))
        .await
        .unwrap_err();
    assert!(err.to_string().contains("401"), "{err}");

    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}/api/live")
        .into_client_request()
        .unwrap();
    // The raw token is no session; the login's cookie is.
    req.headers_mut()
        .insert("Cookie", format!("hilrig_token={token}").parse().unwrap());
    let err = tokio_tungstenite::connect_async(req.clone())
        .await
        .unwrap_err();
    assert!(err.to_string().contains("401"), "{err}");
    let session = rig_server::server::session_value(token);
    req.headers_mut()
        .insert("Cookie", format!("hilrig_token={session}").parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let first = ws.next().await.unwrap().unwrap();
    assert_eq!(first, Message::Text(r#"{"type":"hello"}"#.into()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_on_another_origin_cannot_open_the_live_feed() {
    let (addr, _state, _dir) = bound(None).await;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}/api/live")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("Origin", "http://evil.example".parse().unwrap());
    let err = tokio_tungstenite::connect_async(req.clone())
        .await
        .unwrap_err();
    assert!(err.to_string().contains("403"), "{err}");
    req.headers_mut()
        .insert("Origin", format!("http://{addr}").parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
    let first = ws.next().await.unwrap().unwrap();
    assert_eq!(first, Message::Text(r#"{"type":"hello"}"#.into()));
}
