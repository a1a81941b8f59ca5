//! Causal SOS filtering, direct form II transposed, f64 state that persists
//! across blocks: a single-channel [`SosFilter`] and an interleaved
//! multichannel [`FilterBank`] (one independent state per channel, no
//! allocation per block).
//!
//! Because the state carries exactly what the next sample needs, the output
//! is bit-identical whatever the block boundaries are.

use super::DspError;
use super::{check_shape, Sos};

/// `[b0, b1, b2, a1, a2]` of one section (a0 = 1).
type Coef = [f64; 5];

fn coefs(sos: &Sos) -> Vec<Coef> {
    sos.sections()
        .iter()
        .map(|s| [s[0], s[1], s[2], s[4], s[5]])
        .collect()
}

/// One DF2T section step. `#[inline(always)]` because it sits in the
/// innermost loop of every filter here.
#[inline(always)]
fn step(c: &Coef, st: &mut [f64; 2], x: f64) -> f64 {
    let y = c[0] * x + st[0];
    st[0] = c[1] * x - c[3] * y + st[1];
    st[1] = c[2] * x - c[4] * y;
    y
}

/// Single-channel stateful SOS filter.
#[derive(Debug, Clone)]
pub struct SosFilter {
    coef: Vec<Coef>,
    state: Vec<[f64; 2]>,
}

impl SosFilter {
    pub fn new(sos: &Sos) -> SosFilter {
        let coef = coefs(sos);
        let state = vec![[0.0; 2]; coef.len()];
        SosFilter { coef, state }
    }

    #[inline]
    pub fn process_sample(&mut self, x: f64) -> f64 {
        let mut v = x;
        for (c, st) in self.coef.iter().zip(self.state.iter_mut()) {
            v = step(c, st, v);
        }
        v
    }

    /// Filters `data` in place.
    pub fn process(&mut self, data: &mut [f64]) {
        for v in data.iter_mut() {
            *v = self.process_sample(*v);
        }
    }

    /// Zero state, as if no sample had been seen.
    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|s| *s = [0.0; 2]);
    }
}

/// Sample types a [`FilterBank`] reads and writes; state is always f64.
pub trait Sample: Copy {
    fn to_f64(self) -> f64;
    fn from_f64(v: f64) -> Self;
}

impl Sample for f32 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

impl Sample for f64 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
}

/// The same SOS cascade applied independently to each of `n_channels`
/// interleaved channels (sample-major, `data[k * n_channels + c]`).
#[derive(Debug, Clone)]
pub struct FilterBank {
    coef: Vec<Coef>,
    n_channels: usize,
    /// `state[c * n_sections + s]`: a channel's sections are adjacent, which
    /// is the order the row loop visits them.
    state: Vec<[f64; 2]>,
}

impl FilterBank {
    pub fn new(sos: &Sos, n_channels: usize) -> Result<FilterBank, DspError> {
        if n_channels == 0 {
            return Err(DspError::NoChannels);
        }
        let coef = coefs(sos);
        let state = vec![[0.0; 2]; coef.len() * n_channels];
        Ok(FilterBank {
            coef,
            n_channels,
            state,
        })
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    pub fn reset(&mut self) {
        self.state.iter_mut().for_each(|s| *s = [0.0; 2]);
    }

    /// Filters an interleaved block in place (f32 or f64 samples).
    pub fn process_inplace<T: Sample>(&mut self, data: &mut [T]) -> Result<(), DspError> {
        check_shape(data.len(), self.n_channels)?;
        let nsec = self.coef.len();
        for row in data.chunks_exact_mut(self.n_channels) {
            for (v, st) in row.iter_mut().zip(self.state.chunks_exact_mut(nsec)) {
                *v = T::from_f64(run(&self.coef, st, v.to_f64()));
            }
        }
        Ok(())
    }

    /// Filters `input` into `out` (same length), e.g. f32 samples into an
    /// f64 buffer the caller reuses.
    pub fn process_into<I: Sample, O: Sample>(
        &mut self,
        input: &[I],
        out: &mut [O],
    ) -> Result<(), DspError> {
        check_shape(input.len(), self.n_channels)?;
        if out.len() != input.len() {
            return Err(DspError::OutputLength {
                got: out.len(),
                expected: input.len(),
            });
        }
        let nsec = self.coef.len();
        let n = self.n_channels;
        for (row_in, row_out) in input.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
            for ((x, y), st) in row_in
                .iter()
                .zip(row_out.iter_mut())
                .zip(self.state.chunks_exact_mut(nsec))
            {
                *y = O::from_f64(run(&self.coef, st, x.to_f64()));
            }
        }
        Ok(())
    }

    /// Filters one interleaved row (one sample of every channel) in place.
    /// For callers that interleave filtering with their own per-row work.
    #[inline]
    pub(crate) fn process_row(&mut self, row: &mut [f64]) {
        let nsec = self.coef.len();
        for (v, st) in row.iter_mut().zip(self.state.chunks_exact_mut(nsec)) {
            *v = run(&self.coef, st, *v);
        }
    }
}

#[inline(always)]
fn run(coef: &[Coef], st: &mut [[f64; 2]], x: f64) -> f64 {
    let mut v = x;
    for (c, s) in coef.iter().zip(st.iter_mut()) {
        v = step(c, s, v);
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::butterworth::{butter, BandKind};
    use crate::dsp::testutil::chunks;

    /// Obviously-correct oracle: each section as the difference equation
    /// a0 y[n] = b0 x[n] + b1 x[n-1] + b2 x[n-2] - a1 y[n-1] - a2 y[n-2],
    /// applied section after section to the whole signal.
    fn direct_form_1(sos: &Sos, x: &[f64]) -> Vec<f64> {
        let mut v = x.to_vec();
        for s in sos.sections() {
            let mut y = vec![0.0; v.len()];
            for n in 0..v.len() {
                let xm = |k: usize| if n >= k { v[n - k] } else { 0.0 };
                let ym = |y: &Vec<f64>, k: usize| if n >= k { y[n - k] } else { 0.0 };
                y[n] = s[0] * xm(0) + s[1] * xm(1) + s[2] * xm(2)
                    - s[4] * ym(&y, 1)
                    - s[5] * ym(&y, 2);
            }
            v = y;
        }
        v
    }

    fn signal(n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| {
                let t = k as f64 / 5120.0;
                (2.0 * std::f64::consts::PI * 3.0 * t).sin()
                    + 0.3 * (2.0 * std::f64::consts::PI * 60.0 * t).cos()
                    + if k == 100 { 5.0 } else { 0.0 }
            })
            .collect()
    }

    #[test]
    fn df2t_matches_direct_form_1_oracle() {
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), 5120.0).unwrap();
        let x = signal(6000);
        let want = direct_form_1(&sos, &x);
        let mut f = SosFilter::new(&sos);
        let mut got = x.clone();
        f.process(&mut got);
        let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-11 * scale, "{a} vs {b}");
        }
        // Impulse response of a band-pass is not trivially zero.
        assert!(scale > 0.1);
    }

    #[test]
    fn bank_is_block_size_invariant_and_channels_independent() {
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), 5120.0).unwrap();
        let n_ch = 3;
        let n = 3000;
        let base = signal(n);
        // Channel c carries (c+1) * base: filters are linear and independent,
        // so output c must be (c+1) * single-channel output.
        let mut inter = vec![0f32; n * n_ch];
        for k in 0..n {
            for c in 0..n_ch {
                inter[k * n_ch + c] = ((c + 1) as f64 * base[k]) as f32;
            }
        }
        let mut reference: Option<Vec<f64>> = None;
        for block in [1usize, 7, 256, n] {
            let mut bank = FilterBank::new(&sos, n_ch).unwrap();
            let mut out = vec![0f64; n * n_ch];
            for r in chunks(n, block) {
                let s = r.start * n_ch..r.end * n_ch;
                bank.process_into(&inter[s.clone()], &mut out[s]).unwrap();
            }
            match &reference {
                None => reference = Some(out),
                Some(want) => assert_eq!(&out, want, "block size {block} changed the output"),
            }
        }
        let out = reference.unwrap();
        let mut single = SosFilter::new(&sos);
        for k in 0..n {
            let y = single.process_sample(inter[k * n_ch] as f64);
            assert_eq!(out[k * n_ch], y);
            for c in 1..n_ch {
                let ratio_want = (c + 1) as f64;
                let yc = out[k * n_ch + c];
                assert!(
                    (yc - ratio_want * y).abs() <= 1e-6 * (1.0 + y.abs()),
                    "k={k} c={c}"
                );
            }
        }
        // In-place f32 path gives the f64 path's result rounded to f32.
        let mut bank = FilterBank::new(&sos, n_ch).unwrap();
        let mut inplace = inter.clone();
        bank.process_inplace(&mut inplace).unwrap();
        for (a, b) in inplace.iter().zip(&out) {
            assert_eq!(*a, *b as f32);
        }
    }

    #[test]
    fn reset_forgets_history_and_shapes_are_checked() {
        let sos = butter(2, BandKind::LowPass(10.0), 100.0).unwrap();
        let mut bank = FilterBank::new(&sos, 2).unwrap();
        let mut a = vec![1.0f64, -1.0, 0.5, 0.25];
        bank.process_inplace(&mut a).unwrap();
        bank.reset();
        let mut b = vec![1.0f64, -1.0, 0.5, 0.25];
        bank.process_inplace(&mut b).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, vec![1.0, -1.0, 0.5, 0.25]);
        assert!(matches!(
            bank.process_inplace(&mut [0.0f64; 3]),
            Err(DspError::Shape { .. })
        ));
        let mut out = [0.0f64; 2];
        assert!(matches!(
            bank.process_into(&[0.0f32; 4], &mut out),
            Err(DspError::OutputLength { .. })
        ));
        assert!(FilterBank::new(&sos, 0).is_err());
    }
}
