//! What the daemon knows now, shared between the pipeline thread, the
//! workers and the HTTP server: counters (atomics, never blocking the
//! pipeline) and a small mutex-held snapshot updated at the RMS publish rate.

use super::compare::Comparison;
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// Monotonic counters, exported as `spanwatch_*_total`.
#[derive(Debug, Default)]
pub struct Counters {
    pub blocks: AtomicU64,
    pub samples: AtomicU64,
    /// Blocks a live source could not hand over (pipeline busy): dropped.
    pub ingest_dropped: AtomicU64,
    /// Blocks that reached the pipeline but could not be processed
    /// (`Fault::UnusableStream`): counted in `blocks`, not in `samples`.
    pub skipped_blocks: AtomicU64,
    pub rms_events: AtomicU64,
    pub comfort_changes: AtomicU64,
    pub crossings: AtomicU64,
    pub predictions: AtomicU64,
    pub predictions_exceeded: AtomicU64,
    /// Crossings measured above the class the HIVOSS crowd check allows
    /// for their traffic (`compare::DesignCheck`).
    pub crossings_beyond_guide: AtomicU64,
    /// Comparisons not run because the prediction worker's queue was full.
    pub predictions_dropped: AtomicU64,
    pub oma_runs: AtomicU64,
    pub oma_failures: AtomicU64,
    /// Analyses skipped because the previous one was still running.
    pub oma_skipped: AtomicU64,
    /// Decimated blocks kept out of the OMA window (forced response).
    pub oma_excluded_blocks: AtomicU64,
    /// Blocks in a recording file, up to a flush.
    pub recorded_blocks: AtomicU64,
    /// Blocks the recorder could not record (storage failed: unflushed when
    /// it struck, or arriving while recording was down).
    pub recorder_lost_blocks: AtomicU64,
    pub recorder_dropped: AtomicU64,
    pub recorder_errors: AtomicU64,
    pub recording_files: AtomicU64,
    /// Recorder files deleted by retention.
    pub recordings_pruned: AtomicU64,
    pub alerts: AtomicU64,
    pub http_requests: AtomicU64,
    /// Connections answered 503 at once because `http.max_connections`
    /// were being served.
    pub http_rejected: AtomicU64,
    pub config_reloads: AtomicU64,
    /// Reloads refused because the file did not load.
    pub config_reload_errors: AtomicU64,
    /// Wall-clock Unix time in ms of the last block the pipeline took
    /// (0: none yet), for "seconds since the last sample" in PromQL.
    pub last_block_unix_ms: AtomicU64,
    /// Wall-clock Unix time in ms of the last OMA analysis that gave a
    /// result (0: none yet).
    pub last_oma_unix_ms: AtomicU64,
}

impl Counters {
    pub fn inc(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
    pub fn add(c: &AtomicU64, n: u64) {
        c.fetch_add(n, Ordering::Relaxed);
    }
    pub fn get(c: &AtomicU64) -> u64 {
        c.load(Ordering::Relaxed)
    }
    /// Sets a `_unix_ms` stamp to the wall clock now.
    pub fn stamp(c: &AtomicU64) {
        let ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        c.store(ms, Ordering::Relaxed);
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct HookCounts {
    pub delivered: u64,
    pub failed: u64,
    pub retries: u64,
    /// The hook's queue was full (hook too slow): dropped.
    pub dropped: u64,
    /// Over `max_per_minute`: dropped.
    pub rate_limited: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ModeRow {
    pub track: u64,
    /// What `/metrics` labels the mode by: the number of the configured
    /// bridge mode (`[[bridge.modes]]`, from 1) the track is nearest to, or
    /// `track-N` for a track that matches none (or one another track is
    /// nearer to).
    pub mode: String,
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub first_frequency_hz: f64,
    /// What `modal_shift` compares with (see `service::shift`).
    pub reference_frequency_hz: f64,
    /// `config` (a configured bridge mode) or `first` (the track's first value).
    pub reference: &'static str,
    pub time_ns: u64,
    /// The temperature-compensated view of this analysis (`[baseline]`):
    /// training, compensated (expected frequency, structure temperature,
    /// shift and limits) or uncompensated with the reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<crate::oma::baseline::Assessment>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FaultRow {
    pub t_ns: u64,
    pub kind: String,
    pub description: String,
    /// The channel a channel fault is about.
    pub channel: Option<String>,
}

/// One alert as hooks receive it (JSON on stdin / POST body).
#[derive(Debug, Clone, Serialize)]
pub struct Alert {
    /// `comfort`, `prediction_exceeded`, `fault` or `modal_shift`.
    pub kind: &'static str,
    /// comfort: `entered` / `left`; fault: its kind (`gap`, `nan`, `stuck`...).
    pub subkind: String,
    /// Data time (ns since the epoch) the alert refers to.
    pub t_ns: u64,
    pub channel: Option<String>,
    pub message: String,
    pub detail: serde_json::Value,
}

/// Latency of blocks from their arrival at the pipeline's queue to the end
/// of their processing (RMS and comfort events out), last `CAP` blocks.
#[derive(Debug, Default)]
pub struct Latency {
    ring: VecDeque<f64>,
    pub max_s: f64,
    /// Over all blocks since the start (the Prometheus histogram's _sum/_count).
    pub total_s: f64,
    pub total_count: u64,
    /// Blocks at or below each of [`LATENCY_BUCKETS_S`] since the start
    /// (cumulative, as the histogram's buckets are).
    pub buckets: [u64; LATENCY_BUCKETS_S.len()],
}

/// Upper bounds of the block-latency histogram, seconds: a block is
/// normally out in well under a millisecond; 0.5 s is half a running-RMS
/// step, past which the comfort check lags visibly.
pub const LATENCY_BUCKETS_S: [f64; 12] = [
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5, 2.5,
];

impl Latency {
    const CAP: usize = 8192;
    pub fn push(&mut self, s: f64) {
        if self.ring.len() == Self::CAP {
            self.ring.pop_front();
        }
        self.ring.push_back(s);
        self.max_s = self.max_s.max(s);
        self.total_s += s;
        self.total_count += 1;
        for (n, le) in self.buckets.iter_mut().zip(LATENCY_BUCKETS_S) {
            *n += u64::from(s <= le);
        }
    }
    /// Quantile q of the kept latencies (nearest rank), seconds.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        if self.ring.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.ring.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
        Some(v[k])
    }
    pub fn count(&self) -> usize {
        self.ring.len()
    }
}

#[derive(Debug, Default)]
pub struct Live {
    pub source: String,
    pub source_done: bool,
    pub channels: Vec<String>,
    pub rms: Vec<f64>,
    /// The frequency-weighted running RMS at the latest tick, when the
    /// stream is weighted (`[processing] weighting`, 1 kHz and up).
    pub weighted_rms: Option<crate::pipeline::WeightedRms>,
    pub comfort_class: Vec<u8>,
    pub rms_t_ns: u64,
    pub modes: Vec<ModeRow>,
    pub crossings: VecDeque<Comparison>,
    pub faults: VecDeque<FaultRow>,
    pub faults_by_kind: BTreeMap<String, u64>,
    /// Channel health states active now (channel, `stuck`/`dead`/`clipped`).
    pub health_active: Vec<(String, String)>,
    /// Each environmental sensor with its latest reading.
    pub environment: Vec<crate::pipeline::environment::SensorState>,
    /// The source ended without a single usable sample.
    pub no_usable_data: bool,
    pub alerts: VecDeque<Alert>,
    /// Alerts raised since the start by (kind, channel; "" for none).
    pub alerts_by: BTreeMap<(String, String), u64>,
    /// Data time each channel has spent in each comfort class (CL1..CL4)
    /// since the start, seconds: the running RMS's steps, each counted in
    /// the class it ended in (a step across a gap is not counted).
    pub class_seconds: Vec<[f64; 4]>,
    pub hooks: BTreeMap<String, HookCounts>,
    pub latency: Latency,
    /// Wall-clock lag of the latest processed block behind its arrival.
    pub lag_s: f64,
    pub recording: Option<String>,
    /// Set while recording is down (storage failed), with the error.
    pub recorder_down: Option<RecorderDown>,
    /// Why the history database is not kept (it could not be opened at
    /// start); monitoring goes on without it.
    pub history_down: Option<String>,
    /// The configuration file and what its last reload did.
    pub config: ConfigStatus,
    /// The comfort channel and its limits, for the live page (set at start).
    pub comfort_limits: Option<ComfortLimitsInfo>,
    /// The comfort channel's recent running RMS, for the live page's chart.
    pub comfort_history: RmsHistory,
}

#[derive(Debug, Clone, Serialize)]
pub struct RecorderDown {
    pub error: String,
    /// Data-independent wall time: seconds since the daemon started.
    pub since_uptime_s: f64,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct ConfigStatus {
    pub file: String,
    /// +1 per reload that took effect.
    pub generation: u64,
    /// Sections changed in the file that keep their running values until a restart.
    pub pending_restart: Vec<String>,
    pub last_reload_error: Option<String>,
}

/// What the live page draws its limit lines from (the `[comfort]` section).
#[derive(Debug, Clone, Serialize)]
pub struct ComfortLimitsInfo {
    pub channel: String,
    /// Upper bounds of CL1, CL2, ... (m/s^2); above the last is the top class.
    pub class_limits_mps2: Vec<f64>,
    pub en1990_limit_mps2: f64,
    /// Which figure a crossing's verdict and ratio use: `mtvv` or `peak`.
    pub crossing_metric: String,
    pub rms_window_s: f64,
}

/// A bounded, time-ordered history of one running RMS.
///
/// One point per `bucket_ns` of data time, holding the bucket's largest
/// value at the time it occurred: peak-hold, so that a limit crossed
/// between two points still shows on the chart, and the chart's maximum is
/// the MTVV of the stretch. With the defaults (0.5 s, 600 points) it spans
/// 5 minutes of data, several crossings with their quiet in between, at
/// half the running RMS's integration time (1 s), so the curve's shape is
/// kept; a point per 10 Hz event would span only 1 minute.
#[derive(Debug, Clone)]
pub struct RmsHistory {
    t_ns: VecDeque<u64>,
    rms: VecDeque<f64>,
    cap: usize,
    bucket_ns: u64,
    /// Index (t_ns / bucket_ns) of the newest point's bucket.
    bucket: Option<u64>,
}

impl Default for RmsHistory {
    fn default() -> Self {
        RmsHistory::new(RmsHistory::CAP, RmsHistory::BUCKET_NS)
    }
}

impl RmsHistory {
    pub const CAP: usize = 600;
    pub const BUCKET_NS: u64 = 500_000_000;

    pub fn new(cap: usize, bucket_ns: u64) -> RmsHistory {
        RmsHistory {
            t_ns: VecDeque::with_capacity(cap.max(1)),
            rms: VecDeque::with_capacity(cap.max(1)),
            cap: cap.max(1),
            bucket_ns: bucket_ns.max(1),
            bucket: None,
        }
    }

    /// Adds one running-RMS value. Non-finite values are left out (the chart
    /// shows the hole as a gap); data time going backwards (a new recording,
    /// a clock step) starts the history afresh, so that it stays ordered.
    pub fn push(&mut self, t_ns: u64, v: f64) {
        if !v.is_finite() {
            return;
        }
        if self.t_ns.back().is_some_and(|&last| t_ns < last) {
            self.t_ns.clear();
            self.rms.clear();
            self.bucket = None;
        }
        let b = t_ns / self.bucket_ns;
        if self.bucket == Some(b) {
            if let (Some(t), Some(r)) = (self.t_ns.back_mut(), self.rms.back_mut()) {
                if v > *r {
                    (*t, *r) = (t_ns, v);
                }
            }
            return;
        }
        if self.t_ns.len() == self.cap {
            self.t_ns.pop_front();
            self.rms.pop_front();
        }
        self.t_ns.push_back(t_ns);
        self.rms.push_back(v);
        self.bucket = Some(b);
    }

    pub fn len(&self) -> usize {
        self.t_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }

    pub fn bucket_s(&self) -> f64 {
        self.bucket_ns as f64 * 1e-9
    }

    pub fn t_ns(&self) -> impl Iterator<Item = u64> + '_ {
        self.t_ns.iter().copied()
    }

    pub fn rms(&self) -> impl Iterator<Item = f64> + '_ {
        self.rms.iter().copied()
    }
}

const KEEP: usize = 50;

impl Live {
    pub fn push_fault(&mut self, f: FaultRow) {
        *self.faults_by_kind.entry(f.kind.clone()).or_default() += 1;
        if self.faults.len() == KEEP {
            self.faults.pop_front();
        }
        self.faults.push_back(f);
    }
    pub fn push_alert(&mut self, a: Alert) {
        *self
            .alerts_by
            .entry((a.kind.to_string(), a.channel.clone().unwrap_or_default()))
            .or_default() += 1;
        if self.alerts.len() == KEEP {
            self.alerts.pop_front();
        }
        self.alerts.push_back(a);
    }
    /// One line for `systemctl status` (sd_notify `STATUS=`): the comfort
    /// channel's class and running RMS, the last crossing measured against
    /// predicted, the pipeline's lag, and what is wrong.
    pub fn status_line(&self) -> String {
        let mut parts = Vec::new();
        let comfort = self.comfort_limits.as_ref().and_then(|l| {
            let i = self.channels.iter().position(|c| *c == l.channel)?;
            let class = *self.comfort_class.get(i)?;
            let rms = self.rms.get(i).copied().filter(|v| v.is_finite())?;
            Some(format!(
                "comfort CL{class} at {} ({rms:.3} m/s^2)",
                l.channel
            ))
        });
        parts.push(comfort.unwrap_or_else(|| "comfort: no data yet".into()));
        parts.push(match self.crossings.back() {
            Some(c) => format!(
                "last crossing {} at {}: {:.3} m/s^2 measured, {:.3} predicted",
                c.input.id,
                crate::utc::datetime(c.input.t_ns),
                c.input.measured_mtvv_mps2,
                c.predicted_mtvv_mps2
            ),
            None => "no crossing yet".into(),
        });
        parts.push(format!("lag {:.1} s", self.lag_s));
        if self.source_done {
            parts.push("source finished".into());
        }
        if let Some(d) = &self.recorder_down {
            parts.push(format!("recording down: {}", d.error));
        }
        if self.history_down.is_some() {
            parts.push("history down".into());
        }
        parts.join(", ")
    }

    pub fn push_crossing(&mut self, c: Comparison) {
        if self.crossings.len() == 20 {
            self.crossings.pop_front();
        }
        self.crossings.push_back(c);
    }
}

/// Depth of one bounded queue: raised by the sender once a message is in,
/// lowered by the receiver once it has one (the two may pass each other, so
/// the value read can be off by the messages in flight, never below 0).
#[derive(Debug, Default)]
pub struct QueueDepth {
    now: std::sync::atomic::AtomicI64,
    max: std::sync::atomic::AtomicI64,
}

impl QueueDepth {
    pub fn sent(&self) {
        let n = self.now.fetch_add(1, Ordering::Relaxed) + 1;
        self.max.fetch_max(n, Ordering::Relaxed);
    }
    pub fn taken(&self) {
        self.now.fetch_sub(1, Ordering::Relaxed);
    }
    /// (messages queued now, most ever queued).
    pub fn get(&self) -> (u64, u64) {
        let n = self.now.load(Ordering::Relaxed).max(0) as u64;
        (n, self.max.load(Ordering::Relaxed).max(0) as u64)
    }
}

/// The bounded queues between the daemon's threads (capacities in
/// `service::run`, README "Bounds").
#[derive(Debug, Default)]
pub struct Queues {
    /// Source -> pipeline.
    pub ingest: QueueDepth,
    /// Pipeline -> recorder.
    pub recorder: QueueDepth,
    /// Pipeline -> OMA worker.
    pub oma: QueueDepth,
    /// Pipeline -> prediction worker.
    pub predict: QueueDepth,
}

impl Queues {
    pub fn each(&self) -> [(&'static str, &QueueDepth); 4] {
        [
            ("ingest", &self.ingest),
            ("recorder", &self.recorder),
            ("oma", &self.oma),
            ("predict", &self.predict),
        ]
    }
}

pub struct Shared {
    pub counters: Counters,
    /// How full the daemon's bounded queues are.
    pub queues: Queues,
    /// Which threads are alive (see `service::liveness`).
    pub liveness: super::liveness::Liveness,
    live: Mutex<Live>,
    pub started: Instant,
    /// The history writer's counters, once it runs.
    pub history: std::sync::OnceLock<Arc<crate::history::WriterStats>>,
    /// The MQTT client's counters, once it runs.
    pub mqtt: std::sync::OnceLock<Arc<super::fleet::FleetStats>>,
}

impl Default for Shared {
    fn default() -> Self {
        Shared::new()
    }
}

impl Shared {
    pub fn new() -> Shared {
        Shared::started_at(Instant::now())
    }

    pub fn started_at(started: Instant) -> Shared {
        Shared {
            counters: Counters::default(),
            queues: Queues::default(),
            liveness: super::liveness::Liveness::new(started),
            live: Mutex::new(Live::default()),
            started,
            history: std::sync::OnceLock::new(),
            mqtt: std::sync::OnceLock::new(),
        }
    }

    /// The snapshot; a panic elsewhere while holding it does not poison the
    /// daemon's status for good (the data are plain values).
    pub fn live(&self) -> MutexGuard<'_, Live> {
        self.live.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The pipeline thread turned.
    pub fn beat(&self) {
        self.liveness.beat(super::liveness::Part::Pipeline);
    }

    /// Seconds since the pipeline thread last turned.
    pub fn heartbeat_age_s(&self) -> f64 {
        self.liveness.age_s(super::liveness::Part::Pipeline)
    }

    /// Why the daemon is not healthy now: threads stalled or dead, recording
    /// down. Empty = healthy.
    pub fn troubles(&self) -> Vec<String> {
        let mut t: Vec<String> = self
            .liveness
            .troubles()
            .iter()
            .map(|x| x.to_string())
            .collect();
        let l = self.live();
        if let Some(d) = &l.recorder_down {
            t.push(format!("recording down: {}", d.error));
        }
        if let Some(why) = &l.history_down {
            t.push(format!("history down: {why}"));
        }
        t
    }

    pub fn hook<R>(&self, name: &str, f: impl FnOnce(&mut HookCounts) -> R) -> R {
        let mut l = self.live();
        f(l.hooks.entry(name.to_string()).or_default())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_status_line_says_class_last_crossing_lag_and_trouble() {
        let mut l = Live::default();
        assert_eq!(
            l.status_line(),
            "comfort: no data yet, no crossing yet, lag 0.0 s"
        );
        l.channels = vec!["A10".into(), "A11".into()];
        l.comfort_class = vec![1, 2];
        l.rms = vec![0.1, 0.62];
        l.lag_s = 0.25;
        l.comfort_limits = Some(ComfortLimitsInfo {
            channel: "A11".into(),
            class_limits_mps2: vec![0.5, 1.0, 2.5],
            en1990_limit_mps2: 0.7,
            crossing_metric: "mtvv".into(),
            rms_window_s: 1.0,
        });
        l.push_crossing(Comparison {
            input: super::super::compare::CrossingInput {
                source: "trial",
                id: "S01-T03".into(),
                t_ns: 1_767_225_600_000_000_000,
                mass_kg: 70.0,
                step_hz: 1.9,
                speed_mps: 1.3,
                lane_y_m: 0.0,
                forward: true,
                measured_peak_mps2: 1.0,
                measured_mtvv_mps2: 0.42,
                walkers: None,
            },
            predicted_peak_mps2: 1.0,
            predicted_mtvv_mps2: 0.4,
            model_frequency_hz: 7.6,
            model_damping_ratio: 0.015,
            model_from_oma: false,
            ratio: 1.05,
            exceeded: false,
            design_check: super::super::compare::DesignCheck {
                traffic_class: "TC1",
                walkers: 1,
                walkers_from: "assumed",
                guide_accel_mps2: 0.0,
                guide_class: "CL1".into(),
                measured_class: "CL1".into(),
                beyond_guide: false,
            },
        });
        l.source_done = true;
        l.recorder_down = Some(RecorderDown {
            error: "disk full".into(),
            since_uptime_s: 3.0,
        });
        assert_eq!(
            l.status_line(),
            "comfort CL2 at A11 (0.620 m/s^2), last crossing S01-T03 at 2026-01-01 00:00:00Z: \
             0.420 m/s^2 measured, 0.400 predicted, lag 0.2 s, source finished, recording down: disk full"
        );
    }

    use super::*;

    #[test]
    fn latency_quantiles_are_nearest_rank() {
        let mut l = Latency::default();
        for k in 1..=100 {
            l.push(k as f64);
        }
        assert_eq!(l.quantile(0.5), Some(50.0));
        assert_eq!(l.quantile(0.99), Some(99.0));
        assert_eq!(l.quantile(1.0), Some(100.0));
        for _ in 0..Latency::CAP {
            l.push(1.0);
        }
        assert_eq!(l.count(), Latency::CAP);
        assert_eq!(l.quantile(0.99), Some(1.0));
        assert_eq!(l.max_s, 100.0);
    }

    /// The slow oracle: bucket every value by hand, keep each bucket's
    /// largest (first of equals), then the last `cap` buckets.
    fn oracle(vals: &[(u64, f64)], cap: usize, bucket_ns: u64) -> Vec<(u64, f64)> {
        let mut out: Vec<(u64, f64)> = Vec::new();
        for &(t, v) in vals {
            match out.last_mut() {
                Some(last) if last.0 / bucket_ns == t / bucket_ns => {
                    if v > last.1 {
                        *last = (t, v);
                    }
                }
                _ => out.push((t, v)),
            }
        }
        let skip = out.len().saturating_sub(cap);
        out.split_off(skip)
    }

    fn points(h: &RmsHistory) -> Vec<(u64, f64)> {
        h.t_ns().zip(h.rms()).collect()
    }

    #[test]
    fn rms_history_is_bounded_ordered_and_keeps_each_buckets_peak() {
        // 10 Hz events for 100 s of a value that rises and falls within
        // each 0.5 s bucket, so a plain decimation would miss the peaks.
        let vals: Vec<(u64, f64)> = (0..1000u64)
            .map(|k| {
                let t = 1_767_225_600_000_000_000 + k * 100_000_000;
                (t, ((k * 7919) % 13) as f64 * 0.1 + (k / 100) as f64)
            })
            .collect();
        let mut h = RmsHistory::new(50, 500_000_000);
        for &(t, v) in &vals {
            h.push(t, v);
            assert!(h.len() <= 50);
        }
        assert_eq!(h.len(), 50);
        let got = points(&h);
        assert_eq!(got, oracle(&vals, 50, 500_000_000));
        assert!(got.windows(2).all(|w| w[0].0 < w[1].0), "ordered");
        // The newest point belongs to the last bucket and holds its peak.
        let last_bucket: Vec<f64> = vals[995..].iter().map(|x| x.1).collect();
        assert_eq!(
            got.last().unwrap().1,
            last_bucket.iter().copied().fold(f64::MIN, f64::max)
        );
        assert_eq!(h.bucket_s(), 0.5);
    }

    #[test]
    fn rms_history_skips_non_finite_and_restarts_when_time_goes_back() {
        let mut h = RmsHistory::new(10, 1000);
        h.push(5000, 0.2);
        h.push(6000, f64::NAN);
        h.push(7000, f64::INFINITY);
        assert_eq!(points(&h), vec![(5000, 0.2)]);
        h.push(8000, 0.3);
        h.push(3000, 0.1);
        assert_eq!(points(&h), vec![(3000, 0.1)]);
        // The same instant twice stays one bucket.
        h.push(3000, 0.4);
        assert_eq!(points(&h), vec![(3000, 0.4)]);
        assert!(!h.is_empty());
    }
}
