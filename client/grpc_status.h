// gRPC ↔ absl status translation, the one place the client library converts them.
#ifndef HYBRIDMAP_CLIENT_GRPC_STATUS_H_
#define HYBRIDMAP_CLIENT_GRPC_STATUS_H_

#include <grpcpp/client_context.h>
#include <grpcpp/support/status.h>

#include <chrono>

#include "absl/status/status.h"

namespace hybridmap::client {

// Same code (gRPC and absl share the numbering), the server's message.
inline absl::Status FromGrpcStatus(const grpc::Status& status) {
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

inline void SetDeadline(grpc::ClientContext& context, std::chrono::milliseconds deadline) {
  context.set_deadline(std::chrono::system_clock::now() + deadline);
}

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_GRPC_STATUS_H_
