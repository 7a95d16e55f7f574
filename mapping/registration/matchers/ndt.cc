// NDT (the first paper's method). The only TU that includes pcl/registration/ndt.h.
#include <pcl/registration/ndt.h>

#include "mapping/registration/matchers/matcher.h"

namespace hybridmap::mapping::internal {
namespace {

class NdtMatcher final : public Matcher {
 public:
  explicit NdtMatcher(const NdtParams& params) {
    ndt_.setResolution(static_cast<float>(params.resolution_m));
    ndt_.setStepSize(params.step_size_m);
    ndt_.setMaximumIterations(params.max_iterations);
    ndt_.setTransformationEpsilon(params.transformation_epsilon);
  }

  using Matcher::SetTarget;
  void SetTarget(const PclCloud::ConstPtr& target) override { ndt_.setInputTarget(target); }

  MatchResult Align(const PclCloud::ConstPtr& source, const Eigen::Matrix4f& guess) override {
    ndt_.setInputSource(source);
    PclCloud aligned;
    ndt_.align(aligned, guess);
    MatchResult result;
    result.converged = ndt_.hasConverged();
    result.iterations = ndt_.getFinalNumIteration();
    result.transform = ndt_.getFinalTransformation();
    return result;
  }

 private:
  pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt_;
};

}  // namespace

std::unique_ptr<Matcher> MakeNdtMatcher(const NdtParams& params) {
  return std::make_unique<NdtMatcher>(params);
}

}  // namespace hybridmap::mapping::internal
