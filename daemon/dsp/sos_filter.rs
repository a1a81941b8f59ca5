//! Causal SOS filtering, direct form II transposed, f64 state that persists
//! across blocks: a single-channel [`SosFilter`] and an interleaved
//! multichannel [`FilterBank`] (one independent state per channel, no
//! allocation per block, vectorised across channels).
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

/// Channels are filtered this many at a time: one 256-bit vector of f64.
pub(crate) const LANES: usize = 4;

/// One vector of filter state, aligned as a vector.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(32))]
struct Lane([f64; LANES]);

/// `n` rounded up to whole [`LANES`]: the stride of a padded row.
pub(crate) fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// The same SOS cascade applied independently to each of `n_channels`
/// interleaved channels (sample-major, `data[k * n_channels + c]`).
///
/// The state is laid out section-major, every channel of a section side by
/// side (`s0[s * stride + c]`) and padded to whole vectors, so that the loop
/// over channels is a vector loop (4 channels per AVX instruction, 2 with
/// SSE2). Each channel's arithmetic is exactly the scalar DF2T step, in the
/// same order and without fused multiply-adds, so the output is bit-identical
/// to [`SosFilter`] on that channel whatever the instruction set.
#[derive(Debug, Clone)]
pub struct FilterBank {
    coef: Vec<Coef>,
    n_channels: usize,
    stride: usize,
    /// `s0[s * stride / LANES + g]`: section s, channels 4 g .. 4 g + 3.
    /// Aligned vectors: a state stored by one row is loaded by the next,
    /// and a store split over two cache lines is not forwarded to the load.
    s0: Vec<Lane>,
    s1: Vec<Lane>,
    /// One padded row, for the unpadded entry points.
    row: Vec<f64>,
}

impl FilterBank {
    pub fn new(sos: &Sos, n_channels: usize) -> Result<FilterBank, DspError> {
        if n_channels == 0 {
            return Err(DspError::NoChannels);
        }
        let coef = coefs(sos);
        let stride = padded(n_channels);
        Ok(FilterBank {
            s0: vec![Lane::default(); coef.len() * stride / LANES],
            s1: vec![Lane::default(); coef.len() * stride / LANES],
            coef,
            n_channels,
            stride,
            row: vec![0.0; stride],
        })
    }

    pub fn n_channels(&self) -> usize {
        self.n_channels
    }

    pub fn reset(&mut self) {
        self.s0.iter_mut().for_each(|s| *s = Lane::default());
        self.s1.iter_mut().for_each(|s| *s = Lane::default());
    }

    /// Filters an interleaved block in place (f32 or f64 samples).
    pub fn process_inplace<T: Sample>(&mut self, data: &mut [T]) -> Result<(), DspError> {
        check_shape(data.len(), self.n_channels)?;
        let n = self.n_channels;
        let mut row = std::mem::take(&mut self.row);
        for r in data.chunks_exact_mut(n) {
            for (p, x) in row.iter_mut().zip(r.iter()) {
                *p = x.to_f64();
            }
            self.process_padded(&mut row);
            for (x, p) in r.iter_mut().zip(&row) {
                *x = T::from_f64(*p);
            }
        }
        self.row = row;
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
        let n = self.n_channels;
        let mut row = std::mem::take(&mut self.row);
        for (ri, ro) in input.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
            for (p, x) in row.iter_mut().zip(ri) {
                *p = x.to_f64();
            }
            self.process_padded(&mut row);
            for (y, p) in ro.iter_mut().zip(&row) {
                *y = O::from_f64(*p);
            }
        }
        self.row = row;
        Ok(())
    }

    /// Filters padded rows in place: `data[k * stride + c]` with `stride` =
    /// the channel count rounded up to whole vectors ([`padded`]); the
    /// padding lanes carry whatever the caller put there (zeros) through
    /// their own state. The fast entry point: no copy, one dispatch per call.
    pub(crate) fn process_padded(&mut self, data: &mut [f64]) {
        let rows = data.len() / self.stride;
        let p = data.as_mut_ptr();
        // SAFETY: `p` covers `rows` padded rows; source and destination
        // being the same is allowed (each vector is read before written).
        unsafe { self.kernel(p, p, rows) }
    }

    /// Filters padded rows of `src` into `dst` (same length), e.g. the raw
    /// rows of a block into the band-passed rows, without copying first.
    pub(crate) fn process_padded_into(&mut self, src: &[f64], dst: &mut [f64]) {
        assert_eq!(src.len(), dst.len());
        let rows = src.len() / self.stride;
        // SAFETY: both cover `rows` padded rows and do not overlap.
        unsafe { self.kernel(src.as_ptr(), dst.as_mut_ptr(), rows) }
    }

    /// # Safety
    /// `src` and `dst` must each be valid for `rows * stride` values; they
    /// may be the same pointer, not otherwise overlap.
    unsafe fn kernel(&mut self, src: *const f64, dst: *mut f64, rows: usize) {
        debug_assert_eq!(self.s0.len() * LANES, self.coef.len() * self.stride);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX, checked on the line above; the
            // pointers as promised by the caller.
            unsafe {
                rows_avx(
                    &self.coef,
                    &mut self.s0,
                    &mut self.s1,
                    self.stride,
                    src,
                    dst,
                    rows,
                )
            };
            return;
        }
        // SAFETY: as promised by the caller.
        unsafe {
            rows_scalar(
                &self.coef,
                &mut self.s0,
                &mut self.s1,
                self.stride,
                src,
                dst,
                rows,
            )
        }
    }
}

/// Converts interleaved rows of `n` channels into `dst` as padded f64 rows
/// (stride [`padded`]`(n)`, padding lanes zero): the one f32 -> f64
/// conversion of a block, in the layout [`FilterBank::process_padded`] takes.
pub(crate) fn fill_padded<T: Sample>(src: &[T], n: usize, dst: &mut Vec<f64>) {
    let stride = padded(n);
    let rows = src.len() / n;
    dst.clear();
    dst.resize(rows * stride, 0.0);
    for (d, s) in dst.chunks_exact_mut(stride).zip(src.chunks_exact(n)) {
        for (y, x) in d.iter_mut().zip(s) {
            *y = x.to_f64();
        }
    }
}

/// Vectors of one row filtered together, section by section: the chains of
/// up to this many groups of [`LANES`] channels are independent, so their
/// instructions overlap (one group alone waits on each section's latency).
const GROUPS: usize = 8;

/// Row by row, up to [`GROUPS`] groups of [`LANES`] channels at a time
/// through every section, states in L1.
///
/// # Safety
/// As [`FilterBank::kernel`]; `s0`, `s1` hold `coef.len() * stride / LANES` vectors.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn rows_avx(
    coef: &[Coef],
    s0: &mut [Lane],
    s1: &mut [Lane],
    stride: usize,
    src: *const f64,
    dst: *mut f64,
    rows: usize,
) {
    let (a, b) = (s0.as_mut_ptr() as *mut f64, s1.as_mut_ptr() as *mut f64);
    for r in 0..rows {
        let row = r * stride;
        let mut g0 = 0;
        while g0 < stride {
            let m = ((stride - g0) / LANES).min(GROUPS);
            // SAFETY (this block): row + g0 + m * LANES <= rows * stride
            // (caller), and s * stride + g0 + m * LANES <= coef.len() * stride.
            // A group size known at compile time keeps the group's vectors in
            // registers; with a run-time count LLVM turned the loads and
            // stores of a row into two memcpy calls (9 % of a replay).
            unsafe {
                let (x, y) = (src.add(row + g0), dst.add(row + g0));
                match m {
                    1 => group_avx::<1>(coef, a, b, stride, g0, x, y),
                    2 => group_avx::<2>(coef, a, b, stride, g0, x, y),
                    3 => group_avx::<3>(coef, a, b, stride, g0, x, y),
                    4 => group_avx::<4>(coef, a, b, stride, g0, x, y),
                    5 => group_avx::<5>(coef, a, b, stride, g0, x, y),
                    6 => group_avx::<6>(coef, a, b, stride, g0, x, y),
                    7 => group_avx::<7>(coef, a, b, stride, g0, x, y),
                    _ => group_avx::<GROUPS>(coef, a, b, stride, g0, x, y),
                }
            }
            g0 += m * LANES;
        }
    }
}

/// `M` groups of [`LANES`] channels of one row, from `src` to `dst`, through
/// every section; the states of this group start at `g0` in each section's
/// `stride` values of `a` and `b`.
///
/// # Safety
/// As [`rows_avx`]: `M * LANES` values at `src` and `dst`, and
/// `s * stride + g0 + M * LANES <= coef.len() * stride` in `a` and `b`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
unsafe fn group_avx<const M: usize>(
    coef: &[Coef],
    a: *mut f64,
    b: *mut f64,
    stride: usize,
    g0: usize,
    src: *const f64,
    dst: *mut f64,
) {
    use std::arch::x86_64::*;
    // SAFETY (this block): the caller's bounds above.
    unsafe {
        let mut xs = [_mm256_setzero_pd(); M];
        for (k, x) in xs.iter_mut().enumerate() {
            *x = _mm256_loadu_pd(src.add(k * LANES));
        }
        for (s, c) in coef.iter().enumerate() {
            let (c0, c1, c2) = (
                _mm256_set1_pd(c[0]),
                _mm256_set1_pd(c[1]),
                _mm256_set1_pd(c[2]),
            );
            let (c3, c4) = (_mm256_set1_pd(c[3]), _mm256_set1_pd(c[4]));
            for (k, x) in xs.iter_mut().enumerate() {
                let at = s * stride + g0 + k * LANES;
                let (ap, bp) = (a.add(at), b.add(at));
                // `step`: the same operations in the same order, no FMA.
                let y = _mm256_add_pd(_mm256_mul_pd(c0, *x), _mm256_load_pd(ap));
                let na = _mm256_add_pd(
                    _mm256_sub_pd(_mm256_mul_pd(c1, *x), _mm256_mul_pd(c3, y)),
                    _mm256_load_pd(bp),
                );
                let nb = _mm256_sub_pd(_mm256_mul_pd(c2, *x), _mm256_mul_pd(c4, y));
                _mm256_store_pd(ap, na);
                _mm256_store_pd(bp, nb);
                *x = y;
            }
        }
        for (k, x) in xs.iter().enumerate() {
            _mm256_storeu_pd(dst.add(k * LANES), *x);
        }
    }
}

/// The same loop one value at a time (targets without AVX).
///
/// # Safety
/// As [`rows_avx`].
unsafe fn rows_scalar(
    coef: &[Coef],
    s0: &mut [Lane],
    s1: &mut [Lane],
    stride: usize,
    src: *const f64,
    dst: *mut f64,
    rows: usize,
) {
    for r in 0..rows {
        for g in 0..stride {
            // SAFETY: r * stride + g < rows * stride (caller).
            let mut x = unsafe { *src.add(r * stride + g) };
            for (s, c) in coef.iter().enumerate() {
                let (k, l) = ((s * stride + g) / LANES, g % LANES);
                let mut st = [s0[k].0[l], s1[k].0[l]];
                x = step(c, &mut st, x);
                [s0[k].0[l], s1[k].0[l]] = st;
            }
            // SAFETY: as above.
            unsafe { *dst.add(r * stride + g) = x };
        }
    }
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

    /// Every channel of a bank, across the vector lanes and the padding
    /// (4-lane vectors plus a partial one), is bit for bit the
    /// single-channel filter of that channel, whatever the blocks; the
    /// channel counts give every group size of the AVX path (1..8 vectors a
    /// group) and rows of more than one group (9 and 10 vectors).
    #[test]
    fn bank_is_the_scalar_filter_bit_for_bit_on_every_lane() {
        let sos = butter(4, BandKind::BandPass(1.0, 10.0), 5120.0).unwrap();
        let n = 2000;
        let base = signal(n);
        for n_ch in [1usize, 5, 9, 13, 18, 21, 27, 29, 36, 38] {
            let inter: Vec<f32> = (0..n * n_ch)
                .map(|i| {
                    let (k, c) = (i / n_ch, i % n_ch);
                    (base[(k * (c + 1)) % n] * (1.0 + 0.1 * c as f64)) as f32
                })
                .collect();
            for block in [1usize, 7, 256, n] {
                let mut bank = FilterBank::new(&sos, n_ch).unwrap();
                let mut out = vec![0f64; n * n_ch];
                for r in chunks(n, block) {
                    let s = r.start * n_ch..r.end * n_ch;
                    bank.process_into(&inter[s.clone()], &mut out[s]).unwrap();
                }
                for c in 0..n_ch {
                    let mut single = SosFilter::new(&sos);
                    for k in 0..n {
                        let y = single.process_sample(inter[k * n_ch + c] as f64);
                        assert_eq!(
                            out[k * n_ch + c].to_bits(),
                            y.to_bits(),
                            "{n_ch} ch, c={c} k={k}"
                        );
                    }
                }
            }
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
