//! `spanwatch oma FILE`: SSI-data OMA of a recording's decimated signals,
//! with automated mode selection; the same pipeline decimates as in replay.
//!
//! Before SSI (pure steps of `oma::prep`): the first rows of every gap-free
//! segment are dropped (the anti-alias filter's start-up transient: a DC
//! offset makes it a step response), the raw samples are scanned for
//! clipping and the clipped stretches (widened by the filter's memory) are
//! cut out of every channel, or the clipped channel is left out when its
//! stretches cover more than half the record; channel health (stuck and
//! dead channels, `pipeline::health`) is judged on the same raw samples and
//! its stretches are cut or the channel left out by the same rule; the band
//! is kept inside the decimated data's flat passband. Each of these is
//! stated in the report's `reliability.warnings`.

pub use super::raw_scan::HealthEpisode;
use super::raw_scan::{health_episodes, RawScan, RawScanState};
use super::replay::process_recording_tapped;
use super::CliError;
use crate::config::Config;
use crate::oma::prep::{record_from_segments, ClipRun, Exclusions, TimedSegment};
use crate::oma::{run_oma, OmaResult, Record, Verdict, Warning};
use crate::pipeline::health::HealthKind;
use crate::pipeline::{Event, PipelineOptions};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct OmaReport {
    pub file: String,
    /// The OMA rate: the recording's rate over `decimation`.
    pub sample_rate_hz: f64,
    pub raw_rate_hz: f64,
    pub decimation: usize,
    pub seconds: f64,
    pub segments: usize,
    /// Channels analysed (a clipped channel may be left out).
    pub channels: Vec<String>,
    /// Band analysed (Hz).
    pub band_hz: (f64, f64),
    #[serde(flatten)]
    pub result: OmaResult,
    pub cpu_s: f64,
}

/// A clipped run needs this many equal samples at the channel's extreme.
pub const CLIP_MIN_RUN: usize = 3;
/// The clipped channel is left out instead when its stretches (widened) cover
/// more than this fraction of the record.
pub const CLIP_DROP_FRACTION: f64 = 0.5;

/// The decimated record as the pipeline gives it, with what `oma::prep`
/// needs to clean it.
#[derive(Debug, Clone)]
pub struct DecimatedRecording {
    pub sample_rate_hz: f64,
    pub channels: Vec<String>,
    pub segments: Vec<TimedSegment>,
    /// Raw rate and clipped runs of every channel (raw channel order = `channels`).
    pub raw_rate_hz: f64,
    /// The factor the raw stream was decimated by.
    pub decimation: usize,
    pub clips: Vec<Vec<ClipRun>>,
    /// Stuck and dead stretches of every channel (raw channel order).
    pub health: Vec<Vec<HealthEpisode>>,
    pub faults: u64,
    /// The walking trials' windows (`/campaign/trial`: enter, exit), ns.
    pub trials: Vec<(String, u64, u64)>,
}

/// Forced response kept out around a walking trial, before its entry and
/// after its exit (the daemon's window starts 5 s before a crossing's onset,
/// `service::detect`; the deck still rings for a few seconds after).
pub const FORCED_GUARD_S: f64 = 5.0;

/// Decimated segments of a recording, split at every gap, and the clipped
/// runs of the raw samples.
pub fn decimated_recording(
    file: &Path,
    cfg: &Config,
    progress: bool,
) -> Result<DecimatedRecording, CliError> {
    let mut out: Option<DecimatedRecording> = None;
    let mut faults = 0u64;
    let opts = PipelineOptions {
        emit_decimated: true,
        capture_trials: false,
        // OMA takes the decimated rows only.
        comfort: false,
        ..PipelineOptions::default()
    };
    // The clip scan and channel health read every raw sample once more; on
    // a thread of their own they run beside the decimation instead of on
    // its path (the pipeline's own health stage is off here: same checks,
    // same blocks, other thread).
    let mut decimating = cfg.clone();
    decimating.health.enabled = false;
    let (report, raw) = std::thread::scope(|scope| {
        let mut raw = RawScan::on_thread(scope, cfg);
        let report = process_recording_tapped(
            file,
            &decimating,
            opts,
            progress,
            &mut |e: &Event| match e {
                Event::Decimated {
                    first_t_ns,
                    sample_rate_hz,
                    channels,
                    rows,
                    fresh,
                } => {
                    let r = out.get_or_insert_with(|| DecimatedRecording {
                        sample_rate_hz: *sample_rate_hz,
                        channels: channels.to_vec(),
                        segments: Vec::new(),
                        raw_rate_hz: 0.0,
                        decimation: 1,
                        clips: Vec::new(),
                        health: Vec::new(),
                        faults: 0,
                        trials: Vec::new(),
                    });
                    if *fresh || r.segments.is_empty() {
                        r.segments.push(TimedSegment {
                            first_ns: *first_t_ns,
                            rows: Vec::new(),
                        });
                    }
                    if let Some(seg) = r.segments.last_mut() {
                        seg.rows.extend_from_slice(rows);
                    }
                }
                Event::Fault(_) => faults += 1,
                _ => {}
            },
            &mut |b| raw.push(b),
        )?;
        Ok::<_, CliError>((report, raw.finish()))
    })?;
    let RawScanState {
        scan,
        raw_rate,
        health_faults,
        next_ns,
        ..
    } = raw;
    let mut out = out.ok_or_else(|| CliError::Data {
        path: file.to_path_buf(),
        reason: "no usable accelerations in the recording".into(),
    })?;
    let dt_ns = (1e9 / raw_rate.max(1e-9)).round() as u64;
    out.clips = scan.map(|s| s.finish(dt_ns)).unwrap_or_default();
    out.health = health_episodes(
        &health_faults,
        &out.channels,
        &cfg.health,
        next_ns.unwrap_or(0),
    );
    out.raw_rate_hz = raw_rate;
    out.decimation = cfg.decimation_for(raw_rate);
    out.faults = faults + health_faults.len() as u64;
    out.trials = report
        .trial_messages
        .iter()
        .map(|t| (t.trial.clone(), t.enter_ns, t.exit_ns))
        .collect();
    Ok(out)
}

/// Memory of the anti-alias decimator: twice the time its slowest pole takes
/// to fall to 1 % (`dsp::butterworth::settle_s` of the final stage), so a
/// start-up step or a clipped stretch is below 1e-4 after it; 0 without
/// decimation.
pub fn decimator_memory_s(decimation: usize, fs_out: f64) -> f64 {
    if decimation <= 1 {
        return 0.0;
    }
    let d = crate::dsp::DecimatorDesign::default();
    2.0 * crate::dsp::butterworth::settle_s(d.final_cutoff_fraction * fs_out, d.final_order)
}

/// Top of the decimated data's flat passband: a quarter of the OMA rate
/// behind the anti-alias decimator (flat within 0.003 dB, `dsp::decimate`),
/// 0.45 x the rate without decimation (the sensor's own anti-alias filter).
pub fn passband_top_hz(decimation: usize, fs_out: f64) -> f64 {
    if decimation <= 1 {
        0.45 * fs_out
    } else {
        0.25 * fs_out
    }
}

/// The OMA record of a decimated recording and the warnings of its cleaning.
/// Unless `include_forced`, the walking trials are cut out as the daemon
/// keeps forced response out of its window (`live.oma_ambient_only`): SSI
/// assumes broadband excitation, and a walker's step harmonics are
/// sinusoids it reports as lightly damped modes (the 4th at 7.6 Hz beside
/// mode 1).
pub fn prepared_record(
    d: &DecimatedRecording,
    include_forced: bool,
) -> Result<(Record, Vec<Warning>), CliError> {
    let other = |e: crate::oma::OmaError| CliError::Other(e.to_string());
    let fs = d.sample_rate_hz;
    let memory = decimator_memory_s(d.decimation, fs);
    let mut warnings = Vec::new();
    let total_s: f64 = d
        .segments
        .iter()
        .map(|s| s.rows.len() as f64 / d.channels.len().max(1) as f64 / fs)
        .sum();
    let mut exclude = Exclusions::default();
    let mut drop: Vec<usize> = Vec::new();
    let guard_ns = (memory * 1e9) as u64 + (2e9 / fs) as u64;
    for (c, episodes) in d.health.iter().enumerate() {
        if episodes.is_empty() || c >= d.channels.len() || drop.contains(&c) {
            continue;
        }
        let mut mine = Exclusions::default();
        for e in episodes {
            mine.add(e.first_ns, e.end_ns + guard_ns);
        }
        let cut_s = mine.total_ns() as f64 * 1e-9;
        let kinds = {
            let mut k: Vec<&str> = episodes.iter().map(|e| e.kind.as_str()).collect();
            k.sort_unstable();
            k.dedup();
            k.join(" and ")
        };
        let kind = episodes[0].kind.as_str();
        let held_s: f64 = episodes
            .iter()
            .map(|e| e.end_ns.saturating_sub(e.first_ns) as f64 * 1e-9)
            .sum();
        if cut_or_drop(c, &mine, total_s, d.channels.len(), &mut drop, &mut exclude) {
            warnings.push(Warning::new(
                &format!("{kind}_channel_dropped"),
                format!(
                    "{} {kinds} for {held_s:.1} s ({}) of {total_s:.0} s: left out of OMA",
                    d.channels[c],
                    stretches(episodes.len())
                ),
            ));
        } else {
            warnings.push(Warning::new(
                kind,
                format!(
                    "{} {kinds} for {held_s:.1} s ({}): {cut_s:.2} s around them cut from every channel",
                    d.channels[c],
                    stretches(episodes.len())
                ),
            ));
        }
    }
    for (c, runs) in d.clips.iter().enumerate() {
        if c >= d.channels.len() || drop.contains(&c) {
            continue;
        }
        // A stuck channel sits at its own extreme: those runs are the stuck
        // stretch (said above), not clipping.
        let stuck: Vec<&HealthEpisode> = d
            .health
            .get(c)
            .into_iter()
            .flatten()
            .filter(|e| e.kind == HealthKind::Stuck)
            .collect();
        let runs: Vec<&ClipRun> = runs
            .iter()
            .filter(|r| {
                !stuck
                    .iter()
                    .any(|e| r.first_ns >= e.first_ns && r.end_ns <= e.end_ns)
            })
            .collect();
        if runs.is_empty() {
            continue;
        }
        let mut mine = Exclusions::default();
        for r in &runs {
            mine.add(
                r.first_ns.saturating_sub((1e9 / fs) as u64),
                r.end_ns + guard_ns,
            );
        }
        let cut_s = mine.total_ns() as f64 * 1e-9;
        let samples: usize = runs.iter().map(|r| r.samples).sum();
        let level = runs.iter().map(|r| r.value.abs()).fold(0.0f32, f32::max);
        if cut_or_drop(c, &mine, total_s, d.channels.len(), &mut drop, &mut exclude) {
            warnings.push(Warning::new(
                "clipped_channel_dropped",
                format!(
                    "{} clipped at {level:.4} m/s^2 ({} runs, {samples} samples) over more than half the record: left out of OMA",
                    d.channels[c],
                    runs.len()
                ),
            ));
        } else {
            warnings.push(Warning::new(
                "clipped",
                format!(
                    "{} clipped at {level:.4} m/s^2 ({} runs, {samples} samples at {:.1} Hz): {cut_s:.2} s around them cut from every channel",
                    d.channels[c],
                    runs.len(),
                    d.raw_rate_hz
                ),
            ));
        }
    }
    if !include_forced && !d.trials.is_empty() {
        let guard = (FORCED_GUARD_S * 1e9) as u64;
        let mut forced = Exclusions::default();
        for &(_, enter, exit) in &d.trials {
            forced.add(enter.saturating_sub(guard), exit.saturating_add(guard));
        }
        let cut_s = forced.total_ns() as f64 * 1e-9;
        for &(a, b) in &forced.merged() {
            exclude.add(a, b);
        }
        warnings.push(Warning::new(
            "forced_response_excluded",
            format!(
                "{} walking trial(s) left out ({cut_s:.0} s with {FORCED_GUARD_S} s either side, of {total_s:.0} s): \
                 forced response is not ambient (--include-forced keeps it)",
                d.trials.len()
            ),
        ));
    }
    let mut rec = record_from_segments(fs, d.channels.clone(), &d.segments, memory, &exclude)
        .map_err(other)?;
    drop.sort_unstable();
    for &c in drop.iter().rev() {
        if let Some(r) = rec.without_channel(c) {
            rec = r;
        }
    }
    Ok((rec, warnings))
}

/// Channel `c`'s bad stretches `mine` (of `n_channels`, a record of
/// `total_s`): the channel is left out (`drop`, true) when they cover more
/// than [`CLIP_DROP_FRACTION`] of the record and another channel remains,
/// else they are cut from every channel (`exclude`, false).
fn cut_or_drop(
    c: usize,
    mine: &Exclusions,
    total_s: f64,
    n_channels: usize,
    drop: &mut Vec<usize>,
    exclude: &mut Exclusions,
) -> bool {
    let cut_s = mine.total_ns() as f64 * 1e-9;
    if cut_s > CLIP_DROP_FRACTION * total_s && n_channels - drop.len() > 1 {
        drop.push(c);
        return true;
    }
    for &(a, b) in &mine.merged() {
        exclude.add(a, b);
    }
    false
}

fn stretches(n: usize) -> String {
    if n == 1 {
        "1 stretch".into()
    } else {
        format!("{n} stretches")
    }
}

/// Decimated segments of a recording, split at every gap (no cleaning).
pub fn decimated_record(
    file: &Path,
    cfg: &Config,
    progress: bool,
) -> Result<(Record, u64), CliError> {
    let d = decimated_recording(file, cfg, progress)?;
    let rec = record_from_segments(
        d.sample_rate_hz,
        d.channels.clone(),
        &d.segments,
        0.0,
        &Exclusions::default(),
    )
    .map_err(|e| CliError::Other(e.to_string()))?;
    Ok((rec, d.faults))
}

pub fn run(file: &Path, cfg: &Config, progress: bool) -> Result<OmaReport, CliError> {
    let d = decimated_recording(file, cfg, progress)?;
    let (record, warnings) = prepared_record(&d, false)?;
    analyse(file, &record, cfg, &d, warnings)
}

/// Parses `LO-HI` (Hz) for `--band`.
pub fn parse_band(s: &str) -> Result<(f64, f64), CliError> {
    let bad = || CliError::Usage(format!("--band {s}: expected LO-HI in Hz, e.g. 8-55"));
    let (a, b) = s.split_once('-').ok_or_else(bad)?;
    let (lo, hi): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo) {
        return Err(bad());
    }
    Ok((lo, hi))
}

fn analyse(
    file: &Path,
    record: &Record,
    cfg: &Config,
    d: &DecimatedRecording,
    mut warnings: Vec<Warning>,
) -> Result<OmaReport, CliError> {
    let started = cpu_time_s();
    let mut analysis = cfg.oma.analysis();
    let top = passband_top_hz(d.decimation, record.sample_rate_hz());
    if analysis.ssi.freq_max_hz > top {
        warnings.push(Warning::new(
            "band_clamped",
            format!(
                "band top {} Hz is above the flat passband of the {:.2} Hz OMA data: {top:.2} Hz used",
                analysis.ssi.freq_max_hz,
                record.sample_rate_hz()
            ),
        ));
        analysis.ssi.freq_max_hz = top;
        if analysis.ssi.freq_min_hz >= top {
            analysis.ssi.freq_min_hz = 0.0;
        }
    }
    let mut result = run_oma(record, &analysis).map_err(|e| CliError::Data {
        path: file.to_path_buf(),
        reason: format!("OMA: {e}"),
    })?;
    if !warnings.is_empty() && result.reliability.verdict == Verdict::Ok {
        result.reliability.verdict = Verdict::Limited;
    }
    warnings.append(&mut result.reliability.warnings);
    result.reliability.warnings = warnings;
    Ok(OmaReport {
        file: file.display().to_string(),
        sample_rate_hz: record.sample_rate_hz(),
        raw_rate_hz: d.raw_rate_hz,
        decimation: d.decimation,
        seconds: record.n_samples() as f64 / record.sample_rate_hz(),
        segments: record.n_segments(),
        channels: record.channels().to_vec(),
        band_hz: (analysis.ssi.freq_min_hz, analysis.ssi.freq_max_hz),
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

/// What `spanwatch oma` was asked.
pub struct OmaArgs<'a> {
    pub file: &'a Path,
    pub config: &'a Path,
    pub json: bool,
    pub quiet: bool,
    pub svg: Option<&'a Path>,
    pub report: Option<&'a Path>,
    pub band: Option<&'a str>,
    /// Keep the walking trials (forced response) in the analysis.
    pub include_forced: bool,
}

pub fn oma(a: &OmaArgs) -> Result<(), CliError> {
    use std::io::IsTerminal;
    let OmaArgs {
        file,
        config,
        json,
        quiet,
        svg,
        report,
        band,
        include_forced,
    } = *a;
    let mut cfg = Config::load(config)?;
    if let Some(b) = band {
        let (lo, hi) = parse_band(b)?;
        cfg.oma.ssi.freq_min_hz = lo;
        cfg.oma.ssi.freq_max_hz = hi;
    }
    let file = super::ensure_recording(file)?;
    let cfg = super::fitted_config(cfg, &file, None)?;
    let d = decimated_recording(&file, &cfg, !quiet && std::io::stderr().is_terminal())?;
    let (record, warnings) = prepared_record(&d, include_forced)?;
    let r = analyse(&file, &record, &cfg, &d, warnings)?;
    if svg.is_some() || report.is_some() {
        let psd = mean_psd(&record);
        if let Some(path) = svg {
            let text = crate::report::plot::stabilization(
                &r.result.stabilization,
                psd.as_ref(),
                &r.result.modes,
            )
            .map_err(|e| CliError::Other(format!("{}: {e}", path.display())))?;
            std::fs::write(path, text)
                .map_err(|e| CliError::CantCreate(format!("{}: {e}", path.display())))?;
        }
        if let Some(dir) = report {
            let sensors = super::identify::recording_sensors(&file, &cfg)?;
            super::write_page(
                dir,
                crate::report::pages::oma_page(
                    &r.result,
                    psd.as_ref(),
                    &sensors,
                    &[],
                    Some(&cfg.structural_model()),
                ),
                &super::provenance(&[&file], Some(config)),
                false,
            )?;
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| CliError::Other(e.to_string()))?
        );
        return Ok(());
    }
    print!("{}", render(&r));
    Ok(())
}

/// A rate with at most two decimals, trailing zeros dropped (228.57, 80).
fn hz(f: f64) -> String {
    let s = format!("{f:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The table `spanwatch oma` prints.
pub fn render(r: &OmaReport) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let settings = match &r.result.settings {
        Some(s) => format!(
            "SSI-data i = {}{}, orders {}..{}{}; also checked with {}",
            s.block_rows,
            if s.derived_block_rows {
                " (derived)"
            } else {
                ""
            },
            s.min_order,
            s.max_order,
            if s.derived_max_order {
                " (derived)"
            } else {
                ""
            },
            if r.result.cross_check_settings.is_empty() {
                "no other setting".to_string()
            } else {
                r.result
                    .cross_check_settings
                    .iter()
                    .map(|v| format!("i = {} / orders ..{}", v.block_rows, v.max_order))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        ),
        None => "no SSI".to_string(),
    };
    let _ = writeln!(
        o,
        "{}: {:.1} s at {} Hz ({} Hz / {}) in {} segment(s), {} channel(s), band {}-{} Hz; {settings}; {} stable poles; {:.2} s CPU",
        r.file,
        r.seconds,
        hz(r.sample_rate_hz),
        hz(r.raw_rate_hz),
        r.decimation,
        r.segments,
        r.channels.len(),
        r.band_hz.0,
        r.band_hz.1,
        r.result.stabilization.n_stable(),
        r.cpu_s
    );
    let _ = writeln!(
        o,
        "{:>4} {:>10} {:>9} {:>11} {:>10} {:>6} {:>5} {:>7} {:>8} {:>10}  largest shape components",
        "mode",
        "f Hz",
        "+- Hz",
        "damping %",
        "+- %",
        "poles",
        "MPC",
        "cycles",
        "settings",
        "decay z %"
    );
    for (k, m) in r.result.modes.iter().enumerate() {
        let mut comps: Vec<(&String, f64)> = m.shape.0.iter().map(|(c, v)| (c, *v)).collect();
        comps.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()));
        let top: Vec<String> = comps
            .iter()
            .take(4)
            .map(|(c, v)| format!("{c} {v:+.2}"))
            .collect();
        let rel = m.reliability.as_ref();
        let _ = writeln!(
            o,
            "{:>4} {:>10.3} {:>9.3} {:>11.2} {:>10.2} {:>6} {:>5.2} {:>7} {:>8} {:>10}  {}",
            k + 1,
            m.frequency_hz,
            m.frequency_std_hz,
            m.damping_ratio * 100.0,
            m.damping_std * 100.0,
            m.n_poles,
            m.mpc,
            rel.map_or("-".into(), |r| format!("{:.0}", r.cycles)),
            rel.map_or("-".into(), |r| format!(
                "{}/{}",
                r.settings_found, r.settings_tried
            )),
            rel.and_then(|r| r.free_decay.as_ref())
                .map_or("-".into(), |d| format!("{:.2}", 100.0 * d.damping_ratio)),
            top.join(", ")
        );
        for w in rel.map(|r| r.warnings.as_slice()).unwrap_or(&[]) {
            let _ = writeln!(o, "       warning ({}): {}", w.code, w.message);
        }
    }
    if r.result.modes.is_empty() {
        let _ = writeln!(o, "   (no mode reported)");
    }
    let rel = &r.result.reliability;
    let verdict = match rel.verdict {
        Verdict::Ok => "ok",
        Verdict::Limited => "limited",
        Verdict::Insufficient => "insufficient: the record cannot carry an identification",
    };
    let _ = writeln!(o, "record: {verdict}");
    for w in &rel.warnings {
        let _ = writeln!(o, "  warning ({}): {}", w.code, w.message);
    }
    for x in &r.result.rejected {
        let _ = writeln!(
            o,
            "  not reported: {:.3} Hz, {:.2} % ({}): {}",
            x.frequency_hz,
            100.0 * x.damping_ratio,
            x.code,
            x.message
        );
    }
    o
}
