# promtool unit tests of spanwatch-rules.yml (run by tests/monitoring.rs):
# synthetic series of one daemon, each rule firing when it should and not
# before.
rule_files:
  - spanwatch-rules.yml
evaluation_interval: 1m

tests:
  # Data flows for 4 minutes (the stamp follows the clock), then stops.
  - interval: 1m
    input_series:
      - series: 'spanwatch_last_block_timestamp_seconds{job="spanwatch",instance="b1"}'
        values: '0+60x4 240x10'
      - series: 'up{job="spanwatch",instance="b1"}'
        values: '1x8 0x6'
    alert_rule_test:
      - eval_time: 5m
        alertname: SpanwatchNoData
        exp_alerts: []
      - eval_time: 8m
        alertname: SpanwatchNoData
        exp_alerts:
          - exp_labels: {severity: critical, job: spanwatch, instance: b1}
            exp_annotations:
              summary: "spanwatch on b1: no samples for over a minute"
      - eval_time: 9m
        alertname: SpanwatchDown
        exp_alerts: []
      - eval_time: 12m
        alertname: SpanwatchDown
        exp_alerts:
          - exp_labels: {severity: critical, job: spanwatch, instance: b1}
            exp_annotations:
              summary: "spanwatch on b1 does not answer /metrics"

  # A daemon that never got a sample.
  - interval: 1m
    input_series:
      - series: 'spanwatch_last_block_timestamp_seconds{instance="b2"}'
        values: '0x10'
      - series: 'spanwatch_uptime_seconds{instance="b2"}'
        values: '0+60x10'
    alert_rule_test:
      - eval_time: 4m
        alertname: SpanwatchNoDataSinceStart
        exp_alerts: []
      - eval_time: 6m
        alertname: SpanwatchNoDataSinceStart
        exp_alerts:
          - exp_labels: {severity: critical, instance: b2}
            exp_annotations:
              summary: "spanwatch on b2: no sample since it started"

  # OMA every 30 minutes, then none after minute 60.
  - interval: 1m
    input_series:
      - series: 'spanwatch_last_oma_timestamp_seconds{instance="b3"}'
        values: '0x29 1800x30 3600x90'
    alert_rule_test:
      - eval_time: 110m
        alertname: SpanwatchOmaStale
        exp_alerts: []
      - eval_time: 130m
        alertname: SpanwatchOmaStale
        exp_alerts:
          - exp_labels: {severity: warning, instance: b3}
            exp_annotations:
              summary: "spanwatch on b3: no modal analysis for over an hour"

  # Comfort: CL2, then CL3 for a while on A11, then CL4.
  - interval: 1m
    input_series:
      - series: 'spanwatch_comfort_class{instance="b4",channel="A11"}'
        values: '2 2 3 3 3 4 4'
      - series: 'spanwatch_comfort_class{instance="b4",channel="A02"}'
        values: '1x6'
    alert_rule_test:
      - eval_time: 2m
        alertname: SpanwatchComfortMinimum
        exp_alerts: []
      - eval_time: 3m
        alertname: SpanwatchComfortMinimum
        exp_alerts:
          - exp_labels: {severity: warning, instance: b4, channel: A11}
            exp_annotations:
              summary: "b4 A11: comfort class CL3 (minimum comfort)"
      - eval_time: 5m
        alertname: SpanwatchComfortMinimum
        exp_alerts: []
      - eval_time: 5m
        alertname: SpanwatchComfortUnacceptable
        exp_alerts:
          - exp_labels: {severity: critical, instance: b4, channel: A11}
            exp_annotations:
              summary: "b4 A11: comfort class CL4 (unacceptable)"

  # Counters from 0 (the daemon exports every fault kind and alert kind at 0
  # from the start, so the first fault is an increase): one gap, one modal
  # shift, one failed hook delivery.
  - interval: 1m
    input_series:
      - series: 'spanwatch_faults_total{instance="b5",kind="gap"}'
        values: '0 0 0 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1'
      - series: 'spanwatch_faults_total{instance="b5",kind="nan"}'
        values: '0x24'
      - series: 'spanwatch_alerts_total{instance="b5",kind="modal_shift",channel=""}'
        values: '0 0 0 0 1x20'
      - series: 'spanwatch_hook_failures_total{instance="b5",hook="ops"}'
        values: '0 0 1x22'
    alert_rule_test:
      - eval_time: 2m
        alertname: SpanwatchDataFaults
        exp_alerts: []
      - eval_time: 5m
        alertname: SpanwatchDataFaults
        exp_alerts:
          - exp_labels: {severity: warning, instance: b5, kind: gap}
            exp_annotations:
              summary: "b5: data faults of kind gap in the last 15 minutes"
      - eval_time: 24m
        alertname: SpanwatchDataFaults
        exp_alerts: []
      - eval_time: 5m
        alertname: SpanwatchModalShift
        exp_alerts:
          # An empty label is no label in Prometheus.
          - exp_labels: {severity: warning, instance: b5, kind: modal_shift}
            exp_annotations:
              summary: "b5: a mode's frequency moved past its limit (see /status)"
      - eval_time: 3m
        alertname: SpanwatchHookFailing
        exp_alerts:
          - exp_labels: {severity: warning, instance: b5, hook: ops}
            exp_annotations:
              summary: "b5: hook ops failed to deliver alerts"

  # Storage, history, a stalled thread, dropped blocks.
  - interval: 1m
    input_series:
      - series: 'spanwatch_recording_up{instance="b6"}'
        values: '1 1 0x10'
      - series: 'spanwatch_history_up{instance="b6"}'
        values: '1x12'
      - series: 'spanwatch_thread_heartbeat_age_seconds{instance="b6",thread="pipeline"}'
        values: '0.1 0.1 40 100 160 220 280 340 400 460 520 580'
      - series: 'spanwatch_ingest_dropped_blocks_total{instance="b6"}'
        values: '0 0 0 0 5x8'
    alert_rule_test:
      - eval_time: 5m
        alertname: SpanwatchRecordingDown
        exp_alerts: []
      - eval_time: 8m
        alertname: SpanwatchRecordingDown
        exp_alerts:
          - exp_labels: {severity: critical, instance: b6}
            exp_annotations:
              summary: "b6: recording is down (storage failed)"
      - eval_time: 10m
        alertname: SpanwatchHistoryDown
        exp_alerts: []
      - eval_time: 4m
        alertname: SpanwatchThreadStalled
        exp_alerts:
          - exp_labels: {severity: critical, instance: b6, thread: pipeline}
            exp_annotations:
              summary: "b6: thread pipeline has not turned for 30 s"
      - eval_time: 5m
        alertname: SpanwatchIngestDropping
        exp_alerts:
          - exp_labels: {severity: warning, instance: b6}
            exp_annotations:
              summary: "b6: the live source dropped blocks (pipeline too slow)"

  # Latency: fast blocks, then 2 % of them at 1 s for 20 minutes.
  - interval: 1m
    input_series:
      - series: 'spanwatch_block_latency_seconds_bucket{instance="b7",le="0.001"}'
        values: '0+1000x10 10000+980x20'
      - series: 'spanwatch_block_latency_seconds_bucket{instance="b7",le="0.5"}'
        values: '0+1000x10 10000+980x20'
      - series: 'spanwatch_block_latency_seconds_bucket{instance="b7",le="2.5"}'
        values: '0+1000x10 10000+1000x20'
      - series: 'spanwatch_block_latency_seconds_bucket{instance="b7",le="+Inf"}'
        values: '0+1000x10 10000+1000x20'
    alert_rule_test:
      - eval_time: 10m
        alertname: SpanwatchSlowPipeline
        exp_alerts: []
      - eval_time: 28m
        alertname: SpanwatchSlowPipeline
        exp_alerts:
          - exp_labels: {severity: warning, instance: b7}
            exp_annotations:
              summary: "b7: 1 % of blocks take over 0.5 s to process"

  # The daily time in class.
  - interval: 1h
    input_series:
      - series: 'spanwatch_comfort_class_seconds_total{instance="b8",channel="A11",class="CL1"}'
        values: '0+3000x30'
    promql_expr_test:
      - expr: spanwatch:comfort_class_seconds:increase1d
        eval_time: 26h
        exp_samples:
          - labels: 'spanwatch:comfort_class_seconds:increase1d{instance="b8",channel="A11",class="CL1"}'
            value: 72000
