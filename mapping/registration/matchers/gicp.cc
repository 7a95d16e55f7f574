// Generalized ICP. The only TU that includes pcl/registration/gicp.h.
#include <pcl/registration/gicp.h>

#include "mapping/registration/matchers/matcher.h"

namespace hybridmap::mapping::internal {
namespace {

class GicpMatcher final : public Matcher {
 public:
  explicit GicpMatcher(const IcpParams& params) {
    gicp_.setMaxCorrespondenceDistance(params.max_correspondence_m);
    gicp_.setMaximumIterations(params.max_iterations);
    gicp_.setTransformationEpsilon(params.transformation_epsilon);
  }

  // The target's covariances are computed on the first Align and kept until the next target.
  using Matcher::SetTarget;
  void SetTarget(const PclCloud::ConstPtr& target) override { gicp_.setInputTarget(target); }

  MatchResult Align(const PclCloud::ConstPtr& source, const Eigen::Matrix4f& guess) override {
    gicp_.setInputSource(source);
    PclCloud aligned;
    gicp_.align(aligned, guess);
    MatchResult result;
    result.converged = gicp_.hasConverged();
    result.iterations = gicp_.nr_iterations_;
    result.transform = gicp_.getFinalTransformation();
    return result;
  }

 private:
  struct Gicp : pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> {
    using pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ>::nr_iterations_;
  };
  Gicp gicp_;
};

}  // namespace

std::unique_ptr<Matcher> MakeGicpMatcher(const IcpParams& params) {
  return std::make_unique<GicpMatcher>(params);
}

}  // namespace hybridmap::mapping::internal
