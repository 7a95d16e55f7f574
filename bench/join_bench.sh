#!/usr/bin/env bash
# Robots that join a map without knowing where they are, through the real processes with the
# defaults a user gets. The lab is first mapped by its four routes (LMS200, 9 stops, seed 5,
# odometry in the map frame: robots r0..r3). Then N robots boot at random places of the lab's
# routes (random route, place along it, direction; `hybridmap simulate --start-at --reverse
# --length 8 --stops 4 --odom-origin own`) and are uploaded one at a time (`hybridmap upload
# --wait-registered`, which takes --own-odom-frame from the run). Each joining robot's trajectory
# (`hybridmap map trajectory --json`) is scored against its ground truth: localised right when
# every registered stop is within 5 cm / 2°, a wrong merge when any registered stop is farther
# than 10 cm / 2°. Time to localise: the drive time from the robot's first stop to the stop that
# localised it (the first registered in map versions; its held stops are registered after it).
# Then the twin-rooms scene: route 1 maps it, routes 0 and 2 boot inside one of the two identical
# rooms with their own odometry; a wrong merge there is a robot merged into the other room.
#
#   bench/join_bench.sh [BUILD_DIR] [--starts N] [--seed S]
# Not part of ctest (minutes); the suite's tests are OwnFrameTest.* (mapping_test) and
# FleetE2ETest.RobotsThatDoNotKnowWhereTheyAreAreLocalisedThenMerged.
set -euo pipefail
BUILD_DIR=build
if [[ $# -gt 0 && "$1" != --* ]]; then BUILD_DIR=$1; shift; fi
STARTS=20
SEED=1
while [[ $# -gt 0 ]]; do
  case "$1" in
    --starts) STARTS=$2; shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    *) echo "join_bench: unknown argument $1" >&2; exit 2 ;;
  esac
done
NAME=join
# shellcheck source=bench/fleet_lib.sh
source "$(dirname "$0")/fleet_lib.sh"

# score RUN_DIR ROBOT MAP: one line "right|wrong|loose|held localising_index time_s max_m max_deg
# registered/total" from the robot's trajectory against the run's ground truth.
score() {
  "$HYBRIDMAP" map trajectory --server "$ADDR" "$3" --robot "$2" --json >"$WORK/traj.json" \
    2>/dev/null
  /usr/bin/python3 - "$1" "$WORK/traj.json" <<'EOF'
import json, math, sys
run, traj = sys.argv[1], json.load(open(sys.argv[2]))
truth = [list(map(float, l.split())) for l in open(run + "/groundtruth.txt") if l.strip() and not l.startswith("#")]
poses = traj["poses"]
def angle(q1, q2):
    d = abs(sum(a * b for a, b in zip(q1, q2)))
    return 2 * math.degrees(math.acos(min(1.0, d)))
first, max_m, max_deg, registered = -1, 0.0, 0.0, 0
for i, p in enumerate(poses):
    if p["state"] != "registered":
        continue
    registered += 1
    t = truth[i]
    off = math.dist(p["t"], t[1:4])
    deg = angle(p["q"], t[4:8])
    max_m, max_deg = max(max_m, off), max(max_deg, deg)
    if first < 0 or p["version"] < poses[first]["version"]:
        first = i
if registered == 0:
    verdict = "held"
elif max_m > 0.10 or max_deg > 2.0:
    verdict = "wrong"
elif max_m <= 0.05 and max_deg <= 2.0:
    verdict = "right"
else:
    verdict = "loose"
time_s = (truth[first][0] - truth[0][0]) if first >= 0 else float("nan")
print(f"{verdict} {first} {time_s:.1f} {max_m:.4f} {max_deg:.3f} {registered}/{len(poses)}")
EOF
}

mkdir -p "$WORK/m"
start_server "$WORK/m"
"$HYBRIDMAP" map create --server "$ADDR" lab >/dev/null
for K in 0 1 2 3; do
  "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --seed 5 --robot "$K" \
    --stops 9 --out "$WORK/m/map$K" >/dev/null 2>&1
  "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot "r$K" --sensor lms200 \
    --wait-registered --registration-timeout 900 "$WORK/m/map$K" >/dev/null 2>&1
done
settle
echo "# join bench: the lab mapped by its 4 routes; $STARTS robots boot at random places (seed $SEED)"
printf "%-4s %-5s %8s %-7s %-8s %5s %7s %8s %8s %8s %6s\n" n route start_m reverse verdict local time_s max_m max_deg regist wall_s
read -r -a STARTS_OF < <(/usr/bin/python3 - "$STARTS" "$SEED" <<'EOF'
import json, math, random, sys
n, seed = int(sys.argv[1]), int(sys.argv[2])
scene = json.load(open("sim/scenes/lab.json"))
paths = [scene["robot"]["path"]] + scene["robot"]["extra_paths"]
rng = random.Random(seed)
out = []
for _ in range(n):
    k = rng.randrange(len(paths))
    length = sum(math.dist(a, b) for a, b in zip(paths[k], paths[k][1:]))
    out.append(f"{k}:{rng.uniform(0, max(0.0, length - 8.0)):.2f}:{rng.randrange(2)}")
print(" ".join(out))
EOF
)
I=0
for SPEC in "${STARTS_OF[@]}"; do
  I=$((I + 1))
  IFS=: read -r K AT REV <<<"$SPEC"
  REV_ARGS=()
  [[ $REV == 1 ]] && REV_ARGS=(--reverse)
  RUN="$WORK/m/join$I"
  "$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor lms200 --seed $((100 + I)) \
    --robot "$K" --start-at "$AT" "${REV_ARGS[@]}" --length 8 --stops 4 --odom-origin own \
    --out "$RUN" >/dev/null 2>&1
  T0=$(date +%s.%N)
  "$HYBRIDMAP" upload --server "$ADDR" --map lab --robot "j$I" --sensor lms200 \
    --wait-registered --registration-timeout 900 "$RUN" >"$WORK/m/upload$I.log" 2>&1 || true
  WALL=$(/usr/bin/python3 -c "import time; print('%.1f' % (time.time() - $T0))")
  read -r VERDICT FIRST TIME MAXM MAXD REG < <(score "$RUN" "j$I" lab)
  printf "%-4s %-5s %8s %-7s %-8s %5s %7s %8s %8s %8s %6s\n" "$I" "$K" "$AT" "$REV" \
    "$VERDICT" "$FIRST" "$TIME" "$MAXM" "$MAXD" "$REG" "$WALL"
done
stop_server

echo "# twin rooms: route 1 maps the scene; routes 0 and 2 boot inside room A / room B"
mkdir -p "$WORK/t"
start_server "$WORK/t"
"$HYBRIDMAP" map create --server "$ADDR" twin >/dev/null
"$HYBRIDMAP" simulate --scene sim/scenes/twin_rooms.json --sensor lms200 --seed 5 --robot 1 \
  --stops 25 --out "$WORK/t/map" >/dev/null 2>&1
"$HYBRIDMAP" upload --server "$ADDR" --map twin --robot mapper --sensor lms200 \
  --wait-registered --registration-timeout 900 "$WORK/t/map" >/dev/null 2>&1
for K in 0 2; do
  "$HYBRIDMAP" simulate --scene sim/scenes/twin_rooms.json --sensor lms200 --seed $((7 + K)) \
    --robot "$K" --stops 10 --odom-origin own --out "$WORK/t/join$K" >/dev/null 2>&1
  "$HYBRIDMAP" upload --server "$ADDR" --map twin --robot "t$K" --sensor lms200 \
    --wait-registered --registration-timeout 900 "$WORK/t/join$K" >/dev/null 2>&1 || true
  echo "twin route $K: $(score "$WORK/t/join$K" "t$K" twin)"
done
stop_server
