// absl::Status → grpc::Status, the one place where the service translates errors.
#ifndef HYBRIDMAP_SERVICE_STATUS_H_
#define HYBRIDMAP_SERVICE_STATUS_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"

namespace hybridmap::service {

grpc::Status ToGrpcStatus(const absl::Status& status);
// The other way, for a handler's body answered through an absl::Status seam (same codes).
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_STATUS_H_
