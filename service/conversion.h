// Every conversion between the server's domain records (storage, core) and the wire, in one
// place: the checked conversion of what clients send (the validation in front of proto/wire.h)
// and the records the handlers answer with. proto/wire.h holds the conversions of core types the
// client library shares; client/ converts into its own types.
#ifndef HYBRIDMAP_SERVICE_CONVERSION_H_
#define HYBRIDMAP_SERVICE_CONVERSION_H_

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/hybrid_map.h"
#include "core/pose.h"
#include "engine/registration_queue.h"
#include "hybridmap/v1/admin.pb.h"
#include "hybridmap/v1/ingest.pb.h"
#include "hybridmap/v1/query.pb.h"
#include "hybridmap/v1/types.pb.h"
#include "storage/map_store.h"

namespace hybridmap::service {

// Validates (finite, unit quaternion within core::kMaxQuaternionNormError) and normalises.
// `field` names the pose in the error message. An absent pose (has_pose = false) is identity.
absl::StatusOr<core::Pose> PoseFromProto(const v1::Pose& pose, bool has_pose,
                                         absl::string_view field);

void SummaryToProto(const storage::MapRecord& map, v1::MapSummary* out);
void ModelToProto(const storage::ModelRecord& m, v1::ModelSource source, v1::ModelInfo* out);
void TileInfoToProto(const storage::TileInfo& tile, v1::TileInfo* out);
// kPending (no result yet) is RECEIVED.
v1::ScanState ScanStateToProto(storage::RegistrationStatus status);
// A scan's registration result at the answered version; `odom_pose`: the scan's uploaded
// odometry (ScanRecord::odom_pose; the record's guess is the re-anchored one).
void RegistrationToProto(const storage::RegistrationRecord& r, const core::Pose& odom_pose,
                         v1::TrajectoryPose* out);
// A stored scan without a result at the answered version: RECEIVED, pose = odometry.
void PendingToProto(const storage::ScanRecord& scan, v1::TrajectoryPose* out);
void ObjectToProto(const core::ObjectInstance& o, v1::MapObject* out);
// The REGISTERED / UNREGISTERED ack of one scan from the engine's outcome.
v1::ScanAck RegistrationAck(const engine::RegistrationOutcome& outcome);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_CONVERSION_H_
