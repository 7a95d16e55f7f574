#include "client/hybrid_layers.h"

#include "absl/strings/str_cat.h"
#include "core/hybrid_codec.h"

namespace hybridmap::client {

absl::StatusOr<FetchedHybridMap> FetchHybridLayers(Client& client, const std::string& map_id,
                                                   int64_t version,
                                                   const std::vector<core::Layer>& layers) {
  FetchedHybridMap out;
  out.version = version;
  for (core::Layer layer : layers) {
    TileQuery query;
    query.map_id = map_id;
    query.layer = layer;
    query.lod = 0;
    query.version = out.version;
    absl::StatusOr<TileList> list = client.ListTiles(query);
    if (!list.ok()) return list.status();
    out.version = list->version;  // every layer at the version the first answer resolved
    for (const TileInfo& info : list->tiles) {
      absl::StatusOr<Tile> tile = client.GetTile(map_id, info.key, out.version);
      if (!tile.ok()) return tile.status();
      ++out.tiles;
      for (size_t i = 0; i < tile->parts.size(); ++i) {
        const TilePartData& part = tile->parts[i];
        (layer == core::Layer::kClusters ? out.cluster_stored_bytes : out.stored_bytes) +=
            part.data.size();
        if (part.codec != core::kHybridCodecName) {
          return absl::UnimplementedError(absl::StrCat("tile ", info.key.ToString(), " part ", i,
                                                       ": codec \"", part.codec, "\" is not ",
                                                       core::kHybridCodecName));
        }
        if (absl::Status s = core::DecodeHybridPayload(part.data, {}, &out.map); !s.ok()) {
          return absl::Status(
              s.code(), absl::StrCat("tile ", info.key.ToString(), " part ", i, ": ", s.message()));
        }
      }
    }
  }
  return out;
}

}  // namespace hybridmap::client
