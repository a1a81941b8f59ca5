//! Environmental scenarios for ambient campaigns: an air temperature with a
//! daily cycle and a weather drift, the structure's temperature lagging it,
//! modal frequencies that follow the structure's temperature, stiffness
//! changes at hidden times, and the readings an environmental sensor would
//! have delivered (`/environment`).
//!
//! Physics, in the order it is simulated:
//! - air: `T_a(t) = mean + A cos(2 pi (h(t) - max_hour) / period) + d(t)`,
//!   `h(t)` the time of day, `d` an Ornstein-Uhlenbeck drift (weather: fronts,
//!   cloud) with stationary SD `drift_sd_c` and correlation time `drift_tau_h`;
//! - structure: `tau T_s' = T_a - T_s` (one thermal time constant, the deck as
//!   one lumped mass), started in its stationary state so that a recording
//!   has no warm-up transient: the periodic solution for the cycle and a draw
//!   from the joint stationary law of (d, its lagged part);
//! - frequencies: `f_i = f_i0 (1 + alpha_i (T_s - T_ref) + freeze_alpha_i
//!   min(T_s, 0)) sqrt(product of the stiffness factors in force)`: linear
//!   above 0 degC, an extra slope below it (frozen moisture stiffens a deck;
//!   both slopes are negative when colder is stiffer). Damping and modal mass
//!   do not change: the stiffness does, so the modal force, hence the
//!   excitation level, stays what it was.
//!
//! The temperatures are computed once for the whole recording on a grid of
//! about one second (a 48 h recording is 172 800 points, 2.8 MB): the
//! generator re-tunes each mode at every grid point and at every stiffness
//! change, readings interpolate it, the truth samples it.

use super::SynthError;
use crate::campaign::EnvReading;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

fn d_max_hour() -> f64 {
    15.0
}
fn d_period() -> f64 {
    24.0
}
fn d_drift_tau() -> f64 {
    6.0
}
fn d_structure_tau() -> f64 {
    3.0
}
fn d_reference() -> f64 {
    10.0
}
fn d_alpha() -> Vec<f64> {
    // -0.25 %/degC: the FRP deck's resin softens as it warms.
    vec![-0.0025]
}
fn d_interval() -> f64 {
    60.0
}
fn d_air_sensor() -> String {
    "air".into()
}
fn d_noise() -> f64 {
    // A Pt100 / digital probe in a radiation shield: ~0.1 degC.
    0.1
}
fn d_deck_noise() -> f64 {
    // A surface sensor sees sun, wind and its own bonding: a little worse.
    0.2
}
fn d_humidity_per_c() -> f64 {
    // Constant absolute humidity: relative humidity falls ~5-6 %/degC near
    // saturation, less when dry; -3 %/degC is a mid value.
    -3.0
}
fn d_truth_interval() -> f64 {
    60.0
}

/// The `[environment]` section of a scenario (ambient campaigns only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    /// Time of day of the recording's first sample (h, local solar time, [0, 24)).
    #[serde(default)]
    pub start_hour: f64,
    /// Mean air temperature (degC).
    pub air_mean_c: f64,
    /// Amplitude of the daily cycle (degC; half the day's swing).
    #[serde(default)]
    pub air_amplitude_c: f64,
    /// Time of day of the cycle's maximum (h, [0, 24)).
    #[serde(default = "d_max_hour")]
    pub air_max_hour: f64,
    /// Period of the cycle (h): 24 is a day; shorter periods only make short
    /// test records swing.
    #[serde(default = "d_period")]
    pub period_h: f64,
    /// Stationary SD of the weather drift (degC); 0 = none.
    #[serde(default)]
    pub drift_sd_c: f64,
    /// Correlation time of the weather drift (h).
    #[serde(default = "d_drift_tau")]
    pub drift_tau_h: f64,
    /// Thermal time constant of the structure (h).
    #[serde(default = "d_structure_tau")]
    pub structure_tau_h: f64,
    /// Structure temperature at which the bridge has its nominal frequencies (degC).
    #[serde(default = "d_reference")]
    pub reference_c: f64,
    /// Relative frequency change per degC above 0 degC, per mode (fraction:
    /// -0.0025 = -0.25 %/degC); missing entries repeat the last.
    #[serde(default = "d_alpha")]
    pub alpha_per_c: Vec<f64>,
    /// Extra relative slope per degC below 0 degC, per mode, same sign
    /// convention (negative = stiffer when colder); missing entries repeat
    /// the last, empty = none.
    #[serde(default)]
    pub freeze_alpha_per_c: Vec<f64>,
    /// Seconds between two readings of each environmental sensor.
    #[serde(default = "d_interval")]
    pub interval_s: f64,
    /// Id of the air-temperature sensor in `/environment`.
    #[serde(default = "d_air_sensor")]
    pub air_sensor: String,
    /// White noise of the air sensor's readings, SD (degC).
    #[serde(default = "d_noise")]
    pub noise_c: f64,
    /// Relative humidity at the mean temperature (%); `None` = the readings
    /// carry no humidity.
    #[serde(default)]
    pub humidity_mean_pct: Option<f64>,
    /// Change of relative humidity per degC of air temperature (% / degC).
    #[serde(default = "d_humidity_per_c")]
    pub humidity_per_c: f64,
    /// Id of a second sensor reading the structure's temperature; `None` (the
    /// default) = no such sensor: a tracker has to infer the lag from the air.
    #[serde(default)]
    pub deck_sensor: Option<String>,
    /// White noise of the deck sensor's readings, SD (degC).
    #[serde(default = "d_deck_noise")]
    pub deck_noise_c: f64,
    /// Seconds between two points of the truth's temperature / frequency series.
    #[serde(default = "d_truth_interval")]
    pub truth_interval_s: f64,
    /// Hidden stiffness changes (only in the truth).
    #[serde(default)]
    pub stiffness_changes: Vec<StiffnessChange>,
}

/// The stiffness of `mode` (1 = the first listed) multiplied by `factor`
/// from `t_s` (s from the recording's start) on: its frequency by
/// sqrt(factor). Changes of one mode compound.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StiffnessChange {
    pub t_s: f64,
    pub mode: usize,
    pub factor: f64,
}

fn bad(field: &'static str, reason: impl Into<String>) -> SynthError {
    SynthError::Invalid {
        field,
        reason: reason.into(),
    }
}

fn within(field: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), SynthError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(field, format!("must be in {lo}..={hi}, got {v}")))
    }
}

fn positive_up_to(field: &'static str, v: f64, hi: f64) -> Result<(), SynthError> {
    if v.is_finite() && v > 0.0 && v <= hi {
        Ok(())
    } else {
        Err(bad(field, format!("must be > 0 and <= {hi}, got {v}")))
    }
}

fn sensor_id(field: &'static str, id: &str) -> Result<(), SynthError> {
    // The reader refuses such readings (EnvReading::check).
    if id.is_empty() || id.len() > 64 {
        return Err(bad(field, "must be 1 to 64 bytes"));
    }
    Ok(())
}

/// The per-mode value of a list whose missing entries repeat the last.
fn per_mode(v: &[f64], j: usize) -> f64 {
    v.get(j).or(v.last()).copied().unwrap_or(0.0)
}

impl Environment {
    /// Range checks; `n_modes` and `duration_s` are the campaign's. Ranges
    /// are wide but physical: a reading must pass `EnvReading::check`
    /// (-80..100 degC) and the frequency law must stay near 1.
    pub fn validate(&self, n_modes: usize, duration_s: f64) -> Result<(), SynthError> {
        within("environment.start_hour", self.start_hour, 0.0, 24.0)?;
        within("environment.air_mean_c", self.air_mean_c, -50.0, 50.0)?;
        within(
            "environment.air_amplitude_c",
            self.air_amplitude_c,
            0.0,
            25.0,
        )?;
        within("environment.air_max_hour", self.air_max_hour, 0.0, 24.0)?;
        positive_up_to("environment.period_h", self.period_h, 8760.0)?;
        within("environment.drift_sd_c", self.drift_sd_c, 0.0, 10.0)?;
        positive_up_to("environment.drift_tau_h", self.drift_tau_h, 8760.0)?;
        positive_up_to("environment.structure_tau_h", self.structure_tau_h, 1000.0)?;
        within("environment.reference_c", self.reference_c, -50.0, 50.0)?;
        if self.alpha_per_c.is_empty() {
            return Err(bad("environment.alpha_per_c", "empty"));
        }
        for (key, list) in [
            ("environment.alpha_per_c", &self.alpha_per_c),
            ("environment.freeze_alpha_per_c", &self.freeze_alpha_per_c),
        ] {
            if list.len() > n_modes {
                return Err(bad(
                    key,
                    format!("{} entries for a bridge of {n_modes} mode(s)", list.len()),
                ));
            }
            for &a in list {
                // 5 %/degC is ten times what FRP or concrete decks show.
                within(key, a, -0.05, 0.05)?;
            }
        }
        positive_up_to("environment.interval_s", self.interval_s, 86_400.0)?;
        if duration_s / self.interval_s > 1e7 {
            return Err(bad("environment.interval_s", "more than 1e7 readings"));
        }
        sensor_id("environment.air_sensor", &self.air_sensor)?;
        within("environment.noise_c", self.noise_c, 0.0, 5.0)?;
        if let Some(h) = self.humidity_mean_pct {
            within("environment.humidity_mean_pct", h, 0.0, 100.0)?;
        }
        within(
            "environment.humidity_per_c",
            self.humidity_per_c,
            -20.0,
            20.0,
        )?;
        if let Some(d) = &self.deck_sensor {
            sensor_id("environment.deck_sensor", d)?;
            if *d == self.air_sensor {
                return Err(bad(
                    "environment.deck_sensor",
                    "must differ from environment.air_sensor",
                ));
            }
        }
        within("environment.deck_noise_c", self.deck_noise_c, 0.0, 5.0)?;
        positive_up_to(
            "environment.truth_interval_s",
            self.truth_interval_s,
            86_400.0,
        )?;
        if duration_s / self.truth_interval_s > 1e6 {
            return Err(bad(
                "environment.truth_interval_s",
                "more than 1e6 truth points",
            ));
        }
        for c in &self.stiffness_changes {
            if !(c.t_s.is_finite() && c.t_s >= 0.0 && c.t_s < duration_s) {
                return Err(bad(
                    "environment.stiffness_changes.t_s",
                    format!("must lie in the recording [0, {duration_s}), got {}", c.t_s),
                ));
            }
            if c.mode == 0 || c.mode > n_modes {
                return Err(bad(
                    "environment.stiffness_changes.mode",
                    format!("must be 1..={n_modes} (1 = the first mode), got {}", c.mode),
                ));
            }
            if !(c.factor.is_finite() && c.factor > 0.0 && c.factor <= 4.0) {
                return Err(bad(
                    "environment.stiffness_changes.factor",
                    format!("must be > 0 and <= 4 (k x factor), got {}", c.factor),
                ));
            }
        }
        // The extreme temperatures the law will see (6 SD of drift): the
        // frequency factor must stay well away from 0 for every mode, and
        // readings inside what the reader accepts.
        let reach = self.air_amplitude_c + 6.0 * self.drift_sd_c;
        let (lo, hi) = (self.air_mean_c - reach, self.air_mean_c + reach);
        if lo - 3.0 * self.noise_c.max(self.deck_noise_c) < -80.0
            || hi + 3.0 * self.noise_c.max(self.deck_noise_c) > 100.0
        {
            return Err(bad(
                "environment.air_mean_c",
                format!("temperatures would reach {lo:.0}..{hi:.0} degC, outside what a reading may be (-80..100)"),
            ));
        }
        for j in 0..n_modes {
            for t in [lo, hi] {
                let r = self.frequency_factor(j, t);
                if !(0.5..=1.5).contains(&r) {
                    return Err(bad(
                        "environment.alpha_per_c",
                        format!(
                            "mode {} would be at {:.0} % of its nominal frequency at {t:.0} degC",
                            j + 1,
                            100.0 * r
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// f_j(T_s) / f_j0 before stiffness changes (mode `j` from 0).
    pub fn frequency_factor(&self, j: usize, structure_c: f64) -> f64 {
        1.0 + per_mode(&self.alpha_per_c, j) * (structure_c - self.reference_c)
            + per_mode(&self.freeze_alpha_per_c, j) * structure_c.min(0.0)
    }

    /// omega tau of the cycle.
    fn w_tau(&self) -> f64 {
        2.0 * PI / (self.period_h * 3600.0) * self.structure_tau_h * 3600.0
    }

    /// Amplitude of the structure's cycle over the air's: 1 / sqrt(1 + (w tau)^2).
    pub fn structure_gain(&self) -> f64 {
        1.0 / (1.0 + self.w_tau().powi(2)).sqrt()
    }

    /// Delay of the structure's cycle behind the air's (h): atan(w tau) / w.
    pub fn structure_lag_h(&self) -> f64 {
        self.w_tau().atan() / (2.0 * PI) * self.period_h
    }

    /// The noise-free cycle of the air at `t_s` (s from the start), drift excluded.
    pub fn air_cycle(&self, t_s: f64) -> f64 {
        let ph = 2.0 * PI * (self.start_hour + t_s / 3600.0 - self.air_max_hour) / self.period_h;
        self.air_mean_c + self.air_amplitude_c * ph.cos()
    }

    /// The periodic (stationary) response of the structure to the air's
    /// cycle at `t_s`: the first-order lag's closed form.
    pub fn structure_cycle(&self, t_s: f64) -> f64 {
        let ph = 2.0 * PI * (self.start_hour + t_s / 3600.0 - self.air_max_hour) / self.period_h;
        self.air_mean_c
            + self.air_amplitude_c * self.structure_gain() * (ph - self.w_tau().atan()).cos()
    }
}

/// Air and structure temperature on a uniform grid from t = 0.
#[derive(Debug, Clone)]
pub struct Thermal {
    /// Grid step (s).
    pub dt: f64,
    pub air_c: Vec<f64>,
    pub structure_c: Vec<f64>,
    /// The drift and its lagged part at t = 0 (the stationary draw).
    pub drift0_c: (f64, f64),
}

impl Thermal {
    /// `n` points `dt` apart. The drift is exact for its grid (the OU
    /// process's transition), the lag exact for air temperature linear
    /// between grid points (first-order hold): at dt = 1 s against a daily
    /// cycle far below the 0.01 degC a reading resolves (the lag test holds
    /// the simulated structure to its closed form within 1e-4 degC).
    pub fn simulate(env: &Environment, dt: f64, n: usize, rng: &mut ChaCha8Rng) -> Thermal {
        let tau = env.structure_tau_h * 3600.0;
        let theta = env.drift_tau_h * 3600.0;
        let sd = env.drift_sd_c;
        // Joint stationary law of the drift d and its lag y: var d = sd^2,
        // cov(d, y) = var y = sd^2 theta / (theta + tau); so y = beta d + e
        // with beta = theta / (theta + tau), var e = sd^2 beta (1 - beta).
        let beta = theta / (theta + tau);
        let n1: f64 = StandardNormal.sample(rng);
        let n2: f64 = StandardNormal.sample(rng);
        let d0 = sd * n1;
        let y0 = beta * d0 + sd * (beta * (1.0 - beta)).sqrt() * n2;
        let a = (-dt / theta).exp();
        let s = sd * (1.0 - a * a).sqrt();
        // 1 - b by exp_m1: dt / tau is ~1e-4, and 1 - exp() would cancel.
        let one_minus_b = -(-dt / tau).exp_m1();
        let b = 1.0 - one_minus_b;
        // Weight of the input's change over the step in the first-order hold.
        let c = 1.0 - tau / dt * one_minus_b;
        let mut air_c = Vec::with_capacity(n);
        let mut structure_c = Vec::with_capacity(n);
        let mut d = d0;
        let mut air = env.air_cycle(0.0) + d0;
        let mut st = env.structure_cycle(0.0) + y0;
        for k in 0..n {
            air_c.push(air);
            structure_c.push(st);
            let w: f64 = StandardNormal.sample(rng);
            d = a * d + s * w;
            let next = env.air_cycle((k + 1) as f64 * dt) + d;
            st = b * st + one_minus_b * air + c * (next - air);
            air = next;
        }
        Thermal {
            dt,
            air_c,
            structure_c,
            drift0_c: (d0, y0),
        }
    }

    /// Linear interpolation of `series` at `t_s` (held past the ends).
    pub fn at(&self, series: &[f64], t_s: f64) -> f64 {
        let x = (t_s / self.dt).max(0.0);
        let k = x.floor() as usize;
        if k + 1 >= series.len() {
            return series.last().copied().unwrap_or(f64::NAN);
        }
        let f = x - k as f64;
        series[k] + f * (series[k + 1] - series[k])
    }
}

/// One point of the truth's series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvPoint {
    /// s from the recording's start.
    pub t_s: f64,
    /// Air temperature without sensor noise (degC).
    pub air_c: f64,
    pub structure_c: f64,
    /// Each mode's frequency the simulation used from this time on (Hz).
    pub frequencies_hz: Vec<f64>,
}

/// One stiffness change as simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeTruth {
    /// Time of the first sample simulated with it (s from the start).
    pub t_s: f64,
    /// 1 = the first mode.
    pub mode: usize,
    /// Stiffness factor.
    pub factor: f64,
    /// Frequency factor, sqrt(factor).
    pub frequency_ratio: f64,
    /// The mode's frequency just before and from the change (Hz).
    pub frequency_before_hz: f64,
    pub frequency_after_hz: f64,
}

/// What the environment did, for the truth file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvironmentTruth {
    /// Closed-form gain and delay (h) of the structure's cycle against the air's.
    pub structure_gain: f64,
    pub structure_lag_h: f64,
    /// The stationary draw at t = 0: drift of the air and its lagged part in
    /// the structure (degC).
    pub drift_initial_c: f64,
    pub structure_drift_initial_c: f64,
    /// Each mode's frequency at the reference temperature (Hz), before changes.
    pub reference_frequencies_hz: Vec<f64>,
    /// Step of the temperature grid the modes were re-tuned on (s).
    pub retune_step_s: f64,
    pub changes: Vec<ChangeTruth>,
    /// Readings written, per sensor id.
    pub readings: BTreeMap<String, u64>,
    /// Every `truth_interval_s`.
    pub series: Vec<EnvPoint>,
}

/// The readings of the recording, in time order, at `interval_s` from t = 0
/// while t < `duration_s`: the air sensor (with humidity if asked), then the
/// deck sensor at the same time. Values rounded to the sensors' resolution
/// (0.01 degC, 0.1 %). Noise of each sensor from its own stream.
pub fn readings(
    env: &Environment,
    th: &Thermal,
    start_ns: u64,
    duration_s: f64,
    mut rng_for_sensor: impl FnMut(u64) -> ChaCha8Rng,
) -> Vec<EnvReading> {
    let mut air_rng = rng_for_sensor(0);
    let mut deck_rng = rng_for_sensor(1);
    let mut hum_rng = rng_for_sensor(2);
    let round = |v: f64, step: f64| (v / step).round() * step;
    let mut out = Vec::new();
    for i in 0u64.. {
        let t = i as f64 * env.interval_s;
        if t >= duration_s {
            break;
        }
        let time_ns = start_ns + (t * 1e9).round() as u64;
        let air = th.at(&th.air_c, t);
        let na: f64 = StandardNormal.sample(&mut air_rng);
        let humidity_pct = env.humidity_mean_pct.map(|h0| {
            let nh: f64 = StandardNormal.sample(&mut hum_rng);
            // Humidity sensors: +-2 % typical; 1 % SD of reading noise.
            round(
                (h0 + env.humidity_per_c * (air - env.air_mean_c) + nh).clamp(0.0, 100.0),
                0.1,
            )
        });
        out.push(EnvReading {
            time_ns,
            sensor: env.air_sensor.clone(),
            temperature_c: round(air + env.noise_c * na, 0.01),
            humidity_pct,
            wind_mps: None,
        });
        if let Some(id) = &env.deck_sensor {
            let nd: f64 = StandardNormal.sample(&mut deck_rng);
            out.push(EnvReading {
                time_ns,
                sensor: id.clone(),
                temperature_c: round(th.at(&th.structure_c, t) + env.deck_noise_c * nd, 0.01),
                humidity_pct: None,
                wind_mps: None,
            });
        }
    }
    out
}

/// Nominal step of the temperature grid the modes are re-tuned on (s): the
/// structure's temperature moves by millidegrees in it.
pub const RETUNE_STEP_S: f64 = 1.0;

/// The environment of one ambient recording as the generator walks through
/// it: temperatures, the re-tuning schedule, the readings still to write and
/// the truth gathered so far.
pub(crate) struct Plan {
    env: Environment,
    thermal: Thermal,
    fs: f64,
    /// Samples per grid step.
    step: u64,
    /// Frequencies at the reference temperature (Hz).
    f0: Vec<f64>,
    /// Stiffness factor in force per mode.
    stiffness: Vec<f64>,
    /// (first sample, mode from 0, factor), in time order.
    changes: Vec<(u64, usize, f64)>,
    next_change: usize,
    /// Frequencies as tuned now.
    tuned: Vec<f64>,
    /// Grid points between two truth points.
    truth_every: u64,
    readings: Vec<EnvReading>,
    next_reading: usize,
    truth: EnvironmentTruth,
}

impl Plan {
    /// `samples`: the recording's length in samples (whole blocks).
    pub fn new(
        env: &Environment,
        f0: Vec<f64>,
        fs: f64,
        samples: u64,
        start_ns: u64,
        mut rng: impl FnMut(u64, u64) -> ChaCha8Rng,
    ) -> Result<Plan, SynthError> {
        let step = ((RETUNE_STEP_S * fs).round() as u64).max(1);
        let dt = step as f64 / fs;
        let points = (samples / step + 2) as usize;
        let thermal = Thermal::simulate(env, dt, points, &mut rng(super::stream::WEATHER, 0));
        // The validation bounded the law over 6 drift SDs; the draw itself
        // is checked too, so no recording is made with a frequency near 0.
        for (j, _) in f0.iter().enumerate() {
            for &t in &thermal.structure_c {
                let r = env.frequency_factor(j, t);
                if !(0.5..=1.5).contains(&r) {
                    return Err(bad(
                        "environment.alpha_per_c",
                        format!(
                            "mode {} reaches {:.0} % of nominal at {t:.1} degC",
                            j + 1,
                            100.0 * r
                        ),
                    ));
                }
            }
        }
        let duration_s = samples as f64 / fs;
        let readings = readings(env, &thermal, start_ns, duration_s, |i| {
            rng(super::stream::ENV_SENSORS, i)
        });
        for r in &readings {
            r.check()
                .map_err(|e| bad("environment", format!("a reading would be refused: {e}")))?;
        }
        let mut changes: Vec<(u64, usize, f64)> = env
            .stiffness_changes
            .iter()
            // Within the recording even when t_s rounds up to its end.
            .map(|c| {
                (
                    ((c.t_s * fs).round() as u64).min(samples.saturating_sub(1)),
                    c.mode - 1,
                    c.factor,
                )
            })
            .collect();
        // Stable: changes at the same sample apply in the scenario's order.
        changes.sort_by_key(|c| c.0);
        let mut count = BTreeMap::new();
        for r in &readings {
            *count.entry(r.sensor.clone()).or_insert(0) += 1;
        }
        let truth = EnvironmentTruth {
            structure_gain: env.structure_gain(),
            structure_lag_h: env.structure_lag_h(),
            drift_initial_c: thermal.drift0_c.0,
            structure_drift_initial_c: thermal.drift0_c.1,
            reference_frequencies_hz: f0.clone(),
            retune_step_s: dt,
            changes: Vec::new(),
            readings: count,
            series: Vec::new(),
        };
        Ok(Plan {
            truth_every: ((env.truth_interval_s / dt).round() as u64).max(1),
            env: env.clone(),
            thermal,
            fs,
            step,
            stiffness: vec![1.0; f0.len()],
            tuned: f0.clone(),
            f0,
            changes,
            next_change: 0,
            readings,
            next_reading: 0,
            truth,
        })
    }

    fn frequency(&self, j: usize, grid: usize) -> f64 {
        self.f0[j]
            * self.env.frequency_factor(j, self.thermal.structure_c[grid])
            * self.stiffness[j].sqrt()
    }

    /// Fills the block of `n` samples starting at sample `n0` (mode-major
    /// into `out`), re-tuning `gen` at every grid point and stiffness change
    /// inside it.
    pub fn fill(
        &mut self,
        gen: &mut super::ambient::AmbientGen,
        n0: u64,
        n: usize,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        out.resize(n * gen.n_modes(), 0.0);
        let end = n0 + n as u64;
        let mut k = n0;
        while k < end {
            let grid = (k / self.step) as usize;
            let on_grid = k.is_multiple_of(self.step);
            let mut changed = false;
            while let Some(&(at, j, factor)) = self.changes.get(self.next_change) {
                if at > k {
                    break;
                }
                let before = self.tuned[j];
                self.stiffness[j] *= factor;
                let after = self.frequency(j, grid);
                self.truth.changes.push(ChangeTruth {
                    t_s: k as f64 / self.fs,
                    mode: j + 1,
                    factor,
                    frequency_ratio: factor.sqrt(),
                    frequency_before_hz: before,
                    frequency_after_hz: after,
                });
                self.next_change += 1;
                changed = true;
            }
            if on_grid || changed {
                for j in 0..self.f0.len() {
                    let f = self.frequency(j, grid);
                    self.tuned[j] = f;
                    gen.retune(j, f);
                }
            }
            if on_grid && (grid as u64).is_multiple_of(self.truth_every) {
                self.truth.series.push(EnvPoint {
                    t_s: k as f64 / self.fs,
                    air_c: self.thermal.air_c[grid],
                    structure_c: self.thermal.structure_c[grid],
                    frequencies_hz: self.tuned.clone(),
                });
            }
            let next_grid = (grid as u64 + 1) * self.step;
            let next_change = self.changes.get(self.next_change).map_or(u64::MAX, |c| c.0);
            let to = end.min(next_grid).min(next_change);
            gen.fill_range(out, n, (k - n0) as usize, (to - n0) as usize);
            k = to;
        }
    }

    /// Writes the readings logged at or before `time_ns` not yet written.
    pub fn write_readings(
        &mut self,
        time_ns: u64,
        sink: &mut dyn super::Sink,
    ) -> Result<(), SynthError> {
        while let Some(r) = self.readings.get(self.next_reading) {
            if r.time_ns > time_ns {
                break;
            }
            sink.environment(r)?;
            self.next_reading += 1;
        }
        Ok(())
    }

    pub fn finish(self) -> EnvironmentTruth {
        self.truth
    }
}

/// The `spanwatch.environment` metadata: what each sensor measures (nothing
/// of the truth).
pub fn sensor_metadata(env: &Environment) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert(
        env.air_sensor.clone(),
        "air temperature, shade (synthetic)".to_string(),
    );
    if let Some(d) = &env.deck_sensor {
        m.insert(
            d.clone(),
            "surface temperature, deck (synthetic)".to_string(),
        );
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn env(toml_text: &str) -> Environment {
        toml::from_str(toml_text).unwrap()
    }

    /// Least-squares fit of c + a cos(w t) + b sin(w t): (mean, amplitude,
    /// phase) with x = mean + amp cos(w t - phase).
    fn fit_sine(t: &[f64], x: &[f64], w: f64) -> (f64, f64, f64) {
        // Whole periods: the three regressors are orthogonal.
        let n = x.len() as f64;
        let c = x.iter().sum::<f64>() / n;
        let a = 2.0 / n * t.iter().zip(x).map(|(t, x)| x * (w * t).cos()).sum::<f64>();
        let b = 2.0 / n * t.iter().zip(x).map(|(t, x)| x * (w * t).sin()).sum::<f64>();
        (c, a.hypot(b), b.atan2(a))
    }

    #[test]
    fn structure_lags_the_air_by_the_closed_form_of_a_first_order_lag() {
        for tau_h in [2.0, 3.0, 4.0] {
            let e = env(&format!(
                "air_mean_c = 8.0\nair_amplitude_c = 6.0\nair_max_hour = 0.0\nstructure_tau_h = {tau_h}"
            ));
            let dt = 1.0;
            let n = 2 * 86_400;
            let th = Thermal::simulate(&e, dt, n, &mut ChaCha8Rng::seed_from_u64(1));
            let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
            let w = 2.0 * PI / 86_400.0;
            let (ma, aa, pa) = fit_sine(&t, &th.air_c, w);
            let (ms, as_, ps) = fit_sine(&t, &th.structure_c, w);
            let wt = w * tau_h * 3600.0;
            let (gain, lag) = (as_ / aa, ps - pa);
            eprintln!(
                "tau {tau_h} h: gain {gain:.5} (closed form {:.5}), phase {lag:.5} rad ({:.5}), \
                 means {ma:.4} / {ms:.4}",
                1.0 / (1.0 + wt * wt).sqrt(),
                wt.atan()
            );
            assert!((aa - 6.0).abs() < 1e-9 && (ma - 8.0).abs() < 1e-9);
            assert!((gain * (1.0 + wt * wt).sqrt() - 1.0).abs() < 1e-4, "{gain}");
            assert!((lag - wt.atan()).abs() < 1e-4, "{lag}");
            assert!((ms - 8.0).abs() < 1e-3);
            assert!((e.structure_lag_h() - wt.atan() / w / 3600.0).abs() < 1e-12);
            // Started at equilibrium: no transient, from the first point on.
            let worst = (0..n)
                .map(|k| (th.structure_c[k] - e.structure_cycle(t[k])).abs())
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-4,
                "structure off its periodic solution by {worst}"
            );
        }
    }

    #[test]
    fn drift_and_its_lag_have_their_stationary_spread() {
        // 2000 days on a 5-minute grid: ~8000 correlation times of a 6 h
        // drift, so the SDs are known to ~1.5 %.
        let e = env("air_mean_c = 0.0\ndrift_sd_c = 2.0\ndrift_tau_h = 6.0\nstructure_tau_h = 3.0");
        let (dt, n) = (300.0, 2000 * 288);
        let th = Thermal::simulate(&e, dt, n, &mut ChaCha8Rng::seed_from_u64(7));
        let sd = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
        };
        let (sa, ss) = (sd(&th.air_c), sd(&th.structure_c));
        let want = 2.0 * (6.0f64 / 9.0).sqrt();
        eprintln!("drift SD {sa:.4} (2), lagged {ss:.4} ({want:.4})");
        assert!((sa / 2.0 - 1.0).abs() < 0.05, "{sa}");
        assert!((ss / want - 1.0).abs() < 0.05, "{ss}");
        // The lag smooths: the structure's step-to-step change is smaller.
        let rough = |x: &[f64]| x.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>();
        assert!(rough(&th.structure_c) < 0.3 * rough(&th.air_c));
    }

    #[test]
    fn frequency_law_is_linear_above_freezing_and_stiffens_below() {
        let e = env(
            "air_mean_c = 0.0\nreference_c = 10.0\nalpha_per_c = [-0.0025, -0.002]\n\
             freeze_alpha_per_c = [-0.01]",
        );
        assert!((e.frequency_factor(0, 10.0) - 1.0).abs() < 1e-15);
        assert!((e.frequency_factor(0, 20.0) - 0.975).abs() < 1e-12);
        assert!((e.frequency_factor(0, 0.0) - 1.025).abs() < 1e-12);
        // Below 0: the linear slope plus the freezing one, continuous at 0.
        assert!((e.frequency_factor(0, -2.0) - (1.03 + 0.02)).abs() < 1e-12);
        // Mode 2 has its own alpha; the freeze slope repeats for it, as does
        // mode 2's alpha for mode 3.
        assert!((e.frequency_factor(1, 0.0) - 1.02).abs() < 1e-12);
        assert!((e.frequency_factor(2, -1.0) - (1.022 + 0.01)).abs() < 1e-12);
    }
}
