// The first paper's pass (mapping/hybrid) through the scheduler on a simulated lab map: a full
// pass, then an incremental one after one more stop; both committed as one version each, the
// floor found within 2 cm and its id kept across the passes.
#include <gtest/gtest.h>

#include <filesystem>

#include "core/draco_codec.h"
#include "core/hybrid_codec.h"
#include "engine/hybrid_scheduler.h"
#include "mapping/geometry/tiles.h"
#include "mapping/testing/hybrid_lab.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap::engine {
namespace {

namespace fs = std::filesystem;

// Commits `cloud` merged into the current LOD-0 tiles of the map (like the map worker does).
void CommitStop(storage::MapStore& store, const core::PointCloud& cloud,
                std::map<core::TileKey, core::PointCloud>* tiles) {
  mapping::TileOptions to;
  storage::VersionCommit c;
  c.map_name = "lab";
  c.cause = "scans registered";
  for (auto& [key, added] : mapping::BinIntoTiles(cloud, to, 0)) {
    core::PointCloud& tile = (*tiles)[key];
    tile = tile.empty() ? added : mapping::MergeTile(tile, added, to, 0);
    storage::TileWrite w;
    w.key = key;
    for (size_t first = 0; first < tile.size(); first += 60'000) {
      core::PointCloud part;
      part.points.assign(
          tile.points.begin() + static_cast<long>(first),
          tile.points.begin() + static_cast<long>(std::min(tile.size(), first + 60'000)));
      auto enc = core::EncodeDraco(part, {});
      ASSERT_TRUE(enc.ok()) << enc.status();
      w.parts.push_back({"draco", enc->codec_version, enc->point_count, enc->bytes});
    }
    c.put_tiles.push_back(std::move(w));
  }
  ASSERT_TRUE(store.CommitVersion(c).ok());
}

TEST(HybridPassServiceTest, FullThenIncrementalPassOnTheSimulatedLab) {
  mapping::testing::SimulatedMapOptions so;
  so.scene_path = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";
  so.stops_per_route = {4};
  so.seed = 2;
  absl::StatusOr<mapping::testing::SimulatedMap> sim = mapping::testing::SimulateMap(so);
  ASSERT_TRUE(sim.ok()) << sim.status();
  ASSERT_EQ(sim->scans.size(), 4u);

  const fs::path dir = fs::temp_directory_path() / ("hybrid_pass_svc_" + std::to_string(getpid()));
  fs::create_directories(dir);
  storage::SqliteOptions o;
  o.path = (dir / "map.db").string();
  o.synchronous_full = false;
  std::unique_ptr<storage::MapStore> store = std::move(*storage::SqliteMapStore::Open(o));
  ASSERT_TRUE(store->CreateMap("lab", "").ok());
  std::map<core::TileKey, core::PointCloud> tiles;
  for (int i = 0; i < 3; ++i) CommitStop(*store, sim->scans[static_cast<size_t>(i)], &tiles);

  HybridSchedulerOptions options;
  options.store = std::make_shared<storage::SqliteBackend>(o);
  options.background = false;
  HybridScheduler scheduler(options, PaperHybridBuilder(mapping::HybridOptions{}));
  ASSERT_TRUE(scheduler.Start().ok());
  absl::StatusOr<HybridPassReport> full = scheduler.RunPassNow("lab");
  ASSERT_TRUE(full.ok()) << full.status();
  EXPECT_TRUE(full->full);
  EXPECT_EQ(full->source_version, 3);
  EXPECT_EQ(full->committed_version, 4);
  auto state = store->GetHybridState("lab");
  ASSERT_TRUE(state.ok() && state->current());

  auto read = [&](core::Version v) {
    core::HybridMap m;
    for (core::Layer layer :
         {core::Layer::kStructure, core::Layer::kObjects, core::Layer::kMeshes}) {
      const auto infos = store->ListTiles("lab", layer, 0, v);
      EXPECT_TRUE(infos.ok());
      for (const auto& info : *infos) {
        const auto tile = store->GetTile("lab", info.key, v);
        EXPECT_TRUE(tile.ok());
        for (const auto& part : tile->parts) {
          EXPECT_TRUE(core::DecodeHybridPayload(part.payload, {}, &m).ok());
        }
      }
    }
    return m;
  };
  const core::HybridMap first = read(4);
  const auto floor = std::find_if(first.planes.begin(), first.planes.end(),
                                  [](const auto& p) { return p.kind == core::PlaneKind::kFloor; });
  ASSERT_NE(floor, first.planes.end()) << "no floor among " << first.planes.size() << " planes";
  const mapping::testing::StructureScore score =
      mapping::testing::ScoreStructure(first.planes, sim->scene);
  EXPECT_TRUE(score.floor_found);
  EXPECT_LE(score.floor_error_m, 0.02);

  // One more stop: an incremental pass over the tiles it touched, one more version.
  CommitStop(*store, sim->scans[3], &tiles);
  absl::StatusOr<HybridPassReport> incremental = scheduler.RunPassNow("lab");
  ASSERT_TRUE(incremental.ok()) << incremental.status();
  EXPECT_FALSE(incremental->full);
  EXPECT_EQ(incremental->source_version, 5);
  EXPECT_EQ(incremental->committed_version, 6);
  EXPECT_TRUE(store->GetHybridState("lab")->current());
  const core::HybridMap second = read(6);
  const auto floor2 = std::find_if(second.planes.begin(), second.planes.end(),
                                   [](const auto& p) { return p.kind == core::PlaneKind::kFloor; });
  ASSERT_NE(floor2, second.planes.end());
  EXPECT_EQ(floor2->id, floor->id) << "the floor keeps its id across passes";
  EXPECT_EQ(*store->LatestVersion("lab"), 6);
  scheduler.Stop();
  store.reset();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace hybridmap::engine
