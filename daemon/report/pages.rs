//! One report page per command, from the command's own report struct.
//! Each page says what was analysed, how to read each figure, then shows
//! the tables and figures.

use super::html::{Page, Table};
use super::plot::{self, Curve};
use super::ReportError;
use crate::campaign::Sensor;
use crate::cli::diagnose::DiagnoseOutput;
use crate::cli::predict::{ModelKind, PredictReport};
use crate::cli::replay::ReplayReport;
use crate::comfort::ComfortLimits;
use crate::config::Config;
use crate::dsp::WelchPsd;
use crate::identify::diagnose::{CandidateResult, TrialCurves, WalkerSpec};
use crate::identify::{j2_pct, mean_curve, IdentifyReport, ParametricReport};
use crate::oma::{OmaResult, Track};

fn f(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "-".to_string()
    }
}

fn limits_sentence(l: &ComfortLimits) -> String {
    let mut s = String::from("Comfort classes (running RMS of the vertical acceleration): ");
    let mut lo = 0.0;
    for (k, hi) in l.class_limits.iter().enumerate() {
        s.push_str(&format!("CL{} from {lo} to {hi} m/s², ", k + 1));
        lo = *hi;
    }
    s.push_str(&format!(
        "CL{} above {lo} m/s² (CL1 is the most comfortable). The EN 1990 serviceability limit for vertical deck acceleration is {} m/s².",
        l.class_limits.len() + 1,
        l.en1990_limit
    ));
    s
}

/// `spanwatch replay`: the recording, its walking trials (running RMS band
/// per step frequency, fig. 6c), channel statistics and data faults.
pub fn replay_page(r: &ReplayReport, cfg: &Config) -> Result<String, ReportError> {
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let mut p = Page::new(format!("Replay of {}", r.file));
    let synthetic = r.campaign.as_ref().is_some_and(|c| c.synthetic);
    p.paragraph(format!(
        "This page summarises the recording {}: {} data blocks covering {:.1} s{}. \
         Every block went through the monitoring pipeline (fault checks, band-pass \
         {}-{} Hz, {} s running RMS) exactly as the daemon would process it live.",
        r.file,
        r.blocks,
        r.duration_s,
        if synthetic {
            " of synthetic (simulated) data"
        } else {
            ""
        },
        cfg.processing.bandpass_low_hz,
        cfg.processing.bandpass_high_hz,
        cfg.processing.rms_window_s
    ));
    if let Some(c) = &r.campaign {
        if !c.description.is_empty() {
            p.paragraph(format!("Campaign: {}", c.description));
        }
    }
    p.note(format!(
        "{} Comfort is judged on channel {}.",
        limits_sentence(&limits),
        cfg.sensors.comfort_channel
    ));
    if let Some(d) = &r.damage {
        p.warning(format!(
            "The file is damaged at byte {}: {}. Everything before that point was processed; the rest is missing from this report.",
            d.byte_offset, d.reason
        ));
    }

    if !r.trials.is_empty() {
        p.heading("Walking trials");
        p.paragraph(format!(
            "{} crossings of the bridge by a walker were found in the recording. \
             For each group of trials at the same step frequency the figure shows the \
             running RMS acceleration of the comfort channel against time after the \
             walker stepped on: the black line is the mean of the trials, the grey band \
             spans the lowest to the highest trial at each instant (both drawn as long as at least half of the trials last), and the coloured \
             background marks the comfort classes with their limits as dashed lines.",
            r.trials.len()
        ));
        // Groups by step frequency at 0.05 Hz: trials of one campaign
        // setting differ only by the metronome's rounding.
        let mut groups: Vec<(f64, Vec<&crate::pipeline::CrossingResult>)> = Vec::new();
        for c in &r.crossings {
            let hz = (c.figures.trial.step_hz / 0.05).round() * 0.05;
            match groups.iter_mut().find(|g| (g.0 - hz).abs() < 1e-9) {
                Some(g) => g.1.push(c),
                None => groups.push((hz, vec![c])),
            }
        }
        groups.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (hz, cs) in &groups {
            let curves: Vec<Vec<f64>> = cs.iter().map(|c| c.figures.rms_curve.clone()).collect();
            let dt = cs
                .iter()
                .map(|c| c.figures.rms_curve_dt_s)
                .find(|d| d.is_finite() && *d > 0.0)
                .unwrap_or(1.0 / cfg.processing.rms_publish_hz);
            let svg = plot::rms_comfort(
                &curves,
                dt,
                &limits,
                &format!(
                    "Running RMS at {}, {} trials at {hz:.2} Hz",
                    cfg.sensors.comfort_channel,
                    cs.len()
                ),
            )?;
            p.figure(
                svg,
                format!(
                    "Running RMS acceleration during the {} crossings at a step frequency of {hz:.2} Hz.",
                    cs.len()
                ),
            );
        }
        let mut t = Table::new(
            "Trials (comfort channel figures)",
            &[
                "trial",
                "subject",
                "mass (kg)",
                "step (Hz)",
                "speed (m/s)",
                "peak (m/s²)",
                "MTVV (m/s²)",
                "class",
                "above EN 1990",
                "data coverage",
            ],
        );
        for tr in &r.trials {
            t.row(vec![
                tr.trial.clone(),
                tr.subject.clone(),
                f(tr.mass_kg, 1),
                f(tr.step_hz, 2),
                f(tr.speed_mps, 2),
                f(tr.peak_mps2, 3),
                f(tr.mtvv_mps2, 3),
                tr.comfort_class.clone(),
                if tr.en1990_exceeded { "yes" } else { "no" }.into(),
                format!(
                    "{:.0} %{}",
                    tr.coverage * 100.0,
                    if tr.interrupted { " (interrupted)" } else { "" }
                ),
            ]);
        }
        p.note(
            "Peak is the largest band-passed acceleration during the crossing; MTVV (maximum transient vibration value) is the largest 1 s running RMS, the figure the comfort class is taken from.",
        );
        p.table(t);
    }

    if !r.comfort_rms.is_empty() || r.psd.is_some() {
        p.heading("Over the whole recording");
    }
    if !r.comfort_rms.is_empty() {
        let (t, v): (Vec<f64>, Vec<f64>) = r.comfort_rms.iter().copied().unzip();
        let start = r.start_ns.unwrap_or(0);
        let rel = |ns: u64| (ns as f64 - start as f64) * 1e-9;
        let shaded: Vec<(f64, f64)> = r
            .crossings
            .iter()
            .map(|c| (rel(c.figures.trial.enter_ns), rel(c.figures.trial.exit_ns)))
            .collect();
        let peak = v.iter().copied().fold(0.0f64, f64::max);
        p.paragraph(format!(
            "The {} s running RMS of the comfort channel {} from the first sample to the last, on a logarithmic \
             scale so that quiet periods and crossings can both be read{}. The dashed lines are the comfort class \
             limits and the EN 1990 limit. The largest value is {:.3} m/s² ({}).",
            cfg.processing.rms_window_s,
            cfg.sensors.comfort_channel,
            if shaded.is_empty() {
                ""
            } else {
                "; the time a walker is on the span is shaded blue"
            },
            peak,
            limits.classify(peak)
        ));
        p.figure(
            plot::recording_rms(
                &t,
                &v,
                &limits,
                &shaded,
                &format!(
                    "Running RMS at {} over the recording",
                    cfg.sensors.comfort_channel
                ),
            )?,
            "Running RMS of the comfort channel against the comfort classes and the EN 1990 limit.",
        );
    }
    if let Some(psd) = &r.psd {
        p.paragraph(format!(
            "Power spectral density of the decimated accelerations, averaged over every channel \
             (Welch, {} Hann segments of {:.1} s over all channels, 50 % overlap, {:.3} Hz resolution), up to the {} Hz the \
             modal analysis looks at. Peaks are the bridge's vibration modes (and, while someone walks, the \
             harmonics of the step frequency); the dashed lines are the natural frequencies in the configuration.",
            psd.n_segments,
            1.0 / psd.df().max(f64::MIN_POSITIVE),
            psd.df(),
            cfg.oma.ssi.freq_max_hz
        ));
        let marks: Vec<(f64, String)> = cfg
            .bridge
            .modes
            .iter()
            .enumerate()
            .map(|(k, m)| {
                (
                    m.frequency_hz,
                    format!("mode {} {:.2} Hz", k + 1, m.frequency_hz),
                )
            })
            .collect();
        p.figure(
            plot::spectrum(
                psd,
                &marks,
                Some(cfg.oma.ssi.freq_max_hz),
                &format!(
                    "Spectrum of the recording: mean PSD of {} channels",
                    r.channels.len()
                ),
            )?,
            "Mean power spectral density with the configured natural frequencies.",
        );
    }

    if !r.tracks.is_empty() {
        p.paragraph(format!(
            "This is a recording of the monitoring daemon: it holds the modes its automated \
             modal analysis (SSI-data) tracked while it ran, {} track(s). Frequency is drawn as \
             the change from each track's first value.",
            r.tracks.len()
        ));
        p.figure(
            plot::tracks(&r.tracks)?,
            "Tracked modal frequencies and damping ratios over the recording.",
        );
    }

    p.heading("Channels");
    p.paragraph(
        "Statistics of every sensor channel over the whole recording, after the band-pass filter.",
    );
    let mut t = Table::new(
        "Channel statistics",
        &[
            "channel",
            "RMS (m/s²)",
            "peak (m/s²)",
            "MTVV (m/s²)",
            "seconds of data",
        ],
    );
    for c in &r.channels {
        t.row(vec![
            c.id.clone(),
            f(c.rms_mps2, 4),
            f(c.peak_mps2, 4),
            f(c.mtvv_mps2, 4),
            f(c.seconds, 1),
        ]);
    }
    p.table(t);

    p.heading("Data faults");
    if r.faults.is_empty() {
        p.paragraph("No data faults: every block arrived complete and in order.");
    } else {
        p.paragraph(format!(
            "{} data fault(s) were found (gaps, repeated or damaged messages, stuck, dead or clipped sensors, \
             streams that could not be processed). Data around a gap, a bad block or a non-finite run is not \
             used for comfort figures; trials touched by one are marked interrupted. A sensor fault is listed \
             again when it ends.",
            r.fault_count()
        ));
        const MAX: usize = 200;
        let mut t = Table::new(
            if r.faults.len() > MAX {
                format!("First {MAX} of {} rows", r.faults.len())
            } else {
                "Faults".to_string()
            },
            &["time (s from start)", "what happened"],
        );
        for fr in r.faults.iter().take(MAX) {
            t.row(vec![
                fr.t_s.map_or("-".into(), |t| f(t, 3)),
                fr.description.clone(),
            ]);
        }
        p.table(t);
    }
    Ok(p.render())
}

/// `spanwatch predict`: the simulated crossing, its acceleration and running
/// RMS at the comfort sensor, and the figures at every sensor.
pub fn predict_page(r: &PredictReport, cfg: &Config) -> Result<String, ReportError> {
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let mut p = Page::new(format!(
        "Predicted response: {:?} walker at {:.2} Hz",
        r.model, r.step_hz
    ));
    p.paragraph(format!(
        "A single walker was simulated crossing the bridge at {:.2} m/s with a step frequency of {:.2} Hz \
         on the line y = {:.2} m, using the {:?} walker model on a structural model of {} mode(s). \
         The walker is on the span for {:.2} s. Nothing here was measured: it is a prediction.",
        r.speed_mps,
        r.step_hz,
        r.lane_y_m,
        r.model,
        r.structure.modes.len(),
        r.exit_s
    ));
    p.note(limits_sentence(&limits));
    let h = &r.history;
    if let (Some(s0), Some(acc), Some(curve)) =
        (r.sensors.first(), h.accel.first(), h.rms_curves.first())
    {
        p.heading(format!("At the comfort sensor {}", s0.id));
        p.paragraph("The first figure shows the simulated vertical acceleration (not filtered) with the time the walker is on the span shaded; the second its band-passed 1 s running RMS against the comfort limits, the same quantity the monitor computes from measurements.");
        p.figure(
            plot::time_history(
                acc,
                h.sample_rate_hz,
                Some((0.0, r.exit_s)),
                "vertical acceleration (m/s²)",
                &format!("Simulated acceleration at {}", s0.id),
            )?,
            format!("Acceleration at {} during the crossing.", s0.id),
        );
        p.figure(
            plot::curves_comparison(
                &[Curve::new(
                    format!("running RMS at {}", s0.id),
                    curve.clone(),
                )],
                h.curve_step_s,
                "running RMS acceleration (m/s²)",
                Some(&limits),
                &format!("Running RMS at {} against the comfort limits", s0.id),
            )?,
            format!(
                "Its maximum is the MTVV, {:.3} m/s² (class {}).",
                s0.mtvv_mps2, s0.comfort_class
            ),
        );
    }
    p.heading("Every sensor");
    let mut t = Table::new(
        "Predicted figures per sensor (comfort sensor first)",
        &[
            "sensor",
            "x (m)",
            "y (m)",
            "peak (m/s²)",
            "MTVV (m/s²)",
            "class",
            "unfiltered peak (m/s²)",
        ],
    );
    for s in &r.sensors {
        t.row(vec![
            s.id.clone(),
            f(s.x_m, 2),
            f(s.y_m, 2),
            f(s.peak_mps2, 3),
            f(s.mtvv_mps2, 3),
            s.comfort_class.clone(),
            f(s.raw_peak_mps2, 3),
        ]);
    }
    p.table(t);
    Ok(p.render())
}

/// `spanwatch oma`: the modes found, the stabilization diagram over the PSD,
/// each mode's shape on the sensor grid and (when given) the tracked modes.
/// `model`: the configured structure: its span is drawn 0..L with the
/// supports under the shapes, and each reported shape is compared (MAC)
/// with its modes.
pub fn oma_page(
    r: &OmaResult,
    psd: Option<&WelchPsd>,
    sensors: &[Sensor],
    tracks: &[Track],
    model: Option<&crate::model::ModalModel>,
) -> Result<String, ReportError> {
    let span_m = model.map(|m| m.span_m);
    let d = &r.stabilization;
    let mut p = Page::new("Operational modal analysis");
    p.paragraph(format!(
        "The bridge's natural vibration modes were identified from {} channels of ambient \
         vibration sampled at {} Hz, by stochastic subspace identification (SSI-data) at model \
         orders {} to {}, and selected automatically from the poles that stay the same from one \
         order to the next. {} mode(s) were found.",
        d.channels.len(),
        d.sample_rate_hz,
        d.orders.first().copied().unwrap_or(0),
        d.orders.last().copied().unwrap_or(0),
        r.modes.len()
    ));
    let mut t = Table::new(
        "Modes",
        &[
            "mode",
            "frequency (Hz)",
            "± (Hz)",
            "damping (%)",
            "± (%)",
            "poles",
            "MPC",
        ],
    );
    for (k, m) in r.modes.iter().enumerate() {
        t.row(vec![
            (k + 1).to_string(),
            f(m.frequency_hz, 3),
            f(m.frequency_std_hz, 3),
            f(m.damping_ratio * 100.0, 2),
            f(m.damping_std * 100.0, 2),
            m.n_poles.to_string(),
            f(m.mpc, 3),
        ]);
    }
    p.table(t);
    p.note("± is the standard deviation over the poles of the mode's cluster. MPC (modal phase collinearity) near 1 means a clean, real mode shape.");
    p.heading("Stabilization diagram");
    p.paragraph("Each marker is a pole of the identified model at one model order (vertical axis) and frequency (horizontal axis). Filled circles are stable: frequency, damping and shape agree with the previous order. A physical mode shows as a vertical column of filled circles; the dashed red lines are the modes selected. The blue line is the power spectral density of the data (right axis, logarithmic): its peaks should line up with the columns.");
    p.figure(
        plot::stabilization(d, psd, &r.modes)?,
        "Stabilization diagram over the PSD.",
    );
    if !r.modes.is_empty() {
        p.heading("Mode shapes");
        p.paragraph("For each mode: above, the deck seen from the side, one line per row of sensors across the width (equal lines: bending; lines of opposite sign: torsion); below, the deck seen from above with one disc per sensor, its area the size of the motion, red and blue moving in opposite directions.");
        if r.modes.len() > 1 {
            let names: Vec<String> = (1..=r.modes.len()).map(|k| format!("mode {k}")).collect();
            let mut header = vec!["MAC"];
            header.extend(names.iter().map(|s| s.as_str()));
            let mut t = Table::new(
                "Auto-MAC of the reported shapes (1 on the diagonal)",
                &header,
            );
            for (a, ma) in r.modes.iter().enumerate() {
                let mut row = vec![format!("mode {} ({:.2} Hz)", a + 1, ma.frequency_hz)];
                for mb in &r.modes {
                    row.push(f(real_mac(&ma.shape, &mb.shape), 3));
                }
                t.row(row);
            }
            p.table(t);
            p.note("MAC = (a.b)^2 / ((a.a)(b.b)) over the channels both shapes have. Distinct modes are near 0 off the diagonal; a value near 1 means the same shape seen twice (a spurious or split mode), or too few sensors to tell the shapes apart.");
        }
        if let Some(m) = model.filter(|m| !m.modes.is_empty()) {
            let names: Vec<String> = m
                .modes
                .iter()
                .enumerate()
                .map(|(k, c)| format!("model {} ({:.2} Hz)", k + 1, c.frequency_hz))
                .collect();
            let mut header = vec!["MAC"];
            header.extend(names.iter().map(|s| s.as_str()));
            let mut t = Table::new(
                "MAC of the reported shapes against the configured model's",
                &header,
            );
            for (a, ma) in r.modes.iter().enumerate() {
                let mut row = vec![format!("mode {} ({:.2} Hz)", a + 1, ma.frequency_hz)];
                for c in &m.modes {
                    row.push(f(model_mac(&ma.shape, c, m.span_m, sensors), 3));
                }
                t.row(row);
            }
            p.table(t);
            p.note("The model's shapes ([[bridge.modes]]) evaluated at the vertical sensors' positions. A reported mode that matches no model mode (all well below 0.9) is either a mode the model lacks or not a mode of the structure.");
        }
        for (k, m) in r.modes.iter().enumerate() {
            p.figure(
                plot::mode_shape(m, sensors, &format!("Mode {}", k + 1), span_m)?,
                format!("Shape of mode {} at {:.2} Hz.", k + 1, m.frequency_hz),
            );
        }
    }
    if !tracks.is_empty() {
        p.heading("Modes over time");
        p.paragraph("Frequency and damping of each mode at every analysis. Frequencies are drawn as their change in % from the mode's first analysis, so that modes far apart share one scale; the legend gives the first and the latest frequency. A slow drift follows temperature; a lasting step in frequency can mean a change in the structure.");
        p.figure(plot::tracks(tracks)?, "Tracked modes.");
    }
    Ok(p.render())
}

/// MAC of two real shapes over the channels both have.
fn real_mac(a: &crate::oma::Shape, b: &crate::oma::Shape) -> f64 {
    let (x, y): (Vec<f64>, Vec<f64>) =
        a.0.iter()
            .filter_map(|(id, x)| b.get(id).map(|y| (*x, y)))
            .unzip();
    crate::oma::mac_real(&x, &y)
}

/// MAC of a measured shape with a model mode's shape at the vertical
/// sensors that have a position.
fn model_mac(
    shape: &crate::oma::Shape,
    mode: &crate::model::Mode,
    span_m: f64,
    sensors: &[Sensor],
) -> f64 {
    let (x, y): (Vec<f64>, Vec<f64>) = shape
        .0
        .iter()
        .filter_map(|(id, v)| {
            let s = sensors
                .iter()
                .find(|s| &s.id == id && s.axis == "z" && s.has_geometry())?;
            Some((*v, mode.shape.value(span_m, s.x_m, s.y_m)))
        })
        .unzip();
    crate::oma::mac_real(&x, &y)
}

/// Curves for [`identify_page`]: the measured 1 s RMS curves of the trials
/// and the predicted mean curves (moving force, identified walker, ...).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IdentifyCurves {
    pub dt_s: f64,
    pub measured: Vec<Vec<f64>>,
    pub predicted: Vec<Curve>,
}

/// `spanwatch identify`: the identified walker parameters, how well the data
/// fix them, and measured against predicted curves (figs. 9 and 12).
pub fn identify_page(r: &IdentifyReport, curves: &IdentifyCurves) -> Result<String, ReportError> {
    let mut p = Page::new("Identification of the walker model");
    p.paragraph(format!(
        "The parameters of the walker model (a mass-spring-damper-actuator walking across the deck) \
         were fitted so that the simulated response matches {} measured crossings (mean walker mass {:.1} kg). \
         The fit was repeated {} times from random starts ({:?}, objective {:?}); {} runs reached a misfit \
         J2 below {} % and were averaged. Best J2: {:.2} %; J2 of the averaged parameters: {:.2} %.",
        r.n_trials,
        r.mean_mass_kg,
        r.runs,
        r.method,
        r.objective,
        r.valid_runs,
        r.valid_j2_pct,
        r.best_j2_pct,
        r.mean_params_j2_pct
    ));
    if r.valid_runs == 0 {
        p.warning("No run reached the validity threshold: the parameters below are the best run's, not an average.");
    }
    let mut t = Table::new(
        "Identified parameters",
        &[
            "parameter",
            "unit",
            "search box",
            "mean",
            "std",
            "min",
            "max",
            "std / box",
            "J2 rise (points)",
            "identifiable",
        ],
    );
    for (k, s) in r.summary.iter().enumerate() {
        let unit = crate::identify::msda::PARAM_NAMES
            .iter()
            .position(|n| *n == s.name)
            .map_or("", |i| crate::identify::msda::PARAM_UNITS[i]);
        let bounds = match (r.bounds.lo.get(k), r.bounds.hi.get(k)) {
            (Some(lo), Some(hi)) => format!("{} .. {}", f(*lo, 4), f(*hi, 4)),
            _ => "-".into(),
        };
        t.row(vec![
            s.name.clone(),
            unit.into(),
            bounds,
            f(s.mean, 4),
            f(s.std, 4),
            f(s.min, 4),
            f(s.max, 4),
            f(s.rel_spread, 3),
            f(s.delta_j2, 2),
            format!("{:?}", s.verdict).to_lowercase(),
        ]);
    }
    p.table(t);
    p.note("J2 is the root-mean-square difference between predicted and measured 1 s RMS curves, in % of the measured MTVV. 'J2 rise' is how much worse the fit gets when the parameter is moved away from its value: a parameter the fit hardly notices is not well identified by these data.");
    let mut runs = Table::new("J2 of every run (%)", &["run", "J2 (%)", "valid"]);
    for (k, j) in r.run_j2_pct.iter().enumerate() {
        runs.row(vec![
            (k + 1).to_string(),
            f(*j, 2),
            if *j <= r.valid_j2_pct { "yes" } else { "no" }.into(),
        ]);
    }
    p.table(runs);
    if !r.run_j2_pct.is_empty() {
        p.figure(
            plot::run_j2(&r.run_j2_pct, r.valid_j2_pct, r.mean_params_j2_pct)?,
            format!(
                "J2 reached by each of the {} runs (fig. 11 of the paper): the runs above the dashed {} % line were dropped, the others averaged.",
                r.run_j2_pct.len(),
                r.valid_j2_pct
            ),
        );
    }
    if !curves.measured.is_empty() || !curves.predicted.is_empty() {
        p.heading("Measured against predicted");
        p.paragraph("The grey band spans the measured trials, the black line is their mean; the coloured lines are the models' predictions of the same crossings (mean over the trials), with the J2 of each against the measured mean in the legend. The ISO 10137 moving force ignores the walker's body (fig. 9 of the paper); the identified walker includes it (fig. 12).");
        if matches!(r.objective, crate::identify::Objective::MeanCurve) {
            p.note("Two J2 on this page, two quantities: the J2 in the text above is the identification's objective (MeanCurve, the paper's: ONE representative crossing at the trials' mean mass, step frequency and speed against the mean measured curve); the J2 in the legend takes every trial simulated as it was walked and compares the mean of those predictions with the mean measured curve. They differ where the trials' step frequencies spread over the resonance: the mean of detuned responses is not the response at the mean detuning.");
        }
        p.figure(
            plot::measured_vs_predicted(
                &curves.measured,
                curves.dt_s,
                &curves.predicted,
                None,
                "1 s running RMS at the comfort sensor: measured and predicted",
            )?,
            "Measured and predicted running RMS.",
        );
    }
    Ok(p.render())
}

/// `spanwatch parametric`: how much each walker parameter moves the
/// response (figs. 15-16).
pub fn parametric_page(r: &ParametricReport, cfg: &Config) -> Result<String, ReportError> {
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let mut p = Page::new("Parametric analysis of the walker model");
    p.paragraph(format!(
        "Starting from the identified walker (MTVV {:.3} m/s² at the comfort sensor), one parameter at a time \
         was drawn at random from its distribution over a population of walkers while the others stayed fixed, \
         and the crossing was simulated for each draw. The wider a parameter's band, the more the comfort of the \
         bridge depends on it.",
        r.base_mtvv
    ));
    let mut t = Table::new(
        "Influence of each parameter on the MTVV",
        &[
            "parameter",
            "samples",
            "MTVV mean (m/s²)",
            "MTVV range (m/s²)",
            "MTVV std (m/s²)",
            "std / base",
            "rank correlation",
        ],
    );
    for q in &r.parameters {
        t.row(vec![
            q.name.clone(),
            q.samples.len().to_string(),
            f(q.mtvv_mean, 4),
            f(q.mtvv_range, 4),
            f(q.mtvv_std, 4),
            f(q.mtvv_cv, 3),
            f(q.spearman, 2),
        ]);
    }
    p.table(t);
    p.paragraph(format!(
        "By band width (most influential first): {}. By standard deviation: {}.",
        r.ranking.join(", "),
        r.ranking_std.join(", ")
    ));
    p.heading("Bands");
    p.paragraph("Each figure: the grey band spans the running RMS curves of all draws of one parameter, the black line is their mean, the red line the identified walker; the coloured background marks the comfort classes. All figures share one vertical scale, so that band widths can be compared.");
    p.note(limits_sentence(&limits));
    for (name, svg) in plot::parametric_bands(r, Some(&limits))? {
        p.figure(svg, format!("Effect of {name}."));
    }
    Ok(p.render())
}

/// What a cause id means, in words, for the verdict.
fn cause_sentence(id: &str, base: &WalkerSpec) -> String {
    if let Some(ch) = id.strip_prefix("sensor_gain:") {
        return format!(
            "Sensor {ch} reads differently from what the mode shape seen by the other sensors implies: \
             a calibration, cabling or mounting fault of that channel, not a change of the bridge."
        );
    }
    match id {
        "hsi" => match base {
            WalkerSpec::Msda { .. } => "The walkers interact with the deck less than the model's walker body does: \
                 the response is better predicted by the force of the walker alone (moving force with the walker's own load factors).".into(),
            _ => "Human-structure interaction: the moving-force model ignores the walker's body, which takes energy out \
                 of the deck's vibration at resonance; a walker modelled as a mass-spring-damper-actuator predicts the response.".into(),
        },
        "structural_frequency" => "The deck's first natural frequency differs from the model's (seen in the free vibration \
             after the walker steps off): its stiffness or mass is not what the model assumes.".into(),
        "structural_damping" => "The deck's damping differs from the model's (seen in how fast the free vibration \
             after the walker steps off dies away).".into(),
        "load_factor" => "The walkers' dynamic force is larger or smaller than the model's load factors by more than the \
             scatter between walkers.".into(),
        "none" => "The embedded model fits these crossings: nothing needs changing.".into(),
        "unexplained" => "The model does not fit these crossings, and none of the candidate extensions explains the \
             difference on subjects it was not fitted to.".into(),
        other => other.to_string(),
    }
}

fn model_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Mf => "ISO 10137 moving-force",
        ModelKind::Msda => "MSDA (interacting walker)",
        ModelKind::Msd => "MSD + external force",
    }
}

/// Mean measured, before and after curves of some trials (mean of each up
/// to where half of them reach, as the figures draw them), and the J2 of
/// the mean before and after curves over the trials' J2 windows.
fn before_after_means(trials: &[&TrialCurves]) -> (Vec<Vec<f64>>, Vec<f64>, Vec<f64>, f64, f64) {
    let measured: Vec<Vec<f64>> = trials.iter().map(|t| t.measured.clone()).collect();
    let mean = |pick: fn(&TrialCurves) -> &Vec<f64>| {
        plot::mean_of(&plot::trim_to_majority(
            &trials.iter().map(|t| pick(t).clone()).collect::<Vec<_>>(),
        ))
    };
    let j2 = |pick: fn(&TrialCurves) -> &Vec<f64>| {
        let m: Vec<&[f64]> = trials
            .iter()
            .map(|t| &t.measured[..t.n_j2.min(t.measured.len())])
            .collect();
        let p: Vec<&[f64]> = trials
            .iter()
            .map(|t| {
                let c = pick(t);
                &c[..t.n_j2.min(c.len())]
            })
            .collect();
        j2_pct(&mean_curve(&p), &mean_curve(&m)).unwrap_or(f64::NAN)
    };
    (
        measured,
        mean(|t| &t.before),
        mean(|t| &t.after_held_out),
        j2(|t| &t.before),
        j2(|t| &t.after_held_out),
    )
}

/// `spanwatch diagnose`: the verdict, the before-and-after figure (measured
/// running RMS against the embedded and the extended model, held out), the
/// evidence, the candidates and the per-trial misfits.
/// Stage 2b on the diagnose page: the verdict line and every physical
/// candidate with its fitted change, interval, held-out scores and whether
/// it is consistent with the data.
fn physical_section(p: &mut Page, ph: &crate::identify::diagnose::PhysicalCause, held_out: &str) {
    p.heading("Physical cause");
    p.paragraph(format!(
        "The free decay's frequency or the mode-1 shape at the sensors differs from the embedded model, so the \
         change was looked for in the deck's finite-element model: each physical candidate (one stringer's \
         stiffness, all stringers', added deck mass, the bearings' vertical stiffness) was fitted to the decay \
         frequency on each fold ({held_out}) and scored on the crossings left out: comfort J2 (%) and the \
         mode-1 shape at the sensors (mean 100 x |ln| of the measured gains over the candidate's shape). The \
         interval is a jackknife over the folds. Consistent: as good as the best on both scores within their \
         margins. One consistent candidate is named; several that the data cannot tell apart are reported as \
         ambiguous. Held-out J2 before: {}; shape score of the unchanged shape: {}.",
        f(ph.held_out_before, 2),
        f(ph.shape_before, 2)
    ));
    let line = format!("Physical cause ({}): {}", ph.verdict, ph.summary);
    if ph.verdict == "named" {
        p.paragraph(line);
    } else {
        p.warning(line);
    }
    let mut t = Table::new(
        "Physical candidates",
        &[
            "candidate",
            "unit",
            "unchanged",
            "fitted",
            "change %",
            "interval",
            "held-out J2 %",
            "held-out shape",
            "mode-1 modal mass ratio",
            "consistent",
        ],
    );
    for c in &ph.candidates {
        let value = c.value.unwrap_or(f64::NAN);
        let change = c.change_pct.map_or("-".to_string(), |v| format!("{v:+.1}"));
        let interval = match (c.ci, c.ci_pct) {
            (_, Some([a, b])) => format!("{a:+.1} .. {b:+.1} %"),
            (Some([a, b]), None) => format!("{} .. {} {}", f(a, 3), f(b, 3), c.unit),
            (None, None) => "-".to_string(),
        };
        t.row(vec![
            c.parameter.clone(),
            c.unit.clone(),
            f(c.before, 3),
            f(value, 3),
            change,
            interval,
            f(c.held_out_j2, 2),
            f(c.held_out_shape, 2),
            f(c.modal_mass_ratio, 3),
            if c.consistent { "yes" } else { "no" }.into(),
        ]);
    }
    p.table(t);
}

pub fn diagnose_page(o: &DiagnoseOutput, cfg: &Config) -> Result<String, ReportError> {
    let r = &o.report;
    let limits = ComfortLimits::from_config(&cfg.comfort);
    let (b, a) = (&r.misfit_before, &r.misfit_after_held_out);
    let adopted: Vec<&CandidateResult> = r.candidates.iter().filter(|c| c.adopted).collect();
    let mut p = Page::new("Diagnosis of the embedded model");
    p.paragraph(format!(
        "The {} walking crossings ({} subjects) of {} were each simulated with the embedded {} model \
         and compared with the measurement at the comfort channel {}: where the simulation goes wrong \
         (while the walker is on the span or in the free vibration after), what the measurements say \
         about the cause, and whether extending the model by the suspected cause predicts better. \
         Every extension is judged on held-out data ({}): fitted without a subject's crossings, then asked \
         to predict them, so that an extra parameter has to earn its place on data it has not seen.",
        r.n_trials,
        r.n_subjects,
        o.file,
        model_name(o.model),
        cfg.sensors.comfort_channel,
        r.held_out
    ));
    let verdict: Vec<String> = r
        .causes
        .iter()
        .map(|c| {
            format!(
                "{} ({c}).",
                cause_sentence(c, &r.base_model.walker).trim_end_matches('.')
            )
        })
        .collect();
    let gain = if adopted.is_empty() {
        format!(
            "J2 (misfit of the mean running RMS curve, % of the measured MTVV) of the embedded model: {:.1} %; \
             no extension was adopted.",
            b.rmse_pct
        )
    } else {
        format!(
            "J2 (misfit of the mean running RMS curve, % of the measured MTVV): {:.1} % with the embedded model, \
             {:.1} % with the extended one predicting held-out subjects.",
            b.rmse_pct, a.rmse_pct
        )
    };
    if adopted.is_empty() && r.causes.iter().any(|c| c == "unexplained") {
        p.warning(format!("Verdict: {} {gain}", verdict.join(" ")));
    } else {
        p.note(format!("Verdict: {} {gain}", verdict.join(" ")));
    }
    let mut t = Table::new(
        "Misfit of the simulation (comfort channel)",
        &[
            "",
            "J2 (%)",
            "MTVV predicted / measured",
            "peak predicted / measured",
        ],
    );
    t.row(vec![
        "embedded model".into(),
        f(b.rmse_pct, 1),
        f(b.mtvv_ratio, 2),
        f(b.peak_ratio, 2),
    ])
    .row(vec![
        format!("extended model, {}", r.held_out),
        f(a.rmse_pct, 1),
        f(a.mtvv_ratio, 2),
        f(a.peak_ratio, 2),
    ]);
    p.table(t);

    let all: Vec<&TrialCurves> = r.curves.trials.iter().collect();
    if !all.is_empty() {
        p.heading("Before and after");
        p.paragraph(format!(
            "The 1 s running RMS acceleration at {} against time after the walker stepped on, through {} s of \
             free vibration after the last one stepped off. Grey band: the lowest to the highest measured crossing; \
             black: their mean; red: the embedded model's simulation of the same crossings (mean); blue: the extended \
             model's, each crossing predicted by the model fitted without its subject. J2 in the legend is taken up \
             to each walker's exit + 1 s, as identification takes it.",
            cfg.sensors.comfort_channel, r.config.decay_window_s
        ));
        let figure = |p: &mut Page,
                      trials: &[&TrialCurves],
                      what: &str|
         -> Result<(), ReportError> {
            let (measured, before, after, jb, ja) = before_after_means(trials);
            let mut lines = vec![Curve::new(
                format!(
                    "before: embedded {} model, J2 {jb:.1} %",
                    model_name(o.model)
                ),
                before,
            )];
            if !adopted.is_empty() {
                lines.push(Curve::new(
                    format!(
                        "after: extended model ({}), held out, J2 {ja:.1} %",
                        r.causes.join(" + ")
                    ),
                    after,
                ));
            }
            p.figure(
                plot::measured_vs_predicted(
                    &measured,
                    r.curves.step_s,
                    &lines,
                    Some(&limits),
                    &format!("Running RMS at {}: {what}", cfg.sensors.comfort_channel),
                )?,
                if adopted.is_empty() {
                    format!("{what}: measured against the embedded model (no extension was adopted, so there is no 'after').")
                } else {
                    format!("{what}: measured against the embedded model (before) and the extended model predicting held-out subjects (after).")
                },
            );
            Ok(())
        };
        figure(&mut p, &all, &format!("all {} crossings", all.len()))?;
        // Per step frequency too when there are several: interaction and
        // load factors act differently at and off resonance.
        let mut groups: Vec<(f64, Vec<&TrialCurves>)> = Vec::new();
        for t in &all {
            let hz = (t.step_hz / 0.05).round() * 0.05;
            match groups.iter_mut().find(|g| (g.0 - hz).abs() < 1e-9) {
                Some(g) => g.1.push(t),
                None => groups.push((hz, vec![t])),
            }
        }
        groups.sort_by(|x, y| x.0.total_cmp(&y.0));
        if groups.len() > 1 {
            for (hz, g) in &groups {
                figure(&mut p, g, &format!("{} crossings at {hz:.2} Hz", g.len()))?;
            }
        }
    }

    p.heading("Evidence");
    p.paragraph("What was measured, the same quantity on the embedded model's simulation (or the value it is judged against), and what it says.");
    let mut t = Table::new(
        "Evidence",
        &["id", "what", "measured", "model / reference", "verdict"],
    );
    for e in &r.evidence {
        t.row(vec![
            e.id.clone(),
            e.measured.clone(),
            f(e.value, 4),
            f(e.model_value, 4),
            e.verdict.clone(),
        ]);
    }
    p.table(t);

    p.heading("Candidate extensions");
    if r.candidates.is_empty() {
        p.paragraph("The evidence pointed at no candidate: the embedded model was kept as it is.");
    } else {
        p.paragraph(format!(
            "Each candidate the evidence pointed at, with its parameters fitted on all crossings, and its score {} \
             without it and with it: J2 (%) for the model, or for a sensor's gain the mean deviation from the mode shape \
             (100 x |ln ratio|). A candidate is adopted when it improves the score by more than {} percentage point(s) \
             and more than {:.0} % of it.",
            r.held_out, r.config.margin_pp, 100.0 * r.config.margin_rel
        ));
        let mut t = Table::new(
            "Candidates",
            &[
                "candidate",
                "parameter",
                "fitted",
                "embedded model",
                "held-out before",
                "held-out with it",
                "adopted",
            ],
        );
        // One row per parameter; the candidate's scores on its first.
        for c in &r.candidates {
            let none = [crate::identify::diagnose::Param {
                name: "-".into(),
                value: f64::NAN,
                before: f64::NAN,
            }];
            let params = if c.parameters.is_empty() {
                &none[..]
            } else {
                &c.parameters[..]
            };
            for (k, q) in params.iter().enumerate() {
                let first = k == 0;
                let on_first = |v: String| if first { v } else { String::new() };
                t.row(vec![
                    on_first(c.id.clone()),
                    q.name.clone(),
                    f(q.value, 4),
                    f(q.before, 4),
                    on_first(f(c.held_out_before, 2)),
                    on_first(f(c.held_out_after, 2)),
                    on_first(if c.adopted { "yes" } else { "no" }.into()),
                ]);
            }
        }
        p.table(t);
    }
    if let Some(ph) = &r.physical {
        physical_section(&mut p, ph, &r.held_out);
    }
    if !r.extended_model.parameters.is_empty() {
        let mut t = Table::new(
            "The extended model (fitted on all crossings)",
            &["parameter", "value", "embedded model"],
        );
        for q in &r.extended_model.parameters {
            t.row(vec![q.name.clone(), f(q.value, 4), f(q.before, 4)]);
        }
        p.table(t);
    }

    if !r.trials.is_empty() {
        p.heading("Every crossing");
        let names: Vec<String> = r.trials.iter().map(|t| t.trial.clone()).collect();
        let mut series = vec![Curve::new(
            "embedded model",
            r.trials.iter().map(|t| t.rmse_pct).collect(),
        )];
        if !adopted.is_empty() {
            series.push(Curve::new(
                "extended model, held out",
                r.trials.iter().map(|t| t.held_out_rmse_pct).collect(),
            ));
        }
        p.figure(
            plot::grouped_bars(
                &names,
                &series,
                "crossing",
                "J2 of the crossing (% of its MTVV)",
                Some((r.config.fits_pct, &format!("fits below {} %", r.config.fits_pct))),
                "Misfit of each crossing",
            )?,
            "J2 of each crossing's own running RMS curve (scatter between walkers included, so higher than the J2 of the mean curves).",
        );
        let mut t = Table::new(
            "Per crossing (embedded model; last column the extended model, held out)",
            &[
                "trial",
                "subject",
                "mass (kg)",
                "step (Hz)",
                "J2 (%)",
                "on the span (%)",
                "free decay (%)",
                "MTVV ratio",
                "peak ratio",
                "decay frequency (Hz)",
                "decay damping (%)",
                "held-out J2 (%)",
            ],
        );
        for q in &r.trials {
            t.row(vec![
                q.trial.clone(),
                q.subject.clone(),
                f(q.mass_kg, 1),
                f(q.step_hz, 2),
                f(q.rmse_pct, 1),
                f(q.build_up_pct, 1),
                f(q.free_decay_pct, 1),
                f(q.mtvv_ratio, 2),
                f(q.peak_ratio, 2),
                q.decay_frequency_hz.map_or("-".into(), |v| f(v, 3)),
                q.decay_damping_ratio
                    .map_or("-".into(), |v| f(100.0 * v, 2)),
                f(q.held_out_rmse_pct, 1),
            ]);
        }
        p.table(t);
    }
    if !o.skipped.is_empty() {
        p.warning(format!("Left out: {}.", o.skipped.join("; ")));
    }
    Ok(p.render())
}

/// A generic comparison page (diagnose: measured, model before, model
/// after): an explanation, tables, and the curves on one time axis, the
/// first curve being the reference.
pub struct ComparisonPage<'a> {
    pub title: &'a str,
    pub explanation: &'a str,
    pub tables: Vec<Table>,
    pub curves: &'a [Curve],
    pub dt_s: f64,
    pub y_label: &'a str,
    pub limits: Option<&'a ComfortLimits>,
}

pub fn comparison_page(c: &ComparisonPage) -> Result<String, ReportError> {
    let mut p = Page::new(c.title);
    p.paragraph(c.explanation);
    for t in &c.tables {
        p.table(t.clone());
    }
    if !c.curves.is_empty() {
        p.note("In the figure the thick black line is the reference (the measurement); the coloured lines are the models to compare with it.");
        p.figure(
            plot::curves_comparison(c.curves, c.dt_s, c.y_label, c.limits, c.title)?,
            c.curves
                .iter()
                .map(|k| k.label.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        );
    }
    Ok(p.render())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::{reference_layout, Trial};
    use crate::cli::replay::{FaultDetail, FaultRow, TrialRow};
    use crate::pipeline::crossings::CrossingFigures;
    use crate::pipeline::{ChannelStats, CrossingResult};
    use crate::report::plot::tests::{curve, diagram, mode, psd};

    fn cfg() -> Config {
        Config::load(std::path::Path::new(crate::cli::DEFAULT_CONFIG)).unwrap()
    }

    /// Valid-enough HTML: one document, every inline SVG parses as XML,
    /// nothing to fetch, and every expected value shown. Returns the SVGs.
    fn check_page(html: &str, values: &[&str]) -> Vec<String> {
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert_eq!(html.matches("<html").count(), 1);
        assert!(html.trim_end().ends_with("</html>"));
        assert!(!html.contains("http://") && !html.contains("https://"));
        assert!(!html.contains("<script") && !html.contains("<link"));
        let mut svgs = Vec::new();
        let mut rest = html;
        while let Some(k) = rest.find("<svg") {
            let end = rest[k..].find("</svg>").expect("closed svg") + k + 6;
            let svg = &rest[k..end];
            roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("{e}"));
            svgs.push(svg.to_string());
            rest = &rest[end..];
        }
        for v in values {
            assert!(html.contains(v), "missing {v:?}");
        }
        svgs
    }

    fn trial(k: usize, hz: f64) -> Trial {
        Trial {
            trial: format!("T{k:02}"),
            subject: format!("S{}", k % 3),
            mass_kg: 60.0 + k as f64,
            step_hz: hz,
            speed_mps: 1.3,
            direction: "+x".into(),
            lane_y_m: 0.0,
            enter_ns: 0,
            exit_ns: 7_000_000_000,
        }
    }

    pub(crate) fn replay_report() -> ReplayReport {
        let hz = [1.9, 1.9, 1.91, 2.2];
        let crossings: Vec<CrossingResult> = hz
            .iter()
            .enumerate()
            .map(|(k, &f)| CrossingResult {
                figures: CrossingFigures {
                    trial: trial(k, f),
                    peak_mps2: vec![1.0],
                    mtvv_mps2: vec![0.6],
                    rms_curve: curve(80, 0.5 + 0.05 * k as f64),
                    rms_curve_dt_s: 0.1,
                    coverage: 1.0,
                    interrupted: false,
                },
                comfort: None,
                capture: None,
            })
            .collect();
        let trials = crossings
            .iter()
            .map(|c| {
                let t = &c.figures.trial;
                TrialRow {
                    trial: t.trial.clone(),
                    subject: t.subject.clone(),
                    mass_kg: t.mass_kg,
                    step_hz: t.step_hz,
                    speed_mps: t.speed_mps,
                    lane_y_m: t.lane_y_m,
                    peak_mps2: 0.987,
                    mtvv_mps2: 0.654,
                    comfort_class: "CL2".into(),
                    en1990_exceeded: false,
                    coverage: 1.0,
                    interrupted: false,
                }
            })
            .collect();
        ReplayReport {
            file: "walking <test>.mcap".into(),
            trial_messages: Vec::new(),
            campaign: None,
            blocks: 1234,
            comfort_channel: "A11".into(),
            skipped_blocks: 0,
            used_samples: 1234 * 256,
            environment: Vec::new(),
            duration_s: 321.5,
            trials,
            channels: vec![ChannelStats {
                id: "A11".into(),
                rms_mps2: 0.0123,
                peak_mps2: 1.2345,
                mtvv_mps2: 0.6543,
                seconds: 321.5,
                weighted: None,
            }],
            time_in_class: Vec::new(),
            comfort_changes: 2,
            faults: vec![FaultRow {
                t_s: Some(12.5),
                description: "gap of 3 blocks on node 2".into(),
                detail: FaultDetail::Message {
                    kind: "bad_message",
                    byte_offset: 99,
                    topic: "/accel".into(),
                },
            }],
            damage: None,
            crossings,
            start_ns: Some(0),
            comfort_rms: Vec::new(),
            psd: None,
            tracks: Vec::new(),
        }
    }

    #[test]
    fn replay_page_has_a_figure_per_step_frequency_and_the_tables() {
        let r = replay_report();
        let html = replay_page(&r, &cfg()).unwrap();
        let svgs = check_page(
            &html,
            &[
                "walking &lt;test&gt;.mcap",
                "T03",
                "0.987",
                "0.654",
                "1.2345",
                "0.0123",
                "gap of 3 blocks on node 2",
                "12.500",
                "EN 1990",
            ],
        );
        // 1.9 and 1.91 Hz share a figure, 2.2 Hz has its own.
        assert_eq!(svgs.len(), 2);
        assert!(html.contains("3 trials at 1.90 Hz") && html.contains("1 trials at 2.20 Hz"));
    }

    #[test]
    fn replay_page_draws_the_whole_recording_when_given_it() {
        let mut r = replay_report();
        r.crossings.truncate(1);
        r.trials.truncate(1);
        r.comfort_rms = (0..600)
            .map(|k| (k as f64 * 0.1, 0.01 + 0.5 * curve(600, 1.0)[k].powi(8)))
            .collect();
        let mut psd = psd();
        psd.n_segments = 37;
        r.psd = Some(psd);
        let html = replay_page(&r, &cfg()).unwrap();
        let svgs = check_page(&html, &["37 Hann segments", "0.100 Hz resolution"]);
        // The trial's band, the recording's RMS, the spectrum.
        assert_eq!(svgs.len(), 3);
        use crate::report::plot::tests::{data_lines, texts};
        assert_eq!(data_lines(&svgs[1]), 1);
        assert!(texts(&svgs[1])
            .iter()
            .any(|t| t.contains("blue: walker on the span")));
        assert_eq!(data_lines(&svgs[2]), 1);
        assert!(texts(&svgs[2]).iter().any(|t| t.contains("mode 1 7.66 Hz")));
    }

    #[test]
    fn predict_page_shows_the_crossing_and_every_sensor() {
        let a = crate::cli::predict::PredictArgs {
            model: crate::cli::predict::ModelKind::Mf,
            mass_kg: 70.8,
            step_hz: 1.9,
            speed_mps: 1.3,
            lane_y_m: 0.0,
            backward: false,
            all_modes: false,
            structure: None,
            config: crate::cli::DEFAULT_CONFIG.into(),
            json: false,
            history: None,
            report: None,
            crowd: None,
        };
        let r = crate::cli::predict::run_predict(&a).unwrap();
        assert_eq!(r.history.accel.len(), r.sensors.len());
        let html = predict_page(&r, &cfg()).unwrap();
        let first = &r.sensors[0];
        let mtvv = format!("{:.3}", first.mtvv_mps2);
        let mut values = vec![mtvv.as_str()];
        values.extend(r.sensors.iter().map(|s| s.id.as_str()));
        let svgs = check_page(&html, &values);
        assert_eq!(svgs.len(), 2);
        // The running RMS drawn is the one the MTVV came from: sampled every
        // 0.1 s, its top is at most the MTVV (the max over every sample) and
        // close to it (the RMS of a 1 s window moves little in 0.1 s).
        let peak = r.history.rms_curves[0]
            .iter()
            .fold(0.0f64, |m, v| m.max(*v));
        assert!(
            peak <= first.mtvv_mps2 && peak >= 0.97 * first.mtvv_mps2,
            "{peak} vs {}",
            first.mtvv_mps2
        );
    }

    #[test]
    fn oma_page_has_diagram_shapes_and_tracks() {
        let layout = reference_layout(9.7);
        let r = OmaResult {
            modes: vec![mode(7.66, &layout), mode(15.01, &layout)],
            stabilization: diagram(),
            settings: None,
            cross_check_settings: Vec::new(),
            reliability: Default::default(),
            rejected: Vec::new(),
        };
        let track = Track {
            id: 1,
            shape: Default::default(),
            history: (0..3)
                .map(|k| crate::oma::TrackPoint {
                    time_ns: k * 600_000_000_000,
                    frequency_hz: 7.66,
                    damping_ratio: 0.014,
                    frequency_std_hz: 0.01,
                    damping_std: 0.001,
                    mac_to_previous: None,
                })
                .collect(),
        };
        // Mode 2 antisymmetric: its MAC with mode 1, by hand.
        let mut r = r;
        for (id, v) in r.modes[1].shape.0.iter_mut() {
            let x = layout.iter().find(|s| &s.id == id).unwrap().x_m;
            *v = (2.0 * std::f64::consts::PI * x / 9.7).sin();
        }
        let (a, b) = (r.modes[0].shape.values(), r.modes[1].shape.values());
        let dot = |u: &[f64], w: &[f64]| u.iter().zip(w).map(|(p, q)| p * q).sum::<f64>();
        let mac = dot(&a, &b).powi(2) / (dot(&a, &a) * dot(&b, &b));
        let model = crate::model::ModalModel::reference();
        let html = oma_page(&r, Some(&psd()), &layout, &[track], Some(&model)).unwrap();
        let svgs = check_page(&html, &["7.660", "15.010", "1.40", "0.990", "Auto-MAC"]);
        assert!(
            html.contains(&format!("<td class=\"num\">{mac:.3}</td>")),
            "MAC {mac:.3}"
        );
        assert!(html.contains("<td class=\"num\">1.000</td>"));
        // Diagram, two shapes (on the span, with its supports), tracks.
        assert_eq!(svgs.len(), 4);
        assert!(svgs[1].contains("supports, x = 0 and 9.70 m"));
        // Against the model: mode 1 (bending, sin(pi x / L) with a little
        // torsion) matches the model's bending mode 1 closely.
        assert!(html.contains("MAC of the reported shapes against the configured model"));
        let m11 = model_mac(&r.modes[0].shape, &model.modes[0], 9.7, &layout);
        assert!(m11 > 0.95 && m11 < 1.0, "{m11}");
        assert!(html.contains(&format!("<td class=\"num\">{m11:.3}</td>")));
        let without = oma_page(&r, None, &layout, &[], None).unwrap();
        assert_eq!(check_page(&without, &[]).len(), 3);
    }

    fn identify_report() -> IdentifyReport {
        let params = serde_json::json!({"m_h_kg": 65.8, "f_h_hz": 2.12, "zeta_h": 0.31, "glf": [0.107, 0.172, 0.101, 0.032]});
        let summary: Vec<serde_json::Value> = crate::identify::PARAM_NAMES
            .iter()
            .enumerate()
            .map(|(k, n)| {
                serde_json::json!({"name": n, "mean": 1.5 + k as f64, "std": 0.25, "min": 1.0, "max": 2.0,
                    "box_width": 3.0, "rel_spread": 0.083, "j2_fixed": [3.0, 4.0], "j2_reoptimised": null,
                    "delta_j2": 1.75, "verdict": "well"})
            })
            .collect();
        serde_json::from_value(serde_json::json!({
            "objective": "mean_curve", "method": "de", "n_trials": 12, "mean_mass_kg": 70.8,
            "runs": 3, "valid_runs": 2, "valid_j2_pct": 10.0, "params": params, "summary": summary,
            "best_j2_pct": 4.56, "best_params": params, "mean_params_j2_pct": 5.67,
            "run_j2_pct": [4.56, 7.89, 12.34], "evaluations": 999,
            "bounds": {"lo": vec![0.0; 7], "hi": vec![1.0; 7]}
        }))
        .unwrap()
    }

    #[test]
    fn identify_page_has_parameters_runs_and_curves() {
        let r = identify_report();
        let c = IdentifyCurves {
            dt_s: 0.1,
            measured: vec![curve(60, 0.5), curve(60, 0.7)],
            predicted: vec![
                Curve::new("MF", curve(60, 0.9)),
                Curve::new("MSDA", curve(60, 0.6)),
            ],
        };
        let html = identify_page(&r, &c).unwrap();
        let svgs = check_page(
            &html,
            &[
                "GLF_4",
                "7.5000",
                "4.56",
                "7.89",
                "12.34",
                "5.67",
                "well",
                "MSDA",
                "<td>kg</td>",
                "0.0000 .. 1.0000",
            ],
        );
        // Fig. 11 (J2 per run), then figs. 9/12 (measured and predicted).
        assert_eq!(svgs.len(), 2);
        let bars = crate::report::plot::tests::filled_rects(&svgs[0], "#1F77B4");
        assert_eq!(bars, 2 + 1, "two valid runs and the legend sample");
        assert!(svgs[0].contains("validity limit 10 %"));
        assert_eq!(crate::report::plot::tests::data_lines(&svgs[1]), 3);
        // The objective's J2 and the legend's are different quantities: said.
        assert!(html.contains("Two J2 on this page, two quantities"));
        let no_curves = identify_page(&r, &IdentifyCurves::default()).unwrap();
        assert_eq!(check_page(&no_curves, &[]).len(), 1, "fig. 11 alone");
    }

    #[test]
    fn parametric_page_has_a_band_per_parameter() {
        let params: Vec<serde_json::Value> = ["m_h", "f_h"]
            .iter()
            .map(|n| {
                serde_json::json!({"name": n, "samples": [1.0, 2.0], "mtvv": [0.5, 0.7],
                  "band_min": curve(30, 0.5), "band_max": curve(30, 0.7), "band_mean": curve(30, 0.6),
                  "mtvv_mean": 0.6, "mtvv_range": 0.2345, "mtvv_std": 0.1, "mtvv_cv": 0.16, "spearman": 0.98})
            })
            .collect();
        let r: ParametricReport = serde_json::from_value(serde_json::json!({
            "base": {"m_h_kg": 65.8, "f_h_hz": 2.12, "zeta_h": 0.31, "glf": [0.1, 0.2, 0.1, 0.03]},
            "base_curve": curve(30, 0.62), "base_mtvv": 0.621, "step_s": 0.1, "parameters": params,
            "ranking": ["f_h", "m_h"], "ranking_std": ["m_h", "f_h"]
        }))
        .unwrap();
        let html = parametric_page(&r, &cfg()).unwrap();
        let svgs = check_page(&html, &["0.2345", "0.98", "0.621", "f_h, m_h"]);
        assert_eq!(svgs.len(), 2);
    }

    /// A diagnosis of three crossings, two at 1.9 Hz and one at 1.8 Hz:
    /// the extended model's curves are the measured ones scaled by 1.02,
    /// the embedded model's by 2.
    fn diagnose_output(adopted: bool) -> DiagnoseOutput {
        use crate::identify::diagnose::*;
        let c = cfg();
        let base = ModelSpec {
            structure: c.prediction_model(),
            walker: WalkerSpec::IsoMovingForce { glf_scale: 1.0 },
            sensor_gains: Default::default(),
        };
        let misfit = |j: f64, r: f64| Misfit {
            rmse_pct: j,
            mtvv_ratio: r,
            peak_ratio: r,
        };
        let hz = [1.9, 1.9, 1.8];
        let curves: Vec<TrialCurves> = hz
            .iter()
            .enumerate()
            .map(|(k, &h)| {
                let m = curve(100, 0.6 + 0.05 * k as f64);
                TrialCurves {
                    trial: format!("T{k}"),
                    subject: format!("S{k}"),
                    step_hz: h,
                    exit_s: 7.0,
                    n_j2: 80,
                    before: m.iter().map(|v| 2.0 * v).collect(),
                    after_held_out: m.iter().map(|v| 1.02 * v).collect(),
                    measured: m,
                }
            })
            .collect();
        let report = DiagnoseReport {
            n_trials: 3,
            n_subjects: 3,
            held_out: "leave-one-subject-out".into(),
            causes: vec![if adopted { "hsi" } else { "unexplained" }.into()],
            evidence: vec![Evidence {
                id: "misfit.rmse".into(),
                measured: "J2 (%) of the mean 1 s RMS curves".into(),
                value: 61.23,
                model_value: 5.0,
                verdict: "misfit".into(),
            }],
            candidates: vec![CandidateResult {
                id: "hsi".into(),
                parameters: vec![Param {
                    name: "zeta_h".into(),
                    value: 0.2345,
                    before: f64::NAN,
                }],
                held_out_before: 61.23,
                held_out_after: 2.34,
                adopted,
            }],
            base_model: base.clone(),
            extended_model: ExtendedModel {
                model: base,
                parameters: vec![],
            },
            misfit_before: misfit(61.23, 2.1),
            misfit_after_held_out: misfit(if adopted { 2.34 } else { 61.23 }, 1.02),
            physical: None,
            trials: curves
                .iter()
                .map(|t| TrialMisfit {
                    trial: t.trial.clone(),
                    subject: t.subject.clone(),
                    mass_kg: 70.0,
                    step_hz: t.step_hz,
                    rmse_pct: 65.4,
                    build_up_pct: 60.0,
                    free_decay_pct: 20.0,
                    mtvv_ratio: 2.0,
                    peak_ratio: 2.0,
                    decay_frequency_hz: Some(7.631),
                    decay_damping_ratio: None,
                    held_out_rmse_pct: 2.5,
                })
                .collect(),
            config: DiagnoseConfig::default(),
            curves: DiagnoseCurves {
                step_s: 0.1,
                trials: curves,
            },
        };
        DiagnoseOutput {
            file: "walking <x>.mcap".into(),
            model: ModelKind::Mf,
            structure: "configuration".into(),
            skipped: vec!["T9: capture interrupted by a gap".into()],
            report,
        }
    }

    #[test]
    fn diagnose_page_has_verdict_before_and_after_evidence_and_candidates() {
        use crate::report::plot::tests::{count, data_lines, texts};
        let o = diagnose_output(true);
        let html = diagnose_page(&o, &cfg()).unwrap();
        let svgs = check_page(
            &html,
            &[
                "walking &lt;x&gt;.mcap",
                "Human-structure interaction",
                "61.2",
                "misfit.rmse",
                "<td>zeta_h</td><td class=\"num\">0.2345</td>",
                "2.34",
                "7.631",
                "T9: capture interrupted",
                "A11",
            ],
        );
        // All crossings, then one per step frequency (1.80, 1.90), then
        // the per-crossing bars.
        assert_eq!(svgs.len(), 4);
        for s in &svgs[..3] {
            assert_eq!(count(s, "polygon"), 1, "the measured band");
            assert_eq!(data_lines(s), 3, "measured mean, before, after");
        }
        let t = texts(&svgs[0]);
        // J2 from the curves, by hand: before = 2 x measured, so J2 =
        // 100 RMS(mean) / max(mean) over the J2 window; after = 1.02 x
        // measured, 2 % of that.
        let mean: Vec<f64> = plot::mean_of(
            &o.report
                .curves
                .trials
                .iter()
                .map(|c| c.measured[..80].to_vec())
                .collect::<Vec<_>>(),
        );
        let rms = (mean.iter().map(|v| v * v).sum::<f64>() / 80.0).sqrt();
        let max = mean.iter().copied().fold(0.0, f64::max);
        let jb = 100.0 * rms / max;
        let want_b = format!("before: embedded ISO 10137 moving-force model, J2 {jb:.1} %");
        let want_a = format!(
            "after: extended model (hsi), held out, J2 {:.1} %",
            0.02 * jb
        );
        let has = |t: &[String], w: &str| t.iter().any(|x| x.trim() == w);
        assert!(has(&t, &want_b), "{want_b} not in {t:?}");
        assert!(has(&t, &want_a), "{want_a} not in {t:?}");
        assert!(has(&t, "measured range (3 trials)"));
        assert!(texts(&svgs[1])
            .iter()
            .any(|x| x.contains("1 crossings at 1.80 Hz")));
        assert!(texts(&svgs[3])
            .iter()
            .any(|x| x == "extended model, held out"));

        // Nothing adopted: no 'after' line, and the verdict is a warning.
        let html = diagnose_page(&diagnose_output(false), &cfg()).unwrap();
        let svgs = check_page(
            &html,
            &[
                "class=\"warn\">Verdict: The model does not fit",
                "no extension was adopted",
            ],
        );
        assert_eq!(data_lines(&svgs[0]), 2, "measured mean and before");
        assert!(!html.contains("after: extended"));
        assert!(!html.contains("Physical cause"), "none without stage 2b");
    }

    /// Stage 2b on the page: the verdict line (a warning unless named) and
    /// the candidate table with change, interval, held-out J2, shape score
    /// and consistency.
    #[test]
    fn diagnose_page_shows_the_physical_cause_and_its_candidates() {
        use crate::identify::diagnose::{PhysicalCandidate, PhysicalCause};
        let cand =
            |name: &str, v: f64, ci: [f64; 2], j2: f64, consistent: bool| PhysicalCandidate {
                parameter: name.into(),
                unit: "factor".into(),
                before: 1.0,
                value: Some(v),
                change_pct: Some(100.0 * (v - 1.0)),
                ci: Some(ci),
                ci_pct: Some([100.0 * (ci[0] - 1.0), 100.0 * (ci[1] - 1.0)]),
                fe_sd: None,
                modal_mass_ratio: 1.0123,
                held_out_j2: j2,
                held_out_shape: 1.25,
                consistent,
            };
        let mut o = diagnose_output(true);
        o.report.physical = Some(PhysicalCause {
            verdict: "named".into(),
            parameter: Some("stiffness:stringer_left".into()),
            unit: Some("factor".into()),
            value: Some(0.748),
            change_pct: Some(-25.2),
            ci: Some([0.741, 0.755]),
            ci_pct: Some([-25.9, -24.5]),
            fe_sd: Some(0.002),
            held_out_before: 7.31,
            held_out_after: 5.12,
            shape_before: 9.87,
            alternatives: vec![],
            candidates: vec![
                cand("stiffness:stringer_left", 0.748, [0.741, 0.755], 5.12, true),
                cand("stiffness:stringers", 0.93, [0.92, 0.94], 6.4, false),
            ],
            summary: "stiffness:stringer_left -25.2 % (-25.9 .. -24.5 %)".into(),
        });
        let html = diagnose_page(&o, &cfg()).unwrap();
        check_page(
            &html,
            &[
                "Physical cause (named): stiffness:stringer_left -25.2 % (-25.9 .. -24.5 %)",
                "<td>stiffness:stringer_left</td><td>factor</td><td class=\"num\">1.000</td><td class=\"num\">0.748</td>",
                "-25.9 .. -24.5 %",
                "<td class=\"num\">5.12</td>",
                "<td>yes</td>",
                "<td>stiffness:stringers</td>",
                "<td>no</td>",
                "Held-out J2 before: 7.31",
            ],
        );
        // Ambiguous: the line is a warning.
        if let Some(ph) = &mut o.report.physical {
            ph.verdict = "ambiguous".into();
            ph.summary = "ambiguous: stiffness:stringer_left, stiffness:stringers".into();
        }
        let html = diagnose_page(&o, &cfg()).unwrap();
        assert!(
            html.contains(
                "class=\"warn\">Physical cause (ambiguous): ambiguous: stiffness:stringer_left"
            ),
            "{html}"
        );
    }

    #[test]
    fn comparison_page_holds_tables_and_curves() {
        let mut t = Table::new("Model before and after", &["model", "J2 (%)"]);
        t.row(vec!["before".into(), "23.4".into()])
            .row(vec!["after".into(), "4.2".into()]);
        let curves = [
            Curve::new("measured", curve(50, 0.6)),
            Curve::new("model before", curve(50, 0.9)),
            Curve::new("model after", curve(50, 0.62)),
        ];
        let html = comparison_page(&ComparisonPage {
            title: "Diagnosis",
            explanation: "Damage at mid-span reduces the first frequency.",
            tables: vec![t],
            curves: &curves,
            dt_s: 0.1,
            y_label: "running RMS (m/s²)",
            limits: Some(&ComfortLimits::default()),
        })
        .unwrap();
        let svgs = check_page(&html, &["23.4", "4.2", "model after", "reduces the first"]);
        assert_eq!(svgs.len(), 1);
        assert_eq!(crate::report::plot::tests::data_lines(&svgs[0]), 3);
    }

    #[test]
    #[ignore = "writes every page to /tmp/spanwatch-pages for looking at"]
    fn write_pages() {
        let dir = std::path::Path::new("/tmp/spanwatch-pages");
        let layout = reference_layout(9.7);
        let r = OmaResult {
            modes: vec![mode(7.66, &layout)],
            stabilization: diagram(),
            settings: None,
            cross_check_settings: Vec::new(),
            reliability: Default::default(),
            rejected: Vec::new(),
        };
        let made = crate::cli::provenance(&[], None);
        crate::report::write_report(
            &dir.join("oma"),
            &oma_page(&r, Some(&psd()), &layout, &[], None).unwrap(),
            &made,
        )
        .unwrap();
        crate::report::write_report(
            &dir.join("replay"),
            &replay_page(&replay_report(), &cfg()).unwrap(),
            &made,
        )
        .unwrap();
    }
}
