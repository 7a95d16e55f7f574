// A static kd-tree over 3D points for the registration's hot loops: the nearest map point of
// every registration point in every Gauss-Newton iteration, the fitness, the plane normals of a
// submap. nanoflann (header-only, Debian libnanoflann-dev) behind a pimpl: no template in this
// header. Chosen over PCL's KdTreeFLANN, whose every single-point query enters an OpenMP parallel
// region (GOMP_parallel per call; ~40 % of the CPU samples of an SR4000 run were libgomp and its
// futex wake-ups).
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_POINT_INDEX_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_POINT_INDEX_H_

#include <Eigen/Core>
#include <cstddef>
#include <memory>
#include <vector>

namespace hybridmap::mapping {

class PointIndex {
 public:
  PointIndex();
  ~PointIndex();
  PointIndex(PointIndex&&) noexcept;
  PointIndex& operator=(PointIndex&&) noexcept;

  // Copies `count` points read at `stride_bytes` apart from `xyz` (x, y, z as consecutive
  // floats), so both std::vector<Eigen::Vector3f> and pcl::PointCloud<PointXYZ> fit, and builds
  // the tree (O(n log n)). Replaces what was indexed before.
  void Build(const float* xyz, size_t count, size_t stride_bytes);
  void Build(const std::vector<Eigen::Vector3f>& points) {
    Build(points.empty() ? nullptr : points.front().data(), points.size(), sizeof(Eigen::Vector3f));
  }

  size_t size() const;
  const Eigen::Vector3f& point(size_t i) const;

  // The nearest indexed point with squared distance < max_distance_sq: true and its index and
  // squared distance, false when there is none (the search prunes at the bound).
  bool Nearest(const Eigen::Vector3f& query, float max_distance_sq, size_t* index,
               float* distance_sq) const;

  // The k nearest (fewer when the index holds fewer), closest first; returns how many.
  size_t Knn(const Eigen::Vector3f& query, size_t k, std::vector<size_t>* indices,
             std::vector<float>* distances_sq) const;
  // Every indexed point with squared distance < max_distance_sq, closest first; returns how many.
  size_t Within(const Eigen::Vector3f& query, float max_distance_sq, std::vector<size_t>* indices,
                std::vector<float>* distances_sq) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Principal axes of the indexed points `indices` of `index` (PCA: the covariance's closed-form
// 3×3 eigen solve, in double): `normal` the unit axis of least spread, `eigenvalues` ascending.
// The local plane of a k-nearest neighbourhood, for surface normals and flatness tests.
struct LocalPlane {
  Eigen::Vector3f normal = Eigen::Vector3f::UnitZ();
  Eigen::Vector3f eigenvalues = Eigen::Vector3f::Zero();
};
LocalPlane FitLocalPlane(const PointIndex& index, const std::vector<size_t>& indices);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_POINT_INDEX_H_
