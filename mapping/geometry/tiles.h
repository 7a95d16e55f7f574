// Binning map-frame points into tiles (core::TileKey) at every level of detail. No PCL here: the
// storage layer and the service include this header cheaply.
//
// LOD l keeps one point per voxel of edge leaf_m · lod_leaf_factor^l (defaults: 2 cm, 8 cm, 32 cm,
// 1.28 m). Points are binned into tiles first and downsampled per tile, so every output point lies
// inside its tile even when the tile edge is not a multiple of the LOD's leaf.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_TILES_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_TILES_H_

#include <map>

#include "absl/status/status.h"
#include "core/point_cloud.h"
#include "core/tile_key.h"

namespace hybridmap::mapping {

struct TileOptions {
  double tile_edge_m = 8.0;                    // cube edge of one tile
  double leaf_m = 0.02;                        // LOD 0 voxel: the map's leaf size
  int lod_count = core::kLodCount;             // LODs 0 .. lod_count-1 (at least 4)
  int lod_leaf_factor = core::kLodLeafFactor;  // each LOD's voxel is this × the previous one
  core::Layer layer = core::Layer::kPoints;
};
// OK when edge, leaf > 0, leaf < edge, lod_count in [1, 16], lod_leaf_factor ≥ 2.
absl::Status ValidateTileOptions(const TileOptions& options);

// Voxel edge of `lod` in metres.
double LodLeafM(const TileOptions& options, int lod);

// Map-frame points per tile at one LOD, voxel-downsampled at that LOD's leaf (centroids,
// intensity averaged when present). Empty tiles are absent.
using TileClouds = std::map<core::TileKey, core::PointCloud>;
TileClouds BinIntoTiles(const core::PointCloud& map_points, const TileOptions& options, int lod);

// The same for every LOD 0 .. lod_count-1, in one map (keys differ by lod).
TileClouds BinIntoTilesAllLods(const core::PointCloud& map_points, const TileOptions& options);

// A tile's new content after a commit adds `added` to `existing` (both already in this tile):
// concatenated and downsampled again at `lod`'s leaf. Centroids of centroids: a voxel already in
// the tile moves toward the new points by their share of the merged voxel.
core::PointCloud MergeTile(const core::PointCloud& existing, const core::PointCloud& added,
                           const TileOptions& options, int lod);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_TILES_H_
