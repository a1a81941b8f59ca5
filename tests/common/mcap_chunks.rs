//! MCAP chunks made by hand: compressed as the spec allows (zstd frames by
//! ruzstd's encoder, LZ4 frames by lz4_flex's), with any header fields, and
//! whole files rewritten with compressed chunks. spanwatch writes only
//! uncompressed chunks, so this is how the reader's unit tests, the heap
//! test and the decode benchmark get compressed ones (other writers' files
//! are in tests/interop.rs and tests/foreign.rs). Shared by `#[path]` (the
//! library's tests and the benches cannot use `tests/common`).
#![allow(dead_code)]

use std::io::Write;
use std::ops::Range;

pub const OP_CHUNK: u8 = 0x06;
pub const OP_DATA_END: u8 = 0x0F;
pub const OP_FOOTER: u8 = 0x02;
const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Compression {
    None,
    Zstd,
    Lz4,
}

impl Compression {
    pub fn name(self) -> &'static str {
        match self {
            Compression::None => "",
            Compression::Zstd => "zstd",
            Compression::Lz4 => "lz4",
        }
    }

    pub fn compress(self, data: &[u8]) -> Vec<u8> {
        match self {
            Compression::None => data.to_vec(),
            Compression::Zstd => {
                ruzstd::encoding::compress_to_vec(data, ruzstd::encoding::CompressionLevel::Fastest)
            }
            Compression::Lz4 => {
                let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
                e.write_all(data).expect("lz4 into a Vec");
                e.finish().expect("lz4 into a Vec")
            }
        }
    }
}

/// The fields of a Chunk record; `payload` is what follows the header
/// (the records, compressed or not).
pub struct Chunk<'a> {
    pub start_time: u64,
    pub end_time: u64,
    pub uncompressed_size: u64,
    pub crc: u32,
    pub compression: &'a str,
    pub payload: &'a [u8],
}

impl Chunk<'_> {
    /// The whole record: opcode, length, body.
    pub fn record(&self) -> Vec<u8> {
        self.record_with_trailing(&[])
    }

    /// The record with `extra` bytes after its last field, as a later
    /// version of the spec may add fields.
    pub fn record_with_trailing(&self, extra: &[u8]) -> Vec<u8> {
        let mut body = Vec::with_capacity(self.payload.len() + 64);
        body.extend_from_slice(&self.start_time.to_le_bytes());
        body.extend_from_slice(&self.end_time.to_le_bytes());
        body.extend_from_slice(&self.uncompressed_size.to_le_bytes());
        body.extend_from_slice(&self.crc.to_le_bytes());
        body.extend_from_slice(&(self.compression.len() as u32).to_le_bytes());
        body.extend_from_slice(self.compression.as_bytes());
        body.extend_from_slice(&(self.payload.len() as u64).to_le_bytes());
        body.extend_from_slice(self.payload);
        body.extend_from_slice(extra);
        let mut rec = vec![OP_CHUNK];
        rec.extend_from_slice(&(body.len() as u64).to_le_bytes());
        rec.extend_from_slice(&body);
        rec
    }
}

/// A top-level record of a file: where it starts, its opcode, its body.
pub struct TopRecord {
    pub offset: usize,
    pub opcode: u8,
    pub body: Range<usize>,
}

impl TopRecord {
    pub fn end(&self) -> usize {
        self.body.end
    }
}

/// The top-level records of an intact file, up to and including the footer.
pub fn top_records(file: &[u8]) -> Vec<TopRecord> {
    assert_eq!(file[..8], MAGIC, "not an MCAP file");
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= file.len() {
        let opcode = file[at];
        let len = u64::from_le_bytes(file[at + 1..at + 9].try_into().unwrap()) as usize;
        let body = at + 9..at + 9 + len;
        assert!(body.end <= file.len(), "record at {at} overruns the file");
        out.push(TopRecord {
            offset: at,
            opcode,
            body: body.clone(),
        });
        at = body.end;
        if opcode == OP_FOOTER {
            break;
        }
    }
    out
}

/// A chunk's compression name (any chunk body).
pub fn chunk_compression(body: &[u8]) -> &str {
    let n = u32::from_le_bytes(body[28..32].try_into().unwrap()) as usize;
    std::str::from_utf8(&body[32..32 + n]).expect("compression name")
}

/// The compression names of a file's chunks, in file order.
pub fn chunk_compressions(file: &[u8]) -> Vec<String> {
    top_records(file)
        .iter()
        .filter(|r| r.opcode == OP_CHUNK)
        .map(|r| chunk_compression(&file[r.body.clone()]).to_string())
        .collect()
}

/// An uncompressed chunk's times, CRC and records (panics on anything else).
pub fn parse_chunk(body: &[u8]) -> (u64, u64, u32, &[u8]) {
    let u64_at = |i: usize| u64::from_le_bytes(body[i..i + 8].try_into().unwrap());
    assert_eq!(chunk_compression(body), "", "chunk is already compressed");
    let crc = u32::from_le_bytes(body[24..28].try_into().unwrap());
    let len = u64_at(32) as usize;
    let records = &body[40..40 + len];
    assert_eq!(u64_at(16) as usize, records.len());
    (u64_at(0), u64_at(8), crc, records)
}

/// `file` with every chunk's records compressed by `c` (header fields kept,
/// the CRC is of the uncompressed records either way), and with
/// `frames_per_chunk` > 1 as that many concatenated frames. The summary is
/// dropped: its chunk offsets would be wrong; the file ends DataEnd, an
/// empty footer, magic, as the spec allows.
pub fn recompress(file: &[u8], c: Compression, frames_per_chunk: usize) -> Vec<u8> {
    recompress_with(file, c.name(), frames_per_chunk, |p| c.compress(p))
}

/// [`recompress`] with another encoder (`compression` names it in the chunk).
pub fn recompress_with(
    file: &[u8],
    compression: &str,
    frames_per_chunk: usize,
    compress: impl Fn(&[u8]) -> Vec<u8>,
) -> Vec<u8> {
    let mut out = file[..8].to_vec();
    for r in top_records(file) {
        match r.opcode {
            OP_CHUNK => {
                let (start_time, end_time, crc, records) = parse_chunk(&file[r.body.clone()]);
                let piece = records.len().div_ceil(frames_per_chunk.max(1)).max(1);
                let payload: Vec<u8> = records.chunks(piece).flat_map(&compress).collect();
                out.extend(
                    Chunk {
                        start_time,
                        end_time,
                        uncompressed_size: records.len() as u64,
                        crc,
                        compression,
                        payload: &payload,
                    }
                    .record(),
                );
            }
            OP_DATA_END => break,
            _ => out.extend_from_slice(&file[r.offset..r.end()]),
        }
    }
    out.push(OP_DATA_END);
    out.extend_from_slice(&4u64.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.push(OP_FOOTER);
    out.extend_from_slice(&20u64.to_le_bytes());
    out.extend_from_slice(&[0u8; 20]);
    out.extend_from_slice(&MAGIC);
    out
}
