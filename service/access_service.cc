#include "service/access_service.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <string>

#include "absl/strings/str_cat.h"
#include "engine/names.h"
#include "service/access_token.h"
#include "service/status.h"

namespace hybridmap::service {
namespace {

constexpr char kCreateToken[] = "/hybridmap.v1.Access/CreateToken";
constexpr char kListTokens[] = "/hybridmap.v1.Access/ListTokens";
constexpr char kRevokeToken[] = "/hybridmap.v1.Access/RevokeToken";
constexpr char kListAudit[] = "/hybridmap.v1.Access/ListAudit";
constexpr uint32_t kDefaultAuditRows = 1000;
constexpr uint32_t kMaxAuditRows = 10'000;
// Ten years: a longer lifetime is a mistake, not a policy.
constexpr int64_t kMaxExpiresInS = 10LL * 366 * 24 * 3600;

// The request's scope, checked against its role. INVALID_ARGUMENT naming the field.
absl::Status CheckScopeFields(const v1::CreateTokenRequest& request, Role role) {
  if (request.expires_in_s() < 0 || request.expires_in_s() > kMaxExpiresInS) {
    return absl::InvalidArgumentError(absl::StrCat(
        "expires_in_s ", request.expires_in_s(), " is outside 0..", kMaxExpiresInS, " (0: never)"));
  }
  for (int i = 0; i < request.maps_size(); ++i) {
    if (absl::Status s = engine::ValidateName(request.maps(i), absl::StrCat("maps[", i, "]"));
        !s.ok()) {
      return s;
    }
  }
  if (role == Role::kRobot) {
    if (absl::Status s = engine::ValidateName(request.robot_id(), "robot_id"); !s.ok()) return s;
    if (request.maps().empty()) {
      return absl::InvalidArgumentError("a robot token needs its maps (maps is empty)");
    }
    return absl::OkStatus();
  }
  if (!request.robot_id().empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("robot_id is only for robot tokens, not ", RoleName(role)));
  }
  if (role == Role::kAdmin && !request.maps().empty()) {
    return absl::InvalidArgumentError("an admin token covers every map; maps must be empty");
  }
  return absl::OkStatus();
}

void InfoToProto(const storage::AccessTokenRecord& t, v1::TokenInfo* out) {
  out->set_token_id(t.token_id);
  out->set_role(t.role);
  out->set_robot_id(t.robot_id);
  for (const std::string& map : t.maps) out->add_maps(map);
  out->set_created_by(t.created_by);
  out->set_created_ns(t.created_ns);
  out->set_expires_ns(t.expires_ns);
  out->set_revoked_ns(t.revoked_ns);
  out->set_last_used_ns(t.last_used_ns);
}

absl::Status NeedsStore(const AccessControl& access) {
  if (access.store() != nullptr) return absl::OkStatus();
  return absl::FailedPreconditionError(
      "authentication is off on this server (no admin token configured): tokens would not be "
      "checked; start hybridmapd with --admin-token-file FILE or $HYBRIDMAP_ADMIN_TOKEN");
}

// The token CreateToken makes from `request` (checked) for `principal`.
absl::StatusOr<storage::AccessTokenRecord> NewRecord(const v1::CreateTokenRequest& request,
                                                     const Principal& principal, NewToken* made) {
  absl::StatusOr<Role> role = ParseRole(request.role());
  if (!role.ok()) return role.status();
  if (absl::Status s = CheckScopeFields(request, *role); !s.ok()) return s;
  absl::StatusOr<NewToken> token = MakeToken();
  if (!token.ok()) return token.status();
  *made = *token;
  storage::AccessTokenRecord record;
  record.token_id = token->token_id;
  record.secret_sha256 = token->secret_sha256;
  record.role = std::string(RoleName(*role));
  record.robot_id = request.robot_id();
  record.maps.assign(request.maps().begin(), request.maps().end());
  record.created_by = principal.token_id;
  record.created_ns = WallClockNs();
  if (request.expires_in_s() > 0) {
    record.expires_ns = record.created_ns + request.expires_in_s() * 1'000'000'000LL;
  }
  return record;
}

}  // namespace

grpc::Status AccessService::CreateToken(grpc::ServerContext* context,
                                        const v1::CreateTokenRequest* request,
                                        v1::CreateTokenResponse* response) {
  absl::StatusOr<Principal> principal = access_.Check(*context, kCreateToken);
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  const std::string target = absl::StrCat(request->role(), ":", request->robot_id());
  if (absl::Status s = NeedsStore(access_); !s.ok()) return ToGrpcStatus(s);  // nothing audited
  absl::StatusOr<int64_t> row = access_.BeginAction(*context, *principal, kCreateToken, target);
  if (!row.ok()) return ToGrpcStatus(row.status());
  NewToken made;
  absl::StatusOr<storage::AccessTokenRecord> record = NewRecord(*request, *principal, &made);
  absl::Status stored = record.ok() ? access_.store()->CreateAccessToken(*record) : record.status();
  if (!stored.ok()) {
    return access_.FinishAction(*row, target, ToGrpcStatus(stored));
  }
  spdlog::info("token {} ({}) made by {}", record->token_id, record->role, principal->token_id);
  InfoToProto(*record, response->mutable_info());
  response->set_token(made.token);
  return access_.FinishAction(*row, record->token_id, grpc::Status::OK);
}

grpc::Status AccessService::ListTokens(grpc::ServerContext* context,
                                       const v1::ListTokensRequest* /*request*/,
                                       v1::ListTokensResponse* response) {
  absl::StatusOr<Principal> principal = access_.Check(*context, kListTokens);
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  if (absl::Status s = NeedsStore(access_); !s.ok()) return ToGrpcStatus(s);
  absl::StatusOr<std::vector<storage::AccessTokenRecord>> tokens =
      access_.store()->ListAccessTokens();
  if (!tokens.ok()) return ToGrpcStatus(tokens.status());
  for (const storage::AccessTokenRecord& t : *tokens) InfoToProto(t, response->add_tokens());
  return grpc::Status::OK;
}

grpc::Status AccessService::RevokeToken(grpc::ServerContext* context,
                                        const v1::RevokeTokenRequest* request,
                                        v1::TokenInfo* response) {
  absl::StatusOr<Principal> principal = access_.Check(*context, kRevokeToken);
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  const std::string& id = request->token_id();
  if (absl::Status s = NeedsStore(access_); !s.ok()) return ToGrpcStatus(s);  // nothing audited
  absl::StatusOr<int64_t> row = access_.BeginAction(*context, *principal, kRevokeToken, id);
  if (!row.ok()) return ToGrpcStatus(row.status());
  absl::Status revoked = access_.store()->RevokeAccessToken(id, WallClockNs());
  access_.Forget(id);  // its next call reads the revocation
  absl::StatusOr<storage::AccessTokenRecord> after =
      revoked.ok() ? access_.store()->GetAccessToken(id) : revoked;
  if (!after.ok()) {
    return access_.FinishAction(*row, id, ToGrpcStatus(after.status()));
  }
  spdlog::info("token {} revoked by {}", id, principal->token_id);
  InfoToProto(*after, response);
  return access_.FinishAction(*row, id, grpc::Status::OK);
}

grpc::Status AccessService::ListAudit(grpc::ServerContext* context,
                                      const v1::ListAuditRequest* request,
                                      v1::ListAuditResponse* response) {
  absl::StatusOr<Principal> principal = access_.Check(*context, kListAudit);
  if (!principal.ok()) return ToGrpcStatus(principal.status());
  if (absl::Status s = NeedsStore(access_); !s.ok()) return ToGrpcStatus(s);
  const uint32_t rows = request->max_rows() == 0 ? kDefaultAuditRows : request->max_rows();
  if (rows > kMaxAuditRows) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("max_rows ", rows, " is over ", kMaxAuditRows, "; use since_ns to page")));
  }
  absl::StatusOr<std::vector<storage::AuditRecord>> audit =
      access_.store()->ListAudit(request->since_ns(), rows);
  if (!audit.ok()) return ToGrpcStatus(audit.status());
  for (const storage::AuditRecord& r : *audit) {
    v1::AuditEntry* e = response->add_entries();
    e->set_at_ns(r.at_ns);
    e->set_principal(r.principal);
    e->set_method(r.method);
    e->set_target(r.target);
    e->set_peer(r.peer);
    e->set_code(r.code);
    e->set_message(r.message);
  }
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
