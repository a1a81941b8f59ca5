//! Recordings in format v1 (MCAP, see `replay-format.md`): a [`Writer`] for the
//! daemon's recorder and a streaming [`Reader`] for replay.
//!
//! Where things are in a file this writer makes:
//!
//! ```text
//! magic, Header,
//! Metadata spanwatch.campaign, Metadata spanwatch.sensors   <- right after the header,
//!                                                              so a truncated file keeps them
//! Chunk (uncompressed, CRC'd) [Schema, Channel, Message...], MessageIndex..., Chunk ...
//! DataEnd, summary (Schemas, Channels, Statistics, ChunkIndexes, MetadataIndexes,
//! SummaryOffsets), Footer, magic
//! ```
//!
//! Architecture invariant: reading never panics and never trusts a length in
//! the file for an allocation; damage ends the stream with one
//! [`Item::Damage`] after everything readable before it.

pub mod cdr;
pub mod reader;
pub mod rotate;
pub mod topics;
pub mod writer;

use std::collections::BTreeMap;

use thiserror::Error;

use crate::campaign::{CampaignInfo, Sensor};

pub use reader::{Damage, Item, MessageFault, MetadataSource, Reader, ReaderOptions};
pub use writer::{Writer, WriterOptions};

/// `format` value of `spanwatch.campaign` written and understood here.
pub const FORMAT_VERSION: &str = "1";

pub const ACCEL_TOPIC: &str = "/accel";
pub const ACCEL_SCHEMA_NAME: &str = "spanwatch_msgs/msg/AccelBlock";
/// The contract's schema text, byte for byte.
pub const ACCEL_SCHEMA_TEXT: &str = "# One block of synchronously sampled accelerations, in m/s^2.
uint64 first_sample_ns
uint64 seq
float64 sample_rate_hz
string[] channels
float32[] data
";

pub const ENV_TOPIC: &str = "/environment";
pub const ENV_SCHEMA_NAME: &str = "spanwatch.Environment";
pub const ENV_SCHEMA_JSON: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "spanwatch.Environment",
  "description": "One environmental reading; it holds until the next of the same sensor (spanwatch format v1).",
  "type": "object",
  "properties": {
    "time_ns": {"type": "integer", "description": "time of the reading, ns since the Unix epoch (UTC)"},
    "sensor": {"type": "string", "description": "environmental sensor id, e.g. T01"},
    "temperature_c": {"type": "number", "description": "degrees Celsius"},
    "humidity_pct": {"type": "number", "description": "relative humidity, %"},
    "wind_mps": {"type": "number", "description": "mean wind speed, m/s"}
  },
  "required": ["time_ns", "sensor", "temperature_c"]
}"##;

pub const TRIAL_TOPIC: &str = "/campaign/trial";
pub const TRIAL_SCHEMA_NAME: &str = "spanwatch.Trial";
pub const TRIAL_SCHEMA_JSON: &str = r##"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "spanwatch.Trial",
  "description": "One crossing of the span by a walker (spanwatch format v1).",
  "type": "object",
  "properties": {
    "trial": {"type": "string", "description": "id, e.g. S2-T3"},
    "subject": {"type": "string", "description": "test subject id"},
    "mass_kg": {"type": "number", "description": "subject's mass, kg"},
    "step_hz": {"type": "number", "description": "step frequency (metronome), Hz"},
    "speed_mps": {"type": "number", "description": "measured mean walking speed, m/s"},
    "direction": {"type": "string", "enum": ["+x", "-x"]},
    "lane_y_m": {"type": "number", "description": "transverse position of the walking line, m (0 = centre)"},
    "enter_ns": {"type": "integer", "minimum": 0, "description": "ns since the Unix epoch when the subject stepped onto the span"},
    "exit_ns": {"type": "integer", "minimum": 0, "description": "ns since the Unix epoch when the subject stepped off"}
  },
  "required": ["trial", "subject", "mass_kg", "step_hz", "speed_mps", "direction", "lane_y_m", "enter_ns", "exit_ns"]
}"##;

pub const CAMPAIGN_METADATA: &str = "spanwatch.campaign";
pub const SENSORS_METADATA: &str = "spanwatch.sensors";
/// Optional: one key per environmental sensor id, what it measures (free text).
pub const ENV_METADATA: &str = "spanwatch.environment";

/// Errors of the writer and of opening a file. Damage found while streaming is
/// not an error but an [`Item::Damage`].
#[derive(Debug, Error)]
pub enum RecordError {
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("MCAP: {0}")]
    Mcap(mcap::McapError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("block seq {seq}: {reason}")]
    BadBlock { seq: u64, reason: &'static str },
    #[error("topic {0} is reserved for its own writer method")]
    ReservedTopic(String),
    #[error("retention: cannot delete {path}: {source}")]
    Prune {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}

/// The `mcap` crate wraps the file's I/O errors in its own, whose message
/// ("I/O error from writing, or reading a compression stream") hides the
/// cause an operator needs ("No space left on device"): they are I/O here.
impl From<mcap::McapError> for RecordError {
    fn from(e: mcap::McapError) -> Self {
        match e {
            mcap::McapError::Io(io) => RecordError::Io(io),
            other => RecordError::Mcap(other),
        }
    }
}

/// The `spanwatch.campaign` map for `info`. `format` is always
/// [`FORMAT_VERSION`] (this code writes v1 whatever `info.format` says), and
/// the four contract keys win over same-named `extra` keys.
pub fn campaign_to_metadata(info: &CampaignInfo) -> BTreeMap<String, String> {
    let mut m = info.extra.clone();
    m.insert("format".into(), FORMAT_VERSION.into());
    m.insert("bridge".into(), info.bridge.clone());
    m.insert("description".into(), info.description.clone());
    m.insert("synthetic".into(), info.synthetic.to_string());
    m
}

/// Reads a `spanwatch.campaign` map. A `synthetic` value other than `true` or
/// `false` counts as synthetic: a recording that does not clearly say it is
/// real is not trusted as real. Unknown keys go to `extra`.
pub fn campaign_from_metadata(m: &BTreeMap<String, String>) -> CampaignInfo {
    let mut info = CampaignInfo::default();
    for (k, v) in m {
        match k.as_str() {
            "format" => info.format = v.clone(),
            "bridge" => info.bridge = v.clone(),
            "description" => info.description = v.clone(),
            "synthetic" => info.synthetic = v.trim() != "false",
            _ => {
                info.extra.insert(k.clone(), v.clone());
            }
        }
    }
    if !m.contains_key("synthetic") {
        info.synthetic = true;
    }
    info
}

pub fn sensors_to_metadata(sensors: &[Sensor]) -> BTreeMap<String, String> {
    sensors.iter().map(|s| (s.id.clone(), s.encode())).collect()
}

/// Parses `spanwatch.sensors`: the sensors that parse, and the keys of the
/// entries that do not (partial results, so one bad entry loses one sensor).
pub fn sensors_from_metadata(m: &BTreeMap<String, String>) -> (Vec<Sensor>, Vec<String>) {
    let mut ok = Vec::with_capacity(m.len());
    let mut bad = Vec::new();
    for (k, v) in m {
        match Sensor::parse(k, v) {
            Some(s) => ok.push(s),
            None => bad.push(k.clone()),
        }
    }
    (ok, bad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::reference_layout;

    #[test]
    fn schema_text_is_the_contracts() {
        // The repository's copy of the contract: the constant must appear
        // in it verbatim (inside the fenced block).
        let text = include_str!("../../docs/replay-format.md");
        assert!(text.contains(&format!("```\n{ACCEL_SCHEMA_TEXT}```")));
        let v: serde_json::Value = serde_json::from_str(TRIAL_SCHEMA_JSON).unwrap();
        assert_eq!(v["required"].as_array().unwrap().len(), 9);
    }

    #[test]
    fn campaign_metadata_round_trips_and_forces_format() {
        let mut info = CampaignInfo {
            format: "7".into(),
            bridge: "FRP footbridge".into(),
            description: "d".into(),
            synthetic: false,
            extra: BTreeMap::new(),
        };
        info.extra.insert("operator".into(), "x".into());
        info.extra.insert("bridge".into(), "shadowed".into());
        let m = campaign_to_metadata(&info);
        assert_eq!(m["format"], "1");
        assert_eq!(m["bridge"], "FRP footbridge");
        let back = campaign_from_metadata(&m);
        assert_eq!(back.format, "1");
        assert!(!back.synthetic);
        assert_eq!(back.extra.get("operator").map(String::as_str), Some("x"));
        let mut unsure = m.clone();
        unsure.insert("synthetic".into(), "maybe".into());
        assert!(campaign_from_metadata(&unsure).synthetic);
    }

    #[test]
    fn sensors_metadata_round_trips_and_reports_bad_entries() {
        let layout = reference_layout(9.7);
        let mut m = sensors_to_metadata(&layout);
        assert_eq!(m["A11"], "4.85,0,z");
        m.insert("B1".into(), "nan,nan,z".into());
        m.insert("B2".into(), "1,2".into());
        let (ok, bad) = sensors_from_metadata(&m);
        assert_eq!(ok.len(), 19);
        assert_eq!(bad, vec!["B2".to_string()]);
        assert_eq!(ok[..18], layout[..]);
    }
}
