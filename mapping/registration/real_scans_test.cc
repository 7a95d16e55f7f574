// PCL's NDT tutorial pair (real scans of a room): room_scan2 registered onto room_scan1 from the
// tutorial's guess. Skipped unless HYBRIDMAP_REAL_DATA is set (to the data root, or to 1 for
// /work/shared/data/real) and the files exist.
#include <unistd.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include "gtest/gtest.h"
#include "io/scan_io.h"
#include "mapping/registration/scan_registrar.h"

namespace hybridmap::mapping {
namespace {

std::string RealDataDir() {
  const char* env = std::getenv("HYBRIDMAP_REAL_DATA");
  if (env == nullptr || *env == '\0') return "";
  const std::string root = std::string(env) == "1" ? "/work/shared/data/real" : env;
  return root + "/pcl_room_scans";
}

class RealScansTest : public ::testing::TestWithParam<RegistrationMethod> {};

TEST_P(RealScansTest, PclTutorialRoomPair) {
  const std::string dir = RealDataDir();
  if (dir.empty()) GTEST_SKIP() << "set HYBRIDMAP_REAL_DATA (data root, or 1) to run on real scans";
  const std::string scan1 = dir + "/room_scan1.pcd";
  const std::string scan2 = dir + "/room_scan2.pcd";
  if (access(scan1.c_str(), R_OK) != 0 || access(scan2.c_str(), R_OK) != 0) {
    GTEST_SKIP() << "real scans absent: " << scan1 << ", " << scan2;
  }
  const absl::StatusOr<core::PointCloud> target = io::ReadScanFile(scan1);
  const absl::StatusOr<core::PointCloud> source = io::ReadScanFile(scan2);
  ASSERT_TRUE(target.ok()) << target.status();
  ASSERT_TRUE(source.ok()) << source.status();

  ScanRegistrarOptions options;
  options.method = GetParam();
  options.preprocess.max_range_m = 50.0;
  options.submap_radius_m = 40.0;
  // The tutorial's settings: the guess is rough (tens of cm), the overlap partial.
  options.ndt_resolution_m = 1.0;
  options.registration_leaf_m = 0.2;
  options.max_correction_m = 1.0;
  options.max_correction_rad = 0.3;
  options.min_inlier_ratio = 0.35;  // the pair overlaps partly (measured 0.495)
  absl::StatusOr<std::unique_ptr<ScanRegistrar>> registrar = ScanRegistrar::Create(options);
  ASSERT_TRUE(registrar.ok());
  ASSERT_TRUE((*registrar)->AddScan(*target, core::Pose(), core::Pose())->defined_map);

  core::Pose guess;  // the tutorial's initial guess
  guess.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.6931, Eigen::Vector3d::UnitZ()));
  guess.translation = {1.79387, 0.720047, 0.0};
  const absl::StatusOr<ScanResult> result = (*registrar)->AddScan(*source, guess, core::Pose());
  ASSERT_TRUE(result.ok()) << result.status();
  std::printf(
      "real room pair, %s: %zu → %zu points, %s, pose t (%.4f %.4f %.4f) yaw %.4f rad, "
      "%.1f ms (pre %.1f submap %.1f reg %.1f)\n",
      RegistrationMethodName(GetParam()), result->input_points, result->preprocessed_points,
      result->detail.c_str(), result->pose.translation.x(), result->pose.translation.y(),
      result->pose.translation.z(),
      2.0 * std::atan2(result->pose.rotation.z(), result->pose.rotation.w()),
      result->times_ms.total, result->times_ms.preprocess, result->times_ms.submap,
      result->times_ms.registration);
  EXPECT_EQ(result->status, ScanStatus::kRegistered)
      << UnregisteredReasonName(result->reason) << ": " << result->detail;
  EXPECT_GE(result->inlier_ratio, 0.35);
  EXPECT_LE(result->fitness_rmse_m, 0.05);
  // The three methods agree on this pose to a few mm (measured 2026-12): a regression reference.
  EXPECT_NEAR(result->pose.translation.x(), 1.965, 0.05);
  EXPECT_NEAR(result->pose.translation.y(), 0.059, 0.05);
  EXPECT_NEAR(2.0 * std::atan2(result->pose.rotation.z(), result->pose.rotation.w()), 0.713, 0.01);
}

// The same pair with the options hybridmapd gives a map of 3D scans (Lms200Options, the method
// the map names) and nothing tuned: the tutorial's guess is 0.69 m from the answer after 1.97 m
// of motion, beyond what the odometry's covariance allows, so the answer is taken only when the
// matcher reaches it from every start spread around it. Reference: ICP from every start,
// (1.974, 0.059) m, yaw 0.712 rad; every method within 2 cm / 0.5° of it.
TEST_P(RealScansTest, PclTutorialRoomPairWithTheDaemonsDefaults) {
  const std::string dir = RealDataDir();
  if (dir.empty()) GTEST_SKIP() << "set HYBRIDMAP_REAL_DATA (data root, or 1) to run on real scans";
  const absl::StatusOr<core::PointCloud> target = io::ReadScanFile(dir + "/room_scan1.pcd");
  const absl::StatusOr<core::PointCloud> source = io::ReadScanFile(dir + "/room_scan2.pcd");
  if (!target.ok() || !source.ok()) GTEST_SKIP() << "real scans absent in " << dir;
  ScanRegistrarOptions options = Lms200Options();
  options.method = GetParam();
  absl::StatusOr<std::unique_ptr<ScanRegistrar>> registrar = ScanRegistrar::Create(options);
  ASSERT_TRUE(registrar.ok());
  ASSERT_TRUE((*registrar)->AddScan(*target, core::Pose(), core::Pose())->defined_map);
  core::Pose guess;
  guess.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(0.6931, Eigen::Vector3d::UnitZ()));
  guess.translation = {1.79387, 0.720047, 0.0};
  const absl::StatusOr<ScanResult> result = (*registrar)->AddScan(*source, guess, core::Pose());
  ASSERT_TRUE(result.ok()) << result.status();
  const double yaw = 2.0 * std::atan2(result->pose.rotation.z(), result->pose.rotation.w());
  std::printf("real room pair, daemon defaults, %s: %s, %s, pose t (%.4f %.4f) yaw %.4f rad\n",
              RegistrationMethodName(GetParam()),
              result->status == ScanStatus::kRegistered ? "registered" : "refused",
              result->detail.c_str(), result->pose.translation.x(), result->pose.translation.y(),
              yaw);
  // Every method registers: NDT alone settles 12 cm / 8° from the answer from the search's start
  // (inliers 0.41), and point-to-plane ICP's hypothesis from the same start (icp_hypothesis,
  // inliers 0.68) is taken instead.
  EXPECT_EQ(result->status, ScanStatus::kRegistered)
      << UnregisteredReasonName(result->reason) << ": " << result->detail;
  if (result->status != ScanStatus::kRegistered) {
    EXPECT_TRUE(result->map_points.empty());
    return;
  }
  EXPECT_NEAR(result->pose.translation.x(), 1.974, 0.02);
  EXPECT_NEAR(result->pose.translation.y(), 0.059, 0.02);
  EXPECT_NEAR(yaw, 0.712, 0.5 * M_PI / 180.0);
}

INSTANTIATE_TEST_SUITE_P(Methods, RealScansTest,
                         ::testing::Values(RegistrationMethod::kNdt,
                                           RegistrationMethod::kPointToPlaneIcp,
                                           RegistrationMethod::kGicp),
                         [](const ::testing::TestParamInfo<RegistrationMethod>& param_info) {
                           return std::string(RegistrationMethodName(param_info.param));
                         });

}  // namespace
}  // namespace hybridmap::mapping
