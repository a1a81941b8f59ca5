//! Temperature-compensated modal tracking: a baseline learned over a
//! training period, then a control chart on what temperature does not explain.
//!
//! An FRP deck's frequencies move by per cents a day with temperature (the
//! resin's modulus falls as it warms, the deck stiffens below freezing), so a
//! fixed band around a configured frequency either alarms every afternoon or
//! misses a stiffness loss of a few per cent. Following the Z24 / KW51
//! practice, each mode's frequency is regressed on the *structure's*
//! temperature over a training period, and the residual is watched.
//!
//! - The structure lags the air: its temperature is estimated as a
//!   first-order lag of the air temperature, one filter per candidate time
//!   constant (`LagBank`, exact for air temperature held between readings);
//!   training picks the time constant whose regression fits best.
//! - The model per mode: f = c0 + c1 T_s + c2 min(T_s - T_freeze, 0) (the
//!   last term, stiffening below freezing, only when the training saw at
//!   least `min_frozen` analyses below it).
//! - The chart: relative residual r = (f - f_model) / f_model, clipped at
//!   twice the limit (a gross outlier, a mis-tracked mode, counts no more
//!   than a real shift of twice the limit), smoothed by an EWMA (lambda); the limit is `limit_sigma` times the scatter of that EWMA
//!   over the training period (which holds the overlap of consecutive OMA
//!   windows, so no independence is assumed), at least `min_limit_rel`. An
//!   alert needs `persistence` consecutive analyses beyond the limit (one bad
//!   window does not alarm), fires once, and re-arms only when the EWMA is
//!   back inside `rearm_fraction` of the limit. The shift reported is the
//!   median of the last `RECENT` raw residuals (the clipped EWMA detects, it
//!   does not measure).
//!
//! Pure: analyses and readings in, detections out; the state is serde so the
//! daemon can keep it across restarts.

use serde::{Deserialize, Serialize};

/// A lag filter started at equilibrium with the air is off by up to the
/// structure's real lag at first; its samples count after this many of its
/// time constants (3: 5 % of the start's error left).
pub const SETTLE_TAUS: f64 = 3.0;

/// Residuals the reported shift is the median of.
pub const RECENT: usize = 5;
/// The residual enters the EWMA clipped at this many limits.
pub const CLIP_LIMITS: f64 = 2.0;

/// `[baseline]` settings as the numerics take them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineConfig {
    /// Length of the training period, data time (s).
    pub training_s: f64,
    /// Fewest analyses per mode a baseline is fitted from.
    pub min_training_points: usize,
    /// Candidate time constants of the structure's lag behind the air (s);
    /// 0 = the structure follows the air.
    pub lag_candidates_s: Vec<f64>,
    pub freeze_c: f64,
    /// Analyses below freezing the training needs to fit the freezing term.
    pub min_frozen: usize,
    pub ewma_lambda: f64,
    pub limit_sigma: f64,
    /// Smallest limit on the smoothed relative residual.
    pub min_limit_rel: f64,
    pub persistence: usize,
    pub rearm_fraction: f64,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        BaselineConfig {
            training_s: 7.0 * 86_400.0,
            min_training_points: 30,
            lag_candidates_s: [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0]
                .iter()
                .map(|h| h * 3600.0)
                .collect(),
            freeze_c: 0.0,
            min_frozen: 10,
            ewma_lambda: 0.2,
            limit_sigma: 5.0,
            min_limit_rel: 0.002,
            persistence: 3,
            rearm_fraction: 0.5,
        }
    }
}

/// First-order lags of the air temperature, one per candidate time constant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LagBank {
    taus_s: Vec<f64>,
    state: Vec<f64>,
    /// Time and value of the latest reading (held until the next).
    last: Option<(u64, f64)>,
    /// Time of the reading the filters started from (at equilibrium).
    #[serde(default)]
    first_ns: Option<u64>,
}

impl LagBank {
    pub fn new(taus_s: &[f64]) -> LagBank {
        LagBank {
            taus_s: taus_s.to_vec(),
            // Unused until the first reading (`last`); finite so the state
            // serialises as JSON.
            state: vec![0.0; taus_s.len()],
            last: None,
            first_ns: None,
        }
    }

    /// A reading of the air temperature. The first one starts every filter
    /// at equilibrium, and so does one older than the latest (a clock
    /// stepped back, an older recording replayed): the history it would
    /// have needed is not there.
    pub fn push(&mut self, t_ns: u64, air_c: f64) {
        if !air_c.is_finite() {
            return;
        }
        match self.last {
            Some((t0, _)) if t_ns >= t0 => self.state = self.values_at(t_ns),
            _ => {
                self.state.iter_mut().for_each(|s| *s = air_c);
                self.first_ns = Some(t_ns);
            }
        }
        self.last = Some((t_ns, air_c));
        // A zero time constant follows the air at once.
        for (s, tau) in self.state.iter_mut().zip(&self.taus_s) {
            if *tau <= 0.0 {
                *s = air_c;
            }
        }
    }

    /// Every filter's value at `t_ns` (the latest reading held since it);
    /// NaN before the first reading.
    pub fn values_at(&self, t_ns: u64) -> Vec<f64> {
        let Some((t0, held)) = self.last else {
            return vec![f64::NAN; self.taus_s.len()];
        };
        let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
        self.state
            .iter()
            .zip(&self.taus_s)
            .map(|(s, tau)| {
                if *tau <= 0.0 {
                    held
                } else {
                    held + (s - held) * (-dt / tau).exp()
                }
            })
            .collect()
    }

    pub fn has_reading(&self) -> bool {
        self.last.is_some()
    }

    /// Seconds the filters have run at `t_ns` since they started from
    /// equilibrium (a filter forgets that start after a few time constants).
    pub fn running_s(&self, t_ns: u64) -> f64 {
        self.first_ns
            .map_or(0.0, |f| t_ns.saturating_sub(f) as f64 * 1e-9)
    }

    /// Time of the latest reading.
    pub fn latest_ns(&self) -> Option<u64> {
        self.last.map(|(t, _)| t)
    }

    /// The last air temperature read (degC).
    pub fn latest_c(&self) -> Option<f64> {
        self.last.map(|(_, c)| c)
    }
}

/// One mode's fitted temperature model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeModel {
    /// Index into the lag candidates of the chosen time constant.
    pub lag_index: usize,
    pub lag_s: f64,
    /// c0 + c1 T_s + c2 min(T_s - freeze, 0); c2 = 0 without the freezing term.
    pub coefficients: [f64; 3],
    pub freeze_c: f64,
    /// Scatter of the relative residual over the training (robust std).
    pub residual_sigma: f64,
    /// Limit on the EWMA of the relative residual.
    pub limit_rel: f64,
    pub training_points: usize,
    /// Frequency change per degree at the training's mean temperature, relative.
    pub slope_rel_per_c: f64,
}

impl ModeModel {
    pub fn predict(&self, ts_c: f64) -> f64 {
        let [c0, c1, c2] = self.coefficients;
        c0 + c1 * ts_c + c2 * (ts_c - self.freeze_c).min(0.0)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Sample {
    t_ns: u64,
    /// How long the lag filters had run (s): a candidate's sample is used
    /// only after `SETTLE_TAUS` of its time constants.
    #[serde(default)]
    running_s: f64,
    f_hz: f64,
    /// Structure temperature under each lag candidate.
    ts_c: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Phase {
    Training {
        samples: Vec<Sample>,
    },
    Trained {
        model: ModeModel,
        ewma: f64,
        beyond: usize,
        raised: bool,
        recent: Vec<f64>,
    },
    /// The training ended without a usable fit (no temperature, too few
    /// analyses): the mode stays on the absolute rule.
    Unfitted {
        reason: String,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ModeState {
    key: u64,
    phase: Phase,
}

/// What the chart says about one analysis of one mode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Assessment {
    pub key: u64,
    /// `training`, `compensated` or `uncompensated` (with `reason`).
    pub state: &'static str,
    pub reason: Option<String>,
    pub frequency_hz: f64,
    /// Modelled frequency at the structure's temperature (compensated only).
    pub expected_hz: Option<f64>,
    pub structure_temperature_c: Option<f64>,
    /// (f - expected) / expected.
    pub residual_rel: Option<f64>,
    /// Median of the last `RECENT` residuals: the compensated shift.
    pub shift_rel: Option<f64>,
    /// The chart's statistic (EWMA of the clipped residual).
    pub ewma_rel: Option<f64>,
    pub limit_rel: Option<f64>,
    /// This analysis raises a (compensated) modal shift.
    pub alert: bool,
    /// What compensated it: `temperature` (the regression on the structure's
    /// temperature) or `pca` (output-only, [`super::pca`], when no
    /// temperature is measured).
    pub method: &'static str,
}

impl Assessment {
    /// Mode `key` at `f_hz`, still training (the start every method fills in).
    pub fn training(key: u64, f_hz: f64, method: &'static str) -> Assessment {
        Assessment {
            key,
            state: "training",
            reason: None,
            frequency_hz: f_hz,
            expected_hz: None,
            structure_temperature_c: None,
            residual_rel: None,
            shift_rel: None,
            ewma_rel: None,
            limit_rel: None,
            alert: false,
            method,
        }
    }
}

/// Baselines of every mode, their shared lag filters and the training window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Baseline {
    cfg: BaselineConfig,
    /// Which training this is (`[baseline] epoch`): a baseline of another
    /// epoch is discarded, which is how an operator resets it.
    #[serde(default)]
    epoch: u64,
    lags: LagBank,
    /// Data time of the first analysis: the training window starts here.
    start_ns: Option<u64>,
    modes: Vec<ModeState>,
    /// The output-only fallback for modes without a temperature model.
    #[serde(default)]
    output_only: super::pca::OutputOnly,
}

impl Baseline {
    pub fn new(cfg: BaselineConfig) -> Baseline {
        let lags = LagBank::new(&cfg.lag_candidates_s);
        Baseline {
            cfg,
            epoch: 0,
            lags,
            start_ns: None,
            modes: Vec::new(),
            output_only: Default::default(),
        }
    }

    /// A new baseline of training `epoch`.
    pub fn with_epoch(cfg: BaselineConfig, epoch: u64) -> Baseline {
        Baseline {
            epoch,
            ..Baseline::new(cfg)
        }
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn config(&self) -> &BaselineConfig {
        &self.cfg
    }

    /// New chart settings (a reload) keep what was learned; a new training
    /// length applies to modes still training.
    pub fn set_config(&mut self, cfg: BaselineConfig) {
        if cfg.lag_candidates_s != self.cfg.lag_candidates_s {
            *self = Baseline::with_epoch(cfg, self.epoch);
            return;
        }
        self.cfg = cfg;
    }

    /// When the training window started (data time).
    pub fn training_started_ns(&self) -> Option<u64> {
        self.start_ns
    }

    /// The last air temperature the baseline was given (degC).
    pub fn last_air_c(&self) -> Option<f64> {
        self.lags.latest_c()
    }

    /// An air-temperature reading.
    pub fn temperature(&mut self, t_ns: u64, air_c: f64) {
        self.lags.push(t_ns, air_c);
    }

    /// The fitted model of mode `key`, once trained.
    pub fn model(&self, key: u64) -> Option<&ModeModel> {
        self.modes
            .iter()
            .find(|m| m.key == key)
            .and_then(|m| match &m.phase {
                Phase::Trained { model, .. } => Some(model),
                _ => None,
            })
    }

    /// Whether mode `key` is still training.
    pub fn training(&self, key: u64) -> bool {
        self.modes
            .iter()
            .find(|m| m.key == key)
            .is_none_or(|m| matches!(m.phase, Phase::Training { .. }))
    }

    /// One analysis's frequencies of the configured modes (`(key, Hz)`) into
    /// the output-only fallback ([`super::pca`]); its assessments, which the
    /// caller uses for a mode whose temperature model could not be fitted.
    pub fn output_only(&mut self, t_ns: u64, freqs: &[(u64, f64)]) -> Vec<Assessment> {
        let cfg = self.cfg.clone();
        self.output_only.analysis(t_ns, freqs, &cfg)
    }

    /// The output-only model, once trained.
    pub fn output_only_model(&self) -> Option<&super::pca::PcaModel> {
        self.output_only.model()
    }

    /// A new frequency estimate of mode `key` at data time `t_ns`.
    pub fn assess(&mut self, key: u64, t_ns: u64, f_hz: f64) -> Assessment {
        let start = *self.start_ns.get_or_insert(t_ns);
        let ts = self.lags.values_at(t_ns);
        let cfg = self.cfg.clone();
        let idx = match self.modes.iter().position(|m| m.key == key) {
            Some(i) => i,
            None => {
                self.modes.push(ModeState {
                    key,
                    phase: Phase::Training {
                        samples: Vec::new(),
                    },
                });
                self.modes.len() - 1
            }
        };
        let mode = &mut self.modes[idx];
        let mut out = Assessment::training(key, f_hz, "temperature");
        if let Phase::Training { samples } = &mut mode.phase {
            if f_hz.is_finite() && ts.iter().all(|v| v.is_finite()) {
                samples.push(Sample {
                    t_ns,
                    running_s: self.lags.running_s(t_ns),
                    f_hz,
                    ts_c: ts.clone(),
                });
            }
            let elapsed = t_ns.saturating_sub(start) as f64 * 1e-9;
            if elapsed < cfg.training_s {
                return out;
            }
            mode.phase = match fit(samples, &cfg) {
                Ok(model) => Phase::Trained {
                    model,
                    ewma: 0.0,
                    beyond: 0,
                    raised: false,
                    recent: Vec::new(),
                },
                Err(reason) => Phase::Unfitted { reason },
            };
        }
        match &mut mode.phase {
            Phase::Training { .. } => out,
            Phase::Unfitted { reason } => {
                out.state = "uncompensated";
                out.reason = Some(reason.clone());
                out
            }
            Phase::Trained {
                model,
                ewma,
                beyond,
                raised,
                recent,
            } => {
                out.state = "compensated";
                let t = ts.get(model.lag_index).copied().unwrap_or(f64::NAN);
                if !t.is_finite() || !f_hz.is_finite() {
                    out.state = "uncompensated";
                    out.reason = Some("no temperature reading yet".into());
                    return out;
                }
                let expected = model.predict(t);
                let r = (f_hz - expected) / expected;
                out.alert = chart_step(
                    ChartState {
                        ewma: &mut *ewma,
                        beyond: &mut *beyond,
                        raised: &mut *raised,
                        recent: &mut *recent,
                    },
                    r,
                    model.limit_rel,
                    &cfg,
                );
                out.expected_hz = Some(expected);
                out.structure_temperature_c = Some(t);
                out.residual_rel = Some(r);
                out.shift_rel = Some(median(recent.clone()));
                out.ewma_rel = Some(*ewma);
                out.limit_rel = Some(model.limit_rel);
                out
            }
        }
    }
}

/// Least squares of the model on the training samples for every lag
/// candidate; the best candidate, its scatter and the chart limit.
fn fit(samples: &[Sample], cfg: &BaselineConfig) -> Result<ModeModel, String> {
    if samples.len() < cfg.min_training_points.max(4) {
        return Err(format!(
            "{} analyses with a temperature reading in the training period, {} needed",
            samples.len(),
            cfg.min_training_points.max(4)
        ));
    }
    let need = cfg.min_training_points.max(4);
    let settled = |k: usize| -> Vec<Sample> {
        samples
            .iter()
            .filter(|s| s.running_s >= SETTLE_TAUS * cfg.lag_candidates_s[k])
            .cloned()
            .collect()
    };
    let mut best: Option<(f64, usize, [f64; 3])> = None;
    for k in 0..cfg.lag_candidates_s.len() {
        let used = settled(k);
        if used.len() < need {
            continue;
        }
        let frozen = used.iter().filter(|s| s.ts_c[k] < cfg.freeze_c).count();
        let with_freeze = frozen >= cfg.min_frozen;
        let Some(c) = least_squares(&used, k, cfg.freeze_c, with_freeze) else {
            continue;
        };
        let mse: f64 = used
            .iter()
            .map(|s| (s.f_hz - model_value(&c, s.ts_c[k], cfg.freeze_c)).powi(2))
            .sum::<f64>()
            / used.len() as f64;
        if best.as_ref().is_none_or(|b| mse < b.0) {
            best = Some((mse, k, c));
        }
    }
    let (_, k, c) = best.ok_or(
        "the temperature did not vary over the training period, or too few analyses after the lag filters settled",
    )?;
    let samples = &settled(k)[..];
    let residuals: Vec<f64> = samples
        .iter()
        .map(|s| {
            let e = model_value(&c, s.ts_c[k], cfg.freeze_c);
            (s.f_hz - e) / e
        })
        .collect();
    let sigma = robust_std(&residuals);
    let limit = chart_limit(&residuals, cfg);
    let mean_t = samples.iter().map(|s| s.ts_c[k]).sum::<f64>() / samples.len() as f64;
    let f_mean = model_value(&c, mean_t, cfg.freeze_c);
    Ok(ModeModel {
        lag_index: k,
        lag_s: cfg.lag_candidates_s[k],
        coefficients: c,
        freeze_c: cfg.freeze_c,
        residual_sigma: sigma,
        limit_rel: limit,
        training_points: samples.len(),
        slope_rel_per_c: c[1] / f_mean,
    })
}

/// The chart's limit from the training residuals (in time order): the
/// scatter of their EWMA, so serial correlation (overlapping OMA windows) is
/// in the limit, times `limit_sigma`, at least `min_limit_rel`.
pub(super) fn chart_limit(residuals: &[f64], cfg: &BaselineConfig) -> f64 {
    let mut z = 0.0;
    let mut zs = Vec::with_capacity(residuals.len());
    for r in residuals {
        z = cfg.ewma_lambda * r + (1.0 - cfg.ewma_lambda) * z;
        zs.push(z);
    }
    // The first values carry the EWMA's start from zero.
    let settle = ((3.0 / cfg.ewma_lambda.max(1e-3)).ceil() as usize).min(zs.len() / 2);
    (cfg.limit_sigma * robust_std(&zs[settle..])).max(cfg.min_limit_rel)
}

/// A chart's running state (borrowed from wherever it is kept).
pub(super) struct ChartState<'a> {
    pub ewma: &'a mut f64,
    pub beyond: &'a mut usize,
    pub raised: &'a mut bool,
    pub recent: &'a mut Vec<f64>,
}

/// One residual `r` into the chart: the clipped EWMA, the persistence count,
/// one alert per change (true when this analysis raises it), re-armed inside
/// `rearm_fraction` of the limit; `recent` keeps the last `RECENT` residuals.
pub(super) fn chart_step(c: ChartState, r: f64, limit: f64, cfg: &BaselineConfig) -> bool {
    let clip = CLIP_LIMITS * limit;
    *c.ewma = cfg.ewma_lambda * r.clamp(-clip, clip) + (1.0 - cfg.ewma_lambda) * *c.ewma;
    if c.recent.len() == RECENT {
        c.recent.remove(0);
    }
    c.recent.push(r);
    if c.ewma.abs() > limit {
        *c.beyond += 1;
    } else {
        *c.beyond = 0;
    }
    if !*c.raised && *c.beyond >= cfg.persistence.max(1) {
        *c.raised = true;
        true
    } else {
        if *c.raised && c.ewma.abs() < cfg.rearm_fraction * limit {
            *c.raised = false;
        }
        false
    }
}

fn model_value(c: &[f64; 3], t: f64, freeze: f64) -> f64 {
    c[0] + c[1] * t + c[2] * (t - freeze).min(0.0)
}

/// Normal equations of f on [1, T_s, min(T_s - freeze, 0)] (the last column
/// only `with_freeze`), centred for conditioning; `None` when the
/// temperatures do not vary (singular).
fn least_squares(samples: &[Sample], k: usize, freeze: f64, with_freeze: bool) -> Option<[f64; 3]> {
    let n = samples.len() as f64;
    let cols = |s: &Sample| [s.ts_c[k], (s.ts_c[k] - freeze).min(0.0)];
    let m = if with_freeze { 2 } else { 1 };
    let mean_x: Vec<f64> = (0..m)
        .map(|j| samples.iter().map(|s| cols(s)[j]).sum::<f64>() / n)
        .collect();
    let mean_f = samples.iter().map(|s| s.f_hz).sum::<f64>() / n;
    let mut a = [[0.0f64; 2]; 2];
    let mut b = [0.0f64; 2];
    for s in samples {
        let x = cols(s);
        for i in 0..m {
            let xi = x[i] - mean_x[i];
            b[i] += xi * (s.f_hz - mean_f);
            for j in 0..m {
                a[i][j] += xi * (x[j] - mean_x[j]);
            }
        }
    }
    let slope = if m == 1 {
        if a[0][0] <= 1e-9 * n {
            return None;
        }
        [b[0] / a[0][0], 0.0]
    } else {
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if det.abs() <= 1e-12 * (a[0][0] * a[1][1]).abs().max(1e-300) || a[0][0] <= 1e-9 * n {
            return None;
        }
        [
            (b[0] * a[1][1] - b[1] * a[0][1]) / det,
            (a[0][0] * b[1] - a[1][0] * b[0]) / det,
        ]
    };
    let c0 = mean_f - slope[0] * mean_x[0] - if m == 2 { slope[1] * mean_x[1] } else { 0.0 };
    Some([c0, slope[0], slope[1]])
}

/// 1.4826 x the median absolute deviation: the std of the bulk, not of the
/// outliers a bad window makes.
pub(super) fn robust_std(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let med = median(x.to_vec());
    1.4826 * median(x.iter().map(|v| (v - med).abs()).collect())
}

pub(super) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const H: u64 = 3_600_000_000_000;
    const MIN: u64 = 60_000_000_000;

    /// SYNTHETIC: air temperature 10 +- 8 degC daily, a structure lagging it by
    /// `tau_h`, f = 7.66 (1 - 0.0025 (T_s - 10)) with `noise` relative scatter,
    /// a stiffness factor from `change_at`. One analysis and one reading per minute.
    fn run(
        b: &mut Baseline,
        hours: u64,
        tau_h: f64,
        noise: f64,
        change: Option<(u64, f64)>,
        seed: u64,
    ) -> Vec<(u64, Assessment)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise).unwrap();
        let mut ts = 10.0 - 8.0;
        let mut out = Vec::new();
        for m in 0..hours * 60 {
            let t = m * MIN;
            let th = t as f64 / H as f64;
            let air = 10.0 + 8.0 * (2.0 * std::f64::consts::PI * th / 24.0).sin();
            if m == 0 {
                ts = air;
            }
            let a = (-60.0 / (tau_h * 3600.0)).exp();
            ts = air + (ts - air) * a;
            b.temperature(t, air);
            let mut f = 7.66 * (1.0 - 0.0025 * (ts - 10.0));
            if let Some((at, k)) = change {
                if t >= at {
                    f *= k.sqrt();
                }
            }
            f *= 1.0 + n.sample(&mut rng);
            out.push((t, b.assess(0, t, f)));
        }
        out
    }

    fn cfg(training_h: f64) -> BaselineConfig {
        BaselineConfig {
            training_s: training_h * 3600.0,
            ..BaselineConfig::default()
        }
    }

    #[test]
    fn a_lag_filter_of_a_sine_has_the_closed_form_gain_and_phase() {
        // First-order lag of sin(w t): gain 1/sqrt(1 + (w tau)^2), lag atan(w tau).
        let tau = 3.0 * 3600.0;
        let w = 2.0 * std::f64::consts::PI / 86_400.0;
        let mut bank = LagBank::new(&[0.0, tau]);
        let mut peak = (0.0f64, 0u64);
        for m in 0..(6 * 24 * 60) {
            let t = m * MIN;
            bank.push(t, (w * t as f64 * 1e-9).sin());
            let v = bank.values_at(t)[1];
            if m > 4 * 24 * 60 && v > peak.0 {
                peak = (v, t);
            }
        }
        let gain = 1.0 / (1.0 + (w * tau).powi(2)).sqrt();
        assert!((peak.0 - gain).abs() < 0.01, "gain {} vs {gain}", peak.0);
        // The air peaks at 6 h of each day; the lagged one atan(w tau)/w later.
        let lag_s = (w * tau).atan() / w;
        let t_in_day = (peak.1 as f64 * 1e-9) % 86_400.0;
        assert!(
            (t_in_day - 21_600.0 - lag_s).abs() < 300.0,
            "peak at {t_in_day} s, lag {lag_s} s"
        );
        assert_eq!(bank.values_at(0).len(), 2);
        // A reading from the past restarts the filters there.
        bank.push(MIN, 5.0);
        assert_eq!(bank.values_at(MIN), vec![5.0, 5.0]);
    }

    #[test]
    fn training_learns_the_slope_and_the_lag() {
        let mut b = Baseline::new(cfg(48.0));
        let out = run(&mut b, 50, 3.0, 2e-4, None, 1);
        assert!(out[..48 * 60 - 1]
            .iter()
            .all(|(_, a)| a.state == "training"));
        let m = b.model(0).expect("trained after 48 h");
        assert!(
            (m.slope_rel_per_c + 0.0025).abs() < 2e-4,
            "slope {}",
            m.slope_rel_per_c
        );
        assert!(
            (m.lag_s - 3.0 * 3600.0).abs() < 0.6 * 3600.0,
            "lag {} h",
            m.lag_s / 3600.0
        );
        assert!(m.residual_sigma < 4e-4, "{}", m.residual_sigma);
        assert!(out.iter().all(|(_, a)| !a.alert), "no change, no alert");
    }

    #[test]
    fn a_stiffness_loss_alerts_once_and_the_temperature_swing_does_not() {
        // 48 h training, a 3 % stiffness loss (-1.5 % frequency) at 60 h,
        // against a daily swing of +-8 degC, i.e. +-2 % of frequency.
        let mut b = Baseline::new(cfg(48.0));
        let out = run(&mut b, 72, 3.0, 3e-4, Some((60 * H, 0.97)), 2);
        let alerts: Vec<&(u64, Assessment)> = out.iter().filter(|(_, a)| a.alert).collect();
        assert_eq!(alerts.len(), 1, "{alerts:?}");
        let (t, a) = alerts[0];
        assert!(
            *t >= 60 * H && *t <= 60 * H + 15 * MIN,
            "at {} h",
            *t as f64 / H as f64
        );
        // Without compensation the swing alone is 4 % peak to peak.
        let shift = out.last().unwrap().1.shift_rel.unwrap();
        assert!(
            (shift - (0.97f64.sqrt() - 1.0)).abs() < 0.002,
            "shift {shift}"
        );
        assert_eq!(a.state, "compensated");
        assert!(a.limit_rel.unwrap() < 0.005);
    }

    #[test]
    fn one_bad_window_does_not_alarm() {
        let mut b = Baseline::new(cfg(24.0));
        run(&mut b, 25, 2.0, 2e-4, None, 3);
        let t = 25 * H;
        // One analysis 5 % off, then back.
        let f = |b: &Baseline, t: u64| {
            let ts = b.lags.values_at(t)[b.model(0).unwrap().lag_index];
            b.model(0).unwrap().predict(ts)
        };
        let e = f(&b, t);
        assert!(!b.assess(0, t, e * 0.95).alert);
        for i in 1..20 {
            let e = f(&b, t + i * MIN);
            assert!(!b.assess(0, t + i * MIN, e).alert, "{i}");
        }
    }

    #[test]
    fn without_temperature_the_mode_stays_uncompensated_and_says_why() {
        let mut b = Baseline::new(BaselineConfig {
            training_s: 3600.0,
            ..BaselineConfig::default()
        });
        let mut last = None;
        for m in 0..120 {
            last = Some(b.assess(4, m * MIN, 7.66));
        }
        let a = last.unwrap();
        assert_eq!(a.state, "uncompensated");
        assert!(a.reason.unwrap().contains("temperature"));
        assert!(!b.training(4));
    }

    #[test]
    fn the_state_survives_serialisation() {
        let mut b = Baseline::new(cfg(24.0));
        run(&mut b, 26, 2.0, 2e-4, None, 4);
        let text = serde_json::to_string(&b).unwrap();
        let back: Baseline = serde_json::from_str(&text).unwrap();
        // serde_json's float parsing may move the last bit.
        let (m, n) = (back.model(0).unwrap(), b.model(0).unwrap());
        assert_eq!(
            (m.lag_index, m.training_points),
            (n.lag_index, n.training_points)
        );
        for (x, y) in m.coefficients.iter().zip(&n.coefficients) {
            assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0));
        }
        assert!((m.limit_rel - n.limit_rel).abs() < 1e-15);
        assert_eq!(back.training_started_ns(), Some(0));
    }
}
