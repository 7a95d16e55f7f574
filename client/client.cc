#include "client/client.h"

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <cstdlib>
#include <utility>

#include "absl/strings/str_cat.h"
#include "client/grpc_status.h"
#include "client/proto_conversion.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "storage/content_hash.h"  // header-only FNV-1a, the tile hash (no storage library)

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

const char* ScanStateName(ScanState state) {
  switch (state) {
    case ScanState::kReceived:
      return "received";
    case ScanState::kRegistered:
      return "registered";
    case ScanState::kUnregistered:
      return "unregistered";
    case ScanState::kUnspecified:
      break;
  }
  return "unspecified";
}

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
  std::unique_ptr<v1::Query::Stub> query;
};

Client::Client(std::shared_ptr<grpc::Channel> channel, ClientOptions options)
    : channel_(std::move(channel)),
      options_(options),
      stubs_(new Stubs{v1::Admin::NewStub(channel_), v1::Ingest::NewStub(channel_),
                       v1::Query::NewStub(channel_)}) {}

Client::~Client() = default;

absl::StatusOr<MapSummary> Client::CreateMap(const std::string& map_id,
                                             const std::string& description,
                                             const MapSettings& settings) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::CreateMapRequest request;
  request.set_map_id(map_id);
  request.set_description(description);
  request.set_registration_method(settings.registration_method);
  request.set_tile_edge_m(settings.tile_edge_m);
  request.set_voxel_leaf_m(settings.voxel_leaf_m);
  request.set_history_keep_versions(settings.history_keep_versions);
  v1::MapSummary response;
  if (grpc::Status s = stubs_->admin->CreateMap(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return FromProto(response);
}

absl::StatusOr<CompactionResult> Client::CompactMap(const std::string& map_id,
                                                    int64_t keep_from_version, int64_t keep_last) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::CompactMapRequest request;
  request.set_map_id(map_id);
  request.set_keep_from_version(keep_from_version);
  request.set_keep_last(keep_last);
  v1::CompactMapResponse response;
  if (grpc::Status s = stubs_->admin->CompactMap(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  CompactionResult result;
  result.oldest_version = response.oldest_version();
  result.versions_deleted = response.versions_deleted();
  result.tile_rows_deleted = response.tile_rows_deleted();
  return result;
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

namespace {
ModelInfo ModelFromProto(const v1::ModelInfo& m) {
  ModelInfo out;
  out.model_id = m.model_id();
  out.class_name = m.class_name();
  out.size_m = {m.size_m().x(), m.size_m().y(), m.size_m().z()};
  out.vertices = m.vertices();
  out.triangles = m.triangles();
  out.uploaded = m.source() == v1::MODEL_SOURCE_UPLOADED;
  out.uploaded_ns = m.uploaded_ns();
  out.mesh_bytes = m.mesh_bytes();
  return out;
}
}  // namespace

absl::StatusOr<ModelInfo> Client::UploadModel(const std::string& map_id,
                                              const std::string& model_id,
                                              const std::string& class_name,
                                              const std::string& mesh_ply, bool replace) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::UploadModelRequest request;
  request.set_map_id(map_id);
  request.set_model_id(model_id);
  request.set_class_name(class_name);
  request.set_mesh_ply(mesh_ply);
  request.set_replace(replace);
  v1::ModelInfo response;
  if (grpc::Status s = stubs_->admin->UploadModel(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return ModelFromProto(response);
}

absl::StatusOr<std::vector<ModelInfo>> Client::ListModels(const std::string& map_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::ListModelsRequest request;
  request.set_map_id(map_id);
  v1::ListModelsResponse response;
  if (grpc::Status s = stubs_->admin->ListModels(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  std::vector<ModelInfo> out;
  for (const auto& m : response.models()) out.push_back(ModelFromProto(m));
  return out;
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
  info.version = response.version();
  info.oldest_version = response.oldest_version();
  info.hybrid_version = response.hybrid_version();
  info.hybrid_source_version = response.hybrid_source_version();
  info.hybrid_passes = response.hybrid_passes();
  info.models = response.models();
  info.registered = response.registered();
  info.unregistered = response.unregistered();
  info.pending = response.pending();
  info.registration_method = response.registration_method();
  info.tile_edge_m = response.tile_edge_m();
  info.voxel_leaf_m = response.voxel_leaf_m();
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

absl::StatusOr<TileList> Client::ListTiles(const TileQuery& query) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::ListTilesRequest request;
  request.set_map_id(query.map_id);
  if (query.bbox.has_value()) {
    wire::ToProto(query.bbox->min, request.mutable_bbox()->mutable_min());
    wire::ToProto(query.bbox->max, request.mutable_bbox()->mutable_max());
  }
  request.set_layer(core::LayerName(query.layer));
  request.set_lod(static_cast<uint32_t>(query.lod));
  request.set_version(query.version);
  v1::ListTilesResponse response;
  if (grpc::Status s = stubs_->query->ListTiles(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  TileList list;
  list.map_id = response.map_id();
  list.version = response.version();
  list.tile_edge_m = response.tile_edge_m();
  list.voxel_leaf_m = response.voxel_leaf_m();
  list.tiles.reserve(response.tiles_size());
  for (const v1::TileInfo& proto : response.tiles()) {
    absl::StatusOr<core::TileKey> key = FromProto(proto.key(), "tiles.key");
    if (!key.ok()) {
      return absl::UnimplementedError(
          absl::StrCat("server answered an unusable tile: ", key.status().message()));
    }
    list.tiles.push_back(TileInfo{*key, proto.written_in_version(), proto.parts(), proto.bytes(),
                                  proto.point_count(), proto.content_hash()});
  }
  return list;
}

absl::StatusOr<Tile> Client::GetTile(const std::string& map_id, const core::TileKey& key,
                                     int64_t version) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::GetTileRequest request;
  request.set_map_id(map_id);
  wire::ToProto(key, request.mutable_key());
  request.set_version(version);
  std::unique_ptr<grpc::ClientReader<v1::TilePart>> reader =
      stubs_->query->GetTile(&context, request);
  Tile tile;
  tile.key = key;
  absl::Status problem;
  uint32_t part_count = 0;
  uint64_t hash = storage::kFnv1a64Offset;
  v1::TilePart part;
  while (reader->Read(&part)) {
    if (!problem.ok()) continue;  // drain, then report
    const uint32_t index = static_cast<uint32_t>(tile.parts.size());
    if (index == 0) {
      part_count = part.part_count();
      tile.version = part.version();
      tile.written_in_version = part.written_in_version();
      tile.content_hash = part.content_hash();
    }
    if (part.part_index() != index || part.part_count() != part_count || index >= part_count ||
        part.content_hash() != tile.content_hash) {
      problem = absl::DataLossError(absl::StrCat(
          "tile ", key.ToString(), ": part ", part.part_index(), "/", part.part_count(),
          " arrived where part ", index, "/", part_count, " was expected"));
      context.TryCancel();
      continue;
    }
    hash = storage::Fnv1a64(part.data(), hash);
    tile.parts.push_back(TilePartData{part.encoding().codec(), part.encoding().codec_version(),
                                      part.encoding().point_count(),
                                      std::move(*part.mutable_data())});
  }
  const grpc::Status status = reader->Finish();
  if (!problem.ok()) return problem;
  if (!status.ok()) return FromGrpcStatus(status);
  if (tile.parts.empty() || tile.parts.size() != part_count) {
    return absl::DataLossError(absl::StrCat("tile ", key.ToString(), ": received ",
                                            tile.parts.size(), " of ", part_count, " parts"));
  }
  if (hash != tile.content_hash) {
    return absl::DataLossError(
        absl::StrCat("tile ", key.ToString(), ": parts do not match the content hash"));
  }
  return tile;
}

absl::StatusOr<Trajectory> Client::GetTrajectory(const TrajectoryQuery& query) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::GetTrajectoryRequest request;
  request.set_map_id(query.map_id);
  request.set_session_id(query.session_id);
  request.set_robot_id(query.robot_id);
  request.set_version(query.version);
  v1::Trajectory response;
  if (grpc::Status s = stubs_->query->GetTrajectory(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  Trajectory trajectory;
  trajectory.map_id = response.map_id();
  trajectory.version = response.version();
  trajectory.poses.reserve(response.poses_size());
  for (const v1::TrajectoryPose& p : response.poses()) {
    TrajectoryPose pose;
    pose.session_id = p.session_id();
    pose.robot_id = p.robot_id();
    pose.seq = p.seq();
    pose.stamp_ns = p.stamp_ns();
    pose.state = FromProto(p.state());
    pose.odom_pose = FromProto(p.odom_pose());
    pose.pose = FromProto(p.pose());
    pose.quality = FromProto(p.quality());
    pose.version = p.version();
    trajectory.poses.push_back(std::move(pose));
  }
  return trajectory;
}

}  // namespace hybridmap::client
