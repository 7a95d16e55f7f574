#include "mapping/geometry/point_index.h"

#include <Eigen/Eigenvalues>
#include <cstring>
#include <nanoflann.hpp>

namespace hybridmap::mapping {
namespace {

// nanoflann's dataset interface over the owned points.
struct Cloud {
  std::vector<Eigen::Vector3f> points;
  size_t kdtree_get_point_count() const { return points.size(); }
  float kdtree_get_pt(size_t i, size_t dim) const { return points[i][static_cast<int>(dim)]; }
  template <class Box>
  bool kdtree_get_bbox(Box& /*box*/) const {
    return false;  // let nanoflann compute it
  }
};

using Tree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<float, Cloud>, Cloud,
                                                 3, size_t>;

// The closest point strictly inside a fixed bound: the bound prunes the search from the start,
// where a 1-NN result set would first descend to the nearest leaf at any distance.
class NearestWithin {
 public:
  explicit NearestWithin(float bound_sq) : worst_(bound_sq) {}
  bool full() const { return found_; }
  float worstDist() const { return worst_; }
  bool addPoint(float distance_sq, size_t index) {
    if (distance_sq < worst_) {
      worst_ = distance_sq;
      index_ = index;
      found_ = true;
    }
    return true;
  }
  size_t index() const { return index_; }

 private:
  float worst_;
  size_t index_ = 0;
  bool found_ = false;
};

constexpr size_t kLeafMaxSize = 10;

}  // namespace

struct PointIndex::Impl {
  Cloud cloud;
  std::unique_ptr<Tree> tree;
};

PointIndex::PointIndex() : impl_(std::make_unique<Impl>()) {}
PointIndex::~PointIndex() = default;
PointIndex::PointIndex(PointIndex&&) noexcept = default;
PointIndex& PointIndex::operator=(PointIndex&&) noexcept = default;

void PointIndex::Build(const float* xyz, size_t count, size_t stride_bytes) {
  impl_->tree.reset();
  impl_->cloud.points.resize(count);
  const auto* bytes = reinterpret_cast<const unsigned char*>(xyz);
  for (size_t i = 0; i < count; ++i) {
    std::memcpy(impl_->cloud.points[i].data(), bytes + i * stride_bytes, 3 * sizeof(float));
  }
  impl_->tree = std::make_unique<Tree>(3, impl_->cloud,
                                       nanoflann::KDTreeSingleIndexAdaptorParams(kLeafMaxSize));
}

size_t PointIndex::size() const { return impl_->cloud.points.size(); }

const Eigen::Vector3f& PointIndex::point(size_t i) const { return impl_->cloud.points[i]; }

bool PointIndex::Nearest(const Eigen::Vector3f& query, float max_distance_sq, size_t* index,
                         float* distance_sq) const {
  if (impl_->tree == nullptr || impl_->cloud.points.empty()) return false;
  NearestWithin result(max_distance_sq);
  impl_->tree->findNeighbors(result, query.data(), nanoflann::SearchParams());
  if (!result.full()) return false;
  *index = result.index();
  *distance_sq = result.worstDist();
  return true;
}

size_t PointIndex::Knn(const Eigen::Vector3f& query, size_t k, std::vector<size_t>* indices,
                       std::vector<float>* distances_sq) const {
  indices->clear();
  distances_sq->clear();
  if (impl_->tree == nullptr || impl_->cloud.points.empty() || k == 0) return 0;
  indices->resize(k);
  distances_sq->resize(k);
  const size_t found =
      impl_->tree->knnSearch(query.data(), k, indices->data(), distances_sq->data());
  indices->resize(found);
  distances_sq->resize(found);
  return found;
}

size_t PointIndex::Within(const Eigen::Vector3f& query, float max_distance_sq,
                          std::vector<size_t>* indices, std::vector<float>* distances_sq) const {
  indices->clear();
  distances_sq->clear();
  if (impl_->tree == nullptr || impl_->cloud.points.empty()) return 0;
  std::vector<std::pair<size_t, float>> found;
  impl_->tree->radiusSearch(query.data(), max_distance_sq, found, nanoflann::SearchParams());
  for (const auto& [index, distance_sq] : found) {
    if (distance_sq >= max_distance_sq) continue;  // nanoflann's bound is inclusive
    indices->push_back(index);
    distances_sq->push_back(distance_sq);
  }
  return indices->size();
}

LocalPlane FitLocalPlane(const PointIndex& index, const std::vector<size_t>& indices) {
  LocalPlane plane;
  if (indices.empty()) return plane;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const size_t j : indices) mean += index.point(j).cast<double>();
  mean /= static_cast<double>(indices.size());
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  for (const size_t j : indices) {
    const Eigen::Vector3d d = index.point(j).cast<double>() - mean;
    covariance += d * d.transpose();
  }
  covariance /= static_cast<double>(indices.size());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver;
  solver.computeDirect(covariance);
  plane.normal = solver.eigenvectors().col(0).cast<float>().normalized();
  plane.eigenvalues = solver.eigenvalues().cast<float>();
  return plane;
}

}  // namespace hybridmap::mapping
