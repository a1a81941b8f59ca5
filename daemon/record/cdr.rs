//! Hand-written CDR (XCDR1, little-endian) for `spanwatch_msgs/msg/AccelBlock`.
//!
//! Layout after the 4-byte encapsulation header `00 01 00 00`; alignment is
//! relative to the first byte after that header (not to the start of the
//! buffer), which is what ROS 2 / Fast-CDR and Python's `mcap-ros2-support` do:
//!
//! ```text
//! u64 first_sample_ns   align 8 (offset 0)
//! u64 seq               align 8 (offset 8)
//! f64 sample_rate_hz    align 8 (offset 16)
//! u32 n_channels        align 4 (offset 24)
//!   per channel: u32 len incl. NUL (align 4), bytes, NUL
//! u32 n_samples_total   align 4
//! f32 data[n]           align 4
//! ```

use std::sync::Arc;

use thiserror::Error;

use crate::block::AccelBlock;

/// Encapsulation header: representation id CDR_LE (0x0001), options 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a CDR payload could not be decoded as an `AccelBlock`.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    #[error("payload ends at byte {at} while reading {what}")]
    Short { what: &'static str, at: usize },
    #[error("encapsulation header {0:02x?} is not little-endian CDR (00 01)")]
    Encapsulation([u8; 2]),
    #[error("string {index} is not NUL-terminated or has zero length")]
    BadString { index: usize },
    #[error("string {index} is not UTF-8")]
    NotUtf8 { index: usize },
    #[error("{0} bytes after the end of the message")]
    Trailing(usize),
    #[error("no channels")]
    NoChannels,
    #[error("data length {len} is not a multiple of the channel count {channels}")]
    Ragged { len: usize, channels: usize },
}

/// Appends the full message (encapsulation header included) to `out`, which
/// the caller reuses across blocks so that encoding does not allocate.
pub fn encode(block: &AccelBlock, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    // Body offsets are relative to this point.
    let base = out.len();
    out.extend_from_slice(&block.first_sample_ns.to_le_bytes());
    out.extend_from_slice(&block.seq.to_le_bytes());
    out.extend_from_slice(&block.sample_rate_hz.to_le_bytes());
    out.extend_from_slice(&(block.channels.len() as u32).to_le_bytes());
    for ch in block.channels.iter() {
        pad_to(out, base, 4);
        out.extend_from_slice(&(ch.len() as u32 + 1).to_le_bytes());
        out.extend_from_slice(ch.as_bytes());
        out.push(0);
    }
    pad_to(out, base, 4);
    out.reserve(4 + 4 * block.data.len());
    out.extend_from_slice(&(block.data.len() as u32).to_le_bytes());
    for v in &block.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn pad_to(out: &mut Vec<u8>, base: usize, align: usize) {
    let rem = (out.len() - base) % align;
    if rem != 0 {
        out.resize(out.len() + align - rem, 0);
    }
}

/// Reads a CDR body with alignment counted from `base`.
struct Cur<'a> {
    buf: &'a [u8],
    pos: usize,
    base: usize,
}

impl<'a> Cur<'a> {
    fn align(&mut self, a: usize) {
        let rem = (self.pos - self.base) % a;
        if rem != 0 {
            self.pos += a - rem;
        }
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or(CdrError::Short {
                what,
                at: self.pos.min(self.buf.len()),
            })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, what: &'static str) -> Result<u64, CdrError> {
        self.align(8);
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }
}

/// Decodes one `/accel` payload. `last_channels` is the channel list of the
/// previous block: when this block's list is equal, its `Arc` is reused, so a
/// stream of blocks shares one allocation for its channel ids.
pub fn decode(
    payload: &[u8],
    last_channels: &mut Option<Arc<[String]>>,
) -> Result<AccelBlock, CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::Short {
            what: "encapsulation header",
            at: payload.len(),
        });
    }
    if payload[0..2] != CDR_LE_HEADER[0..2] {
        return Err(CdrError::Encapsulation([payload[0], payload[1]]));
    }
    let mut c = Cur {
        buf: payload,
        pos: 4,
        base: 4,
    };
    let first_sample_ns = c.u64("first_sample_ns")?;
    let seq = c.u64("seq")?;
    let sample_rate_hz = f64::from_bits(c.u64("sample_rate_hz")?);
    let n_ch = c.u32("channel count")? as usize;
    // Each string takes at least 5 bytes: a count beyond that is corrupt, and
    // checking first keeps a corrupt count from driving a huge allocation.
    if n_ch > c.remaining() / 5 {
        return Err(CdrError::Short {
            what: "channels",
            at: payload.len(),
        });
    }
    if n_ch == 0 {
        return Err(CdrError::NoChannels);
    }
    let strings_start = c.pos;
    let mut same = last_channels.as_ref().is_some_and(|l| l.len() == n_ch);
    for i in 0..n_ch {
        let s = read_str(&mut c, i)?;
        if same {
            same = last_channels.as_ref().is_some_and(|l| l[i] == s);
        }
    }
    let channels = match last_channels {
        Some(l) if same => Arc::clone(l),
        _ => {
            // Second pass only when the list changed: rare, so allocation is fine.
            let mut c2 = Cur {
                buf: payload,
                pos: strings_start,
                base: 4,
            };
            let mut v = Vec::with_capacity(n_ch);
            for i in 0..n_ch {
                v.push(read_str(&mut c2, i)?.to_string());
            }
            let a: Arc<[String]> = v.into();
            *last_channels = Some(Arc::clone(&a));
            a
        }
    };
    let n = c.u32("data length")? as usize;
    if n > c.remaining() / 4 {
        return Err(CdrError::Short {
            what: "data",
            at: payload.len(),
        });
    }
    let bytes = c.take(4 * n, "data")?;
    let trailing = c.remaining();
    // Up to 7 bytes may be alignment padding some writers add; more is garbage.
    if trailing > 7 {
        return Err(CdrError::Trailing(trailing));
    }
    if !n.is_multiple_of(n_ch) {
        return Err(CdrError::Ragged {
            len: n,
            channels: n_ch,
        });
    }
    // Fixed-size chunks let the conversion compile to a copy on a
    // little-endian machine (`chunks_exact` with indexing did not vectorise:
    // 6 % of a replay).
    let data = bytes
        .as_chunks::<4>()
        .0
        .iter()
        .map(|b| f32::from_le_bytes(*b))
        .collect();
    Ok(AccelBlock {
        first_sample_ns,
        seq,
        sample_rate_hz,
        channels,
        data,
    })
}

fn read_str<'a>(c: &mut Cur<'a>, index: usize) -> Result<&'a str, CdrError> {
    let len = c.u32("string length")? as usize;
    if len == 0 {
        return Err(CdrError::BadString { index });
    }
    let b = c.take(len, "string")?;
    let (nul, text) = b.split_last().ok_or(CdrError::BadString { index })?;
    if *nul != 0 {
        return Err(CdrError::BadString { index });
    }
    std::str::from_utf8(text).map_err(|_| CdrError::NotUtf8 { index })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(channels: &[&str], data: Vec<f32>) -> AccelBlock {
        AccelBlock {
            first_sample_ns: 1_700_000_000_123_456_789,
            seq: 42,
            sample_rate_hz: 5120.0,
            channels: channels
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .into(),
            data,
        }
    }

    /// Bytes written out by hand from the XCDR1 rules, independent of `encode`:
    /// "A1" (len 3) ends at body offset 35, so one pad byte precedes the next
    /// string's length at 36; "B22" (len 4) ends at 44, already aligned.
    #[test]
    fn encoding_matches_hand_computed_bytes() {
        let b = block(&["A1", "B22"], vec![1.0, -2.5]);
        let mut out = Vec::new();
        encode(&b, &mut out);
        let mut want = vec![0, 1, 0, 0];
        want.extend_from_slice(&1_700_000_000_123_456_789u64.to_le_bytes());
        want.extend_from_slice(&42u64.to_le_bytes());
        want.extend_from_slice(&5120.0f64.to_le_bytes());
        want.extend_from_slice(&[2, 0, 0, 0]);
        want.extend_from_slice(&[3, 0, 0, 0, b'A', b'1', 0, 0]);
        want.extend_from_slice(&[4, 0, 0, 0, b'B', b'2', b'2', 0]);
        want.extend_from_slice(&[2, 0, 0, 0]);
        want.extend_from_slice(&1.0f32.to_le_bytes());
        want.extend_from_slice(&(-2.5f32).to_le_bytes());
        assert_eq!(out, want);
    }

    #[test]
    fn round_trip_shares_channel_list_when_unchanged() {
        let mut out = Vec::new();
        let mut last = None;
        let b1 = block(
            &["A01", "A02", "A03"],
            (0..9).map(|i| i as f32 * 0.5).collect(),
        );
        encode(&b1, &mut out);
        let d1 = decode(&out, &mut last).unwrap();
        assert_eq!(d1, b1);
        let d2 = decode(&out, &mut last).unwrap();
        assert!(Arc::ptr_eq(&d1.channels, &d2.channels));
        let b3 = block(&["A01", "A02", "X"], vec![f32::NAN; 3]);
        encode(&b3, &mut out);
        let d3 = decode(&out, &mut last).unwrap();
        assert!(!Arc::ptr_eq(&d1.channels, &d3.channels));
        assert_eq!(&d3.channels[..], &b3.channels[..]);
        assert!(d3.data.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn malformed_payloads_are_errors_not_panics() {
        let mut out = Vec::new();
        encode(&block(&["A01", "A02"], vec![1.0; 6]), &mut out);
        let mut last = None;
        for cut in 0..out.len() {
            assert!(decode(&out[..cut], &mut last).is_err(), "cut at {cut}");
        }
        let mut be = out.clone();
        be[1] = 0;
        assert_eq!(decode(&be, &mut last), Err(CdrError::Encapsulation([0, 0])));
        encode(&block(&["A01", "A02"], vec![1.0; 5]), &mut out);
        assert_eq!(
            decode(&out, &mut last),
            Err(CdrError::Ragged {
                len: 5,
                channels: 2
            })
        );
        let mut huge = out.clone();
        huge[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode(&huge, &mut last),
            Err(CdrError::Short { .. })
        ));
        let mut nonul = out.clone();
        nonul[39] = b'x';
        assert_eq!(
            decode(&nonul, &mut last),
            Err(CdrError::BadString { index: 0 })
        );
    }
}
