//! `monitoring/foxglove/spanwatch.json`, the Foxglove layout for the daemon's
//! recordings: its panels are the ones its layout tree places, and every
//! message path of every panel resolves in the JSON schema of its topic
//! (`daemon/record/schemas`), to a number where a plot draws it. A renamed
//! field or topic fails here rather than as an empty panel in the field.

use serde_json::Value;
use std::collections::BTreeSet;

const LAYOUT: &str = include_str!("../monitoring/foxglove/spanwatch.json");

fn leaves(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::String(id) => out.push(id.clone()),
        Value::Object(o) => {
            assert!(
                matches!(
                    o.get("direction").and_then(Value::as_str),
                    Some("row" | "column")
                ),
                "split without a direction: {node}"
            );
            leaves(&o["first"], out);
            leaves(&o["second"], out);
        }
        other => panic!("layout node {other}"),
    }
}

/// The schema node `path` (`field`, `field[3]`, ...) leads to from `node`.
fn resolve<'a>(root: &'a Value, mut node: &'a Value, path: &str) -> Result<&'a Value, String> {
    let deref = |n: &'a Value| -> &'a Value {
        match n.get("$ref").and_then(Value::as_str) {
            Some(r) => r
                .strip_prefix("#/")
                .unwrap()
                .split('/')
                .fold(root, |v, k| &v[k]),
            None => n,
        }
    };
    for seg in path.split('.') {
        let (name, index) = match seg.split_once('[') {
            Some((n, rest)) => (n, Some(rest.trim_end_matches(']'))),
            None => (seg, None),
        };
        node = deref(node);
        node = node["properties"]
            .get(name)
            .ok_or_else(|| format!("no field {name:?}"))?;
        if let Some(i) = index {
            node = deref(node);
            i.parse::<usize>()
                .map_err(|_| format!("index {i:?} is not a number"))?;
            let ty = &node["type"];
            let is_array = ty == "array"
                || ty
                    .as_array()
                    .is_some_and(|t| t.iter().any(|x| x == "array"));
            if !is_array {
                return Err(format!("{name} is not an array"));
            }
            node = &node["items"];
        }
    }
    Ok(deref(node))
}

fn has_type(node: &Value, t: &str) -> bool {
    let ty = &node["type"];
    ty == t || ty.as_array().is_some_and(|v| v.iter().any(|x| x == t))
}

#[test]
fn every_panel_is_placed_and_every_path_resolves_in_its_topics_schema() {
    let layout: Value = serde_json::from_str(LAYOUT).expect("the layout is JSON");
    let configs = layout["configById"].as_object().unwrap();
    let mut placed = Vec::new();
    leaves(&layout["layout"], &mut placed);
    let placed_set: BTreeSet<&str> = placed.iter().map(String::as_str).collect();
    assert_eq!(placed.len(), placed_set.len(), "a panel placed twice");
    let configured: BTreeSet<&str> = configs.keys().map(String::as_str).collect();
    assert_eq!(placed_set, configured, "placed panels vs configured panels");

    let mut checked = 0;
    for (id, cfg) in configs {
        let kind = id.split('!').next().unwrap();
        let mut paths: Vec<&str> = cfg["paths"]
            .as_array()
            .map(|p| p.iter().map(|x| x["value"].as_str().unwrap()).collect())
            .unwrap_or_default();
        if let Some(t) = cfg["topicPath"].as_str() {
            paths.push(t);
        }
        assert!(!paths.is_empty(), "{id}: no message path");
        for p in paths {
            let (topic, fields) = match p.find('.') {
                Some(i) => (&p[..i], Some(&p[i + 1..])),
                None => (p, None),
            };
            let d = spanwatch::record::topics::derived(topic)
                .unwrap_or_else(|| panic!("{id}: {topic} is not a derived topic"));
            let schema: Value = serde_json::from_str(d.schema).unwrap();
            let node = match fields {
                Some(f) => {
                    resolve(&schema, &schema, f).unwrap_or_else(|e| panic!("{id}: {p}: {e}"))
                }
                None => &schema,
            };
            match kind {
                "Plot" => assert!(
                    has_type(node, "number"),
                    "{id}: {p} is not a number: {node}"
                ),
                "StateTransitions" => assert!(
                    has_type(node, "string") || node.get("enum").is_some(),
                    "{id}: {p} is not a state: {node}"
                ),
                "RawMessages" | "Table" => assert!(fields.is_none(), "{id}: a whole topic"),
                other => panic!("{id}: panel type {other} not checked"),
            }
            checked += 1;
        }
    }
    assert!(checked >= 12, "{checked} paths");

    // The RMS plot's index is the reference configuration's comfort channel.
    let cfg = spanwatch::config::Config::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/frp-footbridge.toml"
    )))
    .unwrap();
    let layout_sensors = cfg.sensor_layout().unwrap();
    let k = layout_sensors
        .iter()
        .position(|s| s.id == cfg.sensors.comfort_channel)
        .unwrap();
    let rms = configs["Plot!rms"]["paths"][0]["value"].as_str().unwrap();
    assert_eq!(rms, format!("/spanwatch/rms.rms_mps2[{k}]"));
    assert!(configs["Plot!rms"]["title"]
        .as_str()
        .unwrap()
        .contains(&cfg.sensors.comfort_channel));
}
