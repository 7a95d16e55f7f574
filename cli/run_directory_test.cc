#include "cli/run_directory.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

#include "io/scan_io.h"

namespace hybridmap::cli {
namespace {

namespace fs = std::filesystem;

core::Pose At(double x) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(x, 0.0, 0.0);
  return pose;
}

// Writes a run of `stamps.size()` scans into `dir`: scan i holds i + 1 points (so a read scan
// tells which file it came from), odometry x = stamp in s.
void WriteRun(const fs::path& dir, const std::vector<int64_t>& stamps,
              const core::Pose* extrinsic) {
  fs::create_directories(dir);
  std::vector<io::StampedPose> poses;
  for (size_t i = 0; i < stamps.size(); ++i) {
    core::PointCloud cloud;
    for (size_t k = 0; k <= i; ++k) cloud.points.emplace_back(1.0f + k, 0.5f, 0.0f);
    char name[32];
    std::snprintf(name, sizeof(name), "scan_%06zu.pcd", i + 1);
    ASSERT_TRUE(io::WriteScanFile((dir / name).string(), cloud).ok());
    poses.push_back({stamps[i], At(static_cast<double>(stamps[i]) * 1e-9)});
  }
  ASSERT_TRUE(io::WriteTumFile((dir / "poses.txt").string(), poses).ok());
  if (extrinsic != nullptr) {
    ASSERT_TRUE(io::WriteExtrinsicFile((dir / "extrinsic.txt").string(), *extrinsic).ok());
  }
}

class RunDirectoryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("run_directory_test_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    camera_extrinsic_ = At(0.1);
    laser_extrinsic_ = At(0.2);
    laser_extrinsic_.translation.z() = 0.3;
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
  core::Pose camera_extrinsic_;
  core::Pose laser_extrinsic_;
};

constexpr int64_t kS = 1'000'000'000;

// Merged by stamp, each sensor in its own order, the laser first at equal stamps; each scan with
// its own kind and extrinsic.
TEST_F(RunDirectoryTest, InterleavesTheLaserByStampLaserFirst) {
  WriteRun(dir_, {1 * kS, 2 * kS, 3 * kS}, &camera_extrinsic_);
  WriteRun(dir_ / "laser", {1 * kS, 2 * kS + kS / 2, 3 * kS, 4 * kS}, &laser_extrinsic_);
  absl::StatusOr<RunDirectory> run = ReadRunDirectory(dir_.string(), /*ignore_laser=*/false);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->main_scans, 3u);
  EXPECT_EQ(run->laser_scans, 4u);
  // (stamp s, laser?, points = file index + 1)
  struct Expected {
    int64_t stamp;
    bool laser;
    size_t points;
  };
  const std::vector<Expected> expected = {
      {1 * kS, true, 1}, {1 * kS, false, 1}, {2 * kS, false, 2}, {2 * kS + kS / 2, true, 2},
      {3 * kS, true, 3}, {3 * kS, false, 3}, {4 * kS, true, 4}};
  RunDirectorySource source(*std::move(run));
  ASSERT_EQ(source.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    SCOPED_TRACE(i);
    absl::StatusOr<client::Scan> scan = source.Get(i);
    ASSERT_TRUE(scan.ok()) << scan.status();
    EXPECT_EQ(scan->stamp_ns, expected[i].stamp);
    EXPECT_NEAR(scan->odom_pose.translation.x(), expected[i].stamp * 1e-9, 1e-9);
    EXPECT_EQ(scan->cloud.size(), expected[i].points);
    const core::Pose& extrinsic = expected[i].laser ? laser_extrinsic_ : camera_extrinsic_;
    EXPECT_NEAR((scan->extrinsic.translation - extrinsic.translation).norm(), 0.0, 1e-9);
    if (expected[i].laser) {
      ASSERT_TRUE(scan->sensor_kind.has_value());
      EXPECT_EQ(*scan->sensor_kind, client::SensorKind::kLidar2dPlanar);
      EXPECT_EQ(scan->name.rfind("laser/", 0), 0u) << scan->name;
    } else {
      EXPECT_FALSE(scan->sensor_kind.has_value()) << "the main scans take --sensor";
    }
  }
  EXPECT_FALSE(source.failed());
}

TEST_F(RunDirectoryTest, NoLaserIgnoresTheLaserDirectory) {
  WriteRun(dir_, {1 * kS, 2 * kS}, &camera_extrinsic_);
  WriteRun(dir_ / "laser", {1 * kS, 2 * kS}, &laser_extrinsic_);
  absl::StatusOr<RunDirectory> run = ReadRunDirectory(dir_.string(), /*ignore_laser=*/true);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->laser_scans, 0u);
  ASSERT_EQ(run->entries.size(), 2u);
  for (const RunEntry& entry : run->entries) EXPECT_FALSE(entry.planar_laser);
}

TEST_F(RunDirectoryTest, MalformedLaserDirectoryNamesTheFile) {
  WriteRun(dir_, {1 * kS, 2 * kS}, &camera_extrinsic_);
  WriteRun(dir_ / "laser", {1 * kS, 2 * kS}, nullptr);  // no extrinsic.txt
  absl::StatusOr<RunDirectory> run = ReadRunDirectory(dir_.string(), false);
  EXPECT_EQ(run.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(run.status().message().find((dir_ / "laser" / "extrinsic.txt").string()),
            std::string::npos)
      << run.status();
  EXPECT_NE(run.status().message().find("--no-laser"), std::string::npos) << run.status();

  // One pose too many for the laser's scan files.
  ASSERT_TRUE(
      io::WriteExtrinsicFile((dir_ / "laser" / "extrinsic.txt").string(), laser_extrinsic_).ok());
  ASSERT_TRUE(io::WriteTumFile((dir_ / "laser" / "poses.txt").string(),
                               {{1 * kS, At(1)}, {2 * kS, At(2)}, {3 * kS, At(3)}})
                  .ok());
  run = ReadRunDirectory(dir_.string(), false);
  EXPECT_EQ(run.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(run.status().message().find("2 scan files but " +
                                        (dir_ / "laser" / "poses.txt").string() + " has 3 poses"),
            std::string::npos)
      << run.status();
  // Without a laser directory a missing extrinsic.txt is the identity, as before.
  fs::remove_all(dir_ / "laser");
  fs::remove(dir_ / "extrinsic.txt");
  run = ReadRunDirectory(dir_.string(), false);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->laser_scans, 0u);
  EXPECT_NEAR(run->extrinsic.translation.norm(), 0.0, 1e-12);
}

}  // namespace
}  // namespace hybridmap::cli
