//! Live crossing comparison: each crossing (a trial's, or one found in the
//! response) predicted with the embedded HSI model, measured against
//! predicted peak and MTVV, and the verdict `prediction_exceeded`.
//!
//! The structure is the configuration's prediction model (calibrated on
//! walking tests, so it need not equal the OMA values: 7.63 Hz / 1.55 % for
//! 7.66 Hz / 1.4 % on the reference bridge). When OMA tracks a mode within
//! `live.tracked_mode_rel` of the configured bridge mode nearest to
//! prediction mode 1, the prediction's frequency is scaled by the tracked /
//! configured ratio: the bridge as it is now, in the calibrated model's terms.
//! Damping is scaled likewise only with `live.tracked_damping`: OMA damping
//! scatters by tens of percent between windows, and a window dominated by
//! walking holds the 4th step harmonic, a sinusoid SSI sees as an almost
//! undamped mode next to mode 1 (0.2 % from a 15 s window in a test), which
//! would make every later prediction several times too high. The walker is `[walker]`'s MSDA model at the trial's mass (or
//! `live.default_mass_kg`), step frequency and speed; figures are computed
//! at the comfort channel's position, band-passed as measured data are.

use crate::comfort::CrossingMetric;
use crate::config::Config;
use crate::dsp::{comfort_figures, ComfortProcessing};
use crate::model::{self, Direction, Path, SensorPoint, SimConfig, StepFrequency};
use serde::Serialize;

/// What is known about one crossing when it is compared.
#[derive(Debug, Clone, Serialize)]
pub struct CrossingInput {
    /// `trial` (a `/campaign/trial` message) or `response` (detected).
    pub source: &'static str,
    pub id: String,
    pub t_ns: u64,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub lane_y_m: f64,
    pub forward: bool,
    pub measured_peak_mps2: f64,
    pub measured_mtvv_mps2: f64,
    /// Walkers on the deck during the crossing, this one included, when
    /// the logged trials tell (`/campaign/trial` windows that overlap its
    /// own); `None` for a crossing found in the response, which cannot
    /// count them.
    #[serde(skip)]
    pub walkers: Option<usize>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    #[serde(flatten)]
    pub input: CrossingInput,
    pub predicted_peak_mps2: f64,
    pub predicted_mtvv_mps2: f64,
    /// Mode 1 as predicted with, and whether it came from OMA.
    pub model_frequency_hz: f64,
    pub model_damping_ratio: f64,
    pub model_from_oma: bool,
    /// measured / predicted on the configured crossing metric.
    pub ratio: f64,
    pub exceeded: bool,
    /// The crossing against the HIVOSS / Setra design check for its traffic.
    pub design_check: DesignCheck,
}

/// What the guide's crowd check allows for the traffic a crossing is, and
/// what the deck did: one walker, or a group under the guide's 15
/// pedestrians, is traffic class TC1; more walkers on the deck at once
/// (overlapping logged trials) the class of their density
/// (`model::crowd::TrafficClass::of_walkers`).
#[derive(Debug, Clone, Serialize)]
pub struct DesignCheck {
    pub traffic_class: &'static str,
    /// Walkers on the deck during the crossing (1 when not counted).
    pub walkers: usize,
    /// `trials` (counted from overlapping trial windows) or `assumed` (a
    /// crossing found in the response: one walker is assumed).
    pub walkers_from: &'static str,
    /// The guide's acceleration for that class (every configured mode).
    pub guide_accel_mps2: f64,
    pub guide_class: String,
    /// The class of the measured crossing (the configured crossing metric).
    pub measured_class: String,
    /// Measured above the guide's class: the deck responds to this traffic
    /// beyond what the design check allows (on the reference bridge, the
    /// 4th harmonic the guide's load leaves out).
    pub beyond_guide: bool,
}

/// The design check of a crossing measured at `measured_mps2` with
/// `walkers` on the deck (`None`: not counted, one assumed).
pub fn design_check(cfg: &Config, measured_mps2: f64, walkers: Option<usize>) -> DesignCheck {
    use crate::model::crowd::{crowd_check, TrafficClass};
    let limits = crate::comfort::ComfortLimits::from_config(&cfg.comfort);
    let structure = cfg.structural_model();
    let width = cfg.deck_width_m();
    let measured = limits.classify(measured_mps2);
    let (n, walkers_from) = match walkers {
        Some(n) => (n.max(1), "trials"),
        None => (1, "assumed"),
    };
    if !(width.is_finite() && width > 0.0) {
        // No deck width known ([bridge] width_m, sensors off the axis).
        return DesignCheck {
            traffic_class: "TC1",
            walkers: n,
            walkers_from,
            guide_accel_mps2: f64::NAN,
            guide_class: "unknown".into(),
            measured_class: measured.to_string(),
            beyond_guide: false,
        };
    }
    let area = structure.span_m * width;
    let tc = TrafficClass::of_walkers(n, area);
    let c = crowd_check(&structure, width, tc.density(area));
    let guide = limits.classify(c.accel_mps2);
    DesignCheck {
        traffic_class: tc.name(),
        walkers: n,
        walkers_from,
        guide_accel_mps2: c.accel_mps2,
        guide_class: guide.to_string(),
        measured_class: measured.to_string(),
        beyond_guide: measured_mps2.is_finite() && measured > guide,
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("crossing {id}: {reason}")]
    Input { id: String, reason: String },
    #[error("crossing {id}: prediction failed: {reason}")]
    Model { id: String, reason: String },
}

/// Predicts `input` and compares. `tracked` = latest OMA modes (frequency,
/// damping) to pick mode 1 from.
pub fn compare(
    cfg: &Config,
    input: CrossingInput,
    tracked: &[(f64, f64)],
) -> Result<Comparison, CompareError> {
    let bad = |reason: String| CompareError::Input {
        id: input.id.clone(),
        reason,
    };
    for (name, v) in [
        ("mass", input.mass_kg),
        ("step frequency", input.step_hz),
        ("speed", input.speed_mps),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!("{name} {v} is not a positive number")));
        }
    }
    let mut structure = cfg.prediction_model();
    let m1 = &mut structure.modes[0];
    // OMA's baseline for mode 1: the configured bridge mode nearest to it.
    let base = cfg
        .bridge
        .modes
        .iter()
        .min_by(|a, b| {
            (a.frequency_hz - m1.frequency_hz)
                .abs()
                .total_cmp(&(b.frequency_hz - m1.frequency_hz).abs())
        })
        .map_or((m1.frequency_hz, m1.damping_ratio), |m| {
            (m.frequency_hz, m.damping_ratio)
        });
    let rel = cfg.live.tracked_mode_rel;
    let pick = tracked
        .iter()
        .filter(|(f, z)| {
            f.is_finite() && (0.0..1.0).contains(z) && ((f - base.0) / base.0).abs() <= rel
        })
        .min_by(|a, b| (a.0 - base.0).abs().total_cmp(&(b.0 - base.0).abs()));
    if let Some(&(f, z)) = pick {
        m1.frequency_hz *= f / base.0;
        if cfg.live.tracked_damping && base.1 > 0.0 {
            m1.damping_ratio *= z / base.1;
        }
    }
    let (model_frequency_hz, model_damping_ratio) = (m1.frequency_hz, m1.damping_ratio);
    let layout = cfg
        .sensor_layout()
        .unwrap_or_else(|| crate::campaign::reference_layout(cfg.bridge.span_m));
    let sensor = layout
        .iter()
        .find(|s| s.id == cfg.sensors.comfort_channel)
        .map(|s| SensorPoint {
            x_m: s.x_m,
            y_m: s.y_m,
        })
        .unwrap_or(SensorPoint {
            x_m: 0.5 * cfg.bridge.span_m,
            y_m: 0.0,
        });
    let model_err = |e: String| CompareError::Model {
        id: input.id.clone(),
        reason: e,
    };
    let pred = model::predict(
        &structure,
        &cfg.walker.msda(input.mass_kg),
        &StepFrequency::Constant { hz: input.step_hz },
        &Path::Crossing {
            speed_mps: input.speed_mps,
            lane_y_m: input.lane_y_m,
            direction: if input.forward {
                Direction::Forward
            } else {
                Direction::Backward
            },
        },
        &[sensor],
        &SimConfig::default(),
    )
    .map_err(|e| model_err(e.to_string()))?;
    let p = &cfg.processing;
    let f = comfort_figures(
        &pred.accel[0],
        pred.sample_rate_hz,
        &ComfortProcessing {
            band_low_hz: p.bandpass_low_hz,
            band_high_hz: p.bandpass_high_hz,
            band_order: p.bandpass_order,
            rms_window_s: p.rms_window_s,
            curve_step_s: 1.0 / p.rms_publish_hz,
        },
    )
    .map_err(|e| model_err(e.to_string()))?;
    let metric = crate::comfort::ComfortLimits::from_config(&cfg.comfort).crossing_metric;
    let (measured, predicted) = match metric {
        CrossingMetric::Peak if input.measured_peak_mps2.is_finite() => {
            (input.measured_peak_mps2, f.peak_mps2)
        }
        _ => (input.measured_mtvv_mps2, f.mtvv_mps2),
    };
    let ratio = measured / predicted;
    let design_check = design_check(cfg, measured, input.walkers);
    Ok(Comparison {
        design_check,
        exceeded: ratio > 1.0 + cfg.live.exceed_margin,
        ratio,
        predicted_peak_mps2: f.peak_mps2,
        predicted_mtvv_mps2: f.mtvv_mps2,
        model_frequency_hz,
        model_damping_ratio,
        model_from_oma: pick.is_some(),
        input,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::predict::{run_predict, ModelKind, PredictArgs};

    fn input(measured_mtvv: f64) -> CrossingInput {
        CrossingInput {
            source: "trial",
            id: "S1-T1".into(),
            t_ns: 0,
            mass_kg: 70.8,
            step_hz: 1.9,
            speed_mps: 1.3,
            lane_y_m: 0.0,
            forward: true,
            measured_peak_mps2: f64::NAN,
            measured_mtvv_mps2: measured_mtvv,
            walkers: None,
        }
    }

    #[test]
    fn predicts_what_spanwatch_predict_does_and_applies_the_margin() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        let cfg = Config::load(&path).unwrap();
        let cli = run_predict(&PredictArgs {
            model: ModelKind::Msda,
            mass_kg: 70.8,
            step_hz: 1.9,
            speed_mps: 1.3,
            lane_y_m: 0.0,
            backward: false,
            all_modes: false,
            structure: None,
            config: path,
            json: false,
            history: None,
            report: None,
            crowd: None,
        })
        .unwrap();
        let a11 = &cli.sensors[0];
        assert_eq!(a11.id, "A11");
        let c = compare(&cfg, input(1.0), &[]).unwrap();
        assert!((c.predicted_mtvv_mps2 - a11.mtvv_mps2).abs() < 1e-12 * a11.mtvv_mps2);
        assert!((c.predicted_peak_mps2 - a11.peak_mps2).abs() < 1e-12 * a11.peak_mps2);
        assert!(!c.model_from_oma && c.model_frequency_hz == 7.63);
        let m = cfg.live.exceed_margin;
        let just_over = compare(&cfg, input(a11.mtvv_mps2 * (1.0 + m) * 1.001), &[]).unwrap();
        let just_under = compare(&cfg, input(a11.mtvv_mps2 * (1.0 + m) * 0.999), &[]).unwrap();
        assert!(just_over.exceeded && !just_under.exceeded);
        assert!((just_over.ratio - (1.0 + m) * 1.001).abs() < 1e-9);
    }

    #[test]
    fn a_tracked_mode_near_mode_1_replaces_it_and_a_far_one_does_not() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        let cfg = Config::load(&path).unwrap();
        let c = compare(&cfg, input(1.0), &[(10.96, 0.013), (7.40, 0.02)]).unwrap();
        assert!(c.model_from_oma);
        // The calibrated 7.63 Hz moves as OMA's mode moved from 7.66 Hz;
        // damping stays the calibrated one unless asked for.
        assert!((c.model_frequency_hz - 7.63 * 7.40 / 7.66).abs() < 1e-12);
        assert_eq!(c.model_damping_ratio, 0.0155);
        let mut with_z = cfg.clone();
        with_z.live.tracked_damping = true;
        let cz = compare(&with_z, input(1.0), &[(7.40, 0.02)]).unwrap();
        assert!((cz.model_damping_ratio - 0.0155 * 0.02 / 0.014).abs() < 1e-12);
        assert!(cz.predicted_mtvv_mps2 < c.predicted_mtvv_mps2);
        let far = compare(&cfg, input(1.0), &[(10.96, 0.013)]).unwrap();
        assert!(!far.model_from_oma);
        // Detuning 1.9 Hz x 4 = 7.6 Hz from 7.63 to 7.40 Hz lowers the response.
        assert!(c.predicted_mtvv_mps2 < far.predicted_mtvv_mps2);
        let e = compare(
            &cfg,
            CrossingInput {
                step_hz: f64::NAN,
                ..input(1.0)
            },
            &[],
        );
        assert!(matches!(e, Err(CompareError::Input { .. })));
    }

    /// The reference bridge passes the guide's check at TC1 (CL1: its modes
    /// are outside the guide's ranges), so a measured CL2 crossing is
    /// beyond it and a CL1 crossing is not.
    #[test]
    fn a_crossing_above_the_guides_class_is_beyond_the_design_check() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        let cfg = Config::load(&path).unwrap();
        let d = design_check(&cfg, 0.75, None);
        assert_eq!(
            (d.guide_class.as_str(), d.measured_class.as_str()),
            ("CL1", "CL2")
        );
        assert_eq!(d.guide_accel_mps2, 0.0);
        assert!(d.beyond_guide);
        assert_eq!(
            (d.traffic_class, d.walkers, d.walkers_from),
            ("TC1", 1, "assumed")
        );
        assert!(!design_check(&cfg, 0.3, None).beyond_guide);
        assert!(!design_check(&cfg, f64::NAN, None).beyond_guide);
        let c = compare(&cfg, input(0.75), &[]).unwrap();
        assert!(c.design_check.beyond_guide);
    }

    /// Walkers counted on the deck set the traffic class and so the guide's
    /// figure: on a deck like the reference one with its first mode moved to
    /// 2 Hz (inside the guide's range), 16 walkers (1.10 P/m², TC5) give the
    /// guide's TC5 figure, a group of 15 or fewer its TC1 figure.
    #[test]
    fn walkers_counted_on_the_deck_set_the_traffic_class() {
        use crate::model::crowd::{crowd_check, TrafficClass};
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/frp-footbridge.toml");
        let mut cfg = Config::load(&path).unwrap();
        cfg.bridge.modes[0].frequency_hz = 2.0;
        let (s, w) = (cfg.structural_model(), cfg.deck_width_m());
        let a = s.span_m * w;
        let tc1 = crowd_check(&s, w, TrafficClass::TC1.density(a)).accel_mps2;
        let tc5 = crowd_check(&s, w, TrafficClass::TC5.density(a)).accel_mps2;
        assert!(tc5 > tc1 && tc1 > 0.0, "{tc1} {tc5}");
        let d = design_check(&cfg, 0.1, Some(16));
        assert_eq!(
            (d.traffic_class, d.walkers, d.walkers_from),
            ("TC5", 16, "trials")
        );
        assert_eq!(d.guide_accel_mps2, tc5);
        for n in [Some(2), Some(15), None] {
            let d = design_check(&cfg, 0.1, n);
            assert_eq!(d.traffic_class, "TC1");
            assert_eq!(d.guide_accel_mps2, tc1);
        }
        let c = compare(
            &cfg,
            CrossingInput {
                walkers: Some(3),
                ..input(0.1)
            },
            &[],
        )
        .unwrap();
        assert_eq!(
            (c.design_check.walkers, c.design_check.walkers_from),
            (3, "trials")
        );
    }
}
