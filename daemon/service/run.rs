//! `spanwatch run`: the daemon's threads and tasks.
//!
//! ```text
//! source thread --(bounded, 64 blocks)--> pipeline thread --> recorder thread (bounded, 256)
//!                                                           --> history writer (bounded, [history] queue; drop)
//!   mcap / candump: blocking send        Pipeline (the one replay uses),  --> hooks (tokio tasks, 64 each)
//!     (backpressure on a replay)         health, crossing detector,       --> OMA worker (1 job; skip if busy)
//!   socketcan: try_send, drop + count    OMA window push                  --> prediction worker (8 jobs)
//! tokio: HTTP server, signals, sd_notify watchdog, hook deliveries
//! ```
//!
//! Policies: a live source never waits for the pipeline (a dropped block is
//! a seq gap the pipeline reports); a replay waits. The recorder may slow a
//! replay down, never a live source (its messages are dropped and counted).
//! Hooks, OMA and predictions never slow the pipeline: their queues drop.
//! SIGTERM/SIGINT: the source stops, the pipeline drains what is queued,
//! the recorder writes the summary, exit 0.

use super::compare::{compare, CrossingInput};
use super::detect::{CrossingDetector, DetectedCrossing, DetectorConfig};
use super::fleet::FleetTx;
use super::hooks::AlertBus;
use super::liveness::Part;
use super::notify;
use super::reload::ConfigCell;
use super::shift::ShiftWatch;
use super::state::{Alert, Counters, FaultRow, ModeRow, QueueDepth, Shared};
use crate::block::AccelBlock;
use crate::campaign::{CampaignInfo, Sensor, Trial};
use crate::comfort::ComfortClass;
use crate::config::{Config, SourceConfig};
use crate::history::{AlertRow, BaselineRow, CrossingRow, EnvRow, HistoryTx, ModeEntry, OmaEntry};
use crate::ingest::can::CanLayout;
use crate::ingest::mcap_source::McapSource;
use crate::ingest::source::{Sink, SourceItem};
use crate::oma::{ModeTracker, OmaWindow, Record};
use crate::pipeline::faults::Fault;
use crate::pipeline::{Event, Pipeline, PipelineOptions};
use crate::record::rotate::{RecorderEvent, RotateOptions, Rotating};
use crate::record::WriterOptions;
use serde_json::json;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub const EXIT_UNAVAILABLE: u8 = 69;
pub const EXIT_CANTCREAT: u8 = 73;

const INGEST_QUEUE: usize = 64;
const RECORDER_QUEUE: usize = 256;
const PREDICT_QUEUE: usize = 8;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Config(#[from] crate::config::ConfigError),
    /// A configured key names something unusable (a bad CAN layout file).
    #[error("{file}: {reason}")]
    ConfigFile { file: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    NoInput { path: PathBuf, reason: String },
    /// A replay (`at_end = "exit"`) that held no usable data.
    #[error("{path}: {reason}")]
    Data { path: PathBuf, reason: String },
    /// What the daemon needs is not there (no CAN in the kernel, no such
    /// interface, the HTTP port taken): EX_UNAVAILABLE, systemd retries.
    #[error("{0}")]
    Unavailable(String),
    #[error("{0}")]
    CantCreate(String),
    #[error("{0}")]
    Internal(String),
}

enum Ingest {
    Item(SourceItem, Instant),
    /// The source ended (a replay's end, or a live source's read error).
    End(Result<String, String>),
}

enum RecMsg {
    Block(AccelBlock),
    Trial(Trial),
    Json {
        topic: &'static str,
        schema: &'static str,
        t_ns: u64,
        value: serde_json::Value,
    },
    /// New rotation and retention settings (a reload).
    Options(Box<RotateOptions>),
}

#[derive(Clone)]
struct RecorderTx {
    tx: SyncSender<RecMsg>,
    /// Wait for the recorder (replays) or drop (live sources).
    wait: bool,
    shared: Arc<Shared>,
}

impl RecorderTx {
    /// Queues `m`; false (and counted) when it was dropped.
    fn send(&self, m: RecMsg) -> bool {
        let ok = if self.wait {
            self.tx.send(m).is_ok()
        } else {
            self.tx.try_send(m).is_ok()
        };
        if ok {
            self.shared.queues.recorder.sent();
        } else {
            Counters::inc(&self.shared.counters.recorder_dropped);
        }
        ok
    }
    fn json(&self, topic: &'static str, schema: &'static str, t_ns: u64, value: serde_json::Value) {
        // Derived topics never block the pipeline, even on a replay.
        if self
            .tx
            .try_send(RecMsg::Json {
                topic,
                schema,
                t_ns,
                value,
            })
            .is_err()
        {
            Counters::inc(&self.shared.counters.recorder_dropped);
        } else {
            self.shared.queues.recorder.sent();
        }
    }
}

/// The time in class since the last flush, to the history database.
fn flush_class_time(pipeline: &mut Pipeline, history: Option<&HistoryTx>) {
    let d = pipeline.take_class_days();
    if let (Some(h), false) = (history, d.is_empty()) {
        h.send(crate::history::Entry::ClassTime(d));
    }
}

/// How often (data time) the time in each comfort class goes to the history.
const CLASS_FLUSH_NS: u64 = 60_000_000_000;

/// Longest running-RMS step counted into the time in class: longer is a
/// gap in the data, not time spent in a class.
const MAX_CLASS_STEP_NS: u64 = 5_000_000_000;

fn class_name(c: ComfortClass) -> String {
    format!("CL{}", c.0)
}

pub fn fault_kind(f: &Fault) -> &'static str {
    match f {
        Fault::SeqGap { .. } | Fault::TimeGap { .. } => "gap",
        Fault::TimeBackwards { .. } => "time_backwards",
        Fault::LayoutChange { .. } => "layout_change",
        Fault::BadBlock { .. } => "bad_block",
        Fault::NonFinite { .. } => "nan",
        Fault::UnusableStream { .. } => "unusable_stream",
        Fault::ChannelStuck { .. } => "stuck",
        Fault::ChannelDead { .. } => "dead",
        Fault::ChannelClipped { .. } => "clipped",
        Fault::EnvironmentStale { .. } => "environment_stale",
    }
}

struct OmaJob {
    record: Record,
    t_ns: u64,
    /// Every environmental sensor's latest reading when the window closed.
    environment: serde_json::Value,
    /// Air-temperature readings (data time, degC) since the last job sent.
    air: std::collections::VecDeque<(u64, f64)>,
}

/// Most air-temperature readings held for the next OMA job (a week at one
/// a minute; older ones go first when analyses are skipped that long).
const MAX_PENDING_AIR: usize = 10_080;

/// A crossing to predict, with the tracked modes as they were when it ended:
/// the prediction does not depend on how far the OMA worker has got since.
struct PredictJob {
    input: CrossingInput,
    tracked: Vec<(f64, f64)>,
}

/// How far back from the moment a forced response is recognised the OMA
/// window is cut: the 1 s RMS window plus the build-up of a walker's
/// resonant response to the on threshold (a few seconds at 1.9 Hz).
const OMA_FORCED_LEAD_NS: u64 = 5_000_000_000;

/// Walkers on the deck during [enter, exit): the logged trial windows that
/// overlap it (the crossing's own among them; at least 1).
fn walkers_during<'a>(
    trials: impl IntoIterator<Item = &'a (u64, u64)>,
    enter_ns: u64,
    exit_ns: u64,
) -> usize {
    trials
        .into_iter()
        .filter(|&&(enter, exit)| enter < exit_ns && exit > enter_ns)
        .count()
        .max(1)
}

/// Logged trial windows kept to count walkers on the deck: a crowd of
/// this many crossings at once is beyond every traffic class's density on
/// any deck the daemon watches.
const RECENT_TRIALS: usize = 1024;

/// Everything on the pipeline thread.
struct Stages {
    /// The running configuration; `cfg` is its value at `generation`.
    cell: Arc<ConfigCell>,
    generation: u64,
    cfg: Arc<Config>,
    pipeline: Pipeline,
    detector: CrossingDetector,
    trials_seen: bool,
    /// The latest logged trials' windows (enter, exit), to count the
    /// walkers on the deck during a crossing (the design check's traffic).
    recent_trials: std::collections::VecDeque<(u64, u64)>,
    window: Option<OmaWindow>,
    /// Whether the comfort channel shows a forced (walking) response now:
    /// with `live.oma_ambient_only` such data are kept out of the OMA window.
    oma_gate: CrossingDetector,
    comfort_col: Option<usize>,
    channels: Option<Arc<[String]>>,
    events: Vec<Event>,
    /// Faults raised (source and pipeline), for the summary line.
    faults: u64,
    rms_record_every_ns: u64,
    next_rms_record_ns: u64,
    recorder: Option<RecorderTx>,
    alerts: Arc<AlertBus>,
    shared: Arc<Shared>,
    oma_tx: Option<SyncSender<OmaJob>>,
    oma_busy: Arc<AtomicBool>,
    /// Replays at `speed = 0` wait for every analysis instead of skipping
    /// one while the previous runs: the same tracks and alerts on every run.
    oma_wait: bool,
    predict_tx: SyncSender<PredictJob>,
    /// The air temperature sensor (`[baseline] temperature_sensor`, else the
    /// first sensor reporting) and its readings for the next OMA job.
    air_sensor: Option<String>,
    air_pending: std::collections::VecDeque<(u64, f64)>,
    history: Option<HistoryTx>,
    /// Data time at which the time in class goes to the history next.
    next_class_flush_ns: u64,
}

impl Stages {
    fn fault(
        &mut self,
        t_ns: u64,
        kind: &str,
        description: String,
        channel: Option<String>,
        detail: serde_json::Value,
    ) {
        self.faults += 1;
        super::log::events().write(
            "fault",
            super::log::Level::Warning,
            format_args!("fault {kind}: {description}"),
        );
        self.shared.live().push_fault(FaultRow {
            t_ns,
            kind: kind.to_string(),
            description: description.clone(),
            channel: channel.clone(),
        });
        if let Some(r) = &self.recorder {
            r.json(
                "/spanwatch/faults",
                "spanwatch.Fault",
                t_ns,
                json!({"t_ns": t_ns, "kind": kind, "description": description, "channel": channel}),
            );
        }
        self.alerts.raise(Alert {
            kind: "fault",
            subkind: kind.to_string(),
            t_ns,
            channel,
            message: description,
            detail,
        });
    }

    /// Takes up a reloaded configuration (what can change live; see
    /// `service::reload`).
    fn refresh(&mut self) {
        let g = self.cell.generation();
        if g == self.generation {
            return;
        }
        self.generation = g;
        self.cfg = self.cell.get();
        self.pipeline
            .set_comfort_limits(crate::comfort::ComfortLimits::from_config(
                &self.cfg.comfort,
            ));
        self.pipeline.set_health(&self.cfg.health);
        self.pipeline.set_environment(&self.cfg.environment);
        self.detector
            .set_config(DetectorConfig::from_config(&self.cfg));
        self.oma_gate
            .set_config(DetectorConfig::from_config(&self.cfg));
        self.rms_record_every_ns = (1e9 / self.cfg.recording.rms_hz) as u64;
        if let Some(r) = &self.recorder {
            r.send(RecMsg::Options(Box::new(rotate_options(&self.cfg))));
        }
    }

    fn item(&mut self, item: SourceItem, arrived: Instant) {
        self.refresh();
        match item {
            SourceItem::Block(b) => self.block(b, arrived),
            SourceItem::Trial(t) => {
                self.trials_seen = true;
                if self.recent_trials.len() == RECENT_TRIALS {
                    self.recent_trials.pop_front();
                }
                self.recent_trials.push_back((t.enter_ns, t.exit_ns));
                if let Some(r) = &self.recorder {
                    r.send(RecMsg::Trial(t.clone()));
                }
                self.pipeline.trial(t);
            }
            SourceItem::Environment(r) => self.environment(r),
            SourceItem::Fault {
                t_ns,
                kind,
                description,
            } => self.fault(t_ns, kind, description, None, json!({})),
        }
    }

    /// An environmental reading: recorded as it came, held by the pipeline
    /// (which judges stale sensors on data time), shown in `/status`.
    /// `/status` `environment`: every sensor's state as the pipeline holds it.
    fn show_environment(&self) {
        self.shared.live().environment = self
            .pipeline
            .environment()
            .sensors()
            .values()
            .cloned()
            .collect();
    }

    fn environment(&mut self, r: crate::campaign::EnvReading) {
        if r.check().is_ok() {
            let want = &self.cfg.baseline.temperature_sensor;
            let sensor = self.air_sensor.get_or_insert_with(|| {
                if want.is_empty() {
                    r.sensor.clone()
                } else {
                    want.clone()
                }
            });
            if *sensor == r.sensor {
                if self.air_pending.len() >= MAX_PENDING_AIR {
                    self.air_pending.pop_front();
                }
                self.air_pending.push_back((r.time_ns, r.temperature_c));
            }
        }
        if let Some(h) = &self.history {
            h.send(crate::history::Entry::Environment(EnvRow {
                t_ns: r.time_ns,
                sensor: r.sensor.clone(),
                temperature_c: r.temperature_c,
                humidity_pct: r.humidity_pct,
                wind_mps: r.wind_mps,
            }));
        }
        if let Some(rec) = &self.recorder {
            rec.json(
                crate::record::ENV_TOPIC,
                crate::record::ENV_SCHEMA_NAME,
                r.time_ns,
                json!(r),
            );
        }
        let mut events = std::mem::take(&mut self.events);
        self.pipeline.environment_reading(r, &mut events);
        self.show_environment();
        for e in events.drain(..) {
            self.event(e);
        }
        self.events = events;
    }

    fn block(&mut self, b: AccelBlock, arrived: Instant) {
        let c = &self.shared.counters;
        Counters::inc(&c.blocks);
        Counters::stamp(&c.last_block_unix_ms);
        if self
            .channels
            .as_ref()
            .is_none_or(|ch| ch[..] != b.channels[..])
        {
            self.channels = Some(b.channels.clone());
            self.comfort_col = b
                .channels
                .iter()
                .position(|c| *c == self.cfg.sensors.comfort_channel);
            let mut l = self.shared.live();
            l.channels = b.channels.to_vec();
            l.rms = vec![f64::NAN; b.n_channels()];
            l.comfort_class = vec![1; b.n_channels()];
            if l.class_seconds.len() != b.n_channels() {
                l.class_seconds = vec![[0.0; 4]; b.n_channels()];
            }
        }
        let mut events = std::mem::take(&mut self.events);
        let skipped = self.pipeline.skipped_blocks();
        self.pipeline.push(&b, &mut events);
        if b.first_sample_ns >= self.next_class_flush_ns {
            self.next_class_flush_ns = b.first_sample_ns.saturating_add(CLASS_FLUSH_NS);
            flush_class_time(&mut self.pipeline, self.history.as_ref());
        }
        if self.pipeline.skipped_blocks() > skipped {
            Counters::inc(&c.skipped_blocks);
        } else {
            Counters::add(&c.samples, b.n_samples() as u64);
        }
        self.shared.live().health_active = self
            .pipeline
            .health_active()
            .into_iter()
            .map(|(c, k)| (c, k.as_str().to_string()))
            .collect();
        if events
            .iter()
            .any(|e| matches!(e, Event::Fault(Fault::EnvironmentStale { .. })))
        {
            self.show_environment();
        }
        for e in events.drain(..) {
            self.event(e);
        }
        self.events = events;
        let lat = arrived.elapsed().as_secs_f64();
        {
            let mut l = self.shared.live();
            l.latency.push(lat);
            l.lag_s = lat;
        }
        if let Some(r) = &self.recorder {
            r.send(RecMsg::Block(b));
        }
    }

    fn event(&mut self, e: Event) {
        match e {
            Event::Rms {
                t_ns,
                rms,
                weighted,
            } => {
                Counters::inc(&self.shared.counters.rms_events);
                {
                    let mut l = self.shared.live();
                    if l.rms.len() == rms.len() {
                        l.rms.copy_from_slice(&rms);
                    }
                    match weighted {
                        Some(w) if w.rms.len() == rms.len() => l.weighted_rms = Some(w),
                        _ => l.weighted_rms = None,
                    }
                    let step_ns = t_ns.saturating_sub(l.rms_t_ns);
                    if l.rms_t_ns > 0 && step_ns <= MAX_CLASS_STEP_NS {
                        let l = &mut *l;
                        for (secs, class) in l.class_seconds.iter_mut().zip(&l.comfort_class) {
                            if let Some(s) = secs.get_mut(usize::from(class.saturating_sub(1))) {
                                *s += step_ns as f64 * 1e-9;
                            }
                        }
                    }
                    l.rms_t_ns = t_ns;
                    if let Some(&v) = self.comfort_col.and_then(|c| rms.get(c)) {
                        l.comfort_history.push(t_ns, v);
                    }
                }
                if let Some(r) = &self.recorder {
                    if t_ns >= self.next_rms_record_ns {
                        self.next_rms_record_ns = t_ns + self.rms_record_every_ns;
                        r.json("/spanwatch/rms", "spanwatch.Rms", t_ns, json!({"t_ns": t_ns, "channels": self.channels.as_deref(), "rms_mps2": &rms[..]}));
                    }
                }
                if let (false, Some(c)) = (self.trials_seen, self.comfort_col) {
                    if let Some(d) = self.detector.rms(t_ns, rms[c]) {
                        self.detected(d);
                    }
                }
                if let (true, Some(c)) = (self.cfg.live.oma_ambient_only, self.comfort_col) {
                    let was = self.oma_gate.active();
                    self.oma_gate.rms(t_ns, rms[c]);
                    if !was && self.oma_gate.active() {
                        // The running RMS crosses the on threshold only once
                        // the response has built up: the walker's first
                        // seconds already in the window go too.
                        if let Some(w) = self.window.as_mut() {
                            w.truncate_from(t_ns.saturating_sub(OMA_FORCED_LEAD_NS));
                        }
                    }
                }
            }
            Event::Comfort {
                channel,
                change,
                t_ns,
            } => {
                Counters::inc(&self.shared.counters.comfort_changes);
                {
                    let mut l = self.shared.live();
                    if let Some(i) = l.channels.iter().position(|c| *c == channel) {
                        l.comfort_class[i] = change.to.0;
                    }
                }
                let up = change.to > change.from;
                self.alerts.raise(Alert {
                    kind: "comfort",
                    subkind: if up { "entered" } else { "left" }.into(),
                    t_ns,
                    channel: Some(channel.clone()),
                    message: format!(
                        "{channel}: comfort {} -> {} (running RMS {:.3} m/s^2)",
                        class_name(change.from),
                        class_name(change.to),
                        change.value_mps2
                    ),
                    detail: json!({"from": class_name(change.from), "to": class_name(change.to), "value_mps2": change.value_mps2}),
                });
            }
            Event::Fault(f) => {
                if f.cuts_stream() {
                    self.detector.interrupt();
                }
                let kind = fault_kind(&f);
                let channel = f.channel().map(str::to_owned);
                let detail = serde_json::to_value(&f).unwrap_or_default();
                if f.is_recovery() {
                    // Alerted, but not a fault of its own.
                    self.alerts.raise(Alert {
                        kind: "fault",
                        subkind: kind.to_string(),
                        t_ns: f.t_ns(),
                        channel,
                        message: f.describe(),
                        detail,
                    });
                } else {
                    self.fault(f.t_ns(), kind, f.describe(), channel, detail);
                }
            }
            Event::Crossing(c) => {
                Counters::inc(&self.shared.counters.crossings);
                let t = &c.figures.trial;
                let (peak, mtvv) = c
                    .comfort
                    .as_ref()
                    .map_or((f64::NAN, f64::NAN), |x| (x.peak_mps2, x.mtvv_mps2));
                if c.figures.interrupted || !mtvv.is_finite() {
                    return;
                }
                let walkers = walkers_during(&self.recent_trials, t.enter_ns, t.exit_ns);
                let input = CrossingInput {
                    walkers: Some(walkers),
                    source: "trial",
                    id: t.trial.clone(),
                    t_ns: t.enter_ns,
                    mass_kg: t.mass_kg,
                    step_hz: t.step_hz,
                    speed_mps: t.speed_mps,
                    lane_y_m: t.lane_y_m,
                    forward: t.forward(),
                    measured_peak_mps2: peak,
                    measured_mtvv_mps2: mtvv,
                };
                self.predict(input);
            }
            Event::Decimated {
                first_t_ns,
                sample_rate_hz,
                channels,
                rows,
                fresh,
            } => {
                let n = channels.len();
                if let Some(c) = self.comfort_col {
                    if c < n {
                        self.detector.samples(
                            first_t_ns,
                            sample_rate_hz,
                            rows.iter().skip(c).step_by(n).copied(),
                            fresh,
                        );
                    }
                }
                if self.oma_tx.is_some() {
                    self.oma(first_t_ns, sample_rate_hz, &channels, &rows);
                }
            }
        }
    }

    fn oma(&mut self, first_t_ns: u64, fs: f64, channels: &[String], rows: &[f64]) {
        let fits = self
            .window
            .as_ref()
            .is_some_and(|w| w.channels() == channels);
        if !fits {
            self.window = OmaWindow::new(self.cfg.oma.window.clone(), fs, channels.to_vec()).ok();
        }
        let Some(w) = self.window.as_mut() else {
            return;
        };
        if self.cfg.live.oma_ambient_only && self.oma_gate.active() {
            Counters::inc(&self.shared.counters.oma_excluded_blocks);
            return;
        }
        if w.push(first_t_ns, rows).is_err() {
            // Non-finite rows: the pipeline reported the fault; start afresh.
            w.reset();
            return;
        }
        let end_ns = first_t_ns + ((rows.len() / channels.len().max(1)) as f64 * 1e9 / fs) as u64;
        if !w.due(end_ns) {
            return;
        }
        w.mark_updated(end_ns);
        if self.oma_busy.load(Ordering::Acquire) {
            Counters::inc(&self.shared.counters.oma_skipped);
            return;
        }
        let Ok(record) = w.record() else { return };
        if let Some(tx) = &self.oma_tx {
            self.oma_busy.store(true, Ordering::Release);
            let air = std::mem::take(&mut self.air_pending);
            let environment = json!(self.shared.live().environment);
            if let Err(e) = tx.try_send(OmaJob {
                record,
                t_ns: end_ns,
                environment,
                air,
            }) {
                // The readings wait for the next job.
                let job = match e {
                    std::sync::mpsc::TrySendError::Full(j)
                    | std::sync::mpsc::TrySendError::Disconnected(j) => j,
                };
                self.air_pending = job.air;
                self.oma_busy.store(false, Ordering::Release);
                Counters::inc(&self.shared.counters.oma_skipped);
            } else {
                self.shared.queues.oma.sent();
                if self.oma_wait {
                    // The analysis belongs to this point of the data: finish it
                    // before the data go on (crossings after it see its modes).
                    self.shared.liveness.waiting(Part::Pipeline, true);
                    while self.oma_busy.load(Ordering::Acquire)
                        && !self.shared.liveness.panicked().contains(&Part::Oma)
                    {
                        std::thread::sleep(Duration::from_millis(1));
                        self.shared.liveness.waiting(Part::Pipeline, true);
                    }
                    self.shared.liveness.waiting(Part::Pipeline, false);
                }
            }
        }
    }

    fn detected(&mut self, d: DetectedCrossing) {
        Counters::inc(&self.shared.counters.crossings);
        let step = d.step_hz.unwrap_or(self.cfg.live.nominal_step_hz);
        let input = CrossingInput {
            source: "response",
            id: format!("detected-{}", d.start_ns),
            t_ns: d.start_ns,
            mass_kg: self.cfg.live.default_mass_kg,
            step_hz: step,
            speed_mps: step * self.cfg.live.step_length_m,
            lane_y_m: 0.0,
            forward: true,
            measured_peak_mps2: d.peak_mps2,
            measured_mtvv_mps2: d.mtvv_mps2,
            walkers: None,
        };
        self.predict(input);
    }

    fn predict(&self, input: CrossingInput) {
        let tracked: Vec<(f64, f64)> = self
            .shared
            .live()
            .modes
            .iter()
            .map(|m| (m.frequency_hz, m.damping_ratio))
            .collect();
        let job = PredictJob { input, tracked };
        let sent = if self.oma_wait {
            self.shared.liveness.waiting(Part::Pipeline, true);
            let ok = self.predict_tx.send(job).is_ok();
            self.shared.liveness.waiting(Part::Pipeline, false);
            ok
        } else {
            self.predict_tx.try_send(job).is_ok()
        };
        if sent {
            self.shared.queues.predict.sent();
        } else {
            Counters::inc(&self.shared.counters.predictions_dropped);
        }
    }

    /// The source ended with `end`: flushes the pipeline and completes the
    /// source's summary line with every fault raised (source and pipeline).
    fn finish(&mut self, end: Result<String, String>) -> Result<String, String> {
        let mut events = Vec::new();
        self.pipeline.finish(&mut events);
        flush_class_time(&mut self.pipeline, self.history.as_ref());
        for e in events {
            self.event(e);
        }
        if !self.trials_seen {
            if let Some(d) = self.detector.finish() {
                self.detected(d);
            }
        }
        if self.pipeline.used_samples() == 0 {
            let msg = format!(
                "no usable data: {} block(s) read, none processed",
                Counters::get(&self.shared.counters.blocks)
            );
            eprintln!("spanwatch: {msg}");
            let now_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64);
            self.fault(now_ns, "no_usable_data", msg, None, json!({}));
            self.shared.live().no_usable_data = true;
        }
        end.map(|m| format!("{m}, {} faults", self.faults))
    }
}

/// Receives the next job, beating as a thread that waits on purpose; `None`
/// once the queue is closed.
fn next_job<T>(rx: &Receiver<T>, shared: &Shared, part: Part, depth: &QueueDepth) -> Option<T> {
    loop {
        shared.liveness.waiting(part, true);
        match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(job) => {
                depth.taken();
                shared.liveness.waiting(part, false);
                return Some(job);
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return None,
        }
    }
}

/// Where the OMA worker's results go besides the live snapshot.
struct OmaOutputs {
    rec: Option<RecorderTx>,
    alerts: Arc<AlertBus>,
    history: Option<HistoryTx>,
    /// The history database's baseline row, read when it was opened.
    stored_baseline: Option<BaselineRow>,
    fleet: Option<FleetTx>,
}

fn oma_worker(
    cell: Arc<ConfigCell>,
    rx: Receiver<OmaJob>,
    busy: Arc<AtomicBool>,
    shared: Arc<Shared>,
    out: OmaOutputs,
) {
    let OmaOutputs {
        rec,
        alerts,
        history,
        stored_baseline,
        fleet,
    } = out;
    let _alive = shared.liveness.enter(Part::Oma);
    let cfg = cell.get();
    let mut tracker = ModeTracker::new(cfg.oma.tracker.clone());
    let mut watch = ShiftWatch::new(
        cfg.bridge.modes.iter().map(|m| m.frequency_hz).collect(),
        cfg.live.tracked_mode_rel,
        cfg.live.modal_shift_rel,
    );
    let keeper = super::baseline::Keeper::new(&cfg.baseline, history.as_ref());
    let mut baseline = cfg
        .baseline
        .enabled
        .then(|| keeper.load(&cfg.baseline, stored_baseline));
    let mut last_t_ns = 0u64;
    let mut since_saved = 0usize;
    let mut said_sized = false;
    while let Some(job) = next_job(&rx, &shared, Part::Oma, &shared.queues.oma) {
        let cfg = cell.get();
        watch.set_thresholds(cfg.live.tracked_mode_rel, cfg.live.modal_shift_rel);
        if let Some(b) = baseline.as_mut() {
            if b.epoch() != cfg.baseline.epoch {
                let _ = super::log::events().write(
                    "baseline",
                    super::log::Level::Notice,
                    format_args!(
                        "baseline reset ([baseline] epoch {} -> {}): training anew",
                        b.epoch(),
                        cfg.baseline.epoch
                    ),
                );
                *b = crate::oma::baseline::Baseline::with_epoch(
                    cfg.baseline.numerics(),
                    cfg.baseline.epoch,
                );
                keeper.save(b, job.t_ns);
            }
            b.set_config(cfg.baseline.numerics());
            for &(t, c) in &job.air {
                b.temperature(t, c);
            }
        }
        let mut analysis = cfg.oma.analysis();
        let (ssi, derived) = analysis.ssi.sized_for(job.record.channels().len());
        if derived && !said_sized {
            said_sized = true;
            let _ = super::log::events().write(
                "oma",
                super::log::Level::Notice,
                format_args!(
                    "OMA: [oma.ssi] block_rows = {:?}, max_order = {:?} cannot work with {} channels: derived instead",
                    analysis.ssi.block_rows,
                    analysis.ssi.max_order,
                    job.record.channels().len()
                ),
            );
        }
        analysis.ssi = ssi;
        // One thread: the daemon's OMA already runs beside ingest, and
        // short-lived scoped threads gave glibc an arena each (the 1 h soak's
        // RSS rose from 71..83 MB to 85..117 MB and swung with it).
        let r = crate::oma::run_oma_on(&job.record, &analysis, 1);
        let mut res = match r {
            Ok(r) => r,
            Err(e) => {
                Counters::inc(&shared.counters.oma_failures);
                super::log::events().write(
                    "oma",
                    super::log::Level::Warning,
                    format_args!("OMA failed: {e}"),
                );
                busy.store(false, Ordering::Release);
                continue;
            }
        };
        Counters::inc(&shared.counters.oma_runs);
        Counters::stamp(&shared.counters.last_oma_unix_ms);
        last_t_ns = job.t_ns;
        tracker.update(job.t_ns, &mut res.modes);
        super::log::events().write(
            "oma-result",
            super::log::Level::Info,
            format_args!(
                "OMA of {:.0} s: {}",
                job.record.n_samples() as f64 / job.record.sample_rate_hz(),
                if res.modes.is_empty() {
                    format!("no mode ({:?})", res.reliability.verdict)
                } else {
                    res.modes
                        .iter()
                        .map(|m| {
                            format!("{:.3} Hz {:.2} %", m.frequency_hz, m.damping_ratio * 100.0)
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            ),
        );
        let mut rows = Vec::new();
        let mut entries = Vec::new();
        let mut phase_changed = false;
        // The output-only fallback sees every configured mode of the analysis at once.
        let pca_view = match baseline.as_mut() {
            Some(b) => {
                let freqs: Vec<(u64, f64)> = tracker
                    .tracks()
                    .iter()
                    .filter_map(|t| {
                        let p = t.latest().filter(|p| p.time_ns == job.t_ns)?;
                        let (r, kind) = watch.reference(t.id, p.frequency_hz);
                        Some((configured_mode(&cfg, r, kind)?, p.frequency_hz))
                    })
                    .collect();
                let was = b.output_only_model().is_none();
                let view = b.output_only(job.t_ns, &freqs);
                if was {
                    if let Some(m) = b.output_only_model() {
                        super::baseline::output_only_trained(m);
                    }
                }
                view
            }
            None => Vec::new(),
        };
        for t in tracker.tracks() {
            let Some(p) = t.latest() else { continue };
            let seen = p.time_ns == job.t_ns;
            let (reference_hz, reference) = watch.reference(t.id, p.frequency_hz);
            // The baseline is kept per configured mode (it survives a restart
            // that renumbers tracks); a track near none keeps its own.
            let key = configured_mode(&cfg, reference_hz, reference).unwrap_or(1000 + t.id);
            let assessed = match baseline.as_mut() {
                Some(b) if seen => {
                    let was = b.training(key);
                    let a = b.assess(key, job.t_ns, p.frequency_hz);
                    if was && !b.training(key) {
                        phase_changed = true;
                        let fallback = b.output_only_model().is_some_and(|m| m.keys.contains(&key));
                        super::baseline::trained(key, b.model(key), a.reason.as_deref(), fallback);
                    }
                    Some(a)
                }
                _ => None,
            };
            // No temperature model: the output-only view, when it has one.
            let assessed = match (assessed, pca_view.iter().find(|a| a.key == key)) {
                (Some(a), Some(p)) if a.state == "uncompensated" && p.state != "training" => {
                    Some(p.clone())
                }
                (a, _) => a,
            };
            let compensated = assessed.as_ref().filter(|a| a.state == "compensated");
            // Only tracks this analysis saw feed the watch; the others keep
            // their last row. The absolute rule holds until the baseline is trained.
            let absolute = if seen {
                watch.update(t.id, p.frequency_hz)
            } else {
                None
            };
            if seen {
                let m = res.modes.iter().find(|m| m.track_id == Some(t.id));
                entries.push(ModeEntry {
                    track: t.id,
                    mode: (key < 1000).then_some(key),
                    frequency_hz: p.frequency_hz,
                    damping_ratio: p.damping_ratio,
                    frequency_std_hz: m.map(|m| m.frequency_std_hz),
                    damping_std: m.map(|m| m.damping_std),
                    mac_reference: m.and_then(|m| mac_to_configured(&cfg, key, &m.shape)),
                    shape: m.map(|m| m.shape.0.clone()).unwrap_or_default(),
                    baseline_state: assessed.as_ref().map(|a| a.state.to_string()),
                    expected_hz: assessed.as_ref().and_then(|a| a.expected_hz),
                    structure_c: assessed.as_ref().and_then(|a| a.structure_temperature_c),
                    residual_rel: assessed.as_ref().and_then(|a| a.residual_rel),
                    shift_rel: assessed.as_ref().and_then(|a| a.shift_rel),
                    ewma_rel: assessed.as_ref().and_then(|a| a.ewma_rel),
                    limit_rel: assessed.as_ref().and_then(|a| a.limit_rel),
                    alert: assessed
                        .as_ref()
                        .is_some_and(|a| a.alert && a.state == "compensated")
                        || absolute.is_some(),
                });
            }
            rows.push(ModeRow {
                track: t.id,
                mode: configured_mode(&cfg, reference_hz, reference)
                    .map_or_else(|| format!("track-{}", t.id), |k| (k + 1).to_string()),
                frequency_hz: p.frequency_hz,
                damping_ratio: p.damping_ratio,
                first_frequency_hz: watch.first(t.id).unwrap_or(p.frequency_hz),
                reference_frequency_hz: reference_hz,
                reference,
                time_ns: p.time_ns,
                baseline: assessed.clone(),
            });
            if let Some(a) = compensated {
                if a.alert {
                    let shift = a.shift_rel.unwrap_or(f64::NAN);
                    let limit = a.limit_rel.unwrap_or(f64::NAN);
                    let basis = if a.method == "pca" {
                        "output-only (PCA) baseline, no temperature measured,".to_string()
                    } else {
                        format!(
                            "temperature-compensated baseline at {:.1} degC",
                            a.structure_temperature_c.unwrap_or(f64::NAN)
                        )
                    };
                    alerts.raise(modal_shift(
                        job.t_ns,
                        format!(
                            "mode track {}: {:.3} Hz, {:+.2} % from its {basis} {:.3} Hz (limits +-{:.2} %)",
                            t.id,
                            a.frequency_hz,
                            shift * 100.0,
                            a.expected_hz.unwrap_or(f64::NAN),
                            limit * 100.0
                        ),
                        json!({"track": t.id, "mode": key, "frequency_hz": a.frequency_hz, "relative_shift": shift, "residual_rel": a.residual_rel, "expected_frequency_hz": a.expected_hz, "compensated": true, "method": a.method, "note": if a.method == "pca" { a.reason.clone() } else { None }, "temperature_c": a.structure_temperature_c, "limits": [-limit, limit]}),
                    ));
                }
                continue;
            }
            if let Some(s) = absolute {
                alerts.raise(modal_shift(
                    job.t_ns,
                    format!(
                        "mode track {}: {:.3} Hz, {:+.1} % from its reference {:.3} Hz ({})",
                        t.id,
                        s.frequency_hz,
                        s.relative * 100.0,
                        s.reference_hz,
                        if s.reference == "config" { "the configured bridge mode" } else { "its first tracked value" }
                    ),
                    json!({"track": t.id, "frequency_hz": s.frequency_hz, "reference_frequency_hz": s.reference_hz, "reference": s.reference, "relative_shift": s.relative, "compensated": false, "baseline": assessed.as_ref().map_or(if cfg.baseline.enabled { "training" } else { "off" }, |a| a.state), "reason": assessed.as_ref().and_then(|a| a.reason.clone())}),
                ));
            }
        }
        let recorded = json!({"t_ns": job.t_ns, "modes": &rows});
        if let Some(f) = &fleet {
            f.modes(job.t_ns, recorded.clone());
        }
        if let Some(r) = &rec {
            r.json("/spanwatch/modes", "spanwatch.Modes", job.t_ns, recorded);
        }
        unique_mode_labels(&mut rows);
        shared.live().modes = rows;
        if let Some(h) = &history {
            h.send(crate::history::Entry::Oma(OmaEntry {
                t_ns: job.t_ns,
                window_s: job.record.n_samples() as f64 / job.record.sample_rate_hz(),
                channels: job.record.channels().len() as u32,
                air_c: job
                    .air
                    .back()
                    .map(|a| a.1)
                    .or_else(|| baseline.as_ref().and_then(|b| b.last_air_c())),
                environment: job.environment,
                modes: entries,
            }));
        }
        if let Some(b) = baseline.as_ref() {
            since_saved += 1;
            if phase_changed || since_saved >= super::baseline::SAVE_EVERY {
                keeper.save(b, job.t_ns);
                since_saved = 0;
            }
        }
        // Only now: a replay waiting for this analysis must see its modes.
        busy.store(false, Ordering::Release);
    }
    if let Some(b) = baseline.as_ref() {
        keeper.save(b, last_t_ns);
    }
}

/// The index of the configured mode a track's reference is (`watch.reference`),
/// if it is one.
/// One series per configured mode in `/metrics`: where two tracks are near
/// the same configured mode, the nearer keeps its number and the other is
/// labelled by its track.
fn unique_mode_labels(rows: &mut [ModeRow]) {
    let off = |r: &ModeRow| (r.frequency_hz - r.reference_frequency_hz).abs();
    for k in 0..rows.len() {
        let nearer = rows
            .iter()
            .enumerate()
            .any(|(j, r)| j != k && r.mode == rows[k].mode && (off(r), j) < (off(&rows[k]), k));
        if nearer {
            rows[k].mode = format!("track-{}", rows[k].track);
        }
    }
}

fn configured_mode(cfg: &Config, reference_hz: f64, reference: &str) -> Option<u64> {
    if reference != "config" {
        return None;
    }
    let i = cfg
        .bridge
        .modes
        .iter()
        .position(|m| m.frequency_hz == reference_hz)?;
    Some(i as u64)
}

/// MAC of an identified shape with configured mode `key`'s shape at the
/// vertical sensors the shape has (None: not a configured mode, a layout
/// taken from the recording, or fewer than two such sensors).
fn mac_to_configured(cfg: &Config, key: u64, shape: &crate::oma::Shape) -> Option<f64> {
    let mode = cfg.bridge.modes.get(usize::try_from(key).ok()?)?;
    let layout = cfg.sensors.layout(cfg.bridge.span_m)?;
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for (id, v) in &shape.0 {
        if let Some(s) = layout.iter().find(|s| &s.id == id && s.axis == "z") {
            got.push(*v);
            want.push(mode.shape.value(cfg.bridge.span_m, s.x_m, s.y_m));
        }
    }
    (got.len() >= 2)
        .then(|| crate::oma::mac_real(&got, &want))
        .filter(|m| m.is_finite())
}

/// A `modal_shift` alert (compensated or by the absolute rule).
fn modal_shift(t_ns: u64, message: String, detail: serde_json::Value) -> Alert {
    Alert {
        kind: "modal_shift",
        subkind: "frequency".into(),
        t_ns,
        channel: None,
        message,
        detail,
    }
}

fn predict_worker(
    cell: Arc<ConfigCell>,
    rx: Receiver<PredictJob>,
    shared: Arc<Shared>,
    rec: Option<RecorderTx>,
    alerts: Arc<AlertBus>,
    history: Option<HistoryTx>,
    fleet: Option<FleetTx>,
) {
    let _alive = shared.liveness.enter(Part::Predict);
    while let Some(PredictJob { input, tracked }) =
        next_job(&rx, &shared, Part::Predict, &shared.queues.predict)
    {
        let cfg = cell.get();
        let t_ns = input.t_ns;
        match compare(&cfg, input, &tracked) {
            Ok(c) => {
                Counters::inc(&shared.counters.predictions);
                if let Some(h) = &history {
                    h.send(crate::history::Entry::Crossing(CrossingRow {
                        t_ns,
                        crossing: c.input.id.clone(),
                        source: c.input.source.to_string(),
                        measured_mtvv_mps2: Some(c.input.measured_mtvv_mps2),
                        predicted_mtvv_mps2: Some(c.predicted_mtvv_mps2),
                        ratio: Some(c.ratio),
                        exceeded: c.exceeded,
                        detail: serde_json::to_value(&c).unwrap_or_default(),
                    }));
                }
                if c.design_check.beyond_guide {
                    Counters::inc(&shared.counters.crossings_beyond_guide);
                }
                let recorded = serde_json::to_value(&c).unwrap_or_default();
                if let Some(f) = &fleet {
                    f.crossing(t_ns, recorded.clone());
                }
                if let Some(r) = &rec {
                    r.json("/spanwatch/crossings", "spanwatch.Crossing", t_ns, recorded);
                }
                if c.exceeded {
                    Counters::inc(&shared.counters.predictions_exceeded);
                    alerts.raise(Alert {
                        kind: "prediction_exceeded",
                        subkind: c.input.source.into(),
                        t_ns,
                        channel: Some(cfg.sensors.comfort_channel.clone()),
                        message: format!(
                            "crossing {}: measured {:.3} m/s^2 is {:.2} x the predicted {:.3} m/s^2 (margin {:.0} %)",
                            c.input.id,
                            c.input.measured_mtvv_mps2,
                            c.ratio,
                            c.predicted_mtvv_mps2,
                            cfg.live.exceed_margin * 100.0
                        ),
                        detail: serde_json::to_value(&c).unwrap_or_default(),
                    });
                }
                super::log::events().write(
                    "crossing",
                    super::log::Level::Info,
                    format_args!(
                        "crossing {} ({}): measured {:.3} m/s^2, predicted {:.3} m/s^2 (x{:.2}{}), mode 1 at {:.2} Hz{}",
                        c.input.id,
                        c.input.source,
                        c.input.measured_mtvv_mps2,
                        c.predicted_mtvv_mps2,
                        c.ratio,
                        if c.exceeded { ", exceeded" } else { "" },
                        c.model_frequency_hz,
                        if c.model_from_oma { " (OMA)" } else { "" }
                    ),
                );
                shared.live().push_crossing(c);
            }
            Err(e) => {
                shared.live().push_fault(FaultRow {
                    t_ns,
                    kind: "prediction".into(),
                    description: e.to_string(),
                    channel: None,
                });
            }
        }
    }
}

/// The recorder's settings from the configuration (also on a reload).
fn rotate_options(cfg: &Config) -> RotateOptions {
    let r = &cfg.recording;
    RotateOptions {
        dir: r.dir.clone(),
        max_bytes: r.rotate_mb.saturating_mul(1 << 20),
        max_age: Duration::from_secs(r.rotate_minutes.saturating_mul(60)),
        flush_every: Duration::from_secs_f64(r.flush_s),
        writer: WriterOptions::default(),
        keep_bytes: (r.keep_gb > 0.0).then_some((r.keep_gb * 1e9) as u64),
        keep_age: (r.keep_days > 0.0).then(|| Duration::from_secs_f64(r.keep_days * 86_400.0)),
        storage: Default::default(),
    }
}

/// The bus the recorder raises its faults on: it is created after the
/// recorder (the bus records every alert through the recorder's queue), and
/// held weakly: a strong hold would keep the recorder's own queue open and
/// the recorder would never see it close at shutdown.
type LateBus = Arc<std::sync::OnceLock<std::sync::Weak<AlertBus>>>;

fn recorder_event(e: RecorderEvent, shared: &Shared, bus: &LateBus) {
    let raise = |subkind: &str, message: String, active: bool| {
        if active {
            shared.live().push_fault(FaultRow {
                t_ns: wall_ns(),
                kind: "recording".into(),
                description: message.clone(),
                channel: None,
            });
        }
        if let Some(b) = bus.get().and_then(|w| w.upgrade()) {
            b.raise(Alert {
                kind: "fault",
                subkind: subkind.into(),
                t_ns: wall_ns(),
                channel: None,
                message,
                detail: json!({"active": active}),
            });
        }
    };
    match e {
        RecorderEvent::Opened(p) => {
            Counters::inc(&shared.counters.recording_files);
            crate::log_info!("recording to {}", p.display());
            shared.live().recording = Some(p.display().to_string());
        }
        RecorderEvent::Failed {
            path,
            error,
            lost_blocks,
        } => {
            Counters::inc(&shared.counters.recorder_errors);
            let msg = format!(
                "recording stopped: {error}{}; {lost_blocks} unflushed block(s) lost; monitoring goes on, recording is retried",
                path.map(|p| format!(" ({})", p.display())).unwrap_or_default()
            );
            crate::log_err!("{msg}");
            {
                let mut l = shared.live();
                l.recorder_down = Some(super::state::RecorderDown {
                    error,
                    since_uptime_s: shared.started.elapsed().as_secs_f64(),
                });
                l.recording = None;
            }
            raise("recording", msg, true);
        }
        RecorderEvent::RetryFailed { error, next_in } => {
            Counters::inc(&shared.counters.recorder_errors);
            super::log::events().write(
                "recorder-retry",
                super::log::Level::Warning,
                format_args!(
                    "recording still down: {error}; next try in {} s",
                    next_in.as_secs()
                ),
            );
            if let Some(d) = shared.live().recorder_down.as_mut() {
                d.error = error;
            }
        }
        RecorderEvent::Resumed {
            path,
            down_s,
            lost_blocks,
        } => {
            let msg = format!(
                "recording resumed in {} after {down_s:.0} s down; {lost_blocks} block(s) not recorded",
                path.display()
            );
            crate::log_notice!("{msg}");
            shared.live().recorder_down = None;
            raise("recording", msg, false);
        }
        RecorderEvent::Pruned(p) => {
            Counters::inc(&shared.counters.recordings_pruned);
            crate::log_info!("retention: deleted {}", p.display());
        }
        RecorderEvent::PruneFailed(e) => {
            Counters::inc(&shared.counters.recorder_errors);
            crate::log_warn!("recorder: {e}");
        }
    }
}

/// Opens `[history] db` and starts its writer thread: the sender, the
/// stored baseline, the thread. Nothing when it is off; when the file
/// cannot be used, nothing and the reason in `history_down` (a logged
/// error, and a fault once the alert bus is up: `history_down_fault`).
fn start_history(
    cfg: &Config,
    shared: &Arc<Shared>,
) -> (
    Option<HistoryTx>,
    Option<BaselineRow>,
    Option<std::thread::JoinHandle<()>>,
) {
    if !cfg.history.enabled {
        return (None, None, None);
    }
    let down = |why: String| {
        crate::log_err!("history: {why}; monitoring goes on without a history");
        shared.live().history_down = Some(why);
        (None, None, None)
    };
    let store = match crate::history::Store::open(&cfg.history.db) {
        Ok(s) => s,
        Err(e) => return down(e.to_string()),
    };
    let stored = match store.baseline() {
        Ok(b) => b,
        Err(e) => {
            crate::log_warn!("history: baseline not readable: {e}");
            None
        }
    };
    let (tx, rx) = crate::history::writer::channel(cfg.history.queue);
    let _ = shared.history.set(tx.stats().clone());
    let stats = tx.stats().clone();
    let keep = (cfg.history.keep_days > 0.0).then_some((cfg.history.keep_days * 86_400e9) as u64);
    let join = std::thread::Builder::new()
        .name("history".into())
        .spawn(move || {
            let mut last_said: Option<Instant> = None;
            crate::history::writer::run(store, rx, stats, keep, |e| {
                // At most one line a minute: a full disk fails every commit.
                if last_said.is_none_or(|t| t.elapsed() >= Duration::from_secs(60)) {
                    last_said = Some(Instant::now());
                    crate::log_warn!("history: not written: {e}; monitoring goes on");
                }
            });
        });
    match join {
        Ok(j) => (Some(tx), stored, Some(j)),
        Err(e) => down(format!("writer thread: {e}")),
    }
}

/// The fault a history that could not be opened raises (subkind `history`),
/// in the faults table and to the hooks, so that an operator hears of it
/// rather than finding the database empty months later.
fn history_down_fault(shared: &Shared, alerts: &AlertBus, db: &std::path::Path) {
    let Some(why) = shared.live().history_down.clone() else {
        return;
    };
    let t_ns = wall_ns();
    let description = format!("history database not kept: {why}");
    shared.live().push_fault(FaultRow {
        t_ns,
        kind: "history".into(),
        description: description.clone(),
        channel: None,
    });
    alerts.raise(Alert {
        kind: "fault",
        subkind: "history".into(),
        t_ns,
        channel: None,
        message: description,
        detail: json!({"active": true, "db": db.display().to_string(), "error": why}),
    });
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

fn recorder_thread(
    mut r: Rotating,
    rx: Receiver<RecMsg>,
    shared: Arc<Shared>,
    bus: LateBus,
) -> Vec<PathBuf> {
    let _alive = shared.liveness.enter(Part::Recorder);
    let publish = |r: &Rotating| {
        let st = r.stats();
        let c = &shared.counters;
        c.recorded_blocks
            .store(st.recorded_blocks, std::sync::atomic::Ordering::Relaxed);
        c.recorder_lost_blocks
            .store(st.lost_blocks, std::sync::atomic::Ordering::Relaxed);
    };
    // Turns at least this often, so flushes, retries and the heartbeat go
    // on without data.
    let turn = Duration::from_millis(250);
    loop {
        shared.liveness.beat(Part::Recorder);
        let now = Instant::now();
        let got = rx.recv_timeout(turn);
        if got.is_ok() {
            shared.queues.recorder.taken();
        }
        let res = match got {
            Ok(RecMsg::Block(b)) => r.write_block(&b, now).map(|_| ()),
            Ok(RecMsg::Trial(t)) => r.write_trial(&t, now).map(|_| ()),
            Ok(RecMsg::Json {
                topic,
                schema,
                t_ns,
                value,
            }) => r.write_json(topic, schema, t_ns, &value, now).map(|_| ()),
            Ok(RecMsg::Options(o)) => {
                r.set_options(*o);
                Ok(())
            }
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => break,
        };
        r.flush_if_due(now);
        if let Err(e) = res {
            // A message the writer refuses (not the storage failing).
            Counters::inc(&shared.counters.recorder_errors);
            super::log::events().write(
                "recorder",
                super::log::Level::Warning,
                format_args!("recorder: message not recorded: {e}"),
            );
        }
        for e in r.take_events() {
            recorder_event(e, &shared, &bus);
        }
        publish(&r);
    }
    publish(&r);
    let (files, events) = r.finish();
    for e in events {
        recorder_event(e, &shared, &bus);
    }
    publish(&r);
    files
}

pub(crate) fn can_layout(s: &SourceConfig) -> Result<CanLayout, RunError> {
    match &s.can_layout {
        None => Ok(CanLayout::reference(s.can_scale)),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| RunError::ConfigFile {
                file: p.clone(),
                reason: format!("source.can_layout: cannot read: {e}"),
            })?;
            CanLayout::from_toml(&text).map_err(|e| RunError::ConfigFile {
                file: p.clone(),
                reason: format!("source.can_layout: {e}"),
            })
        }
    }
}

/// Runs the daemon until SIGTERM/SIGINT (or a replay's end with `at_end = "exit"`).
pub fn run(config: &std::path::Path) -> Result<(), RunError> {
    let cfg = Config::load(config)?;
    let Some(src) = cfg.source.clone() else {
        return Err(RunError::Config(crate::config::ConfigError::Invalid {
            file: config.to_path_buf(),
            key: "source".into(),
            line: None,
            reason: "`spanwatch run` needs a [source] section".into(),
        }));
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| RunError::Internal(format!("tokio runtime: {e}")))?;
    rt.block_on(main(config.to_path_buf(), Arc::new(cfg), src))
}

type SourceFn = Box<dyn FnOnce(&mut dyn Sink, &AtomicBool) -> Result<String, String> + Send>;

fn open_source(
    cfg: &Config,
    src: &SourceConfig,
    shared: &Arc<Shared>,
) -> Result<(SourceFn, CampaignInfo, Vec<Sensor>, bool), RunError> {
    let default_sensors = cfg
        .sensor_layout()
        .unwrap_or_else(|| crate::campaign::reference_layout(cfg.bridge.span_m));
    let live_info = CampaignInfo {
        format: crate::record::FORMAT_VERSION.into(),
        bridge: cfg.bridge.name.clone(),
        description: format!("spanwatch run ({} source)", src.kind),
        synthetic: false,
        extra: Default::default(),
    };
    let path = src.path.clone().unwrap_or_default();
    match src.kind.as_str() {
        "mcap" => {
            // The default configuration replays a recording that the
            // repository keeps as a recipe: generate it on first use.
            let recipe = path.with_extension("recipe.toml");
            if !path.exists() && recipe.is_file() {
                eprintln!(
                    "spanwatch: generating {} from {}",
                    path.display(),
                    recipe.display()
                );
                crate::synth::ensure_generated(&recipe).map_err(|e| RunError::NoInput {
                    path: recipe.clone(),
                    reason: e.to_string(),
                })?;
            }
            let s = McapSource::open(&path, src.speed).map_err(|e| RunError::NoInput {
                path: path.clone(),
                reason: e.source.to_string(),
            })?;
            let mut info = s.campaign().unwrap_or(live_info);
            info.description = format!(
                "spanwatch run, replay of {}: {}",
                path.display(),
                info.description
            );
            let sensors = s
                .sensors()
                .filter(|v| !v.is_empty())
                .unwrap_or(default_sensors);
            let f: SourceFn = Box::new(move |sink, stop| {
                let st = s.run(sink, stop);
                Ok(format!(
                    "replay ended: {} blocks, {} trials",
                    st.blocks, st.trials
                ))
            });
            Ok((f, info, sensors, true))
        }
        "candump" => {
            let layout = can_layout(src)?;
            if let Err(e) = std::fs::metadata(&path) {
                return Err(RunError::NoInput {
                    path,
                    reason: e.to_string(),
                });
            }
            let speed = src.speed;
            let f: SourceFn = Box::new(move |sink, stop| {
                crate::ingest::candump_source::run_candump(&path, &layout, speed, sink, stop)
                    .map(|st| format!("candump replay ended: {} blocks", st.blocks))
                    .map_err(|e| format!("{}: {e}", path.display()))
            });
            Ok((f, live_info, default_sensors, true))
        }
        "socketcan" => {
            let layout = can_layout(src)?;
            let iface = src.interface.clone().unwrap_or_default();
            let source = crate::ingest::can::socket::CanSource::open(&iface)
                .map_err(|e| RunError::Unavailable(format!("source socketcan: {e}")))?;
            let sync = crate::ingest::can::socket::CanSource::open(&iface)
                .map_err(|e| RunError::Unavailable(format!("source socketcan: {e}")))?;
            let shared = shared.clone();
            let f: SourceFn =
                Box::new(move |sink, stop| live_can(source, sync, &layout, sink, stop, &shared));
            Ok((f, live_info, default_sensors, false))
        }
        other => Err(RunError::Internal(format!("unknown source kind {other:?}"))),
    }
}

/// The live CAN loop: frames from the reader thread into the assembler, a
/// tick every 50 ms of silence (so a dead bus still yields gaps), SYNC
/// frames at 8 Hz.
fn live_can(
    source: crate::ingest::can::socket::CanSource,
    sync: crate::ingest::can::socket::CanSource,
    layout: &CanLayout,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
    _shared: &Arc<Shared>,
) -> Result<String, String> {
    use crate::ingest::can::assemble::LiveAssembler;
    use crate::ingest::can::frame::SyncFrame;
    let (tx, rx) = sync_channel(4096);
    let stop_reader = Arc::new(AtomicBool::new(false));
    let reader = crate::ingest::can::socket::spawn_reader(source, tx, stop_reader.clone())
        .map_err(|e| e.to_string())?;
    let mut asm = LiveAssembler::new(layout);
    let mut out = Vec::new();
    let mut st = crate::ingest::mcap_source::ReplayStats::default();
    let now_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0)
    };
    let mut next_sync = Instant::now();
    let result = loop {
        if stop.load(Ordering::Relaxed) {
            break Ok("stopped".to_string());
        }
        if Instant::now() >= next_sync {
            next_sync += Duration::from_millis(125);
            let _ = sync.send(
                &SyncFrame {
                    host_time_ns: now_ns(),
                }
                .encode(),
            );
        }
        sink.idle();
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(r) => asm.push(r.rx_ns, &r.frame, &mut out),
            // Silence by the monotonic clock: a wall-clock step gives up nothing.
            Err(RecvTimeoutError::Timeout) => asm.idle(&mut out),
            Err(RecvTimeoutError::Disconnected) => break Err("CAN reader stopped".to_string()),
        }
        if !crate::ingest::candump_source::forward(&mut out, sink, &mut st, now_ns()) {
            break Ok("stopped".to_string());
        }
    };
    stop_reader.store(true, Ordering::Relaxed);
    match reader.join() {
        Ok(Err(e)) => Err(e.to_string()),
        _ => result,
    }
}

/// Binds `http.listen`, writes `http.address_file`, and serves there.
async fn start_http(
    cfg: &Config,
    shared: &Arc<Shared>,
) -> Result<(tokio::task::JoinHandle<()>, std::net::SocketAddr), RunError> {
    let listener = tokio::net::TcpListener::bind(&cfg.http.listen)
        .await
        .map_err(|e| RunError::Unavailable(format!("http.listen {}: {e}", cfg.http.listen)))?;
    let addr = listener
        .local_addr()
        .map_err(|e| RunError::Unavailable(format!("http.listen: {e}")))?;
    if let Some(f) = &cfg.http.address_file {
        let tmp = f.with_extension("tmp");
        std::fs::write(&tmp, format!("{addr}\n"))
            .and_then(|_| std::fs::rename(&tmp, f))
            .map_err(|e| RunError::CantCreate(format!("http.address_file {}: {e}", f.display())))?;
    }
    let task = tokio::spawn(super::http::serve(
        Arc::new(listener),
        shared.clone(),
        cfg.http.max_connections,
    ));
    Ok((task, addr))
}

/// Everything a reload touches outside the threads that poll the cell.
struct Reloadable {
    file: PathBuf,
    cell: Arc<ConfigCell>,
    alerts: Arc<AlertBus>,
    http: tokio::task::JoinHandle<()>,
}

impl Reloadable {
    async fn reload(&mut self, shared: &Arc<Shared>) {
        let _ = notify::notify(&format!(
            "RELOADING=1\nMONOTONIC_USEC={}",
            notify::monotonic_usec()
        ));
        let old = self.cell.get();
        match Config::load(&self.file) {
            Err(e) => {
                Counters::inc(&shared.counters.config_reload_errors);
                crate::log_err!("reload refused, the running configuration stays: {e}");
                shared.live().config.last_reload_error = Some(e.to_string());
            }
            Ok(new) => {
                let (mut run, m) = super::reload::merge(&old, new);
                if run.http != old.http {
                    match start_http(&run, shared).await {
                        Ok((task, addr)) => {
                            self.http.abort();
                            self.http = task;
                            crate::log_info!("listening on http://{addr}");
                        }
                        Err(e) => {
                            crate::log_err!("reload: http not changed: {e}");
                            run.http = old.http.clone();
                        }
                    }
                }
                if run.alerts != old.alerts {
                    self.alerts.reconfigure(&run.alerts.hooks);
                }
                {
                    let mut l = shared.live();
                    l.config.pending_restart =
                        m.need_restart.iter().map(|s| s.to_string()).collect();
                    l.config.last_reload_error = None;
                    if let Some(c) = l.comfort_limits.as_mut() {
                        c.class_limits_mps2 = run.comfort.class_limits_mps2.clone();
                        c.en1990_limit_mps2 = run.comfort.en1990_limit_mps2;
                        c.crossing_metric = run.comfort.crossing_metric.clone();
                    }
                }
                self.cell.set(Arc::new(run));
                shared.live().config.generation = self.cell.generation();
                Counters::inc(&shared.counters.config_reloads);
                crate::log_notice!(
                    "reloaded {}: applied [{}]{}",
                    self.file.display(),
                    m.applied.join(", "),
                    if m.need_restart.is_empty() {
                        String::new()
                    } else {
                        format!(
                            "; changed but kept until a restart: [{}]",
                            m.need_restart.join(", ")
                        )
                    }
                );
            }
        }
        let _ = notify::notify("READY=1");
    }
}

async fn main(file: PathBuf, cfg: Arc<Config>, src: SourceConfig) -> Result<(), RunError> {
    let shared = Arc::new(Shared::new());
    let cell = Arc::new(ConfigCell::new(cfg.clone()));
    let (source_fn, campaign, sensors, replay) = open_source(&cfg, &src, &shared)?;
    let oma_wait = replay && src.speed == 0.0;
    {
        let mut l = shared.live();
        l.source = format!(
            "{}{}",
            src.kind,
            src.path
                .as_ref()
                .map(|p| format!(" {}", p.display()))
                .unwrap_or_default()
        );
        l.config.file = file.display().to_string();
        l.comfort_limits = Some(super::state::ComfortLimitsInfo {
            channel: cfg.sensors.comfort_channel.clone(),
            class_limits_mps2: cfg.comfort.class_limits_mps2.clone(),
            en1990_limit_mps2: cfg.comfort.en1990_limit_mps2,
            crossing_metric: cfg.comfort.crossing_metric.clone(),
            rms_window_s: cfg.processing.rms_window_s,
        });
    }

    // Recorder.
    let late_bus: LateBus = Arc::default();
    let mut recorder_join = None;
    let recorder = if cfg.recording.enabled {
        let r = Rotating::new(rotate_options(&cfg), campaign, sensors).map_err(|e| {
            RunError::CantCreate(format!(
                "recording.dir {}: {e}",
                cfg.recording.dir.display()
            ))
        })?;
        let (tx, rx) = sync_channel(RECORDER_QUEUE);
        let (sh, bus) = (shared.clone(), late_bus.clone());
        recorder_join = Some(
            std::thread::Builder::new()
                .name("recorder".into())
                .spawn(move || recorder_thread(r, rx, sh, bus))
                .map_err(|e| RunError::Internal(e.to_string()))?,
        );
        Some(RecorderTx {
            tx,
            wait: replay,
            shared: shared.clone(),
        })
    } else {
        None
    };

    // History database: opened before any data, so that a bad file is said
    // at start; a database that cannot be opened costs the history, never
    // the monitoring.
    let (history, stored_baseline, history_join) = start_history(&cfg, &shared);

    // Fleet messages (MQTT): an outbox that cannot be opened costs them,
    // never the monitoring.
    let fleet = if cfg.mqtt.enabled {
        match super::fleet::start(&cfg, &shared) {
            Ok(f) => Some(f),
            Err(e) => {
                crate::log_err!("mqtt: {e}; no fleet messages are sent");
                None
            }
        }
    } else {
        None
    };
    let fleet_tx = fleet.as_ref().map(|f| f.sender());

    let rec_for_alerts = recorder.clone();
    let history_for_alerts = history.clone();
    let fleet_for_alerts = fleet_tx.clone();
    let record_alert: Option<super::hooks::RecordAlert> =
        (rec_for_alerts.is_some() || history_for_alerts.is_some() || fleet_for_alerts.is_some())
            .then(|| {
                let r = std::sync::Mutex::new(rec_for_alerts);
                Box::new(move |a: &Alert| {
                    if let Some(f) = &fleet_for_alerts {
                        f.alert(a.kind, a.t_ns, serde_json::to_value(a).unwrap_or_default());
                    }
                    let detail = serde_json::to_value(&a.detail).unwrap_or_default();
                    if let Some(h) = &history_for_alerts {
                        h.send(crate::history::Entry::Alert(AlertRow {
                            t_ns: a.t_ns,
                            kind: a.kind.to_string(),
                            subkind: a.subkind.clone(),
                            channel: a.channel.clone(),
                            message: a.message.clone(),
                            detail,
                        }));
                    }
                    if let Ok(r) = r.lock() {
                        if let Some(r) = r.as_ref() {
                            r.json(
                                "/spanwatch/alerts",
                                "spanwatch.Alert",
                                a.t_ns,
                                serde_json::to_value(a).unwrap_or_default(),
                            );
                        }
                    }
                }) as super::hooks::RecordAlert
            });
    let alerts = Arc::new(AlertBus::start(
        &cfg.alerts.hooks,
        shared.clone(),
        &tokio::runtime::Handle::current(),
        record_alert,
    ));
    let _ = late_bus.set(Arc::downgrade(&alerts));
    history_down_fault(&shared, &alerts, &cfg.history.db);

    // Workers.
    let oma_busy = Arc::new(AtomicBool::new(false));
    let oma_tx = if cfg.live.oma {
        let (tx, rx) = sync_channel(1);
        let (c, b, s) = (cell.clone(), oma_busy.clone(), shared.clone());
        let out = OmaOutputs {
            rec: recorder.clone(),
            alerts: alerts.clone(),
            history: history.clone(),
            stored_baseline,
            fleet: fleet_tx.clone(),
        };
        std::thread::Builder::new()
            .name("oma".into())
            .spawn(move || oma_worker(c, rx, b, s, out))
            .map_err(|e| RunError::Internal(e.to_string()))?;
        Some(tx)
    } else {
        None
    };
    let (predict_tx, prx) = sync_channel(PREDICT_QUEUE);
    {
        let (c, s, r, a, h, f) = (
            cell.clone(),
            shared.clone(),
            recorder.clone(),
            alerts.clone(),
            history.clone(),
            fleet_tx.clone(),
        );
        std::thread::Builder::new()
            .name("predict".into())
            .spawn(move || predict_worker(c, prx, s, r, a, h, f))
            .map_err(|e| RunError::Internal(e.to_string()))?;
    }

    // HTTP before the source, so that a port in use fails before any data.
    let (http_task, addr) = start_http(&cfg, &shared).await?;
    crate::log_notice!(
        "spanwatch {} starting: configuration {}, bridge {:?}, source {}, recording {}, history {}, {} hook(s), listening on http://{addr}",
        env!("CARGO_PKG_VERSION"),
        file.display(),
        cfg.bridge.name,
        shared.live().source,
        if cfg.recording.enabled {
            cfg.recording.dir.display().to_string()
        } else {
            "off".into()
        },
        if history.is_some() {
            cfg.history.db.display().to_string()
        } else {
            "off".into()
        },
        cfg.alerts.hooks.len(),
    );

    // Source thread.
    let stop = Arc::new(AtomicBool::new(false));
    let (itx, irx) = sync_channel::<Ingest>(INGEST_QUEUE);
    {
        let stop = stop.clone();
        let sh = shared.clone();
        std::thread::Builder::new()
            .name("source".into())
            .spawn(move || {
                let _alive = sh.liveness.enter(Part::Source);
                let r = {
                    let mut sink = DaemonSink {
                        tx: itx.clone(),
                        stop: stop.clone(),
                        replay,
                        shared: sh.clone(),
                    };
                    source_fn(&mut sink, &stop)
                };
                if itx.send(Ingest::End(r)).is_ok() {
                    sh.queues.ingest.sent();
                }
            })
            .map_err(|e| RunError::Internal(e.to_string()))?;
    }

    // Pipeline thread.
    let (done_tx, mut done_rx) = tokio::sync::mpsc::channel::<Result<String, String>>(2);
    let pipeline_join = {
        let mut stages = Stages {
            pipeline: Pipeline::new(
                &cfg,
                PipelineOptions {
                    emit_decimated: true,
                    capture_trials: false,
                    ..PipelineOptions::default()
                },
            ),
            detector: CrossingDetector::new(DetectorConfig::from_config(&cfg)),
            oma_gate: CrossingDetector::new(DetectorConfig::from_config(&cfg)),
            trials_seen: false,
            recent_trials: std::collections::VecDeque::new(),
            window: None,
            comfort_col: None,
            channels: None,
            events: Vec::new(),
            faults: 0,
            rms_record_every_ns: (1e9 / cfg.recording.rms_hz) as u64,
            next_rms_record_ns: 0,
            recorder,
            alerts: alerts.clone(),
            shared: shared.clone(),
            oma_tx,
            oma_busy,
            oma_wait,
            predict_tx,
            air_sensor: None,
            air_pending: std::collections::VecDeque::new(),
            next_class_flush_ns: 0,
            history,
            generation: cell.generation(),
            cell: cell.clone(),
            cfg: cfg.clone(),
        };
        let sh = shared.clone();
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("pipeline".into())
            .spawn(move || {
                let _alive = sh.liveness.enter(Part::Pipeline);
                loop {
                    sh.beat();
                    let got = irx.recv_timeout(Duration::from_millis(500));
                    if got.is_ok() {
                        sh.queues.ingest.taken();
                    }
                    match got {
                        Ok(Ingest::Item(item, t)) => stages.item(item, t),
                        Ok(Ingest::End(r)) => {
                            let r = stages.finish(r);
                            sh.live().source_done = true;
                            let _ = done_tx.blocking_send(r);
                        }
                        Err(RecvTimeoutError::Timeout) => stages.refresh(),
                        // The source is gone (a replay that ended): idle,
                        // still turning, until the daemon is stopped.
                        Err(RecvTimeoutError::Disconnected) if !stop.load(Ordering::Relaxed) => {
                            std::thread::sleep(Duration::from_millis(500));
                        }
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                }
                // Dropping `stages` closes the recorder's queue: it finishes the file.
            })
            .map_err(|e| RunError::Internal(e.to_string()))?
    };

    let mut reloadable = Reloadable {
        file: file.clone(),
        cell: cell.clone(),
        alerts: alerts.clone(),
        http: http_task,
    };
    let _ = notify::notify("READY=1\nSTATUS=running");
    if notify::enabled() {
        // `systemctl status` shows the last STATUS=: comfort, last crossing, lag.
        let sh = shared.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(5));
            loop {
                tick.tick().await;
                let line = sh.live().status_line();
                let _ = notify::notify(&format!("STATUS={line}"));
            }
        });
    }
    if let Some(iv) = notify::watchdog_interval() {
        let sh = shared.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(iv / 2);
            loop {
                tick.tick().await;
                // Only a daemon whose every thread is alive earns a ping; a
                // recorder that cannot write is not one a restart would mend.
                if sh.liveness.troubles().is_empty() {
                    let _ = notify::notify("WATCHDOG=1");
                }
            }
        });
    }

    use tokio::signal::unix::{signal, SignalKind};
    let sig = |k: SignalKind, name: &str| {
        signal(k).map_err(|e| RunError::Internal(format!("{name} handler: {e}")))
    };
    let mut term = sig(SignalKind::terminate(), "SIGTERM")?;
    let mut int = sig(SignalKind::interrupt(), "SIGINT")?;
    let mut hup = sig(SignalKind::hangup(), "SIGHUP")?;
    let mut check = tokio::time::interval(Duration::from_secs(1));
    let mut failure = None;
    loop {
        tokio::select! {
            _ = term.recv() => { crate::log_notice!("SIGTERM: stopping"); break }
            _ = int.recv() => { crate::log_notice!("SIGINT: stopping"); break }
            _ = hup.recv() => reloadable.reload(&shared).await,
            _ = check.tick() => {
                // A dead thread is not monitoring: exit non-zero so that
                // systemd restarts the daemon.
                if let Some(p) = shared.liveness.panicked().first() {
                    failure = Some(RunError::Internal(format!("the {} thread panicked", p.name())));
                    break;
                }
            }
            r = done_rx.recv() => match r {
                Some(Ok(msg)) => {
                    crate::log_notice!("{msg}");
                    if !replay {
                        failure = Some(RunError::Unavailable(format!("live source ended: {msg}")));
                        break;
                    }
                    if src.at_end == "exit" {
                        break;
                    }
                }
                Some(Err(e)) => {
                    failure = Some(RunError::Unavailable(format!("source failed: {e}")));
                    break;
                }
                None => break,
            },
        }
    }
    let _ = notify::notify("STOPPING=1");
    stop.store(true, Ordering::Relaxed);
    // A second SIGTERM/SIGINT while draining changes nothing: the drain is
    // bounded (the source stops within 100 ms, the queues hold seconds).
    let pj = tokio::task::spawn_blocking(move || pipeline_join.join());
    let _ = pj.await;
    // The bus holds a recorder handle (alerts are recorded): let it go so
    // that the recorder sees its queue close once the workers are done.
    drop(reloadable);
    drop(alerts);
    if let Some(j) = history_join {
        // The last senders (the OMA worker saving the baseline) end once the
        // pipeline has: the writer commits what they sent and stops.
        if tokio::task::spawn_blocking(move || j.join())
            .await
            .map_or(true, |r| r.is_err())
        {
            crate::log_err!("the history writer panicked; the database holds what it committed");
        }
    }
    if let Some(j) = recorder_join {
        match tokio::task::spawn_blocking(move || j.join()).await {
            Ok(Ok(files)) => {
                for f in files {
                    crate::log_info!("recorded {}", f.display());
                }
            }
            _ => crate::log_err!(
                "the recorder thread panicked; its last file reads up to its last flush"
            ),
        }
    }
    drop(fleet_tx);
    if let Some(f) = fleet {
        // Last: the workers' messages are in; the broker gets a few seconds
        // to take what is pending, the rest stays in the outbox.
        let _ = tokio::task::spawn_blocking(move || f.stop()).await;
    }
    let c = &shared.counters;
    crate::log_notice!(
        "stopped: {} blocks processed, {} dropped at ingest, {} recorded, {} not recorded, {} alerts",
        Counters::get(&c.blocks),
        Counters::get(&c.ingest_dropped),
        Counters::get(&c.recorded_blocks),
        Counters::get(&c.recorder_lost_blocks) + Counters::get(&c.recorder_dropped),
        Counters::get(&c.alerts),
    );
    match failure {
        Some(f) => Err(f),
        None if src.at_end == "exit" && shared.live().no_usable_data => Err(RunError::Data {
            path: src.path.clone().unwrap_or_default(),
            reason: "no usable data (see the faults)".into(),
        }),
        None => Ok(()),
    }
}

/// The source thread's end of the ingest queue. A replay waits for the
/// pipeline (backpressure; the source says it waits on purpose); a live
/// source never does: a block the pipeline cannot take is dropped and
/// counted, and the pipeline sees the seq gap.
struct DaemonSink {
    tx: SyncSender<Ingest>,
    stop: Arc<AtomicBool>,
    replay: bool,
    shared: Arc<Shared>,
}

impl Sink for DaemonSink {
    fn put(&mut self, item: SourceItem) -> bool {
        if self.stop.load(Ordering::Relaxed) {
            return false;
        }
        self.shared.liveness.beat(Part::Source);
        let m = Ingest::Item(item, Instant::now());
        if self.replay {
            self.shared.liveness.waiting(Part::Source, true);
            let ok = self.tx.send(m).is_ok();
            self.shared.liveness.waiting(Part::Source, false);
            if ok {
                self.shared.queues.ingest.sent();
            }
            ok
        } else {
            match self.tx.try_send(m) {
                Ok(()) => {
                    self.shared.queues.ingest.sent();
                    true
                }
                Err(TrySendError::Full(_)) => {
                    Counters::inc(&self.shared.counters.ingest_dropped);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            }
        }
    }

    fn idle(&mut self) {
        self.shared.liveness.beat(Part::Source);
    }
}

#[cfg(test)]
mod tests {
    use super::walkers_during;

    #[test]
    fn walkers_are_the_trial_windows_that_overlap_the_crossing() {
        const S: u64 = 1_000_000_000;
        // A crossing 10-20 s; a walker before it, two during it (one
        // entering before, one leaving after), one just after.
        let trials = [
            (0, 10 * S),
            (10 * S, 20 * S),
            (8 * S, 12 * S),
            (19 * S, 30 * S),
            (20 * S, 25 * S),
        ];
        assert_eq!(walkers_during(&trials, 10 * S, 20 * S), 3);
        assert_eq!(walkers_during(&trials[..2], 10 * S, 20 * S), 1);
        // Its own message not seen (a crossing from a lost message): 1.
        assert_eq!(walkers_during(&[], 10 * S, 20 * S), 1);
    }
}
