//! Output-only compensation, for a site without a temperature sensor: PCA
//! of the tracked frequencies (Yan, Kerschen, De Boe and Golinval 2005).
//!
//! Temperature moves every mode of an FRP deck in nearly the same
//! proportion (the resin's modulus is common to all of them), so over a
//! training period the relative deviations x_i = f_i / mean_i - 1 of the
//! configured modes vary mostly along one direction. That leading principal
//! component is taken as the environment's; what an analysis has outside it
//! is the residual, charted per mode like the temperature baseline's
//! (`super::baseline`: clipped EWMA, limits from the training scatter,
//! persistence, one alert per change).
//!
//! A change of one mode j by delta shows in the residual attenuated, by
//! 1 - u_j^2 for its component u_j of the environment's direction u, and
//! leaks, opposite in sign, into the others (-delta u_j u_i). So the
//! residuals of all modes are judged together: when a chart crosses its
//! limit, the residual vector is compared with the pattern of each single
//! mode's change; if one explains at least `LOCALISE_SHARE` of it, only that
//! mode is alerted, with delta estimated from the whole vector (not
//! attenuated), else every mode beyond its limit is. One alert per change:
//! the group re-arms when every chart is back inside its re-arm band.
//!
//! What it cannot do, and the output says so: a change that moves all modes
//! in the proportion the environment does (a uniform stiffness loss) lies in
//! the environment's direction and is not seen. It needs at least two modes
//! identified in every analysis (three to tell one mode's change from the
//! environment's and its leak).

use super::baseline::{
    chart_limit, chart_step, median, robust_std, Assessment, BaselineConfig, ChartState,
};
use serde::{Deserialize, Serialize};

/// Principal components taken as the environment's: one driver
/// (temperature) at the decks this is for; the rest is residual space.
pub const ENV_COMPONENTS: usize = 1;

/// Share of the residual vector's energy one mode's change must explain for
/// the alert to name that mode alone.
pub const LOCALISE_SHARE: f64 = 0.8;

/// What the assessments say when they come from this method.
pub const NOTE: &str = "no temperature: output-only compensation (PCA of the tracked frequencies; a change common to all modes is not seen)";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PcaModel {
    /// Mode keys, in the order of the vectors.
    pub keys: Vec<u64>,
    /// Training means (Hz).
    pub mean_hz: Vec<f64>,
    /// The environment's directions (unit vectors in relative deviations).
    pub basis: Vec<Vec<f64>>,
    /// Share of the training variance those directions carry.
    pub explained: f64,
    /// Robust scatter of each mode's residual over the training (relative).
    pub residual_sigma: Vec<f64>,
    /// Chart limit per mode (relative).
    pub limit_rel: Vec<f64>,
    pub training_points: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Chart {
    ewma: f64,
    beyond: usize,
    raised: bool,
    recent: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Phase {
    Training {
        vectors: Vec<Vec<f64>>,
    },
    Trained {
        model: PcaModel,
        charts: Vec<Chart>,
        /// An alert is out for the current change.
        #[serde(default)]
        raised: bool,
    },
    Unfitted {
        reason: String,
    },
}

/// The output-only baseline of a set of modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputOnly {
    start_ns: Option<u64>,
    keys: Vec<u64>,
    phase: Phase,
}

impl Default for OutputOnly {
    fn default() -> Self {
        OutputOnly {
            start_ns: None,
            keys: Vec::new(),
            phase: Phase::Training {
                vectors: Vec::new(),
            },
        }
    }
}

impl OutputOnly {
    pub fn model(&self) -> Option<&PcaModel> {
        match &self.phase {
            Phase::Trained { model, .. } => Some(model),
            _ => None,
        }
    }

    pub fn training(&self) -> bool {
        matches!(self.phase, Phase::Training { .. })
    }

    /// Why there is no model, once the training has ended without one.
    pub fn unfitted(&self) -> Option<&str> {
        match &self.phase {
            Phase::Unfitted { reason } => Some(reason),
            _ => None,
        }
    }

    /// One analysis: the frequencies of the configured modes it identified
    /// (`(key, Hz)`). The modes' assessments (none while training, or for a
    /// mode the model does not hold).
    pub fn analysis(
        &mut self,
        t_ns: u64,
        freqs: &[(u64, f64)],
        cfg: &BaselineConfig,
    ) -> Vec<Assessment> {
        let start = *self.start_ns.get_or_insert(t_ns);
        if self.keys.is_empty() {
            let mut k: Vec<u64> = freqs.iter().map(|f| f.0).collect();
            k.sort_unstable();
            k.dedup();
            self.keys = k;
        }
        let vector: Option<Vec<f64>> = self
            .keys
            .iter()
            .map(|k| {
                freqs
                    .iter()
                    .find(|f| f.0 == *k)
                    .map(|f| f.1)
                    .filter(|f| f.is_finite() && *f > 0.0)
            })
            .collect();
        if let Phase::Training { vectors } = &mut self.phase {
            if let Some(v) = &vector {
                vectors.push(v.clone());
            }
            if (t_ns.saturating_sub(start) as f64) * 1e-9 < cfg.training_s {
                return Vec::new();
            }
            self.phase = match fit(&self.keys, vectors, cfg) {
                Ok(model) => Phase::Trained {
                    charts: vec![
                        Chart {
                            ewma: 0.0,
                            beyond: 0,
                            raised: false,
                            recent: Vec::new(),
                        };
                        model.keys.len()
                    ],
                    model,
                    raised: false,
                },
                Err(reason) => Phase::Unfitted { reason },
            };
        }
        let Phase::Trained {
            model,
            charts,
            raised,
        } = &mut self.phase
        else {
            return Vec::new();
        };
        let Some(f) = vector else {
            // A mode missing from this analysis: its vector cannot be
            // projected; say so for the modes that are there.
            return freqs
                .iter()
                .filter(|(k, _)| model.keys.contains(k))
                .map(|&(key, f)| Assessment {
                    state: "uncompensated",
                    reason: Some(format!(
                        "{NOTE}: not every mode was identified in this analysis"
                    )),
                    ..Assessment::training(key, f, "pca")
                })
                .collect();
        };
        let x: Vec<f64> = f
            .iter()
            .zip(&model.mean_hz)
            .map(|(f, m)| f / m - 1.0)
            .collect();
        let fitted = project(&model.basis, &x);
        let mut out = Vec::with_capacity(f.len());
        let mut crossed = false;
        for (i, &key) in model.keys.iter().enumerate() {
            let expected = model.mean_hz[i] * (1.0 + fitted[i]);
            let r = (f[i] - expected) / expected;
            let c = &mut charts[i];
            crossed |= chart_step(
                ChartState {
                    ewma: &mut c.ewma,
                    beyond: &mut c.beyond,
                    raised: &mut c.raised,
                    recent: &mut c.recent,
                },
                r,
                model.limit_rel[i],
                cfg,
            );
            out.push(Assessment {
                state: "compensated",
                reason: Some(NOTE.into()),
                expected_hz: Some(expected),
                residual_rel: Some(r),
                shift_rel: Some(median(c.recent.clone())),
                ewma_rel: Some(c.ewma),
                limit_rel: Some(model.limit_rel[i]),
                ..Assessment::training(key, f[i], "pca")
            });
        }
        if crossed && !*raised {
            *raised = true;
            let shifts: Vec<f64> = out.iter().map(|a| a.shift_rel.unwrap_or(0.0)).collect();
            match localise(&model.basis[0], &shifts) {
                Some((j, delta, share)) => {
                    let a = &mut out[j];
                    a.alert = true;
                    a.shift_rel = Some(delta);
                    a.reason = Some(format!(
                        "{NOTE}; the residuals are those of a change of this mode alone ({:.0} % explained), its shift estimated from all modes",
                        share * 100.0
                    ));
                }
                None => {
                    for (a, c) in out.iter_mut().zip(charts.iter()) {
                        a.alert = c.raised;
                    }
                }
            }
        } else if *raised && charts.iter().all(|c| !c.raised) {
            *raised = false;
        }
        out
    }
}

/// The one mode whose change alone best explains the residual vector `e`
/// (a change delta of mode j leaves delta (e_j - u_j u)): its index, delta
/// and the share of |e|^2 it explains, if at least `LOCALISE_SHARE`.
fn localise(u: &[f64], e: &[f64]) -> Option<(usize, f64, f64)> {
    let energy: f64 = e.iter().map(|v| v * v).sum();
    if energy.is_nan() || energy <= 0.0 || e.len() < 3 {
        return None;
    }
    let ue: f64 = u.iter().zip(e).map(|(u, e)| u * e).sum();
    let mut best: Option<(usize, f64, f64)> = None;
    for j in 0..e.len() {
        let norm = 1.0 - u[j] * u[j];
        if norm < 1e-6 {
            continue;
        }
        let delta = (e[j] - u[j] * ue) / norm;
        let share = delta * delta * norm / energy;
        if best.is_none_or(|b| share > b.2) {
            best = Some((j, delta, share));
        }
    }
    best.filter(|b| b.2 >= LOCALISE_SHARE)
}

/// x's part in the span of the orthonormal `basis`.
fn project(basis: &[Vec<f64>], x: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; x.len()];
    for u in basis {
        let a: f64 = u.iter().zip(x).map(|(u, x)| u * x).sum();
        for (p, u) in p.iter_mut().zip(u) {
            *p += a * u;
        }
    }
    p
}

fn fit(keys: &[u64], vectors: &[Vec<f64>], cfg: &BaselineConfig) -> Result<PcaModel, String> {
    let m = keys.len();
    if m < ENV_COMPONENTS + 1 {
        return Err(format!(
            "{m} mode(s) tracked: output-only compensation needs at least {}",
            ENV_COMPONENTS + 1
        ));
    }
    let need = cfg.min_training_points.max(4);
    if vectors.len() < need {
        return Err(format!(
            "{} analyses identified every mode in the training period, {need} needed",
            vectors.len()
        ));
    }
    let n = vectors.len() as f64;
    let mean_hz: Vec<f64> = (0..m)
        .map(|i| vectors.iter().map(|v| v[i]).sum::<f64>() / n)
        .collect();
    let xs: Vec<Vec<f64>> = vectors
        .iter()
        .map(|v| v.iter().zip(&mean_hz).map(|(f, mu)| f / mu - 1.0).collect())
        .collect();
    let cov = faer::Mat::<f64>::from_fn(m, m, |i, j| {
        xs.iter().map(|x| x[i] * x[j]).sum::<f64>() / (n - 1.0)
    });
    let e = cov
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| format!("eigen decomposition of the frequencies' covariance failed: {e:?}"))?;
    // faer's eigenvalues ascend: the environment's are the last.
    let total: f64 = (0..m).map(|k| e.S()[k].max(0.0)).sum();
    if total <= 0.0 {
        return Err("the frequencies did not vary over the training period".into());
    }
    let u = e.U();
    let basis: Vec<Vec<f64>> = (0..ENV_COMPONENTS)
        .map(|c| (0..m).map(|i| u[(i, m - 1 - c)]).collect())
        .collect();
    let explained = (0..ENV_COMPONENTS)
        .map(|c| e.S()[m - 1 - c].max(0.0))
        .sum::<f64>()
        / total;
    let mut residual_sigma = Vec::with_capacity(m);
    let mut limit_rel = Vec::with_capacity(m);
    for i in 0..m {
        let residuals: Vec<f64> = xs
            .iter()
            .map(|x| {
                let fitted = project(&basis, x)[i];
                (1.0 + x[i]) / (1.0 + fitted) - 1.0
            })
            .collect();
        residual_sigma.push(robust_std(&residuals));
        limit_rel.push(chart_limit(&residuals, cfg));
    }
    Ok(PcaModel {
        keys: keys.to_vec(),
        mean_hz,
        basis,
        explained,
        residual_sigma,
        limit_rel,
        training_points: vectors.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SYNTHETIC: three modes following one hidden temperature (no sensor)
    /// with small independent scatter, one analysis a minute.
    fn freqs(k: u64, drop_mode1: f64) -> Vec<(u64, f64)> {
        let t = 10.0 + 8.0 * (k as f64 / 90.0).sin();
        let noise = |i: u64| 2e-4 * (((k * 7919 + i * 104_729) % 1000) as f64 / 500.0 - 1.0);
        vec![
            (
                0,
                7.66 * (1.0 - 0.0025 * (t - 10.0) + noise(0)) * (1.0 + drop_mode1),
            ),
            (1, 10.96 * (1.0 - 0.0024 * (t - 10.0) + noise(1))),
            (2, 15.01 * (1.0 - 0.0026 * (t - 10.0) + noise(2))),
        ]
    }

    fn cfg() -> BaselineConfig {
        BaselineConfig {
            training_s: 600.0 * 60.0,
            ..BaselineConfig::default()
        }
    }

    #[test]
    fn a_shift_of_one_mode_shows_through_a_temperature_swing_no_sensor_measured() {
        let cfg = cfg();
        let min = 60_000_000_000u64;
        let mut b = OutputOnly::default();
        let mut alerts = Vec::new();
        let mut residual_after = Vec::new();
        let mut alerted_shift = f64::NAN;
        for k in 0..1200u64 {
            let drop = if k >= 900 { -0.015 } else { 0.0 };
            for a in b.analysis(k * min, &freqs(k, drop), &cfg) {
                assert_eq!(a.method, "pca");
                assert!(a.reason.as_deref().unwrap().contains("output-only"));
                if a.alert {
                    alerts.push((k, a.key));
                    alerted_shift = a.shift_rel.unwrap();
                    assert!(a.reason.as_deref().unwrap().contains("this mode alone"));
                }
                if k > 950 && a.key == 0 {
                    residual_after.push(a.shift_rel.unwrap());
                }
            }
        }
        let m = b.model().expect("trained");
        assert!(m.explained > 0.95, "temperature dominates: {}", m.explained);
        // The environment's direction: all modes the same way.
        assert!(
            m.basis[0].iter().all(|u| u * m.basis[0][0] > 0.0),
            "{:?}",
            m.basis
        );
        assert!(m.limit_rel.iter().all(|l| *l < 0.005), "{:?}", m.limit_rel);
        assert!(
            alerts.iter().all(|(k, _)| *k >= 900),
            "false alerts: {alerts:?}"
        );
        // One alert, on the mode that changed (not on the others it leaks into),
        // its shift estimated from all modes.
        assert_eq!(alerts.len(), 1, "{alerts:?}");
        assert_eq!(alerts[0].1, 0, "{alerts:?}");
        assert!(alerts[0].0 < 915, "{alerts:?}");
        assert!((alerted_shift - -0.015).abs() < 0.002, "{alerted_shift}");
        // Each mode's own residual is attenuated by 1 - u_0^2 (about 2/3 for three equal modes).
        let shift = median(residual_after);
        let expect = -0.015 * (1.0 - m.basis[0][0].powi(2));
        assert!((shift - expect).abs() < 0.002, "{shift} vs {expect}");
    }

    #[test]
    fn a_uniform_change_is_invisible_and_one_mode_is_not_enough() {
        let cfg = cfg();
        let min = 60_000_000_000u64;
        let mut b = OutputOnly::default();
        for k in 0..1200u64 {
            // All modes -1.5 %: the environment's own direction.
            let s = if k >= 900 { 0.985 } else { 1.0 };
            let f: Vec<(u64, f64)> = freqs(k, 0.0).into_iter().map(|(i, f)| (i, f * s)).collect();
            for a in b.analysis(k * min, &f, &cfg) {
                assert!(!a.alert, "a uniform change at {k}: {a:?}");
            }
        }
        let mut one = OutputOnly::default();
        for k in 0..700u64 {
            assert!(one.analysis(k * min, &freqs(k, 0.0)[..1], &cfg).is_empty());
        }
        assert!(
            one.unfitted().unwrap().contains("at least 2"),
            "{:?}",
            one.unfitted()
        );
    }

    #[test]
    fn the_state_survives_serde() {
        let cfg = cfg();
        let mut b = OutputOnly::default();
        for k in 0..700u64 {
            b.analysis(k * 60_000_000_000, &freqs(k, 0.0), &cfg);
        }
        let back: OutputOnly = serde_json::from_str(&serde_json::to_string(&b).unwrap()).unwrap();
        assert_eq!(back.model().unwrap().keys, b.model().unwrap().keys);
        assert!(!back.training());
    }
}
