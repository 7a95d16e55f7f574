#include "service/query_map_info.h"

#include <algorithm>
#include <climits>
#include <vector>

#include "storage/map_store.h"

namespace hybridmap::service {

absl::Status FillMapContent(storage::MapStore& store, const std::string& map, v1::MapInfo* info) {
  absl::StatusOr<std::vector<storage::VersionRecord>> versions = store.ListVersions(map);
  if (!versions.ok()) return versions.status();
  const size_t listed = std::min(versions->size(), kMaxInfoVersions);
  for (size_t i = 0; i < listed; ++i) {
    const storage::VersionRecord& record = (*versions)[versions->size() - 1 - i];
    v1::VersionInfo* out = info->add_versions();
    out->set_version(record.version);
    out->set_cause(record.cause);
    out->set_created_ns(record.created_ns);
    out->set_tiles_put(record.tiles_put);
    out->set_tiles_removed(record.tiles_removed);
  }
  info->set_versions_omitted(versions->size() - listed);

  absl::StatusOr<storage::MapRecord> record = store.GetMap(map);
  if (!record.ok()) return record.status();
  const double edge = record->settings.tile_edge_m;
  const core::Version version = info->version();
  uint64_t tiles = 0, bytes = 0;
  for (int l = 0; l < core::kLayerCount; ++l) {
    const auto layer = static_cast<core::Layer>(l);
    for (int lod = 0; lod < core::kLodCount; ++lod) {
      absl::StatusOr<std::vector<storage::TileInfo>> listed_tiles =
          store.ListTiles(map, layer, lod, version);
      if (!listed_tiles.ok()) return listed_tiles.status();
      if (listed_tiles->empty()) continue;
      v1::LayerInfo* out = info->add_layers();
      out->set_layer(core::LayerName(layer));
      out->set_lod(static_cast<uint32_t>(lod));
      int32_t min[3] = {INT32_MAX, INT32_MAX, INT32_MAX},
              max[3] = {INT32_MIN, INT32_MIN, INT32_MIN};
      for (const storage::TileInfo& tile : *listed_tiles) {
        out->set_tiles(out->tiles() + 1);
        out->set_bytes(out->bytes() + tile.payload_bytes);
        out->set_points(out->points() + tile.point_count);
        const int32_t index[3] = {tile.key.ix, tile.key.iy, tile.key.iz};
        for (int a = 0; a < 3; ++a) {
          min[a] = std::min(min[a], index[a]);
          max[a] = std::max(max[a], index[a]);
        }
      }
      tiles += out->tiles();
      bytes += out->bytes();
      if (layer == core::Layer::kPoints && lod == 0) {
        info->mutable_bounds_min()->set_x(min[0] * edge);
        info->mutable_bounds_min()->set_y(min[1] * edge);
        info->mutable_bounds_min()->set_z(min[2] * edge);
        info->mutable_bounds_max()->set_x((max[0] + 1.0) * edge);
        info->mutable_bounds_max()->set_y((max[1] + 1.0) * edge);
        info->mutable_bounds_max()->set_z((max[2] + 1.0) * edge);
      }
    }
  }
  info->set_tiles(tiles);
  info->set_tile_bytes(bytes);
  return absl::OkStatus();
}

}  // namespace hybridmap::service
