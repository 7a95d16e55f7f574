// Schema v2 (MapStore contract, every backend): map versions, copy-on-write tiles, registration
// results, compaction, read snapshots.
#include <atomic>
#include <chrono>
#include <cstdint>
#include <iostream>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "core/content_hash.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/contract/store_harness.h"

namespace hybridmap::storage {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string Bytes(size_t size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>(rng() & 0xff);
  return bytes;
}

core::TileKey Key(int32_t ix, int32_t iy, int32_t iz = 0, int lod = 0,
                  core::Layer layer = core::Layer::kPoints) {
  core::TileKey key;
  key.layer = layer;
  key.lod = lod;
  key.ix = ix;
  key.iy = iy;
  key.iz = iz;
  return key;
}

TileWrite Tile(const core::TileKey& key, uint32_t seed, int parts = 1, size_t bytes = 3000) {
  TileWrite tile;
  tile.key = key;
  for (int i = 0; i < parts; ++i) {
    TilePart part;
    part.codec = "draco";
    part.codec_version = "1.5.5";
    part.point_count = 100 + seed + static_cast<uint32_t>(i);
    part.payload = Bytes(bytes + static_cast<size_t>(i), seed * 31 + static_cast<uint32_t>(i));
    tile.parts.push_back(std::move(part));
  }
  return tile;
}

core::Pose Pose(double x, double yaw) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(x, -0.25 * x, 0.1);
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return pose;
}

ScanRecord Scan(const std::string& map, const std::string& session, uint64_t seq) {
  ScanRecord scan;
  scan.map_name = map;
  scan.robot_name = "r1";
  scan.session_name = session;
  scan.seq = seq;
  scan.stamp_ns = 1'700'000'000'000'000'000 + static_cast<int64_t>(seq) * 50'000'000;
  scan.sensor_kind = 1;
  scan.odom_pose = Pose(static_cast<double>(seq), 0.01 * static_cast<double>(seq));
  scan.extrinsic = Pose(0.2, 0.0);
  scan.codec = "draco";
  scan.codec_version = "1.5.5";
  scan.point_count = 10;
  scan.payload = Bytes(200, static_cast<uint32_t>(seq));
  return scan;
}

ScanRegistration Registered(int64_t scan_id, double x) {
  ScanRegistration registration;
  registration.scan_id = scan_id;
  registration.status = RegistrationStatus::kRegistered;
  registration.guess = Pose(x, 0.3);
  registration.corrected = Pose(x + 0.01, 0.31);
  registration.fitness = 0.001 * x;
  registration.iterations = 12;
  return registration;
}

// Everything a read at a version returns, for byte-exact comparison.
struct Snapshot {
  std::vector<TileInfo> infos;
  std::map<core::TileKey, TileData> tiles;
};

bool SameTile(const TileData& a, const TileData& b) {
  if (a.key != b.key || a.written_in != b.written_in || a.content_hash != b.content_hash ||
      a.parts.size() != b.parts.size()) {
    return false;
  }
  for (size_t i = 0; i < a.parts.size(); ++i) {
    const TilePart& x = a.parts[i];
    const TilePart& y = b.parts[i];
    if (x.codec != y.codec || x.codec_version != y.codec_version ||
        x.point_count != y.point_count || x.payload != y.payload) {
      return false;
    }
  }
  return true;
}

bool SameInfos(const std::vector<TileInfo>& a, const std::vector<TileInfo>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].key != b[i].key || a[i].written_in != b[i].written_in ||
        a[i].part_count != b[i].part_count || a[i].payload_bytes != b[i].payload_bytes ||
        a[i].point_count != b[i].point_count || a[i].content_hash != b[i].content_hash) {
      return false;
    }
  }
  return true;
}

class VersionedTilesTest : public testing::StoreContractTest {
 protected:
  void SetUp() override {
    StoreContractTest::SetUp();
    if (IsSkipped() || HasFatalFailure()) return;
    ASSERT_TRUE(store_->CreateMap("lab", "").ok());
  }

  core::Version Commit(VersionCommit commit) {
    if (commit.map_name.empty()) commit.map_name = "lab";
    if (commit.cause.empty()) commit.cause = "test";
    auto version = store_->CommitVersion(commit);
    EXPECT_TRUE(version.ok()) << version.status();
    return version.value_or(-1);
  }

  Snapshot Read(core::Version version) {
    Snapshot snapshot;
    auto infos = store_->ListTiles("lab", core::Layer::kPoints, 0, version);
    EXPECT_TRUE(infos.ok()) << infos.status();
    if (!infos.ok()) return snapshot;
    snapshot.infos = *infos;
    for (const TileInfo& info : *infos) {
      auto tile = store_->GetTile("lab", info.key, version);
      EXPECT_TRUE(tile.ok()) << tile.status();
      if (tile.ok()) snapshot.tiles.emplace(info.key, *tile);
    }
    return snapshot;
  }

  void ExpectSame(const Snapshot& before, const Snapshot& after) {
    EXPECT_TRUE(SameInfos(before.infos, after.infos));
    ASSERT_EQ(before.tiles.size(), after.tiles.size());
    for (const auto& [key, tile] : before.tiles) {
      auto it = after.tiles.find(key);
      ASSERT_NE(it, after.tiles.end()) << key.ToString();
      EXPECT_TRUE(SameTile(tile, it->second)) << key.ToString() << " changed";
    }
  }

  int64_t TileRows() {
    auto rows = harness().QueryInt64("SELECT COUNT(*) FROM tiles");
    EXPECT_TRUE(rows.ok()) << rows.status();
    return rows.value_or(-1);
  }

  // v1: A, B, C (C in 3 parts); v2: B replaced, D added; v3: A removed.
  void CommitThreeVersions() {
    VersionCommit v1;
    v1.put_tiles = {Tile(Key(0, 0), 1), Tile(Key(1, 0), 2), Tile(Key(-1, 2, 1), 3, 3)};
    ASSERT_EQ(Commit(v1), 1);
    VersionCommit v2;
    v2.put_tiles = {Tile(Key(1, 0), 20, 2), Tile(Key(5, 5), 4)};
    ASSERT_EQ(Commit(v2), 2);
    VersionCommit v3;
    v3.remove_tiles = {Key(0, 0)};
    ASSERT_EQ(Commit(v3), 3);
  }
};

TEST_P(VersionedTilesTest, ReadAtVersionIsByteIdenticalBeforeAndAfterLaterCommits) {
  VersionCommit v1;
  v1.put_tiles = {Tile(Key(0, 0), 1), Tile(Key(1, 0), 2), Tile(Key(-1, 2, 1), 3, 3)};
  ASSERT_EQ(Commit(v1), 1);
  const Snapshot at1 = Read(1);
  ASSERT_EQ(at1.infos.size(), 3u);

  VersionCommit v2;
  v2.put_tiles = {Tile(Key(1, 0), 20, 2), Tile(Key(5, 5), 4)};
  ASSERT_EQ(Commit(v2), 2);
  const Snapshot at2 = Read(2);
  ExpectSame(at1, Read(1));

  VersionCommit v3;
  v3.remove_tiles = {Key(0, 0)};
  ASSERT_EQ(Commit(v3), 3);
  ExpectSame(at1, Read(1));
  ExpectSame(at2, Read(2));

  // Reopening changes nothing either.
  store_.reset();
  store_ = OpenStore(/*read_only=*/true);
  ASSERT_NE(store_, nullptr);
  ExpectSame(at1, Read(1));
  ExpectSame(at2, Read(2));

  // What each version holds.
  ASSERT_EQ(at2.infos.size(), 4u);
  EXPECT_EQ(at2.tiles.at(Key(1, 0)).written_in, 2);
  EXPECT_EQ(at2.tiles.at(Key(1, 0)).parts.size(), 2u);
  EXPECT_EQ(at2.tiles.at(Key(0, 0)).written_in, 1);
  EXPECT_EQ(at1.tiles.at(Key(-1, 2, 1)).parts.size(), 3u);
  const Snapshot at3 = Read(kLatestVersion);
  ASSERT_EQ(at3.infos.size(), 3u);
  EXPECT_EQ(at3.tiles.count(Key(0, 0)), 0u);
  // Infos sum the parts and carry the hash of the concatenated payloads.
  const TileData& c = at1.tiles.at(Key(-1, 2, 1));
  EXPECT_EQ(c.content_hash,
            core::Fnv1a64(c.parts[0].payload + c.parts[1].payload + c.parts[2].payload));
  EXPECT_EQ(at1.infos[0].key, Key(-1, 2, 1));  // ordered by ix, iy, iz
  EXPECT_EQ(at1.infos[0].part_count, 3u);
  EXPECT_EQ(at1.infos[0].payload_bytes, 3000u + 3001u + 3002u);
  EXPECT_EQ(at1.infos[0].point_count, 103u + 104u + 105u);
  EXPECT_EQ(at1.infos[0].content_hash, c.content_hash);

  auto changed2 = store_->ListChangedTiles("lab", 2);
  ASSERT_TRUE(changed2.ok()) << changed2.status();
  EXPECT_THAT(*changed2, ElementsAre(Key(1, 0), Key(5, 5)));
  auto changed3 = store_->ListChangedTiles("lab", 3);
  ASSERT_TRUE(changed3.ok());
  EXPECT_THAT(*changed3, ElementsAre(Key(0, 0)));
}

TEST_P(VersionedTilesTest, MissingTilesAndVersionsOutOfRange) {
  CommitThreeVersions();
  auto before = store_->GetTile("lab", Key(5, 5), 1);  // written in v2
  EXPECT_TRUE(absl::IsNotFound(before.status())) << before.status();
  EXPECT_THAT(before.status().message(), HasSubstr("points/0/5_5_0"));
  auto removed = store_->GetTile("lab", Key(0, 0), 3);
  EXPECT_TRUE(absl::IsNotFound(removed.status())) << removed.status();
  EXPECT_TRUE(store_->GetTile("lab", Key(0, 0), 2).ok());
  auto future = store_->GetTile("lab", Key(0, 0), 4);
  EXPECT_TRUE(absl::IsOutOfRange(future.status())) << future.status();
  EXPECT_THAT(future.status().message(), HasSubstr("latest is 3"));
  EXPECT_TRUE(absl::IsOutOfRange(store_->ListTiles("lab", core::Layer::kPoints, 0, 9).status()));
  EXPECT_TRUE(absl::IsInvalidArgument(store_->GetTile("lab", Key(0, 0), -5).status()));
  EXPECT_TRUE(absl::IsInvalidArgument(store_->GetTile("lab", Key(0, 0, 0, 7), 1).status()));
  EXPECT_TRUE(absl::IsNotFound(store_->GetTile("nope", Key(0, 0), 1).status()));

  // Version 0 is the empty map; other layers and LODs are empty.
  auto empty = store_->ListTiles("lab", core::Layer::kPoints, 0, 0);
  ASSERT_TRUE(empty.ok()) << empty.status();
  EXPECT_TRUE(empty->empty());
  EXPECT_TRUE(absl::IsNotFound(store_->GetTile("lab", Key(0, 0), 0).status()));
  auto meshes = store_->ListTiles("lab", core::Layer::kMeshes, 0, kLatestVersion);
  ASSERT_TRUE(meshes.ok());
  EXPECT_TRUE(meshes->empty());

  // Bounding box in tile indices (inclusive).
  TileBox box;
  box.min_ix = 0;
  box.max_ix = 5;
  box.min_iy = 0;
  box.max_iy = 4;
  auto boxed = store_->ListTiles("lab", core::Layer::kPoints, 0, 2, box);
  ASSERT_TRUE(boxed.ok()) << boxed.status();
  ASSERT_EQ(boxed->size(), 2u);
  EXPECT_EQ((*boxed)[0].key, Key(0, 0));
  EXPECT_EQ((*boxed)[1].key, Key(1, 0));
}

TEST_P(VersionedTilesTest, TileInfosByKeyMatchTheListAtEachVersion) {
  CommitThreeVersions();
  const std::vector<core::TileKey> keys = {Key(5, 5), Key(0, 0), Key(1, 0), Key(9, 9)};
  for (core::Version v = 1; v <= 3; ++v) {
    auto listed = store_->ListTiles("lab", core::Layer::kPoints, 0, v);
    ASSERT_TRUE(listed.ok()) << listed.status();
    std::map<core::TileKey, TileInfo> by_key;
    for (const TileInfo& info : *listed) by_key[info.key] = info;
    auto infos = store_->GetTileInfos("lab", keys, v);
    ASSERT_TRUE(infos.ok()) << infos.status();
    ASSERT_EQ(infos->size(), keys.size());
    for (size_t i = 0; i < keys.size(); ++i) {
      const auto it = by_key.find(keys[i]);
      ASSERT_EQ((*infos)[i].has_value(), it != by_key.end()) << keys[i].ToString() << " at " << v;
      if (it == by_key.end()) continue;
      EXPECT_EQ((*infos)[i]->content_hash, it->second.content_hash);
      EXPECT_EQ((*infos)[i]->payload_bytes, it->second.payload_bytes);
      EXPECT_EQ((*infos)[i]->written_in, it->second.written_in);
      EXPECT_EQ((*infos)[i]->part_count, it->second.part_count);
    }
  }
  EXPECT_TRUE(absl::IsOutOfRange(store_->GetTileInfos("lab", keys, 4).status()));
  EXPECT_TRUE(absl::IsInvalidArgument(store_->GetTileInfos("lab", {Key(0, 0, 0, 9)}, 1).status()));
  auto range = store_->GetVersionRange("lab");
  ASSERT_TRUE(range.ok()) << range.status();
  EXPECT_EQ(range->latest, 3);
  EXPECT_EQ(range->oldest, 0);
  EXPECT_TRUE(absl::IsNotFound(store_->GetVersionRange("nope").status()));
  auto both = store_->GetMapAndVersions("lab");
  ASSERT_TRUE(both.ok()) << both.status();
  EXPECT_EQ(both->first.name, "lab");
  EXPECT_EQ(both->second.latest, 3);
  EXPECT_TRUE(absl::IsNotFound(store_->GetMapAndVersions("nope").status()));
}

// MapStore::BeginRead: everything a snapshot reads equals the one-call reads at that version.
TEST_P(VersionedTilesTest, ReadSnapshotReadsEqualTheOneCallReadsAtEveryVersion) {
  CommitThreeVersions();
  const std::vector<core::TileKey> keys = {Key(5, 5), Key(0, 0), Key(1, 0), Key(9, 9)};
  struct Reads {
    Snapshot snapshot;
    std::vector<std::optional<TileInfo>> infos;
  };
  std::map<core::Version, Reads> in_snapshot;
  {
    auto read = store_->BeginRead("lab");
    ASSERT_TRUE(read.ok()) << read.status();
    MapStore::ReadSnapshot& snapshot = **read;
    EXPECT_EQ(snapshot.map().name, "lab");
    EXPECT_EQ(snapshot.versions().latest, 3);
    EXPECT_EQ(snapshot.versions().oldest, 0);
    for (const core::Version v :
         {core::Version{1}, core::Version{2}, core::Version{3}, kLatestVersion}) {
      Reads& reads = in_snapshot[v];
      auto listed = snapshot.ListTiles(core::Layer::kPoints, 0, v);
      ASSERT_TRUE(listed.ok()) << listed.status();
      reads.snapshot.infos = *listed;
      for (const TileInfo& info : *listed) {
        auto tile = snapshot.GetTile(info.key, v);
        ASSERT_TRUE(tile.ok()) << tile.status();
        reads.snapshot.tiles.emplace(info.key, *tile);
      }
      auto infos = snapshot.GetTileInfos(keys, v);
      ASSERT_TRUE(infos.ok()) << infos.status();
      reads.infos = *infos;
    }
  }  // the snapshot ends: the store answers one-call reads again
  for (const auto& [v, reads] : in_snapshot) {
    SCOPED_TRACE(v);
    ExpectSame(Read(v), reads.snapshot);
    auto infos = store_->GetTileInfos("lab", keys, v);
    ASSERT_TRUE(infos.ok()) << infos.status();
    ASSERT_EQ(infos->size(), reads.infos.size());
    for (size_t i = 0; i < keys.size(); ++i) {
      ASSERT_EQ((*infos)[i].has_value(), reads.infos[i].has_value()) << keys[i].ToString();
      if (!reads.infos[i].has_value()) continue;
      EXPECT_TRUE(SameInfos({*(*infos)[i]}, {*reads.infos[i]})) << keys[i].ToString();
    }
  }
  // Version 3 (latest) has B (v2), D (v2), C (v1); A was removed in v3.
  EXPECT_EQ(in_snapshot[3].snapshot.infos.size(), 3u);
  EXPECT_FALSE(in_snapshot[3].infos[1].has_value());  // A
  EXPECT_TRUE(in_snapshot[2].infos[1].has_value());
  ExpectSame(in_snapshot[3].snapshot, in_snapshot[kLatestVersion].snapshot);
}

TEST_P(VersionedTilesTest, ReadSnapshotErrorsKeepItUsableAndReleaseTheStore) {
  CommitThreeVersions();
  auto unknown = store_->BeginRead("nope");
  EXPECT_TRUE(absl::IsNotFound(unknown.status())) << unknown.status();
  EXPECT_THAT(unknown.status().message(), HasSubstr("'nope'"));
  // The failed BeginRead released the store (this would wait forever otherwise).
  ASSERT_TRUE(store_->LatestVersion("lab").ok());
  {
    auto read = store_->BeginRead("lab");
    ASSERT_TRUE(read.ok()) << read.status();
    MapStore::ReadSnapshot& snapshot = **read;
    auto future = snapshot.GetTile(Key(1, 0), 4);
    EXPECT_TRUE(absl::IsOutOfRange(future.status())) << future.status();
    EXPECT_THAT(future.status().message(), HasSubstr("latest is 3"));
    EXPECT_TRUE(absl::IsInvalidArgument(snapshot.GetTile(Key(1, 0), -3).status()));
    EXPECT_TRUE(absl::IsInvalidArgument(snapshot.GetTile(Key(1, 0, 0, 7), 1).status()));
    EXPECT_TRUE(absl::IsOutOfRange(snapshot.ListTiles(core::Layer::kPoints, 0, 9).status()));
    EXPECT_TRUE(absl::IsInvalidArgument(snapshot.GetTileInfos({Key(0, 0, 0, 9)}, 1).status()));
    auto removed = snapshot.GetTile(Key(0, 0), 3);
    EXPECT_TRUE(absl::IsNotFound(removed.status())) << removed.status();
    EXPECT_THAT(removed.status().message(), HasSubstr("points/0/0_0_0"));
    // Still reading the same snapshot after the errors.
    auto tile = snapshot.GetTile(Key(1, 0), kLatestVersion);
    ASSERT_TRUE(tile.ok()) << tile.status();
    EXPECT_EQ(tile->written_in, 2);
    EXPECT_EQ(tile->parts.size(), 2u);
  }
  // Ended: the store writes and reads again.
  VersionCommit next;
  next.put_tiles = {Tile(Key(7, 7), 7)};
  EXPECT_EQ(Commit(next), 4);
  auto read = store_->BeginRead("lab");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ((*read)->versions().latest, 4);
}

// A snapshot on a reader connection sees none of the commits and compactions a writer makes
// while it is open, then the next snapshot sees all of them.
TEST_P(VersionedTilesTest, ReadSnapshotIgnoresCommitsAndCompactionWhileOpen) {
  CommitThreeVersions();
  const Snapshot at3 = Read(3);
  auto reader = harness().backend().OpenReader();
  ASSERT_TRUE(reader.ok()) << reader.status();
  {
    auto read = (*reader)->BeginRead("lab");
    ASSERT_TRUE(read.ok()) << read.status();
    MapStore::ReadSnapshot& snapshot = **read;
    auto first = snapshot.ListTiles(core::Layer::kPoints, 0, kLatestVersion);
    ASSERT_TRUE(first.ok()) << first.status();
    // The writer replaces B and C, removes D, then folds every version below 5.
    VersionCommit v4;
    v4.put_tiles = {Tile(Key(1, 0), 40), Tile(Key(-1, 2, 1), 41)};
    ASSERT_EQ(Commit(v4), 4);
    VersionCommit v5;
    v5.remove_tiles = {Key(5, 5)};
    ASSERT_EQ(Commit(v5), 5);
    auto compacted = store_->CompactHistory("lab", 5);
    ASSERT_TRUE(compacted.ok()) << compacted.status();
    ASSERT_GT(compacted->tile_rows_deleted, 0u);

    EXPECT_EQ(snapshot.versions().latest, 3);
    Snapshot seen;
    auto listed = snapshot.ListTiles(core::Layer::kPoints, 0, kLatestVersion);
    ASSERT_TRUE(listed.ok()) << listed.status();
    seen.infos = *listed;
    for (const TileInfo& info : *listed) {
      auto tile = snapshot.GetTile(info.key, 3);
      ASSERT_TRUE(tile.ok()) << tile.status();
      seen.tiles.emplace(info.key, *tile);
    }
    ExpectSame(at3, seen);
    EXPECT_TRUE(SameInfos(*first, seen.infos));
    EXPECT_TRUE(absl::IsOutOfRange(snapshot.GetTile(Key(1, 0), 4).status()));
  }
  auto read = (*reader)->BeginRead("lab");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ((*read)->versions().latest, 5);
  EXPECT_EQ((*read)->versions().oldest, 5);
  auto folded = (*read)->GetTile(Key(1, 0), 3);
  EXPECT_TRUE(absl::IsOutOfRange(folded.status())) << folded.status();
  auto b = (*read)->GetTile(Key(1, 0), kLatestVersion);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(b->written_in, 4);
  auto d = (*read)->GetTileInfos({Key(5, 5)}, 5);  // removed in v5
  ASSERT_TRUE(d.ok()) << d.status();
  ASSERT_EQ(d->size(), 1u);
  EXPECT_FALSE((*d)[0].has_value());
}

// While a writer thread commits version after version (each rewriting every tile), every
// snapshot taken meanwhile reads one version only: the listing, the infos and the payloads of all
// tiles are those that version wrote.
TEST_P(VersionedTilesTest, ReadSnapshotIsOneVersionWhileAWriterCommits) {
  const std::vector<core::TileKey> keys = {Key(0, 0), Key(1, 0), Key(0, 1), Key(1, 1)};
  auto commit_all = [&](uint32_t seed) {
    VersionCommit commit;
    for (const core::TileKey& key : keys) commit.put_tiles.push_back(Tile(key, seed, 2, 2000));
    return Commit(commit);
  };
  ASSERT_EQ(commit_all(1), 1);
  auto reader = harness().backend().OpenReader();
  ASSERT_TRUE(reader.ok()) << reader.status();

  constexpr int kCommits = 40;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    for (int i = 2; i <= kCommits; ++i) commit_all(static_cast<uint32_t>(i));
    done = true;
  });
  int snapshots = 0;
  std::set<core::Version> seen;
  while (!done || snapshots == 0) {
    auto read = (*reader)->BeginRead("lab");
    ASSERT_TRUE(read.ok()) << read.status();
    MapStore::ReadSnapshot& snapshot = **read;
    const core::Version latest = snapshot.versions().latest;
    seen.insert(latest);
    ++snapshots;
    auto listed = snapshot.ListTiles(core::Layer::kPoints, 0, kLatestVersion);
    ASSERT_TRUE(listed.ok()) << listed.status();
    ASSERT_EQ(listed->size(), keys.size());
    auto infos = snapshot.GetTileInfos(keys, kLatestVersion);
    ASSERT_TRUE(infos.ok()) << infos.status();
    for (size_t i = 0; i < keys.size(); ++i) {
      ASSERT_TRUE((*infos)[i].has_value());
      EXPECT_EQ((*infos)[i]->written_in, latest);
      EXPECT_EQ((*listed)[i].written_in, latest);
      auto tile = snapshot.GetTile(keys[i], kLatestVersion);
      ASSERT_TRUE(tile.ok()) << tile.status();
      EXPECT_EQ(tile->written_in, latest);
      // The payload is the one version `latest` wrote (seed = version), and matches the info.
      EXPECT_TRUE(SameTile(*tile,
                           [&] {
                             TileData expected;
                             expected.key = keys[i];
                             expected.written_in = latest;
                             expected.parts =
                                 Tile(keys[i], static_cast<uint32_t>(latest), 2, 2000).parts;
                             expected.content_hash = TileContentHash(expected.parts);
                             return expected;
                           }()))
          << keys[i].ToString() << " at " << latest;
      EXPECT_EQ(tile->content_hash, (*infos)[i]->content_hash);
    }
  }
  writer.join();
  EXPECT_GT(snapshots, 0);
  std::cout << "snapshots " << snapshots << ", distinct versions seen " << seen.size() << "\n";
  auto last = (*reader)->GetVersionRange("lab");
  ASSERT_TRUE(last.ok());
  EXPECT_EQ(last->latest, kCommits);
}

TEST_P(VersionedTilesTest, VersionsAreListedAndLatestIsTracked) {
  auto none = store_->LatestVersion("lab");
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(*none, 0);
  ASSERT_TRUE(store_->InsertScan(Scan("lab", "s", 1)).ok());
  VersionCommit commit;
  commit.cause = "scan 1 registered";
  commit.scan_id = 1;
  commit.created_ns = 123;
  commit.put_tiles = {Tile(Key(0, 0), 1), Tile(Key(0, 1), 2)};
  ASSERT_EQ(Commit(commit), 1);
  VersionCommit second;
  second.cause = "structure";
  second.remove_tiles = {Key(0, 1)};
  ASSERT_EQ(Commit(second), 2);
  auto versions = store_->ListVersions("lab");
  ASSERT_TRUE(versions.ok()) << versions.status();
  ASSERT_EQ(versions->size(), 2u);
  EXPECT_EQ((*versions)[0].version, 1);
  EXPECT_EQ((*versions)[0].cause, "scan 1 registered");
  EXPECT_EQ((*versions)[0].scan_id, 1);
  EXPECT_EQ((*versions)[0].created_ns, 123);
  EXPECT_EQ((*versions)[0].tiles_put, 2u);
  EXPECT_EQ((*versions)[1].scan_id, 0);
  EXPECT_EQ((*versions)[1].tiles_removed, 1u);
  EXPECT_GT((*versions)[1].created_ns, 0);
  auto latest = store_->LatestVersion("lab");
  ASSERT_TRUE(latest.ok());
  EXPECT_EQ(*latest, 2);
  auto stats = store_->GetMapStats("lab");
  ASSERT_TRUE(stats.ok()) << stats.status();
  EXPECT_EQ(stats->latest_version, 2);
  EXPECT_EQ(stats->oldest_version, 0);
  EXPECT_EQ(stats->pending, 1u);
}

TEST_P(VersionedTilesTest, CompactionFoldsHistoryAndKeepsLaterReads) {
  CommitThreeVersions();
  const Snapshot at2 = Read(2);
  const Snapshot at3 = Read(3);
  const int64_t rows_before = TileRows();

  auto compacted = store_->CompactHistory("lab", 2);
  ASSERT_TRUE(compacted.ok()) << compacted.status();
  EXPECT_EQ(compacted->oldest_version, 2);
  EXPECT_EQ(compacted->tile_rows_deleted, 1u);  // B as written in v1, replaced in v2
  EXPECT_EQ(compacted->versions_deleted, 1u);
  EXPECT_EQ(TileRows(), rows_before - 1);

  auto folded = store_->GetTile("lab", Key(0, 0), 1);
  EXPECT_TRUE(absl::IsOutOfRange(folded.status())) << folded.status();
  EXPECT_THAT(folded.status().message(), HasSubstr("oldest kept version is 2"));
  EXPECT_TRUE(absl::IsOutOfRange(store_->ListTiles("lab", core::Layer::kPoints, 0, 0).status()));
  EXPECT_TRUE(absl::IsOutOfRange(store_->GetRegistrations("lab", "", 1).status()));
  ExpectSame(at2, Read(2));
  ExpectSame(at3, Read(3));
  auto versions = store_->ListVersions("lab");
  ASSERT_TRUE(versions.ok());
  ASSERT_EQ(versions->size(), 2u);
  EXPECT_EQ(versions->front().version, 2);
  auto oldest = store_->OldestVersion("lab");
  ASSERT_TRUE(oldest.ok());
  EXPECT_EQ(*oldest, 2);

  // Folding to the latest leaves the current map only; lower targets are no-ops.
  auto again = store_->CompactHistory("lab", 1);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->tile_rows_deleted, 0u);
  EXPECT_EQ(again->oldest_version, 2);
  auto all = store_->CompactHistory("lab", 3);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->tile_rows_deleted, 1u);  // A, removed in v3
  ExpectSame(at3, Read(3));
  EXPECT_EQ(TileRows(), 1 + 2 + 3);  // B (2 parts), D, C (3 parts)
  EXPECT_TRUE(absl::IsOutOfRange(store_->CompactHistory("lab", 4).status()));

  // Later commits continue from the latest version.
  VersionCommit next;
  next.put_tiles = {Tile(Key(9, 9), 9)};
  EXPECT_EQ(Commit(next), 4);
  ExpectSame(at3, Read(3));
}

TEST_P(VersionedTilesTest, RetentionKeepsTheLastVersions) {
  MapSettings settings;
  settings.history_keep_versions = 3;
  ASSERT_TRUE(store_->CreateMap("kept", "", settings).ok());
  for (int i = 1; i <= 10; ++i) {
    VersionCommit commit;
    commit.map_name = "kept";
    commit.put_tiles = {Tile(Key(0, 0), static_cast<uint32_t>(i))};
    ASSERT_EQ(Commit(commit), i);
  }
  auto oldest = store_->OldestVersion("kept");
  ASSERT_TRUE(oldest.ok());
  EXPECT_EQ(*oldest, 8);
  EXPECT_TRUE(absl::IsOutOfRange(store_->GetTile("kept", Key(0, 0), 7).status()));
  for (core::Version v = 8; v <= 10; ++v) {
    auto tile = store_->GetTile("kept", Key(0, 0), v);
    ASSERT_TRUE(tile.ok()) << tile.status();
    EXPECT_EQ(tile->written_in, v);
    EXPECT_EQ(tile->parts[0].payload, Tile(Key(0, 0), static_cast<uint32_t>(v)).parts[0].payload);
  }
  EXPECT_EQ(TileRows(), 3);
}

TEST_P(VersionedTilesTest, RegistrationsRoundTrip) {
  std::vector<int64_t> ids;
  for (const auto& [session, seq] : std::vector<std::pair<std::string, uint64_t>>{
           {"b", 1}, {"a", 1}, {"a", 2}, {"b", 2}, {"a", 3}}) {
    auto inserted = store_->InsertScan(Scan("lab", session, seq));
    ASSERT_TRUE(inserted.ok()) << inserted.status();
    ids.push_back(inserted->scan_id);
  }
  auto pending = store_->ListScansWithoutRegistration("lab");
  ASSERT_TRUE(pending.ok());
  EXPECT_EQ(*pending, ids);

  VersionCommit v1;
  v1.put_tiles = {Tile(Key(0, 0), 1)};
  v1.registrations = {Registered(ids[0], 1.0), Registered(ids[1], 2.0)};
  ASSERT_EQ(Commit(v1), 1);
  VersionCommit v2;
  ScanRegistration rejected = Registered(ids[2], 3.0);
  rejected.status = RegistrationStatus::kUnregistered;
  rejected.reason = "fitness 0.4 above 0.1";
  rejected.corrected = rejected.guess;
  rejected.registered_ns = 77;
  v2.registrations = {rejected};
  ASSERT_EQ(Commit(v2), 2);

  auto at1 = store_->GetRegistrations("lab", "", 1);
  ASSERT_TRUE(at1.ok()) << at1.status();
  ASSERT_EQ(at1->size(), 2u);
  EXPECT_EQ((*at1)[0].session_name, "a");  // session, then seq
  EXPECT_EQ((*at1)[0].scan_id, ids[1]);
  EXPECT_EQ((*at1)[1].session_name, "b");

  auto all = store_->GetRegistrations("lab", "", kLatestVersion);
  ASSERT_TRUE(all.ok()) << all.status();
  ASSERT_EQ(all->size(), 3u);
  const RegistrationRecord& a1 = (*all)[0];
  const ScanRegistration expected = Registered(ids[1], 2.0);
  EXPECT_EQ(a1.seq, 1u);
  EXPECT_EQ(a1.robot_name, "r1");
  EXPECT_EQ(a1.stamp_ns, Scan("lab", "a", 1).stamp_ns);
  EXPECT_EQ(a1.status, RegistrationStatus::kRegistered);
  EXPECT_EQ(a1.version, 1);
  EXPECT_EQ(a1.iterations, 12);
  EXPECT_EQ(a1.fitness, expected.fitness);
  EXPECT_EQ(a1.guess.translation, expected.guess.translation);
  EXPECT_EQ(a1.guess.rotation.coeffs(), expected.guess.rotation.coeffs());
  EXPECT_EQ(a1.corrected.translation, expected.corrected.translation);
  EXPECT_EQ(a1.corrected.rotation.coeffs(), expected.corrected.rotation.coeffs());
  EXPECT_GT(a1.registered_ns, 0);
  const RegistrationRecord& a2 = (*all)[1];
  EXPECT_EQ(a2.status, RegistrationStatus::kUnregistered);
  EXPECT_EQ(a2.reason, "fitness 0.4 above 0.1");
  EXPECT_EQ(a2.version, 2);
  EXPECT_EQ(a2.registered_ns, 77);

  auto session_b = store_->GetRegistrations("lab", "b", kLatestVersion);
  ASSERT_TRUE(session_b.ok());
  ASSERT_EQ(session_b->size(), 1u);
  EXPECT_EQ((*session_b)[0].scan_id, ids[0]);
  EXPECT_TRUE(absl::IsNotFound(store_->GetRegistrations("lab", "zz", 1).status()));
  EXPECT_TRUE(absl::IsOutOfRange(store_->GetRegistrations("lab", "", 3).status()));

  auto counts = store_->GetRegistrationCounts("lab");
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->registered, 2u);
  EXPECT_EQ(counts->unregistered, 1u);
  EXPECT_EQ(counts->pending, 2u);
  auto left = store_->ListScansWithoutRegistration("lab");
  ASSERT_TRUE(left.ok());
  EXPECT_THAT(*left, ElementsAre(ids[3], ids[4]));
  auto stats = store_->GetMapStats("lab");
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->registered, 2u);
  EXPECT_EQ(stats->unregistered, 1u);
  EXPECT_EQ(stats->pending, 2u);

  // A later result replaces the earlier one (upsert).
  VersionCommit v3;
  v3.registrations = {Registered(ids[2], 3.5)};
  ASSERT_EQ(Commit(v3), 3);
  counts = store_->GetRegistrationCounts("lab");
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->registered, 3u);
  EXPECT_EQ(counts->unregistered, 0u);
}

TEST_P(VersionedTilesTest, FailedCommitWritesNothing) {
  ASSERT_TRUE(store_->CreateMap("other", "").ok());
  auto foreign = store_->InsertScan(Scan("other", "s", 1));
  ASSERT_TRUE(foreign.ok());
  VersionCommit v1;
  v1.put_tiles = {Tile(Key(0, 0), 1)};
  ASSERT_EQ(Commit(v1), 1);
  const Snapshot at1 = Read(1);
  const int64_t rows = TileRows();

  auto expect_nothing_written = [&](const absl::Status& status, absl::StatusCode code) {
    EXPECT_EQ(status.code(), code) << status;
    auto latest = store_->LatestVersion("lab");
    ASSERT_TRUE(latest.ok());
    EXPECT_EQ(*latest, 1);
    EXPECT_EQ(TileRows(), rows);
    ExpectSame(at1, Read(kLatestVersion));
    auto counts = store_->GetRegistrationCounts("other");
    ASSERT_TRUE(counts.ok());
    EXPECT_EQ(counts->pending, 1u);
  };

  // Fails after tiles were closed and inserted: the registration names a scan of another map.
  VersionCommit wrong_scan;
  wrong_scan.map_name = "lab";
  wrong_scan.cause = "x";
  wrong_scan.put_tiles = {Tile(Key(0, 0), 5), Tile(Key(3, 3), 6)};
  wrong_scan.registrations = {Registered(foreign->scan_id, 1.0)};
  expect_nothing_written(store_->CommitVersion(wrong_scan).status(),
                         absl::StatusCode::kFailedPrecondition);

  VersionCommit bad_remove = wrong_scan;
  bad_remove.registrations.clear();
  bad_remove.remove_tiles = {Key(7, 7)};
  expect_nothing_written(store_->CommitVersion(bad_remove).status(),
                         absl::StatusCode::kFailedPrecondition);

  VersionCommit wrong_cause_scan = wrong_scan;
  wrong_cause_scan.registrations.clear();
  wrong_cause_scan.scan_id = foreign->scan_id;
  expect_nothing_written(store_->CommitVersion(wrong_cause_scan).status(),
                         absl::StatusCode::kFailedPrecondition);

  VersionCommit unknown_map = wrong_scan;
  unknown_map.map_name = "nope";
  expect_nothing_written(store_->CommitVersion(unknown_map).status(), absl::StatusCode::kNotFound);

  VersionCommit stale = wrong_scan;
  stale.registrations.clear();
  stale.expected_latest = 0;
  expect_nothing_written(store_->CommitVersion(stale).status(), absl::StatusCode::kAborted);

  VersionCommit twice = stale;
  twice.expected_latest = kLatestVersion;
  twice.put_tiles.push_back(Tile(Key(0, 0), 8));
  expect_nothing_written(store_->CommitVersion(twice).status(), absl::StatusCode::kInvalidArgument);

  VersionCommit too_big = stale;
  too_big.expected_latest = kLatestVersion;
  too_big.put_tiles[1].parts[0].payload.assign(kMaxTilePartBytes + 1, 'x');
  expect_nothing_written(store_->CommitVersion(too_big).status(),
                         absl::StatusCode::kInvalidArgument);

  VersionCommit no_parts = stale;
  no_parts.expected_latest = kLatestVersion;
  no_parts.put_tiles[1].parts.clear();
  expect_nothing_written(store_->CommitVersion(no_parts).status(),
                         absl::StatusCode::kInvalidArgument);

  VersionCommit no_cause = stale;
  no_cause.expected_latest = kLatestVersion;
  no_cause.cause.clear();
  expect_nothing_written(store_->CommitVersion(no_cause).status(),
                         absl::StatusCode::kInvalidArgument);

  // The store is still usable and the next version is 2.
  VersionCommit good = stale;
  good.expected_latest = 1;
  EXPECT_EQ(Commit(good), 2);
}

TEST_P(VersionedTilesTest, CurrentTilesReloadAfterRestart) {
  CommitThreeVersions();
  const Snapshot at3 = Read(3);
  store_.reset();
  auto reopened = harness().backend().OpenWriter();
  ASSERT_TRUE(reopened.ok()) << reopened.status();
  store_ = std::move(*reopened);

  std::vector<TileData> visited;
  auto version =
      store_->ForEachCurrentTile("lab", core::Layer::kPoints, 0, [&visited](const TileData& tile) {
        visited.push_back(tile);
        return absl::OkStatus();
      });
  ASSERT_TRUE(version.ok()) << version.status();
  EXPECT_EQ(*version, 3);
  ASSERT_EQ(visited.size(), at3.tiles.size());
  for (const TileData& tile : visited) {
    EXPECT_TRUE(SameTile(tile, at3.tiles.at(tile.key))) << tile.key.ToString();
  }
  auto listed = store_->ListCurrentTiles("lab", core::Layer::kPoints, 0);
  ASSERT_TRUE(listed.ok());
  EXPECT_EQ(listed->size(), 3u);

  // A visitor's error stops the walk and is returned as is.
  int calls = 0;
  auto stopped =
      store_->ForEachCurrentTile("lab", core::Layer::kPoints, 0, [&calls](const TileData&) {
        ++calls;
        return absl::CancelledError("enough");
      });
  EXPECT_TRUE(absl::IsCancelled(stopped.status()));
  EXPECT_EQ(calls, 1);
}

TEST_P(VersionedTilesTest, DamagedPayloadIsReportedAsDataLoss) {
  VersionCommit v1;
  v1.put_tiles = {Tile(Key(0, 0), 1)};
  ASSERT_EQ(Commit(v1), 1);
  ASSERT_TRUE(
      harness().Exec("UPDATE tiles SET payload = substr(payload, 1, 4), payload_bytes = 4").ok());
  auto tile = store_->GetTile("lab", Key(0, 0), 1);
  EXPECT_TRUE(absl::IsDataLoss(tile.status())) << tile.status();
}

TEST_P(VersionedTilesTest, MapSettings) {
  auto lab = store_->GetMap("lab");
  ASSERT_TRUE(lab.ok());
  EXPECT_EQ(lab->settings.registration_method, "ndt");
  EXPECT_EQ(lab->settings.tile_edge_m, 8.0);
  EXPECT_EQ(lab->settings.voxel_leaf_m, 0.02);
  EXPECT_EQ(lab->settings.history_keep_versions, 0);

  MapSettings icp;
  icp.registration_method = "icp";
  icp.tile_edge_m = 4.0;
  ASSERT_TRUE(store_->CreateMap("hall", "", icp).ok());
  auto hall = store_->GetMap("hall");
  ASSERT_TRUE(hall.ok());
  EXPECT_EQ(hall->settings.registration_method, "icp");
  EXPECT_EQ(hall->settings.tile_edge_m, 4.0);

  MapSettings bad;
  bad.registration_method = "magic";
  EXPECT_TRUE(absl::IsInvalidArgument(store_->CreateMap("x", "", bad).status()));
  bad = MapSettings();
  bad.tile_edge_m = 0.0;
  EXPECT_TRUE(absl::IsInvalidArgument(store_->CreateMap("x", "", bad).status()));
  EXPECT_TRUE(absl::IsNotFound(store_->GetMap("x").status()));

  MapSettings gicp = lab->settings;
  gicp.registration_method = "gicp";
  ASSERT_TRUE(store_->SetMapSettings("lab", gicp).ok());
  VersionCommit v1;
  v1.put_tiles = {Tile(Key(0, 0), 1)};
  ASSERT_EQ(Commit(v1), 1);
  MapSettings wider = gicp;
  wider.tile_edge_m = 16.0;
  EXPECT_TRUE(absl::IsFailedPrecondition(store_->SetMapSettings("lab", wider)));
  gicp.history_keep_versions = 5;
  EXPECT_TRUE(store_->SetMapSettings("lab", gicp).ok());
  lab = store_->GetMap("lab");
  ASSERT_TRUE(lab.ok());
  EXPECT_EQ(lab->settings.registration_method, "gicp");
  EXPECT_EQ(lab->settings.history_keep_versions, 5);
  EXPECT_EQ(lab->settings.tile_edge_m, 8.0);
}

// Measures (does not assert) the writer's hot path: one commit per registered scan.
TEST_P(VersionedTilesTest, CommitTiming500x10Tiles) {
  constexpr int kCommits = 500;
  constexpr int kTilesPerCommit = 10;
  constexpr size_t kTileBytes = 16 * 1024;
  std::vector<int64_t> scan_ids;
  for (int i = 0; i < kCommits; ++i) {
    auto inserted = store_->InsertScan(Scan("lab", "s", static_cast<uint64_t>(i)));
    ASSERT_TRUE(inserted.ok());
    scan_ids.push_back(inserted->scan_id);
  }
  // Prepare outside the timed loop; each commit rewrites 10 tiles of a sliding 8×8 window, so
  // most puts replace a current tile.
  std::vector<VersionCommit> commits(kCommits);
  for (int i = 0; i < kCommits; ++i) {
    VersionCommit& commit = commits[static_cast<size_t>(i)];
    commit.map_name = "lab";
    commit.cause = "scan registered";
    commit.scan_id = scan_ids[static_cast<size_t>(i)];
    for (int t = 0; t < kTilesPerCommit; ++t) {
      commit.put_tiles.push_back(Tile(Key(i / 20 + t % 8, t / 8 + (i % 3)),
                                      static_cast<uint32_t>(i * 16 + t), 1, kTileBytes));
    }
    commit.registrations = {Registered(commit.scan_id, i)};
  }
  std::vector<double> ms;
  ms.reserve(kCommits);
  const auto start = std::chrono::steady_clock::now();
  for (const VersionCommit& commit : commits) {
    const auto t0 = std::chrono::steady_clock::now();
    auto version = store_->CommitVersion(commit);
    ASSERT_TRUE(version.ok()) << version.status();
    ms.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  const double total_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  auto mean = [&ms](size_t from, size_t to) {
    double sum = 0;
    for (size_t i = from; i < to; ++i) sum += ms[i];
    return sum / static_cast<double>(to - from);
  };
  std::cout << "[timing] " << kCommits << " CommitVersion x " << kTilesPerCommit << " tiles x "
            << kTileBytes / 1024 << " KiB (" << GetParam() << "): total " << total_ms
            << " ms, mean " << total_ms / kCommits << " ms/commit, first 50 " << mean(0, 50)
            << " ms, last 50 " << mean(kCommits - 50, kCommits) << " ms\n";
  RecordProperty("commit_total_ms", std::to_string(total_ms));
  auto counts = store_->GetRegistrationCounts("lab");
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->registered, static_cast<uint64_t>(kCommits));
  auto latest = store_->LatestVersion("lab");
  ASSERT_TRUE(latest.ok());
  EXPECT_EQ(*latest, kCommits);
}

INSTANTIATE_STORE_CONTRACT(VersionedTilesTest);

}  // namespace
}  // namespace hybridmap::storage
