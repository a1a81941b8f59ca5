//! What a synthetic campaign is: the [`Scenario`] (TOML, what a recipe's
//! `[scenario]` table holds) and the [`Recipe`] (scenario + seed + output
//! file name) of the bundled campaigns in `replay-data/`.
//!
//! Every hidden effect is a top-level field of the scenario with its
//! magnitude; its default is "absent", so a scenario that names none is the
//! embedded model's own world plus noise and human variability.

use super::damage::FaultPlan;
use super::environment::Environment;
use super::SynthError;
use crate::campaign::Sensor;
use crate::model::ModalModel;
use serde::{Deserialize, Serialize};

/// 2026-01-01T00:00:00Z in ns since the Unix epoch: the fixed start of every
/// synthetic recording unless the scenario says otherwise, so that files do
/// not depend on the wall clock.
pub const DEFAULT_START_NS: u64 = 1_767_225_600_000_000_000;

fn default_rate() -> f64 {
    5120.0
}
fn default_block() -> usize {
    256
}
fn default_start() -> u64 {
    DEFAULT_START_NS
}
fn default_noise() -> f64 {
    // PCB 393B12: broadband resolution 8 ug (~8e-5 m/s^2 RMS, 1-10 kHz);
    // cabling and a 24-bit DAQ at 5120 Hz roughly double to triple it.
    2e-4
}
fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

/// One synthetic campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, written into the recording's description.
    pub name: String,
    /// Free text for the recording's description (must not reveal the truth).
    #[serde(default)]
    pub description: String,
    #[serde(default = "default_rate")]
    pub sample_rate_hz: f64,
    #[serde(default = "default_block")]
    pub block_samples: usize,
    /// ns since the epoch of the first sample.
    #[serde(default = "default_start")]
    pub start_ns: u64,
    /// Sensor layout; `None` = `campaign::reference_layout(span)`. Sensors
    /// without geometry (NaN) record only noise.
    #[serde(default)]
    pub layout: Option<Vec<Sensor>>,
    /// Nominal bridge before hidden effects; `None` = the campaign kind's
    /// default (see [`Scenario::nominal_model`]).
    #[serde(default)]
    pub bridge: Option<ModalModel>,
    /// White Gaussian sensor noise, RMS per channel (m/s^2).
    #[serde(default = "default_noise")]
    pub sensor_noise_rms_mps2: f64,
    pub campaign: Campaign,

    // ---- hidden effects: what the embedded single-mode model lacks ----
    /// Human-structure interaction in the truth (MSDA walkers) or not
    /// (moving forces).
    #[serde(default)]
    pub hsi: Hsi,
    /// Relative shift of structural frequencies.
    #[serde(default)]
    pub frequency_shift: Option<ModeChange>,
    /// A different structural damping ratio (absolute value, e.g. 0.010).
    #[serde(default)]
    pub damping: Option<ModeChange>,
    /// Every GLF (and hence every VDLF) multiplied by this.
    #[serde(default = "one")]
    pub load_factor_scale: f64,
    /// Channels whose output is multiplied by a gain (calibration error).
    #[serde(default)]
    pub sensor_gain: Vec<SensorGain>,
    /// Transverse position of the walking line for every crossing (m, 0 =
    /// centre): off-centre walkers excite the torsional modes 2-3.
    #[serde(default)]
    pub lane_y_m: f64,
    /// Data faults (gaps, NaN runs, stuck and clipped channels). A clipped
    /// channel saturates what the sensor delivers, DC offset included.
    #[serde(default)]
    pub faults: FaultPlan,
    /// Constant offsets of some channels (m/s^2; 1 mg = 0.00981): a sensor's
    /// zero error or a DC-coupled input. Added after the gain error, before
    /// clipping.
    #[serde(default)]
    pub dc_offset: Vec<ChannelOffset>,
    /// Name of the simulated structure in the recording's metadata;
    /// `None` = "FRP footbridge (simulated)".
    #[serde(default)]
    pub bridge_name: Option<String>,
    /// Air and structure temperature, frequencies that follow it, stiffness
    /// changes, and the `/environment` readings (ambient campaigns only; see
    /// `synth::environment`). Not serialised when absent, so that scenarios
    /// without it keep their recipe hash and truth file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<Environment>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Campaign {
    /// Every mode driven by its own band-limited white force.
    Ambient(Ambient),
    /// Walkers crossing one after another.
    Walking(Walking),
    /// Hammer hits: short force pulses at given points (free decays).
    Impulse(Impulse),
    /// Moving loads: vehicles or a roller crossing the span, each a weight
    /// with a band-limited dynamic (roughness) part.
    Traffic(Traffic),
}

fn default_pulse() -> f64 {
    0.003
}

/// One hammer hit: a half-sine force pulse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hit {
    /// Start of the pulse (s from the recording's start).
    pub t_s: f64,
    pub x_m: f64,
    #[serde(default)]
    pub y_m: f64,
    /// Peak force (N).
    pub peak_n: f64,
    /// Pulse duration (s); its spectrum is flat to about 1 / duration.
    #[serde(default = "default_pulse")]
    pub pulse_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Impulse {
    pub duration_s: f64,
    pub hits: Vec<Hit>,
    /// Optional ambient background as for an ambient campaign (RMS modal
    /// acceleration per mode, m/s^2); empty = none.
    #[serde(default)]
    pub background_mode_rms_mps2: Vec<f64>,
    #[serde(default = "default_force_lp")]
    pub background_lowpass_hz: f64,
}

/// One moving load: enters the span at `t_s` and crosses it at constant speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    pub t_s: f64,
    pub speed_mps: f64,
    /// Static weight (N).
    pub weight_n: f64,
    /// RMS of the dynamic force as a fraction of the weight (road or deck
    /// roughness, wheel out-of-roundness).
    #[serde(default)]
    pub dynamic_rel: f64,
    #[serde(default)]
    pub lane_y_m: f64,
    /// From x = L towards 0.
    #[serde(default)]
    pub backward: bool,
}

/// Poisson arrivals over the whole duration; speed and weight uniform in
/// their ranges, direction and lane alternating.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomTraffic {
    pub per_minute: f64,
    pub speed_mps: [f64; 2],
    pub weight_n: [f64; 2],
    #[serde(default)]
    pub dynamic_rel: f64,
    /// Lanes are +-lane_y_m (alternating with the direction).
    #[serde(default)]
    pub lane_y_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Traffic {
    pub duration_s: f64,
    #[serde(default)]
    pub vehicles: Vec<Vehicle>,
    #[serde(default)]
    pub random: Option<RandomTraffic>,
    /// Corner of the 4th-order Butterworth low-pass of each dynamic force (Hz).
    #[serde(default = "default_force_lp")]
    pub roughness_lowpass_hz: f64,
    #[serde(default)]
    pub background_mode_rms_mps2: Vec<f64>,
    #[serde(default = "default_force_lp")]
    pub background_lowpass_hz: f64,
}

fn default_mode_rms() -> Vec<f64> {
    vec![0.008, 0.004, 0.004]
}
fn default_force_lp() -> f64 {
    40.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ambient {
    pub duration_s: f64,
    /// RMS modal acceleration of each mode at its unit antinode, for the
    /// nominal bridge (m/s^2). The force levels are set so that the nominal
    /// bridge gives these; hidden effects then change the response, not the
    /// excitation. Missing entries repeat the last one.
    #[serde(default = "default_mode_rms")]
    pub mode_rms_mps2: Vec<f64>,
    /// Corner of the 4th-order Butterworth low-pass that band-limits each
    /// modal force (Hz).
    #[serde(default = "default_force_lp")]
    pub force_lowpass_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    pub id: String,
    pub mass_kg: f64,
}

/// `crossings` crossings by each of `subjects` at one metronome setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series {
    pub subjects: Vec<String>,
    pub step_hz: f64,
    pub speed_mps: f64,
    #[serde(default = "one_u32")]
    pub crossings: u32,
}
fn one_u32() -> u32 {
    1
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DirectionPlan {
    /// +x, -x, +x, ... over the whole campaign (walkers walk back).
    #[default]
    Alternate,
    /// Every crossing from x = 0.
    Forward,
}

fn default_lead_in() -> f64 {
    3.0
}
fn default_quiet() -> f64 {
    10.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Walking {
    pub subjects: Vec<Subject>,
    /// Done in order; within a series, subject by subject, each doing its
    /// crossings one after another.
    pub series: Vec<Series>,
    #[serde(default)]
    pub direction: DirectionPlan,
    /// Quiet before the first crossing (s).
    #[serde(default = "default_lead_in")]
    pub lead_in_s: f64,
    /// Quiet between one walker stepping off and the next stepping on, and
    /// after the last (s).
    #[serde(default = "default_quiet")]
    pub quiet_s: f64,
    /// Standard deviation of each crossing's speed about the series speed
    /// (m/s). The speed is constant within a crossing.
    #[serde(default)]
    pub speed_sd_mps: f64,
    #[serde(default)]
    pub step_wander: Wander,
    #[serde(default)]
    pub variation: Variation,
    /// A uniform random step phase at entry (the first heel strike is not
    /// synchronised with stepping onto the span). The harmonics keep the
    /// paper's relative phases.
    #[serde(default = "yes")]
    pub random_entry_phase: bool,
}

/// Ornstein-Uhlenbeck wander of the step frequency about the metronome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wander {
    pub sigma_hz: f64,
    pub tau_s: f64,
}

impl Default for Wander {
    fn default() -> Self {
        Wander {
            sigma_hz: 0.015,
            tau_s: 5.0,
        }
    }
}

/// Subject-to-subject spreads of the body parameters and GLFs, drawn once per
/// subject (normal, then clamped to the paper's search box of sec. 4.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variation {
    /// SD of m_h / mass about `Hsi::mass_ratio`.
    pub mass_ratio_sd: f64,
    pub frequency_sd_hz: f64,
    /// SD of zeta_h (absolute).
    pub damping_sd: f64,
    /// SD of each GLF relative to its mean (0.08 = 8 %).
    pub glf_rel_sd: f64,
}

impl Default for Variation {
    fn default() -> Self {
        Variation {
            mass_ratio_sd: 0.02,
            frequency_sd_hz: 0.08,
            damping_sd: 0.02,
            glf_rel_sd: 0.08,
        }
    }
}

impl Variation {
    pub fn none() -> Variation {
        Variation {
            mass_ratio_sd: 0.0,
            frequency_sd_hz: 0.0,
            damping_sd: 0.0,
            glf_rel_sd: 0.0,
        }
    }
}

/// The walker model of the truth and the population means of its parameters
/// (defaults: the identified walker of sec. 4.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hsi {
    /// true: MSDA walkers (eqs. 10-12). false: moving forces with the
    /// subject's VDLFs (eq. 14) and the G_H phase lag at the metronome
    /// frequency, but no body on the deck.
    #[serde(default = "yes")]
    pub enabled: bool,
    #[serde(default = "d_ratio")]
    pub mass_ratio: f64,
    #[serde(default = "d_fh")]
    pub frequency_hz: f64,
    #[serde(default = "d_zh")]
    pub damping_ratio: f64,
    #[serde(default = "d_glf")]
    pub glf: [f64; 4],
}
fn d_ratio() -> f64 {
    0.93
}
fn d_fh() -> f64 {
    1.88
}
fn d_zh() -> f64 {
    0.234
}
fn d_glf() -> [f64; 4] {
    crate::model::walker::IDENTIFIED_GLF
}

impl Default for Hsi {
    fn default() -> Self {
        Hsi {
            enabled: true,
            mass_ratio: d_ratio(),
            frequency_hz: d_fh(),
            damping_ratio: d_zh(),
            glf: d_glf(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ModeSet {
    /// Mode 1 (the first listed) only.
    #[default]
    First,
    All,
}

/// A change to some modes: for `frequency_shift` `value` is relative (0.02 =
/// +2 %), for `damping` it is the new damping ratio.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeChange {
    pub value: f64,
    #[serde(default)]
    pub modes: ModeSet,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelOffset {
    pub channel: String,
    pub value_mps2: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorGain {
    pub channel: String,
    pub gain: f64,
}

/// A bundled campaign: scenario, seed and the recording's file name
/// (relative to the recipe's folder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    pub output: String,
    pub seed: u64,
    pub scenario: Scenario,
}

fn bad(field: &'static str, reason: impl Into<String>) -> SynthError {
    SynthError::Invalid {
        field,
        reason: reason.into(),
    }
}

fn finite_pos(field: &'static str, v: f64) -> Result<(), SynthError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be finite and > 0, got {v}")))
    }
}

fn finite_nonneg(field: &'static str, v: f64) -> Result<(), SynthError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be finite and >= 0, got {v}")))
    }
}

impl Scenario {
    pub fn from_toml(text: &str) -> Result<Scenario, SynthError> {
        let s: Scenario = toml::from_str(text).map_err(|e| SynthError::Toml(e.to_string()))?;
        s.validate()?;
        Ok(s)
    }

    /// The bridge before hidden effects. Walking: mode 1 is the prediction
    /// model of sec. 4.6 (7.63 Hz, 1.55 %, 405 kg) so that the embedded model
    /// fits the campaign, modes 2-3 as in `ModalModel::reference()`.
    /// Ambient: `ModalModel::reference()` (the OMA values of table 1).
    pub fn nominal_model(&self) -> ModalModel {
        if let Some(m) = &self.bridge {
            return m.clone();
        }
        match self.campaign {
            Campaign::Ambient(_) | Campaign::Impulse(_) | Campaign::Traffic(_) => {
                ModalModel::reference()
            }
            Campaign::Walking(_) => {
                let mut m = ModalModel::reference();
                m.modes[0] = ModalModel::prediction().modes[0].clone();
                m
            }
        }
    }

    /// The bridge the data is simulated with: nominal plus hidden effects.
    pub fn true_model(&self) -> ModalModel {
        let mut m = self.nominal_model();
        for (j, mode) in m.modes.iter_mut().enumerate() {
            if let Some(fs) = &self.frequency_shift {
                if j == 0 || fs.modes == ModeSet::All {
                    mode.frequency_hz *= 1.0 + fs.value;
                }
            }
            if let Some(d) = &self.damping {
                if j == 0 || d.modes == ModeSet::All {
                    mode.damping_ratio = d.value;
                }
            }
        }
        m
    }

    pub fn layout(&self) -> Vec<Sensor> {
        match &self.layout {
            Some(l) => l.clone(),
            None => crate::campaign::reference_layout(self.nominal_model().span_m),
        }
    }

    pub fn validate(&self) -> Result<(), SynthError> {
        finite_pos("sample_rate_hz", self.sample_rate_hz)?;
        if self.block_samples == 0 || self.block_samples > 1 << 20 {
            return Err(bad("block_samples", "must be in 1..=1048576"));
        }
        finite_nonneg("sensor_noise_rms_mps2", self.sensor_noise_rms_mps2)?;
        finite_nonneg("load_factor_scale", self.load_factor_scale)?;
        if !self.lane_y_m.is_finite() {
            return Err(bad("lane_y_m", "must be finite"));
        }
        let layout = self.layout();
        if layout.is_empty() {
            return Err(bad("layout", "no sensors"));
        }
        let mut ids: Vec<&str> = layout.iter().map(|s| s.id.as_str()).collect();
        ids.sort_unstable();
        if ids.windows(2).any(|w| w[0] == w[1]) {
            return Err(bad("layout", "duplicate channel id"));
        }
        for o in &self.dc_offset {
            if !o.value_mps2.is_finite() {
                return Err(bad("dc_offset", "value_mps2 must be finite"));
            }
            if !ids.contains(&o.channel.as_str()) {
                return Err(bad("dc_offset", format!("unknown channel {}", o.channel)));
            }
        }
        for g in &self.sensor_gain {
            if !g.gain.is_finite() {
                return Err(bad("sensor_gain", "gain must be finite"));
            }
            if !ids.contains(&g.channel.as_str()) {
                return Err(bad("sensor_gain", format!("unknown channel {}", g.channel)));
            }
        }
        if let Some(fs) = &self.frequency_shift {
            if !(fs.value.is_finite() && fs.value > -0.9) {
                return Err(bad("frequency_shift", "value must be finite and > -0.9"));
            }
        }
        if let Some(d) = &self.damping {
            if !(d.value.is_finite() && (0.0..1.0).contains(&d.value)) {
                return Err(bad("damping", "value must be a damping ratio in [0, 1)"));
            }
        }
        let model = self.true_model();
        model.validate()?;
        if model.modes.is_empty() {
            return Err(bad("bridge", "no modes"));
        }
        if model.modes.iter().any(|m| m.damping_ratio >= 1.0) {
            return Err(bad("bridge", "damping ratio must be < 1"));
        }
        let f = &self.faults;
        let times = f
            .gaps
            .iter()
            .map(|g| (g.t_s, g.duration_s))
            .chain(f.nan_runs.iter().map(|g| (g.t_s, g.duration_s)))
            .chain(f.stuck.iter().map(|g| (g.t_s, g.duration_s)))
            .chain(f.clipped.iter().map(|g| (g.t_s, g.duration_s)));
        for (t, d) in times {
            if !t.is_finite() || !d.is_finite() || d < 0.0 {
                return Err(bad("faults", "times must be finite, durations >= 0"));
            }
        }
        for c in &f.clipped {
            finite_nonneg("faults.clipped.level_mps2", c.level_mps2)?;
        }
        // A fault on a channel that does not exist would silently do nothing.
        let named = f
            .nan_runs
            .iter()
            .chain(&f.stuck)
            .map(|c| c.channel.as_str())
            .chain(f.clipped.iter().map(|c| c.channel.as_str()));
        for ch in named {
            if !ids.contains(&ch) {
                return Err(bad("faults", format!("unknown channel {ch}")));
            }
        }
        if self.environment.is_some() && !matches!(self.campaign, Campaign::Ambient(_)) {
            // Only the ambient generator re-tunes its modes as it goes.
            return Err(bad(
                "environment",
                "only an ambient campaign takes an [environment] section",
            ));
        }
        let span = model.span_m;
        let fs = self.sample_rate_hz;
        let duration = |d: f64| -> Result<(), SynthError> {
            finite_pos("campaign.duration_s", d)?;
            if d * fs > 1e10 {
                return Err(bad("campaign.duration_s", "too long"));
            }
            Ok(())
        };
        let background = |rms: &[f64], lp: f64| -> Result<(), SynthError> {
            for &r in rms {
                finite_nonneg("campaign.background_mode_rms_mps2", r)?;
            }
            finite_pos("campaign.background_lowpass_hz", lp)?;
            if lp >= 0.45 * fs {
                return Err(bad(
                    "campaign.background_lowpass_hz",
                    "must be below 0.45 x sample rate",
                ));
            }
            Ok(())
        };
        match &self.campaign {
            Campaign::Impulse(a) => {
                duration(a.duration_s)?;
                background(&a.background_mode_rms_mps2, a.background_lowpass_hz)?;
                if a.hits.is_empty() {
                    return Err(bad("campaign.hits", "an impulse campaign needs hits"));
                }
                for h in &a.hits {
                    finite_nonneg("campaign.hits.t_s", h.t_s)?;
                    finite_nonneg("campaign.hits.peak_n", h.peak_n)?;
                    finite_pos("campaign.hits.pulse_s", h.pulse_s)?;
                    if !(h.x_m.is_finite() && (0.0..=span).contains(&h.x_m) && h.y_m.is_finite()) {
                        return Err(bad("campaign.hits.x_m", "must lie on the span"));
                    }
                    if h.pulse_s * fs < 2.0 {
                        return Err(bad(
                            "campaign.hits.pulse_s",
                            "must last at least two samples",
                        ));
                    }
                }
            }
            Campaign::Traffic(t) => {
                duration(t.duration_s)?;
                background(&t.background_mode_rms_mps2, t.background_lowpass_hz)?;
                finite_pos("campaign.roughness_lowpass_hz", t.roughness_lowpass_hz)?;
                if t.roughness_lowpass_hz >= 0.45 * fs {
                    return Err(bad(
                        "campaign.roughness_lowpass_hz",
                        "must be below 0.45 x sample rate",
                    ));
                }
                if t.vehicles.is_empty() && t.random.is_none() {
                    return Err(bad("campaign", "traffic needs vehicles or random"));
                }
                for v in &t.vehicles {
                    finite_nonneg("campaign.vehicles.t_s", v.t_s)?;
                    finite_pos("campaign.vehicles.speed_mps", v.speed_mps)?;
                    finite_nonneg("campaign.vehicles.weight_n", v.weight_n)?;
                    finite_nonneg("campaign.vehicles.dynamic_rel", v.dynamic_rel)?;
                    if !v.lane_y_m.is_finite() {
                        return Err(bad("campaign.vehicles.lane_y_m", "must be finite"));
                    }
                }
                if let Some(r) = &t.random {
                    finite_pos("campaign.random.per_minute", r.per_minute)?;
                    finite_nonneg("campaign.random.dynamic_rel", r.dynamic_rel)?;
                    if !r.lane_y_m.is_finite() {
                        return Err(bad("campaign.random.lane_y_m", "must be finite"));
                    }
                    for (k, lo, hi) in [
                        ("campaign.random.speed_mps", r.speed_mps[0], r.speed_mps[1]),
                        ("campaign.random.weight_n", r.weight_n[0], r.weight_n[1]),
                    ] {
                        finite_pos(k, lo)?;
                        if !(hi.is_finite() && hi >= lo) {
                            return Err(bad(k, "needs [low, high] with high >= low"));
                        }
                    }
                }
            }
            Campaign::Ambient(a) => {
                finite_pos("campaign.duration_s", a.duration_s)?;
                if a.duration_s * self.sample_rate_hz > 1e10 {
                    return Err(bad("campaign.duration_s", "too long"));
                }
                if a.mode_rms_mps2.is_empty() {
                    return Err(bad("campaign.mode_rms_mps2", "empty"));
                }
                for &r in &a.mode_rms_mps2 {
                    finite_nonneg("campaign.mode_rms_mps2", r)?;
                }
                finite_pos("campaign.force_lowpass_hz", a.force_lowpass_hz)?;
                if a.force_lowpass_hz >= 0.45 * self.sample_rate_hz {
                    return Err(bad(
                        "campaign.force_lowpass_hz",
                        "must be below 0.45 x sample rate",
                    ));
                }
                if let Some(e) = &self.environment {
                    e.validate(model.modes.len(), a.duration_s)?;
                }
            }
            Campaign::Walking(w) => {
                if w.subjects.is_empty() || w.series.is_empty() {
                    return Err(bad("campaign", "walking needs subjects and series"));
                }
                for s in &w.subjects {
                    finite_pos("campaign.subjects.mass_kg", s.mass_kg)?;
                }
                for s in &w.series {
                    finite_pos("campaign.series.step_hz", s.step_hz)?;
                    finite_pos("campaign.series.speed_mps", s.speed_mps)?;
                    for id in &s.subjects {
                        if !w.subjects.iter().any(|x| &x.id == id) {
                            return Err(bad(
                                "campaign.series.subjects",
                                format!("unknown subject {id}"),
                            ));
                        }
                    }
                }
                finite_nonneg("campaign.lead_in_s", w.lead_in_s)?;
                finite_nonneg("campaign.quiet_s", w.quiet_s)?;
                finite_nonneg("campaign.speed_sd_mps", w.speed_sd_mps)?;
                finite_nonneg("campaign.step_wander.sigma_hz", w.step_wander.sigma_hz)?;
                finite_nonneg("campaign.step_wander.tau_s", w.step_wander.tau_s)?;
                let v = &w.variation;
                for x in [
                    v.mass_ratio_sd,
                    v.frequency_sd_hz,
                    v.damping_sd,
                    v.glf_rel_sd,
                ] {
                    finite_nonneg("campaign.variation", x)?;
                }
                let h = &self.hsi;
                finite_pos("hsi.mass_ratio", h.mass_ratio)?;
                finite_pos("hsi.frequency_hz", h.frequency_hz)?;
                finite_nonneg("hsi.damping_ratio", h.damping_ratio)?;
                for g in h.glf {
                    finite_nonneg("hsi.glf", g)?;
                }
            }
        }
        Ok(())
    }
}

impl Recipe {
    pub fn from_toml(text: &str) -> Result<Recipe, SynthError> {
        let r: Recipe = toml::from_str(text).map_err(|e| SynthError::Toml(e.to_string()))?;
        r.scenario.validate()?;
        Ok(r)
    }

    pub fn load(path: &std::path::Path) -> Result<Recipe, SynthError> {
        Recipe::from_toml(&std::fs::read_to_string(path)?)
    }
}

/// Reads a scenario file for `spanwatch synth SCENARIO`: either a bare
/// scenario or a recipe (a file with a `[scenario]` table), whose seed and
/// output name are then returned as defaults for the command line.
pub fn load_scenario_file(
    path: &std::path::Path,
) -> Result<(Scenario, Option<u64>, Option<String>), SynthError> {
    let text = std::fs::read_to_string(path)?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| SynthError::Toml(e.to_string()))?;
    if table.contains_key("scenario") {
        let r = Recipe::from_toml(&text)?;
        Ok((r.scenario, Some(r.seed), Some(r.output)))
    } else {
        Ok((Scenario::from_toml(&text)?, None, None))
    }
}
