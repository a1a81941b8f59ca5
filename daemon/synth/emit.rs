//! Turns the noise-free structural response, block by block, into what the
//! acquisition would have delivered: sensor noise, per-channel gain errors and
//! DC offsets, data faults, f32 samples, seq and timestamps.

use super::damage::{add_noise, FaultPlan};
use super::{Sink, SynthError};
use crate::block::AccelBlock;
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

pub(crate) struct Emitter<'a> {
    pub channels: Arc<[String]>,
    pub fs: f64,
    pub block_samples: usize,
    pub start_ns: u64,
    noise_sigma: f64,
    noise_rng: ChaCha8Rng,
    gains: Vec<f64>,
    offsets: Vec<f64>,
    faults: &'a FaultPlan,
    stuck: Vec<Option<f32>>,
    pub next_block: u64,
    /// seq of every dropped block, in order.
    pub dropped: Vec<u64>,
    buf: Vec<f64>,
}

impl<'a> Emitter<'a> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        channels: Arc<[String]>,
        fs: f64,
        block_samples: usize,
        start_ns: u64,
        noise_sigma: f64,
        noise_rng: ChaCha8Rng,
        gains: Vec<f64>,
        offsets: Vec<f64>,
        faults: &'a FaultPlan,
    ) -> Self {
        Emitter {
            channels,
            fs,
            block_samples,
            start_ns,
            noise_sigma,
            noise_rng,
            gains,
            offsets,
            faults,
            stuck: Vec::new(),
            next_block: 0,
            dropped: Vec::new(),
            buf: Vec::new(),
        }
    }

    pub fn n_channels(&self) -> usize {
        self.channels.len()
    }

    /// Sample index of the first sample of block `b`.
    pub fn block_start(&self, b: u64) -> u64 {
        b * self.block_samples as u64
    }

    /// ns of sample index `n` (from the recording's start).
    pub fn sample_ns(&self, n: u64) -> u64 {
        self.start_ns + (n as f64 * 1e9 / self.fs).round() as u64
    }

    /// Emits the next block from `rows` (sample-major, exactly
    /// `block_samples` rows of the physical response).
    pub fn emit(&mut self, rows: &[f64], sink: &mut dyn Sink) -> Result<(), SynthError> {
        let nch = self.n_channels();
        debug_assert_eq!(rows.len(), nch * self.block_samples);
        let seq = self.next_block;
        self.next_block += 1;
        let n0 = self.block_start(seq);
        let t0_s = n0 as f64 / self.fs;
        self.buf.clear();
        self.buf.extend_from_slice(rows);
        // Noise is drawn for dropped blocks too, so that a gap changes nothing
        // else in the file.
        add_noise(&mut self.buf, self.noise_sigma, &mut self.noise_rng);
        if self.faults.drops(t0_s) {
            self.dropped.push(seq);
            return Ok(());
        }
        // A gain error scales the sensor's whole output, its own noise included.
        // A DC offset comes after it (a zero error of the sensor or the
        // input), and clipping (a fault) after both: the input range bounds
        // what the sensor delivers, offset included.
        for (k, v) in self.buf.iter_mut().enumerate() {
            *v = *v * self.gains[k % nch] + self.offsets[k % nch];
        }
        let mut b = AccelBlock {
            first_sample_ns: self.sample_ns(n0),
            seq,
            sample_rate_hz: self.fs,
            channels: self.channels.clone(),
            data: self.buf.iter().map(|&v| v as f32).collect(),
        };
        self.faults.apply(&mut b, t0_s, &mut self.stuck);
        sink.block(&b)
    }
}
