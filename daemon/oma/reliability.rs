//! What makes a selected mode worth reporting, and what a record can carry.
//! The rules `run_oma` applies after SSI and clustering, each with its reason:
//!
//! **Record** ([`record_checks`], before any identification; T = seconds of
//! data, all segments):
//! - *insufficient*, nothing identified: fewer Hankel columns than rows
//!   (`too_short`: the past-past Gram block cannot be factored); no mode of
//!   the band could hold [`MIN_MODE_CYCLES`] cycles (T f_hi < 20,
//!   `too_short`); the band is narrower than the record's resolution 1 / T
//!   (`band_below_resolution`: two modes inside it cannot be told apart and
//!   one found there may be any of them);
//! - *limited*, reported with a warning: fewer than [`MIN_MODE_CYCLES`]
//!   cycles of the lowest frequency of interest (`few_cycles`); fewer than
//!   `COLUMNS_PER_ROW` Hankel columns per row (`few_columns`); block rows
//!   spanning less than one period of the lowest frequency of interest
//!   (`short_lag_span`).
//!
//! **Mode** (after selection):
//! - *consistency across settings* ([`variants`]): the analysis is repeated
//!   with 1.5 x the block rows (or 2/3 x when the record is too short for
//!   more) and with 0.6 x the highest order; a mode is reported only if every
//!   one of these settings finds it too (a mode within the clustering cutoff,
//!   `|df| / f + (1 - MAC)`). Physical poles do not depend on how many lags
//!   or states the model has; noise modes, which fit whatever room the model
//!   leaves, do. A mode that one setting loses is `not_in_all_settings`;
//! - *cycles*: a mode with fewer than [`MIN_MODE_CYCLES`] cycles in the
//!   record is `few_cycles`: the past and future rows span 4 periods of the
//!   lowest frequency, so 20 cycles are 5 non-overlapping Hankel spans, the
//!   fewest for averaged correlations to mean anything;
//! - *damping*: where the record holds a clean free decay of the mode (an
//!   impact), its damping is also fitted from the decay ([`super::free_decay`]
//!   on the mode's largest channel, band-passed around it; clean = waveform
//!   and envelope fits both at R^2 >= [`FREE_DECAY_MIN_R2`], over at least
//!   [`FREE_DECAY_MIN_CYCLES`] cycles, their dampings within
//!   [`DAMPING_AGREEMENT`]; ambient records have none) and a difference
//!   from SSI larger than [`DAMPING_AGREEMENT`] is a warning
//!   (`damping_disagrees`); a damping spread across the cluster above half
//!   its value is `damping_scatter`.
//!
//! Rejected candidates are listed with their reason, never among the modes.

use super::decay::{free_decay, FreeDecayConfig};
use super::ssi::{hankel_columns, AutoSsi, SsiSettings, COLUMNS_PER_ROW};
use super::{mac_real, Mode, Record, SsiConfig};
use serde::{Deserialize, Serialize};

/// Fewest cycles of a mode in the record for it to be reported.
pub const MIN_MODE_CYCLES: f64 = 20.0;
/// Relative difference of SSI and free-decay damping that is reported.
pub const DAMPING_AGREEMENT: f64 = 0.3;
/// A free-decay fit is used as a cross-check from this R^2 on (waveform and
/// envelope), over at least this many cycles.
pub const FREE_DECAY_MIN_R2: f64 = 0.9;
/// Measured: on the bundled 10-minute ambient campaign a random burst of
/// mode 1 fits as a 10-cycle "decay" at R^2 0.97 (3 % damping for a true
/// 1.4 %); the hammer hits of benches/short-records give 19-43 cycles.
pub const FREE_DECAY_MIN_CYCLES: usize = 15;
/// Factor of the block rows of the second setting, and its fallback.
pub const ROWS_UP: f64 = 1.5;
pub const ROWS_DOWN: f64 = 2.0 / 3.0;
/// Factor of the highest order of the third setting.
pub const ORDER_DOWN: f64 = 0.6;

/// One finding about a record or a mode: a stable `code` and a sentence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warning {
    pub code: String,
    pub message: String,
}

impl Warning {
    pub fn new(code: &str, message: impl Into<String>) -> Warning {
        Warning {
            code: code.into(),
            message: message.into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Nothing to warn about.
    #[default]
    Ok,
    /// Modes reported, with the record's limits stated in `warnings`.
    Limited,
    /// The record cannot carry an identification: no modes.
    Insufficient,
}

/// The record's verdict and what it rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RecordReliability {
    pub verdict: Verdict,
    pub warnings: Vec<Warning>,
    /// Seconds of data and the lowest frequency of interest the checks used.
    pub seconds: f64,
    pub lowest_hz: f64,
}

/// A mode's free-decay cross-check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecayCheck {
    pub channel: String,
    pub frequency_hz: f64,
    /// From the waveform fit.
    pub damping_ratio: f64,
    pub r_squared: f64,
    /// From the peak envelope alone, on the same stretch.
    pub envelope_damping_ratio: f64,
    pub envelope_r_squared: f64,
    pub n_cycles: usize,
}

/// Per reported mode: how well the record supports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ModeReliability {
    /// Cycles of the mode in the record (f T).
    pub cycles: f64,
    /// Settings (of `settings_tried`) that found the mode.
    pub settings_found: usize,
    pub settings_tried: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_decay: Option<DecayCheck>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<Warning>,
}

/// A selected cluster that is not reported, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rejected {
    pub frequency_hz: f64,
    pub damping_ratio: f64,
    pub code: String,
    pub message: String,
}

/// Record-level checks with the settings `auto` resolved for it.
pub fn record_checks(record: &Record, cfg: &SsiConfig, auto: &AutoSsi) -> RecordReliability {
    let fs = record.sample_rate_hz();
    let seconds = record.n_samples() as f64 / fs;
    let mut rel = RecordReliability {
        verdict: Verdict::Ok,
        warnings: Vec::new(),
        seconds,
        lowest_hz: auto.lowest_hz,
    };
    let l = record.channels().len();
    let r = cfg.reference_channels.as_ref().map_or(l, |v| v.len());
    let s = &auto.settings;
    let rows = s.block_rows * (l + r);
    let columns = auto.columns;
    let f_hi = cfg.freq_max_hz.min(fs / 2.0);
    let mut insufficient = |w: Warning| {
        rel.warnings.push(w);
        rel.verdict = Verdict::Insufficient;
    };
    if columns < rows.max(2 * s.block_rows + 1) {
        insufficient(Warning::new(
            "too_short",
            format!(
                "{seconds:.2} s ({} samples) give {columns} Hankel columns with {} block rows; \
                 at least {rows} are needed: no identification",
                record.n_samples(),
                s.block_rows
            ),
        ));
    }
    if seconds * f_hi < MIN_MODE_CYCLES {
        insufficient(Warning::new(
            "too_short",
            format!(
                "{seconds:.2} s hold {:.1} cycles at the band's top ({f_hi:.2} Hz); a mode needs \
                 {MIN_MODE_CYCLES} cycles: no mode of the band can be identified",
                seconds * f_hi
            ),
        ));
    }
    let width = f_hi - cfg.freq_min_hz;
    if seconds > 0.0 && width < 1.0 / seconds {
        insufficient(Warning::new(
            "band_below_resolution",
            format!(
                "the band {:.3}-{f_hi:.3} Hz is narrower than the record's resolution \
                 1/T = {:.3} Hz: modes inside it cannot be told apart",
                cfg.freq_min_hz,
                1.0 / seconds
            ),
        ));
    }
    if rel.verdict == Verdict::Insufficient {
        return rel;
    }
    let mut limited = |w: Warning| {
        rel.warnings.push(w);
        rel.verdict = Verdict::Limited;
    };
    let cycles = seconds * auto.lowest_hz;
    if cycles < MIN_MODE_CYCLES {
        limited(Warning::new(
            "few_cycles",
            format!(
                "{seconds:.2} s hold {cycles:.1} cycles of the lowest frequency of interest \
                 ({:.2} Hz); modes with fewer than {MIN_MODE_CYCLES} cycles are not reported",
                auto.lowest_hz
            ),
        ));
    }
    if columns < COLUMNS_PER_ROW * rows {
        limited(Warning::new(
            "few_columns",
            format!(
                "{columns} Hankel columns for {rows} rows ({} block rows); {COLUMNS_PER_ROW} \
                 per row are wanted: correlations are averaged over little data",
                s.block_rows
            ),
        ));
    }
    if auto.lag_periods < 1.0 {
        limited(Warning::new(
            "short_lag_span",
            format!(
                "{} block rows at {fs:.2} Hz span {:.2} periods of {:.2} Hz{}; modes near the \
                 band's low edge are uncertain",
                s.block_rows,
                auto.lag_periods,
                auto.lowest_hz,
                if auto.shortened {
                    " (lowered to fit the record)"
                } else {
                    ""
                }
            ),
        ));
    }
    rel
}

/// The other settings every reported mode must also be found with (module
/// doc): more (or, for a short record, fewer) block rows with the same
/// highest order, and the same block rows with a lower highest order.
pub fn variants(
    base: &SsiSettings,
    n_channels: usize,
    n_refs: usize,
    segment_samples: &[usize],
) -> Vec<SsiSettings> {
    let (l, r) = (n_channels, n_refs);
    let i = base.block_rows;
    let limit = |i: usize| (i.saturating_sub(1) * l).min(i * r);
    let grid = |n: usize| {
        let step = base.order_step.max(1);
        if n < base.min_order {
            base.min_order
        } else {
            base.min_order + (n - base.min_order) / step * step
        }
    };
    let fits = |i: usize| hankel_columns(segment_samples, i) >= (i * (l + r)).max(2 * i + 1);
    let mut out = Vec::new();
    let up = ((i as f64 * ROWS_UP).round() as usize).max(i + 1);
    if fits(up) {
        out.push(SsiSettings {
            block_rows: up,
            ..*base
        });
    } else {
        let down = ((i as f64 * ROWS_DOWN).round() as usize).clamp(2, i.saturating_sub(1).max(2));
        let n = grid(base.max_order.min(limit(down)));
        if down < i && n >= base.min_order && fits(down) {
            out.push(SsiSettings {
                block_rows: down,
                max_order: n,
                ..*base
            });
        }
    }
    let n = grid((base.max_order as f64 * ORDER_DOWN).round() as usize);
    if n >= base.min_order && n < base.max_order {
        out.push(SsiSettings {
            max_order: n,
            ..*base
        });
    }
    out
}

/// Distance the clustering uses, on the reported (real) shapes.
pub fn mode_distance(a: &Mode, b: &Mode) -> f64 {
    (a.frequency_hz - b.frequency_hz).abs() / a.frequency_hz.max(b.frequency_hz)
        + (1.0 - mac_real(&a.shape.values(), &b.shape.values()))
}

/// Whether `m` is among `others` within `cutoff`.
pub fn found_in(m: &Mode, others: &[Mode], cutoff: f64) -> bool {
    others.iter().any(|o| mode_distance(m, o) <= cutoff)
}

/// Free-decay fit of `m` on the record: the channel with the largest shape
/// component, band-passed +-`rel_band` around the mode, on each segment;
/// the best fit that passes the acceptance tests.
pub fn decay_check(record: &Record, m: &Mode, rel_band: f64) -> Option<DecayCheck> {
    let fs = record.sample_rate_hz();
    let l = record.channels().len();
    let (c, _) = m
        .shape
        .values()
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    let f = m.frequency_hz;
    let (lo, hi) = (f * (1.0 - rel_band), f * (1.0 + rel_band));
    if hi >= 0.5 * fs || lo <= 0.0 {
        return None;
    }
    let cfg = FreeDecayConfig {
        band_hz: Some((lo, hi)),
        ..FreeDecayConfig::default()
    };
    let mut best: Option<DecayCheck> = None;
    for s in 0..record.n_segments() {
        let seg = record.segment(s)?;
        let n = seg.len() / l;
        let Ok(fit) = free_decay(&seg[c * n..(c + 1) * n], fs, &cfg) else {
            continue;
        };
        // A clean free decay: the waveform and its peak envelope both fit
        // (R^2 >= FREE_DECAY_MIN_R2) over FREE_DECAY_MIN_CYCLES cycles and
        // agree on the damping. Ambient data's random bursts fit one of the
        // two or a few cycles, not both over many.
        let ok = fit.r_squared >= FREE_DECAY_MIN_R2
            && fit.envelope_r_squared >= FREE_DECAY_MIN_R2
            && fit.n_cycles >= FREE_DECAY_MIN_CYCLES
            && (fit.frequency_hz - f).abs() <= 0.02 * f
            && fit.damping_ratio > 0.0
            && (fit.envelope_damping_ratio - fit.damping_ratio).abs()
                <= DAMPING_AGREEMENT * fit.damping_ratio;
        if ok && best.as_ref().is_none_or(|b| fit.r_squared > b.r_squared) {
            best = Some(DecayCheck {
                channel: record.channels()[c].clone(),
                frequency_hz: fit.frequency_hz,
                damping_ratio: fit.damping_ratio,
                r_squared: fit.r_squared,
                envelope_damping_ratio: fit.envelope_damping_ratio,
                envelope_r_squared: fit.envelope_r_squared,
                n_cycles: fit.n_cycles,
            });
        }
    }
    best
}

/// Half the relative distance to the nearest other mode, at most 0.2: the
/// band-pass of the free-decay fit keeps the neighbours out.
pub fn decay_band(modes: &[Mode], k: usize) -> f64 {
    let f = modes[k].frequency_hz;
    modes
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != k)
        .map(|(_, o)| 0.5 * (o.frequency_hz - f).abs() / f)
        .fold(0.2f64, f64::min)
}
