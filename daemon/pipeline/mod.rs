//! The one pipeline shared by the daemon and the replay tools: blocks in,
//! events out.
//!
//! ```text
//! block -> fault check -> segments -> SignalChain (band-pass, running RMS,
//!          peak, MTVV | anti-alias + decimate) -> comfort trackers, crossings,
//!          channel statistics, decimated rows (OMA, trial captures)
//! ```
//!
//! Invariant: no stateful stage ever sees two samples that were not adjacent
//! in time. A fault cuts the stream; the chain restarts on the next segment.

pub mod capture;
pub mod crossings;
pub mod faults;

use crate::block::AccelBlock;
use crate::campaign::Trial;
use crate::comfort::{ClassChange, ComfortLimits, ComfortTracker, CrossingComfort};
use crate::config::Config;
use crate::dsp::{ChainConfig, ChainOutput, SignalChain};
use capture::{CaptureBuffer, TrialCapture};
use crossings::{CrossingFigures, CrossingTracker, IntervalStats};
use faults::{Fault, FaultChecker};
use serde::Serialize;
use std::sync::Arc;

/// What the pipeline tells its consumers (recorder, metrics, alerts, reports).
#[derive(Debug, Clone)]
pub enum Event {
    /// Running RMS of every channel at `t_ns` (one per publish interval).
    Rms {
        t_ns: u64,
        rms: Arc<[f64]>,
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
}

#[derive(Debug, Clone)]
pub struct PipelineOptions {
    pub emit_decimated: bool,
    /// Keep each trial's decimated signals (for identification/diagnosis).
    pub capture_trials: bool,
    /// Decimated history kept before a trial's entry and after its exit (s).
    pub capture_before_s: f64,
    pub capture_after_s: f64,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            emit_decimated: false,
            capture_trials: true,
            capture_before_s: 1.0,
            capture_after_s: 5.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("signal chain: {0}")]
    Dsp(#[from] crate::dsp::DspError),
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
}

pub struct Pipeline {
    chain_template: ChainConfig,
    limits: ComfortLimits,
    comfort_channel: String,
    opts: PipelineOptions,
    faults: FaultChecker,
    stream: Option<Stream>,
    /// Streams that ended with a layout change, kept for the final report.
    finished: Vec<Vec<ChannelStats>>,
    /// Trials announced before the first block of their stream.
    pending_trials: Vec<Trial>,
    fault_buf: Vec<Fault>,
}

impl Pipeline {
    pub fn new(cfg: &Config, opts: PipelineOptions) -> Pipeline {
        let p = &cfg.processing;
        let mut chain = ChainConfig::new(1);
        chain.band_low_hz = p.bandpass_low_hz;
        chain.band_high_hz = p.bandpass_high_hz;
        chain.band_order = p.bandpass_order;
        chain.rms_window_s = p.rms_window_s;
        chain.rms_report_interval_s = 1.0 / p.rms_publish_hz;
        chain.decimation_factor = p.decimation;
        Pipeline {
            chain_template: chain,
            limits: ComfortLimits::from_config(&cfg.comfort),
            comfort_channel: cfg.sensors.comfort_channel.clone(),
            opts,
            faults: FaultChecker::new(),
            stream: None,
            finished: Vec::new(),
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

    /// Processes one block; events are appended to `events`.
    pub fn push(
        &mut self,
        block: &AccelBlock,
        events: &mut Vec<Event>,
    ) -> Result<(), PipelineError> {
        self.fault_buf.clear();
        let segments = self.faults.check(block, &mut self.fault_buf);
        for f in self.fault_buf.drain(..) {
            if let Some(s) = self.stream.as_mut() {
                s.crossings.interrupt(f.t_ns());
            }
            events.push(Event::Fault(f));
        }
        if segments.is_empty() {
            return Ok(());
        }
        let same_layout = self.stream.as_ref().is_some_and(|s| {
            s.rate == block.sample_rate_hz && s.channels[..] == block.channels[..]
        });
        if !same_layout {
            self.close_stream(events);
            self.stream = Some(self.open_stream(block)?);
            for t in std::mem::take(&mut self.pending_trials) {
                self.trial(t);
            }
        }
        let s = self.stream.as_mut().expect("stream opened above");
        for seg in segments {
            if seg.fresh {
                s.chain.reset();
                s.warm_until_ns = block.sample_time_ns(seg.start) + s.warm_ns;
                s.interval_start_ns = None;
                s.decim_fresh = true;
                s.capture.interrupt();
                if s.samples > 0 {
                    s.crossings.interrupt(block.sample_time_ns(seg.start));
                }
            }
            s.process(block, seg.start, seg.end, &self.opts, events)?;
            s.emit_complete(&self.limits, events);
        }
        Ok(())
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
                        if t > 0.0 {
                            a.rms_mps2 = ((a.rms_mps2.powi(2) * a.seconds
                                + st.rms_mps2.powi(2) * st.seconds)
                                / t)
                                .sqrt();
                        }
                        a.peak_mps2 = a.peak_mps2.max(st.peak_mps2);
                        a.mtvv_mps2 = a.mtvv_mps2.max(st.mtvv_mps2);
                        a.seconds = t;
                    }
                    None => all.push(st),
                }
            }
        }
        all
    }

    fn open_stream(&self, block: &AccelBlock) -> Result<Stream, PipelineError> {
        let n = block.n_channels();
        let mut cc = self.chain_template.clone();
        cc.n_channels = n;
        cc.sample_rate_hz = block.sample_rate_hz;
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
            ),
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
                * 1e9) as u64,
            chain,
        })
    }

    fn close_stream(&mut self, events: &mut Vec<Event>) {
        let Some(mut s) = self.stream.take() else {
            return;
        };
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
    fn process(
        &mut self,
        block: &AccelBlock,
        start: usize,
        end: usize,
        opts: &PipelineOptions,
        events: &mut Vec<Event>,
    ) -> Result<(), PipelineError> {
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
            events.push(Event::Rms {
                t_ns: end_ns,
                rms: Arc::from(rms),
            });
            if end_ns < self.warm_until_ns {
                continue;
            }
            self.ticks += 1;
            for c in 0..n {
                self.sum_ms[c] += rms[c] * rms[c];
                self.mtvv[c] = self.mtvv[c].max(rms_max[c]);
            }
            let t_s = end_ns as f64 * 1e-9;
            for (c, tr) in self.comfort.iter_mut().enumerate() {
                if let Some(change) = tr.update(t_s, rms[c]) {
                    events.push(Event::Comfort {
                        channel: self.channels[c].clone(),
                        change,
                        t_ns: end_ns,
                    });
                }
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
