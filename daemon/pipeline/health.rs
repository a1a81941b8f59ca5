//! Channel health on the raw samples: stuck, dead and clipped channels, as
//! `Fault::ChannelStuck` / `ChannelDead` / `ChannelClipped`. A stage of the
//! pipeline, so that the daemon and `replay` report the same faults on the
//! same data; it sees the blocks the pipeline accepts (bad blocks and
//! skipped streams never reach it). It reports changes only: a stuck
//! channel gives one fault (`active`) when it sticks and one recovery when
//! it moves again.
//!
//! - **stuck**: every sample identical (bit for bit) for longer than `stuck_s`.
//!   A converter that stopped updating repeats its last word exactly; real
//!   samples at 24 bits never do for long.
//! - **dead**: RMS about the block mean below `dead_floor_mps2` for longer
//!   than `dead_s` (an unpowered MEMS sensor reads its offset plus a few LSB).
//!   Perfectly constant blocks count for stuck, not dead.
//! - **clipped**: a run of at least `clip_run` consecutive samples at the
//!   largest |a| the channel has shown, which then leaves it. A clipped sine
//!   sits flat on its rail for a fraction of a period; a stuck channel (a run
//!   that does not end within `stuck_s`) is not called clipped. Cleared after
//!   `dead_s` without a clip.
//!
//! A time gap between blocks restarts the runs (nothing is judged across it);
//! states already entered stay until the data show otherwise.

use super::faults::Fault;
use crate::block::AccelBlock;
use crate::config::HealthConfig;
use serde::Serialize;
use std::sync::Arc;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum HealthKind {
    Stuck,
    Dead,
    Clipped,
}

impl HealthKind {
    pub fn as_str(self) -> &'static str {
        match self {
            HealthKind::Stuck => "stuck",
            HealthKind::Dead => "dead",
            HealthKind::Clipped => "clipped",
        }
    }

    /// `channel` entered (`active`) or left this state at `t_ns`.
    pub fn fault(self, channel: String, active: bool, t_ns: u64) -> Fault {
        match self {
            HealthKind::Stuck => Fault::ChannelStuck {
                t_ns,
                channel,
                active,
            },
            HealthKind::Dead => Fault::ChannelDead {
                t_ns,
                channel,
                active,
            },
            HealthKind::Clipped => Fault::ChannelClipped {
                t_ns,
                channel,
                active,
            },
        }
    }
}

#[derive(Debug, Clone, Default)]
struct Chan {
    last: Option<u32>,
    same_since_ns: u64,
    stuck: bool,
    quiet_since_ns: Option<u64>,
    dead: bool,
    max_abs: f32,
    at_max_run: usize,
    last_clip_ns: Option<u64>,
    clipped: bool,
}

pub struct ChannelHealth {
    cfg: HealthConfig,
    channels: Option<Arc<[String]>>,
    rate: f64,
    next_ns: Option<u64>,
    ch: Vec<Chan>,
}

impl ChannelHealth {
    pub fn new(cfg: &HealthConfig) -> ChannelHealth {
        ChannelHealth {
            cfg: cfg.clone(),
            channels: None,
            rate: 0.0,
            next_ns: None,
            ch: Vec::new(),
        }
    }

    /// New thresholds; every channel keeps its state.
    pub fn set_config(&mut self, cfg: &HealthConfig) {
        self.cfg = cfg.clone();
    }

    /// Which states each channel is in now (for `/status`).
    pub fn active(&self) -> Vec<(String, HealthKind)> {
        let Some(names) = &self.channels else {
            return Vec::new();
        };
        let mut v = Vec::new();
        for (c, s) in self.ch.iter().enumerate() {
            for (on, k) in [
                (s.stuck, HealthKind::Stuck),
                (s.dead, HealthKind::Dead),
                (s.clipped, HealthKind::Clipped),
            ] {
                if on {
                    v.push((names[c].clone(), k));
                }
            }
        }
        v
    }

    pub fn push(&mut self, b: &AccelBlock, out: &mut Vec<Fault>) {
        let n = b.n_channels();
        let rows = b.n_samples();
        if n == 0 || rows == 0 || b.sample_rate_hz.is_nan() || b.sample_rate_hz <= 0.0 {
            return;
        }
        let same = self
            .channels
            .as_ref()
            .is_some_and(|c| c[..] == b.channels[..])
            && self.rate == b.sample_rate_hz;
        if !same {
            self.channels = Some(b.channels.clone());
            self.rate = b.sample_rate_hz;
            self.ch = vec![Chan::default(); n];
            self.next_ns = None;
        }
        let dt = 1e9 / b.sample_rate_hz;
        let contiguous = self
            .next_ns
            .is_some_and(|t| (b.first_sample_ns as f64 - t as f64).abs() <= 0.5 * dt);
        if !contiguous {
            for s in &mut self.ch {
                s.last = None;
                s.quiet_since_ns = None;
                s.at_max_run = 0;
            }
        }
        self.next_ns = Some(b.end_ns());
        let stuck_samples = self.cfg.stuck_s * b.sample_rate_hz;
        let names = b.channels.clone();
        let fast = self.scan_rows(b, stuck_samples);
        for (c, s) in self.ch.iter_mut().enumerate() {
            let mut change = |kind: HealthKind, active, t_ns| {
                out.push(kind.fault(names[c].clone(), active, t_ns))
            };
            if let Some(f) = &fast {
                let changed_at = f.changed[c].checked_sub(1).map(|k| k as usize);
                let all_same = match changed_at {
                    None => true,
                    Some(0) => s.last.is_none(),
                    Some(_) => false,
                };
                (s.last, s.max_abs, s.at_max_run) = (Some(f.last[c]), f.max_abs[c], f.run[c]);
                if let Some(k) = changed_at {
                    s.same_since_ns = b.sample_time_ns(k);
                }
                let stats = (f.sum[c], f.sum2[c], rows);
                Self::judge(s, &self.cfg, b, stats, all_same, &mut change);
                continue;
            }
            let (mut sum, mut sum2, mut finite) = (0.0f64, 0.0f64, 0usize);
            let mut all_same = true;
            // Sample times are rounded per sample (`sample_time_ns`), which
            // costs more than the checks: taken only where one is kept. The
            // channel's state is worked on in locals (registers), written back
            // after the block.
            let mut changed_at: Option<usize> = None;
            let (mut last, mut max_abs, mut run) = (s.last, s.max_abs, s.at_max_run);
            for k in 0..rows {
                let v = b.data[k * n + c];
                if !v.is_finite() {
                    last = None;
                    run = 0;
                    all_same = false;
                    continue;
                }
                let bits = v.to_bits();
                if last != Some(bits) {
                    if last.is_some() {
                        all_same = false;
                    }
                    last = Some(bits);
                    changed_at = Some(k);
                    if s.stuck {
                        s.stuck = false;
                        change(HealthKind::Stuck, false, b.sample_time_ns(k));
                    }
                }
                let a = v.abs();
                if a > max_abs {
                    max_abs = a;
                    run = 1;
                } else if a == max_abs && a > 0.0 {
                    run += 1;
                } else {
                    if run >= self.cfg.clip_run && (run as f64) < stuck_samples {
                        let t = b.sample_time_ns(k);
                        s.last_clip_ns = Some(t);
                        if !s.clipped {
                            s.clipped = true;
                            change(HealthKind::Clipped, true, t);
                        }
                    }
                    run = 0;
                }
                let x = v as f64;
                sum += x;
                sum2 += x * x;
                finite += 1;
            }
            (s.last, s.max_abs, s.at_max_run) = (last, max_abs, run);
            if let Some(k) = changed_at {
                s.same_since_ns = b.sample_time_ns(k);
            }
            Self::judge(s, &self.cfg, b, (sum, sum2, finite), all_same, &mut change);
        }
    }

    /// A channel's states after a block, from its scan: `stats` = (sum, sum
    /// of squares, count) of its finite samples, `all_same` = no sample
    /// differed from the one before.
    fn judge(
        s: &mut Chan,
        cfg: &HealthConfig,
        b: &AccelBlock,
        (sum, sum2, finite): (f64, f64, usize),
        all_same: bool,
        change: &mut impl FnMut(HealthKind, bool, u64),
    ) {
        let end = b.end_ns();
        let stuck_ns = (cfg.stuck_s * 1e9) as u64;
        let dead_ns = (cfg.dead_s * 1e9) as u64;
        {
            if s.last.is_some() && !s.stuck && end.saturating_sub(s.same_since_ns) > stuck_ns {
                s.stuck = true;
                change(
                    HealthKind::Stuck,
                    true,
                    s.same_since_ns.saturating_add(stuck_ns),
                );
            }
            if finite > 0 {
                let mean = sum / finite as f64;
                let var = (sum2 / finite as f64 - mean * mean).max(0.0);
                let quiet = var.sqrt() < cfg.dead_floor_mps2 && !all_same;
                if quiet {
                    let since = *s.quiet_since_ns.get_or_insert(b.first_sample_ns);
                    if !s.dead && end.saturating_sub(since) > dead_ns {
                        s.dead = true;
                        change(HealthKind::Dead, true, end);
                    }
                } else if !all_same {
                    s.quiet_since_ns = None;
                    if s.dead {
                        s.dead = false;
                        change(HealthKind::Dead, false, b.first_sample_ns);
                    }
                }
            }
            if s.clipped
                && s.last_clip_ns
                    .is_some_and(|t| end.saturating_sub(t) > dead_ns)
            {
                s.clipped = false;
                change(HealthKind::Clipped, false, end);
            }
        }
    }

    /// The usual block (every sample finite, no channel stuck) scanned row by
    /// row, every channel at once (vector loops; compiled for AVX2 when the
    /// CPU has it), rows where a channel is at its extreme or in a run there
    /// followed up channel by channel. `None` where the channel-by-channel
    /// scan must run instead: an unusual block, or a clip found (its fault
    /// must come in channel order). Nothing is changed here.
    fn scan_rows(&self, b: &AccelBlock, stuck_samples: f64) -> Option<Scan> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked on the line above.
            return unsafe { self.scan_rows_avx2(b, stuck_samples) };
        }
        self.scan_rows_generic(b, stuck_samples)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn scan_rows_avx2(&self, b: &AccelBlock, stuck_samples: f64) -> Option<Scan> {
        self.scan_rows_generic(b, stuck_samples)
    }

    #[inline(always)]
    fn scan_rows_generic(&self, b: &AccelBlock, stuck_samples: f64) -> Option<Scan> {
        let n = self.ch.len();
        if self.cfg.clip_run == 0
            || b.n_channels() != n
            || b.n_samples() >= u32::MAX as usize
            || self.ch.iter().any(|s| s.stuck)
            || !b.data.iter().fold(true, |ok, v| ok & v.is_finite())
        {
            return None;
        }
        let row0 = b.data.get(..n)?;
        let mut f = Scan {
            // No sample before: one that differs from the first, as the
            // channel scan counts a first sample as a change.
            last: self
                .ch
                .iter()
                .zip(row0)
                .map(|(s, v)| s.last.unwrap_or(!v.to_bits()))
                .collect(),
            max_abs: self.ch.iter().map(|s| s.max_abs).collect(),
            run: self.ch.iter().map(|s| s.at_max_run).collect(),
            changed: vec![0; n],
            sum: vec![0.0; n],
            sum2: vec![0.0; n],
        };
        for (k, row) in b.data.chunks_exact(n).enumerate() {
            let mut follow = false;
            let (last, changed) = (&mut f.last[..n], &mut f.changed[..n]);
            let (sum, sum2) = (&mut f.sum[..n], &mut f.sum2[..n]);
            let (max_abs, run) = (&f.max_abs[..n], &f.run[..n]);
            // Row indices grow, so the last changed row is a running maximum
            // (+1, 0 for none): no select stored back, which a vector loop
            // would turn into slow masked stores.
            let k1 = k as u32 + 1;
            for c in 0..n {
                let v = row[c];
                let bits = v.to_bits();
                changed[c] = changed[c].max(k1 * u32::from(bits != last[c]));
                last[c] = bits;
                let x = v as f64;
                sum[c] += x;
                sum2[c] += x * x;
                follow |= v.abs() >= max_abs[c] || run[c] != 0;
            }
            if follow {
                for (c, v) in row.iter().enumerate() {
                    let a = v.abs();
                    if a > f.max_abs[c] {
                        f.max_abs[c] = a;
                        f.run[c] = 1;
                    } else if a == f.max_abs[c] && a > 0.0 {
                        f.run[c] += 1;
                    } else {
                        let r = f.run[c];
                        if r >= self.cfg.clip_run && (r as f64) < stuck_samples {
                            return None;
                        }
                        f.run[c] = 0;
                    }
                }
            }
        }
        Some(f)
    }
}

/// What [`ChannelHealth::scan_rows`] found, per channel: the last sample's
/// bits, largest |a| and run at it, the last row that changed plus one (0:
/// none), sum and sum of squares.
struct Scan {
    last: Vec<u32>,
    max_abs: Vec<f32>,
    run: Vec<usize>,
    changed: Vec<u32>,
    sum: Vec<f64>,
    sum2: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const FS: f64 = 5120.0;

    /// A health fault as (channel, kind, active, t_ns).
    #[derive(Debug)]
    struct Change {
        channel: String,
        kind: HealthKind,
        active: bool,
        t_ns: u64,
    }

    /// `seconds` of 3-channel blocks of 256 rows from `f(channel, t)`.
    fn run(seconds: f64, f: &mut dyn FnMut(usize, f64) -> f32) -> Vec<Change> {
        let ch: Arc<[String]> = vec!["a".to_string(), "b".into(), "c".into()].into();
        let mut h = ChannelHealth::new(&HealthConfig::default());
        let mut out = Vec::new();
        let blocks = (seconds * FS / 256.0) as usize;
        for k in 0..blocks {
            let mut data = Vec::new();
            for i in 0..256 {
                let t = (k * 256 + i) as f64 / FS;
                for c in 0..3 {
                    data.push(f(c, t));
                }
            }
            let b = AccelBlock {
                first_sample_ns: (k as f64 * 256.0 * 1e9 / FS).round() as u64,
                seq: k as u64,
                sample_rate_hz: FS,
                channels: ch.clone(),
                data,
            };
            h.push(&b, &mut out);
        }
        out.into_iter()
            .map(|f| {
                let t_ns = f.t_ns();
                let (kind, channel, active) = match f {
                    Fault::ChannelStuck {
                        channel, active, ..
                    } => (HealthKind::Stuck, channel, active),
                    Fault::ChannelDead {
                        channel, active, ..
                    } => (HealthKind::Dead, channel, active),
                    Fault::ChannelClipped {
                        channel, active, ..
                    } => (HealthKind::Clipped, channel, active),
                    other => panic!("not a health fault: {other:?}"),
                };
                Change {
                    t_ns,
                    channel,
                    kind,
                    active,
                }
            })
            .collect()
    }

    fn noise(rng: &mut ChaCha8Rng, amp: f64) -> f32 {
        (rng.random_range(-1.0..1.0) * amp) as f32
    }

    #[test]
    fn healthy_noise_and_sines_raise_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = run(15.0, &mut |c, t| {
            let s = (2.0 * std::f64::consts::PI * (3.0 + c as f64) * t).sin();
            (0.3 * s) as f32 + noise(&mut rng, 1e-3)
        });
        assert!(out.is_empty(), "{out:?}");
    }

    #[test]
    fn a_frozen_channel_is_stuck_after_stuck_s_and_clears_when_it_moves() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // Channel b freezes at 0.25 m/s^2 from 1 s to 5 s.
        let out = run(8.0, &mut |c, t| {
            if c == 1 && (1.0..5.0).contains(&t) {
                0.25
            } else {
                noise(&mut rng, 1e-2)
            }
        });
        let kinds: Vec<_> = out
            .iter()
            .map(|e| (e.channel.as_str(), e.kind, e.active))
            .collect();
        assert_eq!(
            kinds,
            vec![
                ("b", HealthKind::Stuck, true),
                ("b", HealthKind::Stuck, false)
            ]
        );
        // Entered 2 s after the freeze began, left when it moved (5 s).
        assert!((out[0].t_ns as f64 * 1e-9 - 3.0).abs() < 1e-3, "{out:?}");
        assert!((out[1].t_ns as f64 * 1e-9 - 5.0).abs() < 1e-3, "{out:?}");
    }

    #[test]
    fn a_channel_reading_only_its_noise_floor_is_dead() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let out = run(14.0, &mut |c, _| {
            if c == 2 {
                0.01 + noise(&mut rng, 1e-7)
            } else {
                noise(&mut rng, 1e-2)
            }
        });
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(
            (out[0].channel.as_str(), out[0].kind),
            ("c", HealthKind::Dead)
        );
        let t = out[0].t_ns as f64 * 1e-9;
        assert!(t > 10.0 && t < 10.1, "{t}");
    }

    #[test]
    fn a_sine_cut_at_its_rail_is_clipped_and_an_unclipped_one_is_not() {
        let out = run(3.0, &mut |c, t| {
            let s = 2.0 * (2.0 * std::f64::consts::PI * 5.0 * t).sin();
            match c {
                0 => s.clamp(-1.5, 1.5) as f32,
                _ => s as f32,
            }
        });
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(
            (out[0].channel.as_str(), out[0].kind, out[0].active),
            ("a", HealthKind::Clipped, true)
        );
        // First clip ends after the first crest: sin > 0.75 for t < 0.1 s.
        assert!(out[0].t_ns < 100_000_000, "{out:?}");
    }
}
