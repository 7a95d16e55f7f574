#include "mapping/registration/local_map.h"

#include <gtest/gtest.h>

#include <vector>

namespace hybridmap::mapping {
namespace {

// Centroids and mean viewing directions per voxel, the radius, and the order: voxels come out
// block by block in the order they were first inserted (never in a hash table's order, which
// absl salts with the table's address: results computed from the submap would then depend on
// the heap).
TEST(LocalMapTest, ExtractGivesCentroidsViewsAndInsertionOrder) {
  LocalMap map(/*leaf_m=*/0.1, /*block_m=*/2.0);
  const Eigen::Vector3d origin(0, 0, 0);
  // Three voxels of one block, inserted in the order c, a, b; a gets two points.
  map.Insert(
      {{0.55f, 0.35f, 0.05f}, {0.15f, 0.15f, 0.05f}, {0.17f, 0.13f, 0.05f}, {1.05f, 1.05f, 0.05f}},
      origin);
  ASSERT_EQ(map.voxel_count(), 3u);
  ASSERT_EQ(map.block_count(), 1u);
  std::vector<Eigen::Vector3f> views;
  const core::PointCloud all = map.Extract(origin, 10.0, &views);
  ASSERT_EQ(all.size(), 3u);
  ASSERT_EQ(views.size(), 3u);
  EXPECT_TRUE(all.points[0].isApprox(Eigen::Vector3f(0.55f, 0.35f, 0.05f)));
  EXPECT_TRUE(all.points[1].isApprox(Eigen::Vector3f(0.16f, 0.14f, 0.05f)));  // centroid of 2
  EXPECT_TRUE(all.points[2].isApprox(Eigen::Vector3f(1.05f, 1.05f, 0.05f)));
  // Unit vectors towards the sensor at the origin.
  EXPECT_NEAR(views[0].norm(), 1.0f, 1e-5f);
  EXPECT_GT(views[0].dot(-all.points[0].normalized()), 0.999f);
  // A later point in the first voxel moves its centroid, not its place in the order.
  map.Insert({{0.57f, 0.37f, 0.07f}}, origin);
  const core::PointCloud again = map.Extract(origin, 10.0);
  ASSERT_EQ(again.size(), 3u);
  EXPECT_TRUE(again.points[0].isApprox(Eigen::Vector3f(0.56f, 0.36f, 0.06f)));
  // The radius keeps only voxels whose centroid is within it.
  EXPECT_EQ(map.Extract(origin, 0.5).size(), 1u);
  // Eviction drops whole blocks and their voxels.
  map.Insert({{20.05f, 0.05f, 0.05f}}, origin);
  EXPECT_EQ(map.block_count(), 2u);
  map.EvictFarFrom(Eigen::Vector3d(20, 0, 0), 5.0);
  EXPECT_EQ(map.block_count(), 1u);
  EXPECT_EQ(map.voxel_count(), 1u);
  EXPECT_EQ(map.Extract(Eigen::Vector3d(20, 0, 0), 1.0).size(), 1u);
}

}  // namespace
}  // namespace hybridmap::mapping
