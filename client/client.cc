#include "client/client.h"

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <cstdlib>

#include "client/grpc_status.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "hybridmap/v1/ingest.grpc.pb.h"

namespace hybridmap::client {
namespace {

MapSummary FromProto(const v1::MapSummary& proto) {
  return MapSummary{proto.map_id(), proto.description(), proto.created_ns()};
}

SessionInfo FromProto(const v1::SessionInfo& proto) {
  return SessionInfo{proto.session_id(), proto.robot_id(),       proto.scan_count(),
                     proto.last_seq(),   proto.first_stamp_ns(), proto.last_stamp_ns()};
}

}  // namespace

std::string DefaultServerAddress() {
  const char* env = std::getenv(kServerAddressEnvVar);
  return env != nullptr && env[0] != '\0' ? std::string(env) : std::string(kDefaultServerAddress);
}

std::shared_ptr<grpc::Channel> CreateChannel(const std::string& address) {
  return grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
}

struct Client::Stubs {
  std::unique_ptr<v1::Admin::Stub> admin;
  std::unique_ptr<v1::Ingest::Stub> ingest;
};

Client::Client(std::shared_ptr<grpc::Channel> channel, ClientOptions options)
    : channel_(std::move(channel)),
      options_(options),
      stubs_(new Stubs{v1::Admin::NewStub(channel_), v1::Ingest::NewStub(channel_)}) {}

Client::~Client() = default;

absl::StatusOr<MapSummary> Client::CreateMap(const std::string& map_id,
                                             const std::string& description) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::CreateMapRequest request;
  request.set_map_id(map_id);
  request.set_description(description);
  v1::MapSummary response;
  if (grpc::Status s = stubs_->admin->CreateMap(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return FromProto(response);
}

absl::StatusOr<std::vector<MapSummary>> Client::ListMaps() {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::ListMapsResponse response;
  if (grpc::Status s = stubs_->admin->ListMaps(&context, v1::ListMapsRequest(), &response);
      !s.ok()) {
    return FromGrpcStatus(s);
  }
  std::vector<MapSummary> maps;
  for (const auto& map : response.maps()) maps.push_back(FromProto(map));
  return maps;
}

absl::StatusOr<MapInfo> Client::GetMapInfo(const std::string& map_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::GetMapInfoRequest request;
  request.set_map_id(map_id);
  v1::MapInfo response;
  if (grpc::Status s = stubs_->admin->GetMapInfo(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  MapInfo info;
  info.summary = FromProto(response.summary());
  info.scans = response.scans();
  info.robots = response.robots();
  info.sessions = response.sessions();
  info.bytes = response.bytes();
  info.points = response.points();
  info.robot_ids.assign(response.robot_ids().begin(), response.robot_ids().end());
  for (const auto& session : response.session_infos()) {
    info.session_infos.push_back(FromProto(session));
  }
  return info;
}

absl::StatusOr<SessionState> Client::GetSessionState(const std::string& map_id,
                                                     const std::string& session_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  context.set_wait_for_ready(true);  // a server that is (re)starting answers within the deadline
  v1::GetSessionStateRequest request;
  request.set_map_id(map_id);
  request.set_session_id(session_id);
  v1::SessionState response;
  if (grpc::Status s = stubs_->ingest->GetSessionState(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return SessionState{response.exists(), response.robot_id(), response.last_seq(),
                      response.scan_count()};
}

}  // namespace hybridmap::client
