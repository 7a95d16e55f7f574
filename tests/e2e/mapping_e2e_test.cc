// End to end through the real processes: `hybridmap simulate` → `hybridmap upload
// --wait-registered` into hybridmapd → `hybridmap map trajectory` and `map export`, scored against
// the simulator's ground truth. The library-level accuracy tests live in mapping/registration/;
// this one proves the service wiring (worker, versions, tiles, queries) keeps that accuracy.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "io/scan_io.h"
#include "mapping/geometry/ate.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

// One simulated run through the real processes, shared by the tests below.
class MappingE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    run_ = dir_->File("run");
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                          HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                          "--stops", "10", "--seed", "3", "--out", run_},
                         &out),
              0)
        << out;
    server_ = new ServerProcess(HYBRIDMAPD_PATH, dir_->File("map.sqlite"), dir_->path());
    ASSERT_TRUE(server_->Start());
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server_->address(), "lab"},
                   &out),
        0)
        << out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server_->address(), "--map",
                          "lab", "--robot", "r1", "--sensor", "lms200", "--wait-registered", run_},
                         &out),
              0)
        << out;
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server", server_->address(), "lab"},
                   &out),
        0)
        << out;
    const std::string traj_file = dir_->File("trajectory.txt");
    { std::ofstream(traj_file) << out; }
    auto estimate = io::ReadTumFile(traj_file);
    auto truth = io::ReadTumFile(run_ + "/groundtruth.txt");
    auto odometry = io::ReadTumFile(run_ + "/poses.txt");
    ASSERT_TRUE(estimate.ok()) << estimate.status() << "\n" << out;
    ASSERT_TRUE(truth.ok() && odometry.ok());
    estimate_ = new std::vector<io::StampedPose>(*estimate);
    truth_ = new std::vector<io::StampedPose>(*truth);
    odometry_ = new std::vector<io::StampedPose>(*odometry);
  }
  static void TearDownTestSuite() {
    if (server_ != nullptr) {
      EXPECT_EQ(server_->Terminate(), 0);
    }
    delete server_;
    delete estimate_;
    delete truth_;
    delete odometry_;
    delete dir_;
  }
  void SetUp() override {
    if (estimate_ == nullptr) GTEST_SKIP() << "the shared run failed in SetUpTestSuite";
  }

  static TempDir* dir_;
  static std::string run_;
  static ServerProcess* server_;
  static std::vector<io::StampedPose>* estimate_;
  static std::vector<io::StampedPose>* truth_;
  static std::vector<io::StampedPose>* odometry_;
};
TempDir* MappingE2ETest::dir_ = nullptr;
std::string MappingE2ETest::run_;
ServerProcess* MappingE2ETest::server_ = nullptr;
std::vector<io::StampedPose>* MappingE2ETest::estimate_ = nullptr;
std::vector<io::StampedPose>* MappingE2ETest::truth_ = nullptr;
std::vector<io::StampedPose>* MappingE2ETest::odometry_ = nullptr;

TEST_F(MappingE2ETest, TrajectoryHasOnePosePerScanAndIsNoWorseThanOdometry) {
  ASSERT_EQ(estimate_->size(), truth_->size());
  for (size_t i = 0; i < truth_->size(); ++i) {
    EXPECT_EQ((*estimate_)[i].stamp_ns, (*truth_)[i].stamp_ns) << "line " << i;
  }
  auto err = mapping::ComputeTrajectoryError(io::PosesOf(*estimate_), io::PosesOf(*truth_));
  auto odom_err = mapping::ComputeTrajectoryError(io::PosesOf(*odometry_), io::PosesOf(*truth_));
  ASSERT_TRUE(err.ok() && odom_err.ok());
  std::printf(
      "service ATE RMSE %.4f m (max %.4f m), rotation RMSE %.3f deg; odometry ATE %.4f m, "
      "rotation RMSE %.3f deg\n",
      err->ate_rmse_m, err->max_translation_m, err->rotation_rmse_deg, odom_err->ate_rmse_m,
      odom_err->rotation_rmse_deg);
  // The first scan defines the map at its (true) odometry pose.
  EXPECT_LT(((*estimate_)[0].pose.translation - (*truth_)[0].pose.translation).norm(), 0.01);
  EXPECT_LE(err->ate_rmse_m, odom_err->ate_rmse_m);
}

// The acceptance figure: ATE RMSE ≤ 2 cm and ≤ 1/5 of the odometry's.
TEST_F(MappingE2ETest, StopAndScanAccuracyMeetsTheTarget) {
  auto err = mapping::ComputeTrajectoryError(io::PosesOf(*estimate_), io::PosesOf(*truth_));
  auto odom_err = mapping::ComputeTrajectoryError(io::PosesOf(*odometry_), io::PosesOf(*truth_));
  ASSERT_TRUE(err.ok() && odom_err.ok());
  EXPECT_LE(err->ate_rmse_m, 0.02);
  EXPECT_LE(err->ate_rmse_m, odom_err->ate_rmse_m / 5.0);
}

// Every scan is in exactly one registration commit. The first scan of a new map is stored, then
// enqueued; the worker that enqueue creates finds it pending at start-up and registers it in its
// recovery pass — the stream's job must not register it a second time.
TEST_F(MappingE2ETest, EveryScanIsCommittedOnce) {
  std::string out;
  ASSERT_EQ(RunCommand({"/usr/bin/sqlite3", dir_->File("map.sqlite"),
                        "SELECT COUNT(*), COUNT(DISTINCT cause) FROM map_versions "
                        "WHERE cause NOT LIKE 'hybrid%';"},
                       &out),
            0)
      << out;
  int versions = 0;
  int distinct = 0;
  ASSERT_EQ(std::sscanf(out.c_str(), "%d|%d", &versions, &distinct), 2) << out;
  EXPECT_GE(versions, 1);
  EXPECT_EQ(versions, distinct) << "a registration cause was committed twice";
}

TEST_F(MappingE2ETest, RegisteredMapExportsAtEveryLodAndReadsBack) {
  std::string out;
  size_t previous = SIZE_MAX;
  for (const char* lod : {"0", "1", "2", "3"}) {
    const std::string pcd = dir_->File(std::string("map_lod") + lod + ".pcd");
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "export", "--server", server_->address(),
                          "lab", "--format", "pcd", "--lod", lod, pcd},
                         &out),
              0)
        << out;
    auto cloud = io::ReadScanFile(pcd);
    ASSERT_TRUE(cloud.ok()) << cloud.status();
    EXPECT_GT(cloud->size(), 100u) << "lod " << lod;
    EXPECT_LT(cloud->size(), previous) << "coarser LODs hold fewer points (lod " << lod << ")";
    previous = cloud->size();
  }
}

}  // namespace
}  // namespace hybridmap
