//! Recordings spanwatch did not write, read without any Python at test time:
//! - `tests/data/python-writer/zstd.mcap`, a small synthetic format-v1 file
//!   written once by the Python `mcap` writer with zstd chunks (tests/data/README.md);
//! - the `mcap` crate's own test files (a dependency's package, as cargo
//!   unpacked it): demo data filtered by the Go `mcap` CLI into 413 zstd chunks
//!   and the same into uncompressed ones, a zstd chunk with padding, a chunk
//!   a crashed writer never closed.

mod common;
use common::foreign::{check_against_expected, replay_json};
use common::mcap_chunks::chunk_compressions;
use common::tmp;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use spanwatch::record::{Damage, Item, Reader};

#[test]
fn a_zstd_recording_from_the_python_writer_reads_and_replays_like_its_uncompressed_copy() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/python-writer");
    let path = dir.join("zstd.mcap");
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() < 200_000);
    let chunks = chunk_compressions(&bytes);
    assert!(
        chunks.len() > 1 && chunks.iter().all(|c| c == "zstd"),
        "{chunks:?}"
    );
    let expected: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("expected.json")).unwrap()).unwrap();
    let read = check_against_expected(&path, &expected);

    // The same blocks and trial through spanwatch's own (uncompressed) writer.
    let copy = tmp("python-writer-copy.mcap");
    let src = Reader::open(&path).unwrap();
    let (sensors, _) = src.sensors().unwrap();
    let mut w = spanwatch::record::Writer::create(
        &copy,
        &src.campaign().unwrap(),
        &sensors,
        &Default::default(),
    )
    .unwrap();
    let mut trials = read.trials.iter().peekable();
    for b in &read.blocks {
        while let Some(t) = trials.next_if(|t| t.enter_ns < b.first_sample_ns) {
            w.write_trial(t).unwrap();
        }
        w.write_block(b).unwrap();
    }
    w.finish().unwrap();
    let report = replay_json(&path);
    assert_eq!(report, replay_json(&copy));
    assert_eq!(report["blocks"], expected["blocks"]);
    let trial = &report["trials"][0];
    assert_eq!(trial["trial"], "S1-T1");
    assert!(trial["mtvv_mps2"].as_f64().unwrap() > 0.1, "{trial}");
    assert_eq!(trial["interrupted"], false);
    assert_eq!(
        report["faults"].as_array().unwrap().len(),
        1,
        "{}",
        report["faults"]
    );
}

/// Where cargo unpacked the `mcap` crate this build uses.
fn mcap_crate_data() -> PathBuf {
    use std::process::Command;
    // For the host only: other platforms' dependencies may not be downloaded.
    let rustc = Command::new(std::env::var("RUSTC").unwrap_or("rustc".into()))
        .arg("-vV")
        .output()
        .expect("rustc -vV");
    let host = String::from_utf8_lossy(&rustc.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(str::to_string))
        .expect("host triple");
    let out = Command::new(std::env::var("CARGO").unwrap_or("cargo".into()))
        .args(["metadata", "--format-version", "1", "--offline"])
        .args(["--filter-platform", &host])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo metadata");
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata JSON");
    let manifest = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "mcap")
        .and_then(|p| p["manifest_path"].as_str())
        .expect("the mcap crate among the packages");
    Path::new(manifest).parent().unwrap().join("tests/data")
}

/// (topic, log_time, data) of every message `Reader` yields; panics on damage.
fn messages(path: &Path) -> Vec<(Arc<str>, u64, Vec<u8>)> {
    Reader::open(path)
        .unwrap()
        .filter_map(|item| match item {
            Item::Other {
                topic,
                log_time,
                data,
                ..
            } => Some((topic, log_time, data)),
            Item::Metadata { .. } => None,
            other => panic!("{}: {other:?}", path.display()),
        })
        .collect()
}

#[test]
fn the_go_writers_zstd_file_reads_message_for_message_like_its_uncompressed_twin() {
    let data = mcap_crate_data();
    let zstd = data.join("compressed.mcap");
    let plain = data.join("uncompressed.mcap");
    let zbytes = std::fs::read(&zstd).unwrap();
    let chunks = chunk_compressions(&zbytes);
    assert!(chunks.len() > 100 && chunks.iter().all(|c| c == "zstd"));
    let got = messages(&zstd);
    assert_eq!(got, messages(&plain));
    // The count the writer put in its statistics, per channel too.
    let summary = mcap::Summary::read(&zbytes).unwrap().unwrap();
    let stats = summary.stats.unwrap();
    assert_eq!(got.len() as u64, stats.message_count);
    for (id, n) in &stats.channel_message_counts {
        let topic = &summary.channels[id].topic;
        let ours = got.iter().filter(|m| &*m.0 == topic.as_str()).count();
        assert_eq!(ours as u64, *n, "{topic}");
    }
    // The uncompressed twin, message for message, as the mcap crate reads it.
    let pbytes = std::fs::read(&plain).unwrap();
    let oracle: Vec<(Arc<str>, u64, Vec<u8>)> = mcap::MessageStream::new(&pbytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.as_str().into(), m.log_time, m.data.to_vec())
        })
        .collect();
    assert_eq!(got, oracle);
}

#[test]
fn a_zstd_chunk_with_padding_and_an_unclosed_chunk_from_the_mcap_crates_tests() {
    let data = mcap_crate_data();
    // 12 messages in one zstd chunk (the mcap crate's own test counts 12);
    // their channel is never defined, so they are bad messages, not damage.
    let items: Vec<Item> = Reader::open(data.join("zstd_chunk_with_padding.mcap"))
        .unwrap()
        .collect();
    assert_eq!(items.len(), 12, "{items:?}");
    assert!(items.iter().all(|i| matches!(
        i,
        Item::BadMessage {
            fault: spanwatch::record::MessageFault::UnknownChannel(_),
            ..
        }
    )));
    // A writer killed mid-chunk: header, then a chunk with placeholder lengths.
    let items: Vec<Item> = Reader::open(data.join("chunk_not_closed.mcap"))
        .unwrap()
        .collect();
    assert_eq!(
        items,
        vec![Item::Damage {
            byte_offset: 8 + 9 + 22,
            reason: Damage::UnfinishedChunk
        }]
    );
}
