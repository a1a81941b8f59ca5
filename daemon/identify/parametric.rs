//! The parametric analysis of sec. 5.3: one parameter of the identified
//! walker varied at a time over the paper's distributions, the walker
//! crossing at 1.9 Hz and 1.3 m/s, the 1 s RMS curve at the comfort sensor.
//!
//! Mass: the paper's m_h ~ N(70.8, 5) kg is centred on the subjects' mean
//! mass (table 2), not on the identified body mass 0.93 x 70.8 kg, so it is
//! read as the walker's mass M: the body mass is m_h = M x (base m_h / base
//! mass) = 0.93 M and the actuator weight W_h = M g, both moving with M
//! ([`MassSampling::Walker`], default). [`MassSampling::BodyOnly`] varies the
//! body mass alone with the same relative spread and W_h fixed.
//!
//! Normal draws that come out non-positive are redrawn (truncation at 0:
//! at 5 sigma for every distribution of the paper, so it never matters).
//!
//! Influence: the width of the MTVV band (max - min over the samples, the
//! paper's criterion; `ranking`), the std of the MTVV (a one-at-a-time
//! variance measure; `ranking_std`) and the
//! Spearman rank correlation of the parameter with the MTVV (its sign and
//! monotonicity; one-at-a-time it is near +-1 for any monotone effect
//! however small, so it does not rank).

use super::curve::{CurveProcessor, CurveWindow};
use super::msda::{MsdaParams, PARAM_NAMES};
use super::optim::{default_threads, run_rng};
use super::IdentifyError;
use crate::model::{
    Direction, ModalModel, Path, Prediction, SensorPoint, SimConfig, Simulator, StepFrequency,
};
use rand_distr::{Distribution, Normal, Uniform};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MassSampling {
    Walker,
    BodyOnly,
}

/// A distribution of the paper (sec. 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Dist {
    Normal { mean: f64, std: f64 },
    Uniform { lo: f64, hi: f64 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParametricConfig {
    pub samples: usize,
    pub seed: u64,
    /// The base walker's mass M (W_h = M g; body mass = base m_h).
    pub walker_mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub sensor: SensorPoint,
    pub sample_rate_hz: f64,
    pub substeps: u32,
    pub window: CurveWindow,
    pub mass_sampling: MassSampling,
    /// In `PARAM_NAMES` order; for m_h it is the walker mass M.
    pub dists: [Dist; 7],
    /// 0: all cores.
    pub threads: usize,
}

impl Default for ParametricConfig {
    fn default() -> Self {
        let n = |mean, std| Dist::Normal { mean, std };
        ParametricConfig {
            samples: 1000,
            seed: 1,
            walker_mass_kg: 70.8,
            step_hz: 1.9,
            speed_mps: 1.3,
            sensor: SensorPoint {
                x_m: crate::model::modal::REFERENCE_SPAN_M / 2.0,
                y_m: 0.0,
            },
            sample_rate_hz: 80.0,
            substeps: super::msda::DEFAULT_SUBSTEPS,
            window: CurveWindow::default(),
            mass_sampling: MassSampling::Walker,
            dists: [
                n(70.8, 5.0),
                Dist::Uniform { lo: 1.5, hi: 3.0 },
                Dist::Uniform { lo: 0.1, hi: 0.6 },
                n(0.107, 0.021),
                n(0.172, 0.034),
                n(0.101, 0.020),
                n(0.032, 0.006),
            ],
            threads: 0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterInfluence {
    pub name: String,
    pub samples: Vec<f64>,
    pub mtvv: Vec<f64>,
    /// Point-wise band of the curves (fig. 15-16) and their mean.
    pub band_min: Vec<f64>,
    pub band_max: Vec<f64>,
    pub band_mean: Vec<f64>,
    pub mtvv_mean: f64,
    /// max - min of the MTVV over the samples: the width of the paper's
    /// bands (figs. 15-16), its criterion. Grows with the sample count for
    /// normal distributions, so it is only comparable at equal counts.
    pub mtvv_range: f64,
    pub mtvv_std: f64,
    /// mtvv_std / base MTVV.
    pub mtvv_cv: f64,
    pub spearman: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParametricReport {
    pub base: MsdaParams,
    pub base_curve: Vec<f64>,
    pub base_mtvv: f64,
    pub step_s: f64,
    pub parameters: Vec<ParameterInfluence>,
    /// Parameter names by decreasing MTVV range (band width, the paper's
    /// reading of figs. 15-16).
    pub ranking: Vec<String>,
    /// Parameter names by decreasing MTVV std (variance-based).
    pub ranking_std: Vec<String>,
}

fn draw(d: &Dist, rng: &mut rand_chacha::ChaCha8Rng) -> Result<f64, IdentifyError> {
    match *d {
        Dist::Normal { mean, std } => {
            let n = Normal::new(mean, std)
                .map_err(|e| IdentifyError::Config(format!("normal({mean}, {std}): {e}")))?;
            for _ in 0..1000 {
                let v = n.sample(rng);
                if v > 0.0 {
                    return Ok(v);
                }
            }
            Err(IdentifyError::Config(format!(
                "normal({mean}, {std}) gives no positive values"
            )))
        }
        Dist::Uniform { lo, hi } => {
            if !(lo > 0.0 && hi > lo && hi.is_finite()) {
                return Err(IdentifyError::Config(format!("uniform({lo}, {hi})")));
            }
            let u = Uniform::new_inclusive(lo, hi)
                .map_err(|e| IdentifyError::Config(format!("uniform: {e}")))?;
            Ok(u.sample(rng))
        }
    }
}

/// Spearman rank correlation (average ranks for ties); 0 when either
/// variable is constant.
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
        let mut r = vec![0.0; v.len()];
        let mut i = 0;
        while i < idx.len() {
            let mut j = i;
            while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
                j += 1;
            }
            let avg = (i + j) as f64 / 2.0 + 1.0;
            for &k in &idx[i..=j] {
                r[k] = avg;
            }
            i = j + 1;
        }
        r
    }
    let n = a.len().min(b.len());
    if n < 2 {
        return 0.0;
    }
    let (ra, rb) = (ranks(&a[..n]), ranks(&b[..n]));
    let m = (n as f64 + 1.0) / 2.0;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - m) * (y - m);
        saa += (x - m) * (x - m);
        sbb += (y - m) * (y - m);
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

struct Ctx<'a> {
    model: &'a ModalModel,
    cfg: &'a ParametricConfig,
    base: &'a MsdaParams,
    path: Path,
    sim_cfg: SimConfig,
    n_points: usize,
}

impl Ctx<'_> {
    /// The walker for parameter `i` at value `v` (the others at base).
    fn params(&self, i: usize, v: f64) -> (MsdaParams, f64) {
        let mut p = *self.base;
        let mut mass = self.cfg.walker_mass_kg;
        match i {
            0 => {
                let ratio = self.base.m_h_kg / self.cfg.walker_mass_kg;
                match self.cfg.mass_sampling {
                    MassSampling::Walker => {
                        mass = v;
                        p.m_h_kg = ratio * v;
                    }
                    MassSampling::BodyOnly => p.m_h_kg = ratio * v,
                }
            }
            1 => p.f_h_hz = v,
            2 => p.zeta_h = v,
            _ => p.glf[i - 3] = v,
        }
        (p, mass)
    }

    fn curve(
        &self,
        p: &MsdaParams,
        mass: f64,
        sim: &mut Simulator,
        out: &mut Prediction,
        proc: &mut CurveProcessor,
        curve: &mut Vec<f64>,
    ) -> Result<(), IdentifyError> {
        // m_h is passed as the body mass of this walker: mean mass = mass.
        let w = p.walker(mass, mass);
        sim.run(
            self.model,
            &w,
            &StepFrequency::Constant {
                hz: self.cfg.step_hz,
            },
            &self.path,
            &[self.cfg.sensor],
            &self.sim_cfg,
            out,
        )?;
        proc.curve_into(
            &out.accel[0],
            0.0,
            self.cfg.window.step_s,
            self.n_points,
            curve,
            "parametric",
        )
    }
}

/// Sec. 5.3 around `base` (body mass in `base.m_h_kg`, for a walker of
/// `cfg.walker_mass_kg`).
pub fn parametric(
    model: &ModalModel,
    base: &MsdaParams,
    cfg: &ParametricConfig,
) -> Result<ParametricReport, IdentifyError> {
    cfg.window.validate()?;
    if cfg.samples < 2 {
        return Err(IdentifyError::Config("need at least 2 samples".to_string()));
    }
    if !(cfg.walker_mass_kg > 0.0 && cfg.speed_mps > 0.0 && cfg.step_hz > 0.0) {
        return Err(IdentifyError::Config(
            "walker mass, speed and step frequency must be > 0".to_string(),
        ));
    }
    let exit = model.span_m / cfg.speed_mps;
    let n_points = cfg.window.n_points(exit);
    let t_end = (n_points - 1) as f64 * cfg.window.step_s;
    let ctx = Ctx {
        model,
        cfg,
        base,
        path: Path::Crossing {
            speed_mps: cfg.speed_mps,
            lane_y_m: cfg.sensor.y_m,
            direction: Direction::Forward,
        },
        sim_cfg: SimConfig {
            output_rate_hz: cfg.sample_rate_hz,
            substeps: cfg.substeps,
            samples_per_step: 1,
            tail_s: (t_end - exit).max(0.0) + 2.0 / cfg.sample_rate_hz,
        },
        n_points,
    };
    // Samples drawn up front, parameter i from stream i: the same values
    // whatever the thread count.
    let mut values: Vec<Vec<f64>> = Vec::with_capacity(7);
    for (i, d) in cfg.dists.iter().enumerate() {
        let mut rng = run_rng(cfg.seed, i);
        values.push(
            (0..cfg.samples)
                .map(|_| draw(d, &mut rng))
                .collect::<Result<_, _>>()?,
        );
    }
    let mut proc = CurveProcessor::new(cfg.sample_rate_hz, &cfg.window.band)?;
    let mut sim = Simulator::new();
    let mut out = Prediction::default();
    let mut base_curve = Vec::new();
    ctx.curve(
        base,
        cfg.walker_mass_kg,
        &mut sim,
        &mut out,
        &mut proc,
        &mut base_curve,
    )?;
    let base_mtvv = base_curve.iter().copied().fold(0.0, f64::max);

    let jobs = 7 * cfg.samples;
    let threads = if cfg.threads == 0 {
        default_threads()
    } else {
        cfg.threads
    }
    .clamp(1, jobs);
    // Contiguous slices of the job list per thread; each result lands at
    // its job index.
    let chunk = jobs.div_ceil(threads);
    let mut curves: Vec<Vec<f64>> = vec![Vec::new(); jobs];
    let results: Vec<Result<(), IdentifyError>> = std::thread::scope(|s| {
        let handles: Vec<_> = curves
            .chunks_mut(chunk)
            .enumerate()
            .map(|(c, slot)| {
                let ctx = &ctx;
                let values = &values;
                s.spawn(move || -> Result<(), IdentifyError> {
                    let mut proc =
                        CurveProcessor::new(ctx.cfg.sample_rate_hz, &ctx.cfg.window.band)?;
                    let mut sim = Simulator::new();
                    let mut out = Prediction::default();
                    for (k, curve) in slot.iter_mut().enumerate() {
                        let job = c * chunk + k;
                        let (i, n) = (job / ctx.cfg.samples, job % ctx.cfg.samples);
                        let (p, mass) = ctx.params(i, values[i][n]);
                        ctx.curve(&p, mass, &mut sim, &mut out, &mut proc, curve)?;
                    }
                    Ok(())
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(IdentifyError::Config(
                        "a parametric thread panicked".to_string(),
                    ))
                })
            })
            .collect()
    });
    results.into_iter().collect::<Result<Vec<()>, _>>()?;

    let mut parameters = Vec::with_capacity(7);
    for (i, vals) in values.into_iter().enumerate() {
        let cs = &curves[i * cfg.samples..(i + 1) * cfg.samples];
        let mtvv: Vec<f64> = cs
            .iter()
            .map(|c| c.iter().copied().fold(0.0, f64::max))
            .collect();
        let n = mtvv.len() as f64;
        let mean = mtvv.iter().sum::<f64>() / n;
        let range = mtvv.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - mtvv.iter().copied().fold(f64::INFINITY, f64::min);
        let std = (mtvv.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let mut band_min = vec![f64::INFINITY; n_points];
        let mut band_max = vec![f64::NEG_INFINITY; n_points];
        let mut band_mean = vec![0.0; n_points];
        for c in cs {
            for (j, &v) in c.iter().enumerate() {
                band_min[j] = band_min[j].min(v);
                band_max[j] = band_max[j].max(v);
                band_mean[j] += v / n;
            }
        }
        parameters.push(ParameterInfluence {
            name: PARAM_NAMES[i].to_string(),
            spearman: spearman(&vals, &mtvv),
            samples: vals,
            mtvv,
            band_min,
            band_max,
            band_mean,
            mtvv_mean: mean,
            mtvv_range: range,
            mtvv_std: std,
            mtvv_cv: std / base_mtvv,
        });
    }
    let rank = |key: &dyn Fn(&ParameterInfluence) -> f64| {
        let mut order: Vec<usize> = (0..7).collect();
        order.sort_by(|&a, &b| key(&parameters[b]).total_cmp(&key(&parameters[a])));
        order
            .iter()
            .map(|&i| parameters[i].name.clone())
            .collect::<Vec<_>>()
    };
    let ranking = rank(&|p| p.mtvv_range);
    let ranking_std = rank(&|p| p.mtvv_std);
    Ok(ParametricReport {
        base: *base,
        base_curve,
        base_mtvv,
        step_s: cfg.window.step_s,
        ranking,
        ranking_std,
        parameters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_closed_forms() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert!((spearman(&a, &[10.0, 20.0, 35.0, 80.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&a, &[4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&a, &[1.0; 4]), 0.0);
        // 1 - 6 sum d^2 / (n (n^2 - 1)) with ranks (1,2,3,4) vs (2,1,4,3).
        assert!((spearman(&a, &[2.0, 1.0, 4.0, 3.0]) - 0.6).abs() < 1e-12);
    }

    #[test]
    fn reproduces_the_papers_ranking_reduced_samples() {
        // Sec. 5.3: zeta_h the most influential body property, f_h the
        // least, GLF_4 above everything, read as the paper does from the band
        // widths. 400 samples per parameter here (1000 in the bench).
        let cfg = ParametricConfig {
            samples: 400,
            ..ParametricConfig::default()
        };
        let m = ModalModel::prediction();
        let r = parametric(&m, &MsdaParams::paper(), &cfg).unwrap();
        let std = |name: &str| {
            r.parameters
                .iter()
                .find(|p| p.name == name)
                .map(|p| p.mtvv_range)
                .unwrap()
        };
        eprintln!("{:?}", r.ranking);
        for p in &r.parameters {
            eprintln!("{} {} {} {}", p.name, p.mtvv_cv, p.mtvv_range, p.spearman);
        }
        assert_eq!(r.ranking[0], "GLF_4");
        assert!(std("zeta_h") > std("m_h") && std("m_h") > std("f_h"));
        for g in ["GLF_1", "GLF_2", "GLF_3"] {
            assert!(std("GLF_4") > 3.0 * std(g));
        }
        // More resonant load, more response; more body damping, less.
        let rho = |name: &str| {
            r.parameters
                .iter()
                .find(|p| p.name == name)
                .unwrap()
                .spearman
        };
        assert!(rho("GLF_4") > 0.95);
        assert!(rho("zeta_h") < -0.9);
        // Bands contain the base curve.
        let g4 = &r.parameters[6];
        for (j, &b) in r.base_curve.iter().enumerate() {
            assert!(g4.band_min[j] <= b + 1e-12 && b <= g4.band_max[j] + 1e-12);
        }
    }

    #[test]
    fn seeded_and_thread_independent() {
        let m = ModalModel::prediction();
        let mut cfg = ParametricConfig {
            samples: 6,
            threads: 1,
            ..ParametricConfig::default()
        };
        let a = parametric(&m, &MsdaParams::paper(), &cfg).unwrap();
        cfg.threads = 3;
        let b = parametric(&m, &MsdaParams::paper(), &cfg).unwrap();
        assert_eq!(a, b);
        cfg.seed = 2;
        let c = parametric(&m, &MsdaParams::paper(), &cfg).unwrap();
        assert_ne!(a.parameters[2].samples, c.parameters[2].samples);
        cfg.samples = 1;
        assert!(parametric(&m, &MsdaParams::paper(), &cfg).is_err());
    }
}
