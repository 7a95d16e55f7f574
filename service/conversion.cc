#include "service/conversion.h"

#include <Eigen/Geometry>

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

void TileInfoToProto(const storage::TileInfo& tile, v1::TileInfo* out) {
  wire::ToProto(tile.key, out->mutable_key());
  out->set_written_in_version(tile.written_in);
  out->set_parts(tile.part_count);
  out->set_bytes(tile.payload_bytes);
  out->set_point_count(tile.point_count);
  out->set_content_hash(tile.content_hash);
}

v1::ScanState ScanStateToProto(storage::RegistrationStatus status) {
  switch (status) {
    case storage::RegistrationStatus::kRegistered:
      return v1::SCAN_STATE_REGISTERED;
    case storage::RegistrationStatus::kUnregistered:
      return v1::SCAN_STATE_UNREGISTERED;
    case storage::RegistrationStatus::kPending:
      break;
  }
  return v1::SCAN_STATE_RECEIVED;
}

void RegistrationToProto(const storage::RegistrationRecord& r, const core::Pose& odom_pose,
                         v1::TrajectoryPose* out) {
  out->set_session_id(r.session_name);
  out->set_robot_id(r.robot_name);
  out->set_seq(r.seq);
  out->set_stamp_ns(r.stamp_ns);
  out->set_state(ScanStateToProto(r.status));
  wire::ToProto(odom_pose, out->mutable_odom_pose());
  wire::ToProto(r.guess, out->mutable_guess_pose());
  wire::ToProto(r.corrected, out->mutable_pose());
  v1::RegistrationQuality* quality = out->mutable_quality();
  quality->set_fitness_rmse_m(r.fitness);
  quality->set_iterations(r.iterations);
  quality->set_converged(r.status == storage::RegistrationStatus::kRegistered);
  const core::Pose correction = r.guess.Inverse() * r.corrected;
  quality->set_correction_m(correction.translation.norm());
  quality->set_correction_rad(Eigen::AngleAxisd(correction.rotation).angle());
  out->set_version(r.status == storage::RegistrationStatus::kPending ? 0 : r.version);
}

void PendingToProto(const storage::ScanRecord& scan, v1::TrajectoryPose* out) {
  out->set_session_id(scan.session_name);
  out->set_robot_id(scan.robot_name);
  out->set_seq(scan.seq);
  out->set_stamp_ns(scan.stamp_ns);
  out->set_state(v1::SCAN_STATE_RECEIVED);
  out->set_sensor_kind(static_cast<v1::SensorKind>(scan.sensor_kind));
  wire::ToProto(scan.odom_pose, out->mutable_odom_pose());
  wire::ToProto(scan.odom_pose, out->mutable_guess_pose());
  wire::ToProto(scan.odom_pose, out->mutable_pose());
  out->set_version(0);
}

void SummaryToProto(const storage::MapRecord& map, v1::MapSummary* out) {
  out->set_map_id(map.name);
  out->set_description(map.description);
  out->set_created_ns(map.created_ns);
}

void ModelToProto(const storage::ModelRecord& m, v1::ModelSource source, v1::ModelInfo* out) {
  out->set_model_id(m.model_id);
  out->set_class_name(m.class_name);
  out->mutable_size_m()->set_x(m.size_m.x());
  out->mutable_size_m()->set_y(m.size_m.y());
  out->mutable_size_m()->set_z(m.size_m.z());
  out->set_vertices(m.vertices);
  out->set_triangles(m.triangles);
  out->set_source(source);
  out->set_uploaded_ns(m.uploaded_ns);
  out->set_mesh_bytes(m.mesh_bytes);
}

void ObjectToProto(const core::ObjectInstance& o, v1::MapObject* out) {
  out->set_object_id(o.id);
  out->set_class_name(o.class_name);
  out->set_model_id(o.model_id);
  wire::ToProto(o.pose, out->mutable_pose());
  wire::ToProto(o.bbox_min, out->mutable_bbox()->mutable_min());
  wire::ToProto(o.bbox_max, out->mutable_bbox()->mutable_max());
  out->set_score(o.confidence);
  wire::ToProto(o.size, out->mutable_size());
  out->set_fitness_rmse_m(o.fitness_rmse_m);
}

v1::ScanAck RegistrationAck(const engine::RegistrationOutcome& outcome) {
  v1::ScanAck ack;
  ack.set_session_id(outcome.session);
  ack.set_seq(outcome.seq);
  ack.set_scan_id(outcome.scan_id);
  ack.set_state(outcome.registered ? v1::SCAN_STATE_REGISTERED
                : outcome.held     ? v1::SCAN_STATE_HELD
                                   : v1::SCAN_STATE_UNREGISTERED);
  wire::ToProto(outcome.pose, ack.mutable_corrected_pose());
  v1::RegistrationQuality* q = ack.mutable_quality();
  q->set_fitness_rmse_m(outcome.fitness_rmse_m);
  q->set_inlier_ratio(outcome.inlier_ratio);
  q->set_iterations(outcome.iterations);
  q->set_converged(outcome.converged);
  q->set_correction_m(outcome.correction_m);
  q->set_correction_rad(outcome.correction_rad);
  ack.set_version(outcome.version);
  ack.set_reason(outcome.reason);
  return ack;
}

}  // namespace hybridmap::service
