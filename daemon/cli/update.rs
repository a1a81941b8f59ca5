//! `spanwatch sensitivity` and `spanwatch update`: the FE model's global
//! sensitivity to table 3 (sec. 4.3.1) and its updating to the measured
//! modes and sag (sec. 4.3.2). The numerics are in `crate::updating`.

use super::{usage_range, CliError};
use crate::config::Config;
use crate::fe::FeModel;
use crate::updating::{run_sensitivity_with, Evaluator, SensitivityConfig, Targets};
use std::path::{Path, PathBuf};

pub struct SensitivityArgs {
    pub config: PathBuf,
    pub samples: usize,
    pub seed: u64,
    pub threshold: f64,
    pub threads: usize,
    /// The clamp slip not sampled (table 3 alone, as the paper).
    pub no_connection: bool,
    pub json: bool,
    /// No progress lines even on a terminal.
    pub quiet: bool,
    pub report: Option<PathBuf>,
}

pub const SAMPLES_RANGE: (usize, usize) = (10, 100_000);
pub const THREADS_MAX: usize = 256;

/// The reference targets: the configuration's measured modes at its
/// sensors and the static test's measured sag of the model description.
pub fn reference_targets(cfg: &Config, model: &FeModel) -> Result<Targets, CliError> {
    let sensors = cfg.sensor_layout().ok_or_else(|| {
        CliError::Usage("the configuration has no sensor layout with positions".into())
    })?;
    let t = Targets::from_modal(
        &cfg.structural_model(),
        &sensors,
        model.spec.static_test.measured_sag_mm,
        "configuration [[bridge.modes]] at [sensors] (table 1), sag of sec. 3.1",
    );
    if t.points.is_empty() {
        return Err(CliError::Usage(
            "no vertical sensor with a position to compare shapes at".into(),
        ));
    }
    Ok(t)
}

pub fn sensitivity(a: &SensitivityArgs) -> Result<(), CliError> {
    usage_range("--samples", a.samples, SAMPLES_RANGE.0, SAMPLES_RANGE.1)?;
    usage_range("--threads", a.threads, 0, THREADS_MAX)?;
    if !(a.threshold.is_finite() && (0.0..=1.0).contains(&a.threshold)) {
        return Err(CliError::Usage(format!(
            "--threshold {} is out of range: allowed 0..=1",
            a.threshold
        )));
    }
    let cfg = Config::load(&a.config)?;
    let model = cfg.fe_model(&a.config)?;
    let targets = reference_targets(&cfg, &model)?;
    let ev = Evaluator::new(model, targets);
    let t0 = std::time::Instant::now();
    let r = run_sensitivity_with(
        &ev,
        &SensitivityConfig {
            samples: a.samples,
            seed: a.seed,
            threshold: a.threshold,
            threads: a.threads,
            progress: super::progress_lines(a.quiet).scoped("sensitivity"),
        },
        !a.no_connection,
    );
    eprintln!(
        "sensitivity: {} samples in {:.1} s",
        a.samples,
        t0.elapsed().as_secs_f64()
    );
    if let Some(dir) = &a.report {
        super::write_page(
            dir,
            crate::report::updating_page::sensitivity_page(&r),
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
        "sec. 4.3.1 sensitivity: {} Latin-hypercube samples of table 3{}, seed {}; Spearman's rho",
        a.samples,
        if a.no_connection {
            ""
        } else {
            " and the clamp slip (log-uniform x0.01..x1)"
        },
        a.seed
    );
    print!("{:<16}", "param");
    for n in &r.responses {
        print!(" {n:>6}");
    }
    println!("  influential");
    for q in &r.parameters {
        print!("{:<16}", q.symbol);
        for v in &q.rho {
            print!(" {v:>6.2}");
        }
        println!("  {}", if q.influential { "yes" } else { "" });
    }
    if r.failed > 0 || r.unmatched.iter().any(|&u| u > 0) {
        println!(
            "failed analyses: {}; samples with a measured mode unmatched (per mode): {:?}",
            r.failed, r.unmatched
        );
    }
    println!("{}", r.rule);
    println!("influential: {}", r.influential.join(", "));
    println!(
        "influential on the frequencies and the sag alone: {}",
        r.influential_frequencies_sag.join(", ")
    );
    Ok(())
}

pub struct UpdateArgs {
    pub config: PathBuf,
    /// Measured modes: an `oma --json` result or `{modes: [{frequency_hz,
    /// shape: {id: value}}], sag_mm}`.
    pub targets: Option<PathBuf>,
    pub sag_mm: Option<f64>,
    pub parameters: Option<String>,
    pub parameters_from: Option<PathBuf>,
    /// Leave out the deck connection (the paper's parameters alone).
    pub no_connection: bool,
    pub weights: Option<String>,
    pub runs: usize,
    pub population: usize,
    pub generations: usize,
    pub method: crate::identify::optim::Method,
    pub seed: u64,
    pub threads: usize,
    pub json: bool,
    /// No progress lines even on a terminal.
    pub quiet: bool,
    pub report: Option<PathBuf>,
    pub output: Option<PathBuf>,
}

#[derive(serde::Deserialize)]
struct TargetFile {
    modes: Vec<TargetMode>,
    #[serde(default)]
    sag_mm: Option<f64>,
}

#[derive(serde::Deserialize)]
struct TargetMode {
    frequency_hz: f64,
    shape: crate::oma::Shape,
}

#[derive(serde::Deserialize)]
struct SensitivityFile {
    influential: Vec<String>,
}

fn read_file(path: &Path) -> Result<String, CliError> {
    std::fs::read_to_string(path).map_err(|e| CliError::NoInput {
        path: path.to_path_buf(),
        reason: format!("cannot read: {e}"),
    })
}

fn bad(path: &Path, reason: String) -> CliError {
    CliError::Data {
        path: path.to_path_buf(),
        reason,
    }
}

/// Targets from a file: the measured modes (the first three by frequency,
/// or fewer) with their shapes at the configuration's sensors.
fn file_targets(path: &Path, cfg: &Config, sag_mm: f64) -> Result<Targets, CliError> {
    let text = read_file(path)?;
    let f: TargetFile = serde_json::from_str(&text)
        .map_err(|e| bad(path, format!("not a targets or oma --json file: {e}")))?;
    let sensors = cfg.sensor_layout().ok_or_else(|| {
        CliError::Usage("the configuration has no sensor layout with positions".into())
    })?;
    let mut modes = f.modes;
    modes.retain(|m| m.frequency_hz.is_finite() && m.frequency_hz > 0.0);
    modes.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    modes.truncate(3);
    if modes.is_empty() {
        return Err(bad(path, "no measured mode with a frequency".into()));
    }
    // The sensors every mode's shape has, in layout order.
    let used: Vec<&crate::campaign::Sensor> = sensors
        .iter()
        .filter(|s| s.x_m.is_finite() && s.y_m.is_finite())
        .filter(|s| {
            modes
                .iter()
                .all(|m| m.shape.get(&s.id).is_some_and(f64::is_finite))
        })
        .collect();
    if used.len() < 3 {
        return Err(bad(
            path,
            format!(
                "the shapes have {} of the configuration's sensors; 3 at least are needed",
                used.len()
            ),
        ));
    }
    let sag = f.sag_mm.unwrap_or(sag_mm);
    if !(sag.is_finite() && sag > 0.0) {
        return Err(bad(path, format!("sag_mm {sag} must be a positive number")));
    }
    Ok(Targets {
        sensors: used.iter().map(|s| s.id.clone()).collect(),
        points: used.iter().map(|s| (s.x_m, s.y_m)).collect(),
        modes: modes
            .iter()
            .map(|m| crate::updating::MeasuredMode {
                frequency_hz: m.frequency_hz,
                shape: used
                    .iter()
                    .map(|s| m.shape.get(&s.id).unwrap_or(0.0))
                    .collect(),
            })
            .collect(),
        sag_mm: sag,
        source: path.display().to_string(),
    })
}

fn parse_params(list: &str) -> Result<Vec<crate::updating::UParam>, CliError> {
    let mut out = Vec::new();
    for k in list.split(',').map(str::trim).filter(|k| !k.is_empty()) {
        let p = crate::updating::UParam::from_key(k).ok_or_else(|| {
            let all: Vec<&str> = crate::fe::ParamId::ALL
                .iter()
                .map(|p| p.key())
                .chain([crate::updating::update::CLAMP_SLIP_KEY])
                .collect();
            CliError::Usage(format!(
                "--parameters: unknown {k:?}; allowed: {}",
                all.join(", ")
            ))
        })?;
        if !out.contains(&p) {
            out.push(p);
        }
    }
    if out.is_empty() {
        return Err(CliError::Usage("--parameters: none given".into()));
    }
    Ok(out)
}

/// The modal model of the updated deck: per measured mode the matched FE
/// mode's frequency, the configured damping, the FE mode's own shape as a
/// [`crate::model::ShapeKind::Profile`] (`updating::localise::fe_profile_of`:
/// its transverse factor at the antinode and its end offset along the span)
/// and the modal mass for that profile's unit point from the
/// mass-normalised shape: m = 1 / phi_unit^2.
#[derive(Debug, serde::Serialize)]
pub struct UpdatedModalModel {
    pub span_m: f64,
    pub modes: Vec<crate::model::Mode>,
    pub source: String,
    pub sensors: Vec<String>,
    /// Mass-normalised vertical shapes at the sensors (1/sqrt(kg)), signed
    /// as the mode's profile (positive at its unit point).
    pub shapes_at_sensors: Vec<Vec<f64>>,
}

fn modal_model(
    ev: &Evaluator,
    cfg: &Config,
    r: &crate::updating::UpdateResult,
) -> Result<UpdatedModalModel, CliError> {
    use crate::model::Mode;
    let mut ws = ev.model.workspace();
    let (_, a) = ev
        .evaluate(&r.updated_params, r.updated_slip, &mut ws)
        .map_err(|e| CliError::Other(format!("updated model: {e}")))?;
    let conf = cfg.structural_model();
    let span = ev.model.spec.span_m;
    let mut modes = Vec::new();
    let mut shapes = Vec::new();
    for (k, row) in r.modes.iter().enumerate() {
        let Some(j) = row.fe_mode_after else { continue };
        let fe = &a.modes[j];
        let damping = conf.modes.get(k).map_or(0.015, |m| m.damping_ratio);
        let p = crate::updating::localise::fe_profile_of(&ev.model, &fe.shape);
        let sign = p.unit_value.signum();
        modes.push(Mode {
            frequency_hz: fe.frequency_hz,
            damping_ratio: damping,
            modal_mass_kg: p.modal_mass_kg(),
            shape: p.shape(),
        });
        shapes.push(
            ev.model
                .shape_at(fe, &ev.targets.points)
                .into_iter()
                .map(|v| sign * v)
                .collect(),
        );
    }
    Ok(UpdatedModalModel {
        span_m: span,
        modes,
        source: format!(
            "spanwatch update (J1 {:.3e}; parameters {})",
            r.j1_after,
            r.parameters
                .iter()
                .map(|p| format!("{}={:.4}", p.name, p.updated))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        sensors: ev.targets.sensors.clone(),
        shapes_at_sensors: shapes,
    })
}

pub fn update(a: &UpdateArgs) -> Result<(), CliError> {
    use crate::updating::{run_update, UParam, UpdateConfig, Weights};
    usage_range("--runs", a.runs, 1, 100)?;
    usage_range("--population", a.population, 4, 1000)?;
    usage_range("--generations", a.generations, 1, 10_000)?;
    usage_range("--threads", a.threads, 0, THREADS_MAX)?;
    if let Some(s) = a.sag_mm {
        if !(s.is_finite() && s > 0.0 && s <= 1000.0) {
            return Err(CliError::Usage(format!(
                "--sag {s} is out of range: allowed (0, 1000] mm"
            )));
        }
    }
    let weights = match &a.weights {
        None => Weights::PAPER,
        Some(w) => {
            let v: Vec<f64> = w
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    CliError::Usage(format!("--weights {w:?}: three numbers wf,wm,wd expected"))
                })?;
            let ok = v.len() == 3
                && v.iter().all(|x| x.is_finite() && *x >= 0.0)
                && (v.iter().sum::<f64>() - 1.0).abs() < 1e-6;
            if !ok {
                return Err(CliError::Usage(format!(
                    "--weights {w:?}: three weights >= 0 summing to 1 (eq. 1), e.g. 0.6,0.1,0.3"
                )));
            }
            Weights {
                frequency: v[0],
                mac: v[1],
                sag: v[2],
            }
        }
    };
    let mut params = match (&a.parameters, &a.parameters_from) {
        (Some(_), Some(_)) => {
            return Err(CliError::Usage(
                "--parameters and --parameters-from: one or the other".into(),
            ))
        }
        (Some(list), None) => parse_params(list)?,
        (None, Some(path)) => {
            let text = read_file(path)?;
            let s: SensitivityFile = serde_json::from_str(&text)
                .map_err(|e| bad(path, format!("not a sensitivity --json file: {e}")))?;
            let mut v = Vec::new();
            for k in &s.influential {
                v.push(
                    UParam::from_key(k)
                        .ok_or_else(|| bad(path, format!("unknown parameter {k:?}")))?,
                );
            }
            if v.is_empty() {
                return Err(bad(path, "no influential parameter".into()));
            }
            if !v.contains(&UParam::ClampSlip) {
                v.push(UParam::ClampSlip);
            }
            v
        }
        (None, None) => {
            let mut v: Vec<UParam> = crate::fe::ParamId::PAPER_UPDATED
                .iter()
                .map(|&p| UParam::Table(p))
                .collect();
            v.push(UParam::ClampSlip);
            v
        }
    };
    if a.no_connection {
        params.retain(|p| !p.beyond_paper());
        if params.is_empty() {
            return Err(CliError::Usage(
                "--no-connection leaves no parameter".into(),
            ));
        }
    }
    let cfg = Config::load(&a.config)?;
    let model = cfg.fe_model(&a.config)?;
    let default_sag = a.sag_mm.unwrap_or(model.spec.static_test.measured_sag_mm);
    let mut targets = match &a.targets {
        Some(path) => file_targets(path, &cfg, default_sag)?,
        None => reference_targets(&cfg, &model)?,
    };
    if let Some(s) = a.sag_mm {
        targets.sag_mm = s;
    }
    let ev = Evaluator::new(model, targets);
    let optim = crate::identify::optim::OptimConfig {
        method: a.method,
        population: a.population,
        generations: a.generations,
        ..crate::identify::optim::OptimConfig::paper_ga()
    };
    let t0 = std::time::Instant::now();
    let r = run_update(
        &ev,
        &UpdateConfig {
            parameters: params,
            weights,
            optim,
            runs: a.runs,
            seed: a.seed,
            threads: a.threads,
            progress: super::progress_lines(a.quiet).scoped("update"),
        },
    )
    .map_err(|e| CliError::Other(e.to_string()))?;
    let evals: usize = r.runs.iter().map(|x| x.evaluations).sum();
    eprintln!(
        "update: {} runs, {} evaluations in {:.1} s",
        r.runs.len(),
        evals,
        t0.elapsed().as_secs_f64()
    );
    if let Some(path) = &a.output {
        let mm = modal_model(&ev, &cfg, &r)?;
        let text = serde_json::to_string_pretty(&mm).map_err(|e| CliError::Other(e.to_string()))?;
        std::fs::write(path, text)
            .map_err(|e| CliError::CantCreate(format!("{}: {e}", path.display())))?;
        eprintln!("modal model: {}", path.display());
    }
    if let Some(dir) = &a.report {
        super::write_page(
            dir,
            crate::report::updating_page::update_page(&r, &ev.targets.source),
            &super::provenance(
                &a.targets.iter().map(|p| p.as_path()).collect::<Vec<_>>(),
                Some(&a.config),
            ),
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
    println!("targets: {}", ev.targets.source);
    println!(
        "table 4: {:<6} {:>9} {:>9} {:>9} {:>8} {:>8} {:>7} {:>7}",
        "mode", "OMA Hz", "before", "after", "err b %", "err a %", "MAC b", "MAC a"
    );
    for (k, m) in r.modes.iter().enumerate() {
        println!(
            "         {:<6} {:>9.2} {:>9.2} {:>9.2} {:>8.1} {:>8.1} {:>7.3} {:>7.3}",
            k + 1,
            m.measured_hz,
            m.before_hz,
            m.after_hz,
            m.error_before_pct,
            m.error_after_pct,
            m.mac_before,
            m.mac_after
        );
    }
    let s = &r.sag_mm;
    println!(
        "table 5: sag {:.2} mm measured, {:.2} before ({:+.1} %), {:.2} after ({:+.1} %)",
        s.measured, s.before, s.error_before_pct, s.after, s.error_after_pct
    );
    println!(
        "table 6: {:<16} {:>10} {:>10} {:>9} {:>12} {:>11}  identified",
        "parameter", "initial", "updated", "change %", "runs spread", "post/prior"
    );
    for p in &r.parameters {
        println!(
            "         {:<16} {:>10.4} {:>10.4} {:>9.1} {:>11.1}% {:>11.2}  {}{}{}",
            format!("{} ({})", p.symbol, p.unit),
            p.initial,
            p.updated,
            p.change_pct,
            p.run_spread_pct_of_box,
            p.posterior_over_prior,
            if p.identified { "yes" } else { "no" },
            if p.at_limit { ", at its limit" } else { "" },
            if p.beyond_paper {
                " (beyond the paper)"
            } else {
                ""
            }
        );
    }
    println!(
        "J1 {:.4} -> {:.4} (run {} of {}; runs: {})",
        r.j1_before,
        r.j1_after,
        r.chosen_run + 1,
        r.runs.len(),
        r.runs
            .iter()
            .map(|x| format!("{:.4}", x.j1))
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!("{}", r.identifiability_rule);
    Ok(())
}
