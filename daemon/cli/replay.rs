//! `spanwatch replay FILE`: the pipeline over a recording as fast as it can
//! go, then a table per walking trial (or per channel for ambient data).

use super::CliError;
use crate::campaign::CampaignInfo;
use crate::config::Config;
use crate::dsp::{WelchConfig, WelchPsd};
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
    /// The `/campaign/trial` messages read (the walking trials' windows).
    #[serde(skip)]
    pub trial_messages: Vec<crate::campaign::Trial>,
    pub campaign: Option<CampaignInfo>,
    pub blocks: u64,
    /// The channel of the comfort verdicts (configured, asked for with
    /// `--channel`, or chosen for a recording without it).
    pub comfort_channel: String,
    /// Blocks read but not processed: their stream could not be (see the
    /// `unusable_stream` fault).
    pub skipped_blocks: u64,
    /// Samples that reached the signal chain; 0 = no usable data at all.
    pub used_samples: u64,
    pub duration_s: f64,
    pub trials: Vec<TrialRow>,
    pub channels: Vec<ChannelStats>,
    /// Data time in each comfort class per UTC day and channel (the
    /// running RMS after the warm-up, each step in the class it ended in).
    pub time_in_class: Vec<crate::comfort::ClassDayRow>,
    pub comfort_changes: u64,
    pub faults: Vec<FaultRow>,
    /// Set when the file is damaged: what was read before it was used.
    pub damage: Option<DamageRow>,
    /// Each environmental sensor of `/environment`: readings, temperature
    /// range, the latest reading (empty without the topic).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub environment: Vec<crate::pipeline::environment::SensorState>,
    #[serde(skip)]
    pub crossings: Vec<CrossingResult>,
    /// First sample of the recording (ns), the origin of every time above.
    #[serde(skip)]
    pub start_ns: Option<u64>,
    /// For the HTML report only: the comfort channel's running RMS over the
    /// whole recording, (s from `start_ns`, m/s^2).
    #[serde(skip)]
    pub comfort_rms: Vec<(f64, f64)>,
    /// For the HTML report only: PSD of the decimated signals, averaged over
    /// the channels.
    #[serde(skip)]
    pub psd: Option<WelchPsd>,
    /// For the HTML report only: the modes the daemon tracked, from a daemon
    /// recording's `/spanwatch/modes` messages (empty for other recordings).
    #[serde(skip)]
    pub tracks: Vec<crate::oma::Track>,
}

/// One `/spanwatch/modes` message (as `service::run` writes it).
#[derive(serde::Deserialize)]
struct ModesMessage {
    modes: Vec<ModesRow>,
}

#[derive(serde::Deserialize)]
struct ModesRow {
    track: u64,
    frequency_hz: f64,
    damping_ratio: f64,
    time_ns: u64,
}

/// Appends a `/spanwatch/modes` message's points to their tracks; a message
/// repeats a track's latest point until the next analysis sees it again, so
/// only points newer than the track's last are kept. Returns false for a
/// message that does not parse.
fn add_modes(tracks: &mut Vec<crate::oma::Track>, data: &[u8]) -> bool {
    let Ok(m) = serde_json::from_slice::<ModesMessage>(data) else {
        return false;
    };
    for row in m.modes {
        let i = match tracks.iter().position(|t| t.id == row.track) {
            Some(i) => i,
            None => {
                tracks.push(crate::oma::Track {
                    id: row.track,
                    shape: crate::oma::Shape(Vec::new()),
                    history: Default::default(),
                });
                tracks.len() - 1
            }
        };
        let t = &mut tracks[i];
        if t.latest().is_none_or(|p| row.time_ns > p.time_ns) {
            t.history.push_back(crate::oma::TrackPoint {
                time_ns: row.time_ns,
                frequency_hz: row.frequency_hz,
                damping_ratio: row.damping_ratio,
                frequency_std_hz: f64::NAN,
                damping_std: f64::NAN,
                mac_to_previous: None,
            });
        }
    }
    true
}

/// Welch PSD averaged over channels, fed block by block: each channel's
/// samples since the last gap are cut into Hann segments with 50 % overlap
/// as they arrive, so memory stays one segment per channel however long
/// the recording (the same estimate as `dsp::welch` on each gap-free run).
struct StreamingPsd {
    welch: crate::dsp::Welch,
    segment: usize,
    buffers: Vec<Vec<f64>>,
    sum: Vec<f64>,
    freqs: Vec<f64>,
    count: usize,
}

impl StreamingPsd {
    fn new(segment: usize, sample_rate_hz: f64) -> Option<StreamingPsd> {
        let welch = crate::dsp::Welch::new(&WelchConfig::new(segment), sample_rate_hz).ok()?;
        Some(StreamingPsd {
            welch,
            segment,
            buffers: Vec::new(),
            sum: Vec::new(),
            freqs: Vec::new(),
            count: 0,
        })
    }

    /// Interleaved rows of `n` channels; `fresh` = not contiguous with the
    /// previous rows.
    fn push(&mut self, rows: &[f64], n: usize, fresh: bool) {
        if n == 0 {
            return;
        }
        if fresh || self.buffers.len() != n {
            self.buffers = vec![Vec::with_capacity(self.segment); n];
        }
        for row in rows.chunks_exact(n) {
            for (b, &x) in self.buffers.iter_mut().zip(row) {
                b.push(x);
                if b.len() == self.segment {
                    if let Ok(p) = self.welch.psd(b) {
                        if self.sum.is_empty() {
                            self.sum = vec![0.0; p.values.len()];
                            self.freqs = p.freqs;
                        }
                        self.sum
                            .iter_mut()
                            .zip(&p.values)
                            .for_each(|(a, v)| *a += v);
                        self.count += 1;
                    }
                    b.drain(..self.segment / 2);
                }
            }
        }
    }

    fn finish(self) -> Option<WelchPsd> {
        (self.count > 0).then(|| WelchPsd {
            values: self.sum.iter().map(|v| v / self.count as f64).collect(),
            freqs: self.freqs,
            n_segments: self.count,
        })
    }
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

impl FaultRow {
    /// A recovery (a channel healthy again) ends a fault; it is listed but
    /// not counted as one.
    pub fn counts(&self) -> bool {
        !matches!(&self.detail, FaultDetail::Stream(f) if f.is_recovery())
    }
}

impl ReplayReport {
    /// Data faults found (recoveries not counted).
    pub fn fault_count(&self) -> usize {
        self.faults.iter().filter(|f| f.counts()).count()
    }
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
    process_recording_tapped(path, cfg, opts, progress, tap, &mut |_| {})
}

/// [`process_recording_with`], also handing every raw `/accel` block the
/// pipeline processed (well formed, of a usable stream) to `blocks` once it
/// has seen it (OMA scans the raw samples for clipping and channel health
/// this way, on a thread of its own: the block is given, not lent).
pub fn process_recording_tapped(
    path: &Path,
    cfg: &Config,
    opts: PipelineOptions,
    progress: bool,
    tap: &mut dyn FnMut(&Event),
    blocks: &mut dyn FnMut(crate::block::AccelBlock),
) -> Result<ReplayReport, CliError> {
    let reader = Reader::open(path).map_err(|e| CliError::NoInput {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let bar = progress.then(|| progress_bar(file_len));
    let mut report = ReplayReport {
        file: path.display().to_string(),
        trial_messages: Vec::new(),
        campaign: reader.campaign(),
        blocks: 0,
        comfort_channel: cfg.sensors.comfort_channel.clone(),
        skipped_blocks: 0,
        used_samples: 0,
        duration_s: 0.0,
        trials: Vec::new(),
        channels: Vec::new(),
        time_in_class: Vec::new(),
        comfort_changes: 0,
        faults: Vec::new(),
        damage: None,
        environment: Vec::new(),
        crossings: Vec::new(),
        start_ns: None,
        comfort_rms: Vec::new(),
        psd: None,
        tracks: Vec::new(),
    };
    let mut pipeline = Pipeline::new(cfg, opts);
    let mut events = Vec::new();
    let mut first_ns: Option<u64> = None;
    let mut last_end_ns = 0u64;
    // Decoding on a second core when there is one (`ReadAhead`).
    for (item, byte_offset_after) in crate::record::reader::ReadAhead::new(reader) {
        match item {
            Item::Accel(b) => {
                first_ns.get_or_insert(b.first_sample_ns);
                last_end_ns = last_end_ns.max(b.end_ns());
                report.blocks += 1;
                if pipeline.push(&b, &mut events) {
                    blocks(b);
                }
            }
            Item::Trial(t) => {
                report.trial_messages.push(t.clone());
                pipeline.trial(t)
            }
            Item::Environment(r) => pipeline.environment_reading(r, &mut events),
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
            Item::Other {
                topic,
                data,
                log_time,
                ..
            } if &*topic == "/spanwatch/modes" => {
                if !add_modes(&mut report.tracks, &data) {
                    report.faults.push(FaultRow {
                        t_s: first_ns.map(|f| (log_time as f64 - f as f64) * 1e-9),
                        description: "a /spanwatch/modes message that is not the daemon's JSON"
                            .into(),
                        detail: FaultDetail::Message {
                            kind: "bad_message",
                            byte_offset: byte_offset_after,
                            topic: topic.to_string(),
                        },
                    });
                }
            }
            Item::Metadata { .. } | Item::Other { .. } => {}
        }
        drain(&mut events, &mut report, first_ns, tap);
        if let Some(bar) = &bar {
            bar.set_position(byte_offset_after);
        }
    }
    report.channels = pipeline.finish(&mut events);
    report.time_in_class = pipeline.take_class_days().rows();
    report.skipped_blocks = pipeline.skipped_blocks();
    report.used_samples = pipeline.used_samples();
    report.environment = pipeline.environment().sensors().values().cloned().collect();
    drain(&mut events, &mut report, first_ns, tap);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    report.start_ns = first_ns;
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
    replay_with_report(file, config, json, quiet, None, None)
}

/// `replay`, and with `report = Some(dir)` also the HTML page in
/// `dir/index.html`; `channel` the comfort channel asked for.
pub fn replay_with_report(
    file: &Path,
    config: &Path,
    json: bool,
    quiet: bool,
    report_dir: Option<&Path>,
    channel: Option<&str>,
) -> Result<(), CliError> {
    let cfg = Config::load(config)?;
    let file = super::ensure_recording(file)?;
    let cfg = super::fitted_config(cfg, &file, channel)?;
    let progress = !quiet && std::io::stderr().is_terminal();
    let opts = PipelineOptions {
        capture_trials: false,
        // The report's spectrum needs the decimated signals.
        emit_decimated: report_dir.is_some(),
        ..PipelineOptions::default()
    };
    let mut rms: Vec<(u64, f64)> = Vec::new();
    let mut psd: Option<StreamingPsd> = None;
    let mut comfort_col: Option<usize> = None;
    let comfort_id = cfg.sensors.comfort_channel.clone();
    let mut tap = |e: &Event| match e {
        Event::Decimated {
            sample_rate_hz,
            channels,
            rows,
            fresh,
            ..
        } => {
            comfort_col = channels.iter().position(|c| *c == comfort_id);
            // 1024 samples: 12.8 s at the default 80 Hz, 0.08 Hz bins.
            if psd.is_none() {
                psd = StreamingPsd::new(1024, *sample_rate_hz);
            }
            if let Some(p) = psd.as_mut() {
                p.push(rows, channels.len(), *fresh);
            }
        }
        Event::Rms {
            t_ns, rms: values, ..
        } => {
            if let Some(v) = comfort_col.and_then(|c| values.get(c)) {
                rms.push((*t_ns, *v));
            }
        }
        _ => {}
    };
    let mut report = if report_dir.is_some() {
        process_recording_with(&file, &cfg, opts, progress, &mut tap)?
    } else {
        process_recording(&file, &cfg, opts, progress)?
    };
    if let Some(t0) = report.start_ns {
        report.comfort_rms = rms
            .iter()
            .map(|(t, v)| ((*t as f64 - t0 as f64) * 1e-9, *v))
            .collect();
    }
    report.psd = psd.and_then(StreamingPsd::finish);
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
        super::write_page(
            dir,
            crate::report::replay_page(&report, &cfg),
            &super::provenance(&[&file], Some(config)),
            quiet,
        )?;
    }
    outcome(&report, &file)
}

/// The exit status of a replay whose output is written: damage or no usable
/// data at all (65), data faults in complete output (3), or clean (0).
fn outcome(report: &ReplayReport, file: &Path) -> Result<(), CliError> {
    if let Some(d) = &report.damage {
        return Err(CliError::Data {
            path: file.to_path_buf(),
            reason: format!(
                "damaged at byte {}: {} (everything before it was processed)",
                d.byte_offset, d.reason
            ),
        });
    }
    if report.used_samples == 0 {
        return Err(CliError::Data {
            path: file.to_path_buf(),
            reason: format!(
                "no usable data: {} block(s) read, {} skipped, none processed{}",
                report.blocks,
                report.skipped_blocks,
                if report.faults.is_empty() {
                    String::new()
                } else {
                    " (see the faults above)".to_string()
                }
            ),
        });
    }
    match report.fault_count() {
        0 => Ok(()),
        n => Err(CliError::DataFaults {
            path: file.to_path_buf(),
            count: n,
        }),
    }
}

/// The terminal tables.
pub fn render(r: &ReplayReport, cfg: &Config) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let synthetic = r.campaign.as_ref().is_some_and(|c| c.synthetic);
    let _ = writeln!(
        s,
        "{}: {} blocks{}, {:.1} s{}",
        r.file,
        r.blocks,
        if r.skipped_blocks > 0 {
            format!(
                " ({} skipped: stream not processed, see the faults)",
                r.skipped_blocks
            )
        } else {
            String::new()
        },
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
        let weighted = r.channels.iter().any(|c| c.weighted.is_some());
        let _ = write!(
            s,
            "{:<8} {:>11} {:>11} {:>11}",
            "channel", "RMS m/s^2", "peak m/s^2", "MTVV m/s^2"
        );
        if weighted {
            let _ = write!(
                s,
                " {:>4} {:>11} {:>11} {:>9}",
                "w", "w RMS", "w MTVV", "VDV"
            );
        }
        s.push('\n');
        for c in &r.channels {
            let _ = write!(
                s,
                "{:<8} {:>11.4} {:>11.4} {:>11.4}",
                c.id, c.rms_mps2, c.peak_mps2, c.mtvv_mps2
            );
            if let Some(w) = &c.weighted {
                let _ = write!(
                    s,
                    " {:>4} {:>11.4} {:>11.4} {:>9.4}",
                    w.weighting.name(),
                    w.rms_mps2,
                    w.mtvv_mps2,
                    w.vdv
                );
            }
            s.push('\n');
        }
        if weighted {
            s.push_str("(w: frequency-weighted, [processing] weighting; VDV in m/s^1.75; the comfort classes use the band-passed RMS)\n");
        }
        s.push('\n');
    }
    for d in r
        .time_in_class
        .iter()
        .filter(|d| d.channel == r.comfort_channel)
    {
        let _ = writeln!(
            s,
            "time in class on {} ({}): CL1 {:.1} s, CL2 {:.1} s, CL3 {:.1} s, CL4 {:.1} s",
            d.day, d.channel, d.seconds[0], d.seconds[1], d.seconds[2], d.seconds[3]
        );
    }
    for e in &r.environment {
        let _ = writeln!(
            s,
            "environment {}: {} reading(s), {:.1}..{:.1} degC, last {:.1} degC{}",
            e.latest.sensor,
            e.readings,
            e.min_temperature_c,
            e.max_temperature_c,
            e.latest.temperature_c,
            if e.stale { " (stale at the end)" } else { "" }
        );
    }
    if !r.environment.is_empty() {
        s.push('\n');
    }
    if r.used_samples == 0 {
        let _ = writeln!(
            s,
            "no usable data: {} block(s) read, none processed",
            r.blocks
        );
    }
    if r.faults.is_empty() && r.damage.is_none() {
        let _ = writeln!(s, "no data faults");
    } else {
        let recoveries = r.faults.len() - r.fault_count();
        let _ = writeln!(
            s,
            "{} data fault(s){}:",
            r.fault_count(),
            if recoveries > 0 {
                format!(", {recoveries} recovery(ies)")
            } else {
                String::new()
            }
        );
        for f in r.faults.iter().take(50) {
            let t = f.t_s.map_or("-".to_string(), |t| format!("{t:.3} s"));
            let _ = writeln!(s, "  {t:>12}  {}", f.description);
        }
        if r.faults.len() > 50 {
            let _ = writeln!(s, "  ... {} more rows (see --json)", r.faults.len() - 50);
        }
        if let Some(d) = &r.damage {
            let _ = writeln!(s, "  file damaged at byte {}: {}", d.byte_offset, d.reason);
        }
    }
    s
}

#[cfg(test)]
mod tests {

    #[test]
    fn modes_messages_become_tracks_without_repeated_points() {
        let msg = |t: u64, rows: &[(u64, f64, u64)]| {
            let modes: Vec<_> = rows
                .iter()
                .map(|&(track, f, time_ns)| {
                    serde_json::json!({"track": track, "frequency_hz": f, "damping_ratio": 0.014,
                        "first_frequency_hz": 7.66, "reference_frequency_hz": 7.66,
                        "reference": "config", "time_ns": time_ns})
                })
                .collect();
            serde_json::to_vec(&serde_json::json!({"t_ns": t, "modes": modes})).unwrap()
        };
        let mut tracks = Vec::new();
        assert!(add_modes(&mut tracks, &msg(60, &[(0, 7.66, 60)])));
        // Track 0 not seen at 120: its row repeats the 60 s point.
        assert!(add_modes(
            &mut tracks,
            &msg(120, &[(0, 7.66, 60), (1, 10.96, 120)])
        ));
        assert!(add_modes(
            &mut tracks,
            &msg(180, &[(0, 7.60, 180), (1, 10.95, 180)])
        ));
        assert_eq!(tracks.len(), 2);
        let f: Vec<Vec<f64>> = tracks
            .iter()
            .map(|t| t.history.iter().map(|p| p.frequency_hz).collect())
            .collect();
        assert_eq!(f, vec![vec![7.66, 7.60], vec![10.96, 10.95]]);
        assert!(!add_modes(&mut tracks, b"{\"modes\": 3}"));
        assert!(!add_modes(&mut tracks, b"not json"));
        assert_eq!(tracks[0].history.len(), 2);
    }

    use super::*;

    #[test]
    fn streaming_psd_is_welch_of_each_gap_free_run_averaged_over_channels() {
        let fs = 80.0;
        let sig = |f: f64, a: f64, n: usize| -> Vec<f64> {
            (0..n)
                .map(|k| a * (2.0 * std::f64::consts::PI * f * k as f64 / fs).sin())
                .collect()
        };
        // Two channels, 3000 contiguous samples fed in uneven blocks.
        let (x, y) = (sig(7.6, 1.0, 3000), sig(3.8, 0.5, 3000));
        let rows: Vec<f64> = x.iter().zip(&y).flat_map(|(a, b)| [*a, *b]).collect();
        let mut s = StreamingPsd::new(256, fs).unwrap();
        let mut k = 0;
        for (i, len) in [37usize, 500, 1, 1200, 262].iter().cycle().enumerate() {
            if k >= 3000 {
                break;
            }
            let end = (k + len).min(3000);
            s.push(&rows[2 * k..2 * end], 2, i == 0);
            k = end;
        }
        let got = s.finish().unwrap();
        let cfg = WelchConfig::new(256);
        let (px, py) = (
            crate::dsp::welch(&x, fs, &cfg).unwrap(),
            crate::dsp::welch(&y, fs, &cfg).unwrap(),
        );
        assert_eq!(got.n_segments, px.n_segments + py.n_segments);
        for i in 0..got.values.len() {
            let want = 0.5 * (px.values[i] + py.values[i]);
            assert!((got.values[i] - want).abs() <= 1e-12 * want.abs().max(1e-9));
        }
        // A gap restarts the segments: nothing spans it.
        let mut g = StreamingPsd::new(256, fs).unwrap();
        g.push(&x[..200], 1, true);
        g.push(&x[200..400], 1, true);
        assert!(g.finish().is_none(), "no 256 contiguous samples");
    }
}
