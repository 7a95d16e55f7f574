#include "mapping/registration/local_map.h"

#include <algorithm>
#include <cmath>

#include "mapping/geometry/voxel.h"

namespace hybridmap::mapping {
namespace {

// Inverse of voxel.h's packing for one axis.
int64_t UnpackAxis(int64_t key, int axis) {
  const int shift = 21 * (2 - axis);
  return ((key >> shift) & ((int64_t{1} << 21) - 1)) - (kMaxVoxelIndex + 1);
}

int64_t PackBlock(int64_t ix, int64_t iy, int64_t iz) {
  auto axis = [](int64_t i) { return i + kMaxVoxelIndex + 1; };
  return (axis(ix) << 42) | (axis(iy) << 21) | axis(iz);
}

}  // namespace

LocalMap::LocalMap(double leaf_m, double block_m)
    : leaf_m_(leaf_m),
      block_m_(block_m),
      inv_leaf_(static_cast<float>(1.0 / leaf_m)),
      inv_block_(static_cast<float>(1.0 / block_m)) {}

void LocalMap::Insert(const std::vector<Eigen::Vector3f>& map_points,
                      const Eigen::Vector3d& origin) {
  const Eigen::Vector3f o = origin.cast<float>();
  for (const Eigen::Vector3f& p : map_points) {
    const int64_t block_key = VoxelKeyOf(p, inv_block_);
    const int64_t voxel_key = VoxelKeyOf(p, inv_leaf_);
    if (block_key < 0 || voxel_key < 0) continue;
    Block& block = blocks_[block_key];
    const auto [slot, added] =
        block.slot.try_emplace(voxel_key, static_cast<uint32_t>(block.voxels.size()));
    if (added) {
      block.voxels.emplace_back();
      ++voxel_count_;
    }
    Voxel& voxel = block.voxels[slot->second];
    voxel.sum += p.cast<double>();
    voxel.view_sum += (o - p).normalized();
    ++voxel.count;
  }
}

core::PointCloud LocalMap::Extract(const Eigen::Vector3d& center, double radius_m,
                                   std::vector<Eigen::Vector3f>* views) const {
  core::PointCloud out;
  if (views != nullptr) views->clear();
  const double radius_sq = radius_m * radius_m;
  int64_t lo[3];
  int64_t hi[3];
  for (int axis = 0; axis < 3; ++axis) {
    lo[axis] = static_cast<int64_t>(std::floor((center[axis] - radius_m) / block_m_));
    hi[axis] = static_cast<int64_t>(std::floor((center[axis] + radius_m) / block_m_));
  }
  for (int64_t ix = lo[0]; ix <= hi[0]; ++ix) {
    for (int64_t iy = lo[1]; iy <= hi[1]; ++iy) {
      for (int64_t iz = lo[2]; iz <= hi[2]; ++iz) {
        const auto it = blocks_.find(PackBlock(ix, iy, iz));
        if (it == blocks_.end()) continue;
        for (const Voxel& voxel : it->second.voxels) {
          const Eigen::Vector3d centroid = voxel.sum / voxel.count;
          const Eigen::Vector3d to_center = center - centroid;
          if (to_center.squaredNorm() > radius_sq) continue;
          out.points.push_back(centroid.cast<float>());
          if (views != nullptr) views->push_back(voxel.view_sum / static_cast<float>(voxel.count));
        }
      }
    }
  }
  return out;
}

void LocalMap::EvictFarFrom(const Eigen::Vector3d& center, double keep_radius_m) {
  EvictFarFrom(std::vector<Eigen::Vector3d>{center}, keep_radius_m);
}

void LocalMap::EvictFarFrom(const std::vector<Eigen::Vector3d>& centers, double keep_radius_m) {
  const double keep_sq = keep_radius_m * keep_radius_m;
  for (auto it = blocks_.begin(); it != blocks_.end();) {
    const Eigen::Vector3d block_center(
        (static_cast<double>(UnpackAxis(it->first, 0)) + 0.5) * block_m_,
        (static_cast<double>(UnpackAxis(it->first, 1)) + 0.5) * block_m_,
        (static_cast<double>(UnpackAxis(it->first, 2)) + 0.5) * block_m_);
    const bool near = std::any_of(centers.begin(), centers.end(), [&](const Eigen::Vector3d& c) {
      return (block_center - c).squaredNorm() <= keep_sq;
    });
    if (!near) {
      voxel_count_ -= it->second.voxels.size();
      blocks_.erase(it++);
    } else {
      ++it;
    }
  }
}

}  // namespace hybridmap::mapping
