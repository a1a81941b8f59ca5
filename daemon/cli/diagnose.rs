//! `spanwatch diagnose FILE`: the pipeline over a walking campaign with trial
//! captures, then `identify::diagnose` against the embedded model: what the
//! simulation gets wrong, the named cause(s), the extended model and its
//! held-out gain. `--structure FILE` starts from a modal model file (as
//! `spanwatch update --output` writes it; its first mode) instead of the
//! configuration's prediction model.

use super::predict::ModelKind;
use super::replay::process_recording;
use super::CliError;
use crate::config::Config;
use crate::dsp::Decimator;
use crate::identify::diagnose::{
    diagnose as run_diagnosis, DiagnoseConfig, DiagnoseInput, DiagnoseReport, ModelSpec, WalkerSpec,
};
use crate::pipeline::PipelineOptions;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct DiagnoseOutput {
    pub file: String,
    pub model: ModelKind,
    /// Where the embedded structure came from: `configuration` or the
    /// `--structure` file.
    pub structure: String,
    /// Trials left out (interrupted captures, ...) and why.
    pub skipped: Vec<String>,
    #[serde(flatten)]
    pub report: DiagnoseReport,
}

/// The embedded model the CLI names: the config's prediction modes with the
/// MSDA walker of `[walker]` or the ISO moving force.
pub fn base_model(cfg: &Config, kind: ModelKind) -> Result<ModelSpec, CliError> {
    let walker = match kind {
        ModelKind::Msda => WalkerSpec::from_config(&cfg.walker),
        ModelKind::Mf => WalkerSpec::IsoMovingForce { glf_scale: 1.0 },
        ModelKind::Msd => {
            return Err(CliError::Usage(
                "diagnose starts from --model mf or msda".into(),
            ))
        }
    };
    Ok(ModelSpec {
        structure: cfg.prediction_model(),
        walker,
        sensor_gains: BTreeMap::new(),
    })
}

/// `quiet`: no progress bar or progress lines even on a terminal.
pub fn run(
    file: &Path,
    config: &Path,
    kind: ModelKind,
    quiet: bool,
) -> Result<DiagnoseOutput, CliError> {
    run_on(file, config, kind, quiet, None)
}

/// [`run`] from the structure of a modal model file (its first mode, as
/// `predict --structure` without `--all-modes`) when `structure` is given.
pub fn run_on(
    file: &Path,
    config: &Path,
    kind: ModelKind,
    quiet: bool,
    structure: Option<&Path>,
) -> Result<DiagnoseOutput, CliError> {
    let cfg = Config::load(config)?;
    let mut base = base_model(&cfg, kind)?;
    if let Some(path) = structure {
        let mut m = super::predict::read_structure(path)?;
        m.modes.truncate(1);
        base.structure = m;
    }
    let file = super::ensure_recording(file)?;
    let opts = PipelineOptions {
        capture_trials: true,
        ..PipelineOptions::default()
    };
    let rep = process_recording(&file, &cfg, opts, !quiet && std::io::stderr().is_terminal())?;
    let data = |reason: String| CliError::Data {
        path: file.clone(),
        reason,
    };
    let layout = match cfg.sensor_layout() {
        Some(l) => l,
        None => crate::record::reader::Reader::open(&file)
            .ok()
            .and_then(|r| r.sensors())
            .map(|(s, _)| s)
            .ok_or_else(|| data("no sensor layout in the configuration or the recording".into()))?,
    };
    let ids: Vec<String> = rep.channels.iter().map(|c| c.id.clone()).collect();
    let f1 = base.structure.modes[0].frequency_hz;
    let caps: Vec<_> = rep
        .crossings
        .iter()
        .filter_map(|c| c.capture.as_ref())
        .collect();
    let first = caps
        .first()
        .ok_or_else(|| data("no walking trials with captures".into()))?;
    // Captures are stamped with the decimator's input times; its delay at
    // mode 1 makes the signal look late (see identify::MeasuredTrial).
    let raw_rate = first.sample_rate_hz * first.decimation as f64;
    let delay = Decimator::new(raw_rate, first.decimation, 1)
        .map_err(|e| data(format!("decimator: {e}")))?
        .group_delay_s(f1);
    let (input, skipped) =
        DiagnoseInput::from_captures(&caps, &ids, &layout, &cfg.sensors.comfort_channel, delay)
            .map_err(|e| data(e.to_string()))?;
    let mut dcfg = DiagnoseConfig::default();
    dcfg.hsi.window.band = cfg.curve_band();
    dcfg.progress = super::progress_lines(quiet).scoped("diagnose");
    // The physical candidates on the configured deck (`[bridge] deck`).
    dcfg.physical.structure = Some(cfg.deck_spec(config)?);
    let report = run_diagnosis(&input, &base, &dcfg).map_err(|e| data(e.to_string()))?;
    Ok(DiagnoseOutput {
        file: file.display().to_string(),
        model: kind,
        structure: structure.map_or("configuration".into(), |p| p.display().to_string()),
        skipped,
        report,
    })
}

/// `diagnose`, and with `report = Some(dir)` also the HTML page in `dir/index.html`.
pub fn diagnose(
    file: &Path,
    config: &Path,
    kind: ModelKind,
    json: bool,
    quiet: bool,
    report: Option<&Path>,
    structure: Option<&Path>,
) -> Result<(), CliError> {
    let out = run_on(file, config, kind, quiet, structure)?;
    if let Some(dir) = report {
        let cfg = Config::load(config)?;
        super::write_page(
            dir,
            crate::report::diagnose_page(&out, &cfg),
            &super::provenance(
                &[Some(file), structure]
                    .into_iter()
                    .flatten()
                    .collect::<Vec<_>>(),
                Some(config),
            ),
            false,
        )?;
    }
    if json {
        let s = serde_json::to_string_pretty(&out).map_err(|e| CliError::Other(e.to_string()))?;
        println!("{s}");
    } else {
        print!("{}", render(&out));
    }
    Ok(())
}

fn num(v: f64) -> String {
    if !v.is_finite() {
        "-".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

pub fn render(o: &DiagnoseOutput) -> String {
    let r = &o.report;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} trials, {} subjects, model {:?}, structure from {}",
        o.file, r.n_trials, r.n_subjects, o.model, o.structure
    );
    let (b, a) = (&r.misfit_before, &r.misfit_after_held_out);
    let _ = writeln!(
        s,
        "\nWhat the simulation gets wrong: J2 {:.1} %, MTVV ratio {:.2}, peak ratio {:.2} (predicted / measured)",
        b.rmse_pct, b.mtvv_ratio, b.peak_ratio
    );
    let _ = writeln!(s, "\nEvidence");
    let _ = writeln!(
        s,
        "  {:<26} {:>10} {:>10}  verdict",
        "id", "measured", "model"
    );
    for e in &r.evidence {
        let _ = writeln!(
            s,
            "  {:<26} {:>10} {:>10}  {}",
            e.id,
            num(e.value),
            num(e.model_value),
            e.verdict
        );
    }
    if !r.candidates.is_empty() {
        let _ = writeln!(s, "\nCandidates ({}, held-out)", r.held_out);
        for c in &r.candidates {
            let _ = writeln!(
                s,
                "  {:<24} {:>7.2} -> {:>7.2}  {}",
                c.id,
                c.held_out_before,
                c.held_out_after,
                if c.adopted { "adopted" } else { "rejected" }
            );
        }
    }
    let _ = writeln!(s, "\nCause(s): {}", r.causes.join(", "));
    if let Some(p) = &r.physical {
        let _ = writeln!(s, "Physical cause: {}", p.summary);
    }
    if !r.extended_model.parameters.is_empty() {
        let _ = writeln!(s, "\nExtended model");
        for p in &r.extended_model.parameters {
            let _ = writeln!(
                s,
                "  {:<22} {:>10}  (was {})",
                p.name,
                num(p.value),
                num(p.before)
            );
        }
    }
    let _ = writeln!(
        s,
        "\nHeld-out gain ({}): J2 {:.1} % -> {:.1} %, MTVV ratio {:.2} -> {:.2}",
        r.held_out, b.rmse_pct, a.rmse_pct, b.mtvv_ratio, a.mtvv_ratio
    );
    let _ = writeln!(
        s,
        "\nPer trial (embedded model; held-out J2 of the extended model)"
    );
    let _ = writeln!(
        s,
        "  {:<10} {:>6} {:>6} {:>7} {:>7} {:>7} {:>6} {:>8} {:>8}",
        "trial", "kg", "f_s", "J2 %", "build", "decay", "MTVV", "f_dec", "held-out"
    );
    for t in &r.trials {
        let _ = writeln!(
            s,
            "  {:<10} {:>6.1} {:>6.2} {:>7.1} {:>7.1} {:>7.1} {:>6.2} {:>8} {:>8.1}",
            t.trial,
            t.mass_kg,
            t.step_hz,
            t.rmse_pct,
            t.build_up_pct,
            t.free_decay_pct,
            t.mtvv_ratio,
            t.decay_frequency_hz
                .map_or("-".into(), |f| format!("{f:.3}")),
            t.held_out_rmse_pct
        );
    }
    for k in &o.skipped {
        let _ = writeln!(s, "  skipped: {k}");
    }
    s
}
