#include "storage/sqlite/sqlite_map_store.h"

#include <chrono>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite/sqlite.h"
#include "storage/testing/scan_records.h"
#include "storage/testing/test_util.h"

namespace hybridmap::storage {
namespace {

using ::testing::HasSubstr;
using testing::ReadFileBytes;
using testing::TempDir;
using testing::WriteFileBytes;

using testing::MakeScan;
using testing::RandomBytes;
using testing::ScanCount;

class MapStoreTest : public ::testing::Test {
 protected:
  SqliteOptions Options(bool read_only = false) const {
    SqliteOptions options;
    options.path = path_;
    options.read_only = read_only;
    return options;
  }
  std::unique_ptr<MapStore> OpenStore(bool read_only = false) {
    auto store = SqliteMapStore::Open(Options(read_only));
    EXPECT_TRUE(store.ok()) << store.status();
    return store.ok() ? std::move(*store) : nullptr;
  }
  // A writer store with map "lab" created.
  std::unique_ptr<MapStore> OpenWithMap() { return testing::WithLabMap(OpenStore()); }

  TempDir dir_;
  std::string path_ = dir_.File("map.db");
};

TEST_F(MapStoreTest, WalModeIsOnAfterOpen) {
  auto store = OpenWithMap();
  ASSERT_NE(store, nullptr);
  auto raw = Database::Open(path_, {});
  ASSERT_TRUE(raw.ok());
  auto mode = (*raw)->QueryText("PRAGMA journal_mode");
  ASSERT_TRUE(mode.ok());
  EXPECT_EQ(*mode, "wal");
}

TEST_F(MapStoreTest, NewerSchemaIsRefusedAndFileLeftUnchanged) {
  {
    auto store = OpenWithMap();
    ASSERT_NE(store, nullptr);
  }
  {
    auto raw = Database::Open(path_, {});
    ASSERT_TRUE(raw.ok());
    ASSERT_TRUE((*raw)->Exec("UPDATE meta SET value = '99' WHERE key = 'schema_version'").ok());
  }
  const std::string before = ReadFileBytes(path_);
  ASSERT_FALSE(before.empty());
  for (const bool read_only : {false, true}) {
    auto store = SqliteMapStore::Open(Options(read_only));
    ASSERT_FALSE(store.ok());
    EXPECT_EQ(store.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_THAT(std::string(store.status().message()),
                HasSubstr(absl::StrCat("database schema version 99 is newer than this "
                                       "hybridmapd supports (",
                                       kSchemaVersion, "); upgrade hybridmapd")));
  }
  EXPECT_TRUE(ReadFileBytes(path_) == before) << "the refused database was modified";
  auto raw = Database::Open(path_, {});
  ASSERT_TRUE(raw.ok());
  auto version = (*raw)->QueryText("SELECT value FROM meta WHERE key = 'schema_version'");
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, "99");
}

TEST_F(MapStoreTest, ReaderSeesCommittedScansWhileWriterHoldsTransaction) {
  auto writer = OpenWithMap();
  ASSERT_NE(writer, nullptr);
  ASSERT_TRUE(writer->InsertScan(MakeScan("lab", "r1", "s1", 1)).ok());
  auto reader = OpenStore(/*read_only=*/true);
  ASSERT_NE(reader, nullptr);

  // Another writer connection holds the write lock with uncommitted changes.
  auto raw = Database::Open(path_, {});
  ASSERT_TRUE(raw.ok());
  auto txn = Transaction::Begin(raw->get(), Transaction::Mode::kImmediate);
  ASSERT_TRUE(txn.ok()) << txn.status();
  ASSERT_TRUE((*raw)
                  ->Exec("INSERT INTO maps(name, description, created_ns) "
                         "VALUES ('pending', '', 1)")
                  .ok());

  auto scans = reader->ListScans("lab", "", true);
  ASSERT_TRUE(scans.ok()) << scans.status();
  EXPECT_EQ(scans->size(), 1u);
  auto maps = reader->ListMaps();
  ASSERT_TRUE(maps.ok());
  EXPECT_EQ(maps->size(), 1u);  // "pending" is not committed
  EXPECT_EQ(reader->GetMapStats("lab")->scans, 1u);

  // A second writer waits busy_timeout for the lock, then reports UNAVAILABLE.
  SqliteOptions impatient = Options();
  impatient.busy_timeout_ms = 20;
  auto second_writer = SqliteMapStore::Open(impatient);
  ASSERT_TRUE(second_writer.ok()) << second_writer.status();
  EXPECT_EQ((*second_writer)->InsertScan(MakeScan("lab", "r1", "s1", 2)).status().code(),
            absl::StatusCode::kUnavailable);

  ASSERT_TRUE(txn->Commit().ok());
  maps = reader->ListMaps();
  ASSERT_TRUE(maps.ok());
  EXPECT_EQ(maps->size(), 2u);
  EXPECT_TRUE((*second_writer)->InsertScan(MakeScan("lab", "r1", "s1", 2)).ok());
  EXPECT_EQ(ScanCount(reader.get()), 2u);
}

TEST_F(MapStoreTest, ReadOnlyStoreRefusesMissingFiles) {
  SqliteOptions missing;
  missing.path = dir_.File("missing.db");
  missing.read_only = true;
  EXPECT_EQ(SqliteMapStore::Open(missing).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(MapStoreTest, RandomBytesFileIsRefusedClearly) {
  const std::string garbage = RandomBytes(64 * 1024, 1234);
  WriteFileBytes(path_, garbage);
  for (const bool read_only : {false, true}) {
    auto store = SqliteMapStore::Open(Options(read_only));
    ASSERT_FALSE(store.ok());
    EXPECT_EQ(store.status().code(), absl::StatusCode::kDataLoss) << store.status();
    EXPECT_THAT(std::string(store.status().message()), HasSubstr("not a database"));
    EXPECT_THAT(std::string(store.status().message()), HasSubstr(path_));
  }
  EXPECT_TRUE(ReadFileBytes(path_) == garbage);
}

TEST_F(MapStoreTest, ForeignSqliteDatabaseIsRefused) {
  {
    auto raw = Database::Open(path_, {});
    ASSERT_TRUE(raw.ok());
    ASSERT_TRUE((*raw)->Exec("CREATE TABLE photos (id INTEGER PRIMARY KEY)").ok());
  }
  const absl::Status status = SqliteMapStore::Open(Options()).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(std::string(status.message()), HasSubstr("not a hybridmap one"));
}

TEST_F(MapStoreTest, EmptyFileIsMigratedToCurrentVersion) {
  WriteFileBytes(path_, "");
  auto store = OpenStore();
  ASSERT_NE(store, nullptr);
  auto version = store->SchemaVersion();
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, kSchemaVersion);
  EXPECT_TRUE(store->CreateMap("lab", "").ok());
}

}  // namespace
}  // namespace hybridmap::storage
