#!/usr/bin/env bash
# Registration lag of robots streaming in real time, through the real processes: for each fleet
# size N, a fresh hybridmapd (daemon defaults) and `hybridmap simulate --server --realtime` with N
# SR4000 + planar-laser robots (routes 0..N-1 of the lab, 10 Hz, each scan sent at its time stamp
# on one clock, as live robots would), seeing each other. For every scan acknowledged REGISTERED
# the client measures the seconds from when the scan was due (the robot had it) to the
# registration's acknowledgement (the map holds it); per N the bench prints the robots' p50, p99
# and max and how many of their scans were registered: the lag curve against the number of
# robots. Measured at the client, so a lag includes the upload itself and at most one scan
# interval of the client's own pacing (acks are read between sends).
#
#   bench/realtime_lag.sh [BUILD_DIR] [--robots "1 2 3 4"] [--frames 300] [--seed 1]
#                         [--server-args "--clear-free-space off"] [--json FILE]
#
# Not part of ctest (about (frames / 10 Hz + 20 s) per fleet size). docs/evaluation/service.md.
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
ROBOTS="1 2 3 4"
FRAMES=300
SEED=1
JSON=""
SERVER_ARGS=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --robots) ROBOTS=$2; shift 2 ;;
    --frames) FRAMES=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --json) JSON=$2; shift 2 ;;
    --server-args) SERVER_ARGS=$2; shift 2 ;;  # hybridmapd options beyond the defaults
    *) echo "realtime_lag: unknown option $1" >&2; exit 2 ;;
  esac
done
cd "$(dirname "$0")/.."
NAME=realtime_lag
source bench/fleet_lib.sh

printf '%-7s %-12s %10s %9s %9s %9s\n' robots robot registered p50_s p99_s max_s
ROWS="$WORK/rows.txt"
: >"$ROWS"
for n in $ROBOTS; do
  dir="$WORK/n$n"
  mkdir -p "$dir"
  # shellcheck disable=SC2086  # the options are words
  start_server "$dir" $SERVER_ARGS
  "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor sr4000 --planar-laser \
    --frames "$FRAMES" --seed "$SEED" --server "$ADDR" --map lab --create-map --robots "$n" \
    --realtime >"$dir/simulate.log" 2>&1 ||
    { echo "realtime_lag: simulate failed for $n robots:" >&2; tail -5 "$dir/simulate.log" >&2; exit 1; }
  stop_server
  # "sim_robot_1 registration lag: 598 of 600 scans registered, p50 0.210 s, p99 0.840 s, max 1.2 s"
  /usr/bin/python3 - "$n" "$dir/simulate.log" >>"$ROWS" <<'EOF'
import re, sys
n, log = sys.argv[1], sys.argv[2]
pattern = re.compile(r"(\S+) registration lag: (\d+) of (\d+) scans registered, p50 ([\d.]+) s, "
                     r"p99 ([\d.]+) s, max ([\d.]+) s")
found = 0
for line in open(log):
    m = pattern.search(line)
    if m:
        found += 1
        print(n, *m.groups())
if found != int(n):
    sys.exit(f"realtime_lag: {found} lag lines for {n} robots in {log}")
EOF
  awk -v n="$n" '$1 == n { printf "%-7s %-12s %5s/%-4s %9s %9s %9s\n", $1, $2, $3, $4, $5, $6, $7 }' "$ROWS"
done

if [[ -n "$JSON" ]]; then
  /usr/bin/python3 - "$ROWS" "$JSON" "$FRAMES" "$SEED" <<'EOF'
import json, sys
rows, out, frames, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
result = {"bench": "realtime_lag", "frames": frames, "seed": seed, "rows": []}
for line in open(rows):
    n, robot, registered, total, p50, p99, worst = line.split()
    result["rows"].append({"robots": int(n), "robot": robot, "registered": int(registered),
                           "scans": int(total), "p50_s": float(p50), "p99_s": float(p99),
                           "max_s": float(worst)})
json.dump(result, open(out, "w"), indent=1)
EOF
fi
