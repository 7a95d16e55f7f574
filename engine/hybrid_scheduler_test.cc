// The background hybrid pass's mechanics against a real SQLite store, with a small deterministic
// builder standing in for the first paper's algorithm (tested in mapping/hybrid): one pass = one
// version, only changed tiles written, the dirty box is the changed point tiles, bursts coalesce,
// a restart resumes, a failing builder commits nothing.
#include "engine/hybrid_scheduler.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <mutex>
#include <thread>

#include "core/draco_codec.h"
#include "core/hybrid_codec.h"
#include "engine/hybrid_models.h"
#include "storage/sqlite/sqlite_map_store.h"

namespace hybridmap::engine {
namespace {

namespace fs = std::filesystem;
using std::chrono::milliseconds;

// A floor plane through the lowest points and one cluster per point tile: enough structure for
// the scheduler to store, replace and carry over.
struct TestBuilder {
  std::mutex mu;
  std::vector<std::optional<std::vector<Eigen::AlignedBox3f>>> dirty_seen;
  std::vector<size_t> points_seen;
  std::vector<size_t> dirty_tile_points_seen;  // points of the tiles of the dirty boxes only
  std::vector<std::vector<std::string>> models_seen;
  bool fail = false;

  absl::StatusOr<core::HybridMap> Build(const HybridPassInput& in) {
    std::lock_guard<std::mutex> lock(mu);
    dirty_seen.push_back(in.dirty);
    absl::StatusOr<core::PointCloud> points = in.load_points(nullptr);
    if (!points.ok()) return points.status();
    points_seen.push_back(points->size());
    if (in.dirty.has_value()) {
      absl::StatusOr<core::PointCloud> only =
          in.load_points([&](const Eigen::Vector2f& lo, const Eigen::Vector2f& hi) {
            for (const Eigen::AlignedBox3f& b : *in.dirty) {
              if (b.min().head<2>() == lo && b.max().head<2>() == hi) return true;
            }
            return false;
          });
      if (!only.ok()) return only.status();
      dirty_tile_points_seen.push_back(only->size());
    }
    models_seen.emplace_back();
    for (const auto& m : in.library->models()) models_seen.back().push_back(m.id);
    if (fail) return absl::InternalError("builder failed on purpose");
    core::HybridMap out;
    core::StructurePlane floor;
    floor.id = 1;
    floor.kind = core::PlaneKind::kFloor;
    floor.coefficients = {0, 0, 1, 0};
    std::map<std::tuple<int, int>, core::Cluster> per_tile;
    for (const Eigen::Vector3f& p : points->points) {
      if (p.z() < 0.01f) {
        floor.inliers.push_back(p);
      } else {
        auto& c = per_tile[{static_cast<int>(std::floor(p.x() / 8)),
                            static_cast<int>(std::floor(p.y() / 8))}];
        c.points.push_back(p);
      }
    }
    floor.outline = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}};
    out.planes.push_back(floor);
    uint64_t id = 100;
    for (auto& [key, c] : per_tile) {
      c.id = ++id;
      out.clusters.push_back(c);
    }
    return out;
  }
};

class HybridSchedulerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("hybrid_sched_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
    storage::SqliteOptions o;
    o.path = (dir_ / "map.db").string();
    o.synchronous_full = false;
    store_ = std::move(*storage::SqliteMapStore::Open(o));
    ASSERT_TRUE(store_->CreateMap("lab", "").ok());
  }
  void TearDown() override {
    scheduler_.reset();
    store_.reset();
    fs::remove_all(dir_);
  }
  void StartScheduler() {
    HybridSchedulerOptions o;
    storage::SqliteOptions sqlite;
    sqlite.path = (dir_ / "map.db").string();
    sqlite.synchronous_full = false;
    o.store = std::make_shared<storage::SqliteBackend>(sqlite);
    o.settle_ms = 150;
    o.poll_ms = 20;
    o.retry_ms = 100;
    o.on_commit = [this](const std::string& map, core::Version version) {
      std::lock_guard<std::mutex> lock(commits_mu_);
      commits_.emplace_back(map, version);
    };
    scheduler_ = std::make_unique<HybridScheduler>(
        o, [this](const HybridPassInput& in) { return builder_.Build(in); });
    ASSERT_TRUE(scheduler_->Start().ok());
  }
  // A registration-like commit: a floor patch and a box of points in tile (ix, 0, 0).
  core::Version CommitPoints(int ix, float height = 1.0f) {
    core::PointCloud cloud;
    for (int i = 0; i < 20; ++i) {
      for (int j = 0; j < 20; ++j) {
        cloud.points.emplace_back(ix * 8.0f + 1 + 0.1f * i, 1 + 0.1f * j, 0.0f);
        cloud.points.emplace_back(ix * 8.0f + 3 + 0.02f * i, 3 + 0.02f * j, height);
      }
    }
    auto enc = core::EncodeDraco(cloud, {});
    storage::VersionCommit c;
    c.map_name = "lab";
    c.cause = "scans registered";
    storage::TileWrite t;
    t.key.layer = core::Layer::kPoints;
    t.key.ix = ix;
    t.parts = {{"draco", enc->codec_version, enc->point_count, enc->bytes}};
    c.put_tiles = {t};
    auto v = store_->CommitVersion(c);
    EXPECT_TRUE(v.ok()) << v.status();
    return *v;
  }
  storage::HybridState WaitCurrent(int timeout_ms = 10000) {
    const auto end = std::chrono::steady_clock::now() + milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      auto s = store_->GetHybridState("lab");
      if (s.ok() && s->current()) return *s;
      std::this_thread::sleep_for(milliseconds(20));
    }
    ADD_FAILURE() << "hybrid pass not done within " << timeout_ms << " ms";
    return *store_->GetHybridState("lab");
  }
  std::vector<storage::VersionRecord> Versions() { return *store_->ListVersions("lab"); }
  // The (map, version) pairs on_commit reported, once there are `count` of them (the call follows
  // the commit on the scheduler thread).
  std::vector<std::pair<std::string, core::Version>> Commits(size_t count) {
    for (int i = 0; i < 500; ++i) {
      {
        std::lock_guard<std::mutex> lock(commits_mu_);
        if (commits_.size() >= count) return commits_;
      }
      std::this_thread::sleep_for(milliseconds(10));
    }
    std::lock_guard<std::mutex> lock(commits_mu_);
    return commits_;
  }
  core::HybridMap Hybrid(core::Version v) {
    core::HybridMap out;
    for (core::Layer layer : {core::Layer::kStructure, core::Layer::kClusters}) {
      const auto infos = store_->ListTiles("lab", layer, 0, v);
      EXPECT_TRUE(infos.ok()) << infos.status();
      for (const auto& info : *infos) {
        const auto tile = store_->GetTile("lab", info.key, v);
        EXPECT_TRUE(tile.ok()) << tile.status();
        for (const auto& part : tile->parts) {
          EXPECT_EQ(part.codec, core::kHybridCodecName);
          EXPECT_TRUE(core::DecodeHybridPayload(part.payload, {}, &out).ok());
        }
      }
    }
    return out;
  }

  fs::path dir_;
  std::unique_ptr<storage::MapStore> store_;
  TestBuilder builder_;
  std::unique_ptr<HybridScheduler> scheduler_;
  std::mutex commits_mu_;
  std::vector<std::pair<std::string, core::Version>> commits_;
};

TEST_F(HybridSchedulerTest, OnePassOneVersionThenOnlyTheDirtyRegion) {
  const core::Version v1 = CommitPoints(0);
  StartScheduler();
  storage::HybridState s = WaitCurrent();
  EXPECT_EQ(s.source_version, v1);
  EXPECT_EQ(s.hybrid_version, v1 + 1);
  std::vector<storage::VersionRecord> versions = Versions();
  ASSERT_EQ(versions.size(), 2u);
  EXPECT_EQ(versions[1].cause, kHybridPassCause);
  EXPECT_EQ(versions[1].tiles_put, 2u);  // structure and clusters tile of (0, 0, 0)
  ASSERT_EQ(builder_.dirty_seen.size(), 1u);
  EXPECT_FALSE(builder_.dirty_seen[0].has_value()) << "the first pass covers the whole map";
  core::HybridMap h = Hybrid(v1 + 1);
  ASSERT_EQ(h.planes.size(), 1u);
  EXPECT_EQ(h.planes[0].inliers.size(), 400u);
  EXPECT_EQ(h.clusters.size(), 1u);

  // New points in tile 2 only: the builder sees that tile as the dirty box, the pass writes the
  // changed tiles (the plane's new fragment, the new cluster) and leaves tile 0's cluster alone.
  const core::Version v3 = CommitPoints(2);
  s = WaitCurrent();
  EXPECT_EQ(s.source_version, v3);
  ASSERT_EQ(builder_.dirty_seen.size(), 2u);
  ASSERT_TRUE(builder_.dirty_seen[1].has_value());
  ASSERT_EQ(builder_.dirty_seen[1]->size(), 1u);  // one box per changed tile
  EXPECT_EQ(builder_.dirty_seen[1]->front().min(), Eigen::Vector3f(16, 0, 0));
  EXPECT_EQ(builder_.dirty_seen[1]->front().max(), Eigen::Vector3f(24, 8, 8));
  EXPECT_EQ(builder_.points_seen[1], 1600u);  // every tile, when the builder asks for all
  ASSERT_EQ(builder_.dirty_tile_points_seen.size(), 1u);
  EXPECT_EQ(builder_.dirty_tile_points_seen[0], 800u);  // only the tiles it asks for
  versions = Versions();
  ASSERT_EQ(versions.size(), 4u);
  EXPECT_EQ(versions[3].cause, kHybridPassCause);
  EXPECT_EQ(versions[3].tiles_put, 2u);
  EXPECT_EQ(versions[3].tiles_removed, 0u);
  h = Hybrid(s.hybrid_version);
  ASSERT_EQ(h.planes.size(), 1u);
  EXPECT_EQ(h.planes[0].inliers.size(), 800u);
  EXPECT_EQ(h.clusters.size(), 2u);
  // The old version still reads as it was.
  EXPECT_EQ(Hybrid(v1 + 1).clusters.size(), 1u);
  // Both pass versions were reported to the commit listener (what wakes map watchers), the
  // registration-like commits of this test (made beside the scheduler) were not.
  using Commit = std::pair<std::string, core::Version>;
  EXPECT_EQ(Commits(2), (std::vector<Commit>{{"lab", v1 + 1}, {"lab", s.hybrid_version}}));
}

// An operator's upload is part of the map's library at the next pass.
TEST_F(HybridSchedulerTest, UploadedModelsJoinTheLibrary) {
  std::string ply =
      "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
      "property float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n"
      "-0.2 -0.2 0\n0.2 -0.2 0\n0 0.2 0\n0 0 0.5\n3 0 2 1\n3 0 1 3\n3 1 2 3\n3 2 0 3\n";
  absl::StatusOr<storage::ModelRecord> model = ModelFromUpload("spike", "marker", ply);
  ASSERT_TRUE(model.ok()) << model.status();
  ASSERT_TRUE(store_->PutModel("lab", *model, false).ok());
  CommitPoints(0);
  StartScheduler();
  WaitCurrent();
  std::lock_guard<std::mutex> lock(builder_.mu);
  ASSERT_EQ(builder_.models_seen.size(), 1u);
  EXPECT_EQ(builder_.models_seen[0], std::vector<std::string>{"spike"});
}

// Admin.RebuildHybrid: the request is recorded in the store; the background pass picks it up by
// itself (no commit of points needed) and answers it with one full pass, then the map is current.
TEST_F(HybridSchedulerTest, ARequestedRebuildIsOneFullPassOverTheLatestPoints) {
  CommitPoints(0);
  StartScheduler();
  WaitCurrent();
  const core::Version v_points = CommitPoints(2);
  const storage::HybridState incremental = WaitCurrent();
  ASSERT_EQ(builder_.dirty_seen.size(), 2u);
  ASSERT_TRUE(builder_.dirty_seen[1].has_value()) << "the second pass is incremental";
  const size_t versions_before = Versions().size();

  auto requested = store_->RequestHybridRebuild("lab");
  ASSERT_TRUE(requested.ok()) << requested.status();
  EXPECT_EQ(*requested, incremental.hybrid_version);
  EXPECT_FALSE(store_->GetHybridState("lab")->current());
  const storage::HybridState rebuilt = WaitCurrent();
  ASSERT_EQ(builder_.dirty_seen.size(), 3u) << "exactly one more pass";
  EXPECT_FALSE(builder_.dirty_seen[2].has_value()) << "the rebuild covers the whole map";
  EXPECT_EQ(builder_.points_seen[2], 1600u);
  EXPECT_EQ(rebuilt.rebuild_requested_ns, 0);
  EXPECT_EQ(rebuilt.source_version, *requested);
  // Same points, same builder: the full pass reproduces the layers, so nothing is committed and
  // the map reads as before.
  EXPECT_EQ(Versions().size(), versions_before);
  const core::HybridMap h = Hybrid(rebuilt.hybrid_version);
  ASSERT_EQ(h.planes.size(), 1u);
  EXPECT_EQ(h.planes[0].inliers.size(), 800u);
  EXPECT_EQ(h.clusters.size(), 2u);
  EXPECT_GT(rebuilt.hybrid_version, v_points);
}

TEST_F(HybridSchedulerTest, BurstsCoalesceAndARestartResumes) {
  StartScheduler();
  for (int i = 0; i < 6; ++i) {
    CommitPoints(i % 3, 1.0f + 0.1f * i);
    std::this_thread::sleep_for(milliseconds(30));  // faster than the settle delay
  }
  const storage::HybridState s = WaitCurrent();
  EXPECT_EQ(s.source_version, 6);
  EXPECT_LE(builder_.dirty_seen.size(), 2u) << "six commits in a burst: one or two passes";
  scheduler_->Stop();
  scheduler_.reset();

  // Registered while no scheduler runs: the next start finds the map behind and catches up.
  const core::Version v = CommitPoints(5);
  EXPECT_FALSE(store_->GetHybridState("lab")->current());
  StartScheduler();
  const storage::HybridState after = WaitCurrent();
  EXPECT_EQ(after.source_version, v);
  EXPECT_EQ(Hybrid(after.hybrid_version).clusters.size(), 4u);  // tiles 0, 1, 2, 5
}

TEST_F(HybridSchedulerTest, FailingBuilderCommitsNothingAndIsRetried) {
  builder_.fail = true;
  const core::Version v1 = CommitPoints(0);
  StartScheduler();
  const auto end = std::chrono::steady_clock::now() + milliseconds(3000);
  while (std::chrono::steady_clock::now() < end) {
    {
      std::lock_guard<std::mutex> lock(builder_.mu);
      if (builder_.dirty_seen.size() >= 2) break;
    }
    std::this_thread::sleep_for(milliseconds(20));
  }
  {
    std::lock_guard<std::mutex> lock(builder_.mu);
    EXPECT_GE(builder_.dirty_seen.size(), 2u) << "a failed pass is retried";
    builder_.fail = false;
  }
  EXPECT_EQ(*store_->LatestVersion("lab"), v1) << "a failed pass commits nothing";
  const storage::HybridState s = WaitCurrent();
  EXPECT_EQ(s.hybrid_version, v1 + 1);
}

}  // namespace
}  // namespace hybridmap::engine
