use super::*;
use crate::batch::Seeds;

fn plan() -> Plan {
    Plan::from_toml(
        r#"
name = "t"
seeds = 2
[base]
duration_s = 0.5
[[controllers]]
controller = "clf"
[[scenarios]]
scenario = "paper-exp1"
[[scenarios]]
scenario = "paper-exp2"
"#,
    )
    .unwrap()
}

fn attempt(slot: u32, attempt: u32, status: Option<CatalogStatus>) -> BatchTrial {
    BatchTrial {
        trial_id: format!("t{slot}-{attempt}"),
        slot,
        attempt,
        controller: "clf".into(),
        scenario: "s".into(),
        seed: 1,
        repeat: 0,
        status,
        abort_reason: None,
        report: None,
        started_ms: Some(1_000),
        finished_ms: status.filter(|s| s.is_final()).map(|_| 2_000),
        worker: None,
    }
}

#[test]
fn slot_outcomes_count_reruns_and_final_aborts() {
    use CatalogStatus::*;
    let trials = [
        attempt(0, 1, Some(Completed)),
        attempt(1, 1, Some(Aborted)),
        attempt(1, 2, Some(Crashed)),
        attempt(2, 1, Some(Aborted)),
        attempt(2, 2, Some(Aborted)),
        attempt(2, 3, Some(Aborted)),
        attempt(3, 1, Some(Aborted)),
        attempt(3, 2, Some(Queued)),
        attempt(4, 1, None),
    ];
    let s = summarize_status("b", "n".into(), "in-process".into(), 0, 6, &trials, 11_000);
    assert_eq!((s.completed, s.crashed, s.aborted), (1, 1, 1));
    assert_eq!((s.done, s.pending, s.failures), (3, 3, 2));
    assert_eq!(
        s.reruns,
        1 + 2 + 1,
        "slot 1: one, slot 2: two of three, slot 3: one"
    );
    // 7 attempts finished in 10 s since the first start; 3 slots left.
    let eta = s.eta_s.unwrap();
    assert!((eta - 3.0 * 10.0 / 7.0).abs() < 1e-9, "{eta}");
}

#[test]
fn create_queues_one_trial_per_slot_and_claims_are_exclusive() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = BatchStore::open(dir.path()).unwrap();
    let id = store.create(&plan()).unwrap();
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 4);
    assert!(
        trials
            .iter()
            .all(|t| t.status == Some(CatalogStatus::Queued) && t.attempt == 1)
    );
    let other = BatchStore::open(dir.path()).unwrap();
    let mut claimed = std::collections::BTreeSet::new();
    for s in [&store, &other, &store, &other] {
        let (tid, config) = s.claim_next(&id).unwrap().unwrap();
        assert!(claimed.insert(tid), "claimed twice");
        assert_eq!(config.board.as_deref(), Some("in-process"));
    }
    assert!(store.claim_next(&id).unwrap().is_none());
    assert_eq!(store.status(&id).unwrap().pending, 4);
}

#[test]
fn resume_reruns_interrupted_slots_up_to_the_attempt_limit() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = BatchStore::open(dir.path()).unwrap();
    let id = store.create(&plan()).unwrap();
    let (first, _) = store.claim_next(&id).unwrap().unwrap();
    let interrupted = store.resume(&id).unwrap();
    assert_eq!(interrupted, [first]);
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 5);
    let slot0: Vec<_> = trials.iter().filter(|t| t.slot == 0).collect();
    assert_eq!(slot0.len(), 2);
    assert_eq!(slot0[0].abort_reason.as_deref(), Some(INTERRUPTED));
    assert_eq!(
        (slot0[1].attempt, slot0[1].status),
        (2, Some(CatalogStatus::Queued))
    );
    // A second resume with nothing interrupted queues nothing more.
    assert!(store.resume(&id).unwrap().is_empty());
    assert_eq!(store.trials(&id).unwrap().len(), 5);

    // Abort every attempt of every slot until the limit.
    for _ in 0..MAX_ATTEMPTS + 1 {
        while let Some((tid, _)) = store.claim_next(&id).unwrap() {
            store
                .abort(
                    &tid,
                    &rig_core::abort::Abort::new(
                        rig_core::abort::AbortCode::LinkLost,
                        "board on fire",
                    ),
                )
                .unwrap();
        }
        store.resume(&id).unwrap();
    }
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 4 * MAX_ATTEMPTS as usize);
    let s = store.status(&id).unwrap();
    assert_eq!((s.aborted, s.pending, s.done), (4, 0, 4));
}

#[test]
fn an_attempt_recorded_without_its_trial_is_queued_under_its_id() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = BatchStore::open(dir.path()).unwrap();
    let id = store.create(&plan()).unwrap();
    // As if killed between writing the attempt and queueing its trial.
    let victim = store.trials(&id).unwrap()[2].trial_id.clone();
    store
        .catalog()
        .db()
        .execute(
            "DELETE FROM trials WHERE id = ?1",
            crate::db::params![victim.as_str()],
        )
        .unwrap();
    assert_eq!(store.trials(&id).unwrap()[2].status, None);
    store.resume(&id).unwrap();
    let trials = store.trials(&id).unwrap();
    assert_eq!(trials.len(), 4, "no second attempt");
    assert_eq!(trials[2].trial_id, victim);
    assert_eq!(trials[2].status, Some(CatalogStatus::Queued));
}

#[test]
fn an_unfinished_batch_is_found_by_its_plan() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = BatchStore::open(dir.path()).unwrap();
    let id = store.create(&plan()).unwrap();
    assert_eq!(
        store.unfinished_with_plan(&plan()).unwrap(),
        Some(id.clone())
    );
    let mut other = plan();
    other.seeds = Seeds::Count(3);
    assert_eq!(store.unfinished_with_plan(&other).unwrap(), None);
    assert_eq!(store.plan(&id).unwrap(), plan().resolved());
    assert!(matches!(store.status("nope"), Err(BatchError::NotFound(_))));
}

#[test]
fn a_single_rig_refuses_a_plan_for_a_class_of_fleet_workers_and_queues_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut store = BatchStore::open(dir.path()).unwrap();
    let mut p = plan();
    p.worker_class = Some("bench".into());
    let e = store.create(&p).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("worker_class") && text.contains("--on-fleet"),
        "{text}"
    );
    assert!(store.batch_ids().unwrap().is_empty());
    assert_eq!(store.catalog().queued().unwrap(), 0);
}

#[test]
fn a_worker_class_is_a_tag_or_the_plan_names_the_field() {
    for bad in [
        "",
        "Bench",
        "bench one",
        "serial:/dev/ttyUSB0",
        &"b".repeat(65),
    ] {
        let mut p = plan();
        p.worker_class = Some(bad.into());
        let e = p.expand().unwrap_err();
        assert!(
            e.0.iter().any(|f| f.field == "worker_class"),
            "{bad:?}: {e}"
        );
    }
    let mut p = plan();
    p.worker_class = Some("bench-2.lab_a".into());
    assert!(p.expand().is_ok());
    // A plan without one serialises as before (resumes compare plans by their JSON).
    let json = serde_json::to_string(&plan()).unwrap();
    assert!(!json.contains("worker_class"), "{json}");
}

#[test]
fn names_with_control_characters_are_refused_by_field() {
    let mut p = plan();
    p.name = "night\0run".into();
    p.controllers[0].name = Some("clf\n".into());
    let e = p.expand().unwrap_err();
    let fields: Vec<&str> = e.0.iter().map(|f| f.field.as_str()).collect();
    assert!(fields.contains(&"name"), "{fields:?}");
    assert!(fields.contains(&"controllers[0].name"), "{fields:?}");
    let mut p = plan();
    p.name = "night run — ünïcode".into();
    assert!(p.expand().is_ok());
}
