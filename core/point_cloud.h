// The in-memory point cloud every layer passes around.
#ifndef HYBRIDMAP_CORE_POINT_CLOUD_H_
#define HYBRIDMAP_CORE_POINT_CLOUD_H_

#include <Eigen/Core>
#include <vector>

namespace hybridmap::core {

// Points in metres in the frame of whoever owns the cloud (a scan: the sensor frame).
// `intensity` is either empty or holds one value per point (sensor units, usually 0..1).
struct PointCloud {
  std::vector<Eigen::Vector3f> points;
  std::vector<float> intensity;

  size_t size() const { return points.size(); }
  bool empty() const { return points.empty(); }
  bool has_intensity() const { return !intensity.empty(); }
};

// Axis-aligned bounds of a cloud; min > max when the cloud is empty.
struct Bounds {
  Eigen::Vector3f min{Eigen::Vector3f::Constant(1.0f)};
  Eigen::Vector3f max{Eigen::Vector3f::Constant(-1.0f)};
  float LargestExtent() const { return (max - min).maxCoeff(); }
};
Bounds ComputeBounds(const PointCloud& cloud);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_POINT_CLOUD_H_
