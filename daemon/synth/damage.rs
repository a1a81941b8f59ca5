//! What a synthetic recording can be given on purpose besides its physics:
//! sensor noise, a miscalibrated channel, and data faults (lost blocks, NaN
//! runs, a stuck channel, a dead channel, a clipped channel). Applied to finished blocks, so
//! the faults look to readers exactly as real ones would.

use crate::block::AccelBlock;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Data faults to inject, each at a given time (s from the recording's start).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    /// Drop the blocks that start in [t, t + duration): a seq jump.
    #[serde(default)]
    pub gaps: Vec<TimedFault>,
    /// Replace one channel by NaN over [t, t + duration).
    #[serde(default)]
    pub nan_runs: Vec<ChannelFault>,
    /// Freeze one channel at its value at t, from t on for duration.
    #[serde(default)]
    pub stuck: Vec<ChannelFault>,
    /// An unpowered sensor: one channel reads its value at t plus a few
    /// LSB ([`DEAD_LSB_MPS2`] times -1, 0, +1 in turn), from t on for
    /// duration.
    #[serde(default)]
    pub dead: Vec<ChannelFault>,
    /// Saturate one channel at +-level from t on for duration.
    #[serde(default)]
    pub clipped: Vec<ClipFault>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimedFault {
    pub t_s: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelFault {
    pub channel: String,
    pub t_s: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipFault {
    pub channel: String,
    pub t_s: f64,
    pub duration_s: f64,
    pub level_mps2: f64,
}

impl FaultPlan {
    pub fn is_empty(&self) -> bool {
        self.gaps.is_empty()
            && self.nan_runs.is_empty()
            && self.stuck.is_empty()
            && self.dead.is_empty()
            && self.clipped.is_empty()
    }

    /// Whether the block starting at `t_s` is dropped by a gap.
    pub fn drops(&self, t_s: f64) -> bool {
        self.gaps
            .iter()
            .any(|g| t_s >= g.t_s && t_s < g.t_s + g.duration_s)
    }

    /// Applies the channel faults to one block whose first sample is at
    /// `t0_s` (s from the recording's start). `held` carries the frozen value
    /// of each stuck fault, then of each dead one, across blocks.
    pub fn apply(&self, b: &mut AccelBlock, t0_s: f64, held: &mut Vec<Option<f32>>) {
        let nch = b.n_channels();
        let dt = 1.0 / b.sample_rate_hz;
        let col = |id: &str| b.channels.iter().position(|c| c == id);
        held.resize(self.stuck.len() + self.dead.len(), None);
        let frozen = self.stuck.iter().map(|f| (f, false));
        let dead = self.dead.iter().map(|f| (f, true));
        for (k, (f, is_dead)) in frozen.chain(dead).enumerate() {
            let Some(c) = col(&f.channel) else { continue };
            for r in 0..b.n_samples() {
                let t = t0_s + r as f64 * dt;
                if t >= f.t_s && t < f.t_s + f.duration_s {
                    let v = *held[k].get_or_insert(b.data[r * nch + c]);
                    let lsb = if is_dead {
                        DEAD_LSB_MPS2 * ((r % 3) as f32 - 1.0)
                    } else {
                        0.0
                    };
                    b.data[r * nch + c] = v + lsb;
                }
            }
        }
        for f in &self.clipped {
            let Some(c) = col(&f.channel) else { continue };
            let lim = f.level_mps2 as f32;
            for r in 0..b.n_samples() {
                let t = t0_s + r as f64 * dt;
                if t >= f.t_s && t < f.t_s + f.duration_s {
                    let v = &mut b.data[r * nch + c];
                    *v = v.clamp(-lim, lim);
                }
            }
        }
        for f in &self.nan_runs {
            let Some(c) = col(&f.channel) else { continue };
            for r in 0..b.n_samples() {
                let t = t0_s + r as f64 * dt;
                if t >= f.t_s && t < f.t_s + f.duration_s {
                    b.data[r * nch + c] = f32::NAN;
                }
            }
        }
    }
}

/// The few LSB a dead channel still moves by (m/s^2): RMS 0.4 um/s^2,
/// below the health check's `dead_floor_mps2` (1 um/s^2), and resolved in
/// f32 at offsets up to about 1 m/s^2.
pub const DEAD_LSB_MPS2: f32 = 5e-7;

/// Adds white Gaussian sensor noise of standard deviation `sigma` (m/s^2).
pub fn add_noise(signal: &mut [f64], sigma: f64, rng: &mut ChaCha8Rng) {
    if sigma <= 0.0 {
        return;
    }
    let n = Normal::new(0.0, sigma).expect("finite sigma");
    for v in signal {
        *v += n.sample(rng);
    }
}

/// A smooth random wander (Ornstein-Uhlenbeck process) sampled at `dt`:
/// stationary standard deviation `sigma`, correlation time `tau_s`.
/// Used for the slow drift of a walker's step frequency around the metronome.
pub fn ou_wander(n: usize, dt: f64, sigma: f64, tau_s: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    if sigma <= 0.0 || tau_s <= 0.0 {
        out.resize(n, 0.0);
        return out;
    }
    let a = (-dt / tau_s).exp();
    let s = sigma * (1.0 - a * a).sqrt();
    let normal = Normal::new(0.0, 1.0).expect("unit normal");
    let mut x = sigma * normal.sample(rng);
    for _ in 0..n {
        out.push(x);
        x = a * x + s * normal.sample(rng);
    }
    out
}

/// A uniform draw in [lo, hi], for magnitudes of hidden effects.
pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn block(rows: usize) -> AccelBlock {
        AccelBlock {
            first_sample_ns: 0,
            seq: 0,
            sample_rate_hz: 100.0,
            channels: vec!["A".to_string(), "B".to_string()].into(),
            data: (0..rows * 2).map(|i| (i as f32 * 0.37).sin()).collect(),
        }
    }

    #[test]
    fn channel_faults_touch_only_their_channel_and_time() {
        let plan = FaultPlan {
            nan_runs: vec![ChannelFault {
                channel: "B".into(),
                t_s: 0.095,
                duration_s: 0.05,
            }],
            stuck: vec![ChannelFault {
                channel: "A".into(),
                t_s: 0.495,
                duration_s: 1.0,
            }],
            clipped: vec![ClipFault {
                channel: "B".into(),
                t_s: 0.0,
                duration_s: 0.095,
                level_mps2: 0.2,
            }],
            ..Default::default()
        };
        let orig = block(100);
        let mut b = orig.clone();
        let mut stuck = Vec::new();
        plan.apply(&mut b, 0.0, &mut stuck);
        for r in 0..100 {
            let (a, bb) = (b.data[2 * r], b.data[2 * r + 1]);
            if r < 10 {
                assert!(bb.abs() <= 0.2);
            } else if r < 15 {
                assert!(bb.is_nan());
            } else {
                assert_eq!(bb, orig.data[2 * r + 1]);
            }
            if r >= 50 {
                assert_eq!(a, orig.data[100], "stuck at its value at 0.5 s");
            } else {
                assert_eq!(a, orig.data[2 * r]);
            }
        }
    }

    /// A dead channel keeps its value at t and moves by a few LSB only: not
    /// stuck (its samples differ), RMS below the health check's dead floor,
    /// held across blocks.
    #[test]
    fn a_dead_channel_reads_its_offset_and_a_few_lsb() {
        let plan = FaultPlan {
            dead: vec![ChannelFault {
                channel: "B".into(),
                t_s: 0.495,
                duration_s: 10.0,
            }],
            ..Default::default()
        };
        let orig = block(100);
        let (mut b, mut held) = (orig.clone(), Vec::new());
        plan.apply(&mut b, 0.0, &mut held);
        let mut next = orig.clone();
        plan.apply(&mut next, 1.0, &mut held);
        let offset = orig.data[101];
        let dead: Vec<f32> = (50..100)
            .map(|r| b.data[2 * r + 1])
            .chain((0..100).map(|r| next.data[2 * r + 1]))
            .collect();
        for r in 0..100 {
            assert_eq!(b.data[2 * r], orig.data[2 * r], "A untouched");
        }
        assert!((0..50).all(|r| b.data[2 * r + 1] == orig.data[2 * r + 1]));
        assert!(dead.iter().any(|&v| v != dead[0]), "not stuck");
        let mean = dead.iter().map(|&v| v as f64).sum::<f64>() / dead.len() as f64;
        let rms = (dead.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>()
            / dead.len() as f64)
            .sqrt();
        assert!((mean - offset as f64).abs() < 1e-6, "{mean} vs {offset}");
        assert!(rms > 1e-7 && rms < 1e-6, "{rms}");
    }

    #[test]
    fn gaps_drop_blocks_in_their_window() {
        let plan = FaultPlan {
            gaps: vec![TimedFault {
                t_s: 10.0,
                duration_s: 2.0,
            }],
            ..Default::default()
        };
        assert!(!plan.drops(9.99) && plan.drops(10.0) && plan.drops(11.9) && !plan.drops(12.0));
    }

    #[test]
    fn wander_has_the_requested_spread_and_is_seeded() {
        let mut r1 = ChaCha8Rng::seed_from_u64(7);
        let mut r2 = ChaCha8Rng::seed_from_u64(7);
        let a = ou_wander(200_000, 0.01, 0.02, 2.0, &mut r1);
        assert_eq!(a, ou_wander(200_000, 0.01, 0.02, 2.0, &mut r2));
        let var = a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64;
        assert!((var.sqrt() - 0.02).abs() < 0.003, "{}", var.sqrt());
        // Lag-1 s autocorrelation of an OU process is exp(-1/tau).
        let lag = 100;
        let c =
            a.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (a.len() - lag) as f64 / var;
        assert!((c - (-0.5f64).exp()).abs() < 0.08, "{c}");
    }
}
