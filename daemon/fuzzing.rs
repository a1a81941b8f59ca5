//! Entry points of the fuzz targets (`fuzz/fuzz_targets/*.rs`, a separate
//! nightly-only cargo workspace) and of the stable regression test
//! (`tests/fuzz_regressions.rs`), which replays the crashing inputs and a
//! curated corpus through these same functions, so that the two cannot drift.
//!
//! Each function takes arbitrary bytes, drives one parser to the end and
//! asserts the invariants that its callers rely on; a panic (assertion,
//! overflow, index out of bounds) is a finding. None of them touches the
//! file system or the network.

use std::io::Cursor;
use std::path::Path;
use std::sync::OnceLock;

use crate::block::AccelBlock;
use crate::config::Config;
use crate::ingest::can::assemble::{Assembler, Output};
use crate::ingest::can::candump::{self, LogLine};
use crate::ingest::can::frame::{self, CanFrame, Message};
use crate::ingest::can::CanLayout;
use crate::record::cdr;
use crate::record::{Item, Reader, ReaderOptions};
use crate::service::http::{self, HeadError, RequestHead};
use crate::service::state::Shared;

/// MCAP's leading magic; inputs that do not start with it go to the CDR decoder.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// `mcap_reader` target: an input that starts with the MCAP magic is read as a
/// recording the way `Reader::open` reads a file (summary or head-of-file
/// metadata look-up, then one streaming pass to the end); any other input is
/// an `/accel` CDR payload for the decoder directly (CDR payloads start with
/// `00 01`, so the two never overlap).
pub fn mcap_reader(data: &[u8]) {
    if data.starts_with(MCAP_MAGIC) {
        mcap_file(data);
    } else {
        cdr_payload(data);
    }
}

fn mcap_file(data: &[u8]) {
    let r = Reader::from_seekable(Cursor::new(data), ReaderOptions::default())
        .expect("an in-memory cursor cannot fail to seek");
    let _ = r.campaign();
    let _ = r.sensors();
    let mut items = 0usize;
    let mut damaged = false;
    for item in r {
        assert!(!damaged, "an item after the Damage item");
        items += 1;
        // Every item but the last consumes a record of at least 9 bytes (a
        // message at least 9 + 22): more items than that means the reader
        // is producing items without consuming input.
        assert!(
            items <= data.len() / 9 + 1,
            "{items} items from {} bytes",
            data.len()
        );
        match item {
            Item::Accel(b) => check_block(&b),
            Item::Damage { byte_offset, .. } => {
                assert!(
                    byte_offset <= data.len() as u64,
                    "damage at {byte_offset} beyond the {}-byte input",
                    data.len()
                );
                damaged = true;
            }
            _ => {}
        }
    }
}

fn check_block(b: &AccelBlock) {
    assert!(!b.channels.is_empty(), "a block without channels");
    assert!(
        b.data.len().is_multiple_of(b.channels.len()),
        "ragged block passed on"
    );
}

fn cdr_payload(data: &[u8]) {
    // Fresh, and against a previous block's channel list (the shared-Arc path).
    let mut last = None;
    let Ok(b) = cdr::decode(data, &mut last) else {
        let mut prev = Some(reference_channels());
        let _ = cdr::decode(data, &mut prev);
        return;
    };
    check_block(&b);
    let mut prev = Some(b.channels.clone());
    let again = cdr::decode(data, &mut prev).expect("decodes the second time");
    assert!(std::sync::Arc::ptr_eq(&again.channels, &b.channels));
    // What the decoder accepts, the encoder writes back to an equal block.
    let mut buf = Vec::new();
    cdr::encode(&b, &mut buf);
    let back = cdr::decode(&buf, &mut None).expect("re-encoded block decodes");
    assert_eq!(
        (
            back.first_sample_ns,
            back.seq,
            back.sample_rate_hz.to_bits()
        ),
        (b.first_sample_ns, b.seq, b.sample_rate_hz.to_bits())
    );
    assert_eq!(back.channels, b.channels);
    assert!(back
        .data
        .iter()
        .zip(&b.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(back.data.len(), b.data.len());
}

fn reference_channels() -> std::sync::Arc<[String]> {
    CanLayout::reference(1.0).channels()
}

/// `candump` target: a log (any bytes, lines of any text) through the line
/// reader, each parsed line back through `format_line`/`parse_line`, and the
/// frames with their receive times through an [`Assembler`] for the reference
/// layout, as `candump_source` does, then `finish` at the end of the log.
pub fn candump(data: &[u8]) {
    let mut lines: Vec<LogLine> = Vec::new();
    for r in candump::Reader::new(data) {
        let Ok(l) = r else { continue };
        // What the parser accepts, the formatter writes back to the same
        // line (the text keeps microseconds).
        let back = candump::parse_line(&candump::format_line(&l))
            .unwrap_or_else(|e| panic!("formatted {l:?} does not parse: {e}"));
        assert_eq!(back.frame, l.frame);
        assert_eq!(back.iface, l.iface);
        assert_eq!(back.time_ns, l.time_ns / 1000 * 1000);
        lines.push(l);
    }
    let reference = CanLayout::reference(1.0 / (1 << 20) as f64);
    // The reference timing locks a node's clock after 128 frames (~100 KB
    // of log for 6 nodes); a copy that locks after 2 lets small inputs reach
    // sample placement, block emission and the clock fit's buckets too.
    let mut fast = reference.clone();
    fast.timing.lock_frames = 2;
    fast.timing.bucket_frames = 2;
    fast.timing.buckets = 2;
    for layout in [&reference, &fast] {
        let mut asm = Assembler::new(layout);
        let mut check = OutputCheck::new(layout);
        let mut out = Vec::new();
        for l in &lines {
            asm.push(l.time_ns, &l.frame, &mut out);
            check.drain(&mut out);
        }
        asm.finish(&mut out);
        check.drain(&mut out);
    }
}

/// What every consumer of the assembler relies on: blocks in order, of the
/// layout's channels, at most one block long.
struct OutputCheck {
    width: usize,
    block_samples: usize,
    last_seq: Option<u64>,
    last_start: u64,
}

impl OutputCheck {
    fn new(layout: &CanLayout) -> Self {
        OutputCheck {
            width: layout.channels().len(),
            block_samples: layout.block_samples,
            last_seq: None,
            last_start: 0,
        }
    }

    fn drain(&mut self, out: &mut Vec<Output>) {
        for o in out.drain(..) {
            let Output::Block(b) = o else { continue };
            check_block(&b);
            assert_eq!(b.channels.len(), self.width);
            let rows = b.data.len() / self.width;
            assert!(
                (1..=self.block_samples).contains(&rows),
                "{rows} rows in a block"
            );
            if let Some(s) = self.last_seq {
                assert!(b.seq > s, "block seq {} after {s}", b.seq);
                assert!(b.first_sample_ns >= self.last_start, "block time went back");
            }
            self.last_seq = Some(b.seq);
            self.last_start = b.first_sample_ns;
        }
    }
}

/// `can_frame` target: byte 0 holds flags (bit 0 extended id, bit 1 CAN FD,
/// bit 2 BRS, bit 3 ESI), bytes 1..5 the id (little-endian), the rest up to 64
/// data bytes. A frame the decoder accepts encodes back to the same bytes.
pub fn can_frame(data: &[u8]) {
    let Some((&flags, rest)) = data.split_first() else {
        return;
    };
    if rest.len() < 4 {
        return;
    }
    let id = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
    let payload = &rest[4..rest.len().min(4 + frame::DATA_LEN)];
    let (extended, fd) = (flags & 1 != 0, flags & 2 != 0);
    let f = if fd {
        CanFrame::fd(id, extended, flags & 4 != 0, flags & 8 != 0, payload)
    } else {
        CanFrame::classic(id, extended, payload)
    };
    let Ok(f) = f else { return };
    let Ok(m) = frame::decode(&f) else { return };
    let back = match &m {
        Message::Sync(s) => s.encode(),
        Message::Data(d) => d.encode().expect("a decoded data frame encodes"),
        Message::Announce(a) => a.encode().expect("a decoded announce frame encodes"),
    };
    assert_eq!(back.id, f.id);
    assert_eq!(back.data(), f.data(), "{m:?} encodes to other bytes");
    assert_eq!(frame::decode(&back).as_ref(), Ok(&m));
}

/// `config` target: text through `Config::parse`, which must return the
/// configuration or a `ConfigError` (whose message is formatted, as the CLI
/// does), never panic; an accepted configuration's derived views are built too.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::parse(text, Path::new("fuzz.toml")) {
        Ok(cfg) => {
            let _ = cfg.structural_model();
            let _ = cfg.prediction_model();
            let _ = cfg.sensor_layout();
            let _ = cfg.curve_band();
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

/// `http_request` target: bytes as they arrive on a connection through the
/// request-head parser, then the route of an accepted head on an empty
/// daemon state.
pub fn http_request(data: &[u8]) {
    match http::parse_request_head(data) {
        Ok(Some(RequestHead { method, path })) => {
            assert!(!method.is_empty() && !path.is_empty());
            assert!(!method.contains(char::is_whitespace) && !path.contains(char::is_whitespace));
            static SHARED: OnceLock<Shared> = OnceLock::new();
            let r = http::route(&method, &path, SHARED.get_or_init(Shared::new));
            assert!(r.status.len() > 4 && r.status.as_bytes()[3] == b' ');
        }
        Ok(None) => assert!(data.len() <= http::MAX_HEAD),
        Err(HeadError::TooLarge) => assert!(data.len() > http::MAX_HEAD),
        Err(HeadError::BadRequestLine) => {}
    }
}
