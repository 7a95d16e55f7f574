#!/usr/bin/env bash
# `cmake --install` into a temporary prefix, then the installed programs from outside the source
# tree with no data flags (issue 20): `hybridmap simulate` finds its scene, `hybridmapd --listen
# --db` finds the model library and recognises objects of a simulated stop (with `--models none`
# it recognises none), `hybridmap web` serves the page and three.js.
# Usage: install_test.sh BUILD_DIR            (cmake --install BUILD_DIR --prefix TMP/prefix)
#        install_test.sh --deb FILE.deb       (the package of `make package`, installed by dpkg
#                                              into a temporary root, then removed; run as root)
#        install_test.sh --build-deb BUILD_DIR (cpack makes the package first; ctest install_deb;
#                                              exits 77, skipped, when not root or without dpkg)
set -euo pipefail
DEB=""
if [[ $1 == --deb || $1 == --build-deb ]]; then
  if [[ $(id -u) -ne 0 ]] || ! command -v dpkg >/dev/null; then
    echo "SKIP: dpkg --root needs root and dpkg"
    exit 77
  fi
fi
TMP=$(mktemp -d)
PIDS=()
cleanup() {
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  rm -rf "$TMP"
}
trap cleanup EXIT
if [[ $1 == --deb ]]; then
  DEB=$(realpath "$2")
elif [[ $1 == --build-deb ]]; then
  cpack -G DEB -B "$TMP/cpack" --config "$2/CPackConfig.cmake" >"$TMP/cpack.log" 2>&1 ||
    { echo "FAIL: cpack: $(tail -5 "$TMP/cpack.log")" >&2; exit 1; }
  DEB=$(ls "$TMP"/cpack/hybridmap_*.deb)
  rm -rf "$TMP/cpack/_CPack_Packages"
else
  BUILD=$(cd "$1" && pwd)
fi
unset HYBRIDMAP_DATA_DIR HYBRIDMAP_MODELS HYBRIDMAP_SERVER
fail() { echo "FAIL: $*" >&2; exit 1; }

# A dpkg database in ROOT holding the packages FILE.deb depends on, as this machine has them
# installed (their status stanzas and file lists): dpkg --root then checks the package's Depends
# against them. The libraries themselves stay this machine's, which the programs load.
dpkg_root_with_depends() {
  local root=$1 deb=$2 pkg
  mkdir -p "$root/var/lib/dpkg/info" "$root/var/lib/dpkg/updates" "$root/var/lib/dpkg/triggers" "$root/var/log"
  : >"$root/var/lib/dpkg/status"
  : >"$root/var/lib/dpkg/available"
  for pkg in $(dpkg-deb -f "$deb" Depends | tr ',' '\n' | sed 's/(.*)//; s/|.*//; s/ //g'); do
    if ! dpkg-query -s "$pkg" >/dev/null 2>&1; then  # a virtual package: its provider
      pkg=$(dpkg-query -W -f '${Package}\t${Provides}\n' |
        awk -F'\t' -v want="$pkg" '{ n = split($2, p, ", *"); for (i = 1; i <= n; i++) { sub(/ .*/, "", p[i]); if (p[i] == want) print $1 } }' | head -1)
    fi
    [[ -n $pkg ]] && dpkg-query -s "$pkg" >>"$root/var/lib/dpkg/status" 2>/dev/null ||
      fail "the package depends on a package this machine does not have installed ($pkg)"
    echo >>"$root/var/lib/dpkg/status"
    cp /var/lib/dpkg/info/"$pkg".list /var/lib/dpkg/info/"$pkg":*.list "$root/var/lib/dpkg/info/" 2>/dev/null || true
  done
}

if [[ -n $DEB ]]; then
  # Without its dependencies dpkg refuses it: the Depends field is what is checked.
  mkdir -p "$TMP/bare/var/lib/dpkg/info" "$TMP/bare/var/lib/dpkg/updates" "$TMP/bare/var/log"
  : >"$TMP/bare/var/lib/dpkg/status"
  if dpkg --root="$TMP/bare" -i "$DEB" >"$TMP/bare.log" 2>&1; then fail "dpkg installed it with no dependency present"; fi
  grep -q "dependency problems" "$TMP/bare.log" || fail "dpkg refused it for another reason: $(tail -3 "$TMP/bare.log")"
  ROOT="$TMP/root"
  dpkg_root_with_depends "$ROOT" "$DEB"
  dpkg --root="$ROOT" -i "$DEB" >"$TMP/dpkg.log" 2>&1 || fail "dpkg -i: $(tail -5 "$TMP/dpkg.log")"
  [[ $(dpkg-query --root="$ROOT" -W -f '${Status}' hybridmap) == "install ok installed" ]] ||
    fail "dpkg does not record hybridmap as installed"
  files=$(dpkg-query --root="$ROOT" -L hybridmap)
  grep -qx "/lib/systemd/system/hybridmapd.service\|/usr/lib/systemd/system/hybridmapd.service" <<<"$files" ||
    fail "no systemd unit among the package's files"
  echo "ok   dpkg installs the package into a temporary root (its $(dpkg-deb -f "$DEB" Depends | tr ',' '\n' | wc -l) dependencies as this machine has them; refused without them)"
  PREFIX="$ROOT/usr"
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

if [[ -n $DEB ]]; then
  for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
  PIDS=()
  cd /
  dpkg --root="$ROOT" --purge hybridmap >>"$TMP/dpkg.log" 2>&1 || fail "dpkg --purge: $(tail -5 "$TMP/dpkg.log")"
  left=$(find "$ROOT" -path "$ROOT/var" -prune -o -type f -print)  # dpkg's own files are in var/
  [[ -z $left ]] || fail "files left after dpkg --purge: $(echo "$left" | head -3)"
  echo "ok   dpkg --purge removes every file it installed"
fi
