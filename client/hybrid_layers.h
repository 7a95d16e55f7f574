// The hybrid layers of a map (structure, objects, meshes, clusters) read through the Query
// service and decoded (core/hybrid_codec.h): what the CLI's exports and the web gateway show.
#ifndef HYBRIDMAP_CLIENT_HYBRID_LAYERS_H_
#define HYBRIDMAP_CLIENT_HYBRID_LAYERS_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/client.h"
#include "core/hybrid_map.h"
#include "core/tile_key.h"

namespace hybridmap::client {

struct FetchedHybridMap {
  core::HybridMap map;
  int64_t version = 0;        // the version read (0 asked = latest, resolved)
  uint64_t stored_bytes = 0;  // encoded bytes of the tiles read, clusters not included
  uint64_t cluster_stored_bytes = 0;
  uint64_t tiles = 0;
};

// The hybrid layers in `layers` of `map_id` at `version` (0: latest, resolved by the first
// answer; every layer at that version), LOD 0. The server's status, or UNIMPLEMENTED / the
// codec's error naming the tile when a part does not decode.
absl::StatusOr<FetchedHybridMap> FetchHybridLayers(Client& client, const std::string& map_id,
                                                   int64_t version,
                                                   const std::vector<core::Layer>& layers);

}  // namespace hybridmap::client

#endif  // HYBRIDMAP_CLIENT_HYBRID_LAYERS_H_
