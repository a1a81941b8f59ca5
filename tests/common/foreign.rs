//! Checks for format-v1 recordings written by tests/interop/write_foreign.py
//! (the Python `mcap` writer), against the `expected.json` it writes beside
//! them from the float32 values it wrote.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;
use spanwatch::block::AccelBlock;
use spanwatch::campaign::Trial;
use spanwatch::record::{Item, Reader};

/// Everything of interest that `Reader` found in a file.
pub struct Read {
    pub blocks: Vec<AccelBlock>,
    pub trials: Vec<Trial>,
    pub other: BTreeMap<String, usize>,
}

/// Reads `path` and asserts it holds exactly what `expected` says: no damage,
/// no bad message; the seqs, channels and rate; per channel max |a| and the
/// sum of its samples in file order (exact: the script sums the same float32
/// values in the same order); the trial; the foreign topics' message counts;
/// the metadata.
pub fn check_against_expected(path: &Path, expected: &Value) -> Read {
    let what = path.display();
    let reader = Reader::open(path).unwrap();
    let campaign = reader.campaign().expect("spanwatch.campaign");
    assert!(
        campaign.synthetic,
        "{what}: the script's data are synthetic"
    );
    assert_eq!(campaign.format, "1");
    let (sensors, bad) = reader.sensors().expect("spanwatch.sensors");
    assert!(bad.is_empty(), "{what}: {bad:?}");
    let mut r = Read {
        blocks: Vec::new(),
        trials: Vec::new(),
        other: BTreeMap::new(),
    };
    let mut metadata = Vec::new();
    for item in reader {
        match item {
            Item::Accel(b) => r.blocks.push(b),
            Item::Trial(t) => r.trials.push(t),
            Item::Other { topic, .. } => *r.other.entry(topic.to_string()).or_default() += 1,
            Item::Metadata { name, .. } => metadata.push(name),
            Item::BadMessage { .. } | Item::Damage { .. } => panic!("{what}: {item:?}"),
        }
    }
    assert_eq!(
        metadata,
        ["spanwatch.campaign", "spanwatch.sensors", "foreign.origin"]
    );
    let channels: Vec<String> = serde_json::from_value(expected["channels"].clone()).unwrap();
    assert_eq!(
        sensors.iter().map(|s| s.id.clone()).collect::<Vec<_>>(),
        channels
    );
    let seqs: Vec<u64> = r.blocks.iter().map(|b| b.seq).collect();
    let want_seqs: Vec<u64> = serde_json::from_value(expected["seqs"].clone()).unwrap();
    assert_eq!(seqs, want_seqs, "{what}");
    let rate = expected["sample_rate_hz"].as_f64().unwrap();
    assert!(r
        .blocks
        .iter()
        .all(|b| b.sample_rate_hz == rate && b.channels[..] == channels[..]));
    let samples: usize = r.blocks.iter().map(|b| b.n_samples()).sum();
    assert_eq!(
        samples as u64,
        expected["samples_per_channel"].as_u64().unwrap()
    );
    let n = channels.len();
    let mut abs_max = vec![0f64; n];
    let mut sums = vec![0f64; n];
    for b in &r.blocks {
        for (i, &v) in b.data.iter().enumerate() {
            abs_max[i % n] = abs_max[i % n].max((v as f64).abs());
            sums[i % n] += v as f64;
        }
    }
    let want_max: Vec<f64> = serde_json::from_value(expected["abs_max"].clone()).unwrap();
    let want_sums: Vec<f64> = serde_json::from_value(expected["sums"].clone()).unwrap();
    assert_eq!(abs_max, want_max, "{what}");
    assert_eq!(sums, want_sums, "{what}");
    let trials: Vec<Value> = r
        .trials
        .iter()
        .map(|t| serde_json::to_value(t).unwrap())
        .collect();
    assert_eq!(trials, expected["trials"].as_array().unwrap()[..], "{what}");
    let want_other: BTreeMap<String, usize> =
        serde_json::from_value(expected["foreign_messages"].clone()).unwrap();
    assert_eq!(r.other, want_other, "{what}");
    r
}

/// `spanwatch replay --json` of `path`, less the `file` field. The foreign
/// writer drops one block on purpose, so exit 3 (data faults listed) is the
/// expected success.
pub fn replay_json(path: &Path) -> Value {
    let out = super::spanwatch(&["replay", path.to_str().unwrap(), "--json", "--quiet"]);
    assert!(
        matches!(out.status.code(), Some(0 | 3)),
        "replay {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let mut v = super::json(&out);
    v.as_object_mut().unwrap().remove("file");
    v
}
