// hybridmap.v1.Query: reading the map at a version. See proto/hybridmap/v1/query.proto and
// docs/query.md (limits, error codes, cache, watch semantics).
//
// Every answer is computed at one committed version, resolved once per call (0 = the latest) and
// named in the answer. Versions are immutable in the copy-on-write store, so the several store
// reads of one answer (each on a leased read-only connection) all see that version; a compaction
// racing a call makes it fail with OUT_OF_RANGE, never mix versions.
//
// Thread safety: handlers run concurrently on gRPC threads. Store connections are leased from a
// pool and never held while writing to the network; the tile cache and the watch hub are
// internally synchronised.
#ifndef HYBRIDMAP_SERVICE_QUERY_SERVICE_H_
#define HYBRIDMAP_SERVICE_QUERY_SERVICE_H_

#include <chrono>
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/hybrid_map.h"
#include "engine/localizer.h"
#include "engine/reader_pool.h"
#include "engine/service_context.h"
#include "engine/tile_cache.h"
#include "engine/watch_hub.h"
#include "hybridmap/v1/query.grpc.pb.h"
#include "service/access_control.h"
#include "service/query_lane.h"

namespace hybridmap::service {

struct QueryServiceOptions {
  // Where the service's own read-only connections come from; null: share context->reader.
  std::shared_ptr<const storage::MapStoreBackend> store;
  int reader_connections = engine::kDefaultQueryReaders;
  size_t tile_cache_bytes = engine::kDefaultTileCacheBytes;
  std::chrono::milliseconds watch_poll_interval = engine::kDefaultWatchPollInterval;
  // Every RPC but WatchMap runs on the query lane (see query_lane.h): below the map writer's CPU
  // priority, at most lane.threads at once.
  QueryLaneOptions lane;
  // Every call passes it first (not owned; null: authentication off).
  const AccessControl* access = nullptr;
};

// GetTile, GetTiles, QueryRegion and the streamed forms of the big answers (*Stream: the unary
// answer in pages, answer_pages.h) use gRPC's callback API (a write reactor per call whose steps
// run on the query lane: no gRPC thread waits for the lane), the other RPCs the sync API. GetTile,
// GetTiles and QueryRegion are raw methods (requests and messages as grpc::ByteBuffer, parsed and
// encoded here): their tile parts go out without copying the payload (tile_encoding.h).
using QueryServiceBase = v1::Query::WithRawCallbackMethod_GetTile<
    v1::Query::WithRawCallbackMethod_GetTiles<v1::Query::WithRawCallbackMethod_QueryRegion<
        v1::Query::WithCallbackMethod_ListTilesStream<v1::Query::WithCallbackMethod_GetDiffStream<
            v1::Query::WithCallbackMethod_GetOccupancyGridStream<
                v1::Query::WithCallbackMethod_ListObjectsStream<
                    v1::Query::WithCallbackMethod_GetTrajectoryStream<v1::Query::Service>>>>>>>>;

class QueryService final : public QueryServiceBase {
 public:
  // Opens the reader connections. UNAVAILABLE/INTERNAL when the database cannot be opened.
  static absl::StatusOr<std::unique_ptr<QueryService>> Create(engine::ServiceContext* context,
                                                              const QueryServiceOptions& options);
  // Shares context->reader (one connection), default cache.
  explicit QueryService(engine::ServiceContext* context);

  grpc::Status ListTiles(grpc::ServerContext* context, const v1::ListTilesRequest* request,
                         v1::ListTilesResponse* response) override;
  // A v1::GetTileRequest, streaming v1::TilePart messages (GetTiles of one key).
  grpc::ServerWriteReactor<grpc::ByteBuffer>* GetTile(grpc::CallbackServerContext* context,
                                                      const grpc::ByteBuffer* request) override;
  // A v1::GetTilesRequest, streaming v1::TilePart messages.
  grpc::ServerWriteReactor<grpc::ByteBuffer>* GetTiles(grpc::CallbackServerContext* context,
                                                       const grpc::ByteBuffer* request) override;
  // A v1::QueryRegionRequest, streaming v1::RegionMessage messages.
  grpc::ServerWriteReactor<grpc::ByteBuffer>* QueryRegion(grpc::CallbackServerContext* context,
                                                          const grpc::ByteBuffer* request) override;
  grpc::Status GetDiff(grpc::ServerContext* context, const v1::GetDiffRequest* request,
                       v1::MapDiff* response) override;
  grpc::Status WatchMap(grpc::ServerContext* context, const v1::WatchMapRequest* request,
                        grpc::ServerWriter<v1::MapEvent>* writer) override;
  grpc::Status GetOccupancyGrid(grpc::ServerContext* context,
                                const v1::GetOccupancyGridRequest* request,
                                v1::OccupancyGrid* response) override;
  grpc::Status ListObjects(grpc::ServerContext* context, const v1::ListObjectsRequest* request,
                           v1::ListObjectsResponse* response) override;
  grpc::Status GetModel(grpc::ServerContext* context, const v1::GetModelRequest* request,
                        v1::Model* response) override;
  grpc::Status GetTrajectory(grpc::ServerContext* context, const v1::GetTrajectoryRequest* request,
                             v1::Trajectory* response) override;
  // Global localisation of one scan (query_localize.cc); the map's grid per (map, points
  // content) is built on the first call and kept in a small cache.
  grpc::Status Localize(grpc::ServerContext* context, const v1::LocalizeRequest* request,
                        v1::LocalizeResponse* response) override;
  // The unary answers above in pages of about kPageBytes (answer_pages.h); each computes the whole
  // answer on its first step (every check and error before the first page).
  grpc::ServerWriteReactor<v1::ListTilesResponse>* ListTilesStream(
      grpc::CallbackServerContext* context, const v1::ListTilesRequest* request) override;
  grpc::ServerWriteReactor<v1::MapDiff>* GetDiffStream(grpc::CallbackServerContext* context,
                                                       const v1::GetDiffRequest* request) override;
  // Pieces of at most kPageBytes cells (OccupancyGrid.cells_offset).
  grpc::ServerWriteReactor<v1::OccupancyGrid>* GetOccupancyGridStream(
      grpc::CallbackServerContext* context, const v1::GetOccupancyGridRequest* request) override;
  grpc::ServerWriteReactor<v1::ListObjectsResponse>* ListObjectsStream(
      grpc::CallbackServerContext* context, const v1::ListObjectsRequest* request) override;
  grpc::ServerWriteReactor<v1::Trajectory>* GetTrajectoryStream(
      grpc::CallbackServerContext* context, const v1::GetTrajectoryRequest* request) override;

  engine::TileCacheStats cache_stats() const { return cache_.stats(); }
  QueryLaneStats lane_stats() const { return lane_->stats(); }
  // Lets a committer wake watchers at once (otherwise they see a commit one poll interval late).
  engine::WatchHub& watch_hub() { return *hub_; }
  // `map` was deleted (engine::MapLifecycle::OnDeleted): its cached tiles and localisation
  // grids go, and its watchers end with NOT_FOUND.
  void ForgetMap(const std::string& map) {
    cache_.Forget(map);
    grids_.Forget(map);
    hub_->Forget(map);
  }

 private:
  QueryService(engine::ServiceContext* context, std::unique_ptr<engine::QueryReaderPool> pool,
               const QueryServiceOptions& options);

  // The handlers' bodies, run on the query lane by the overrides above: the whole answer, whatever
  // its size (the unary overrides check that it fits one message, the *Stream ones page it).
  grpc::Status ListTilesNow(grpc::ServerContextBase* context, const v1::ListTilesRequest* request,
                            v1::ListTilesResponse* response);
  // The streamed answers, one message per Next (see MessageSource in lane_reactor.h); tile parts
  // encoded (grpc::ByteBuffer, the payload by reference).
  class TilesSource;
  class GetTileSource;
  class RegionSource;
  class GridSource;
  grpc::Status GetDiffNow(grpc::ServerContextBase* context, const v1::GetDiffRequest* request,
                          v1::MapDiff* response);
  // one_message: RESOURCE_EXHAUSTED (naming the stream) for a grid whose cells alone are over the
  // message limit, before any work.
  grpc::Status GetOccupancyGridNow(grpc::ServerContextBase* context,
                                   const v1::GetOccupancyGridRequest* request,
                                   v1::OccupancyGrid* response, bool one_message);
  grpc::Status ListObjectsNow(grpc::ServerContextBase* context,
                              const v1::ListObjectsRequest* request,
                              v1::ListObjectsResponse* response);
  grpc::Status GetModelNow(grpc::ServerContext* context, const v1::GetModelRequest* request,
                           v1::Model* response);
  grpc::Status GetTrajectoryNow(grpc::ServerContextBase* context,
                                const v1::GetTrajectoryRequest* request, v1::Trajectory* response);
  grpc::Status LocalizeNow(grpc::ServerContextBase* context, const v1::LocalizeRequest* request,
                           v1::LocalizeResponse* response);

  // OK when access_ lets the call use `map_id` (MethodRules()); the refusal otherwise.
  absl::Status Allowed(const grpc::ServerContextBase& context, absl::string_view method,
                       absl::string_view map_id) const;
  // WatchMap's admission: Allowed, then the token's watcher quota (AccessOptions::
  // max_watchers_per_token; the handle holds its place; a refusal carries the retry hint).
  absl::StatusOr<std::shared_ptr<void>> OpenWatch(grpc::ServerContext& context,
                                                  absl::string_view map_id) const;
  // The same for a raw method: its map_id parsed from `raw` (INVALID_ARGUMENT: it does not parse).
  template <typename Request>
  absl::Status AllowedRaw(const grpc::ServerContextBase& context, absl::string_view method,
                          const grpc::ByteBuffer& raw) const;

  // A map and the version one answer is computed at.
  struct MapAt {
    storage::MapRecord map;
    storage::VersionRange range;
    core::Version version = 0;
  };
  // One read snapshot of a map (one SQLite read transaction: the map, its versions and every read
  // made through it) on a leased connection, and the version resolved in it. Short-lived: never
  // held while writing to the network, and no other lease is taken while it lives (a pool of one
  // connection would deadlock).
  struct MapRead {
    engine::QueryReaderPool::Lease store;
    std::unique_ptr<storage::MapStore::ReadSnapshot> snapshot;  // ends before the lease
    MapAt at;
  };
  absl::StatusOr<MapRead> BeginRead(const std::string& map_id, int64_t requested,
                                    const char* field = "version");
  // BeginRead's map and version, the snapshot ended.
  absl::StatusOr<MapAt> ResolveMap(const std::string& map_id, int64_t requested,
                                   const char* field = "version");
  // Tiles of `layers` at (lod, version) within a checked `bbox` (null: the whole map), ordered by
  // layer then index; RESOURCE_EXHAUSTED above kMaxListedTiles. ListLayers reads in a snapshot of
  // its own, ListLayersIn in `snapshot`.
  absl::StatusOr<std::vector<storage::TileInfo>> ListLayers(const MapAt& at,
                                                            const std::vector<core::Layer>& layers,
                                                            int lod, const v1::BoundingBox* bbox);
  absl::StatusOr<std::vector<storage::TileInfo>> ListLayersIn(
      storage::MapStore::ReadSnapshot& snapshot, const MapAt& at,
      const std::vector<core::Layer>& layers, int lod, const v1::BoundingBox* bbox);
  // The tile `info` describes at `version`, from the cache or the store (read in `snapshot` when
  // given, else on a connection leased for it).
  absl::StatusOr<std::shared_ptr<const storage::TileData>> FetchTile(
      const std::string& map, const storage::TileInfo& info, core::Version version,
      storage::MapStore::ReadSnapshot* snapshot = nullptr);
  // Calls `visit` for every part of `tiles` at `at.version`, in order; a non-OK status from it
  // (or a cancelled call) stops the walk and is returned.
  absl::Status VisitParts(
      grpc::ServerContextBase* context, const MapAt& at,
      const std::vector<storage::TileInfo>& tiles,
      const std::function<absl::Status(const storage::TileInfo&, const storage::TilePart&)>& visit);
  // The objects of the objects-layer `tiles` at `at.version`, in tile order. DATA_LOSS when a
  // part does not decode, RESOURCE_EXHAUSTED above kMaxListedObjects.
  absl::StatusOr<std::vector<core::ObjectInstance>> ReadObjects(
      grpc::ServerContextBase* context, const MapAt& at,
      const std::vector<storage::TileInfo>& tiles);
  // GetDiff's object changes between `from` and `to`, by id, into `response`: the objects of the
  // objects tiles that differ (over the whole map, so that an object moving into `bbox` is
  // CHANGED, not ADDED), kept when their position at either version is inside `bbox` (null: all).
  // RESOURCE_EXHAUSTED beyond `limit` changes.
  grpc::Status DiffObjects(grpc::ServerContextBase* context, const MapAt& from, const MapAt& to,
                           const v1::BoundingBox* bbox, size_t limit, v1::MapDiff* response);
  // The global-search grid of the map's LOD 0 points at `at.version`, from the cache (keyed by
  // the tiles' content, engine::PointsContentKey) or built (then cached; *built set). DATA_LOSS for
  // a tile that does not decode.
  absl::StatusOr<std::shared_ptr<const mapping::GlobalGrid>> LocalizeGrid(
      grpc::ServerContextBase* context, const MapAt& at, bool* built);
  engine::ServiceContext& context_;
  std::unique_ptr<engine::QueryReaderPool> pool_;
  engine::TileCache cache_;
  std::unique_ptr<engine::WatchHub> hub_;
  const engine::LocalizerOptions localizer_;
  engine::GlobalGridCache grids_{localizer_.cached_grids};
  // Last: its threads stop (after the calls in flight) before the members they use go.
  std::unique_ptr<QueryLane> lane_;
  const AccessControl& access_;
};

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_QUERY_SERVICE_H_
