#include "core/scan_outliers.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace hybridmap::core {
namespace {

// The robust box: per axis, the kOutlierQuantile .. 1 - kOutlierQuantile quantiles.
Bounds RobustBox(const PointCloud& cloud) {
  const size_t n = cloud.size();
  const auto lo_index = static_cast<size_t>(std::floor(kOutlierQuantile * (n - 1)));
  const size_t hi_index = n - 1 - lo_index;
  Bounds box;
  std::vector<float> values(n);
  for (int axis = 0; axis < 3; ++axis) {
    for (size_t i = 0; i < n; ++i) values[i] = cloud.points[i][axis];
    std::nth_element(values.begin(), values.begin() + lo_index, values.end());
    box.min[axis] = values[lo_index];
    std::nth_element(values.begin(), values.begin() + hi_index, values.end());
    box.max[axis] = values[hi_index];
  }
  return box;
}

}  // namespace

OutlierRemoval RemoveFarOutliers(PointCloud* cloud) {
  OutlierRemoval result;
  const size_t n = cloud->size();
  if (n == 0 || static_cast<double>(n) * kOutlierQuantile < 1.0) return result;
  Bounds box = RobustBox(*cloud);
  const auto margin =
      static_cast<float>(std::max(kOutlierMarginExtents * box.LargestExtent(), kOutlierMinMarginM));
  box.min.array() -= margin;
  box.max.array() += margin;
  std::vector<bool> stray(n, false);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3f& p = cloud->points[i];
    if ((p.array() >= box.min.array()).all() && (p.array() <= box.max.array()).all()) continue;
    stray[i] = true;
    ++result.removed;
    const Eigen::Vector3f outside =
        (box.min - p).cwiseMax(p - box.max).cwiseMax(Eigen::Vector3f::Zero());
    result.farthest_m = std::max(result.farthest_m, static_cast<double>(outside.norm()));
  }
  if (result.removed == 0 || static_cast<double>(result.removed) > kOutlierMaxFraction * n) {
    return OutlierRemoval{};
  }
  result.kept_box = box;
  size_t out = 0;
  for (size_t i = 0; i < n; ++i) {
    if (stray[i]) continue;
    cloud->points[out] = cloud->points[i];
    if (cloud->has_intensity()) cloud->intensity[out] = cloud->intensity[i];
    ++out;
  }
  cloud->points.resize(out);
  if (cloud->has_intensity()) cloud->intensity.resize(out);
  return result;
}

}  // namespace hybridmap::core
