// Server reflection is gRPC's own service, so its handler cannot call AccessControl; this server
// interceptor gates it instead. A reflection call without a valid token gets no answer content
// (every message it would send is emptied) and ends UNAUTHENTICATED. Other methods pass untouched:
// their handlers check themselves (access_control.h) and health checking is open.
#ifndef HYBRIDMAP_SERVICE_REFLECTION_GATE_H_
#define HYBRIDMAP_SERVICE_REFLECTION_GATE_H_

#include <grpcpp/support/server_interceptor.h>

#include "service/access_control.h"

namespace hybridmap::service {

inline constexpr char kReflectionMethod[] =
    "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo";

class ReflectionGateFactory final : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  // `access` is not owned and outlives the server.
  explicit ReflectionGateFactory(const AccessControl* access) : access_(*access) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override;

 private:
  const AccessControl& access_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_REFLECTION_GATE_H_
