//! The handshake: both names of the Foxglove WebSocket protocol are answered
//! (`foxglove.websocket.v1`, `foxglove.sdk.v1`, and `foxglove.sdk.v1.1`), any other is refused
//! with a 400 that says which it speaks, and a head too large, too slow, or one connection too
//! many is answered and closed.

use std::time::{Duration, Instant};

use futures_util::StreamExt;
use rig_server::server::foxglove_live::FoxgloveConfig;
use rig_server::server::foxglove_live::front::{HEAD_TIMEOUT, MAX_CLIENTS, MAX_HEAD};
use rig_server::server::{AppState, ServerConfig};
use serde_json::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

fn start() -> (tempfile::TempDir, AppState, u16) {
    let dir = tempfile::tempdir().unwrap();
    let state = AppState::start(ServerConfig {
        foxglove: Some(FoxgloveConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            hz: 10.0,
        }),
        ..ServerConfig::new(dir.path().to_path_buf())
    })
    .unwrap();
    let port = state.foxglove_port().unwrap();
    (dir, state, port)
}

/// Upgrade offering `offered`; the subprotocol the answer names, and the first message's `op`.
async fn upgrade(port: u16, offered: &str) -> (String, String) {
    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", offered.parse().unwrap());
    let (mut ws, resp) = tokio::time::timeout(
        Duration::from_secs(10),
        tokio_tungstenite::connect_async(req),
    )
    .await
    .expect("no answer to the upgrade in 10 s")
    .unwrap_or_else(|e| panic!("{offered}: {e}"));
    let named = resp.headers()["sec-websocket-protocol"]
        .to_str()
        .unwrap()
        .to_owned();
    let first = tokio::time::timeout(Duration::from_secs(5), ws.next())
        .await
        .expect("no message in 5 s");
    let Some(Ok(Message::Text(t))) = first else {
        panic!("{offered}: first message {first:?}")
    };
    let v: Value = serde_json::from_str(&t).unwrap();
    (named, v["op"].as_str().unwrap_or_default().to_owned())
}

/// Send `bytes` on a fresh connection (without closing it) and read the answer to its end.
async fn raw(port: u16, bytes: &[u8]) -> (String, Duration) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
    let t0 = Instant::now();
    s.write_all(bytes).await.unwrap();
    let mut answer = Vec::new();
    tokio::time::timeout(HEAD_TIMEOUT * 2, s.read_to_end(&mut answer))
        .await
        .expect("the door neither answered nor closed")
        .unwrap();
    (String::from_utf8_lossy(&answer).into_owned(), t0.elapsed())
}

fn head(protocols: &str) -> String {
    format!(
        "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{protocols}\r\n"
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn both_names_are_answered_and_any_other_is_refused_saying_so() {
    let (_dir, _state, port) = start();
    for (offered, named) in [
        ("foxglove.websocket.v1", "foxglove.websocket.v1"),
        ("foxglove.sdk.v1", "foxglove.sdk.v1"),
        ("foxglove.sdk.v1.1", "foxglove.sdk.v1.1"),
        ("other, foxglove.websocket.v1", "foxglove.websocket.v1"),
    ] {
        let (got, op) = upgrade(port, offered).await;
        assert_eq!(got, named, "offered {offered}");
        assert_eq!(op, "serverInfo", "offered {offered}");
    }
    for protocols in ["", "Sec-WebSocket-Protocol: foxglove.websocket.v2\r\n"] {
        let (answer, _) = raw(port, head(protocols).as_bytes()).await;
        assert!(answer.starts_with("HTTP/1.1 400 "), "{answer}");
        assert!(
            answer.contains("foxglove.websocket.v1, foxglove.sdk.v1 and foxglove.sdk.v1.1"),
            "{answer}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversize_and_slow_heads_and_one_client_too_many_are_answered_and_closed() {
    let (_dir, _state, port) = start();
    // A head that never ends, longer than the limit.
    let long = format!("GET / HTTP/1.1\r\nX-Pad: {}", "a".repeat(MAX_HEAD + 100));
    let (answer, _) = raw(port, long.as_bytes()).await;
    assert!(answer.starts_with("HTTP/1.1 431 "), "{answer}");

    // As many as may connect, each sending half a head and then nothing.
    let mut idle = Vec::new();
    for _ in 0..MAX_CLIENTS {
        let mut s = TcpStream::connect(("127.0.0.1", port)).await.unwrap();
        s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n").await.unwrap();
        idle.push(s);
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let (answer, _) = raw(
        port,
        head("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n").as_bytes(),
    )
    .await;
    assert!(answer.starts_with("HTTP/1.1 503 "), "{answer}");

    // Each idle one is answered when its time is up, and closed.
    let t0 = Instant::now();
    for mut s in idle {
        let mut answer = Vec::new();
        tokio::time::timeout(HEAD_TIMEOUT * 2, s.read_to_end(&mut answer))
            .await
            .expect("a slow head was held past twice the head timeout")
            .unwrap();
        let answer = String::from_utf8_lossy(&answer);
        assert!(answer.starts_with("HTTP/1.1 408 "), "{answer}");
    }
    let waited = t0.elapsed();
    assert!(waited < HEAD_TIMEOUT + Duration::from_secs(2), "{waited:?}");

    // Their places are free again.
    let (named, op) = upgrade(port, "foxglove.websocket.v1").await;
    assert_eq!(
        (named.as_str(), op.as_str()),
        ("foxglove.websocket.v1", "serverInfo")
    );
}
