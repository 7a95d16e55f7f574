// The first paper's size report: raw registered cloud → downsampled → hybrid map, in bytes as
// the map would be held uncompressed (the stored, Draco-compressed sizes are reported beside it
// by `hybridmap map stats`). One definition for the pass's benchmark and the CLI.
//
// What a layer costs (docs/hybrid.md, "Size"):
//   point of a cloud      3 float32 (12 B), + 1 float32 with intensity
//   plane                 id (u64), kind (u8), 4 float64; each inlier 2 float32 in the plane's
//                         frame (the pass projects inliers onto their plane, so the third
//                         coordinate is the plane's); each outline vertex 2 float32 likewise
//   object                its id, model id and class strings, pose (7 float64), size, box
//                         (9 float64), confidence and fitness (2 float64), cluster id (u64)
//   mesh                  ids (2 u64), 3 float32 a vertex, 3 int32 a triangle
// The hybrid map = structure + objects + meshes. Clusters are the pass's intermediate data
// (what recognition and meshing worked on; every cluster is an object or a mesh too): counted
// apart, not in the hybrid map, as in the paper.
#ifndef HYBRIDMAP_CORE_HYBRID_SIZE_H_
#define HYBRIDMAP_CORE_HYBRID_SIZE_H_

#include <cstddef>
#include <string>

#include "core/hybrid_map.h"

namespace hybridmap::core {

struct HybridSizeReport {
  size_t raw_points = 0, raw_bytes = 0;
  size_t downsampled_points = 0, downsampled_bytes = 0;
  size_t planes = 0, inlier_points = 0, outline_points = 0;
  size_t inlier_bytes = 0, outline_bytes = 0, structure_bytes = 0;  // structure ⊇ the two
  size_t objects = 0, object_bytes = 0;
  size_t meshes = 0, mesh_vertices = 0, mesh_triangles = 0, mesh_bytes = 0;
  size_t clusters = 0, cluster_points = 0, cluster_bytes = 0;
  size_t hybrid_bytes = 0;  // structure + objects + meshes
  double RawToHybridRatio() const {
    return hybrid_bytes == 0 ? 0.0 : static_cast<double>(raw_bytes) / hybrid_bytes;
  }
  double RawToDownsampledRatio() const {
    return downsampled_bytes == 0 ? 0.0 : static_cast<double>(raw_bytes) / downsampled_bytes;
  }
};

HybridSizeReport ComputeHybridSizeReport(size_t raw_points, bool raw_has_intensity,
                                         size_t downsampled_points, const HybridMap& map);
// Multi-line human-readable form, one line per layer (what `hybridmap map stats` prints).
std::string FormatHybridSizeReport(const HybridSizeReport& report);

}  // namespace hybridmap::core

#endif  // HYBRIDMAP_CORE_HYBRID_SIZE_H_
