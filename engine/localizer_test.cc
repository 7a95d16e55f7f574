#include "engine/localizer.h"

#include <Eigen/Geometry>
#include <cmath>

#include "gtest/gtest.h"

namespace hybridmap::engine {
namespace {

TEST(LocalizerTest, MapStructureIsTheRegistrarsHeightBandAndSeenIsEveryPoint) {
  const LocalizerOptions options;
  EXPECT_DOUBLE_EQ(options.min_height_m, 0.15);  // ScanRegistrarOptions' defaults
  EXPECT_DOUBLE_EQ(options.max_height_m, 2.2);
  core::PointCloud cloud;
  cloud.points = {{1, 2, 0.1f}, {1, 2, 0.2f}, {3, 4, 1.0f},
                  {5, 6, 2.1f}, {7, 8, 2.3f}, {NAN, 0, 1.0f}};
  MapProjection projection;
  projection.Add(cloud, options);
  EXPECT_EQ(projection.seen.size(), 5u);
  ASSERT_EQ(projection.structure.size(), 3u);
  EXPECT_EQ(projection.structure[1], Eigen::Vector2f(3, 4));
}

TEST(LocalizerTest, AScanIsProjectedInItsBaseFrame) {
  const LocalizerOptions options;
  // A sensor 1 m up, turned 90° left: its x axis is the base's y.
  core::Pose extrinsic;
  extrinsic.translation = {0.2, 0.0, 1.0};
  extrinsic.rotation = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ());
  core::PointCloud cloud;
  cloud.points = {{2.0f, 0.0f, 0.0f},
                  {2.0f, 0.0f, -0.95f},
                  {2.0f, 0.0f, 1.5f},
                  {50.0f, 0.0f, 0.0f}};  // beyond max_range_m
  const std::vector<Eigen::Vector2f> band = ProjectScan(cloud, extrinsic, false, options);
  ASSERT_EQ(band.size(), 1u);  // z 1.0 in the base; 0.05 and 2.5 are outside the band
  EXPECT_NEAR(band[0].x(), 0.2f, 1e-5f);
  EXPECT_NEAR(band[0].y(), 2.0f, 1e-5f);
  EXPECT_EQ(ProjectScan(cloud, extrinsic, true, options).size(), 3u);  // a planar laser: all
}

TEST(LocalizerTest, TheGridCacheKeepsTheMostRecentlyUsed) {
  GlobalGridCache cache(2);
  const mapping::GlobalSearchOptions options;
  auto grid = [&] {
    return std::make_shared<const mapping::GlobalGrid>(std::vector<Eigen::Vector2f>{{0, 0}, {1, 0}},
                                                       std::vector<Eigen::Vector2f>{}, options);
  };
  const auto a = grid();
  cache.Put("m", 1, a);
  cache.Put("m", 2, grid());
  EXPECT_EQ(cache.Get("m", 1), a);  // now the most recent
  cache.Put("n", 1, grid());        // drops (m, 2)
  EXPECT_EQ(cache.Get("m", 2), nullptr);
  EXPECT_EQ(cache.Get("m", 1), a);
  EXPECT_NE(cache.Get("n", 1), nullptr);
  EXPECT_EQ(cache.Get("n", 2), nullptr);
}

TEST(LocalizerTest, TheContentKeyChangesWithAnyTile) {
  const std::vector<PointsTile> tiles = {{0, 0, 0, 11}, {1, 0, 0, 12}};
  std::vector<PointsTile> changed = tiles;
  changed[1].content_hash = 13;
  std::vector<PointsTile> moved = tiles;
  moved[1].iy = 1;
  const uint64_t key = PointsContentKey(tiles);
  EXPECT_EQ(key, PointsContentKey(tiles));
  EXPECT_NE(key, PointsContentKey(changed));
  EXPECT_NE(key, PointsContentKey(moved));
  EXPECT_NE(key, PointsContentKey({tiles[0]}));
}

}  // namespace
}  // namespace hybridmap::engine
