// The map-content part of Admin.GetMapInfo (admin.proto fields 30..36): versions with cause and
// time, tiles per layer and LOD, bounds and bytes, all at the map's latest version.
#ifndef HYBRIDMAP_SERVICE_QUERY_MAP_INFO_H_
#define HYBRIDMAP_SERVICE_QUERY_MAP_INFO_H_

#include <cstddef>
#include <string>

#include "absl/status/status.h"
#include "hybridmap/v1/admin.pb.h"
#include "storage/map_store.h"

namespace hybridmap::service {

// Versions listed in MapInfo, newest first; older ones are counted in versions_omitted.
inline constexpr size_t kMaxInfoVersions = 1000;

// Fills the content fields of `info` at `info->version()` (which the caller has set).
absl::Status FillMapContent(storage::MapStore& store, const std::string& map, v1::MapInfo* info);

}  // namespace hybridmap::service

#endif  // HYBRIDMAP_SERVICE_QUERY_MAP_INFO_H_
