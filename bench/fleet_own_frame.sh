#!/usr/bin/env bash
# A fleet that shares one map without knowing where it is, through the real processes with the
# defaults a user gets: `hybridmap simulate --fleet FILE` (default sim/fleets/lab_four_own.json:
# four SR4000 + planar-laser robots on the lab's four routes, odometry at their own origins,
# seeing each other; --people adds the lab's people) → the four runs uploaded at once into one
# fresh hybridmapd (`hybridmap upload --wait-registered`, own frame from each run) → every
# robot's trajectory (`hybridmap map trajectory --json`). Nobody gave the map frame, so it is
# scored with ONE rigid alignment (Kabsch in the plane, x y yaw) of all robots' registered poses
# to their ground truth: per robot, registered / total, ATE after that one alignment, max error;
# and how long each robot was held (drive time to the scan that localised it).
#
#   bench/fleet_own_frame.sh [BUILD_DIR] [--fleet FILE] [--people] [--seed S]
#                            [--odom-slip-every M] [--sequential]
# --odom-slip-every: the robots' wheels slip (10 cm, 3°) on average every M metres driven.
# Not part of ctest (minutes).
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
FLEET=sim/fleets/lab_four_own.json
SIM_EXTRA=()
PARALLEL=1
while [[ $# -gt 0 ]]; do
  case "$1" in
    --fleet) FLEET=$2; shift 2 ;;
    --people) SIM_EXTRA+=(--people); shift ;;
    --seed) SIM_EXTRA+=(--seed "$2"); shift 2 ;;
    --odom-slip-every) SIM_EXTRA+=(--odom-slip-every "$2"); shift 2 ;;
    --sequential) PARALLEL=0; shift ;;
    *) echo "fleet_own_frame: unknown argument $1" >&2; exit 2 ;;
  esac
done
NAME=fleet-own
# shellcheck source=bench/fleet_lib.sh
source "$(dirname "$0")/fleet_lib.sh"

"$HYBRIDMAP" simulate --scene sim/scenes/lab.json --fleet "$FLEET" "${SIM_EXTRA[@]}" \
  --out "$WORK/f" >/dev/null
start_server "$WORK/f"
"$HYBRIDMAP" map create --server "$ADDR" lab >/dev/null
ROBOTS=$(/usr/bin/python3 -c 'import json,sys; print(" ".join(r["id"] + ":" + r["dir"] for r in json.load(open(sys.argv[1]))["robots"]))' "$WORK/f/fleet.json")
PIDS=()
for SPEC in $ROBOTS; do
  ID=${SPEC%%:*}
  DIR=${SPEC#*:}
  CMD=("$HYBRIDMAP" upload --server "$ADDR" --map lab --robot "$ID" --wait-registered
       --registration-timeout 900 "$WORK/f/$DIR")
  if [[ $PARALLEL == 1 ]]; then
    "${CMD[@]}" >"$WORK/f/upload_$ID.log" 2>&1 & PIDS+=($!)
  else
    "${CMD[@]}" >"$WORK/f/upload_$ID.log" 2>&1 || true
  fi
done
for P in "${PIDS[@]}"; do wait "$P" || true; done
settle
ARGS=()
for SPEC in $ROBOTS; do
  ID=${SPEC%%:*}
  DIR=${SPEC#*:}
  "$HYBRIDMAP" map trajectory --server "$ADDR" lab --robot "$ID" --json >"$WORK/f/traj_$ID.json" \
    2>/dev/null
  ARGS+=("$ID" "$WORK/f/traj_$ID.json" "$WORK/f/$DIR/groundtruth.txt")
done
stop_server
/usr/bin/python3 - "${ARGS[@]}" <<'PY'
import json, math, sys
import numpy as np
args = sys.argv[1:]
robots = []
for i in range(0, len(args), 3):
    rid, traj, truth = args[i:i + 3]
    poses = json.load(open(traj))["poses"]
    gt = [list(map(float, l.split())) for l in open(truth) if l.strip() and not l.startswith("#")]
    # The trajectory lists the laser scan and the 3D scan of each stamp; match by stamp.
    by_stamp = {int(round(g[0] * 1e9)): g for g in gt}
    robots.append((rid, poses, by_stamp))
def yaw(q):
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
src, dst = [], []
for rid, poses, gt in robots:
    for p in poses:
        g = gt.get(p["stamp_ns"])
        if p["state"] == "registered" and g is not None:
            src.append(p["t"][:2]); dst.append(g[1:3])
src, dst = np.array(src), np.array(dst)
ms, md = src.mean(0), dst.mean(0)
u, _, vt = np.linalg.svd((src - ms).T @ (dst - md))
d = np.sign(np.linalg.det(vt.T @ u.T))
R = vt.T @ np.diag([1, d]) @ u.T
t = md - R @ ms
rot = math.atan2(R[1, 0], R[0, 0])
print(f"one alignment of {len(src)} registered poses: rotation {math.degrees(rot):.3f} deg, translation ({t[0]:.3f}, {t[1]:.3f}) m")
print(f"{'robot':6} {'registered':>12} {'ate_m':>8} {'max_m':>8} {'held_s':>7}")
for rid, poses, gt in robots:
    errs, first, total = [], None, 0
    for p in poses:
        g = gt.get(p["stamp_ns"])
        if g is None:
            continue
        total += 1
        if p["state"] != "registered":
            continue
        e = np.linalg.norm(R @ np.array(p["t"][:2]) + t - np.array(g[1:3]))
        errs.append(e)
        if first is None or p["version"] < first["version"]:
            first = p
    stamps = sorted(gt)
    held = (first["stamp_ns"] - stamps[0]) * 1e-9 if first else float("nan")
    ate = math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else float("nan")
    print(f"{rid:6} {len(errs):>5}/{total:<6} {ate:8.4f} {max(errs) if errs else float('nan'):8.4f} {held:7.1f}")
PY
