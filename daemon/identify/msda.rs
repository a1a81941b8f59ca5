//! Identification of the MSDA walker (sec. 4.6): m_h, f_h, zeta_h and
//! GLF_1..4 minimising J2 between measured and simulated 1 s RMS curves.
//!
//! Each trial is simulated as it was walked: its own step frequency (f_a),
//! speed, direction and lane, the comfort sensor's position, W_h = the
//! subject's weight (the model's default reading of eq. 11) and a body mass
//! scaled with the subject, m_h,i = m_h x mass_i / mean mass, so that the
//! identified m_h is the body mass of the mean subject, as in the paper's
//! box [0.9, 1.0] x 70.8 kg. The deck is the caller's modal model (the
//! prediction model 405 kg, 7.63 Hz, 1.55 % by default).
//!
//! Simulation: `model::Simulator` at the trial's own rate (80 Hz) with
//! `IdentifyConfig::substeps` RK4 steps per sample, one simulator and one
//! set of buffers per thread.

use super::curve::{j2_pct, mean_curve_into, CurveProcessor, CurveWindow};
use super::optim::{default_threads, minimise, run_many, run_rng, Bounds, OptimConfig, RunResult};
use super::{IdentifyError, MeasuredTrial};
use crate::model::{
    ActuatorWeight, Body, Direction, Harmonics, ModalModel, Path, Prediction, SensorPoint,
    SimConfig, Simulator, StepFrequency, WalkerModel,
};
use crate::progress::Progress;
use serde::{Deserialize, Serialize};

/// Order of the parameter vector everywhere in this module.
pub const PARAM_NAMES: [&str; 7] = ["m_h", "f_h", "zeta_h", "GLF_1", "GLF_2", "GLF_3", "GLF_4"];
/// Their units (damping ratio and load factors are ratios).
pub const PARAM_UNITS: [&str; 7] = ["kg", "Hz", "ratio", "ratio", "ratio", "ratio", "ratio"];

/// The seven MSDA parameters; `m_h_kg` is the body mass of a walker of the
/// trials' mean mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MsdaParams {
    pub m_h_kg: f64,
    pub f_h_hz: f64,
    pub zeta_h: f64,
    pub glf: [f64; 4],
}

impl MsdaParams {
    /// The paper's identified walker (sec. 4.6).
    pub fn paper() -> MsdaParams {
        MsdaParams {
            m_h_kg: 0.93 * 70.8,
            f_h_hz: 1.88,
            zeta_h: 0.234,
            glf: crate::model::walker::IDENTIFIED_GLF,
        }
    }

    pub fn to_vec(&self) -> Vec<f64> {
        let g = self.glf;
        vec![
            self.m_h_kg,
            self.f_h_hz,
            self.zeta_h,
            g[0],
            g[1],
            g[2],
            g[3],
        ]
    }

    pub fn from_slice(x: &[f64]) -> Option<MsdaParams> {
        (x.len() == 7).then(|| MsdaParams {
            m_h_kg: x[0],
            f_h_hz: x[1],
            zeta_h: x[2],
            glf: [x[3], x[4], x[5], x[6]],
        })
    }

    /// The walker model of a subject of `mass_kg` when these parameters
    /// describe a subject of `mean_mass_kg`.
    pub fn walker(&self, mass_kg: f64, mean_mass_kg: f64) -> WalkerModel {
        WalkerModel::Msda {
            body: Body {
                mass_kg: self.m_h_kg * mass_kg / mean_mass_kg,
                frequency_hz: self.f_h_hz,
                damping_ratio: self.zeta_h,
            },
            glf: Harmonics::paper(self.glf),
            weight: ActuatorWeight::Walker { mass_kg },
        }
    }
}

/// The paper's search box (sec. 4.6) for a mean subject mass.
pub fn paper_bounds(mean_mass_kg: f64) -> Bounds {
    Bounds {
        lo: vec![0.9 * mean_mass_kg, 1.5, 0.1, 0.01, 0.01, 0.01, 0.01],
        hi: vec![mean_mass_kg, 3.0, 0.6, 0.30, 0.30, 0.20, 0.20],
    }
}

/// What J2 compares when there are several trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// The paper's (sec. 4.6, fig. 12): the point-wise mean of the measured
    /// curves against ONE representative crossing (the trials' mean mass,
    /// mean step frequency and mean speed, forward, on the mean lane, seen
    /// by the first trial's sensor), over the representative's window.
    /// One simulation per evaluation: the only objective fast enough for the
    /// full 100-run protocol in 30 s on 2 cores. Biased when the trials'
    /// step frequencies spread over the resonance (the mean of detuned
    /// responses is not the response at the mean detuning).
    MeanCurve,
    /// The mean of the measured curves against the mean of the predicted
    /// curves of the same trials, each simulated as walked: exact, n_trials
    /// simulations per evaluation.
    MeanOfTrials,
    /// sqrt(mean_i J2_i^2), J2_i of trial i against its own MTVV, so every
    /// trial weighs the same whatever the subject's mass.
    PerTrial,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileConfig {
    /// Move of each parameter, as a fraction of its box width.
    pub delta_frac: f64,
    /// Generations of the DE that re-optimises the other six parameters
    /// with one held at the moved value (0: others fixed only).
    pub reopt_generations: usize,
    pub reopt_population: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentifyConfig {
    pub objective: Objective,
    pub optim: OptimConfig,
    pub runs: usize,
    /// Runs whose J2 exceeds this (%) are dropped before averaging.
    pub valid_j2_pct: f64,
    pub seed: u64,
    /// 0: all cores.
    pub threads: usize,
    pub window: CurveWindow,
    /// RK4 steps per output sample of the identification simulation.
    pub substeps: u32,
    /// None: the paper's box for the trials' mean mass.
    pub bounds: Option<Bounds>,
    pub profile: ProfileConfig,
    /// Steps `run k/n` and `profile k/14` (the identifiability profiles).
    #[serde(skip)]
    pub progress: Progress,
}

impl Default for IdentifyConfig {
    /// The paper's protocol (population 20, 100 generations, 100 runs,
    /// runs with J2 > 5 % dropped, mean-curve objective) with differential
    /// evolution in place of the GA: at the same budget (bench `identify`,
    /// section `optim`, 20 runs each on the synthetic 18-trial campaign) DE
    /// reached a median J2 of 0.51 % (worst 0.61 %) against 0.68 % (worst
    /// 1.73 %) for the MATLAB-like GA, J2 of the mean parameters 0.58 %
    /// against 1.01 %, and a 5x smaller spread of GLF_4 and 2x of zeta_h,
    /// for 40 400 against 38 400 evaluations. `OptimConfig::paper_ga()`
    /// gives the paper's GA.
    fn default() -> Self {
        IdentifyConfig {
            objective: Objective::MeanCurve,
            optim: OptimConfig::paper_de(),
            runs: 100,
            valid_j2_pct: 5.0,
            seed: 1,
            threads: 0,
            window: CurveWindow::default(),
            substeps: DEFAULT_SUBSTEPS,
            bounds: None,
            profile: ProfileConfig {
                delta_frac: 0.1,
                reopt_generations: 30,
                reopt_population: 16,
            },
            progress: Progress::default(),
        }
    }
}

/// 80 Hz x 2 = 160 RK4 steps per second (h = 1/160 s). Measured (bench
/// `identify`, section `step`, identified walker at 1.9 Hz / 1.3 m/s): the
/// 1 s RMS curve is within 0.029 % of the MTVV of a 1/5120 s step (1.34 %
/// with h = 1/80 s, 0.010 % with 1/240 s) at 68 us per crossing against
/// 100 us for 1/240 s.
pub const DEFAULT_SUBSTEPS: u32 = 2;

struct Prepared {
    label: String,
    mass_kg: f64,
    step: StepFrequency,
    path: Path,
    sensor: [SensorPoint; 1],
    sim: SimConfig,
    n_points: usize,
    measured: Vec<f64>,
}

/// J2 of parameter vectors against a fixed set of trials, with everything
/// the evaluation needs preallocated. Clone one per thread.
#[derive(Clone)]
pub struct TrialEvaluator {
    model: ModalModel,
    trials: std::sync::Arc<[Prepared]>,
    rep: std::sync::Arc<[Prepared]>,
    objective: Objective,
    mean_mass_kg: f64,
    measured_mean: Vec<f64>,
    sim: Simulator,
    out: Prediction,
    procs: Vec<CurveProcessor>,
    curves: Vec<Vec<f64>>,
    mean: Vec<f64>,
    step_s: f64,
}

impl TrialEvaluator {
    pub fn new(
        trials: &[MeasuredTrial],
        model: &ModalModel,
        objective: Objective,
        window: &CurveWindow,
        substeps: u32,
    ) -> Result<TrialEvaluator, IdentifyError> {
        if trials.is_empty() {
            return Err(IdentifyError::NoTrials);
        }
        window.validate()?;
        model.validate()?;
        let mut prepared = Vec::with_capacity(trials.len());
        let mut procs = Vec::with_capacity(trials.len());
        for t in trials {
            let label = t.trial.trial.clone();
            let bad = |what: &str| IdentifyError::BadTrial {
                trial: label.clone(),
                what: what.to_string(),
            };
            let tr = &t.trial;
            if !(tr.mass_kg.is_finite() && tr.mass_kg > 0.0) {
                return Err(bad("mass must be > 0"));
            }
            if !(tr.speed_mps.is_finite() && tr.speed_mps > 0.0) {
                return Err(bad("speed must be > 0"));
            }
            if !(tr.step_hz.is_finite() && tr.step_hz > 0.0) {
                return Err(bad("step frequency must be > 0"));
            }
            let duration = t.duration_s();
            if duration.is_nan() || duration <= 0.0 {
                return Err(bad("exit is not after entry"));
            }
            let n_points = window.n_points(duration);
            let mut proc = CurveProcessor::new(t.sample_rate_hz, &window.band)?;
            let mut measured = Vec::new();
            proc.curve_into(
                &t.signal,
                t.t0_s,
                window.step_s,
                n_points,
                &mut measured,
                &label,
            )?;
            if !measured.iter().any(|&v| v > 0.0) {
                return Err(bad("the measured curve is zero"));
            }
            let t_end = (n_points - 1) as f64 * window.step_s;
            let t_exit_sim = model.span_m / tr.speed_mps;
            prepared.push(Prepared {
                mass_kg: tr.mass_kg,
                step: StepFrequency::Constant { hz: tr.step_hz },
                path: Path::Crossing {
                    speed_mps: tr.speed_mps,
                    lane_y_m: tr.lane_y_m,
                    direction: if tr.forward() {
                        Direction::Forward
                    } else {
                        Direction::Backward
                    },
                },
                sensor: [t.sensor],
                sim: SimConfig {
                    output_rate_hz: t.sample_rate_hz,
                    substeps,
                    samples_per_step: 1,
                    tail_s: (t_end - t_exit_sim).max(0.0) + 2.0 / t.sample_rate_hz,
                },
                n_points,
                measured,
                label,
            });
            procs.push(proc);
        }
        let n = prepared.len() as f64;
        let mean_mass_kg = prepared.iter().map(|p| p.mass_kg).sum::<f64>() / n;
        let mut measured_mean = Vec::new();
        mean_curve_into(prepared.iter().map(|p| &p.measured[..]), &mut measured_mean);
        let mut rep = Vec::new();
        if objective == Objective::MeanCurve {
            let mean = |f: &dyn Fn(&MeasuredTrial) -> f64| trials.iter().map(f).sum::<f64>() / n;
            let speed = mean(&|t| t.trial.speed_mps);
            let fs = trials[0].sample_rate_hz;
            let exit = model.span_m / speed;
            let n_points = window.n_points(exit).min(measured_mean.len());
            measured_mean.truncate(n_points);
            let t_end = (n_points - 1) as f64 * window.step_s;
            rep.push(Prepared {
                label: "representative walker".to_string(),
                mass_kg: mean_mass_kg,
                step: StepFrequency::Constant {
                    hz: mean(&|t| t.trial.step_hz),
                },
                path: Path::Crossing {
                    speed_mps: speed,
                    lane_y_m: mean(&|t| t.trial.lane_y_m),
                    direction: Direction::Forward,
                },
                sensor: [trials[0].sensor],
                sim: SimConfig {
                    output_rate_hz: fs,
                    substeps,
                    samples_per_step: 1,
                    tail_s: (t_end - exit).max(0.0) + 2.0 / fs,
                },
                n_points,
                measured: measured_mean.clone(),
            });
            procs.insert(0, CurveProcessor::new(fs, &window.band)?);
        }
        Ok(TrialEvaluator {
            model: model.clone(),
            curves: vec![Vec::new(); prepared.len().max(1)],
            trials: prepared.into(),
            rep: rep.into(),
            objective,
            mean_mass_kg,
            measured_mean,
            sim: Simulator::new(),
            out: Prediction::default(),
            procs,
            mean: Vec::new(),
            step_s: window.step_s,
        })
    }

    pub fn mean_mass_kg(&self) -> f64 {
        self.mean_mass_kg
    }

    pub fn n_trials(&self) -> usize {
        self.trials.len()
    }

    /// The measured mean curve (the mean-curve objective's target).
    pub fn measured_mean(&self) -> &[f64] {
        &self.measured_mean
    }

    pub fn measured(&self, i: usize) -> Option<&[f64]> {
        self.trials.get(i).map(|p| &p.measured[..])
    }

    /// Simulates every trial with `p` into the per-trial curves.
    fn simulate(&mut self, p: &MsdaParams) -> Result<(), IdentifyError> {
        let set = if self.rep.is_empty() {
            &self.trials
        } else {
            &self.rep
        };
        for (i, t) in set.iter().enumerate() {
            let w = p.walker(t.mass_kg, self.mean_mass_kg);
            self.sim.run(
                &self.model,
                &w,
                &t.step,
                &t.path,
                &t.sensor,
                &t.sim,
                &mut self.out,
            )?;
            self.procs[i].curve_into(
                &self.out.accel[0],
                0.0,
                self.step_s,
                t.n_points,
                &mut self.curves[i],
                &t.label,
            )?;
        }
        Ok(())
    }

    /// Predicted curves for `x` (see [`PARAM_NAMES`]): one per trial, or
    /// the representative walker's alone under [`Objective::MeanCurve`].
    pub fn predicted_curves(&mut self, x: &[f64]) -> Result<Vec<Vec<f64>>, IdentifyError> {
        let p = MsdaParams::from_slice(x)
            .ok_or_else(|| IdentifyError::Config("need 7 parameters".to_string()))?;
        self.simulate(&p)?;
        let k = if self.rep.is_empty() {
            self.trials.len()
        } else {
            1
        };
        Ok(self.curves[..k].to_vec())
    }

    /// J2 (%) of `x` under the evaluator's objective; +inf when the
    /// parameters cannot be simulated (the optimisers treat it as worst).
    pub fn j2(&mut self, x: &[f64]) -> f64 {
        let Some(p) = MsdaParams::from_slice(x) else {
            return f64::INFINITY;
        };
        if self.simulate(&p).is_err() {
            return f64::INFINITY;
        }
        match self.objective {
            Objective::MeanCurve => {
                j2_pct(&self.curves[0], &self.measured_mean).unwrap_or(f64::INFINITY)
            }
            Objective::MeanOfTrials => {
                mean_curve_into(self.curves.iter().map(|c| &c[..]), &mut self.mean);
                j2_pct(&self.mean, &self.measured_mean).unwrap_or(f64::INFINITY)
            }
            Objective::PerTrial => {
                let mut s = 0.0;
                for (c, t) in self.curves.iter().zip(self.trials.iter()) {
                    let j = j2_pct(c, &t.measured).unwrap_or(f64::INFINITY);
                    s += j * j;
                }
                (s / self.trials.len() as f64).sqrt()
            }
        }
    }
}

/// Mean, spread and identifiability of one parameter over the valid runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSummary {
    pub name: String,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// Box width, for reading the spread.
    pub box_width: f64,
    /// std / box width.
    pub rel_spread: f64,
    /// J2 when the parameter moves by -delta and +delta (delta =
    /// `ProfileConfig::delta_frac` x box width) from the mean solution, the
    /// others fixed. A side falling outside the box is NaN.
    pub j2_fixed: [f64; 2],
    /// The same with the other six re-optimised (None if not asked for).
    pub j2_reoptimised: Option<[f64; 2]>,
    /// Smallest J2 increase over the two sides: re-optimised sides minus the
    /// best J2 found, or (no re-optimisation) fixed sides minus the J2 of
    /// the mean solution.
    pub delta_j2: f64,
    pub verdict: Identifiability,
}

/// How well the data constrain a parameter.
///
/// From the profile increase dJ2 (re-optimised when available, which is the
/// honest measure: a parameter that others can compensate is not
/// constrained): `Well` if dJ2 >= 1 point of J2, `Weak` if >= 0.1, else
/// `No`; then one level down if the valid runs spread over more than 20 %
/// of the box (std / width > 0.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Identifiability {
    Well,
    Weak,
    No,
}

impl Identifiability {
    fn judge(delta_j2: f64, rel_spread: f64) -> Identifiability {
        let base = if delta_j2 >= 1.0 {
            Identifiability::Well
        } else if delta_j2 >= 0.1 {
            Identifiability::Weak
        } else {
            Identifiability::No
        };
        if rel_spread > 0.2 {
            match base {
                Identifiability::Well => Identifiability::Weak,
                _ => Identifiability::No,
            }
        } else {
            base
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IdentifyReport {
    pub objective: Objective,
    pub method: super::optim::Method,
    pub n_trials: usize,
    pub mean_mass_kg: f64,
    pub runs: usize,
    pub valid_runs: usize,
    pub valid_j2_pct: f64,
    /// Mean of the valid runs' parameters (of the best run when none is
    /// valid: then `valid_runs` is 0).
    pub params: MsdaParams,
    pub summary: Vec<ParamSummary>,
    pub best_j2_pct: f64,
    pub best_params: MsdaParams,
    /// J2 of `params` (the mean solution is not itself a run's optimum).
    pub mean_params_j2_pct: f64,
    /// Every run's final J2, in run order (fig. 11).
    pub run_j2_pct: Vec<f64>,
    pub evaluations: usize,
    pub bounds: Bounds,
}

/// Identifies the MSDA walker from `trials` on the deck `model`.
pub fn identify_msda(
    trials: &[MeasuredTrial],
    model: &ModalModel,
    cfg: &IdentifyConfig,
) -> Result<IdentifyReport, IdentifyError> {
    if cfg.runs == 0 {
        return Err(IdentifyError::Config("runs must be >= 1".to_string()));
    }
    let proto = TrialEvaluator::new(trials, model, cfg.objective, &cfg.window, cfg.substeps)?;
    let bounds = cfg
        .bounds
        .clone()
        .unwrap_or_else(|| paper_bounds(proto.mean_mass_kg()));
    if bounds.dim() != 7 {
        return Err(IdentifyError::Config(
            "the box must have 7 dimensions".to_string(),
        ));
    }
    let make = || {
        let mut ev = proto.clone();
        move |x: &[f64]| ev.j2(x)
    };
    let results = run_many(
        make,
        &bounds,
        &cfg.optim,
        cfg.runs,
        cfg.seed,
        cfg.threads,
        &cfg.progress,
    )?;
    let evaluations = results.iter().map(|r| r.evaluations).sum();
    let best = results
        .iter()
        .min_by(|a, b| a.f.total_cmp(&b.f))
        .ok_or(IdentifyError::NoTrials)?;
    let valid: Vec<&RunResult> = results.iter().filter(|r| r.f <= cfg.valid_j2_pct).collect();
    let pool: Vec<&RunResult> = if valid.is_empty() {
        vec![best]
    } else {
        valid.clone()
    };
    let k = pool.len() as f64;
    let mean: Vec<f64> = (0..7)
        .map(|i| pool.iter().map(|r| r.x[i]).sum::<f64>() / k)
        .collect();
    let mut ev = proto.clone();
    let j2_mean = ev.j2(&mean);
    let profiles = profile(&proto, &mean, j2_mean, &bounds, cfg)?;
    let summary = (0..7)
        .map(|i| {
            let vals: Vec<f64> = pool.iter().map(|r| r.x[i]).collect();
            let m = mean[i];
            let std = (vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / k).sqrt();
            let (fixed, reopt) = profiles[i];
            // Re-optimised sides are compared with the best optimum found,
            // fixed sides with the point they moved from.
            let (sides, reference) = match reopt {
                Some(r) => (r, best.f.min(j2_mean)),
                None => (fixed, j2_mean),
            };
            let delta_j2 = sides
                .iter()
                .filter(|v| v.is_finite())
                .map(|v| v - reference)
                .fold(f64::INFINITY, f64::min);
            let rel_spread = std / bounds.width(i);
            ParamSummary {
                name: PARAM_NAMES[i].to_string(),
                mean: m,
                std,
                min: vals.iter().copied().fold(f64::INFINITY, f64::min),
                max: vals.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                box_width: bounds.width(i),
                rel_spread,
                j2_fixed: fixed,
                j2_reoptimised: reopt,
                delta_j2,
                verdict: Identifiability::judge(delta_j2, rel_spread),
            }
        })
        .collect();
    let params = MsdaParams::from_slice(&mean).ok_or(IdentifyError::NoTrials)?;
    let best_params = MsdaParams::from_slice(&best.x).ok_or(IdentifyError::NoTrials)?;
    Ok(IdentifyReport {
        objective: cfg.objective,
        method: cfg.optim.method,
        n_trials: proto.n_trials(),
        mean_mass_kg: proto.mean_mass_kg(),
        runs: cfg.runs,
        valid_runs: valid.len(),
        valid_j2_pct: cfg.valid_j2_pct,
        params,
        summary,
        best_j2_pct: best.f,
        best_params,
        mean_params_j2_pct: j2_mean,
        run_j2_pct: results.iter().map(|r| r.f).collect(),
        evaluations,
        bounds,
    })
}

type Profile = ([f64; 2], Option<[f64; 2]>);

/// J2 with parameter i moved by -/+ delta from `x0`: others fixed, and (if
/// configured) others re-optimised by a small seeded DE whose initial
/// population is drawn around nothing in particular but whose result is
/// never allowed to be worse than the fixed value (the fixed point is a
/// feasible candidate). The 14 re-optimisations run in parallel.
fn profile(
    proto: &TrialEvaluator,
    x0: &[f64],
    _j2_0: f64,
    bounds: &Bounds,
    cfg: &IdentifyConfig,
) -> Result<Vec<Profile>, IdentifyError> {
    let pc = &cfg.profile;
    let jobs: Vec<(usize, usize, f64)> = (0..7)
        .flat_map(|i| {
            [-1.0, 1.0]
                .into_iter()
                .enumerate()
                .map(move |(s, sign)| (i, s, x0[i] + sign * pc.delta_frac * bounds.width(i)))
        })
        .collect();
    let threads = if cfg.threads == 0 {
        default_threads()
    } else {
        cfg.threads
    };
    let next = std::sync::atomic::AtomicUsize::new(0);
    let out = std::sync::Mutex::new(vec![(f64::NAN, None::<f64>); jobs.len()]);
    let finished = std::sync::Mutex::new(0usize);
    let sub_cfg = OptimConfig {
        method: super::optim::Method::De,
        population: pc.reopt_population.max(4),
        generations: pc.reopt_generations,
        fitness_limit: f64::NEG_INFINITY,
        ..OptimConfig::paper_de()
    };
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, jobs.len()) {
            s.spawn(|| {
                let mut ev = proto.clone();
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(i, _, v)) = jobs.get(k) else {
                        break;
                    };
                    let mut res = (f64::NAN, None);
                    if v >= bounds.lo[i] && v <= bounds.hi[i] {
                        let mut x = x0.to_vec();
                        x[i] = v;
                        let fixed = ev.j2(&x);
                        res.0 = fixed;
                        if pc.reopt_generations > 0 {
                            let others: Vec<usize> = (0..7).filter(|&j| j != i).collect();
                            let sub = Bounds {
                                lo: others.iter().map(|&j| bounds.lo[j]).collect(),
                                hi: others.iter().map(|&j| bounds.hi[j]).collect(),
                            };
                            let mut f = |y: &[f64]| {
                                for (&j, &yj) in others.iter().zip(y) {
                                    x[j] = yj;
                                }
                                x[i] = v;
                                ev.j2(&x)
                            };
                            let mut rng = run_rng(cfg.seed ^ 0x005e_ed0f_11e5, 1000 + k);
                            let r = minimise(&mut f, &sub, &sub_cfg, &mut rng)
                                .map(|r| r.f)
                                .unwrap_or(f64::INFINITY);
                            res.1 = Some(r.min(fixed));
                        }
                    }
                    if let Ok(mut o) = out.lock() {
                        o[k] = res;
                    }
                    if let Ok(mut n) = finished.lock() {
                        *n += 1;
                        cfg.progress.step("profile", *n, jobs.len(), || None);
                    }
                }
            });
        }
    });
    let o = out
        .into_inner()
        .map_err(|_| IdentifyError::Config("a profile thread panicked".to_string()))?;
    Ok((0..7)
        .map(|i| {
            let (a, b) = (o[2 * i], o[2 * i + 1]);
            let reopt = match (a.1, b.1) {
                (None, None) if pc.reopt_generations == 0 => None,
                _ => Some([a.1.unwrap_or(f64::NAN), b.1.unwrap_or(f64::NAN)]),
            };
            ([a.0, b.0], reopt)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::synthetic::paper_like_campaign;

    fn campaign(crossings: usize, noise: f64) -> Vec<MeasuredTrial> {
        // SYNTHETIC: generated at 5120 Hz with the paper's identified walker
        // and decimated, as the pipeline would capture it.
        paper_like_campaign(
            &ModalModel::prediction(),
            &MsdaParams::paper(),
            crossings,
            noise,
            5,
        )
        .unwrap()
    }

    fn quick(objective: Objective, runs: usize, generations: usize) -> IdentifyConfig {
        IdentifyConfig {
            objective,
            optim: OptimConfig {
                generations,
                ..IdentifyConfig::default().optim
            },
            runs,
            seed: 9,
            profile: ProfileConfig {
                delta_frac: 0.1,
                reopt_generations: 8,
                reopt_population: 12,
            },
            ..IdentifyConfig::default()
        }
    }

    #[test]
    fn truth_fits_and_a_wrong_glf4_does_not() {
        // Independent path: the "measured" side went through a 5120 Hz
        // simulation, the anti-alias decimator and its delay compensation;
        // the predicted side is the 80 Hz identification simulation.
        let trials = campaign(1, 0.0);
        let m = ModalModel::prediction();
        let w = CurveWindow::default();
        let mut ev = TrialEvaluator::new(&trials, &m, Objective::MeanOfTrials, &w, 2).unwrap();
        let x = MsdaParams::paper().to_vec();
        let j = ev.j2(&x);
        assert!(j < 0.5, "J2 at the truth {j}");
        let mut y = x.clone();
        y[6] *= 1.2;
        assert!(ev.j2(&y) > 5.0, "{}", ev.j2(&y));
        let mut pt = TrialEvaluator::new(&trials, &m, Objective::PerTrial, &w, 2).unwrap();
        assert!(pt.j2(&x) < 0.6);
    }

    #[test]
    fn per_trial_j2_is_the_rms_of_single_trial_j2() {
        let trials = campaign(1, 0.02);
        let m = ModalModel::prediction();
        let w = CurveWindow::default();
        let mut x = MsdaParams::paper().to_vec();
        x[2] = 0.35;
        let mut all = TrialEvaluator::new(&trials, &m, Objective::PerTrial, &w, 2).unwrap();
        let mean_mass = all.mean_mass_kg();
        let singles: Vec<f64> = trials
            .iter()
            .map(|t| {
                // Alone, a trial is its own mean subject: scale m_h.
                let mut xi = x.clone();
                xi[0] *= t.trial.mass_kg / mean_mass;
                TrialEvaluator::new(std::slice::from_ref(t), &m, Objective::MeanOfTrials, &w, 2)
                    .unwrap()
                    .j2(&xi)
            })
            .collect();
        let rms = (singles.iter().map(|v| v * v).sum::<f64>() / singles.len() as f64).sqrt();
        assert!((all.j2(&x) - rms).abs() < 1e-9 * rms.max(1.0));
        assert!(rms > 1.0);
    }

    #[test]
    fn representative_walker_equals_mean_of_identical_trials() {
        let m = ModalModel::prediction();
        let t = campaign(1, 0.02).remove(0);
        let trials = vec![t.clone(), t];
        let w = CurveWindow::default();
        let mut x = MsdaParams::paper().to_vec();
        x[1] = 2.4;
        let a = TrialEvaluator::new(&trials, &m, Objective::MeanCurve, &w, 2)
            .unwrap()
            .j2(&x);
        let b = TrialEvaluator::new(&trials, &m, Objective::MeanOfTrials, &w, 2)
            .unwrap()
            .j2(&x);
        assert!((a - b).abs() < 1e-9, "{a} {b}");
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let m = ModalModel::prediction();
        let w = CurveWindow::default();
        assert!(matches!(
            TrialEvaluator::new(&[], &m, Objective::MeanCurve, &w, 2),
            Err(IdentifyError::NoTrials)
        ));
        let mut t = campaign(1, 0.0).remove(0);
        t.trial.mass_kg = -1.0;
        assert!(matches!(
            TrialEvaluator::new(std::slice::from_ref(&t), &m, Objective::MeanCurve, &w, 2),
            Err(IdentifyError::BadTrial { .. })
        ));
        t.trial.mass_kg = 70.0;
        t.signal.truncate(300);
        assert!(matches!(
            TrialEvaluator::new(&[t], &m, Objective::MeanCurve, &w, 2),
            Err(IdentifyError::SignalTooShort { .. })
        ));
        let trials = campaign(1, 0.0);
        let cfg = IdentifyConfig {
            runs: 0,
            ..IdentifyConfig::default()
        };
        assert!(identify_msda(&trials, &m, &cfg).is_err());
    }

    #[test]
    fn identification_is_identical_for_any_thread_count() {
        let trials = campaign(1, 0.02);
        let m = ModalModel::prediction();
        let mut cfg = quick(Objective::MeanCurve, 3, 4);
        cfg.profile.reopt_generations = 2;
        cfg.threads = 1;
        let a = identify_msda(&trials, &m, &cfg).unwrap();
        cfg.threads = 2;
        let b = identify_msda(&trials, &m, &cfg).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn recovers_the_synthetic_walker_reduced_protocol() {
        // SYNTHETIC campaign (12 crossings, noise 0.02 m/s^2), reduced
        // protocol: 4 runs x 30 generations of the default optimiser.
        let trials = campaign(2, 0.02);
        let m = ModalModel::prediction();
        let r = identify_msda(&trials, &m, &quick(Objective::MeanCurve, 4, 30)).unwrap();
        let truth = MsdaParams::paper().to_vec();
        for s in &r.summary {
            eprintln!("{s:?}");
        }
        eprintln!(
            "valid {} best {} mean {}",
            r.valid_runs, r.best_j2_pct, r.mean_params_j2_pct
        );
        assert!(r.valid_runs >= 1);
        assert!(r.mean_params_j2_pct < 5.0, "{}", r.mean_params_j2_pct);
        let err = |i: usize| (r.summary[i].mean - truth[i]).abs() / r.summary[i].box_width;
        // GLF_4 (the resonant harmonic) and zeta_h are recovered closely.
        assert!(err(6) < 0.05, "GLF_4 {}", r.summary[6].mean);
        assert!(err(2) < 0.15, "zeta_h {}", r.summary[2].mean);
        // GLF_4 is identifiable, f_h is not claimed to be.
        assert_ne!(r.summary[6].verdict, Identifiability::No);
        assert_ne!(r.summary[1].verdict, Identifiability::Well);
        assert!(r.summary[6].delta_j2 > r.summary[1].delta_j2);
    }
}
