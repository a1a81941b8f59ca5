//! `spanwatch identify FILE` (the MSDA walker from a walking campaign, sec.
//! 4.6) and `spanwatch parametric` (sec. 5.3).

use super::replay::process_recording;
use super::CliError;
use crate::campaign::Sensor;
use crate::config::Config;
use crate::dsp::Decimator;
use crate::identify::{
    identify_msda, parametric, IdentifyConfig, IdentifyReport, MeasuredTrial, ParametricConfig,
    ParametricReport,
};
use crate::model::SensorPoint;
use crate::pipeline::PipelineOptions;
use crate::record::Reader;
use serde::Serialize;
use std::path::Path;

/// The walking trials of a recording as identification wants them: the
/// comfort channel's decimated signal from each crossing's capture, its time
/// corrected for the decimator's delay.
pub fn measured_trials(
    file: &Path,
    cfg: &Config,
    progress: bool,
) -> Result<(Vec<MeasuredTrial>, Vec<Sensor>), CliError> {
    let sensors = recording_sensors(file, cfg)?;
    let report = process_recording(file, cfg, PipelineOptions::default(), progress)?;
    let comfort = &cfg.sensors.comfort_channel;
    let col = sensors
        .iter()
        .position(|s| &s.id == comfort)
        .ok_or_else(|| CliError::Data {
            path: file.to_path_buf(),
            reason: format!(
                "the comfort channel {comfort} has no position in the recording or configuration"
            ),
        })?;
    let sensor = &sensors[col];
    // The decimator delays the signal: shift it back, at mode 1.
    let f1 = cfg.prediction_modes()[0].frequency_hz;
    let mut out = Vec::new();
    for c in &report.crossings {
        let Some(cap) = &c.capture else { continue };
        if c.figures.interrupted || cap.interrupted {
            continue;
        }
        let fs_in = cap.sample_rate_hz * cap.decimation as f64;
        let delay = Decimator::new(fs_in, cap.decimation, 1)
            .map(|d| d.group_delay_s(f1))
            .unwrap_or(0.0);
        out.push(MeasuredTrial {
            trial: cap.trial.clone(),
            sample_rate_hz: cap.sample_rate_hz,
            signal: cap.channel(col),
            t0_s: cap.t0_s - delay,
            sensor: SensorPoint {
                x_m: sensor.x_m,
                y_m: sensor.y_m,
            },
        });
    }
    if out.is_empty() {
        return Err(CliError::Data {
            path: file.to_path_buf(),
            reason: "no complete walking trial (/campaign/trial) in the recording".into(),
        });
    }
    Ok((out, sensors))
}

/// Sensor positions: the recording's `spanwatch.sensors`, else the configuration's.
/// Columns follow the recording's channel order.
pub fn recording_sensors(file: &Path, cfg: &Config) -> Result<Vec<Sensor>, CliError> {
    let reader = Reader::open(file).map_err(|e| CliError::NoInput {
        path: file.to_path_buf(),
        reason: e.to_string(),
    })?;
    let from_file = reader.sensors().map(|(s, _)| s).unwrap_or_default();
    let configured = cfg.sensor_layout().unwrap_or_default();
    let mut channels: Vec<String> = Vec::new();
    for item in reader {
        if let crate::record::Item::Accel(b) = item {
            channels = b.channels.to_vec();
            break;
        }
    }
    Ok(channels
        .iter()
        .map(|id| {
            from_file
                .iter()
                .chain(&configured)
                .find(|s| &s.id == id)
                .cloned()
                .unwrap_or(Sensor {
                    id: id.clone(),
                    x_m: f64::NAN,
                    y_m: f64::NAN,
                    axis: "z".into(),
                })
        })
        .collect())
}

#[derive(Debug, Serialize)]
pub struct IdentifyOutput {
    pub file: String,
    pub trials: Vec<String>,
    #[serde(flatten)]
    pub report: IdentifyReport,
    pub wall_s: f64,
    /// For a synthetic recording with its truth file beside it: the mean of
    /// the generating walkers' parameters over the trials used (PARAM_NAMES order).
    pub truth_mean: Option<Vec<f64>>,
}

/// Mean generating parameters of the trials' subjects, from `FILE.truth.json`.
fn truth_mean(file: &Path, trials: &[MeasuredTrial]) -> Option<Vec<f64>> {
    let text = std::fs::read_to_string(crate::synth::truth_path(file)).ok()?;
    let truth: serde_json::Value = serde_json::from_str(&text).ok()?;
    let subjects = truth["subjects"].as_array()?;
    let mut sum = [0.0; 7];
    for t in trials {
        let s = subjects
            .iter()
            .find(|s| s["id"] == t.trial.subject.as_str())?;
        let b = &s["body"];
        let vals = [
            b["mass_kg"].as_f64()?,
            b["frequency_hz"].as_f64()?,
            b["damping_ratio"].as_f64()?,
            s["glf"][0].as_f64()?,
            s["glf"][1].as_f64()?,
            s["glf"][2].as_f64()?,
            s["glf"][3].as_f64()?,
        ];
        for (a, v) in sum.iter_mut().zip(vals) {
            *a += v;
        }
    }
    Some(sum.iter().map(|v| v / trials.len().max(1) as f64).collect())
}

/// The trials walked at the most common metronome frequency: the paper's
/// objective is the mean running-RMS curve of repeated crossings (fig. 6c),
/// which only means something for crossings at one step frequency.
pub fn at_common_step_frequency(trials: Vec<MeasuredTrial>) -> Vec<MeasuredTrial> {
    let key = |t: &MeasuredTrial| (t.trial.step_hz * 100.0).round() as i64;
    let mut counts = std::collections::BTreeMap::new();
    for t in &trials {
        *counts.entry(key(t)).or_insert(0usize) += 1;
    }
    let Some((&best, _)) = counts.iter().max_by_key(|(_, n)| **n) else {
        return trials;
    };
    trials.into_iter().filter(|t| key(t) == best).collect()
}

/// The ISO 10137 moving force's running-RMS curve of each trial (fig. 9),
/// simulated as identification simulates the walker (same rate, substeps
/// and window).
fn moving_force_curves(
    trials: &[MeasuredTrial],
    model: &crate::model::ModalModel,
    window: &crate::identify::CurveWindow,
    substeps: u32,
) -> Result<Vec<Vec<f64>>, CliError> {
    use crate::model::{Direction, Path as Walk, Prediction, SimConfig, Simulator, StepFrequency};
    let err = |e: String| CliError::Other(format!("moving-force prediction: {e}"));
    let mut sim = Simulator::new();
    let mut out = Prediction::default();
    let mut curves = Vec::with_capacity(trials.len());
    for t in trials {
        let tr = &t.trial;
        let walker = crate::identify::diagnose::WalkerSpec::IsoMovingForce { glf_scale: 1.0 }
            .walker(tr)
            .map_err(|e| err(e.to_string()))?;
        let n = window.n_points(t.duration_s());
        let t_end = (n - 1) as f64 * window.step_s;
        let sc = SimConfig {
            output_rate_hz: t.sample_rate_hz,
            substeps,
            samples_per_step: 1,
            tail_s: (t_end - model.span_m / tr.speed_mps).max(0.0) + 2.0 / t.sample_rate_hz,
        };
        sim.run(
            model,
            &walker,
            &StepFrequency::Constant { hz: tr.step_hz },
            &Walk::Crossing {
                speed_mps: tr.speed_mps,
                lane_y_m: tr.lane_y_m,
                direction: if tr.forward() {
                    Direction::Forward
                } else {
                    Direction::Backward
                },
            },
            &[t.sensor],
            &sc,
            &mut out,
        )
        .map_err(|e| err(e.to_string()))?;
        let mut proc = crate::identify::CurveProcessor::new(t.sample_rate_hz, &window.band)
            .map_err(|e| err(e.to_string()))?;
        let mut c = Vec::new();
        proc.curve_into(&out.accel[0], 0.0, window.step_s, n, &mut c, &tr.trial)
            .map_err(|e| err(e.to_string()))?;
        curves.push(c);
    }
    Ok(curves)
}

/// Measured running-RMS curves and the mean predictions of the ISO moving
/// force and the identified walker, J2 of each in its label, for the
/// report (figs. 9 and 12).
fn identify_curves(
    trials: &[MeasuredTrial],
    cfg: &Config,
    report: &IdentifyReport,
) -> Result<crate::report::pages::IdentifyCurves, CliError> {
    use crate::identify::{j2_pct, mean_curve};
    use crate::report::plot::{mean_of, trim_to_majority, Curve};
    let icfg = IdentifyConfig::default();
    let model = cfg.prediction_model();
    let mut ev = crate::identify::msda::TrialEvaluator::new(
        trials,
        &model,
        crate::identify::Objective::PerTrial,
        &icfg.window,
        icfg.substeps,
    )
    .map_err(|e| CliError::Other(e.to_string()))?;
    let measured: Vec<Vec<f64>> = (0..trials.len())
        .filter_map(|i| ev.measured(i).map(|m| m.to_vec()))
        .collect();
    let msda = ev
        .predicted_curves(&report.params.to_vec())
        .map_err(|e| CliError::Other(e.to_string()))?;
    let mf = moving_force_curves(trials, &model, &icfg.window, icfg.substeps)?;
    // J2 as identification defines it: the mean predicted curve against
    // the mean measured one, each trial over its own window.
    fn slices(v: &[Vec<f64>]) -> Vec<&[f64]> {
        v.iter().map(|c| c.as_slice()).collect()
    }
    let measured_mean = mean_curve(&slices(&measured));
    let j2 = |p: &[Vec<f64>]| j2_pct(&mean_curve(&slices(p)), &measured_mean).unwrap_or(f64::NAN);
    Ok(crate::report::pages::IdentifyCurves {
        dt_s: icfg.window.step_s,
        predicted: vec![
            Curve::new(
                format!("ISO 10137 moving force, J2 {:.1} %", j2(&mf)),
                mean_of(&trim_to_majority(&mf)),
            ),
            Curve::new(
                format!("identified MSDA walker, J2 {:.1} %", j2(&msda)),
                mean_of(&trim_to_majority(&msda)),
            ),
        ],
        measured,
    })
}

#[allow(clippy::too_many_arguments)]
pub fn identify(
    file: &Path,
    config: &Path,
    json: bool,
    runs: Option<usize>,
    seed: u64,
    all_trials: bool,
    quiet: bool,
    report_dir: Option<&Path>,
) -> Result<(), CliError> {
    use std::io::IsTerminal;
    if let Some(r) = runs {
        super::usage_range("--runs", r, 1, 1000)?;
    }
    let cfg = Config::load(config)?;
    let file = super::ensure_recording(file)?;
    let (all, _) = measured_trials(
        &file,
        &cfg,
        !json && !quiet && std::io::stderr().is_terminal(),
    )?;
    let trials = if all_trials {
        all
    } else {
        at_common_step_frequency(all)
    };
    let mut icfg = IdentifyConfig {
        seed,
        progress: super::progress_lines(quiet).scoped("identify"),
        ..IdentifyConfig::default()
    };
    icfg.window.band = cfg.curve_band();
    if let Some(r) = runs {
        icfg.runs = r;
    }
    let started = std::time::Instant::now();
    let report =
        identify_msda(&trials, &cfg.prediction_model(), &icfg).map_err(|e| CliError::Data {
            path: file.clone(),
            reason: format!("identification: {e}"),
        })?;
    let out = IdentifyOutput {
        file: file.display().to_string(),
        trials: trials.iter().map(|t| t.trial.trial.clone()).collect(),
        report,
        wall_s: started.elapsed().as_secs_f64(),
        truth_mean: truth_mean(&file, &trials),
    };
    if let Some(dir) = report_dir {
        let curves = identify_curves(&trials, &cfg, &out.report)?;
        super::write_page(
            dir,
            crate::report::pages::identify_page(&out.report, &curves),
            &super::provenance(&[&file], Some(config)),
            false,
        )?;
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    let r = &out.report;
    println!(
        "{}: {} trials (mean mass {:.1} kg); {:?}, {} runs, {} valid (J2 <= {} %), {} evaluations, {:.1} s",
        out.file,
        r.n_trials,
        r.mean_mass_kg,
        r.method,
        r.runs,
        r.valid_runs,
        r.valid_j2_pct,
        r.evaluations,
        out.wall_s
    );
    println!(
        "J2 of the mean parameters {:.2} %, best run {:.2} %  (J2 = RMSE of the 1 s running RMS / measured MTVV)",
        r.mean_params_j2_pct, r.best_j2_pct
    );
    println!(
        "{:<8} {:>10} {:>9} {:>10} {:>10} {:>10} {:>9}  {:<12} {:>10}",
        "param", "mean", "std", "min", "max", "spread/box", "dJ2 %", "identifiable", "truth"
    );
    for (k, p) in r.summary.iter().enumerate() {
        let truth = out
            .truth_mean
            .as_ref()
            .map_or("-".to_string(), |t| format!("{:.4}", t[k]));
        println!(
            "{:<8} {:>10.4} {:>9.4} {:>10.4} {:>10.4} {:>10.2} {:>9.3}  {:<12} {:>10}",
            p.name,
            p.mean,
            p.std,
            p.min,
            p.max,
            p.rel_spread,
            p.delta_j2,
            format!("{:?}", p.verdict),
            truth
        );
    }
    if out.truth_mean.is_some() {
        println!("(truth: mean of the generating walkers of these trials, from the truth file beside the recording)");
    }
    println!("(dJ2: the smallest rise of J2 when the parameter moves by 10 % of its box, the others re-optimised)");
    Ok(())
}

pub fn run_parametric(
    config: &Path,
    samples: usize,
    seed: u64,
) -> Result<ParametricReport, CliError> {
    let cfg = Config::load(config)?;
    let mut pcfg = ParametricConfig {
        samples,
        seed,
        ..ParametricConfig::default()
    };
    pcfg.window.band = cfg.curve_band();
    let base = crate::identify::MsdaParams {
        m_h_kg: cfg.walker.body_mass_factor * pcfg.walker_mass_kg,
        f_h_hz: cfg.walker.frequency_hz,
        zeta_h: cfg.walker.damping_ratio,
        glf: cfg.walker.glf,
    };
    parametric(&cfg.prediction_model(), &base, &pcfg).map_err(|e| CliError::Usage(e.to_string()))
}

pub fn parametric_cmd(
    config: &Path,
    json: bool,
    samples: usize,
    seed: u64,
    report_dir: Option<&Path>,
) -> Result<(), CliError> {
    let r = run_parametric(config, samples, seed)?;
    if let Some(dir) = report_dir {
        let cfg = Config::load(config)?;
        super::write_page(
            dir,
            crate::report::pages::parametric_page(&r, &cfg),
            &super::provenance(&[], Some(config)),
            false,
        )?;
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "sec. 5.3 parametric analysis: {} samples per parameter, base MTVV {:.3} m/s^2",
        samples, r.base_mtvv
    );
    println!(
        "{:<8} {:>12} {:>12} {:>11} {:>10} {:>9}",
        "param", "MTVV min", "MTVV max", "MTVV std", "CV %", "Spearman"
    );
    for p in &r.parameters {
        let (lo, hi) = p
            .mtvv
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        println!(
            "{:<8} {:>12.3} {:>12.3} {:>11.4} {:>10.2} {:>9.2}",
            p.name,
            lo,
            hi,
            p.mtvv_std,
            p.mtvv_cv * 100.0,
            p.spearman
        );
    }
    println!(
        "influence by band width (the paper's reading): {}",
        r.ranking.join(" > ")
    );
    println!(
        "influence by MTVV std:                         {}",
        r.ranking_std.join(" > ")
    );
    Ok(())
}
