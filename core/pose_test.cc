#include "core/pose.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace hybridmap::core {
namespace {

Pose MakePose(double x, double y, double z, double yaw) {
  Pose p;
  p.translation = {x, y, z};
  p.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return p;
}

TEST(PoseTest, ComposeMatchesIsometry) {
  const Pose a = MakePose(1.0, 2.0, 0.5, 0.3);
  const Pose b = MakePose(-0.77, 0.0, 1.4, -1.1);
  const Eigen::Isometry3d expected = a.ToIsometry() * b.ToIsometry();
  const Pose c = a * b;
  EXPECT_LT((c.ToIsometry().matrix() - expected.matrix()).norm(), 1e-12);
  const Eigen::Vector3d p(0.3, -4.0, 2.0);
  EXPECT_LT((c * p - expected * p).norm(), 1e-12);
}

TEST(PoseTest, InverseUndoes) {
  const Pose a = MakePose(3.0, -2.0, 0.1, 2.5);
  const Pose id = a * a.Inverse();
  EXPECT_LT(id.translation.norm(), 1e-12);
  EXPECT_NEAR(std::abs(id.rotation.w()), 1.0, 1e-12);
}

TEST(PoseTest, ValidateAcceptsUnitAndRefusesBad) {
  const Eigen::Vector3d t(1, 2, 3);
  EXPECT_TRUE(ValidatePose(t, Eigen::Vector4d(0, 0, 0, 1), "p").ok());
  const absl::Status not_unit = ValidatePose(t, Eigen::Vector4d(0, 0, 0, 1.1), "header.odom_pose");
  EXPECT_EQ(not_unit.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(not_unit.message().find("header.odom_pose.rotation"), std::string::npos);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const absl::Status bad_t = ValidatePose({nan, 0, 0}, Eigen::Vector4d(0, 0, 0, 1), "x");
  EXPECT_EQ(bad_t.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad_t.message().find("x.translation"), std::string::npos);
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(ValidatePose(t, Eigen::Vector4d(inf, 0, 0, 1), "q").ok());
}

}  // namespace
}  // namespace hybridmap::core
