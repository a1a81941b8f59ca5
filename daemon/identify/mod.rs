//! Identification of the MSDA walker from measured crossings (sec. 4.6), the
//! parametric analysis of sec. 5.3, and the seeded global optimisers both use.
//!
//! Pure numerics: no files. The pipeline hands over [`MeasuredTrial`]s (the
//! comfort channel of each crossing at the 80 Hz OMA rate); everything else
//! is simulation with [`crate::model::Simulator`] and comparison of 1 s
//! running RMS curves.
//!
//! # The 1 s RMS curve and J2
//!
//! Measured and predicted accelerations go through the same function,
//! [`rms_curve`]: removal of the pre-entry mean, band-pass 1-10 Hz
//! (`butter(4, BandPass(1, 10), fs)`, causal), 1 s running RMS
//! (`dsp::RunningRms`, zero-padded start), sampled every
//! [`CurveWindow::step_s`] (0.1 s) from the walker's entry (t = 0) to
//! `exit + CurveWindow::after_exit_s` (1 s). See [`j2_pct`] for the exact
//! normalisation of J2 (the RMSE divided by the measured MTVV, in %).

pub mod curve;
pub mod diagnose;
pub mod msda;
pub mod optim;
pub mod parametric;
pub mod synthetic;

pub use curve::{j2_pct, mean_curve, rms_curve, CurveBand, CurveProcessor, CurveWindow};
pub use msda::{
    identify_msda, Identifiability, IdentifyConfig, IdentifyReport, MsdaParams, Objective,
    ParamSummary, TrialEvaluator, PARAM_NAMES,
};
pub use optim::{run_many, Bounds, Method, OptimConfig, RunResult};
pub use parametric::{parametric, ParameterInfluence, ParametricConfig, ParametricReport};
pub use synthetic::{paper_like_campaign, synthetic_trial, SyntheticSpec, PAPER_SUBJECT_MASSES_KG};

use crate::campaign::Trial;
use crate::model::SensorPoint;
use serde::{Deserialize, Serialize};

/// One measured crossing as the pipeline captures it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredTrial {
    pub trial: Trial,
    /// Rate of `signal` (80 Hz: 5120 Hz decimated by 64).
    pub sample_rate_hz: f64,
    /// The comfort channel's raw vertical acceleration (m/s^2), sample k at
    /// `t0_s + k / sample_rate_hz`.
    pub signal: Vec<f64>,
    /// Time of the first sample relative to the walker's entry (s), normally
    /// -1. Must already account for the decimator's group delay (54 ms at
    /// 7.66 Hz for the default 5120 -> 80 Hz design): a late signal looks
    /// like a slower build-up and biases the damping.
    pub t0_s: f64,
    /// Where the comfort sensor is on the deck.
    pub sensor: SensorPoint,
}

impl MeasuredTrial {
    /// Walker on the span, from the trial's timestamps (s).
    pub fn duration_s(&self) -> f64 {
        self.trial.exit_ns.saturating_sub(self.trial.enter_ns) as f64 * 1e-9
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    #[error("no trials given")]
    NoTrials,
    #[error("trial {trial}: {what}")]
    BadTrial { trial: String, what: String },
    #[error("trial {trial}: the signal covers {covers_s:.2} s after entry, the curve needs {needs_s:.2} s")]
    SignalTooShort {
        trial: String,
        covers_s: f64,
        needs_s: f64,
    },
    #[error("invalid configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Dsp(#[from] crate::dsp::DspError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
}
