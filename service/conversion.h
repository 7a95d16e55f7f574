// Checked conversion of what clients send: the validation in front of proto/wire.h.
#ifndef HYBRIDMAP_SERVICE_CONVERSION_H_
#define HYBRIDMAP_SERVICE_CONVERSION_H_

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/pose.h"
#include "hybridmap/v1/types.pb.h"

namespace hybridmap::service {

// Validates (finite, unit quaternion within core::kMaxQuaternionNormError) and normalises.
// `field` names the pose in the error message. An absent pose (has_pose = false) is identity.
absl::StatusOr<core::Pose> PoseFromProto(const v1::Pose& pose, bool has_pose,
                                         absl::string_view field);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_CONVERSION_H_
