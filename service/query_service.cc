#include "service/query_service.h"

#include <algorithm>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "core/tile_key.h"
#include "proto/wire.h"
#include "service/answer_pages.h"
#include "service/conversion.h"
#include "service/lane_reactor.h"
#include "service/query_args.h"
#include "service/refused_reactor.h"
#include "service/scan_intake.h"
#include "service/status.h"
#include "service/tile_encoding.h"
#include "storage/map_store.h"

namespace hybridmap::service {
namespace {

// How long a watcher sleeps between checks of its call's cancellation.
constexpr std::chrono::milliseconds kWatchWakeInterval{250};

// A raw method's request, parsed as gRPC's typed handlers do. INVALID_ARGUMENT when it does not
// parse (gRPC's own handlers answer INTERNAL with an empty message).
template <typename Request>
absl::Status ParseRequest(grpc::ByteBuffer* raw, Request* out) {
  const grpc::Status parsed = grpc::SerializationTraits<Request>::Deserialize(raw, out);
  if (parsed.ok()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat("the request does not parse as ",
                                                 out->GetTypeName(), " (protobuf wire format)"));
}

absl::Status TooMany(absl::string_view what, size_t count, size_t limit, absl::string_view hint) {
  return absl::ResourceExhaustedError(
      absl::StrCat(what, ": ", count, " is above the limit of ", limit, "; ", hint));
}

// A unary answer `built` into `answer`, refused when it does not fit one message.
grpc::Status WithinOneMessage(const grpc::Status& built, const google::protobuf::Message& answer,
                              absl::string_view what, absl::string_view hint) {
  if (!built.ok()) return built;
  return ToGrpcStatus(CheckFitsOneMessage(answer, what, hint));
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Construction and shared steps

absl::StatusOr<std::unique_ptr<QueryService>> QueryService::Create(
    engine::ServiceContext* context, const QueryServiceOptions& options) {
  std::unique_ptr<engine::QueryReaderPool> pool;
  if (options.store == nullptr) {
    pool = std::make_unique<engine::QueryReaderPool>(context->reader);
  } else {
    absl::StatusOr<std::unique_ptr<engine::QueryReaderPool>> opened =
        engine::QueryReaderPool::Open(*options.store, options.reader_connections);
    if (!opened.ok()) return opened.status();
    pool = std::move(*opened);
  }
  return std::unique_ptr<QueryService>(new QueryService(context, std::move(pool), options));
}

QueryService::QueryService(engine::ServiceContext* context)
    : QueryService(context, std::make_unique<engine::QueryReaderPool>(context->reader),
                   QueryServiceOptions{}) {}

QueryService::QueryService(engine::ServiceContext* context,
                           std::unique_ptr<engine::QueryReaderPool> pool,
                           const QueryServiceOptions& options)
    : context_(*context),
      pool_(std::move(pool)),
      cache_(options.tile_cache_bytes),
      lane_(std::make_unique<QueryLane>(options.lane)),
      access_(options.access != nullptr ? *options.access : AccessControl::Disabled()) {
  hub_ = std::make_unique<engine::WatchHub>(
      [this](const std::string& map) -> absl::StatusOr<core::Version> {
        engine::QueryReaderPool::Lease store = pool_->Acquire();
        return store->LatestVersion(map);
      },
      kMaxWatchers, options.watch_poll_interval);
}

absl::Status QueryService::Allowed(const grpc::ServerContextBase& context, absl::string_view method,
                                   absl::string_view map_id) const {
  if (!access_.enabled()) return absl::OkStatus();
  return access_.Check(context, method, map_id).status();
}

absl::StatusOr<std::shared_ptr<void>> QueryService::OpenWatch(grpc::ServerContext& context,
                                                              absl::string_view map_id) const {
  constexpr char kMethod[] = "/hybridmap.v1.Query/WatchMap";
  if (!access_.enabled()) return std::shared_ptr<void>();
  absl::StatusOr<Principal> principal = access_.Check(context, kMethod, map_id);
  if (!principal.ok()) return principal.status();
  absl::StatusOr<std::shared_ptr<void>> quota = access_.OpenStream(context, *principal, kMethod);
  if (!quota.ok()) {
    context.AddTrailingMetadata(wire::kRetryAfterMsKey, std::to_string(kQuotaRetryAfterMs));
  }
  return quota;
}

template <typename Request>
absl::Status QueryService::AllowedRaw(const grpc::ServerContextBase& context,
                                      absl::string_view method, const grpc::ByteBuffer& raw) const {
  if (!access_.enabled()) return absl::OkStatus();
  absl::StatusOr<Principal> principal = access_.Admit(context, method);
  if (!principal.ok()) return principal.status();
  grpc::ByteBuffer copy(raw);  // shares the slices
  Request request;
  if (absl::Status s = ParseRequest(&copy, &request); !s.ok()) return s;
  return access_.CheckScope(context, *principal, method, request.map_id(), {});
}

absl::StatusOr<QueryService::MapRead> QueryService::BeginRead(const std::string& map_id,
                                                              int64_t requested,
                                                              const char* field) {
  if (absl::Status s = engine::ValidateName(map_id, "map_id"); !s.ok()) return s;
  if (absl::Status s = CheckVersionArg(requested, field); !s.ok()) return s;
  MapRead read{pool_->Acquire(), nullptr, {}};
  absl::StatusOr<std::unique_ptr<storage::MapStore::ReadSnapshot>> snapshot =
      read.store->BeginRead(map_id);
  if (!snapshot.ok()) return snapshot.status();
  read.snapshot = std::move(*snapshot);
  read.at.map = read.snapshot->map();
  read.at.range = read.snapshot->versions();
  absl::StatusOr<core::Version> version = ResolveVersion(requested, read.at.range, map_id, field);
  if (!version.ok()) return version.status();
  read.at.version = *version;
  return read;
}

absl::StatusOr<QueryService::MapAt> QueryService::ResolveMap(const std::string& map_id,
                                                             int64_t requested, const char* field) {
  absl::StatusOr<MapRead> read = BeginRead(map_id, requested, field);
  if (!read.ok()) return read.status();
  return std::move(read->at);
}

absl::StatusOr<std::vector<storage::TileInfo>> QueryService::ListLayers(
    const MapAt& at, const std::vector<core::Layer>& layers, int lod, const v1::BoundingBox* bbox) {
  engine::QueryReaderPool::Lease store = pool_->Acquire();
  absl::StatusOr<std::unique_ptr<storage::MapStore::ReadSnapshot>> snapshot =
      store->BeginRead(at.map.name);
  if (!snapshot.ok()) return snapshot.status();
  return ListLayersIn(**snapshot, at, layers, lod, bbox);
}

absl::StatusOr<std::vector<storage::TileInfo>> QueryService::ListLayersIn(
    storage::MapStore::ReadSnapshot& snapshot, const MapAt& at,
    const std::vector<core::Layer>& layers, int lod, const v1::BoundingBox* bbox) {
  std::optional<storage::TileBox> box;
  if (bbox != nullptr) box = ToTileBox(*bbox, at.map.settings.tile_edge_m);
  const size_t limit = kMaxListedTiles;
  std::vector<storage::TileInfo> tiles;
  for (const core::Layer layer : layers) {
    absl::StatusOr<std::vector<storage::TileInfo>> listed =
        snapshot.ListTiles(layer, lod, at.version, box);
    if (!listed.ok()) return listed.status();
    tiles.insert(tiles.end(), listed->begin(), listed->end());
    if (tiles.size() > limit) {
      return TooMany("tiles in the region", tiles.size(), limit,
                     "narrow the bbox or ask for fewer layers");
    }
  }
  return tiles;
}

absl::StatusOr<std::shared_ptr<const storage::TileData>> QueryService::FetchTile(
    const std::string& map, const storage::TileInfo& info, core::Version version,
    storage::MapStore::ReadSnapshot* snapshot) {
  if (std::shared_ptr<const storage::TileData> hit = cache_.Find(map, info)) return hit;
  absl::StatusOr<storage::TileData> tile;
  if (snapshot != nullptr) {
    tile = snapshot->GetTile(info.key, version);
  } else {
    engine::QueryReaderPool::Lease store = pool_->Acquire();
    tile = store->GetTile(map, info.key, version);
  }
  if (!tile.ok()) return tile.status();
  if (tile->written_in != info.written_in || tile->content_hash != info.content_hash) {
    return absl::InternalError(absl::StrCat("tile ", info.key.ToString(), " at version ", version,
                                            " changed between two reads"));
  }
  auto shared = std::make_shared<const storage::TileData>(std::move(*tile));
  cache_.Insert(map, shared);
  return shared;
}

absl::Status QueryService::VisitParts(
    grpc::ServerContextBase* context, const MapAt& at, const std::vector<storage::TileInfo>& tiles,
    const std::function<absl::Status(const storage::TileInfo&, const storage::TilePart&)>& visit) {
  for (const storage::TileInfo& info : tiles) {
    if (context->IsCancelled()) return absl::CancelledError("cancelled");
    absl::StatusOr<std::shared_ptr<const storage::TileData>> tile =
        FetchTile(at.map.name, info, at.version);
    if (!tile.ok()) return tile.status();
    for (const storage::TilePart& part : (*tile)->parts) {
      if (absl::Status s = visit(info, part); !s.ok()) return s;
    }
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------------------------
// The RPCs: every one but WatchMap (which mostly sleeps) on the query lane

grpc::Status QueryService::ListTiles(grpc::ServerContext* context,
                                     const v1::ListTilesRequest* request,
                                     v1::ListTilesResponse* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/ListTiles", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(
        ListTilesNow(context, request, response), *response, "the tile list",
        "use ListTilesStream, which sends it in pages (client::Client::ListTiles"
        " does), or narrow the bbox");
  });
}
grpc::Status QueryService::GetDiff(grpc::ServerContext* context, const v1::GetDiffRequest* request,
                                   v1::MapDiff* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/GetDiff", request->map_id()); !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(GetDiffNow(context, request, response), *response, "the diff",
                            "use GetDiffStream, which sends it in pages (client::Client::GetDiff "
                            "does), or narrow the bbox, layers, lods or the version range");
  });
}
grpc::Status QueryService::GetOccupancyGrid(grpc::ServerContext* context,
                                            const v1::GetOccupancyGridRequest* request,
                                            v1::OccupancyGrid* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/GetOccupancyGrid", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(GetOccupancyGridNow(context, request, response, /*one_message=*/true),
                            *response, "the grid", kGridStreamHint);
  });
}
grpc::Status QueryService::ListObjects(grpc::ServerContext* context,
                                       const v1::ListObjectsRequest* request,
                                       v1::ListObjectsResponse* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/ListObjects", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(ListObjectsNow(context, request, response), *response,
                            "the object list",
                            "use ListObjectsStream, which sends it in pages "
                            "(client::Client::ListObjects does), or narrow the bbox or class_name");
  });
}
grpc::Status QueryService::GetModel(grpc::ServerContext* context,
                                    const v1::GetModelRequest* request, v1::Model* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/GetModel", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(GetModelNow(context, request, response), *response,
                            absl::StrCat("model \"", request->model_id(), "\" (mesh and VRML)"),
                            "a built-in model must stay below it (an uploaded mesh is at most 3 "
                            "MiB); ask the server's operator to simplify the model's files");
  });
}
grpc::Status QueryService::GetTrajectory(grpc::ServerContext* context,
                                         const v1::GetTrajectoryRequest* request,
                                         v1::Trajectory* response) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/GetTrajectory", request->map_id());
      !s.ok())
    return ToGrpcStatus(s);
  return lane_->Run(context, [&] {
    return WithinOneMessage(
        GetTrajectoryNow(context, request, response), *response, "the trajectory",
        "use GetTrajectoryStream, which sends it in pages "
        "(client::Client::GetTrajectory does), or ask for one session or robot");
  });
}

grpc::ServerWriteReactor<v1::ListTilesResponse>* QueryService::ListTilesStream(
    grpc::CallbackServerContext* context, const v1::ListTilesRequest* request) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/ListTilesStream", request->map_id());
      !s.ok())
    return Refused<v1::ListTilesResponse>(s);
  return PagedAnswer(lane_.get(), this, &QueryService::ListTilesNow, context, *request,
                     {v1::ListTilesResponse::kTilesFieldNumber});
}
grpc::ServerWriteReactor<v1::MapDiff>* QueryService::GetDiffStream(
    grpc::CallbackServerContext* context, const v1::GetDiffRequest* request) {
  if (absl::Status s = Allowed(*context, "/hybridmap.v1.Query/GetDiffStream", request->map_id());
      !s.ok())
    return Refused<v1::MapDiff>(s);
  return PagedAnswer(lane_.get(), this, &QueryService::GetDiffNow, context, *request,
                     {v1::MapDiff::kTilesFieldNumber, v1::MapDiff::kObjectsFieldNumber});
}
grpc::ServerWriteReactor<v1::ListObjectsResponse>* QueryService::ListObjectsStream(
    grpc::CallbackServerContext* context, const v1::ListObjectsRequest* request) {
  if (absl::Status s =
          Allowed(*context, "/hybridmap.v1.Query/ListObjectsStream", request->map_id());
      !s.ok())
    return Refused<v1::ListObjectsResponse>(s);
  return PagedAnswer(lane_.get(), this, &QueryService::ListObjectsNow, context, *request,
                     {v1::ListObjectsResponse::kObjectsFieldNumber});
}
grpc::ServerWriteReactor<v1::Trajectory>* QueryService::GetTrajectoryStream(
    grpc::CallbackServerContext* context, const v1::GetTrajectoryRequest* request) {
  if (absl::Status s =
          Allowed(*context, "/hybridmap.v1.Query/GetTrajectoryStream", request->map_id());
      !s.ok())
    return Refused<v1::Trajectory>(s);
  return PagedAnswer(lane_.get(), this, &QueryService::GetTrajectoryNow, context, *request,
                     {v1::Trajectory::kPosesFieldNumber});
}

// ---------------------------------------------------------------------------------------------
// Tiles

grpc::Status QueryService::ListTilesNow(grpc::ServerContextBase* /*context*/,
                                        const v1::ListTilesRequest* request,
                                        v1::ListTilesResponse* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (!request->layer().empty() && !request->layers().empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError("give layer or layers, not both"));
  }
  absl::StatusOr<core::Layer> single = ParseLayerArg(request->layer(), "layer");
  if (!single.ok()) return ToGrpcStatus(single.status());
  absl::StatusOr<std::vector<core::Layer>> layers =
      ParseLayersArg(request->layers(), "layers", {*single});
  if (!layers.ok()) return ToGrpcStatus(layers.status());
  if (absl::Status s = CheckLod(request->lod(), "lod"); !s.ok()) return ToGrpcStatus(s);
  if (request->has_bbox()) {
    if (absl::Status s = CheckBox(request->bbox()); !s.ok()) return ToGrpcStatus(s);
  }
  absl::StatusOr<MapRead> read = BeginRead(request->map_id(), request->version());
  if (!read.ok()) return ToGrpcStatus(read.status());
  const MapAt* at = &read->at;
  absl::StatusOr<std::vector<storage::TileInfo>> tiles =
      ListLayersIn(*read->snapshot, *at, *layers, static_cast<int>(request->lod()),
                   request->has_bbox() ? &request->bbox() : nullptr);
  if (!tiles.ok()) return ToGrpcStatus(tiles.status());

  response->set_map_id(at->map.name);
  response->set_version(at->version);
  response->set_tile_edge_m(at->map.settings.tile_edge_m);
  response->set_voxel_leaf_m(at->map.settings.voxel_leaf_m);
  for (const storage::TileInfo& tile : *tiles) TileInfoToProto(tile, response->add_tiles());
  return grpc::Status::OK;
}

// The parts of the tiles a GetTilesRequest names (checked on the first Next), or of given tiles,
// encoded with the payload by reference (EncodeTilePart).
class QueryService::TilesSource : public MessageSource<grpc::ByteBuffer> {
 public:
  TilesSource(QueryService* service, const v1::GetTilesRequest* request)
      : service_(*service), request_(request) {}
  // A raw GetTilesRequest (parsed on the first Next).
  TilesSource(QueryService* service, const grpc::ByteBuffer& raw) : service_(*service), raw_(raw) {}
  // The parts of `tiles` (already listed at `version` of `map`); `first`: tiles[0], when already
  // fetched; `in_region`: encoded as QueryRegion's RegionMessage.
  TilesSource(QueryService* service, std::string map, std::vector<storage::TileInfo> tiles,
              core::Version version, std::shared_ptr<const storage::TileData> first, bool in_region)
      : service_(*service),
        map_(std::move(map)),
        tiles_(std::move(tiles)),
        version_(version),
        in_region_(in_region),
        tile_(std::move(first)) {}

  absl::StatusOr<bool> Next(grpc::ByteBuffer* out, bool* last) override {
    if (raw_.has_value()) {
      if (absl::Status s = ParseRequest(&*raw_, &parsed_); !s.ok()) return s;
      raw_.reset();
      request_ = &parsed_;
    }
    if (request_ != nullptr) {
      if (absl::Status s = Prepare(*request_); !s.ok()) return s;
      request_ = nullptr;
    }
    if (next_tile_ >= tiles_.size()) return false;
    if (tile_ == nullptr) {
      absl::StatusOr<std::shared_ptr<const storage::TileData>> tile =
          service_.FetchTile(map_, tiles_[next_tile_], version_);
      if (!tile.ok()) return tile.status();
      tile_ = std::move(*tile);
      next_part_ = 0;
    }
    // No IsCancelled() per part: a cancelled call's next write fails instead.
    EncodeTilePart(tile_, next_part_, version_, in_region_, out);
    if (++next_part_ == tile_->parts.size()) {
      tile_.reset();
      ++next_tile_;
    }
    *last = next_tile_ == tiles_.size();
    return true;
  }

 private:
  // Checks every key and the limits before the first byte is sent.
  absl::Status Prepare(const v1::GetTilesRequest& request) {
    if (absl::Status s = engine::ValidateName(request.map_id(), "map_id"); !s.ok()) return s;
    if (request.keys().empty()) return absl::InvalidArgumentError("keys is empty");
    if (static_cast<size_t>(request.keys_size()) > kMaxGetTilesKeys) {
      return TooMany("keys", request.keys_size(), kMaxGetTilesKeys,
                     "split the request into several calls");
    }
    std::vector<core::TileKey> keys;
    std::set<core::TileKey> seen;
    for (int i = 0; i < request.keys_size(); ++i) {
      const std::string field = request.keys_size() == 1 ? "key" : absl::StrCat("keys[", i, "]");
      absl::StatusOr<core::TileKey> key = TileKeyArg(request.keys(i), field);
      if (!key.ok()) return key.status();
      if (!seen.insert(*key).second) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, " ", key->ToString(), " is asked for twice"));
      }
      keys.push_back(*key);
    }
    // One read transaction: the map, its versions, every key's tile and the first tile's payload
    // unless cached (the whole call's store reads when it asks for one tile).
    absl::StatusOr<MapRead> read = service_.BeginRead(request.map_id(), request.version());
    if (!read.ok()) return read.status();
    const MapAt* at = &read->at;
    absl::StatusOr<std::vector<std::optional<storage::TileInfo>>> infos =
        read->snapshot->GetTileInfos(keys, at->version);
    if (!infos.ok()) return infos.status();
    uint64_t bytes = 0;
    for (size_t i = 0; i < keys.size(); ++i) {
      if (!(*infos)[i].has_value()) {
        return absl::NotFoundError(absl::StrCat("tile ", keys[i].ToString(),
                                                " does not exist at version ", at->version,
                                                " of map \"", at->map.name, "\""));
      }
      bytes += (*infos)[i]->payload_bytes;
      tiles_.push_back(*(*infos)[i]);
    }
    if (bytes > kMaxStreamBytes) {
      return TooMany("payload bytes of the requested tiles", bytes, kMaxStreamBytes,
                     "ask for fewer tiles per call");
    }
    map_ = at->map.name;
    version_ = at->version;
    absl::StatusOr<std::shared_ptr<const storage::TileData>> first =
        service_.FetchTile(map_, tiles_.front(), version_, read->snapshot.get());
    if (!first.ok()) return first.status();
    tile_ = std::move(*first);
    return absl::OkStatus();
  }

  QueryService& service_;
  std::optional<grpc::ByteBuffer> raw_;  // not yet parsed (into parsed_)
  v1::GetTilesRequest parsed_;
  const v1::GetTilesRequest* request_ = nullptr;  // not yet checked; null once prepared
  std::string map_;
  std::vector<storage::TileInfo> tiles_;
  core::Version version_ = 0;
  bool in_region_ = false;
  size_t next_tile_ = 0;
  uint32_t next_part_ = 0;
  std::shared_ptr<const storage::TileData> tile_;  // tiles_[next_tile_] once fetched
};

// QueryRegion's answer: the RegionSummary, then the parts of the missing or changed tiles.
// Encoded (grpc::ByteBuffer): the parts by reference (EncodeTilePart), the summary serialised.
class QueryService::RegionSource : public MessageSource<grpc::ByteBuffer> {
 public:
  RegionSource(QueryService* service, const grpc::ByteBuffer& raw)
      : service_(*service), raw_(raw) {}

  absl::StatusOr<bool> Next(grpc::ByteBuffer* out, bool* last) override {
    if (summary_ != nullptr && summary_->done()) return parts_->Next(out, last);
    if (summary_ == nullptr) {
      if (absl::Status s = ParseRequest(&raw_, &request_); !s.ok()) return s;
      auto whole = std::make_unique<v1::RegionSummary>();
      if (absl::Status s = Summarise(whole.get(), &no_parts_); !s.ok()) return s;
      std::vector<int> paged;
      if (request_.split_summary()) {
        paged = {v1::RegionSummary::kSendFieldNumber, v1::RegionSummary::kDropFieldNumber};
      } else if (absl::Status s = CheckFitsOneMessage(
                     *whole, "the region summary",
                     "set QueryRegionRequest.split_summary (client::Client::QueryRegion does), "
                     "or narrow the bbox");
                 !s.ok()) {
        return s;
      }
      summary_ = std::make_unique<AnswerPager>(std::move(whole), paged);
    }
    v1::RegionMessage message;  // the summary, or (split_summary) its next page
    summary_->Next(message.mutable_summary());
    message.mutable_summary()->set_continued(!summary_->done());
    *last = summary_->done() && no_parts_;
    out->Clear();  // the reactor's buffer, still holding the previous message
    bool own_buffer = false;
    const grpc::Status encoded =
        grpc::SerializationTraits<v1::RegionMessage>::Serialize(message, out, &own_buffer);
    if (!encoded.ok()) return absl::InternalError(encoded.error_message());
    return true;
  }

 private:
  // The whole summary; sets parts_ to the tiles that follow (*last: there are none).
  absl::Status Summarise(v1::RegionSummary* summary, bool* last) {
    const v1::QueryRegionRequest& request = request_;
    if (absl::Status s = engine::ValidateName(request.map_id(), "map_id"); !s.ok()) return s;
    absl::StatusOr<std::vector<core::Layer>> layers =
        ParseLayersArg(request.layers(), "layers", {core::Layer::kPoints});
    if (!layers.ok()) return layers.status();
    if (absl::Status s = CheckLod(request.lod(), "lod"); !s.ok()) return s;
    if (request.has_bbox()) {
      if (absl::Status s = CheckBox(request.bbox()); !s.ok()) return s;
    }
    if (static_cast<size_t>(request.known_size()) > kMaxKnownTiles) {
      return TooMany("known tiles", request.known_size(), kMaxKnownTiles,
                     "send the tiles of a smaller region");
    }
    std::map<core::TileKey, uint64_t> known;
    for (int i = 0; i < request.known_size(); ++i) {
      const std::string field = absl::StrCat("known[", i, "].key");
      absl::StatusOr<core::TileKey> key = TileKeyArg(request.known(i).key(), field);
      if (!key.ok()) return key.status();
      if (!known.emplace(*key, request.known(i).content_hash()).second) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, " ", key->ToString(), " is given twice"));
      }
    }
    // One read transaction: the map, its versions, the listing of every layer and the first
    // missing tile's payload unless cached.
    absl::StatusOr<MapRead> read = service_.BeginRead(request.map_id(), request.version());
    if (!read.ok()) return read.status();
    const MapAt* at = &read->at;
    absl::StatusOr<std::vector<storage::TileInfo>> tiles =
        service_.ListLayersIn(*read->snapshot, *at, *layers, static_cast<int>(request.lod()),
                              request.has_bbox() ? &request.bbox() : nullptr);
    if (!tiles.ok()) return tiles.status();

    summary->set_map_id(at->map.name);
    summary->set_version(at->version);
    summary->set_tile_edge_m(at->map.settings.tile_edge_m);
    summary->set_voxel_leaf_m(at->map.settings.voxel_leaf_m);
    std::vector<storage::TileInfo> send;
    std::set<core::TileKey> in_region;
    uint64_t bytes = 0;
    uint32_t unchanged = 0;
    for (const storage::TileInfo& tile : *tiles) {
      in_region.insert(tile.key);
      const auto it = known.find(tile.key);
      if (it != known.end() && it->second == tile.content_hash) {
        ++unchanged;
        continue;
      }
      bytes += tile.payload_bytes;
      send.push_back(tile);
      TileInfoToProto(tile, summary->add_send());
    }
    if (bytes > kMaxStreamBytes) {
      return TooMany("payload bytes of the missing tiles", bytes, kMaxStreamBytes,
                     "narrow the bbox");
    }
    for (const auto& [key, hash] : known) {
      if (in_region.count(key) == 0) wire::ToProto(key, summary->add_drop());
    }
    summary->set_unchanged(unchanged);
    *last = send.empty();
    std::shared_ptr<const storage::TileData> first;
    if (!send.empty()) {
      absl::StatusOr<std::shared_ptr<const storage::TileData>> fetched =
          service_.FetchTile(at->map.name, send.front(), at->version, read->snapshot.get());
      if (!fetched.ok()) return fetched.status();
      first = std::move(*fetched);
    }
    parts_ = std::make_unique<TilesSource>(&service_, at->map.name, std::move(send), at->version,
                                           std::move(first),
                                           /*in_region=*/true);
    return absl::OkStatus();
  }

  QueryService& service_;
  grpc::ByteBuffer raw_;  // the request, parsed into request_ by the first Next
  v1::QueryRegionRequest request_;
  std::unique_ptr<AnswerPager> summary_;  // the summary's messages (one unless split_summary)
  bool no_parts_ = false;                 // no tile follows the summary
  std::unique_ptr<TilesSource> parts_;    // after the summary
};

// GetTile: a GetTiles of one key (the same checks, messages and errors, "key" for the field).
class QueryService::GetTileSource : public MessageSource<grpc::ByteBuffer> {
 public:
  GetTileSource(QueryService* service, const grpc::ByteBuffer& raw)
      : service_(*service), raw_(raw) {}

  absl::StatusOr<bool> Next(grpc::ByteBuffer* out, bool* last) override {
    if (tiles_ == nullptr) {
      v1::GetTileRequest request;
      if (absl::Status s = ParseRequest(&raw_, &request); !s.ok()) return s;
      if (absl::Status s = engine::ValidateName(request.map_id(), "map_id"); !s.ok()) return s;
      if (!request.has_key()) return absl::InvalidArgumentError("key is missing");
      many_.set_map_id(request.map_id());
      *many_.add_keys() = request.key();
      many_.set_version(request.version());
      tiles_ = std::make_unique<TilesSource>(&service_, &many_);
    }
    return tiles_->Next(out, last);
  }

 private:
  QueryService& service_;
  grpc::ByteBuffer raw_;  // the request, parsed by the first Next
  v1::GetTilesRequest many_;
  std::unique_ptr<TilesSource> tiles_;  // reads many_
};

// GetTile, GetTiles and QueryRegion: callback handlers, each step on the lane (LaneWriteReactor).
grpc::ServerWriteReactor<grpc::ByteBuffer>* QueryService::GetTile(
    grpc::CallbackServerContext* context, const grpc::ByteBuffer* request) {
  if (absl::Status s =
          AllowedRaw<v1::GetTileRequest>(*context, "/hybridmap.v1.Query/GetTile", *request);
      !s.ok())
    return Refused<grpc::ByteBuffer>(s);
  return new LaneWriteReactor<grpc::ByteBuffer>(lane_.get(),
                                                std::make_unique<GetTileSource>(this, *request));
}
grpc::ServerWriteReactor<grpc::ByteBuffer>* QueryService::GetTiles(
    grpc::CallbackServerContext* context, const grpc::ByteBuffer* request) {
  if (absl::Status s =
          AllowedRaw<v1::GetTilesRequest>(*context, "/hybridmap.v1.Query/GetTiles", *request);
      !s.ok())
    return Refused<grpc::ByteBuffer>(s);
  return new LaneWriteReactor<grpc::ByteBuffer>(lane_.get(),
                                                std::make_unique<TilesSource>(this, *request));
}
grpc::ServerWriteReactor<grpc::ByteBuffer>* QueryService::QueryRegion(
    grpc::CallbackServerContext* context, const grpc::ByteBuffer* request) {
  if (absl::Status s =
          AllowedRaw<v1::QueryRegionRequest>(*context, "/hybridmap.v1.Query/QueryRegion", *request);
      !s.ok())
    return Refused<grpc::ByteBuffer>(s);
  return new LaneWriteReactor<grpc::ByteBuffer>(lane_.get(),
                                                std::make_unique<RegionSource>(this, *request));
}

// ---------------------------------------------------------------------------------------------
// Diff and watch

namespace {

// Versions a watcher reads per round; it reads again while more are there.
constexpr size_t kWatchVersionsPerRead = 64;

absl::Status FoldedByCompaction(core::Version from, const std::string& map_name,
                                core::Version oldest) {
  return absl::OutOfRangeError(
      absl::StrCat("from_version ", from, " of map \"", map_name,
                   "\" was folded by history compaction; the oldest readable version is ", oldest));
}

// The LODs a diff covers: the request's (checked), or every LOD when it names none.
absl::StatusOr<std::vector<int>> DiffLods(const v1::GetDiffRequest& request) {
  std::vector<int> lods;
  for (int i = 0; i < request.lods_size(); ++i) {
    if (absl::Status s = CheckLod(request.lods(i), absl::StrCat("lods[", i, "]")); !s.ok()) {
      return s;
    }
    lods.push_back(static_cast<int>(request.lods(i)));
  }
  if (lods.empty()) {
    for (int lod = 0; lod < core::kLodCount; ++lod) lods.push_back(lod);
  }
  return lods;
}

// Appends what changed from the tiles `before` to the tiles `after` (the same layers and LOD):
// tiles added, tiles whose content hash changed, tiles removed.
void AppendTileChanges(const std::vector<storage::TileInfo>& before,
                       const std::vector<storage::TileInfo>& after,
                       std::vector<std::pair<core::TileKey, v1::TileChange>>* found) {
  std::map<core::TileKey, const storage::TileInfo*> old_tiles;
  for (const storage::TileInfo& tile : before) old_tiles[tile.key] = &tile;
  for (const storage::TileInfo& tile : after) {
    const auto it = old_tiles.find(tile.key);
    v1::TileChange change;
    if (it == old_tiles.end()) {
      change.set_kind(v1::CHANGE_KIND_ADDED);
    } else {
      const uint64_t from_hash = it->second->content_hash;
      old_tiles.erase(it);
      if (from_hash == tile.content_hash) continue;  // rewritten with the same bytes
      change.set_kind(v1::CHANGE_KIND_CHANGED);
      change.set_from_hash(from_hash);
    }
    wire::ToProto(tile.key, change.mutable_key());
    change.set_to_hash(tile.content_hash);
    change.set_to_bytes(tile.payload_bytes);
    change.set_written_in_version(tile.written_in);
    found->emplace_back(tile.key, std::move(change));
  }
  for (const auto& [key, tile] : old_tiles) {
    v1::TileChange change;
    change.set_kind(v1::CHANGE_KIND_REMOVED);
    wire::ToProto(key, change.mutable_key());
    change.set_from_hash(tile->content_hash);
    found->emplace_back(key, std::move(change));
  }
}

// The tiles `version` changed, read completely: OUT_OF_RANGE when history compaction folded
// the version before or while they were read.
absl::StatusOr<std::vector<core::TileKey>> ChangedTilesOf(engine::QueryReaderPool& pool,
                                                          const std::string& map_name,
                                                          core::Version version) {
  absl::StatusOr<std::vector<core::TileKey>> changed;
  {
    engine::QueryReaderPool::Lease store = pool.Acquire();
    changed = store->ListChangedTiles(map_name, version);
  }
  if (!changed.ok()) {
    if (absl::IsOutOfRange(changed.status())) {
      return absl::OutOfRangeError(absl::StrCat(
          "watcher of map \"", map_name, "\" fell behind history compaction at version ", version));
    }
    return changed.status();
  }
  // Compaction up to `version` deletes the rows that version closed: the read was complete only
  // when the oldest readable version is still below it afterwards.
  absl::StatusOr<storage::VersionRange> range;
  {
    engine::QueryReaderPool::Lease store = pool.Acquire();
    range = store->GetVersionRange(map_name);
  }
  if (!range.ok()) return range.status();
  if (range->oldest >= version) {
    return absl::OutOfRangeError(
        absl::StrCat("watcher of map \"", map_name, "\" fell behind history compaction at version ",
                     version, "; the oldest readable version is ", range->oldest));
  }
  return changed;
}

// The event of `record` for a watcher: the changed tiles of the `wanted` layers (in `box` when
// there is one); no changed tile: nothing to send.
v1::MapEvent EventOf(const std::string& map_name, const storage::VersionRecord& record,
                     const std::vector<core::TileKey>& changed, const std::set<core::Layer>& wanted,
                     const std::optional<storage::TileBox>& box) {
  v1::MapEvent event;
  for (const core::TileKey& key : changed) {
    if (wanted.count(key.layer) == 0 || (box.has_value() && !InTileBox(key, *box))) continue;
    wire::ToProto(key, event.add_changed());
  }
  event.set_map_id(map_name);
  event.set_version(record.version);
  event.set_cause(record.cause);
  event.set_created_ns(record.created_ns);
  return event;
}

// Writes `event` whole, or (split) in pages of about kPageBytes, `continued` on all but the last.
// RESOURCE_EXHAUSTED when it does not fit one message and may not be split; CANCELLED when the
// client went away.
grpc::Status WriteEvent(v1::MapEvent event, bool split, grpc::ServerWriter<v1::MapEvent>* writer) {
  if (!split) {
    if (absl::Status s = CheckFitsOneMessage(
            event,
            absl::StrCat("the event of version ", event.version(), " of map \"", event.map_id(),
                         "\" (", event.changed_size(), " changed tiles)"),
            "set WatchMapRequest.split_events (client::Client::WatchMap does), or narrow the "
            "bbox or layers");
        !s.ok()) {
      return ToGrpcStatus(s);
    }
    if (writer->Write(event)) return grpc::Status::OK;
    return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
  }
  AnswerPager pages(std::make_unique<v1::MapEvent>(std::move(event)),
                    {v1::MapEvent::kChangedFieldNumber});
  while (!pages.done()) {
    v1::MapEvent page;
    pages.Next(&page);
    page.set_continued(!pages.done());
    if (!writer->Write(page)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
  }
  return grpc::Status::OK;
}

}  // namespace

grpc::Status QueryService::GetDiffNow(grpc::ServerContextBase* context,
                                      const v1::GetDiffRequest* request, v1::MapDiff* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<std::vector<core::Layer>> layers =
      ParseLayersArg(request->layers(), "layers", AllLayers());
  if (!layers.ok()) return ToGrpcStatus(layers.status());
  absl::StatusOr<std::vector<int>> lods = DiffLods(*request);
  if (!lods.ok()) return ToGrpcStatus(lods.status());
  if (request->has_bbox()) {
    if (absl::Status s = CheckBox(request->bbox()); !s.ok()) return ToGrpcStatus(s);
  }
  if (absl::Status s = CheckVersionArg(request->from_version(), "from_version"); !s.ok()) {
    return ToGrpcStatus(s);
  }
  absl::StatusOr<MapAt> to = ResolveMap(request->map_id(), request->to_version(), "to_version");
  if (!to.ok()) return ToGrpcStatus(to.status());
  const core::Version from_version = request->from_version();
  if (from_version > to->version) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("from_version ", from_version, " is after to_version ", to->version)));
  }
  if (from_version < to->range.oldest) {
    return ToGrpcStatus(FoldedByCompaction(from_version, to->map.name, to->range.oldest));
  }
  MapAt from = *to;
  from.version = from_version;
  const v1::BoundingBox* bbox = request->has_bbox() ? &request->bbox() : nullptr;

  response->set_map_id(to->map.name);
  response->set_from_version(from_version);
  response->set_to_version(to->version);
  std::vector<std::pair<core::TileKey, v1::TileChange>> found;
  for (const int lod : *lods) {
    absl::StatusOr<std::vector<storage::TileInfo>> before = ListLayers(from, *layers, lod, bbox);
    if (!before.ok()) return ToGrpcStatus(before.status());
    absl::StatusOr<std::vector<storage::TileInfo>> after = ListLayers(*to, *layers, lod, bbox);
    if (!after.ok()) return ToGrpcStatus(after.status());
    AppendTileChanges(*before, *after, &found);
    if (found.size() > kMaxDiffChanges) {
      return ToGrpcStatus(TooMany("tile changes", found.size(), kMaxDiffChanges,
                                  "narrow the bbox, layers, lods or the version range"));
    }
  }
  std::sort(found.begin(), found.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  for (auto& [key, change] : found) *response->add_tiles() = std::move(change);
  const bool objects =
      std::find(layers->begin(), layers->end(), core::Layer::kObjects) != layers->end() &&
      std::find(lods->begin(), lods->end(), 0) != lods->end();
  if (!objects) return grpc::Status::OK;
  return DiffObjects(context, from, *to, bbox, kMaxDiffChanges - found.size(), response);
}

grpc::Status QueryService::WatchMap(grpc::ServerContext* context,
                                    const v1::WatchMapRequest* request,
                                    grpc::ServerWriter<v1::MapEvent>* writer) {
  absl::StatusOr<std::shared_ptr<void>> quota = OpenWatch(*context, request->map_id());
  if (!quota.ok()) return ToGrpcStatus(quota.status());
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  absl::StatusOr<std::vector<core::Layer>> layers =
      ParseLayersArg(request->layers(), "layers", AllLayers());
  if (!layers.ok()) return ToGrpcStatus(layers.status());
  if (request->has_bbox()) {
    if (absl::Status s = CheckBox(request->bbox()); !s.ok()) return ToGrpcStatus(s);
  }
  const int64_t from = request->start_at_latest() ? 0 : request->from_version();
  absl::StatusOr<MapAt> at = ResolveMap(request->map_id(), from, "from_version");
  if (!at.ok()) return ToGrpcStatus(at.status());
  // from_version 0 is the empty map (events from version 1), not "the latest".
  core::Version sent = request->start_at_latest() ? at->range.latest : from;
  if (sent < at->range.oldest) {
    return ToGrpcStatus(FoldedByCompaction(sent, at->map.name, at->range.oldest));
  }
  absl::StatusOr<engine::WatchHub::Subscription> subscription = hub_->Subscribe(at->map.name);
  if (!subscription.ok()) return ToGrpcStatus(subscription.status());
  std::set<core::Layer> wanted(layers->begin(), layers->end());
  std::optional<storage::TileBox> box;
  if (request->has_bbox()) box = ToTileBox(request->bbox(), at->map.settings.tile_edge_m);
  hub_->Notify(at->map.name, at->range.latest);

  while (!context->IsCancelled() && !context_.draining.load()) {
    const core::Version latest = subscription->WaitAbove(sent, kWatchWakeInterval);
    if (latest == engine::WatchHub::kMapDeleted) {
      return ToGrpcStatus(absl::NotFoundError(
          absl::StrCat("map \"", at->map.name, "\" was deleted while it was watched")));
    }
    if (latest <= sent) continue;
    // Read what changed after `sent`, one version at a time: nothing is buffered per watcher.
    absl::StatusOr<std::vector<storage::VersionRecord>> versions;
    {
      engine::QueryReaderPool::Lease store = pool_->Acquire();
      versions = store->ListVersionsAfter(at->map.name, sent, kWatchVersionsPerRead);
    }
    if (!versions.ok()) return ToGrpcStatus(versions.status());
    if (versions->empty() || versions->front().version != sent + 1) {
      // The versions after `sent` are gone: compaction passed this watcher.
      return ToGrpcStatus(absl::OutOfRangeError(absl::StrCat(
          "watcher of map \"", at->map.name, "\" fell behind history compaction after version ",
          sent, "; list the region again and watch from the oldest readable version")));
    }
    for (const storage::VersionRecord& record : *versions) {
      absl::StatusOr<std::vector<core::TileKey>> changed =
          ChangedTilesOf(*pool_, at->map.name, record.version);
      if (!changed.ok()) return ToGrpcStatus(changed.status());
      v1::MapEvent event = EventOf(at->map.name, record, *changed, wanted, box);
      sent = record.version;
      if (event.changed().empty()) continue;
      if (grpc::Status s = WriteEvent(std::move(event), request->split_events(), writer); !s.ok()) {
        return s;
      }
    }
  }
  return grpc::Status(grpc::StatusCode::CANCELLED,
                      context_.draining.load() ? "server shutting down" : "cancelled");
}

// ---------------------------------------------------------------------------------------------
// Trajectory

namespace {

// The trajectory's poses of `robot_id`'s scans (empty: every robot's) into `response`: the
// results (not pending) at the answered version, then the scans without one as RECEIVED, sorted
// by session and seq.
void AppendPoses(const std::vector<storage::RegistrationRecord>& results,
                 const std::vector<storage::ScanRecord>& scans, const std::string& robot_id,
                 v1::Trajectory* response) {
  // The results carry neither the sensor kind nor the uploaded odometry (their guess is the
  // re-anchored one); the scans (listed after them, so a superset) do.
  std::map<std::tuple<std::string, uint64_t>, const storage::ScanRecord*> by_seq;
  for (const storage::ScanRecord& scan : scans) {
    by_seq[std::make_tuple(scan.session_name, scan.seq)] = &scan;
  }
  std::vector<std::tuple<std::string, uint64_t>> with_result;
  with_result.reserve(results.size());
  for (const storage::RegistrationRecord& r : results) {
    if (!robot_id.empty() && r.robot_name != robot_id) continue;
    if (r.status == storage::RegistrationStatus::kPending) continue;
    with_result.emplace_back(r.session_name, r.seq);
    const auto it = by_seq.find(with_result.back());
    const storage::ScanRecord* scan = it != by_seq.end() ? it->second : nullptr;
    v1::TrajectoryPose* pose = response->add_poses();
    // Scans are never deleted, so `scan` is there; without it the guess is all there is.
    RegistrationToProto(r, scan != nullptr ? scan->odom_pose : r.guess, pose);
    if (scan != nullptr) pose->set_sensor_kind(static_cast<v1::SensorKind>(scan->sensor_kind));
  }
  std::sort(with_result.begin(), with_result.end());
  for (const storage::ScanRecord& scan : scans) {
    if (!robot_id.empty() && scan.robot_name != robot_id) continue;
    if (std::binary_search(with_result.begin(), with_result.end(),
                           std::make_tuple(scan.session_name, scan.seq))) {
      continue;
    }
    PendingToProto(scan, response->add_poses());
  }
  auto* poses = response->mutable_poses();
  std::sort(poses->begin(), poses->end(),
            [](const v1::TrajectoryPose& a, const v1::TrajectoryPose& b) {
              if (a.session_id() != b.session_id()) return a.session_id() < b.session_id();
              return a.seq() < b.seq();
            });
}

}  // namespace

grpc::Status QueryService::GetTrajectoryNow(grpc::ServerContextBase* /*context*/,
                                            const v1::GetTrajectoryRequest* request,
                                            v1::Trajectory* response) {
  if (absl::Status s = engine::ValidateName(request->map_id(), "map_id"); !s.ok())
    return ToGrpcStatus(s);
  if (!request->session_id().empty()) {
    if (absl::Status s = engine::ValidateSessionId(request->session_id(), "session_id"); !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  if (!request->robot_id().empty()) {
    if (absl::Status s = engine::ValidateName(request->robot_id(), "robot_id"); !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  absl::StatusOr<MapAt> at = ResolveMap(request->map_id(), request->version());
  if (!at.ok()) return ToGrpcStatus(at.status());
  engine::QueryReaderPool::Lease store = pool_->Acquire();
  // Results first, then the scans: a scan registered in between is listed as pending, which it
  // was at the answered version.
  absl::StatusOr<std::vector<storage::RegistrationRecord>> results =
      store->GetRegistrations(request->map_id(), request->session_id(), at->version);
  if (!results.ok()) return ToGrpcStatus(results.status());
  absl::StatusOr<std::vector<storage::ScanRecord>> scans =
      store->ListScans(request->map_id(), request->session_id(), /*with_payload=*/false);
  if (!scans.ok()) return ToGrpcStatus(scans.status());
  AppendPoses(*results, *scans, request->robot_id(), response);
  response->set_map_id(request->map_id());
  response->set_version(at->version);
  return grpc::Status::OK;
}

}  // namespace hybridmap::service
