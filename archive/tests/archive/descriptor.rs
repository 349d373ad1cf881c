//! The schema checked by an independent protobuf implementation (prost-reflect): the
//! descriptor set parses, every message in the file decodes against it with no unknown field,
//! and the values sit at the Foxglove message paths the README documents.
// Helpers outside #[test] fns are test code too; clippy.toml only exempts the fns.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use hilrig_archive::*;
use prost_reflect::{DescriptorPool, DynamicMessage, Value};

/// Walks a Foxglove-style path such as `torque_nm.x`.
fn at(msg: &DynamicMessage, path: &str) -> Value {
    let mut parts = path.split('.');
    let first = parts.next().unwrap();
    let mut value = msg
        .get_field_by_name(first)
        .unwrap_or_else(|| panic!("{path}: no field {first}"))
        .into_owned();
    for part in parts {
        let inner = value
            .as_message()
            .unwrap_or_else(|| panic!("{path}: not a message"));
        value = inner
            .get_field_by_name(part)
            .unwrap_or_else(|| panic!("{path}: no field {part}"))
            .into_owned();
    }
    value
}

fn f(msg: &DynamicMessage, path: &str) -> f64 {
    at(msg, path)
        .as_f64()
        .unwrap_or_else(|| panic!("{path} is not a double"))
}

fn assert_no_unknown_fields(msg: &DynamicMessage, topic: &str) {
    assert_eq!(
        msg.unknown_fields().count(),
        0,
        "{topic}: fields missing from the descriptor"
    );
    for (_, value) in msg.fields() {
        if let Some(inner) = value.as_message() {
            assert_no_unknown_fields(inner, topic);
        }
    }
}

#[test]
fn descriptor_names_every_message_with_foxglove_friendly_fields() {
    let pool = DescriptorPool::decode(descriptor_set().as_slice()).unwrap();
    let attitude = pool.get_message_by_name("hilrig.archive.Attitude").unwrap();
    let names: Vec<String> = attitude.fields().map(|f| f.name().to_string()).collect();
    assert_eq!(names, ["k", "q", "roll_deg", "pitch_deg", "yaw_deg"]);
    let q = pool
        .get_message_by_name("hilrig.archive.Quaternion")
        .unwrap();
    let names: Vec<(String, u32)> = q.fields().map(|f| (f.name().into(), f.number())).collect();
    // Same numbering as foxglove.Quaternion.
    assert_eq!(
        names,
        [
            ("x".into(), 1),
            ("y".into(), 2),
            ("z".into(), 3),
            ("w".into(), 4)
        ]
    );
    for topic in TOPICS {
        let name = format!("hilrig.archive.{}", topic.message);
        assert!(pool.get_message_by_name(&name).is_some(), "{name}");
    }
}

#[test]
fn every_recorded_message_decodes_against_its_schema() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let n = 300;
    crate::common::write_trial(&path, n, &RecorderOptions::default());
    let bytes = std::fs::read(&path).unwrap();

    let mut pools = BTreeMap::new();
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    let mut events = Vec::new();
    let mut foxglove = Vec::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message.channel.schema.as_ref().unwrap();
        let pool = pools
            .entry(schema.name.clone())
            .or_insert_with(|| DescriptorPool::decode(&schema.data[..]).unwrap());
        let desc = pool.get_message_by_name(&schema.name).unwrap();
        let msg = DynamicMessage::decode(desc, &message.data[..]).unwrap();
        let topic = message.channel.topic.as_str();
        assert_no_unknown_fields(&msg, topic);
        *per_topic.entry(topic.to_string()).or_default() += 1;
        assert_eq!(message.log_time, message.publish_time);

        if topic.starts_with("/foxglove/") {
            foxglove.push((
                topic.to_string(),
                schema.name.clone(),
                message.log_time,
                msg,
            ));
            continue;
        }
        if topic == "/events" {
            events.push((
                message.log_time,
                at(&msg, "kind").as_str().unwrap().to_string(),
                at(&msg, "detail").as_str().unwrap().to_string(),
            ));
            continue;
        }
        let k = at(&msg, "k").as_u64().unwrap();
        let p = crate::common::period(k);
        assert_eq!(
            message.log_time, p.t_sim_ns,
            "{topic}: log time is simulation time"
        );
        match topic {
            "/truth/attitude" => {
                assert_eq!(f(&msg, "q.w"), p.truth.q[0]);
                assert_eq!(f(&msg, "q.x"), p.truth.q[1]);
                assert_eq!(f(&msg, "q.y"), p.truth.q[2]);
                assert_eq!(f(&msg, "roll_deg"), p.truth.euler_deg[0]);
                assert_eq!(f(&msg, "pitch_deg"), p.truth.euler_deg[1]);
                assert_eq!(f(&msg, "yaw_deg"), p.truth.euler_deg[2]);
            }
            "/truth/rates" => {
                assert_eq!(f(&msg, "omega_rad_s.x"), p.truth.omega_rad_s[0]);
                assert_eq!(f(&msg, "omega_rad_s.z"), p.truth.omega_rad_s[2]);
                assert_eq!(f(&msg, "rotor_rpm.m4"), p.truth.rotor_rpm[3]);
                assert_eq!(f(&msg, "applied_torque_nm.y"), p.applied_torque_nm[1]);
            }
            "/imu" => {
                let counts = |path| at(&msg, path).as_i32().unwrap();
                assert_eq!(counts("gyro_counts.x"), i32::from(p.imu.gyro_counts[0]));
                assert_eq!(counts("gyro_counts.y"), i32::from(i16::MIN));
                assert_eq!(counts("accel_counts.z"), i32::from(p.imu.accel_counts[2]));
                assert_eq!(f(&msg, "gyro_rad_s.y"), p.imu.gyro_rad_s[1]);
                assert_eq!(f(&msg, "accel_m_s2.z"), 9.80665);
            }
            "/board/actuators" => {
                let a = p
                    .actuators
                    .as_ref()
                    .expect("no message for a missed period");
                assert_eq!(at(&msg, "seq").as_u32(), Some(u32::from(a.seq)));
                assert_eq!(at(&msg, "pwm.m2").as_u32(), Some(u32::from(a.pwm[1])));
                assert_eq!(at(&msg, "pwm.m3").as_u32(), Some(65_535));
                assert_eq!(f(&msg, "pwm_pct.m1"), a.pwm_pct[0]);
                assert_eq!(at(&msg, "armed").as_bool(), Some(a.armed));
                assert_eq!(at(&msg, "saturated").as_bool(), Some(a.saturated));
                assert_eq!(
                    at(&msg, "controller").as_u32(),
                    Some(u32::from(a.controller))
                );
                assert_eq!(f(&msg, "torque_nm.x"), f64::from(a.torque_nm[0]));
                assert_eq!(f(&msg, "dhat_nm.y"), f64::from(a.dhat_nm[1]));
                assert_eq!(f(&msg, "q_est.w"), f64::from(a.q_est[0]));
                assert_eq!(f(&msg, "euler_est.pitch_deg"), a.euler_est_deg[1]);
                assert_eq!(at(&msg, "cycles").as_u32(), Some(u32::from(a.cycles)));
            }
            "/disturbance" => {
                assert_eq!(f(&msg, "torque_nm.x"), p.disturbance.torque_nm[0]);
                assert_eq!(f(&msg, "pwm_offset_pct.m4"), -2.5);
                assert_eq!(at(&msg, "active").as_bool(), Some(p.disturbance.active));
            }
            "/link" => {
                match p.link.rtt_us {
                    Some(rtt) => assert_eq!(f(&msg, "rtt_us"), rtt),
                    None => assert!(f(&msg, "rtt_us").is_nan()),
                }
                assert_eq!(at(&msg, "wall_ns").as_u64(), Some(p.wall_ns));
                assert_eq!(f(&msg, "wall_s"), p.wall_ns as f64 * 1e-9);
                assert_eq!(f(&msg, "lateness_us"), p.link.lateness_us);
                assert_eq!(at(&msg, "missed").as_bool(), Some(p.link.missed));
                assert_eq!(
                    at(&msg, "frames_dropped").as_u64(),
                    Some(p.link.frames_dropped)
                );
                assert_eq!(at(&msg, "frames_sent").as_u64(), Some(p.link.frames_sent));
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    let missed = (0..n).filter(|k| k % 97 == 13).count() as u64;
    let expected: BTreeMap<String, u64> = [
        ("/board/actuators", n - missed),
        ("/disturbance", n),
        ("/events", 3),
        // Foxglove's schemas: every 10 ms of the 300 ms, and every event.
        ("/foxglove/log", 3),
        ("/foxglove/scene", 30),
        ("/foxglove/tf", 30),
        ("/imu", n),
        ("/link", n),
        ("/truth/attitude", n),
        ("/truth/rates", n),
    ]
    .into_iter()
    .map(|(t, c)| (t.to_string(), c))
    .collect();
    assert_eq!(per_topic, expected);
    let want: Vec<_> = crate::common::events()
        .into_iter()
        .map(|e| (e.t_sim_ns, e.kind, e.detail))
        .collect();
    assert_eq!(events, want);
    check_foxglove(&foxglove, &want);
}

/// The Foxglove channels, decoded against the schemas they carry (Foxglove's own protobuf
/// descriptors), hold what the periods and events say.
fn check_foxglove(
    messages: &[(String, String, u64, DynamicMessage)],
    events: &[(u64, String, String)],
) {
    let mut logs = Vec::new();
    for (topic, schema, t, msg) in messages {
        let k = (t - 5_000_000_000) / 1_000_000;
        let p = crate::common::period(k);
        match topic.as_str() {
            "/foxglove/tf" => {
                assert_eq!(schema, "foxglove.FrameTransforms");
                let list = at(msg, "transforms");
                let list = list.as_list().unwrap();
                let tf = |i: usize| list[i].as_message().unwrap().clone();
                let truth = tf(0);
                assert_eq!(at(&truth, "parent_frame_id").as_str(), Some("world"));
                assert_eq!(at(&truth, "child_frame_id").as_str(), Some("body"));
                assert_eq!(f(&truth, "rotation.w"), p.truth.q[0]);
                assert_eq!(f(&truth, "rotation.x"), p.truth.q[1]);
                assert_eq!(f(&truth, "rotation.y"), p.truth.q[2]);
                assert_eq!(f(&truth, "rotation.z"), p.truth.q[3]);
                assert_eq!(at(&truth, "timestamp.seconds").as_i64(), Some(5));
                match &p.actuators {
                    Some(a) => {
                        assert_eq!(list.len(), 2, "k {k}");
                        let est = tf(1);
                        assert_eq!(at(&est, "child_frame_id").as_str(), Some("body_est"));
                        let q = a.q_est.map(f64::from);
                        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
                        assert!((f(&est, "rotation.w") - q[0] / norm).abs() < 1e-12);
                        assert!((f(&est, "rotation.y") - q[2] / norm).abs() < 1e-12);
                    }
                    None => assert_eq!(list.len(), 1, "no estimate without an answer"),
                }
            }
            "/foxglove/scene" => {
                assert_eq!(schema, "foxglove.SceneUpdate");
                let entities = at(msg, "entities");
                let e = entities.as_list().unwrap()[0].as_message().unwrap().clone();
                assert_eq!(at(&e, "frame_id").as_str(), Some("body"));
                let rotors = at(&e, "cylinders");
                let rotors = rotors.as_list().unwrap();
                assert_eq!(rotors.len(), 4);
                let rotor = |i: usize| rotors[i].as_message().unwrap().clone();
                // Motor 1 on +x, 2 on −y (Table 1's 0.115 m arm: the metadata names none).
                assert_eq!(f(&rotor(0), "pose.position.x"), 0.115);
                assert_eq!(f(&rotor(1), "pose.position.y"), -0.115);
                if let Some(a) = &p.actuators {
                    // Coloured by command: more duty, more red.
                    let (lo, hi) = if a.pwm[0] < a.pwm[2] { (0, 2) } else { (2, 0) };
                    if a.pwm[lo] != a.pwm[hi] {
                        assert!(f(&rotor(lo), "color.r") <= f(&rotor(hi), "color.r"));
                    }
                }
                let arrows = at(&e, "arrows");
                let disturbed = p.disturbance.torque_nm.iter().any(|c| c.abs() > 1e-9);
                assert_eq!(
                    arrows.as_list().unwrap().len(),
                    usize::from(disturbed),
                    "k {k}"
                );
            }
            "/foxglove/log" => {
                assert_eq!(schema, "foxglove.Log");
                logs.push((
                    *t,
                    at(msg, "name").as_str().unwrap().to_string(),
                    at(msg, "message").as_str().unwrap().to_string(),
                ));
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    assert_eq!(logs, events, "every event is a Foxglove log line");
}
