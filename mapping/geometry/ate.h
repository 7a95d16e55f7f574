// Trajectory error against ground truth, without alignment: the map frame IS the ground-truth frame
// (odometry starts at the true pose, and the first scan defines the map at its guess).
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_ATE_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_ATE_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/pose.h"

namespace hybridmap::mapping {

struct TrajectoryError {
  size_t count = 0;
  double ate_rmse_m = 0.0;  // RMSE of translation errors |t_est − t_gt|
  double max_translation_m = 0.0;
  double rotation_rmse_deg = 0.0;  // RMSE of the angle of R_gt⁻¹ R_est
  double max_rotation_deg = 0.0;
};

// Poses are matched by index. INVALID_ARGUMENT when the sizes differ or both are empty.
absl::StatusOr<TrajectoryError> ComputeTrajectoryError(const std::vector<core::Pose>& estimate,
                                                       const std::vector<core::Pose>& truth);

// The angle of the rotation between two orientations, in radians, in [0, π].
double RotationAngleRad(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_ATE_H_
