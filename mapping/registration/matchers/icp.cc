// Point-to-plane ICP (also the fine stage after NDT/GICP). The only TU that includes
// pcl/registration/icp.h.
#include <pcl/registration/icp.h>
#include <pcl/registration/transformation_estimation_point_to_plane_lls.h>
#include <pcl/search/kdtree.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "mapping/geometry/point_index.h"
#include "mapping/registration/matchers/matcher.h"

namespace hybridmap::mapping::internal {
namespace {

using NormalCloud = pcl::PointCloud<pcl::PointNormal>;

// Target normals by PCA over the k nearest neighbours (smallest eigenvector of the covariance).
// Points whose neighbourhood is not planar enough keep a normal anyway: point-to-plane ICP on a
// corner still pulls along the local least-squares plane.
NormalCloud::Ptr WithNormals(const PclCloud::ConstPtr& cloud, int neighbours) {
  NormalCloud::Ptr out(new NormalCloud);
  out->resize(cloud->size());
  if (cloud->empty()) return out;
  PointIndex tree;
  tree.Build(&cloud->front().x, cloud->size(), sizeof(pcl::PointXYZ));
  const size_t k = std::min<size_t>(static_cast<size_t>(std::max(neighbours, 0)), cloud->size());
  std::vector<size_t> indices;
  std::vector<float> distances;
  size_t kept = 0;
  for (size_t i = 0; i < cloud->size(); ++i) {
    const pcl::PointXYZ& p = (*cloud)[i];
    if (k < 3 || tree.Knn(p.getVector3fMap(), k, &indices, &distances) < 3) continue;
    const LocalPlane plane = FitLocalPlane(tree, indices);
    const Eigen::Vector3f& normal = plane.normal;
    pcl::PointNormal& q = (*out)[kept++];
    q.x = p.x;
    q.y = p.y;
    q.z = p.z;
    q.normal_x = normal.x();
    q.normal_y = normal.y();
    q.normal_z = normal.z();
    const float sum = plane.eigenvalues.sum();
    q.curvature = sum > 0.0f ? plane.eigenvalues(0) / sum : 0.0f;
  }
  out->resize(kept);
  return out;
}

NormalCloud::Ptr WithoutNormals(const PclCloud& cloud) {
  NormalCloud::Ptr out(new NormalCloud);
  out->resize(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    pcl::PointNormal& q = (*out)[i];
    q.x = cloud[i].x;
    q.y = cloud[i].y;
    q.z = cloud[i].z;
    q.normal_x = q.normal_y = q.normal_z = 0.0f;
    q.curvature = 0.0f;
  }
  return out;
}

// Point-to-plane LLS that never returns a non-finite step. On a degenerate pairing (a corridor
// seen along its length: nothing constrains one direction) the 6×6 system is singular and
// PCL's solve yields NaN, which the next correspondence search would assert on (the process
// would abort). A non-finite step is replaced by no step, so ICP stops there as converged
// onto what it had.
class FiniteTransformationEstimation final
    : public pcl::registration::TransformationEstimationPointToPlaneLLS<pcl::PointNormal,
                                                                        pcl::PointNormal> {
 public:
  using Base = pcl::registration::TransformationEstimationPointToPlaneLLS<pcl::PointNormal,
                                                                          pcl::PointNormal>;
  using Base::estimateRigidTransformation;
  void estimateRigidTransformation(const pcl::PointCloud<pcl::PointNormal>& source,
                                   const pcl::PointCloud<pcl::PointNormal>& target,
                                   const pcl::Correspondences& correspondences,
                                   Matrix4& transformation) const override {
    Base::estimateRigidTransformation(source, target, correspondences, transformation);
    if (!transformation.allFinite()) transformation.setIdentity();
  }
};

// PCL's search interface over our nanoflann PointIndex, for the ICP's correspondence search.
// PCL's own KdTreeFLANN enters an OpenMP parallel region on every single-point query (see
// point_index.h), which cost more than the search in the refine stage. PCL calls the virtual
// setInputCloud / nearestKSearch / radiusSearch; the FLANN tree of the base class is never built.
class NanoflannSearch final : public pcl::search::KdTree<pcl::PointNormal> {
 public:
  using Base = pcl::search::KdTree<pcl::PointNormal>;
  using Base::nearestKSearch;
  using Base::radiusSearch;

  NanoflannSearch() : Base(/*sorted=*/true) {}

  void setInputCloud(const PointCloudConstPtr& cloud,
                     const IndicesConstPtr& indices = IndicesConstPtr()) override {
    input_ = cloud;
    indices_ = indices;
    subset_.clear();
    if (cloud == nullptr || cloud->empty()) {
      index_.Build(nullptr, 0, sizeof(pcl::PointNormal));
      return;
    }
    if (indices == nullptr) {
      index_.Build(&cloud->front().x, cloud->size(), sizeof(pcl::PointNormal));
      return;
    }
    std::vector<Eigen::Vector3f> points;
    points.reserve(indices->size());
    for (const pcl::index_t i : *indices) points.push_back((*cloud)[i].getVector3fMap());
    subset_.assign(indices->begin(), indices->end());
    index_.Build(points);
  }

  int nearestKSearch(const pcl::PointNormal& point, int k, pcl::Indices& k_indices,
                     std::vector<float>& k_sqr_distances) const override {
    index_.Knn(point.getVector3fMap(), static_cast<size_t>(std::max(k, 0)), &found_,
               &k_sqr_distances);
    return Output(k_indices);
  }

  int radiusSearch(const pcl::PointNormal& point, double radius, pcl::Indices& k_indices,
                   std::vector<float>& k_sqr_distances, unsigned int max_nn = 0) const override {
    // PCL's radius is inclusive; ours is a strict bound on the squared distance.
    const float bound =
        std::nextafter(static_cast<float>(radius * radius), std::numeric_limits<float>::max());
    index_.Within(point.getVector3fMap(), bound, &found_, &k_sqr_distances);
    if (max_nn > 0 && found_.size() > max_nn) {
      found_.resize(max_nn);
      k_sqr_distances.resize(max_nn);
    }
    return Output(k_indices);
  }

 private:
  // found_ (our indices) → PCL's, through the subset when the input had indices.
  int Output(pcl::Indices& k_indices) const {
    k_indices.resize(found_.size());
    for (size_t j = 0; j < found_.size(); ++j) {
      k_indices[j] = subset_.empty() ? static_cast<pcl::index_t>(found_[j]) : subset_[found_[j]];
    }
    return static_cast<int>(k_indices.size());
  }

  PointIndex index_;
  pcl::Indices subset_;
  mutable std::vector<size_t> found_;  // PCL's const search: scratch for one query at a time
};

class PointToPlaneIcpMatcher final : public Matcher {
 public:
  explicit PointToPlaneIcpMatcher(const IcpParams& params) : params_(params) {
    icp_.setSearchMethodTarget(pcl::make_shared<NanoflannSearch>());
    icp_.setMaxCorrespondenceDistance(params.max_correspondence_m);
    icp_.setMaximumIterations(params.max_iterations);
    // PCL's ICP compares the squared translation step and the cosine of the rotation step.
    icp_.setTransformationEpsilon(params.transformation_epsilon * params.transformation_epsilon);
    icp_.setTransformationRotationEpsilon(std::cos(params.transformation_epsilon));
    icp_.setEuclideanFitnessEpsilon(1e-8);
    icp_.setTransformationEstimation(pcl::make_shared<FiniteTransformationEstimation>());
  }

  void SetTarget(const PclCloud::ConstPtr& target) override {
    icp_.setInputTarget(WithNormals(target, params_.normal_neighbours));
  }
  void SetTarget(const PclCloud::ConstPtr& target,
                 const std::vector<Eigen::Vector3f>& normals) override {
    if (normals.size() != target->size()) return SetTarget(target);
    NormalCloud::Ptr out(new NormalCloud);
    out->reserve(target->size());
    for (size_t i = 0; i < target->size(); ++i) {
      if (normals[i].squaredNorm() < 0.5f) continue;  // too few neighbours for a normal
      pcl::PointNormal q;
      q.x = (*target)[i].x;  // component-wise: a Vector3f → 4-float map copy reads 16 bytes
      q.y = (*target)[i].y;
      q.z = (*target)[i].z;
      q.normal_x = normals[i].x();
      q.normal_y = normals[i].y();
      q.normal_z = normals[i].z();
      q.curvature = 0.0f;  // unused by the point-to-plane estimation
      out->push_back(q);
    }
    icp_.setInputTarget(out);
  }

  MatchResult Align(const PclCloud::ConstPtr& source, const Eigen::Matrix4f& guess) override {
    icp_.setInputSource(WithoutNormals(*source));
    NormalCloud aligned;
    icp_.align(aligned, guess);
    MatchResult result;
    result.converged = icp_.hasConverged();
    result.iterations = icp_.nr_iterations_;
    result.transform = icp_.getFinalTransformation();
    if (!result.transform.allFinite()) {  // defensive: never hand a NaN pose on
      result.converged = false;
      result.transform = guess;
    }
    return result;
  }

 private:
  struct Icp : pcl::IterativeClosestPoint<pcl::PointNormal, pcl::PointNormal> {
    using pcl::IterativeClosestPoint<pcl::PointNormal, pcl::PointNormal>::nr_iterations_;
  };
  IcpParams params_;
  Icp icp_;
};

}  // namespace

std::unique_ptr<Matcher> MakePointToPlaneIcpMatcher(const IcpParams& params) {
  return std::make_unique<PointToPlaneIcpMatcher>(params);
}

}  // namespace hybridmap::mapping::internal
