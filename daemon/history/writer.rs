//! The daemon's one writer of the history file: a thread behind a bounded
//! queue. Senders never wait (a full queue drops the entry and counts it),
//! so a slow disk or a long checkpoint never holds up the pipeline; the
//! writer commits what has queued up in one transaction, at least every
//! [`COMMIT_EVERY`].

use super::store::{AlertRow, BaselineRow, CrossingRow, EnvRow, OmaEntry, Store};
use super::HistoryError;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

/// Longest an entry waits in the writer before its transaction commits.
pub const COMMIT_EVERY: Duration = Duration::from_millis(500);
/// Most entries in one transaction.
const BATCH: usize = 1024;
/// Retention runs once per this much data time.
const PRUNE_EVERY_NS: u64 = 3_600_000_000_000;

#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    Oma(OmaEntry),
    Environment(EnvRow),
    Crossing(CrossingRow),
    Alert(AlertRow),
    Baseline(BaselineRow),
    /// Time in each comfort class since the last such entry.
    ClassTime(crate::comfort::ClassDays),
}

impl Entry {
    fn t_ns(&self) -> u64 {
        match self {
            Entry::Oma(e) => e.t_ns,
            Entry::Environment(e) => e.t_ns,
            Entry::Crossing(e) => e.t_ns,
            Entry::Alert(e) => e.t_ns,
            Entry::Baseline(_) | Entry::ClassTime(_) => 0,
        }
    }
}

/// What the writer did, for `/status` and `/metrics`.
#[derive(Debug, Default)]
pub struct WriterStats {
    pub written: AtomicU64,
    /// Entries dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Entries lost because their transaction failed (disk full, I/O error).
    pub failed: AtomicU64,
    pub pruned: AtomicU64,
}

/// The sending side; clones share the queue and the counters.
#[derive(Clone)]
pub struct HistoryTx {
    tx: SyncSender<Entry>,
    stats: Arc<WriterStats>,
}

impl HistoryTx {
    /// Queues `e`; false (and counted) when the queue is full or closed.
    pub fn send(&self, e: Entry) -> bool {
        match self.tx.try_send(e) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    pub fn stats(&self) -> &Arc<WriterStats> {
        &self.stats
    }
}

/// A queue of `capacity` entries and the writer loop that drains it into
/// `store` until every sender is gone. `keep_ns`: retention (data time);
/// `report` hears of every failed transaction (the caller rate-limits).
pub fn channel(capacity: usize) -> (HistoryTx, Receiver<Entry>) {
    let (tx, rx) = sync_channel(capacity);
    (
        HistoryTx {
            tx,
            stats: Arc::default(),
        },
        rx,
    )
}

pub fn run(
    mut store: Store,
    rx: Receiver<Entry>,
    stats: Arc<WriterStats>,
    keep_ns: Option<u64>,
    mut report: impl FnMut(&HistoryError),
) -> Store {
    let mut batch = Vec::with_capacity(BATCH);
    let mut latest_ns = 0u64;
    let mut pruned_at = 0u64;
    loop {
        let first = match rx.recv_timeout(COMMIT_EVERY) {
            Ok(e) => e,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        batch.push(first);
        while batch.len() < BATCH {
            match rx.try_recv() {
                Ok(e) => batch.push(e),
                Err(_) => break,
            }
        }
        latest_ns = batch.iter().map(Entry::t_ns).fold(latest_ns, u64::max);
        let n = batch.len() as u64;
        match store.write(|b| {
            for e in &batch {
                match e {
                    Entry::Oma(e) => b.oma(e)?,
                    Entry::Environment(e) => b.environment(e)?,
                    Entry::Crossing(e) => b.crossing(e)?,
                    Entry::Alert(e) => b.alert(e)?,
                    Entry::Baseline(e) => b.baseline(e)?,
                    Entry::ClassTime(e) => b.class_time(e)?,
                }
            }
            Ok(())
        }) {
            Ok(()) => {
                stats.written.fetch_add(n, Ordering::Relaxed);
            }
            Err(e) => {
                stats.failed.fetch_add(n, Ordering::Relaxed);
                report(&e);
            }
        }
        batch.clear();
        if let Some(keep) = keep_ns {
            if latest_ns >= pruned_at + PRUNE_EVERY_NS && latest_ns > keep {
                pruned_at = latest_ns;
                match store.prune(latest_ns - keep) {
                    Ok(k) => {
                        stats.pruned.fetch_add(k as u64, Ordering::Relaxed);
                    }
                    Err(e) => report(&e),
                }
            }
        }
    }
    store
}

#[cfg(test)]
mod tests {
    use super::super::store::{ModeEntry, Range};
    use super::*;

    fn path(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!(
            "spanwatch-history-writer-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d.join("h.sqlite")
    }

    fn oma(t_ns: u64, f: f64) -> Entry {
        Entry::Oma(OmaEntry {
            t_ns,
            window_s: 300.0,
            channels: 6,
            air_c: Some(12.5),
            environment: serde_json::json!([{"sensor": "air", "temperature_c": 12.5}]),
            modes: vec![ModeEntry {
                track: 0,
                mode: Some(0),
                frequency_hz: f,
                damping_ratio: 0.014,
                frequency_std_hz: Some(0.01),
                damping_std: None,
                mac_reference: Some(0.99),
                shape: vec![("a1".into(), 1.0), ("a2".into(), -0.5)],
                baseline_state: Some("training".into()),
                expected_hz: None,
                structure_c: Some(f64::NAN),
                residual_rel: None,
                shift_rel: None,
                ewma_rel: None,
                limit_rel: None,
                alert: false,
            }],
        })
    }

    #[test]
    fn what_is_sent_reads_back_and_retention_drops_the_old() {
        let p = path("roundtrip");
        let store = Store::open(&p).unwrap();
        let (tx, rx) = channel(64);
        let stats = tx.stats().clone();
        let hour = 3_600_000_000_000u64;
        let w = {
            let stats = stats.clone();
            std::thread::spawn(move || run(store, rx, stats, Some(2 * hour), |e| panic!("{e}")))
        };
        for k in 0..5u64 {
            assert!(tx.send(oma(k * hour, 7.6 + k as f64 * 0.01)));
            assert!(tx.send(Entry::Alert(AlertRow {
                t_ns: k * hour + 1,
                kind: "modal_shift".into(),
                subkind: "frequency".into(),
                channel: None,
                message: format!("alert {k}"),
                detail: serde_json::json!({"k": k}),
            })));
        }
        drop(tx);
        let store = w.join().unwrap();
        assert_eq!(stats.written.load(Ordering::Relaxed), 10);
        let h = store.read(Range::default()).unwrap();
        // Pruned at data time >= 2 h... the last prune kept what is younger than 2 h.
        assert!(
            h.analyses.len() < 5 && !h.analyses.is_empty(),
            "{}",
            h.analyses.len()
        );
        let last = h.analyses.last().unwrap();
        assert_eq!(last.t_ns, 4 * hour);
        let m = &last.modes[0];
        assert!((m.frequency_hz - 7.64).abs() < 1e-12);
        assert_eq!(m.structure_c, None, "NaN is stored as NULL");
        assert_eq!(
            m.shape,
            vec![("a1".to_string(), 1.0), ("a2".to_string(), -0.5)]
        );
        assert_eq!(h.alerts.last().unwrap().detail["k"], 4);
        let only = store
            .read(Range {
                from_ns: Some(4 * hour),
                to_ns: Some(4 * hour),
            })
            .unwrap();
        assert_eq!(only.analyses.len(), 1);
        assert!(only.alerts.is_empty());
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_waiting() {
        let (tx, _rx) = channel(2);
        assert!(tx.send(oma(0, 7.6)));
        assert!(tx.send(oma(1, 7.6)));
        let t = std::time::Instant::now();
        assert!(!tx.send(oma(2, 7.6)));
        assert!(t.elapsed() < Duration::from_millis(100));
        assert_eq!(tx.stats().dropped.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn the_baseline_is_one_row_replaced() {
        let p = path("baseline");
        let mut s = Store::open(&p).unwrap();
        assert_eq!(s.baseline().unwrap(), None);
        for epoch in [0u64, 3] {
            s.write(|b| {
                b.baseline(&BaselineRow {
                    epoch,
                    saved_ns: 10 + epoch,
                    training_started_ns: Some(5),
                    state: format!("{{\"e\":{epoch}}}"),
                })
            })
            .unwrap();
        }
        let b = s.baseline().unwrap().unwrap();
        assert_eq!(
            (b.epoch, b.saved_ns, b.state.as_str()),
            (3, 13, "{\"e\":3}")
        );
    }

    /// Time in class adds up per day, channel and class across entries (and
    /// so across restarts), reads back by day, and goes by whole days.
    #[test]
    fn time_in_class_adds_up_per_day_and_is_pruned_by_whole_days() {
        use crate::comfort::{ClassDays, ComfortClass};
        let p = path("class-time");
        let mut s = Store::open(&p).unwrap();
        let day = 86_400_000_000_000u64;
        let mut a = ClassDays::default();
        a.add(3 * day + 10, 0.1, "A11", ComfortClass(1));
        a.add(3 * day + 20, 0.1, "A11", ComfortClass(3));
        a.add(4 * day - 1, 0.5, "A11", ComfortClass(2));
        let mut b = ClassDays::default();
        b.add(3 * day + 30, 0.25, "A11", ComfortClass(1));
        b.add(4 * day, 2.0, "A11", ComfortClass(4));
        b.add(4 * day, 1.0, "A02", ComfortClass(6));
        s.write(|w| w.class_time(&a)).unwrap();
        s.write(|w| w.class_time(&b)).unwrap();
        let rows = s.read(Range::default()).unwrap().time_in_class;
        let got: Vec<(String, String, [f64; 4])> = rows
            .into_iter()
            .map(|r| (r.day, r.channel, r.seconds))
            .collect();
        assert_eq!(
            got,
            vec![
                ("1970-01-04".into(), "A11".into(), [0.35, 0.5, 0.1, 0.0]),
                ("1970-01-05".into(), "A02".into(), [0.0, 0.0, 0.0, 1.0]),
                ("1970-01-05".into(), "A11".into(), [0.0, 0.0, 0.0, 2.0]),
            ]
        );
        // A range within day 5 reads day 5 only.
        let d5 = s
            .read(Range {
                from_ns: Some(4 * day + 100),
                to_ns: Some(4 * day + 200),
            })
            .unwrap()
            .time_in_class;
        assert_eq!(d5.len(), 2);
        // Pruning at the middle of day 5 keeps day 5 whole.
        s.prune(4 * day + day / 2).unwrap();
        let left = s.read(Range::default()).unwrap().time_in_class;
        assert!(left.iter().all(|r| r.day == "1970-01-05"), "{left:?}");
        assert_eq!(left.len(), 2);
    }
}
