#!/usr/bin/env bash
# Does the background hybrid pass slow registration down? The same simulated run (10 LMS200
# stops in the lab) is uploaded with `--wait-registered` into a fresh hybridmapd with the pass off
# (the baseline) and on with no settle delay (a pass after every commit: the most interference),
# REPS times each, alternating; prints the median wall time of each and their ratio.
#   bench/ingest_with_hybrid_pass.sh [BUILD_DIR] [--json FILE]     (called by scripts/bench)
# --json FILE also writes the times per run, on beside off (bench/bench_json.h's schema), for
# tools/bench_report.py. HYBRIDMAP_BENCH_REPS sets the runs (default 3), HYBRIDMAP_BENCH_STOPS the
# stops (default 10).
set -euo pipefail
BUILD_DIR=${1:-build}
JSON=""
[[ "${2:-}" == --json ]] && JSON=${3:?--json needs a file}
REPS=${HYBRIDMAP_BENCH_REPS:-3}
STOPS=${HYBRIDMAP_BENCH_STOPS:-10}
HYBRIDMAPD="$BUILD_DIR/server/hybridmapd"
HYBRIDMAP="$BUILD_DIR/cli/hybridmap"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

"$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --stops "$STOPS" --seed 1 \
  --out "$WORK/run" > /dev/null

# One upload into a fresh server; prints the seconds `upload --wait-registered` took.
run_once() {
  local mode=$1 dir="$WORK/$1-$2"
  mkdir -p "$dir"
  "$HYBRIDMAPD" --listen 127.0.0.1:0 --db "$dir/map.sqlite" --port-file "$dir/port" \
    --log-level error --models models --hybrid-pass "$mode" --hybrid-settle-ms 0 &
  local pid=$!
  for _ in $(seq 1 400); do [[ -s "$dir/port" ]] && break; sleep 0.05; done
  local addr="127.0.0.1:$(cat "$dir/port")"
  "$HYBRIDMAP" map create --server "$addr" lab > /dev/null
  local t0 t1
  t0=$(date +%s.%N)
  "$HYBRIDMAP" upload --server "$addr" --map lab --robot r --sensor lms200 --wait-registered \
    "$WORK/run" > /dev/null
  t1=$(date +%s.%N)
  kill -TERM "$pid"
  wait "$pid" || true
  echo "$t0 $t1" | awk '{printf "%.3f\n", $2 - $1}'
}

median() { sort -n | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2}'; }

off=() on=()
for ((i = 1; i <= REPS; i++)); do
  off+=("$(run_once off "$i")")
  on+=("$(run_once on "$i")")
done
m_off=$(printf '%s\n' "${off[@]}" | median)
m_on=$(printf '%s\n' "${on[@]}" | median)
echo "upload --wait-registered, $STOPS LMS200 stops, median of $REPS runs each:"
echo "  hybrid pass off (baseline): ${m_off} s   [${off[*]}]"
echo "  hybrid pass on, settle 0:   ${m_on} s   [${on[*]}]"
awk -v a="$m_on" -v b="$m_off" 'BEGIN {printf "  ratio on / off = %.3f\n", a / b}'
if [[ -n "$JSON" ]]; then
  join() { local IFS=,; echo "$*"; }
  cat > "$JSON" <<EOF
{"schema": "hybridmap-bench/1", "bench": "ingest_hybrid_pass",
 "title": "Registration with the background hybrid pass on against off",
 "command": "bench/ingest_with_hybrid_pass.sh $BUILD_DIR", "runs": $REPS,
 "work": "upload --wait-registered of $STOPS LMS200 stops of the lab into a fresh hybridmapd, alternating",
 "figures": [{"name": "upload until every scan is registered, hybrid pass on (settle 0 ms)",
              "unit": "s", "better": "lower", "ours": [$(join "${on[@]}")],
              "baseline_name": "hybrid pass off", "baseline": [$(join "${off[@]}")]}],
 "plots": []}
EOF
fi
