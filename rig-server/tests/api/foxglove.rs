//! `serve --foxglove`: a client speaking Foxglove's WebSocket protocol (subprotocol
//! `foxglove.sdk.v1`, the successor of `foxglove.websocket.v1`) subscribes to every channel while a trial flies, and each message it receives decodes
//! against the schema the server advertised.

#![allow(clippy::unwrap_used)] // test code: a failed unwrap is a failed test

use crate::common;
/// The front's handshake: both protocol names, and heads bounded.
mod handshake;

use std::collections::HashMap;
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use base64::Engine as _;
use futures_util::{SinkExt, StreamExt};
use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage};
use rig_host::boards::BoardOptions;
use rig_server::server::foxglove_live::FoxgloveConfig;
use rig_server::server::{AppState, ServerConfig, app};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

#[test]
fn only_loopback_and_a_rate_the_samples_give_are_accepted() {
    let ok = FoxgloveConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        hz: 50.0,
    };
    ok.check().unwrap();
    for (addr, hz, says) in [
        ("0.0.0.0:8765", 50.0, "loopback only"),
        ("192.168.1.2:8765", 10.0, "loopback only"),
        ("127.0.0.1:0", 0.0, "(0, 50]"),
        ("127.0.0.1:0", 51.0, "(0, 50]"),
        ("127.0.0.1:0", f64::NAN, "(0, 50]"),
    ] {
        let e = FoxgloveConfig {
            addr: addr.parse().unwrap(),
            hz,
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(e.contains(says), "{addr} {hz}: {e}");
    }
}

struct Advertised {
    topic: String,
    encoding: String,
    schema_name: String,
    schema: String,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_client_sees_the_trial_on_every_channel_at_the_rate_set() {
    let dir = tempfile::tempdir().unwrap();
    let state = AppState::start(ServerConfig {
        board_opts: BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server")),
        foxglove: Some(FoxgloveConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            hz: 25.0,
        }),
        ..ServerConfig::new(dir.path().to_path_buf())
    })
    .unwrap();
    let router = app(state.clone());
    let port = state.foxglove_port().unwrap();

    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, resp) = tokio::time::timeout(
        Duration::from_secs(10),
        tokio_tungstenite::connect_async(req),
    )
    .await
    .expect("the Foxglove server did not answer the upgrade in 10 s")
    .unwrap();
    assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.sdk.v1");

    // serverInfo, then the channels.
    let mut channels: HashMap<u64, Advertised> = HashMap::new();
    let until = Instant::now() + Duration::from_secs(10);
    while channels.len() < 4 {
        assert!(
            Instant::now() < until,
            "advertised only {:?}",
            channels.len()
        );
        let next = tokio::time::timeout(Duration::from_secs(5), ws.next()).await;
        let Ok(Some(Ok(Message::Text(t)))) = next else {
            assert!(
                next.is_ok(),
                "no message in 5 s; advertised {}",
                channels.len()
            );
            continue;
        };
        let v: Value = serde_json::from_str(&t).unwrap();
        if v["op"] == "serverInfo" {
            assert_eq!(v["name"], "hilrig");
            let caps = v["capabilities"].as_array().cloned().unwrap_or_default();
            assert!(
                caps.is_empty(),
                "a read-only server offers nothing: {caps:?}"
            );
        }
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().unwrap() {
                channels.insert(
                    c["id"].as_u64().unwrap(),
                    Advertised {
                        topic: c["topic"].as_str().unwrap().into(),
                        encoding: c["encoding"].as_str().unwrap().into(),
                        schema_name: c["schemaName"].as_str().unwrap().into(),
                        schema: c["schema"].as_str().unwrap_or("").into(),
                    },
                );
            }
        }
    }
    let mut topics: Vec<&str> = channels.values().map(|c| c.topic.as_str()).collect();
    topics.sort_unstable();
    assert_eq!(
        topics,
        [
            "/foxglove/log",
            "/foxglove/scene",
            "/foxglove/tf",
            "/hilrig/live"
        ]
    );
    let subs: Vec<Value> = channels
        .keys()
        .map(|id| json!({"id": *id as u32, "channelId": id}))
        .collect();
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .await
    .unwrap();
    // Subscriptions land before the trial starts.
    tokio::time::sleep(Duration::from_millis(300)).await;

    let req = Request::post("/api/trials")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(
            json!({"board": "in-process", "timing": "realtime", "duration_s": 2.0}).to_string(),
        ))
        .unwrap();
    let (s, _, _) = common::send(&router, req).await;
    assert_eq!(s, StatusCode::CREATED);

    let pools: HashMap<u64, DescriptorPool> = channels
        .iter()
        .filter(|(_, c)| c.encoding == "protobuf")
        .map(|(id, c)| {
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(&c.schema)
                .unwrap();
            (*id, DescriptorPool::decode(bytes.as_slice()).unwrap())
        })
        .collect();
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut logs: Vec<String> = Vec::new();
    let until = Instant::now() + Duration::from_secs(30);
    while !logs.iter().any(|l| l.starts_with("finished")) {
        assert!(
            Instant::now() < until,
            "no finished log; logs {logs:?}, counts {counts:?}"
        );
        let msg = match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
            Ok(Some(Ok(m))) => m,
            other => panic!("the Foxglove feed ended: {other:?}; counts {counts:?}"),
        };
        let Message::Binary(b) = msg else { continue };
        assert_eq!(b[0], 1, "message data opcode");
        let sub = u64::from(u32::from_le_bytes(b[1..5].try_into().unwrap()));
        let payload = &b[13..];
        let c = &channels[&sub];
        *counts.entry(c.topic.clone()).or_default() += 1;
        if let Some(pool) = pools.get(&sub) {
            let desc = pool.get_message_by_name(&c.schema_name).unwrap();
            let m = DynamicMessage::decode(desc, payload).unwrap_or_else(|e| {
                panic!("{} does not decode as {}: {e}", c.topic, c.schema_name)
            });
            assert_eq!(m.descriptor().full_name(), c.schema_name);
            match c.topic.as_str() {
                "/foxglove/tf" => {
                    let t = m.get_field_by_name("transforms").unwrap();
                    let first = &t.as_list().unwrap()[0];
                    let child = first
                        .as_message()
                        .unwrap()
                        .get_field_by_name("child_frame_id")
                        .unwrap();
                    assert_eq!(child.as_str(), Some("body"));
                }
                "/foxglove/log" => {
                    let name = m.get_field_by_name("name").unwrap();
                    logs.push(format!(
                        "{}: {}",
                        name.as_str().unwrap(),
                        m.get_field_by_name("message").unwrap().as_str().unwrap()
                    ));
                }
                _ => {}
            }
        } else {
            let v: Value = serde_json::from_slice(payload).unwrap();
            assert_eq!(v["euler_deg"].as_array().unwrap().len(), 3, "{v}");
        }
    }
    assert!(logs.iter().any(|l| l.starts_with("started")), "{logs:?}");
    // 2 s of simulated time at 25 Hz.
    for topic in ["/foxglove/tf", "/foxglove/scene", "/hilrig/live"] {
        let n = counts.get(topic).copied().unwrap_or(0);
        assert!((45..=56).contains(&n), "{topic}: {n} messages, {counts:?}");
    }
}
