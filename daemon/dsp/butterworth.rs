//! Digital Butterworth design as second-order sections, the way
//! `scipy.signal.butter(N, Wn, btype, fs=fs, output='sos')` does it: analog
//! prototype poles, prewarped edges, analog LP->LP/HP/BP transform, bilinear
//! transform, poles paired into conjugate sections.
//!
//! Order convention (same as scipy): `order` is the order of the low-pass
//! prototype. A low-pass or high-pass of order N has N poles; a band-pass of
//! "order N" has N poles per edge, 2N poles in all, i.e. N second-order
//! sections. The project's default comfort band-pass, order 4 at 1-10 Hz,
//! therefore has 8 poles and 4 sections and falls off at 4 x 20 = 80 dB/decade
//! on each side.
//!
//! Everything is f64: at 1 Hz with fs = 5120 Hz the digital poles lie about
//! 1.2e-3 from z = 1, which single precision could not place.

use super::{check_fs, DspError};
use rustfft::num_complex::Complex64;
use std::f64::consts::PI;

/// Highest prototype order accepted; beyond this the design is numerically
/// meaningless for any use in this project.
pub const MAX_ORDER: usize = 24;

/// Which response to design. Frequencies are in Hz.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BandKind {
    LowPass(f64),
    HighPass(f64),
    /// Band-pass between the two -3 dB edges `(low, high)`.
    BandPass(f64, f64),
}

/// A cascade of second-order sections, each `[b0, b1, b2, a0, a1, a2]` with
/// `a0 = 1` (scipy's `sos` layout). First-order sections have `b2 = a2 = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Sos {
    sections: Vec<[f64; 6]>,
}

impl Sos {
    /// Builds a cascade from raw sections, normalising each by its `a0`.
    pub fn new(sections: Vec<[f64; 6]>) -> Result<Sos, DspError> {
        if sections.is_empty() {
            return Err(DspError::Parameter(
                "an SOS cascade needs at least one section".into(),
            ));
        }
        let mut out = Vec::with_capacity(sections.len());
        for s in sections {
            if !s.iter().all(|v| v.is_finite()) || s[3] == 0.0 {
                return Err(DspError::Parameter(format!("invalid section {s:?}")));
            }
            let a0 = s[3];
            out.push([s[0] / a0, s[1] / a0, s[2] / a0, 1.0, s[4] / a0, s[5] / a0]);
        }
        Ok(Sos { sections: out })
    }

    pub fn sections(&self) -> &[[f64; 6]] {
        &self.sections
    }

    pub fn n_sections(&self) -> usize {
        self.sections.len()
    }

    /// The cascade of `self` followed by `other`.
    pub fn then(&self, other: &Sos) -> Sos {
        let mut sections = self.sections.clone();
        sections.extend_from_slice(&other.sections);
        Sos { sections }
    }

    /// Complex response H(e^{j 2 pi f / fs}) evaluated from the coefficients.
    pub fn response(&self, f_hz: f64, fs: f64) -> Complex64 {
        let w = 2.0 * PI * f_hz / fs;
        // Expand each polynomial around z^-1 = 1, u = e^{-jw} - 1, computed
        // without cancellation, so the near-unit-circle poles of a 1 Hz filter
        // at 5120 Hz are evaluated as accurately as the coefficients allow.
        let u = Complex64::new(-2.0 * (w / 2.0).sin().powi(2), -w.sin());
        let poly = |c0: f64, c1: f64, c2: f64| {
            Complex64::new(c0 + c1 + c2, 0.0) + u * (c1 + 2.0 * c2) + u * u * c2
        };
        self.sections.iter().fold(Complex64::new(1.0, 0.0), |h, s| {
            h * poly(s[0], s[1], s[2]) / poly(1.0, s[4], s[5])
        })
    }

    /// `(gain, phase)` at `f_hz`: |H| and arg H in radians (in (-pi, pi]).
    pub fn frequency_response(&self, f_hz: f64, fs: f64) -> (f64, f64) {
        let h = self.response(f_hz, fs);
        (h.norm(), h.arg())
    }

    /// 20 log10 |H(f)|.
    pub fn gain_db(&self, f_hz: f64, fs: f64) -> f64 {
        20.0 * self.response(f_hz, fs).norm().log10()
    }

    /// Group delay -d(arg H)/dw in samples at `f_hz`, exact from the
    /// coefficients (not a finite difference). Undefined on a zero of H.
    pub fn group_delay_samples(&self, f_hz: f64, fs: f64) -> f64 {
        let w = 2.0 * PI * f_hz / fs;
        let z1 = Complex64::new(w.cos(), -w.sin());
        let z2 = z1 * z1;
        // For P(z) = sum c_k z^-k the delay is Re(sum k c_k z^-k / P).
        let tau = |c0: f64, c1: f64, c2: f64| {
            let p = z1 * c1 + z2 * c2 + c0;
            let d = z1 * c1 + z2 * (2.0 * c2);
            (d / p).re
        };
        self.sections
            .iter()
            .map(|s| tau(s[0], s[1], s[2]) - tau(1.0, s[4], s[5]))
            .sum()
    }
}

/// Designs a digital Butterworth filter of prototype order `order` (see the
/// module doc for what the order means for a band-pass) at sample rate `fs`.
pub fn butter(order: usize, kind: BandKind, fs: f64) -> Result<Sos, DspError> {
    check_fs(fs)?;
    if order == 0 || order > MAX_ORDER {
        return Err(DspError::Order {
            order,
            max: MAX_ORDER,
        });
    }
    let nyq = fs / 2.0;
    let check_f = |f: f64| {
        if f.is_finite() && f > 0.0 && f < nyq {
            Ok(())
        } else {
            Err(DspError::Cutoff {
                f_hz: f,
                nyquist_hz: nyq,
            })
        }
    };
    let fs2 = 2.0 * fs;
    let warp = |f: f64| fs2 * (PI * f / fs).tan();
    let proto = prototype_poles(order);

    // Analog poles after the band transform, and the digital zeros (all on
    // z = +-1 for Butterworth) plus the reference frequency where |H| = 1.
    let (analog, zeros_at_plus1, zeros_at_minus1, f_ref): (Vec<Complex64>, usize, usize, f64) =
        match kind {
            BandKind::LowPass(fc) => {
                check_f(fc)?;
                let wc = warp(fc);
                (proto.iter().map(|p| p * wc).collect(), 0, order, 0.0)
            }
            BandKind::HighPass(fc) => {
                check_f(fc)?;
                let wc = warp(fc);
                (proto.iter().map(|p| wc / p).collect(), order, 0, nyq)
            }
            BandKind::BandPass(lo, hi) => {
                if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi && hi < nyq) {
                    return Err(DspError::BandEdges {
                        low_hz: lo,
                        high_hz: hi,
                    });
                }
                let (w1, w2) = (warp(lo), warp(hi));
                let (w0sq, bw) = (w1 * w2, w2 - w1);
                let mut v = Vec::with_capacity(2 * order);
                for p in &proto {
                    // Roots of s^2 - p bw s + w0^2 = 0; the smaller root from
                    // the product w0^2 to avoid cancellation.
                    let pb = p * (bw / 2.0);
                    let disc = (pb * pb - w0sq).sqrt();
                    let r1 = if (pb + disc).norm() >= (pb - disc).norm() {
                        pb + disc
                    } else {
                        pb - disc
                    };
                    v.push(r1);
                    v.push(w0sq / r1);
                }
                // Digital image of the analog centre sqrt(w1 w2), where the
                // analog band-pass equals the prototype at DC.
                let f0 = fs / PI * (w0sq.sqrt() / fs2).atan();
                (v, order, order, f0)
            }
        };

    let digital: Vec<Complex64> = analog.iter().map(|p| (fs2 + p) / (fs2 - p)).collect();
    let sections = pair_into_sections(&digital, zeros_at_plus1, zeros_at_minus1);
    let mut sos = Sos { sections };

    // Each section is scaled to unit gain at the reference frequency so that
    // no intermediate signal is tiny or huge; the product then has |H| = 1
    // there, which is exactly the Butterworth value. The exact H there is +1
    // (real, positive), so the sign is fixed on the first section.
    for s in sos.sections.iter_mut() {
        let one = Sos { sections: vec![*s] };
        let g = one.response(f_ref, fs).norm();
        for b in s.iter_mut().take(3) {
            *b /= g;
        }
    }
    if sos.response(f_ref, fs).re < 0.0 {
        for b in sos.sections[0].iter_mut().take(3) {
            *b = -*b;
        }
    }
    Ok(sos)
}

/// Time for a band-pass of prototype order `order` to forget a (re)start:
/// its slowest poles sit at the low corner with damping sin(pi / 2N) (0.38
/// for order 4: time constant 0.42 s at 1 Hz); 4.8 time constants bring the
/// transient below 1 % (2 s at 1 Hz, order 4).
pub fn settle_s(low_corner_hz: f64, order: usize) -> f64 {
    let zeta = (PI / (2.0 * order.max(1) as f64)).sin();
    4.8 / (zeta * 2.0 * PI * low_corner_hz)
}

/// Left-half-plane poles of the normalised analog Butterworth prototype
/// (|p| = 1), scipy's `buttap`: p_k = -exp(j pi m / 2N), m = -N+1, -N+3, .., N-1.
pub fn prototype_poles(order: usize) -> Vec<Complex64> {
    let n = order as f64;
    (0..order)
        .map(|i| {
            let m = -(n - 1.0) + 2.0 * i as f64;
            -Complex64::from_polar(1.0, PI * m / (2.0 * n))
        })
        .collect()
}

/// Groups digital poles into conjugate pairs (real poles pair with each other,
/// a last odd one makes a first-order section) and hands each section its
/// zeros: `plus1` zeros at z = +1 and `minus1` at z = -1, two per section.
/// Sections are ordered from the pole farthest from the unit circle to the
/// nearest, as scipy does.
fn pair_into_sections(poles: &[Complex64], plus1: usize, minus1: usize) -> Vec<[f64; 6]> {
    let tol = 1e-12;
    let complex: Vec<Complex64> = poles.iter().filter(|p| p.im > tol).copied().collect();
    let mut real: Vec<f64> = poles
        .iter()
        .filter(|p| p.im.abs() <= tol)
        .map(|p| p.re)
        .collect();
    real.sort_by(|a, b| a.abs().total_cmp(&b.abs()));

    let mut dens: Vec<[f64; 3]> = complex
        .iter()
        .map(|p| [1.0, -2.0 * p.re, p.norm_sqr()])
        .collect();
    let mut it = real.chunks(2);
    for c in it.by_ref() {
        if c.len() == 2 {
            dens.push([1.0, -(c[0] + c[1]), c[0] * c[1]]);
        } else {
            dens.push([1.0, -c[0], 0.0]);
        }
    }
    // Farthest from the unit circle first (radius = sqrt(a2) or |a1| for
    // first-order sections).
    let radius = |d: &[f64; 3]| {
        if d[2] != 0.0 {
            d[2].abs().sqrt()
        } else {
            d[1].abs()
        }
    };
    dens.sort_by(|a, b| radius(a).total_cmp(&radius(b)));

    let (mut p1, mut m1) = (plus1, minus1);
    dens.iter()
        .map(|d| {
            let n_zeros = if d[2] == 0.0 { 1 } else { 2 };
            // Multiply (1 - z^-1)^i (1 + z^-1)^j with i + j = n_zeros,
            // handing out +1 and -1 zeros evenly.
            let mut num = vec![1.0];
            for _ in 0..n_zeros {
                let root = if p1 >= m1 && p1 > 0 {
                    p1 -= 1;
                    1.0
                } else if m1 > 0 {
                    m1 -= 1;
                    -1.0
                } else {
                    // Unreachable for Butterworth (as many zeros as poles);
                    // a zero at +1 keeps the section well formed regardless.
                    p1 = p1.saturating_sub(1);
                    1.0
                };
                let mut next = vec![0.0; num.len() + 1];
                for (k, c) in num.iter().enumerate() {
                    next[k] += c;
                    next[k + 1] -= c * root;
                }
                num = next;
            }
            num.resize(3, 0.0);
            [num[0], num[1], num[2], 1.0, d[1], d[2]]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::sos_filter::SosFilter;
    use crate::dsp::testutil::fit_sine;

    /// Analog Butterworth prototype magnitude and phase at normalised
    /// frequency nu (rad/s for a 1 rad/s cut-off): |H| from the closed form,
    /// phase from the poles, both independent of the design code.
    fn proto_response(order: usize, nu: f64) -> (f64, f64) {
        let mag = 1.0 / (1.0 + nu.abs().powi(2 * order as i32)).sqrt();
        let n = order as f64;
        let mut phase = 0.0;
        for k in 1..=order {
            let theta = PI * (2.0 * k as f64 + n - 1.0) / (2.0 * n);
            let p = Complex64::from_polar(1.0, theta);
            phase -= (Complex64::new(0.0, nu) - p).arg();
        }
        (mag, phase)
    }

    fn wrap(a: f64) -> f64 {
        let mut x = a % (2.0 * PI);
        if x > PI {
            x -= 2.0 * PI;
        }
        if x <= -PI {
            x += 2.0 * PI;
        }
        x
    }

    fn warp(f: f64, fs: f64) -> f64 {
        2.0 * fs * (PI * f / fs).tan()
    }

    fn assert_matches(sos: &Sos, fs: f64, f: f64, want: (f64, f64), tol_rel: f64) {
        let (g, ph) = sos.frequency_response(f, fs);
        assert!(
            ((g - want.0) / want.0).abs() < tol_rel,
            "gain at {f} Hz: {g} vs analytic {}",
            want.0
        );
        // Phase only compared where the gain is not negligible.
        if want.0 > 1e-6 {
            let d = wrap(ph - want.1);
            assert!(
                d.abs() < 1e-7,
                "phase at {f} Hz: {ph} vs analytic {} (diff {d})",
                want.1
            );
        }
    }

    #[test]
    fn lowpass_matches_analytic_butterworth() {
        for &(order, fc, fs) in &[
            (1usize, 100.0, 1000.0),
            (2, 32.0, 5120.0),
            (5, 200.0, 5120.0),
            (8, 27.0, 640.0),
        ] {
            let sos = butter(order, BandKind::LowPass(fc), fs).unwrap();
            assert_eq!(sos.n_sections(), order.div_ceil(2));
            let wc = warp(fc, fs);
            for &f in &[0.1, 0.3 * fc, fc, 1.7 * fc, 0.4 * fs] {
                let want = proto_response(order, warp(f, fs) / wc);
                assert_matches(&sos, fs, f, want, 1e-9);
            }
            // -3 dB exactly at the (prewarped) cut-off.
            assert!((sos.frequency_response(fc, fs).0 - 0.5f64.sqrt()).abs() < 1e-12);
        }
    }

    #[test]
    fn highpass_matches_analytic_butterworth() {
        for &(order, fc, fs) in &[(1usize, 10.0, 1000.0), (3, 0.5, 5120.0), (4, 100.0, 5120.0)] {
            let sos = butter(order, BandKind::HighPass(fc), fs).unwrap();
            let wc = warp(fc, fs);
            for &f in &[0.2 * fc, fc, 3.0 * fc, 0.45 * fs] {
                // H_hp(s) = H_lp(wc / s): at s = j W the prototype sees -j wc/W.
                let want = proto_response(order, -wc / warp(f, fs));
                assert_matches(&sos, fs, f, want, 1e-9);
            }
        }
    }

    #[test]
    fn bandpass_1_10_hz_at_5120_matches_analytic_including_1_hz() {
        let fs = 5120.0;
        for order in [2usize, 4, 5] {
            let sos = butter(order, BandKind::BandPass(1.0, 10.0), fs).unwrap();
            // scipy's convention: order per edge, 2N poles, N sections.
            assert_eq!(sos.n_sections(), order);
            let (w1, w2) = (warp(1.0, fs), warp(10.0, fs));
            let (w0sq, bw) = (w1 * w2, w2 - w1);
            for &f in &[
                0.2,
                0.5,
                1.0,
                2.0,
                10f64.sqrt(),
                5.0,
                7.66,
                10.0,
                15.0,
                40.0,
                500.0,
            ] {
                let w = warp(f, fs);
                // Analog LP->BP: s -> (s^2 + w0^2) / (s bw); at s = jW the
                // prototype sees j (W^2 - w0^2) / (W bw).
                let want = proto_response(order, (w * w - w0sq) / (w * bw));
                assert_matches(&sos, fs, f, want, 1e-8);
            }
            // Both edges at -3 dB, centre at 0 dB.
            for f in [1.0, 10.0] {
                assert!((sos.gain_db(f, fs) + 10.0 * 2f64.log10()).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn sine_through_bandpass_settles_to_designed_gain_and_phase() {
        let fs = 5120.0;
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), fs).unwrap();
        for &f in &[1.0, 5.0, 15.0] {
            let mut filt = SosFilter::new(&sos);
            let n = (40.0 * fs) as usize;
            let y: Vec<f64> = (0..n)
                .map(|k| filt.process_sample((2.0 * PI * f * k as f64 / fs).sin()))
                .collect();
            // Fit over the last 5 s, by then the slowest pole (~1 s time
            // constant) has decayed by e^-30.
            let k0 = n - (5.0 * fs) as usize;
            let (amp, ph) = fit_sine(&y[k0..], f, fs, k0);
            let (g, phase) = sos.frequency_response(f, fs);
            assert!(
                (amp - g).abs() < 1e-9 * g.max(1e-3),
                "f={f}: amplitude {amp} vs |H| {g}"
            );
            assert!(
                wrap(ph - phase).abs() < 1e-7,
                "f={f}: phase {ph} vs {phase}"
            );
        }
    }

    #[test]
    fn group_delay_matches_finite_difference_of_phase() {
        let fs = 5120.0;
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), fs).unwrap();
        for &f in &[2.0, 5.0, 9.0] {
            let df = 1e-4;
            let dphi =
                wrap(sos.frequency_response(f + df, fs).1 - sos.frequency_response(f - df, fs).1);
            let fd = -dphi / (2.0 * PI * 2.0 * df / fs);
            let gd = sos.group_delay_samples(f, fs);
            assert!(((gd - fd) / gd).abs() < 1e-5, "f={f}: {gd} vs {fd}");
        }
    }

    #[test]
    fn bad_designs_are_errors_not_panics() {
        assert!(matches!(
            butter(0, BandKind::LowPass(10.0), 100.0),
            Err(DspError::Order { .. })
        ));
        assert!(matches!(
            butter(4, BandKind::LowPass(60.0), 100.0),
            Err(DspError::Cutoff { .. })
        ));
        assert!(matches!(
            butter(4, BandKind::BandPass(10.0, 1.0), 100.0),
            Err(DspError::BandEdges { .. })
        ));
        assert!(matches!(
            butter(4, BandKind::HighPass(1.0), f64::NAN),
            Err(DspError::SampleRate(_))
        ));
        assert!(Sos::new(vec![]).is_err());
        assert!(Sos::new(vec![[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]).is_err());
    }

    /// The widest band the configuration accepts (`config::MIN_CORNER_OVER_FS`
    /// and `MAX_CORNER_OVER_FS` of the rate, the highest order it accepts)
    /// still passes its centre at unit gain once `settle_s` has passed,
    /// filtered sample by sample in f64: the bounds are where the design is
    /// still trustworthy (order 12 over this band amplifies its start-up
    /// transient ~1e10 times), not a guess.
    #[test]
    fn the_widest_accepted_band_passes_its_centre_after_settling() {
        let fs = 5120.0;
        let (lo, hi) = (
            crate::config::MIN_CORNER_OVER_FS * fs,
            crate::config::MAX_CORNER_OVER_FS * fs,
        );
        let order = crate::config::MAX_BANDPASS_ORDER;
        let sos = butter(order, BandKind::BandPass(lo, hi), fs).unwrap();
        let f = (lo * hi).sqrt();
        assert!((sos.gain_db(f, fs)).abs() < 1e-6);
        let mut filt = SosFilter::new(&sos);
        let n = ((settle_s(lo, order) + 5.0) * fs) as usize;
        let y: Vec<f64> = (0..n)
            .map(|k| filt.process_sample((2.0 * PI * f * k as f64 / fs).sin()))
            .collect();
        let k0 = n - (5.0 * fs) as usize;
        let (amp, _) = fit_sine(&y[k0..], f, fs, k0);
        assert!((amp - 1.0).abs() < 1e-3, "amplitude {amp}");
        assert!(y.iter().all(|v| v.abs() < 3.0));
    }

    #[test]
    fn settling_time_is_the_papers_two_seconds_at_1_hz_order_4() {
        assert!((settle_s(1.0, 4) - 2.0).abs() < 0.01);
        assert!(settle_s(1.0, 8) > settle_s(1.0, 4));
    }
}
