// Voxel-grid downsampling with centroids, in plain C++ (no PCL): used by the preprocessing, the
// local map and the tile binning. Grids are aligned to the frame's origin: voxel (i, j, k) covers
// [i·leaf, (i+1)·leaf) on x, likewise y and z, so two clouds downsampled with the same leaf agree.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_VOXEL_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_VOXEL_H_

#include <Eigen/Core>
#include <cstdint>

#include "core/point_cloud.h"

namespace hybridmap::mapping {

// Coordinates are packed 21 bits per axis: |p| / leaf must stay below 2^20 (at a 2 cm leaf,
// ±20 km). Points beyond are dropped by VoxelDownsample.
inline constexpr int64_t kMaxVoxelIndex = (int64_t{1} << 20) - 1;

// The packed key of the voxel holding `p`, or -1 when it is out of the representable range.
int64_t VoxelKeyOf(const Eigen::Vector3f& p, float inv_leaf);

// One point per occupied voxel: the centroid of the points in it (intensity averaged too when
// present). `leaf_m` > 0. Output order: by voxel key (deterministic). Non-finite points are
// dropped. `counts`, when not null, receives how many input points each output point stands for.
core::PointCloud VoxelDownsample(const core::PointCloud& cloud, double leaf_m,
                                 std::vector<uint32_t>* counts = nullptr);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_VOXEL_H_
