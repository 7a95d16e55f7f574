#include "mapping/geometry/voxel.h"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace hybridmap::mapping {

int64_t VoxelKeyOf(const Eigen::Vector3f& p, float inv_leaf) {
  int64_t key = 0;
  for (int axis = 0; axis < 3; ++axis) {
    const float scaled = std::floor(p[axis] * inv_leaf);
    if (!(std::abs(scaled) <= static_cast<float>(kMaxVoxelIndex))) return -1;  // also NaN
    const int64_t index = static_cast<int64_t>(scaled) + kMaxVoxelIndex + 1;   // 0 .. 2^21-1
    key = (key << 21) | index;
  }
  return key;
}

core::PointCloud VoxelDownsample(const core::PointCloud& cloud, double leaf_m,
                                 std::vector<uint32_t>* counts) {
  const float inv_leaf = static_cast<float>(1.0 / leaf_m);
  const bool with_intensity = cloud.has_intensity() && cloud.intensity.size() == cloud.size();
  std::vector<std::pair<int64_t, uint32_t>> keyed;
  keyed.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    const int64_t key = VoxelKeyOf(cloud.points[i], inv_leaf);
    if (key >= 0) keyed.emplace_back(key, static_cast<uint32_t>(i));
  }
  std::sort(keyed.begin(), keyed.end());

  core::PointCloud out;
  if (counts != nullptr) counts->clear();
  size_t begin = 0;
  while (begin < keyed.size()) {
    size_t end = begin;
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    double intensity_sum = 0.0;
    while (end < keyed.size() && keyed[end].first == keyed[begin].first) {
      const uint32_t index = keyed[end].second;
      sum += cloud.points[index].cast<double>();
      if (with_intensity) intensity_sum += cloud.intensity[index];
      ++end;
    }
    const double n = static_cast<double>(end - begin);
    out.points.push_back((sum / n).cast<float>());
    if (with_intensity) out.intensity.push_back(static_cast<float>(intensity_sum / n));
    if (counts != nullptr) counts->push_back(static_cast<uint32_t>(end - begin));
    begin = end;
  }
  return out;
}

}  // namespace hybridmap::mapping
