//! SYNTHETIC test data for the OMA tests and the `oma` bench: modal
//! superposition of white-noise-driven SDOF oscillators plus measurement noise.
//! Each mode is discretised exactly (zero-order hold on the force), so the
//! discrete poles are exactly exp(lambda dt) of the continuous ones and the
//! generator's f and zeta are the truth SSI must recover.
//!
//! Compiled into the tests (`#[cfg(test)]`) and included by path into
//! `benches/oma.rs`; it refers to nothing else of the crate.
#![allow(dead_code)]

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

#[derive(Debug, Clone)]
pub struct SynthMode {
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    /// One value per channel.
    pub shape: Vec<f64>,
    /// RMS of this mode's modal acceleration.
    pub amplitude: f64,
}

/// Shapes on the sensor positions (x along the span, y across; metres):
/// mode 1 vertical bending sin(pi x/L); modes 2, 3 torsional
/// (y/0.75) sin(pi x/L) and (y/0.75) sin(2 pi x/L).
pub fn bridge_modes(
    positions: &[(f64, f64)],
    span_m: f64,
    freqs: [f64; 3],
    zetas: [f64; 3],
) -> Vec<SynthMode> {
    let s1: Vec<f64> = positions
        .iter()
        .map(|&(x, _)| (PI * x / span_m).sin())
        .collect();
    let s2: Vec<f64> = positions
        .iter()
        .map(|&(x, y)| y / 0.75 * (PI * x / span_m).sin())
        .collect();
    let s3: Vec<f64> = positions
        .iter()
        .map(|&(x, y)| y / 0.75 * (2.0 * PI * x / span_m).sin())
        .collect();
    [s1, s2, s3]
        .into_iter()
        .enumerate()
        .map(|(k, shape)| SynthMode {
            frequency_hz: freqs[k],
            damping_ratio: zetas[k],
            shape,
            amplitude: 1.0,
        })
        .collect()
}

/// The paper's table 1 modes (7.66 / 10.96 / 15.01 Hz, 1.4 / 1.3 / 1.0 %).
pub fn paper_modes(positions: &[(f64, f64)], span_m: f64) -> Vec<SynthMode> {
    bridge_modes(
        positions,
        span_m,
        [7.66, 10.96, 15.01],
        [0.014, 0.013, 0.010],
    )
}

/// Modes that are not the paper's: 3.2 / 5.9 / 12.4 Hz at 2.5 / 0.8 / 1.8 %.
pub fn other_modes(positions: &[(f64, f64)], span_m: f64) -> Vec<SynthMode> {
    bridge_modes(positions, span_m, [3.2, 5.9, 12.4], [0.025, 0.008, 0.018])
}

/// Three modes with shapes along a line of `l` sensors (small oracle cases).
pub fn reference_modes_on_line(l: usize) -> Vec<SynthMode> {
    let pos: Vec<(f64, f64)> = (0..l)
        .map(|c| {
            (
                (c as f64 + 1.0) / (l as f64 + 1.0),
                if c % 2 == 0 { 0.75 } else { -0.75 },
            )
        })
        .collect();
    paper_modes(&pos, 1.0)
}

/// `n` samples at `fs` of the modal superposition, row-major interleaved,
/// with white measurement noise of `noise_frac` times each channel's RMS.
pub fn ambient(modes: &[SynthMode], fs: f64, n: usize, noise_frac: f64, seed: u64) -> Vec<f64> {
    let l = modes.first().map_or(0, |m| m.shape.len());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0.0; n * l];
    let warmup = 4000;
    for m in modes {
        let acc = sdof_acceleration(m.frequency_hz, m.damping_ratio, fs, n + warmup, &mut rng);
        let acc = &acc[warmup..];
        let rms = (acc.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let g = m.amplitude / rms;
        for (k, a) in acc.iter().enumerate() {
            for (c, s) in m.shape.iter().enumerate() {
                out[k * l + c] += g * a * s;
            }
        }
    }
    for c in 0..l {
        let rms = ((0..n).map(|k| out[k * l + c].powi(2)).sum::<f64>() / n as f64).sqrt();
        for k in 0..n {
            let e: f64 = StandardNormal.sample(&mut rng);
            out[k * l + c] += noise_frac * rms * e;
        }
    }
    out
}

/// Acceleration of q'' + 2 zeta w q' + w^2 q = u with u white, held over
/// each sample (exact ZOH discretisation of the state [q, q']).
pub fn sdof_acceleration(f: f64, zeta: f64, fs: f64, n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let w = 2.0 * PI * f;
    let s = zeta * w;
    let wd = w * (1.0 - zeta * zeta).sqrt();
    let dt = 1.0 / fs;
    let (e, c, sn) = ((-s * dt).exp(), (wd * dt).cos(), (wd * dt).sin());
    let p00 = e * (c + s / wd * sn);
    let p01 = e * sn / wd;
    let p10 = -e * w * w / wd * sn;
    let p11 = e * (c - s / wd * sn);
    let g0 = (1.0 - p11 - 2.0 * s * p01) / (w * w);
    let g1 = p01;
    let (mut q, mut v) = (0.0, 0.0);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let u: f64 = StandardNormal.sample(rng);
        out.push(-w * w * q - 2.0 * s * v + u);
        let qn = p00 * q + p01 * v + g0 * u;
        let vn = p10 * q + p11 * v + g1 * u;
        q = qn;
        v = vn;
    }
    out
}

/// A free decay x(t) = A exp(-zeta w t) cos(wd t + phi) plus white noise of
/// `noise_frac` times the initial amplitude, preceded by `lead` zero samples.
pub fn free_decay_signal(
    f: f64,
    zeta: f64,
    fs: f64,
    n: usize,
    lead: usize,
    noise_frac: f64,
    seed: u64,
) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w = 2.0 * PI * f;
    let wd = w * (1.0 - zeta * zeta).sqrt();
    (0..n)
        .map(|k| {
            let e: f64 = StandardNormal.sample(&mut rng);
            let x = if k < lead {
                0.0
            } else {
                let t = (k - lead) as f64 / fs;
                (-zeta * w * t).exp() * (wd * t + 0.3).cos()
            };
            x + noise_frac * e
        })
        .collect()
}
