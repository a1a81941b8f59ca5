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

use super::writer::{Writer, WriterOptions};
use super::RecordError;
use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, Sensor, Trial};
use serde::Serialize;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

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

pub struct Rotating {
    opts: RotateOptions,
    campaign: CampaignInfo,
    sensors: Vec<Sensor>,
    cur: Option<Open>,
    files: Vec<PathBuf>,
    counter: u32,
    pruned: Vec<PathBuf>,
    prune_errors: Vec<RecordError>,
}

struct Open {
    w: Writer<BufWriter<File>>,
    path: PathBuf,
    opened: Instant,
    last_flush: Instant,
    /// File length at the last flush (what a reader can count on).
    flushed_len: u64,
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time (proleptic Gregorian, UTC).
pub fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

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
            files: Vec::new(),
            counter: 0,
            pruned: Vec::new(),
            prune_errors: Vec::new(),
        };
        r.prune_reporting();
        Ok(r)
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
                Ok(()) => self.pruned.push(p),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => {
                    first_err.get_or_insert(RecordError::Prune { path: p, source });
                }
            }
        }
        first_err.map_or(Ok(()), Err)
    }

    /// Retention never stops a recording: its errors wait here.
    fn prune_reporting(&mut self) {
        if let Err(e) = self.prune() {
            self.prune_errors.push(e);
        }
    }

    /// Files deleted by retention, and its errors, since the last call.
    pub fn take_pruned(&mut self) -> (Vec<PathBuf>, Vec<RecordError>) {
        (
            std::mem::take(&mut self.pruned),
            std::mem::take(&mut self.prune_errors),
        )
    }

    /// Every file opened so far, oldest first.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    pub fn current(&self) -> Option<&Path> {
        self.cur.as_ref().map(|o| o.path.as_path())
    }

    fn open(&mut self, now: Instant) -> Result<&mut Open, RecordError> {
        if self.cur.is_none() {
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
            let w = Writer::create(&path, &self.campaign, &self.sensors, &self.opts.writer)?;
            self.files.push(path.clone());
            self.cur = Some(Open {
                w,
                path,
                opened: now,
                last_flush: now,
                flushed_len: 0,
            });
        }
        Ok(self.cur.as_mut().expect("opened above"))
    }

    /// Closes the current file if it is too big or too old at `now`; the
    /// next write opens a new one. Returns whether it rotated.
    pub fn rotate_if_due(&mut self, now: Instant) -> Result<bool, RecordError> {
        let due = self.cur.as_ref().is_some_and(|o| {
            o.flushed_len >= self.opts.max_bytes
                || now.duration_since(o.opened) >= self.opts.max_age
        });
        if due {
            self.close()?;
            self.prune_reporting();
        }
        Ok(due)
    }

    fn close(&mut self) -> Result<(), RecordError> {
        if let Some(o) = self.cur.take() {
            o.w.finish()?;
        }
        Ok(())
    }

    pub fn write_block(&mut self, b: &AccelBlock, now: Instant) -> Result<(), RecordError> {
        self.rotate_if_due(now)?;
        self.open(now)?.w.write_block(b)?;
        self.flush_if_due(now)
    }

    pub fn write_trial(&mut self, t: &Trial, now: Instant) -> Result<(), RecordError> {
        self.open(now)?.w.write_trial(t)
    }

    pub fn write_json<T: Serialize + ?Sized>(
        &mut self,
        topic: &str,
        schema: &str,
        t_ns: u64,
        value: &T,
        now: Instant,
    ) -> Result<(), RecordError> {
        self.open(now)?.w.write_json(topic, schema, t_ns, value)
    }

    /// Closes the open chunk if `flush_every` has passed since the last one.
    pub fn flush_if_due(&mut self, now: Instant) -> Result<(), RecordError> {
        let every = self.opts.flush_every;
        if let Some(o) = self.cur.as_mut() {
            if now.duration_since(o.last_flush) >= every {
                o.w.flush()?;
                o.last_flush = now;
                o.flushed_len = std::fs::metadata(&o.path).map(|m| m.len()).unwrap_or(0);
            }
        }
        Ok(())
    }

    /// Writes the summary of the open file; returns all files written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordError> {
        self.close()?;
        Ok(std::mem::take(&mut self.files))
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
        let files = r.finish().unwrap();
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
        };
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        for k in 0..10 {
            // Blocks 0..5 at t0..t0+50 s, 6.. past the minute: two files.
            r.write_block(&block(k), t0 + Duration::from_secs(10 * k))
                .unwrap();
        }
        let files = r.finish().unwrap();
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
        };
        // At start: 30 kB of old files over a 25 kB cap, the oldest goes.
        let mut r = Rotating::new(opts, CampaignInfo::default(), vec![]).unwrap();
        let (gone, errors) = r.take_pruned();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(gone, vec![old[0].clone()]);
        let t0 = Instant::now();
        for k in 0..20 {
            r.write_block(&block(k), t0).unwrap();
            // Never the file being written.
            assert!(r.current().unwrap().exists());
        }
        let (gone, _) = r.take_pruned();
        assert!(gone.contains(&old[1]) && gone.contains(&old[2]), "{gone:?}");
        let files = r.finish().unwrap();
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
}
