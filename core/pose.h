// Rigid transforms and the validation every pose entering the system goes through.
#ifndef HYBRIDMAP_CORE_POSE_H_
#define HYBRIDMAP_CORE_POSE_H_

#include <Eigen/Geometry>
#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace hybridmap::core {

// An angle in radians wrapped into [-π, π]: its remainder by 2π, exact (no sin/cos round trip).
inline double WrapAngle(double rad) { return std::remainder(rad, 2.0 * M_PI); }

// A rigid transform `parent ← child` (p_parent = rotation * p_child + translation), metres.
// Value type; the quaternion is kept unit length by every function that builds one.
struct Pose {
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();

  static Pose Identity() { return Pose{}; }
  Eigen::Isometry3d ToIsometry() const;
  static Pose FromIsometry(const Eigen::Isometry3d& iso);
  Pose Inverse() const;
  // Composition: (a * b) maps child-of-b frame into parent-of-a frame, like tf's a ∘ b.
  Pose operator*(const Pose& other) const;
  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const;
};

// Heading of a rotation: the angle of its x axis in the x–y plane, radians in [-π, π].
double YawOf(const Eigen::Quaterniond& q);
// The planar part of a pose: (x, y, 0) and its heading about z (no roll, pitch or height).
Pose PlanarPart(const Pose& pose);

// Largest accepted deviation of a quaternion's norm from 1.
inline constexpr double kMaxQuaternionNormError = 1e-3;

// Checks that every component is finite and the quaternion is unit length within
// kMaxQuaternionNormError. `field` names the pose in the error message ("header.odom_pose").
absl::Status ValidatePose(const Eigen::Vector3d& translation, const Eigen::Vector4d& xyzw,
                          absl::string_view field);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_POSE_H_
