//! `spanwatch history`: what the daemon's history database holds, as tables,
//! JSON or a report page (frequency against time and temperature with the
//! baseline's model, the compensated residual's control chart, damping,
//! alerts and crossings).

use super::CliError;
use crate::config::Config;
use crate::history::{History, HistoryError, Range, Store};
pub use crate::utc::{datetime as utc, parse_time};
use std::path::{Path, PathBuf};

pub struct HistoryArgs<'a> {
    pub db: Option<&'a Path>,
    pub config: &'a Path,
    pub from: Option<&'a str>,
    pub to: Option<&'a str>,
    pub json: bool,
    pub report: Option<&'a Path>,
}

fn open_error(path: &Path, e: HistoryError) -> CliError {
    match e {
        HistoryError::Open { reason, .. } => CliError::NoInput {
            path: path.to_path_buf(),
            reason,
        },
        other => CliError::Data {
            path: path.to_path_buf(),
            reason: other.to_string(),
        },
    }
}

pub fn history(a: &HistoryArgs) -> Result<(), CliError> {
    // The configuration names the database and the modes; with --db alone a
    // missing configuration is no error (the file holds everything shown).
    let cfg = match (Config::load(a.config), a.db) {
        (Ok(c), _) => Some(c),
        (Err(_), Some(_)) => None,
        (Err(e), None) => return Err(e.into()),
    };
    let db: PathBuf = match (a.db, &cfg) {
        (Some(p), _) => p.to_path_buf(),
        (None, Some(c)) => c.history.db.clone(),
        (None, None) => unreachable!("a configuration error returned above"),
    };
    let usage = |flag: &str, e: String| CliError::Usage(format!("{flag}: {e}"));
    let range = Range {
        from_ns: a
            .from
            .map(parse_time)
            .transpose()
            .map_err(|e| usage("--from", e))?,
        to_ns: a
            .to
            .map(parse_time)
            .transpose()
            .map_err(|e| usage("--to", e))?,
    };
    if let (Some(f), Some(t)) = (range.from_ns, range.to_ns) {
        if f > t {
            return Err(CliError::Usage(format!(
                "--from {} is after --to {}",
                utc(f),
                utc(t)
            )));
        }
    }
    let store = Store::open_read_only(&db).map_err(|e| open_error(&db, e))?;
    // Without bounds, the last week of data: a year of 1-minute analyses is
    // 1.7 GB in memory, more than a site's box may have to spare.
    let mut range = range;
    let mut defaulted = None;
    if range.from_ns.is_none() && range.to_ns.is_none() {
        if let Some(latest) = store.latest_ns().map_err(|e| open_error(&db, e))? {
            let from = latest.saturating_sub(DEFAULT_SPAN_NS);
            range.from_ns = Some(from);
            defaulted = Some(from);
        }
    }
    if let Some(from) = defaulted {
        eprintln!(
            "{}: the last 7 days of data (from {}); --from/--to for another range",
            db.display(),
            utc(from)
        );
    }
    let h = store.read(range).map_err(|e| open_error(&db, e))?;
    let baseline = store.baseline().map_err(|e| open_error(&db, e))?;
    let summary = Summary::of(&h);
    if let Some(dir) = a.report {
        let page = crate::report::history_page::page(
            &h,
            &crate::report::history_page::PageInfo {
                db: db.display().to_string(),
                bridge: cfg.as_ref().map(|c| c.bridge.name.clone()),
                command: std::env::args().collect::<Vec<_>>().join(" "),
                made_utc: utc(wall_ns()),
                mode_names: cfg
                    .as_ref()
                    .map(|c| {
                        c.bridge
                            .modes
                            .iter()
                            .map(|m| format!("{:.2} Hz", m.frequency_hz))
                            .collect()
                    })
                    .unwrap_or_default(),
            },
        );
        super::write_page(dir, page, &super::provenance(&[&db], Some(a.config)), false)?;
    }
    if a.json {
        let doc = serde_json::json!({
            "db": db.display().to_string(),
            "from_ns": range.from_ns,
            "to_ns": range.to_ns,
            "summary": summary,
            "baseline": baseline.as_ref().map(|b| serde_json::json!({
                "epoch": b.epoch,
                "saved_ns": b.saved_ns,
                "training_started_ns": b.training_started_ns,
            })),
            "history": h,
        });
        println!("{doc}");
        return Ok(());
    }
    let comfort = cfg.as_ref().map(|c| c.sensors.comfort_channel.as_str());
    print!("{}", text(&db, &h, &summary, baseline.as_ref(), comfort));
    Ok(())
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Per mode (configured index, or track for one near none).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ModeSummary {
    pub mode: Option<u64>,
    pub track: u64,
    pub analyses: usize,
    pub frequency_mean_hz: f64,
    pub frequency_min_hz: f64,
    pub frequency_max_hz: f64,
    pub damping_mean: f64,
    pub last_state: Option<String>,
    pub last_residual_rel: Option<f64>,
    pub last_limit_rel: Option<f64>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub analyses: usize,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    pub modes: Vec<ModeSummary>,
    pub environment_readings: usize,
    pub crossings: usize,
    pub crossings_exceeded: usize,
    pub alerts: usize,
}

impl Summary {
    pub fn of(h: &History) -> Summary {
        let mut modes: Vec<ModeSummary> = Vec::new();
        for a in &h.analyses {
            for m in &a.modes {
                let i = match modes
                    .iter()
                    .position(|s| s.mode == m.mode && (m.mode.is_some() || s.track == m.track))
                {
                    Some(i) => i,
                    None => {
                        modes.push(ModeSummary {
                            mode: m.mode,
                            track: m.track,
                            analyses: 0,
                            frequency_mean_hz: 0.0,
                            frequency_min_hz: f64::INFINITY,
                            frequency_max_hz: f64::NEG_INFINITY,
                            damping_mean: 0.0,
                            last_state: None,
                            last_residual_rel: None,
                            last_limit_rel: None,
                        });
                        modes.len() - 1
                    }
                };
                let s = &mut modes[i];
                s.analyses += 1;
                let n = s.analyses as f64;
                s.frequency_mean_hz += (m.frequency_hz - s.frequency_mean_hz) / n;
                s.damping_mean += (m.damping_ratio - s.damping_mean) / n;
                s.frequency_min_hz = s.frequency_min_hz.min(m.frequency_hz);
                s.frequency_max_hz = s.frequency_max_hz.max(m.frequency_hz);
                s.track = m.track;
                s.last_state = m.baseline_state.clone();
                s.last_residual_rel = m.residual_rel;
                s.last_limit_rel = m.limit_rel;
            }
        }
        modes.sort_by_key(|m| (m.mode.unwrap_or(u64::MAX), m.track));
        Summary {
            analyses: h.analyses.len(),
            first_ns: h.analyses.first().map(|a| a.t_ns),
            last_ns: h.analyses.last().map(|a| a.t_ns),
            modes,
            environment_readings: h.environment.len(),
            crossings: h.crossings.len(),
            crossings_exceeded: h.crossings.iter().filter(|c| c.exceeded).count(),
            alerts: h.alerts.len(),
        }
    }
}

/// The range shown when neither --from nor --to is given: the last week.
const DEFAULT_SPAN_NS: u64 = 7 * 86_400 * 1_000_000_000;

/// Most rows of each list printed; `--json` has them all.
const SHOWN: usize = 20;

fn text(
    db: &Path,
    h: &History,
    s: &Summary,
    baseline: Option<&crate::history::BaselineRow>,
    comfort_channel: Option<&str>,
) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let span = match (s.first_ns, s.last_ns) {
        (Some(a), Some(b)) => format!("from {} to {}", utc(a), utc(b)),
        _ => "none in this range".into(),
    };
    let _ = writeln!(
        o,
        "{}: {} OMA analyses {span}; {} environmental readings, {} crossings ({} exceeded), {} alerts",
        db.display(),
        s.analyses,
        s.environment_readings,
        s.crossings,
        s.crossings_exceeded,
        s.alerts
    );
    match baseline {
        Some(b) => {
            let _ = writeln!(
                o,
                "baseline: epoch {}, training since {}, saved at {}",
                b.epoch,
                b.training_started_ns.map_or("-".into(), utc),
                utc(b.saved_ns)
            );
        }
        None => {
            let _ = writeln!(o, "baseline: none stored");
        }
    }
    // The comfort channel's days (every channel's with --json), else all.
    let days: Vec<_> = h
        .time_in_class
        .iter()
        .filter(|r| comfort_channel.is_none_or(|c| r.channel == c))
        .collect();
    if !days.is_empty() {
        let _ = writeln!(
            o,
            "\ntime in comfort class per day (UTC; hours of data):\n{:<10} {:<8} {:>8} {:>8} {:>8} {:>8}",
            "day", "channel", "CL1", "CL2", "CL3", "CL4"
        );
        for r in days {
            let h = |k: usize| r.seconds[k] / 3600.0;
            let _ = writeln!(
                o,
                "{:<10} {:<8} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                r.day,
                r.channel,
                h(0),
                h(1),
                h(2),
                h(3)
            );
        }
    }
    if !s.modes.is_empty() {
        let _ = writeln!(
            o,
            "\n{:>5} {:>6} {:>9} {:>10} {:>10} {:>8}  {:<14} {:>11} {:>9}",
            "mode",
            "track",
            "analyses",
            "f mean Hz",
            "f min Hz",
            "f max Hz",
            "baseline",
            "residual %",
            "limits %"
        );
        for m in &s.modes {
            let pct = |v: Option<f64>| v.map_or("-".into(), |v| format!("{:+.3}", v * 100.0));
            let _ = writeln!(
                o,
                "{:>5} {:>6} {:>9} {:>10.4} {:>10.4} {:>8.4}  {:<14} {:>11} {:>9}",
                m.mode.map_or("-".into(), |k| k.to_string()),
                m.track,
                m.analyses,
                m.frequency_mean_hz,
                m.frequency_min_hz,
                m.frequency_max_hz,
                m.last_state.as_deref().unwrap_or("-"),
                pct(m.last_residual_rel),
                m.last_limit_rel
                    .map_or("-".into(), |v| format!("+-{:.3}", v * 100.0)),
            );
        }
        let _ = writeln!(
            o,
            "\nlast analyses ({} of {}):",
            s.analyses.min(SHOWN),
            s.analyses
        );
        let _ = writeln!(
            o,
            "{:<21} {:>5} {:>10} {:>8} {:>6} {:>8} {:>10} {:>11}  state",
            "time (UTC)", "mode", "f Hz", "zeta %", "MAC", "T_s degC", "expect Hz", "residual %",
        );
        for a in h.analyses.iter().rev().take(SHOWN).rev() {
            for m in &a.modes {
                let f = |v: Option<f64>, d: usize| v.map_or("-".into(), |v| format!("{v:.d$}"));
                let _ = writeln!(
                    o,
                    "{:<21} {:>5} {:>10.4} {:>8.2} {:>6} {:>8} {:>10} {:>11}  {}{}",
                    utc(a.t_ns),
                    m.mode.map_or(format!("t{}", m.track), |k| k.to_string()),
                    m.frequency_hz,
                    m.damping_ratio * 100.0,
                    f(m.mac_reference, 3),
                    f(m.structure_c, 1),
                    f(m.expected_hz, 4),
                    m.residual_rel
                        .map_or("-".into(), |v| format!("{:+.3}", v * 100.0)),
                    m.baseline_state.as_deref().unwrap_or("-"),
                    if m.alert { "  ALERT" } else { "" }
                );
            }
        }
    }
    if !h.alerts.is_empty() {
        let _ = writeln!(
            o,
            "\nalerts ({} of {}):",
            h.alerts.len().min(SHOWN),
            h.alerts.len()
        );
        for a in h.alerts.iter().rev().take(SHOWN).rev() {
            let _ = writeln!(
                o,
                "  {}  {}/{}: {}",
                utc(a.t_ns),
                a.kind,
                a.subkind,
                a.message
            );
        }
    }
    if !h.crossings.is_empty() {
        let _ = writeln!(
            o,
            "\ncrossings ({} of {}):\n  {:<21} {:<24} {:>13} {:>14} {:>6}",
            h.crossings.len().min(SHOWN),
            h.crossings.len(),
            "time (UTC)",
            "crossing",
            "measured m/s2",
            "predicted m/s2",
            "ratio"
        );
        for c in h.crossings.iter().rev().take(SHOWN).rev() {
            let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
            let _ = writeln!(
                o,
                "  {:<21} {:<24} {:>13} {:>14} {:>6}{}",
                utc(c.t_ns),
                c.crossing,
                f(c.measured_mtvv_mps2),
                f(c.predicted_mtvv_mps2),
                f(c.ratio),
                if c.exceeded { "  exceeded" } else { "" }
            );
        }
    }
    o
}
