// Validation of HybridOptions and the derived minimum cluster size. No PCL.
#include <algorithm>
#include <cmath>

#include "absl/strings/str_format.h"
#include "mapping/hybrid/pass.h"

namespace hybridmap::mapping {
namespace {

absl::Status CheckRange(const char* field, double value, double lo, double hi) {
  if (!std::isfinite(value) || value < lo || value > hi) {
    return absl::InvalidArgumentError(
        absl::StrFormat("hybrid option %s = %g is outside [%g, %g]", field, value, lo, hi));
  }
  return absl::OkStatus();
}

// Every numeric option within its allowed range (the first one outside named), in the order
// of HybridOptions.
absl::Status CheckRanges(const HybridOptions& o) {
  struct Check {
    const char* field;
    double value, lo, hi;
  };
  const Check checks[] = {
      {"leaf_m", o.leaf_m, 0.005, 0.5},
      {"plane_distance_m", o.plane_distance_m, 0.002, 0.5},
      {"plane_angle_tolerance_rad", o.plane_angle_tolerance_rad, 1e-4, 0.5},
      {"ransac_max_iterations", static_cast<double>(o.ransac_max_iterations), 10, 1e6},
      {"max_map_tilt_rad", o.max_map_tilt_rad, 0.0, 0.6},
      {"plane_merge_distance_m", o.plane_merge_distance_m, 0.0, 1.0},
      {"plane_merge_angle_rad", o.plane_merge_angle_rad, 0.0, 0.5},
      {"min_floor_area_m2", o.min_floor_area_m2, 0.0, 1e6},
      {"max_points_below_floor_fraction", o.max_points_below_floor_fraction, 0.0, 1.0},
      {"floor_band_m", o.floor_band_m, 0.0, 5.0},
      {"ceiling_band_m", o.ceiling_band_m, 0.0, 5.0},
      {"ceiling_region_m", o.ceiling_region_m, 0.5, 1000.0},
      {"min_ceiling_height_m", o.min_ceiling_height_m, 0.0, 100.0},
      {"min_wall_inliers", static_cast<double>(o.min_wall_inliers), 3, 1e8},
      {"min_wall_height_m", o.min_wall_height_m, 0.0, 100.0},
      {"min_wall_length_m", o.min_wall_length_m, 0.0, 1000.0},
      {"wall_top_below_ceiling_m", o.wall_top_below_ceiling_m, 0.0, 100.0},
      {"wall_connect_cell_m", o.wall_connect_cell_m, 0.01, 10.0},
      {"max_walls", static_cast<double>(o.max_walls), 0, 10000},
      {"plane_inlier_leaf_m", o.plane_inlier_leaf_m, 0.0, 5.0},
      {"outline_alpha_m", o.outline_alpha_m, 0.0, 100.0},
      {"cluster_tolerance_m", o.cluster_tolerance_m, 0.001, 5.0},
      {"min_cluster_points", static_cast<double>(o.min_cluster_points), -1e9, 1e8},
      {"max_cluster_points", static_cast<double>(o.max_cluster_points), 1, 1e9},
      {"normal_radius_m", o.normal_radius_m, 0.005, 2.0},
      {"vfh_neighbours", static_cast<double>(o.vfh_neighbours), 1, 10000},
      {"vfh_max_distance", o.vfh_max_distance, 0.0, 1e6},
      {"yaw_steps", static_cast<double>(o.yaw_steps), 1, 3600},
      {"icp_max_iterations", static_cast<double>(o.icp_max_iterations), 0, 10000},
      {"fitness_distance_m", o.fitness_distance_m, 0.001, 2.0},
      {"max_fitness_rmse_m", o.max_fitness_rmse_m, 0.0005, 2.0},
      {"min_explained_fraction", o.min_explained_fraction, 0.0, 1.0},
      {"min_fitness_score", o.min_fitness_score, 0.0, 1.0},
      {"min_model_coverage", o.min_model_coverage, 0.0, 1.0},
      {"viewpoint_range_m", o.viewpoint_range_m, 0.1, 1000.0},
      {"sensor_angular_step_rad", o.sensor_angular_step_rad, 1e-5, 1.0},
      {"threads", static_cast<double>(o.threads), 1, 256},
      {"max_recognition_extent_m", o.max_recognition_extent_m, 0.1, 1000.0},
      {"max_size_mismatch_m", o.max_size_mismatch_m, 0.0, 100.0},
      {"mesh_search_radius_m", o.mesh_search_radius_m, 0.001, 10.0},
      {"mesh_mu", o.mesh_mu, 1.0, 100.0},
      {"mesh_max_neighbours", static_cast<double>(o.mesh_max_neighbours), 3, 10000},
  };
  for (const Check& c : checks) {
    if (absl::Status s = CheckRange(c.field, c.value, c.lo, c.hi); !s.ok()) return s;
  }
  return absl::OkStatus();
}

// What the ranges cannot say: the outline implemented, finite viewpoints, and options that
// must agree with each other.
absl::Status CheckCombinations(const HybridOptions& o) {
  if (o.outline_alpha_m != 0.0) {
    return absl::InvalidArgumentError(
        "hybrid option outline_alpha_m: only 0 (convex outline) is implemented");
  }
  for (const Eigen::Vector3f& v : o.viewpoints) {
    if (!v.allFinite()) return absl::InvalidArgumentError("hybrid option viewpoints: not finite");
  }
  if (o.cluster_tolerance_m < o.leaf_m) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "hybrid option cluster_tolerance_m = %g must be at least leaf_m = %g (neighbouring "
        "voxels would not join one cluster)",
        o.cluster_tolerance_m, o.leaf_m));
  }
  if (EffectiveMinClusterPoints(o) > o.max_cluster_points) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "hybrid option min_cluster_points (effective %d) exceeds max_cluster_points = %d",
        EffectiveMinClusterPoints(o), o.max_cluster_points));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateHybridOptions(const HybridOptions& o) {
  if (absl::Status s = CheckRanges(o); !s.ok()) return s;
  return CheckCombinations(o);
}

int EffectiveMinClusterPoints(const HybridOptions& options) {
  if (options.min_cluster_points > 0) return options.min_cluster_points;
  const double ratio = kPaperLeafM / options.leaf_m;
  return std::max(30, static_cast<int>(std::lround(kPaperMinClusterPoints * ratio * ratio)));
}

}  // namespace hybridmap::mapping
