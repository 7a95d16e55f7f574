#include "core/point_cloud.h"

namespace hybridmap::core {

Bounds ComputeBounds(const PointCloud& cloud) {
  Bounds b;
  if (cloud.empty()) return b;
  b.min = b.max = cloud.points.front();
  for (const Eigen::Vector3f& p : cloud.points) {
    b.min = b.min.cwiseMin(p);
    b.max = b.max.cwiseMax(p);
  }
  return b;
}

}  // namespace hybridmap::core
