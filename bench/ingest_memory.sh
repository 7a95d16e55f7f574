#!/usr/bin/env bash
# Server memory over a long continuous run: N simulated SR4000 frames (default 1000) streamed into
# a fresh hybridmapd by the real client, every frame registered; the server's resident memory
# sampled every 0.5 s. Prints the peak RSS after each quarter of the upload and at the end, and
# the end-to-end rate. Bounded memory = the peak stops growing once the rolling local map and the
# worker's queue are full (the map itself lives in SQLite, not in memory).
#
#   bench/ingest_memory.sh [BUILD_DIR] [FRAMES]       (not part of ctest; minutes)
set -euo pipefail
BUILD_DIR=${1:-build}
FRAMES=${2:-1000}
HYBRIDMAPD="$BUILD_DIR/server/hybridmapd"
HYBRIDMAP="$BUILD_DIR/cli/hybridmap"
for bin in "$HYBRIDMAPD" "$HYBRIDMAP"; do
  [[ -x "$bin" ]] || { echo "ingest_memory: $bin is missing; build first" >&2; exit 1; }
done
WORK=$(mktemp -d "${TMPDIR:-/tmp}/hybridmap-ingest-memory.XXXXXX")
cleanup() {
  [[ -n "${SERVER_PID:-}" ]] && kill "$SERVER_PID" 2>/dev/null || true
  [[ -n "${SAMPLER_PID:-}" ]] && kill "$SAMPLER_PID" 2>/dev/null || true
  rm -rf "$WORK"
}
trap cleanup EXIT

echo "== simulate $FRAMES SR4000 frames"
"$HYBRIDMAP" simulate --scene sim/scenes/lab.json --sensor sr4000 --frames "$FRAMES" --seed 1 \
  --out "$WORK/run" >/dev/null

"$HYBRIDMAPD" --listen 127.0.0.1:0 --db "$WORK/map.sqlite" --port-file "$WORK/port" \
  --log-level warn &
SERVER_PID=$!
for _ in $(seq 1 200); do [[ -s "$WORK/port" ]] && break; sleep 0.05; done
[[ -s "$WORK/port" ]] || { echo "ingest_memory: hybridmapd did not start" >&2; exit 1; }
ADDR="127.0.0.1:$(cat "$WORK/port")"

# VmRSS samples (kB), one per line, until the server exits.
( while kill -0 "$SERVER_PID" 2>/dev/null; do
    awk '/^VmRSS/ {print $2}' "/proc/$SERVER_PID/status" 2>/dev/null || true
    sleep 0.5
  done ) > "$WORK/rss" &
SAMPLER_PID=$!

"$HYBRIDMAP" map create --server "$ADDR" bench >/dev/null
START=$(date +%s.%N)
"$HYBRIDMAP" upload --server "$ADDR" --map bench --robot bench --sensor sr4000 \
  --wait-registered --registration-timeout 600 "$WORK/run"
END=$(date +%s.%N)
HWM=$(awk '/^VmHWM/ {print $2}' "/proc/$SERVER_PID/status")
kill "$SAMPLER_PID" 2>/dev/null || true
SAMPLER_PID=
"$HYBRIDMAP" map info --server "$ADDR" bench --json

awk -v frames="$FRAMES" -v hwm="$HWM" -v start="$START" -v end="$END" '
  { rss[NR] = $1 }
  END {
    n = NR
    for (q = 1; q <= 4; ++q) {
      peak = 0
      for (i = 1; i <= int(n * q / 4); ++i) if (rss[i] > peak) peak = rss[i]
      printf "peak RSS after %d%% of the run: %.1f MB\n", q * 25, peak / 1024
    }
    secs = end - start
    printf "server VmHWM %.1f MB; %d frames in %.1f s: %.1f frames/s end to end\n",
           hwm / 1024, frames, secs, frames / secs
  }' "$WORK/rss"
