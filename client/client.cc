#include "client/client.h"

#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <chrono>
#include <cstdlib>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/connection.h"
#include "client/grpc_status.h"
#include "client/proto_conversion.h"
#include "client/scan_message.h"
#include "core/content_hash.h"
#include "hybridmap/v1/admin.grpc.pb.h"
#include "hybridmap/v1/ingest.grpc.pb.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "proto/wire.h"

namespace hybridmap::client {
namespace {

MapSummary FromProto(const v1::MapSummary& proto) {
  return MapSummary{proto.map_id(), proto.description(), proto.created_ns()};
}

SessionInfo FromProto(const v1::SessionInfo& proto) {
  return SessionInfo{proto.session_id(), proto.robot_id(),       proto.scan_count(),
                     proto.last_seq(),   proto.first_stamp_ns(), proto.last_stamp_ns()};
}

void BoxToProto(const BoundingBox& box, v1::BoundingBox* out) {
  wire::ToProto(box.min, out->mutable_min());
  wire::ToProto(box.max, out->mutable_max());
}

// Collects streamed tile parts into complete tiles, checking order, counts and content hashes.
class PartCollector {
 public:
  // False once a part is out of place (the caller cancels; Finish reports it).
  bool Add(v1::TilePart& part) {
    if (!problem_.ok()) return false;
    absl::StatusOr<core::TileKey> key = wire::FromProto(part.key(), "part.key");
    if (!key.ok()) {
      problem_ = absl::DataLossError(key.status().message());
      return false;
    }
    if (tiles_.empty() || next_ == expected_) {
      if (!CloseLast()) return false;
      if (part.part_index() != 0 || part.part_count() == 0) return Fail(*key, part, 0);
      Tile tile;
      tile.key = *key;
      tile.version = part.version();
      tile.written_in_version = part.written_in_version();
      tile.content_hash = part.content_hash();
      expected_ = part.part_count();
      tile.parts.reserve(expected_);
      tiles_.push_back(std::move(tile));
      next_ = 0;
      hash_ = core::kFnv1a64Offset;
    }
    Tile& tile = tiles_.back();
    if (*key != tile.key || part.part_index() != next_ || part.part_count() != expected_ ||
        part.content_hash() != tile.content_hash) {
      return Fail(*key, part, next_);
    }
    hash_ = core::Fnv1a64(part.data(), hash_);
    tile.parts.push_back(TilePartData{part.encoding().codec(), part.encoding().codec_version(),
                                      part.encoding().point_count(),
                                      std::move(*part.mutable_data())});
    ++next_;
    return true;
  }
  // The tiles, or the first problem, or the call's status.
  absl::StatusOr<std::vector<Tile>> Finish(const grpc::Status& status) {
    if (!problem_.ok()) return problem_;
    if (!status.ok()) return FromGrpcStatus(status);
    if (!tiles_.empty() && next_ != expected_) {
      return absl::DataLossError(absl::StrCat("tile ", tiles_.back().key.ToString(), ": received ",
                                              next_, " of ", expected_, " parts"));
    }
    if (!CloseLast()) return problem_;
    return std::move(tiles_);
  }

 private:
  bool CloseLast() {
    if (tiles_.empty() || closed_ == tiles_.size()) return true;
    closed_ = tiles_.size();
    if (hash_ != tiles_.back().content_hash) {
      problem_ = absl::DataLossError(absl::StrCat("tile ", tiles_.back().key.ToString(),
                                                  ": parts do not match the content hash"));
      return false;
    }
    return true;
  }
  bool Fail(const core::TileKey& key, const v1::TilePart& part, size_t expected) {
    problem_ = absl::DataLossError(absl::StrCat("tile ", key.ToString(), ": part ",
                                                part.part_index(), "/", part.part_count(),
                                                " arrived where part ", expected, " was expected"));
    return false;
  }

  std::vector<Tile> tiles_;
  size_t next_ = 0;      // next part index of the last tile
  size_t expected_ = 0;  // part count of the last tile
  size_t closed_ = 0;    // tiles whose hash was checked
  uint64_t hash_ = core::kFnv1a64Offset;
  absl::Status problem_;
};

// The pages of a streamed answer as one message: MergeFrom concatenates their repeated fields
// (the others are the same on every page).
template <typename Response>
bool MergePage(const Response& page, Response* whole) {
  whole->MergeFrom(page);
  return true;
}
// A grid's pieces: their cells appended in order (false when a piece is not the next one).
bool MergePage(const v1::OccupancyGrid& piece, v1::OccupancyGrid* whole) {
  if (piece.cells_offset() != whole->cells().size()) return false;
  std::string cells = std::move(*whole->mutable_cells());
  cells.append(piece.cells());
  *whole = piece;
  whole->set_cells(std::move(cells));
  whole->set_cells_offset(0);
  return true;
}

// A big answer through its streamed form (query.proto, "Message size"), the pages merged into
// *whole, under one deadline. A server before the streamed form (UNIMPLEMENTED, nothing sent)
// is asked the unary RPC instead: what fits one message still works against it.
template <typename Request, typename Response>
grpc::Status ReadWhole(
    std::chrono::milliseconds deadline, v1::Query::Stub& stub,
    std::unique_ptr<grpc::ClientReader<Response>> (v1::Query::Stub::*stream)(grpc::ClientContext*,
                                                                             const Request&),
    grpc::Status (v1::Query::Stub::*unary)(grpc::ClientContext*, const Request&, Response*),
    const Request& request, Response* whole) {
  {
    grpc::ClientContext context;
    SetDeadline(context, deadline);
    std::unique_ptr<grpc::ClientReader<Response>> reader = (stub.*stream)(&context, request);
    Response page;
    size_t pages = 0;
    bool in_order = true;
    while (reader->Read(&page)) {
      ++pages;
      if (in_order && !MergePage(page, whole)) {
        in_order = false;
        context.TryCancel();
      }
    }
    const grpc::Status status = reader->Finish();
    if (!in_order) {
      return grpc::Status(grpc::StatusCode::DATA_LOSS,
                          "a streamed answer's pages are out of order");
    }
    if (status.error_code() != grpc::StatusCode::UNIMPLEMENTED || pages > 0) return status;
  }
  whole->Clear();
  grpc::ClientContext context;
  SetDeadline(context, deadline);
  return (stub.*unary)(&context, request, whole);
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
    case ScanState::kHeld:
      return "held";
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
  absl::StatusOr<std::shared_ptr<grpc::Channel>> channel =
      CreateChannel(address, ConnectionOptionsFromEnvironment());
  if (channel.ok()) return *channel;
  // Unreadable TLS files: fail closed, never plaintext. Without credentials gRPC makes a "lame"
  // channel: every call fails INVALID_ARGUMENT ("Invalid credentials").
  return grpc::CreateChannel(address, nullptr);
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

absl::StatusOr<int64_t> Client::RebuildHybrid(const std::string& map_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::RebuildHybridRequest request;
  request.set_map_id(map_id);
  v1::RebuildHybridResponse response;
  if (grpc::Status s = stubs_->admin->RebuildHybrid(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  return response.version();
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

absl::StatusOr<ModelMesh> Client::GetModel(const std::string& map_id, const std::string& model_id) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::GetModelRequest request;
  request.set_map_id(map_id);
  request.set_model_id(model_id);
  v1::Model response;
  if (grpc::Status s = stubs_->query->GetModel(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  ModelMesh out;
  out.model_id = response.model_id();
  out.class_name = response.class_name();
  out.mesh_format = response.mesh_format();
  out.mesh = std::move(*response.mutable_mesh());
  out.size_m = {response.size().x(), response.size().y(), response.size().z()};
  out.uploaded = response.uploaded();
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
  info.hybrid_rebuild_pending = response.hybrid_rebuild_pending();
  info.models = response.models();
  info.registered = response.registered();
  info.unregistered = response.unregistered();
  info.pending = response.pending();
  info.registration_method = response.registration_method();
  info.tile_edge_m = response.tile_edge_m();
  info.voxel_leaf_m = response.voxel_leaf_m();
  for (const v1::VersionInfo& v : response.versions()) {
    info.versions.push_back(
        VersionInfo{v.version(), v.cause(), v.created_ns(), v.tiles_put(), v.tiles_removed()});
  }
  info.versions_omitted = response.versions_omitted();
  for (const v1::LayerInfo& l : response.layers()) {
    info.layers.push_back(LayerInfo{l.layer(), l.lod(), l.tiles(), l.bytes(), l.points()});
  }
  if (response.has_bounds_min() && response.has_bounds_max()) {
    info.bounds_min = FromProto(response.bounds_min());
    info.bounds_max = FromProto(response.bounds_max());
  }
  info.tiles = response.tiles();
  info.tile_bytes = response.tile_bytes();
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
  SessionState state{response.exists(),     response.robot_id(),    response.last_seq(),
                     response.scan_count(), response.fingerprint(), response.first_missing_seq()};
  // A server older than first_missing_seq sends 0: it only knows the last seq.
  if (state.first_missing_seq == 0) state.first_missing_seq = state.last_seq + 1;
  return state;
}

absl::StatusOr<TileList> Client::ListTiles(const TileQuery& query) {
  v1::ListTilesRequest request;
  request.set_map_id(query.map_id);
  if (query.bbox.has_value()) BoxToProto(*query.bbox, request.mutable_bbox());
  request.set_layer(core::LayerName(query.layer));
  request.set_lod(static_cast<uint32_t>(query.lod));
  request.set_version(query.version);
  v1::ListTilesResponse response;
  if (grpc::Status s =
          ReadWhole(options_.deadline, *stubs_->query, &v1::Query::Stub::ListTilesStream,
                    &v1::Query::Stub::ListTiles, request, &response);
      !s.ok()) {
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
  absl::StatusOr<std::vector<Tile>> tiles = GetTiles(map_id, {key}, version);
  if (!tiles.ok()) return tiles.status();
  return std::move(tiles->front());
}

absl::StatusOr<std::vector<Tile>> Client::GetTiles(const std::string& map_id,
                                                   const std::vector<core::TileKey>& keys,
                                                   int64_t version) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::GetTilesRequest request;
  request.set_map_id(map_id);
  for (const core::TileKey& key : keys) wire::ToProto(key, request.add_keys());
  request.set_version(version);
  std::unique_ptr<grpc::ClientReader<v1::TilePart>> reader =
      stubs_->query->GetTiles(&context, request);
  PartCollector collector;
  v1::TilePart part;
  while (reader->Read(&part)) {
    if (!collector.Add(part)) context.TryCancel();
  }
  absl::StatusOr<std::vector<Tile>> tiles = collector.Finish(reader->Finish());
  if (!tiles.ok()) return tiles.status();
  if (tiles->size() != keys.size()) {
    return absl::DataLossError(
        absl::StrCat("asked for ", keys.size(), " tiles, received ", tiles->size()));
  }
  for (size_t i = 0; i < keys.size(); ++i) {
    if ((*tiles)[i].key != keys[i]) {
      return absl::DataLossError(absl::StrCat("tile ", i, " is ", (*tiles)[i].key.ToString(),
                                              ", expected ", keys[i].ToString()));
    }
  }
  return tiles;
}

absl::StatusOr<RegionUpdate> Client::QueryRegion(const RegionQuery& query) {
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::QueryRegionRequest request;
  request.set_map_id(query.map_id);
  if (query.bbox.has_value()) BoxToProto(*query.bbox, request.mutable_bbox());
  for (const core::Layer layer : query.layers) request.add_layers(core::LayerName(layer));
  request.set_lod(static_cast<uint32_t>(query.lod));
  request.set_version(query.version);
  request.set_split_summary(true);  // a summary over 4 MiB comes in several messages
  for (const KnownTile& known : query.known) {
    v1::KnownTile* out = request.add_known();
    wire::ToProto(known.key, out->mutable_key());
    out->set_content_hash(known.content_hash);
  }
  std::unique_ptr<grpc::ClientReader<v1::RegionMessage>> reader =
      stubs_->query->QueryRegion(&context, request);
  RegionUpdate update;
  PartCollector collector;
  v1::RegionMessage message;
  bool have_summary = false;
  bool summary_continues = false;  // the last summary message said more follow
  size_t expected = 0;
  absl::Status problem;
  while (reader->Read(&message)) {
    if (message.has_summary() && (!have_summary || summary_continues)) {
      have_summary = true;
      summary_continues = message.summary().continued();
      update.map_id = message.summary().map_id();
      update.version = message.summary().version();
      update.unchanged = message.summary().unchanged();
      expected += static_cast<size_t>(message.summary().send_size());
      for (const v1::TileKey& key : message.summary().drop()) {
        absl::StatusOr<core::TileKey> k = FromProto(key, "drop");
        if (!k.ok()) problem = absl::DataLossError(k.status().message());
        if (k.ok()) update.drop.push_back(*k);
      }
    } else if (message.has_part() && have_summary && !summary_continues) {
      if (!collector.Add(*message.mutable_part())) context.TryCancel();
    } else {
      problem = absl::DataLossError("QueryRegion: the summary is not the first message");
      context.TryCancel();
    }
  }
  absl::StatusOr<std::vector<Tile>> tiles = collector.Finish(reader->Finish());
  if (!problem.ok()) return problem;
  if (!tiles.ok()) return tiles.status();
  if (!have_summary || summary_continues || tiles->size() != expected) {
    return absl::DataLossError(absl::StrCat("QueryRegion: received ", tiles->size(), " of ",
                                            expected, " tiles",
                                            summary_continues ? " (the summary was cut off)" : ""));
  }
  update.tiles = std::move(*tiles);
  return update;
}

const char* ChangeKindName(ChangeKind kind) {
  switch (kind) {
    case ChangeKind::kAdded:
      return "added";
    case ChangeKind::kChanged:
      return "changed";
    case ChangeKind::kRemoved:
      return "removed";
  }
  return "unknown";
}

absl::StatusOr<MapDiff> Client::GetDiff(const DiffQuery& query) {
  v1::GetDiffRequest request;
  request.set_map_id(query.map_id);
  request.set_from_version(query.from_version);
  request.set_to_version(query.to_version);
  if (query.bbox.has_value()) BoxToProto(*query.bbox, request.mutable_bbox());
  for (const core::Layer layer : query.layers) request.add_layers(core::LayerName(layer));
  for (const int lod : query.lods) request.add_lods(static_cast<uint32_t>(lod));
  v1::MapDiff response;
  if (grpc::Status s = ReadWhole(options_.deadline, *stubs_->query, &v1::Query::Stub::GetDiffStream,
                                 &v1::Query::Stub::GetDiff, request, &response);
      !s.ok()) {
    return FromGrpcStatus(s);
  }
  MapDiff diff;
  diff.map_id = response.map_id();
  diff.from_version = response.from_version();
  diff.to_version = response.to_version();
  for (const v1::TileChange& c : response.tiles()) {
    absl::StatusOr<core::TileKey> key = FromProto(c.key(), "tiles.key");
    if (!key.ok()) return absl::DataLossError(key.status().message());
    TileChange change;
    change.kind = c.kind() == v1::CHANGE_KIND_ADDED     ? ChangeKind::kAdded
                  : c.kind() == v1::CHANGE_KIND_CHANGED ? ChangeKind::kChanged
                                                        : ChangeKind::kRemoved;
    change.key = *key;
    change.from_hash = c.from_hash();
    change.to_hash = c.to_hash();
    change.to_bytes = c.to_bytes();
    change.written_in_version = c.written_in_version();
    diff.tiles.push_back(change);
  }
  const auto record = [](const v1::MapObject& o) {
    return ObjectRecord{o.class_name(), o.model_id(), wire::FromProto(o.pose()), o.score()};
  };
  for (const v1::ObjectChange& c : response.objects()) {
    ObjectChange change;
    change.kind = c.kind() == v1::CHANGE_KIND_ADDED     ? ChangeKind::kAdded
                  : c.kind() == v1::CHANGE_KIND_CHANGED ? ChangeKind::kChanged
                                                        : ChangeKind::kRemoved;
    change.object_id = c.object_id();
    if (c.has_from()) change.from = record(c.from());
    if (c.has_to()) change.to = record(c.to());
    diff.objects.push_back(std::move(change));
  }
  return diff;
}

void WatchCanceller::Cancel() {
  std::lock_guard<std::mutex> lock(mu_);
  cancelled_ = true;
  if (context_ != nullptr) context_->TryCancel();
}

bool WatchCanceller::cancelled() const {
  std::lock_guard<std::mutex> lock(mu_);
  return cancelled_;
}

bool WatchCanceller::Attach(grpc::ClientContext* context) {
  std::lock_guard<std::mutex> lock(mu_);
  if (cancelled_) return false;
  context_ = context;
  return true;
}

void WatchCanceller::Detach() {
  std::lock_guard<std::mutex> lock(mu_);
  context_ = nullptr;
}

absl::Status Client::WatchMap(const WatchQuery& query,
                              const std::function<bool(const MapEvent&)>& on_event) {
  grpc::ClientContext context;
  const bool timed = query.duration.count() > 0;
  if (timed) SetDeadline(context, query.duration);
  WatchCanceller* const canceller = query.canceller.get();
  if (canceller != nullptr && !canceller->Attach(&context)) return absl::OkStatus();
  const absl::Status status = WatchStream(query, context, on_event);
  if (canceller != nullptr) {
    canceller->Detach();
    if (canceller->cancelled()) return absl::OkStatus();
  }
  return status;
}

absl::Status Client::WatchStream(const WatchQuery& query, grpc::ClientContext& context,
                                 const std::function<bool(const MapEvent&)>& on_event) {
  const bool timed = query.duration.count() > 0;
  v1::WatchMapRequest request;
  request.set_map_id(query.map_id);
  if (query.bbox.has_value()) BoxToProto(*query.bbox, request.mutable_bbox());
  for (const core::Layer layer : query.layers) request.add_layers(core::LayerName(layer));
  request.set_from_version(query.from_version);
  request.set_start_at_latest(query.start_at_latest);
  request.set_split_events(true);  // an event over 4 MiB comes in several messages
  std::unique_ptr<grpc::ClientReader<v1::MapEvent>> reader =
      stubs_->query->WatchMap(&context, request);
  v1::MapEvent proto;
  bool stopped = false;
  bool continues = false;  // the last message said more keys of its version follow
  MapEvent event;
  absl::Status problem;
  while (reader->Read(&proto)) {
    if (stopped) continue;
    if (continues && proto.version() != event.version) {
      problem = absl::DataLossError(absl::StrCat("the event of version ", event.version,
                                                 " was cut off by version ", proto.version()));
      stopped = true;
      context.TryCancel();
      continue;
    }
    if (!continues) {
      event = MapEvent{};
      event.map_id = proto.map_id();
      event.version = proto.version();
      event.cause = proto.cause();
      event.created_ns = proto.created_ns();
    }
    continues = proto.continued();
    for (const v1::TileKey& key : proto.changed()) {
      absl::StatusOr<core::TileKey> k = FromProto(key, "changed");
      if (!k.ok()) {
        problem = absl::DataLossError(k.status().message());
        break;
      }
      event.changed.push_back(*k);
    }
    if (problem.ok() && continues) continue;
    if (!problem.ok() || !on_event(event)) {
      stopped = true;
      context.TryCancel();
    }
  }
  const grpc::Status status = reader->Finish();
  if (!problem.ok()) return problem;
  if (stopped) return absl::OkStatus();
  if (timed && status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
    return absl::OkStatus();
  }
  return FromGrpcStatus(status);
}

absl::StatusOr<OccupancyGrid> Client::GetOccupancyGrid(const GridQuery& query) {
  v1::GetOccupancyGridRequest request;
  request.set_map_id(query.map_id);
  BoxToProto(query.bbox, request.mutable_bbox());
  request.set_resolution_m(query.resolution_m);
  request.set_min_z(query.min_z);
  request.set_max_z(query.max_z);
  request.set_max_range_m(query.max_range_m);
  request.set_version(query.version);
  v1::OccupancyGrid response;
  if (grpc::Status s =
          ReadWhole(options_.deadline, *stubs_->query, &v1::Query::Stub::GetOccupancyGridStream,
                    &v1::Query::Stub::GetOccupancyGrid, request, &response);
      !s.ok()) {
    return FromGrpcStatus(s);
  }
  if (response.cells().size() != static_cast<size_t>(response.width()) * response.height()) {
    return absl::DataLossError(absl::StrCat("grid of ", response.width(), " x ", response.height(),
                                            " has ", response.cells().size(), " cells"));
  }
  OccupancyGrid grid;
  grid.map_id = response.map_id();
  grid.version = response.version();
  grid.resolution_m = response.resolution_m();
  grid.width = response.width();
  grid.height = response.height();
  grid.origin = FromProto(response.origin());
  grid.cells.assign(response.cells().begin(), response.cells().end());
  grid.lod = static_cast<int>(response.lod());
  grid.occupied = response.occupied();
  grid.free = response.free();
  grid.poses = response.poses();
  return grid;
}

absl::StatusOr<Trajectory> Client::GetTrajectory(const TrajectoryQuery& query) {
  v1::GetTrajectoryRequest request;
  request.set_map_id(query.map_id);
  request.set_session_id(query.session_id);
  request.set_robot_id(query.robot_id);
  request.set_version(query.version);
  v1::Trajectory response;
  if (grpc::Status s =
          ReadWhole(options_.deadline, *stubs_->query, &v1::Query::Stub::GetTrajectoryStream,
                    &v1::Query::Stub::GetTrajectory, request, &response);
      !s.ok()) {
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
    // A server before guess_pose sent the guess as odom_pose.
    pose.guess_pose = p.has_guess_pose() ? FromProto(p.guess_pose()) : pose.odom_pose;
    pose.pose = FromProto(p.pose());
    pose.quality = FromProto(p.quality());
    pose.version = p.version();
    pose.sensor_kind = FromProto(p.sensor_kind());
    trajectory.poses.push_back(std::move(pose));
  }
  return trajectory;
}

absl::StatusOr<LocalizeResult> Client::Localize(const LocalizeQuery& query) {
  v1::LocalizeRequest request;
  request.set_map_id(query.map_id);
  request.set_version(query.version);
  request.set_sensor_kind(ToProto(query.sensor_kind));
  wire::ToProto(query.extrinsic, request.mutable_extrinsic());
  EncodingToProto(query.scan, request.mutable_encoding());
  request.set_data(query.scan.bytes);
  if (query.guess) {
    wire::ToProto(*query.guess, request.mutable_guess());
    request.set_sigma_xy_m(query.sigma_xy_m);
    request.set_sigma_yaw_rad(query.sigma_yaw_rad);
  }
  grpc::ClientContext context;
  SetDeadline(context, options_.deadline);
  v1::LocalizeResponse response;
  if (grpc::Status s = stubs_->query->Localize(&context, request, &response); !s.ok()) {
    return FromGrpcStatus(s);
  }
  if (response.covariance_size() != 9) {
    return absl::DataLossError(absl::StrCat("Localize answered ", response.covariance_size(),
                                            " covariance values, not 9"));
  }
  LocalizeResult result;
  result.map_id = response.map_id();
  result.version = response.version();
  result.pose = wire::FromProto(response.pose());
  result.score = response.score();
  result.runner_up_score = response.runner_up_score();
  result.runner_up = wire::FromProto(response.runner_up());
  result.unique = response.unique();
  for (int i = 0; i < 9; ++i) result.covariance(i / 3, i % 3) = response.covariance(i);
  result.known_fraction = response.known_fraction();
  result.points_used = response.points_used();
  result.nodes_scored = response.nodes_scored();
  result.angular_step_rad = response.angular_step_rad();
  result.truncated = response.truncated();
  result.grid_built = response.grid_built();
  result.grid_ms = response.grid_ms();
  result.search_ms = response.search_ms();
  return result;
}

}  // namespace hybridmap::client
