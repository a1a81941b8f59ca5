//! Reference-based SSI-data (Peeters & De Roeck 1999, UPC weighting as in MACEC).
//!
//! The block Hankel matrix H = [Y_p; Y_f] / sqrt(j) (past: i blocks of the
//! reference channels, future: i blocks of all channels) is never formed. The
//! projection O_i = Y_f / Y_p only needs R21 of the LQ factorisation H = R Q^T,
//! and R21 R21^T = G21 G11^-1 G12 with G = H H^T, so R21 = G21 L11^-T where
//! L11 is the Cholesky factor of the past-past Gram block G11. The Gram blocks
//! are lagged output correlations: one (l x j)(j x l) product per lag for the
//! first block row, then the rank-2 recursion
//! C(a+1,b+1) = C(a,b) + y(a+j) y(b+j)^T - y(a) y(b)^T for every other block.
//! This costs O(2i l^2 N) instead of the O(N (2il)^2) of a QR of H.
//!
//! Every order comes from one SVD: Gamma = U1 S1^1/2, A_n from the shift
//! structure Gamma_up A = Gamma_down solved with a single QR of the largest
//! Gamma_up (its leading n columns are Q_n R_nn), C_n = first block row.
//!
//! # Block rows and orders from the record ([`SsiConfig::resolve`])
//!
//! What the configuration leaves out (`block_rows`, `max_order` = `None`)
//! follows from the channel count l, references r, rate fs, band and length:
//!
//! 1. lowest frequency of interest f_lo = the band's low edge (a band from 0
//!    names none: a decade below its top is taken);
//! 2. lag span: i >= [`AUTO_LAG_PERIODS`] fs / f_lo, so that past and future
//!    rows each cover two periods of f_lo (the paper's i = 20 at 80 Hz covers
//!    1.9 periods of its 7.66 Hz first mode). Fewer rows than a period cannot
//!    tell a slow mode from a trend;
//! 3. room for the orders: (i - 1) l >= [`AUTO_MIN_ORDER`] and i r >= it (the
//!    shift uses (i - 1) l rows, the projection has rank <= i r): one channel
//!    needs 41 rows, 18 channels 4;
//! 4. size: i l <= [`AUTO_MAX_ROWS`] (Gram blocks and SVD grow as (i l)^2 and
//!    (i l)^3; the paper's 20 x 18 = 360 is below);
//! 5. data: the Hankel columns j = sum over segments of (n_s - 2 i + 1) must
//!    be at least [`COLUMNS_PER_ROW`] x i (l + r) rows, so that every lagged
//!    correlation averages many products; a short record lowers i (never
//!    below rule 3) and the lag span with it (reported by `run_oma`);
//! 6. max_order = min((i - 1) l, i r, [`AUTO_MAX_ORDER`]) on the order grid.
//!
//! A configured value is used as given (rules 2-5 do not apply to it).

use super::{mac_complex, OmaError, Record, SsiConfig};
use faer::linalg::matmul::matmul;
use faer::{c64, Accum, Mat, MatRef, Par, Side};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// One pole of the identified model at one order, inside the band.
#[derive(Debug, Clone, Serialize)]
pub struct Pole {
    pub order: usize,
    pub frequency_hz: f64,
    /// Fraction of critical (0.014 = 1.4 %).
    pub damping_ratio: f64,
    /// Complex mode shape C psi, unit Euclidean norm, phase arbitrary.
    #[serde(skip)]
    pub shape: Vec<c64>,
    /// Stability against the nearest pole of the previous order.
    pub stable_frequency: bool,
    pub stable_damping: bool,
    pub stable_shape: bool,
    /// All three criteria and a physical damping ratio.
    pub stable: bool,
}

/// All poles of all orders, as a stabilization diagram shows them.
#[derive(Debug, Clone, Serialize)]
pub struct StabilizationDiagram {
    pub sample_rate_hz: f64,
    pub channels: Vec<String>,
    pub orders: Vec<usize>,
    /// Poles of `orders[k]` in `poles[k]`, sorted by frequency.
    pub poles: Vec<Vec<Pole>>,
    /// Singular values of the projection (the usual order-selection plot).
    pub singular_values: Vec<f64>,
}

/// Past and future rows each span this many periods of the lowest frequency
/// of interest (rule 2 of the module doc).
pub const AUTO_LAG_PERIODS: f64 = 2.0;
/// Smallest highest order the derived block rows must allow (rule 3).
pub const AUTO_MIN_ORDER: usize = 40;
/// Largest i l the derivation goes to (rule 4).
pub const AUTO_MAX_ROWS: usize = 400;
/// Hankel columns per Hankel row at least (rule 5).
pub const COLUMNS_PER_ROW: usize = 10;
/// Highest order the derivation asks for (the paper's, rule 6).
pub const AUTO_MAX_ORDER: usize = 160;
/// Largest block rows x channels (i l, the future rows of the Hankel matrix)
/// accepted, configured or derived: G21 is (i l) x (i r) and the SVD of R21
/// grows as (i l)^3, so 2048 rows are 32 MiB per Gram block and an SVD of
/// minutes. Checked before anything is allocated.
pub const MAX_HANKEL_ROWS: usize = 2048;

/// Block rows and orders of one SSI run, as used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SsiSettings {
    pub block_rows: usize,
    pub min_order: usize,
    pub max_order: usize,
    pub order_step: usize,
    /// Which of the two were derived from the record (not configured).
    pub derived_block_rows: bool,
    pub derived_max_order: bool,
}

/// What the derivation gave and why (`SsiConfig::resolve`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AutoSsi {
    pub settings: SsiSettings,
    /// Lowest frequency of interest (rule 1).
    pub lowest_hz: f64,
    /// Rows the lag rule asked for (rule 2) and what the span covers:
    /// block_rows / fs x lowest_hz periods.
    pub lag_rows: usize,
    pub lag_periods: f64,
    /// Hankel columns with these block rows.
    pub columns: usize,
    /// The record was too short for rule 5 and i was lowered below rule 2.
    pub shortened: bool,
}

/// Hankel columns of `segment_samples` with i block rows (segments shorter
/// than 2 i give none).
pub fn hankel_columns(segment_samples: &[usize], i: usize) -> usize {
    segment_samples
        .iter()
        .map(|&n| (n + 1).saturating_sub(2 * i))
        .sum()
}

fn order_grid_floor(cfg: &SsiConfig, n: usize) -> usize {
    let step = cfg.order_step.max(1);
    if n < cfg.min_order {
        return n;
    }
    cfg.min_order + (n - cfg.min_order) / step * step
}

impl SsiConfig {
    /// Rules 1-4 and 6 of the module doc without a record length: block rows
    /// and highest order for `n_channels` channels (all references) at `fs`
    /// over `band` (Hz).
    pub fn auto_for(n_channels: usize, fs: f64, band: (f64, f64)) -> (usize, usize) {
        let cfg = SsiConfig {
            freq_min_hz: band.0,
            freq_max_hz: band.1,
            ..SsiConfig::default()
        };
        let a = cfg.derive(n_channels, n_channels, fs, None);
        (a.settings.block_rows, a.settings.max_order)
    }

    /// The settings an analysis of a record with `n_channels` channels,
    /// `n_refs` references and the given segment lengths at `fs` uses:
    /// configured values as given, the rest derived (module doc).
    pub fn resolve(
        &self,
        n_channels: usize,
        n_refs: usize,
        fs: f64,
        segment_samples: &[usize],
    ) -> AutoSsi {
        self.derive(n_channels, n_refs, fs, Some(segment_samples))
    }

    fn derive(&self, l: usize, r: usize, fs: f64, segs: Option<&[usize]>) -> AutoSsi {
        let (l, r) = (l.max(1), r.max(1));
        let lowest_hz = if self.freq_min_hz > 0.0 {
            self.freq_min_hz
        } else {
            self.freq_max_hz / 10.0
        };
        let lag_rows = ((AUTO_LAG_PERIODS * fs / lowest_hz).ceil() as usize).max(2);
        let order_rows = |n: usize| (n.div_ceil(l) + 1).max(n.div_ceil(r)).max(2);
        let fits = |i: usize| match segs {
            Some(s) => hankel_columns(s, i) >= COLUMNS_PER_ROW * i * (l + r),
            None => true,
        };
        let (block_rows, shortened) = match self.block_rows {
            Some(i) => (i, false),
            None => {
                let floor = match self.max_order {
                    Some(n) => order_rows(n),
                    None => order_rows(AUTO_MIN_ORDER),
                };
                let cap = (AUTO_MAX_ROWS / l).max(floor);
                let want = lag_rows.clamp(floor, cap);
                let mut i = want;
                while i > floor && !fits(i) {
                    i -= 1;
                }
                (i, i < want)
            }
        };
        let max_order = match self.max_order {
            Some(n) => n,
            None => {
                let limit = (block_rows.saturating_sub(1) * l)
                    .min(block_rows * r)
                    .min(AUTO_MAX_ORDER);
                order_grid_floor(self, limit).max(self.min_order)
            }
        };
        AutoSsi {
            settings: SsiSettings {
                block_rows,
                min_order: self.min_order,
                max_order,
                order_step: self.order_step,
                derived_block_rows: self.block_rows.is_none(),
                derived_max_order: self.max_order.is_none(),
            },
            lowest_hz,
            lag_rows,
            lag_periods: block_rows as f64 / fs * lowest_hz,
            columns: segs.map_or(0, |s| hankel_columns(s, block_rows)),
            shortened,
        }
    }
}

/// Wall time of each stage of [`ssi_data_with_timings`], seconds.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SsiTimings {
    pub correlations_s: f64,
    pub factorization_s: f64,
    pub svd_s: f64,
    pub poles_s: f64,
}

/// SSI-data on `record`; every pole of every order inside the band.
/// Stability flags are all false until [`StabilizationDiagram::mark_stability`].
pub fn ssi_data(record: &Record, cfg: &SsiConfig) -> Result<StabilizationDiagram, OmaError> {
    ssi_data_with_timings(record, cfg).map(|(d, _)| d)
}

pub fn ssi_data_with_timings(
    record: &Record,
    cfg: &SsiConfig,
) -> Result<(StabilizationDiagram, SsiTimings), OmaError> {
    let (p, mut t) = projection(record, cfg)?;
    let t0 = Instant::now();
    let orders = p.settings.orders();
    let model = p.order_model(p.settings.max_order);
    let poles = orders.iter().map(|&n| model.poles(n, cfg)).collect();
    t.poles_s = t0.elapsed().as_secs_f64();
    Ok((p.diagram(orders, poles), t))
}

/// SSI-data for several configurations at once, on up to `threads` threads,
/// one result per configuration; the result does not depend on `threads`.
///
/// Configurations that resolve to the same block rows, references and band
/// share one projection and SVD (they do not depend on the orders) and one
/// shift solution at the highest order any of them asks for: the poles of
/// order n come from the leading n columns of that solution (module doc), so
/// a lower-order configuration gets, at each of its orders, the very poles
/// of the higher one, and a run of its own gives them again to rounding
/// (a QR of fewer columns). Each projection and each (projection, order)
/// eigenproblem is a job of its own ([`super::jobs`]), so both cores stay
/// busy to the end.
pub(crate) fn ssi_data_many(
    record: &Record,
    cfgs: &[SsiConfig],
    threads: usize,
) -> Vec<Result<StabilizationDiagram, OmaError>> {
    type Key = (usize, Vec<usize>, u64, u64);
    let l = record.channels.len();
    let seg_lens: Vec<usize> = record.segments.iter().map(|s| s.len() / l).collect();
    let planned: Vec<Result<(Key, SsiSettings), OmaError>> = cfgs
        .iter()
        .map(|cfg| {
            let refs = references(cfg, l)?;
            let set = cfg
                .resolve(l, refs.len(), record.sample_rate_hz, &seg_lens)
                .settings;
            check_config(cfg, &set, l, refs.len())?;
            let key = (
                set.block_rows,
                refs,
                cfg.freq_min_hz.to_bits(),
                cfg.freq_max_hz.to_bits(),
            );
            Ok((key, set))
        })
        .collect();
    // Groups, the largest projection first; each with its first configuration
    // and its highest order.
    let mut groups: Vec<(Key, usize, usize)> = Vec::new();
    for (k, p) in planned.iter().enumerate() {
        let Ok((key, set)) = p else { continue };
        match groups.iter_mut().find(|g| g.0 == *key) {
            Some(g) => g.2 = g.2.max(set.max_order),
            None => groups.push((key.clone(), k, set.max_order)),
        }
    }
    groups.sort_by_key(|g| std::cmp::Reverse(g.0 .0));
    let group_of = |key: &Key| {
        groups
            .iter()
            .position(|g| g.0 == *key)
            .expect("grouped above")
    };

    // One job per projection, the largest first, then one per eigenproblem,
    // the smallest projection's first and the largest orders first: the
    // thread that finishes the small projection goes on with its orders
    // while the large one is still being computed, and the last jobs are
    // small. A job whose projection is not ready waits for it (OnceLock).
    enum Job {
        Project(usize),
        Poles(usize, usize),
    }
    let mut order_jobs: Vec<(usize, usize)> = planned
        .iter()
        .flatten()
        .flat_map(|(key, set)| {
            let g = group_of(key);
            set.orders().into_iter().map(move |n| (g, n))
        })
        .collect();
    order_jobs.sort_by_key(|&(g, n)| (std::cmp::Reverse(g), std::cmp::Reverse(n)));
    order_jobs.dedup();
    let job_list: Vec<Job> = (0..groups.len())
        .map(Job::Project)
        .chain(order_jobs.iter().map(|&(g, n)| Job::Poles(g, n)))
        .collect();
    let runs: Vec<std::sync::OnceLock<Result<(Projection, OrderModel), OmaError>>> =
        groups.iter().map(|_| std::sync::OnceLock::new()).collect();
    let run = |g: usize| {
        runs[g].get_or_init(|| {
            let (_, first, nmax) = &groups[g];
            projection(record, &cfgs[*first]).map(|(p, _)| {
                let model = p.order_model(*nmax);
                (p, model)
            })
        })
    };
    let mut poles = super::jobs::run(&job_list, threads, |job| match *job {
        Job::Project(g) => {
            run(g);
            Vec::new()
        }
        Job::Poles(g, n) => match run(g) {
            Ok((_, model)) => model.poles(n, &cfgs[groups[g].1]),
            Err(_) => Vec::new(),
        },
    });
    let poles = poles.split_off(groups.len());
    let poles_of = |g: usize, n: usize| {
        let k = order_jobs
            .binary_search_by_key(&(std::cmp::Reverse(g), std::cmp::Reverse(n)), |&(g, n)| {
                (std::cmp::Reverse(g), std::cmp::Reverse(n))
            })
            .expect("every asked order was a job");
        poles[k].clone()
    };

    planned
        .into_iter()
        .map(|p| {
            let (key, set) = p?;
            let g = group_of(&key);
            let (proj, _) = run(g).as_ref().map_err(Clone::clone)?;
            let orders = set.orders();
            let poles = orders.iter().map(|&n| poles_of(g, n)).collect();
            Ok(proj.diagram(orders, poles))
        })
        .collect()
}

/// Block rows, references and the SVD of the projection factor R21: what
/// every order of one SSI run is taken from.
pub(crate) struct Projection {
    settings: SsiSettings,
    u: Mat<f64>,
    sv: Vec<f64>,
    l: usize,
    fs: f64,
    channels: Vec<String>,
}

fn references(cfg: &SsiConfig, l: usize) -> Result<Vec<usize>, OmaError> {
    match &cfg.reference_channels {
        Some(r) => {
            if let Some(&bad) = r.iter().find(|&&c| c >= l) {
                return Err(OmaError::BadReference(bad));
            }
            if r.is_empty() {
                return Err(OmaError::BadConfig("empty reference channel list".into()));
            }
            Ok(r.clone())
        }
        None => Ok((0..l).collect()),
    }
}

fn projection(record: &Record, cfg: &SsiConfig) -> Result<(Projection, SsiTimings), OmaError> {
    let mut t = SsiTimings::default();
    let l = record.channels.len();
    let refs = references(cfg, l)?;
    let seg_lens: Vec<usize> = record.segments.iter().map(|s| s.len() / l).collect();
    let set = cfg
        .resolve(l, refs.len(), record.sample_rate_hz, &seg_lens)
        .settings;
    let i = set.block_rows;
    check_config(cfg, &set, l, refs.len())?;

    let t0 = Instant::now();
    let (g11, g21) = gram_blocks(record, i, &refs)?;
    t.correlations_s = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let r21 = projection_factor(g11, g21)?;
    t.factorization_s = t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let (u, sv) = left_svd(r21.as_ref())?;
    t.svd_s = t0.elapsed().as_secs_f64();
    Ok((
        Projection {
            settings: set,
            u,
            sv,
            l,
            fs: record.sample_rate_hz,
            channels: record.channels.clone(),
        },
        t,
    ))
}

/// The thin SVD's singular values and left vectors, without the right ones
/// (nothing uses them; skipping them saves a third of the SVD).
fn left_svd(a: MatRef<'_, f64>) -> Result<(Mat<f64>, Vec<f64>), OmaError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::svd::{svd, svd_scratch, ComputeSvdVectors};
    let size = a.nrows().min(a.ncols());
    let mut u = Mat::<f64>::zeros(a.nrows(), size);
    let mut s = faer::diag::Diag::<f64>::zeros(size);
    let scratch = svd_scratch::<f64>(
        a.nrows(),
        a.ncols(),
        ComputeSvdVectors::Thin,
        ComputeSvdVectors::No,
        Par::Seq,
        Default::default(),
    );
    svd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        None,
        Par::Seq,
        MemStack::new(&mut MemBuffer::new(scratch)),
        Default::default(),
    )
    .map_err(|e| OmaError::Numerical(format!("SVD: {e:?}")))?;
    Ok((u, (0..size).map(|k| s[k]).collect()))
}

/// Eigenvalues (real and imaginary parts) and right eigenvectors of a real
/// matrix in the real form (a complex pair as two real columns); `None` if
/// the QR iteration did not converge.
fn real_eigen(a: MatRef<'_, f64>) -> Option<(Vec<f64>, Vec<f64>, Mat<f64>)> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::evd::{evd_real, evd_scratch, ComputeEigenvectors};
    let n = a.nrows();
    let mut u = Mat::<f64>::zeros(n, n);
    let mut s_re = faer::diag::Diag::<f64>::zeros(n);
    let mut s_im = faer::diag::Diag::<f64>::zeros(n);
    let params: faer::Spec<faer::linalg::evd::EvdParams, f64> = Default::default();
    let scratch = evd_scratch::<f64>(
        n,
        ComputeEigenvectors::No,
        ComputeEigenvectors::Yes,
        Par::Seq,
        params,
    );
    evd_real(
        a,
        s_re.as_mut(),
        s_im.as_mut(),
        None,
        Some(u.as_mut()),
        Par::Seq,
        MemStack::new(&mut MemBuffer::new(scratch)),
        params,
    )
    .ok()?;
    Some((
        (0..n).map(|k| s_re[k]).collect(),
        (0..n).map(|k| s_im[k]).collect(),
        u,
    ))
}

impl SsiSettings {
    /// The model orders of the diagram, lowest first.
    pub fn orders(&self) -> Vec<usize> {
        (self.min_order..=self.max_order)
            .step_by(self.order_step.max(1))
            .collect()
    }
}

impl Projection {
    /// The shift solution for every order up to `nmax`.
    fn order_model(&self, nmax: usize) -> OrderModel {
        OrderModel::new(
            self.u.as_ref(),
            &self.sv,
            self.l,
            self.settings.block_rows,
            nmax,
            self.fs,
        )
    }

    /// The diagram of `orders` with their poles.
    fn diagram(&self, orders: Vec<usize>, poles: Vec<Vec<Pole>>) -> StabilizationDiagram {
        StabilizationDiagram {
            sample_rate_hz: self.fs,
            channels: self.channels.clone(),
            orders,
            poles,
            singular_values: self.sv.clone(),
        }
    }
}

fn check_config(cfg: &SsiConfig, set: &SsiSettings, l: usize, r: usize) -> Result<(), OmaError> {
    let i = set.block_rows;
    if i < 2 {
        return Err(OmaError::BadConfig("block_rows must be at least 2".into()));
    }
    let rows = i.saturating_mul(l.max(r));
    if rows > MAX_HANKEL_ROWS {
        return Err(OmaError::BadConfig(format!(
            "block_rows {i} x {} channels = {rows} Hankel rows exceeds {MAX_HANKEL_ROWS}; \
             lower block_rows",
            l.max(r)
        )));
    }
    if set.order_step == 0 || set.min_order == 0 || set.min_order > set.max_order {
        return Err(OmaError::BadConfig(
            "need 0 < min_order <= max_order, order_step > 0".into(),
        ));
    }
    // The shift uses (i-1) l rows and the projection has rank <= i r.
    let limit = ((i - 1) * l).min(i * r);
    if set.max_order > limit {
        return Err(OmaError::BadConfig(format!(
            "max_order {} exceeds min((i-1) l, i r) = {limit} with i = {i}, l = {l}, r = {r}; \
             raise block_rows or leave block_rows or max_order out to derive them",
            set.max_order
        )));
    }
    if !(cfg.freq_min_hz >= 0.0 && cfg.freq_max_hz > cfg.freq_min_hz) {
        return Err(OmaError::BadConfig(
            "need 0 <= freq_min_hz < freq_max_hz".into(),
        ));
    }
    Ok(())
}

/// G11 (past-past, i r x i r) and G21 (future-past, i l x i r) of H H^T / j,
/// summed over segments so that no Hankel column spans a gap.
pub(crate) fn gram_blocks(
    record: &Record,
    i: usize,
    refs: &[usize],
) -> Result<(Mat<f64>, Mat<f64>), OmaError> {
    let l = record.channels.len();
    let r = refs.len();
    let nb = 2 * i;
    // Enough columns? Decided before the 2 i^2 lag blocks are allocated.
    let seg_lens: Vec<usize> = record.segments.iter().map(|s| s.len() / l).collect();
    let available = hankel_columns(&seg_lens, i);
    let needed = (i * (l + r)).max(nb + 1);
    if available < needed {
        return Err(OmaError::NotEnoughData {
            columns: available,
            needed,
        });
    }
    // corr[a][b] for a in 0..2i, b in 0..i, each l x l, summed over segments.
    let mut corr = vec![Mat::<f64>::zeros(l, l); nb * i];
    let mut columns = 0usize;
    let mut centred = Vec::new();
    for seg in &record.segments {
        let n = seg.len() / l;
        if n < nb + 1 {
            continue; // too short to give a single column: contributes nothing
        }
        let j = n - nb + 1;
        columns += j;
        // Mean removal per segment: SSI models zero-mean stationary output.
        centred.clear();
        centred.extend_from_slice(seg);
        for c in 0..l {
            let col = &mut centred[c * n..(c + 1) * n];
            let mean = col.iter().sum::<f64>() / n as f64;
            col.iter_mut().for_each(|v| *v -= mean);
        }
        let y = MatRef::from_column_major_slice(&centred, n, l);
        let mut seg_corr = vec![Mat::<f64>::zeros(l, l); nb * i];
        // First block row C(0, b), b in 0..2i: the only O(N) work.
        let mut row0 = Vec::with_capacity(nb);
        for b in 0..nb {
            let mut c = Mat::<f64>::zeros(l, l);
            matmul(
                c.as_mut(),
                Accum::Replace,
                y.subrows(0, j).transpose(),
                y.subrows(b, j),
                1.0,
                Par::Seq,
            );
            row0.push(c);
        }
        seg_corr[..i].clone_from_slice(&row0[..i]);
        for a in 1..nb {
            seg_corr[a * i] = row0[a].transpose().to_owned();
        }
        for a in 1..nb {
            for b in 1..i {
                let prev = &seg_corr[(a - 1) * i + (b - 1)];
                let mut c = prev.clone();
                for p in 0..l {
                    let (ya, yaj) = (y[(a - 1, p)], y[(a - 1 + j, p)]);
                    for q in 0..l {
                        c[(p, q)] += yaj * y[(b - 1 + j, q)] - ya * y[(b - 1, q)];
                    }
                }
                seg_corr[a * i + b] = c;
            }
        }
        for (acc, s) in corr.iter_mut().zip(&seg_corr) {
            *acc += s;
        }
    }
    if columns < needed {
        return Err(OmaError::NotEnoughData { columns, needed });
    }
    let scale = 1.0 / columns as f64;
    let g11 = Mat::<f64>::from_fn(i * r, i * r, |row, col| {
        let (a, p) = (row / r, refs[row % r]);
        let (b, q) = (col / r, refs[col % r]);
        // G11 is symmetric; the recursion stores b < i, a < 2i, so swap if needed.
        if b <= a {
            corr[a * i + b][(p, q)] * scale
        } else {
            corr[b * i + a][(q, p)] * scale
        }
    });
    let g21 = Mat::<f64>::from_fn(i * l, i * r, |row, col| {
        let (a, p) = (i + row / l, row % l);
        let (b, q) = (col / r, refs[col % r]);
        corr[a * i + b][(p, q)] * scale
    });
    Ok((g11, g21))
}

/// R21 = G21 L11^-T, where L11 L11^T = G11 (the LQ factor's future-past block).
pub(crate) fn projection_factor(g11: Mat<f64>, g21: Mat<f64>) -> Result<Mat<f64>, OmaError> {
    let n = g11.nrows();
    let mean_diag = (0..n).map(|k| g11[(k, k)]).sum::<f64>() / n as f64;
    if !(mean_diag.is_finite() && mean_diag > 0.0) {
        return Err(OmaError::Numerical(
            "zero or non-finite signal power".into(),
        ));
    }
    // Noise-free or rank-deficient data make G11 semidefinite: a relative
    // jitter far below any measurement noise restores definiteness.
    let mut jitter = 0.0;
    let llt = loop {
        let mut g = g11.clone();
        for k in 0..n {
            g[(k, k)] += jitter * mean_diag;
        }
        match g.llt(Side::Lower) {
            Ok(f) => break f,
            Err(_) if jitter < 1e-6 => jitter = if jitter == 0.0 { 1e-13 } else { jitter * 100.0 },
            Err(e) => return Err(OmaError::Numerical(format!("Cholesky of G11: {e:?}"))),
        }
    };
    let mut z = g21.transpose().to_owned();
    llt.L().solve_lower_triangular_in_place(z.as_mut());
    Ok(z.transpose().to_owned())
}

/// Gamma = U1 S1^1/2 at the highest order and the QR of its Gamma_up: order
/// n takes A_n = R_nn^-1 (Q^T Gamma_down)_nn and C_n from the leading n
/// columns, so every order is an independent eigenproblem.
struct OrderModel {
    gamma: Mat<f64>,
    rr: Mat<f64>,
    m: Mat<f64>,
    l: usize,
    fs: f64,
}

impl OrderModel {
    fn new(u: MatRef<'_, f64>, sv: &[f64], l: usize, i: usize, nmax: usize, fs: f64) -> Self {
        let gamma = Mat::<f64>::from_fn(i * l, nmax, |r, c| u[(r, c)] * sv[c].max(0.0).sqrt());
        let up = gamma.subrows(0, (i - 1) * l);
        let down = gamma.subrows(l, (i - 1) * l);
        let qr = up.qr();
        let q = qr.compute_thin_Q();
        let rr = qr.thin_R().to_owned();
        let mut m = Mat::<f64>::zeros(nmax, nmax);
        matmul(
            m.as_mut(),
            Accum::Replace,
            q.transpose(),
            down,
            1.0,
            Par::Seq,
        );
        OrderModel {
            gamma,
            rr,
            m,
            l,
            fs,
        }
    }

    /// The poles of order `n` inside `cfg`'s band, lowest frequency first.
    fn poles(&self, n: usize, cfg: &SsiConfig) -> Vec<Pole> {
        let (l, fs) = (self.l, self.fs);
        let mut a = self.m.submatrix(0, 0, n, n).to_owned();
        self.rr
            .submatrix(0, 0, n, n)
            .solve_upper_triangular_in_place(a.as_mut());
        if a.col_iter()
            .flat_map(|c| c.iter().copied())
            .any(|v| !v.is_finite())
        {
            // A rank-deficient Gamma_up at this order: no model, no poles.
            return Vec::new();
        }
        // A non-converged eigensolution loses this order only, not the analysis.
        let Some((s_re, s_im, u)) = real_eigen(a.as_ref()) else {
            return Vec::new();
        };
        let c = self.gamma.submatrix(0, 0, l, n);
        let mut poles = Vec::new();
        // Real Schur form: a complex pair (k, k+1) has the eigenvectors
        // u_k +- i u_k+1 for s_re +- i s_im[k]; only the one with a positive
        // imaginary part is a pole (real poles and the negative-frequency
        // conjugates are left out).
        let mut k = 0;
        while k < n {
            if s_im[k] == 0.0 {
                k += 1;
                continue;
            }
            let (lam, sign) = if s_im[k] > 0.0 {
                (c64::new(s_re[k], s_im[k]), 1.0)
            } else {
                (c64::new(s_re[k], -s_im[k]), -1.0)
            };
            let (vr, vi) = (u.col(k), u.col(k + 1));
            k += 2;
            let lc = lam.ln() * fs;
            let wn = lc.norm();
            let f = wn / (2.0 * std::f64::consts::PI);
            if !(f >= cfg.freq_min_hz && f <= cfg.freq_max_hz) || wn == 0.0 {
                continue;
            }
            let mut shape: Vec<c64> = (0..l)
                .map(|p| {
                    let mut s = c64::new(0.0, 0.0);
                    for q in 0..n {
                        s += c64::new(vr[q], sign * vi[q]) * c[(p, q)];
                    }
                    s
                })
                .collect();
            let norm = shape.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
            if norm > 0.0 {
                shape.iter_mut().for_each(|z| *z /= norm);
            }
            poles.push(Pole {
                order: n,
                frequency_hz: f,
                damping_ratio: -lc.re / wn,
                shape,
                stable_frequency: false,
                stable_damping: false,
                stable_shape: false,
                stable: false,
            });
        }
        poles.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
        poles
    }
}

impl StabilizationDiagram {
    /// Flags every pole against the best-matching pole of the previous order
    /// (minimum relative frequency difference + (1 - MAC)).
    pub fn mark_stability(&mut self, crit: &super::StabilityCriteria) {
        for k in 1..self.poles.len() {
            let (prev, cur) = self.poles.split_at_mut(k);
            let prev = &prev[k - 1];
            for p in cur[0].iter_mut() {
                let best = prev
                    .iter()
                    .map(|q| {
                        let df = (p.frequency_hz - q.frequency_hz).abs() / p.frequency_hz;
                        let mac = mac_complex(&p.shape, &q.shape);
                        (df + (1.0 - mac), df, mac, q.damping_ratio)
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((_, df, mac, dq)) = best {
                    p.stable_frequency = df <= crit.frequency_rel;
                    p.stable_damping = (p.damping_ratio - dq).abs()
                        <= crit.damping_rel * p.damping_ratio.abs().max(f64::MIN_POSITIVE);
                    p.stable_shape = mac >= crit.mac_min;
                    p.stable = p.stable_frequency
                        && p.stable_damping
                        && p.stable_shape
                        && p.damping_ratio > crit.damping_min
                        && p.damping_ratio < crit.damping_max;
                }
            }
        }
    }

    /// Number of poles flagged stable, all orders together.
    pub fn n_stable(&self) -> usize {
        self.poles.iter().flatten().filter(|p| p.stable).count()
    }
}

#[cfg(test)]
mod tests {
    use super::super::synthetic;
    use super::*;

    /// Configurations sharing a projection: the highest-order one gets what a
    /// run of its own gives, to the last bit; a lower-order one gets the very
    /// poles of the higher one at its orders, which its own run (a QR of fewer
    /// columns) gives again to rounding; other block rows are a run of their
    /// own. Whatever the thread count.
    #[test]
    fn a_shared_projection_gives_what_separate_runs_give() {
        let l = crate::campaign::reference_layout(9.7);
        let ids: Vec<String> = l.iter().map(|s| s.id.clone()).collect();
        let pos: Vec<(f64, f64)> = l.iter().map(|s| (s.x_m, s.y_m)).collect();
        let truth = synthetic::paper_modes(&pos, 9.7);
        let d = synthetic::ambient(&truth, 80.0, 2 * 60 * 80, 0.08, 3);
        let rec = Record::from_interleaved(80.0, ids, &d).unwrap();
        let cfg = |n| SsiConfig {
            max_order: Some(n),
            ..SsiConfig::paper()
        };
        let other = SsiConfig {
            block_rows: Some(12),
            ..cfg(36)
        };
        let (a, b) = (cfg(60), cfg(36));
        let key = |d: &StabilizationDiagram| {
            let poles: Vec<(usize, u64, u64)> = d
                .poles
                .iter()
                .flatten()
                .map(|p| (p.order, p.frequency_hz.to_bits(), p.damping_ratio.to_bits()))
                .collect();
            (d.orders.clone(), poles, d.singular_values.clone())
        };
        let cfgs = [b.clone(), a.clone(), other.clone()];
        let one: Vec<_> = ssi_data_many(&rec, &cfgs, 1)
            .into_iter()
            .map(Result::unwrap)
            .collect();
        for threads in [2, 3] {
            let many = ssi_data_many(&rec, &cfgs, threads);
            for (x, y) in one.iter().zip(&many) {
                assert_eq!(key(x), key(y.as_ref().unwrap()), "{threads} threads");
            }
        }
        let (low, high, own_rows) = (&one[0], &one[1], &one[2]);
        assert_eq!(key(high), key(&ssi_data(&rec, &a).unwrap()));
        assert_eq!(key(own_rows), key(&ssi_data(&rec, &other).unwrap()));
        assert_eq!(low.orders.last(), Some(&36));
        for (k, n) in low.orders.iter().enumerate() {
            let j = high.orders.iter().position(|m| m == n).unwrap();
            let bits = |p: &[Pole]| -> Vec<(u64, u64)> {
                p.iter()
                    .map(|p| (p.frequency_hz.to_bits(), p.damping_ratio.to_bits()))
                    .collect()
            };
            assert_eq!(bits(&low.poles[k]), bits(&high.poles[j]), "order {n}");
        }
        let alone = ssi_data(&rec, &b).unwrap();
        assert_eq!(alone.orders, low.orders);
        let (mut worst_f, mut worst_z, mut worst_mac) = (0.0f64, 0.0f64, 0.0f64);
        for (x, y) in alone.poles.iter().zip(&low.poles) {
            assert_eq!(x.len(), y.len());
            for (p, q) in x.iter().zip(y) {
                worst_f = worst_f.max((p.frequency_hz - q.frequency_hz).abs() / p.frequency_hz);
                worst_z = worst_z.max((p.damping_ratio - q.damping_ratio).abs());
                worst_mac = worst_mac.max(1.0 - mac_complex(&p.shape, &q.shape));
            }
        }
        assert!(alone.poles.iter().flatten().count() > 0);
        assert!(
            worst_f < 1e-9 && worst_z < 1e-9 && worst_mac < 1e-9,
            "frequency {worst_f:e}, damping {worst_z:e}, 1 - MAC {worst_mac:e}"
        );
    }

    /// The obviously-correct route: build H explicitly, Householder QR of H^T
    /// (so H = R^T Q^T is the LQ), take the future-past block of R^T.
    fn r21_by_explicit_qr(record: &Record, i: usize, refs: &[usize]) -> Mat<f64> {
        let l = record.channels.len();
        let r = refs.len();
        let mut cols: Vec<Vec<f64>> = Vec::new();
        for seg in &record.segments {
            let n = seg.len() / l;
            let mut s = seg.clone();
            for c in 0..l {
                let m = s[c * n..(c + 1) * n].iter().sum::<f64>() / n as f64;
                s[c * n..(c + 1) * n].iter_mut().for_each(|v| *v -= m);
            }
            for k in 0..n - 2 * i + 1 {
                let mut col = Vec::new();
                for a in 0..i {
                    for &p in refs {
                        col.push(s[p * n + k + a]);
                    }
                }
                for a in i..2 * i {
                    for p in 0..l {
                        col.push(s[p * n + k + a]);
                    }
                }
                cols.push(col);
            }
        }
        let j = cols.len();
        let ht = Mat::<f64>::from_fn(j, i * (l + r), |k, row| cols[k][row] / (j as f64).sqrt());
        let rt = ht.qr().thin_R().transpose().to_owned();
        rt.submatrix(i * r, 0, i * l, i * r).to_owned()
    }

    fn random_record(seed: u64, n: usize, l: usize, segments: usize) -> Record {
        let modes = synthetic::reference_modes_on_line(l);
        let mut rec = Record::new(80.0, (0..l).map(|c| format!("c{c}")).collect()).unwrap();
        for s in 0..segments {
            let d = synthetic::ambient(&modes, 80.0, n, 0.1, seed + s as u64);
            rec.push_segment_interleaved(&d).unwrap();
        }
        rec
    }

    fn assert_same_gram(fast: &Mat<f64>, slow: &Mat<f64>) {
        // R21 is unique up to the signs of Q's rows: compare R21 R21^T.
        let a = fast * fast.transpose();
        let b = slow * slow.transpose();
        let scale = b.norm_max();
        let err = (&a - &b).norm_max() / scale;
        assert!(err < 1e-9, "relative difference {err}");
    }

    #[test]
    fn gram_cholesky_matches_explicit_qr_oracle() {
        let rec = random_record(7, 900, 4, 1);
        let refs = [0, 1, 2, 3];
        let (g11, g21) = gram_blocks(&rec, 5, &refs).unwrap();
        let fast = projection_factor(g11, g21).unwrap();
        assert_same_gram(&fast, &r21_by_explicit_qr(&rec, 5, &refs));
    }

    #[test]
    fn gram_with_references_and_two_segments_matches_oracle() {
        // Two segments stacked as column blocks, and a reference subset.
        let rec = random_record(11, 500, 5, 2);
        let refs = [1, 3];
        let (g11, g21) = gram_blocks(&rec, 6, &refs).unwrap();
        let fast = projection_factor(g11, g21).unwrap();
        let slow = r21_by_explicit_qr(&rec, 6, &refs);
        assert_same_gram(&fast, &slow);
        // Singular values (what the order selection sees) agree too.
        let sf = fast.singular_values().unwrap();
        let ss = slow.singular_values().unwrap();
        for (a, b) in sf.iter().zip(&ss) {
            assert!((a - b).abs() <= 1e-9 * ss[0], "{a} vs {b}");
        }
    }

    #[test]
    fn noise_free_single_mode_gives_exact_pole() {
        // A pure damped cosine is a 2nd-order system; the mean removal adds a
        // constant (a real pole at z = 1), so order 3 is exact (closed form:
        // f and zeta of the generator).
        let (f, z, fs): (f64, f64, f64) = (3.3, 0.02, 80.0);
        let wn = 2.0 * std::f64::consts::PI * f;
        let wd = wn * (1.0 - z * z).sqrt();
        let n = 2000;
        let mut d = Vec::new();
        for k in 0..n {
            let t = k as f64 / fs;
            let x = (-z * wn * t).exp() * (wd * t).cos();
            d.extend_from_slice(&[x, -0.5 * x, 2.0 * x]);
        }
        let rec =
            Record::from_interleaved(fs, vec!["a".into(), "b".into(), "c".into()], &d).unwrap();
        let cfg = SsiConfig {
            block_rows: Some(4),
            min_order: 3,
            max_order: Some(3),
            ..SsiConfig::default()
        };
        let diag = ssi_data(&rec, &cfg).unwrap();
        let p = &diag.poles[0][0];
        assert!((p.frequency_hz - f).abs() < 1e-6 * f, "{}", p.frequency_hz);
        assert!((p.damping_ratio - z).abs() < 1e-6, "{}", p.damping_ratio);
        let truth = [c64::new(1.0, 0.0), c64::new(-0.5, 0.0), c64::new(2.0, 0.0)];
        assert!(mac_complex(&p.shape, &truth) > 1.0 - 1e-9);
    }

    #[test]
    fn bad_config_and_short_data_are_errors() {
        let rec = random_record(1, 30, 3, 1);
        let cfg = SsiConfig {
            max_order: Some(10),
            block_rows: Some(5),
            ..SsiConfig::default()
        };
        assert!(matches!(
            ssi_data(&rec, &cfg),
            Err(OmaError::NotEnoughData { .. })
        ));
        let cfg = SsiConfig {
            max_order: Some(100),
            block_rows: Some(5),
            ..SsiConfig::default()
        };
        assert!(matches!(ssi_data(&rec, &cfg), Err(OmaError::BadConfig(_))));
        let cfg = SsiConfig {
            reference_channels: Some(vec![5]),
            ..SsiConfig::default()
        };
        assert_eq!(ssi_data(&rec, &cfg).unwrap_err(), OmaError::BadReference(5));
    }

    #[test]
    fn hankel_dimensions_are_bounded_before_allocation() {
        // Configured: 700 block rows x 3 channels = 2100 rows.
        let rec = random_record(1, 3000, 3, 2);
        let cfg = SsiConfig {
            block_rows: Some(700),
            max_order: Some(40),
            ..SsiConfig::default()
        };
        let t0 = Instant::now();
        match ssi_data(&rec, &cfg) {
            Err(OmaError::BadConfig(m)) => assert!(m.contains("Hankel rows"), "{m}"),
            other => panic!("expected BadConfig, got {other:?}"),
        }
        // Within the bound (682 x 3 = 2046 rows) the configuration passes and
        // this record is too short for it: not enough data, not a config error.
        let cfg = SsiConfig {
            block_rows: Some(MAX_HANKEL_ROWS / 3),
            ..cfg
        };
        assert!(matches!(
            ssi_data(&rec, &cfg),
            Err(OmaError::NotEnoughData { .. })
        ));
        // Derived: with 1100 channels even the fewest block rows (2) exceed it.
        let wide = random_record(1, 8, 1100, 3);
        match ssi_data(&wide, &SsiConfig::default()) {
            Err(OmaError::BadConfig(m)) => assert!(m.contains("Hankel rows"), "{m}"),
            other => panic!("expected BadConfig, got {other:?}"),
        }
        assert!(
            t0.elapsed().as_secs_f64() < 5.0,
            "checked before the Gram blocks"
        );
    }
}
