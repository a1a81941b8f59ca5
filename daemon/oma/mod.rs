//! Operational modal analysis: automated SSI-data (Peeters & De Roeck, as MACEC
//! implements it), stabilization diagram, automated mode selection, free-decay
//! damping, a sliding window for the daemon and mode tracking over time.
//!
//! Pure numerics: no I/O, no clocks; the only threads are [`run_oma`]'s
//! scoped ones for its independent SSI jobs (`jobs`: results independent of
//! their number). The daemon feeds an
//! [`OmaWindow`] with decimated blocks, takes a [`Record`] snapshot when
//! [`OmaWindow::due`] says so, runs [`run_oma`] off the ingest path and hands the
//! modes to a [`ModeTracker`].
//!
//! Paper: sec. 3.2 of the seed paper (SSI-data, orders up to 160, band up to
//! 20 Hz, free-decay log decrement of mode 1).

pub mod baseline;
mod decay;
mod jobs;
pub mod pca;
pub mod prep;
pub mod reliability;
mod select;
mod ssi;
mod tracker;
mod window;

#[cfg(test)]
mod synthetic;

pub use decay::{free_decay, FreeDecayConfig, FreeDecayFit};
pub use reliability::{
    DecayCheck, ModeReliability, RecordReliability, Rejected, Verdict, Warning, MIN_MODE_CYCLES,
};
pub use select::{realize, select_modes, Mode, SelectionConfig, Shape, StabilityCriteria};
pub use ssi::hankel_columns;
pub use ssi::{
    ssi_data, ssi_data_with_timings, AutoSsi, Pole, SsiSettings, SsiTimings, StabilizationDiagram,
    AUTO_LAG_PERIODS, AUTO_MAX_ORDER, AUTO_MAX_ROWS, AUTO_MIN_ORDER, COLUMNS_PER_ROW,
};
pub use tracker::{ModeTracker, Track, TrackPoint, TrackerConfig};
pub use window::{OmaWindow, PushOutcome, WindowConfig};

use serde::{Deserialize, Serialize};

/// Everything that can go wrong in this module; no function here panics on bad input.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum OmaError {
    #[error("data length {len} is not a multiple of the channel count {channels}")]
    RaggedData { len: usize, channels: usize },
    #[error("no channels")]
    NoChannels,
    #[error("sample rate must be positive and finite, got {0}")]
    BadSampleRate(f64),
    #[error("non-finite sample in channel {channel}")]
    NonFinite { channel: usize },
    #[error("reference channel index {0} out of range")]
    BadReference(usize),
    #[error("invalid configuration: {0}")]
    BadConfig(String),
    #[error("not enough data: {columns} Hankel columns, need at least {needed}")]
    NotEnoughData { columns: usize, needed: usize },
    #[error("channel set changed: expected {expected} channels, got {got}")]
    ChannelMismatch { expected: usize, got: usize },
    #[error("linear algebra failed: {0}")]
    Numerical(String),
}

/// SSI-data settings. `block_rows` and `max_order` left out (`None`) are
/// derived from the record (channel count, sample rate, band and length:
/// [`SsiConfig::auto_for`], [`SsiConfig::resolve`]); the reference bridge's
/// configuration sets the paper's values (sec. 3.2, MACEC: i = 20 block
/// rows, orders up to 160, band up to 20 Hz), [`SsiConfig::paper`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsiConfig {
    /// Block rows i of the Hankel matrix (past and future each have i blocks);
    /// `None` = derived.
    pub block_rows: Option<usize>,
    pub min_order: usize,
    /// `None` = derived.
    pub max_order: Option<usize>,
    pub order_step: usize,
    /// Band of interest: poles outside it are not kept in the diagram.
    pub freq_min_hz: f64,
    pub freq_max_hz: f64,
    /// Reference channels (indices into the channel list) for the past rows;
    /// `None` = all channels.
    pub reference_channels: Option<Vec<usize>>,
}

impl Default for SsiConfig {
    fn default() -> Self {
        SsiConfig {
            block_rows: None,
            min_order: 2,
            max_order: None,
            order_step: 2,
            freq_min_hz: 0.0,
            freq_max_hz: 20.0,
            reference_channels: None,
        }
    }
}

impl SsiConfig {
    /// The paper's settings (sec. 3.2): i = 20, orders 2..160 step 2, 0-20 Hz.
    pub fn paper() -> SsiConfig {
        SsiConfig {
            block_rows: Some(20),
            max_order: Some(160),
            ..SsiConfig::default()
        }
    }

    /// Whether configured block rows and highest order can work with `l`
    /// channels: the order is at most min((i - 1) l, i r) (r reference
    /// channels, all by default). Unset sizes are derived and always fit.
    pub fn fits_channels(&self, l: usize) -> bool {
        let (Some(i), Some(n)) = (self.block_rows, self.max_order) else {
            return true;
        };
        let r = self.reference_channels.as_ref().map_or(l, Vec::len);
        n <= (i.saturating_sub(1) * l).min(i * r)
    }

    /// These settings for `l` channels: as they are when they fit, else with
    /// block rows and highest order left to be derived (the configured ones
    /// were sized for more channels: 20 and 160 for the reference's 18).
    pub fn sized_for(&self, l: usize) -> (SsiConfig, bool) {
        if self.fits_channels(l) {
            return (self.clone(), false);
        }
        let mut s = self.clone();
        s.block_rows = None;
        s.max_order = None;
        (s, true)
    }
}

/// Full OMA settings: identification plus automated selection.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OmaConfig {
    pub ssi: SsiConfig,
    pub stability: StabilityCriteria,
    pub selection: SelectionConfig,
}

/// Decimated multichannel data made of one or more gap-free segments. A gap
/// between segments is never bridged: each segment contributes its own Hankel
/// columns.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    sample_rate_hz: f64,
    channels: Vec<String>,
    /// Column-major per segment: channel c is `seg[c * n .. (c + 1) * n]`.
    segments: Vec<Vec<f64>>,
}

impl Record {
    pub fn new(sample_rate_hz: f64, channels: Vec<String>) -> Result<Record, OmaError> {
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(OmaError::BadSampleRate(sample_rate_hz));
        }
        if channels.is_empty() {
            return Err(OmaError::NoChannels);
        }
        Ok(Record {
            sample_rate_hz,
            channels,
            segments: Vec::new(),
        })
    }

    /// A single gap-free record from row-major interleaved samples
    /// (`data[k * n_channels + c]`).
    pub fn from_interleaved(
        sample_rate_hz: f64,
        channels: Vec<String>,
        data: &[f64],
    ) -> Result<Record, OmaError> {
        let mut r = Record::new(sample_rate_hz, channels)?;
        r.push_segment_interleaved(data)?;
        Ok(r)
    }

    /// Appends a gap-free segment given row-major interleaved.
    pub fn push_segment_interleaved(&mut self, data: &[f64]) -> Result<(), OmaError> {
        let l = self.channels.len();
        if !data.len().is_multiple_of(l) {
            return Err(OmaError::RaggedData {
                len: data.len(),
                channels: l,
            });
        }
        let n = data.len() / l;
        let mut col = vec![0.0; data.len()];
        for (k, row) in data.chunks_exact(l).enumerate() {
            for (c, &v) in row.iter().enumerate() {
                col[c * n + k] = v;
            }
        }
        self.push_segment_columns(col)
    }

    /// Appends a gap-free segment given column-major (channel after channel).
    pub fn push_segment_columns(&mut self, data: Vec<f64>) -> Result<(), OmaError> {
        let l = self.channels.len();
        if !data.len().is_multiple_of(l) {
            return Err(OmaError::RaggedData {
                len: data.len(),
                channels: l,
            });
        }
        let n = data.len() / l;
        for c in 0..l {
            if data[c * n..(c + 1) * n].iter().any(|v| !v.is_finite()) {
                return Err(OmaError::NonFinite { channel: c });
            }
        }
        if n > 0 {
            self.segments.push(data);
        }
        Ok(())
    }

    pub fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }
    pub fn channels(&self) -> &[String] {
        &self.channels
    }
    pub fn n_segments(&self) -> usize {
        self.segments.len()
    }
    /// Samples per channel, all segments together.
    pub fn n_samples(&self) -> usize {
        self.segments
            .iter()
            .map(|s| s.len() / self.channels.len())
            .sum()
    }
    /// Segment `s`, column-major.
    pub fn segment(&self, s: usize) -> Option<&[f64]> {
        self.segments.get(s).map(|v| v.as_slice())
    }
}

/// What `spanwatch oma` and the daemon get from one analysis.
#[derive(Debug, Clone, Serialize)]
pub struct OmaResult {
    /// The reported modes: selected, found by every setting, with enough
    /// cycles in the record (`reliability`).
    pub modes: Vec<Mode>,
    /// The diagram of the base setting (`settings`).
    pub stabilization: StabilizationDiagram,
    /// Block rows and orders of the base setting.
    pub settings: Option<SsiSettings>,
    /// The other settings the modes were checked with.
    pub cross_check_settings: Vec<SsiSettings>,
    /// The record's verdict and warnings.
    pub reliability: RecordReliability,
    /// Selected clusters that are not reported, with the reason.
    pub rejected: Vec<Rejected>,
}

impl OmaResult {
    fn insufficient(record: &Record, reliability: RecordReliability) -> OmaResult {
        OmaResult {
            modes: Vec::new(),
            stabilization: StabilizationDiagram {
                sample_rate_hz: record.sample_rate_hz(),
                channels: record.channels().to_vec(),
                orders: Vec::new(),
                poles: Vec::new(),
                singular_values: Vec::new(),
            },
            settings: None,
            cross_check_settings: Vec::new(),
            reliability,
            rejected: Vec::new(),
        }
    }
}

fn with_settings(cfg: &SsiConfig, s: &SsiSettings) -> SsiConfig {
    SsiConfig {
        block_rows: Some(s.block_rows),
        max_order: Some(s.max_order),
        min_order: s.min_order,
        order_step: s.order_step,
        ..cfg.clone()
    }
}

/// SSI-data, stability marks and selection for each of `settings`, in
/// that order, on up to `threads` threads (`ssi::ssi_data_many`: settings
/// with the same block rows share one projection; every eigenproblem is a
/// job of its own). The result does not depend on the thread count. The
/// first error in `settings` order is returned.
fn diagrams_and_modes(
    record: &Record,
    settings: &[SsiSettings],
    config: &OmaConfig,
    threads: usize,
) -> Result<Vec<(StabilizationDiagram, Vec<Mode>)>, OmaError> {
    let cfgs: Vec<SsiConfig> = settings
        .iter()
        .map(|s| with_settings(&config.ssi, s))
        .collect();
    let diagrams = ssi::ssi_data_many(record, &cfgs, threads)
        .into_iter()
        .map(|d| d.map(std::sync::Mutex::new))
        .collect::<Result<Vec<_>, _>>()?;
    let modes = jobs::run(&diagrams, threads, |d| {
        let mut d = d.lock().unwrap_or_else(|e| e.into_inner());
        d.mark_stability(&config.stability);
        select_modes(&d, &config.stability, &config.selection)
    });
    Ok(diagrams
        .into_iter()
        .map(|d| d.into_inner().unwrap_or_else(|e| e.into_inner()))
        .zip(modes)
        .collect())
}

/// SSI-data, stabilization, automated selection and the reliability rules of
/// [`reliability`] in one call: the record is detrended, the record checks
/// decide whether it can carry an identification at all, every selected mode
/// must be found again with the cross-check settings and hold enough cycles,
/// and its damping is cross-checked against a free-decay fit where the
/// record holds one. A record that cannot carry an identification gives no
/// modes and says why (`reliability.verdict = insufficient`), not an error.
pub fn run_oma(record: &Record, config: &OmaConfig) -> Result<OmaResult, OmaError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    run_oma_on(record, config, threads)
}

/// [`run_oma`] with its SSI runs spread over at most `threads` threads.
pub(crate) fn run_oma_on(
    record: &Record,
    config: &OmaConfig,
    threads: usize,
) -> Result<OmaResult, OmaError> {
    let l = record.channels().len();
    let refs = config
        .ssi
        .reference_channels
        .as_ref()
        .map_or(l, |r| r.len());
    let rec = record.detrended();
    let seg_lens: Vec<usize> = (0..rec.n_segments())
        .map(|s| rec.segment(s).map_or(0, |v| v.len() / l))
        .collect();
    let auto = config.ssi.resolve(l, refs, rec.sample_rate_hz(), &seg_lens);
    let mut rel = reliability::record_checks(&rec, &config.ssi, &auto);
    if rel.verdict == Verdict::Insufficient {
        return Ok(OmaResult::insufficient(record, rel));
    }
    let base = auto.settings;
    let cutoff = config.selection.cutoff_for(&config.stability);
    let variants = if config.selection.cross_check {
        reliability::variants(&base, l, refs, &seg_lens)
    } else {
        Vec::new()
    };
    let settings: Vec<SsiSettings> = std::iter::once(base)
        .chain(variants.iter().copied())
        .collect();
    let mut runs = diagrams_and_modes(&rec, &settings, config, threads)?.into_iter();
    let (diagram, mut modes) = runs.next().expect("the base setting runs");
    let mut found = vec![1usize; modes.len()];
    for (_, other) in runs {
        for (m, n) in modes.iter().zip(found.iter_mut()) {
            if reliability::found_in(m, &other, cutoff) {
                *n += 1;
            }
        }
    }
    let tried = variants.len() + 1;
    let seconds = rel.seconds;
    let mut rejected = Vec::new();
    let mut kept = Vec::new();
    for (m, n) in modes.drain(..).zip(found) {
        let cycles = m.frequency_hz * seconds;
        let reject = |code: &str, message: String| Rejected {
            frequency_hz: m.frequency_hz,
            damping_ratio: m.damping_ratio,
            code: code.into(),
            message,
        };
        if n < tried {
            rejected.push(reject(
                "not_in_all_settings",
                format!("found with {n} of {tried} settings (block rows / highest order varied)"),
            ));
        } else if cycles < MIN_MODE_CYCLES {
            rejected.push(reject(
                "few_cycles",
                format!(
                    "{cycles:.1} cycles in {seconds:.2} s; at least {MIN_MODE_CYCLES} are needed"
                ),
            ));
        } else {
            let mut m = m;
            m.reliability = Some(ModeReliability {
                cycles,
                settings_found: n,
                settings_tried: tried,
                free_decay: None,
                warnings: Vec::new(),
            });
            kept.push(m);
        }
    }
    for k in 0..kept.len() {
        let band = reliability::decay_band(&kept, k);
        let check = reliability::decay_check(&rec, &kept[k], band);
        let m = &mut kept[k];
        let (z, z_std) = (m.damping_ratio, m.damping_std);
        let r = m.reliability.as_mut().expect("set above");
        if z_std > 0.5 * z {
            r.warnings.push(Warning::new(
                "damping_scatter",
                format!(
                    "damping {:.2} % +- {:.2} % across the cluster",
                    100.0 * z,
                    100.0 * z_std
                ),
            ));
        }
        if let Some(c) = &check {
            if (c.damping_ratio - z).abs() > reliability::DAMPING_AGREEMENT * c.damping_ratio {
                r.warnings.push(Warning::new(
                    "damping_disagrees",
                    format!(
                        "SSI damping {:.2} %, free decay {:.2} % (R^2 {:.3} on {})",
                        100.0 * z,
                        100.0 * c.damping_ratio,
                        c.r_squared,
                        c.channel
                    ),
                ));
            }
        }
        r.free_decay = check;
    }
    if !rejected.is_empty() && rel.verdict == Verdict::Ok {
        rel.verdict = Verdict::Limited;
    }
    Ok(OmaResult {
        modes: kept,
        stabilization: diagram,
        settings: Some(base),
        cross_check_settings: variants,
        reliability: rel,
        rejected,
    })
}

/// Modal assurance criterion of two complex vectors, in [0, 1].
pub fn mac_complex(a: &[faer::c64], b: &[faer::c64]) -> f64 {
    let mut cross = faer::c64::new(0.0, 0.0);
    let (mut na, mut nb) = (0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        cross += x.conj() * y;
        na += x.norm_sqr();
        nb += y.norm_sqr();
    }
    if na == 0.0 || nb == 0.0 {
        return 0.0;
    }
    cross.norm_sqr() / (na * nb)
}

/// Modal assurance criterion of two real vectors, in [0, 1].
pub fn mac_real(a: &[f64], b: &[f64]) -> f64 {
    let (mut c, mut na, mut nb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        c += x * y;
        na += x * x;
        nb += y * y;
    }
    if na == 0.0 || nb == 0.0 {
        return 0.0;
    }
    c * c / (na * nb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_rejects_bad_input() {
        let ch = vec!["a".to_string(), "b".to_string()];
        assert_eq!(
            Record::from_interleaved(80.0, ch.clone(), &[1.0, 2.0, 3.0]).unwrap_err(),
            OmaError::RaggedData {
                len: 3,
                channels: 2
            }
        );
        assert_eq!(
            Record::from_interleaved(0.0, ch.clone(), &[]).unwrap_err(),
            OmaError::BadSampleRate(0.0)
        );
        assert_eq!(
            Record::from_interleaved(80.0, ch.clone(), &[1.0, f64::NAN]).unwrap_err(),
            OmaError::NonFinite { channel: 1 }
        );
        let r = Record::from_interleaved(80.0, ch, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!(r.segment(0).unwrap(), &[1.0, 3.0, 5.0, 2.0, 4.0, 6.0]);
        assert_eq!(r.n_samples(), 3);
    }

    #[test]
    fn mac_is_scale_and_phase_invariant() {
        let a = [faer::c64::new(1.0, 0.0), faer::c64::new(2.0, 0.0)];
        let rot = faer::c64::new(0.6, 0.8) * faer::c64::new(3.0, 0.0);
        let b = [a[0] * rot, a[1] * rot];
        assert!((mac_complex(&a, &b) - 1.0).abs() < 1e-12);
        assert!(mac_real(&[1.0, 0.0], &[0.0, 1.0]).abs() < 1e-15);
        assert!((mac_real(&[1.0, 1.0], &[1.0, 0.0]) - 0.5).abs() < 1e-15);
    }
}

/// End-to-end accuracy on SYNTHETIC ambient data (issue 4, item 6): the
/// generator's modal parameters are the truth.
#[cfg(test)]
mod accuracy {
    use super::synthetic::{self, SynthMode};
    use super::*;

    fn layout() -> (Vec<String>, Vec<(f64, f64)>) {
        let l = crate::campaign::reference_layout(9.7);
        (
            l.iter().map(|s| s.id.clone()).collect(),
            l.iter().map(|s| (s.x_m, s.y_m)).collect(),
        )
    }

    /// The paper's block rows (20) with a lower highest order.
    fn cfg(max_order: usize) -> OmaConfig {
        OmaConfig {
            ssi: SsiConfig {
                max_order: Some(max_order),
                ..SsiConfig::paper()
            },
            ..Default::default()
        }
    }

    fn run(modes: &[SynthMode], minutes: f64, seed: u64, cfg: &OmaConfig) -> OmaResult {
        let (ids, _) = layout();
        let n = (minutes * 60.0 * 80.0) as usize;
        let d = synthetic::ambient(modes, 80.0, n, 0.08, seed);
        let rec = Record::from_interleaved(80.0, ids, &d).unwrap();
        run_oma(&rec, cfg).unwrap()
    }

    /// Each true mode exactly once, nothing else, within the limits.
    fn assert_modes(found: &[Mode], truth: &[SynthMode], f_rel: f64, z_abs: f64, mac_min: f64) {
        assert_eq!(found.len(), truth.len(), "{found:#?}");
        // Each found mode belongs to the true mode nearest in frequency.
        let nearest = |m: &Mode| {
            (0..truth.len())
                .min_by(|&a, &b| {
                    let da = (m.frequency_hz - truth[a].frequency_hz).abs();
                    let db = (m.frequency_hz - truth[b].frequency_hz).abs();
                    da.total_cmp(&db)
                })
                .unwrap()
        };
        for (k, t) in truth.iter().enumerate() {
            let near: Vec<&Mode> = found.iter().filter(|m| nearest(m) == k).collect();
            assert_eq!(near.len(), 1, "mode {} Hz: {found:#?}", t.frequency_hz);
            let m = near[0];
            let df = (m.frequency_hz - t.frequency_hz).abs() / t.frequency_hz;
            let dz = (m.damping_ratio - t.damping_ratio).abs();
            let mac = mac_real(&t.shape, &m.shape.values());
            assert!(
                df <= f_rel,
                "{} Hz: frequency {} ({df})",
                t.frequency_hz,
                m.frequency_hz
            );
            assert!(
                dz <= z_abs,
                "{} Hz: damping {} vs {}",
                t.frequency_hz,
                m.damping_ratio,
                t.damping_ratio
            );
            assert!(mac >= mac_min, "{} Hz: MAC {mac}", t.frequency_hz);
            assert!(m.frequency_std_hz > 0.0 && m.damping_std > 0.0);
        }
    }

    /// The base setting and its cross-checks on 1, 2 and 3 threads: the
    /// same result to the last bit (its JSON, every pole included).
    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        let (ids, pos) = layout();
        let truth = synthetic::paper_modes(&pos, 9.7);
        let d = synthetic::ambient(&truth, 80.0, 3 * 60 * 80, 0.08, 7);
        let rec = Record::from_interleaved(80.0, ids, &d).unwrap();
        let c = cfg(60);
        let one = run_oma_on(&rec, &c, 1).unwrap();
        assert_eq!(
            one.cross_check_settings.len(),
            2,
            "{:?}",
            one.cross_check_settings
        );
        assert!(!one.modes.is_empty());
        let want = serde_json::to_string(&one).unwrap();
        for threads in [2, 3] {
            let got = serde_json::to_string(&run_oma_on(&rec, &c, threads).unwrap()).unwrap();
            assert!(got == want, "{threads} threads changed the result");
        }
    }

    #[test]
    fn paper_modes_10_minutes() {
        let (_, pos) = layout();
        let truth = synthetic::paper_modes(&pos, 9.7);
        let r = run(&truth, 10.0, 1, &cfg(80));
        assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
        // Stationary ambient data holds no clean free decay: no cross-check,
        // so no damping warning from a random burst fitted as a decay.
        for m in &r.modes {
            let rel = m.reliability.as_ref().expect("reported modes carry it");
            assert!(rel.free_decay.is_none(), "{} Hz: {rel:?}", m.frequency_hz);
            assert!(rel.warnings.iter().all(|w| w.code != "damping_disagrees"));
        }
    }

    #[test]
    fn other_campaign_with_the_same_defaults() {
        // Nothing about the reference bridge is baked in: other frequencies
        // and damping, the same settings.
        let (_, pos) = layout();
        let truth = synthetic::other_modes(&pos, 9.7);
        let r = run(&truth, 10.0, 2, &cfg(80));
        assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
    }

    #[test]
    #[ignore = "full paper case, order 160; also in benches/oma.rs"]
    fn paper_and_other_modes_full_order_160() {
        let (_, pos) = layout();
        for (truth, seed) in [
            (synthetic::paper_modes(&pos, 9.7), 1),
            (synthetic::other_modes(&pos, 9.7), 2),
        ] {
            let r = run(&truth, 10.0, seed, &cfg(160));
            assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
        }
    }

    #[test]
    fn window_with_a_gap_analyses_two_segments() {
        // Blocks of 0.5 s; 40 s missing after 4 minutes. The window must hold
        // two segments and the modes come out as from gap-free data.
        let (ids, pos) = layout();
        let truth = synthetic::paper_modes(&pos, 9.7);
        let wcfg = WindowConfig {
            length_s: 600.0,
            update_interval_s: 60.0,
            min_length_s: 120.0,
        };
        let mut w = OmaWindow::new(wcfg, 80.0, ids).unwrap();
        let block = 40 * 18;
        let mut t_ns = 1_700_000_000_000_000_000u64;
        for (seg, seed) in [(0, 10u64), (1, 11)] {
            let d = synthetic::ambient(&truth, 80.0, 4 * 60 * 80, 0.08, seed);
            for (k, chunk) in d.chunks(block).enumerate() {
                let out = w.push(t_ns, chunk).unwrap();
                assert_eq!(
                    out == PushOutcome::NewSegment,
                    k == 0,
                    "segment {seg} block {k}"
                );
                t_ns += 500_000_000;
            }
            t_ns += 40_000_000_000;
        }
        assert_eq!(w.n_segments(), 2);
        assert!((w.covered_s() - 480.0).abs() < 1e-9);
        let r = w.update(t_ns, &cfg(80)).unwrap().expect("due");
        assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
        assert!(
            w.update(t_ns + 1, &cfg(80)).unwrap().is_none(),
            "not due again at once"
        );
    }

    #[test]
    fn reference_channel_subset() {
        // Six references on the outer lines (they see all three modes).
        let (_, pos) = layout();
        let truth = synthetic::paper_modes(&pos, 9.7);
        let mut c = cfg(80);
        c.ssi.reference_channels = Some(vec![0, 2, 6, 8, 12, 14]);
        let r = run(&truth, 10.0, 3, &c);
        assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
    }

    #[test]
    fn close_and_weakly_excited_modes_are_each_found_once() {
        // 7.66 and 7.95 Hz (4 % apart, orthogonal shapes), the second at a
        // fifth of the others' amplitude, 10 % measurement noise.
        let (ids, pos) = layout();
        let mut truth =
            synthetic::bridge_modes(&pos, 9.7, [7.66, 7.95, 15.01], [0.014, 0.013, 0.01]);
        truth[1].amplitude = 0.2;
        let d = synthetic::ambient(&truth, 80.0, 10 * 60 * 80, 0.10, 5);
        let rec = Record::from_interleaved(80.0, ids, &d).unwrap();
        let r = run_oma(&rec, &cfg(80)).unwrap();
        assert_modes(&r.modes, &truth, 0.005, 0.003, 0.95);
    }

    #[test]
    fn json_has_the_fields_the_cli_promises() {
        let (_, pos) = layout();
        let truth = synthetic::other_modes(&pos, 9.7);
        let r = run(&truth, 3.0, 4, &cfg(40));
        let v = serde_json::to_value(&r).unwrap();
        let m = &v["modes"][0];
        for key in [
            "frequency_hz",
            "damping_ratio",
            "frequency_std_hz",
            "damping_std",
        ] {
            assert!(m[key].is_f64(), "{key}: {m}");
        }
        assert!(m["shape"]["A11"].is_f64());
        assert_eq!(m["shape"].as_object().unwrap().len(), 18);
        let order_poles = &v["stabilization"]["poles"][5];
        assert!(order_poles[0]["stable"].is_boolean());
        assert_eq!(v["stabilization"]["orders"][5], 12);
        // The stable poles of the diagram contain every selected mode.
        assert!(r.stabilization.n_stable() >= r.modes.iter().map(|m| m.n_poles).sum::<usize>());
    }
}
