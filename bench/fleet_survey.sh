#!/usr/bin/env bash
# The lab surveyed by its four routes as four robots in ONE map, through the real processes with
# the defaults a user gets: `hybridmap simulate --robot K` (K = 0..3) → `hybridmap upload
# --wait-registered` as robots r0..r3 into one fresh hybridmapd, one after another (--mode
# sequential) or all four at once (--mode parallel) → `hybridmap map trajectory --robot rK` →
# `hybridmap eval ate` against each run's ground truth (no alignment: the map frame is the
# ground-truth frame). Prints one line per robot and seed: ATE, odometry ATE, registered / scans.
#
#   bench/fleet_survey.sh [BUILD_DIR] [--stops N | --stops "9 5 5 5"] [--seeds "1 2 3"]
#                         [--mode sequential|parallel] [--sensor lms200|sr4000] [--frames N]
#                         [--objects]
# --stops with four numbers: stops per route (the hybrid bench's survey is "9 5 5 5").
# --objects: the daemon runs with --models models; after the uploads one full hybrid pass
# (`map rebuild-hybrid --wait`), and its objects (`hybridmap objects --json`) are scored against the
# lab's truth by `hybrid_bench --score-objects` (precision, recall).
# Not part of ctest (minutes); the suite's multi-robot test is tests/e2e/fleet_e2e_test.cc.
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
STOPS=9
SEEDS="5"
MODE=sequential
SENSOR=lms200
FRAMES=200
OBJECTS=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --stops) STOPS=$2; shift 2 ;;
    --seeds) SEEDS=$2; shift 2 ;;
    --mode) MODE=$2; shift 2 ;;
    --sensor) SENSOR=$2; shift 2 ;;
    --frames) FRAMES=$2; shift 2 ;;
    --objects) OBJECTS=1; shift ;;
    *) echo "fleet_survey: unknown argument $1" >&2; exit 2 ;;
  esac
done
HYBRIDMAPD="$BUILD_DIR/server/hybridmapd"
HYBRIDMAP="$BUILD_DIR/client/cli/hybridmap"
for bin in "$HYBRIDMAPD" "$HYBRIDMAP"; do
  [[ -x "$bin" ]] || { echo "fleet_survey: $bin is missing; build first" >&2; exit 1; }
done
WORK=$(mktemp -d "${TMPDIR:-/tmp}/hybridmap-fleet.XXXXXX")
cleanup() {
  [[ -n "${SERVER_PID:-}" ]] && kill "$SERVER_PID" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT

settle() {  # ADDR: until map lab's registered count is the same in 3 polls 0.5 s apart
  local last="" same=0 now
  for _ in $(seq 1 240); do
    now=$("$HYBRIDMAP" map info --server "$1" lab --json |
          /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["registered"])')
    if [[ "$now" == "$last" ]]; then same=$((same + 1)); else same=0; last=$now; fi
    [[ $same -ge 2 ]] && return 0
    sleep 0.5
  done
}

echo "# fleet survey: sensor $SENSOR, mode $MODE, $([[ $SENSOR == lms200 ]] && echo "$STOPS stops" || echo "$FRAMES frames") per route"
printf "%-5s %-6s %10s %10s %12s\n" seed robot ate_m odom_ate_m registered
for SEED in $SEEDS; do
  rm -rf "$WORK/s"; mkdir -p "$WORK/s"
  read -r -a STOPS_OF <<<"$STOPS"
  for K in 0 1 2 3; do
    if [[ $SENSOR == lms200 ]]; then
      "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --seed "$SEED" --robot "$K" \
        --stops "${STOPS_OF[$K]:-${STOPS_OF[0]}}" --out "$WORK/s/run$K" >/dev/null 2>&1
    else
      "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor sr4000 --seed "$SEED" --robot "$K" \
        --frames "$FRAMES" --out "$WORK/s/run$K" >/dev/null 2>&1
    fi
  done
  MODELS_ARGS=()
  [[ $OBJECTS == 1 ]] && MODELS_ARGS=(--models models)
  "$HYBRIDMAPD" --listen 127.0.0.1:0 --db "$WORK/s/map.sqlite" --port-file "$WORK/s/port" \
    --log-level warn "${MODELS_ARGS[@]}" 2>"$WORK/s/server.log" &
  SERVER_PID=$!
  for _ in $(seq 1 200); do [[ -s "$WORK/s/port" ]] && break; sleep 0.05; done
  [[ -s "$WORK/s/port" ]] || { echo "fleet_survey: hybridmapd did not start" >&2; exit 1; }
  ADDR="127.0.0.1:$(cat "$WORK/s/port")"
  "$HYBRIDMAP" map create --server "$ADDR" lab >/dev/null
  upload() {
    "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot "r$1" --sensor "$SENSOR" \
      --wait-registered --registration-timeout 900 "$WORK/s/run$1" >"$WORK/s/upload$1.log" 2>&1
  }
  if [[ $MODE == parallel ]]; then
    PIDS=()
    for K in 0 1 2 3; do upload "$K" & PIDS+=($!); done
    for P in "${PIDS[@]}"; do wait "$P" || true; done
  else
    for K in 0 1 2 3; do upload "$K" || true; done
  fi
  settle "$ADDR"  # retries of refused scans run after the uploads' last batch
  for K in 0 1 2 3; do
    "$HYBRIDMAP" map trajectory --server "$ADDR" lab --robot "r$K" >"$WORK/s/traj$K.txt" \
      2>"$WORK/s/count$K.txt"
    ATE=$("$HYBRIDMAP" eval ate "$WORK/s/traj$K.txt" "$WORK/s/run$K/groundtruth.txt" --json |
          /usr/bin/python3 -c 'import json,sys; print("%.4f" % json.load(sys.stdin)["estimate"]["ate_rmse_m"])')
    ODOM=$("$HYBRIDMAP" eval ate "$WORK/s/run$K/poses.txt" "$WORK/s/run$K/groundtruth.txt" --json |
          /usr/bin/python3 -c 'import json,sys; print("%.4f" % json.load(sys.stdin)["estimate"]["ate_rmse_m"])')
    # "map lab at version V: N poses (R registered, U unregistered, P pending)"
    REG=$(sed -n 's/.*: \([0-9]*\) poses (\([0-9]*\) registered.*/\2\/\1/p' "$WORK/s/count$K.txt")
    printf "%-5s %-6s %10s %10s %12s\n" "$SEED" "r$K" "$ATE" "$ODOM" "$REG"
  done
  if [[ $OBJECTS == 1 ]]; then
    "$HYBRIDMAP" map rebuild-hybrid --server "$ADDR" lab --wait >/dev/null
    "$HYBRIDMAP" objects --server "$ADDR" lab --json >"$WORK/s/objects.json"
    "$BUILD_DIR/bench/hybrid_bench" --score-objects "$WORK/s/objects.json" | tail -1 |
      sed "s/^/seed $SEED: /"
  fi
  kill "$SERVER_PID"; wait "$SERVER_PID" 2>/dev/null || true; SERVER_PID=
done
