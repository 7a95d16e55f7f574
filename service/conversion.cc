#include "service/conversion.h"

#include "proto/wire.h"

namespace hybridmap::service {

absl::StatusOr<core::Pose> PoseFromProto(const v1::Pose& pose, bool has_pose,
                                         absl::string_view field) {
  if (!has_pose) return core::Pose::Identity();
  const v1::Quaternion& q = pose.rotation();
  // An unset rotation (all zero) is not silently taken as identity: it fails the unit check.
  if (absl::Status s = core::ValidatePose(wire::FromProto(pose.translation()),
                                          Eigen::Vector4d(q.x(), q.y(), q.z(), q.w()), field);
      !s.ok()) {
    return s;
  }
  return wire::FromProto(pose);
}

}  // namespace hybridmap::service
