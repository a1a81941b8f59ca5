//! Synthetic "measured" crossings for tests and benches: what the pipeline
//! would hand over for a walker with KNOWN parameters. Not measurements.
//!
//! The deck response is simulated at 5120 Hz with the model's default fine
//! step, preceded by `pre_s` of rest, decimated by 64 with the default
//! anti-alias decimator (as the pipeline does), and Gaussian noise is added
//! at 80 Hz. `t0_s` is set to -pre_s minus the decimator's group delay at
//! the first mode's frequency, the compensation the pipeline must apply.

use super::{IdentifyError, MeasuredTrial};
use crate::campaign::Trial;
use crate::dsp::Decimator;
use crate::model::{
    predict, Direction, ModalModel, Path, SensorPoint, SimConfig, StepFrequency, WalkerModel,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticSpec {
    pub name: String,
    pub subject: String,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub forward: bool,
    pub walker: WalkerModel,
    pub sensor: SensorPoint,
    /// Rest before entry and recording after exit (s).
    pub pre_s: f64,
    pub post_s: f64,
    /// Noise sigma at 80 Hz (m/s^2).
    pub noise: f64,
    pub seed: u64,
}

pub fn synthetic_trial(
    model: &ModalModel,
    spec: &SyntheticSpec,
) -> Result<MeasuredTrial, IdentifyError> {
    let fs = 5120.0;
    let factor = 64;
    let path = Path::Crossing {
        speed_mps: spec.speed_mps,
        lane_y_m: spec.sensor.y_m,
        direction: if spec.forward {
            Direction::Forward
        } else {
            Direction::Backward
        },
    };
    let cfg = SimConfig {
        tail_s: spec.post_s,
        ..SimConfig::default()
    };
    let p = predict(
        model,
        &spec.walker,
        &StepFrequency::Constant { hz: spec.step_hz },
        &path,
        &[spec.sensor],
        &cfg,
    )?;
    let n_pre = (spec.pre_s * fs).round() as usize;
    let mut fine = vec![0.0; n_pre];
    fine.extend_from_slice(&p.accel[0]);
    let mut dec = Decimator::new(fs, factor, 1)?;
    let f1 = model.modes.first().map_or(7.63, |m| m.frequency_hz);
    let delay = dec.group_delay_s(f1);
    let mut signal = Vec::with_capacity(fine.len() / factor + 1);
    dec.process(&fine, &mut signal)?;
    let noise = Normal::new(0.0, spec.noise.max(0.0))
        .map_err(|e| IdentifyError::Config(format!("noise: {e}")))?;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    for v in &mut signal {
        *v += noise.sample(&mut rng);
    }
    let enter_ns = 1_000_000_000_000u64;
    let exit_ns = enter_ns + (p.exit_s * 1e9).round() as u64;
    Ok(MeasuredTrial {
        trial: Trial {
            trial: spec.name.clone(),
            subject: spec.subject.clone(),
            mass_kg: spec.mass_kg,
            step_hz: spec.step_hz,
            speed_mps: spec.speed_mps,
            direction: if spec.forward { "+x" } else { "-x" }.to_string(),
            lane_y_m: spec.sensor.y_m,
            enter_ns,
            exit_ns,
        },
        sample_rate_hz: fs / factor as f64,
        signal,
        t0_s: -(n_pre as f64) / fs - delay,
        sensor: spec.sensor,
    })
}

/// Table 2's six subjects (kg).
pub const PAPER_SUBJECT_MASSES_KG: [f64; 6] = [71.8, 68.8, 78.2, 68.0, 71.9, 65.8];

/// A synthetic campaign like sec. 3.3: each of the six subjects of table 2
/// crosses `crossings` times at the midspan centre sensor, alternating
/// direction, with step frequency 1.9 Hz +- 0.01 (a metronome) and speed 1.3 +- 0.05 m/s
/// (uniform, seeded), all driven by the MSDA walker `truth` (body mass
/// scaled with the subject, W_h = subject weight), noise `noise` at 80 Hz.
pub fn paper_like_campaign(
    model: &ModalModel,
    truth: &super::MsdaParams,
    crossings: usize,
    noise: f64,
    seed: u64,
) -> Result<Vec<MeasuredTrial>, IdentifyError> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mean_mass =
        PAPER_SUBJECT_MASSES_KG.iter().sum::<f64>() / PAPER_SUBJECT_MASSES_KG.len() as f64;
    let mut out = Vec::new();
    for (s, &mass) in PAPER_SUBJECT_MASSES_KG.iter().enumerate() {
        for c in 0..crossings {
            let step_hz = 1.9 + 0.01 * (2.0 * rng.random::<f64>() - 1.0);
            let speed_mps = 1.3 + 0.05 * (2.0 * rng.random::<f64>() - 1.0);
            let spec = SyntheticSpec {
                name: format!("S{}-{}", s + 1, c + 1),
                subject: format!("S{}", s + 1),
                mass_kg: mass,
                step_hz,
                speed_mps,
                forward: c % 2 == 0,
                walker: truth.walker(mass, mean_mass),
                sensor: SensorPoint {
                    x_m: model.span_m / 2.0,
                    y_m: 0.0,
                },
                pre_s: 1.0,
                post_s: 3.0,
                noise,
                seed: rng.random(),
            };
            out.push(synthetic_trial(model, &spec)?);
        }
    }
    Ok(out)
}
