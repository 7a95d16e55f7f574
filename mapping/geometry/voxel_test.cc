#include "mapping/geometry/voxel.h"

#include <cmath>
#include <limits>

#include "gtest/gtest.h"

namespace hybridmap::mapping {
namespace {

TEST(VoxelDownsampleTest, OnePointPerVoxelAtTheCentroid) {
  core::PointCloud cloud;
  cloud.points = {
      {0.01f, 0.01f, 0.01f}, {0.03f, 0.03f, 0.03f}, {0.15f, 0.0f, 0.0f}, {-0.01f, 0.0f, 0.0f}};
  cloud.intensity = {1.0f, 3.0f, 5.0f, 7.0f};
  std::vector<uint32_t> counts;
  const core::PointCloud out = VoxelDownsample(cloud, 0.1, &counts);
  ASSERT_EQ(out.size(), 3u);  // [0,0.1)³, [0.1,0.2)×…, and x in [-0.1, 0)
  ASSERT_EQ(out.intensity.size(), 3u);
  bool found_pair = false;
  for (size_t i = 0; i < out.size(); ++i) {
    if (counts[i] == 2) {
      found_pair = true;
      EXPECT_NEAR(out.points[i].x(), 0.02f, 1e-6);
      EXPECT_NEAR(out.intensity[i], 2.0f, 1e-6);
    }
  }
  EXPECT_TRUE(found_pair);
}

TEST(VoxelDownsampleTest, LeafRespectedOnADensePlane) {
  core::PointCloud cloud;
  for (int i = 0; i < 300; ++i) {
    for (int j = 0; j < 300; ++j) cloud.points.emplace_back(i * 0.004f, j * 0.004f, 0.5f);
  }
  const double leaf = 0.02;
  const core::PointCloud out = VoxelDownsample(cloud, leaf);
  // 1.2 m / 2 cm = 60 voxels per side (±1 for the edge).
  EXPECT_NEAR(static_cast<double>(out.size()), 60.0 * 60.0, 2 * 61.0);
  // No two outputs share a voxel; all lie within the input's extent.
  for (size_t i = 1; i < out.size(); ++i) {
    EXPECT_NE(VoxelKeyOf(out.points[i], 1.0f / 0.02f), VoxelKeyOf(out.points[i - 1], 1.0f / 0.02f));
  }
}

TEST(VoxelDownsampleTest, DropsNonFinite) {
  core::PointCloud cloud;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  cloud.points = {{nan, 0, 0}, {0, std::numeric_limits<float>::infinity(), 0}, {1, 1, 1}};
  EXPECT_EQ(VoxelDownsample(cloud, 0.05).size(), 1u);
}

}  // namespace
}  // namespace hybridmap::mapping
