#include "mapping/registration/preprocess.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>

#include "gtest/gtest.h"
#include "mapping/geometry/voxel.h"
#include "mapping/testing/synthetic_room.h"

namespace hybridmap::mapping {
namespace {

using testing::MakeLabRoom;
using testing::PlanarPose;
using testing::Room;
using testing::ScanRoom;

// Points farther than this from the surface their ray hits count as outliers.
constexpr double kOffSurfaceM = 0.05;

size_t CountOffSurface(const Room& room, const core::Pose& sensor, const core::PointCloud& cloud) {
  size_t off = 0;
  for (const Eigen::Vector3f& p : cloud.points) {
    const Eigen::Vector3d local = p.cast<double>();
    const double range = local.norm();
    const double t = room.Cast(sensor.translation, sensor.rotation * (local / range));
    if (std::abs(range - t) > kOffSurfaceM) ++off;
  }
  return off;
}

class PreprocessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    room_ = MakeLabRoom();
    sensor_ = PlanarPose(3.0, 2.5, 0.3, 1.0);
    testing::SensorModel model = testing::Lms200Stop();
    clean_ = ScanRoom(room_, sensor_, model, 7);
    model.nan_fraction = 0.02;
    model.outlier_fraction = 0.01;
    model.far_fraction = 0.01;
    dirty_ = ScanRoom(room_, sensor_, model, 7);
    for (const Eigen::Vector3f& p : dirty_.points) {
      if (!p.allFinite()) {
        ++nan_;
      } else if (p.norm() > options_.max_range_m || p.norm() < options_.min_range_m) {
        ++out_of_range_;
      }
    }
  }

  Room room_;
  core::Pose sensor_;
  core::PointCloud clean_;
  core::PointCloud dirty_;
  PreprocessOptions options_;
  size_t nan_ = 0;
  size_t out_of_range_ = 0;
};

TEST_F(PreprocessTest, SanitiseDropsNonFiniteAndOutOfRange) {
  ASSERT_GT(nan_, 100u);
  ASSERT_GT(out_of_range_, 100u);
  PreprocessStats stats;
  const core::PointCloud out = Sanitise(dirty_, options_, &stats);
  EXPECT_EQ(stats.input, dirty_.size());
  EXPECT_EQ(stats.non_finite, nan_);
  EXPECT_EQ(stats.out_of_range, out_of_range_);
  EXPECT_EQ(out.size(), dirty_.size() - nan_ - out_of_range_);
  for (const Eigen::Vector3f& p : out.points) {
    ASSERT_TRUE(p.allFinite());
    ASSERT_LE(p.norm(), options_.max_range_m);
  }
}

TEST_F(PreprocessTest, RemovesOutliersAsCleanlyAsSorOnTheFullScanAndRespectsTheLeaf) {
  const core::PointCloud sanitised = Sanitise(dirty_, options_);
  const size_t injected = CountOffSurface(room_, sensor_, sanitised);
  ASSERT_GT(injected, 200u);

  auto start = std::chrono::steady_clock::now();
  PreprocessStats stats;
  const core::PointCloud ours = Preprocess(dirty_, options_, &stats);
  const double ours_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  start = std::chrono::steady_clock::now();
  const core::PointCloud naive =
      VoxelDownsample(RemoveStatisticalOutliers(sanitised, options_.outlier_mean_k,
                                                options_.outlier_stddev_multiplier),
                      options_.voxel_leaf_m);
  const double naive_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();

  const size_t ours_off = CountOffSurface(room_, sensor_, ours);
  const size_t naive_off = CountOffSurface(room_, sensor_, naive);
  const size_t clean_voxels =
      VoxelDownsample(Sanitise(clean_, options_), options_.voxel_leaf_m).size();
  std::printf(
      "preprocess: %zu in, %zu injected outliers; ours %zu out (%zu off-surface) %.1f ms; "
      "SOR-on-full %zu out (%zu off-surface) %.1f ms; clean voxels %zu\n",
      dirty_.size(), injected, ours.size(), ours_off, ours_ms, naive.size(), naive_off, naive_ms,
      clean_voxels);
  EXPECT_EQ(stats.output, ours.size());
  EXPECT_EQ(stats.after_voxel - stats.outliers, ours.size());
  EXPECT_GT(stats.outliers, 0u);
  // As clean as the naive order: at most 1/8 of the injected outliers survive (those within a
  // few cm of a surface are indistinguishable from it), and no more than SOR on the full scan
  // lets through (+ 1 % of the injected count as slack).
  EXPECT_LE(ours_off, injected / 8);
  EXPECT_LE(ours_off, naive_off + injected / 100);
  // The surfaces survive: at least 85 % of the clean scan's voxels.
  EXPECT_GE(ours.size() - ours_off, clean_voxels * 85 / 100);
  // One point per voxel of the configured leaf.
  std::set<int64_t> keys;
  const float inv_leaf = static_cast<float>(1.0 / options_.voxel_leaf_m);
  for (const Eigen::Vector3f& p : ours.points) {
    EXPECT_TRUE(keys.insert(VoxelKeyOf(p, inv_leaf)).second);
  }
}

TEST_F(PreprocessTest, StatisticalFilterOnTheVoxelCloudIsAsCleanToo) {
  PreprocessOptions options = options_;
  options.outlier_filter = OutlierFilter::kStatistical;
  const auto start = std::chrono::steady_clock::now();
  const core::PointCloud out = Preprocess(dirty_, options);
  const double ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  const size_t injected = CountOffSurface(room_, sensor_, Sanitise(dirty_, options_));
  const size_t off = CountOffSurface(room_, sensor_, out);
  std::printf("preprocess with SOR after the voxel grid: %zu out (%zu off-surface) %.1f ms\n",
              out.size(), off, ms);
  EXPECT_LE(off, injected / 8);
}

TEST_F(PreprocessTest, OutlierFilterCanBeTurnedOff) {
  PreprocessOptions options = options_;
  options.outlier_filter = OutlierFilter::kNone;
  PreprocessStats stats;
  const core::PointCloud out = Preprocess(dirty_, options, &stats);
  EXPECT_EQ(stats.outliers, 0u);
  EXPECT_EQ(out.size(), stats.after_voxel);
}

}  // namespace
}  // namespace hybridmap::mapping
