//! Global sensitivity analysis (sec. 4.3.1): Latin-hypercube samples of
//! table 3's 19 parameters (each from its truncated law, independent) and,
//! beyond the paper, of the deck connection's clamp slip factor (the
//! parameter `update` fits as `UParam::ClampSlip`; log-uniform over its
//! x0.01..x1 box, [`super::dist::clamp_slip_prior`]), the
//! model's responses for each (the matched modes' frequencies and MACs, the
//! sag), and the Spearman rank correlation of every parameter with every
//! response (fig. 8). A parameter is influential when |rho| >= the
//! threshold (the paper's 0.2) for at least one response.
//!
//! Latin hypercube: in each dimension the n strata [k/n, (k+1)/n) are
//! permuted at random and a uniform point drawn in each, so every stratum
//! of every parameter's probability holds exactly one sample.
//!
//! Determinism: the design comes from `ChaCha8Rng::seed_from_u64(seed)`
//! before any solve; samples are solved on scoped threads (each its own
//! workspace) taking indices from a counter and storing by index, and a
//! solve depends on its sample only: the result is the same whatever the
//! thread count.

use super::dist::{clamp_slip_prior, table3, Prior};
use super::eval::{Evaluator, Response};
use crate::fe::{FeParams, ParamId};
use crate::identify::parametric::spearman;
use crate::progress::Progress;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// The paper's threshold: |rho| below it is ignored (fig. 8).
pub const PAPER_THRESHOLD: f64 = 0.2;

/// `n` points of a `d`-dimensional Latin hypercube in (0, 1)^d.
pub fn latin_hypercube(n: usize, d: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let mut out = vec![vec![0.0; d]; n];
    let mut perm: Vec<usize> = (0..n).collect();
    for j in 0..d {
        for k in (1..n).rev() {
            perm.swap(k, rng.random_range(0..=k));
        }
        for (i, row) in out.iter_mut().enumerate() {
            row[j] = (perm[i] as f64 + rng.random::<f64>()) / n as f64;
        }
    }
    out
}

/// Spearman's rho over the pairs where both values are finite, and how
/// many pairs that was.
pub fn spearman_finite(a: &[f64], b: &[f64]) -> (f64, usize) {
    let (x, y): (Vec<f64>, Vec<f64>) = a
        .iter()
        .zip(b)
        .filter(|(p, q)| p.is_finite() && q.is_finite())
        .map(|(p, q)| (*p, *q))
        .unzip();
    (spearman(&x, &y), x.len())
}

#[derive(Debug, Clone, Serialize)]
pub struct SensitivityConfig {
    pub samples: usize,
    pub seed: u64,
    pub threshold: f64,
    /// 0: every core.
    #[serde(skip)]
    pub threads: usize,
    /// A step `sample k/n` every 5 % of the samples.
    #[serde(skip)]
    pub progress: Progress,
}

#[derive(Debug, Clone, Serialize)]
pub struct ParamRow {
    pub name: String,
    pub symbol: String,
    pub unit: String,
    pub distribution: Prior,
    /// Spearman's rho with each response (`SensitivityResult::responses` order).
    pub rho: Vec<f64>,
    pub max_abs_rho: f64,
    pub influential: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct SensitivityResult {
    pub config: SensitivityConfig,
    /// Response names: f1..fn (Hz), mac1..macn, sag (mm).
    pub responses: Vec<String>,
    pub parameters: Vec<ParamRow>,
    /// The rule, in words.
    pub rule: String,
    pub influential: Vec<String>,
    /// The same rule on the frequencies and the sag alone: the MACs move by
    /// a few 1e-4 over the samples (`response_std`), so their correlations
    /// rank parameters by changes no measurement resolves.
    pub influential_frequencies_sag: Vec<String>,
    /// Samples whose analysis failed (all responses NaN).
    pub failed: usize,
    /// Per measured mode: samples in which no FE mode matched it.
    pub unmatched: Vec<usize>,
    /// Per response: its mean and std over the samples where it exists.
    pub response_mean: Vec<f64>,
    pub response_std: Vec<f64>,
    /// The responses of every sample, in design order (not in the JSON).
    #[serde(skip)]
    pub values: Vec<Vec<f64>>,
    #[serde(skip)]
    pub design: Vec<FeParams>,
    /// The clamp slip factor of every sample (not in the JSON).
    #[serde(skip)]
    pub slip: Vec<f64>,
}

fn response_vector(r: &Response) -> Vec<f64> {
    let mut v = r.frequency_hz.clone();
    v.extend(&r.mac);
    v.push(r.sag_mm);
    v
}

/// The design: `n` parameter sets of table 3 and clamp slip factors from
/// the seed (the slip the hypercube's last dimension, so table 3's columns
/// are drawn as without it).
pub fn design(n: usize, seed: u64) -> Vec<(FeParams, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let priors: Vec<Prior> = ParamId::ALL.iter().map(|&p| table3(p)).collect();
    let slip = clamp_slip_prior();
    latin_hypercube(n, priors.len() + 1, &mut rng)
        .into_iter()
        .map(|u| {
            let mut p = FeParams::nominal();
            for (k, id) in ParamId::ALL.iter().enumerate() {
                p.set(*id, priors[k].sample(u[k]));
            }
            (p, slip.sample(u[priors.len()]))
        })
        .collect()
}

/// [`run_sensitivity_with`] the clamp slip sampled.
pub fn run_sensitivity(ev: &Evaluator, cfg: &SensitivityConfig) -> SensitivityResult {
    run_sensitivity_with(ev, cfg, true)
}

/// The sensitivity analysis; `connection` false keeps the clamp slip at
/// its nominal (table 3's 19 parameters alone, the paper's analysis: the
/// same samples of them, and no clamp slip row).
pub fn run_sensitivity_with(
    ev: &Evaluator,
    cfg: &SensitivityConfig,
    connection: bool,
) -> SensitivityResult {
    let (design, mut slip): (Vec<FeParams>, Vec<f64>) =
        design(cfg.samples, cfg.seed).into_iter().unzip();
    if !connection {
        slip.iter_mut().for_each(|s| *s = 1.0);
    }
    let n_modes = ev.targets.modes.len();
    let n_resp = 2 * n_modes + 1;
    let threads = if cfg.threads == 0 {
        crate::identify::optim::default_threads()
    } else {
        cfg.threads
    }
    .clamp(1, design.len().max(1));
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<Vec<f64>>>> = Mutex::new(vec![None; design.len()]);
    let finished = Mutex::new(0usize);
    let every = design.len().div_ceil(20).max(1);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let mut ws = ev.model.workspace();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= design.len() {
                        break;
                    }
                    let v = match ev.evaluate(&design[i], slip[i], &mut ws) {
                        Ok((r, _)) => response_vector(&r),
                        Err(_) => vec![f64::NAN; n_resp],
                    };
                    out.lock().expect("no panics while held")[i] = Some(v);
                    let mut n = finished.lock().expect("no panics while held");
                    *n += 1;
                    if (*n).is_multiple_of(every) || *n == design.len() {
                        cfg.progress.step("sample", *n, design.len(), || None);
                    }
                }
            });
        }
    });
    let values: Vec<Vec<f64>> = out
        .into_inner()
        .expect("threads joined")
        .into_iter()
        .map(|v| v.expect("every sample solved"))
        .collect();
    let failed = values
        .iter()
        .filter(|v| v.iter().all(|x| x.is_nan()))
        .count();
    let unmatched = (0..n_modes)
        .map(|j| values.iter().filter(|v| v[j].is_nan()).count() - failed)
        .collect();
    let mut responses: Vec<String> = (1..=n_modes).map(|j| format!("f{j}")).collect();
    responses.extend((1..=n_modes).map(|j| format!("mac{j}")));
    responses.push("sag".into());
    let column = |k: usize| -> Vec<f64> { values.iter().map(|v| v[k]).collect() };
    let cols: Vec<Vec<f64>> = (0..n_resp).map(column).collect();
    let (mut response_mean, mut response_std) = (Vec::new(), Vec::new());
    for c in &cols {
        let f: Vec<f64> = c.iter().copied().filter(|x| x.is_finite()).collect();
        let n = f.len().max(1) as f64;
        let m = f.iter().sum::<f64>() / n;
        let s = (f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        response_mean.push(m);
        response_std.push(s);
    }
    let mut parameters = Vec::new();
    for id in ParamId::ALL {
        let x: Vec<f64> = design.iter().map(|p| p.get(id)).collect();
        let rho: Vec<f64> = cols.iter().map(|c| spearman_finite(&x, c).0).collect();
        let max_abs_rho = rho.iter().fold(0.0f64, |a, r| a.max(r.abs()));
        parameters.push(ParamRow {
            name: id.key().into(),
            symbol: id.symbol().into(),
            unit: id.unit_scale().0.into(),
            distribution: table3(id),
            rho,
            max_abs_rho,
            influential: max_abs_rho >= cfg.threshold,
        });
    }
    if connection {
        let rho: Vec<f64> = cols.iter().map(|c| spearman_finite(&slip, c).0).collect();
        let max_abs_rho = rho.iter().fold(0.0f64, |a, r| a.max(r.abs()));
        let u = super::UParam::ClampSlip;
        parameters.push(ParamRow {
            name: u.key().into(),
            symbol: u.symbol().into(),
            unit: u.unit().into(),
            distribution: clamp_slip_prior(),
            rho,
            max_abs_rho,
            influential: max_abs_rho >= cfg.threshold,
        });
    }
    let influential = parameters
        .iter()
        .filter(|p| p.influential)
        .map(|p| p.name.clone())
        .collect();
    let influential_frequencies_sag = parameters
        .iter()
        .filter(|p| {
            p.rho
                .iter()
                .enumerate()
                .any(|(k, r)| (k < n_modes || k == 2 * n_modes) && r.abs() >= cfg.threshold)
        })
        .map(|p| p.name.clone())
        .collect();
    SensitivityResult {
        config: cfg.clone(),
        influential_frequencies_sag,
        responses,
        rule: format!(
            "influential: |Spearman rho| >= {} with at least one response (the paper ignores |rho| < 0.2)",
            cfg.threshold
        ),
        parameters,
        influential,
        failed,
        unmatched,
        response_mean,
        response_std,
        values,
        design,
        slip,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latin_hypercube_puts_one_sample_in_every_stratum_of_every_dimension() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 50;
        let x = latin_hypercube(n, 5, &mut rng);
        for j in 0..5 {
            let mut seen = vec![0; n];
            for row in &x {
                assert!(row[j] > 0.0 && row[j] < 1.0);
                seen[(row[j] * n as f64) as usize] += 1;
            }
            assert!(seen.iter().all(|&c| c == 1), "dimension {j}: {seen:?}");
        }
        // Dimensions are not the same permutation.
        let a: Vec<usize> = x.iter().map(|r| (r[0] * n as f64) as usize).collect();
        let b: Vec<usize> = x.iter().map(|r| (r[1] * n as f64) as usize).collect();
        assert_ne!(a, b);
        // Same seed, same design.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        assert_eq!(latin_hypercube(n, 5, &mut rng), x);
    }

    #[test]
    fn spearman_by_hand_and_invariant_under_monotone_transforms() {
        // x ranks 1..5, y ranks 2,1,4,3,5: d = -1,1,-1,1,0, sum d^2 = 4,
        // rho = 1 - 6*4 / (5*24) = 0.8.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [0.2, 0.1, 0.4, 0.3, 0.5];
        let (r, n) = spearman_finite(&x, &y);
        assert!((r - 0.8).abs() < 1e-12, "{r}");
        assert_eq!(n, 5);
        let ex: Vec<f64> = x.iter().map(|v: &f64| v.exp()).collect();
        let cy: Vec<f64> = y.iter().map(|v: &f64| -(v.powi(3))).collect();
        assert!((spearman_finite(&ex, &cy).0 + 0.8).abs() < 1e-12);
        // NaN pairs are left out: dropping the last pair (rank 5, 5) from
        // the 4 left, ranks 1,2,3,4 vs 2,1,4,3: rho = 1 - 6*4/(4*15) = 0.6.
        let yn = [0.2, 0.1, 0.4, 0.3, f64::NAN];
        let (r, n) = spearman_finite(&x, &yn);
        assert_eq!(n, 4);
        assert!((r - 0.6).abs() < 1e-12, "{r}");
    }

    /// The clamp slip's row: a stiffer connection makes the deck work as
    /// a partial top flange (`fe` module docs), so every frequency rises
    /// and the sag falls with it; over x0.01..x1 it moves the torsional
    /// modes by about a third (`fe` module docs: 13.49 / 20.19 Hz at x1,
    /// 10.98 / 14.86 at x0.1), more than any table 3 parameter within its
    /// limits does (its rank correlation stays below 1: under about x0.05
    /// the connection hardly works any more and the others rank the
    /// samples). 40 samples: a spurious |rho| is about 1/sqrt(39) = 0.16.
    #[test]
    fn the_clamp_slip_is_sampled_and_correlates_as_physics_says() {
        let m = crate::fe::FeModel::reference();
        let t = super::super::Targets::from_modal(
            &crate::model::ModalModel::reference(),
            &crate::campaign::reference_layout(9.7),
            12.8,
            "test",
        );
        let ev = Evaluator::new(m, t);
        let r = run_sensitivity(
            &ev,
            &SensitivityConfig {
                samples: 40,
                seed: 11,
                threshold: PAPER_THRESHOLD,
                threads: 2,
                progress: Progress::default(),
            },
        );
        assert_eq!(r.parameters.len(), ParamId::ALL.len() + 1);
        assert!(r.slip.iter().all(|s| (0.01..=1.0).contains(s)));
        let row = r.parameters.last().unwrap();
        assert_eq!(row.name, "clamp_slip");
        let at = |n: &str| r.responses.iter().position(|x| x == n).unwrap();
        let rho = |n: &str| row.rho[at(n)];
        eprintln!("{:?} {:?}", r.responses, row.rho);
        for f in ["f1", "f2", "f3"] {
            assert!(rho(f) > 0.5, "{f}: {}", rho(f));
        }
        assert!(rho("sag") < -0.5, "{}", rho("sag"));
        assert!(row.influential && r.influential.iter().any(|n| n == "clamp_slip"));
        for q in &r.parameters[..ParamId::ALL.len()] {
            for f in ["f2", "f3"] {
                assert!(q.rho[at(f)].abs() < rho(f), "{} {f}", q.name);
            }
        }
    }

    #[test]
    fn the_design_follows_table_3_stratified_within_its_limits() {
        let n = 400;
        let (d, slip): (Vec<FeParams>, Vec<f64>) = design(n, 3).into_iter().unzip();
        // The clamp slip: within x0.01..x1, one sample per 1/n of ln.
        let pr = clamp_slip_prior();
        assert!((pr.lo - 0.01).abs() < 1e-15 && pr.hi == 1.0, "{pr:?}");
        let mut seen = vec![0; n];
        for &v in &slip {
            assert!((0.01..=1.0).contains(&v), "{v}");
            let u = (v / 0.01).ln() / 100f64.ln();
            seen[((u * n as f64) as usize).min(n - 1)] += 1;
        }
        assert!(seen.iter().filter(|&&c| c == 1).count() >= n - 4);
        // Log-uniform moments: mean (hi - lo) / ln(hi / lo) = 0.2150.
        assert!((pr.mean - 0.99 / 100f64.ln()).abs() < 1e-12, "{}", pr.mean);
        let m = slip.iter().sum::<f64>() / n as f64;
        assert!((m / pr.mean - 1.0).abs() < 0.01, "{m}");
        // Table 3's columns are drawn as without the slip's.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let u = latin_hypercube(n, ParamId::ALL.len(), &mut rng);
        assert_eq!(
            d[7].get(ParamId::ALL[2]),
            table3(ParamId::ALL[2]).sample(u[7][2])
        );
        for id in ParamId::ALL {
            let pr = table3(id);
            let x: Vec<f64> = d.iter().map(|p| p.get(id)).collect();
            assert!(x.iter().all(|&v| v >= pr.lo && v <= pr.hi), "{id:?}");
            // The truncated law's probability is stratified: exactly one
            // sample per 1/n of it.
            let (a, b) = (pr.law.cdf(pr.lo), pr.law.cdf(pr.hi));
            let mut seen = vec![0; n];
            for v in &x {
                let u = (pr.law.cdf(*v) - a) / (b - a);
                seen[((u * n as f64) as usize).min(n - 1)] += 1;
            }
            let ones = seen.iter().filter(|&&c| c == 1).count();
            assert!(
                ones >= n - 4,
                "{id:?}: {ones} of {n} strata hold one sample"
            );
            // The sample mean is the truncated law's (the midpoint rule
            // over its probability), not the table's: truncating the
            // Weibull's long left tail moves its mean up by about 1 %.
            let mean = x.iter().sum::<f64>() / n as f64;
            let m = 20000;
            let truncated = (0..m)
                .map(|k| pr.sample((k as f64 + 0.5) / m as f64))
                .sum::<f64>()
                / m as f64;
            assert!(
                (mean / truncated - 1.0).abs() < 1e-3,
                "{id:?} mean {mean} vs {truncated}"
            );
            assert!(
                (truncated / pr.mean - 1.0).abs() < 0.015,
                "{id:?} {truncated}"
            );
        }
    }
}
