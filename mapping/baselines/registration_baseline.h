// The naive PCL pipeline the benchmarks compare against, on the same scans: PCL
// StatisticalOutlierRemoval on the full scan, PCL VoxelGrid, pcl::NormalDistributionsTransform
// seeded by the raw odometry (no re-anchoring), against the whole accumulated map (VoxelGrid'ed
// again after every insert). No PCL in this header. Not thread-safe; one instance per run.
#ifndef HYBRIDMAP_MAPPING_BASELINES_REGISTRATION_BASELINE_H_
#define HYBRIDMAP_MAPPING_BASELINES_REGISTRATION_BASELINE_H_

#include <memory>

#include "core/point_cloud.h"
#include "core/pose.h"

namespace hybridmap::mapping {

struct BaselineOptions {
  double min_range_m = 0.1;
  double max_range_m = 30.0;
  int sor_mean_k = 50;
  double sor_stddev_multiplier = 1.0;
  double voxel_leaf_m = 0.02;
  double map_leaf_m = 0.05;  // the accumulated map (NDT target)
  double ndt_resolution_m = 0.5;
  double ndt_step_size_m = 0.1;
  int ndt_max_iterations = 35;
  double ndt_transformation_epsilon = 0.01;  // PCL tutorial's value
};

struct BaselineResult {
  core::Pose pose;  // map ← base: NDT's result (accepted when converged), else the odometry
  bool converged = false;
  double sor_ms = 0.0;
  double voxel_ms = 0.0;
  double ndt_ms = 0.0;     // setInputTarget + align
  double insert_ms = 0.0;  // transform + accumulate + VoxelGrid of the map
  double total_ms = 0.0;
};

class NaiveBaseline {
 public:
  explicit NaiveBaseline(const BaselineOptions& options);
  ~NaiveBaseline();
  BaselineResult AddScan(const core::PointCloud& scan, const core::Pose& odometry,
                         const core::Pose& extrinsic);

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_BASELINES_REGISTRATION_BASELINE_H_
