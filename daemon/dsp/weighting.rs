//! Frequency weightings of whole-body vibration and the vibration dose value.
//!
//! ISO 2631-1:1997 Annex A defines each weighting as an analog transfer
//! function, the product of a band limit (2nd-order Butterworth high-pass at
//! f1 and low-pass at f2), an acceleration-velocity transition (f3, f4, Q4)
//! and, for Wk and Wb, an upward step (f5, Q5, f6, Q6):
//!
//! - `Wk`: ISO 2631-1, vertical (z) acceleration, standing or seated;
//! - `Wd`: ISO 2631-1, horizontal (x, y);
//! - `Wb`: BS 6841:1987, vertical, which some footbridge guides use instead
//!   of Wk.
//!
//! The digital filter is the bilinear transform of each factor (one
//! second-order section each), fed through the same [`Sos`] machinery as
//! the band-pass. Its frequency warping moves the gain at 80 Hz by about
//! 0.25 dB at 1 kHz and 0.01 dB at 5120 Hz, so the rate must be at least
//! [`MIN_RATE_HZ`]: 80 Hz OMA data cannot be weighted, the raw stream can.
//!
//! The vibration dose value (ISO 2631-1 6.3.2, BS 6841) is the fourth root
//! of the time integral of the weighted acceleration's fourth power: it
//! grows with exposure time and weighs peaks more than the RMS does.

use super::{DspError, Sos};
use std::f64::consts::{PI, SQRT_2};

/// Lowest sample rate a weighting is designed at: up to the 80 Hz band the
/// standards tabulate, the bilinear transform's warping stays within
/// 0.25 dB (at 400 Hz it would be 1.7 dB at 80 Hz).
pub const MIN_RATE_HZ: f64 = 1000.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Weighting {
    Wk,
    Wd,
    Wb,
}

/// Annex A's parameters: band limits f1, f2; transition f3, f4, Q4; step
/// (f5, Q5, f6, Q6) where the weighting has one.
struct Params {
    f1: f64,
    f2: f64,
    f3: f64,
    f4: f64,
    q4: f64,
    step: Option<(f64, f64, f64, f64)>,
}

/// One analog second-order factor (b2 s^2 + b1 s + b0) / (a2 s^2 + a1 s + a0).
type Analog = ([f64; 3], [f64; 3]);

impl Weighting {
    pub const ALL: [Weighting; 3] = [Weighting::Wk, Weighting::Wd, Weighting::Wb];

    pub fn name(self) -> &'static str {
        match self {
            Weighting::Wk => "Wk",
            Weighting::Wd => "Wd",
            Weighting::Wb => "Wb",
        }
    }

    fn params(self) -> Params {
        match self {
            Weighting::Wk => Params {
                f1: 0.4,
                f2: 100.0,
                f3: 12.5,
                f4: 12.5,
                q4: 0.63,
                step: Some((2.37, 0.91, 3.35, 0.91)),
            },
            Weighting::Wd => Params {
                f1: 0.4,
                f2: 100.0,
                f3: 2.0,
                f4: 2.0,
                q4: 0.63,
                step: None,
            },
            Weighting::Wb => Params {
                f1: 0.4,
                f2: 100.0,
                f3: 16.0,
                f4: 16.0,
                q4: 0.55,
                step: Some((2.5, 0.9, 4.0, 0.95)),
            },
        }
    }

    /// The factors in s, [b2, b1, b0] over [a2, a1, a0].
    fn factors(self) -> Vec<Analog> {
        let p = self.params();
        let w = |f: f64| 2.0 * PI * f;
        let (w1, w2, w3, w4) = (w(p.f1), w(p.f2), w(p.f3), w(p.f4));
        let mut out = vec![
            // High-pass s^2 / (s^2 + sqrt2 w1 s + w1^2).
            ([1.0, 0.0, 0.0], [1.0, SQRT_2 * w1, w1 * w1]),
            // Low-pass w2^2 / (s^2 + sqrt2 w2 s + w2^2).
            ([0.0, 0.0, w2 * w2], [1.0, SQRT_2 * w2, w2 * w2]),
            // Transition (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2), times w4^2.
            ([0.0, w4 * w4 / w3, w4 * w4], [1.0, w4 / p.q4, w4 * w4]),
        ];
        if let Some((f5, q5, f6, q6)) = p.step {
            // Step (1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2)
            // (w5/w6)^2 = (s^2 + w5/Q5 s + w5^2) / (s^2 + w6/Q6 s + w6^2).
            let (w5, w6) = (w(f5), w(f6));
            out.push(([1.0, w5 / q5, w5 * w5], [1.0, w6 / q6, w6 * w6]));
        }
        out
    }

    /// |H(j 2 pi f)| of the standard's analog definition.
    pub fn analog_gain(self, f_hz: f64) -> f64 {
        let s = rustfft::num_complex::Complex64::new(0.0, 2.0 * PI * f_hz);
        self.factors()
            .iter()
            .map(|(b, a)| {
                let n = b[0] * s * s + b[1] * s + b[2];
                let d = a[0] * s * s + a[1] * s + a[2];
                (n / d).norm()
            })
            .product()
    }

    /// The digital filter at `fs`: each factor by the bilinear transform.
    pub fn sos(self, fs: f64) -> Result<Sos, DspError> {
        super::check_fs(fs)?;
        if fs < MIN_RATE_HZ {
            return Err(DspError::Parameter(format!(
                "{} weighting needs a sample rate of at least {MIN_RATE_HZ} Hz, got {fs} Hz",
                self.name()
            )));
        }
        let k = 2.0 * fs;
        let z = |c: &[f64; 3]| {
            let (c2, c1, c0) = (c[0] * k * k, c[1] * k, c[2]);
            [c2 + c1 + c0, 2.0 * (c0 - c2), c2 - c1 + c0]
        };
        Sos::new(
            self.factors()
                .iter()
                .map(|(b, a)| {
                    let (n, d) = (z(b), z(a));
                    [n[0], n[1], n[2], d[0], d[1], d[2]]
                })
                .collect(),
        )
    }
}

/// Vibration dose value of weighted acceleration samples at `fs`,
/// m/s^1.75: (integral of a^4 dt)^(1/4).
pub fn vdv(a_w: &[f64], fs: f64) -> f64 {
    Vdv::default().push(a_w, fs).value()
}

/// [`vdv`] accumulated block by block (the dose of a whole day's stream).
#[derive(Debug, Clone, Copy, Default)]
pub struct Vdv {
    sum4_dt: f64,
}

impl Vdv {
    pub fn push(&mut self, a_w: &[f64], fs: f64) -> &mut Self {
        let s: f64 = a_w.iter().map(|a| (a * a) * (a * a)).sum();
        self.sum4_dt += s / fs;
        self
    }

    pub fn value(&self) -> f64 {
        self.sum4_dt.powf(0.25)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::SosFilter;

    /// One-third-octave band centres 0.1..400 Hz (nominal, as tabulated).
    const BANDS: [f64; 37] = [
        0.1, 0.125, 0.16, 0.2, 0.25, 0.315, 0.4, 0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0, 2.5, 3.15,
        4.0, 5.0, 6.3, 8.0, 10.0, 12.5, 16.0, 20.0, 25.0, 31.5, 40.0, 50.0, 63.0, 80.0, 100.0,
        125.0, 160.0, 200.0, 250.0, 315.0, 400.0,
    ];

    /// ISO 2631-1:1997 Table 3, Wk, per band of [`BANDS`].
    const WK: [f64; 37] = [
        0.0312, 0.0486, 0.079, 0.121, 0.182, 0.263, 0.352, 0.418, 0.459, 0.477, 0.482, 0.484,
        0.494, 0.531, 0.631, 0.804, 0.967, 1.039, 1.054, 1.036, 0.988, 0.902, 0.768, 0.636, 0.513,
        0.405, 0.314, 0.246, 0.186, 0.132, 0.0887, 0.054, 0.0285, 0.0152, 0.0079, 0.0040, 0.0020,
    ];

    /// ISO 2631-1:1997 Table 3, Wd; `None` where the value at hand could not
    /// be confirmed (10 and 160 Hz).
    const WD: [Option<f64>; 37] = [
        Some(0.0624),
        Some(0.0973),
        Some(0.158),
        Some(0.243),
        Some(0.365),
        Some(0.530),
        Some(0.713),
        Some(0.853),
        Some(0.944),
        Some(0.992),
        Some(1.011),
        Some(1.008),
        Some(0.968),
        Some(0.890),
        Some(0.776),
        Some(0.642),
        Some(0.512),
        Some(0.409),
        Some(0.323),
        Some(0.253),
        None,
        Some(0.161),
        Some(0.125),
        Some(0.100),
        Some(0.0800),
        Some(0.0632),
        Some(0.0494),
        Some(0.0388),
        Some(0.0295),
        Some(0.0211),
        Some(0.0141),
        Some(0.00824),
        None,
        Some(0.00237),
        Some(0.00123),
        Some(0.00062),
        Some(0.00031),
    ];

    fn db(x: f64, y: f64) -> f64 {
        20.0 * (x / y).log10()
    }

    /// The exact band centre 10^(n/10) behind a nominal one.
    fn exact(f: f64) -> f64 {
        10f64.powf((10.0 * f.log10()).round() / 10.0)
    }

    fn table(w: Weighting) -> Vec<(f64, f64)> {
        match w {
            Weighting::Wk => BANDS.iter().copied().zip(WK).collect(),
            Weighting::Wd => BANDS
                .iter()
                .zip(WD)
                .filter_map(|(f, v)| Some((*f, v?)))
                .collect(),
            Weighting::Wb => Vec::new(),
        }
    }

    /// The analog definitions reproduce the standard's table to its
    /// rounding (three figures: up to 0.22 dB at the smallest entries).
    #[test]
    fn analog_weightings_match_the_tabulated_values() {
        for w in [Weighting::Wk, Weighting::Wd] {
            let t = table(w);
            assert!(t.len() >= 35);
            for (f, v) in t {
                let d = db(w.analog_gain(exact(f)), v);
                assert!(d.abs() < 0.3, "{} at {f} Hz: {d:.2} dB", w.name());
            }
        }
    }

    /// The digital filters at the raw rates of the campaigns (5120 Hz) and
    /// near the lowest supported: within 0.5 dB of the table over 0.5-80 Hz
    /// (the band footbridge comfort is judged in), and of their own analog
    /// definition within the warping (Wb, with no table here, this way only).
    #[test]
    fn digital_weightings_match_the_table_and_their_analog_definition() {
        for fs in [5120.0, 1024.0] {
            for w in Weighting::ALL {
                let sos = w.sos(fs).unwrap();
                let g = |f: f64| sos.response(f, fs).norm();
                for (f, v) in table(w)
                    .into_iter()
                    .filter(|(f, _)| (0.5..=80.0).contains(f))
                {
                    let d = db(g(exact(f)), v);
                    assert!(d.abs() < 0.5, "{} at {f} Hz, fs {fs}: {d:.2} dB", w.name());
                }
                let warp_db = if fs < 2000.0 { 0.3 } else { 0.02 };
                for f in BANDS.iter().copied().filter(|f| (0.5..=80.0).contains(f)) {
                    let d = db(g(f), w.analog_gain(f));
                    assert!(
                        d.abs() < warp_db,
                        "{} at {f} Hz, fs {fs}: {d:.3} dB",
                        w.name()
                    );
                }
            }
        }
        assert!(Weighting::Wk.sos(80.0).is_err());
        assert!(Weighting::Wk.sos(999.0).is_err());
    }

    /// A steady sine through the digital Wk comes out at the table's gain:
    /// the filter as it runs, not only its coefficients.
    #[test]
    fn a_sine_is_weighted_by_the_table_gain() {
        let fs = 5120.0;
        for (f, want) in [(6.3, 1.054), (1.0, 0.482), (20.0, 0.636)] {
            let f = exact(f);
            let mut filt = SosFilter::new(&Weighting::Wk.sos(fs).unwrap());
            let n = (40.0 * fs) as usize;
            let out: Vec<f64> = (0..n)
                .map(|k| filt.process_sample((2.0 * PI * f * k as f64 / fs).sin()))
                .collect();
            // The last 20 s, an integer number of periods near enough.
            let tail = &out[n / 2..];
            let rms = (tail.iter().map(|v| v * v).sum::<f64>() / tail.len() as f64).sqrt();
            let gain = rms * SQRT_2;
            assert!((gain / want - 1.0).abs() < 0.01, "{f} Hz: {gain} vs {want}");
        }
    }

    /// VDV of a sine of amplitude A over T: A (3 T / 8)^(1/4); the same
    /// whether the stream comes whole or in blocks.
    #[test]
    fn vdv_of_a_sine_is_the_closed_form_and_adds_up_by_block() {
        let (fs, f, a, t) = (1000.0, 5.0, 0.7, 8.0);
        let x: Vec<f64> = (0..(t * fs) as usize)
            .map(|k| a * (2.0 * PI * f * k as f64 / fs).sin())
            .collect();
        let want = a * (3.0 * t / 8.0).powf(0.25);
        assert!((vdv(&x, fs) / want - 1.0).abs() < 1e-6);
        let mut by_block = Vdv::default();
        for chunk in x.chunks(333) {
            by_block.push(chunk, fs);
        }
        assert!((by_block.value() / vdv(&x, fs) - 1.0).abs() < 1e-12);
        assert_eq!(vdv(&[], fs), 0.0);
    }
}
