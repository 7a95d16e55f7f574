#include "mapping/geometry/ate.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace hybridmap::mapping {

double RotationAngleRad(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  const double w = std::abs((a.normalized().conjugate() * b.normalized()).w());
  return 2.0 * std::acos(std::min(1.0, w));
}

absl::StatusOr<TrajectoryError> ComputeTrajectoryError(const std::vector<core::Pose>& estimate,
                                                       const std::vector<core::Pose>& truth) {
  if (estimate.size() != truth.size() || estimate.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("trajectory error: ", estimate.size(),
                                                   " estimated poses vs ", truth.size(),
                                                   " ground-truth poses"));
  }
  constexpr double kRadToDeg = 180.0 / M_PI;
  TrajectoryError error;
  error.count = estimate.size();
  double translation_sq = 0.0;
  double rotation_sq = 0.0;
  for (size_t i = 0; i < estimate.size(); ++i) {
    const double t = (estimate[i].translation - truth[i].translation).norm();
    const double r = RotationAngleRad(truth[i].rotation, estimate[i].rotation) * kRadToDeg;
    translation_sq += t * t;
    rotation_sq += r * r;
    error.max_translation_m = std::max(error.max_translation_m, t);
    error.max_rotation_deg = std::max(error.max_rotation_deg, r);
  }
  const double n = static_cast<double>(estimate.size());
  error.ate_rmse_m = std::sqrt(translation_sq / n);
  error.rotation_rmse_deg = std::sqrt(rotation_sq / n);
  return error;
}

}  // namespace hybridmap::mapping
