//! The Foxglove layout shipped with the rig (`docs/foxglove/hilrig.json`) names only what an
//! archive holds: every plotted path resolves, field by field, in the schema of its channel, and
//! every topic the 3D and Log panels read is a channel of the file. A renamed field breaks this
//! test before it breaks a user's layout.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use hilrig_archive::*;
use prost_reflect::{DescriptorPool, Kind, MessageDescriptor};

const LAYOUT: &str = include_str!("../../../docs/foxglove/hilrig.json");

/// `(topic, schema)` of every channel of a recorded trial.
fn channels() -> BTreeMap<String, MessageDescriptor> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    crate::common::write_trial(&path, 20, &RecorderOptions::default());
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    summary
        .channels
        .values()
        .map(|c| {
            let schema = c.schema.as_ref().unwrap();
            let pool = DescriptorPool::decode(&schema.data[..]).unwrap();
            let message = pool.get_message_by_name(&schema.name).unwrap();
            (c.topic.clone(), message)
        })
        .collect()
}

/// The message path `/topic.a.b` resolved to a numeric field, or why not.
fn resolve(channels: &BTreeMap<String, MessageDescriptor>, path: &str) -> Result<(), String> {
    let (topic, fields) = path
        .split_once('.')
        .ok_or_else(|| format!("{path}: no field"))?;
    let mut message = channels
        .get(topic)
        .ok_or_else(|| format!("{path}: no channel {topic}"))?
        .clone();
    let mut parts = fields.split('.').peekable();
    while let Some(name) = parts.next() {
        let field = message
            .get_field_by_name(name)
            .ok_or_else(|| format!("{path}: {} has no field {name}", message.full_name()))?;
        match field.kind() {
            Kind::Message(inner) => message = inner,
            _ if parts.peek().is_some() => return Err(format!("{path}: {name} is not a message")),
            Kind::Double | Kind::Float | Kind::Uint32 | Kind::Uint64 | Kind::Int32 => return Ok(()),
            other => return Err(format!("{path}: {name} is {other:?}, not a number")),
        }
    }
    Err(format!("{path}: ends on a message, not a number"))
}

#[test]
fn every_panel_of_the_shipped_layout_reads_what_an_archive_holds() {
    let layout: serde_json::Value = serde_json::from_str(LAYOUT).unwrap();
    let channels = channels();
    let configs = layout["configById"].as_object().unwrap();
    let mut plotted = 0;
    for (id, config) in configs {
        if id.starts_with("Plot!") {
            for p in config["paths"].as_array().unwrap() {
                let path = p["value"].as_str().unwrap();
                resolve(&channels, path).unwrap();
                plotted += 1;
            }
        } else if id.starts_with("3D!") {
            for topic in config["topics"].as_object().unwrap().keys() {
                assert!(channels.contains_key(topic), "{id}: no channel {topic}");
            }
            assert_eq!(config["followTf"], "world");
        } else if id.starts_with("RosOut!") {
            let topic = config["topicToRender"].as_str().unwrap();
            assert_eq!(channels[topic].full_name(), "foxglove.Log", "{id}");
        }
    }
    assert!(
        plotted >= 20,
        "the Fig. 8 panels, PWM and link timing: {plotted} paths"
    );
    // Every panel the layout tree places is configured, and every configured one is placed.
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Object(o) => {
                leaves(&o["first"], out);
                leaves(&o["second"], out);
            }
            other => panic!("layout node {other}"),
        }
    }
    let mut placed = Vec::new();
    leaves(&layout["layout"], &mut placed);
    placed.sort();
    let mut configured: Vec<String> = configs.keys().cloned().collect();
    configured.sort();
    assert_eq!(placed, configured);
    // A path that does not exist is caught (the check can fail).
    assert!(resolve(&channels, "/truth/attitude.rol_deg").is_err());
    assert!(resolve(&channels, "/board/actuators.torque_nm").is_err());
}
