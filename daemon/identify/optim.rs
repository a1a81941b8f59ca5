//! Seeded global optimisers over a box: a genetic algorithm modelled on
//! MATLAB's `ga` defaults, and differential evolution, plus [`run_many`],
//! which runs many independent seeded runs over the cores.
//!
//! Determinism: run r draws from `ChaCha8Rng::seed_from_u64(seed)` on stream
//! r, so a run's result depends on (seed, r) only, never on the thread that
//! ran it or on the thread count.
//!
//! GA (MATLAB `ga` defaults, R2023): rank fitness scaling (expectation
//! proportional to 1/sqrt(rank)), stochastic uniform selection, parents
//! shuffled, `EliteCount` = ceil(0.05 N) (1 for N = 20) copied unchanged
//! with their scores, `CrossoverFraction` 0.8 of the rest made by scattered
//! crossover (each gene from either parent with probability 1/2), the others
//! by Gaussian mutation with sigma = scale x box width x (1 - shrink x k/G)
//! at generation k of G (MATLAB's `mutationgaussian`, scale = shrink = 1),
//! reflected into the box. MATLAB's default for bounded problems is
//! `mutationadaptfeasible`; the Gaussian operator is used here because it is
//! specified exactly. Evaluations: N + G (N - elites).
//!
//! DE: DE/current-to-best/1/bin, F = 0.6, CR = 0.9, trial vectors leaving
//! the box are pulled half-way back to the parent's coordinate. Evaluations:
//! N + G N. Which one identification uses by default is decided by the
//! measurements in `msda` (see its module doc).

use super::IdentifyError;
use crate::progress::Progress;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Search box, `lo[i] <= x[i] <= hi[i]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl Bounds {
    pub fn dim(&self) -> usize {
        self.lo.len()
    }

    pub fn width(&self, i: usize) -> f64 {
        self.hi[i] - self.lo[i]
    }

    pub fn validate(&self) -> Result<(), IdentifyError> {
        let ok = !self.lo.is_empty()
            && self.lo.len() == self.hi.len()
            && self
                .lo
                .iter()
                .zip(&self.hi)
                .all(|(l, h)| l.is_finite() && h.is_finite() && l < h);
        if ok {
            Ok(())
        } else {
            Err(IdentifyError::Config(format!("bad search box {self:?}")))
        }
    }

    /// Reflects `v` into [lo, hi] (then clamps, for steps larger than the
    /// box).
    fn reflect(&self, i: usize, v: f64) -> f64 {
        let (l, h) = (self.lo[i], self.hi[i]);
        let r = if v < l {
            2.0 * l - v
        } else if v > h {
            2.0 * h - v
        } else {
            v
        };
        r.clamp(l, h)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Ga,
    De,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub method: Method,
    pub population: usize,
    pub generations: usize,
    /// A run stops as soon as its best value is at or below this.
    pub fitness_limit: f64,
    pub elite_count: usize,
    pub crossover_fraction: f64,
    /// Initial Gaussian mutation sigma as a fraction of the box width.
    pub mutation_scale: f64,
    pub mutation_shrink: f64,
    pub de_f: f64,
    pub de_cr: f64,
}

impl OptimConfig {
    /// The paper's GA settings (population 20, 100 generations, fitness
    /// limit 1e-6) with MATLAB's defaults for the rest.
    pub fn paper_ga() -> OptimConfig {
        OptimConfig {
            method: Method::Ga,
            population: 20,
            generations: 100,
            fitness_limit: 1e-6,
            elite_count: 1,
            crossover_fraction: 0.8,
            mutation_scale: 1.0,
            mutation_shrink: 1.0,
            de_f: 0.6,
            de_cr: 0.9,
        }
    }

    /// The same budget with differential evolution.
    pub fn paper_de() -> OptimConfig {
        OptimConfig {
            method: Method::De,
            ..OptimConfig::paper_ga()
        }
    }

    pub fn validate(&self) -> Result<(), IdentifyError> {
        let bad = |m: &str| Err(IdentifyError::Config(m.to_string()));
        if self.population < 4 {
            return bad("population must be >= 4");
        }
        if self.elite_count >= self.population {
            return bad("elite_count must be below the population");
        }
        if !(0.0..=1.0).contains(&self.crossover_fraction) {
            return bad("crossover_fraction must be in [0, 1]");
        }
        let finite_pos = |v: f64| v.is_finite() && v >= 0.0;
        if !finite_pos(self.mutation_scale) || !finite_pos(self.mutation_shrink) {
            return bad("mutation scale and shrink must be finite and >= 0");
        }
        if !(self.de_f > 0.0 && self.de_f <= 2.0 && (0.0..=1.0).contains(&self.de_cr)) {
            return bad("DE needs 0 < F <= 2 and 0 <= CR <= 1");
        }
        if self.fitness_limit.is_nan() {
            return bad("fitness_limit is NaN");
        }
        Ok(())
    }

    /// Objective evaluations of a run that does not stop early.
    pub fn evaluations_per_run(&self) -> usize {
        match self.method {
            Method::Ga => self.population + self.generations * (self.population - self.elite_count),
            Method::De => self.population * (self.generations + 1),
        }
    }
}

/// Outcome of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub evaluations: usize,
    pub generations: usize,
    /// Best value after each generation (index 0: initial population).
    pub history: Vec<f64>,
}

fn score(f: f64) -> f64 {
    // NaN must lose every comparison, not poison the sort.
    if f.is_nan() {
        f64::INFINITY
    } else {
        f
    }
}

/// One seeded run of `cfg.method` minimising `f` over `bounds`.
pub fn minimise(
    f: &mut dyn FnMut(&[f64]) -> f64,
    bounds: &Bounds,
    cfg: &OptimConfig,
    rng: &mut ChaCha8Rng,
) -> Result<RunResult, IdentifyError> {
    bounds.validate()?;
    cfg.validate()?;
    Ok(match cfg.method {
        Method::Ga => ga(f, bounds, cfg, rng),
        Method::De => de(f, bounds, cfg, rng),
    })
}

fn init_population(bounds: &Bounds, n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            (0..bounds.dim())
                .map(|i| bounds.lo[i] + rng.random::<f64>() * bounds.width(i))
                .collect()
        })
        .collect()
}

fn best_of(fit: &[f64]) -> usize {
    let mut b = 0;
    for (i, &v) in fit.iter().enumerate() {
        if v < fit[b] {
            b = i;
        }
    }
    b
}

fn ga(
    f: &mut dyn FnMut(&[f64]) -> f64,
    bounds: &Bounds,
    cfg: &OptimConfig,
    rng: &mut ChaCha8Rng,
) -> RunResult {
    let n = cfg.population;
    let d = bounds.dim();
    let mut pop = init_population(bounds, n, rng);
    let mut fit: Vec<f64> = pop.iter().map(|x| score(f(x))).collect();
    let mut evals = n;
    let mut history = vec![fit[best_of(&fit)]];
    let n_elite = cfg.elite_count;
    let n_xover = ((n - n_elite) as f64 * cfg.crossover_fraction).round() as usize;
    let n_mut = n - n_elite - n_xover;
    let n_parents = 2 * n_xover + n_mut;
    let mut order: Vec<usize> = (0..n).collect();
    let mut parents = vec![0usize; n_parents];
    let mut expectation = vec![0.0; n];
    let mut gens = 0;
    for g in 0..cfg.generations {
        if history[g] <= cfg.fitness_limit {
            break;
        }
        order.sort_by(|&a, &b| fit[a].total_cmp(&fit[b]).then(a.cmp(&b)));
        // Rank scaling: individual of rank k (1 = best) expects 1/sqrt(k).
        for (k, &i) in order.iter().enumerate() {
            expectation[i] = 1.0 / ((k + 1) as f64).sqrt();
        }
        // Stochastic uniform selection: equally spaced pointers, one random
        // offset, over the cumulative expectation.
        let total: f64 = expectation.iter().sum();
        let step = total / n_parents as f64;
        let mut ptr = rng.random::<f64>() * step;
        let mut cum = expectation[0];
        let mut i = 0;
        for p in parents.iter_mut() {
            while ptr > cum && i + 1 < n {
                i += 1;
                cum += expectation[i];
            }
            *p = i;
            ptr += step;
        }
        for k in (1..n_parents).rev() {
            parents.swap(k, rng.random_range(0..=k));
        }
        let mut next: Vec<Vec<f64>> = Vec::with_capacity(n);
        let mut next_fit: Vec<f64> = Vec::with_capacity(n);
        for &e in &order[..n_elite] {
            next.push(pop[e].clone());
            next_fit.push(fit[e]);
        }
        for c in 0..n_xover {
            let (a, b) = (&pop[parents[2 * c]], &pop[parents[2 * c + 1]]);
            next.push(
                (0..d)
                    .map(|i| if rng.random::<bool>() { a[i] } else { b[i] })
                    .collect(),
            );
        }
        let shrink = (1.0 - cfg.mutation_shrink * g as f64 / cfg.generations as f64).max(0.0);
        for c in 0..n_mut {
            let a = &pop[parents[2 * n_xover + c]];
            next.push(
                (0..d)
                    .map(|i| {
                        let z: f64 = StandardNormal.sample(rng);
                        let sigma = cfg.mutation_scale * bounds.width(i) * shrink;
                        bounds.reflect(i, a[i] + sigma * z)
                    })
                    .collect(),
            );
        }
        for x in &next[n_elite..] {
            next_fit.push(score(f(x)));
        }
        evals += n - n_elite;
        pop = next;
        fit = next_fit;
        history.push(fit[best_of(&fit)]);
        gens = g + 1;
    }
    let b = best_of(&fit);
    RunResult {
        x: pop[b].clone(),
        f: fit[b],
        evaluations: evals,
        generations: gens,
        history,
    }
}

fn de(
    f: &mut dyn FnMut(&[f64]) -> f64,
    bounds: &Bounds,
    cfg: &OptimConfig,
    rng: &mut ChaCha8Rng,
) -> RunResult {
    let n = cfg.population;
    let d = bounds.dim();
    let mut pop = init_population(bounds, n, rng);
    let mut fit: Vec<f64> = pop.iter().map(|x| score(f(x))).collect();
    let mut evals = n;
    let mut best = best_of(&fit);
    let mut history = vec![fit[best]];
    let mut trial = vec![0.0; d];
    let mut gens = 0;
    for g in 0..cfg.generations {
        if fit[best] <= cfg.fitness_limit {
            break;
        }
        for i in 0..n {
            let mut pick = || loop {
                let r = rng.random_range(0..n);
                if r != i {
                    break r;
                }
            };
            let r1 = pick();
            let r2 = loop {
                let r = pick();
                if r != r1 {
                    break r;
                }
            };
            let jrand = rng.random_range(0..d);
            for j in 0..d {
                let xi = pop[i][j];
                trial[j] = if j == jrand || rng.random::<f64>() < cfg.de_cr {
                    let v =
                        xi + cfg.de_f * (pop[best][j] - xi) + cfg.de_f * (pop[r1][j] - pop[r2][j]);
                    if v < bounds.lo[j] {
                        0.5 * (bounds.lo[j] + xi)
                    } else if v > bounds.hi[j] {
                        0.5 * (bounds.hi[j] + xi)
                    } else {
                        v
                    }
                } else {
                    xi
                };
            }
            let ft = score(f(&trial));
            evals += 1;
            // Greedy one-to-one replacement; the best index updates at
            // once so later vectors of the generation use it.
            if ft <= fit[i] {
                pop[i].copy_from_slice(&trial);
                fit[i] = ft;
                if ft < fit[best] {
                    best = i;
                }
            }
        }
        history.push(fit[best]);
        gens = g + 1;
    }
    RunResult {
        x: pop[best].clone(),
        f: fit[best],
        evaluations: evals,
        generations: gens,
        history,
    }
}

/// The rng of run `run` under master seed `seed`.
pub fn run_rng(seed: u64, run: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(run as u64);
    r
}

/// Number of threads to use when the caller passes 0.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// `n_runs` independent runs, spread over `threads` scoped threads (0: all
/// cores), each thread with its own objective from `make` (so simulators
/// and buffers are reused within a thread). Results in run order; identical
/// for a seed whatever the thread count. Each finished run is a step `run
/// k/n_runs` of `progress`, with the best value so far.
pub fn run_many<O, M>(
    make: M,
    bounds: &Bounds,
    cfg: &OptimConfig,
    n_runs: usize,
    seed: u64,
    threads: usize,
    progress: &Progress,
) -> Result<Vec<RunResult>, IdentifyError>
where
    O: FnMut(&[f64]) -> f64,
    M: Fn() -> O + Sync,
{
    bounds.validate()?;
    cfg.validate()?;
    let threads = if threads == 0 {
        default_threads()
    } else {
        threads
    }
    .clamp(1, n_runs.max(1));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<RunResult>>> = Mutex::new(vec![None; n_runs]);
    // (runs finished, best value) under one lock, so steps arrive counted in order.
    let finished = Mutex::new((0usize, f64::INFINITY));
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let mut obj = make();
                loop {
                    let r = next.fetch_add(1, Ordering::Relaxed);
                    if r >= n_runs {
                        break;
                    }
                    let mut rng = run_rng(seed, r);
                    let res = match cfg.method {
                        Method::Ga => ga(&mut obj, bounds, cfg, &mut rng),
                        Method::De => de(&mut obj, bounds, cfg, &mut rng),
                    };
                    let f = res.f;
                    if let Ok(mut v) = results.lock() {
                        v[r] = Some(res);
                    }
                    if let Ok(mut done) = finished.lock() {
                        done.0 += 1;
                        done.1 = done.1.min(score(f));
                        let (k, best) = *done;
                        progress.step("run", k, n_runs, || Some(format!("best {best:.4}")));
                    }
                }
            });
        }
    });
    let v = results
        .into_inner()
        .map_err(|_| IdentifyError::Config("a worker thread panicked".to_string()))?;
    v.into_iter()
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| IdentifyError::Config("a run did not complete".to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rosen_shifted(x: &[f64]) -> f64 {
        // Minimum 0 at x_i = 0.3 (inside the box), smooth, curved valley.
        let mut s = 0.0;
        for i in 0..x.len() - 1 {
            let a = x[i] - 0.3;
            let b = x[i + 1] - 0.3;
            s += 10.0 * (b - a * a).powi(2) + a * a;
        }
        s
    }

    fn sphere(x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 0.7).powi(2)).sum()
    }

    fn box7() -> Bounds {
        Bounds {
            lo: vec![-1.0; 7],
            hi: vec![2.0; 7],
        }
    }

    #[test]
    fn both_methods_find_the_minimum_of_a_sphere() {
        for cfg in [OptimConfig::paper_ga(), OptimConfig::paper_de()] {
            let mut rng = run_rng(1, 0);
            let r = minimise(&mut sphere, &box7(), &cfg, &mut rng).unwrap();
            // The MATLAB-like GA is the slower of the two (rank selection,
            // wide early mutation): measured 0.011 here, DE far below.
            let tol = if cfg.method == Method::Ga { 0.05 } else { 1e-4 };
            assert!(r.f < tol, "{:?}: {}", cfg.method, r.f);
            assert!(r.x.iter().all(|v| (v - 0.7).abs() < 0.15));
            assert!(r.evaluations <= cfg.evaluations_per_run());
            // Elitist (GA) and greedy (DE): the best never gets worse.
            assert!(r.history.windows(2).all(|w| w[1] <= w[0]));
        }
    }

    #[test]
    fn bounds_are_respected_and_fitness_limit_stops() {
        let b = Bounds {
            lo: vec![1.0, 1.0],
            hi: vec![2.0, 3.0],
        };
        for m in [Method::Ga, Method::De] {
            let cfg = OptimConfig {
                method: m,
                ..OptimConfig::paper_ga()
            };
            let mut seen_out = false;
            let mut f = |x: &[f64]| {
                seen_out |= x
                    .iter()
                    .zip(&b.lo)
                    .zip(&b.hi)
                    .any(|((v, l), h)| v < l || v > h);
                x[0] + x[1]
            };
            let r = minimise(&mut f, &b, &cfg, &mut run_rng(3, 0)).unwrap();
            assert!(!seen_out);
            assert!(r.f < 2.1, "{m:?} {}", r.f);
            // Limit 10: the initial population of the box [2, 5] meets it.
            let cfg = OptimConfig {
                fitness_limit: 10.0,
                ..cfg
            };
            let r = minimise(&mut |x: &[f64]| x[0] + x[1], &b, &cfg, &mut run_rng(3, 0)).unwrap();
            assert_eq!(r.generations, 0);
            assert_eq!(r.evaluations, cfg.population);
        }
    }

    #[test]
    fn run_many_is_identical_for_any_thread_count_and_seeded() {
        let cfg = OptimConfig {
            generations: 20,
            ..OptimConfig::paper_ga()
        };
        let b = box7();
        let one = run_many(|| rosen_shifted, &b, &cfg, 5, 42, 1, &Progress::default()).unwrap();
        let two = run_many(|| rosen_shifted, &b, &cfg, 5, 42, 2, &Progress::default()).unwrap();
        let three = run_many(|| rosen_shifted, &b, &cfg, 5, 42, 3, &Progress::default()).unwrap();
        assert_eq!(one, two);
        assert_eq!(one, three);
        let other = run_many(|| rosen_shifted, &b, &cfg, 5, 43, 2, &Progress::default()).unwrap();
        assert_ne!(one, other);
        // Runs differ from each other (distinct streams).
        assert_ne!(one[0].x, one[1].x);
    }

    #[test]
    fn run_many_reports_each_finished_run_with_the_best_so_far() {
        use std::sync::Arc;
        let cfg = OptimConfig {
            generations: 10,
            ..OptimConfig::paper_ga()
        };
        let steps = Arc::new(Mutex::new(Vec::new()));
        let s = steps.clone();
        let p =
            Progress::new(move |st| s.lock().unwrap().push((st.done, st.total, st.to_string())))
                .scoped("identify");
        let runs = run_many(|| rosen_shifted, &box7(), &cfg, 4, 7, 2, &p).unwrap();
        let steps = steps.lock().unwrap();
        let done: Vec<(usize, usize)> = steps.iter().map(|s| (s.0, s.1)).collect();
        assert_eq!(done, [(1, 4), (2, 4), (3, 4), (4, 4)]);
        let best = runs.iter().map(|r| r.f).fold(f64::INFINITY, f64::min);
        assert_eq!(steps[3].2, format!("identify: run 4/4 (best {best:.4})"));
    }

    #[test]
    fn bad_configuration_is_an_error() {
        let mut f = |x: &[f64]| x[0];
        let mut rng = run_rng(0, 0);
        let bad_box = Bounds {
            lo: vec![1.0],
            hi: vec![0.0],
        };
        assert!(minimise(&mut f, &bad_box, &OptimConfig::paper_ga(), &mut rng).is_err());
        let cfg = OptimConfig {
            population: 2,
            ..OptimConfig::paper_ga()
        };
        assert!(minimise(&mut f, &box7(), &cfg, &mut rng).is_err());
        // NaN objective values never win.
        let mut g = |x: &[f64]| if x[0] > 0.5 { f64::NAN } else { x[0] };
        let r = minimise(&mut g, &box7(), &OptimConfig::paper_de(), &mut rng).unwrap();
        assert!(r.f.is_finite() && r.x[0] <= 0.5);
    }
}
