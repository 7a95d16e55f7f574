#!/usr/bin/env bash
# Moving things' trails in the 3D map, through the real processes: a fleet with people
# (`hybridmap simulate --fleet FLEET --people`, default bench/trail_fleet.json: the twin rooms' mapper and joiner, who see
# each other, and the person walking the corridor's branch) uploaded robot by robot into a fresh
# hybridmapd (`--models models`), once with `--clear-free-space off` (naive accumulation: every
# registered point stays) and once with the default (on); each time one full hybrid pass, the
# LOD 0 points exported (`map export --lod 0`) and counted by bench/trail_count.py: points inside
# the volumes the people and the other robots swept (not within 5 cm of a static surface of the
# truth), and the library objects recognised (same model within 0.3 m of the truth).
#
#   bench/trail_bench.sh [BUILD_DIR] [--scene FILE] [--fleet FILE] [--seed N] [--modes "off on"]
#                        [--keep DIR]
#
# Prints one line per mode and the ratio. Not part of ctest (~5 min); the suite's tests are
# mapping/geometry/free_space_test.cc (FreeSpaceTest.*). docs/mapping.md, "Moving things".
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
SCENE=sim/scenes/twin_rooms.json
FLEET=bench/trail_fleet.json
SEED=1
MODES="off on"
KEEP=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --scene) SCENE=$2; shift 2 ;;
    --fleet) FLEET=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    --modes) MODES=$2; shift 2 ;;
    --keep) KEEP=$2; shift 2 ;;  # copy each mode's counts, objects and LOD 0 export there
    *) echo "trail_bench: unknown option $1" >&2; exit 2 ;;
  esac
done
cd "$(dirname "$0")/.."
NAME=trail_bench
source bench/fleet_lib.sh

"$HYBRIDMAP" simulate --scene "$SCENE" --fleet "$FLEET" --people --seed "$SEED" \
  --out "$WORK/run" >/dev/null
ROBOTS=$(/usr/bin/python3 -c 'import json,sys; print(" ".join(r["id"] + ":" + r["dir"] for r in json.load(open(sys.argv[1]))["robots"]))' "$WORK/run/fleet.json")
declare -A TRAIL
printf "%-6s %10s %10s %10s %8s %12s %s\n" mode map_points static in_volume trail objects "upload s"
for MODE in $MODES; do
  mkdir -p "$WORK/$MODE"
  start_server "$WORK/$MODE" --models models --clear-free-space "$MODE"
  "$HYBRIDMAP" map create --server "$ADDR" lab >/dev/null
  START=$(date +%s.%N)
  for R in $ROBOTS; do
    "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot "${R%%:*}" --wait-registered \
      --registration-timeout 300 "$WORK/run/${R#*:}" >"$WORK/$MODE/upload_${R%%:*}.log" 2>&1 || true
  done
  settle
  UPLOAD_S=$(/usr/bin/python3 -c "import sys; print('%.0f' % (float(sys.argv[2]) - float(sys.argv[1])))" "$START" "$(date +%s.%N)")
  "$HYBRIDMAP" map rebuild-hybrid --server "$ADDR" lab --wait >/dev/null
  "$HYBRIDMAP" objects --server "$ADDR" lab --json >"$WORK/$MODE/objects.json"
  "$HYBRIDMAP" map export --server "$ADDR" lab "$WORK/$MODE/lod0.ply" --lod 0 >/dev/null
  stop_server
  if [[ -n "$KEEP" ]]; then
    mkdir -p "$KEEP/$MODE" && cp "$WORK/$MODE"/{objects.json,lod0.ply,server.log} "$KEEP/$MODE/"
    [[ -d "$KEEP/run" ]] || cp -r "$WORK/run" "$KEEP/run"
  fi
  /usr/bin/python3 bench/trail_count.py "$WORK/run" "$WORK/$MODE/lod0.ply" \
    --objects "$WORK/$MODE/objects.json" >"$WORK/$MODE/count.json"
  /usr/bin/python3 - "$MODE" "$UPLOAD_S" "$WORK/$MODE/count.json" <<'EOF'
import json, sys
c = json.load(open(sys.argv[3]))
o = c["objects"]
print("%-6s %10d %10d %10d %8d %12s %s" % (sys.argv[1], c["map_points"], c["static_points"], c["in_swept_volumes"],
      c["trail_points"], "%d/%d" % (o["recognised"], o["library_objects"]), sys.argv[2]))
print("       recognised: " + " ".join(o["recognised_ids"]))
EOF
  TRAIL[$MODE]=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["trail_points"])' "$WORK/$MODE/count.json")
done
if [[ -n "${TRAIL[off]:-}" && -n "${TRAIL[on]:-}" ]]; then
  /usr/bin/python3 -c "import sys; on, off = int(sys.argv[1]), int(sys.argv[2]); print('trail with clearing / naive: %d / %d = %.2f %%' % (on, off, 100.0 * on / max(off, 1)))" "${TRAIL[on]}" "${TRAIL[off]}"
fi
