//! Ambient excitation: each mode driven by its own white force, band-limited
//! by a 4th-order Butterworth low-pass, through the exact zero-order-hold
//! discretisation of the modal SDOF (the force is held over each sample
//! interval; the state transition is the closed-form e^{A dt}, so there is no
//! integration error for that input at any sample rate).
//!
//! Level: for the nominal mode, the variance of the modal acceleration per
//! unit input variance is the sum of squares of the chain's impulse response
//! (computed, not approximated); the force RMS is set so the nominal bridge
//! gives the requested RMS. Hidden effects then change the dynamics but not
//! the force: a more damped bridge answers the same wind with less response.
//! Modal forces are independent of each other (a modelling assumption).

use super::scenario::Ambient;
use super::SynthError;
use crate::dsp::{butter, BandKind, SosFilter};
use crate::model::{ModalModel, Mode};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Exact ZOH discretisation of q'' + 2 zeta w q' + w^2 q = f / M.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sdof {
    phi: [[f64; 2]; 2],
    gam: [f64; 2],
    c2: f64,
    w2: f64,
    inv_m: f64,
    q: f64,
    v: f64,
}

impl Sdof {
    /// `dt` is the sample interval; requires 0 <= zeta < 1.
    pub fn new(mode: &Mode, dt: f64) -> Sdof {
        let w = mode.omega();
        let z = mode.damping_ratio;
        let sig = z * w;
        let wd = w * (1.0 - z * z).sqrt();
        let e = (-sig * dt).exp();
        let (s, c) = (wd * dt).sin_cos();
        let p11 = e * (c + sig / wd * s);
        let p12 = e * s / wd;
        let p21 = -w * w * p12;
        let p22 = e * (c - sig / wd * s);
        let inv_m = 1.0 / mode.modal_mass_kg;
        Sdof {
            phi: [[p11, p12], [p21, p22]],
            gam: [(1.0 - p11) / (w * w) * inv_m, p12 * inv_m],
            c2: 2.0 * sig,
            w2: w * w,
            inv_m,
            q: 0.0,
            v: 0.0,
        }
    }

    /// Acceleration at the current sample given the force held over the
    /// coming interval, then advances one sample.
    #[inline]
    pub fn step(&mut self, f: f64) -> f64 {
        let a = f * self.inv_m - self.c2 * self.v - self.w2 * self.q;
        let q = self.phi[0][0] * self.q + self.phi[0][1] * self.v + self.gam[0] * f;
        let v = self.phi[1][0] * self.q + self.phi[1][1] * self.v + self.gam[1] * f;
        self.q = q;
        self.v = v;
        a
    }

    pub fn state(&self) -> (f64, f64) {
        (self.q, self.v)
    }

    /// The discretisation of another mode (a new frequency), keeping the
    /// displacement and velocity: a stiffness that changes leaves both
    /// continuous, only the acceleration jumps. The same mode gives the
    /// same coefficients bit for bit.
    pub fn retune(&mut self, mode: &Mode, dt: f64) {
        let (q, v) = (self.q, self.v);
        *self = Sdof::new(mode, dt);
        self.q = q;
        self.v = v;
    }
}

/// Per-mode figures of an ambient campaign, for the truth file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AmbientModeTruth {
    /// RMS of the white input before the low-pass (N).
    pub force_rms_n: f64,
    /// RMS modal acceleration at the unit antinode the nominal mode gives
    /// (the requested one).
    pub nominal_rms_mps2: f64,
    /// The same computed for the true (effect-modified) mode.
    pub true_rms_mps2: f64,
}

/// RMS output per unit-variance white input of low-pass + SDOF, from the
/// impulse response run until it has decayed below 1e-9 of its energy.
pub fn unit_rms(mode: &Mode, lowpass_hz: f64, fs: f64) -> Result<f64, SynthError> {
    let sos = butter(4, BandKind::LowPass(lowpass_hz), fs)?;
    let mut lp = SosFilter::new(&sos);
    let mut s = Sdof::new(mode, 1.0 / fs);
    let sig = mode.damping_ratio * mode.omega();
    if sig <= 0.0 {
        return Ok(f64::INFINITY);
    }
    // Energy decays as exp(-2 sig t); ln(1e9)/2 = 10.4 time constants.
    let n = ((10.4 / sig + 10.0 / lowpass_hz) * fs).ceil().min(5e7) as usize;
    let mut acc = 0.0;
    for k in 0..n {
        let f = lp.process_sample(if k == 0 { 1.0 } else { 0.0 });
        let a = s.step(f);
        acc += a * a;
    }
    Ok(acc.sqrt())
}

/// Streaming generator of the modal accelerations.
pub(crate) struct AmbientGen {
    modes: Vec<(Sdof, SosFilter, f64, ChaCha8Rng)>,
    /// The true modes as tuned now (`retune` changes their frequency).
    tuned: Vec<Mode>,
    dt: f64,
    pub truth: Vec<AmbientModeTruth>,
}

impl AmbientGen {
    pub fn new(
        a: &Ambient,
        nominal: &ModalModel,
        truth_model: &ModalModel,
        fs: f64,
        mut rng_for_mode: impl FnMut(usize) -> ChaCha8Rng,
    ) -> Result<AmbientGen, SynthError> {
        let sos = butter(4, BandKind::LowPass(a.force_lowpass_hz), fs)?;
        let mut modes = Vec::new();
        let mut truth = Vec::new();
        for (j, (nm, tm)) in nominal.modes.iter().zip(&truth_model.modes).enumerate() {
            let target = a
                .mode_rms_mps2
                .get(j)
                .or(a.mode_rms_mps2.last())
                .copied()
                .unwrap_or(0.0);
            let g = unit_rms(nm, a.force_lowpass_hz, fs)?;
            if !g.is_finite() {
                return Err(SynthError::Invalid {
                    field: "bridge",
                    reason: "ambient needs nominal damping > 0".into(),
                });
            }
            let sigma = target / g;
            let gt = unit_rms(tm, a.force_lowpass_hz, fs)?;
            truth.push(AmbientModeTruth {
                force_rms_n: sigma,
                nominal_rms_mps2: target,
                true_rms_mps2: sigma * gt,
            });
            modes.push((
                Sdof::new(tm, 1.0 / fs),
                SosFilter::new(&sos),
                sigma,
                rng_for_mode(j),
            ));
        }
        Ok(AmbientGen {
            modes,
            tuned: truth_model.modes.clone(),
            dt: 1.0 / fs,
            truth,
        })
    }

    pub fn n_modes(&self) -> usize {
        self.modes.len()
    }

    /// Next `n` samples of every modal acceleration, mode-major into `out`.
    pub fn fill(&mut self, n: usize, out: &mut Vec<f64>) {
        out.clear();
        out.resize(n * self.modes.len(), 0.0);
        self.fill_range(out, n, 0, n);
    }

    /// The next `to - from` samples of every mode into rows `from..to` of
    /// `out` (mode-major, `n` rows per mode): a block filled in pieces, with
    /// `retune` between them, draws exactly what `fill` would.
    pub fn fill_range(&mut self, out: &mut [f64], n: usize, from: usize, to: usize) {
        for (j, (sdof, lp, sigma, rng)) in self.modes.iter_mut().enumerate() {
            for k in from..to {
                let w: f64 = StandardNormal.sample(rng);
                let f = lp.process_sample(*sigma * w);
                out[j * n + k] = sdof.step(f);
            }
        }
    }

    /// Mode `j` at `frequency_hz` from the next sample on (same damping
    /// ratio and modal mass: a stiffness change). The force is untouched.
    pub fn retune(&mut self, j: usize, frequency_hz: f64) {
        self.tuned[j].frequency_hz = frequency_hz;
        self.modes[j].0.retune(&self.tuned[j], self.dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ShapeKind;

    fn mode(f: f64, z: f64) -> Mode {
        Mode {
            frequency_hz: f,
            damping_ratio: z,
            modal_mass_kg: 405.0,
            shape: ShapeKind::Bending { half_waves: 1 },
        }
    }

    /// Slow oracle: RK4 with 64 substeps per sample on the same held force.
    fn rk4(m: &Mode, dt: f64, f: &[f64]) -> Vec<f64> {
        let (w, z, mm) = (m.omega(), m.damping_ratio, m.modal_mass_kg);
        let acc = |q: f64, v: f64, f: f64| f / mm - 2.0 * z * w * v - w * w * q;
        let (mut q, mut v) = (0.0, 0.0);
        let h = dt / 64.0;
        let mut out = Vec::new();
        for &fk in f {
            out.push(acc(q, v, fk));
            for _ in 0..64 {
                let (k1q, k1v) = (v, acc(q, v, fk));
                let (k2q, k2v) = (
                    v + 0.5 * h * k1v,
                    acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v, fk),
                );
                let (k3q, k3v) = (
                    v + 0.5 * h * k2v,
                    acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v, fk),
                );
                let (k4q, k4v) = (v + h * k3v, acc(q + h * k3q, v + h * k3v, fk));
                q += h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
        out
    }

    #[test]
    fn zoh_sdof_matches_fine_rk4_for_a_held_force() {
        let m = mode(7.63, 0.0155);
        let dt = 1.0 / 100.0; // coarse on purpose: the discretisation is exact
        let f: Vec<f64> = (0..400).map(|k| ((k * 7919) % 13) as f64 - 6.0).collect();
        let mut s = Sdof::new(&m, dt);
        let got: Vec<f64> = f.iter().map(|&x| s.step(x)).collect();
        let want = rk4(&m, dt, &f);
        let scale = want.iter().fold(0.0f64, |a, &b| a.max(b.abs()));
        for (g, w) in got.iter().zip(&want) {
            // The oracle's own error is ~(w h)^4 ~ 3e-9; a wrong term would be O(1).
            assert!((g - w).abs() < 1e-7 * scale, "{g} vs {w}");
        }
    }

    #[test]
    fn white_force_velocity_variance_matches_closed_form() {
        // m x'' + c x' + k x = w, E[w w'] = D delta: var(x') = D / (2 m c)
        // (Crandall & Mark). Held white samples of variance s2 have D = s2 dt.
        let m = mode(7.66, 0.014);
        let fs = 5120.0;
        let dt = 1.0 / fs;
        let mut s = Sdof::new(&m, dt);
        s.step(1.0);
        let mut acc = 0.0;
        let n = (30.0 / (m.damping_ratio * m.omega()) * fs) as usize;
        for _ in 0..n {
            acc += s.state().1 * s.state().1;
            s.step(0.0);
        }
        let c = 2.0 * m.damping_ratio * m.omega() * m.modal_mass_kg;
        let closed = dt / (2.0 * m.modal_mass_kg * c);
        assert!((acc / closed - 1.0).abs() < 0.01, "{}", acc / closed);
    }
}
