// Tiles and versions: the keys of the versioned map store.
//
// A tile is an axis-aligned cube of the map frame, edge `tile_edge_m` (per map, default 8 m), at a
// level of detail: LOD 0 holds points at the map's leaf size, each coarser LOD a coarser voxel
// (kLodLeafFactor^lod × leaf). Tile (ix, iy, iz) covers [ix·edge, (ix+1)·edge) on x, likewise y, z.
#ifndef HYBRIDMAP_CORE_TILE_KEY_H_
#define HYBRIDMAP_CORE_TILE_KEY_H_

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <string>
#include <tuple>

namespace hybridmap::core {

// A committed state of a map. Version 0 is the empty map; every commit adds one.
using Version = int64_t;

// What a tile holds. Values are stored in the database: never renumber.
enum class Layer : uint8_t {
  kPoints = 0,     // registered points (Draco point cloud)
  kStructure = 1,  // floor, ceiling, walls
  kObjects = 2,    // recognised library objects
  kMeshes = 3,     // triangle meshes of unrecognised clusters
  kClusters = 4,   // Euclidean clusters
};
inline constexpr int kLayerCount = 5;
const char* LayerName(Layer layer);
// false for an unknown name
bool ParseLayer(const std::string& name, Layer* layer);

inline constexpr int kLodCount = 4;       // LOD 0..3
inline constexpr int kLodLeafFactor = 4;  // each LOD's voxel is 4× the previous one

struct TileKey {
  Layer layer = Layer::kPoints;
  int lod = 0;
  int32_t ix = 0;
  int32_t iy = 0;
  int32_t iz = 0;

  friend bool operator==(const TileKey& a, const TileKey& b) { return a.Tuple() == b.Tuple(); }
  friend bool operator!=(const TileKey& a, const TileKey& b) { return !(a == b); }
  friend bool operator<(const TileKey& a, const TileKey& b) { return a.Tuple() < b.Tuple(); }
  std::tuple<int, int, int32_t, int32_t, int32_t> Tuple() const {
    return {static_cast<int>(layer), lod, ix, iy, iz};
  }
  // "points/0/3_-1_0"
  std::string ToString() const;
};

// The tile that contains `p` (map frame, metres).
inline TileKey TileOf(const Eigen::Vector3d& p, double tile_edge_m, Layer layer, int lod) {
  TileKey key;
  key.layer = layer;
  key.lod = lod;
  key.ix = static_cast<int32_t>(std::floor(p.x() / tile_edge_m));
  key.iy = static_cast<int32_t>(std::floor(p.y() / tile_edge_m));
  key.iz = static_cast<int32_t>(std::floor(p.z() / tile_edge_m));
  return key;
}

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_TILE_KEY_H_
