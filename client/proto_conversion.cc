#include "client/proto_conversion.h"

namespace hybridmap::client {

ScanState FromProto(v1::ScanState state) {
  switch (state) {
    case v1::SCAN_STATE_RECEIVED:
      return ScanState::kReceived;
    case v1::SCAN_STATE_REGISTERED:
      return ScanState::kRegistered;
    case v1::SCAN_STATE_UNREGISTERED:
      return ScanState::kUnregistered;
    case v1::SCAN_STATE_HELD:
      return ScanState::kHeld;
    default:
      break;
  }
  return ScanState::kUnspecified;
}

namespace {

struct SensorKindPair {
  SensorKind kind;
  v1::SensorKind proto;
};
constexpr SensorKindPair kSensorKinds[] = {
    {SensorKind::kLidar2dRotating, v1::SENSOR_KIND_LIDAR_2D_ROTATING},
    {SensorKind::kTofCamera, v1::SENSOR_KIND_TOF_CAMERA},
    {SensorKind::kLidar3d, v1::SENSOR_KIND_LIDAR_3D},
    {SensorKind::kDepthCamera, v1::SENSOR_KIND_DEPTH_CAMERA},
    {SensorKind::kLidar2dPlanar, v1::SENSOR_KIND_LIDAR_2D_PLANAR}};

}  // namespace

SensorKind FromProto(v1::SensorKind kind) {
  for (const SensorKindPair& pair : kSensorKinds) {
    if (pair.proto == kind) return pair.kind;
  }
  return SensorKind::kUnspecified;
}

v1::SensorKind ToProto(SensorKind kind) {
  for (const SensorKindPair& pair : kSensorKinds) {
    if (pair.kind == kind) return pair.proto;
  }
  return v1::SENSOR_KIND_UNSPECIFIED;
}

RegistrationQuality FromProto(const v1::RegistrationQuality& proto) {
  RegistrationQuality quality;
  quality.fitness_rmse_m = proto.fitness_rmse_m();
  quality.inlier_ratio = proto.inlier_ratio();
  quality.iterations = proto.iterations();
  quality.converged = proto.converged();
  quality.correction_m = proto.correction_m();
  quality.correction_rad = proto.correction_rad();
  return quality;
}

}  // namespace hybridmap::client
