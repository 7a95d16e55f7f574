// hybridmapd's options: typed, with defaults and units in their names, parsed once at start-up.
//
// Sources, later ones winning: built-in defaults, the YAML config file (--config), command-line
// flags. A config key that is not listed here is an error, never silently ignored.
#ifndef HYBRIDMAP_SERVICE_DAEMON_OPTIONS_H_
#define HYBRIDMAP_SERVICE_DAEMON_OPTIONS_H_

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "engine/ingest_limits.h"
#include "engine/map_worker.h"
#include "service/query_lane.h"

namespace hybridmap::service {

inline constexpr int kDefaultMallocTrimThresholdMb = 64;
inline constexpr int kMaxMallocTrimThresholdMb = 1024;  // mallopt takes an int
// The mmap threshold set with a trim threshold: above glibc's ceiling (32 MiB) mallopt fails.
inline constexpr int kMallocMmapThresholdBytes = 4 << 20;

struct DaemonOptions {
  std::string listen = "127.0.0.1:50051";  // host:port; port 0 picks a free one
  std::string db = "hybridmap.sqlite";     // SQLite file, created when absent
  // PostgreSQL instead of SQLite (docs/storage.md, "PostgreSQL"): a libpq URI,
  // postgres://user@host:port/database or postgresql://... Empty: the SQLite file `db`. Exclusive
  // with an explicit db (key db or --db): `db_given` records one.
  std::string store;
  bool db_given = false;
  std::string port_file;           // when set, the bound port is written here
  std::string log_level = "info";  // trace|debug|info|warn|error
  // "full": an acknowledged scan survives power loss; "normal": survives a crash of hybridmapd.
  std::string durability = "full";
  int shutdown_grace_ms = 2000;  // in-flight calls get this long after SIGTERM
  // The hybrid pass: the built-in model library (a models/ directory with library.json; empty:
  // none, only uploaded models are recognised), whether the background pass runs, and how long
  // it waits after a registration commit for more to coalesce.
  std::string models_dir;
  bool hybrid_pass = true;
  // Moving things' points leave the LOD 0 tiles once later scans see through them
  // (engine::MapWorkerOptions::clear_free_space); off: every registered point stays.
  bool clear_free_space = true;
  // Registration: scans a map's worker takes from its queue at most per committed version
  // (engine::MapWorkerOptions::max_batch_scans, 1..1024). Which scans fall into one batch depends
  // on when they arrive; 1 makes every scan its own version (reproducible maps, for tests).
  int max_batch_scans = static_cast<int>(engine::kDefaultMaxBatchScans);
  int hybrid_settle_ms = 1000;
  // WatchMap: commits made by this process wake watchers at once; the store is also polled this
  // often for commits made by another process on the same database file.
  int watch_poll_ms = 20;
  // The query lane (docs/query.md, "Ingest before reads"): query RPCs run on this many threads
  // (at most this many at once, the rest queued; 0: inline on gRPC's threads, all at once), each
  // this much below the daemon's CPU priority (nice), so that readers do not starve ingest.
  int query_threads = kDefaultQueryThreads;
  int query_nice_increment = kDefaultQueryNiceIncrement;
  // GetTiles / QueryRegion steps run right on gRPC's callback threads while the writer is idle
  // (no scan message for a moment, no registration outstanding) and nothing is queued: the lane's
  // hand-off is paid only while there is a writer to yield to.
  bool query_inline_when_idle = true;
  // While the writer is busy, the lane threads use at most this share of one core (0 < s <= 1;
  // 1: no cap, only the lower priority).
  double query_share_while_writing = kDefaultQueryShareWhileWriting;
  // gRPC's sync server: a handler thread that finishes a call goes back to polling only while
  // fewer than this many threads poll, otherwise it exits (and the next call spawns a new one).
  // gRPC's default, 2, made a thread per call under concurrent reads (docs/query.md).
  int grpc_max_pollers = 64;
  // glibc malloc: free memory at the top of a heap is returned to the kernel only above this many
  // MiB (and blocks up to 4 MiB come from the heaps, not from mmap). glibc's default (128 KiB,
  // raised dynamically) made every 50-100 KB tile answer return its buffers with madvise/brk and
  // fault them in again: a third of the server's CPU per call (docs/query.md). 0: glibc's defaults.
  int malloc_trim_threshold_mb = kDefaultMallocTrimThresholdMb;
  engine::IngestLimits limits;
  // Security (docs/security.md). The first admin token: this file's content (trimmed), else
  // $HYBRIDMAP_ADMIN_TOKEN; with one configured (or any token stored) every call needs a token.
  std::string admin_token_file;
  // TLS: the server's PEM certificate chain and private key (both or neither), and a PEM CA
  // bundle whose certificates clients must present (mutual TLS). Re-read from disk while serving
  // (every kTlsRefreshIntervalS), so replaced files take effect without dropping streams.
  std::string tls_cert;
  std::string tls_key;
  std::string tls_client_ca;
  // Listening beyond loopback needs TLS and tokens; `insecure` allows it without them.
  bool insecure = false;
  // Where Admin.Backup writes its copies (created when absent); empty: "<db>.backups" (SQLite),
  // none (PostgreSQL, whose store refuses backups: pg_dump).
  std::string backup_dir;
  // Rows of the audit trail kept (the oldest are dropped beyond).
  int64_t audit_keep_rows = 100'000;
  // Refused calls recorded per second at most (more are counted into the next row).
  int audit_refusals_per_second = 20;
  // Ingest streams one token may have open at once, with authentication on (0: no limit). A
  // robot needs one; over it StreamScans is RESOURCE_EXHAUSTED with a retry hint.
  int max_streams_per_token = 16;
  // WatchMap streams one token may have open at once, with authentication on (0: no limit),
  // apart from its ingest streams; over it WatchMap is RESOURCE_EXHAUSTED with a retry hint.
  int max_watchers_per_token = 8;
  // Scans one token may upload per second, with authentication on (0: no limit), in bursts of
  // max_scan_burst_per_token (0: one second's worth); a scan over it is RESOURCE_EXHAUSTED with
  // the wait until it would pass, and the uploader resumes after it. A live robot sends at most
  // ~30 (an SR4000 frame and a laser scan each 1/15 s); uploading a recording sends as fast as
  // the server stores, hence no limit by default.
  double max_scans_per_second_per_token = 0.0;
  int max_scan_burst_per_token = 0;
  // Scan payload bytes one token may upload in 24 h (a window sliding by the hour), with
  // authentication on (0: no limit); in memory: a restart resets it (docs/security.md).
  int64_t max_ingest_bytes_per_day_per_token = 0;
};

inline constexpr int kTlsRefreshIntervalS = 5;

// Reads a YAML mapping whose keys are DaemonOptions fields (listen, db, store, port_file,
// log_level, durability, shutdown_grace_ms, models_dir, hybrid_pass, hybrid_settle_ms,
// watch_poll_ms, max_batch_scans, query_threads, query_nice_increment, query_inline_when_idle,
// query_share_while_writing, grpc_max_pollers, malloc_trim_threshold_mb, max_points_per_scan,
// max_scan_bytes, admin_token_file, tls_cert, tls_key, tls_client_ca, insecure, audit_keep_rows,
// audit_refusals_per_second, max_streams_per_token, max_watchers_per_token,
// max_scans_per_second_per_token, max_scan_burst_per_token, max_ingest_bytes_per_day_per_token,
// max_partial_scan_bytes, upload_idle_ms,
// partial_scan_idle_ms, backup_dir) over `base`. INVALID_ARGUMENT
// naming the key for unknown keys, wrong types or out-of-range values.
absl::StatusOr<DaemonOptions> LoadDaemonConfig(const std::string& path, DaemonOptions base);

// INVALID_ARGUMENT unless `listen` is host:port with a port of 0..65535.
absl::Status ValidateListenAddress(const std::string& listen);
// Checks value ranges (and the listen address); called after all sources are merged.
absl::Status ValidateDaemonOptions(const DaemonOptions& options);

// Applies malloc_trim_threshold_mb to this process's glibc malloc (mallopt M_TRIM_THRESHOLD and
// M_MMAP_THRESHOLD; nothing for 0). Call once at start-up. INTERNAL when mallopt refuses.
absl::Status ApplyMallocOptions(const DaemonOptions& options);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_DAEMON_OPTIONS_H_
