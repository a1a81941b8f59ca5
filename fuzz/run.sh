#!/usr/bin/env bash
# Runs one fuzz target the way the recorded campaigns were run:
#   fuzz/run.sh TARGET [CPU_SECONDS] [extra libFuzzer flags...]
# niced (the machine is shared), one job, hangs (> 10 s) and memory blowups
# (> 2 GiB) count as findings, the target's dictionary, its corpus in
# fuzz/corpus/TARGET (grown) and the seeds in fuzz/seeds/TARGET (read only;
# written by `cargo test --test fuzz_regressions -- --ignored write_seed_corpora`).
# The budget is CPU time, not wall time: on a shared machine -max_total_time
# would count the time other processes had the cores. The fuzzer gets SIGINT
# once it has used CPU_SECONDS (default 1800) and prints its final stats.
set -euo pipefail
cd "$(dirname "$0")"
t=${1:?target: mcap_reader candump can_frame config http_request}
cpu=${2:-1800}
shift $(( $# >= 2 ? 2 : 1 ))
case $t in
  # 16 KB is ~100 lines: too few for the reference timing to lock (128 frames
  # a node), but the target also assembles with a copy that locks after 2
  # frames, and 150 KB inputs would run ~20x fewer executions
  candump) max_len=16384 ;;
  mcap_reader) max_len=65536 ;;
  can_frame) max_len=69 ;;
  *) max_len=16384 ;;
esac
# FUZZ_NO_BUILD=1: run the binary as built (e.g. while test-only code changes)
[[ -n ${FUZZ_NO_BUILD:-} ]] || nice -n 19 cargo +nightly fuzz build -O "$t"
mkdir -p "corpus/$t" "artifacts/$t" "seeds/$t"
nice -n 19 "target/x86_64-unknown-linux-gnu/release/$t" "corpus/$t" "seeds/$t" \
  -artifact_prefix="artifacts/$t/" -dict="dict/$t.dict" -max_total_time=$((cpu * 10)) \
  -rss_limit_mb=2048 -timeout=10 -max_len="$max_len" -print_final_stats=1 "$@" &
pid=$!
tck=$(getconf CLK_TCK)
used=0
while kill -0 "$pid" 2>/dev/null; do
  sleep 5
  read -r -a st < "/proc/$pid/stat" 2>/dev/null || break
  used=$(( (st[13] + st[14]) / tck ))  # utime + stime of the fuzzer
  if (( used >= cpu )); then
    echo "run.sh: $t used ${used} s of CPU; stopping it" >&2
    kill -INT "$pid"
    break
  fi
done
status=0
wait "$pid" || status=$?
echo "run.sh: $t used about ${used} s of CPU (exit $status)" >&2
exit "$status"
