//! The one pipeline shared by the daemon and the replay tools: blocks in,
//! events out.
//!
//! ```text
//! block -> bounds -> fault check -> segments -> SignalChain (band-pass,
//!          running RMS, peak, MTVV | anti-alias + decimate) -> comfort
//!          trackers, crossings, channel statistics, decimated rows (OMA,
//!          trial captures)
//!       -> channel health (stuck, dead, clipped)
//! ```
//!
//! Invariant: no stateful stage ever sees two samples that were not adjacent
//! in time. A fault cuts the stream; the chain restarts on the next segment.
//! Nothing a block declares can make the pipeline fail: a block outside the
//! bounds or a stream the configuration cannot process is a fault and is
//! skipped, and everything else goes on being processed.

pub mod bounds;
pub mod capture;
pub mod crossings;
pub mod environment;
pub mod faults;
pub mod health;

use crate::block::AccelBlock;
use crate::campaign::Trial;
use crate::comfort::{ClassChange, ComfortLimits, ComfortTracker, CrossingComfort};
use crate::config::{Config, ProcessingConfig};
use crate::dsp::{ChainConfig, ChainOutput, SignalChain};
use bounds::StreamError;
use capture::{CaptureBuffer, TrialCapture};
use crossings::{CrossingFigures, CrossingTracker, IntervalStats};
use faults::{Fault, FaultChecker};
use health::{ChannelHealth, HealthKind};
use serde::Serialize;
use std::sync::Arc;

/// What the pipeline tells its consumers (recorder, metrics, alerts, reports).
#[derive(Debug, Clone)]
pub enum Event {
    /// Running RMS of every channel at `t_ns` (one per publish interval).
    Rms {
        t_ns: u64,
        rms: Arc<[f64]>,
        /// The frequency-weighted running RMS (`[processing] weighting`),
        /// when the stream is weighted.
        weighted: Option<WeightedRms>,
    },
    /// A channel entered another comfort class.
    Comfort {
        channel: String,
        change: ClassChange,
        t_ns: u64,
    },
    Fault(Fault),
    /// A walking trial's window has closed.
    Crossing(Box<CrossingResult>),
    /// Decimated raw rows (OMA input) starting at `first_t_ns`; `fresh` means
    /// not contiguous with the previous rows.
    Decimated {
        first_t_ns: u64,
        sample_rate_hz: f64,
        channels: Arc<[String]>,
        rows: Vec<f64>,
        fresh: bool,
    },
}

#[derive(Debug, Clone, Serialize)]
pub struct CrossingResult {
    #[serde(flatten)]
    pub figures: CrossingFigures,
    /// Verdict on the comfort channel.
    pub comfort: Option<CrossingComfort>,
    #[serde(skip)]
    pub capture: Option<TrialCapture>,
}

/// Whole-stream statistics of one channel (band-passed signal).
#[derive(Debug, Clone, Serialize)]
pub struct ChannelStats {
    pub id: String,
    /// RMS over the stream, from the mean of the running mean squares at
    /// each publish tick (equal to the plain RMS but for the first window).
    pub rms_mps2: f64,
    pub peak_mps2: f64,
    pub mtvv_mps2: f64,
    pub seconds: f64,
    /// Frequency-weighted figures, when the stream was weighted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weighted: Option<WeightedStats>,
}

/// The weighted running RMS of each channel at one tick, and each
/// channel's weighting.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightedRms {
    pub weightings: Arc<[crate::dsp::Weighting]>,
    pub rms: Arc<[f64]>,
}

/// A channel's frequency-weighted figures over a stream.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WeightedStats {
    pub weighting: crate::dsp::Weighting,
    pub rms_mps2: f64,
    /// Max of the weighted 1 s running RMS.
    pub mtvv_mps2: f64,
    /// Vibration dose value (m/s^1.75).
    pub vdv: f64,
}

#[derive(Debug, Clone)]
pub struct PipelineOptions {
    pub emit_decimated: bool,
    /// Keep each trial's decimated signals (for identification/diagnosis).
    pub capture_trials: bool,
    /// Decimated history kept before a trial's entry and after its exit (s).
    pub capture_before_s: f64,
    pub capture_after_s: f64,
    /// Run the comfort branch (band-pass, running RMS, peak, MTVV: `Rms`,
    /// `Comfort` and `Crossing` events, channel figures). Off, the chain
    /// only decimates; every fault and health check is the same.
    pub comfort: bool,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            emit_decimated: false,
            capture_trials: true,
            capture_before_s: 1.0,
            capture_after_s: 5.0,
            comfort: true,
        }
    }
}

struct Stream {
    channels: Arc<[String]>,
    rate: f64,
    chain: SignalChain,
    out: ChainOutput,
    crossings: CrossingTracker,
    capture: CaptureBuffer,
    comfort: Vec<ComfortTracker>,
    comfort_channel: Option<usize>,
    sum_ms: Vec<f64>,
    ticks: u64,
    peak: Vec<f64>,
    mtvv: Vec<f64>,
    samples: u64,
    interval_start_ns: Option<u64>,
    decim_fresh: bool,
    /// Intervals ending before this time are not counted: the filters are
    /// still settling after a (re)start and the running RMS is still filling.
    warm_until_ns: u64,
    warm_ns: u64,
    /// Crossings whose figures are complete but whose capture is not yet.
    waiting: Vec<CrossingFigures>,
    captures_on: bool,
    /// Per channel, when the stream is weighted.
    weightings: Arc<[crate::dsp::Weighting]>,
    w_sum_ms: Vec<f64>,
    w_mtvv: Vec<f64>,
    /// The VDV integrand at the end of the warm-up, taken off the total.
    w_fourth_warm: Option<Vec<f64>>,
    class_days: crate::comfort::ClassDays,
}

pub struct Pipeline {
    chain_template: ChainConfig,
    processing: ProcessingConfig,
    limits: ComfortLimits,
    comfort_channel: String,
    opts: PipelineOptions,
    faults: FaultChecker,
    health: Option<ChannelHealth>,
    environment: environment::Environment,
    env_changes: Vec<environment::Change>,
    stream: Option<Stream>,
    /// The layout (rate, channels) whose blocks are being skipped: its
    /// fault was reported when the run of them began.
    skipping: Option<(f64, Arc<[String]>)>,
    skipped_blocks: u64,
    /// Samples that reached the signal chain, over all streams.
    used_samples: u64,
    /// Streams that ended with a layout change, kept for the final report.
    finished: Vec<Vec<ChannelStats>>,
    /// Each configured sensor's axis, for its weighting.
    axes: std::collections::HashMap<String, String>,
    /// Time in each comfort class per day and channel since the last
    /// [`Pipeline::take_class_days`].
    class_days: crate::comfort::ClassDays,
    /// Trials announced before the first block of their stream.
    pending_trials: Vec<Trial>,
    fault_buf: Vec<Fault>,
}

impl Pipeline {
    pub fn new(cfg: &Config, opts: PipelineOptions) -> Pipeline {
        let p = &cfg.resolved_processing();
        let mut chain = ChainConfig::new(1);
        chain.band_low_hz = p.bandpass_low_hz;
        chain.band_high_hz = p.bandpass_high_hz;
        chain.band_order = p.bandpass_order;
        chain.rms_window_s = p.rms_window_s;
        chain.rms_report_interval_s = 1.0 / p.rms_publish_hz;
        Pipeline {
            chain_template: chain,
            processing: p.clone(),
            limits: ComfortLimits::from_config(&cfg.comfort),
            comfort_channel: cfg.sensors.comfort_channel.clone(),
            opts,
            faults: FaultChecker::new(),
            health: cfg.health.enabled.then(|| ChannelHealth::new(&cfg.health)),
            environment: environment::Environment::new(cfg.environment.stale_s),
            env_changes: Vec::new(),
            stream: None,
            skipping: None,
            skipped_blocks: 0,
            used_samples: 0,
            finished: Vec::new(),
            axes: cfg
                .sensor_layout()
                .unwrap_or_default()
                .into_iter()
                .map(|s| (s.id, s.axis))
                .collect(),
            class_days: crate::comfort::ClassDays::default(),
            pending_trials: Vec::new(),
            fault_buf: Vec::new(),
        }
    }

    pub fn comfort_limits(&self) -> &ComfortLimits {
        &self.limits
    }

    /// New comfort limits (a configuration reload): the running stream
    /// keeps its filters, RMS windows and classes; the next values are
    /// judged against the new limits.
    pub fn set_comfort_limits(&mut self, limits: ComfortLimits) {
        if let Some(s) = self.stream.as_mut() {
            for t in &mut s.comfort {
                t.set_limits(limits.clone());
            }
        }
        self.limits = limits;
    }

    /// New `[health]` settings (a configuration reload): thresholds change
    /// for the running stream, each channel keeps its state (a channel
    /// stuck stays stuck without a second fault); disabling drops the
    /// checks and their states, enabling starts them afresh.
    pub fn set_health(&mut self, cfg: &crate::config::HealthConfig) {
        match (&mut self.health, cfg.enabled) {
            (Some(h), true) => h.set_config(cfg),
            (None, true) => self.health = Some(ChannelHealth::new(cfg)),
            (_, false) => self.health = None,
        }
    }

    /// An environmental reading (`/environment`, already checked): it holds
    /// until the next of its sensor; a stale sensor that reports recovers.
    pub fn environment_reading(&mut self, r: crate::campaign::EnvReading, events: &mut Vec<Event>) {
        self.environment.reading(r, &mut self.env_changes);
        self.env_events(events);
    }

    /// The environmental sensors seen, each with its latest reading.
    pub fn environment(&self) -> &environment::Environment {
        &self.environment
    }

    /// New `[environment]` settings (a configuration reload).
    pub fn set_environment(&mut self, cfg: &crate::config::EnvironmentConfig) {
        self.environment.set_stale_s(cfg.stale_s);
    }

    fn env_events(&mut self, events: &mut Vec<Event>) {
        events.extend(self.env_changes.drain(..).map(|(sensor, active, t_ns)| {
            Event::Fault(Fault::EnvironmentStale {
                t_ns,
                sensor,
                active,
            })
        }));
    }

    /// The channel health states active now (channel, state).
    pub fn health_active(&self) -> Vec<(String, HealthKind)> {
        self.health.as_ref().map_or_else(Vec::new, |h| h.active())
    }

    /// Blocks skipped because their stream could not be processed
    /// (`Fault::UnusableStream`).
    pub fn skipped_blocks(&self) -> u64 {
        self.skipped_blocks
    }

    /// Samples (rows) that reached the signal chain: 0 means the input held
    /// no usable data at all.
    pub fn used_samples(&self) -> u64 {
        self.used_samples
    }

    /// A walking trial starts (its `/campaign/trial` message arrived).
    pub fn trial(&mut self, trial: Trial) {
        match self.stream.as_mut() {
            Some(s) => {
                s.capture.start(&trial);
                s.crossings.start(trial);
            }
            None => self.pending_trials.push(trial),
        }
    }

    /// Processes one block; events are appended to `events`. Never fails:
    /// what cannot be processed is reported as a fault and skipped. Returns
    /// whether the block was processed (well formed, of a usable stream).
    pub fn push(&mut self, block: &AccelBlock, events: &mut Vec<Event>) -> bool {
        let well_formed = bounds::check_block(block).is_ok();
        let mut opened = None;
        if well_formed && !self.stream.as_ref().is_some_and(|s| s.carries(block)) {
            if self
                .skipping
                .as_ref()
                .is_some_and(|(r, c)| *r == block.sample_rate_hz && c[..] == block.channels[..])
            {
                self.skip(block);
                return false;
            }
            match self.open_stream(block) {
                Ok(s) => opened = Some(s),
                Err(e) => {
                    events.push(Event::Fault(Fault::UnusableStream {
                        t_ns: block.first_sample_ns,
                        seq: block.seq,
                        sample_rate_hz: block.sample_rate_hz,
                        channels: block.n_channels(),
                        key: e.key().map(str::to_owned),
                        reason: e.to_string(),
                    }));
                    self.skipping = Some((block.sample_rate_hz, block.channels.clone()));
                    self.skip(block);
                    return false;
                }
            }
        }
        if well_formed {
            self.skipping = None;
        }
        self.fault_buf.clear();
        let segments = self.faults.check(block, &mut self.fault_buf);
        for f in self.fault_buf.drain(..) {
            if let Some(s) = self.stream.as_mut() {
                s.crossings.interrupt(f.t_ns());
            }
            events.push(Event::Fault(f));
        }
        if !well_formed {
            return false;
        }
        if let Some(s) = opened {
            self.close_stream(events);
            self.stream = Some(s);
            for t in std::mem::take(&mut self.pending_trials) {
                self.trial(t);
            }
        }
        if let Some(h) = self.health.as_mut() {
            h.push(block, &mut self.fault_buf);
            events.extend(self.fault_buf.drain(..).map(Event::Fault));
        }
        self.environment
            .advance(block.end_ns(), &mut self.env_changes);
        self.env_events(events);
        let s = self
            .stream
            .as_mut()
            .expect("opened above or carrying the block");
        for seg in segments {
            if seg.fresh {
                s.chain.reset();
                s.warm_until_ns = block.sample_time_ns(seg.start).saturating_add(s.warm_ns);
                s.interval_start_ns = None;
                s.decim_fresh = true;
                s.capture.interrupt();
                if s.samples > 0 {
                    s.crossings.interrupt(block.sample_time_ns(seg.start));
                }
            }
            if s.process(block, seg.start, seg.end, &self.opts, events)
                .is_err()
            {
                // Unreachable after the bounds (the chain only refuses a
                // ragged block); kept as a fault rather than a panic.
                events.push(Event::Fault(Fault::BadBlock {
                    t_ns: block.first_sample_ns,
                    seq: block.seq,
                    reason: "refused by the signal chain".into(),
                }));
                break;
            }
            self.used_samples += (seg.end - seg.start) as u64;
            s.emit_complete(&self.limits, events);
        }
        true
    }

    /// A block that is not processed: counted, and continuity is broken.
    fn skip(&mut self, block: &AccelBlock) {
        self.skipped_blocks += 1;
        self.faults.skip(block);
    }

    /// End of the stream: closes open trials and returns per-channel figures.
    pub fn finish(&mut self, events: &mut Vec<Event>) -> Vec<ChannelStats> {
        self.fault_buf.clear();
        self.faults.finish(&mut self.fault_buf);
        events.extend(self.fault_buf.drain(..).map(Event::Fault));
        self.close_stream(events);
        let mut all: Vec<ChannelStats> = Vec::new();
        for stats in self.finished.drain(..) {
            for st in stats {
                match all.iter_mut().find(|a| a.id == st.id) {
                    Some(a) => {
                        let t = a.seconds + st.seconds;
                        // The RMS over both streams, each weighted by its time.
                        let pooled = |x: f64, y: f64| {
                            if t > 0.0 {
                                ((x * x * a.seconds + y * y * st.seconds) / t).sqrt()
                            } else {
                                x
                            }
                        };
                        a.rms_mps2 = pooled(a.rms_mps2, st.rms_mps2);
                        a.peak_mps2 = a.peak_mps2.max(st.peak_mps2);
                        a.mtvv_mps2 = a.mtvv_mps2.max(st.mtvv_mps2);
                        a.weighted = match (a.weighted, st.weighted) {
                            (Some(x), Some(y)) if x.weighting == y.weighting => {
                                Some(WeightedStats {
                                    rms_mps2: pooled(x.rms_mps2, y.rms_mps2),
                                    mtvv_mps2: x.mtvv_mps2.max(y.mtvv_mps2),
                                    vdv: (x.vdv.powi(4) + y.vdv.powi(4)).powf(0.25),
                                    ..x
                                })
                            }
                            (x, y) => x.or(y),
                        };
                        a.seconds = t;
                    }
                    None => all.push(st),
                }
            }
        }
        all
    }

    /// Builds the stages of a new stream, once its bounds are checked.
    fn open_stream(&self, block: &AccelBlock) -> Result<Stream, StreamError> {
        let n = block.n_channels();
        bounds::check_stream(
            &self.processing,
            block.sample_rate_hz,
            n,
            if self.opts.capture_trials {
                self.opts.capture_before_s
            } else {
                0.0
            },
        )?;
        let mut cc = self.chain_template.clone();
        cc.n_channels = n;
        cc.sample_rate_hz = block.sample_rate_hz;
        cc.decimation_factor = self.processing.decimation_for(block.sample_rate_hz);
        cc.comfort = self.opts.comfort;
        if cc.comfort && block.sample_rate_hz >= crate::dsp::weighting::MIN_RATE_HZ {
            // A channel not in the layout is taken as vertical.
            cc.weightings = block
                .channels
                .iter()
                .map(|c| {
                    self.processing
                        .weighting_for(self.axes.get(c).map_or("z", String::as_str))
                })
                .collect::<Option<Vec<_>>>()
                .unwrap_or_default();
        }
        let chain = SignalChain::new(&cc)?;
        let comfort_channel = block
            .channels
            .iter()
            .position(|c| *c == self.comfort_channel);
        let fs_out = chain.fs_out();
        Ok(Stream {
            channels: block.channels.clone(),
            rate: block.sample_rate_hz,
            out: ChainOutput::new(),
            crossings: CrossingTracker::new(
                n,
                comfort_channel,
                cc.rms_window_s,
                cc.rms_report_interval_s,
            ),
            capture: CaptureBuffer::new(
                n,
                fs_out,
                if self.opts.capture_trials {
                    self.opts.capture_before_s
                } else {
                    0.0
                },
                self.opts.capture_after_s,
                self.opts.capture_trials,
            )
            .decimated_by(cc.decimation_factor),
            comfort: (0..n)
                .map(|_| ComfortTracker::new(self.limits.clone()))
                .collect(),
            comfort_channel,
            sum_ms: vec![0.0; n],
            ticks: 0,
            peak: vec![0.0; n],
            mtvv: vec![0.0; n],
            samples: 0,
            interval_start_ns: None,
            decim_fresh: true,
            waiting: Vec::new(),
            captures_on: self.opts.capture_trials,
            warm_until_ns: 0,
            warm_ns: ((crate::dsp::butterworth::settle_s(cc.band_low_hz, cc.band_order)
                + cc.rms_window_s)
                .max(if cc.weightings.is_empty() {
                    0.0
                } else {
                    // The weightings' 0.4 Hz band limit settles more slowly.
                    crate::dsp::butterworth::settle_s(0.4, 1) + cc.rms_window_s
                })
                * 1e9) as u64,
            w_sum_ms: vec![0.0; if cc.weightings.is_empty() { 0 } else { n }],
            w_mtvv: vec![0.0; if cc.weightings.is_empty() { 0 } else { n }],
            w_fourth_warm: None,
            class_days: crate::comfort::ClassDays::default(),
            weightings: cc.weightings.clone().into(),
            chain,
        })
    }

    /// Time in each comfort class per day and channel since the last call
    /// (the daemon stores it in the history; `replay` reports it).
    pub fn take_class_days(&mut self) -> crate::comfort::ClassDays {
        if let Some(s) = self.stream.as_mut() {
            self.class_days.merge(&std::mem::take(&mut s.class_days));
        }
        std::mem::take(&mut self.class_days)
    }

    fn close_stream(&mut self, events: &mut Vec<Event>) {
        let Some(mut s) = self.stream.take() else {
            return;
        };
        self.class_days.merge(&std::mem::take(&mut s.class_days));
        let mut done = std::mem::take(&mut s.waiting);
        s.crossings.finish(&mut done);
        let mut caps = s.capture.finish();
        done.sort_by_key(|f| f.trial.enter_ns);
        for figures in done {
            let capture = take_capture(&mut caps, &figures.trial);
            events.push(Event::Crossing(Box::new(s.result(
                &self.limits,
                figures,
                capture,
            ))));
        }
        let seconds = s.samples as f64 / s.rate;
        self.finished.push(
            s.channels
                .iter()
                .enumerate()
                .map(|(c, id)| ChannelStats {
                    id: id.clone(),
                    rms_mps2: if s.ticks > 0 {
                        (s.sum_ms[c] / s.ticks as f64).sqrt()
                    } else {
                        0.0
                    },
                    peak_mps2: s.peak[c],
                    mtvv_mps2: s.mtvv[c],
                    seconds,
                    weighted: s.weighted_stats(c),
                })
                .collect(),
        );
    }
}

fn take_capture(caps: &mut Vec<TrialCapture>, trial: &Trial) -> Option<TrialCapture> {
    let k = caps
        .iter()
        .position(|c| c.trial.trial == trial.trial && c.trial.enter_ns == trial.enter_ns)?;
    Some(caps.swap_remove(k))
}

impl Stream {
    fn weighted_stats(&self, c: usize) -> Option<WeightedStats> {
        let w = *self.weightings.get(c)?;
        let total = self.out.weighted_fourth.get(c).copied().unwrap_or(0.0);
        let warm = self
            .w_fourth_warm
            .as_ref()
            .map_or(total, |v| v.get(c).copied().unwrap_or(0.0));
        Some(WeightedStats {
            weighting: w,
            rms_mps2: if self.ticks > 0 {
                (self.w_sum_ms[c] / self.ticks as f64).sqrt()
            } else {
                0.0
            },
            mtvv_mps2: self.w_mtvv[c],
            vdv: (total - warm).max(0.0).powf(0.25),
        })
    }

    /// Whether `block` continues this stream's layout.
    fn carries(&self, block: &AccelBlock) -> bool {
        self.rate == block.sample_rate_hz && self.channels[..] == block.channels[..]
    }

    fn process(
        &mut self,
        block: &AccelBlock,
        start: usize,
        end: usize,
        opts: &PipelineOptions,
        events: &mut Vec<Event>,
    ) -> Result<(), crate::dsp::DspError> {
        let n = self.channels.len();
        self.chain
            .process(&block.data[start * n..end * n], &mut self.out)?;
        self.samples += (end - start) as u64;
        let t_at = |off: usize| block.sample_time_ns(start + off);
        if self.interval_start_ns.is_none() {
            self.interval_start_ns = Some(t_at(0));
        }
        for (c, p) in self.out.block_peak.iter().enumerate() {
            self.peak[c] = self.peak[c].max(*p);
        }

        // Decimated rows: OMA and trial captures.
        if !self.out.decimated.is_empty() {
            let first_t = t_at(self.out.decimated_offsets[0]);
            let dt_ns = 1e9 / self.chain.fs_out();
            self.capture
                .push(first_t, dt_ns, &self.out.decimated, self.decim_fresh);
            if opts.emit_decimated {
                events.push(Event::Decimated {
                    first_t_ns: first_t,
                    sample_rate_hz: self.chain.fs_out(),
                    channels: self.channels.clone(),
                    rows: self.out.decimated.clone(),
                    fresh: self.decim_fresh,
                });
            }
            self.decim_fresh = false;
        }

        // RMS ticks: statistics, comfort, crossings.
        let mut done = Vec::new();
        for (j, &off) in self.out.rms_tick_offsets.iter().enumerate() {
            let rms = &self.out.rms_ticks[j * n..(j + 1) * n];
            let rms_max = &self.out.rms_tick_max[j * n..(j + 1) * n];
            let abs_max = &self.out.abs_tick_max[j * n..(j + 1) * n];
            let end_ns = t_at(off + 1);
            let start_ns = self.interval_start_ns.replace(end_ns).unwrap_or(end_ns);
            let weighted =
                (!self.weightings.is_empty()).then(|| &self.out.weighted_ticks[j * n..(j + 1) * n]);
            events.push(Event::Rms {
                t_ns: end_ns,
                rms: Arc::from(rms),
                weighted: weighted.map(|w| WeightedRms {
                    weightings: self.weightings.clone(),
                    rms: Arc::from(w),
                }),
            });
            if end_ns < self.warm_until_ns {
                continue;
            }
            self.ticks += 1;
            for c in 0..n {
                self.sum_ms[c] += rms[c] * rms[c];
                self.mtvv[c] = self.mtvv[c].max(rms_max[c]);
            }
            if let Some(w) = weighted {
                let w_max = &self.out.weighted_tick_max[j * n..(j + 1) * n];
                for c in 0..n {
                    self.w_sum_ms[c] += w[c] * w[c];
                    self.w_mtvv[c] = self.w_mtvv[c].max(w_max[c]);
                }
                if self.w_fourth_warm.is_none() {
                    // The dose counts from the end of the warm-up (to the
                    // block's end: within one block of the tick).
                    self.w_fourth_warm = Some(self.out.weighted_fourth.clone());
                }
            }
            let t_s = end_ns as f64 * 1e-9;
            let step_s = end_ns.saturating_sub(start_ns) as f64 * 1e-9;
            for (c, tr) in self.comfort.iter_mut().enumerate() {
                if let Some(change) = tr.update(t_s, rms[c]) {
                    events.push(Event::Comfort {
                        channel: self.channels[c].clone(),
                        change,
                        t_ns: end_ns,
                    });
                }
                self.class_days
                    .add(end_ns, step_s, &self.channels[c], tr.class());
            }
            self.crossings.interval(
                IntervalStats {
                    start_ns,
                    end_ns,
                    rms,
                    rms_max,
                    abs_max,
                },
                &mut done,
            );
        }
        self.waiting.extend(done);
        Ok(())
    }

    /// A trial's capture runs on past its figures' window (the free decay);
    /// its result is emitted once both are complete.
    fn emit_complete(&mut self, limits: &ComfortLimits, events: &mut Vec<Event>) {
        if self.waiting.is_empty() {
            return;
        }
        let mut caps = self.capture.take_done();
        let mut k = 0;
        while k < self.waiting.len() {
            let capture = take_capture(&mut caps, &self.waiting[k].trial);
            if capture.is_some() || !self.captures_on {
                let figures = self.waiting.swap_remove(k);
                events.push(Event::Crossing(Box::new(
                    self.result(limits, figures, capture),
                )));
            } else {
                k += 1;
            }
        }
        // Captures that finished before their figures wait in the buffer.
        for c in caps {
            self.capture.put_back(c);
        }
    }

    fn result(
        &self,
        limits: &ComfortLimits,
        figures: CrossingFigures,
        capture: Option<TrialCapture>,
    ) -> CrossingResult {
        let comfort = self
            .comfort_channel
            .map(|c| limits.assess_crossing(figures.peak_mps2[c], figures.mtvv_mps2[c]));
        CrossingResult {
            figures,
            comfort,
            capture,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 5120.0;

    fn config() -> Config {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        Config::load(&p).unwrap()
    }

    /// Block `k` of 256 rows x 3 channels of a 5 Hz sine (0.2 m/s^2; channel
    /// `c` shifted by c rad), declaring `rate`.
    fn block(k: u64, rate: f64) -> AccelBlock {
        let data = (0..256)
            .flat_map(|i| {
                let t = (k as f64 * 256.0 + i as f64) / FS;
                (0..3).map(move |c| {
                    (0.2 * (2.0 * std::f64::consts::PI * 5.0 * t + c as f64).sin()) as f32
                })
            })
            .collect();
        AccelBlock {
            first_sample_ns: (k as f64 * 256.0 * 1e9 / FS).round() as u64,
            seq: k,
            sample_rate_hz: rate,
            channels: vec!["A".to_string(), "B".into(), "C".into()].into(),
            data,
        }
    }

    /// The weighted figures of a steady sine: Wk on a vertical channel, Wd
    /// on the horizontal ones (by the configured axes), each the sine's RMS
    /// times the weighting's gain, the VDV that of a sine over the counted
    /// time; `weighting = "off"` and a rate below 1 kHz leave them out.
    #[test]
    fn channels_are_weighted_by_their_axis_and_give_the_sines_figures() {
        use crate::config::SensorEntry;
        use crate::dsp::Weighting;
        let mut cfg = config();
        cfg.sensors.layout = "list".into();
        cfg.sensors.comfort_channel = "A".into();
        cfg.sensors.channels = ["z", "y", "x"]
            .iter()
            .zip(["A", "B", "C"])
            .map(|(axis, id)| SensorEntry {
                id: id.into(),
                x_m: 4.85,
                y_m: 0.0,
                axis: axis.to_string(),
            })
            .collect();
        let secs = 20.0;
        let blocks: Vec<AccelBlock> = (0..(secs * FS / 256.0) as u64)
            .map(|k| block(k, FS))
            .collect();
        let (mut p, faults, stats) = run(&cfg, &blocks);
        assert!(faults.is_empty(), "{faults:?}");
        // The time in class: the counted 17 s, all in CL1 (RMS 0.14 m/s^2), on 1970-01-01.
        let days = p.take_class_days().rows();
        assert_eq!(days.len(), 3);
        for r in &days {
            assert_eq!(r.day, "1970-01-01");
            assert!((r.seconds[0] - (secs - 3.0)).abs() < 0.15, "{r:?}");
            assert_eq!(&r.seconds[1..], &[0.0; 3]);
        }
        assert!(p.take_class_days().is_empty(), "taken once");
        let want_w = [Weighting::Wk, Weighting::Wd, Weighting::Wd];
        for (st, w) in stats.iter().zip(want_w) {
            let ws = st.weighted.expect("weighted");
            assert_eq!(ws.weighting, w, "{}", st.id);
            let a_w = 0.2 * w.analog_gain(5.0);
            assert!(
                (ws.rms_mps2 / (a_w / 2f64.sqrt()) - 1.0).abs() < 0.01,
                "{}: {ws:?}",
                st.id
            );
            assert!(
                (ws.mtvv_mps2 / (a_w / 2f64.sqrt()) - 1.0).abs() < 0.01,
                "{}: {ws:?}",
                st.id
            );
            // Counted from the end of the warm-up (3.0 s: the band-pass's).
            let t = secs - 3.0;
            let vdv = (3.0 / 8.0 * a_w.powi(4) * t).powf(0.25);
            assert!(
                (ws.vdv / vdv - 1.0).abs() < 0.01,
                "{}: {} vs {vdv}",
                st.id,
                ws.vdv
            );
        }
        // Wk passes 5 Hz nearly whole, Wd weights it down.
        assert!(stats[0].weighted.unwrap().rms_mps2 > 2.0 * stats[1].weighted.unwrap().rms_mps2);
        cfg.processing.weighting = "off".into();
        assert!(run(&cfg, &blocks).2.iter().all(|s| s.weighted.is_none()));
        cfg.processing.weighting = "bs6841".into();
        assert_eq!(
            run(&cfg, &blocks).2[0].weighted.unwrap().weighting,
            Weighting::Wb
        );
        let slow: Vec<AccelBlock> = (0..40).map(|k| block(k, 800.0)).collect();
        assert!(run(&config(), &slow).2.iter().all(|s| s.weighted.is_none()));
    }

    /// Faults and per-channel figures of `blocks` through one pipeline.
    fn run(cfg: &Config, blocks: &[AccelBlock]) -> (Pipeline, Vec<Fault>, Vec<ChannelStats>) {
        let mut p = Pipeline::new(cfg, PipelineOptions::default());
        let mut ev = Vec::new();
        for b in blocks {
            p.push(b, &mut ev);
        }
        let stats = p.finish(&mut ev);
        let faults = ev
            .into_iter()
            .filter_map(|e| match e {
                Event::Fault(f) => Some(f),
                _ => None,
            })
            .collect();
        (p, faults, stats)
    }

    /// 200 blocks (10 s) with block 50 declaring `odd_rate` against the same
    /// 200 blocks with block 50 lost: the odd block costs one fault and
    /// itself, and every other block is processed as if it were lost.
    fn one_odd_block(odd_rate: f64) -> Fault {
        let cfg = config();
        let odd: Vec<AccelBlock> = (0..200)
            .map(|k| block(k, if k == 50 { odd_rate } else { FS }))
            .collect();
        let lost: Vec<AccelBlock> = (0..200)
            .filter(|&k| k != 50)
            .map(|k| block(k, FS))
            .collect();
        let (p, faults, stats) = run(&cfg, &odd);
        let (q, lost_faults, want) = run(&cfg, &lost);
        assert_eq!(faults.len(), 1, "{faults:?}");
        assert!(
            matches!(lost_faults[..], [Fault::SeqGap { .. }]),
            "{lost_faults:?}"
        );
        assert_eq!(p.skipped_blocks(), 1);
        assert_eq!(p.used_samples(), 199 * 256);
        assert_eq!(p.used_samples(), q.used_samples());
        for (s, w) in stats.iter().zip(&want) {
            assert_eq!(s.id, w.id);
            assert_eq!(s.rms_mps2, w.rms_mps2);
            assert_eq!(s.peak_mps2, w.peak_mps2);
            assert_eq!(s.mtvv_mps2, w.mtvv_mps2);
        }
        assert!(stats[0].rms_mps2 > 0.1, "{stats:?}");
        faults.into_iter().next().unwrap()
    }

    #[test]
    fn a_block_declaring_1e9_hz_costs_one_fault_and_itself_not_an_allocation() {
        let f = one_odd_block(1e9);
        let Fault::UnusableStream {
            t_ns,
            seq,
            sample_rate_hz,
            key,
            reason,
            ..
        } = &f
        else {
            panic!("{f:?}")
        };
        assert_eq!((*seq, *sample_rate_hz), (50, 1e9));
        assert_eq!(*t_ns, block(50, FS).first_sample_ns);
        assert_eq!(*key, None);
        assert!(reason.contains("100000"), "{reason}");
    }

    #[test]
    fn a_block_at_16_hz_costs_one_fault_naming_the_band_key() {
        let f = one_odd_block(16.0);
        let Fault::UnusableStream { key, reason, .. } = &f else {
            panic!("{f:?}")
        };
        assert_eq!(key.as_deref(), Some("processing.bandpass_high_hz"));
        assert!(f.describe().contains("16 Hz"), "{}", f.describe());
        assert!(reason.contains("16 Hz"), "{reason}");
    }

    #[test]
    fn a_run_of_unusable_blocks_is_one_fault_and_each_new_run_another() {
        let cfg = config();
        let blocks: Vec<AccelBlock> = (0..60)
            .map(|k| match k {
                10..20 | 40..50 => block(k, 16.0),
                _ => block(k, FS),
            })
            .collect();
        let (p, faults, _) = run(&cfg, &blocks);
        let unusable: Vec<u64> = faults
            .iter()
            .filter_map(|f| match f {
                Fault::UnusableStream { seq, .. } => Some(*seq),
                _ => None,
            })
            .collect();
        assert_eq!(unusable, vec![10, 40], "{faults:?}");
        assert_eq!(faults.len(), 2, "nothing else: {faults:?}");
        assert_eq!(p.skipped_blocks(), 20);
        assert_eq!(p.used_samples(), 40 * 256);
        // A recording entirely at 16 Hz: one fault, nothing used.
        let all: Vec<AccelBlock> = (0..30).map(|k| block(k, 16.0)).collect();
        let (p, faults, stats) = run(&cfg, &all);
        assert_eq!(faults.len(), 1);
        assert_eq!((p.skipped_blocks(), p.used_samples()), (30, 0));
        assert!(stats.is_empty());
    }

    #[test]
    fn malformed_blocks_are_bad_blocks_each_and_the_stream_goes_on() {
        let cfg = config();
        let mut blocks: Vec<AccelBlock> = (0..20).map(|k| block(k, FS)).collect();
        blocks[5].data.pop();
        blocks[6].channels = (0..2000)
            .map(|c| format!("X{c}"))
            .collect::<Vec<_>>()
            .into();
        blocks[7].sample_rate_hz = f64::NAN;
        // Time near the end of u64 (a corrupt header) and a trial ending
        // there: faults, not overflows.
        blocks[12].first_sample_ns = u64::MAX - 5;
        let mut p = Pipeline::new(&cfg, PipelineOptions::default());
        let mut ev = Vec::new();
        p.trial(crate::campaign::Trial {
            exit_ns: u64::MAX,
            ..crate::campaign::Trial::example(0.1, 0.2)
        });
        for b in &blocks {
            p.push(b, &mut ev);
        }
        p.finish(&mut ev);
        assert!(ev
            .iter()
            .any(|e| matches!(e, Event::Fault(Fault::TimeBackwards { .. }))));
        blocks[12].first_sample_ns = block(12, FS).first_sample_ns;
        let (p, faults, _) = run(&cfg, &blocks);
        let bad: Vec<u64> = faults
            .iter()
            .filter_map(|f| match f {
                Fault::BadBlock { seq, .. } => Some(*seq),
                _ => None,
            })
            .collect();
        assert_eq!(bad, vec![5, 6, 7], "{faults:?}");
        assert_eq!(p.used_samples(), 17 * 256);
    }

    #[test]
    fn channel_health_is_a_pipeline_stage_and_follows_health_enabled() {
        let mut cfg = config();
        // Channel B frozen from block 20 (1 s) on, for 4 s.
        let blocks: Vec<AccelBlock> = (0..120)
            .map(|k| {
                let mut b = block(k, FS);
                if (20..100).contains(&k) {
                    for r in 0..256 {
                        b.data[r * 3 + 1] = 0.05;
                    }
                }
                b
            })
            .collect();
        let (p, faults, _) = run(&cfg, &blocks);
        let health: Vec<(&str, bool)> = faults
            .iter()
            .filter_map(|f| match f {
                Fault::ChannelStuck {
                    channel, active, ..
                } => Some((channel.as_str(), *active)),
                _ => None,
            })
            .collect();
        assert_eq!(health, vec![("B", true), ("B", false)], "{faults:?}");
        assert!(faults.iter().all(|f| !f.cuts_stream()));
        assert!(faults[1].is_recovery() && !faults[0].is_recovery());
        assert!(p.health_active().is_empty(), "recovered by the end");
        let (p, _, _) = run(&cfg, &blocks[..70]);
        assert_eq!(
            p.health_active(),
            vec![("B".to_string(), HealthKind::Stuck)]
        );
        cfg.health.enabled = false;
        let (_, faults, _) = run(&cfg, &blocks);
        assert!(faults.is_empty(), "{faults:?}");
    }

    /// A reload that raises `stuck_s` past the freeze keeps B's stuck state
    /// (no second fault) and still reports its recovery; one that disables
    /// the checks drops them.
    #[test]
    fn health_settings_change_live_and_keep_each_channels_state() {
        let cfg = config();
        let blocks: Vec<AccelBlock> = (0..120)
            .map(|k| {
                let mut b = block(k, FS);
                if (20..100).contains(&k) {
                    for r in 0..256 {
                        b.data[r * 3 + 1] = 0.05;
                    }
                }
                b
            })
            .collect();
        let mut p = Pipeline::new(&cfg, PipelineOptions::default());
        let mut ev = Vec::new();
        for b in &blocks[..70] {
            p.push(b, &mut ev);
        }
        let mut slower = cfg.health.clone();
        slower.stuck_s = 60.0;
        p.set_health(&slower);
        assert_eq!(p.health_active(), vec![("B".into(), HealthKind::Stuck)]);
        for b in &blocks[70..] {
            p.push(b, &mut ev);
        }
        let stuck: Vec<bool> = ev
            .iter()
            .filter_map(|e| match e {
                Event::Fault(Fault::ChannelStuck { active, .. }) => Some(*active),
                _ => None,
            })
            .collect();
        assert_eq!(stuck, vec![true, false]);
        // A freeze of 4 s is not stuck under the new 60 s threshold.
        let mut ev = Vec::new();
        let mut q = Pipeline::new(&cfg, PipelineOptions::default());
        q.set_health(&slower);
        for b in &blocks {
            q.push(b, &mut ev);
        }
        assert!(!ev.iter().any(|e| matches!(e, Event::Fault(_))));
        let mut off = cfg.health.clone();
        off.enabled = false;
        p.set_health(&off);
        assert!(p.health_active().is_empty());
    }
}
