// MapStore contract, every backend: DeleteMap removes one map and everything of it, in one
// transaction, and leaves every other map exactly as it was.
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "storage/contract/store_harness.h"
#include "storage/testing/scan_records.h"

namespace hybridmap::storage {
namespace {

using testing::MakeScan;

constexpr core::Layer kLayers[] = {core::Layer::kPoints, core::Layer::kStructure,
                                   core::Layer::kObjects};
// Every table that holds rows of a map, and its map column.
constexpr const char* kMapTables[] = {"sessions",           "scans",      "map_versions", "tiles",
                                      "scan_registrations", "map_models", "hybrid_state"};

TilePart Part(const std::string& payload) {
  TilePart p;
  p.codec = "test";
  p.codec_version = "1";
  p.point_count = 1;
  p.payload = payload;
  return p;
}

class DeleteMapTest : public testing::StoreContractTest {
 protected:
  // A map with two sessions of scans, three versions of tiles in three layers (one tile
  // replaced, one removed), registration results, an uploaded model, a hybrid pass's state and a
  // requested rebuild. `salt` makes two maps' bytes differ.
  void Fill(const std::string& map, int salt) {
    ASSERT_TRUE(store_->CreateMap(map, "about " + map).ok());
    std::vector<int64_t> ids;
    for (uint64_t seq = 1; seq <= 3; ++seq) {
      for (const char* session : {"a", "b"}) {
        auto inserted = store_->InsertScan(
            MakeScan(map, "r1", absl::StrCat(map, ".", session), seq + salt * 10, 300 + seq));
        ASSERT_TRUE(inserted.ok()) << inserted.status();
        ids.push_back(inserted->scan_id);
      }
    }
    for (int v = 0; v < 3; ++v) {
      VersionCommit c;
      c.map_name = map;
      c.cause = absl::StrCat("version ", v);
      c.scan_id = ids[v];
      for (const core::Layer layer : kLayers) {
        TileWrite t;
        t.key.layer = layer;
        t.key.ix = v == 2 ? 0 : v;  // version 2 replaces version 0's tiles
        t.parts = {Part(absl::StrCat(map, salt, "/", v)), Part("second part")};
        c.put_tiles.push_back(t);
      }
      if (v == 2) c.remove_tiles.push_back({core::Layer::kPoints, 0, 1, 0, 0});
      ScanRegistration r;
      r.scan_id = ids[v];
      r.corrected = testing::MakePose(v, salt, 0, 0);
      r.guess = r.corrected;
      r.fitness = 0.01 * v;
      c.registrations.push_back(r);
      c.hybrid_source_version = v == 1 ? 1 : 0;
      auto version = store_->CommitVersion(c);
      ASSERT_TRUE(version.ok()) << version.status();
    }
    ModelRecord model;
    model.model_id = "chair_" + map;
    model.class_name = "chair";
    model.vertices = 8;
    model.triangles = 12;
    model.size_m = {0.5, 0.4, 0.9};
    model.mesh = std::string(100 + salt, 'p');
    ASSERT_TRUE(store_->PutModel(map, model, false).ok());
    ASSERT_TRUE(store_->RequestHybridRebuild(map).ok());
  }

  // Everything the store answers about `map`, as text: record, stats, sessions, scans with
  // payloads, versions, every tile of every layer at every version with its parts,
  // registrations, models with meshes, hybrid state.
  std::string Dump(const std::string& map) {
    std::string out;
    auto record = store_->GetMap(map);
    auto stats = store_->GetMapStats(map);
    auto scans = store_->ListScans(map, "", /*with_payload=*/true);
    auto versions = store_->ListVersions(map);
    auto registrations = store_->GetRegistrations(map, "", kLatestVersion);
    auto models = store_->ListModels(map, /*with_mesh=*/true);
    auto hybrid = store_->GetHybridState(map);
    EXPECT_TRUE(record.ok() && stats.ok() && scans.ok() && versions.ok() && registrations.ok() &&
                models.ok() && hybrid.ok());
    if (!record.ok() || !stats.ok() || !scans.ok() || !versions.ok() || !registrations.ok() ||
        !models.ok() || !hybrid.ok()) {
      return out;
    }
    absl::StrAppend(&out, record->id, record->name, record->description, record->created_ns, "|",
                    stats->scans, stats->sessions, stats->robots, stats->payload_bytes,
                    stats->points, stats->latest_version, stats->oldest_version, stats->registered,
                    stats->pending, "\n");
    for (const SessionRecord& s : stats->session_list) {
      absl::StrAppend(&out, "session ", s.session_name, s.robot_name, s.scan_count, s.last_seq,
                      s.first_stamp_ns, s.last_stamp_ns, "\n");
    }
    for (const ScanRecord& s : *scans) {
      absl::StrAppend(&out, "scan ", s.id, s.session_name, s.seq, s.stamp_ns, s.received_ns,
                      s.payload_crc32, s.payload, "\n");
    }
    for (const VersionRecord& v : *versions) {
      absl::StrAppend(&out, "version ", v.version, v.cause, v.created_ns, v.scan_id, v.tiles_put,
                      v.tiles_removed, "\n");
      for (const core::Layer layer : kLayers) {
        auto tiles = store_->ListTiles(map, layer, 0, v.version);
        EXPECT_TRUE(tiles.ok()) << tiles.status();
        for (const TileInfo& info : tiles.value_or(std::vector<TileInfo>{})) {
          auto tile = store_->GetTile(map, info.key, v.version);
          EXPECT_TRUE(tile.ok()) << tile.status();
          absl::StrAppend(&out, "  tile ", static_cast<int>(info.key.layer), info.key.ix,
                          info.written_in, info.content_hash);
          for (const TilePart& p : tile.ok() ? tile->parts : std::vector<TilePart>{}) {
            absl::StrAppend(&out, " ", p.codec, p.codec_version, p.point_count, p.payload);
          }
          out += "\n";
        }
      }
    }
    for (const RegistrationRecord& r : *registrations) {
      absl::StrAppend(&out, "registration ", r.scan_id, r.version, r.fitness,
                      r.corrected.translation.x(), r.corrected.translation.y(), "\n");
    }
    for (const ModelRecord& m : *models) {
      absl::StrAppend(&out, "model ", m.model_id, m.uploaded_ns, m.mesh, "\n");
    }
    absl::StrAppend(&out, "hybrid ", hybrid->source_version, hybrid->pass_version, hybrid->passes,
                    hybrid->updated_ns, hybrid->rebuild_requested_ns, "\n");
    return out;
  }

  int64_t Rows(const std::string& table, int64_t map_id) {
    auto rows = harness().QueryInt64(
        absl::StrCat("SELECT COUNT(*) FROM ", table, " WHERE map_id = ", map_id));
    EXPECT_TRUE(rows.ok()) << table << ": " << rows.status();
    return rows.value_or(-1);
  }
};

TEST_P(DeleteMapTest, DeletingOneMapRemovesAllOfItAndLeavesAnotherByteIdentical) {
  Fill("lab", 1);
  Fill("depot", 2);
  if (HasFatalFailure()) return;
  const int64_t lab_id = store_->GetMap("lab")->id;
  const int64_t depot_id = store_->GetMap("depot")->id;
  const std::string depot = Dump("depot");
  std::vector<int64_t> depot_rows;
  for (const char* table : kMapTables) {
    depot_rows.push_back(Rows(table, depot_id));
    EXPECT_GT(Rows(table, lab_id), 0) << table << " of lab was not filled";
  }

  absl::StatusOr<MapDeletion> deleted = store_->DeleteMap("lab");
  ASSERT_TRUE(deleted.ok()) << deleted.status();
  EXPECT_EQ(deleted->sessions, 2u);
  EXPECT_EQ(deleted->scans, 6u);
  EXPECT_EQ(deleted->versions, 3u);
  EXPECT_EQ(deleted->tile_rows, 3u * 3u * 2u);  // 3 versions × 3 layers × 2 parts, all kept
  EXPECT_EQ(deleted->models, 1u);

  EXPECT_EQ(store_->GetMap("lab").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->GetMapStats("lab").status().code(), absl::StatusCode::kNotFound);
  for (const char* table : kMapTables) EXPECT_EQ(Rows(table, lab_id), 0) << table;
  auto maps = store_->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);
  EXPECT_EQ((*maps)[0].name, "depot");
  // The other map: the same answers, byte for byte, and the same rows.
  EXPECT_EQ(Dump("depot"), depot);
  for (size_t i = 0; i < std::size(kMapTables); ++i) {
    EXPECT_EQ(Rows(kMapTables[i], depot_id), depot_rows[i]) << kMapTables[i];
  }
  auto integrity = store_->IntegrityCheck();
  ASSERT_TRUE(integrity.ok()) << integrity.status();
  EXPECT_EQ(*integrity, "ok");

  // Again: NOT_FOUND, nothing changes.
  EXPECT_EQ(store_->DeleteMap("lab").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store_->DeleteMap("nowhere").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(Dump("depot"), depot);
}

// A map made again under the deleted one's name is new and empty: no scan, version, tile,
// model or hybrid state of the old one shows through, its sessions start afresh (the same
// session and seq are a new scan, not a duplicate), and the robot of the old map still uploads.
TEST_P(DeleteMapTest, AMapMadeAgainUnderTheNameIsEmpty) {
  Fill("lab", 1);
  if (HasFatalFailure()) return;
  ASSERT_TRUE(store_->DeleteMap("lab").ok());
  auto again = store_->CreateMap("lab", "");
  ASSERT_TRUE(again.ok()) << again.status();
  auto stats = store_->GetMapStats("lab");
  ASSERT_TRUE(stats.ok()) << stats.status();
  EXPECT_EQ(stats->scans, 0u);
  EXPECT_EQ(stats->sessions, 0u);
  EXPECT_EQ(stats->latest_version, 0);
  for (const core::Layer layer : kLayers) {
    auto tiles = store_->ListTiles("lab", layer, 0, kLatestVersion);
    ASSERT_TRUE(tiles.ok()) << tiles.status();
    EXPECT_TRUE(tiles->empty());
  }
  auto models = store_->ListModels("lab", false);
  ASSERT_TRUE(models.ok());
  EXPECT_TRUE(models->empty());
  auto hybrid = store_->GetHybridState("lab");
  ASSERT_TRUE(hybrid.ok());
  EXPECT_EQ(hybrid->passes, 0u);
  EXPECT_EQ(hybrid->rebuild_requested_ns, 0);
  EXPECT_EQ(store_->GetSession("lab", "lab.a").status().code(), absl::StatusCode::kNotFound);
  auto inserted = store_->InsertScan(MakeScan("lab", "r1", "lab.a", 11, 301));
  ASSERT_TRUE(inserted.ok()) << inserted.status();
  EXPECT_FALSE(inserted->duplicate);
  // An empty map deletes too.
  ASSERT_TRUE(store_->CreateMap("empty", "").ok());
  absl::StatusOr<MapDeletion> empty = store_->DeleteMap("empty");
  ASSERT_TRUE(empty.ok()) << empty.status();
  EXPECT_EQ(empty->scans + empty->versions + empty->tile_rows + empty->sessions, 0u);
}

INSTANTIATE_STORE_CONTRACT(DeleteMapTest);

}  // namespace
}  // namespace hybridmap::storage
