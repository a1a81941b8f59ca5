//! `spanwatch sensitivity` and `spanwatch update`: the FE model's global
//! sensitivity to table 3 (sec. 4.3.1) and its updating to the measured
//! modes and sag (sec. 4.3.2). The numerics are in `crate::updating`.

use super::CliError;
use crate::config::Config;
use crate::fe::FeModel;
use crate::updating::{run_sensitivity, Evaluator, SensitivityConfig, Targets};
use std::path::{Path, PathBuf};

pub struct SensitivityArgs {
    pub config: PathBuf,
    pub samples: usize,
    pub seed: u64,
    pub threshold: f64,
    pub threads: usize,
    pub json: bool,
    pub report: Option<PathBuf>,
}

pub const SAMPLES_RANGE: (usize, usize) = (10, 100_000);
pub const THREADS_MAX: usize = 256;

fn usage_range<T: std::fmt::Display + PartialOrd>(
    name: &str,
    v: T,
    lo: T,
    hi: T,
) -> Result<(), CliError> {
    if v < lo || v > hi {
        return Err(CliError::Usage(format!(
            "{name} {v} is out of range: allowed {lo}..={hi}"
        )));
    }
    Ok(())
}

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

fn write_page(
    dir: &Path,
    html: Result<String, crate::report::ReportError>,
) -> Result<(), CliError> {
    let html = html.map_err(|e| CliError::Other(format!("{}: {e}", dir.display())))?;
    let out = crate::report::write_report(dir, &html)
        .map_err(|e| CliError::CantCreate(format!("{}: {e}", dir.display())))?;
    eprintln!("report: {}", out.display());
    Ok(())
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
    let model = FeModel::reference();
    let targets = reference_targets(&cfg, &model)?;
    let ev = Evaluator::new(model, targets);
    let t0 = std::time::Instant::now();
    let r = run_sensitivity(
        &ev,
        &SensitivityConfig {
            samples: a.samples,
            seed: a.seed,
            threshold: a.threshold,
            threads: a.threads,
        },
    );
    eprintln!(
        "sensitivity: {} samples in {:.1} s",
        a.samples,
        t0.elapsed().as_secs_f64()
    );
    if let Some(dir) = &a.report {
        write_page(dir, crate::report::updating_page::sensitivity_page(&r))?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "sec. 4.3.1 sensitivity: {} Latin-hypercube samples of table 3, seed {}; Spearman's rho",
        a.samples, a.seed
    );
    print!("{:<10}", "param");
    for n in &r.responses {
        print!(" {n:>6}");
    }
    println!("  influential");
    for q in &r.parameters {
        print!("{:<10}", q.symbol);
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
