// The rolling in-memory map registration matches against: voxel centroids at a fixed leaf, grouped
// in cubic blocks so a radius query touches only the blocks around its centre (cost independent of
// the map's size) and far blocks can be dropped whole. No PCL. Not thread-safe (one owner).
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_LOCAL_MAP_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_LOCAL_MAP_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "core/point_cloud.h"

namespace hybridmap::mapping {

class LocalMap {
 public:
  // `leaf_m` voxel edge, `block_m` block edge (a multiple of the leaf is not required).
  LocalMap(double leaf_m, double block_m);

  // Adds map-frame points seen from `origin` (the sensor, map frame): each voxel keeps the running
  // centroid of its points and the sum of their viewing directions (unit vectors to the sensor).
  void Insert(const std::vector<Eigen::Vector3f>& map_points, const Eigen::Vector3d& origin);
  // Voxel centroids within `radius_m` of `center` (map frame); `views`, when not null, receives
  // each one's mean viewing direction (mean of unit vectors to the sensors that saw it), for
  // back-face culling by the caller.
  core::PointCloud Extract(const Eigen::Vector3d& center, double radius_m,
                           std::vector<Eigen::Vector3f>* views = nullptr) const;
  // Drops every block whose centre is farther than `keep_radius_m` from `center`.
  void EvictFarFrom(const Eigen::Vector3d& center, double keep_radius_m);
  // Drops every block whose centre is farther than `keep_radius_m` from all of `centers` (the
  // latest poses of several robots).
  void EvictFarFrom(const std::vector<Eigen::Vector3d>& centers, double keep_radius_m);

  bool empty() const { return blocks_.empty(); }
  size_t voxel_count() const { return voxel_count_; }
  size_t block_count() const { return blocks_.size(); }

 private:
  struct Voxel {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Vector3f view_sum = Eigen::Vector3f::Zero();
    uint32_t count = 0;
  };
  // A block's voxels in insertion order, so Extract's output order (and every result computed
  // from it) does not depend on the heap: absl's hash tables salt their iteration order with
  // the table's address.
  struct Block {
    absl::flat_hash_map<int64_t, uint32_t> slot;  // voxel key → index into voxels
    std::vector<Voxel> voxels;
  };

  double leaf_m_;
  double block_m_;
  float inv_leaf_;
  float inv_block_;
  size_t voxel_count_ = 0;
  absl::flat_hash_map<int64_t, Block> blocks_;  // by packed block index (voxel.h's key)
};

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_LOCAL_MAP_H_
