//! `spanwatch diagnose`: what the embedded simulation gets wrong on a walking
//! campaign, why, and what extending the model gains on held-out subjects.
//!
//! Pure numerics: the caller hands over [`DiagnoseInput`] (every channel of
//! every crossing at the 80 Hz OMA rate, group delay already compensated) and
//! the embedded model ([`ModelSpec`]); nothing here reads files.
//!
//! # Misfit
//!
//! Per trial, on the comfort channel: J2 of the 1 s running RMS exactly as
//! [`super::curve`] defines it (window: entry to exit + 1 s), the MTVV and the
//! peak ratios predicted / measured, and where the misfit sits in time: J2 of
//! the build-up (curve points while the walker is on the span) and of the free
//! decay (exit to exit + [`DiagnoseConfig::decay_window_s`]), both relative to
//! the trial's measured MTVV. Overall: J2 of the point-wise mean measured
//! curve against the mean of the predicted curves of the same trials, each
//! simulated as walked (identify's `MeanOfTrials` objective: subject-to-subject
//! scatter, which no deck model can predict, averages out), and the mean of
//! the per-trial ratios. In frequency: the measured response peak near mode 1
//! (Hann-windowed DFT scan) and the free decay after the walker steps off
//! (`oma::free_decay`, started 0.2 s after exit, zero-phase band-pass around
//! mode 1), each against the same estimate on the model's own prediction of
//! that trial, so that any bias of the estimator cancels.
//!
//! # Decision rules (thresholds in [`DiagnoseConfig`], defaults in brackets)
//!
//! Three stages, each on the model the previous stage left:
//! 1. Sensors. Each mode-1-dominated channel (|phi_1| >= 0.3 and >= 50 % of
//!    its 1-20 Hz energy within 0.8-1.25 f_1) is compared with the modal
//!    amplitude q(t) fitted by least squares to the OTHER reliable channels
//!    (q = sum phi_c y_c / sum phi_c^2, band-passed around f_1): its gain is
//!    sum y_c q / (phi_c sum q^2). The worst channel off by more than
//!    `gain_tol` [15 %] is set aside and the others re-fitted without it (up
//!    to 3 channels): candidate `sensor_gain:<id>`, parameter the channel's
//!    gain, held-out score the mean |ln(gain_test / gain_train)|.
//! 2. Structure, from the free decay (the walker has left: neither HSI nor
//!    the load factor can change it). Decay frequency off the model's by more
//!    than `decay_frequency_tol` [1.5 %]: candidate `structural_frequency`
//!    (mode 1 scaled by the median measured / model decay frequency of the
//!    training trials). Decay damping off by more than `decay_damping_tol`
//!    [25 %]: candidate `structural_damping` (mode 1 damping scaled the same
//!    way).
//!
//!    2b. Physical cause ([`structural`]), when the decay frequency differs
//!    (adopted or not) or the mode-1 shape at the sensors does (evidence
//!    `mode_shape.pattern`, held-out mean |ln gain| x 100 above
//!    `physical.shape_trigger_pp` [1.0]): each physical candidate of the
//!    deck's FE model (one stringer's stiffness, all stringers', deck mass,
//!    bearing stiffness; `crate::updating::localise`, on `physical.structure`,
//!    the configured deck, or the reference, with table 3's values) fitted per
//!    fold to the decay frequency and scored held-out on the comfort J2 and on
//!    the mode-1 shape at the sensors; one consistent candidate is named with
//!    its size and an interval (the folds' jackknife and the spread over FE
//!    models drawn from table 3), several are `ambiguous`. Reported in
//!    [`DiagnoseReport::physical`]; it does not change `causes` or the
//!    extended model.
//! 3. Build-up, only when the model of stage 2 still misfits (overall J2 >
//!    `fits_pct` [5 %] or mean MTVV ratio off by > 10 %): candidates
//!    `load_factor` (one GLF scale, golden section on the training J2) and
//!    `hsi` (moving force -> MSDA walker identified by `identify_msda` with a
//!    reduced budget; MSDA -> the moving force of the walker's own VDLFs,
//!    eq. 14 without the body, with a fitted GLF scale). One is chosen: the
//!    one-parameter `load_factor` unless `hsi` beats it on held-out J2 by the
//!    margin, and `load_factor` only with a scale off 1 by more than
//!    `load_factor_tol` [15 %]; a misfit that a scale within that removes
//!    (held-out J2 <= `fits_pct`) is the subjects' own scatter. The evidence shows why: a load-factor error is a constant ratio
//!    across step frequencies; HSI damping acts at resonance, so the ratio at
//!    resonant step frequencies differs from the off-resonant one.
//!
//! A candidate is adopted only if its held-out J2 (gain: its held-out shape
//! deviation) improves on the current model's by more than
//! max(`margin_pp` [1 point], `margin_rel` [20 %] of the current value): an
//! extra parameter has to pay for itself on data it was not fitted to.
//! Held-out = leave-one-subject-out (leave-one-trial-out with one subject):
//! every stage's parameters are re-fitted without the subject, then its
//! trials are predicted. `causes` = the adopted candidates; none adopted:
//! `none` when the embedded model's J2 is within `fits_pct` (or its excess
//! is subject scatter, above), else `unexplained`.

use super::curve::{j2_pct, mean_curve, CurveProcessor, CurveWindow};
use super::msda::{identify_msda, IdentifyConfig, Objective, ProfileConfig};
use super::optim::OptimConfig;
use super::{IdentifyError, MeasuredTrial};
use crate::campaign::{Sensor, Trial};
use crate::dsp::{butter, BandKind, Sos, SosFilter};
use crate::model::transfer::{vdlf, vdlf_phase};
use crate::model::{
    iso10137_dlf, ActuatorWeight, Body, Direction, Harmonics, ModalModel, ModelError, Path,
    Prediction, SensorPoint, SimConfig, Simulator, StepFrequency, WalkerModel, GRAVITY,
};
use crate::oma::{free_decay, FreeDecayConfig};
use crate::pipeline::capture::TrialCapture;
use crate::progress::Progress;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

mod structural;
pub use structural::{PhysicalCandidate, PhysicalCause, PhysicalConfig};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DiagnoseError {
    #[error("no usable trials ({0})")]
    NoTrials(String),
    #[error("comfort channel {0} is not among the channels with a position")]
    NoComfortChannel(String),
    #[error("held-out scoring needs at least two trials")]
    TooFewForHeldOut,
    #[error("invalid diagnose configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Identify(#[from] IdentifyError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Dsp(#[from] crate::dsp::DspError),
}

/// A channel with its position on the deck (vertical sensors only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Channel {
    pub id: String,
    pub sensor: SensorPoint,
}

/// One crossing, every channel.
#[derive(Debug, Clone, PartialEq)]
pub struct DiagnoseTrial {
    pub trial: Trial,
    pub sample_rate_hz: f64,
    /// First sample's time after entry (s), decimator delay compensated (see
    /// [`MeasuredTrial::t0_s`]).
    pub t0_s: f64,
    /// One signal per [`DiagnoseInput::channels`] entry (m/s^2).
    pub signals: Vec<Vec<f64>>,
}

impl DiagnoseTrial {
    fn exit_s(&self) -> f64 {
        self.trial.exit_ns.saturating_sub(self.trial.enter_ns) as f64 * 1e-9
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct DiagnoseInput {
    pub channels: Vec<Channel>,
    /// Index of the comfort channel in `channels`.
    pub comfort: usize,
    pub trials: Vec<DiagnoseTrial>,
}

impl DiagnoseInput {
    /// From the pipeline's trial captures. `capture_ids` names the capture
    /// columns, `layout` gives positions (channels without a position or
    /// not vertical are left out), `group_delay_s` is the decimator's delay
    /// at mode 1, subtracted from each capture's t0. Interrupted captures
    /// are skipped; the second value lists what was skipped and why.
    pub fn from_captures(
        captures: &[&TrialCapture],
        capture_ids: &[String],
        layout: &[Sensor],
        comfort_id: &str,
        group_delay_s: f64,
    ) -> Result<(DiagnoseInput, Vec<String>), DiagnoseError> {
        let mut cols = Vec::new();
        let mut channels = Vec::new();
        for (k, id) in capture_ids.iter().enumerate() {
            if let Some(s) = layout
                .iter()
                .find(|s| &s.id == id && s.has_geometry() && s.axis == "z")
            {
                cols.push(k);
                channels.push(Channel {
                    id: id.clone(),
                    sensor: SensorPoint {
                        x_m: s.x_m,
                        y_m: s.y_m,
                    },
                });
            }
        }
        let comfort = channels
            .iter()
            .position(|c| c.id == comfort_id)
            .ok_or_else(|| DiagnoseError::NoComfortChannel(comfort_id.to_string()))?;
        let mut skipped = Vec::new();
        let mut trials = Vec::new();
        for c in captures {
            if c.interrupted {
                skipped.push(format!("{}: capture interrupted by a gap", c.trial.trial));
                continue;
            }
            if c.n_channels != capture_ids.len() {
                skipped.push(format!("{}: channel count differs", c.trial.trial));
                continue;
            }
            trials.push(DiagnoseTrial {
                trial: c.trial.clone(),
                sample_rate_hz: c.sample_rate_hz,
                t0_s: c.t0_s - group_delay_s,
                signals: cols.iter().map(|&k| c.channel(k)).collect(),
            });
        }
        Ok((
            DiagnoseInput {
                channels,
                comfort,
                trials,
            },
            skipped,
        ))
    }
}

/// The walker of a model under diagnosis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WalkerSpec {
    /// ISO 10137 moving force at the trial's step frequency, W = the
    /// walker's weight, DLFs times `glf_scale`.
    IsoMovingForce { glf_scale: f64 },
    /// MSDA walker (eqs. 10-12): body `body_mass_factor` x the walker's
    /// mass; GLFs times `glf_scale`.
    Msda {
        body_mass_factor: f64,
        frequency_hz: f64,
        damping_ratio: f64,
        glf: [f64; 4],
        glf_scale: f64,
        /// W_h = m_h g instead of the walker's weight.
        actuator_weight_body: bool,
    },
    /// The force an MSD body with these GLFs puts on a rigid deck (eq. 14,
    /// VDLFs and G_H phase lag at the step frequency), without the body on
    /// the deck: no interaction.
    VdlfMovingForce {
        body_mass_factor: f64,
        frequency_hz: f64,
        damping_ratio: f64,
        glf: [f64; 4],
        glf_scale: f64,
    },
}

impl WalkerSpec {
    /// The config's embedded MSDA walker.
    pub fn from_config(w: &crate::config::WalkerConfig) -> WalkerSpec {
        WalkerSpec::Msda {
            body_mass_factor: w.body_mass_factor,
            frequency_hz: w.frequency_hz,
            damping_ratio: w.damping_ratio,
            glf: w.glf,
            glf_scale: 1.0,
            actuator_weight_body: w.actuator_weight == "body",
        }
    }

    fn glf_scale(&self) -> f64 {
        match self {
            WalkerSpec::IsoMovingForce { glf_scale }
            | WalkerSpec::Msda { glf_scale, .. }
            | WalkerSpec::VdlfMovingForce { glf_scale, .. } => *glf_scale,
        }
    }

    fn with_glf_scale(&self, s: f64) -> WalkerSpec {
        let mut w = self.clone();
        match &mut w {
            WalkerSpec::IsoMovingForce { glf_scale }
            | WalkerSpec::Msda { glf_scale, .. }
            | WalkerSpec::VdlfMovingForce { glf_scale, .. } => *glf_scale = s,
        }
        w
    }

    /// The walker model of `trial` (its mass and step frequency).
    pub fn walker(&self, trial: &Trial) -> Result<WalkerModel, ModelError> {
        let m = trial.mass_kg;
        Ok(match self {
            WalkerSpec::IsoMovingForce { glf_scale } => WalkerModel::MovingForce {
                weight_n: m * GRAVITY,
                dlf: Harmonics::paper(iso10137_dlf(trial.step_hz)?.map(|v| v * glf_scale)),
            },
            WalkerSpec::Msda {
                body_mass_factor,
                frequency_hz,
                damping_ratio,
                glf,
                glf_scale,
                actuator_weight_body,
            } => WalkerModel::Msda {
                body: Body {
                    mass_kg: body_mass_factor * m,
                    frequency_hz: *frequency_hz,
                    damping_ratio: *damping_ratio,
                },
                glf: Harmonics::paper(glf.map(|v| v * glf_scale)),
                weight: if *actuator_weight_body {
                    ActuatorWeight::BodyMass
                } else {
                    ActuatorWeight::Walker { mass_kg: m }
                },
            },
            WalkerSpec::VdlfMovingForce {
                body_mass_factor,
                frequency_hz,
                damping_ratio,
                glf,
                glf_scale,
            } => {
                let body = Body {
                    mass_kg: body_mass_factor * m,
                    frequency_hz: *frequency_hz,
                    damping_ratio: *damping_ratio,
                };
                let g = glf.map(|v| v * glf_scale);
                let v = vdlf(&body, &g, trial.step_hz);
                let lag = vdlf_phase(&body, trial.step_hz);
                let base = Harmonics::paper(g);
                WalkerModel::MovingForce {
                    weight_n: m * GRAVITY,
                    dlf: Harmonics {
                        factors: v,
                        phases_rad: std::array::from_fn(|i| base.phases_rad[i] + lag[i] + PI),
                    },
                }
            }
        })
    }
}

/// A model of the measurements: deck, walker, and the measurement chain's
/// gain per channel (predictions are multiplied by it; absent = 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSpec {
    pub structure: ModalModel,
    pub walker: WalkerSpec,
    pub sensor_gains: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnoseConfig {
    /// Overall J2 (%) at or below which the model fits.
    pub fits_pct: f64,
    /// Adoption margin: held-out improvement > max(margin_pp, margin_rel x
    /// current).
    pub margin_pp: f64,
    pub margin_rel: f64,
    pub decay_frequency_tol: f64,
    pub decay_damping_tol: f64,
    pub gain_tol: f64,
    /// Mode-1-dominated channels: |phi_1| at least this...
    pub min_phi: f64,
    /// ...and at least this fraction of the 1-20 Hz energy near mode 1.
    pub mode1_energy_fraction: f64,
    /// A trial is resonant when a step harmonic is within this relative
    /// distance of mode 1.
    pub resonance_tol: f64,
    /// The MTVV ratio varies with resonance when resonant / off-resonant
    /// differ by more than this (relative).
    pub trend_tol: f64,
    /// `load_factor` needs a fitted GLF scale off 1 by more than this: the
    /// GLFs of individual walkers scatter by ~8 % (sd) about the population
    /// (the synth default, in line with the paper's parametric ranges), so
    /// a few subjects' mean can sit 5-10 % off without any model error.
    pub load_factor_tol: f64,
    pub decay_window_s: f64,
    /// The reduced identification protocol for the `hsi` candidate.
    pub hsi: IdentifyConfig,
    pub golden_iterations: usize,
    /// RK4 steps per 80 Hz sample.
    pub substeps: u32,
    /// Stage 2b, the physical cause of a structural frequency change.
    #[serde(default)]
    pub physical: PhysicalConfig,
    /// A step per held-out fold of each candidate (`held-out hsi: fold k/n`)
    /// and the `hsi` identifications' runs.
    #[serde(skip)]
    pub progress: Progress,
}

impl Default for DiagnoseConfig {
    /// Reduced `hsi` protocol: 2 DE runs x 25 generations x 16 (832
    /// evaluations per fold) under the exact mean-of-trials objective, no
    /// identifiability profiles. `spanwatch identify` runs the full one.
    fn default() -> Self {
        DiagnoseConfig {
            fits_pct: 5.0,
            margin_pp: 1.0,
            margin_rel: 0.2,
            decay_frequency_tol: 0.015,
            decay_damping_tol: 0.25,
            gain_tol: 0.15,
            min_phi: 0.3,
            mode1_energy_fraction: 0.5,
            resonance_tol: 0.025,
            trend_tol: 0.15,
            load_factor_tol: 0.15,
            decay_window_s: 3.0,
            hsi: IdentifyConfig {
                objective: Objective::MeanOfTrials,
                optim: OptimConfig {
                    population: 16,
                    generations: 25,
                    ..OptimConfig::paper_de()
                },
                runs: 2,
                seed: 1,
                threads: 0,
                profile: ProfileConfig {
                    delta_frac: 0.1,
                    reopt_generations: 0,
                    reopt_population: 4,
                },
                ..IdentifyConfig::default()
            },
            golden_iterations: 24,
            substeps: 2,
            physical: PhysicalConfig::default(),
            progress: Progress::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Misfit {
    /// J2 (%) of the mean curves.
    pub rmse_pct: f64,
    /// Mean of predicted / measured MTVV.
    pub mtvv_ratio: f64,
    /// Mean of predicted / measured peak.
    pub peak_ratio: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evidence {
    pub id: String,
    pub measured: String,
    pub value: f64,
    /// The model's value (or the comparison value the verdict is against).
    pub model_value: f64,
    pub verdict: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    pub name: String,
    pub value: f64,
    /// The embedded model's value.
    pub before: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateResult {
    pub id: String,
    /// Fitted on all trials.
    pub parameters: Vec<Param>,
    /// Held-out score before (the model it would extend) and with it:
    /// comfort J2 (%), or for a sensor gain the mean |ln ratio| x 100.
    pub held_out_before: f64,
    pub held_out_after: f64,
    pub adopted: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialMisfit {
    pub trial: String,
    pub subject: String,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub rmse_pct: f64,
    pub build_up_pct: f64,
    pub free_decay_pct: f64,
    pub mtvv_ratio: f64,
    pub peak_ratio: f64,
    pub decay_frequency_hz: Option<f64>,
    pub decay_damping_ratio: Option<f64>,
    /// J2 (%) of the extended model fitted without this trial's subject.
    pub held_out_rmse_pct: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExtendedModel {
    pub model: ModelSpec,
    pub parameters: Vec<Param>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnoseReport {
    pub n_trials: usize,
    pub n_subjects: usize,
    pub held_out: String,
    pub causes: Vec<String>,
    pub evidence: Vec<Evidence>,
    pub candidates: Vec<CandidateResult>,
    pub base_model: ModelSpec,
    pub extended_model: ExtendedModel,
    pub misfit_before: Misfit,
    pub misfit_after_held_out: Misfit,
    /// Stage 2b: what in the structure changed, when the free decay's
    /// frequency or the mode-1 shape differs from the model's (null
    /// otherwise).
    pub physical: Option<PhysicalCause>,
    pub trials: Vec<TrialMisfit>,
    pub config: DiagnoseConfig,
    /// The curves behind the misfits, for the report's figures; not in the
    /// JSON (they are the measurement and two simulations again).
    #[serde(skip)]
    pub curves: DiagnoseCurves,
}

/// Comfort-channel 1 s running RMS curves of every trial, sampled every
/// `step_s` from the walker's entry through the free decay (exit +
/// [`DiagnoseConfig::decay_window_s`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DiagnoseCurves {
    pub step_s: f64,
    pub trials: Vec<TrialCurves>,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrialCurves {
    pub trial: String,
    pub subject: String,
    pub step_hz: f64,
    /// Walker on the span (s after entry).
    pub exit_s: f64,
    /// Points of the J2 window (entry to exit + 1 s); J2 and the MTVV are
    /// taken over these.
    pub n_j2: usize,
    pub measured: Vec<f64>,
    /// The embedded model.
    pub before: Vec<f64>,
    /// The extended model fitted without this trial's subject (the
    /// embedded model again when nothing was adopted).
    pub after_held_out: Vec<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Candidate {
    Gain(usize),
    Frequency,
    Damping,
    LoadFactor,
    Hsi,
}

/// Measured side of one trial, computed once.
struct Prep {
    exit_s: f64,
    n_std: usize,
    n_long: usize,
    curve: Vec<f64>,
    mtvv: f64,
    peak: f64,
    decay: Option<(f64, f64)>,
    peak_hz: Option<f64>,
    /// Zero-phase mode-1 band signal of every channel over [entry, exit +
    /// decay window].
    band: Vec<Vec<f64>>,
    /// Energy fraction near mode 1 per channel.
    mode1_fraction: Vec<f64>,
}

/// Predicted side of one trial.
#[derive(Clone)]
struct Pred {
    curve: Vec<f64>,
    mtvv: f64,
    peak: f64,
    decay: Option<(f64, f64)>,
    peak_hz: Option<f64>,
}

const DECAY_DELAY_S: f64 = 0.2;

fn zero_phase(sos: &Sos, x: &[f64]) -> Vec<f64> {
    let mut f = SosFilter::new(sos);
    let mut y: Vec<f64> = x.iter().map(|&v| f.process_sample(v)).collect();
    f.reset();
    y.reverse();
    for v in &mut y {
        *v = f.process_sample(*v);
    }
    y.reverse();
    y
}

/// Frequency of the largest Hann-windowed DFT magnitude in [lo, hi] (0.01 Hz
/// grid, parabolic refinement).
fn spectral_peak(x: &[f64], fs: f64, lo: f64, hi: f64) -> Option<f64> {
    let n = x.len();
    if n < 16 {
        return None;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let w: Vec<f64> = (0..n)
        .map(|k| (x[k] - mean) * (0.5 - 0.5 * (2.0 * PI * k as f64 / (n - 1) as f64).cos()))
        .collect();
    let step = 0.01;
    let m = ((hi - lo) / step).floor() as usize + 1;
    let mag: Vec<f64> = (0..m)
        .map(|i| {
            let f = lo + i as f64 * step;
            let (mut re, mut im) = (0.0, 0.0);
            for (k, v) in w.iter().enumerate() {
                let a = 2.0 * PI * f * k as f64 / fs;
                re += v * a.cos();
                im -= v * a.sin();
            }
            re.hypot(im)
        })
        .collect();
    let i = (0..m).max_by(|&a, &b| mag[a].total_cmp(&mag[b]))?;
    let mut f = lo + i as f64 * step;
    if i > 0 && i + 1 < m {
        let (a, b, c) = (mag[i - 1], mag[i], mag[i + 1]);
        let den = a - 2.0 * b + c;
        if den < 0.0 {
            f += step * (0.5 * (a - c) / den).clamp(-0.5, 0.5);
        }
    }
    Some(f)
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

struct Engine<'a> {
    input: &'a DiagnoseInput,
    base: ModelSpec,
    cfg: &'a DiagnoseConfig,
    preps: Vec<Prep>,
    fs: f64,
    /// f_1 of the base structure.
    f1: f64,
    window: CurveWindow,
    comfort_sos: Sos,
    mode1_sos: Sos,
    /// Base-model decay fits per trial (the reference the structural
    /// parameters are scaled against).
    base_decay: Vec<Option<(f64, f64)>>,
    reliable: Vec<bool>,
    flagged: Vec<usize>,
}

impl<'a> Engine<'a> {
    fn new(
        input: &'a DiagnoseInput,
        base: &ModelSpec,
        cfg: &'a DiagnoseConfig,
    ) -> Result<Engine<'a>, DiagnoseError> {
        base.structure.validate()?;
        let f1 = base
            .structure
            .modes
            .first()
            .map(|m| m.frequency_hz)
            .ok_or_else(|| DiagnoseError::Config("the model has no mode".into()))?;
        let fs = input
            .trials
            .first()
            .map(|t| t.sample_rate_hz)
            .ok_or_else(|| DiagnoseError::NoTrials("none given".into()))?;
        if input.trials.iter().any(|t| t.sample_rate_hz != fs) {
            return Err(DiagnoseError::NoTrials("trials at different rates".into()));
        }
        if input.comfort >= input.channels.len() {
            return Err(DiagnoseError::NoComfortChannel(format!(
                "index {}",
                input.comfort
            )));
        }
        let band_hi = (1.25 * f1).min(0.45 * fs);
        let mode1_sos = butter(2, BandKind::BandPass(0.8 * f1, band_hi), fs)?;
        let broad_sos = butter(2, BandKind::BandPass(1.0, 20.0f64.min(0.45 * fs)), fs)?;
        let window = cfg.hsi.window;
        let comfort_sos = butter(
            window.band.order,
            BandKind::BandPass(window.band.low_hz, window.band.high_hz),
            fs,
        )?;
        let long = CurveWindow {
            after_exit_s: cfg.decay_window_s.max(window.after_exit_s),
            ..window
        };
        let mut proc = CurveProcessor::new(fs, &window.band)?;
        let mut preps = Vec::new();
        for t in &input.trials {
            let label = &t.trial.trial;
            let exit_s = t.exit_s();
            if exit_s.is_nan() || exit_s <= 0.0 || t.signals.len() != input.channels.len() {
                return Err(DiagnoseError::NoTrials(format!(
                    "{label}: no exit after entry or wrong channel count"
                )));
            }
            let n_std = window.n_points(exit_s);
            let n_long = long.n_points(exit_s);
            let sig = &t.signals[input.comfort];
            let mut curve = Vec::new();
            proc.curve_into(sig, t.t0_s, window.step_s, n_long, &mut curve, label)?;
            let mtvv = curve[..n_std].iter().copied().fold(0.0, f64::max);
            if mtvv.is_nan() || mtvv <= 0.0 {
                return Err(DiagnoseError::NoTrials(format!("{label}: zero response")));
            }
            let i0 = (((-t.t0_s) * fs).round().max(0.0)) as usize;
            let i_end =
                (((exit_s + long.after_exit_s - t.t0_s) * fs).round() as usize).min(sig.len());
            let i_peak_end =
                (((exit_s + window.after_exit_s - t.t0_s) * fs).round() as usize).min(sig.len());
            let peak = band_peak(&comfort_sos, sig, i0, i_peak_end);
            let comfort_band = zero_phase(&mode1_sos, &sig[..i_end]);
            let decay = decay_fit(
                &comfort_band,
                fs,
                ((exit_s + DECAY_DELAY_S - t.t0_s) * fs) as usize,
            );
            let peak_hz = spectral_peak(&sig[i0..i_end], fs, 0.8 * f1, band_hi);
            let mut band = Vec::new();
            let mut mode1_fraction = Vec::new();
            for s in &t.signals {
                let seg = &s[..i_end.min(s.len())];
                let b = zero_phase(&mode1_sos, seg);
                let w = zero_phase(&broad_sos, seg);
                let eb: f64 = b[i0.min(b.len())..].iter().map(|v| v * v).sum();
                let ew: f64 = w[i0.min(w.len())..].iter().map(|v| v * v).sum();
                mode1_fraction.push(if ew > 0.0 { eb / ew } else { 0.0 });
                band.push(b[i0.min(b.len())..].to_vec());
            }
            preps.push(Prep {
                exit_s,
                n_std,
                n_long,
                curve,
                mtvv,
                peak,
                decay,
                peak_hz,
                band,
                mode1_fraction,
            });
        }
        let nch = input.channels.len();
        let reliable: Vec<bool> = (0..nch)
            .map(|c| {
                let s = input.channels[c].sensor;
                let phi = base.structure.phi(0, s.x_m, s.y_m).abs();
                let frac = mean(preps.iter().map(|p| p.mode1_fraction[c]));
                phi >= cfg.min_phi && frac >= cfg.mode1_energy_fraction
            })
            .collect();
        let mut e = Engine {
            input,
            base: base.clone(),
            cfg,
            preps,
            fs,
            f1,
            window,
            comfort_sos,
            mode1_sos,
            base_decay: Vec::new(),
            reliable,
            flagged: Vec::new(),
        };
        let all: Vec<usize> = (0..input.trials.len()).collect();
        e.base_decay = e
            .predict(&e.base, &all, true)?
            .into_iter()
            .map(|p| p.decay)
            .collect();
        Ok(e)
    }

    fn comfort_gain(&self, spec: &ModelSpec) -> f64 {
        spec.sensor_gains
            .get(&self.input.channels[self.input.comfort].id)
            .copied()
            .unwrap_or(1.0)
    }

    /// Predictions of trials `idx` on the comfort channel.
    fn predict(
        &self,
        spec: &ModelSpec,
        idx: &[usize],
        full: bool,
    ) -> Result<Vec<Pred>, DiagnoseError> {
        let mut sim = Simulator::new();
        let mut out = Prediction::default();
        let mut proc = CurveProcessor::new(self.fs, &self.cfg.hsi.window.band)?;
        let gain = self.comfort_gain(spec);
        let sensor = [self.input.channels[self.input.comfort].sensor];
        let mut res = Vec::with_capacity(idx.len());
        for &i in idx {
            let t = &self.input.trials[i];
            let p = &self.preps[i];
            let tr = &t.trial;
            let walker = spec.walker.walker(tr)?;
            let t_end = (p.n_long - 1) as f64 * self.window.step_s;
            let t_exit_sim = spec.structure.span_m / tr.speed_mps;
            let sc = SimConfig {
                output_rate_hz: self.fs,
                substeps: self.cfg.substeps,
                samples_per_step: 1,
                tail_s: (t_end - t_exit_sim).max(0.0) + 2.0 / self.fs,
            };
            sim.run(
                &spec.structure,
                &walker,
                &StepFrequency::Constant { hz: tr.step_hz },
                &Path::Crossing {
                    speed_mps: tr.speed_mps,
                    lane_y_m: tr.lane_y_m,
                    direction: if tr.forward() {
                        Direction::Forward
                    } else {
                        Direction::Backward
                    },
                },
                &sensor,
                &sc,
                &mut out,
            )?;
            let mut sig = std::mem::take(&mut out.accel[0]);
            for v in &mut sig {
                *v *= gain;
            }
            let mut curve = Vec::new();
            proc.curve_into(
                &sig,
                0.0,
                self.window.step_s,
                p.n_long,
                &mut curve,
                &tr.trial,
            )?;
            let mtvv = curve[..p.n_std].iter().copied().fold(0.0, f64::max);
            let (decay, peak, peak_hz) = if full {
                let i_peak_end = (((p.exit_s + self.window.after_exit_s) * self.fs).round()
                    as usize)
                    .min(sig.len());
                let i_end = ((t_end * self.fs).round() as usize + 1).min(sig.len());
                let band = zero_phase(&self.mode1_sos, &sig[..i_end]);
                (
                    decay_fit(
                        &band,
                        self.fs,
                        ((p.exit_s + DECAY_DELAY_S) * self.fs) as usize,
                    ),
                    band_peak(&self.comfort_sos, &sig, 0, i_peak_end),
                    spectral_peak(
                        &sig[..i_end],
                        self.fs,
                        0.8 * self.f1,
                        (1.25 * self.f1).min(0.45 * self.fs),
                    ),
                )
            } else {
                (None, f64::NAN, None)
            };
            res.push(Pred {
                curve,
                mtvv,
                peak,
                decay,
                peak_hz,
            });
            out.accel[0] = sig;
        }
        Ok(res)
    }

    /// J2 of the mean curves of `idx` (standard window).
    fn j2_of(&self, preds: &[Pred], idx: &[usize]) -> f64 {
        let m: Vec<&[f64]> = idx
            .iter()
            .map(|&i| &self.preps[i].curve[..self.preps[i].n_std])
            .collect();
        let p: Vec<&[f64]> = preds
            .iter()
            .zip(idx)
            .map(|(p, &i)| &p.curve[..self.preps[i].n_std])
            .collect();
        j2_pct(&mean_curve(&p), &mean_curve(&m)).unwrap_or(f64::INFINITY)
    }

    fn misfit(&self, preds: &[Pred], idx: &[usize]) -> Misfit {
        Misfit {
            rmse_pct: self.j2_of(preds, idx),
            mtvv_ratio: mean(
                preds
                    .iter()
                    .zip(idx)
                    .map(|(p, &i)| p.mtvv / self.preps[i].mtvv),
            ),
            peak_ratio: mean(
                preds
                    .iter()
                    .zip(idx)
                    .filter(|(p, _)| p.peak.is_finite())
                    .map(|(p, &i)| p.peak / self.preps[i].peak),
            ),
        }
    }

    /// Gains of every channel against the modal amplitude from the reliable
    /// channels not in `exclude` (and not the channel itself), over `idx`.
    fn shape_gains(&self, idx: &[usize], exclude: &[usize]) -> Vec<f64> {
        let ch = &self.input.channels;
        let phi: Vec<f64> = ch
            .iter()
            .map(|c| self.base.structure.phi(0, c.sensor.x_m, c.sensor.y_m))
            .collect();
        let used: Vec<usize> = (0..ch.len())
            .filter(|c| self.reliable[*c] && !exclude.contains(c))
            .collect();
        (0..ch.len())
            .map(|c| {
                let others: Vec<usize> = used.iter().copied().filter(|&k| k != c).collect();
                let den: f64 = others.iter().map(|&k| phi[k] * phi[k]).sum();
                if den <= 0.0 || phi[c] == 0.0 {
                    return f64::NAN;
                }
                let (mut a, mut b) = (0.0, 0.0);
                for &i in idx {
                    let band = &self.preps[i].band;
                    let n = others
                        .iter()
                        .map(|&k| band[k].len())
                        .fold(band[c].len(), usize::min);
                    for (s, &y) in band[c][..n].iter().enumerate() {
                        let q = others.iter().map(|&k| phi[k] * band[k][s]).sum::<f64>() / den;
                        a += y * q;
                        b += q * q;
                    }
                }
                if b > 0.0 {
                    a / (phi[c] * b)
                } else {
                    f64::NAN
                }
            })
            .collect()
    }

    /// Stage 1: channels whose gain disagrees with the others' mode shape.
    fn flag_channels(&mut self) -> Vec<f64> {
        let all: Vec<usize> = (0..self.input.trials.len()).collect();
        let mut flagged = Vec::new();
        let mut gains = self.shape_gains(&all, &flagged);
        for _ in 0..3 {
            let worst = (0..gains.len())
                .filter(|c| self.reliable[*c] && !flagged.contains(c) && gains[*c].is_finite())
                .max_by(|&a, &b| gains[a].ln().abs().total_cmp(&gains[b].ln().abs()));
            match worst {
                Some(w) if (gains[w] - 1.0).abs() > self.cfg.gain_tol => {
                    flagged.push(w);
                    gains = self.shape_gains(&all, &flagged);
                }
                _ => break,
            }
        }
        // A channel flagged first may look fine once a worse one is out.
        flagged.retain(|&c| (gains[c] - 1.0).abs() > self.cfg.gain_tol);
        self.flagged = flagged;
        gains
    }

    /// Fits the candidates `set` (in stage order) on `train`.
    fn fit(&self, set: &[Candidate], train: &[usize]) -> Result<ModelSpec, DiagnoseError> {
        let mut spec = self.base.clone();
        let ch = &self.input.channels;
        if set.iter().any(|c| matches!(c, Candidate::Gain(_))) {
            let g = self.shape_gains(train, &self.flagged);
            for c in set {
                if let Candidate::Gain(k) = c {
                    if g[*k].is_finite() && g[*k] > 0.0 {
                        spec.sensor_gains.insert(ch[*k].id.clone(), g[*k]);
                    }
                }
            }
        }
        let ratio = |pick: fn((f64, f64)) -> f64| {
            let mut r: Vec<f64> = train
                .iter()
                .filter_map(|&i| match (self.preps[i].decay, self.base_decay[i]) {
                    (Some(m), Some(p)) if pick(p) > 0.0 => Some(pick(m) / pick(p)),
                    _ => None,
                })
                .collect();
            median(&mut r)
        };
        if set.contains(&Candidate::Frequency) {
            if let Some(r) = ratio(|d| d.0) {
                spec.structure.modes[0].frequency_hz *= r;
            }
        }
        if set.contains(&Candidate::Damping) {
            if let Some(r) = ratio(|d| d.1) {
                spec.structure.modes[0].damping_ratio *= r;
            }
        }
        if set.contains(&Candidate::LoadFactor) {
            let s = self.golden_scale(&spec, train)?;
            spec.walker = spec.walker.with_glf_scale(s);
        }
        if set.contains(&Candidate::Hsi) {
            spec.walker = self.fit_hsi(&spec, train)?;
        }
        Ok(spec)
    }

    /// GLF scale minimising the training J2, golden section on ln(scale)
    /// over [1/4, 4].
    fn golden_scale(&self, spec: &ModelSpec, train: &[usize]) -> Result<f64, DiagnoseError> {
        let s0 = spec.walker.glf_scale();
        let f = |ln_s: f64| -> Result<f64, DiagnoseError> {
            let mut sp = spec.clone();
            sp.walker = spec.walker.with_glf_scale(s0 * ln_s.exp());
            let p = self.predict(&sp, train, false)?;
            Ok(self.j2_of(&p, train))
        };
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let (mut a, mut b) = (0.25f64.ln(), 4f64.ln());
        let mut c = b - g * (b - a);
        let mut d = a + g * (b - a);
        let (mut fc, mut fd) = (f(c)?, f(d)?);
        for _ in 0..self.cfg.golden_iterations {
            if fc < fd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = f(c)?;
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = f(d)?;
            }
        }
        Ok(s0 * (0.5 * (a + b)).exp())
    }

    fn fit_hsi(&self, spec: &ModelSpec, train: &[usize]) -> Result<WalkerSpec, DiagnoseError> {
        match &spec.walker {
            WalkerSpec::IsoMovingForce { .. } | WalkerSpec::VdlfMovingForce { .. } => {
                let gain = self.comfort_gain(spec);
                let c = self.input.comfort;
                let trials: Vec<MeasuredTrial> = train
                    .iter()
                    .map(|&i| {
                        let t = &self.input.trials[i];
                        MeasuredTrial {
                            trial: t.trial.clone(),
                            sample_rate_hz: t.sample_rate_hz,
                            signal: t.signals[c].iter().map(|v| v / gain).collect(),
                            t0_s: t.t0_s,
                            sensor: self.input.channels[c].sensor,
                        }
                    })
                    .collect();
                let mut icfg = self.cfg.hsi.clone();
                icfg.substeps = self.cfg.substeps;
                icfg.progress = self.cfg.progress.scoped("hsi identification");
                let r = identify_msda(&trials, &spec.structure, &icfg)?;
                let p = r.params;
                Ok(WalkerSpec::Msda {
                    body_mass_factor: p.m_h_kg / r.mean_mass_kg,
                    frequency_hz: p.f_h_hz,
                    damping_ratio: p.zeta_h,
                    glf: p.glf,
                    glf_scale: 1.0,
                    actuator_weight_body: false,
                })
            }
            WalkerSpec::Msda {
                body_mass_factor,
                frequency_hz,
                damping_ratio,
                glf,
                glf_scale,
                ..
            } => {
                let mut sp = spec.clone();
                sp.walker = WalkerSpec::VdlfMovingForce {
                    body_mass_factor: *body_mass_factor,
                    frequency_hz: *frequency_hz,
                    damping_ratio: *damping_ratio,
                    glf: *glf,
                    glf_scale: *glf_scale,
                };
                let s = self.golden_scale(&sp, train)?;
                Ok(sp.walker.with_glf_scale(s))
            }
        }
    }

    /// Held-out groups: subjects, or trials when there is one subject.
    fn folds(&self) -> Result<(Vec<Vec<usize>>, String), DiagnoseError> {
        let mut subjects: Vec<&str> = Vec::new();
        for t in &self.input.trials {
            if !subjects.contains(&t.trial.subject.as_str()) {
                subjects.push(&t.trial.subject);
            }
        }
        let n = self.input.trials.len();
        if n < 2 {
            return Err(DiagnoseError::TooFewForHeldOut);
        }
        if subjects.len() >= 2 {
            Ok((
                subjects
                    .iter()
                    .map(|s| {
                        (0..n)
                            .filter(|&i| self.input.trials[i].trial.subject == *s)
                            .collect()
                    })
                    .collect(),
                "leave-one-subject-out".into(),
            ))
        } else {
            Ok((
                (0..n).map(|i| vec![i]).collect(),
                "leave-one-trial-out".into(),
            ))
        }
    }

    /// Out-of-fold predictions of every trial for candidate set `set`.
    fn held_out(
        &self,
        set: &[Candidate],
        folds: &[Vec<usize>],
    ) -> Result<Vec<Pred>, DiagnoseError> {
        let n = self.input.trials.len();
        let mut out: Vec<Option<Pred>> = vec![None; n];
        let what = match set {
            [] => "the embedded model".to_string(),
            _ => set
                .iter()
                .map(|&c| candidate_id(self.input, c))
                .collect::<Vec<_>>()
                .join(" + "),
        };
        let task = format!("held-out {what}: fold");
        for (k, test) in folds.iter().enumerate() {
            let train: Vec<usize> = (0..n).filter(|i| !test.contains(i)).collect();
            let spec = self.fit(set, &train)?;
            for (p, &i) in self.predict(&spec, test, false)?.into_iter().zip(test) {
                out[i] = Some(p);
            }
            self.cfg.progress.step(&task, k + 1, folds.len(), || None);
        }
        out.into_iter()
            .map(|p| p.ok_or(DiagnoseError::TooFewForHeldOut))
            .collect()
    }

    /// Held-out shape deviation (mean |ln gain| x 100) of channel `k`,
    /// uncorrected and corrected by the gain fitted on the other folds.
    fn held_out_gain(&self, k: usize, folds: &[Vec<usize>]) -> (f64, f64) {
        let n = self.input.trials.len();
        let (mut before, mut after) = (Vec::new(), Vec::new());
        for test in folds {
            let train: Vec<usize> = (0..n).filter(|i| !test.contains(i)).collect();
            let g_train = self.shape_gains(&train, &self.flagged)[k];
            let g_test = self.shape_gains(test, &self.flagged)[k];
            before.push(100.0 * g_test.ln().abs());
            after.push(100.0 * (g_test / g_train).ln().abs());
        }
        (mean(before.into_iter()), mean(after.into_iter()))
    }

    fn improves(&self, before: f64, after: f64) -> bool {
        before - after > self.cfg.margin_pp.max(self.cfg.margin_rel * before)
    }
}

fn band_peak(sos: &Sos, sig: &[f64], from: usize, to: usize) -> f64 {
    let mut f = SosFilter::new(sos);
    let n_pre = from.min(sig.len());
    let off = if n_pre > 0 {
        sig[..n_pre].iter().sum::<f64>() / n_pre as f64
    } else {
        0.0
    };
    let mut peak = 0.0f64;
    for (k, &x) in sig[..to.min(sig.len())].iter().enumerate() {
        let y = f.process_sample(x - off);
        if k >= from {
            peak = peak.max(y.abs());
        }
    }
    peak
}

/// (frequency, damping) of the free decay in `band` from sample `start`.
fn decay_fit(band: &[f64], fs: f64, start: usize) -> Option<(f64, f64)> {
    if start + 16 >= band.len() {
        return None;
    }
    let fit = free_decay(
        &band[start..],
        fs,
        &FreeDecayConfig {
            band_hz: None,
            start: Some(0),
            min_peak_fraction: 0.1,
        },
    )
    .ok()?;
    (fit.frequency_hz.is_finite() && fit.damping_ratio.is_finite() && fit.r_squared > 0.5)
        .then_some((fit.frequency_hz, fit.damping_ratio))
}

fn candidate_id(input: &DiagnoseInput, c: Candidate) -> String {
    match c {
        Candidate::Gain(k) => format!("sensor_gain:{}", input.channels[k].id),
        Candidate::Frequency => "structural_frequency".into(),
        Candidate::Damping => "structural_damping".into(),
        Candidate::LoadFactor => "load_factor".into(),
        Candidate::Hsi => "hsi".into(),
    }
}

fn params_of(
    base: &ModelSpec,
    spec: &ModelSpec,
    c: Candidate,
    input: &DiagnoseInput,
) -> Vec<Param> {
    let p = |name: &str, value: f64, before: f64| Param {
        name: name.into(),
        value,
        before,
    };
    match c {
        Candidate::Gain(k) => {
            let id = &input.channels[k].id;
            vec![p(
                &format!("gain:{id}"),
                spec.sensor_gains.get(id).copied().unwrap_or(1.0),
                1.0,
            )]
        }
        Candidate::Frequency => vec![p(
            "mode1.frequency_hz",
            spec.structure.modes[0].frequency_hz,
            base.structure.modes[0].frequency_hz,
        )],
        Candidate::Damping => vec![p(
            "mode1.damping_ratio",
            spec.structure.modes[0].damping_ratio,
            base.structure.modes[0].damping_ratio,
        )],
        Candidate::LoadFactor => vec![p(
            "glf_scale",
            spec.walker.glf_scale(),
            base.walker.glf_scale(),
        )],
        Candidate::Hsi => match &spec.walker {
            WalkerSpec::Msda {
                body_mass_factor,
                frequency_hz,
                damping_ratio,
                glf,
                ..
            } => {
                let mut v = vec![
                    p("body_mass_factor", *body_mass_factor, f64::NAN),
                    p("f_h_hz", *frequency_hz, f64::NAN),
                    p("zeta_h", *damping_ratio, f64::NAN),
                ];
                for (i, g) in glf.iter().enumerate() {
                    v.push(p(&format!("GLF_{}", i + 1), *g, f64::NAN));
                }
                v
            }
            w => vec![p(
                "glf_scale (no body)",
                w.glf_scale(),
                base.walker.glf_scale(),
            )],
        },
    }
}

/// Diagnoses the campaign `input` against the embedded model `base`.
pub fn diagnose(
    input: &DiagnoseInput,
    base: &ModelSpec,
    cfg: &DiagnoseConfig,
) -> Result<DiagnoseReport, DiagnoseError> {
    if input.trials.is_empty() {
        return Err(DiagnoseError::NoTrials("none given".into()));
    }
    let mut e = Engine::new(input, base, cfg)?;
    let n = input.trials.len();
    let all: Vec<usize> = (0..n).collect();
    let (folds, held_out_kind) = e.folds()?;
    let mut evidence = Vec::new();
    let ev = |id: &str, what: &str, value: f64, model: f64, verdict: String| Evidence {
        id: id.into(),
        measured: what.into(),
        value,
        model_value: model,
        verdict,
    };

    // What the embedded model gets wrong.
    let base_preds = e.predict(base, &all, true)?;
    let before = e.misfit(&base_preds, &all);
    let per_trial_phase = |preds: &[Pred], i: usize| {
        let p = &e.preps[i];
        let nb = ((p.exit_s / e.window.step_s) + 1e-9).floor() as usize + 1;
        let rms = |a: usize, b: usize| {
            if b <= a {
                return f64::NAN;
            }
            let ss: f64 = (a..b)
                .map(|j| (preds[i].curve[j] - p.curve[j]).powi(2))
                .sum();
            100.0 * (ss / (b - a) as f64).sqrt() / p.mtvv
        };
        (rms(0, nb.min(p.n_long)), rms(nb.min(p.n_long), p.n_long))
    };
    let phases: Vec<(f64, f64)> = (0..n).map(|i| per_trial_phase(&base_preds, i)).collect();
    evidence.push(ev(
        "misfit.rmse",
        "J2 (%) of the mean 1 s RMS curves, comfort channel",
        before.rmse_pct,
        cfg.fits_pct,
        if before.rmse_pct <= cfg.fits_pct {
            "fits".into()
        } else {
            "misfit".into()
        },
    ));
    evidence.push(ev(
        "misfit.build_up",
        "mean per-trial J2 (%) while the walker is on the span",
        mean(phases.iter().map(|p| p.0)),
        0.0,
        "where: build-up".into(),
    ));
    evidence.push(ev(
        "misfit.free_decay",
        "mean per-trial J2 (%) after the walker steps off",
        mean(phases.iter().map(|p| p.1)),
        0.0,
        "where: free decay".into(),
    ));
    evidence.push(ev(
        "misfit.mtvv_ratio",
        "mean predicted / measured MTVV",
        before.mtvv_ratio,
        1.0,
        format!("{:+.0} %", 100.0 * (before.mtvv_ratio - 1.0)),
    ));
    evidence.push(ev(
        "misfit.peak_ratio",
        "mean predicted / measured peak",
        before.peak_ratio,
        1.0,
        format!("{:+.0} %", 100.0 * (before.peak_ratio - 1.0)),
    ));
    let med = |v: Vec<f64>| {
        let mut v = v;
        median(&mut v).unwrap_or(f64::NAN)
    };
    let mph = med(e.preps.iter().filter_map(|p| p.peak_hz).collect());
    let pph = med(base_preds.iter().filter_map(|p| p.peak_hz).collect());
    evidence.push(ev(
        "response_peak_hz",
        "median frequency of the response peak near mode 1 (Hz)",
        mph,
        pph,
        format!("{:+.1} %", 100.0 * (mph / pph - 1.0)),
    ));

    // Stage 1: sensors.
    let gains = e.flag_channels();
    let max_dev = (0..gains.len())
        .filter(|&c| e.reliable[c] && !e.flagged.contains(&c) && gains[c].is_finite())
        .map(|c| (gains[c] - 1.0).abs())
        .fold(0.0, f64::max);
    evidence.push(ev(
        "mode_shape.others",
        "largest |gain - 1| of the mode-1-dominated channels not flagged",
        max_dev,
        cfg.gain_tol,
        format!(
            "{} of {} channels mode-1-dominated",
            e.reliable.iter().filter(|r| **r).count(),
            gains.len()
        ),
    ));
    let mut adopted: Vec<Candidate> = Vec::new();
    let mut candidates = Vec::new();
    for &k in &e.flagged.clone() {
        let id = candidate_id(input, Candidate::Gain(k));
        evidence.push(ev(
            &format!("mode_shape.{}", input.channels[k].id),
            "channel amplitude / mode-1 shape fitted on the other channels",
            gains[k],
            1.0,
            format!("off by {:+.0} %", 100.0 * (gains[k] - 1.0)),
        ));
        let (b, a) = e.held_out_gain(k, &folds);
        let ok = e.improves(b, a);
        let spec = e.fit(&[Candidate::Gain(k)], &all)?;
        candidates.push(CandidateResult {
            id,
            parameters: params_of(base, &spec, Candidate::Gain(k), input),
            held_out_before: b,
            held_out_after: a,
            adopted: ok,
        });
        if ok {
            adopted.push(Candidate::Gain(k));
        }
    }

    // Stage 2: structure from the free decay.
    let mut current = e.misfit(&e.held_out(&adopted, &folds)?, &all).rmse_pct;
    let fm = med(e
        .preps
        .iter()
        .filter_map(|p| p.decay.map(|d| d.0))
        .collect());
    let fp = med(e.base_decay.iter().filter_map(|d| d.map(|d| d.0)).collect());
    let zm = med(e
        .preps
        .iter()
        .filter_map(|p| p.decay.map(|d| d.1))
        .collect());
    let zp = med(e.base_decay.iter().filter_map(|d| d.map(|d| d.1)).collect());
    let f_off = (fm / fp - 1.0).abs() > cfg.decay_frequency_tol;
    let z_off = (zm / zp - 1.0).abs() > cfg.decay_damping_tol;
    evidence.push(ev(
        "free_decay.frequency_hz",
        "median mode-1 frequency of the free decay after exit (Hz)",
        fm,
        fp,
        format!(
            "{:+.1} %, {}",
            100.0 * (fm / fp - 1.0),
            if f_off { "differs" } else { "agrees" }
        ),
    ));
    evidence.push(ev(
        "free_decay.damping_ratio",
        "median damping ratio of the free decay after exit",
        zm,
        zp,
        format!(
            "{:+.0} %, {}",
            100.0 * (zm / zp - 1.0),
            if z_off { "differs" } else { "agrees" }
        ),
    ));
    let mut structural: Vec<Candidate> = Vec::new();
    if f_off {
        structural.push(Candidate::Frequency);
    }
    if z_off {
        structural.push(Candidate::Damping);
    }
    let mut trials_scores: Vec<(Candidate, f64)> = Vec::new();
    for &c in &structural {
        let mut set = adopted.clone();
        set.push(c);
        let s = e.misfit(&e.held_out(&set, &folds)?, &all).rmse_pct;
        trials_scores.push((c, s));
    }
    trials_scores.sort_by(|a, b| a.1.total_cmp(&b.1));
    let scored_with = adopted.len();
    let before_structure = current;
    for (c, s_alone) in trials_scores {
        let mut set = adopted.clone();
        set.push(c);
        // Scores were taken on the model before this stage; once a
        // structural candidate is in, the next one is scored on top of it.
        let s = if adopted.len() == scored_with {
            s_alone
        } else {
            e.misfit(&e.held_out(&set, &folds)?, &all).rmse_pct
        };
        let ok = e.improves(current, s);
        let spec = e.fit(&set, &all)?;
        candidates.push(CandidateResult {
            id: candidate_id(input, c),
            parameters: params_of(base, &spec, c, input),
            held_out_before: current,
            held_out_after: s,
            adopted: ok,
        });
        if ok {
            adopted.push(c);
            current = s;
        }
    }

    // Stage 2b: the physical cause of a frequency or shape change.
    let shape_dev = e.shape_deviation(&folds);
    let shape_off = shape_dev > cfg.physical.shape_trigger_pp;
    evidence.push(ev(
        "mode_shape.pattern",
        "held-out mean |ln gain| x 100 of the mode-1-dominated channels not flagged (mode-1 shape against the model's)",
        shape_dev,
        cfg.physical.shape_trigger_pp,
        if shape_off {
            "differs".into()
        } else {
            "agrees".into()
        },
    ));
    let physical = if cfg.physical.enabled && (f_off || shape_off) {
        Some(e.physical(&adopted, &folds, before_structure)?)
    } else {
        None
    };

    // Stage 3: the build-up.
    let spec_now = e.fit(&adopted, &all)?;
    let preds_now = e.predict(&spec_now, &all, false)?;
    let now = e.misfit(&preds_now, &all);
    let f1_now = spec_now.structure.modes[0].frequency_hz;
    let detuning = |t: &Trial| {
        (1..=4)
            .map(|k| (k as f64 * t.step_hz / f1_now - 1.0).abs())
            .fold(f64::INFINITY, f64::min)
    };
    let ratios: Vec<(f64, f64, f64)> = (0..n)
        .map(|i| {
            let t = &input.trials[i].trial;
            (detuning(t), t.mass_kg, preds_now[i].mtvv / e.preps[i].mtvv)
        })
        .collect();
    let res: Vec<f64> = ratios
        .iter()
        .filter(|r| r.0 <= cfg.resonance_tol)
        .map(|r| r.2)
        .collect();
    let off: Vec<f64> = ratios
        .iter()
        .filter(|r| r.0 > cfg.resonance_tol)
        .map(|r| r.2)
        .collect();
    if !res.is_empty() && !off.is_empty() {
        let (a, b) = (mean(res.iter().copied()), mean(off.iter().copied()));
        let varies = (a / b - 1.0).abs() > cfg.trend_tol;
        evidence.push(ev(
            "step_frequency_trend",
            "predicted / measured MTVV at resonant step frequencies (value) and off resonance (model_value)",
            a,
            b,
            if varies {
                format!(
                    "varies with resonance ({:+.0} %): walker damping, as HSI",
                    100.0 * (a / b - 1.0)
                )
            } else {
                "constant across step frequencies: a scale, as a load factor".into()
            },
        ));
    } else {
        evidence.push(ev(
            "step_frequency_trend",
            "predicted / measured MTVV at resonant vs off-resonant step frequencies",
            f64::NAN,
            f64::NAN,
            "not measurable: every trial on the same side of resonance".into(),
        ));
    }
    let mm = mean(ratios.iter().map(|r| r.1));
    let mr = mean(ratios.iter().map(|r| r.2));
    let sxx: f64 = ratios.iter().map(|r| (r.1 - mm).powi(2)).sum();
    let slope = if sxx > 0.0 {
        ratios.iter().map(|r| (r.1 - mm) * (r.2 - mr)).sum::<f64>() / sxx * 10.0
    } else {
        f64::NAN
    };
    evidence.push(ev(
        "mass_trend",
        "change of predicted / measured MTVV per 10 kg of walker mass",
        slope,
        0.0,
        format!(
            "mean ratio {mr:.2} over {:.0}-{:.0} kg",
            ratios.iter().map(|r| r.1).fold(f64::INFINITY, f64::min),
            ratios.iter().map(|r| r.1).fold(0.0, f64::max)
        ),
    ));
    let mut within_scatter = false;
    if now.rmse_pct > cfg.fits_pct || (now.mtvv_ratio - 1.0).abs() > 0.10 {
        let mut scored = Vec::new();
        for c in [Candidate::LoadFactor, Candidate::Hsi] {
            let mut set = adopted.clone();
            set.push(c);
            let s = e.misfit(&e.held_out(&set, &folds)?, &all).rmse_pct;
            scored.push((c, s, set));
        }
        let (lf, hs) = (scored[0].1, scored[1].1);
        let pick = if e.improves(lf, hs) { 1 } else { 0 };
        for (k, (c, s, set)) in scored.iter().enumerate() {
            let spec = e.fit(set, &all)?;
            let scale = spec.walker.glf_scale() / spec_now.walker.glf_scale();
            let significant =
                *c != Candidate::LoadFactor || (scale - 1.0).abs() > cfg.load_factor_tol;
            let ok = k == pick && e.improves(current, *s) && significant;
            if k == pick && !significant && *s <= cfg.fits_pct {
                within_scatter = true;
                evidence.push(ev(
                    "load_factor.scale",
                    "GLF scale that removes the build-up misfit",
                    scale,
                    1.0,
                    format!(
                        "within the subject-to-subject scatter (+-{:.0} %): not a model error",
                        100.0 * cfg.load_factor_tol
                    ),
                ));
            }
            candidates.push(CandidateResult {
                id: candidate_id(input, *c),
                parameters: params_of(base, &spec, *c, input),
                held_out_before: current,
                held_out_after: *s,
                adopted: ok,
            });
            if ok {
                adopted.push(*c);
            }
        }
    }

    // The extended model and its held-out gain.
    let final_preds = e.held_out(&adopted, &folds)?;
    let after = e.misfit(&final_preds, &all);
    let ext = e.fit(&adopted, &all)?;
    let mut params = Vec::new();
    for &c in &adopted {
        params.extend(params_of(base, &ext, c, input));
    }
    let causes: Vec<String> = if adopted.is_empty() {
        vec![
            if (before.rmse_pct <= cfg.fits_pct || within_scatter) && e.flagged.is_empty() {
                "none".into()
            } else {
                "unexplained".into()
            },
        ]
    } else {
        adopted.iter().map(|&c| candidate_id(input, c)).collect()
    };
    let trials = (0..n)
        .map(|i| {
            let t = &input.trials[i].trial;
            let p = &e.preps[i];
            let bp = &base_preds[i];
            let j =
                |pr: &Pred| j2_pct(&pr.curve[..p.n_std], &p.curve[..p.n_std]).unwrap_or(f64::NAN);
            TrialMisfit {
                trial: t.trial.clone(),
                subject: t.subject.clone(),
                mass_kg: t.mass_kg,
                step_hz: t.step_hz,
                rmse_pct: j(bp),
                build_up_pct: phases[i].0,
                free_decay_pct: phases[i].1,
                mtvv_ratio: bp.mtvv / p.mtvv,
                peak_ratio: bp.peak / p.peak,
                decay_frequency_hz: p.decay.map(|d| d.0),
                decay_damping_ratio: p.decay.map(|d| d.1),
                held_out_rmse_pct: j(&final_preds[i]),
            }
        })
        .collect();
    let n_subjects = {
        let mut s: Vec<&str> = input
            .trials
            .iter()
            .map(|t| t.trial.subject.as_str())
            .collect();
        s.sort_unstable();
        s.dedup();
        s.len()
    };
    Ok(DiagnoseReport {
        n_trials: n,
        n_subjects,
        held_out: held_out_kind,
        causes,
        evidence,
        candidates,
        base_model: base.clone(),
        extended_model: ExtendedModel {
            model: ext,
            parameters: params,
        },
        misfit_before: before,
        misfit_after_held_out: after,
        physical,
        trials,
        config: cfg.clone(),
        curves: DiagnoseCurves {
            step_s: e.window.step_s,
            trials: (0..n)
                .map(|i| {
                    let t = &input.trials[i].trial;
                    let p = &e.preps[i];
                    TrialCurves {
                        trial: t.trial.clone(),
                        subject: t.subject.clone(),
                        step_hz: t.step_hz,
                        exit_s: p.exit_s,
                        n_j2: p.n_std,
                        measured: p.curve.clone(),
                        before: base_preds[i].curve.clone(),
                        after_held_out: final_preds[i].curve.clone(),
                    }
                })
                .collect(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_peak_finds_a_sine() {
        let fs = 80.0;
        let x: Vec<f64> = (0..800)
            .map(|k| (2.0 * PI * 7.71 * k as f64 / fs).sin())
            .collect();
        let f = spectral_peak(&x, fs, 6.0, 9.5).unwrap();
        assert!((f - 7.71).abs() < 0.01, "{f}");
        assert!(spectral_peak(&x[..8], fs, 6.0, 9.5).is_none());
    }

    #[test]
    fn decay_fit_recovers_frequency_and_damping_of_a_closed_form_decay() {
        // x = exp(-zeta w t) cos(w_d t): the fit must return w / 2pi, zeta.
        let (fs, f, z): (f64, f64, f64) = (80.0, 7.9, 0.03);
        let w = 2.0 * PI * f;
        let wd = w * (1.0 - z * z).sqrt();
        let x: Vec<f64> = (0..400)
            .map(|k| {
                let t = k as f64 / fs;
                (-z * w * t).exp() * (wd * t).cos()
            })
            .collect();
        let (fe, ze) = decay_fit(&x, fs, 0).unwrap();
        assert!((fe / f - 1.0).abs() < 2e-3, "{fe}");
        assert!((ze / z - 1.0).abs() < 0.03, "{ze}");
        assert!(decay_fit(&x, fs, 395).is_none());
    }

    #[test]
    fn median_and_zero_phase() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
        // Zero phase: a sine in the pass band comes out in phase.
        let fs = 80.0;
        let sos = butter(2, BandKind::BandPass(6.0, 9.5), fs).unwrap();
        let x: Vec<f64> = (0..1600)
            .map(|k| (2.0 * PI * 7.6 * k as f64 / fs).sin())
            .collect();
        let y = zero_phase(&sos, &x);
        let err = (400..1200).map(|k| (y[k] - x[k]).abs()).fold(0.0, f64::max);
        assert!(err < 0.05, "{err}");
    }

    #[test]
    fn vdlf_walker_is_the_eq14_force_of_the_msda_body() {
        let t = Trial {
            trial: "T".into(),
            subject: "S".into(),
            mass_kg: 70.0,
            step_hz: 1.9,
            speed_mps: 1.3,
            direction: "+x".into(),
            lane_y_m: 0.0,
            enter_ns: 0,
            exit_ns: 1,
        };
        let w = WalkerSpec::VdlfMovingForce {
            body_mass_factor: 0.93,
            frequency_hz: 1.88,
            damping_ratio: 0.234,
            glf: [0.1, 0.2, 0.1, 0.05],
            glf_scale: 2.0,
        };
        let body = Body {
            mass_kg: 0.93 * 70.0,
            frequency_hz: 1.88,
            damping_ratio: 0.234,
        };
        match w.walker(&t).unwrap() {
            WalkerModel::MovingForce { weight_n, dlf } => {
                assert!((weight_n - 70.0 * GRAVITY).abs() < 1e-9);
                let v = vdlf(&body, &[0.2, 0.4, 0.2, 0.1], 1.9);
                for (a, b) in dlf.factors.iter().zip(&v) {
                    assert!((a - b).abs() < 1e-12);
                }
            }
            other => panic!("{other:?}"),
        }
    }
}
