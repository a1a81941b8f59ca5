//! `spanwatch replay FILE`: the pipeline over a recording as fast as it can
//! go, then a table per walking trial (or per channel for ambient data).

use super::CliError;
use crate::campaign::CampaignInfo;
use crate::config::Config;
use crate::pipeline::faults::Fault;
use crate::pipeline::{ChannelStats, CrossingResult, Event, Pipeline, PipelineOptions};
use crate::record::reader::{Item, Reader};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::Path;

/// Everything a replay found, as `--json` prints it.
#[derive(Debug, Serialize)]
pub struct ReplayReport {
    pub file: String,
    pub campaign: Option<CampaignInfo>,
    pub blocks: u64,
    pub duration_s: f64,
    pub trials: Vec<TrialRow>,
    pub channels: Vec<ChannelStats>,
    pub comfort_changes: u64,
    pub faults: Vec<FaultRow>,
    /// Set when the file is damaged: what was read before it was used.
    pub damage: Option<DamageRow>,
    #[serde(skip)]
    pub crossings: Vec<CrossingResult>,
}

#[derive(Debug, Serialize)]
pub struct TrialRow {
    pub trial: String,
    pub subject: String,
    pub mass_kg: f64,
    pub step_hz: f64,
    pub speed_mps: f64,
    pub lane_y_m: f64,
    /// Comfort channel figures.
    pub peak_mps2: f64,
    pub mtvv_mps2: f64,
    pub comfort_class: String,
    pub en1990_exceeded: bool,
    pub coverage: f64,
    pub interrupted: bool,
}

#[derive(Debug, Serialize)]
pub struct FaultRow {
    /// Seconds from the first block of the recording (None before any block).
    pub t_s: Option<f64>,
    pub description: String,
    #[serde(flatten)]
    pub detail: FaultDetail,
}

#[derive(Debug, Serialize)]
#[serde(untagged)]
pub enum FaultDetail {
    Stream(Fault),
    Message {
        kind: &'static str,
        byte_offset: u64,
        topic: String,
    },
}

#[derive(Debug, Serialize)]
pub struct DamageRow {
    pub byte_offset: u64,
    pub reason: String,
}

/// Runs the pipeline over a recording; shared by `replay` and the commands
/// that need a campaign's trials (identify, diagnose).
pub fn process_recording(
    path: &Path,
    cfg: &Config,
    opts: PipelineOptions,
    progress: bool,
) -> Result<ReplayReport, CliError> {
    process_recording_with(path, cfg, opts, progress, &mut |_| {})
}

/// [`process_recording`], also showing every event to `tap` (OMA takes the
/// decimated rows this way).
pub fn process_recording_with(
    path: &Path,
    cfg: &Config,
    opts: PipelineOptions,
    progress: bool,
    tap: &mut dyn FnMut(&Event),
) -> Result<ReplayReport, CliError> {
    let reader = Reader::open(path).map_err(|e| CliError::NoInput {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = progress.then(|| progress_bar(file_len));
    let mut report = ReplayReport {
        file: path.display().to_string(),
        campaign: reader.campaign(),
        blocks: 0,
        duration_s: 0.0,
        trials: Vec::new(),
        channels: Vec::new(),
        comfort_changes: 0,
        faults: Vec::new(),
        damage: None,
        crossings: Vec::new(),
    };
    let mut pipeline = Pipeline::new(cfg, opts);
    let mut events = Vec::new();
    let mut first_ns: Option<u64> = None;
    let mut last_end_ns = 0u64;
    let mut reader = reader;
    while let Some(item) = reader.next() {
        match item {
            Item::Accel(b) => {
                first_ns.get_or_insert(b.first_sample_ns);
                last_end_ns = last_end_ns.max(b.end_ns());
                report.blocks += 1;
                pipeline.push(&b, &mut events).map_err(|e| CliError::Data {
                    path: path.to_path_buf(),
                    reason: format!("block seq {}: {e}", b.seq),
                })?;
            }
            Item::Trial(t) => pipeline.trial(t),
            Item::BadMessage {
                byte_offset,
                log_time,
                topic,
                fault,
            } => report.faults.push(FaultRow {
                t_s: first_ns.map(|f| (log_time as f64 - f as f64) * 1e-9),
                description: format!("bad message on {topic} at byte {byte_offset}: {fault}"),
                detail: FaultDetail::Message {
                    kind: "bad_message",
                    byte_offset,
                    topic: topic.to_string(),
                },
            }),
            Item::Damage {
                byte_offset,
                reason,
            } => {
                report.damage = Some(DamageRow {
                    byte_offset,
                    reason: reason.to_string(),
                });
            }
            Item::Metadata { .. } | Item::Other { .. } => {}
        }
        drain(&mut events, &mut report, first_ns, tap);
        if let Some(bar) = &bar {
            bar.set_position(reader.byte_offset());
        }
    }
    report.channels = pipeline.finish(&mut events);
    drain(&mut events, &mut report, first_ns, tap);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    report.duration_s = first_ns.map_or(0.0, |f| (last_end_ns.saturating_sub(f)) as f64 * 1e-9);
    report.faults.sort_by(|a, b| {
        a.t_s
            .partial_cmp(&b.t_s)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(report)
}

fn drain(
    events: &mut Vec<Event>,
    report: &mut ReplayReport,
    first_ns: Option<u64>,
    tap: &mut dyn FnMut(&Event),
) {
    for e in events.drain(..) {
        tap(&e);
        match e {
            Event::Fault(f) => report.faults.push(FaultRow {
                t_s: first_ns.map(|s| (f.t_ns() as f64 - s as f64) * 1e-9),
                description: f.describe(),
                detail: FaultDetail::Stream(f),
            }),
            Event::Crossing(c) => {
                let f = &c.figures;
                let comfort = c.comfort.as_ref();
                report.trials.push(TrialRow {
                    trial: f.trial.trial.clone(),
                    subject: f.trial.subject.clone(),
                    mass_kg: f.trial.mass_kg,
                    step_hz: f.trial.step_hz,
                    speed_mps: f.trial.speed_mps,
                    lane_y_m: f.trial.lane_y_m,
                    peak_mps2: comfort.map_or(f64::NAN, |c| c.peak_mps2),
                    mtvv_mps2: comfort.map_or(f64::NAN, |c| c.mtvv_mps2),
                    comfort_class: comfort.map_or("-".into(), |c| c.class.to_string()),
                    en1990_exceeded: comfort.is_some_and(|c| c.en1990_exceeded),
                    coverage: f.coverage,
                    interrupted: f.interrupted,
                });
                report.crossings.push(*c);
            }
            Event::Comfort { .. } => report.comfort_changes += 1,
            Event::Rms { .. } | Event::Decimated { .. } => {}
        }
    }
}

fn progress_bar(len: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

pub fn replay(file: &Path, config: &Path, json: bool, quiet: bool) -> Result<(), CliError> {
    replay_with_report(file, config, json, quiet, None)
}

/// `replay`, and with `report = Some(dir)` also the HTML page in `dir/index.html`.
pub fn replay_with_report(
    file: &Path,
    config: &Path,
    json: bool,
    quiet: bool,
    report_dir: Option<&Path>,
) -> Result<(), CliError> {
    let cfg = Config::load(config)?;
    let file = super::ensure_recording(file)?;
    let progress = !quiet && std::io::stderr().is_terminal();
    let opts = PipelineOptions {
        capture_trials: false,
        ..PipelineOptions::default()
    };
    let report = process_recording(&file, &cfg, opts, progress)?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report).map_err(|e| CliError::Other(e.to_string()))?
        );
    } else {
        print!("{}", render(&report, &cfg));
    }
    if let Some(dir) = report_dir {
        // Written before the damage error below: a damaged file's report
        // is the one a reader most needs.
        let html = crate::report::replay_page(&report, &cfg)
            .map_err(|e| CliError::Other(format!("report: {e}")))?;
        let path = crate::report::write_report(dir, &html)
            .map_err(|e| CliError::Other(format!("report: {e}")))?;
        if !quiet {
            eprintln!("report written to {}", path.display());
        }
    }
    match &report.damage {
        Some(d) => Err(CliError::Data {
            path: file.clone(),
            reason: format!(
                "damaged at byte {}: {} (everything before it was processed)",
                d.byte_offset, d.reason
            ),
        }),
        None => Ok(()),
    }
}

/// The terminal tables.
pub fn render(r: &ReplayReport, cfg: &Config) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let synthetic = r.campaign.as_ref().is_some_and(|c| c.synthetic);
    let _ = writeln!(
        s,
        "{}: {} blocks, {:.1} s{}",
        r.file,
        r.blocks,
        r.duration_s,
        if synthetic {
            " (synthetic recording)"
        } else {
            ""
        }
    );
    if let Some(c) = &r.campaign {
        if !c.description.is_empty() {
            let _ = writeln!(s, "  {}", c.description);
        }
    }
    let limits = &cfg.comfort.class_limits_mps2;
    let _ = writeln!(
        s,
        "comfort: channel {}, classes CL1 < {} <= CL2 < {} <= CL3 < {} <= CL4 m/s^2 (by {}), EN 1990 {} m/s^2\n",
        cfg.sensors.comfort_channel,
        limits.first().unwrap_or(&f64::NAN),
        limits.get(1).unwrap_or(&f64::NAN),
        limits.get(2).unwrap_or(&f64::NAN),
        cfg.comfort.crossing_metric,
        cfg.comfort.en1990_limit_mps2
    );
    if !r.trials.is_empty() {
        let _ = writeln!(
            s,
            "{:<8} {:<8} {:>8} {:>7} {:>9} {:>11} {:>11} {:>6}  note",
            "trial",
            "subject",
            "mass kg",
            "step Hz",
            "speed m/s",
            "peak m/s^2",
            "MTVV m/s^2",
            "class",
        );
        for t in &r.trials {
            let note = if t.interrupted {
                format!("interrupted ({:.0} % covered)", t.coverage * 100.0)
            } else if t.coverage < 0.99 {
                format!("{:.0} % covered", t.coverage * 100.0)
            } else if t.en1990_exceeded {
                "above EN 1990".to_string()
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "{:<8} {:<8} {:>8.1} {:>7.2} {:>9.2} {:>11.3} {:>11.3} {:>6}  {}",
                t.trial,
                t.subject,
                t.mass_kg,
                t.step_hz,
                t.speed_mps,
                t.peak_mps2,
                t.mtvv_mps2,
                t.comfort_class,
                note
            );
        }
        s.push('\n');
    }
    if r.trials.is_empty() || r.channels.len() <= 24 {
        let _ = writeln!(
            s,
            "{:<8} {:>11} {:>11} {:>11}",
            "channel", "RMS m/s^2", "peak m/s^2", "MTVV m/s^2"
        );
        for c in &r.channels {
            let _ = writeln!(
                s,
                "{:<8} {:>11.4} {:>11.4} {:>11.4}",
                c.id, c.rms_mps2, c.peak_mps2, c.mtvv_mps2
            );
        }
        s.push('\n');
    }
    if r.faults.is_empty() && r.damage.is_none() {
        let _ = writeln!(s, "no data faults");
    } else {
        let _ = writeln!(s, "{} data fault(s):", r.faults.len());
        for f in r.faults.iter().take(50) {
            let t = f.t_s.map_or("-".to_string(), |t| format!("{t:.3} s"));
            let _ = writeln!(s, "  {t:>12}  {}", f.description);
        }
        if r.faults.len() > 50 {
            let _ = writeln!(s, "  ... {} more (see --json)", r.faults.len() - 50);
        }
        if let Some(d) = &r.damage {
            let _ = writeln!(s, "  file damaged at byte {}: {}", d.byte_offset, d.reason);
        }
    }
    s
}
