#include "server/service/conversion.h"

namespace hybridmap::service {

absl::StatusOr<core::Pose> PoseFromProto(const v1::Pose& pose, bool has_pose,
                                         absl::string_view field) {
  if (!has_pose) return core::Pose::Identity();
  const Eigen::Vector3d t(pose.translation().x(), pose.translation().y(), pose.translation().z());
  const v1::Quaternion& q = pose.rotation();
  // An unset rotation (all zero) is not silently taken as identity: it fails the unit check.
  const Eigen::Vector4d xyzw(q.x(), q.y(), q.z(), q.w());
  if (absl::Status s = core::ValidatePose(t, xyzw, field); !s.ok()) return s;
  core::Pose out;
  out.translation = t;
  out.rotation = Eigen::Quaterniond(q.w(), q.x(), q.y(), q.z()).normalized();
  return out;
}

void PoseToProto(const core::Pose& pose, v1::Pose* out) {
  out->mutable_translation()->set_x(pose.translation.x());
  out->mutable_translation()->set_y(pose.translation.y());
  out->mutable_translation()->set_z(pose.translation.z());
  out->mutable_rotation()->set_x(pose.rotation.x());
  out->mutable_rotation()->set_y(pose.rotation.y());
  out->mutable_rotation()->set_z(pose.rotation.z());
  out->mutable_rotation()->set_w(pose.rotation.w());
}

}  // namespace hybridmap::service
