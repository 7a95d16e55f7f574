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
#                         [--objects] [--planar-laser] [--keyframes M,DEG]
# --stops with four numbers: stops per route (the hybrid bench's survey is "9 5 5 5").
# --objects: the daemon runs with --models models; after the uploads one full hybrid pass
# (`map rebuild-hybrid --wait`), and its objects (`hybridmap objects --json`) are scored against the
# lab's truth by `hybrid_bench --score-objects` (precision, recall).
# --planar-laser, --keyframes M,DEG (sr4000): the robots carry a horizontal 2D laser; they send
# only keyframes, a frame per M metres or DEG degrees of odometry motion (`simulate --keyframes`).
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
SIM_EXTRA=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --stops) STOPS=$2; shift 2 ;;
    --seeds) SEEDS=$2; shift 2 ;;
    --mode) MODE=$2; shift 2 ;;
    --sensor) SENSOR=$2; shift 2 ;;
    --frames) FRAMES=$2; shift 2 ;;
    --objects) OBJECTS=1; shift ;;
    --planar-laser) SIM_EXTRA+=(--planar-laser); shift ;;
    --keyframes) SIM_EXTRA+=(--keyframes "$2"); shift 2 ;;
    *) echo "fleet_survey: unknown argument $1" >&2; exit 2 ;;
  esac
done
NAME=fleet
# shellcheck source=bench/fleet_lib.sh
source "$(dirname "$0")/fleet_lib.sh"

echo "# fleet survey: sensor $SENSOR, mode $MODE, $([[ $SENSOR == lms200 ]] && echo "$STOPS stops" || echo "$FRAMES frames ${SIM_EXTRA[*]}") per route"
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
        --frames "$FRAMES" "${SIM_EXTRA[@]}" --out "$WORK/s/run$K" >/dev/null 2>&1
    fi
  done
  MODELS_ARGS=()
  [[ $OBJECTS == 1 ]] && MODELS_ARGS=(--models models)
  start_server "$WORK/s" "${MODELS_ARGS[@]}"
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
  settle  # retries of refused scans run after the uploads' last batch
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
  stop_server
done
