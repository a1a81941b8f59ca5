//! `/metrics` in the Prometheus text exposition format (version 0.0.4).

use super::state::{Counters, Shared, LATENCY_BUCKETS_S};

/// Every fault kind the daemon reports (`service::run::fault_kind`, the
/// sources' own, the stages'): their series exist from the start at 0, so
/// that `increase()` in a rule sees the first fault.
pub const FAULT_KINDS: &[&str] = &[
    "bad_block",
    "bad_input",
    "bad_message",
    "can",
    "clipped",
    "damaged_input",
    "dead",
    "environment_stale",
    "gap",
    "history",
    "layout_change",
    "nan",
    "no_usable_data",
    "prediction",
    "recording",
    "stuck",
    "time_backwards",
    "unusable_stream",
];

/// The kinds of alert (`state::Alert::kind`), each with a series from the
/// start (`channel=""`; comfort alerts also one per channel).
pub const ALERT_KINDS: &[&str] = &["comfort", "fault", "modal_shift", "prediction_exceeded"];
use std::fmt::Write;

/// Label values escaped as the format requires (backslash, quote, newline).
fn esc(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

fn head(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

fn num(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "+Inf".into()
        } else {
            "-Inf".into()
        }
    } else {
        format!("{v}")
    }
}

pub fn render(s: &Shared) -> String {
    let c = &s.counters;
    let mut out = String::with_capacity(8192);
    let counters: [(&str, &std::sync::atomic::AtomicU64, &str); 25] = [
        (
            "spanwatch_blocks_total",
            &c.blocks,
            "Blocks that reached the pipeline (processed or skipped).",
        ),
        (
            "spanwatch_skipped_blocks_total",
            &c.skipped_blocks,
            "Blocks the pipeline could not process (unusable stream: rate, band, bounds).",
        ),
        (
            "spanwatch_samples_total",
            &c.samples,
            "Sample rows processed by the pipeline.",
        ),
        (
            "spanwatch_ingest_dropped_blocks_total",
            &c.ingest_dropped,
            "Blocks a live source dropped because the pipeline queue was full.",
        ),
        (
            "spanwatch_rms_events_total",
            &c.rms_events,
            "Running-RMS publications.",
        ),
        (
            "spanwatch_comfort_changes_total",
            &c.comfort_changes,
            "Comfort class changes over all channels.",
        ),
        (
            "spanwatch_crossings_total",
            &c.crossings,
            "Crossings (trials or detected in the response).",
        ),
        (
            "spanwatch_predictions_total",
            &c.predictions,
            "Crossings compared with the HSI model.",
        ),
        (
            "spanwatch_predictions_exceeded_total",
            &c.predictions_exceeded,
            "Crossings whose measured response exceeded the prediction by the margin.",
        ),
        (
            "spanwatch_predictions_dropped_total",
            &c.predictions_dropped,
            "Comparisons dropped because the prediction queue was full.",
        ),
        (
            "spanwatch_oma_runs_total",
            &c.oma_runs,
            "OMA analyses of the sliding window.",
        ),
        (
            "spanwatch_crossings_beyond_design_check_total",
            &c.crossings_beyond_guide,
            "Crossings measured above the comfort class the HIVOSS / Setra crowd check allows for their traffic (TC1).",
        ),
        (
            "spanwatch_oma_failures_total",
            &c.oma_failures,
            "OMA analyses that failed.",
        ),
        (
            "spanwatch_oma_skipped_total",
            &c.oma_skipped,
            "OMA analyses skipped because one was still running.",
        ),
        (
            "spanwatch_recorded_blocks_total",
            &c.recorded_blocks,
            "Blocks in a recording file, up to a flush.",
        ),
        (
            "spanwatch_recorder_lost_blocks_total",
            &c.recorder_lost_blocks,
            "Blocks not recorded because storage failed (unflushed when it struck, or arriving while recording was down).",
        ),
        (
            "spanwatch_recorder_dropped_total",
            &c.recorder_dropped,
            "Recorder messages dropped (live source, recorder too slow).",
        ),
        (
            "spanwatch_recorder_errors_total",
            &c.recorder_errors,
            "Recorder errors: storage failures and retries, refused messages, retention failures.",
        ),
        (
            "spanwatch_recording_files_total",
            &c.recording_files,
            "Recording files opened.",
        ),
        (
            "spanwatch_recordings_pruned_total",
            &c.recordings_pruned,
            "Recording files deleted by retention (recording.keep_gb, keep_days).",
        ),
        (
            "spanwatch_oma_excluded_blocks_total",
            &c.oma_excluded_blocks,
            "Decimated blocks kept out of the OMA window as forced response (live.oma_ambient_only).",
        ),
        (
            "spanwatch_http_requests_total",
            &c.http_requests,
            "HTTP requests served.",
        ),
        (
            "spanwatch_http_rejected_total",
            &c.http_rejected,
            "HTTP connections answered 503 at once: http.max_connections were being served.",
        ),
        (
            "spanwatch_config_reloads_total",
            &c.config_reloads,
            "Configuration reloads that took effect (SIGHUP).",
        ),
        (
            "spanwatch_config_reload_errors_total",
            &c.config_reload_errors,
            "Reloads refused: the file did not load; the running configuration stayed.",
        ),
    ];
    for (name, v, help) in counters.iter() {
        head(&mut out, name, "counter", help);
        let _ = writeln!(out, "{name} {}", Counters::get(v));
    }
    // Zero while the history is off, so the series exist for the rules.
    let none = crate::history::WriterStats::default();
    let h = s.history.get().map_or(&none, |h| h.as_ref());
    for (name, v, help) in [
        (
            "spanwatch_history_written_total",
            &h.written,
            "Entries committed to the history database.",
        ),
        (
            "spanwatch_history_dropped_total",
            &h.dropped,
            "History entries dropped: the writer's queue was full.",
        ),
        (
            "spanwatch_history_failed_total",
            &h.failed,
            "History entries lost: their transaction failed (disk full, I/O).",
        ),
        (
            "spanwatch_history_pruned_total",
            &h.pruned,
            "History rows deleted by retention (history.keep_days).",
        ),
    ] {
        head(&mut out, name, "counter", help);
        let _ = writeln!(out, "{name} {}", Counters::get(v));
    }
    let none = super::fleet::FleetStats::default();
    let m = s.mqtt.get().map_or(&none, |m| m.as_ref());
    for (name, kind, v, help) in [
        (
            "spanwatch_mqtt_connected",
            "gauge",
            &m.connected,
            "1 while connected to the MQTT broker (0 when [mqtt] is off).",
        ),
        (
            "spanwatch_mqtt_connects_total",
            "counter",
            &m.connects,
            "Connections made to the MQTT broker.",
        ),
        (
            "spanwatch_mqtt_acked_total",
            "counter",
            &m.acked,
            "Fleet messages the broker acknowledged (QoS 1 PUBACK).",
        ),
        (
            "spanwatch_mqtt_dropped_total",
            "counter",
            &m.dropped,
            "Fleet messages lost: the queue to the client full, the outbox unwritable or over mqtt.outbox_max_mb.",
        ),
        (
            "spanwatch_mqtt_outbox_messages",
            "gauge",
            &m.pending,
            "Fleet messages in the outbox waiting for the broker.",
        ),
    ] {
        head(&mut out, name, kind, help);
        let _ = writeln!(out, "{name} {}", Counters::get(v));
    }
    let l = s.live();
    head(
        &mut out,
        "spanwatch_weighted_rms_meters_per_second_squared",
        "gauge",
        "Frequency-weighted 1 s running RMS (ISO 2631-1 Wk / Wd, BS 6841 Wb: [processing] weighting) at the latest tick; absent below 1 kHz or when off.",
    );
    if let Some(w) = &l.weighted_rms {
        for ((ch, wt), v) in l.channels.iter().zip(w.weightings.iter()).zip(w.rms.iter()) {
            let _ = writeln!(
                out,
                "spanwatch_weighted_rms_meters_per_second_squared{{channel=\"{}\",weighting=\"{}\"}} {}",
                esc(ch),
                wt.name(),
                num(*v)
            );
        }
    }
    head(&mut out, "spanwatch_faults_total", "counter", "Data faults by kind (gaps, non-finite samples, stuck/dead/clipped channels, source faults).");
    let mut faults: std::collections::BTreeMap<&str, u64> =
        FAULT_KINDS.iter().map(|k| (*k, 0)).collect();
    for (k, n) in &l.faults_by_kind {
        *faults.entry(k.as_str()).or_default() += n;
    }
    for (k, n) in faults {
        let _ = writeln!(out, "spanwatch_faults_total{{kind=\"{}\"}} {n}", esc(k));
    }
    head(
        &mut out,
        "spanwatch_alerts_total",
        "counter",
        "Alerts raised (before hook filtering), by kind and channel (\"\" for an alert about no channel).",
    );
    let mut alerts: std::collections::BTreeMap<(&str, &str), u64> = ALERT_KINDS
        .iter()
        .map(|k| ((*k, ""), 0))
        .chain(l.channels.iter().map(|c| (("comfort", c.as_str()), 0)))
        .collect();
    for ((k, ch), n) in &l.alerts_by {
        *alerts.entry((k.as_str(), ch.as_str())).or_default() += n;
    }
    for ((k, ch), n) in alerts {
        let _ = writeln!(
            out,
            "spanwatch_alerts_total{{kind=\"{}\",channel=\"{}\"}} {n}",
            esc(k),
            esc(ch)
        );
    }
    for (name, help, get) in [
        (
            "spanwatch_hook_deliveries_total",
            "Alerts a hook delivered.",
            (|h: &super::state::HookCounts| h.delivered) as fn(&super::state::HookCounts) -> u64,
        ),
        (
            "spanwatch_hook_failures_total",
            "Alerts a hook failed to deliver after its retries.",
            |h| h.failed,
        ),
        ("spanwatch_hook_retries_total", "Delivery retries.", |h| {
            h.retries
        }),
    ] {
        head(&mut out, name, "counter", help);
        for (hook, h) in &l.hooks {
            let _ = writeln!(out, "{name}{{hook=\"{}\"}} {}", esc(hook), get(h));
        }
    }
    head(
        &mut out,
        "spanwatch_hook_drops_total",
        "counter",
        "Alerts a hook dropped: its queue was full, or over max_per_minute.",
    );
    for (hook, h) in &l.hooks {
        let _ = writeln!(
            out,
            "spanwatch_hook_drops_total{{hook=\"{}\",reason=\"queue_full\"}} {}",
            esc(hook),
            h.dropped
        );
        let _ = writeln!(
            out,
            "spanwatch_hook_drops_total{{hook=\"{}\",reason=\"rate_limited\"}} {}",
            esc(hook),
            h.rate_limited
        );
    }
    head(
        &mut out,
        "spanwatch_rms_meters_per_second_squared",
        "gauge",
        "Running RMS acceleration per channel now (band-passed, unweighted).",
    );
    for (ch, v) in l.channels.iter().zip(&l.rms) {
        let _ = writeln!(
            out,
            "spanwatch_rms_meters_per_second_squared{{channel=\"{}\"}} {}",
            esc(ch),
            num(*v)
        );
    }
    head(
        &mut out,
        "spanwatch_comfort_class",
        "gauge",
        "Comfort class per channel now (1 = CL1 ... 4 = CL4).",
    );
    for (ch, v) in l.channels.iter().zip(&l.comfort_class) {
        let _ = writeln!(
            out,
            "spanwatch_comfort_class{{channel=\"{}\"}} {v}",
            esc(ch)
        );
    }
    head(
        &mut out,
        "spanwatch_comfort_class_seconds_total",
        "counter",
        "Data time each channel has spent in each comfort class (running-RMS steps; gaps not counted).",
    );
    for (ch, secs) in l.channels.iter().zip(&l.class_seconds) {
        for (k, v) in secs.iter().enumerate() {
            let _ = writeln!(
                out,
                "spanwatch_comfort_class_seconds_total{{channel=\"{}\",class=\"CL{}\"}} {}",
                esc(ch),
                k + 1,
                num(*v)
            );
        }
    }
    // Modes by the configured bridge mode they are (`mode="1"`..), a track
    // near none by its track (`mode="track-7"`).
    for (name, help, get) in [
        (
            "spanwatch_mode_frequency_hertz",
            "Latest frequency of each tracked mode.",
            (|m: &super::state::ModeRow| m.frequency_hz) as fn(&super::state::ModeRow) -> f64,
        ),
        (
            "spanwatch_mode_damping_ratio",
            "Latest damping ratio of each tracked mode.",
            |m| m.damping_ratio,
        ),
    ] {
        head(&mut out, name, "gauge", help);
        for m in &l.modes {
            let _ = writeln!(out, "{name}{{mode=\"{}\"}} {}", esc(&m.mode), num(get(m)));
        }
    }
    head(
        &mut out,
        "spanwatch_mode_reference_frequency_hertz",
        "gauge",
        "Frequency each tracked mode's modal_shift is measured from (the configured mode, else its first value).",
    );
    for m in &l.modes {
        let _ = writeln!(
            out,
            "spanwatch_mode_reference_frequency_hertz{{mode=\"{}\",reference=\"{}\"}} {}",
            esc(&m.mode),
            m.reference,
            num(m.reference_frequency_hz)
        );
    }
    head(
        &mut out,
        "spanwatch_pipeline_lag_seconds",
        "gauge",
        "Time the latest block waited and was processed, from its arrival.",
    );
    let _ = writeln!(out, "spanwatch_pipeline_lag_seconds {}", num(l.lag_s));
    head(
        &mut out,
        "spanwatch_block_latency_seconds",
        "histogram",
        "Block arrival to its RMS/comfort events.",
    );
    for (n, le) in l.latency.buckets.iter().zip(LATENCY_BUCKETS_S) {
        let _ = writeln!(
            out,
            "spanwatch_block_latency_seconds_bucket{{le=\"{le}\"}} {n}"
        );
    }
    let _ = writeln!(
        out,
        "spanwatch_block_latency_seconds_bucket{{le=\"+Inf\"}} {}",
        l.latency.total_count
    );
    let _ = writeln!(
        out,
        "spanwatch_block_latency_seconds_sum {}",
        num(l.latency.total_s)
    );
    let _ = writeln!(
        out,
        "spanwatch_block_latency_seconds_count {}",
        l.latency.total_count
    );
    head(&mut out, "spanwatch_heartbeat_age_seconds", "gauge", "Seconds since the pipeline thread last turned (the watchdog stops pinging past its interval).");
    let _ = writeln!(
        out,
        "spanwatch_heartbeat_age_seconds {}",
        num(s.heartbeat_age_s())
    );
    head(
        &mut out,
        "spanwatch_thread_heartbeat_age_seconds",
        "gauge",
        "Seconds since each thread last turned (/health calls it stalled past its limit).",
    );
    for p in super::liveness::Part::ALL {
        let _ = writeln!(
            out,
            "spanwatch_thread_heartbeat_age_seconds{{thread=\"{}\"}} {}",
            p.name(),
            num(s.liveness.age_s(p))
        );
    }
    head(
        &mut out,
        "spanwatch_queue_depth",
        "gauge",
        "Messages waiting in each bounded queue between the daemon's threads.",
    );
    for (name, q) in s.queues.each() {
        let _ = writeln!(
            out,
            "spanwatch_queue_depth{{queue=\"{name}\"}} {}",
            q.get().0
        );
    }
    head(
        &mut out,
        "spanwatch_queue_depth_max",
        "gauge",
        "Most messages ever waiting in each queue since the start.",
    );
    for (name, q) in s.queues.each() {
        let _ = writeln!(
            out,
            "spanwatch_queue_depth_max{{queue=\"{name}\"}} {}",
            q.get().1
        );
    }
    head(
        &mut out,
        "spanwatch_recording_up",
        "gauge",
        "0 while recording is down (storage failed), else 1.",
    );
    let _ = writeln!(
        out,
        "spanwatch_recording_up {}",
        u8::from(l.recorder_down.is_none())
    );
    head(
        &mut out,
        "spanwatch_history_up",
        "gauge",
        "0 when history.enabled but the database could not be opened, else 1.",
    );
    let _ = writeln!(
        out,
        "spanwatch_history_up {}",
        u8::from(l.history_down.is_none())
    );
    head(
        &mut out,
        "spanwatch_source_done",
        "gauge",
        "1 once a replay source has ended.",
    );
    let _ = writeln!(out, "spanwatch_source_done {}", u8::from(l.source_done));
    head(
        &mut out,
        "spanwatch_uptime_seconds",
        "gauge",
        "Seconds since the daemon started.",
    );
    let _ = writeln!(
        out,
        "spanwatch_uptime_seconds {}",
        num(s.started.elapsed().as_secs_f64())
    );
    // Timestamps rather than ages, as Prometheus prefers: the age is
    // `time() - x` in a query, and a daemon that stops answering cannot
    // report a stale age of its own. 0 = never.
    for (name, stamp, help) in [
        (
            "spanwatch_last_block_timestamp_seconds",
            &c.last_block_unix_ms,
            "Unix time the pipeline last took a block of samples (0: none yet).",
        ),
        (
            "spanwatch_last_oma_timestamp_seconds",
            &c.last_oma_unix_ms,
            "Unix time of the last OMA analysis that gave a result (0: none yet).",
        ),
    ] {
        head(&mut out, name, "gauge", help);
        let _ = writeln!(out, "{name} {}", num(Counters::get(stamp) as f64 / 1e3));
    }
    head(
        &mut out,
        "spanwatch_build_info",
        "gauge",
        "Always 1; the labels say which spanwatch this is.",
    );
    let _ = writeln!(
        out,
        "spanwatch_build_info{{version=\"{}\"}} 1",
        esc(env!("CARGO_PKG_VERSION"))
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::state::FaultRow;

    /// Parses the sample lines back: `name{labels} value` -> value.
    fn value(text: &str, series: &str) -> Option<f64> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .find_map(|l| l.strip_prefix(series)?.strip_prefix(' ')?.parse().ok())
    }

    /// The staleness stamps are 0 until set, then the wall clock in
    /// seconds; build info carries the crate's version.
    #[test]
    fn staleness_stamps_and_build_info() {
        let s = Shared::new();
        let t = render(&s);
        assert_eq!(
            value(&t, "spanwatch_last_block_timestamp_seconds"),
            Some(0.0)
        );
        assert_eq!(value(&t, "spanwatch_last_oma_timestamp_seconds"), Some(0.0));
        let before = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        Counters::stamp(&s.counters.last_block_unix_ms);
        let t = render(&s);
        let at = value(&t, "spanwatch_last_block_timestamp_seconds").unwrap();
        assert!(
            (before - 0.001..before + 5.0).contains(&at),
            "{at} vs {before}"
        );
        assert_eq!(value(&t, "spanwatch_last_oma_timestamp_seconds"), Some(0.0));
        let info = format!(
            "spanwatch_build_info{{version=\"{}\"}}",
            env!("CARGO_PKG_VERSION")
        );
        assert_eq!(value(&t, &info), Some(1.0));
    }

    #[test]
    fn renders_counters_labels_and_gauges() {
        let s = Shared::new();
        Counters::add(&s.counters.blocks, 7);
        {
            let mut l = s.live();
            l.channels = vec!["A\"1".into(), "A02".into()];
            l.rms = vec![0.25, f64::NAN];
            l.comfort_class = vec![2, 1];
            l.push_fault(FaultRow {
                t_ns: 1,
                kind: "gap".into(),
                description: "x".into(),
                channel: None,
            });
            l.push_fault(FaultRow {
                t_ns: 2,
                kind: "gap".into(),
                description: "y".into(),
                channel: None,
            });
            l.hooks.entry("ops".into()).or_default().dropped = 3;
            l.latency.push(0.002);
        }
        s.hook("ops", |h| h.delivered += 1);
        let t = render(&s);
        assert_eq!(value(&t, "spanwatch_blocks_total"), Some(7.0));
        assert_eq!(value(&t, "spanwatch_faults_total{kind=\"gap\"}"), Some(2.0));
        assert_eq!(
            value(
                &t,
                "spanwatch_rms_meters_per_second_squared{channel=\"A\\\"1\"}"
            ),
            Some(0.25)
        );
        assert!(t.contains("spanwatch_rms_meters_per_second_squared{channel=\"A02\"} NaN"));
        assert_eq!(
            value(&t, "spanwatch_comfort_class{channel=\"A\\\"1\"}"),
            Some(2.0)
        );
        assert_eq!(
            value(
                &t,
                "spanwatch_hook_drops_total{hook=\"ops\",reason=\"queue_full\"}"
            ),
            Some(3.0)
        );
        assert_eq!(
            value(&t, "spanwatch_hook_deliveries_total{hook=\"ops\"}"),
            Some(1.0)
        );
        assert_eq!(
            value(&t, "spanwatch_block_latency_seconds_count"),
            Some(1.0)
        );
        // Every sample line belongs to a family declared just before it.
        let mut declared = std::collections::HashSet::new();
        for l in t.lines() {
            if let Some(r) = l.strip_prefix("# TYPE ") {
                declared.insert(r.split(' ').next().unwrap().to_string());
            } else if !l.starts_with('#') {
                let name = l.split(['{', ' ']).next().unwrap();
                let fam = name
                    .trim_end_matches("_sum")
                    .trim_end_matches("_count")
                    .trim_end_matches("_bucket");
                assert!(declared.contains(name) || declared.contains(fam), "{l}");
            }
        }
    }

    /// Prometheus conventions: fault and alert series exist at 0 before the
    /// first one, alerts carry kind and channel, the latency histogram is
    /// cumulative, modes are labelled by the configured mode, and time in
    /// class adds up per channel.
    #[test]
    fn series_exist_from_the_start_and_carry_their_labels() {
        let s = Shared::new();
        {
            let mut l = s.live();
            l.channels = vec!["A11".into()];
            l.class_seconds = vec![[3.0, 1.5, 0.0, 0.0]];
        }
        let t = render(&s);
        for k in FAULT_KINDS {
            assert_eq!(
                value(&t, &format!("spanwatch_faults_total{{kind=\"{k}\"}}")),
                Some(0.0),
                "{k}"
            );
        }
        for k in ALERT_KINDS {
            let series = format!("spanwatch_alerts_total{{kind=\"{k}\",channel=\"\"}}");
            assert_eq!(value(&t, &series), Some(0.0), "{k}");
        }
        let comfort = "spanwatch_alerts_total{kind=\"comfort\",channel=\"A11\"}";
        assert_eq!(value(&t, comfort), Some(0.0));
        assert_eq!(
            value(
                &t,
                "spanwatch_comfort_class_seconds_total{channel=\"A11\",class=\"CL2\"}"
            ),
            Some(1.5)
        );
        assert_eq!(
            value(&t, "spanwatch_block_latency_seconds_bucket{le=\"+Inf\"}"),
            Some(0.0)
        );
        {
            let mut l = s.live();
            for _ in 0..2 {
                l.push_alert(crate::service::state::Alert {
                    kind: "comfort",
                    subkind: "entered".into(),
                    t_ns: 1,
                    channel: Some("A11".into()),
                    message: String::new(),
                    detail: serde_json::Value::Null,
                });
            }
            l.push_fault(FaultRow {
                t_ns: 1,
                kind: "a_new_kind".into(),
                description: "x".into(),
                channel: None,
            });
            for v in [0.00005, 0.003, 0.003, 4.0] {
                l.latency.push(v);
            }
            let row = |track, mode: &str, f| crate::service::state::ModeRow {
                track,
                mode: mode.into(),
                frequency_hz: f,
                damping_ratio: 0.01,
                first_frequency_hz: f,
                reference_frequency_hz: 7.66,
                reference: "config",
                time_ns: 1,
                baseline: None,
            };
            l.modes = vec![row(4, "1", 7.65), row(9, "track-9", 31.0)];
        }
        let t = render(&s);
        assert_eq!(value(&t, comfort), Some(2.0));
        assert_eq!(
            value(&t, "spanwatch_faults_total{kind=\"a_new_kind\"}"),
            Some(1.0)
        );
        let bucket = |le: &str| {
            value(
                &t,
                &format!("spanwatch_block_latency_seconds_bucket{{le=\"{le}\"}}"),
            )
        };
        assert_eq!(bucket("0.0001"), Some(1.0));
        assert_eq!(bucket("0.0025"), Some(1.0));
        assert_eq!(bucket("0.005"), Some(3.0));
        assert_eq!(bucket("2.5"), Some(3.0));
        assert_eq!(bucket("+Inf"), Some(4.0));
        assert_eq!(
            value(&t, "spanwatch_mode_frequency_hertz{mode=\"1\"}"),
            Some(7.65)
        );
        assert_eq!(
            value(&t, "spanwatch_mode_frequency_hertz{mode=\"track-9\"}"),
            Some(31.0)
        );
        assert!(!t.contains("track=\""));
    }
}
