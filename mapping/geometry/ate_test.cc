#include "mapping/geometry/ate.h"

#include <Eigen/Geometry>
#include <cmath>

#include "gtest/gtest.h"

namespace hybridmap::mapping {
namespace {

TEST(AteTest, TranslationAndRotationErrors) {
  std::vector<core::Pose> truth(2);
  std::vector<core::Pose> estimate(2);
  estimate[0].translation = {0.03, 0.0, 0.04};  // 5 cm
  estimate[1].rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()));
  const absl::StatusOr<TrajectoryError> error = ComputeTrajectoryError(estimate, truth);
  ASSERT_TRUE(error.ok()) << error.status();
  EXPECT_EQ(error->count, 2u);
  EXPECT_NEAR(error->ate_rmse_m, std::sqrt(0.05 * 0.05 / 2), 1e-9);
  EXPECT_NEAR(error->max_translation_m, 0.05, 1e-9);
  EXPECT_NEAR(error->max_rotation_deg, 2.0, 1e-6);
  EXPECT_NEAR(error->rotation_rmse_deg, std::sqrt(4.0 / 2), 1e-6);
}

TEST(AteTest, SizeMismatchIsAnError) {
  EXPECT_FALSE(ComputeTrajectoryError({core::Pose()}, {}).ok());
  EXPECT_FALSE(ComputeTrajectoryError({}, {}).ok());
}

}  // namespace
}  // namespace hybridmap::mapping
