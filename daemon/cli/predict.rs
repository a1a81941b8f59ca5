//! `spanwatch predict`: one walker crossing the bridge, simulated with the
//! chosen walker model, and the comfort figures at every sensor.

use super::CliError;
use crate::comfort::ComfortLimits;
use crate::config::Config;
use crate::dsp::{comfort_figures, ComfortProcessing};
use crate::model::{
    self, Direction, ModalModel, Path as WalkPath, SensorPoint, SimConfig, StepFrequency,
    WalkerModel,
};
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Moving force, ISO 10137 DLFs, W = walker weight (sec. 4.4).
    Mf,
    /// Moving mass-spring-damper-actuator (HSI, eqs. 10-12).
    Msda,
    /// Moving mass-spring-damper plus external force with VDLFs (eq. 14).
    Msd,
}

pub struct PredictArgs {
    pub model: ModelKind,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub lane_y_m: f64,
    pub backward: bool,
    /// Simulate every mode of `bridge.modes` instead of the prediction model.
    pub all_modes: bool,
    /// A modal model file (`spanwatch update --output`) instead of the
    /// configuration's: its first mode, or all with `all_modes`.
    pub structure: Option<PathBuf>,
    pub config: PathBuf,
    pub json: bool,
    /// Write the time history (CSV: t, x_walker, one column per sensor).
    pub history: Option<PathBuf>,
    /// Write an HTML report page to DIR/index.html.
    pub report: Option<PathBuf>,
    /// The HIVOSS crowd check: `TC1`..`TC5`, `all`, or pedestrians per m².
    pub crowd: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct PredictReport {
    pub model: ModelKind,
    pub walker: WalkerModel,
    pub structure: ModalModel,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub lane_y_m: f64,
    pub exit_s: f64,
    /// The comfort channel first, then the others in layout order.
    pub sensors: Vec<SensorFigures>,
    /// The signals behind the figures, for `--report` (not in the JSON).
    #[serde(skip)]
    pub history: PredictHistory,
    /// `--crowd`: the HIVOSS / Setra design check for crowds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crowd: Option<CrowdReport>,
}

/// The guide's check of every structural mode for each density asked for.
#[derive(Debug, Serialize)]
pub struct CrowdReport {
    pub guide: &'static str,
    pub width_m: f64,
    pub area_m2: f64,
    pub force_per_pedestrian_n: f64,
    pub classes: Vec<CrowdRow>,
    /// Said when the guide sees no resonance at all (every mode outside its
    /// frequency ranges) while one walker's prediction leaves CL1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct CrowdRow {
    /// `TC1`..`TC5`, or `density` for a density given as a number.
    pub traffic_class: String,
    #[serde(flatten)]
    pub check: model::crowd::CrowdCheck,
    pub comfort_class: String,
}

/// Pedestrian densities the guide's model was written for, and beyond.
pub const CROWD_DENSITY: (f64, f64) = (0.001, 6.0);

fn crowd_report(
    arg: &str,
    cfg: &Config,
    single: Option<&SensorFigures>,
) -> Result<CrowdReport, CliError> {
    use model::crowd::{crowd_check, TrafficClass};
    let structure = cfg.structural_model();
    let width = cfg.deck_width_m();
    if !(width.is_finite() && width > 0.0) {
        return Err(CliError::Usage(
            "--crowd: the deck's width is unknown: set [bridge] width_m".into(),
        ));
    }
    let area = structure.span_m * width;
    let asked: Vec<(String, f64)> = if arg.eq_ignore_ascii_case("all") {
        TrafficClass::ALL
            .iter()
            .map(|c| (format!("{c:?}"), c.density(area)))
            .collect()
    } else if let Some(c) = TrafficClass::parse(arg) {
        vec![(format!("{c:?}"), c.density(area))]
    } else {
        let d: f64 = arg.parse().map_err(|_| {
            CliError::Usage(format!(
                "--crowd {arg:?}: expected TC1..TC5, all, or a density in pedestrians per m^2"
            ))
        })?;
        in_range("--crowd", d, CROWD_DENSITY, "pedestrians per m^2")?;
        vec![("density".into(), d)]
    };
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let classes: Vec<CrowdRow> = asked
        .into_iter()
        .map(|(name, d)| {
            let check = crowd_check(&structure, width, d);
            CrowdRow {
                traffic_class: name,
                comfort_class: limits.classify(check.accel_mps2).to_string(),
                check,
            }
        })
        .collect();
    let unseen = classes
        .iter()
        .all(|c| c.check.modes.iter().all(|m| m.psi == 0.0));
    let note = match single {
        Some(s) if unseen && limits.classify(s.mtvv_mps2) != limits.classify(0.0) => Some(format!(
            "every mode is outside the guide's frequency ranges (1.25-2.3 Hz, 2.5-4.6 Hz): it sees no resonance at any density. Its load has no harmonic above the second, yet one walker's prediction here reaches {} at {} (MTVV {:.3} m/s^2): a higher harmonic meets a mode the guide leaves out",
            s.comfort_class, s.id, s.mtvv_mps2
        )),
        _ if unseen => Some("every mode is outside the guide's frequency ranges (1.25-2.3 Hz, 2.5-4.6 Hz): it sees no resonance at any density".into()),
        _ => None,
    };
    Ok(CrowdReport {
        guide: "HIVOSS design of footbridges (2008) / Setra (2006): vertical, steady resonance per mode",
        width_m: width,
        area_m2: area,
        force_per_pedestrian_n: model::crowd::P_VERTICAL_N,
        classes,
        note,
    })
}

/// Per sensor, in the order of [`PredictReport::sensors`].
#[derive(Debug, Clone, Default)]
pub struct PredictHistory {
    pub sample_rate_hz: f64,
    /// Unfiltered simulated acceleration (m/s^2).
    pub accel: Vec<Vec<f64>>,
    /// Band-passed running RMS, `curve_step_s` apart.
    pub rms_curves: Vec<Vec<f64>>,
    pub curve_step_s: f64,
}

#[derive(Debug, Serialize)]
pub struct SensorFigures {
    pub id: String,
    pub x_m: f64,
    pub y_m: f64,
    /// Band-passed as the measured data are (processing section).
    pub peak_mps2: f64,
    pub mtvv_mps2: f64,
    pub comfort_class: String,
    /// Peak of the unfiltered simulated acceleration.
    pub raw_peak_mps2: f64,
    /// ISO 2631-1 Wk-weighted RMS, MTVV and VDV of the simulated
    /// acceleration (beside the band-passed figures the paper uses); absent
    /// below the weighting's lowest rate (1 kHz).
    pub wk: Option<crate::dsp::WeightedFigures>,
}

/// Builds the walker model the CLI names from the configuration's walker.
pub fn walker_model(
    cfg: &Config,
    kind: ModelKind,
    mass_kg: f64,
    step_hz: f64,
) -> Result<WalkerModel, CliError> {
    Ok(match kind {
        ModelKind::Msda => cfg.walker.msda(mass_kg),
        ModelKind::Msd => cfg.walker.msd_force(mass_kg),
        ModelKind::Mf => WalkerModel::MovingForce {
            weight_n: mass_kg * model::GRAVITY,
            dlf: model::Harmonics::paper(
                model::iso10137_dlf(step_hz).map_err(|e| CliError::Usage(e.to_string()))?,
            ),
        },
    })
}

/// What a crossing can be: a pedestrian's mass, a walking or jogging step
/// frequency and speed, a walking line on the deck. Outside them the models
/// are not valid (and `--mass 1e9` gave a 170-digit acceleration).
pub const MASS_KG: (f64, f64) = (20.0, 200.0);
pub const STEP_HZ: (f64, f64) = (1.0, 3.5);
pub const SPEED_MPS: (f64, f64) = (0.3, 6.0);

fn in_range(flag: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> Result<(), CliError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(CliError::Usage(format!(
            "{flag} {v}: must be in [{lo}, {hi}] {unit}"
        )))
    }
}

/// The arguments' ranges (exit 64 with the allowed range); the lane is
/// checked against the deck's half width (`[bridge] width_m`, else the
/// sensors' outermost line).
pub fn check_args(a: &PredictArgs, cfg: &Config) -> Result<(), CliError> {
    in_range("--mass", a.mass_kg, MASS_KG, "kg")?;
    in_range("--step-hz", a.step_hz, STEP_HZ, "Hz")?;
    in_range("--speed", a.speed_mps, SPEED_MPS, "m/s")?;
    let half = cfg.bridge.width_m.map(|w| w / 2.0).unwrap_or_else(|| {
        cfg.sensor_layout()
            .unwrap_or_else(|| crate::campaign::reference_layout(cfg.bridge.span_m))
            .iter()
            .map(|s| s.y_m.abs())
            .fold(0.0, f64::max)
    });
    in_range("--lane", a.lane_y_m, (-half, half), "m (the deck's width)")
}

/// A modal model file: `{span_m, modes: [...]}` as `spanwatch update
/// --output` writes it (other keys ignored). Exit 66 unreadable, 65 not a
/// valid modal model.
pub fn read_structure(path: &Path) -> Result<ModalModel, CliError> {
    let text = std::fs::read_to_string(path).map_err(|e| CliError::NoInput {
        path: path.to_path_buf(),
        reason: format!("cannot read: {e}"),
    })?;
    let bad = |reason: String| CliError::Data {
        path: path.to_path_buf(),
        reason,
    };
    let m: ModalModel =
        serde_json::from_str(&text).map_err(|e| bad(format!("not a modal model file: {e}")))?;
    if m.modes.is_empty() {
        return Err(bad("no mode".into()));
    }
    m.validate().map_err(|e| bad(e.to_string()))?;
    Ok(m)
}

pub fn run_predict(a: &PredictArgs) -> Result<PredictReport, CliError> {
    let cfg = Config::load(&a.config)?;
    check_args(a, &cfg)?;
    let structure = match &a.structure {
        Some(path) => {
            let mut m = read_structure(path)?;
            if !a.all_modes {
                m.modes.truncate(1);
            }
            m
        }
        None if a.all_modes => cfg.structural_model(),
        None => cfg.prediction_model(),
    };
    let walker = walker_model(&cfg, a.model, a.mass_kg, a.step_hz)?;
    let layout = cfg
        .sensor_layout()
        .unwrap_or_else(|| crate::campaign::reference_layout(cfg.bridge.span_m));
    let points: Vec<SensorPoint> = layout
        .iter()
        .map(|s| SensorPoint {
            x_m: s.x_m,
            y_m: s.y_m,
        })
        .collect();
    let path = WalkPath::Crossing {
        speed_mps: a.speed_mps,
        lane_y_m: a.lane_y_m,
        direction: if a.backward {
            Direction::Backward
        } else {
            Direction::Forward
        },
    };
    let sim = SimConfig::default();
    let pred = model::predict(
        &structure,
        &walker,
        &StepFrequency::Constant { hz: a.step_hz },
        &path,
        &points,
        &sim,
    )
    .map_err(|e| CliError::Usage(e.to_string()))?;
    let proc = ComfortProcessing {
        band_low_hz: cfg.processing.bandpass_low_hz,
        band_high_hz: cfg.processing.bandpass_high_hz,
        band_order: cfg.processing.bandpass_order,
        rms_window_s: cfg.processing.rms_window_s,
        curve_step_s: 1.0 / cfg.processing.rms_publish_hz,
    };
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let mut sensors = Vec::with_capacity(layout.len());
    let mut history = PredictHistory {
        sample_rate_hz: pred.sample_rate_hz,
        curve_step_s: proc.curve_step_s,
        ..PredictHistory::default()
    };
    for (s, acc) in layout.iter().zip(&pred.accel) {
        let f = comfort_figures(acc, pred.sample_rate_hz, &proc)
            .map_err(|e| CliError::Other(e.to_string()))?;
        let verdict = limits.assess_crossing(f.peak_mps2, f.mtvv_mps2);
        sensors.push(SensorFigures {
            id: s.id.clone(),
            x_m: s.x_m,
            y_m: s.y_m,
            peak_mps2: f.peak_mps2,
            mtvv_mps2: f.mtvv_mps2,
            comfort_class: verdict.class.to_string(),
            raw_peak_mps2: acc.iter().fold(0.0f64, |m, v| m.max(v.abs())),
            wk: crate::dsp::weighted_figures(
                acc,
                pred.sample_rate_hz,
                crate::dsp::Weighting::Wk,
                proc.rms_window_s,
            )
            .ok(),
        });
        history.curve_step_s = f.curve_step_s;
        history.rms_curves.push(f.rms_curve);
        history.accel.push(acc.clone());
    }
    if let Some(k) = sensors
        .iter()
        .position(|s| s.id == cfg.sensors.comfort_channel)
    {
        let c = sensors.remove(k);
        sensors.insert(0, c);
        let a = history.accel.remove(k);
        history.accel.insert(0, a);
        let r = history.rms_curves.remove(k);
        history.rms_curves.insert(0, r);
    }
    if let Some(h) = &a.history {
        write_history(
            h,
            &layout.iter().map(|s| s.id.as_str()).collect::<Vec<_>>(),
            &pred,
        )?;
    }
    let crowd = match &a.crowd {
        Some(arg) => Some(crowd_report(arg, &cfg, sensors.first())?),
        None => None,
    };
    Ok(PredictReport {
        model: a.model,
        walker,
        structure,
        step_hz: a.step_hz,
        speed_mps: a.speed_mps,
        lane_y_m: a.lane_y_m,
        exit_s: pred.exit_s,
        sensors,
        history,
        crowd,
    })
}

fn write_history(path: &Path, ids: &[&str], p: &model::Prediction) -> Result<(), CliError> {
    use std::io::Write;
    let err = |e: std::io::Error| CliError::Other(format!("{}: {e}", path.display()));
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(err)?);
    write!(w, "t_s,walker_x_m").map_err(err)?;
    for id in ids {
        write!(w, ",{id}").map_err(err)?;
    }
    writeln!(w).map_err(err)?;
    for k in 0..p.walker_x_m.len() {
        write!(
            w,
            "{:.6},{:.4}",
            k as f64 / p.sample_rate_hz,
            p.walker_x_m[k]
        )
        .map_err(err)?;
        for a in &p.accel {
            write!(w, ",{:.6e}", a[k]).map_err(err)?;
        }
        writeln!(w).map_err(err)?;
    }
    w.flush().map_err(err)
}

pub fn predict(a: &PredictArgs) -> Result<(), CliError> {
    let r = run_predict(a)?;
    if let Some(dir) = &a.report {
        let cfg = Config::load(&a.config)?;
        super::write_page(
            dir,
            crate::report::predict_page(&r, &cfg),
            &super::provenance(&[], Some(&a.config)),
            false,
        )?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "{:?} walker, {:.1} kg, {:.2} Hz, {:.2} m/s, lane y = {:.2} m; {} mode(s); on the span for {:.2} s",
        r.model,
        a.mass_kg,
        r.step_hz,
        r.speed_mps,
        r.lane_y_m,
        r.structure.modes.len(),
        r.exit_s
    );
    println!(
        "{:<8} {:>7} {:>7} {:>11} {:>11} {:>6} {:>15} {:>11} {:>11}",
        "sensor",
        "x m",
        "y m",
        "peak m/s^2",
        "MTVV m/s^2",
        "class",
        "raw peak m/s^2",
        "Wk MTVV",
        "Wk VDV"
    );
    for s in &r.sensors {
        let (wk_mtvv, wk_vdv) = s.wk.map_or((f64::NAN, f64::NAN), |w| (w.mtvv_mps2, w.vdv));
        println!(
            "{:<8} {:>7.2} {:>7.2} {:>11.3} {:>11.3} {:>6} {:>15.3} {:>11.3} {:>11.3}",
            s.id,
            s.x_m,
            s.y_m,
            s.peak_mps2,
            s.mtvv_mps2,
            s.comfort_class,
            s.raw_peak_mps2,
            wk_mtvv,
            wk_vdv
        );
    }
    println!(
        "(peak, MTVV and class after the configured band-pass, as measured data are processed)"
    );
    if let Some(c) = &r.crowd {
        print_crowd(c);
    }
    Ok(())
}

fn print_crowd(c: &CrowdReport) {
    println!();
    println!(
        "crowd check, {}; deck {:.2} m wide, {:.1} m^2, {:.0} N per pedestrian",
        c.guide, c.width_m, c.area_m2, c.force_per_pedestrian_n
    );
    println!(
        "{:<8} {:>9} {:>6} {:>5} {:>8} {:>6} {:>9} {:>9} {:>11} {:>6}",
        "class", "P/m^2", "n", "mode", "f Hz", "psi", "n'/m^2", "p N/m^2", "a m/s^2", "comfort"
    );
    for row in &c.classes {
        for (k, m) in row.check.modes.iter().enumerate() {
            let first = k == 0;
            println!(
                "{:<8} {:>9} {:>6} {:>5} {:>8.2} {:>6.3} {:>9.4} {:>9.2} {:>11.3} {:>6}",
                if first {
                    row.traffic_class.as_str()
                } else {
                    ""
                },
                if first {
                    format!("{:.3}", row.check.density_per_m2)
                } else {
                    String::new()
                },
                if first {
                    format!("{:.0}", row.check.pedestrians)
                } else {
                    String::new()
                },
                m.mode,
                m.frequency_hz,
                m.psi,
                m.n_eq_per_m2,
                m.load_n_per_m2,
                m.accel_mps2,
                if first {
                    row.comfort_class.as_str()
                } else {
                    ""
                },
            );
        }
    }
    if let Some(n) = &c.note {
        println!("note: {n}");
    }
}
