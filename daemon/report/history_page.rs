//! `spanwatch history --report`: the history database's page. Per mode:
//! frequency against time with the baseline's expected frequency, frequency
//! against the structure's temperature with the fitted model, the
//! compensated residual as a control chart with its limits, and damping
//! against time; alerts marked on every time axis; tables of alerts and
//! crossings.

use super::html::{Page, Table};
use super::xy::{chart, Chart, Draw, Series};
use super::ReportError;
use crate::history::{History, ModeEntry};

/// What the page says about where it came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PageInfo {
    pub db: String,
    pub bridge: Option<String>,
    pub command: String,
    pub made_utc: String,
    /// Configured modes, by index ("7.66 Hz").
    pub mode_names: Vec<String>,
}

fn utc(ns: u64) -> String {
    crate::utc::datetime(ns)
}

/// Hours since the first analysis, or days past three days of data.
fn time_axis(h: &History) -> (u64, f64, &'static str) {
    let t0 = h.analyses.first().map_or(0, |a| a.t_ns);
    let t1 = h.analyses.last().map_or(0, |a| a.t_ns);
    if t1.saturating_sub(t0) > 3 * 86_400_000_000_000 {
        (t0, 86_400e9, "days")
    } else {
        (t0, 3_600e9, "h")
    }
}

type Key = (Option<u64>, u64);

fn key(m: &ModeEntry) -> Key {
    // A configured mode keeps its key across track renumbering (restarts).
    (m.mode, if m.mode.is_some() { 0 } else { m.track })
}

pub fn page(h: &History, info: &PageInfo) -> Result<String, ReportError> {
    let title = match &info.bridge {
        Some(b) => format!("Monitoring history: {b}"),
        None => "Monitoring history".to_string(),
    };
    let mut p = Page::new(title);
    p.paragraph(format!(
        "From the history database {} ({} OMA analyses{}; {} environmental readings, {} crossings, {} alerts). Made {} by `{}`.",
        info.db,
        h.analyses.len(),
        match (h.analyses.first(), h.analyses.last()) {
            (Some(a), Some(b)) => format!(" from {} to {}", utc(a.t_ns), utc(b.t_ns)),
            _ => String::new(),
        },
        h.environment.len(),
        h.crossings.len(),
        h.alerts.len(),
        info.made_utc,
        info.command
    ));
    let (t0, unit_ns, unit) = time_axis(h);
    let x = |t: u64| (t as f64 - t0 as f64) / unit_ns;
    let x_desc = format!("time since {} ({unit})", utc(t0));
    let modal_alerts: Vec<(f64, String)> = h
        .alerts
        .iter()
        .filter(|a| a.kind == "modal_shift")
        .map(|a| (x(a.t_ns), "modal_shift".to_string()))
        .collect();
    let mut keys: Vec<Key> = Vec::new();
    for a in &h.analyses {
        for m in &a.modes {
            if !keys.contains(&key(m)) {
                keys.push(key(m));
            }
        }
    }
    keys.sort_by_key(|k| (k.0.unwrap_or(u64::MAX), k.1));
    if keys.is_empty() {
        p.warning("No OMA analyses in this range.");
    }
    for k in keys {
        let name = match k.0 {
            Some(i) => format!(
                "Mode {}{}",
                i + 1,
                info.mode_names
                    .get(i as usize)
                    .map(|n| format!(" (configured {n})"))
                    .unwrap_or_default()
            ),
            None => format!("Track {} (near no configured mode)", k.1),
        };
        let rows: Vec<(u64, &ModeEntry)> = h
            .analyses
            .iter()
            .flat_map(|a| {
                a.modes
                    .iter()
                    .filter(|m| key(m) == k)
                    .map(move |m| (a.t_ns, m))
            })
            .collect();
        let compensated = rows
            .iter()
            .filter(|(_, m)| m.baseline_state.as_deref() == Some("compensated"))
            .count();
        p.heading(name.clone());
        p.paragraph(format!(
            "{} analyses, {} of them compensated by the temperature baseline (the others were its training, or had no temperature).",
            rows.len(),
            compensated
        ));
        let pts = |f: &dyn Fn(&ModeEntry) -> Option<f64>| -> Vec<(f64, f64)> {
            rows.iter()
                .map(|(t, m)| (x(*t), f(m).unwrap_or(f64::NAN)))
                .collect()
        };
        p.figure(
            chart(&Chart {
                title: format!("{name}: frequency"),
                x_desc: x_desc.clone(),
                y_desc: "frequency (Hz)".into(),
                series: vec![
                    Series {
                        label: "identified".into(),
                        points: pts(&|m| Some(m.frequency_hz)),
                        draw: Draw::Markers,
                    },
                    Series {
                        label: "expected at the structure's temperature (baseline)".into(),
                        points: pts(&|m| m.expected_hz),
                        draw: Draw::Line,
                    },
                ],
                hlines: vec![],
                vlines: modal_alerts.clone(),
            })?,
            "Identified frequency at every analysis and, once the baseline is trained, the frequency it expects at the structure's estimated temperature; dashed red lines are modal_shift alerts.",
        );
        let with_t: Vec<&(u64, &ModeEntry)> = rows
            .iter()
            .filter(|(_, m)| m.structure_c.is_some())
            .collect();
        if !with_t.is_empty() {
            let split = |state: &str| -> Vec<(f64, f64)> {
                with_t
                    .iter()
                    .filter(|(_, m)| m.baseline_state.as_deref() == Some(state))
                    .map(|(_, m)| (m.structure_c.unwrap_or(f64::NAN), m.frequency_hz))
                    .collect()
            };
            let mut model: Vec<(f64, f64)> = with_t
                .iter()
                .filter_map(|(_, m)| Some((m.structure_c?, m.expected_hz?)))
                .collect();
            model.sort_by(|a, b| a.0.total_cmp(&b.0));
            p.figure(
                chart(&Chart {
                    title: format!("{name}: frequency against the structure's temperature"),
                    x_desc: "structure temperature, estimated from the air (degC)".into(),
                    y_desc: "frequency (Hz)".into(),
                    series: vec![
                        Series {
                            label: "compensated analyses".into(),
                            points: split("compensated"),
                            draw: Draw::Markers,
                        },
                        Series {
                            label: "model fitted in training".into(),
                            points: model,
                            draw: Draw::Line,
                        },
                        Series {
                            label: "training analyses".into(),
                            points: split("training"),
                            draw: Draw::Markers,
                        },
                        Series {
                            label: "uncompensated analyses".into(),
                            points: split("uncompensated"),
                            draw: Draw::Markers,
                        },
                    ],
                    ..Chart::default()
                })?,
                "An FRP deck softens as it warms: the line is the baseline's model (linear, with a steeper branch below freezing when the training saw frost); points off the line by more than the limits are what modal_shift watches.",
            );
        } else {
            p.note("No structure temperature for this mode (no environmental readings, or the baseline is still training): no temperature figure.");
        }
        let limit = rows.iter().rev().find_map(|(_, m)| m.limit_rel);
        if rows.iter().any(|(_, m)| m.residual_rel.is_some()) {
            let pct = |f: &dyn Fn(&ModeEntry) -> Option<f64>| -> Vec<(f64, f64)> {
                rows.iter()
                    .filter(|(_, m)| m.residual_rel.is_some())
                    .map(|(t, m)| (x(*t), f(m).map_or(f64::NAN, |v| v * 100.0)))
                    .collect()
            };
            p.figure(
                chart(&Chart {
                    title: format!("{name}: compensated residual (control chart)"),
                    x_desc: x_desc.clone(),
                    y_desc: "(f - expected) / expected (%)".into(),
                    series: vec![
                        Series {
                            label: "residual".into(),
                            points: pct(&|m| m.residual_rel),
                            draw: Draw::Markers,
                        },
                        Series {
                            label: "EWMA (the chart's statistic)".into(),
                            points: pct(&|m| m.ewma_rel),
                            draw: Draw::Line,
                        },
                    ],
                    hlines: limit
                        .map(|l| {
                            vec![
                                (l * 100.0, format!("+{:.2} %", l * 100.0)),
                                (-l * 100.0, format!("-{:.2} %", l * 100.0)),
                            ]
                        })
                        .unwrap_or_default(),
                    vlines: modal_alerts.clone(),
                })?,
                "The residual of each analysis against the temperature model, its EWMA and the control limits from the training scatter; an alert needs the EWMA beyond a limit for the configured persistence.",
            );
        }
        p.figure(
            chart(&Chart {
                title: format!("{name}: damping"),
                x_desc: x_desc.clone(),
                y_desc: "damping ratio (%)".into(),
                series: vec![Series {
                    label: "identified".into(),
                    points: pts(&|m| Some(m.damping_ratio * 100.0)),
                    draw: Draw::Markers,
                }],
                hlines: vec![],
                vlines: modal_alerts.clone(),
            })?,
            "Damping ratio at every analysis; OMA damping scatters far more than frequency (tens of per cent between windows).",
        );
    }
    p.heading("Alerts");
    if h.alerts.is_empty() {
        p.paragraph("None in this range.");
    } else {
        let mut t = Table::new(
            "Alerts",
            &["time (UTC)", "kind", "subkind", "channel", "message"],
        );
        for a in &h.alerts {
            t.row(vec![
                utc(a.t_ns),
                a.kind.clone(),
                a.subkind.clone(),
                a.channel.clone().unwrap_or_default(),
                a.message.clone(),
            ]);
        }
        p.table(t);
    }
    p.heading("Crossings");
    if h.crossings.is_empty() {
        p.paragraph("None in this range.");
    } else {
        let mut t = Table::new(
            "Crossings: measured against the HSI model's prediction",
            &[
                "time (UTC)",
                "crossing",
                "source",
                "measured (m/s²)",
                "predicted (m/s²)",
                "ratio",
                "exceeded",
            ],
        );
        let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
        for c in &h.crossings {
            t.row(vec![
                utc(c.t_ns),
                c.crossing.clone(),
                c.source.clone(),
                f(c.measured_mtvv_mps2),
                f(c.predicted_mtvv_mps2),
                f(c.ratio),
                if c.exceeded {
                    "yes".into()
                } else {
                    "no".into()
                },
            ]);
        }
        p.table(t);
    }
    Ok(p.render())
}
