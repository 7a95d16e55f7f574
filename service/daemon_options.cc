#include "service/daemon_options.h"

#include <malloc.h>
#include <yaml-cpp/yaml.h>

#include <set>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace hybridmap::service {
namespace {

const std::set<std::string>& KnownKeys() {
  static const std::set<std::string> kKeys = {"listen",
                                              "db",
                                              "store",
                                              "port_file",
                                              "log_level",
                                              "durability",
                                              "shutdown_grace_ms",
                                              "max_points_per_scan",
                                              "max_scan_bytes",
                                              "models_dir",
                                              "hybrid_pass",
                                              "clear_free_space",
                                              "max_batch_scans",
                                              "hybrid_settle_ms",
                                              "watch_poll_ms",
                                              "query_threads",
                                              "query_nice_increment",
                                              "query_inline_when_idle",
                                              "query_share_while_writing",
                                              "grpc_max_pollers",
                                              "malloc_trim_threshold_mb",
                                              "admin_token_file",
                                              "tls_cert",
                                              "tls_key",
                                              "tls_client_ca",
                                              "insecure",
                                              "audit_keep_rows",
                                              "audit_refusals_per_second",
                                              "max_streams_per_token",
                                              "max_watchers_per_token",
                                              "max_scans_per_second_per_token",
                                              "max_scan_burst_per_token",
                                              "max_ingest_bytes_per_day_per_token",
                                              "max_partial_scan_bytes",
                                              "upload_idle_ms",
                                              "partial_scan_idle_ms",
                                              "backup_dir"};
  return kKeys;
}

template <typename T>
absl::Status Read(const YAML::Node& node, const std::string& key, const std::string& path, T* out) {
  try {
    *out = node.as<T>();
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": key \"", key, "\" has a value of the wrong type: ", e.what()));
  }
  return absl::OkStatus();
}

// The security keys of the config file (no-op for the others).
absl::Status ReadSecurityKey(const YAML::Node& value, const std::string& key,
                             const std::string& path, DaemonOptions* o) {
  if (key == "admin_token_file") return Read(value, key, path, &o->admin_token_file);
  if (key == "tls_cert") return Read(value, key, path, &o->tls_cert);
  if (key == "tls_key") return Read(value, key, path, &o->tls_key);
  if (key == "tls_client_ca") return Read(value, key, path, &o->tls_client_ca);
  if (key == "insecure") return Read(value, key, path, &o->insecure);
  if (key == "backup_dir") return Read(value, key, path, &o->backup_dir);
  if (key == "audit_keep_rows") return Read(value, key, path, &o->audit_keep_rows);
  if (key == "audit_refusals_per_second") {
    return Read(value, key, path, &o->audit_refusals_per_second);
  }
  if (key == "max_streams_per_token") return Read(value, key, path, &o->max_streams_per_token);
  if (key == "max_watchers_per_token") return Read(value, key, path, &o->max_watchers_per_token);
  if (key == "max_scans_per_second_per_token") {
    return Read(value, key, path, &o->max_scans_per_second_per_token);
  }
  if (key == "max_scan_burst_per_token") {
    return Read(value, key, path, &o->max_scan_burst_per_token);
  }
  if (key == "max_ingest_bytes_per_day_per_token") {
    return Read(value, key, path, &o->max_ingest_bytes_per_day_per_token);
  }
  return absl::OkStatus();
}

// The per-token quotas: 0 is no limit, a negative value an error.
absl::Status ValidateQuotaOptions(const DaemonOptions& o) {
  if (o.max_streams_per_token < 0 || o.max_streams_per_token > 100'000) {
    return absl::InvalidArgumentError("max_streams_per_token must be within 0..100000 (0: none)");
  }
  if (o.max_watchers_per_token < 0 || o.max_watchers_per_token > 100'000) {
    return absl::InvalidArgumentError("max_watchers_per_token must be within 0..100000 (0: none)");
  }
  // (Negated: NaN is out of range too.)
  if (!(o.max_scans_per_second_per_token >= 0.0 &&
        o.max_scans_per_second_per_token <= 1'000'000.0)) {
    return absl::InvalidArgumentError(
        "max_scans_per_second_per_token must be within 0..1000000 (0: no limit)");
  }
  if (o.max_scans_per_second_per_token > 0.0 && o.max_scans_per_second_per_token < 0.001) {
    return absl::InvalidArgumentError(
        "max_scans_per_second_per_token must be at least 0.001 (one scan in 1000 s) or 0 "
        "(no limit)");
  }
  if (o.max_scan_burst_per_token < 0 || o.max_scan_burst_per_token > 1'000'000) {
    return absl::InvalidArgumentError(
        "max_scan_burst_per_token must be within 0..1000000 (0: one second of "
        "max_scans_per_second_per_token)");
  }
  if (o.max_ingest_bytes_per_day_per_token < 0 ||
      o.max_ingest_bytes_per_day_per_token > (int64_t{1} << 60)) {
    return absl::InvalidArgumentError(
        "max_ingest_bytes_per_day_per_token must be within 0..1152921504606846976 (0: no limit)");
  }
  return absl::OkStatus();
}

absl::Status ValidateSecurityOptions(const DaemonOptions& o) {
  if (o.tls_cert.empty() != o.tls_key.empty()) {
    return absl::InvalidArgumentError("tls_cert and tls_key go together: give both or neither");
  }
  if (!o.tls_client_ca.empty() && o.tls_cert.empty()) {
    return absl::InvalidArgumentError(
        "tls_client_ca (mutual TLS) needs TLS: give tls_cert and tls_key too");
  }
  if (o.audit_keep_rows < 1 || o.audit_keep_rows > 100'000'000) {
    return absl::InvalidArgumentError("audit_keep_rows must be within 1..100000000");
  }
  if (o.audit_refusals_per_second < 1 || o.audit_refusals_per_second > 1'000'000) {
    return absl::InvalidArgumentError("audit_refusals_per_second must be within 1..1000000");
  }
  return ValidateQuotaOptions(o);
}

// store: a postgres:// URI, and not together with db.
absl::Status ValidateStore(const DaemonOptions& o) {
  if (o.store.empty()) return absl::OkStatus();
  if (!absl::StartsWith(o.store, "postgres://") && !absl::StartsWith(o.store, "postgresql://")) {
    return absl::InvalidArgumentError(
        absl::StrCat("store \"", o.store,
                     "\" is not a postgres:// or postgresql:// URI (an SQLite file is --db FILE)"));
  }
  if (o.db_given) {
    return absl::InvalidArgumentError(
        "store and db are exclusive: --store postgres://... keeps the maps in PostgreSQL, "
        "--db FILE in an SQLite file; give one of them");
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<DaemonOptions> LoadDaemonConfig(const std::string& path, DaemonOptions base) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    return absl::NotFoundError(absl::StrCat("cannot read config file ", path));
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": not valid YAML: ", e.what()));
  }
  if (root.IsNull()) return base;  // empty file
  if (!root.IsMap()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": expected a mapping of option: value"));
  }
  std::set<std::string> seen;
  for (const auto& entry : root) {
    // A key that is a sequence or a mapping (`[a, b]: 1`) has no string form: as<std::string>()
    // would throw out of here and abort hybridmapd (found by fuzz_daemon_config).
    if (!entry.first.IsScalar()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": a key must be a plain name, not a list or a mapping (line ",
                       entry.first.Mark().line + 1, ")"));
    }
    const std::string key = entry.first.Scalar();
    const YAML::Node& value = entry.second;
    if (KnownKeys().count(key) == 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": unknown key \"", key, "\"; known keys: ", absl::StrJoin(KnownKeys(), ", ")));
    }
    // YAML says keys are unique; yaml-cpp keeps both and the last would silently win.
    if (!seen.insert(key).second) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": key \"", key, "\" is given twice"));
    }
    absl::Status s;
    if (key == "listen") s = Read(value, key, path, &base.listen);
    if (key == "db") {
      s = Read(value, key, path, &base.db);
      base.db_given = true;
    }
    if (key == "store") s = Read(value, key, path, &base.store);
    if (key == "port_file") s = Read(value, key, path, &base.port_file);
    if (key == "log_level") s = Read(value, key, path, &base.log_level);
    if (key == "durability") s = Read(value, key, path, &base.durability);
    if (key == "shutdown_grace_ms") s = Read(value, key, path, &base.shutdown_grace_ms);
    if (key == "max_points_per_scan") s = Read(value, key, path, &base.limits.max_points_per_scan);
    if (key == "max_scan_bytes") s = Read(value, key, path, &base.limits.max_scan_bytes);
    if (key == "max_partial_scan_bytes") {
      s = Read(value, key, path, &base.limits.max_partial_scan_bytes);
    }
    if (key == "upload_idle_ms") s = Read(value, key, path, &base.limits.upload_idle_ms);
    if (key == "partial_scan_idle_ms") {
      s = Read(value, key, path, &base.limits.partial_scan_idle_ms);
    }
    if (key == "models_dir") s = Read(value, key, path, &base.models_dir);
    if (key == "hybrid_pass") s = Read(value, key, path, &base.hybrid_pass);
    if (key == "clear_free_space") s = Read(value, key, path, &base.clear_free_space);
    if (key == "max_batch_scans") s = Read(value, key, path, &base.max_batch_scans);
    if (key == "hybrid_settle_ms") s = Read(value, key, path, &base.hybrid_settle_ms);
    if (key == "watch_poll_ms") s = Read(value, key, path, &base.watch_poll_ms);
    if (key == "query_threads") s = Read(value, key, path, &base.query_threads);
    if (key == "query_nice_increment") s = Read(value, key, path, &base.query_nice_increment);
    if (key == "query_inline_when_idle") s = Read(value, key, path, &base.query_inline_when_idle);
    if (key == "query_share_while_writing") {
      s = Read(value, key, path, &base.query_share_while_writing);
    }
    if (key == "grpc_max_pollers") s = Read(value, key, path, &base.grpc_max_pollers);
    if (key == "malloc_trim_threshold_mb") {
      s = Read(value, key, path, &base.malloc_trim_threshold_mb);
    }
    if (s.ok()) s = ReadSecurityKey(value, key, path, &base);
    if (!s.ok()) return s;
  }
  if (absl::Status s = ValidateDaemonOptions(base); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", s.message()));
  }
  return base;
}

// host:port with a port of 0..65535 (0: any free port). gRPC would take "127.0.0.1:99999" and
// listen on a random port without a word.
absl::Status ValidateListenAddress(const std::string& listen) {
  const size_t colon = listen.rfind(':');
  if (colon == std::string::npos || colon + 1 == listen.size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "listen \"", listen, "\" has no port (expected host:port, e.g. 127.0.0.1:50051)"));
  }
  const std::string port = listen.substr(colon + 1);
  uint32_t value = 0;
  if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos ||
      !absl::SimpleAtoi(port, &value) || value > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen \"", listen, "\": port \"", port, "\" is not a number in 0..65535"));
  }
  return absl::OkStatus();
}

absl::Status ValidateDaemonOptions(const DaemonOptions& o) {
  static const std::set<std::string> kLevels = {"trace", "debug", "info", "warn", "error"};
  if (o.listen.empty()) return absl::InvalidArgumentError("listen is empty");
  if (absl::Status s = ValidateListenAddress(o.listen); !s.ok()) return s;
  if (o.db.empty()) return absl::InvalidArgumentError("db is empty");
  if (absl::Status s = ValidateStore(o); !s.ok()) return s;
  if (kLevels.count(o.log_level) == 0) {
    return absl::InvalidArgumentError(absl::StrCat("log_level \"", o.log_level, "\" is not one of ",
                                                   absl::StrJoin(kLevels, ", ")));
  }
  if (o.durability != "full" && o.durability != "normal") {
    return absl::InvalidArgumentError(
        absl::StrCat("durability \"", o.durability, "\" is not one of full, normal"));
  }
  if (o.shutdown_grace_ms < 0 || o.shutdown_grace_ms > 600'000) {
    return absl::InvalidArgumentError("shutdown_grace_ms must be within 0..600000");
  }
  if (o.hybrid_settle_ms < 0 || o.hybrid_settle_ms > 600'000) {
    return absl::InvalidArgumentError("hybrid_settle_ms must be within 0..600000");
  }
  if (o.max_batch_scans < 1 || o.max_batch_scans > 1024) {
    return absl::InvalidArgumentError("max_batch_scans must be within 1..1024");
  }
  if (o.watch_poll_ms < 1 || o.watch_poll_ms > 600'000) {
    return absl::InvalidArgumentError("watch_poll_ms must be within 1..600000");
  }
  if (o.query_threads < 0 || o.query_threads > kMaxQueryThreads) {
    return absl::InvalidArgumentError(
        absl::StrCat("query_threads must be within 0..", kMaxQueryThreads, " (0: no query lane)"));
  }
  if (o.query_nice_increment < 0 || o.query_nice_increment > 19) {
    return absl::InvalidArgumentError("query_nice_increment must be within 0..19");
  }
  if (!(o.query_share_while_writing > 0.0 && o.query_share_while_writing <= 1.0)) {
    return absl::InvalidArgumentError(
        "query_share_while_writing must be within 0 (excluded)..1 (1: no cap while writing)");
  }
  if (o.grpc_max_pollers < 1 || o.grpc_max_pollers > 1024) {
    return absl::InvalidArgumentError("grpc_max_pollers must be within 1..1024");
  }
  if (o.malloc_trim_threshold_mb < 0 || o.malloc_trim_threshold_mb > kMaxMallocTrimThresholdMb) {
    return absl::InvalidArgumentError(absl::StrCat("malloc_trim_threshold_mb must be within 0..",
                                                   kMaxMallocTrimThresholdMb,
                                                   " (0: glibc's defaults)"));
  }
  if (o.limits.max_points_per_scan < 1 || o.limits.max_points_per_scan > 50'000'000) {
    return absl::InvalidArgumentError("max_points_per_scan must be within 1..50000000");
  }
  if (o.limits.max_scan_bytes < 1024 || o.limits.max_scan_bytes > (size_t{1} << 30)) {
    return absl::InvalidArgumentError("max_scan_bytes must be within 1024..1073741824");
  }
  if (o.limits.max_partial_scan_bytes < o.limits.max_scan_bytes ||
      o.limits.max_partial_scan_bytes > (size_t{1} << 40)) {
    return absl::InvalidArgumentError(
        "max_partial_scan_bytes must be within max_scan_bytes..1099511627776");
  }
  for (const auto& [key, ms] : {std::pair{"upload_idle_ms", o.limits.upload_idle_ms},
                                std::pair{"partial_scan_idle_ms", o.limits.partial_scan_idle_ms}}) {
    if (ms < 0 || ms > 86'400'000) {
      return absl::InvalidArgumentError(
          absl::StrCat(key, " must be within 0..86400000 (0: never)"));
    }
  }
  return ValidateSecurityOptions(o);
}

absl::Status ApplyMallocOptions(const DaemonOptions& options) {
  if (options.malloc_trim_threshold_mb == 0) return absl::OkStatus();
  // Either call also turns off glibc's dynamic thresholds, which would otherwise move them again.
  if (mallopt(M_MMAP_THRESHOLD, kMallocMmapThresholdBytes) != 1 ||
      mallopt(M_TRIM_THRESHOLD, options.malloc_trim_threshold_mb * (1 << 20)) != 1) {
    return absl::InternalError("mallopt refused the malloc thresholds");
  }
  return absl::OkStatus();
}

}  // namespace hybridmap::service
