#include "service/reflection_gate.h"

#include <cstring>
#include <optional>

#include "service/status.h"

namespace hybridmap::service {
namespace {

using grpc::experimental::InterceptionHookPoints;

class ReflectionGate final : public grpc::experimental::Interceptor {
 public:
  ReflectionGate(const AccessControl* access, grpc::experimental::ServerRpcInfo* info)
      : access_(*access), info_(info) {}

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      // Metadata has arrived: the token is known before the handler sees any request.
      absl::StatusOr<Principal> principal =
          access_.Admit(*info_->server_context(), info_->method());
      if (!principal.ok()) refused_ = ToGrpcStatus(principal.status());
    }
    if (refused_.has_value()) {
      if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_MESSAGE)) {
        grpc::ByteBuffer* message = methods->GetSerializedSendMessage();
        if (message != nullptr) message->Clear();
      }
      if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
        methods->ModifySendStatus(*refused_);
      }
    }
    methods->Proceed();
  }

 private:
  const AccessControl& access_;
  grpc::experimental::ServerRpcInfo* const info_;
  std::optional<grpc::Status> refused_;
};

}  // namespace

grpc::experimental::Interceptor* ReflectionGateFactory::CreateServerInterceptor(
    grpc::experimental::ServerRpcInfo* info) {
  if (!access_.enabled() || std::strcmp(info->method(), kReflectionMethod) != 0) return nullptr;
  return new ReflectionGate(&access_, info);
}

}  // namespace hybridmap::service
