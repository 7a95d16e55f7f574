#include "mapping/registration/preprocess.h"

#include <pcl/filters/statistical_outlier_removal.h>

#include <algorithm>
#include <limits>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "mapping/geometry/voxel.h"
#include "mapping/internal/pcl_util.h"

namespace hybridmap::mapping {

core::PointCloud Sanitise(const core::PointCloud& scan, const PreprocessOptions& options,
                          PreprocessStats* stats) {
  const bool with_intensity = scan.has_intensity() && scan.intensity.size() == scan.size();
  const float min_sq = static_cast<float>(options.min_range_m * options.min_range_m);
  const float max_sq = static_cast<float>(options.max_range_m * options.max_range_m);
  core::PointCloud out;
  out.points.reserve(scan.size());
  if (with_intensity) out.intensity.reserve(scan.size());
  size_t non_finite = 0;
  size_t out_of_range = 0;
  size_t low_intensity = 0;
  const float min_intensity = static_cast<float>(options.min_intensity);
  for (size_t i = 0; i < scan.size(); ++i) {
    const Eigen::Vector3f& p = scan.points[i];
    if (!p.allFinite()) {
      ++non_finite;
      continue;
    }
    if (with_intensity && scan.intensity[i] < min_intensity) {
      ++low_intensity;
      continue;
    }
    const float range_sq = p.squaredNorm();
    if (range_sq < min_sq || range_sq > max_sq) {
      ++out_of_range;
      continue;
    }
    out.points.push_back(p);
    if (with_intensity) out.intensity.push_back(scan.intensity[i]);
  }
  if (stats != nullptr) {
    stats->input = scan.size();
    stats->non_finite = non_finite;
    stats->out_of_range = out_of_range;
    stats->low_intensity = low_intensity;
  }
  return out;
}

core::PointCloud RemoveStatisticalOutliers(const core::PointCloud& cloud, int mean_k,
                                           double stddev_multiplier) {
  if (cloud.size() <= static_cast<size_t>(mean_k)) return cloud;
  internal::PclCloud::Ptr pcl_cloud = internal::ToPcl(cloud);
  pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
  sor.setInputCloud(pcl_cloud);
  sor.setMeanK(mean_k);
  sor.setStddevMulThresh(stddev_multiplier);
  pcl::Indices kept;
  sor.filter(kept);
  const bool with_intensity = cloud.has_intensity() && cloud.intensity.size() == cloud.size();
  core::PointCloud out;
  out.points.reserve(kept.size());
  for (const auto index : kept) {
    out.points.push_back(cloud.points[static_cast<size_t>(index)]);
    if (with_intensity) out.intensity.push_back(cloud.intensity[static_cast<size_t>(index)]);
  }
  return out;
}

namespace {

// For the points with keep[i] unset and a range (|p|, sensor frame) in [lo, hi): the count of
// other points of `cloud` (any range) in the 27 cells of edge cell_m around them, and whether it
// reaches min_neighbours.
void MarkSupported(const core::PointCloud& cloud, const std::vector<float>& range, float lo,
                   float hi, double cell_m, int min_neighbours, std::vector<uint8_t>* keep) {
  const float inv_cell = static_cast<float>(1.0 / cell_m);
  const float margin = static_cast<float>(2.0 * cell_m);
  absl::flat_hash_map<int64_t, uint32_t> counts;
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (range[i] >= lo - margin && range[i] < hi + margin) {
      ++counts[VoxelKeyOf(cloud.points[i], inv_cell)];
    }
  }
  // Keys pack 21 bits per axis, so a neighbour is a key ± (dx·2^42 + dy·2^21 + dz); cells on
  // the packing's edge are never reached (±20 000 km at 1 cm).
  absl::flat_hash_map<int64_t, uint32_t> neighbourhood;
  auto sum_around = [&](int64_t key) {
    if (const auto it = neighbourhood.find(key); it != neighbourhood.end()) return it->second;
    uint32_t sum = 0;
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        for (int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = counts.find(key + dx * (int64_t{1} << 42) + dy * (int64_t{1} << 21) + dz);
          if (it != counts.end()) sum += it->second;
        }
      }
    }
    neighbourhood.emplace(key, sum);
    return sum;
  };
  for (size_t i = 0; i < cloud.size(); ++i) {
    if ((*keep)[i] != 0 || range[i] < lo || range[i] >= hi) continue;
    const int64_t key = VoxelKeyOf(cloud.points[i], inv_cell);
    if (key >= 0 && sum_around(key) >= static_cast<uint32_t>(min_neighbours) + 1) (*keep)[i] = 1;
  }
}

}  // namespace

core::PointCloud RemoveIsolatedPoints(const core::PointCloud& cloud, double cell_m,
                                      int min_neighbours, double cell_per_m) {
  std::vector<float> range(cloud.size());
  float max_range = 0.0f;
  for (size_t i = 0; i < cloud.size(); ++i) {
    range[i] = cloud.points[i].norm();
    max_range = std::max(max_range, range[i]);
  }
  std::vector<uint8_t> keep(cloud.size(), 0);
  // Up to the range where the angular spacing reaches the fixed cell: one grid at cell_m.
  // Beyond: shells of ranges growing by kShellGrowth, each with cells of cell_per_m × its outer
  // range, so a far surface sampled sparsely by the sensor's angular steps is not taken for
  // isolated returns.
  constexpr float kShellGrowth = 1.5f;
  float lo = 0.0f;
  float hi = cell_per_m > 0.0 ? static_cast<float>(cell_m / cell_per_m)
                              : std::numeric_limits<float>::infinity();
  while (lo <= max_range) {
    const double cell = std::max(cell_m, cell_per_m * std::min(hi, max_range));
    MarkSupported(cloud, range, lo, hi, cell, min_neighbours, &keep);
    lo = hi;
    hi *= kShellGrowth;
  }
  const bool with_intensity = cloud.has_intensity() && cloud.intensity.size() == cloud.size();
  core::PointCloud out;
  out.points.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (keep[i] == 0) continue;
    out.points.push_back(cloud.points[i]);
    if (with_intensity) out.intensity.push_back(cloud.intensity[i]);
  }
  return out;
}

core::PointCloud Preprocess(const core::PointCloud& scan, const PreprocessOptions& options,
                            PreprocessStats* stats) {
  PreprocessStats local;
  core::PointCloud cloud = Sanitise(scan, options, &local);
  cloud = VoxelDownsample(cloud, options.voxel_leaf_m);
  local.after_voxel = cloud.size();
  if (options.outlier_filter == OutlierFilter::kStatistical) {
    cloud =
        RemoveStatisticalOutliers(cloud, options.outlier_mean_k, options.outlier_stddev_multiplier);
  } else if (options.outlier_filter == OutlierFilter::kNeighbourCount) {
    cloud = RemoveIsolatedPoints(cloud, options.outlier_cell_m, options.outlier_min_neighbours,
                                 options.outlier_cell_per_m);
  }
  local.outliers = local.after_voxel - cloud.size();
  local.output = cloud.size();
  if (stats != nullptr) *stats = local;
  return cloud;
}

}  // namespace hybridmap::mapping
