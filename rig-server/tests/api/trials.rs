//! The JSON API through `tower::ServiceExt::oneshot`, no socket. Trials fly the in-process board
//! (fast, no pty) except one against the default virtual board (this crate's own binary).
// Test helpers too: a panic with the value is the failure report.
#![allow(clippy::unwrap_used)]

use crate::common;

use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use serde_json::{Value, json};

use common::{get, send};
use rig_core::config::BoardSpec;
use rig_host::boards::BoardOptions;
use rig_server::server::guard::BoardAllowList;
use rig_server::server::{AppState, ServerConfig, app};

const TOKEN: &str = "test-token-0123456789";
/// The first 8 bytes of every MCAP file (MCAP spec, "Magic").
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn board_opts() -> BoardOptions {
    BoardOptions::with_rig_binary(env!("CARGO_BIN_EXE_rig-server"))
}

fn config(dir: &std::path::Path) -> ServerConfig {
    ServerConfig {
        board_opts: board_opts(),
        ..ServerConfig::new(dir.to_path_buf())
    }
}

fn server(token: Option<&str>) -> (Router, AppState, tempfile::TempDir) {
    server_with(|c| c.token = token.map(str::to_string))
}

fn server_with(set: impl FnOnce(&mut ServerConfig)) -> (Router, AppState, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(dir.path());
    set(&mut c);
    let state = AppState::start(c).unwrap();
    (app(state.clone()), state, dir)
}

fn allowing(boards: &[&str]) -> impl FnOnce(&mut ServerConfig) {
    let specs: Vec<BoardSpec> = boards
        .iter()
        .map(|b| BoardSpec::parse(b).unwrap())
        .collect();
    move |c: &mut ServerConfig| c.allowed_boards = BoardAllowList::with(&specs)
}

async fn post_json(app: &Router, uri: &str, body: &Value) -> (StatusCode, Value) {
    let req = Request::post(uri)
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(body.to_string()))
        .unwrap();
    let (s, _, b) = send(app, req).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

async fn post_empty(app: &Router, uri: &str) -> (StatusCode, Value) {
    let (s, _, b) = send(app, Request::post(uri).body(Body::empty()).unwrap()).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

async fn create(app: &Router, body: Value) -> String {
    let (s, v) = post_json(app, "/api/trials", &body).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");
    assert_eq!(v["status"], "queued");
    v["id"].as_str().unwrap().to_string()
}

async fn wait_status(app: &Router, id: &str, pred: impl Fn(&str) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (s, v) = get(app, &format!("/api/trials/{id}")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        if pred(v["status"].as_str().unwrap()) {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "trial {id} stuck at {}",
            v["status"]
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn wait_final(app: &Router, id: &str) -> Value {
    wait_status(app, id, |s| {
        matches!(s, "completed" | "crashed" | "aborted")
    })
    .await
}

fn fields(v: &Value) -> Vec<String> {
    v["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["field"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test]
async fn a_good_trial_is_queued_flown_listed_and_filtered() {
    let (app, _state, _dir) = server(None);
    // paper-exp1's onset is at 0.5 s; metrics count from there.
    let id = create(
        &app,
        json!({"board": "in-process", "duration_s": 1.0, "seed": 7}),
    )
    .await;
    let t = wait_final(&app, &id).await;
    assert_eq!(t["status"], "completed", "{t}");
    assert_eq!(t["report"]["periods"], 1000);
    assert_eq!(t["seed"], 7);
    assert_eq!(t["config"]["board"], "in-process");
    assert!(t["report"]["peak_error_deg"].as_f64().unwrap() > 0.0);
    assert_eq!(t["has_mcap"], true);
    assert!(t["finished_ms"].as_i64().unwrap() >= t["started_ms"].as_i64().unwrap());

    let (s, list) = get(&app, "/api/trials").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(list["trials"][0]["id"], id.as_str());
    let (_, done) = get(&app, "/api/trials?status=completed&controller=clf").await;
    assert_eq!(done["trials"].as_array().unwrap().len(), 1);
    let (_, none) = get(&app, "/api/trials?controller=pid").await;
    assert!(none["trials"].as_array().unwrap().is_empty());
    let (_, none) = get(&app, "/api/trials?status=queued").await;
    assert!(none["trials"].as_array().unwrap().is_empty());
    let (s, v) = get(&app, "/api/trials?status=flying").await;
    assert_eq!(s, StatusCode::BAD_REQUEST, "{v}");
    let (s, _) = get(&app, "/api/trials?colour=red").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn a_bad_configuration_is_a_422_naming_every_field() {
    let (app, _state, _dir) = server(None);
    let (s, v) = post_json(
        &app,
        "/api/trials",
        &json!({"controller": "lqr", "rate_hz": 10.0, "clf": {"alpha": -1.0}, "duration_s": 0.5}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    let mut f = fields(&v);
    f.sort();
    assert_eq!(f, ["clf.alpha", "controller", "rate_hz"]);

    let (s, v) = post_json(
        &app,
        "/api/trials",
        &json!({"board": "in-process", "bogus": 1}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["bogus"]);
    let (s, v) = post_json(&app, "/api/trials", &json!({"clf": {"alfa": 1.0}})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["clf.alfa"]);
    let (s, v) = post_json(&app, "/api/trials", &json!({"seed": "seven"})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["seed"]);
    // A board controller's parameters: only for `board`, numbers only, named one by one.
    let (s, v) = post_json(
        &app,
        "/api/trials",
        &json!({"controller": "pid", "params": {"omega_n": 15}}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["params"]);
    let (s, v) = post_json(
        &app,
        "/api/trials",
        &json!({"controller": "board", "params": {"omega_n": "fast"}}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["params.omega_n"]);

    let (_, list) = get(&app, "/api/trials").await;
    assert!(
        list["trials"].as_array().unwrap().is_empty(),
        "nothing was queued"
    );
}

#[tokio::test]
async fn numbers_beyond_physics_and_overlong_strings_are_a_422_naming_the_field() {
    let (app, _state, _dir) = server(None);
    let pulse = |torque: f64| {
        json!({"board": "in-process", "duration_s": 1.0, "schedule": {
            "name": "x", "onset_s": 0.0, "duration_s": 1.0, "hold_until_s": 0.0,
            "events": [{"kind": "torque-pulse", "start_s": 0.1, "duration_s": 0.1,
                        "torque_body_nm": [torque, 0.0, 0.0]}]}})
    };
    let (s, v) = post_json(&app, "/api/trials", &pulse(1e308)).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["schedule"], "{v}");
    let why = v["fields"][0]["message"].as_str().unwrap();
    assert!(
        why.contains("torque_body_nm[0]") && why.contains("10"),
        "{why}"
    );
    // The paper's pulse is well inside.
    let (s, v) = post_json(&app, "/api/trials", &pulse(0.05)).await;
    assert_eq!(s, StatusCode::CREATED, "{v}");

    let mut long_name = pulse(0.05);
    long_name["schedule"]["name"] = json!("n".repeat(900_000));
    let (s, v) = post_json(&app, "/api/trials", &long_name).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert!(
        v["fields"][0]["message"].as_str().unwrap().contains("name"),
        "{v}"
    );

    for (key, value) in [
        ("mass_kg", json!(1e9)),
        ("kappa1_n_per_rpm2", json!(1.0)),
        ("inertia_diag_kg_m2", json!([1e6, 1e-3, 1e-3])),
    ] {
        let trial = json!({"board": "in-process", "duration_s": 0.5, "vehicle": {key: value}});
        let (s, v) = post_json(&app, "/api/trials", &trial).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{key}: {v}");
        assert_eq!(fields(&v), [format!("vehicle.{key}")], "{v}");
    }

    // A plan of 1000 controllers (20 000 trials, over the queue's 10 000) is refused for its
    // size (422 naming `controllers`), not for the queue (429).
    let controllers: Vec<Value> = (0..1000).map(|_| json!({"controller": "pid"})).collect();
    let plan = json!({"name": "huge", "board": "in-process", "seeds": 20,
                      "controllers": controllers, "scenarios": [{"scenario": "paper-exp1"}]});
    let (s, v) = post_json(&app, "/api/batches", &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["controllers"], "{v}");
}

#[tokio::test]
async fn cancelled_and_finished_trials_count_against_the_catalogs_quota() {
    let (app, _state, _dir) = server_with(|c| c.limits.max_catalog_trials = 3);
    let (s, v) = post_empty(&app, "/api/queue/pause").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let trial = json!({"board": "in-process", "duration_s": 0.3});
    for _ in 0..3 {
        let id = create(&app, trial.clone()).await;
        let (s, v) = post_empty(&app, &format!("/api/trials/{id}/stop")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
    }
    let (s, v) = post_json(&app, "/api/trials", &trial).await;
    assert_eq!(s, StatusCode::TOO_MANY_REQUESTS, "{v}");
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("--max-catalog-trials"),
        "{v}"
    );
}

#[tokio::test]
async fn logins_are_rate_limited() {
    let token = "0123456789abcdef";
    let (app, _state, _dir) = server(Some(token));
    let mut codes = Vec::new();
    for _ in 0..15 {
        let req = Request::post("/api/login")
            .header("content-type", "application/x-www-form-urlencoded")
            .body(Body::from("token=wrong-token-guess"))
            .unwrap();
        let (s, h, _) = send(&app, req).await;
        if s == StatusCode::TOO_MANY_REQUESTS {
            assert_eq!(h.get("retry-after").unwrap(), "1");
        }
        codes.push(s.as_u16());
    }
    let refused = codes.iter().filter(|c| **c == 401).count();
    let limited = codes.iter().filter(|c| **c == 429).count();
    assert!(
        (10..=11).contains(&refused) && limited >= 4,
        "10 guesses are answered, the rest held: {codes:?}"
    );
}

#[tokio::test]
async fn malformed_json_and_wrong_media_type_are_client_errors() {
    let (app, _state, _dir) = server(None);
    let req = Request::post("/api/trials")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from("{\"board\": "))
        .unwrap();
    let (s, _, b) = send(&app, req).await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    let v: Value = serde_json::from_slice(&b).unwrap();
    assert!(
        v["error"].as_str().unwrap().contains("malformed JSON"),
        "{v}"
    );

    let req = Request::post("/api/trials")
        .header(header::CONTENT_TYPE, "text/plain")
        .body(Body::from("{}"))
        .unwrap();
    let (s, _, _) = send(&app, req).await;
    assert_eq!(s, StatusCode::UNSUPPORTED_MEDIA_TYPE);
}

#[tokio::test]
async fn a_choice_outside_its_values_is_a_422_naming_the_field_and_the_values_and_stays_short() {
    let (app, _state, _dir) = server(None);
    for (field, allowed) in [
        ("sensors", ["ideal", "realistic"]),
        ("estimator", ["madgwick", "truth"]),
        ("timing", ["lockstep", "realtime"]),
    ] {
        for bogus in ["noisy".to_string(), "x".repeat(100_000)] {
            let req = Request::post("/api/trials")
                .header(header::CONTENT_TYPE, "application/json")
                .body(Body::from(json!({ field: bogus }).to_string()))
                .unwrap();
            let (s, _, b) = send(&app, req).await;
            assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{field}");
            assert!(b.len() < 2_000, "{field}: a {}-byte answer", b.len());
            let v: Value = serde_json::from_slice(&b).unwrap();
            assert_eq!(v["fields"][0]["field"], field, "{v}");
            let message = v["fields"][0]["message"].as_str().unwrap();
            assert!(allowed.iter().all(|a| message.contains(a)), "{message}");
        }
    }
    // The page's options are the same values.
    let (_, presets) = get(&app, "/api/presets").await;
    assert_eq!(presets["options"]["sensors"], json!(["ideal", "realistic"]));
    assert_eq!(presets["defaults"]["sensors"], "ideal");
    assert_eq!(
        presets["options"]["timing"],
        json!(["lockstep", "realtime"])
    );
}

#[tokio::test]
async fn unknown_ids_are_404_and_bad_ids_400() {
    let (app, _state, _dir) = server(None);
    for uri in [
        "/api/trials/t1-000000-00000000",
        "/api/trials/t1-000000-00000000/mcap",
    ] {
        let (s, v) = get(&app, uri).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{uri}: {v}");
        assert!(v["error"].is_string());
    }
    for uri in [
        "/api/trials/..%2F..%2Fetc%2Fpasswd/mcap",
        "/api/trials/Trial",
        "/api/trials/a.mcap",
        "/api/trials/%2e%2e/series",
    ] {
        let (s, v) = get(&app, uri).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{uri}: {v}");
    }
    let (s, _) = post_empty(&app, "/api/trials/..%2Fx/stop").await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
    let (s, _) = get(&app, "/api/nothing-here").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn the_mcap_downloads_and_the_series_reads_back() {
    let (app, _state, _dir) = server(None);
    let id = create(&app, json!({"board": "in-process", "duration_s": 0.6})).await;
    wait_final(&app, &id).await;

    let req = Request::get(format!("/api/trials/{id}/mcap"))
        .body(Body::empty())
        .unwrap();
    let (s, h, b) = send(&app, req).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(h[header::CONTENT_TYPE], "application/octet-stream");
    assert!(
        h[header::CONTENT_DISPOSITION]
            .to_str()
            .unwrap()
            .contains(&format!("{id}.mcap"))
    );
    assert!(b.starts_with(MCAP_MAGIC), "{:?}", &b[..b.len().min(8)]);
    assert!(
        b.ends_with(MCAP_MAGIC),
        "a finished file ends with the magic too"
    );

    let (s, v) = get(&app, &format!("/api/trials/{id}/series?max_points=100")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["periods"], 600);
    let n = v["t_s"].as_array().unwrap().len();
    assert!((100..=101).contains(&n), "{n} points");
    for ch in ["euler_deg", "euler_est_deg", "omega_rad_s", "torque_nm"] {
        for axis in v[ch].as_array().unwrap() {
            assert_eq!(axis.as_array().unwrap().len(), n, "{ch}");
        }
    }
    assert!(
        v["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["kind"] == "armed")
    );
    let (s, _) = get(&app, &format!("/api/trials/{id}/series?max_points=1")).await;
    assert_eq!(s, StatusCode::BAD_REQUEST);
}

#[tokio::test]
async fn stop_ends_a_running_trial_and_cancels_a_queued_one() {
    let (app, _state, _dir) = server(None);
    // Real time so it is still flying when the stop arrives.
    let long = json!({"board": "in-process", "timing": "realtime", "duration_s": 20.0});
    let running = create(&app, long.clone()).await;
    let queued = create(&app, long).await;
    wait_status(&app, &running, |s| s == "running").await;

    let (s, v) = post_empty(&app, &format!("/api/trials/{queued}/stop")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["status"], "aborted");
    let (s, _) = post_empty(&app, &format!("/api/trials/{running}/stop")).await;
    assert_eq!(s, StatusCode::ACCEPTED);
    let t = wait_final(&app, &running).await;
    assert_eq!(t["status"], "aborted");
    assert_eq!(t["abort_reason"], "stopped by the operator");
    assert!(t["report"]["periods"].as_u64().unwrap() < 20_000);
    let (s, _) = post_empty(&app, &format!("/api/trials/{running}/stop")).await;
    assert_eq!(s, StatusCode::CONFLICT);
    let (s, _) = post_empty(&app, "/api/trials/t0-000000-00000000/stop").await;
    assert_eq!(s, StatusCode::NOT_FOUND);
}

#[tokio::test]
async fn a_disturbance_injected_into_the_running_trial_is_flown_and_archived() {
    let (app, _state, _dir) = server(None);
    let quiet = json!({"name": "quiet", "onset_s": 0.0, "duration_s": 3.0, "events": []});
    let id = create(
        &app,
        json!({"board": "in-process", "timing": "realtime", "schedule": quiet}),
    )
    .await;
    wait_status(&app, &id, |s| s == "running").await;
    let uri = format!("/api/trials/{id}/inject");
    let pulse = json!({"kind": "torque-pulse", "start_s": 0.0, "duration_s": 0.3,
                       "torque_body_nm": [0.02, 0.0, 0.0]});
    // Bad ones first: each named, nothing queued.
    for (bad, field) in [
        (
            json!({"kind": "torque-pulse", "start_s": 100.0, "duration_s": 0.3,
                "torque_body_nm": [0.02, 0.0, 0.0]}),
            "start_s",
        ),
        (
            json!({"kind": "torque-pulse", "start_s": 0.0, "duration_s": -1.0,
                "torque_body_nm": [0.02, 0.0, 0.0]}),
            "torque-pulse",
        ),
    ] {
        let (s, v) = post_json(&app, &uri, &bad).await;
        assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{bad}: {v}");
        assert_eq!(fields(&v), [field], "{v}");
    }
    let (s, v) = post_json(&app, &uri, &json!({"kind": "earthquake"})).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    let req = Request::post(&uri)
        .body(Body::from(pulse.to_string()))
        .unwrap();
    let (s, _, _) = send(&app, req).await;
    assert_eq!(s, StatusCode::UNSUPPORTED_MEDIA_TYPE);
    let (s, v) = post_json(&app, "/api/trials/t0-000000-00000000/inject", &pulse).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{v}");

    let (s, v) = post_json(&app, &uri, &pulse).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    assert_eq!(v["injected"], "torque-pulse");
    let t = wait_final(&app, &id).await;
    assert_eq!(t["status"], "completed", "{t}");
    let (s, v) = post_json(&app, &uri, &pulse).await;
    assert_eq!(s, StatusCode::CONFLICT, "{v}");

    let req = Request::get(format!("/api/trials/{id}/mcap"))
        .body(Body::empty())
        .unwrap();
    let (s, _, bytes) = send(&app, req).await;
    assert_eq!(s, StatusCode::OK);
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(file.path(), &bytes).unwrap();
    let archive = hilrig_archive::read_trial(file.path()).unwrap();
    let at = archive
        .events
        .iter()
        .find(|e| e.kind == "inject")
        .unwrap_or_else(|| panic!("no inject event: {:?}", archive.events));
    assert!(at.detail.contains("torque-pulse"), "{}", at.detail);
    // The pulse is flown from the period it landed in, for its 0.3 s, and nowhere else.
    let pushed: Vec<u64> = archive
        .periods
        .iter()
        .filter(|p| p.disturbance.torque_nm[0] != 0.0)
        .map(|p| p.k)
        .collect();
    assert!(
        (299..=301).contains(&pushed.len()),
        "{} periods pushed",
        pushed.len()
    );
    let first = pushed[0];
    assert_eq!(archive.periods[first as usize].t_sim_ns, at.t_sim_ns);
    assert!((archive.periods[first as usize].disturbance.torque_nm[0] - 0.02).abs() < 1e-12);
    // And the vehicle answered it: it rolled.
    let peak = t["report"]["peak_error_deg"].as_f64().unwrap();
    assert!(peak > 0.05, "{peak}");
}

#[tokio::test]
async fn estop_stops_the_trial_holds_the_queue_and_latches_until_released() {
    let (app, _state, _dir) = server(None);
    let long = json!({"board": "in-process", "timing": "realtime", "duration_s": 20.0});
    let short = json!({"board": "in-process", "duration_s": 0.3});
    let running = create(&app, long).await;
    let q1 = create(&app, short.clone()).await;
    let q2 = create(&app, short.clone()).await;
    wait_status(&app, &running, |s| s == "running").await;

    let (s, v) = post_empty(&app, "/api/estop").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["stopped_trial"], running.as_str());
    // The answer waits a bounded time for the catalog (the board panel shows when it has the
    // latch, checked below); what it says of the queue comes with the record.
    assert_eq!(v["estop_latched"], true, "{v}");
    if v["persisted"] == true {
        assert_eq!(v["queued"], 2, "{v}");
    }
    assert!(
        v["idle_board"].is_null(),
        "a running trial stops its own board: {v}"
    );
    let t = wait_final(&app, &running).await;
    assert_eq!(t["status"], "aborted");
    // Mid-flight, or before arming if the press beat the handshake: the same code either way.
    assert_eq!(t["abort_code"], "emergency_stop", "{t}");
    assert!(
        t["abort_reason"]
            .as_str()
            .unwrap()
            .contains("emergency stop"),
        "{t}"
    );
    assert!(t["report"]["periods"].as_u64().unwrap() < 20_000);

    // Queued work stays queued, and queuing more does not release the latch.
    let q3 = create(&app, short).await;
    tokio::time::sleep(Duration::from_millis(800)).await;
    for q in [&q1, &q2, &q3] {
        let (_, v) = get(&app, &format!("/api/trials/{q}")).await;
        assert_eq!(v["status"], "queued", "{v}");
    }
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["estop_latched"], true, "{b}");
    assert_eq!(b["armed"], false);
    assert_eq!(b["queued"], 3);
    assert_eq!(b["estop"]["latched"], true, "{b}");
    let (s, v) = post_empty(&app, "/api/queue/resume").await;
    assert_eq!(s, StatusCode::CONFLICT, "resume while latched: {v}");
    assert!(v["error"].as_str().unwrap().contains("release"), "{v}");

    // Released by a person; the queue is then held until resumed.
    let (s, v) = post_empty(&app, "/api/estop/release").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(
        (v["estop_latched"].clone(), v["queue_paused"].clone()),
        (json!(false), json!(true))
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_, v) = get(&app, &format!("/api/trials/{q1}")).await;
    assert_eq!(v["status"], "queued", "a release alone flies nothing: {v}");
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(
        (b["estop_latched"].clone(), b["queue_paused"].clone()),
        (json!(false), json!(true)),
        "{b}"
    );
    let (s, v) = post_empty(&app, "/api/queue/resume").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    for q in [&q1, &q2, &q3] {
        assert_eq!(wait_final(&app, q).await["status"], "completed");
    }
}

#[tokio::test]
async fn the_latch_outlives_a_restart_and_the_queue_waits_for_a_person() {
    let dir = tempfile::tempdir().unwrap();
    let queued = {
        let state = AppState::start(config(dir.path())).unwrap();
        let app = app(state.clone());
        let (s, _) = post_empty(&app, "/api/estop").await;
        assert_eq!(s, StatusCode::OK);
        let id = create(&app, json!({"board": "in-process", "duration_s": 0.3})).await;
        state.shutdown();
        id
    };
    let state = AppState::start(config(dir.path())).unwrap();
    assert!(state.estop_latched(), "the latch came back");
    let app = app(state.clone());
    tokio::time::sleep(Duration::from_millis(800)).await;
    let (_, v) = get(&app, &format!("/api/trials/{queued}")).await;
    assert_eq!(v["status"], "queued", "{v}");
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["estop_latched"], true, "{b}");
    let (s, _) = post_empty(&app, "/api/estop/release").await;
    assert_eq!(s, StatusCode::OK);
    let (s, _) = post_empty(&app, "/api/queue/resume").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(wait_final(&app, &queued).await["status"], "completed");
    state.shutdown();
    // Released is what the next start finds.
    let again = AppState::start(config(dir.path())).unwrap();
    assert!(!again.estop_latched());
    again.shutdown();
}

#[tokio::test]
async fn a_press_from_another_process_on_the_data_directory_stops_the_trial() {
    let (app, state, dir) = server(None);
    let long = json!({"board": "in-process", "timing": "realtime", "duration_s": 20.0});
    let running = create(&app, long).await;
    wait_status(&app, &running, |s| s == "running").await;
    // What `rig-server estop press --data-dir DIR` does.
    rig_catalog::catalog::Catalog::open(dir.path())
        .unwrap()
        .set_estop_latch(true, "cli", "rig-server estop press")
        .unwrap();
    let t = wait_final(&app, &running).await;
    assert_eq!(t["abort_code"], "emergency_stop", "{t}");
    assert!(state.estop_latched());
    // And a release there, newer than the press, releases this server too.
    rig_catalog::catalog::Catalog::open(dir.path())
        .unwrap()
        .set_estop_latch(false, "cli", "rig-server estop release")
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while state.estop_latched() {
        assert!(Instant::now() < deadline, "the release was not followed");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn the_board_panel_reports_the_link_and_the_hello() {
    let (app, _state, _dir) = server(None);
    let (s, b) = get(&app, "/api/board").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(b["link"], "idle");
    assert_eq!(b["armed"], false);
    assert!(b["hello"].is_null());
    let id = create(&app, json!({"board": "in-process", "duration_s": 0.3})).await;
    wait_final(&app, &id).await;
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["board"], "in-process");
    assert_eq!(b["link"], "idle");
    assert!(b["hello"]["firmware_version"].is_array(), "{b}");
    assert_eq!(b["counters"]["frames_received"], 300);
    assert_eq!(b["counters"]["deadline_misses"], 0);
}

#[tokio::test]
async fn presets_list_scenarios_events_and_controller_schemas() {
    let (app, _state, _dir) = server(None);
    let (s, p) = get(&app, "/api/presets").await;
    assert_eq!(s, StatusCode::OK);
    let names: Vec<&str> = p["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, plant_model::PRESETS);
    assert!(p["scenarios"][0]["scenario"]["events"].is_array());
    let kinds: Vec<&str> = p["event_examples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["kind"].as_str().unwrap())
        .collect();
    assert!(
        kinds.contains(&"torque-pulse") && kinds.contains(&"pwm-offset"),
        "{kinds:?}"
    );
    let clf = p["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "clf")
        .unwrap();
    let alpha = clf["params"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["field"] == "clf.alpha")
        .unwrap();
    assert_eq!(
        alpha["default"].as_f64().unwrap() as f32,
        firmware_core::defaults::clf().alpha
    );
    assert!(
        p["controllers"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["name"] == "pid")
    );

    // Every example event is a schedule the server accepts.
    let mut events = Vec::new();
    for (i, e) in p["event_examples"].as_array().unwrap().iter().enumerate() {
        let mut e = e.clone();
        e["start_s"] = json!(0.1 + 0.05 * i as f64);
        events.push(e);
    }
    for e in events {
        let schedule = json!({"name": "x", "onset_s": 0.1, "duration_s": 1.0, "events": [e]});
        let cfg = json!({"board": "in-process", "schedule": schedule});
        let c: rig_core::config::TrialConfig = serde_json::from_value(cfg).unwrap();
        c.check().unwrap_or_else(|err| panic!("{e}: {err}"));
    }
}

#[tokio::test]
async fn with_a_token_every_api_call_needs_it() {
    let (app, _state, _dir) = server(Some(TOKEN));
    let (s, _) = get(&app, "/api/board").await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, _) = post_empty(&app, "/api/estop").await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, _) = get(&app, "/api/live").await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);

    let req = Request::get("/api/board")
        .header(header::AUTHORIZATION, format!("Bearer {TOKEN}"))
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::OK);
    let req = Request::get("/api/board")
        .header(header::AUTHORIZATION, "Bearer wrong-token-0123456789")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::UNAUTHORIZED);

    let login = |token: &str| {
        Request::post("/api/login")
            .header(header::CONTENT_TYPE, "application/x-www-form-urlencoded")
            .body(Body::from(format!("token={token}")))
            .unwrap()
    };
    let (s, _, _) = send(&app, login("nope-nope-nope-nope")).await;
    assert_eq!(s, StatusCode::UNAUTHORIZED);
    let (s, h, _) = send(&app, login(TOKEN)).await;
    assert_eq!(s, StatusCode::SEE_OTHER);
    let cookie = h[header::SET_COOKIE].to_str().unwrap();
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let pair = cookie.split(';').next().unwrap().to_string();
    assert!(
        !pair.contains(TOKEN),
        "the cookie carries the token itself: {pair}"
    );
    let req = Request::get("/api/board")
        .header(header::COOKIE, pair)
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::OK);
    // The raw token as a cookie is no session.
    let req = Request::get("/api/board")
        .header(header::COOKIE, format!("hilrig_token={TOKEN}"))
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::UNAUTHORIZED);

    // The page itself carries no secret and shows the login form.
    let (s, h, b) = send(&app, Request::get("/").body(Body::empty()).unwrap()).await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        h[header::CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    assert!(String::from_utf8_lossy(&b).contains("/api/login"));
}

#[tokio::test]
async fn without_a_token_a_foreign_host_is_refused() {
    let (app, _state, _dir) = server(None);
    let req = Request::get("/api/board")
        .header(header::HOST, "rebind.example:8080")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::FORBIDDEN);
    let req = Request::get("/api/board")
        .header(header::HOST, "127.0.0.1:8080")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::OK);
}

#[tokio::test]
async fn the_page_and_its_vendored_charts_are_served() {
    let (app, _state, _dir) = server(None);
    for (uri, ct) in [
        ("/", "text/html"),
        ("/app.js", "text/javascript"),
        ("/charts.js", "text/javascript"),
        ("/vendor/uPlot.iife.min.js", "text/javascript"),
        ("/vendor/uPlot.min.css", "text/css"),
        ("/foxglove/hilrig.json", "application/json"),
    ] {
        let (s, h, b) = send(&app, Request::get(uri).body(Body::empty()).unwrap()).await;
        assert_eq!(s, StatusCode::OK, "{uri}");
        assert!(
            h[header::CONTENT_TYPE].to_str().unwrap().starts_with(ct),
            "{uri}"
        );
        assert!(!b.is_empty());
    }
}

#[tokio::test]
async fn a_trial_flies_the_default_virtual_board() {
    let (app, _state, _dir) = server(None);
    let id = create(&app, json!({"duration_s": 0.3})).await;
    let t = wait_final(&app, &id).await;
    assert_eq!(t["board"], "virtual");
    assert_eq!(t["status"], "completed", "{t}");
    assert_eq!(t["report"]["periods"], 300);
    assert!(t["report"]["hello"].is_object());
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["board"], "virtual");
}

/// An `exec:` board the operator named is offered on the form and flies from the API; the form
/// offers exactly the boards this rig allows.
#[tokio::test]
async fn an_allowed_board_program_is_offered_and_flies() {
    let board = format!("exec:{} board-virtual", env!("CARGO_BIN_EXE_rig-server"));
    let (app, _state, _dir) = server_with(allowing(&[&board]));
    let (_, p) = get(&app, "/api/presets").await;
    assert_eq!(
        p["options"]["board"],
        json!(["virtual", "in-process", "qemu", board]),
        "{p}"
    );
    let id = create(&app, json!({"board": board, "duration_s": 0.3})).await;
    let t = wait_final(&app, &id).await;
    assert_eq!(t["status"], "completed", "{t}");
    assert_eq!(t["board"], board.as_str());
    assert_eq!(t["report"]["periods"], 300);
}

#[tokio::test]
async fn a_restart_aborts_the_running_trial_and_resumes_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let cfg: rig_core::config::TrialConfig =
        serde_json::from_value(json!({"board": "in-process", "duration_s": 0.3})).unwrap();
    let spec = cfg.check().unwrap();
    {
        let c = rig_catalog::catalog::Catalog::open(dir.path()).unwrap();
        assert_eq!(
            c.schema_version().unwrap(),
            rig_catalog::schema::MIGRATIONS.len() as i64
        );
        for id in ["t1-000001-00000000", "t1-000002-00000000"] {
            c.enqueue(&rig_catalog::catalog::NewTrial {
                id,
                config: &cfg,
                spec: &spec,
                batch_id: None,
            })
            .unwrap();
        }
        // A server that died mid-trial left the first one running.
        assert_eq!(c.start_next(&[]).unwrap().unwrap().id, "t1-000001-00000000");
    }
    let state = AppState::start(config(dir.path())).unwrap();
    let app = app(state);
    let (_, crashed) = get(&app, "/api/trials/t1-000001-00000000").await;
    assert_eq!(crashed["status"], "aborted");
    assert_eq!(crashed["abort_code"], "interrupted");
    assert!(
        crashed["abort_reason"]
            .as_str()
            .unwrap()
            .contains("stopped while the trial was running")
    );
    // Nobody is known to be at the rig after a restart: the queue waits for a person.
    tokio::time::sleep(Duration::from_millis(800)).await;
    let (_, waiting) = get(&app, "/api/trials/t1-000002-00000000").await;
    assert_eq!(waiting["status"], "queued", "{waiting}");
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["queue_paused"], true, "{b}");
    assert!(
        b["paused_reason"].as_str().unwrap().contains("restarted"),
        "{b}"
    );
    let (s, v) = post_empty(&app, "/api/queue/resume").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let resumed = wait_final(&app, "t1-000002-00000000").await;
    assert_eq!(resumed["status"], "completed", "{resumed}");
}

/// The worker flies lone trials and those of batches this process holds the lock of; a batch
/// that a `rig-server batch` process runs on the same data directory is left to it.
#[test]
fn the_next_trial_skips_batches_another_process_runs() {
    let dir = tempfile::tempdir().unwrap();
    let cfg: rig_core::config::TrialConfig =
        serde_json::from_value(json!({"board": "in-process", "duration_s": 0.3})).unwrap();
    let spec = cfg.check().unwrap();
    let c = rig_catalog::catalog::Catalog::open(dir.path()).unwrap();
    c.create_batch("b-theirs", "theirs", "{}").unwrap();
    for (id, batch_id) in [
        ("t1-000001-00000000", Some("b-theirs")),
        ("t1-000002-00000000", None),
    ] {
        c.enqueue(&rig_catalog::catalog::NewTrial {
            id,
            config: &cfg,
            spec: &spec,
            batch_id,
        })
        .unwrap();
    }
    // The older trial is the batch's, but this process does not hold that batch.
    assert_eq!(c.start_next(&[]).unwrap().unwrap().id, "t1-000002-00000000");
    assert!(c.start_next(&["b-other"]).unwrap().is_none());
    let mine = c.start_next(&["b-other", "b-theirs"]).unwrap().unwrap();
    assert_eq!(mine.id, "t1-000001-00000000");
    assert_eq!(mine.batch_id.as_deref(), Some("b-theirs"));
}

/// A board that stays powered between trials, as a physical one does: every TCP connection
/// gets a board, and every byte the rig sends is kept for the test to decode.
fn powered_tcp_board() -> (String, std::sync::Arc<std::sync::Mutex<Vec<u8>>>) {
    use std::io::Read;
    use std::sync::{Arc, Mutex};
    struct Tee(std::net::TcpStream, Arc<Mutex<Vec<u8>>>);
    impl Read for Tee {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.0.read(buf)?;
            self.1.lock().unwrap().extend_from_slice(&buf[..n]);
            Ok(n)
        }
    }
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let heard = Arc::new(Mutex::new(Vec::new()));
    let sink = Arc::clone(&heard);
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let stream = stream.unwrap();
            stream.set_nodelay(true).unwrap();
            let tee = Tee(stream.try_clone().unwrap(), Arc::clone(&sink));
            std::thread::spawn(move || {
                firmware_virtual::serve(firmware_virtual::info(), tee, stream, None).unwrap()
            });
        }
    });
    (addr, heard)
}

#[tokio::test]
async fn estop_with_no_trial_running_reaches_an_idle_physical_board() {
    let (addr, heard) = powered_tcp_board();
    let board = format!("tcp:{addr}");
    let (app, _state, _dir) = server_with(allowing(&[&board]));
    let id = create(&app, json!({"board": board, "duration_s": 0.2})).await;
    assert_eq!(wait_final(&app, &id).await["status"], "completed");
    let heard_commands = |heard: &std::sync::Mutex<Vec<u8>>| {
        let mut commands = Vec::new();
        protocol::Decoder::<protocol::HostFrame>::new().feed(&heard.lock().unwrap(), |f| {
            if let Ok(protocol::HostFrame::Command(c)) = f {
                commands.push(c.command);
            }
        });
        commands
    };
    assert!(
        !heard_commands(&heard).contains(&protocol::Command::ClearEmergencyStop),
        "a trial never clears the board's latch"
    );
    heard.lock().unwrap().clear();

    let (s, v) = post_empty(&app, "/api/estop").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert!(v["stopped_trial"].is_null(), "{v}");
    assert_eq!(v["idle_board"]["board"], board.as_str(), "{v}");
    assert_eq!(v["idle_board"]["acknowledged"], true, "{v}");
    assert_eq!(
        heard_commands(&heard),
        [protocol::Command::EmergencyStop],
        "what the idle board heard"
    );

    // The board latched its own stop. Released on the page, the rig clears it there too, and
    // only then.
    heard.lock().unwrap().clear();
    let (s, v) = post_empty(&app, "/api/estop/release").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["board"]["acknowledged"], true, "{v}");
    assert_eq!(
        heard_commands(&heard),
        [protocol::Command::ClearEmergencyStop],
        "what the released board heard"
    );
    let id = create(&app, json!({"board": board, "duration_s": 0.2})).await;
    assert_eq!(wait_final(&app, &id).await["status"], "completed");

    // A board nobody can reach: the latch still holds, and the answer says the board was not told.
    let dead = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let dead_addr = dead.local_addr().unwrap();
    drop(dead);
    let (app2, _state2, _dir2) = server_with(allowing(&[&format!("tcp:{dead_addr}")]));
    let failing = create(
        &app2,
        json!({"board": format!("tcp:{dead_addr}"), "duration_s": 0.2}),
    )
    .await;
    assert_eq!(wait_final(&app2, &failing).await["status"], "aborted");
    let (s, v) = post_empty(&app2, "/api/estop").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["estop_latched"], true);
    assert_eq!(v["idle_board"]["acknowledged"], false, "{v}");
    assert!(
        v["idle_board"]["detail"]
            .as_str()
            .unwrap()
            .contains("could not tell"),
        "{v}"
    );
}

#[tokio::test]
async fn only_boards_the_operator_named_are_opened() {
    let (app, _state, _dir) = server(None);
    for board in [
        "serial:/dev/watchdog",
        "serial:/dev/ttyS0@115200",
        "tcp:127.0.0.1:22",
        "exec:sh -c reboot",
        "qemu:/tmp/x.elf",
    ] {
        let (s, v) = post_json(&app, "/api/trials", &json!({"board": board})).await;
        assert_eq!(s, StatusCode::FORBIDDEN, "{board}: {v}");
        let msg = v["error"].as_str().unwrap();
        assert!(
            msg.contains("--allow-board") && msg.contains(board.split(['@', ' ']).next().unwrap()),
            "{msg}"
        );
        let plan = json!({"name": "p", "board": board, "seeds": 1,
            "controllers": [{"controller": "pid"}], "scenarios": [{"scenario": "paper-exp1"}]});
        let (s, v) = post_json(&app, "/api/batches", &plan).await;
        assert_eq!(s, StatusCode::FORBIDDEN, "{board}: {v}");
    }
    let (_, list) = get(&app, "/api/trials").await;
    assert_eq!(
        list["trials"].as_array().unwrap().len(),
        0,
        "nothing was queued"
    );
}

#[tokio::test]
async fn what_a_client_queues_is_bounded() {
    let (app, _state, _dir) = server_with(|c| c.limits.max_queued = 2);
    // An hour at 4 kHz: over the per-trial cap, named by field.
    let (s, v) = post_json(
        &app,
        "/api/trials",
        &json!({"board": "in-process",
        "duration_s": 3600.0, "rate_hz": 4000.0}),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["duration_s"]);
    // A seed count of 2^40 is a 422 naming `seeds`, at once, and the server lives on.
    let plan = json!({"name": "huge", "board": "in-process", "seeds": 1_099_511_627_776u64,
        "controllers": [{"controller": "pid"}], "scenarios": [{"scenario": "paper-exp1"}]});
    let started = Instant::now();
    let (s, v) = post_json(&app, "/api/batches", &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["seeds"]);
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "{:?}",
        started.elapsed()
    );
    // The queue cap: hold the queue so nothing drains it, then fill it.
    let (s, _) = post_empty(&app, "/api/queue/pause").await;
    assert_eq!(s, StatusCode::OK);
    let short = json!({"board": "in-process", "duration_s": 0.3});
    create(&app, short.clone()).await;
    create(&app, short.clone()).await;
    let (s, v) = post_json(&app, "/api/trials", &short).await;
    assert_eq!(s, StatusCode::TOO_MANY_REQUESTS, "{v}");
    assert!(v["error"].as_str().unwrap().contains("--max-queued"), "{v}");
    let plan = json!({"name": "two", "board": "in-process", "seeds": 1,
        "controllers": [{"controller": "pid"}], "scenarios": [{"scenario": "paper-exp1"}]});
    let (s, _) = post_json(&app, "/api/batches", &plan).await;
    assert_eq!(s, StatusCode::TOO_MANY_REQUESTS);
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["queued"], 2);
}

#[tokio::test]
async fn a_page_on_another_origin_cannot_press_stop_or_listen() {
    let (app, state, _dir) = server(None);
    let foreign = |uri: &str, origin: Option<&str>, site: Option<&str>| {
        let mut r = Request::post(uri).header(header::HOST, "127.0.0.1:8080");
        if let Some(o) = origin {
            r = r.header(header::ORIGIN, o);
        }
        if let Some(s) = site {
            r = r.header("sec-fetch-site", s);
        }
        r.body(Body::empty()).unwrap()
    };
    for (origin, site) in [
        (Some("http://evil.example"), None),
        (Some("null"), None),
        (Some("http://127.0.0.1:9999"), Some("same-site")),
        (None, Some("cross-site")),
    ] {
        for uri in [
            "/api/estop",
            "/api/trials/t1-000001-00000000/stop",
            "/api/estop/release",
        ] {
            let (s, _, b) = send(&app, foreign(uri, origin, site)).await;
            assert_eq!(s, StatusCode::FORBIDDEN, "{uri} from {origin:?}/{site:?}");
            let text = String::from_utf8_lossy(&b);
            assert!(text.contains("same-origin rule"), "{text}");
        }
        assert!(!state.estop_latched(), "a foreign page latched the stop");
    }
    // GETs that make the rig work (a report written and its statistics run, an archive
    // decoded) are held to the same rule; a plain read is not.
    for (uri, refused) in [
        ("/api/batches/b1-000001/report", true),
        ("/api/trials/t1-000001-00000000/series", true),
        ("/api/trials", false),
    ] {
        let req = Request::get(uri)
            .header(header::HOST, "127.0.0.1:8080")
            .header("sec-fetch-site", "cross-site")
            .body(Body::empty())
            .unwrap();
        let (s, _, b) = send(&app, req).await;
        assert_eq!(
            s == StatusCode::FORBIDDEN,
            refused,
            "{uri}: {s} {}",
            String::from_utf8_lossy(&b)
        );
    }
    // The live feed: a WebSocket upgrade from another origin.
    let req = Request::get("/api/live")
        .header(header::HOST, "127.0.0.1:8080")
        .header(header::ORIGIN, "http://evil.example")
        .header(header::UPGRADE, "websocket")
        .header(header::CONNECTION, "upgrade")
        .header("sec-websocket-version", "13")
        .header("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::FORBIDDEN);
    // The rig's own page, and a client that is not a browser, still press it.
    let (s, _, _) = send(
        &app,
        foreign(
            "/api/estop",
            Some("http://127.0.0.1:8080"),
            Some("same-origin"),
        ),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert!(state.estop_latched());
}

#[tokio::test]
async fn a_body_that_would_take_long_to_check_is_refused_at_once() {
    let (app, _state, _dir) = server(None);
    // 5 000 events: checking them pairwise took seconds of a server worker (16 000, 1.2 MB,
    // took 8 s; that body is now over the 1 MiB limit too).
    let event = json!({"kind": "torque-pulse", "start_s": 0.6, "duration_s": 0.001,
        "torque_body_nm": [0.01, 0.0, 0.0]});
    let events: Vec<Value> = (0..5_000).map(|_| event.clone()).collect();
    let body = json!({"board": "in-process", "schedule": {"name": "s", "onset_s": 0.5,
        "duration_s": 1.0, "events": events}});
    let t0 = Instant::now();
    let (s, v) = post_json(&app, "/api/trials", &body).await;
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["schedule.events"]);
    // 1000 scenario entries: the same for a plan (40 000 took 15 s).
    let scenarios: Vec<Value> = (0..1_000)
        .map(|i| json!({"name": format!("s{i}"), "scenario": "paper-exp1"}))
        .collect();
    let plan = json!({"name": "wide", "board": "in-process", "seeds": 1,
        "controllers": [{"controller": "pid"}], "scenarios": scenarios});
    let t0 = Instant::now();
    let (s, v) = post_json(&app, "/api/batches", &plan).await;
    assert!(t0.elapsed() < Duration::from_secs(3), "{:?}", t0.elapsed());
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["scenarios"]);
}

/// A virtual board on a pseudo-terminal whose slave side is reached through `link`, as a USB
/// board's `/dev/ttyACM0` is: plugged in when made, unplugged when dropped (the link is removed
/// and the board ends).
struct PluggedBoard {
    child: std::process::Child,
    link: std::path::PathBuf,
    _slave: std::os::fd::OwnedFd,
}

impl PluggedBoard {
    fn plug(link: &std::path::Path) -> Self {
        let pty = firmware_virtual::pty::Pty::open().unwrap();
        let slave_path = pty.slave_path().to_path_buf();
        let (master_in, master_out, slave) = pty.into_parts().unwrap();
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_rig-server"))
            .arg("board-virtual")
            .stdin(master_in)
            .stdout(master_out)
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::os::unix::fs::symlink(&slave_path, link).unwrap();
        Self {
            child,
            link: link.to_path_buf(),
            _slave: slave,
        }
    }
}

impl Drop for PluggedBoard {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.link);
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `GET /api/board` until its `watch` satisfies `pred` (10 s).
async fn wait_watch(app: &Router, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (s, v) = get(app, "/api/board").await;
        assert_eq!(s, StatusCode::OK, "{v}");
        if pred(&v["watch"]) {
            return v["watch"].clone();
        }
        assert!(
            Instant::now() < deadline,
            "watch never {what}: {}",
            v["watch"]
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_watched_board_is_seen_plugged_in_hands_its_port_to_a_trial_and_is_seen_unplugged() {
    let devdir = tempfile::tempdir().unwrap();
    let dev = devdir.path().join("ttyBENCH");
    let board = format!("serial:{}@921600", dev.display());
    let spec = BoardSpec::parse(&board).unwrap();
    let (app, _state, _dir) = server_with(|c| c.watch_board = Some(spec.clone()));

    let w = wait_watch(&app, "looked for and absent", |w| {
        w["present"] == false
            && w["detail"]
                .as_str()
                .is_some_and(|d| d.contains("not there"))
    })
    .await;
    assert_eq!(w["board"], board.as_str());

    // Plugged in: it answers, says what it is, and acknowledges the disarm.
    let plugged = PluggedBoard::plug(&dev);
    let w = wait_watch(&app, "answering and disarmed", |w| {
        w["answering"] == true && w["disarmed"] == true
    })
    .await;
    assert_eq!(w["hello"]["board"], "Virtual", "{w}");
    assert!(
        w["board_latched"].is_null(),
        "not asked while not latched: {w}"
    );

    // A trial on it: the watch hands the port over (it is opened exclusively) and takes it back.
    let id = create(&app, json!({"board": board, "duration_s": 0.5})).await;
    let row = wait_final(&app, &id).await;
    assert_eq!(row["status"], "completed", "{row}");
    wait_watch(&app, "back after the trial", |w| {
        w["answering"] == true && w["in_use"] == false
    })
    .await;

    // The emergency stop reaches the idle board through the watch's port, and the watch then
    // sees the board latched.
    let (s, v) = post_empty(&app, "/api/estop").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["idle_board"]["acknowledged"], true, "{v}");
    wait_watch(&app, "latched", |w| w["board_latched"] == true).await;

    // Unplugged.
    drop(plugged);
    let w = wait_watch(&app, "unplugged", |w| w["present"] == false).await;
    assert_eq!(w["answering"], false, "{w}");
}
