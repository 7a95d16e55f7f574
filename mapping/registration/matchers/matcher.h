// The registration methods behind one small interface; each implementation lives in its own .cc
// (matcher_ndt.cc, matcher_icp.cc, matcher_gicp.cc) since PCL's registration headers cost ~1 min
// of compile time per TU. Internal to mapping/registration.
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_MATCHERS_MATCHER_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_MATCHERS_MATCHER_H_

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "mapping/internal/pcl_util.h"

namespace hybridmap::mapping::internal {

struct MatchResult {
  Eigen::Matrix4f transform = Eigen::Matrix4f::Identity();  // target ← source
  bool converged = false;
  int iterations = 0;
};

class Matcher {
 public:
  virtual ~Matcher() = default;
  // Expensive (voxel grid, kd-tree, normals or covariances): done once per submap rebuild and
  // cached for every Align until the next call.
  virtual void SetTarget(const PclCloud::ConstPtr& target) = 0;
  // The same with the target's surface normals already estimated (one per point, zero where
  // there is none), which point-to-plane ICP uses instead of a k-nearest search of its own;
  // the other methods ignore them.
  virtual void SetTarget(const PclCloud::ConstPtr& target,
                         const std::vector<Eigen::Vector3f>& /*normals*/) {
    SetTarget(target);
  }
  virtual MatchResult Align(const PclCloud::ConstPtr& source, const Eigen::Matrix4f& guess) = 0;
};

struct NdtParams {
  double resolution_m = 0.5;
  double step_size_m = 0.1;
  int max_iterations = 60;
  double transformation_epsilon = 1e-3;  // norm of the parameter step (m, rad)
};
std::unique_ptr<Matcher> MakeNdtMatcher(const NdtParams& params);

struct IcpParams {
  double max_correspondence_m = 0.3;
  int max_iterations = 60;
  double transformation_epsilon = 1e-3;  // translation step (m) and rotation step (rad)
  int normal_neighbours = 12;            // point-to-plane: kNN of the target normals
};
// Point-to-plane ICP (target normals by PCA over normal_neighbours).
std::unique_ptr<Matcher> MakePointToPlaneIcpMatcher(const IcpParams& params);
// Generalized ICP (plane-to-plane covariances, PCL's defaults: 20 neighbours).
std::unique_ptr<Matcher> MakeGicpMatcher(const IcpParams& params);

}  // namespace hybridmap::mapping::internal

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_MATCHERS_MATCHER_H_
