#include "mapping/geometry/tiles.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "mapping/geometry/voxel.h"

namespace hybridmap::mapping {
namespace {

void Append(const core::PointCloud& from, core::PointCloud* to) {
  const bool to_had_points = !to->empty();
  const bool keep_intensity = from.has_intensity() && (!to_had_points || to->has_intensity());
  to->points.insert(to->points.end(), from.points.begin(), from.points.end());
  if (keep_intensity) {
    to->intensity.insert(to->intensity.end(), from.intensity.begin(), from.intensity.end());
  } else {
    to->intensity.clear();
  }
}

}  // namespace

absl::Status ValidateTileOptions(const TileOptions& options) {
  if (!(options.tile_edge_m > 0.0) || !(options.leaf_m > 0.0) ||
      !(options.leaf_m < options.tile_edge_m)) {
    return absl::InvalidArgumentError(absl::StrCat("tiles: need 0 < leaf_m (", options.leaf_m,
                                                   ") < tile_edge_m (", options.tile_edge_m, ")"));
  }
  if (options.lod_count < 1 || options.lod_count > 16 || options.lod_leaf_factor < 2) {
    return absl::InvalidArgumentError(absl::StrCat("tiles: lod_count ", options.lod_count,
                                                   " must be in [1, 16], lod_leaf_factor ",
                                                   options.lod_leaf_factor, " ≥ 2"));
  }
  return absl::OkStatus();
}

double LodLeafM(const TileOptions& options, int lod) {
  return options.leaf_m * std::pow(static_cast<double>(options.lod_leaf_factor), lod);
}

TileClouds BinIntoTiles(const core::PointCloud& map_points, const TileOptions& options, int lod) {
  const bool with_intensity =
      map_points.has_intensity() && map_points.intensity.size() == map_points.size();
  TileClouds raw;
  for (size_t i = 0; i < map_points.size(); ++i) {
    const Eigen::Vector3f& p = map_points.points[i];
    if (!p.allFinite()) continue;
    core::PointCloud& tile =
        raw[core::TileOf(p.cast<double>(), options.tile_edge_m, options.layer, lod)];
    tile.points.push_back(p);
    if (with_intensity) tile.intensity.push_back(map_points.intensity[i]);
  }
  const double leaf = LodLeafM(options, lod);
  for (auto& [key, cloud] : raw) cloud = VoxelDownsample(cloud, leaf);
  return raw;
}

TileClouds BinIntoTilesAllLods(const core::PointCloud& map_points, const TileOptions& options) {
  TileClouds all;
  // Each LOD from the previous (finer) one: the voxels nest since the factor is an integer.
  core::PointCloud level = map_points;
  for (int lod = 0; lod < options.lod_count; ++lod) {
    TileClouds tiles = BinIntoTiles(level, options, lod);
    level = core::PointCloud();
    for (auto& [key, cloud] : tiles) Append(cloud, &level);
    all.merge(tiles);
  }
  return all;
}

core::PointCloud MergeTile(const core::PointCloud& existing, const core::PointCloud& added,
                           const TileOptions& options, int lod) {
  core::PointCloud merged = existing;
  Append(added, &merged);
  return VoxelDownsample(merged, LodLeafM(options, lod));
}

}  // namespace hybridmap::mapping
