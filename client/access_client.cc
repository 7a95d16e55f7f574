#include "client/access_client.h"

#include <grpcpp/channel.h>

#include <algorithm>
#include <utility>

#include "client/grpc_status.h"
#include "hybridmap/v1/access.grpc.pb.h"
#include "hybridmap/v1/admin.grpc.pb.h"

namespace hybridmap::client {
namespace {

constexpr std::chrono::milliseconds kBackupDeadline{600'000};

TokenInfo FromProto(const v1::TokenInfo& t) {
  TokenInfo out;
  out.token_id = t.token_id();
  out.role = t.role();
  out.robot_id = t.robot_id();
  out.maps.assign(t.maps().begin(), t.maps().end());
  out.created_by = t.created_by();
  out.created_ns = t.created_ns();
  out.expires_ns = t.expires_ns();
  out.revoked_ns = t.revoked_ns();
  out.last_used_ns = t.last_used_ns();
  return out;
}

SessionSummary FromProto(const v1::SessionSummary& s) {
  SessionSummary out;
  out.map_id = s.map_id();
  out.session_id = s.session_id();
  out.robot_id = s.robot_id();
  out.open = s.open();
  out.scans = s.scans();
  out.registered = s.registered();
  out.unregistered = s.unregistered();
  out.pending = s.pending();
  out.last_seq = s.last_seq();
  out.first_stamp_ns = s.first_stamp_ns();
  out.last_stamp_ns = s.last_stamp_ns();
  return out;
}

}  // namespace

struct AccessClient::Stub {
  std::unique_ptr<v1::Access::Stub> access;
  std::unique_ptr<v1::Admin::Stub> admin;
};

AccessClient::AccessClient(std::shared_ptr<grpc::Channel> channel, ClientOptions options)
    : options_(options),
      stub_(new Stub{v1::Access::NewStub(channel), v1::Admin::NewStub(channel)}) {}

AccessClient::~AccessClient() = default;

absl::StatusOr<NewToken> AccessClient::CreateToken(const TokenRequest& request) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::CreateTokenRequest wire;
  wire.set_role(request.role);
  wire.set_robot_id(request.robot_id);
  for (const std::string& map : request.maps) wire.add_maps(map);
  wire.set_expires_in_s(request.expires_in_s);
  v1::CreateTokenResponse response;
  if (grpc::Status s = stub_->access->CreateToken(&context, wire, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return NewToken{FromProto(response.info()), response.token()};
}

absl::StatusOr<std::vector<TokenInfo>> AccessClient::ListTokens() {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::ListTokensResponse response;
  if (grpc::Status s = stub_->access->ListTokens(&context, v1::ListTokensRequest(), &response);
      !s.ok()) {
    return FromGrpcStatus(s);
  }
  std::vector<TokenInfo> out;
  for (const v1::TokenInfo& t : response.tokens()) out.push_back(FromProto(t));
  return out;
}

absl::StatusOr<TokenInfo> AccessClient::RevokeToken(const std::string& token_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::RevokeTokenRequest request;
  request.set_token_id(token_id);
  v1::TokenInfo response;
  if (grpc::Status s = stub_->access->RevokeToken(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return FromProto(response);
}

absl::StatusOr<std::vector<AuditEntry>> AccessClient::ListAudit(int64_t since_ns,
                                                                uint32_t max_rows) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::ListAuditRequest request;
  request.set_since_ns(since_ns);
  request.set_max_rows(max_rows);
  v1::ListAuditResponse response;
  if (grpc::Status s = stub_->access->ListAudit(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  std::vector<AuditEntry> out;
  for (const v1::AuditEntry& e : response.entries()) {
    out.push_back(
        {e.at_ns(), e.principal(), e.method(), e.target(), e.peer(), e.code(), e.message()});
  }
  return out;
}

absl::StatusOr<BackupInfo> AccessClient::Backup(const std::string& name) {
  grpc::ClientContext context;
  // A copy of a large database takes longer than an ordinary call.
  SetDeadline(context, std::max(options_.deadline, kBackupDeadline));
  v1::BackupRequest request;
  request.set_name(name);
  v1::BackupResponse response;
  if (grpc::Status s = stub_->admin->Backup(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return BackupInfo{response.path(), response.bytes(), response.duration_ms()};
}

absl::StatusOr<IntegrityReport> AccessClient::CheckIntegrity() {
  grpc::ClientContext context;
  // It reads the whole database: as long as a backup may take.
  SetDeadline(context, std::max(options_.deadline, kBackupDeadline));
  v1::CheckIntegrityResponse response;
  if (grpc::Status s =
          stub_->admin->CheckIntegrity(&context, v1::CheckIntegrityRequest(), &response);
      !s.ok()) {
    return FromGrpcStatus(s);
  }
  return IntegrityReport{response.ok(),
                         {response.problems().begin(), response.problems().end()},
                         response.duration_ms()};
}

absl::StatusOr<MapDeletion> AccessClient::DeleteMap(const std::string& map_id, bool force) {
  grpc::ClientContext context;
  // A large map's rows take longer to delete than an ordinary call.
  SetDeadline(context, std::max(options_.deadline, kBackupDeadline));
  v1::DeleteMapRequest request;
  request.set_map_id(map_id);
  request.set_force(force);
  v1::DeleteMapResponse r;
  if (grpc::Status s = stub_->admin->DeleteMap(&context, request, &r); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return MapDeletion{r.sessions(), r.scans(),        r.versions(),     r.tile_rows(),
                     r.models(),   r.open_streams(), r.pending_scans()};
}

absl::StatusOr<std::vector<SessionSummary>> AccessClient::ListSessions(const std::string& map_id,
                                                                       uint32_t page_sessions) {
  std::vector<SessionSummary> out;
  v1::ListSessionsRequest request;
  request.set_map_id(map_id);
  request.set_max_sessions(page_sessions);
  do {
    grpc::ClientContext context;
    SetDeadline(context, options_.deadline);
    v1::ListSessionsResponse response;
    if (grpc::Status s = stub_->admin->ListSessions(&context, request, &response); !s.ok()) {
      return FromGrpcStatus(s);
    }
    for (const v1::SessionSummary& s : response.sessions()) out.push_back(FromProto(s));
    request.set_page_token(response.next_page_token());
  } while (!request.page_token().empty());
  return out;
}

}  // namespace hybridmap::client
