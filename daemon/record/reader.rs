//! Streaming, damage-tolerant reader of format v1 recordings.
//!
//! The MCAP framing (magic; records of opcode u8 + length u64 + body; chunks
//! holding records) is parsed here rather than with the `mcap` crate's
//! readers: damage must be located by byte offset, which those readers do not
//! report, and `mcap::parse_record` slices attachment bodies without a bounds
//! check (`body[h..body.len() - 4]`), so corrupt input could panic it.
//! Memory is bounded by the largest record (one chunk, 1 MiB from our
//! writer) plus a `BufReader`: it does not grow with the file.
//!
//! Chunks may be uncompressed (ours), zstd or lz4 (LZ4 frame format), the
//! two compressions the MCAP spec names and what other writers use by
//! default. A compressed chunk is decompressed whole into a buffer of the
//! size its header states, refused as damage when that size is over
//! [`ReaderOptions::max_chunk_size`], so a decompression bomb cannot make it
//! grow; the chunk's CRC (of the uncompressed records, when not 0) is checked
//! before any record in it is used.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Arc;

use thiserror::Error;

use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, EnvReading, Sensor, Trial};

use super::cdr::{self, CdrError};
use super::{
    campaign_from_metadata, sensors_from_metadata, RecordError, ACCEL_TOPIC, CAMPAIGN_METADATA,
    ENV_TOPIC, SENSORS_METADATA, TRIAL_TOPIC,
};

/// The 8 bytes an MCAP file (format 0) starts and ends with.
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const DATA_END: u8 = 0x0F;
}

/// What is wrong with the file at the reported offset. After it the stream ends.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Damage {
    #[error("not an MCAP file (bad magic)")]
    BadMagic,
    #[error("file ends inside {0}")]
    Truncated(&'static str),
    #[error("file ends without a footer (recording was not closed)")]
    NoFooter,
    #[error("chunk was never finished (writer stopped mid-chunk)")]
    UnfinishedChunk,
    #[error("record opcode {opcode:#04x} claims {len} bytes, over the limit")]
    RecordTooLong { opcode: u8, len: u64 },
    #[error("malformed record opcode {opcode:#04x}: {what}")]
    Malformed { opcode: u8, what: &'static str },
    #[error("chunk CRC mismatch (stored {stored:08x}, computed {computed:08x})")]
    BadChunkCrc { stored: u32, computed: u32 },
    #[error("summary CRC mismatch (stored {stored:08x}, computed {computed:08x})")]
    BadSummaryCrc { stored: u32, computed: u32 },
    #[error("chunk compression {0:?} not supported (zstd, lz4 and uncompressed chunks are read)")]
    UnsupportedCompression(String),
    #[error("chunk states {size} uncompressed bytes, over the limit of {limit}")]
    ChunkTooLarge { size: u64, limit: u64 },
    #[error("{compression} chunk does not decompress: {reason}")]
    Decompress {
        compression: &'static str,
        reason: String,
    },
    #[error("{compression} chunk decompresses to {actual} bytes, its header states {stated}")]
    ChunkShort {
        compression: &'static str,
        stated: u64,
        actual: u64,
    },
    #[error("{compression} chunk decompresses to more than the {stated} bytes its header states")]
    ChunkLong {
        compression: &'static str,
        stated: u64,
    },
    #[error("I/O error: {0}")]
    Io(String),
}

/// Why one message was skipped; the stream goes on after it.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MessageFault {
    #[error("bad CDR: {0}")]
    Cdr(#[from] CdrError),
    #[error("bad JSON: {0}")]
    Json(String),
    #[error("message on unknown channel {0}")]
    UnknownChannel(u16),
}

#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    Accel(AccelBlock),
    Trial(Trial),
    Environment(EnvReading),
    Metadata {
        name: String,
        entries: BTreeMap<String, String>,
    },
    /// Any other topic (derived JSON topics, foreign data), passed through.
    Other {
        topic: Arc<str>,
        message_encoding: Arc<str>,
        schema_name: Arc<str>,
        log_time: u64,
        data: Vec<u8>,
    },
    BadMessage {
        byte_offset: u64,
        log_time: u64,
        topic: Arc<str>,
        fault: MessageFault,
    },
    /// Last item of a damaged file: everything before `byte_offset` was read.
    /// Records inside a compressed chunk have no file offset of their own:
    /// damage (or a bad message) there is reported at the chunk's offset.
    Damage {
        byte_offset: u64,
        reason: Damage,
    },
}

/// Where [`Reader::metadata`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MetadataSource {
    /// The file's summary section (intact file).
    Summary,
    /// Records right after the header (the summary was missing or damaged).
    HeadOfFile,
    /// Not looked up ([`Reader::stream`]) or nothing found.
    None,
}

#[derive(Debug, Clone)]
pub struct ReaderOptions {
    /// Longest record accepted; a longer length field is treated as damage, so
    /// a corrupt length cannot drive a huge allocation.
    pub max_record_len: u64,
    /// Largest uncompressed size a compressed chunk may state; a larger one
    /// is damage, found before anything is allocated for it. Writers' chunks
    /// are around 1 MiB (4 MiB for ROS 2 bags); the default is 64 MiB.
    pub max_chunk_size: u64,
}

impl Default for ReaderOptions {
    fn default() -> Self {
        ReaderOptions {
            max_record_len: 256 << 20,
            max_chunk_size: 64 << 20,
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Accel,
    Trial,
    Environment,
    Other,
}

struct Chan {
    topic: Arc<str>,
    encoding: Arc<str>,
    schema_name: Arc<str>,
    kind: Kind,
}

#[derive(PartialEq)]
enum State {
    Magic,
    FirstRecord,
    Data,
    Summary,
    Done,
}

pub struct Reader<R: Read> {
    src: R,
    opts: ReaderOptions,
    state: State,
    /// File offset of the next top-level byte to read.
    pos: u64,
    buf: Vec<u8>,
    /// The current chunk's records (decompressed), parsed out of `chunk[chunk_pos..chunk_end]`.
    chunk: Vec<u8>,
    chunk_pos: usize,
    chunk_end: usize,
    /// File offset of `chunk[0]` for an uncompressed chunk.
    chunk_base: u64,
    /// File offset of the current chunk's record if it was compressed: the
    /// offset reported for everything inside it.
    compressed_chunk_at: Option<u64>,
    /// libzstd's decompression context, made at the first zstd chunk.
    zstd: Option<zstd_safe::DCtx<'static>>,
    schemas: HashMap<u16, Arc<str>>,
    channels: HashMap<u16, Chan>,
    last_channels: Option<Arc<[String]>>,
    summary_crc: Option<crc32fast::Hasher>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    metadata_source: MetadataSource,
}

impl Reader<BufReader<File>> {
    /// Opens `path`, reads campaign and sensor metadata (summary first, else
    /// the records after the header), and positions the stream at the start.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordError> {
        let f = File::open(path)?;
        Reader::from_seekable(
            BufReader::with_capacity(1 << 18, f),
            ReaderOptions::default(),
        )
    }
}

impl<R: Read + Seek> Reader<R> {
    pub fn from_seekable(mut src: R, opts: ReaderOptions) -> Result<Self, RecordError> {
        let (source, metadata) = match summary_metadata(&mut src, &opts) {
            Some(m) if !m.is_empty() => (MetadataSource::Summary, m),
            _ => match head_metadata(&mut src, &opts) {
                m if !m.is_empty() => (MetadataSource::HeadOfFile, m),
                _ => (MetadataSource::None, Vec::new()),
            },
        };
        src.seek(SeekFrom::Start(0))?;
        let mut r = Reader::stream(src, opts);
        r.metadata = metadata;
        r.metadata_source = source;
        Ok(r)
    }
}

impl<R: Read> Reader<R> {
    /// A reader over a non-seekable stream positioned at the file's start; no
    /// metadata look-up ([`Item::Metadata`] still comes in the stream).
    pub fn stream(src: R, opts: ReaderOptions) -> Self {
        Reader {
            src,
            opts,
            state: State::Magic,
            pos: 0,
            buf: Vec::new(),
            chunk: Vec::new(),
            chunk_pos: 0,
            chunk_end: 0,
            chunk_base: 0,
            compressed_chunk_at: None,
            zstd: None,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            last_channels: None,
            summary_crc: None,
            metadata: Vec::new(),
            metadata_source: MetadataSource::None,
        }
    }

    /// Metadata records found by [`Reader::open`], in file order.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    pub fn metadata_source(&self) -> MetadataSource {
        self.metadata_source
    }

    fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// `spanwatch.campaign`, if found at open.
    pub fn campaign(&self) -> Option<CampaignInfo> {
        self.metadata_named(CAMPAIGN_METADATA)
            .map(campaign_from_metadata)
    }

    /// `spanwatch.sensors` if found at open: parsed sensors and bad keys.
    pub fn sensors(&self) -> Option<(Vec<Sensor>, Vec<String>)> {
        self.metadata_named(SENSORS_METADATA)
            .map(sensors_from_metadata)
    }

    /// File offset of the next top-level record.
    pub fn byte_offset(&self) -> u64 {
        self.pos
    }

    /// Reads exactly `n` bytes into `self.buf` (replacing it); returns how
    /// many arrived (fewer means end of file).
    fn read_into_buf(&mut self, n: u64) -> Result<usize, Damage> {
        self.buf.clear();
        let got = (&mut self.src)
            .take(n)
            .read_to_end(&mut self.buf)
            .map_err(|e| Damage::Io(e.to_string()))?;
        self.pos += got as u64;
        Ok(got)
    }

    fn step(&mut self) -> Result<Option<Item>, (u64, Damage)> {
        if self.state == State::Magic {
            let got = self.read_into_buf(8).map_err(|d| (0, d))?;
            if got < 8 {
                return Err((0, Damage::Truncated("start magic")));
            }
            if self.buf[..] != MAGIC {
                return Err((0, Damage::BadMagic));
            }
            self.state = State::FirstRecord;
            return Ok(None);
        }
        if self.chunk_pos < self.chunk_end {
            let off = self
                .compressed_chunk_at
                .unwrap_or(self.chunk_base + self.chunk_pos as u64);
            let chunk = std::mem::take(&mut self.chunk);
            let res = self.chunk_record(&chunk, off);
            self.chunk = chunk;
            return res.map_err(|d| (off, d));
        }
        let off = self.pos;
        let got = self.read_into_buf(9).map_err(|d| (off, d))?;
        if got == 0 {
            return Err((off, Damage::NoFooter));
        }
        if got < 9 {
            return Err((off, Damage::Truncated("record header")));
        }
        let opcode = self.buf[0];
        let len = le_u64(&self.buf[1..9]);
        let mut head = [0u8; 9];
        head.copy_from_slice(&self.buf[..9]);
        if opcode == op::CHUNK && len == u64::MAX {
            return Err((off, Damage::UnfinishedChunk));
        }
        if len > self.opts.max_record_len {
            return Err((off, Damage::RecordTooLong { opcode, len }));
        }
        let got = self.read_into_buf(len).map_err(|d| (off, d))?;
        if (got as u64) < len {
            return Err((off, Damage::Truncated("record body")));
        }
        if let Some(h) = self.summary_crc.as_mut() {
            h.update(&head);
            if opcode != op::FOOTER {
                h.update(&self.buf);
            }
        }
        let body = std::mem::take(&mut self.buf);
        let res = self.top_record(opcode, &body, off);
        self.buf = body;
        res.map_err(|d| (off, d))
    }

    fn top_record(&mut self, opcode: u8, body: &[u8], off: u64) -> Result<Option<Item>, Damage> {
        if self.state == State::FirstRecord {
            if opcode != op::HEADER {
                return Err(Damage::Malformed {
                    opcode,
                    what: "first record is not a Header",
                });
            }
            self.state = State::Data;
        }
        let bad = |what| Damage::Malformed { opcode, what };
        match opcode {
            op::HEADER => {
                let mut c = Bytes::new(body);
                c.str().and_then(|_| c.str()).ok_or(bad("header strings"))?;
                Ok(None)
            }
            op::CHUNK => {
                self.open_chunk(body, off)?;
                Ok(None)
            }
            op::METADATA => {
                let (name, entries) = parse_metadata(body).ok_or(bad("metadata"))?;
                Ok(Some(Item::Metadata { name, entries }))
            }
            op::DATA_END => {
                self.state = State::Summary;
                self.summary_crc = Some(crc32fast::Hasher::new());
                Ok(None)
            }
            op::FOOTER => {
                if body.len() < 20 {
                    return Err(bad("footer length"));
                }
                let stored = u32::from_le_bytes([body[16], body[17], body[18], body[19]]);
                if let Some(mut h) = self.summary_crc.take() {
                    h.update(&body[..16]);
                    let computed = h.finalize();
                    if stored != 0 && stored != computed {
                        return Err(Damage::BadSummaryCrc { stored, computed });
                    }
                }
                let end = self.pos;
                let got = self
                    .read_into_buf(8)
                    .map_err(|_| Damage::Truncated("end magic"))?;
                if got < 8 {
                    self.pos = end;
                    return Err(Damage::Truncated("end magic"));
                }
                if self.buf[..] != MAGIC {
                    return Err(Damage::BadMagic);
                }
                self.state = State::Done;
                Ok(None)
            }
            _ => self.common_record(opcode, body, off),
        }
    }

    fn chunk_record(&mut self, chunk: &[u8], off: u64) -> Result<Option<Item>, Damage> {
        let rest = &chunk[self.chunk_pos..self.chunk_end];
        if rest.len() < 9 {
            return Err(Damage::Malformed {
                opcode: op::CHUNK,
                what: "record header cut by chunk end",
            });
        }
        let opcode = rest[0];
        let len = le_u64(&rest[1..9]);
        if len > (rest.len() - 9) as u64 {
            return Err(Damage::Malformed {
                opcode,
                what: "record overruns its chunk",
            });
        }
        let body = &rest[9..9 + len as usize];
        self.chunk_pos += 9 + len as usize;
        match opcode {
            op::SCHEMA | op::CHANNEL | op::MESSAGE => self.common_record(opcode, body, off),
            op::HEADER | op::FOOTER | op::CHUNK | op::DATA_END | op::METADATA => {
                Err(Damage::Malformed {
                    opcode,
                    what: "record not allowed inside a chunk",
                })
            }
            _ => Ok(None),
        }
    }

    /// Records that may appear both inside and outside chunks.
    fn common_record(&mut self, opcode: u8, body: &[u8], off: u64) -> Result<Option<Item>, Damage> {
        let bad = |what| Damage::Malformed { opcode, what };
        match opcode {
            op::SCHEMA => {
                let mut c = Bytes::new(body);
                let id = c.u16().ok_or(bad("schema id"))?;
                let name = c.str().ok_or(bad("schema name"))?;
                c.str().ok_or(bad("schema encoding"))?;
                let n = c.u32().ok_or(bad("schema data"))?;
                c.take(n as usize).ok_or(bad("schema data"))?;
                self.schemas.insert(id, name.into());
                Ok(None)
            }
            op::CHANNEL => {
                let mut c = Bytes::new(body);
                let id = c.u16().ok_or(bad("channel id"))?;
                let schema_id = c.u16().ok_or(bad("channel schema id"))?;
                let topic = c.str().ok_or(bad("channel topic"))?;
                let encoding = c.str().ok_or(bad("channel encoding"))?;
                let n = c.u32().ok_or(bad("channel metadata"))?;
                c.take(n as usize).ok_or(bad("channel metadata"))?;
                let kind = match (topic, encoding) {
                    (ACCEL_TOPIC, "cdr") => Kind::Accel,
                    (TRIAL_TOPIC, "json") => Kind::Trial,
                    (ENV_TOPIC, "json") => Kind::Environment,
                    _ => Kind::Other,
                };
                let schema_name = self
                    .schemas
                    .get(&schema_id)
                    .cloned()
                    .unwrap_or_else(|| "".into());
                self.channels.insert(
                    id,
                    Chan {
                        topic: topic.into(),
                        encoding: encoding.into(),
                        schema_name,
                        kind,
                    },
                );
                Ok(None)
            }
            op::MESSAGE => {
                if body.len() < 22 {
                    return Err(bad("message header"));
                }
                let channel_id = u16::from_le_bytes([body[0], body[1]]);
                let log_time = le_u64(&body[6..14]);
                let data = &body[22..];
                Ok(Some(self.message(channel_id, log_time, data, off)))
            }
            _ => Ok(None),
        }
    }

    fn message(&mut self, channel_id: u16, log_time: u64, data: &[u8], off: u64) -> Item {
        let Some(ch) = self.channels.get(&channel_id) else {
            return Item::BadMessage {
                byte_offset: off,
                log_time,
                topic: "".into(),
                fault: MessageFault::UnknownChannel(channel_id),
            };
        };
        let fault = match ch.kind {
            Kind::Accel => match cdr::decode(data, &mut self.last_channels) {
                Ok(b) => return Item::Accel(b),
                Err(e) => MessageFault::Cdr(e),
            },
            Kind::Trial => match serde_json::from_slice::<Trial>(data) {
                Ok(t) => return Item::Trial(t),
                Err(e) => MessageFault::Json(e.to_string()),
            },
            Kind::Environment => match serde_json::from_slice::<EnvReading>(data) {
                Ok(r) => match r.check() {
                    Ok(()) => return Item::Environment(r),
                    Err(e) => MessageFault::Json(e),
                },
                Err(e) => MessageFault::Json(e.to_string()),
            },
            Kind::Other => {
                return Item::Other {
                    topic: Arc::clone(&ch.topic),
                    message_encoding: Arc::clone(&ch.encoding),
                    schema_name: Arc::clone(&ch.schema_name),
                    log_time,
                    data: data.to_vec(),
                }
            }
        };
        Item::BadMessage {
            byte_offset: off,
            log_time,
            topic: Arc::clone(&ch.topic),
            fault,
        }
    }

    fn open_chunk(&mut self, body: &[u8], off: u64) -> Result<(), Damage> {
        let bad = |what| Damage::Malformed {
            opcode: op::CHUNK,
            what,
        };
        self.chunk_pos = 0;
        self.chunk_end = 0;
        let mut c = Bytes::new(body);
        c.take(16).ok_or(bad("chunk times"))?;
        let uncompressed_size = c.u64().ok_or(bad("chunk size"))?;
        let crc = c.u32().ok_or(bad("chunk crc"))?;
        let compression = c.str().ok_or(bad("chunk compression"))?;
        let records_len = c.u64().ok_or(bad("chunk records length"))?;
        let start = c.pos;
        // Fields after `records` are a later spec's, to be ignored.
        let records = c
            .take(usize::try_from(records_len).unwrap_or(usize::MAX))
            .ok_or(bad("records overrun the chunk record"))?;
        match compression {
            "" => {
                if uncompressed_size != records_len {
                    return Err(bad("uncompressed size disagrees with records length"));
                }
                self.chunk.clear();
                self.chunk.extend_from_slice(records);
                self.chunk_base = off + 9 + start as u64;
                self.compressed_chunk_at = None;
            }
            "zstd" | "lz4" => {
                if uncompressed_size > self.opts.max_chunk_size {
                    return Err(Damage::ChunkTooLarge {
                        size: uncompressed_size,
                        limit: self.opts.max_chunk_size,
                    });
                }
                // Both decoders write every byte of the stated size or fail,
                // so the buffer is only zeroed where it grows (a memset of
                // every chunk was 3 % of a zstd replay).
                self.chunk.resize(uncompressed_size as usize, 0);
                if compression == "zstd" {
                    unzstd(&mut self.zstd, records, &mut self.chunk)?;
                } else {
                    unlz4(records, &mut self.chunk)?;
                }
                self.compressed_chunk_at = Some(off);
            }
            other => return Err(Damage::UnsupportedCompression(other.to_string())),
        }
        // Checked before yielding anything from the chunk, so that no
        // corrupted sample is ever passed on as data.
        if crc != 0 {
            let computed = crc32fast::hash(&self.chunk);
            if computed != crc {
                return Err(Damage::BadChunkCrc {
                    stored: crc,
                    computed,
                });
            }
        }
        self.chunk_end = self.chunk.len();
        Ok(())
    }
}

/// Decompresses a zstd chunk (one or more frames) into `out`, whose length
/// is the size the chunk states: libzstd's one-shot decoder writes into that
/// slice and fails rather than grow it, and keeps no window of its own (the
/// output is the history), so a frame's declared window costs nothing.
fn unzstd(
    dec: &mut Option<zstd_safe::DCtx<'static>>,
    src: &[u8],
    out: &mut [u8],
) -> Result<(), Damage> {
    use zstd_safe::zstd_sys::ZSTD_ErrorCode;
    let stated = out.len() as u64;
    let failed = |reason: &str| Damage::Decompress {
        compression: "zstd",
        reason: reason.to_string(),
    };
    if dec.is_none() {
        *dec = zstd_safe::DCtx::try_create();
    }
    let Some(d) = dec.as_mut() else {
        return Err(failed("no memory for a zstd context"));
    };
    // libzstd returns an error as minus its code.
    let too_small = (ZSTD_ErrorCode::ZSTD_error_dstSize_tooSmall as usize).wrapping_neg();
    match d.decompress(out, src) {
        Ok(n) if n as u64 == stated => Ok(()),
        Ok(n) => Err(Damage::ChunkShort {
            compression: "zstd",
            stated,
            actual: n as u64,
        }),
        Err(code) if code == too_small => Err(Damage::ChunkLong {
            compression: "zstd",
            stated,
        }),
        Err(code) => Err(failed(zstd_safe::get_error_name(code))),
    }
}

/// Decompresses an lz4 (frame format) chunk into `out`, whose length is the
/// size the chunk states. The decoder's own buffers are bounded by the
/// format's block size (4 MiB at most: about 12 MiB with its history).
fn unlz4(src: &[u8], out: &mut [u8]) -> Result<(), Damage> {
    let stated = out.len() as u64;
    let err = |e: io::Error| Damage::Decompress {
        compression: "lz4",
        reason: e.to_string(),
    };
    let mut dec = lz4_flex::frame::FrameDecoder::new(src);
    let mut filled = 0;
    // The decoder reads 0 at the end of each frame; frames may follow.
    while filled < out.len() {
        match dec.read(&mut out[filled..]).map_err(err)? {
            0 if dec.get_ref().is_empty() => {
                return Err(Damage::ChunkShort {
                    compression: "lz4",
                    stated,
                    actual: filled as u64,
                })
            }
            n => filled += n,
        }
    }
    let mut probe = [0u8; 1];
    loop {
        match dec.read(&mut probe).map_err(err)? {
            0 if dec.get_ref().is_empty() => return Ok(()),
            0 => {}
            _ => {
                return Err(Damage::ChunkLong {
                    compression: "lz4",
                    stated,
                })
            }
        }
    }
}

/// A reader's items with the byte offset after each, read on a thread of
/// their own when there is a second core to run it, so that decoding
/// overlaps the consumer's work; directly otherwise. The same items in the
/// same order either way; at most [`READ_AHEAD_ITEMS`] wait in between,
/// handed over [`READ_AHEAD_BATCH`] at a time (one hand-over per item woke
/// the other thread 12,000 times in a 10-minute file: 2.6 % of `oma`).
pub struct ReadAhead<R: Read + Send + 'static> {
    inner: Ahead<R>,
}

/// Items the reading thread may be ahead of its consumer (as the daemon's
/// source queue: 64 blocks, about 1.2 MB for 18 channels x 256 samples).
pub const READ_AHEAD_ITEMS: usize = 64;

/// Items handed from the reading thread to the consumer at once.
pub const READ_AHEAD_BATCH: usize = 16;

enum Ahead<R: Read + Send + 'static> {
    Direct(Box<Reader<R>>),
    Thread {
        rx: Option<std::sync::mpsc::Receiver<Vec<(Item, u64)>>>,
        batch: std::vec::IntoIter<(Item, u64)>,
        handle: Option<std::thread::JoinHandle<()>>,
    },
}

impl<R: Read + Send + 'static> ReadAhead<R> {
    /// On a thread if `std::thread::available_parallelism` (which follows
    /// the CPU affinity: `taskset -c 0` gives 1) is at least 2.
    pub fn new(reader: Reader<R>) -> ReadAhead<R> {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::on_thread(reader, cores >= 2)
    }

    /// On a thread of its own if `threaded` (and a thread can be started).
    pub(crate) fn on_thread(reader: Reader<R>, threaded: bool) -> ReadAhead<R> {
        if !threaded {
            return ReadAhead {
                inner: Ahead::Direct(Box::new(reader)),
            };
        }
        // Queued batches plus the one being filled: READ_AHEAD_ITEMS.
        let (tx, rx) = std::sync::mpsc::sync_channel(READ_AHEAD_ITEMS / READ_AHEAD_BATCH - 1);
        // The reader is handed over once the thread runs, so that it is
        // still here to be read directly if no thread can be started.
        let (give, take) = std::sync::mpsc::channel::<Reader<R>>();
        let spawned = std::thread::Builder::new()
            .name("read-ahead".into())
            .spawn(move || {
                let Ok(mut reader) = take.recv() else { return };
                let mut batch = Vec::with_capacity(READ_AHEAD_BATCH);
                while let Some(item) = reader.next() {
                    batch.push((item, reader.byte_offset()));
                    if batch.len() == READ_AHEAD_BATCH {
                        let full =
                            std::mem::replace(&mut batch, Vec::with_capacity(READ_AHEAD_BATCH));
                        if tx.send(full).is_err() {
                            return; // the consumer is gone
                        }
                    }
                }
                if !batch.is_empty() {
                    let _ = tx.send(batch);
                }
            });
        match spawned {
            Ok(handle) => match give.send(reader) {
                Ok(()) => ReadAhead {
                    inner: Ahead::Thread {
                        rx: Some(rx),
                        batch: Vec::new().into_iter(),
                        handle: Some(handle),
                    },
                },
                Err(std::sync::mpsc::SendError(reader)) => ReadAhead {
                    inner: Ahead::Direct(Box::new(reader)),
                },
            },
            Err(_) => ReadAhead {
                inner: Ahead::Direct(Box::new(reader)),
            },
        }
    }
}

impl<R: Read + Send + 'static> Iterator for ReadAhead<R> {
    type Item = (Item, u64);

    fn next(&mut self) -> Option<(Item, u64)> {
        match &mut self.inner {
            Ahead::Direct(r) => r.next().map(|item| (item, r.byte_offset())),
            Ahead::Thread { rx, batch, .. } => loop {
                if let Some(next) = batch.next() {
                    return Some(next);
                }
                *batch = rx.as_ref()?.recv().ok()?.into_iter();
            },
        }
    }
}

impl<R: Read + Send + 'static> Drop for ReadAhead<R> {
    fn drop(&mut self) {
        if let Ahead::Thread { rx, handle, .. } = &mut self.inner {
            // Hang up first, so a thread blocked on a full queue ends.
            drop(rx.take());
            if let Some(h) = handle.take() {
                let _ = h.join();
            }
        }
    }
}

impl<R: Read> Iterator for Reader<R> {
    type Item = Item;

    fn next(&mut self) -> Option<Item> {
        loop {
            if self.state == State::Done {
                return None;
            }
            match self.step() {
                Ok(Some(item)) => return Some(item),
                Ok(None) => {}
                Err((byte_offset, reason)) => {
                    self.state = State::Done;
                    return Some(Item::Damage {
                        byte_offset,
                        reason,
                    });
                }
            }
        }
    }
}

fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

/// Bounds-checked little-endian cursor; every read is `None` past the end.
struct Bytes<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Bytes<'a> {
    fn new(b: &'a [u8]) -> Self {
        Bytes { b, pos: 0 }
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len())?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Some(s)
    }

    fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Option<u64> {
        self.take(8).map(le_u64)
    }

    fn str(&mut self) -> Option<&'a str> {
        let n = self.u32()? as usize;
        std::str::from_utf8(self.take(n)?).ok()
    }
}

fn parse_metadata(body: &[u8]) -> Option<(String, BTreeMap<String, String>)> {
    let mut c = Bytes::new(body);
    let name = c.str()?.to_string();
    let n = c.u32()? as usize;
    let mut m = Bytes::new(c.take(n)?);
    let mut entries = BTreeMap::new();
    while m.pos < m.b.len() {
        let k = m.str()?.to_string();
        let v = m.str()?.to_string();
        entries.insert(k, v);
    }
    Some((name, entries))
}

/// Reads one top-level record at the current position: (opcode, body).
fn read_record<R: Read>(src: &mut R, max: u64, buf: &mut Vec<u8>) -> io::Result<u8> {
    let mut head = [0u8; 9];
    src.read_exact(&mut head)?;
    let len = le_u64(&head[1..]);
    if len > max {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            "record too long",
        ));
    }
    buf.clear();
    if (src.take(len).read_to_end(buf)? as u64) < len {
        return Err(io::ErrorKind::UnexpectedEof.into());
    }
    Ok(head[0])
}

/// Metadata via footer -> summary -> metadata indexes. `None` when the file
/// has no intact footer or summary.
fn summary_metadata<R: Read + Seek>(
    src: &mut R,
    opts: &ReaderOptions,
) -> Option<Vec<(String, BTreeMap<String, String>)>> {
    let file_len = src.seek(SeekFrom::End(0)).ok()?;
    let footer_at = file_len.checked_sub(8 + 9 + 20)?;
    src.seek(SeekFrom::Start(footer_at)).ok()?;
    let mut tail = [0u8; 37];
    src.read_exact(&mut tail).ok()?;
    if tail[0] != op::FOOTER || le_u64(&tail[1..9]) != 20 || tail[29..] != MAGIC {
        return None;
    }
    let summary_start = le_u64(&tail[9..17]);
    if summary_start == 0 || summary_start >= footer_at {
        return None;
    }
    src.seek(SeekFrom::Start(summary_start)).ok()?;
    let mut buf = Vec::new();
    let mut indexes = Vec::new();
    let mut at = summary_start;
    while at < footer_at {
        let opcode = read_record(src, opts.max_record_len, &mut buf).ok()?;
        at += 9 + buf.len() as u64;
        if opcode == op::METADATA_INDEX {
            let mut c = Bytes::new(&buf);
            let (offset, length) = (c.u64()?, c.u64()?);
            indexes.push((offset, length));
        }
    }
    let mut out = Vec::new();
    for (offset, length) in indexes {
        if length > opts.max_record_len {
            return None;
        }
        src.seek(SeekFrom::Start(offset)).ok()?;
        let opcode = read_record(src, opts.max_record_len, &mut buf).ok()?;
        if opcode != op::METADATA || 9 + buf.len() as u64 != length {
            return None;
        }
        out.push(parse_metadata(&buf)?);
    }
    Some(out)
}

/// Metadata records between the header and the first chunk or message.
fn head_metadata<R: Read + Seek>(
    src: &mut R,
    opts: &ReaderOptions,
) -> Vec<(String, BTreeMap<String, String>)> {
    let mut out = Vec::new();
    let mut buf = Vec::new();
    let mut magic = [0u8; 8];
    if src.seek(SeekFrom::Start(0)).is_err()
        || src.read_exact(&mut magic).is_err()
        || magic != MAGIC
    {
        return out;
    }
    // A bounded look: the writer puts metadata first, so a few records suffice.
    for _ in 0..64 {
        match read_record(src, opts.max_record_len, &mut buf) {
            Ok(op::METADATA) => match parse_metadata(&buf) {
                Some(m) => out.push(m),
                None => break,
            },
            Ok(op::CHUNK | op::MESSAGE | op::DATA_END | op::FOOTER) | Err(_) => break,
            Ok(_) => {}
        }
    }
    out
}

#[cfg(test)]
#[path = "../../tests/common/mcap_chunks.rs"]
mod mcap_chunks;

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use super::mcap_chunks::{self, Chunk, Compression};
    use super::*;
    use crate::campaign::reference_layout;
    use crate::record::writer::tests::{blocks, sample_file, trial};

    fn read_all(bytes: &[u8]) -> Vec<Item> {
        Reader::stream(Cursor::new(bytes), ReaderOptions::default()).collect()
    }

    fn accel(items: &[Item]) -> Vec<&AccelBlock> {
        items
            .iter()
            .filter_map(|i| {
                if let Item::Accel(b) = i {
                    Some(b)
                } else {
                    None
                }
            })
            .collect()
    }

    /// End offsets of every chunk, from the `mcap` crate's summary (an
    /// independent reading of the file's layout).
    fn chunk_ends(bytes: &[u8]) -> Vec<(u64, u64)> {
        let s = mcap::Summary::read(bytes).unwrap().unwrap();
        s.chunk_indexes
            .iter()
            .map(|c| (c.chunk_start_offset, c.chunk_start_offset + c.chunk_length))
            .collect()
    }

    /// On its thread, in batches, the reader gives the items and offsets it
    /// gives directly, for a whole file and for one cut short (its damage
    /// last); a consumer that stops early does not leave the thread hanging.
    #[test]
    fn read_ahead_on_a_thread_gives_what_the_reader_gives() {
        // 40 blocks + trials + metadata + /rms: not a multiple of the batch.
        let bytes = sample_file(&blocks(40, 3, 16), 2048);
        for cut in [bytes.len(), bytes.len() * 2 / 3] {
            let open =
                || Reader::stream(Cursor::new(bytes[..cut].to_vec()), ReaderOptions::default());
            let seen = |threaded| -> Vec<String> {
                ReadAhead::on_thread(open(), threaded)
                    .map(|(item, at)| format!("{item:?} @{at}"))
                    .collect()
            };
            let direct = seen(false);
            assert!(direct.len() > READ_AHEAD_BATCH && direct.len() % READ_AHEAD_BATCH != 0);
            assert_eq!(seen(true), direct, "cut at {cut}");
            if cut < bytes.len() {
                assert!(direct.last().unwrap().starts_with("Damage"));
            }
        }
        let mut early = ReadAhead::on_thread(
            Reader::stream(Cursor::new(bytes.clone()), ReaderOptions::default()),
            true,
        );
        assert!(early.next().is_some());
        drop(early); // joins the thread: returns only if it ended
    }

    #[test]
    fn intact_file_yields_everything_in_order_and_shares_channels() {
        let bl = blocks(40, 3, 16);
        let bytes = sample_file(&bl, 2048);
        let items = read_all(&bytes);
        let got = accel(&items);
        assert_eq!(got.len(), 40);
        assert!(got.iter().zip(&bl).all(|(a, b)| *a == b));
        assert!(got
            .windows(2)
            .all(|w| Arc::ptr_eq(&w[0].channels, &w[1].channels)));
        let trials: Vec<_> = items
            .iter()
            .filter_map(|i| {
                if let Item::Trial(t) = i {
                    Some(t)
                } else {
                    None
                }
            })
            .collect();
        assert_eq!(trials.len(), 4);
        assert_eq!(*trials[1], trial(13));
        let rms = items
            .iter()
            .filter(|i| matches!(i, Item::Other { topic, .. } if &**topic == "/rms"))
            .count();
        assert_eq!(rms, 4);
        // Metadata comes first, before any block.
        assert!(matches!(&items[0], Item::Metadata { name, .. } if name == CAMPAIGN_METADATA));
        assert!(
            matches!(&items[1], Item::Metadata { name, entries } if name == SENSORS_METADATA && entries["A11"] == "4.85,0,z")
        );
        assert!(!items
            .iter()
            .any(|i| matches!(i, Item::Damage { .. } | Item::BadMessage { .. })));
    }

    #[test]
    fn open_finds_metadata_in_summary_and_at_head_when_truncated() {
        let bytes = sample_file(&blocks(20, 3, 16), 2048);
        let r = Reader::from_seekable(Cursor::new(&bytes[..]), ReaderOptions::default()).unwrap();
        assert_eq!(r.metadata_source(), MetadataSource::Summary);
        assert_eq!(r.campaign().unwrap().bridge, "test span");
        let (sensors, bad) = r.sensors().unwrap();
        assert_eq!((sensors, bad.len()), (reference_layout(9.7), 0));
        assert_eq!(accel(&r.collect::<Vec<_>>()).len(), 20);

        let cut = &bytes[..bytes.len() * 2 / 3];
        let r = Reader::from_seekable(Cursor::new(cut), ReaderOptions::default()).unwrap();
        assert_eq!(r.metadata_source(), MetadataSource::HeadOfFile);
        assert!(r.campaign().unwrap().synthetic);
        assert_eq!(r.sensors().unwrap().0.len(), 18);
    }

    /// Truncation everywhere: every 97 bytes across the whole file plus every
    /// byte of the first 200 (magic, header, metadata) and of the tail
    /// (summary, footer). Blocks in chunks that end before the cut must all
    /// come back intact and in order, then exactly one Damage at or before the cut.
    #[test]
    fn truncation_anywhere_returns_the_intact_prefix_then_damage() {
        let bl = blocks(30, 3, 16);
        let bytes = sample_file(&bl, 1500);
        let ends = chunk_ends(&bytes);
        let n = bytes.len();
        let cuts: Vec<usize> = (0..200)
            .chain((200..n).step_by(97))
            .chain(n.saturating_sub(300)..n)
            .collect();
        for cut in cuts {
            let items = read_all(&bytes[..cut]);
            let got = accel(&items);
            assert!(
                got.iter().zip(&bl).all(|(a, b)| *a == b),
                "cut {cut}: not a prefix"
            );
            assert_eq!(
                got.len(),
                got.iter()
                    .map(|b| b.seq)
                    .max()
                    .map_or(0, |s| s as usize + 1)
            );
            // Blocks per chunk from the writer's own sequence: count the blocks
            // the mcap crate reads from complete chunks.
            let complete: usize = ends.iter().filter(|(_, e)| *e as usize <= cut).count();
            let expected_min = mcap_blocks_in_first_chunks(&bytes, complete);
            assert!(
                got.len() >= expected_min,
                "cut {cut}: {} < {expected_min}",
                got.len()
            );
            let damage: Vec<_> = items
                .iter()
                .filter(|i| matches!(i, Item::Damage { .. }))
                .collect();
            assert_eq!(damage.len(), 1, "cut {cut}");
            assert!(
                matches!(items.last(), Some(Item::Damage { byte_offset, .. }) if *byte_offset as usize <= cut)
            );
        }
    }

    fn mcap_blocks_in_first_chunks(bytes: &[u8], n_chunks: usize) -> usize {
        let s = mcap::Summary::read(bytes).unwrap().unwrap();
        let mut idx = s.chunk_indexes.clone();
        idx.sort_by_key(|c| c.chunk_start_offset);
        idx.iter()
            .take(n_chunks)
            .map(|c| {
                s.stream_chunk(bytes, c)
                    .unwrap()
                    .filter(|m| m.as_ref().unwrap().channel.topic == ACCEL_TOPIC)
                    .count()
            })
            .sum()
    }

    /// Byte flips: never a panic, never a corrupted block passed on (every
    /// returned block equals the original with its seq), blocks in chunks
    /// wholly before the flip all returned, and a flip inside a chunk's
    /// records is always reported.
    #[test]
    fn flipped_bytes_never_pass_corrupt_blocks() {
        let bl = blocks(30, 3, 16);
        let bytes = sample_file(&bl, 1500);
        let ends = chunk_ends(&bytes);
        let mut detected = 0;
        let mut total = 0;
        for at in (0..bytes.len()).step_by(7) {
            let mut b = bytes.clone();
            b[at] ^= 0x5a;
            let items = read_all(&b);
            let got = accel(&items);
            assert!(
                got.iter().all(|g| bl.get(g.seq as usize) == Some(*g)),
                "flip {at}"
            );
            let before = ends.iter().filter(|(_, e)| *e as usize <= at).count();
            assert!(
                got.len() >= mcap_blocks_in_first_chunks(&bytes, before),
                "flip {at}"
            );
            let inside_chunk = ends
                .iter()
                .any(|(s, e)| (*s as usize) < at && at < *e as usize);
            let damaged = items.iter().any(|i| matches!(i, Item::Damage { .. }));
            if inside_chunk {
                assert!(
                    damaged || got.len() == 30,
                    "flip {at} in a chunk went unnoticed"
                );
            }
            total += 1;
            detected += damaged as usize;
        }
        assert!(detected * 2 > total, "{detected}/{total}");
    }

    /// A writer over a buffer the test can still read after "killing" it.
    #[derive(Clone, Default)]
    struct Shared(std::rc::Rc<std::cell::RefCell<Cursor<Vec<u8>>>>);

    impl std::io::Write for Shared {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            self.0.borrow_mut().write(b)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Seek for Shared {
        fn seek(&mut self, p: SeekFrom) -> io::Result<u64> {
            self.0.borrow_mut().seek(p)
        }
    }

    #[test]
    fn killed_writer_leaves_everything_up_to_the_last_flush() {
        use crate::record::writer::{Writer, WriterOptions};
        let bl = blocks(12, 3, 16);
        let shared = Shared::default();
        let mut w = Writer::new(
            shared.clone(),
            &crate::record::writer::tests::campaign(),
            &[],
            &WriterOptions {
                chunk_size: 1 << 20,
            },
        )
        .unwrap();
        for b in &bl[..8] {
            w.write_block(b).unwrap();
        }
        w.flush().unwrap();
        for b in &bl[8..] {
            w.write_block(b).unwrap();
        }
        // What a killed process leaves: no summary, and an open chunk whose
        // header still has the writer's placeholder lengths.
        let bytes = shared.0.borrow().get_ref().clone();
        drop(w);
        let items = read_all(&bytes);
        assert_eq!(accel(&items).len(), 8);
        assert!(
            matches!(
                items.last(),
                Some(Item::Damage {
                    reason: Damage::UnfinishedChunk,
                    ..
                })
            ),
            "{:?}",
            items.last()
        );
        // The dropped writer finished the file: all 12 blocks, no damage.
        let items = read_all(shared.0.borrow().get_ref());
        assert_eq!(accel(&items).len(), 12);
        assert!(!items.iter().any(|i| matches!(i, Item::Damage { .. })));
    }

    #[test]
    fn bad_messages_are_reported_and_skipped() {
        let mut bl = blocks(5, 3, 4);
        let bytes = sample_file(&bl, 1 << 20);
        let ok = read_all(&bytes);
        assert_eq!(accel(&ok).len(), 5);
        // A ragged block written through the mcap crate directly (our Writer refuses it).
        bl[2].data.pop();
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let s = w
            .add_schema(
                super::super::ACCEL_SCHEMA_NAME,
                "ros2msg",
                super::super::ACCEL_SCHEMA_TEXT.as_bytes(),
            )
            .unwrap();
        let c = w
            .add_channel(s, ACCEL_TOPIC, "cdr", &BTreeMap::new())
            .unwrap();
        let t = w
            .add_channel(0, TRIAL_TOPIC, "json", &BTreeMap::new())
            .unwrap();
        let mut buf = Vec::new();
        for b in &bl {
            buf.clear();
            cdr_encode_unchecked(b, &mut buf);
            let h = mcap::records::MessageHeader {
                channel_id: c,
                sequence: 0,
                log_time: b.first_sample_ns,
                publish_time: b.first_sample_ns,
            };
            w.write_to_known_channel(&h, &buf).unwrap();
        }
        let h = mcap::records::MessageHeader {
            channel_id: t,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&h, b"{\"trial\": 3}").unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader { channel_id: c, ..h },
            &[0, 1, 0, 0, 9],
        )
        .unwrap();
        w.finish().unwrap();
        let bytes = w.into_inner().into_inner();
        let items = read_all(&bytes);
        let got = accel(&items);
        assert_eq!(
            got.iter().map(|b| b.seq).collect::<Vec<_>>(),
            vec![0, 1, 3, 4]
        );
        let faults: Vec<_> = items
            .iter()
            .filter_map(|i| {
                if let Item::BadMessage { fault, topic, .. } = i {
                    Some((topic.to_string(), fault.clone()))
                } else {
                    None
                }
            })
            .collect();
        assert_eq!(faults.len(), 3, "{faults:?}");
        assert!(
            matches!(&faults[0], (t, MessageFault::Cdr(CdrError::Ragged { len: 11, channels: 3 })) if t == ACCEL_TOPIC)
        );
        assert!(matches!(&faults[1], (t, MessageFault::Json(_)) if t == TRIAL_TOPIC));
        assert!(matches!(
            &faults[2].1,
            MessageFault::Cdr(CdrError::Short { .. })
        ));
        assert!(!items.iter().any(|i| matches!(i, Item::Damage { .. })));

        // The same in a zstd chunk: the same faults, each at the chunk's offset.
        let chunk_at: Vec<u64> = mcap_chunks::top_records(&bytes)
            .iter()
            .filter(|r| r.opcode == op::CHUNK)
            .map(|r| r.offset as u64)
            .collect();
        assert_eq!(chunk_at.len(), 1);
        let items = read_all(&mcap_chunks::recompress(&bytes, Compression::Zstd, 1));
        let zfaults: Vec<_> = items
            .iter()
            .filter_map(|i| {
                if let Item::BadMessage {
                    fault,
                    topic,
                    byte_offset,
                    ..
                } = i
                {
                    assert_eq!(*byte_offset, chunk_at[0]);
                    Some((topic.to_string(), fault.clone()))
                } else {
                    None
                }
            })
            .collect();
        assert_eq!(zfaults, faults);
        assert_eq!(accel(&items).len(), 4);
    }

    fn cdr_encode_unchecked(b: &AccelBlock, out: &mut Vec<u8>) {
        cdr::encode(b, out)
    }

    const COMPRESSIONS: [Compression; 2] = [Compression::Zstd, Compression::Lz4];

    #[test]
    fn compressed_chunks_read_exactly_as_uncompressed_ones() {
        let plain = sample_file(&blocks(30, 3, 16), 1500);
        let want = read_all(&plain);
        assert_eq!(accel(&want).len(), 30);
        assert!(!want.iter().any(|i| matches!(i, Item::Damage { .. })));
        for c in COMPRESSIONS {
            // Several frames per chunk too: the spec does not forbid it.
            for frames in [1, 3] {
                let file = mcap_chunks::recompress(&plain, c, frames);
                let names = mcap_chunks::chunk_compressions(&file);
                assert!(names.len() > 5 && names.iter().all(|n| n == c.name()));
                assert_eq!(read_all(&file), want, "{c:?}, {frames} frame(s)");
            }
        }
    }

    /// Fields a later version of the spec may add after a chunk's records
    /// are ignored, compressed or not.
    #[test]
    fn bytes_after_a_chunks_records_are_ignored() {
        let plain = sample_file(&blocks(30, 3, 16), 1500);
        let want = read_all(&plain);
        for c in [Compression::None, Compression::Zstd, Compression::Lz4] {
            let mut file = plain[..8].to_vec();
            for r in mcap_chunks::top_records(&plain) {
                if r.opcode != op::CHUNK {
                    file.extend_from_slice(&plain[r.offset..r.end()]);
                    continue;
                }
                let (start_time, end_time, crc, records) =
                    mcap_chunks::parse_chunk(&plain[r.body.clone()]);
                file.extend(
                    Chunk {
                        start_time,
                        end_time,
                        uncompressed_size: records.len() as u64,
                        crc,
                        compression: c.name(),
                        payload: &c.compress(records),
                    }
                    .record_with_trailing(b"a later field"),
                );
            }
            file.extend_from_slice(&MAGIC);
            assert_eq!(read_all(&file), want, "{c:?}");
        }
    }

    /// Every way a compressed chunk can be wrong, in the second chunk of a
    /// file: the first chunk's blocks come back intact, then one Damage at
    /// the second chunk's offset saying what is wrong.
    #[test]
    fn damaged_compressed_chunks_keep_everything_before_them() {
        let bl = blocks(30, 3, 16);
        let plain = sample_file(&bl, 1500);
        let recs = mcap_chunks::top_records(&plain);
        let chunks: Vec<_> = recs.iter().filter(|r| r.opcode == op::CHUNK).collect();
        let second = chunks[1];
        let n_before = accel(&read_all(&plain[..second.offset])).len();
        assert!(n_before > 0 && n_before < 30);
        let (t0, t1, crc, records) = mcap_chunks::parse_chunk(&plain[second.body.clone()]);
        assert_ne!(crc, 0, "our writer computes chunk CRCs");
        let size = records.len() as u64;
        for c in COMPRESSIONS {
            let name = c.name();
            let payload = c.compress(records);
            let mut flipped = payload.clone();
            let mid = flipped.len() / 2;
            flipped[mid..mid + 8].iter_mut().for_each(|b| *b ^= 0x55);
            let chunk = |payload: &[u8], size: u64, crc: u32, compression: &str| {
                Chunk {
                    start_time: t0,
                    end_time: t1,
                    uncompressed_size: size,
                    crc,
                    compression,
                    payload,
                }
                .record()
            };
            type Check = Box<dyn Fn(&Damage) -> bool>;
            let cases: Vec<(&str, Vec<u8>, Check)> = vec![
                (
                    "truncated payload",
                    chunk(&payload[..payload.len() - 7], size, crc, name),
                    Box::new(move |d| {
                        matches!(d, Damage::Decompress { compression, .. } if *compression == name)
                            || matches!(d, Damage::ChunkShort { compression, stated, .. }
                                if *compression == name && *stated == size)
                    }),
                ),
                (
                    "stated size too small",
                    chunk(&payload, size - 1, crc, name),
                    Box::new(move |d| {
                        *d == Damage::ChunkLong {
                            compression: name,
                            stated: size - 1,
                        }
                    }),
                ),
                (
                    "stated size too large",
                    chunk(&payload, size + 1, crc, name),
                    Box::new(move |d| {
                        *d == Damage::ChunkShort {
                            compression: name,
                            stated: size + 1,
                            actual: size,
                        }
                    }),
                ),
                (
                    "absurd stated size",
                    chunk(&payload, 1 << 40, crc, name),
                    Box::new(|d| {
                        *d == Damage::ChunkTooLarge {
                            size: 1 << 40,
                            limit: 64 << 20,
                        }
                    }),
                ),
                (
                    "corrupt stream",
                    chunk(&flipped, size, crc, name),
                    Box::new(move |d| match d {
                        Damage::Decompress { compression, .. }
                        | Damage::ChunkShort { compression, .. }
                        | Damage::ChunkLong { compression, .. } => *compression == name,
                        Damage::BadChunkCrc { .. } => true,
                        _ => false,
                    }),
                ),
                (
                    "unknown compression",
                    chunk(&payload, size, crc, "brotli"),
                    Box::new(|d| *d == Damage::UnsupportedCompression("brotli".into())),
                ),
                (
                    "CRC mismatch after decompression",
                    chunk(&payload, size, crc ^ 0x0bad_f00d, name),
                    Box::new(move |d| {
                        *d == Damage::BadChunkCrc {
                            stored: crc ^ 0x0bad_f00d,
                            computed: crc,
                        }
                    }),
                ),
            ];
            for (what, rec, check) in cases {
                let mut file = plain[..second.offset].to_vec();
                file.extend_from_slice(&rec);
                file.extend_from_slice(&plain[second.end()..]);
                let items = read_all(&file);
                let got = accel(&items);
                assert_eq!(got.len(), n_before, "{name} {what}");
                assert!(got.iter().zip(&bl).all(|(a, b)| *a == b), "{name} {what}");
                match items.last() {
                    Some(Item::Damage {
                        byte_offset,
                        reason,
                    }) => {
                        assert_eq!(*byte_offset, second.offset as u64, "{name} {what}");
                        assert!(check(reason), "{name} {what}: {reason:?}");
                    }
                    other => panic!("{name} {what}: last item {other:?}"),
                }
            }
            // CRC 0 means "not computed": the same chunk reads in full.
            let mut file = plain[..second.offset].to_vec();
            file.extend_from_slice(&chunk(&payload, size, 0, name));
            file.extend_from_slice(&plain[second.end()..]);
            let items = read_all(&file);
            assert_eq!(accel(&items).len(), 30, "{name} crc 0");
            assert!(!items.iter().any(|i| matches!(i, Item::Damage { .. })));
        }
    }

    /// A chunk stating 4 KiB that decompresses to 32 MiB of zeros: refused
    /// at its stated size (the heap bound is tests/reader_memory.rs).
    #[test]
    fn a_decompression_bomb_is_refused() {
        let zeros = vec![0u8; 32 << 20];
        for c in COMPRESSIONS {
            let payload = c.compress(&zeros);
            assert!(payload.len() < 1 << 20, "{c:?}: {}", payload.len());
            let plain = sample_file(&blocks(3, 3, 16), 1 << 20);
            let first = mcap_chunks::top_records(&plain)
                .into_iter()
                .find(|r| r.opcode == op::CHUNK)
                .unwrap();
            let mut file = plain[..first.offset].to_vec();
            file.extend(
                Chunk {
                    start_time: 0,
                    end_time: 0,
                    uncompressed_size: 4096,
                    crc: 0,
                    compression: c.name(),
                    payload: &payload,
                }
                .record(),
            );
            let items = read_all(&file);
            assert_eq!(
                items.last(),
                Some(&Item::Damage {
                    byte_offset: first.offset as u64,
                    reason: Damage::ChunkLong {
                        compression: c.name(),
                        stated: 4096
                    }
                })
            );
        }
    }

    /// Truncation of a compressed file anywhere: blocks of every chunk that
    /// ends before the cut, in order, then one Damage at or before the cut.
    #[test]
    fn truncated_compressed_files_return_their_complete_chunks() {
        let bl = blocks(30, 3, 16);
        let plain = sample_file(&bl, 1500);
        for c in COMPRESSIONS {
            let bytes = mcap_chunks::recompress(&plain, c, 1);
            let ends: Vec<usize> = mcap_chunks::top_records(&bytes)
                .iter()
                .filter(|r| r.opcode == op::CHUNK)
                .map(|r| r.end())
                .collect();
            for cut in (0..bytes.len()).step_by(13) {
                let items = read_all(&bytes[..cut]);
                let got = accel(&items);
                assert!(got.iter().zip(&bl).all(|(a, b)| *a == b), "{c:?} cut {cut}");
                let complete = ends.iter().filter(|&&e| e <= cut).count();
                assert_eq!(
                    got.len(),
                    mcap_blocks_in_first_chunks(&plain, complete),
                    "{c:?} cut {cut}"
                );
                assert_eq!(
                    items
                        .iter()
                        .filter(|i| matches!(i, Item::Damage { .. }))
                        .count(),
                    1
                );
                assert!(
                    matches!(items.last(), Some(Item::Damage { byte_offset, .. }) if *byte_offset as usize <= cut),
                    "{c:?} cut {cut}"
                );
            }
        }
    }

    /// Byte flips in a compressed file: never a panic, never a corrupted
    /// block, every block of the chunks wholly before the flip returned, and
    /// a flip in a chunk's compressed payload reported unless it changed
    /// nothing decoded (a zstd window or content-size field, say): the CRC of
    /// the decompressed records catches what the decoder does not.
    #[test]
    fn flipped_bytes_in_compressed_files_never_pass_corrupt_blocks() {
        let bl = blocks(30, 3, 16);
        let plain = sample_file(&bl, 1500);
        for c in COMPRESSIONS {
            let bytes = mcap_chunks::recompress(&plain, c, 1);
            let chunks: Vec<_> = mcap_chunks::top_records(&bytes)
                .into_iter()
                .filter(|r| r.opcode == op::CHUNK)
                .collect();
            let (mut payload_flips, mut detected) = (0, 0);
            for at in (8..bytes.len()).step_by(5) {
                let mut b = bytes.clone();
                b[at] ^= 0x5a;
                let items = read_all(&b);
                let got = accel(&items);
                assert!(
                    got.iter().all(|g| bl.get(g.seq as usize) == Some(*g)),
                    "{c:?} flip {at}"
                );
                let before = chunks.iter().filter(|r| r.end() <= at).count();
                assert!(
                    got.len() >= mcap_blocks_in_first_chunks(&plain, before),
                    "{c:?} flip {at}"
                );
                // The payload starts after the 8-byte records length that
                // follows the compression name.
                let in_payload = chunks
                    .iter()
                    .any(|r| r.body.start + 40 + c.name().len() <= at && at < r.end());
                let damaged = items.iter().any(|i| matches!(i, Item::Damage { .. }));
                if in_payload {
                    assert!(
                        damaged || got.len() == 30,
                        "{c:?} flip {at} in a compressed payload went unnoticed"
                    );
                    payload_flips += 1;
                    detected += damaged as usize;
                }
            }
            assert!(
                detected * 10 > payload_flips * 9,
                "{c:?}: {detected}/{payload_flips}"
            );
        }
    }
}
