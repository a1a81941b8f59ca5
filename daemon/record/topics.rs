//! The daemon's derived topics (`/spanwatch/*`) and their JSON schemas.
//!
//! Each schema (`record/schemas/*.schema.json`, JSON Schema 2020-12) names
//! every field with its unit and closes the object (`additionalProperties:
//! false`), so a tool such as Foxglove can show the fields and a change to a
//! message that the schema does not follow fails `tests/interop.rs`, which
//! validates every message of a daemon recording with Python's `jsonschema`.

/// One derived topic: its name, schema name and schema text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DerivedTopic {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: &'static str,
}

pub const RMS: DerivedTopic = DerivedTopic {
    topic: "/spanwatch/rms",
    schema_name: "spanwatch.Rms",
    schema: include_str!("schemas/rms.schema.json"),
};
pub const MODES: DerivedTopic = DerivedTopic {
    topic: "/spanwatch/modes",
    schema_name: "spanwatch.Modes",
    schema: include_str!("schemas/modes.schema.json"),
};
pub const CROSSINGS: DerivedTopic = DerivedTopic {
    topic: "/spanwatch/crossings",
    schema_name: "spanwatch.Crossing",
    schema: include_str!("schemas/crossing.schema.json"),
};
pub const ALERTS: DerivedTopic = DerivedTopic {
    topic: "/spanwatch/alerts",
    schema_name: "spanwatch.Alert",
    schema: include_str!("schemas/alert.schema.json"),
};
pub const FAULTS: DerivedTopic = DerivedTopic {
    topic: "/spanwatch/faults",
    schema_name: "spanwatch.Fault",
    schema: include_str!("schemas/fault.schema.json"),
};

pub const DERIVED: [DerivedTopic; 5] = [RMS, MODES, CROSSINGS, ALERTS, FAULTS];

/// The derived topic named `topic`, if it is one.
pub fn derived(topic: &str) -> Option<&'static DerivedTopic> {
    DERIVED.iter().find(|d| d.topic == topic)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_a_closed_json_schema_with_its_name_as_title() {
        for d in DERIVED {
            let v: serde_json::Value = serde_json::from_str(d.schema)
                .unwrap_or_else(|e| panic!("{}: not JSON: {e}", d.topic));
            assert_eq!(v["title"], d.schema_name, "{}", d.topic);
            assert_eq!(
                v["$schema"], "https://json-schema.org/draft/2020-12/schema",
                "{}",
                d.topic
            );
            assert_eq!(v["type"], "object", "{}", d.topic);
            assert_eq!(v["additionalProperties"], false, "{}", d.topic);
            // Every required field is described.
            let props = v["properties"].as_object().unwrap();
            for r in v["required"].as_array().unwrap() {
                assert!(props.contains_key(r.as_str().unwrap()), "{}: {r}", d.topic);
            }
        }
        assert_eq!(derived("/spanwatch/modes"), Some(&MODES));
        assert_eq!(derived("/accel"), None);
    }
}
