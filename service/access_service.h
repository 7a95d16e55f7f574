// hybridmap.v1.Access: tokens and the audit trail, for admins. See
// proto/hybridmap/v1/access.proto; the rules themselves are in access_policy.h.
#ifndef HYBRIDMAP_SERVICE_ACCESS_SERVICE_H_
#define HYBRIDMAP_SERVICE_ACCESS_SERVICE_H_

#include "hybridmap/v1/access.grpc.pb.h"
#include "service/access_control.h"

namespace hybridmap::service {

class AccessService final : public v1::Access::Service {
 public:
  // `access` (not owned) checks every call and holds the store of tokens and audit rows.
  explicit AccessService(const AccessControl* access) : access_(*access) {}

  grpc::Status CreateToken(grpc::ServerContext* context, const v1::CreateTokenRequest* request,
                           v1::CreateTokenResponse* response) override;
  grpc::Status ListTokens(grpc::ServerContext* context, const v1::ListTokensRequest* request,
                          v1::ListTokensResponse* response) override;
  grpc::Status RevokeToken(grpc::ServerContext* context, const v1::RevokeTokenRequest* request,
                           v1::TokenInfo* response) override;
  grpc::Status ListAudit(grpc::ServerContext* context, const v1::ListAuditRequest* request,
                         v1::ListAuditResponse* response) override;

 private:
  const AccessControl& access_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_ACCESS_SERVICE_H_
