#!/usr/bin/env bash
# "Never a wrong pose": a sweep over odometry error through the real processes with the defaults a
# user gets. Each cell: robot r0 maps the lab's route 0 (9 LMS200 stops, default drift, exact
# start) into a fresh hybridmapd; then robot r1 drives route K (1, 2, 3) with the cell's odometry
# (drift × 0.5 … 4, wheel slips of 10 cm / 3°, a start offset up to 1 m / 10°, stops 2–8 m apart)
# and joins the same map. r1's scans are scored against the ground truth:
#   right     registered within 10 cm and 2° of the truth
#   wrong     registered farther (must be 0 everywhere)
#   merged    refused when first tried (its ack said UNREGISTERED), registered later on a retry
#   refused   unregistered for good
#
#   bench/trust_sweep.sh [BUILD_DIR] [--seeds "1 2"] [--routes "1 2 3"]
# Not part of ctest (minutes). Prints one row per cell and route, and the totals.
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
SEEDS="1"
ROUTES="1 2 3"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --seeds) SEEDS=$2; shift 2 ;;
    --routes) ROUTES=$2; shift 2 ;;
    *) echo "trust_sweep: unknown argument $1" >&2; exit 2 ;;
  esac
done
NAME=sweep
# shellcheck source=bench/fleet_lib.sh
source "$(dirname "$0")/fleet_lib.sh"

# name | simulate options of the joining robot (route length ~20-31 m: --stops sets the spacing)
CELLS=(
  "default|--stops 9"
  "drift_x0.5|--stops 9 --odom-scale-error 0.01 --odom-yaw-drift 0.5"
  "drift_x2|--stops 9 --odom-scale-error 0.04 --odom-yaw-drift 2"
  "drift_x4|--stops 9 --odom-scale-error 0.08 --odom-yaw-drift 4"
  "slips|--stops 9 --odom-slip-every 5"
  "offset_0.5m_5deg|--stops 9 --odom-start-offset 0.4,0.3,5"
  "offset_1m_10deg|--stops 9 --odom-start-offset 0.8,-0.6,10"
  "spacing_2m|--stops 14"
  "spacing_4m|--stops 7"
  "spacing_8m|--stops 4"
)

score() {  # trajectory.json groundtruth.txt acked_registered
  /usr/bin/python3 - "$@" <<'EOF'
import json, math, sys
traj = json.load(open(sys.argv[1]))["poses"]
truth = {}
for line in open(sys.argv[2]):
    f = line.split()
    if len(f) == 8 and not line.startswith("#"):
        truth[round(float(f[0]) * 1e9)] = [float(v) for v in f[1:]]
acked = int(sys.argv[3])
right = wrong = refused = 0
for p in traj:
    if p["state"] != "registered":
        refused += 1
        continue
    t = truth[min(truth, key=lambda s: abs(s - p["stamp_ns"]))]
    dt = math.dist(p["t"], t[:3])
    qa, qb = p["q"], t[3:]
    dot = abs(sum(a * b for a, b in zip(qa, qb)))
    da = math.degrees(2 * math.acos(min(1.0, dot)))
    if dt <= 0.10 and da <= 2.0:
        right += 1
    else:
        wrong += 1
merged = max(0, right + wrong - acked)
print(right, wrong, merged, refused, len(traj))
EOF
}

printf "%-18s %-5s %-5s %6s %6s %7s %8s %6s\n" cell seed route right wrong merged refused scans
TOTAL_RIGHT=0; TOTAL_WRONG=0; TOTAL_MERGED=0; TOTAL_REFUSED=0
for SEED in $SEEDS; do
  "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --seed "$SEED" --robot 0 \
    --stops 9 --out "$WORK/base$SEED" >/dev/null 2>&1
  for CELL in "${CELLS[@]}"; do
    NAME=${CELL%%|*}
    OPTS=${CELL#*|}
    for K in $ROUTES; do
      RUN="$WORK/run_${NAME}_${SEED}_${K}"
      rm -rf "$RUN" "$WORK/cell"; mkdir -p "$WORK/cell"
      # shellcheck disable=SC2086
      "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --seed "$SEED" \
        --robot "$K" $OPTS --out "$RUN" >/dev/null 2>&1
      start_server "$WORK/cell" --hybrid-pass off
      "$HYBRIDMAP" map create --server "$ADDR" lab >/dev/null
      "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot r0 --sensor lms200 \
        --wait-registered "$WORK/base$SEED" >/dev/null 2>&1
      "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot r1 --sensor lms200 \
        --wait-registered "$RUN" >"$WORK/upload.log" 2>&1 || true
      ACKED=$(sed -n 's/.*registration acks on the stream: \([0-9]*\) registered.*/\1/p' \
        "$WORK/upload.log")
      # Retries of refused scans run after the batch that grew the map: wait until the count of
      # registered scans has not changed for 1.5 s.
      settle
      "$HYBRIDMAP" map trajectory --server "$ADDR" lab --robot r1 --json >"$WORK/traj.json" 2>/dev/null
      read -r R W M F N < <(score "$WORK/traj.json" "$RUN/groundtruth.txt" "${ACKED:-0}")
      printf "%-18s %-5s %-5s %6s %6s %7s %8s %6s\n" "$NAME" "$SEED" "$K" "$R" "$W" "$M" "$F" "$N"
      TOTAL_RIGHT=$((TOTAL_RIGHT + R)); TOTAL_WRONG=$((TOTAL_WRONG + W))
      TOTAL_MERGED=$((TOTAL_MERGED + M)); TOTAL_REFUSED=$((TOTAL_REFUSED + F))
      stop_server
    done
  done
done
echo "total: right $TOTAL_RIGHT, wrong $TOTAL_WRONG, merged later $TOTAL_MERGED, refused $TOTAL_REFUSED"
