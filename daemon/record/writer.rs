//! Format v1 writer on top of the `mcap` crate (uncompressed, CRC'd chunks).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;

use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, EnvReading, Sensor, Trial};

use super::{
    campaign_to_metadata, cdr, sensors_to_metadata, RecordError, ACCEL_SCHEMA_NAME,
    ACCEL_SCHEMA_TEXT, ACCEL_TOPIC, CAMPAIGN_METADATA, ENV_SCHEMA_JSON, ENV_SCHEMA_NAME, ENV_TOPIC,
    SENSORS_METADATA, TRIAL_SCHEMA_JSON, TRIAL_SCHEMA_NAME, TRIAL_TOPIC,
};

#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Target uncompressed chunk size in bytes. A chunk is closed once it grows
    /// past this; a killed writer loses at most the open chunk, so this is the
    /// crash-loss bound (1 MiB ~ 2.8 s of 18 ch at 5120 Hz). `flush()` closes
    /// a chunk early.
    pub chunk_size: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            chunk_size: 1024 * 1024,
        }
    }
}

/// Writes one format v1 recording. Call [`Writer::finish`]; a writer dropped
/// without it still writes the summary (the `mcap` crate does so on drop) but
/// errors are then lost.
pub struct Writer<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    accel: u16,
    trial: u16,
    trial_seq: u32,
    /// topic -> (channel id, next MCAP sequence number)
    json: HashMap<String, (u16, u32)>,
    scratch: Vec<u8>,
}

impl Writer<BufWriter<File>> {
    /// Creates (truncates) `path`.
    pub fn create(
        path: impl AsRef<Path>,
        campaign: &CampaignInfo,
        sensors: &[Sensor],
        opts: &WriterOptions,
    ) -> Result<Self, RecordError> {
        let f = File::create(path)?;
        Writer::new(
            BufWriter::with_capacity(1 << 16, f),
            campaign,
            sensors,
            opts,
        )
    }
}

impl<W: Write + Seek> Writer<W> {
    /// Writes the header and, right after it, the `spanwatch.campaign` and
    /// `spanwatch.sensors` metadata, then registers `/accel` and
    /// `/campaign/trial`.
    pub fn new(
        w: W,
        campaign: &CampaignInfo,
        sensors: &[Sensor],
        opts: &WriterOptions,
    ) -> Result<Self, RecordError> {
        let options = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(opts.chunk_size.max(1)))
            .library(format!(
                "spanwatch/{} {}",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ));
        let mut mcap = options.create(w)?;
        mcap.write_metadata(&Metadata {
            name: CAMPAIGN_METADATA.into(),
            metadata: campaign_to_metadata(campaign),
        })?;
        mcap.write_metadata(&Metadata {
            name: SENSORS_METADATA.into(),
            metadata: sensors_to_metadata(sensors),
        })?;
        let s = mcap.add_schema(ACCEL_SCHEMA_NAME, "ros2msg", ACCEL_SCHEMA_TEXT.as_bytes())?;
        let accel = mcap.add_channel(s, ACCEL_TOPIC, "cdr", &BTreeMap::new())?;
        let s = mcap.add_schema(
            TRIAL_SCHEMA_NAME,
            "jsonschema",
            TRIAL_SCHEMA_JSON.as_bytes(),
        )?;
        let trial = mcap.add_channel(s, TRIAL_TOPIC, "json", &BTreeMap::new())?;
        Ok(Writer {
            mcap,
            accel,
            trial,
            trial_seq: 0,
            json: HashMap::new(),
            scratch: Vec::new(),
        })
    }

    /// Writes one block to `/accel`. A block with no channels or whose data is
    /// not whole rows is refused (the contract calls it bad input).
    /// The MCAP message sequence is the low 32 bits of `seq`.
    pub fn write_block(&mut self, b: &AccelBlock) -> Result<(), RecordError> {
        if b.channels.is_empty() {
            return Err(RecordError::BadBlock {
                seq: b.seq,
                reason: "no channels",
            });
        }
        if !b.data.len().is_multiple_of(b.channels.len()) {
            return Err(RecordError::BadBlock {
                seq: b.seq,
                reason: "data length is not a multiple of the channel count",
            });
        }
        if b.data.len() > u32::MAX as usize || b.channels.len() > u32::MAX as usize {
            return Err(RecordError::BadBlock {
                seq: b.seq,
                reason: "too large for CDR",
            });
        }
        cdr::encode(b, &mut self.scratch);
        let header = MessageHeader {
            channel_id: self.accel,
            sequence: b.seq as u32,
            log_time: b.first_sample_ns,
            publish_time: b.first_sample_ns,
        };
        self.mcap.write_to_known_channel(&header, &self.scratch)?;
        Ok(())
    }

    /// Writes one crossing to `/campaign/trial` at `log_time = enter_ns`.
    pub fn write_trial(&mut self, t: &Trial) -> Result<(), RecordError> {
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, t)?;
        let header = MessageHeader {
            channel_id: self.trial,
            sequence: self.trial_seq,
            log_time: t.enter_ns,
            publish_time: t.enter_ns,
        };
        self.trial_seq = self.trial_seq.wrapping_add(1);
        self.mcap.write_to_known_channel(&header, &self.scratch)?;
        Ok(())
    }

    /// Writes one environmental reading to `/environment` (declared with its
    /// schema on first use), logged at the reading's time.
    pub fn write_environment(&mut self, r: &EnvReading) -> Result<(), RecordError> {
        self.write_json(ENV_TOPIC, ENV_SCHEMA_NAME, r.time_ns, r)
    }

    /// Declares a JSON topic with a real JSON schema. Optional: `write_json` on
    /// an undeclared topic declares it with `{"type": "object"}`. Declaring a
    /// topic twice keeps the first declaration.
    pub fn declare_json_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        json_schema: &str,
    ) -> Result<(), RecordError> {
        if topic == ACCEL_TOPIC || topic == TRIAL_TOPIC {
            return Err(RecordError::ReservedTopic(topic.into()));
        }
        if !self.json.contains_key(topic) {
            let s = self
                .mcap
                .add_schema(schema_name, "jsonschema", json_schema.as_bytes())?;
            let c = self.mcap.add_channel(s, topic, "json", &BTreeMap::new())?;
            self.json.insert(topic.to_string(), (c, 0));
        }
        Ok(())
    }

    /// Writes a derived-data message (running RMS, modes, alerts, faults...)
    /// as JSON on `topic`, `log_time = publish_time = log_time_ns`.
    pub fn write_json<T: Serialize + ?Sized>(
        &mut self,
        topic: &str,
        schema_name: &str,
        log_time_ns: u64,
        value: &T,
    ) -> Result<(), RecordError> {
        if !self.json.contains_key(topic) {
            // The contract's topics get the contract's schema, whoever writes them.
            // So do the daemon's derived topics (`record::topics`).
            if topic == ENV_TOPIC {
                self.declare_json_topic(topic, schema_name, ENV_SCHEMA_JSON)?;
            } else if let Some(d) = super::topics::derived(topic) {
                self.declare_json_topic(topic, d.schema_name, d.schema)?;
            } else {
                let open = serde_json::json!({ "title": schema_name, "type": "object" });
                self.declare_json_topic(topic, schema_name, &open.to_string())?;
            }
        }
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, value)?;
        let Some((channel_id, seq)) = self.json.get_mut(topic) else {
            return Err(RecordError::ReservedTopic(topic.into()));
        };
        let header = MessageHeader {
            channel_id: *channel_id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        *seq = seq.wrapping_add(1);
        self.mcap.write_to_known_channel(&header, &self.scratch)?;
        Ok(())
    }

    /// A further metadata record (closes the open chunk first, as MCAP
    /// metadata lives outside chunks).
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.mcap.write_metadata(&Metadata {
            name: name.into(),
            metadata: entries.clone(),
        })?;
        Ok(())
    }

    /// Closes the open chunk and flushes to the OS: a process killed after
    /// this returns leaves a file that reads up to here. It does not fsync.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.mcap.flush()?;
        Ok(())
    }

    /// Writes the summary and footer, flushes, and hands back the stream.
    pub fn finish(mut self) -> Result<W, RecordError> {
        self.mcap.finish()?;
        let mut w = self.mcap.into_inner();
        w.flush()?;
        Ok(w)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::io::Cursor;
    use std::sync::Arc;

    use super::*;
    use crate::campaign::reference_layout;

    pub(crate) fn campaign() -> CampaignInfo {
        CampaignInfo {
            format: "1".into(),
            bridge: "test span".into(),
            description: "unit test".into(),
            synthetic: true,
            extra: BTreeMap::new(),
        }
    }

    /// Deterministic blocks with distinct values per (seq, sample, channel).
    pub(crate) fn blocks(n: u64, n_ch: usize, n_samples: usize) -> Vec<AccelBlock> {
        let channels: Arc<[String]> = (1..=n_ch)
            .map(|i| format!("A{i:02}"))
            .collect::<Vec<_>>()
            .into();
        (0..n)
            .map(|seq| AccelBlock {
                first_sample_ns: 1_700_000_000_000_000_000 + seq * 50_000_000,
                seq,
                sample_rate_hz: 5120.0,
                channels: Arc::clone(&channels),
                data: (0..n_samples * n_ch)
                    .map(|k| (seq as f32) * 1e-3 + (k as f32) * 1e-6)
                    .collect(),
            })
            .collect()
    }

    pub(crate) fn trial(i: u64) -> Trial {
        Trial {
            trial: format!("S1-T{i}"),
            subject: "S1".into(),
            mass_kg: 75.5,
            step_hz: 2.0,
            speed_mps: 1.4,
            direction: if i.is_multiple_of(2) {
                "+x".into()
            } else {
                "-x".into()
            },
            lane_y_m: 0.0,
            enter_ns: 1_700_000_000_000_000_000 + i * 1_000_000_000,
            exit_ns: 1_700_000_000_000_000_000 + i * 1_000_000_000 + 7_000_000_000,
        }
    }

    /// Writes blocks, trials and a JSON topic; `chunk_size` small to get many chunks.
    pub(crate) fn sample_file(bl: &[AccelBlock], chunk_size: u64) -> Vec<u8> {
        let opts = WriterOptions { chunk_size };
        let mut w = Writer::new(
            Cursor::new(Vec::new()),
            &campaign(),
            &reference_layout(9.7),
            &opts,
        )
        .unwrap();
        for (i, b) in bl.iter().enumerate() {
            w.write_block(b).unwrap();
            if i % 10 == 3 {
                w.write_trial(&trial(i as u64)).unwrap();
                w.write_json(
                    "/rms",
                    "spanwatch.Rms",
                    b.first_sample_ns,
                    &serde_json::json!({"a11": i}),
                )
                .unwrap();
            }
        }
        w.finish().unwrap().into_inner()
    }

    /// The `mcap` crate's own reader is the independent oracle here.
    #[test]
    fn file_reads_back_with_the_mcap_crate() {
        let bl = blocks(40, 3, 16);
        let bytes = sample_file(&bl, 2048);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() > 5,
            "{}",
            summary.chunk_indexes.len()
        );
        assert_eq!(summary.metadata_indexes.len(), 2);
        let mut n_accel = 0;
        let mut n_trial = 0;
        let mut last_log = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            match m.channel.topic.as_str() {
                "/accel" => {
                    let schema = m.channel.schema.as_ref().unwrap();
                    assert_eq!(schema.encoding, "ros2msg");
                    assert_eq!(&schema.data[..], ACCEL_SCHEMA_TEXT.as_bytes());
                    assert_eq!(m.channel.message_encoding, "cdr");
                    let b = cdr::decode(&m.data, &mut None).unwrap();
                    assert_eq!(b, bl[n_accel]);
                    assert_eq!(m.log_time, b.first_sample_ns);
                    assert_eq!(m.publish_time, b.first_sample_ns);
                    assert!(m.log_time >= last_log);
                    last_log = m.log_time;
                    n_accel += 1;
                }
                "/campaign/trial" => {
                    let t: Trial = serde_json::from_slice(&m.data).unwrap();
                    assert_eq!(m.log_time, t.enter_ns);
                    n_trial += 1;
                }
                "/rms" => assert_eq!(m.channel.message_encoding, "json"),
                other => panic!("unexpected topic {other}"),
            }
        }
        assert_eq!((n_accel, n_trial), (40, 4));
        // Metadata sits right after the header, before the first chunk.
        let first_chunk = summary
            .chunk_indexes
            .iter()
            .map(|c| c.chunk_start_offset)
            .min()
            .unwrap();
        assert!(summary
            .metadata_indexes
            .iter()
            .all(|m| m.offset < first_chunk));
        let camp = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == CAMPAIGN_METADATA)
            .map(|i| mcap::read::metadata(&bytes, i).unwrap())
            .unwrap();
        assert_eq!(camp.metadata["format"], "1");
        assert_eq!(camp.metadata["synthetic"], "true");
    }

    /// Writes the file `tests/interop/check_mcap.py` checks: every topic the
    /// writer knows, 18 channels at 5120 Hz, then a 2-channel stretch (a
    /// channel-set change), a sensor with unknown geometry, and JSON topics.
    #[test]
    #[ignore = "writes $SPANWATCH_INTEROP_OUT for tests/interop/check_mcap.py"]
    fn interop_file() {
        let path = std::env::var("SPANWATCH_INTEROP_OUT").expect("set SPANWATCH_INTEROP_OUT");
        let mut sensors = reference_layout(9.7);
        sensors.push(Sensor {
            id: "B1".into(),
            x_m: f64::NAN,
            y_m: f64::NAN,
            axis: "z".into(),
        });
        let mut w = Writer::create(
            &path,
            &campaign(),
            &sensors,
            &WriterOptions {
                chunk_size: 256 << 10,
            },
        )
        .unwrap();
        w.declare_json_topic(
            "/rms",
            "spanwatch.RunningRms",
            r#"{"type":"object","properties":{"channel":{"type":"string"},"rms":{"type":"number"}}}"#,
        )
        .unwrap();
        let main: Arc<[String]> = sensors[..18]
            .iter()
            .map(|s| s.id.clone())
            .collect::<Vec<_>>()
            .into();
        let pair: Arc<[String]> = vec!["A11".to_string(), "B1".to_string()].into();
        let t0 = 1_700_000_000_000_000_000u64;
        for seq in 0..120u64 {
            let channels = if (100..110).contains(&seq) {
                Arc::clone(&pair)
            } else {
                Arc::clone(&main)
            };
            let n_ch = channels.len();
            let first = t0 + seq * 50_000_000;
            let data = (0..256 * n_ch)
                .map(|i| {
                    let (k, c) = ((seq * 256) as usize + i / n_ch, i % n_ch);
                    (0.01
                        * (c as f64 + 1.0)
                        * (2.0 * std::f64::consts::PI * 2.0 * k as f64 / 5120.0).sin())
                        as f32
                })
                .collect();
            w.write_block(&AccelBlock {
                first_sample_ns: first,
                seq,
                sample_rate_hz: 5120.0,
                channels,
                data,
            })
            .unwrap();
            if seq % 20 == 0 {
                w.write_trial(&trial(seq / 20)).unwrap();
                w.write_json(
                    "/rms",
                    "spanwatch.RunningRms",
                    first,
                    &serde_json::json!({"channel": "A11", "rms": 0.0707}),
                )
                .unwrap();
                w.write_json(
                    "/alerts",
                    "spanwatch.Alert",
                    first,
                    &serde_json::json!({"level": "info", "seq": seq}),
                )
                .unwrap();
            }
            if seq == 60 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        let r = crate::record::Reader::open(&path).unwrap();
        assert_eq!(r.sensors().unwrap().0.len(), 19);
    }

    #[test]
    fn bad_blocks_and_reserved_topics_are_refused() {
        let mut w = Writer::new(
            Cursor::new(Vec::new()),
            &campaign(),
            &[],
            &WriterOptions::default(),
        )
        .unwrap();
        let mut b = blocks(1, 3, 4).remove(0);
        b.data.pop();
        assert!(matches!(
            w.write_block(&b),
            Err(RecordError::BadBlock { .. })
        ));
        b.channels = Vec::<String>::new().into();
        assert!(matches!(
            w.write_block(&b),
            Err(RecordError::BadBlock { .. })
        ));
        assert!(matches!(
            w.declare_json_topic("/accel", "x", "{}"),
            Err(RecordError::ReservedTopic(_))
        ));
        assert!(matches!(
            w.write_json("/campaign/trial", "x", 0, &1),
            Err(RecordError::ReservedTopic(_))
        ));
    }
}
