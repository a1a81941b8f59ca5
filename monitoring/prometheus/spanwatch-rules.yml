# Prometheus rules for spanwatch (one daemon per bridge, scraped as job
# "spanwatch"). Load with `rule_files: [spanwatch-rules.yml]`; tested with
# `promtool test rules spanwatch-rules.test.yml` (tests/monitoring.rs).
# Thresholds are starting points: an operator tunes the `for:` and the
# numbers to the site.
groups:
  - name: spanwatch-daily
    interval: 5m
    rules:
      # Time in each comfort class over the last day, per channel: the
      # per-day statistics a serviceability report quotes.
      - record: spanwatch:comfort_class_seconds:increase1d
        expr: increase(spanwatch_comfort_class_seconds_total[1d])

  - name: spanwatch
    rules:
      - alert: SpanwatchDown
        expr: up{job="spanwatch"} == 0
        for: 2m
        labels:
          severity: critical
        annotations:
          summary: "spanwatch on {{ $labels.instance }} does not answer /metrics"

      - alert: SpanwatchNoData
        expr: >-
          spanwatch_last_block_timestamp_seconds > 0
          and time() - spanwatch_last_block_timestamp_seconds > 60
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "spanwatch on {{ $labels.instance }}: no samples for over a minute"

      - alert: SpanwatchNoDataSinceStart
        expr: spanwatch_last_block_timestamp_seconds == 0 and spanwatch_uptime_seconds > 300
        labels:
          severity: critical
        annotations:
          summary: "spanwatch on {{ $labels.instance }}: no sample since it started"

      - alert: SpanwatchOmaStale
        expr: >-
          spanwatch_last_oma_timestamp_seconds > 0
          and time() - spanwatch_last_oma_timestamp_seconds > 3600
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "spanwatch on {{ $labels.instance }}: no modal analysis for over an hour"

      - alert: SpanwatchComfortMinimum
        expr: spanwatch_comfort_class == 3
        for: 30s
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }} {{ $labels.channel }}: comfort class CL3 (minimum comfort)"

      - alert: SpanwatchComfortUnacceptable
        expr: spanwatch_comfort_class >= 4
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }} {{ $labels.channel }}: comfort class CL4 (unacceptable)"

      - alert: SpanwatchModalShift
        expr: increase(spanwatch_alerts_total{kind="modal_shift"}[1h]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: a mode's frequency moved past its limit (see /status)"

      - alert: SpanwatchDataFaults
        expr: increase(spanwatch_faults_total[15m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: data faults of kind {{ $labels.kind }} in the last 15 minutes"

      - alert: SpanwatchRecordingDown
        expr: spanwatch_recording_up == 0
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: recording is down (storage failed)"

      - alert: SpanwatchHistoryDown
        expr: spanwatch_history_up == 0
        for: 5m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: the history database could not be opened"

      - alert: SpanwatchHookFailing
        expr: increase(spanwatch_hook_failures_total[15m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: hook {{ $labels.hook }} failed to deliver alerts"

      - alert: SpanwatchThreadStalled
        expr: spanwatch_thread_heartbeat_age_seconds > 30
        for: 1m
        labels:
          severity: critical
        annotations:
          summary: "{{ $labels.instance }}: thread {{ $labels.thread }} has not turned for 30 s"

      - alert: SpanwatchSlowPipeline
        expr: histogram_quantile(0.99, rate(spanwatch_block_latency_seconds_bucket[5m])) > 0.5
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: 1 % of blocks take over 0.5 s to process"

      - alert: SpanwatchIngestDropping
        expr: increase(spanwatch_ingest_dropped_blocks_total[10m]) > 0
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }}: the live source dropped blocks (pipeline too slow)"
