# Shared by the fleet benches (sourced, not run): the binaries, a scratch directory removed on
# exit (kept, and named, when KEEP_WORK=1), a hybridmapd on a free loopback port (its log in
# DIR/server.log at SERVER_LOG_LEVEL, default warn), and waiting until the worker's retries of
# refused scans have settled. Expects BUILD_DIR and NAME (for messages).
HYBRIDMAPD="$BUILD_DIR/server/hybridmapd"
HYBRIDMAP="$BUILD_DIR/cli/hybridmap"
for bin in "$HYBRIDMAPD" "$HYBRIDMAP"; do
  [[ -x "$bin" ]] || { echo "$NAME: $bin is missing; build first" >&2; exit 1; }
done
WORK=$(mktemp -d "${TMPDIR:-/tmp}/hybridmap-$NAME.XXXXXX")
cleanup() {
  [[ -n "${SERVER_PID:-}" ]] && kill "$SERVER_PID" 2>/dev/null || true
  if [[ "${KEEP_WORK:-0}" == 1 ]]; then echo "$NAME: work kept in $WORK" >&2; else rm -rf "$WORK"; fi
}
trap cleanup EXIT

# start_server DIR [hybridmapd options...]: a fresh hybridmapd on DIR/map.sqlite; sets SERVER_PID
# and ADDR.
start_server() {
  local dir=$1
  shift
  rm -f "$dir/port"
  "$HYBRIDMAPD" --listen 127.0.0.1:0 --db "$dir/map.sqlite" --port-file "$dir/port" \
    --log-level "${SERVER_LOG_LEVEL:-warn}" "$@" 2>>"$dir/server.log" &
  SERVER_PID=$!
  for _ in $(seq 1 200); do [[ -s "$dir/port" ]] && break; sleep 0.05; done
  [[ -s "$dir/port" ]] || { echo "$NAME: hybridmapd did not start" >&2; exit 1; }
  ADDR="127.0.0.1:$(cat "$dir/port")"
}

stop_server() {
  kill "$SERVER_PID"
  wait "$SERVER_PID" 2>/dev/null || true
  SERVER_PID=
}

# settle: until map lab's registered count and version are the same for SETTLE_S seconds (15),
# polled every 0.5 s, at most 4 min. The worker retries refused scans after the uploads' last batch
# and commits them in one version once the whole retry pass is done: a retry pass verified from
# several starts takes seconds per scan (3.4 s for two scans, lab route 2 joining route 0), so a
# shorter quiet period scores the scans before their retries land.
settle() {
  local last="" quiet=0 now
  local needed=$(( ${SETTLE_S:-15} * 2 ))
  for _ in $(seq 1 480); do
    now=$("$HYBRIDMAP" map info --server "$ADDR" lab --json |
          /usr/bin/python3 -c 'import json,sys; j=json.load(sys.stdin); print(j["registered"], j["version"])')
    if [[ "$now" == "$last" ]]; then quiet=$((quiet + 1)); else quiet=0; last=$now; fi
    [[ $quiet -ge $needed ]] && return 0
    sleep 0.5
  done
}
