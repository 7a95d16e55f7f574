#include "server/mapping/preprocess.h"

#include <pcl/filters/statistical_outlier_removal.h>

#include <vector>

#include "absl/container/flat_hash_map.h"
#include "server/mapping/internal/pcl_util.h"
#include "server/mapping/voxel.h"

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

core::PointCloud RemoveIsolatedPoints(const core::PointCloud& cloud, double cell_m,
                                      int min_neighbours) {
  const float inv_cell = static_cast<float>(1.0 / cell_m);
  std::vector<int64_t> keys(cloud.size());
  absl::flat_hash_map<int64_t, uint32_t> counts;
  counts.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    keys[i] = VoxelKeyOf(cloud.points[i], inv_cell);
    ++counts[keys[i]];
  }
  // Neighbourhood sums once per occupied cell (fewer cells than points). Keys pack 21 bits per
  // axis, so a neighbour is a key ± (dx·2^42 + dy·2^21 + dz); cells on the packing's edge are
  // never reached (±20 000 km at 1 cm).
  absl::flat_hash_map<int64_t, uint32_t> neighbourhood;
  neighbourhood.reserve(counts.size());
  for (const auto& [key, count] : counts) {
    uint32_t sum = 0;
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        for (int64_t dz = -1; dz <= 1; ++dz) {
          const auto it = counts.find(key + dx * (int64_t{1} << 42) + dy * (int64_t{1} << 21) + dz);
          if (it != counts.end()) sum += it->second;
        }
      }
    }
    neighbourhood[key] = sum;
  }
  const bool with_intensity = cloud.has_intensity() && cloud.intensity.size() == cloud.size();
  core::PointCloud out;
  out.points.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (keys[i] < 0 || neighbourhood[keys[i]] < static_cast<uint32_t>(min_neighbours) + 1) continue;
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
    cloud = RemoveIsolatedPoints(cloud, options.outlier_cell_m, options.outlier_min_neighbours);
  }
  local.outliers = local.after_voxel - cloud.size();
  local.output = cloud.size();
  if (stats != nullptr) *stats = local;
  return cloud;
}

}  // namespace hybridmap::mapping
