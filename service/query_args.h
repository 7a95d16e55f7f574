// Argument checks and limits of the Query service (query.proto): pure functions, no I/O. Every
// failure is an absl::Status naming the offending field, translated to gRPC once by the handler.
#ifndef HYBRIDMAP_SERVICE_QUERY_ARGS_H_
#define HYBRIDMAP_SERVICE_QUERY_ARGS_H_

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/tile_key.h"
#include "google/protobuf/repeated_field.h"
#include "hybridmap/v1/query.pb.h"
#include "storage/map_store.h"

namespace hybridmap::service {

// Documented limits (docs/query.md); exceeding one answers RESOURCE_EXHAUSTED.
inline constexpr size_t kMaxListedTiles = 100'000;  // ListTiles, QueryRegion tiles in region
inline constexpr size_t kMaxGetTilesKeys = 4096;    // GetTiles keys per call
inline constexpr uint64_t kMaxStreamBytes = uint64_t{256} << 20;  // GetTiles / QueryRegion payload
inline constexpr size_t kMaxKnownTiles = 100'000;                 // QueryRegion known tiles
inline constexpr size_t kMaxDiffChanges = 100'000;                // GetDiff changes
inline constexpr size_t kMaxWatchers = 64;                        // concurrent WatchMap streams
inline constexpr uint64_t kMaxGridCells = uint64_t{1} << 24;  // GetOccupancyGrid width · height
inline constexpr double kMaxGridRayCells = 2e9;     // cells visited by all rays of one grid
inline constexpr double kDefaultGridRangeM = 10.0;  // SR4000: 0..10 m
inline constexpr double kMaxGridRangeM = 100.0;
// What a GetOccupancyGrid whose answer does not fit one message is told.
inline constexpr char kGridStreamHint[] =
    "use GetOccupancyGridStream, which sends it in pieces (client::Client::GetOccupancyGrid and "
    "`hybridmap grid` do), or a coarser resolution_m or a smaller bbox";

// The layer a request with no layer asks for.
inline constexpr char kDefaultLayer[] = "points";

// Empty: the default layer. INVALID_ARGUMENT naming `field` for an unknown name.
absl::StatusOr<core::Layer> ParseLayerArg(const std::string& name, absl::string_view field);
// A list of layer names, each known and given once. Empty: `if_empty`.
absl::StatusOr<std::vector<core::Layer>> ParseLayersArg(
    const google::protobuf::RepeatedPtrField<std::string>& names, absl::string_view field,
    const std::vector<core::Layer>& if_empty);
// Every layer, in enum order.
std::vector<core::Layer> AllLayers();

absl::Status CheckLod(uint32_t lod, absl::string_view field);
// INVALID_ARGUMENT for a negative version (0 asks for the latest).
absl::Status CheckVersionArg(int64_t version, absl::string_view field = "version");
// Both corners present, finite, min <= max on every axis.
absl::Status CheckBox(const v1::BoundingBox& box);

// The tiles a checked box touches: tile i covers [i·edge, (i+1)·edge); a closed box whose max lies
// on a boundary also selects the tile starting there. Indices are clamped to int32.
storage::TileBox ToTileBox(const v1::BoundingBox& box, double tile_edge_m);
bool InTileBox(const core::TileKey& key, const storage::TileBox& box);

// The version a request is answered at: 0 = the latest; otherwise within [oldest, latest].
// OUT_OF_RANGE for a version never committed (above the latest) or folded by compaction (the
// message names the oldest readable version).
absl::StatusOr<core::Version> ResolveVersion(int64_t requested, const storage::VersionRange& range,
                                             const std::string& map, absl::string_view field);

// An empty key.layer means the default layer. INVALID_ARGUMENT naming `field`.
absl::StatusOr<core::TileKey> TileKeyArg(const v1::TileKey& proto, absl::string_view field);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_QUERY_ARGS_H_
