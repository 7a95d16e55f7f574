// Conversions between core::PointCloud and PCL clouds. Internal to the .cc files of mapping/: never
// include it from a public header.
#ifndef HYBRIDMAP_MAPPING_INTERNAL_PCL_UTIL_H_
#define HYBRIDMAP_MAPPING_INTERNAL_PCL_UTIL_H_

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include "core/point_cloud.h"

namespace hybridmap::mapping::internal {

using PclCloud = pcl::PointCloud<pcl::PointXYZ>;

inline PclCloud::Ptr ToPcl(const std::vector<Eigen::Vector3f>& points) {
  PclCloud::Ptr out(new PclCloud);
  out->resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3f& p = points[i];
    (*out)[i] = pcl::PointXYZ(p.x(), p.y(), p.z());
  }
  out->width = static_cast<uint32_t>(points.size());
  out->height = 1;
  out->is_dense = true;
  return out;
}

inline PclCloud::Ptr ToPcl(const core::PointCloud& cloud) { return ToPcl(cloud.points); }

inline core::PointCloud FromPcl(const PclCloud& cloud) {
  core::PointCloud out;
  out.points.reserve(cloud.size());
  for (const pcl::PointXYZ& p : cloud) out.points.emplace_back(p.x, p.y, p.z);
  return out;
}

}  // namespace hybridmap::mapping::internal

#endif  // HYBRIDMAP_MAPPING_INTERNAL_PCL_UTIL_H_
