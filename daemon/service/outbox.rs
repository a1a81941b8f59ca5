//! The MQTT outbox: every fleet message is appended here before it is
//! published, and removed only once the broker has acknowledged it (QoS 1
//! PUBACK), so that nothing is lost while the broker (or the network to it)
//! is down, nor across a restart of the daemon.
//!
//! On disk, a directory of segment files `seg-<first seq>.log`, each a run
//! of frames `len: u32 LE | crc32(body): u32 LE | body` where the body is
//! one [`Entry`] as JSON; `acked` holds the highest sequence number
//! acknowledged (written whole through a rename), `epoch` the outbox's
//! creation time, which makes event ids unique across outboxes. A frame
//! torn by a crash ends its segment: it is cut off on open and said. When
//! the outbox outgrows its budget the oldest segment goes (its messages
//! are counted as dropped): a broker down for longer than the budget lasts
//! loses the oldest messages, never the monitoring.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum OutboxError {
    #[error("outbox {path}: {reason}")]
    Io { path: PathBuf, reason: String },
}

fn io(path: &Path, e: impl std::fmt::Display) -> OutboxError {
    OutboxError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// One message waiting for the broker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub seq: u64,
    /// Below the bridge's topic prefix, e.g. `event/alert`.
    pub topic: String,
    pub retain: bool,
    pub body: String,
}

/// What opening found.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Recovered {
    /// Messages on disk not yet acknowledged.
    pub pending: u64,
    /// Bytes cut off torn or corrupt segment tails.
    pub cut_bytes: u64,
}

struct Segment {
    first_seq: u64,
    path: PathBuf,
    bytes: u64,
}

/// Largest frame body accepted on reading: a length beyond it is damage.
const MAX_BODY: u32 = 16 << 20;

pub struct Outbox {
    dir: PathBuf,
    epoch: u64,
    segments: VecDeque<Segment>,
    /// The last segment, open for appending.
    writer: Option<File>,
    next_seq: u64,
    acked: u64,
    /// Where `next` reads: the segment index, its file and the offset of
    /// the next frame in it.
    read: Option<(usize, BufReader<File>, u64)>,
    next_send: u64,
    max_bytes: u64,
    segment_bytes: u64,
    /// Messages dropped to keep the budget, since the start.
    pub dropped: u64,
}

fn seg_name(first: u64) -> String {
    format!("seg-{first:020}.log")
}

/// Reads frames of `path` from the start; the entries and the byte length
/// of the good prefix.
fn scan(path: &Path) -> Result<(Vec<Entry>, u64), OutboxError> {
    let mut f = BufReader::new(File::open(path).map_err(|e| io(path, e))?);
    let mut out = Vec::new();
    let mut good = 0u64;
    while let Some((e, len)) = read_frame(&mut f) {
        out.push(e);
        good += len;
    }
    Ok((out, good))
}

/// One frame, or None at the end or at damage.
fn read_frame(f: &mut impl Read) -> Option<(Entry, u64)> {
    let mut head = [0u8; 8];
    f.read_exact(&mut head).ok()?;
    let len = u32::from_le_bytes(head[..4].try_into().ok()?);
    let crc = u32::from_le_bytes(head[4..].try_into().ok()?);
    if len > MAX_BODY {
        return None;
    }
    let mut body = vec![0u8; len as usize];
    f.read_exact(&mut body).ok()?;
    if crc32fast::hash(&body) != crc {
        return None;
    }
    let e: Entry = serde_json::from_slice(&body).ok()?;
    Some((e, 8 + len as u64))
}

fn write_whole(path: &Path, text: &str) -> Result<(), OutboxError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(|e| io(&tmp, e))?;
    f.write_all(text.as_bytes()).map_err(|e| io(&tmp, e))?;
    f.sync_data().map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

impl Outbox {
    /// Opens (or creates) the outbox in `dir` with a budget of `max_bytes`.
    pub fn open(dir: &Path, max_bytes: u64) -> Result<(Outbox, Recovered), OutboxError> {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let epoch_file = dir.join("epoch");
        let epoch = match std::fs::read_to_string(&epoch_file) {
            Ok(t) => t
                .trim()
                .parse()
                .map_err(|_| io(&epoch_file, format!("not a number: {:?}", t.trim())))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let now = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos() as u64);
                write_whole(&epoch_file, &format!("{now}\n"))?;
                now
            }
            Err(e) => return Err(io(&epoch_file, e)),
        };
        let acked_file = dir.join("acked");
        let mut acked: u64 = match std::fs::read_to_string(&acked_file) {
            Ok(t) => t.trim().parse().unwrap_or(0),
            Err(_) => 0,
        };
        let mut names: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
            .map_err(|e| io(dir, e))?
            .filter_map(|e| {
                let p = e.ok()?.path();
                let n = p.file_name()?.to_str()?;
                let first = n.strip_prefix("seg-")?.strip_suffix(".log")?.parse().ok()?;
                Some((first, p))
            })
            .collect();
        names.sort();
        let mut rec = Recovered::default();
        let mut segments = VecDeque::new();
        let mut last_seq = acked;
        for (first, path) in names {
            let (entries, good) = scan(&path)?;
            let len = std::fs::metadata(&path).map_err(|e| io(&path, e))?.len();
            if good < len {
                rec.cut_bytes += len - good;
                let f = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|e| io(&path, e))?;
                f.set_len(good).map_err(|e| io(&path, e))?;
            }
            let Some(last) = entries.last() else {
                let _ = std::fs::remove_file(&path);
                continue;
            };
            last_seq = last_seq.max(last.seq);
            if last.seq <= acked {
                // Acknowledged whole: the pruning after the ack did not happen.
                let _ = std::fs::remove_file(&path);
                continue;
            }
            rec.pending += entries.iter().filter(|e| e.seq > acked).count() as u64;
            segments.push_back(Segment {
                first_seq: first,
                path,
                bytes: good,
            });
        }
        if let Some(s) = segments.front() {
            // Segments lost on disk (or dropped): what is left starts later.
            acked = acked.max(s.first_seq.saturating_sub(1));
        }
        let mut ob = Outbox {
            dir: dir.to_path_buf(),
            epoch,
            segments,
            writer: None,
            next_seq: last_seq + 1,
            acked,
            read: None,
            next_send: acked + 1,
            max_bytes,
            segment_bytes: (max_bytes / 8).clamp(4096, 4 << 20),
            dropped: 0,
        };
        if let Some(s) = ob.segments.back() {
            ob.writer = Some(
                OpenOptions::new()
                    .append(true)
                    .open(&s.path)
                    .map_err(|e| io(&s.path, e))?,
            );
        }
        Ok((ob, rec))
    }

    /// The outbox's creation time (ns): event ids are `<epoch>-<seq>`.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The sequence number the next `append` gets.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Messages appended and not yet acknowledged.
    pub fn pending(&self) -> u64 {
        self.next_seq - 1 - self.acked
    }

    /// Bytes on disk.
    pub fn bytes(&self) -> u64 {
        self.segments.iter().map(|s| s.bytes).sum()
    }

    /// Appends a message (written through to the file: a killed daemon
    /// keeps it, a power cut may lose what `sync` has not made durable).
    pub fn append(&mut self, topic: &str, retain: bool, body: String) -> Result<u64, OutboxError> {
        let e = Entry {
            seq: self.next_seq,
            topic: topic.to_string(),
            retain,
            body,
        };
        let bytes = serde_json::to_vec(&e).map_err(|x| io(&self.dir, x))?;
        let frame_len = 8 + bytes.len() as u64;
        let roll = self
            .segments
            .back()
            .is_none_or(|s| s.bytes + frame_len > self.segment_bytes && s.bytes > 0);
        if roll {
            let path = self.dir.join(seg_name(e.seq));
            let f = OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(|x| io(&path, x))?;
            self.segments.push_back(Segment {
                first_seq: e.seq,
                path,
                bytes: 0,
            });
            self.writer = Some(f);
        }
        let mut frame = Vec::with_capacity(frame_len as usize);
        frame.extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        frame.extend_from_slice(&crc32fast::hash(&bytes).to_le_bytes());
        frame.extend_from_slice(&bytes);
        let seg = self.segments.back_mut().expect("a segment after the roll");
        let w = self.writer.as_mut().expect("the last segment is open");
        if let Err(x) = w.write_all(&frame) {
            // Whatever part went out is cut off again, so the file stays framed.
            let _ = w.set_len(seg.bytes);
            return Err(io(&seg.path, x));
        }
        seg.bytes += frame_len;
        self.next_seq += 1;
        self.enforce_budget();
        Ok(e.seq)
    }

    /// Drops the oldest segments beyond the budget (never the one being written).
    fn enforce_budget(&mut self) {
        while self.bytes() > self.max_bytes && self.segments.len() > 1 {
            let s = self.segments.pop_front().expect("two segments");
            let next_first = self.segments.front().map_or(self.next_seq, |n| n.first_seq);
            let lost = next_first.saturating_sub(self.acked.max(s.first_seq - 1) + 1);
            self.dropped += lost;
            self.acked = self.acked.max(next_first - 1);
            let _ = std::fs::remove_file(&s.path);
            self.read = None;
            self.next_send = self.next_send.max(self.acked + 1);
        }
    }

    /// Makes what was appended durable.
    pub fn sync(&mut self) -> Result<(), OutboxError> {
        if let (Some(w), Some(s)) = (self.writer.as_mut(), self.segments.back()) {
            w.sync_data().map_err(|e| io(&s.path, e))?;
        }
        Ok(())
    }

    /// Sends start again after the last acknowledged message (a new
    /// connection: what was in flight is sent again).
    pub fn rewind(&mut self) {
        self.next_send = self.acked + 1;
        self.read = None;
    }

    /// The next message to send, if any was appended and not yet handed out.
    pub fn next_unsent(&mut self) -> Result<Option<Entry>, OutboxError> {
        while self.next_send < self.next_seq {
            if self.read.is_none() {
                // The segment holding next_send: the last one starting at or before it.
                let Some(i) = self
                    .segments
                    .iter()
                    .rposition(|s| s.first_seq <= self.next_send)
                else {
                    self.next_send = self.segments.front().map_or(self.next_seq, |s| s.first_seq);
                    continue;
                };
                let s = &self.segments[i];
                let f = File::open(&s.path).map_err(|e| io(&s.path, e))?;
                self.read = Some((i, BufReader::new(f), 0));
            }
            let (i, r, off) = self.read.as_mut().expect("opened above");
            match read_frame(r) {
                Some((e, len)) => {
                    *off += len;
                    if e.seq >= self.next_send {
                        self.next_send = e.seq + 1;
                        return Ok(Some(e));
                    }
                }
                None if *i + 1 < self.segments.len() => {
                    self.next_send = self.next_send.max(self.segments[*i + 1].first_seq);
                    self.read = None;
                }
                None => {
                    // The end of the segment being written, so far: the
                    // next call reads on from this frame.
                    let s = &self.segments[*i];
                    r.seek(SeekFrom::Start(*off)).map_err(|e| io(&s.path, e))?;
                    return Ok(None);
                }
            }
        }
        Ok(None)
    }

    /// The broker acknowledged every message up to `seq`: records it and
    /// removes the segments that hold nothing else.
    pub fn ack_through(&mut self, seq: u64) -> Result<(), OutboxError> {
        if seq <= self.acked {
            return Ok(());
        }
        self.acked = seq.min(self.next_seq - 1);
        write_whole(&self.dir.join("acked"), &format!("{}\n", self.acked))?;
        while self.segments.len() > 1 && self.segments[1].first_seq <= self.acked + 1 {
            let s = self.segments.pop_front().expect("two segments");
            let _ = std::fs::remove_file(&s.path);
            if let Some((i, _, _)) = &mut self.read {
                if *i == 0 {
                    self.read = None;
                } else {
                    *i -= 1;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("spanwatch-outbox-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn drain(ob: &mut Outbox) -> Vec<u64> {
        let mut v = Vec::new();
        while let Some(e) = ob.next_unsent().unwrap() {
            v.push(e.seq);
        }
        v
    }

    #[test]
    fn messages_survive_a_restart_until_acknowledged() {
        let d = dir("restart");
        let (mut ob, rec) = Outbox::open(&d, 1 << 20).unwrap();
        assert_eq!(rec, Recovered::default());
        for i in 0..10 {
            ob.append("event/alert", i % 2 == 0, format!("{{\"n\":{i}}}"))
                .unwrap();
        }
        assert_eq!(drain(&mut ob), (1..=10).collect::<Vec<_>>());
        ob.ack_through(4).unwrap();
        let epoch = ob.epoch();
        drop(ob);
        let (mut ob, rec) = Outbox::open(&d, 1 << 20).unwrap();
        assert_eq!(rec.pending, 6);
        assert_eq!(ob.epoch(), epoch, "event ids stay unique across restarts");
        let got: Vec<Entry> = std::iter::from_fn(|| ob.next_unsent().unwrap()).collect();
        assert_eq!(
            got.iter().map(|e| e.seq).collect::<Vec<_>>(),
            vec![5, 6, 7, 8, 9, 10]
        );
        assert_eq!(got[1].body, "{\"n\":5}");
        assert!(!got[1].retain && got[0].retain);
        assert_eq!(ob.append("x", false, "{}".into()).unwrap(), 11);
    }

    #[test]
    fn a_new_connection_sends_again_what_was_not_acknowledged() {
        let d = dir("rewind");
        let (mut ob, _) = Outbox::open(&d, 1 << 20).unwrap();
        for _ in 0..5 {
            ob.append("t", false, "{}".into()).unwrap();
        }
        assert_eq!(drain(&mut ob), vec![1, 2, 3, 4, 5]);
        ob.ack_through(2).unwrap();
        ob.rewind();
        assert_eq!(drain(&mut ob), vec![3, 4, 5]);
        assert_eq!(ob.pending(), 3);
        // Appended while reading: handed out next.
        ob.append("t", false, "{}".into()).unwrap();
        assert_eq!(drain(&mut ob), vec![6]);
    }

    #[test]
    fn segments_roll_and_acknowledged_ones_are_removed() {
        let d = dir("roll");
        // 4096-byte segments.
        let (mut ob, _) = Outbox::open(&d, 16384).unwrap();
        let body = "x".repeat(500);
        for _ in 0..20 {
            ob.append("event/modes", false, body.clone()).unwrap();
        }
        let segs = |d: &Path| {
            std::fs::read_dir(d)
                .unwrap()
                .filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .starts_with("seg-")
                })
                .count()
        };
        assert!(segs(&d) >= 3, "{} segments", segs(&d));
        assert_eq!(drain(&mut ob), (1..=20).collect::<Vec<_>>());
        ob.ack_through(20).unwrap();
        assert_eq!(segs(&d), 1, "the segment being written stays");
        assert_eq!(ob.pending(), 0);
        assert_eq!(ob.dropped, 0);
    }

    #[test]
    fn beyond_the_budget_the_oldest_messages_go_and_are_counted() {
        let d = dir("budget");
        let (mut ob, _) = Outbox::open(&d, 16384).unwrap();
        let body = "y".repeat(1000);
        for _ in 0..100 {
            ob.append("t", false, body.clone()).unwrap();
        }
        assert!(ob.bytes() <= 16384 + 4096, "{} bytes", ob.bytes());
        let left = drain(&mut ob);
        assert_eq!(left.len() as u64 + ob.dropped, 100);
        assert!(ob.dropped > 0);
        assert_eq!(*left.last().unwrap(), 100, "the newest are kept");
        assert!(left.windows(2).all(|w| w[1] == w[0] + 1));
    }

    #[test]
    fn a_torn_tail_is_cut_off_and_the_rest_kept() {
        let d = dir("torn");
        let (mut ob, _) = Outbox::open(&d, 1 << 20).unwrap();
        for i in 0..3 {
            ob.append("t", false, format!("{i}")).unwrap();
        }
        drop(ob);
        let seg = d.join(seg_name(1));
        let mut f = OpenOptions::new().append(true).open(&seg).unwrap();
        // Half a frame, as a crash mid-write leaves it.
        f.write_all(&[40, 0, 0, 0, 1, 2, 3, 4, b'{', b'"']).unwrap();
        drop(f);
        let (mut ob, rec) = Outbox::open(&d, 1 << 20).unwrap();
        assert_eq!(rec.cut_bytes, 10);
        assert_eq!(rec.pending, 3);
        assert_eq!(ob.append("t", false, "3".into()).unwrap(), 4);
        assert_eq!(drain(&mut ob), vec![1, 2, 3, 4]);
        // A flipped byte inside a frame ends the segment there.
        drop(ob);
        let mut bytes = std::fs::read(&seg).unwrap();
        let n = bytes.len();
        bytes[n - 3] ^= 0xff;
        std::fs::write(&seg, &bytes).unwrap();
        let (mut ob, rec) = Outbox::open(&d, 1 << 20).unwrap();
        assert!(rec.cut_bytes > 0);
        assert_eq!(drain(&mut ob), vec![1, 2, 3]);
    }

    #[test]
    fn a_fully_acknowledged_outbox_restarts_empty() {
        let d = dir("acked");
        let (mut ob, _) = Outbox::open(&d, 1 << 20).unwrap();
        for _ in 0..3 {
            ob.append("t", false, "{}".into()).unwrap();
        }
        ob.ack_through(3).unwrap();
        drop(ob);
        let (mut ob, rec) = Outbox::open(&d, 1 << 20).unwrap();
        assert_eq!(rec.pending, 0);
        assert_eq!(ob.next_unsent().unwrap(), None);
        assert_eq!(
            ob.append("t", false, "{}".into()).unwrap(),
            4,
            "sequence numbers never repeat"
        );
    }
}
