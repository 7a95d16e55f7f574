// SQLite schema migrations: a version 1 file is migrated in place to kSchemaVersion.
#include <cstdint>
#include <random>
#include <string>

#include "gtest/gtest.h"
#include "storage/sqlite/schema_migrations.h"
#include "storage/sqlite/sqlite.h"
#include "storage/sqlite/sqlite_map_store.h"
#include "storage/testing/test_util.h"

namespace hybridmap::storage {
namespace {

using testing::TempDir;

std::string Payload(size_t size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>(rng() & 0xff);
  return bytes;
}

TEST(SchemaMigrationTest, Version1DatabaseMigratesInPlaceKeepingEveryScan) {
  TempDir dir;
  const std::string path = dir.File("v1.db");
  constexpr int kScans = 25;
  {
    auto db = Database::Open(path, {});
    ASSERT_TRUE(db.ok()) << db.status();
    ASSERT_EQ(internal::kMigrations[0].version, 1);
    ASSERT_TRUE((*db)->Exec(internal::kMigrations[0].sql).ok());
    ASSERT_TRUE((*db)
                    ->Exec("INSERT INTO meta VALUES ('schema_version', '1');"
                           "INSERT INTO maps(id, name, description, created_ns) "
                           "VALUES (1, 'old', 'from v1', 5);"
                           "INSERT INTO robots(id, name, created_ns) VALUES (1, 'r1', 5);"
                           "INSERT INTO sessions(id, map_id, robot_id, name, created_ns) "
                           "VALUES (1, 1, 1, 's', 5);")
                    .ok());
    auto insert = (*db)->Prepare(
        "INSERT INTO scans(map_id, session_id, seq, stamp_ns, received_ns, sensor_kind, "
        "odom_tx, odom_ty, odom_tz, odom_qx, odom_qy, odom_qz, odom_qw, "
        "ext_tx, ext_ty, ext_tz, ext_qx, ext_qy, ext_qz, ext_qw, codec, codec_version, "
        "point_count, quantization_bits, has_intensity, payload_crc32, payload_bytes, payload) "
        "VALUES (1, 1, ?, ?, 9, 1, ?, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 'draco', '1.5.5', "
        "?, 11, 0, 7, ?, ?)");
    ASSERT_TRUE(insert.ok()) << insert.status();
    for (int i = 0; i < kScans; ++i) {
      const std::string payload = Payload(100 + static_cast<size_t>(i), static_cast<uint32_t>(i));
      ASSERT_TRUE(insert
                      ->BindAll(int64_t{i}, int64_t{1000} + i, 0.5 * i, int64_t{10} + i,
                                static_cast<int64_t>(payload.size()))
                      .ok());
      ASSERT_TRUE(insert->Bind(6, Blob{payload}).ok());
      ASSERT_TRUE(insert->Run().ok());
      insert->Reset();
    }
  }
  SqliteOptions options;
  options.path = path;
  auto store = SqliteMapStore::Open(options);
  ASSERT_TRUE(store.ok()) << store.status();
  auto version = (*store)->SchemaVersion();
  ASSERT_TRUE(version.ok());
  EXPECT_EQ(*version, kSchemaVersion);  // v1 → v2 → v3 → v4 → v5 → v6 → v7
  EXPECT_EQ(kSchemaVersion, 7);

  auto scans = (*store)->ListScans("old", "", true);
  ASSERT_TRUE(scans.ok()) << scans.status();
  ASSERT_EQ(scans->size(), static_cast<size_t>(kScans));
  for (int i = 0; i < kScans; ++i) {
    const ScanRecord& scan = (*scans)[static_cast<size_t>(i)];
    EXPECT_EQ(scan.seq, static_cast<uint64_t>(i));
    EXPECT_EQ(scan.stamp_ns, 1000 + i);
    EXPECT_EQ(scan.odom_pose.translation.x(), 0.5 * i);
    EXPECT_EQ(scan.point_count, static_cast<uint32_t>(10 + i));
    EXPECT_EQ(scan.payload, Payload(100 + static_cast<size_t>(i), static_cast<uint32_t>(i)));
    EXPECT_FALSE(scan.own_odom_frame);  // v6: sessions from before are in the map frame
  }
  auto map = (*store)->GetMap("old");
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(map->description, "from v1");
  EXPECT_EQ(map->settings.registration_method, "ndt");
  EXPECT_EQ(map->settings.tile_edge_m, 8.0);
  EXPECT_EQ(map->settings.voxel_leaf_m, 0.02);
  auto latest = (*store)->LatestVersion("old");
  ASSERT_TRUE(latest.ok());
  EXPECT_EQ(*latest, 0);
  auto counts = (*store)->GetRegistrationCounts("old");
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->pending, static_cast<uint64_t>(kScans));
  auto unregistered = (*store)->ListScansWithoutRegistration("old");
  ASSERT_TRUE(unregistered.ok());
  ASSERT_EQ(unregistered->size(), static_cast<size_t>(kScans));
  EXPECT_EQ(unregistered->front(), scans->front().id);

  // The migrated map takes commits, and the file is sound.
  VersionCommit commit;
  commit.map_name = "old";
  commit.cause = "scan registered";
  commit.scan_id = scans->front().id;
  TileWrite tile;
  tile.parts.push_back(TilePart{"draco", "1.5.5", 100, Payload(3000, 1)});
  commit.put_tiles = {tile};
  ScanRegistration registered;
  registered.scan_id = scans->front().id;
  commit.registrations = {registered};
  auto v1 = (*store)->CommitVersion(commit);
  ASSERT_TRUE(v1.ok()) << v1.status();
  EXPECT_EQ(*v1, 1);
  auto check = (*store)->IntegrityCheck();
  ASSERT_TRUE(check.ok());
  EXPECT_EQ(*check, "ok");
  // Re-opening an up-to-date file migrates nothing.
  store->reset();
  auto again = SqliteMapStore::Open(options);
  ASSERT_TRUE(again.ok()) << again.status();
  auto stats = (*again)->GetMapStats("old");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->scans, static_cast<uint64_t>(kScans));
  EXPECT_EQ(stats->registered, 1u);
  EXPECT_EQ(stats->latest_version, 1);
}

}  // namespace
}  // namespace hybridmap::storage
