#!/usr/bin/env bash
# `cmake --install` into a temporary prefix, then the installed programs from outside the source
# tree with no data flags (issue 20): `hybridmap simulate` finds its scene, `hybridmapd --listen
# --db` finds the model library and recognises objects of a simulated stop (with `--models none`
# it recognises none), `hybridmap web` serves the page and three.js.
# Usage: install_test.sh BUILD_DIR            (cmake --install BUILD_DIR --prefix TMP/prefix)
#        install_test.sh --deb FILE.deb       (the package of `make package`, unpacked as /usr)
set -euo pipefail
DEB=""
if [[ $1 == --deb ]]; then
  DEB=$(realpath "$2")
else
  BUILD=$(cd "$1" && pwd)
fi
TMP=$(mktemp -d)
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  rm -rf "$TMP"
}
trap cleanup EXIT
unset HYBRIDMAP_DATA_DIR HYBRIDMAP_MODELS HYBRIDMAP_SERVER
fail() { echo "FAIL: $*" >&2; exit 1; }

if [[ -n $DEB ]]; then
  dpkg-deb -x "$DEB" "$TMP/root"
  PREFIX="$TMP/root/usr"
  [[ -f "$TMP/root/lib/systemd/system/hybridmapd.service" || -f "$PREFIX/lib/systemd/system/hybridmapd.service" ]] ||
    fail "no systemd unit in the package"
else
  cmake --install "$BUILD" --prefix "$TMP/prefix" >/dev/null
  PREFIX="$TMP/prefix"
fi
BIN="$PREFIX/bin"
cd "$TMP"  # not the source tree, not the build tree
[[ -f "$PREFIX/share/hybridmap/models/library.json" ]] || fail "models not installed"

"$BIN/hybridmap" simulate --stops 1 --seed 1 --out run 2>/dev/null || fail "simulate found no scene"
echo "ok   the installed simulate finds its scene"

wait_port() {
  for _ in $(seq 1 200); do [[ -s "$1" ]] && return 0; sleep 0.05; done
  fail "$2 did not start"
}
json_field() { /usr/bin/python3 -c "import json,sys; print(json.load(sys.stdin)$1)"; }

# Writes to NAME.objects the number of objects an installed hybridmapd started with `$@`
# recognises after one uploaded stop.
objects_with() {
  local name=$1
  shift
  "$BIN/hybridmapd" --listen 127.0.0.1:0 --db "$name.sqlite" --port-file "$name.port" \
    --log-level error --hybrid-settle-ms 100 "$@" >"$name.log" 2>&1 &
  PIDS+=($!)
  wait_port "$name.port" hybridmapd
  local addr="127.0.0.1:$(cat "$name.port")"
  "$BIN/hybridmap" map create --server "$addr" lab >/dev/null
  "$BIN/hybridmap" upload --server "$addr" --map lab --robot r1 --sensor lms200 \
    --wait-registered run >/dev/null 2>&1
  for _ in $(seq 1 240); do
    [[ $("$BIN/hybridmap" map info --server "$addr" lab --json | json_field '["hybrid_current"]') == True ]] &&
      break
    sleep 0.25
  done
  "$BIN/hybridmap" objects --server "$addr" lab --json 2>/dev/null | json_field '.__len__()' \
    >"$name.objects"
}

objects_with default
objects_with none --models none
with_default=$(cat default.objects)
without=$(cat none.objects)
[[ $with_default -gt 0 && $without -eq 0 ]] ||
  fail "objects recognised: $with_default with the default library, $without with --models none"
echo "ok   the installed hybridmapd recognises $with_default objects with no --models ($without with --models none)"

"$BIN/hybridmap" web --server 127.0.0.1:1 --listen 127.0.0.1:0 --port-file web.port >web.log 2>&1 &
PIDS+=($!)
wait_port web.port "hybridmap web"
WEB="http://127.0.0.1:$(cat web.port)"
for path in / /viewer.js /vendor/three/build/three.module.min.js /vendor/draco3d/draco_decoder.wasm; do
  code=$(curl -s -o /dev/null -w '%{http_code}' "$WEB$path")
  [[ $code == 200 ]] || fail "the installed web gateway answers $path with $code"
done
echo "ok   the installed web gateway serves the page, three.js and the Draco decoder"
