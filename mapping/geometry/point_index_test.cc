#include "mapping/geometry/point_index.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <random>
#include <utility>
#include <vector>

namespace hybridmap::mapping {
namespace {

std::vector<Eigen::Vector3f> RandomPoints(size_t n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-5.0f, 5.0f);
  std::vector<Eigen::Vector3f> points(n);
  for (Eigen::Vector3f& p : points) p = {u(rng), u(rng), u(rng)};
  return points;
}

// Squared distances from `q` to every point, with their indices, closest first.
std::vector<std::pair<float, size_t>> BruteForce(const std::vector<Eigen::Vector3f>& points,
                                                 const Eigen::Vector3f& q) {
  std::vector<std::pair<float, size_t>> all;
  for (size_t i = 0; i < points.size(); ++i) all.emplace_back((points[i] - q).squaredNorm(), i);
  std::sort(all.begin(), all.end());
  return all;
}

TEST(PointIndexTest, NearestAndKnnEqualBruteForce) {
  const std::vector<Eigen::Vector3f> points = RandomPoints(3000, 1);
  PointIndex index;
  index.Build(points);
  ASSERT_EQ(index.size(), points.size());
  const std::vector<Eigen::Vector3f> queries = RandomPoints(200, 2);
  std::vector<size_t> knn;
  std::vector<float> knn_sq;
  int bounded_misses = 0;
  size_t within_total = 0;
  for (const Eigen::Vector3f& q : queries) {
    const auto truth = BruteForce(points, q);
    size_t i = 0;
    float d = 0.0f;
    ASSERT_TRUE(index.Nearest(q, std::numeric_limits<float>::max(), &i, &d));
    EXPECT_EQ(i, truth[0].second);
    EXPECT_FLOAT_EQ(d, truth[0].first);
    // A bound below the nearest distance: nothing; above: the nearest.
    const bool found = index.Nearest(q, 0.04f, &i, &d);
    EXPECT_EQ(found, truth[0].first < 0.04f);
    if (!found) ++bounded_misses;
    ASSERT_EQ(index.Knn(q, 12, &knn, &knn_sq), 12u);
    for (size_t k = 0; k < 12; ++k) {
      EXPECT_EQ(knn[k], truth[k].second) << k;
      EXPECT_FLOAT_EQ(knn_sq[k], truth[k].first) << k;
    }
    // Within a radius: exactly the points strictly inside, closest first.
    const float r_sq = 0.36f;
    const size_t inside = static_cast<size_t>(
        std::count_if(truth.begin(), truth.end(), [&](const auto& t) { return t.first < r_sq; }));
    ASSERT_EQ(index.Within(q, r_sq, &knn, &knn_sq), inside);
    for (size_t k = 0; k < inside; ++k) {
      EXPECT_EQ(knn[k], truth[k].second) << k;
      EXPECT_FLOAT_EQ(knn_sq[k], truth[k].first) << k;
    }
    within_total += inside;
  }
  EXPECT_GT(within_total, 200u);  // the radius held points, more than one per query
  EXPECT_GT(bounded_misses, 0);   // the bound case was exercised both ways
  EXPECT_LT(bounded_misses, 200);
}

TEST(PointIndexTest, StridedInputEmptyAndSmallSets) {
  PointIndex index;
  size_t i = 7;
  float d = 0.0f;
  std::vector<size_t> knn;
  std::vector<float> knn_sq;
  EXPECT_FALSE(index.Nearest({0, 0, 0}, 1.0f, &i, &d));  // never built
  index.Build(std::vector<Eigen::Vector3f>{});
  EXPECT_EQ(index.size(), 0u);
  EXPECT_FALSE(index.Nearest({0, 0, 0}, 1.0f, &i, &d));
  EXPECT_EQ(index.Knn({0, 0, 0}, 3, &knn, &knn_sq), 0u);
  EXPECT_EQ(index.Within({0, 0, 0}, 1.0f, &knn, &knn_sq), 0u);
  // Four floats per point (x, y, z, padding), as pcl::PointXYZ lays them out.
  const float xyzw[] = {0, 0, 0, 99, 1, 0, 0, 99, 0, 2, 0, 99};
  index.Build(xyzw, 3, 4 * sizeof(float));
  ASSERT_EQ(index.size(), 3u);
  EXPECT_EQ(index.point(2), Eigen::Vector3f(0, 2, 0));
  ASSERT_TRUE(index.Nearest({0.9f, 0.1f, 0}, 1.0f, &i, &d));
  EXPECT_EQ(i, 1u);
  EXPECT_NEAR(d, 0.02f, 1e-6f);
  EXPECT_EQ(index.Knn({0, 0, 0}, 10, &knn, &knn_sq), 3u);  // fewer than asked
  EXPECT_EQ(knn, (std::vector<size_t>{0, 1, 2}));
}

}  // namespace
}  // namespace hybridmap::mapping
