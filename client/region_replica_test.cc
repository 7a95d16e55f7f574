// The replica's directory without a server: write → read → compare, damaged part files left out
// (fetched again), a foreign or broken manifest refused.
#include "client/region_replica.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/content_hash.h"

namespace hybridmap::client {
namespace {

namespace fs = std::filesystem;

class ReplicaStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char pattern[] = "/tmp/hybridmap_replica_XXXXXX";
    ASSERT_NE(mkdtemp(pattern), nullptr);
    dir_ = pattern;
  }
  void TearDown() override { fs::remove_all(dir_); }

  static ReplicaTile MakeTile(int ix, std::vector<std::string> payloads) {
    ReplicaTile tile;
    tile.key.ix = ix;
    tile.written_in_version = 3;
    tile.content_hash = core::kFnv1a64Offset;
    for (std::string& data : payloads) {
      tile.content_hash = core::Fnv1a64(data, tile.content_hash);
      tile.parts.push_back(TilePartData{"draco", "2.3", 7, std::move(data)});
    }
    return tile;
  }

  static ReplicaManifest ManifestOf(const std::vector<ReplicaTile>& tiles, int64_t version) {
    ReplicaManifest m;
    m.map_id = "lab";
    m.layers = {core::Layer::kPoints};
    m.bbox = BoundingBox{Eigen::Vector3d(-1.5, 0, 0), Eigen::Vector3d(2, 3.25, 1e-3)};
    m.version = version;
    for (const ReplicaTile& t : tiles) {
      ReplicaTile entry = t;
      for (TilePartData& p : entry.parts) p.data.clear();
      m.tiles.push_back(entry);
    }
    return m;
  }

  std::string dir_;
};

TEST_F(ReplicaStoreTest, WritesReadsAndRemoves) {
  const std::vector<ReplicaTile> tiles = {MakeTile(0, {"abc", "de"}), MakeTile(-2, {"xyz"})};
  ASSERT_TRUE(WriteReplica(dir_, ManifestOf(tiles, 5), {&tiles[0], &tiles[1]}, {}).ok());
  absl::StatusOr<ReplicaManifest> read = ReadReplicaManifest(dir_);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->version, 5);
  ASSERT_TRUE(read->bbox.has_value());
  EXPECT_EQ(read->bbox->min, Eigen::Vector3d(-1.5, 0, 0));
  EXPECT_EQ(read->bbox->max, Eigen::Vector3d(2, 3.25, 1e-3));
  ASSERT_EQ(read->tiles.size(), 2u);
  ReplicaTiles loaded = LoadReplicaTiles(dir_, *read);
  ASSERT_EQ(loaded.size(), 2u);
  EXPECT_EQ(loaded.at(tiles[0].key)->parts[1].data, "de");
  EXPECT_EQ(loaded.at(tiles[1].key)->content_hash, tiles[1].content_hash);
  EXPECT_TRUE(fs::exists(fs::path(dir_) / "points_0_0_0_0.1.drc"));

  // Tile 0 shrinks to one part, tile -2 is removed: their extra files go.
  const std::vector<ReplicaTile> next = {MakeTile(0, {"abc"})};
  ASSERT_TRUE(WriteReplica(dir_, ManifestOf(next, 6), {&next[0]}, {tiles[1].key}).ok());
  EXPECT_FALSE(fs::exists(fs::path(dir_) / "points_0_0_0_0.1.drc"));
  EXPECT_FALSE(fs::exists(fs::path(dir_) / ReplicaPartFileName(tiles[1].key, 0, "draco")));
  read = ReadReplicaManifest(dir_);
  ASSERT_TRUE(read.ok());
  EXPECT_EQ(read->version, 6);
  EXPECT_EQ(LoadReplicaTiles(dir_, *read).size(), 1u);
}

TEST_F(ReplicaStoreTest, DamagedPartIsLeftOutAndBrokenManifestRefused) {
  const std::vector<ReplicaTile> tiles = {MakeTile(1, {"abc"}), MakeTile(2, {"def"})};
  ASSERT_TRUE(WriteReplica(dir_, ManifestOf(tiles, 2), {&tiles[0], &tiles[1]}, {}).ok());
  std::ofstream(fs::path(dir_) / ReplicaPartFileName(tiles[0].key, 0, "draco")) << "abd";
  absl::StatusOr<ReplicaManifest> read = ReadReplicaManifest(dir_);
  ASSERT_TRUE(read.ok());
  const ReplicaTiles loaded = LoadReplicaTiles(dir_, *read);
  ASSERT_EQ(loaded.size(), 1u);
  EXPECT_EQ(loaded.begin()->first, tiles[1].key);

  std::ofstream(fs::path(dir_) / kReplicaManifestName) << "hybridmap-replica 1\nmap lab\nlod x\n";
  EXPECT_TRUE(absl::IsDataLoss(ReadReplicaManifest(dir_).status()));
  fs::remove(fs::path(dir_) / kReplicaManifestName);
  EXPECT_TRUE(absl::IsNotFound(ReadReplicaManifest(dir_).status()));
}

TEST(RegionReplicaTest, RefusesBadOptionsAndAForeignDirectory) {
  Client client(CreateChannel("127.0.0.1:1"));
  RegionReplicaOptions options;
  EXPECT_TRUE(absl::IsInvalidArgument(RegionReplica(client, options).Start()));
  options.map_id = "lab";
  options.lod = 4;
  EXPECT_TRUE(absl::IsInvalidArgument(RegionReplica(client, options).Start()));
  options.lod = 0;
  char pattern[] = "/tmp/hybridmap_replica_XXXXXX";
  ASSERT_NE(mkdtemp(pattern), nullptr);
  options.directory = pattern;
  ReplicaManifest other;
  other.map_id = "elsewhere";
  other.layers = {core::Layer::kPoints};
  ASSERT_TRUE(WriteReplica(options.directory, other, {}, {}).ok());
  EXPECT_TRUE(absl::IsFailedPrecondition(RegionReplica(client, options).Start()));
  fs::remove_all(options.directory);
}

}  // namespace
}  // namespace hybridmap::client
