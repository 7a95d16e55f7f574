#include "core/pose.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace hybridmap::core {

Eigen::Isometry3d Pose::ToIsometry() const {
  Eigen::Isometry3d iso = Eigen::Isometry3d::Identity();
  iso.linear() = rotation.toRotationMatrix();
  iso.translation() = translation;
  return iso;
}

Pose Pose::FromIsometry(const Eigen::Isometry3d& iso) {
  Pose pose;
  pose.translation = iso.translation();
  pose.rotation = Eigen::Quaterniond(iso.rotation()).normalized();
  return pose;
}

Pose Pose::Inverse() const {
  Pose inv;
  inv.rotation = rotation.conjugate();
  inv.translation = -(inv.rotation * translation);
  return inv;
}

Pose Pose::operator*(const Pose& other) const {
  Pose out;
  out.rotation = (rotation * other.rotation).normalized();
  out.translation = rotation * other.translation + translation;
  return out;
}

Eigen::Vector3d Pose::operator*(const Eigen::Vector3d& p) const {
  return rotation * p + translation;
}

double YawOf(const Eigen::Quaterniond& q) {
  const Eigen::Vector3d x = q * Eigen::Vector3d::UnitX();
  return std::atan2(x.y(), x.x());
}

Pose PlanarPart(const Pose& pose) {
  Pose out;
  out.translation = Eigen::Vector3d(pose.translation.x(), pose.translation.y(), 0.0);
  out.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(YawOf(pose.rotation), Eigen::Vector3d::UnitZ()));
  return out;
}

absl::Status ValidatePose(const Eigen::Vector3d& translation, const Eigen::Vector4d& xyzw,
                          absl::string_view field) {
  if (!translation.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".translation is not finite (",
                                                   translation.x(), ", ", translation.y(), ", ",
                                                   translation.z(), ")"));
  }
  if (!xyzw.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".rotation is not finite"));
  }
  const double norm = xyzw.norm();
  if (std::abs(norm - 1.0) > kMaxQuaternionNormError) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".rotation is not a unit quaternion: its norm is ", norm,
                     " (allowed 1 ± ", kMaxQuaternionNormError, ")"));
  }
  return absl::OkStatus();
}

}  // namespace hybridmap::core
