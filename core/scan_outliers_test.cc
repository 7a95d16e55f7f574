#include "core/scan_outliers.h"

#include <gtest/gtest.h>

#include <random>

#include "core/draco_codec.h"

namespace hybridmap::core {
namespace {

// `n` points uniform in a box `size_m` across, with intensity = index.
PointCloud Box(size_t n, float size_m, uint32_t seed = 1) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(0.0f, size_m);
  PointCloud cloud;
  for (size_t i = 0; i < n; ++i) {
    cloud.points.emplace_back(d(rng), d(rng), d(rng));
    cloud.intensity.push_back(static_cast<float>(i));
  }
  return cloud;
}

TEST(ScanOutliersTest, ThreeStrayPointsTenKilometresAwayAreRemovedAndTheRestKept) {
  PointCloud cloud = Box(25'000, 5.0f);
  cloud.points[100] = {10'000.0f, 0.0f, 0.0f};
  cloud.points[200] = {0.0f, -10'000.0f, 2.0f};
  cloud.points[300] = {1e30f, 1.0f, 1.0f};
  const double before = DracoQuantizationBound(ComputeBounds(cloud).LargestExtent(), 14);
  const OutlierRemoval removed = RemoveFarOutliers(&cloud);
  EXPECT_EQ(removed.removed, 3u);
  EXPECT_GT(removed.farthest_m, 1e29);
  ASSERT_EQ(cloud.size(), 24'997u);
  ASSERT_EQ(cloud.intensity.size(), 24'997u);
  EXPECT_EQ(cloud.intensity[100], 101.0f);  // the order and the intensities of the rest stay
  EXPECT_EQ(cloud.intensity[299], 302.0f);
  const double after = DracoQuantizationBound(ComputeBounds(cloud).LargestExtent(), 14);
  EXPECT_LT(after, 0.001);  // 5 m at 14 bits: sub-millimetre again
  EXPECT_GT(before, 0.5);
}

TEST(ScanOutliersTest, ASpreadCloudLosesNothing) {
  PointCloud cloud = Box(25'000, 80.0f);
  cloud.points[7] = {150.0f, 40.0f, 40.0f};  // a far wall is within a box extent of the rest
  EXPECT_EQ(RemoveFarOutliers(&cloud).removed, 0u);
  EXPECT_EQ(cloud.size(), 25'000u);
}

TEST(ScanOutliersTest, MoreStraysThanTheFractionAreNotStrays) {
  PointCloud cloud = Box(10'000, 5.0f);
  for (size_t i = 0; i < 200; ++i) cloud.points[i] = {10'000.0f + i, 0.0f, 0.0f};  // 2 %
  EXPECT_EQ(RemoveFarOutliers(&cloud).removed, 0u);
  EXPECT_EQ(cloud.size(), 10'000u);
}

TEST(ScanOutliersTest, SmallCloudsAreLeftAlone) {
  PointCloud cloud = Box(500, 5.0f);
  cloud.points[0] = {10'000.0f, 0.0f, 0.0f};
  EXPECT_EQ(RemoveFarOutliers(&cloud).removed, 0u);
  EXPECT_EQ(cloud.size(), 500u);
  PointCloud empty;
  EXPECT_EQ(RemoveFarOutliers(&empty).removed, 0u);
}

}  // namespace
}  // namespace hybridmap::core
