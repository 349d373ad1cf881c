//! The batch routes of the JSON API through `tower::ServiceExt::oneshot`, and a server restart
//! that resumes an interrupted batch. Trials fly the in-process board, 0.3 s each.
// Test helpers too: a panic with the value is the failure report.
#![allow(clippy::unwrap_used)]

use crate::common;

use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use serde_json::{Value, json};

use common::{get, send};
use rig_catalog::batch::{BatchStore, Plan};
use rig_catalog::catalog::CatalogStatus;
use rig_host::boards::BoardOptions;
use rig_server::server::{AppState, ServerConfig, app};

fn start(dir: &std::path::Path) -> (Router, AppState) {
    let state = AppState::start(ServerConfig::new(dir.to_path_buf())).unwrap();
    (app(state.clone()), state)
}

async fn post_plan(app: &Router, plan: &Value) -> (StatusCode, Value) {
    let req = Request::post("/api/batches")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from(plan.to_string()))
        .unwrap();
    let (s, _, b) = send(app, req).await;
    (s, serde_json::from_slice(&b).unwrap_or(Value::Null))
}

/// Two controllers × one scenario × two seeds, 0.3 s each, in process.
fn small_plan() -> Value {
    json!({
        "name": "api-smoke",
        "board": "in-process",
        "seeds": 2,
        "base": {"duration_s": 0.3},
        "controllers": [{"controller": "clf"}, {"controller": "pid"}],
        "scenarios": [{"scenario": "paper-exp1"}],
    })
}

async fn wait_done(app: &Router, id: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (s, v) = get(app, &format!("/api/batches/{id}")).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        if v["done"] == v["total"] {
            return v;
        }
        assert!(Instant::now() < deadline, "batch {id} stuck at {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn fields(v: &Value) -> Vec<String> {
    v["fields"]
        .as_array()
        .unwrap_or_else(|| panic!("no fields in {v}"))
        .iter()
        .map(|f| f["field"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test]
async fn a_batch_is_queued_flown_listed_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (app, state) = start(dir.path());
    let (s, created) = post_plan(&app, &small_plan()).await;
    assert_eq!(s, StatusCode::CREATED, "{created}");
    assert_eq!(created["total"], 4);
    let id = created["batch_id"].as_str().unwrap().to_string();

    let (s, list) = get(&app, "/api/batches").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(list["batches"][0]["batch_id"], id.as_str());
    assert_eq!(list["batches"][0]["name"], "api-smoke");

    let done = wait_done(&app, &id).await;
    assert_eq!(done["completed"], 4, "{done}");
    assert_eq!(done["failures"], 0, "{done}");
    assert_eq!(done["pending"], 0, "{done}");
    assert!(done["eta_s"].is_null(), "nothing pending, no ETA: {done}");

    // The batch's trials went through the one catalog queue, tagged with the batch.
    let (_, trials) = get(&app, &format!("/api/trials?batch_id={id}")).await;
    let trials = trials["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 4);
    assert!(trials.iter().all(|t| t["status"] == "completed"));

    let (s, h, html) = send(
        &app,
        Request::get(format!("/api/batches/{id}/report"))
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        h[header::CONTENT_TYPE]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let html = String::from_utf8(html.to_vec()).unwrap();
    assert!(html.contains("api-smoke"), "names the plan");
    // Its sortable tables' script runs: the policy allows it, and only it, by its hash.
    let script = html
        .split("<script>")
        .nth(1)
        .and_then(|s| s.split("</script>").next())
        .expect("an inline script");
    let hash = {
        use base64::Engine as _;
        use sha2::Digest as _;
        base64::engine::general_purpose::STANDARD.encode(sha2::Sha256::digest(script.as_bytes()))
    };
    let csp = h[header::CONTENT_SECURITY_POLICY].to_str().unwrap();
    assert!(
        csp.contains(&format!("script-src 'sha256-{hash}'")) && csp.contains("default-src 'none'"),
        "{csp}"
    );
    assert_eq!(html.matches("<script").count(), 1, "one script, inline");
    let t0 = trials[0]["id"].as_str().unwrap();
    assert!(
        html.contains(&format!("/api/trials/{t0}/mcap")),
        "served links go through the API"
    );
    let on_disk = dir.path().join("batches").join(&id).join("report");
    for f in ["report.html", "report.json", "report.csv"] {
        assert!(on_disk.join(f).is_file(), "{f} written");
    }
    state.shutdown();
}

#[tokio::test]
async fn a_bad_plan_is_a_422_naming_each_field() {
    let dir = tempfile::tempdir().unwrap();
    let (app, state) = start(dir.path());
    let mut plan = small_plan();
    plan["seeds"] = json!([1, 1]);
    plan["controllers"][0]["clf"] = json!({"delta": -1.0});
    plan["scenarios"]
        .as_array_mut()
        .unwrap()
        .push(json!({"name": "nothing"}));
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    let f = fields(&v);
    assert!(f.contains(&"seeds".to_string()), "{f:?}");
    assert!(f.contains(&"scenarios[1].scenario".to_string()), "{f:?}");
    // Values are checked per combination once the shape is right.
    let mut plan = small_plan();
    plan["controllers"][0]["clf"] = json!({"delta": -1.0});
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["controllers[0] × scenarios[0]: clf.delta"]);

    // Misspelt and mistyped fields are named too, never a 500.
    let mut plan = small_plan();
    plan["controllers"][1]["delat"] = json!(0.5);
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["controllers[1].delat"], "{v}");
    let mut plan = small_plan();
    plan["seeds"] = json!("many");
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["seeds"], "{v}");
    let mut plan = small_plan();
    plan["boadr"] = json!("qemu");
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["boadr"], "{v}");
    // A class of fleet workers is the fleet's to fly: this rig names the field and queues none.
    let mut plan = small_plan();
    plan["worker_class"] = json!("bench");
    let (s, v) = post_plan(&app, &plan).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    assert_eq!(fields(&v), ["worker_class"], "{v}");
    assert!(v.to_string().contains("--on-fleet"), "{v}");

    let (_, list) = get(&app, "/api/batches").await;
    assert_eq!(list["batches"], json!([]), "nothing was created");
    state.shutdown();
}

#[tokio::test]
async fn unknown_batch_ids_are_404_and_bad_ones_400() {
    let dir = tempfile::tempdir().unwrap();
    let (app, state) = start(dir.path());
    for uri in [
        "/api/batches/b1-00000000",
        "/api/batches/b1-00000000/report",
    ] {
        let (s, v) = get(&app, uri).await;
        assert_eq!(s, StatusCode::NOT_FOUND, "{uri}: {v}");
        assert!(v["error"].as_str().unwrap().contains("b1-00000000"), "{v}");
    }
    for uri in [
        "/api/batches/..%2F..%2Fetc/report",
        "/api/batches/B1-UPPER",
        "/api/batches/b1.x",
    ] {
        let (s, v) = get(&app, uri).await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{uri}: {v}");
    }
    assert!(
        !dir.path().join("batches").exists(),
        "no directory made for a bad or unknown id"
    );
    state.shutdown();
}

#[tokio::test]
async fn a_restart_resumes_an_interrupted_batch() {
    let dir = tempfile::tempdir().unwrap();
    let plan: Plan = serde_json::from_value(small_plan()).unwrap();
    let (batch_id, completed_id, completed_finished_ms, interrupted_id) = {
        let mut store = BatchStore::open(dir.path()).unwrap();
        let id = store.create(&plan).unwrap();
        // One slot flown to its end, as a runner would.
        let (done_id, config) = store.claim_next(&id).unwrap().unwrap();
        let outcome = rig_host::trial::run(
            &config.check().unwrap(),
            &done_id,
            &store.mcap_dir(),
            &BoardOptions::default(),
            &rig_core::engine::TrialControl::default(),
            None,
        )
        .unwrap();
        store.finish(&outcome).unwrap();
        // The next one taken and never finished: the rig died mid-trial.
        let (running_id, _) = store.claim_next(&id).unwrap().unwrap();
        let finished = store.catalog().get(&done_id).unwrap().unwrap().finished_ms;
        (id, done_id, finished, running_id)
    };

    let (app, state) = start(dir.path());
    // The restart found work queued: it waits for a person to resume it.
    tokio::time::sleep(Duration::from_millis(700)).await;
    let (_, v) = get(&app, &format!("/api/batches/{batch_id}")).await;
    assert_eq!(v["completed"], 1, "nothing flew before the resume: {v}");
    let (_, b) = get(&app, "/api/board").await;
    assert_eq!(b["queue_paused"], true, "{b}");
    let req = Request::post("/api/queue/resume")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::OK);
    let done = wait_done(&app, &batch_id).await;
    assert_eq!(done["completed"], 4, "{done}");
    assert_eq!(done["reruns"], 1, "the interrupted slot flew again: {done}");
    state.shutdown();

    let store = BatchStore::open(dir.path()).unwrap();
    let trials = store.trials(&batch_id).unwrap();
    assert_eq!(trials.len(), 5, "four slots, one of them twice");
    let first = trials.iter().find(|t| t.trial_id == completed_id).unwrap();
    assert_eq!(
        first.finished_ms, completed_finished_ms,
        "never flown again"
    );
    let cut = trials
        .iter()
        .find(|t| t.trial_id == interrupted_id)
        .unwrap();
    assert_eq!(cut.status, Some(CatalogStatus::Aborted));
    let again: Vec<_> = trials.iter().filter(|t| t.slot == cut.slot).collect();
    assert_eq!(again.len(), 2);
    assert_eq!(again[1].attempt, 2);
    assert_eq!(again[1].status, Some(CatalogStatus::Completed));

    // A second restart finds nothing to do and leaves the finished batch alone.
    let (app, state) = start(dir.path());
    let (_, v) = get(&app, &format!("/api/batches/{batch_id}")).await;
    assert_eq!(v["done"], 4);
    assert_eq!(v["reruns"], 1);
    state.shutdown();
}

/// Queuing a large batch takes the catalog for a while; the emergency stop must not wait for it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_estop_latches_at_once_while_a_large_batch_is_being_queued() {
    let dir = tempfile::tempdir().unwrap();
    let (app, state) = start(dir.path());
    let req = Request::post("/api/queue/pause")
        .body(Body::empty())
        .unwrap();
    assert_eq!(send(&app, req).await.0, StatusCode::OK);
    let mut plan = small_plan();
    plan["seeds"] = json!(4000); // 8000 trials
    let creating = {
        let app = app.clone();
        tokio::spawn(async move {
            let t0 = Instant::now();
            let (s, v) = post_plan(&app, &plan).await;
            (s, v["total"].clone(), t0.elapsed())
        })
    };
    tokio::time::sleep(Duration::from_millis(30)).await;
    let pressed = Instant::now();
    let estop = {
        let app = app.clone();
        tokio::spawn(async move {
            let req = Request::post("/api/estop").body(Body::empty()).unwrap();
            send(&app, req).await.0
        })
    };
    while !state.estop_latched() {
        assert!(
            pressed.elapsed() < Duration::from_millis(200),
            "the e-stop waited for the batch"
        );
        tokio::task::yield_now().await;
    }
    let latched_after = pressed.elapsed();
    let (s, total, took) = creating.await.unwrap();
    assert_eq!(s, StatusCode::CREATED);
    assert_eq!(total, 8000);
    assert_eq!(estop.await.unwrap(), StatusCode::OK);
    eprintln!(
        "queuing 8000 trials took {took:?}; the e-stop latched {latched_after:?} after the press"
    );
    state.shutdown();
}
