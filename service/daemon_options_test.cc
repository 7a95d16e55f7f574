#include "service/daemon_options.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

namespace hybridmap::service {
namespace {

std::string WriteTemp(const std::string& text) {
  char name[] = "/tmp/hybridmapd_config_XXXXXX";
  const int fd = mkstemp(name);
  EXPECT_GE(fd, 0);
  std::FILE* f = fdopen(fd, "w");
  std::fputs(text.c_str(), f);
  std::fclose(f);
  return name;
}

// Loads a config file holding `text`.
absl::StatusOr<DaemonOptions> LoadText(const std::string& text) {
  const std::string path = WriteTemp(text);
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  return o;
}

// Every line of `bad` ("key: value") is rejected with INVALID_ARGUMENT naming the key.
void ExpectRejected(const std::vector<std::string>& bad) {
  for (const std::string& line : bad) {
    const auto o = LoadText(line);
    EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument) << line;
    EXPECT_NE(o.status().message().find(line.substr(0, line.find(':'))), std::string::npos)
        << o.status();
  }
}

TEST(DaemonOptionsTest, ReadsKnownKeys) {
  const std::string path = WriteTemp(
      "listen: 127.0.0.1:0\ndb: /tmp/x.sqlite\ndurability: normal\nmax_points_per_scan: 1000\n");
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->listen, "127.0.0.1:0");
  EXPECT_EQ(o->db, "/tmp/x.sqlite");
  EXPECT_EQ(o->durability, "normal");
  EXPECT_EQ(o->limits.max_points_per_scan, 1000u);
  EXPECT_EQ(o->log_level, "info");  // default kept
}

TEST(DaemonOptionsTest, UnknownKeyIsAnError) {
  const std::string path = WriteTemp("listen: 127.0.0.1:0\nlisten_port: 5\n");
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(o.status().message().find("unknown key \"listen_port\""), std::string::npos);
}

TEST(DaemonOptionsTest, ADuplicateKeyIsAnError) {
  const std::string path = WriteTemp("db: a.sqlite\nlisten: 127.0.0.1:0\ndb: b.sqlite\n");
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(o.status().message().find("key \"db\" is given twice"), std::string::npos)
      << o.status().message();
}

// Found by fuzz_daemon_config (fuzz/corpus/fuzz_daemon_config/regress_*): a key that is a list
// or a mapping threw YAML::BadConversion out of LoadDaemonConfig, and hybridmapd aborted.
TEST(DaemonOptionsTest, AKeyThatIsNotANameIsAnError) {
  for (const char* text : {"[1, 2]: 3\n", "{a: 1}: 3\n", "db: x\n? [listen]\n: 1\n"}) {
    const auto o = LoadText(text);
    EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument) << text;
    EXPECT_NE(o.status().message().find("a key must be a plain name"), std::string::npos)
        << o.status();
  }
}

TEST(DaemonOptionsTest, WrongTypeAndRangeAreErrors) {
  std::string path = WriteTemp("max_points_per_scan: lots\n");
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(o.status().message().find("max_points_per_scan"), std::string::npos);
  path = WriteTemp("durability: sometimes\n");
  o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(o.status().message().find("durability"), std::string::npos);
}

TEST(DaemonOptionsTest, QueryLaneOptions) {
  EXPECT_EQ(DaemonOptions{}.query_threads, kDefaultQueryThreads);
  EXPECT_EQ(DaemonOptions{}.query_nice_increment, kDefaultQueryNiceIncrement);
  EXPECT_EQ(DaemonOptions{}.grpc_max_pollers, 64);
  std::string path = WriteTemp("query_threads: 0\nquery_nice_increment: 5\ngrpc_max_pollers: 3\n");
  auto o = LoadDaemonConfig(path, DaemonOptions{});
  std::remove(path.c_str());
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->query_threads, 0);
  EXPECT_EQ(o->query_nice_increment, 5);
  EXPECT_EQ(o->grpc_max_pollers, 3);
  ExpectRejected({"query_threads: -1\n", "query_threads: 65\n", "query_nice_increment: 20\n",
                  "query_nice_increment: -3\n", "query_threads: two\n", "grpc_max_pollers: 0\n",
                  "grpc_max_pollers: 2000\n"});
}

TEST(DaemonOptionsTest, IngestQuotaKeys) {
  auto o = LoadText(
      "max_scans_per_second_per_token: 2.5\nmax_scan_burst_per_token: 10\n"
      "max_ingest_bytes_per_day_per_token: 5000000000\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->max_scans_per_second_per_token, 2.5);
  EXPECT_EQ(o->max_scan_burst_per_token, 10);
  EXPECT_EQ(o->max_ingest_bytes_per_day_per_token, 5'000'000'000);
  // No limits by default.
  EXPECT_EQ(DaemonOptions{}.max_scans_per_second_per_token, 0.0);
  EXPECT_EQ(DaemonOptions{}.max_scan_burst_per_token, 0);
  EXPECT_EQ(DaemonOptions{}.max_ingest_bytes_per_day_per_token, 0);
  ExpectRejected({"max_scans_per_second_per_token: -1\n", "max_scans_per_second_per_token: .nan\n",
                  "max_scans_per_second_per_token: 0.0001\n",
                  "max_scans_per_second_per_token: 1000001\n",
                  "max_scans_per_second_per_token: fast\n", "max_scan_burst_per_token: -1\n",
                  "max_scan_burst_per_token: 1.5\n", "max_ingest_bytes_per_day_per_token: -1\n",
                  "max_ingest_bytes_per_day_per_token: 2000000000000000000\n"});
  // A negative value names its key and the range (what hybridmapd prints at start-up).
  DaemonOptions negative;
  negative.max_ingest_bytes_per_day_per_token = -5;
  EXPECT_EQ(ValidateDaemonOptions(negative).message(),
            "max_ingest_bytes_per_day_per_token must be within 0..1152921504606846976 (0: no "
            "limit)");
}

TEST(DaemonOptionsTest, SecurityKeys) {
  auto o = LoadText(
      "admin_token_file: /etc/hm/admin\ntls_cert: s.pem\ntls_key: s.key\ntls_client_ca: ca.pem\n"
      "insecure: true\naudit_keep_rows: 50\naudit_refusals_per_second: 7\nbackup_dir: /b\n"
      "max_streams_per_token: 3\nmax_watchers_per_token: 4\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->admin_token_file, "/etc/hm/admin");
  EXPECT_EQ(o->tls_cert, "s.pem");
  EXPECT_EQ(o->tls_key, "s.key");
  EXPECT_EQ(o->tls_client_ca, "ca.pem");
  EXPECT_TRUE(o->insecure);
  EXPECT_EQ(o->audit_keep_rows, 50);
  EXPECT_EQ(o->audit_refusals_per_second, 7);
  EXPECT_EQ(o->backup_dir, "/b");
  EXPECT_EQ(o->max_streams_per_token, 3);
  EXPECT_EQ(o->max_watchers_per_token, 4);
  EXPECT_FALSE(DaemonOptions{}.insecure);
  EXPECT_EQ(DaemonOptions{}.max_streams_per_token, 16);
  EXPECT_EQ(DaemonOptions{}.max_watchers_per_token, 8);
  ExpectRejected({"audit_keep_rows: 0\n", "audit_refusals_per_second: 0\n", "insecure: maybe\n",
                  "max_streams_per_token: -1\n", "max_streams_per_token: 100001\n",
                  "max_watchers_per_token: -1\n", "max_watchers_per_token: 100001\n"});
  // A certificate without its key, or mutual TLS without TLS: refused, saying what goes together.
  const auto half = LoadText("tls_cert: s.pem\n");
  EXPECT_EQ(half.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(half.status().message().find("tls_cert and tls_key go together"), std::string::npos);
  const auto mutual = LoadText("tls_client_ca: ca.pem\n");
  EXPECT_EQ(mutual.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(mutual.status().message().find("needs TLS"), std::string::npos);
}

TEST(DaemonOptionsTest, QueryLaneWhileWriting) {
  EXPECT_TRUE(DaemonOptions{}.query_inline_when_idle);
  EXPECT_EQ(DaemonOptions{}.query_share_while_writing, kDefaultQueryShareWhileWriting);
  auto o = LoadText("query_inline_when_idle: false\nquery_share_while_writing: 0.25\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_FALSE(o->query_inline_when_idle);
  EXPECT_EQ(o->query_share_while_writing, 0.25);
  o = LoadText("query_share_while_writing: 1\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->query_share_while_writing, 1.0);
  ExpectRejected({"query_share_while_writing: 0\n", "query_share_while_writing: -0.5\n",
                  "query_share_while_writing: 1.5\n", "query_share_while_writing: .nan\n",
                  "query_share_while_writing: half\n", "query_inline_when_idle: sometimes\n"});
}

TEST(DaemonOptionsTest, MallocTrimThreshold) {
  EXPECT_EQ(DaemonOptions{}.malloc_trim_threshold_mb, 64);
  auto o = LoadText("malloc_trim_threshold_mb: 0\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->malloc_trim_threshold_mb, 0);
  ExpectRejected({"malloc_trim_threshold_mb: -1\n", "malloc_trim_threshold_mb: 1025\n",
                  "malloc_trim_threshold_mb: lots\n"});
  // The largest value is accepted by glibc (the byte count fits mallopt's int), and 0 changes
  // nothing.
  DaemonOptions largest;
  largest.malloc_trim_threshold_mb = kMaxMallocTrimThresholdMb;
  EXPECT_TRUE(ValidateDaemonOptions(largest).ok());
  EXPECT_TRUE(ApplyMallocOptions(largest).ok());
  DaemonOptions off;
  off.malloc_trim_threshold_mb = 0;
  EXPECT_TRUE(ApplyMallocOptions(off).ok());
}

TEST(DaemonOptionsTest, ListenNeedsAPortInRange) {
  for (const char* good : {"127.0.0.1:0", "127.0.0.1:50051", "[::1]:65535", "localhost:1"}) {
    DaemonOptions o;
    o.listen = good;
    EXPECT_TRUE(ValidateDaemonOptions(o).ok()) << good;
  }
  for (const char* bad : {"127.0.0.1:99999", "127.0.0.1:65536", "127.0.0.1",
                          "127.0.0.1:", "127.0.0.1:-1", "127.0.0.1:80x", "127.0.0.1:0000001"}) {
    DaemonOptions o;
    o.listen = bad;
    const absl::Status s = ValidateDaemonOptions(o);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(s.message().find(bad), absl::string_view::npos) << s.message();
  }
}

TEST(DaemonOptionsTest, MaxBatchScans) {
  auto o = LoadText("max_batch_scans: 1\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->max_batch_scans, 1);
  EXPECT_EQ(DaemonOptions{}.max_batch_scans, 16);
  ExpectRejected({"max_batch_scans: 0", "max_batch_scans: 1025", "max_batch_scans: many"});
}

TEST(DaemonOptionsTest, MaxPartialScanBytesHoldsAtLeastOneScan) {
  auto o = LoadText("max_scan_bytes: 2048\nmax_partial_scan_bytes: 4096\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->limits.max_partial_scan_bytes, 4096u);
  EXPECT_EQ(DaemonOptions{}.limits.max_partial_scan_bytes, size_t{256} << 20);
  ExpectRejected({"max_partial_scan_bytes: 1048576",  // below the default max_scan_bytes
                  "max_partial_scan_bytes: 2199023255552", "max_partial_scan_bytes: lots"});
}

TEST(DaemonOptionsTest, UploadIdleTimeouts) {
  auto o = LoadText("upload_idle_ms: 0\npartial_scan_idle_ms: 500\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->limits.upload_idle_ms, 0);
  EXPECT_EQ(o->limits.partial_scan_idle_ms, 500);
  EXPECT_EQ(DaemonOptions{}.limits.upload_idle_ms, 120'000);
  EXPECT_EQ(DaemonOptions{}.limits.partial_scan_idle_ms, 30'000);
  ExpectRejected({"upload_idle_ms: -1", "upload_idle_ms: 86400001", "partial_scan_idle_ms: -5",
                  "partial_scan_idle_ms: soon"});
}

TEST(DaemonOptionsTest, StoreIsAPostgresUriAndExclusiveWithDb) {
  auto o = LoadText("store: postgres://hm@db.example:5432/maps\n");
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->store, "postgres://hm@db.example:5432/maps");
  EXPECT_FALSE(o->db_given);
  EXPECT_TRUE(LoadText("store: postgresql://hm@/maps?host=/run/pg\n").ok());

  auto both = LoadText("db: /tmp/x.sqlite\nstore: postgres://hm@db.example/maps\n");
  EXPECT_EQ(both.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(both.status().message().find("store and db are exclusive"), std::string::npos)
      << both.status();
  auto sqlite = LoadText("store: /tmp/x.sqlite\n");
  EXPECT_EQ(sqlite.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(sqlite.status().message().find("--db FILE"), std::string::npos) << sqlite.status();

  // The same rule after the flags are merged (hybridmapd --db F --store U).
  DaemonOptions flags;
  flags.store = "postgres://hm@db.example/maps";
  EXPECT_TRUE(ValidateDaemonOptions(flags).ok());
  flags.db_given = true;
  EXPECT_EQ(ValidateDaemonOptions(flags).code(), absl::StatusCode::kInvalidArgument);
}

TEST(DaemonOptionsTest, MissingFileIsNotFound) {
  EXPECT_EQ(LoadDaemonConfig("/nonexistent/h.yaml", DaemonOptions{}).status().code(),
            absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace hybridmap::service
