// A callback handler's answer when the call is refused before any work: the status, nothing else.
#ifndef HYBRIDMAP_SERVICE_REFUSED_REACTOR_H_
#define HYBRIDMAP_SERVICE_REFUSED_REACTOR_H_

#include <grpcpp/support/server_callback.h>

#include "absl/status/status.h"
#include "service/status.h"

namespace hybridmap::service {

template <typename Response>
class RefusedReactor final : public grpc::ServerWriteReactor<Response> {
 public:
  explicit RefusedReactor(const absl::Status& status) { this->Finish(ToGrpcStatus(status)); }
  void OnDone() override { delete this; }
};

// A reactor that ends the call with `status` (not OK) at once; it deletes itself when done.
template <typename Response>
grpc::ServerWriteReactor<Response>* Refused(const absl::Status& status) {
  return new RefusedReactor<Response>(status);
}

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_REFUSED_REACTOR_H_
