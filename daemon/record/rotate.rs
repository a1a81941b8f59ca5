//! The daemon's recorder: format v1 files in a directory, rotated by size
//! and age, chunks closed at least every `flush_every` so that a killed
//! process leaves a file readable up to its last seconds. `finish` writes
//! the summary of the open file (SIGTERM).
//!
//! Files are named `spanwatch-YYYYMMDDTHHMMSSZ-NNNN.mcap` (UTC wall time at
//! opening, and a counter so that two files opened in one second differ).
//!
//! Retention: at start and after every rotation the oldest finished files of
//! that name in the directory are deleted while they total more than
//! `keep_bytes` or are older than `keep_age` (by modification time, i.e. the
//! end of their data). The open file is never deleted, nor any file not
//! named by the recorder. A failed deletion is reported and retried at the
//! next rotation; it never stops the recording.
//!
//! Storage failures (a full disk, a directory that became read-only, an I/O
//! error) never stop the caller and never leave a file that does not read:
//! at the first failed write the open file is closed where its last flush
//! ended (the writer is gated so that nothing, not even the summary the
//! `mcap` crate writes on drop, lands after the hole, and the file is
//! truncated back to that flush; a file with no flushed data is removed),
//! the blocks since that flush are counted lost, and the recorder is
//! `Failed`: what arrives is counted lost until a retry, with back-off
//! from 1 s doubling to 60 s, opens a new file and flushes its head. Blocks
//! count as recorded only once a flush has put them in a file.
//! [`Rotating::take_events`] says what happened (opened, failed, resumed,
//! pruned) for the daemon's log, faults and counters.

use super::writer::{Writer, WriterOptions};
use super::RecordError;
use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, Sensor, Trial};
use serde::Serialize;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Where a recorder file's bytes go.
pub trait WriteSeek: Write + Seek + Send {}
impl<T: Write + Seek + Send> WriteSeek for T {}

/// Creates (truncates) the file at a path. The default is `File::create`;
/// tests put a byte budget in front of it to play a disk that fills.
#[derive(Clone)]
pub struct Storage(pub Arc<CreateFn>);

/// Creates (truncates) the file at a path.
pub type CreateFn = dyn Fn(&Path) -> io::Result<Box<dyn WriteSeek>> + Send + Sync;

impl Default for Storage {
    fn default() -> Self {
        Storage(Arc::new(|p: &Path| {
            Ok(Box::new(std::fs::File::create(p)?) as Box<dyn WriteSeek>)
        }))
    }
}

impl std::fmt::Debug for Storage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Storage")
    }
}

#[derive(Debug, Clone)]
pub struct RotateOptions {
    pub dir: PathBuf,
    pub max_bytes: u64,
    pub max_age: Duration,
    pub flush_every: Duration,
    pub writer: WriterOptions,
    /// Retention by total size of the recorder's files; None = keep all.
    pub keep_bytes: Option<u64>,
    /// Retention by age; None = keep all.
    pub keep_age: Option<Duration>,
    pub storage: Storage,
}

/// One recorder file as retention sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Kept {
    pub path: PathBuf,
    pub bytes: u64,
    pub age: Duration,
}

/// Which of `files` (finished recorder files, any order) retention deletes:
/// oldest first (by name: the UTC stamp), every one older than `keep_age`,
/// then more while the rest total over `keep_bytes`.
pub fn to_prune(
    files: &[Kept],
    keep_bytes: Option<u64>,
    keep_age: Option<Duration>,
) -> Vec<PathBuf> {
    let mut f: Vec<&Kept> = files.iter().collect();
    f.sort_by(|a, b| a.path.file_name().cmp(&b.path.file_name()));
    let mut total: u64 = f.iter().map(|k| k.bytes).sum();
    let mut out = Vec::new();
    for k in f {
        let too_old = keep_age.is_some_and(|a| k.age > a);
        let too_big = keep_bytes.is_some_and(|b| total > b);
        if !(too_old || too_big) {
            break;
        }
        total -= k.bytes;
        out.push(k.path.clone());
    }
    out
}

fn is_recorder_file(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("spanwatch-") && n.ends_with(".mcap"))
}

/// What the recorder did, for the daemon's log, faults and counters.
#[derive(Debug, Clone, PartialEq)]
pub enum RecorderEvent {
    Opened(PathBuf),
    /// Recording stopped: `lost_blocks` since the last flush were lost.
    Failed {
        path: Option<PathBuf>,
        error: String,
        lost_blocks: u64,
    },
    /// A retry failed; the next is in `next_in`.
    RetryFailed {
        error: String,
        next_in: Duration,
    },
    /// Recording goes on in `path` after `down_s` seconds and `lost_blocks`
    /// blocks not recorded.
    Resumed {
        path: PathBuf,
        down_s: f64,
        lost_blocks: u64,
    },
    Pruned(PathBuf),
    PruneFailed(String),
}

/// Blocks as the recorder accounts for them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// In a file, up to a flush.
    pub recorded_blocks: u64,
    /// Written since the last flush, not yet safe.
    pub pending_blocks: u64,
    /// Lost to a storage failure (unflushed when it struck, or arriving
    /// while recording was down).
    pub lost_blocks: u64,
}

#[derive(Debug, Clone)]
struct Down {
    error: String,
    since: Instant,
    retry_at: Instant,
    backoff: Duration,
    lost_at_fail: u64,
}

const FIRST_RETRY: Duration = Duration::from_secs(1);
const MAX_RETRY: Duration = Duration::from_secs(60);

/// After the first error, every write, flush and seek fails without touching
/// the file: later chunks must not land after a hole, and the summary the
/// `mcap` crate writes when its writer is dropped must not either.
struct Gate {
    inner: Box<dyn WriteSeek>,
    failed: bool,
}

impl Gate {
    fn check<T>(&mut self, r: io::Result<T>) -> io::Result<T> {
        if r.is_err() {
            self.failed = true;
        }
        r
    }
    fn closed(&self) -> io::Result<()> {
        if self.failed {
            Err(io::Error::other(
                "recorder file closed after an earlier error",
            ))
        } else {
            Ok(())
        }
    }
}

impl Write for Gate {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.closed()?;
        let r = self.inner.write(buf);
        self.check(r)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.closed()?;
        let r = self.inner.flush();
        self.check(r)
    }
}

impl Seek for Gate {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.closed()?;
        let r = self.inner.seek(pos);
        self.check(r)
    }
}

pub struct Rotating {
    opts: RotateOptions,
    campaign: CampaignInfo,
    sensors: Vec<Sensor>,
    cur: Option<Open>,
    down: Option<Down>,
    files: Vec<PathBuf>,
    counter: u32,
    events: Vec<RecorderEvent>,
    stats: RecorderStats,
}

struct Open {
    w: Writer<BufWriter<Gate>>,
    path: PathBuf,
    opened: Instant,
    last_flush: Instant,
    /// File length at the last flush (what a reader can count on).
    flushed_len: u64,
}

/// Whether `e` is the storage failing (as opposed to a message refused).
fn is_storage(e: &RecordError) -> bool {
    matches!(e, RecordError::Io(_) | RecordError::Mcap(_))
}

pub use crate::utc::utc_stamp;

impl Rotating {
    /// Creates the directory; the first file is opened on the first write.
    pub fn new(
        opts: RotateOptions,
        campaign: CampaignInfo,
        sensors: Vec<Sensor>,
    ) -> Result<Rotating, RecordError> {
        std::fs::create_dir_all(&opts.dir)?;
        let mut r = Rotating {
            opts,
            campaign,
            sensors,
            cur: None,
            down: None,
            files: Vec::new(),
            counter: 0,
            events: Vec::new(),
            stats: RecorderStats::default(),
        };
        r.prune_reporting();
        Ok(r)
    }

    /// New rotation, flush and retention settings (a configuration reload);
    /// the directory and the open file stay.
    pub fn set_options(&mut self, mut opts: RotateOptions) {
        opts.dir = self.opts.dir.clone();
        opts.storage = self.opts.storage.clone();
        self.opts = opts;
    }

    /// Applies retention to the directory now (see the module doc).
    pub fn prune(&mut self) -> Result<(), RecordError> {
        if self.opts.keep_bytes.is_none() && self.opts.keep_age.is_none() {
            return Ok(());
        }
        let now = SystemTime::now();
        let mut kept = Vec::new();
        for e in std::fs::read_dir(&self.opts.dir)? {
            let path = e?.path();
            if !is_recorder_file(&path) || Some(path.as_path()) == self.current() {
                continue;
            }
            let Ok(m) = std::fs::metadata(&path) else {
                continue; // gone meanwhile
            };
            let age = m
                .modified()
                .ok()
                .and_then(|t| now.duration_since(t).ok())
                .unwrap_or(Duration::ZERO);
            kept.push(Kept {
                path,
                bytes: m.len(),
                age,
            });
        }
        let mut first_err = None;
        for p in to_prune(&kept, self.opts.keep_bytes, self.opts.keep_age) {
            match std::fs::remove_file(&p) {
                Ok(()) => self.events.push(RecorderEvent::Pruned(p)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => {
                    first_err.get_or_insert(RecordError::Prune { path: p, source });
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    }

    /// Retention never stops a recording: its errors become events.
    fn prune_reporting(&mut self) {
        if let Err(e) = self.prune() {
            self.events.push(RecorderEvent::PruneFailed(e.to_string()));
        }
    }

    /// What happened since the last call.
    pub fn take_events(&mut self) -> Vec<RecorderEvent> {
        std::mem::take(&mut self.events)
    }

    pub fn stats(&self) -> RecorderStats {
        self.stats
    }

    /// The storage error recording is down with, and since when.
    pub fn down(&self) -> Option<(&str, Instant)> {
        self.down.as_ref().map(|d| (d.error.as_str(), d.since))
    }

    /// Every file opened so far, oldest first.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    pub fn current(&self) -> Option<&Path> {
        self.cur.as_ref().map(|o| o.path.as_path())
    }

    fn create(&mut self, now: Instant) -> Result<(), (Option<PathBuf>, RecordError)> {
        let secs = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        let path = self.opts.dir.join(format!(
            "spanwatch-{}-{:04}.mcap",
            utc_stamp(secs),
            self.counter
        ));
        self.counter = self.counter.wrapping_add(1);
        let inner = (self.opts.storage.0)(&path).map_err(|e| (None, e.into()))?;
        let gate = Gate {
            inner,
            failed: false,
        };
        let opened = Writer::new(
            BufWriter::with_capacity(1 << 16, gate),
            &self.campaign,
            &self.sensors,
            &self.opts.writer,
        )
        .and_then(|mut w| {
            // The head on disk now: a directory that takes files but no
            // bytes (full) fails here, not at the first block.
            w.flush()?;
            Ok(w)
        });
        match opened {
            Ok(w) => {
                let flushed_len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
                self.files.push(path.clone());
                self.events.push(RecorderEvent::Opened(path.clone()));
                self.cur = Some(Open {
                    w,
                    path,
                    opened: now,
                    last_flush: now,
                    flushed_len,
                });
                Ok(())
            }
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                Err((Some(path), e))
            }
        }
    }

    /// The open file, opening one (or retrying after a failure when due).
    /// `None`: recording is down.
    fn open(&mut self, now: Instant) -> Option<&mut Open> {
        if self.cur.is_none() {
            if let Some(d) = &self.down {
                if now < d.retry_at {
                    return None;
                }
            }
            match self.create(now) {
                Ok(()) => {
                    if let Some(d) = self.down.take() {
                        let path = self.current().map(Path::to_path_buf).unwrap_or_default();
                        self.events.push(RecorderEvent::Resumed {
                            path,
                            down_s: now.saturating_duration_since(d.since).as_secs_f64(),
                            lost_blocks: self.stats.lost_blocks - d.lost_at_fail,
                        });
                    }
                }
                Err((path, e)) => {
                    self.down_with(path, e, now);
                    return None;
                }
            }
        }
        self.cur.as_mut()
    }

    /// Records a storage failure: closes the open file at its last flush.
    fn down_with(&mut self, path: Option<PathBuf>, e: RecordError, now: Instant) {
        let lost = self.stats.pending_blocks;
        self.stats.lost_blocks += lost;
        self.stats.pending_blocks = 0;
        let path = match self.cur.take() {
            Some(o) => {
                let Open {
                    w,
                    path,
                    flushed_len,
                    ..
                } = o;
                drop(w);
                cut_back(&path, flushed_len);
                Some(path)
            }
            None => path,
        };
        let error = e.to_string();
        match &mut self.down {
            Some(d) => {
                d.backoff = (d.backoff * 2).min(MAX_RETRY);
                d.retry_at = now + d.backoff;
                d.error = error.clone();
                self.events.push(RecorderEvent::RetryFailed {
                    error,
                    next_in: d.backoff,
                });
            }
            None => {
                self.down = Some(Down {
                    error: error.clone(),
                    since: now,
                    retry_at: now + FIRST_RETRY,
                    backoff: FIRST_RETRY,
                    lost_at_fail: self.stats.lost_blocks - lost,
                });
                self.events.push(RecorderEvent::Failed {
                    path,
                    error,
                    lost_blocks: lost,
                });
            }
        }
    }

    /// Runs `f` on the open file; a storage error takes recording down, a
    /// refused message is returned.
    fn with_open(
        &mut self,
        now: Instant,
        f: impl FnOnce(&mut Open) -> Result<(), RecordError>,
    ) -> Result<bool, RecordError> {
        let Some(o) = self.open(now) else {
            return Ok(false);
        };
        match f(o) {
            Ok(()) => Ok(true),
            Err(e) if is_storage(&e) => {
                self.down_with(None, e, now);
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }

    /// Closes the current file if it is too big or too old at `now`; the
    /// next write opens a new one. Returns whether it rotated.
    pub fn rotate_if_due(&mut self, now: Instant) -> bool {
        let due = self.cur.as_ref().is_some_and(|o| {
            o.flushed_len >= self.opts.max_bytes
                || now.duration_since(o.opened) >= self.opts.max_age
        });
        if due {
            self.close(now);
            self.prune_reporting();
        }
        due
    }

    fn close(&mut self, now: Instant) {
        if let Some(mut o) = self.cur.take() {
            let flushed = o.w.flush().and_then(|_| o.w.finish());
            match flushed {
                Ok(_) => {
                    self.stats.recorded_blocks += self.stats.pending_blocks;
                    self.stats.pending_blocks = 0;
                }
                Err(e) => {
                    // `finish` consumed the writer; cut the file back.
                    cut_back(&o.path, o.flushed_len);
                    let path = o.path.clone();
                    self.down_with(Some(path), e, now);
                }
            }
        }
    }

    /// Writes one block; false when it was not written (recording down:
    /// counted lost). An error is a block the writer refuses.
    pub fn write_block(&mut self, b: &AccelBlock, now: Instant) -> Result<bool, RecordError> {
        self.rotate_if_due(now);
        let wrote = self.with_open(now, |o| o.w.write_block(b))?;
        if wrote {
            self.stats.pending_blocks += 1;
            self.flush_if_due(now);
        } else {
            self.stats.lost_blocks += 1;
        }
        Ok(wrote)
    }

    pub fn write_trial(&mut self, t: &Trial, now: Instant) -> Result<bool, RecordError> {
        self.with_open(now, |o| o.w.write_trial(t))
    }

    pub fn write_json<T: Serialize + ?Sized>(
        &mut self,
        topic: &str,
        schema: &str,
        t_ns: u64,
        value: &T,
        now: Instant,
    ) -> Result<bool, RecordError> {
        self.with_open(now, |o| o.w.write_json(topic, schema, t_ns, value))
    }

    /// Closes the open chunk if `flush_every` has passed since the last one;
    /// while recording is down, retries when due.
    pub fn flush_if_due(&mut self, now: Instant) {
        let every = self.opts.flush_every;
        if self.cur.is_none() {
            if self.down.as_ref().is_some_and(|d| now >= d.retry_at) {
                let _ = self.open(now);
            }
            return;
        }
        let due = self
            .cur
            .as_ref()
            .is_some_and(|o| now.duration_since(o.last_flush) >= every);
        if !due {
            return;
        }
        let r = self.with_open(now, |o| {
            o.w.flush()?;
            o.last_flush = now;
            o.flushed_len = std::fs::metadata(&o.path).map(|m| m.len()).unwrap_or(0);
            Ok(())
        });
        if let Ok(true) = r {
            self.stats.recorded_blocks += self.stats.pending_blocks;
            self.stats.pending_blocks = 0;
        }
    }

    /// Writes the summary of the open file; returns all files written (a
    /// failure to finish the last one is an event, like any other).
    pub fn finish(&mut self) -> (Vec<PathBuf>, Vec<RecorderEvent>) {
        self.close(Instant::now());
        let files = std::mem::take(&mut self.files)
            .into_iter()
            .filter(|p| p.exists())
            .collect();
        (files, self.take_events())
    }
}

/// Truncates a file whose writing failed back to `len`, its last flush (a
/// chunk boundary: it reads to there), or removes it when nothing was
/// flushed. Best effort: on a read-only file system neither is possible,
/// and the file then ends in a partial chunk, which the reader reports and
/// reads up to.
fn cut_back(path: &Path, len: u64) {
    if len == 0 {
        let _ = std::fs::remove_file(path);
        return;
    }
    if let Ok(f) = std::fs::OpenOptions::new().write(true).open(path) {
        let _ = f.set_len(len);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::reader::{Damage, Item, Reader};
    use std::sync::Arc;

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(1_767_225_600), "20260101T000000Z");
        // 2024-02-29T12:34:56Z, a leap day.
        assert_eq!(utc_stamp(1_709_210_096), "20240229T123456Z");
    }

    fn block(k: u64) -> AccelBlock {
        AccelBlock {
            first_sample_ns: 1_000_000_000 + k * 50_000_000,
            seq: k,
            sample_rate_hz: 5120.0,
            channels: Arc::from(vec!["A11".to_string(), "A12".to_string()]),
            data: (0..512).map(|i| (i as f32) * 1e-3 + k as f32).collect(),
        }
    }

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("spanwatch-rotate-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn read_seqs(p: &Path) -> (Vec<u64>, Option<Damage>, usize) {
        let mut seqs = Vec::new();
        let mut damage = None;
        let mut json = 0;
        for it in Reader::open(p).unwrap() {
            match it {
                Item::Accel(b) => seqs.push(b.seq),
                Item::Damage { reason, .. } => damage = Some(reason),
                Item::Other { .. } => json += 1,
                _ => {}
            }
        }
        (seqs, damage, json)
    }

    #[test]
    fn rotates_by_size_and_age_and_loses_no_block() {
        let opts = RotateOptions {
            dir: dir("size"),
            max_bytes: 20_000,
            max_age: Duration::from_secs(3600),
            flush_every: Duration::ZERO,
            writer: WriterOptions::default(),
            keep_bytes: None,
            keep_age: None,
            storage: Storage::default(),
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        let t0 = Instant::now();
        for k in 0..30 {
            r.write_block(&block(k), t0).unwrap();
            r.write_json(
                "/spanwatch/rms",
                "spanwatch.Rms",
                k,
                &serde_json::json!({"k": k}),
                t0,
            )
            .unwrap();
        }
        let (files, _) = r.finish();
        // Each block is ~2 KiB + overhead: several files of ~20 kB.
        assert!(files.len() >= 3, "{files:?}");
        let mut all = Vec::new();
        for f in &files {
            let (s, d, json) = read_seqs(f);
            assert_eq!(d, None, "{f:?}");
            assert_eq!(json, s.len());
            all.extend(s);
        }
        assert_eq!(all, (0..30).collect::<Vec<_>>());

        let opts = RotateOptions {
            dir: dir("age"),
            max_bytes: u64::MAX,
            max_age: Duration::from_secs(60),
            flush_every: Duration::from_secs(1),
            writer: WriterOptions::default(),
            keep_bytes: None,
            keep_age: None,
            storage: Storage::default(),
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        for k in 0..10 {
            // Blocks 0..5 at t0..t0+50 s, 6.. past the minute: two files.
            r.write_block(&block(k), t0 + Duration::from_secs(10 * k))
                .unwrap();
        }
        let (files, _) = r.finish();
        assert_eq!(files.len(), 2);
        assert_eq!(read_seqs(&files[0]).0, (0..6).collect::<Vec<_>>());
        assert_eq!(read_seqs(&files[1]).0, (6..10).collect::<Vec<_>>());
    }

    fn kept(name: &str, bytes: u64, age_s: u64) -> Kept {
        Kept {
            path: PathBuf::from(name),
            bytes,
            age: Duration::from_secs(age_s),
        }
    }

    #[test]
    fn retention_deletes_the_oldest_until_size_and_age_hold() {
        // Given out of order: the name's UTC stamp says which is oldest.
        let f = [
            kept("spanwatch-20261203T000000Z-0000.mcap", 30, 10),
            kept("spanwatch-20261201T000000Z-0000.mcap", 30, 300),
            kept("spanwatch-20261202T000000Z-0001.mcap", 30, 200),
            kept("spanwatch-20261202T000000Z-0000.mcap", 30, 200),
        ];
        let names = |v: Vec<PathBuf>| -> Vec<String> {
            v.iter()
                .map(|p| {
                    p.display().to_string()[16..18].to_string() + &p.display().to_string()[26..31]
                })
                .collect()
        };
        assert!(to_prune(&f, None, None).is_empty());
        assert!(to_prune(&f, Some(120), None).is_empty());
        assert_eq!(names(to_prune(&f, Some(100), None)), ["01-0000"]);
        assert_eq!(names(to_prune(&f, Some(60), None)), ["01-0000", "02-0000"]);
        assert_eq!(
            names(to_prune(&f, None, Some(Duration::from_secs(250)))),
            ["01-0000"]
        );
        // Both: age removes one, size another.
        assert_eq!(
            names(to_prune(&f, Some(70), Some(Duration::from_secs(250)))).len(),
            2
        );
        // A cap at exactly the rest keeps it; one byte less takes one more.
        assert_eq!(to_prune(&f, Some(59), None).len(), 3);
        // A cap below any single file: all go.
        assert_eq!(to_prune(&f, Some(0), None).len(), 4);
    }

    #[test]
    fn retention_on_disk_spares_the_open_file_and_foreign_files() {
        let d = dir("retain");
        std::fs::create_dir_all(&d).unwrap();
        let old: Vec<PathBuf> = (0..3)
            .map(|k| d.join(format!("spanwatch-2020010{}T000000Z-0000.mcap", k + 1)))
            .collect();
        for p in &old {
            std::fs::write(p, vec![0u8; 10_000]).unwrap();
        }
        let foreign = d.join("operator-notes.mcap");
        std::fs::write(&foreign, vec![0u8; 50_000]).unwrap();
        let opts = RotateOptions {
            dir: d.clone(),
            max_bytes: 5_000,
            max_age: Duration::from_secs(3600),
            flush_every: Duration::ZERO,
            writer: WriterOptions::default(),
            keep_bytes: Some(25_000),
            keep_age: None,
            storage: Storage::default(),
        };
        // At start: 30 kB of old files over a 25 kB cap, the oldest goes.
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        assert_eq!(r.take_events(), vec![RecorderEvent::Pruned(old[0].clone())]);
        let t0 = Instant::now();
        for k in 0..20 {
            r.write_block(&block(k), t0).unwrap();
            // Never the file being written.
            assert!(r.current().unwrap().exists());
        }
        let gone: Vec<PathBuf> = r
            .take_events()
            .into_iter()
            .filter_map(|e| match e {
                RecorderEvent::Pruned(p) => Some(p),
                _ => None,
            })
            .collect();
        assert!(gone.contains(&old[1]) && gone.contains(&old[2]), "{gone:?}");
        let (files, _) = r.finish();
        assert!(
            foreign.exists(),
            "a file the recorder did not name is never deleted"
        );
        // What is left of the recorder's files fits the cap, plus the newest
        // (open until the end) file, and holds the latest blocks contiguously.
        let left: Vec<&PathBuf> = files.iter().filter(|p| p.exists()).collect();
        let total: u64 = left
            .iter()
            .map(|p| std::fs::metadata(p).unwrap().len())
            .sum();
        let newest = std::fs::metadata(files.last().unwrap()).unwrap().len();
        assert!(total <= 25_000 + newest, "{total}");
        let seqs: Vec<u64> = left.iter().flat_map(|p| read_seqs(p).0).collect();
        assert_eq!(seqs.last(), Some(&19));
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    }

    #[test]
    fn an_unfinished_file_reads_up_to_its_last_flush() {
        let opts = RotateOptions {
            dir: dir("kill"),
            max_bytes: u64::MAX,
            max_age: Duration::from_secs(3600),
            flush_every: Duration::from_secs(1),
            writer: WriterOptions::default(),
            keep_bytes: None,
            keep_age: None,
            storage: Storage::default(),
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        let t0 = Instant::now();
        for k in 0..20 {
            // One block per 100 ms of wall time: flushes after blocks 10, 20...
            r.write_block(&block(k), t0 + Duration::from_millis(100 * k))
                .unwrap();
        }
        let path = r.current().unwrap().to_path_buf();
        // A killed process: nothing more is written, no summary.
        std::mem::forget(r);
        let (seqs, damage, _) = read_seqs(&path);
        assert_eq!(seqs, (0..11).collect::<Vec<_>>());
        assert!(damage.is_some());
    }

    /// A file behind a shared byte budget: a disk that fills (ENOSPC once the
    /// budget is spent, after a partial write) and gets space back.
    fn budget_storage(left: Arc<std::sync::atomic::AtomicI64>) -> Storage {
        struct Budget {
            f: std::fs::File,
            left: Arc<std::sync::atomic::AtomicI64>,
        }
        impl Write for Budget {
            fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
                use std::sync::atomic::Ordering::SeqCst;
                let room = self.left.load(SeqCst).max(0) as usize;
                if room == 0 {
                    return Err(io::Error::from_raw_os_error(libc::ENOSPC));
                }
                let n = self.f.write(&buf[..buf.len().min(room)])?;
                self.left.fetch_sub(n as i64, SeqCst);
                Ok(n)
            }
            fn flush(&mut self) -> io::Result<()> {
                self.f.flush()
            }
        }
        impl Seek for Budget {
            fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
                self.f.seek(pos)
            }
        }
        Storage(Arc::new(move |p: &Path| {
            Ok(Box::new(Budget {
                f: std::fs::File::create(p)?,
                left: left.clone(),
            }) as Box<dyn WriteSeek>)
        }))
    }

    #[test]
    fn a_full_disk_loses_only_what_was_unflushed_and_recording_resumes() {
        use std::sync::atomic::{AtomicI64, Ordering::SeqCst};
        let left = Arc::new(AtomicI64::new(40_000));
        let opts = RotateOptions {
            dir: dir("full"),
            max_bytes: u64::MAX,
            max_age: Duration::from_secs(3600),
            flush_every: Duration::from_millis(250),
            writer: WriterOptions::default(),
            keep_bytes: None,
            keep_age: None,
            storage: budget_storage(left.clone()),
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        let t0 = Instant::now();
        let at = |k: u64| t0 + Duration::from_millis(100 * k);
        let mut written = Vec::new();
        let mut events = Vec::new();
        for k in 0..60 {
            if k == 40 {
                // Space comes back (an operator cleaned up).
                left.store(i64::MAX / 2, SeqCst);
            }
            if r.write_block(&block(k), at(k)).unwrap() {
                written.push(k);
            }
            events.extend(r.take_events());
        }
        let st = r.stats();
        let (files, last) = r.finish();
        events.extend(last);
        let failed = events
            .iter()
            .position(|e| matches!(e, RecorderEvent::Failed { .. }))
            .expect("the full disk is reported");
        // In the operator's words, not the mcap crate's wrapper's.
        let RecorderEvent::Failed { error, .. } = &events[failed] else {
            unreachable!()
        };
        assert!(error.contains("No space left on device"), "{error}");
        let resumed = events
            .iter()
            .position(|e| matches!(e, RecorderEvent::Resumed { .. }))
            .expect("recording resumes once space is back");
        assert!(failed < resumed, "{events:?}");
        assert_eq!(files.len(), 2, "{files:?}: the failed file, then a new one");
        // Every block a file holds is one the recorder counted as recorded,
        // each file reads without a hole, and recorded + lost = all.
        let mut read = Vec::new();
        for f in &files {
            let (seqs, _damage, _) = read_seqs(f);
            assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{f:?}: {seqs:?}");
            read.extend(seqs);
        }
        let st_final = st.recorded_blocks + st.pending_blocks;
        assert_eq!(read.len() as u64, st_final, "{st:?}");
        assert_eq!(st_final + st.lost_blocks, 60, "{st:?}");
        assert!(st.lost_blocks > 0 && st.lost_blocks < 40, "{st:?}");
        // The second file starts after the outage and runs to the end.
        let (second, damage, _) = read_seqs(&files[1]);
        assert_eq!(damage, None);
        assert_eq!(second.last(), Some(&59));
        assert!(second[0] >= 40);
    }

    #[test]
    fn a_directory_that_refuses_files_is_retried_with_back_off() {
        let refuse = Storage(Arc::new(|_: &Path| -> io::Result<Box<dyn WriteSeek>> {
            Err(io::Error::from_raw_os_error(libc::EROFS))
        }));
        let opts = RotateOptions {
            dir: dir("ro"),
            max_bytes: u64::MAX,
            max_age: Duration::from_secs(3600),
            flush_every: Duration::from_secs(1),
            writer: WriterOptions::default(),
            keep_bytes: None,
            keep_age: None,
            storage: refuse,
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        let t0 = Instant::now();
        let mut tries = 0;
        // 200 s of blocks at 10 per second: retries at 1, 2, 4, ... 60 s.
        for k in 0..2000 {
            assert!(!r
                .write_block(&block(k), t0 + Duration::from_millis(100 * k))
                .unwrap());
            for e in r.take_events() {
                match e {
                    RecorderEvent::Failed { error, .. }
                    | RecorderEvent::RetryFailed { error, .. } => {
                        assert!(error.contains("Read-only"), "{error}");
                        tries += 1;
                    }
                    other => panic!("{other:?}"),
                }
            }
        }
        // 0, 1, 3, 7, 15, 31, 63, 123, 183 s: 9 attempts, not 2000.
        assert_eq!(tries, 9);
        assert_eq!(r.stats().lost_blocks, 2000);
        assert!(r.down().is_some());
    }
}
