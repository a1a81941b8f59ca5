//! The unit of data that flows through spanwatch: one block of synchronously
//! sampled accelerations, exactly as format v1 stores it on `/accel`.

use std::sync::Arc;

/// One block of synchronously sampled accelerations (m/s^2).
///
/// `data` is sample-major: `data[k * channels.len() + c]`. Constructors that
/// accept outside input check that its length is a multiple of the channel
/// count; code that builds blocks itself keeps that invariant.
#[derive(Debug, Clone, PartialEq)]
pub struct AccelBlock {
    /// Acquisition time of the first sample, ns since the Unix epoch (UTC).
    pub first_sample_ns: u64,
    /// Block counter of the source, +1 per block; a jump means lost blocks.
    pub seq: u64,
    pub sample_rate_hz: f64,
    /// Channel ids in column order. Shared so that a stream of blocks does not
    /// clone 18 strings per 50 ms.
    pub channels: Arc<[String]>,
    pub data: Vec<f32>,
}

impl AccelBlock {
    pub fn n_channels(&self) -> usize {
        self.channels.len()
    }

    /// Number of complete samples (rows) in the block.
    pub fn n_samples(&self) -> usize {
        self.data
            .len()
            .checked_div(self.channels.len())
            .unwrap_or(0)
    }

    /// Time of sample `k` of this block, ns since the epoch. Saturates: a
    /// corrupt `first_sample_ns` near the end of u64 is a fault to report
    /// (time going backwards after it), not an overflow.
    pub fn sample_time_ns(&self, k: usize) -> u64 {
        self.first_sample_ns
            .saturating_add((k as f64 * 1e9 / self.sample_rate_hz).round() as u64)
    }

    /// Time just after the last sample: where the next contiguous block starts.
    pub fn end_ns(&self) -> u64 {
        self.sample_time_ns(self.n_samples())
    }

    /// One channel as a strided iterator over the block's rows.
    pub fn channel(&self, c: usize) -> impl Iterator<Item = f32> + '_ {
        self.data
            .iter()
            .skip(c)
            .step_by(self.channels.len().max(1))
            .copied()
    }
}
