// PostgreSQL's own cases, beside the contract every backend passes (storage/contract/): what a
// database shared by several connections and processes must do, and how the backend refuses
// what it cannot serve.
#include "storage/postgres/postgres_map_store.h"

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/postgres/testing/postgres_server.h"
#include "storage/postgres/writer_lock.h"

namespace hybridmap::storage {
namespace {

using ::testing::HasSubstr;
using testing::PostgresServer;

class PostgresMapStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string why_not;
    server_ = PostgresServer::Shared(&why_not);
    if (server_ == nullptr) GTEST_SKIP() << "PostgreSQL cannot start here: " << why_not;
    static int databases = 0;
    database_ = "pg_test_" + std::to_string(++databases);
    auto conninfo = server_->CreateDatabase(database_);
    ASSERT_TRUE(conninfo.ok()) << conninfo.status();
    conninfo_ = *conninfo;
  }
  std::unique_ptr<MapStore> Open(bool read_only = false) {
    PostgresOptions options;
    options.conninfo = conninfo_;
    options.read_only = read_only;
    auto store = PostgresMapStore::Open(options);
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }

  PostgresServer* server_ = nullptr;
  std::string database_;
  std::string conninfo_;
};

TilePart Part(uint32_t seed) {
  TilePart part;
  part.codec = "draco";
  part.codec_version = "1.5.5";
  part.point_count = seed;
  part.payload = std::string(100 + seed, static_cast<char>('a' + seed % 26));
  return part;
}

TEST_F(PostgresMapStoreTest, NewerSchemaIsRefusedAndLeftUnchanged) {
  ASSERT_NE(Open(), nullptr);
  ASSERT_TRUE(
      server_->Exec(database_, "UPDATE meta SET value = '99' WHERE key = 'schema_version'").ok());
  for (const bool read_only : {false, true}) {
    PostgresOptions options;
    options.conninfo = conninfo_;
    options.read_only = read_only;
    auto store = PostgresMapStore::Open(options);
    EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(std::string(store.status().message()),
                HasSubstr("database schema version 99 is newer than this hybridmapd supports"));
  }
  auto version = server_->QueryInt64(
      database_, "SELECT CAST(value AS bigint) FROM meta WHERE key = 'schema_version'");
  ASSERT_TRUE(version.ok()) << version.status();
  EXPECT_EQ(*version, 99);
}

TEST_F(PostgresMapStoreTest, ForeignDatabaseIsRefusedAndAnEmptyOneIsNotOpenedReadOnly) {
  PostgresOptions reader;
  reader.conninfo = conninfo_;
  reader.read_only = true;
  EXPECT_EQ(PostgresMapStore::Open(reader).status().code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(server_->Exec(database_, "CREATE TABLE photos (id bigint PRIMARY KEY)").ok());
  PostgresOptions writer;
  writer.conninfo = conninfo_;
  const absl::Status status = PostgresMapStore::Open(writer).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(status.message()), HasSubstr("not a hybridmap one"));
}

TEST_F(PostgresMapStoreTest, UnreachableServerIsUnavailable) {
  PostgresOptions options;
  options.conninfo = "host=/nonexistent/hybridmap port=1 dbname=x connect_timeout=2";
  EXPECT_EQ(PostgresMapStore::Open(options).status().code(), absl::StatusCode::kUnavailable);
}

// Replicas starting together: every connection migrates or waits for the one that does.
TEST_F(PostgresMapStoreTest, ConnectionsOpeningAtOnceMigrateOnce) {
  std::vector<std::thread> threads;
  std::atomic<int> opened{0};
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&] {
      if (Open() != nullptr) ++opened;
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(opened.load(), 4);
  auto rows = server_->QueryInt64(database_, "SELECT COUNT(*) FROM meta");
  ASSERT_TRUE(rows.ok()) << rows.status();
  EXPECT_EQ(*rows, 1);
}

// Two writer connections committing to one map: the map row's lock serialises them, so every
// commit gets the next version and none fails.
TEST_F(PostgresMapStoreTest, TwoWritersOfOneMapSerialise) {
  auto first = Open();
  auto second = Open();
  ASSERT_NE(first, nullptr);
  ASSERT_NE(second, nullptr);
  ASSERT_TRUE(first->CreateMap("lab", "").ok());
  constexpr int kCommitsEach = 25;
  std::atomic<int> failures{0};
  auto commit_all = [&](MapStore* store, int32_t ix) {
    for (int i = 0; i < kCommitsEach; ++i) {
      VersionCommit commit;
      commit.map_name = "lab";
      commit.cause = "test";
      TileWrite tile;
      tile.key.ix = ix;
      tile.parts = {Part(static_cast<uint32_t>(i))};
      commit.put_tiles = {tile};
      if (!store->CommitVersion(commit).ok()) ++failures;
    }
  };
  std::thread a(commit_all, first.get(), 0);
  std::thread b(commit_all, second.get(), 1);
  a.join();
  b.join();
  EXPECT_EQ(failures.load(), 0);
  auto versions = first->ListVersions("lab");
  ASSERT_TRUE(versions.ok()) << versions.status();
  ASSERT_EQ(versions->size(), 2u * kCommitsEach);
  for (size_t i = 0; i < versions->size(); ++i) {
    EXPECT_EQ((*versions)[i].version, static_cast<core::Version>(i + 1));
  }
  auto tiles = first->ListTiles("lab", core::Layer::kPoints, 0, kLatestVersion);
  ASSERT_TRUE(tiles.ok());
  EXPECT_EQ(tiles->size(), 2u);
  // A stale expectation is refused, as on SQLite.
  VersionCommit stale;
  stale.map_name = "lab";
  stale.cause = "stale";
  stale.expected_latest = 1;
  EXPECT_EQ(second->CommitVersion(stale).status().code(), absl::StatusCode::kAborted);
}

TEST_F(PostgresMapStoreTest, OneWriterProcessPerDatabase) {
  auto held = PostgresWriterLock::Acquire(conninfo_);
  ASSERT_TRUE(held.ok()) << held.status();
  auto again = PostgresWriterLock::Acquire(conninfo_);
  EXPECT_EQ(again.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(again.status().message()), HasSubstr("another hybridmapd"));
  held->reset();
  EXPECT_TRUE(PostgresWriterLock::Acquire(conninfo_).ok());
}

TEST_F(PostgresMapStoreTest, BackupNamesPgDumpAndDescribeHidesThePassword) {
  auto store = Open();
  ASSERT_NE(store, nullptr);
  const absl::Status backup = store->BackupTo("/tmp/never-written.sqlite");
  EXPECT_EQ(backup.code(), absl::StatusCode::kUnimplemented);
  EXPECT_THAT(std::string(backup.message()), HasSubstr("pg_dump"));
  const PostgresBackend backend("postgres://robot:s3cret@db.example:5433/maps");
  EXPECT_THAT(backend.Describe(), HasSubstr("host=db.example"));
  EXPECT_THAT(backend.Describe(), HasSubstr("dbname=maps"));
  EXPECT_EQ(backend.Describe().find("s3cret"), std::string::npos) << backend.Describe();
}

// A server restart or a terminated backend between calls is not seen by the next call: it
// reconnects, renews its prepared statements and keeps its session settings (read-only).
TEST_F(PostgresMapStoreTest, ALostConnectionIsReestablishedBetweenCalls) {
  auto writer = Open();
  ASSERT_NE(writer, nullptr);
  ASSERT_TRUE(writer->CreateMap("lab", "").ok());
  auto reader = Open(/*read_only=*/true);
  ASSERT_NE(reader, nullptr);
  ASSERT_TRUE(reader->GetMap("lab").ok());  // its statements are prepared
  const std::string kill_all =
      "SELECT COUNT(pg_terminate_backend(pid)) FROM pg_stat_activity WHERE datname = '" +
      database_ + "' AND pid <> pg_backend_pid()";
  auto killed = server_->QueryInt64(database_, kill_all);
  ASSERT_TRUE(killed.ok()) << killed.status();
  EXPECT_EQ(*killed, 2);
  auto map = reader->GetMap("lab");
  EXPECT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(reader->CreateMap("x", "").status().code(), absl::StatusCode::kFailedPrecondition)
      << "the reader stays read-only after reconnecting";
  ASSERT_TRUE(server_->QueryInt64(database_, kill_all).ok());
  VersionCommit commit;
  commit.map_name = "lab";
  commit.cause = "after the loss";
  auto version = writer->CommitVersion(commit);
  ASSERT_TRUE(version.ok()) << version.status();
  EXPECT_EQ(*version, 1);
}

TEST_F(PostgresMapStoreTest, IntegrityCheckReportsABrokenTile) {
  auto store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_TRUE(store->CreateMap("lab", "").ok());
  VersionCommit commit;
  commit.map_name = "lab";
  commit.cause = "test";
  TileWrite tile;
  tile.parts = {Part(1), Part(2), Part(3)};
  commit.put_tiles = {tile};
  ASSERT_TRUE(store->CommitVersion(commit).ok());
  EXPECT_EQ(*store->IntegrityCheck(), "ok");
  ASSERT_TRUE(server_->Exec(database_, "DELETE FROM tiles WHERE part = 1").ok());
  auto check = store->IntegrityCheck();
  ASSERT_TRUE(check.ok()) << check.status();
  EXPECT_THAT(*check, HasSubstr("1 tile(s) with missing parts"));
}

}  // namespace
}  // namespace hybridmap::storage
