#include "mapping/geometry/tiles.h"

#include <cmath>

#include "gtest/gtest.h"

namespace hybridmap::mapping {
namespace {

core::PointCloud Grid(float spacing, float extent) {
  core::PointCloud cloud;
  const int n = static_cast<int>(extent / spacing);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j)
      cloud.points.emplace_back(-extent / 2 + i * spacing, -extent / 2 + j * spacing, 1.0f);
  }
  return cloud;
}

TEST(TilesTest, DefaultLodsAreLeafTimes4_16_64) {
  TileOptions options;
  ASSERT_TRUE(ValidateTileOptions(options).ok());
  EXPECT_GE(options.lod_count, 4);
  EXPECT_DOUBLE_EQ(LodLeafM(options, 0), 0.02);
  EXPECT_NEAR(LodLeafM(options, 1), 0.08, 1e-12);
  EXPECT_NEAR(LodLeafM(options, 2), 0.32, 1e-12);
  EXPECT_NEAR(LodLeafM(options, 3), 1.28, 1e-12);
}

TEST(TilesTest, RejectsBadOptions) {
  TileOptions options;
  options.tile_edge_m = 0.0;
  EXPECT_FALSE(ValidateTileOptions(options).ok());
  options = TileOptions();
  options.lod_leaf_factor = 1;
  EXPECT_FALSE(ValidateTileOptions(options).ok());
}

TEST(TilesTest, PointsLandInTheirTileAndCoarserLodsHaveFewerPoints) {
  TileOptions options;
  options.tile_edge_m = 4.0;
  const core::PointCloud cloud = Grid(0.01f, 10.0f);  // 10 × 10 m plane around the origin
  const TileClouds tiles = BinIntoTilesAllLods(cloud, options);
  size_t per_lod[4] = {0, 0, 0, 0};
  for (const auto& [key, points] : tiles) {
    ASSERT_LT(key.lod, 4);
    EXPECT_EQ(key.layer, core::Layer::kPoints);
    per_lod[key.lod] += points.size();
    for (const Eigen::Vector3f& p : points.points) {
      EXPECT_EQ(core::TileOf(p.cast<double>(), options.tile_edge_m, key.layer, key.lod), key);
    }
  }
  // x, y in [-5, 5): tiles -2..1 on both axes, one z layer.
  EXPECT_EQ(tiles.size(), 4u * 16u);
  // 10 m / 2 cm = 500 → 250 000 voxels at LOD 0, then ÷16 per LOD (± tile-edge effects).
  EXPECT_NEAR(static_cast<double>(per_lod[0]), 250000.0, 2000.0);
  EXPECT_NEAR(static_cast<double>(per_lod[1]), 250000.0 / 16, 600.0);
  EXPECT_NEAR(static_cast<double>(per_lod[2]), 250000.0 / 256, 250.0);
  EXPECT_LT(per_lod[3], per_lod[2]);
}

TEST(TilesTest, MergeKeepsOneVoxelPerLeaf) {
  TileOptions options;
  core::PointCloud a;
  a.points = {{0.005f, 0.005f, 0.005f}};
  core::PointCloud b;
  b.points = {{0.015f, 0.015f, 0.015f}, {0.5f, 0.5f, 0.5f}};
  const core::PointCloud merged = MergeTile(a, b, options, 0);
  ASSERT_EQ(merged.size(), 2u);
  EXPECT_NEAR(merged.points[0].x(), 0.01f, 1e-6);
}

}  // namespace
}  // namespace hybridmap::mapping
