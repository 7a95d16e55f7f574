// Free-space evidence for the 3D map: which voxels later scans saw through. No PCL here.
//
// A moving thing (a person walking by, another robot of the fleet) leaves its points in every
// scan that saw it; accumulated, they are a trail through the map. A static surface is never
// seen through. So, per map, a sparse voxel set (`voxel_m`, 10 cm) counts for every voxel the
// distinct scans that hit it (a point of the scan ends in it) and the distinct scans whose rays
// passed through it (OctoMap-style ray clearing, counts instead of log-odds). A voxel passed
// through by at least `min_pass_scans` scans and by at least `pass_hit_ratio` × the scans that hit
// it is *free*: its map points are a trail and leave the tiles (engine/map_worker.cc). One pass
// against one hit is enough by default: the passes that count are strict (below), and a person
// is often seen through only once before the robot leaves, the robot's own later views being
// shadowed by the person walking ahead of it.
//
// What keeps static surfaces (the hazards of ray clearing):
// - A ray clears only voxels it passes *through*, up to `end_margin_m` + `end_margin_per_m` ×
//   range before its end: a ray that ends on or before a surface never clears it, so an object
//   seen from one side only stays. The range-proportional part covers rays grazing a floor or a
//   wall towards their end point (at range R from a sensor h above the floor the ray is within
//   5 cm of it for the last 0.05·R/h metres).
// - A scan does not clear a voxel it hits itself, nor one next to a voxel it hits: its rays that
//   pass there are grazing a surface it sees (the back edge of a desk's top, a cabinet's side
//   seen edge-on). So a trail within a voxel of a static surface (a person's feet on the floor)
//   is not cleared.
// - A ray counts as passing through a voxel only where it crosses the plane of the voxel's hits
//   (fitted to their moments) within `pass_radius_m` of their centroid, before its clearing end;
//   where the hits are no plane (a few points, an edge), only where it passes within
//   `sparse_pass_radius_m` of their centroid (about the sensor's noise); through a voxel without
//   hits, within `pass_radius_m` of its centre. A ray beside a surface, parallel to it a few
//   centimetres off (a cabinet's side seen edge-on, a wall along a corridor), is no evidence.
// - Rays are walked from the scan's end voxels, one ray per voxel the scan hit (the centroid of
//   its points there), at most `max_rays_per_scan` of them, at most `max_ray_m` long.
//
// Thread safety: none; one per map, driven by the map's worker thread.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_FREE_SPACE_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_FREE_SPACE_H_

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "core/point_cloud.h"

namespace hybridmap::mapping {

struct FreeSpaceOptions {
  double voxel_m = 0.10;                // evidence voxel edge
  double max_ray_m = 12.0;              // rays are walked at most this far from the sensor
  double end_margin_m = 0.20;           // a ray clears nothing within this of its end ...
  double end_margin_per_m = 0.10;       // ... plus this × the ray's length (grazing surfaces)
  double pass_radius_m = 0.05;          // a ray crossing the hits' plane this near their centroid
  double sparse_pass_radius_m = 0.015;  // a ray this near the centroid of hits that are no plane
  double min_sensor_distance_m = 0.3;   // nor within this of the sensor (its own robot)
  int min_pass_scans = 2;               // a voxel is free only when this many scans saw through it
  double pass_hit_ratio = 1.0;          // ... and more than ratio × the scans that hit it
  int max_rays_per_scan = 20000;        // end voxels beyond this are walked with a stride
};

// OK when the lengths are positive and ordered (sparse_pass_radius_m ≤ pass_radius_m ≤ voxel_m,
// voxel_m < max_ray_m), the margins ≥ 0, end_margin_per_m < 1, min_pass_scans ≥ 1, pass_hit_ratio ≥
// 0, max_rays_per_scan ≥ 1.
absl::Status ValidateFreeSpaceOptions(const FreeSpaceOptions& options);

class FreeSpaceMap {
 public:
  static absl::StatusOr<std::unique_ptr<FreeSpaceMap>> Create(const FreeSpaceOptions& options);
  ~FreeSpaceMap();
  FreeSpaceMap(const FreeSpaceMap&) = delete;
  FreeSpaceMap& operator=(const FreeSpaceMap&) = delete;

  // One registered scan: `points` in the map frame, seen from `sensor_origin` (map frame). Its
  // hits are counted first, then its rays. Voxels whose state becomes or stays free through this
  // scan are remembered for TakeChangedFree().
  void AddScan(const core::PointCloud& points, const Eigen::Vector3d& sensor_origin);

  // Whether the voxel holding `p` is free (seen through; see the header comment).
  bool IsFree(const Eigen::Vector3f& p) const;

  // `cloud` without its points in free voxels (intensity kept in step). Sets *removed.
  core::PointCloud RemoveFree(const core::PointCloud& cloud, size_t* removed) const;

  // The voxels that became free since the last call, or that were hit while free (a scan's new
  // points there), as their lower and upper corners: where map points may have to go.
  struct Box {
    Eigen::Vector3d min, max;
  };
  std::vector<Box> TakeChangedFree();

  size_t voxel_count() const;
  size_t scans() const;
  const FreeSpaceOptions& options() const;

 private:
  struct Impl;
  explicit FreeSpaceMap(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_FREE_SPACE_H_
