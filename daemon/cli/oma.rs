//! `spanwatch oma FILE`: SSI-data OMA of a recording's decimated signals,
//! with automated mode selection; the same pipeline decimates as in replay.

use super::replay::process_recording_with;
use super::CliError;
use crate::config::Config;
use crate::oma::{run_oma, OmaResult, Record};
use crate::pipeline::{Event, PipelineOptions};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct OmaReport {
    pub file: String,
    pub sample_rate_hz: f64,
    pub seconds: f64,
    pub segments: usize,
    #[serde(flatten)]
    pub result: OmaResult,
    pub cpu_s: f64,
}

/// Decimated segments of a recording, split at every gap.
pub fn decimated_record(
    file: &Path,
    cfg: &Config,
    progress: bool,
) -> Result<(Record, u64), CliError> {
    let mut record: Option<Record> = None;
    let mut seg: Vec<f64> = Vec::new();
    let mut faults = 0u64;
    let flush = |record: &mut Option<Record>, seg: &mut Vec<f64>| -> Result<(), CliError> {
        if let Some(r) = record.as_mut() {
            if !seg.is_empty() {
                r.push_segment_interleaved(seg)
                    .map_err(|e| CliError::Other(e.to_string()))?;
            }
        }
        seg.clear();
        Ok(())
    };
    let opts = PipelineOptions {
        emit_decimated: true,
        capture_trials: false,
        ..PipelineOptions::default()
    };
    let mut err = None;
    process_recording_with(file, cfg, opts, progress, &mut |e: &Event| {
        if err.is_some() {
            return;
        }
        match e {
            Event::Decimated {
                sample_rate_hz,
                channels,
                rows,
                fresh,
                ..
            } => {
                if *fresh {
                    if let Err(x) = flush(&mut record, &mut seg) {
                        err = Some(x);
                        return;
                    }
                }
                if record.is_none() {
                    match Record::new(*sample_rate_hz, channels.to_vec()) {
                        Ok(r) => record = Some(r),
                        Err(x) => {
                            err = Some(CliError::Other(x.to_string()));
                            return;
                        }
                    }
                }
                seg.extend_from_slice(rows);
            }
            Event::Fault(_) => faults += 1,
            _ => {}
        }
    })?;
    if let Some(e) = err {
        return Err(e);
    }
    flush(&mut record, &mut seg)?;
    let record = record.ok_or_else(|| CliError::Data {
        path: file.to_path_buf(),
        reason: "no usable accelerations in the recording".into(),
    })?;
    Ok((record, faults))
}

pub fn run(file: &Path, cfg: &Config, progress: bool) -> Result<OmaReport, CliError> {
    let (record, _) = decimated_record(file, cfg, progress)?;
    analyse(file, &record, cfg)
}

fn analyse(file: &Path, record: &Record, cfg: &Config) -> Result<OmaReport, CliError> {
    let started = cpu_time_s();
    let result = run_oma(record, &cfg.oma.analysis()).map_err(|e| CliError::Data {
        path: file.to_path_buf(),
        reason: format!("OMA: {e}"),
    })?;
    Ok(OmaReport {
        file: file.display().to_string(),
        sample_rate_hz: record.sample_rate_hz(),
        seconds: record.n_samples() as f64 / record.sample_rate_hz(),
        segments: record.n_segments(),
        result,
        cpu_s: cpu_time_s() - started,
    })
}

/// Process CPU time (user + system), for the report's timing line.
pub fn cpu_time_s() -> f64 {
    // SAFETY: getrusage fills the struct it is given; RUSAGE_SELF is valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// The PSD of every channel averaged (what fig. 4c shows behind the poles),
/// Welch with 1024-sample Hann segments over each gap-free segment.
pub fn mean_psd(record: &Record) -> Option<crate::dsp::WelchPsd> {
    let welch =
        crate::dsp::Welch::new(&crate::dsp::WelchConfig::new(1024), record.sample_rate_hz())
            .ok()?;
    let n_ch = record.channels().len();
    let mut acc: Option<crate::dsp::WelchPsd> = None;
    let mut count = 0usize;
    for s in 0..record.n_segments() {
        let seg = record.segment(s)?;
        let len = seg.len() / n_ch.max(1);
        for c in 0..n_ch {
            let Ok(p) = welch.psd(&seg[c * len..(c + 1) * len]) else {
                continue;
            };
            count += 1;
            match acc.as_mut() {
                None => acc = Some(p),
                Some(a) => a
                    .values
                    .iter_mut()
                    .zip(&p.values)
                    .for_each(|(x, y)| *x += y),
            }
        }
    }
    let mut acc = acc?;
    acc.values.iter_mut().for_each(|v| *v /= count as f64);
    Some(acc)
}

pub fn oma(
    file: &Path,
    config: &Path,
    json: bool,
    quiet: bool,
    svg: Option<&Path>,
    report: Option<&Path>,
) -> Result<(), CliError> {
    use std::io::IsTerminal;
    let cfg = Config::load(config)?;
    let file = super::ensure_recording(file)?;
    let (record, _) = decimated_record(&file, &cfg, !quiet && std::io::stderr().is_terminal())?;
    let r = analyse(&file, &record, &cfg)?;
    if svg.is_some() || report.is_some() {
        let psd = mean_psd(&record);
        let io = |p: &Path, e: String| CliError::Other(format!("{}: {e}", p.display()));
        if let Some(path) = svg {
            let text = crate::report::plot::stabilization(
                &r.result.stabilization,
                psd.as_ref(),
                &r.result.modes,
            )
            .map_err(|e| io(path, e.to_string()))?;
            std::fs::write(path, text).map_err(|e| io(path, e.to_string()))?;
        }
        if let Some(dir) = report {
            let sensors = super::identify::recording_sensors(&file, &cfg)?;
            let html = crate::report::pages::oma_page(&r.result, psd.as_ref(), &sensors, &[])
                .map_err(|e| io(dir, e.to_string()))?;
            let out =
                crate::report::write_report(dir, &html).map_err(|e| io(dir, e.to_string()))?;
            eprintln!("report: {}", out.display());
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    println!(
        "{}: {:.1} s at {} Hz in {} segment(s); SSI-data i = {}, orders {}..{}; {} stable poles; {:.2} s CPU",
        r.file,
        r.seconds,
        r.sample_rate_hz,
        r.segments,
        cfg.oma.ssi.block_rows,
        cfg.oma.ssi.min_order,
        cfg.oma.ssi.max_order,
        r.result.stabilization.n_stable(),
        r.cpu_s
    );
    println!(
        "{:>4} {:>10} {:>9} {:>11} {:>10} {:>6} {:>5}  largest shape components",
        "mode", "f Hz", "+- Hz", "damping %", "+- %", "poles", "MPC"
    );
    for (k, m) in r.result.modes.iter().enumerate() {
        let mut comps: Vec<(&String, f64)> = m.shape.0.iter().map(|(c, v)| (c, *v)).collect();
        comps.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        let top: Vec<String> = comps
            .iter()
            .take(4)
            .map(|(c, v)| format!("{c} {v:+.2}"))
            .collect();
        println!(
            "{:>4} {:>10.3} {:>9.3} {:>11.2} {:>10.2} {:>6} {:>5.2}  {}",
            k + 1,
            m.frequency_hz,
            m.frequency_std_hz,
            m.damping_ratio * 100.0,
            m.damping_std * 100.0,
            m.n_poles,
            m.mpc,
            top.join(", ")
        );
    }
    Ok(())
}
