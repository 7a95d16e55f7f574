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
    default:
      break;
  }
  return ScanState::kUnspecified;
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
