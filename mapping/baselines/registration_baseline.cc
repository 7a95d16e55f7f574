#include "mapping/baselines/registration_baseline.h"

#include <pcl/common/transforms.h>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/filters/voxel_grid.h>
#include <pcl/registration/ndt.h>

#include <chrono>

#include "mapping/internal/pcl_util.h"

namespace hybridmap::mapping {
namespace {

using Clock = std::chrono::steady_clock;
double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

}  // namespace

class NaiveBaseline::Impl {
 public:
  explicit Impl(const BaselineOptions& options) : options_(options), map_(new internal::PclCloud) {}

  BaselineResult AddScan(const core::PointCloud& scan, const core::Pose& odometry,
                         const core::Pose& extrinsic) {
    BaselineResult result;
    const Clock::time_point start = Clock::now();
    internal::PclCloud::Ptr cloud(new internal::PclCloud);
    const float min_sq = static_cast<float>(options_.min_range_m * options_.min_range_m);
    const float max_sq = static_cast<float>(options_.max_range_m * options_.max_range_m);
    for (const Eigen::Vector3f& p : scan.points) {
      if (p.allFinite() && p.squaredNorm() >= min_sq && p.squaredNorm() <= max_sq) {
        cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
      }
    }
    internal::PclCloud::Ptr filtered(new internal::PclCloud);
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> sor;
    sor.setInputCloud(cloud);
    sor.setMeanK(options_.sor_mean_k);
    sor.setStddevMulThresh(options_.sor_stddev_multiplier);
    sor.filter(*filtered);
    result.sor_ms = MsSince(start);

    Clock::time_point stage = Clock::now();
    internal::PclCloud::Ptr voxels(new internal::PclCloud);
    pcl::VoxelGrid<pcl::PointXYZ> grid;
    grid.setInputCloud(filtered);
    const float leaf = static_cast<float>(options_.voxel_leaf_m);
    grid.setLeafSize(leaf, leaf, leaf);
    grid.filter(*voxels);
    result.voxel_ms = MsSince(stage);

    const core::Pose guess = odometry * extrinsic;
    Eigen::Matrix4f sensor = guess.ToIsometry().matrix().cast<float>();
    stage = Clock::now();
    if (!map_->empty()) {
      pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt;
      ndt.setResolution(static_cast<float>(options_.ndt_resolution_m));
      ndt.setStepSize(options_.ndt_step_size_m);
      ndt.setMaximumIterations(options_.ndt_max_iterations);
      ndt.setTransformationEpsilon(options_.ndt_transformation_epsilon);
      ndt.setInputTarget(map_);
      ndt.setInputSource(voxels);
      internal::PclCloud aligned;
      ndt.align(aligned, sensor);
      result.converged = ndt.hasConverged();
      if (result.converged) sensor = ndt.getFinalTransformation();
    } else {
      result.converged = true;
    }
    result.ndt_ms = MsSince(stage);

    stage = Clock::now();
    internal::PclCloud in_map;
    pcl::transformPointCloud(*voxels, in_map, sensor);
    *map_ += in_map;
    internal::PclCloud::Ptr map_voxels(new internal::PclCloud);
    pcl::VoxelGrid<pcl::PointXYZ> map_grid;
    map_grid.setInputCloud(map_);
    const float map_leaf = static_cast<float>(options_.map_leaf_m);
    map_grid.setLeafSize(map_leaf, map_leaf, map_leaf);
    map_grid.filter(*map_voxels);
    map_ = map_voxels;
    result.insert_ms = MsSince(stage);

    Eigen::Isometry3d iso = Eigen::Isometry3d::Identity();
    iso.matrix() = sensor.cast<double>();
    result.pose = core::Pose::FromIsometry(iso) * extrinsic.Inverse();
    result.total_ms = MsSince(start);
    return result;
  }

 private:
  const BaselineOptions options_;
  internal::PclCloud::Ptr map_;
};

NaiveBaseline::NaiveBaseline(const BaselineOptions& options)
    : impl_(std::make_unique<Impl>(options)) {}
NaiveBaseline::~NaiveBaseline() = default;

BaselineResult NaiveBaseline::AddScan(const core::PointCloud& scan, const core::Pose& odometry,
                                      const core::Pose& extrinsic) {
  return impl_->AddScan(scan, odometry, extrinsic);
}

}  // namespace hybridmap::mapping
