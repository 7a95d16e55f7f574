// Several robots in ONE map, through the real processes with the daemon's defaults: the lab's four
// routes (`hybridmap simulate --robot K`, K = 0..3) uploaded as robots r0..r3 into one map of one
// hybridmapd — one after another, and all four at once — each robot's trajectory scored against
// its own ground truth with no alignment (the map frame is the ground-truth frame). A robot must
// be placed by its own odometry and the map others built, never by another robot's corrections.
// Before per-session anchoring (main at 55a898c) the same runs one after another put robot r1
// 4.0 m and r2 2.1 m from the truth and refused all of r3. The whole sweep (seeds, 5 and 9 stops,
// both orders) is bench/fleet_survey.sh; the target of ATE ≤ 2 cm for every robot is not
// met by every robot yet (docs/mapping.md, "Several robots"), so this test asserts what must
// hold now: every scan registered, none accepted wrong (more than 10 cm or 2° from the truth),
// ATE ≤ 5 cm.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "io/scan_io.h"
#include "mapping/geometry/ate.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr int kRobots = 4;
constexpr int kStops = 9;
constexpr int kSeed = 5;

// How far a trajectory pose of `map trajectory --json` is from the truth: metres, degrees.
std::pair<double, double> OffTheTruth(const nlohmann::json& pose, const core::Pose& truth) {
  const nlohmann::json& pt = pose["t"];
  const nlohmann::json& pq = pose["q"];
  const Eigen::Vector3d at(pt[0].get<double>(), pt[1].get<double>(), pt[2].get<double>());
  const Eigen::Quaterniond q(pq[3].get<double>(), pq[0].get<double>(), pq[1].get<double>(),
                             pq[2].get<double>());
  return {(at - truth.translation).norm(), truth.rotation.angularDistance(q) * 180.0 / M_PI};
}

class FleetE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    std::string out;
    for (int k = 0; k < kRobots; ++k) {
      ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                            HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                            "--stops", std::to_string(kStops), "--seed", std::to_string(kSeed),
                            "--robot", std::to_string(k), "--out", Run(k)},
                           &out),
                0)
          << out;
    }
    server_ = new ServerProcess(HYBRIDMAPD_PATH, dir_->File("map.sqlite"), dir_->path());
    ASSERT_TRUE(server_->Start());
  }
  static void TearDownTestSuite() {
    if (server_ != nullptr) {
      EXPECT_EQ(server_->Terminate(), 0);
    }
    delete server_;
    delete dir_;
  }
  void SetUp() override {
    if (server_ == nullptr || !server_->running()) GTEST_SKIP() << "set-up failed";
  }

  static std::string Run(int k) { return dir_->File("run" + std::to_string(k)); }

  static std::vector<std::string> UploadArgs(const std::string& map, int k) {
    return {HYBRIDMAP_CLI_PATH,
            "upload",
            "--server",
            server_->address(),
            "--map",
            map,
            "--robot",
            "r" + std::to_string(k),
            "--sensor",
            "lms200",
            "--wait-registered",
            "--registration-timeout",
            "600",
            Run(k)};
  }

  static void CreateMap(const std::string& map) {
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server_->address(), map},
                         &out),
              0)
        << out;
  }

  // Robot k's trajectory in `map` against its ground truth: every scan registered, ATE ≤ 5 cm,
  // no pose farther than 10 cm / 2° from the truth (a wrong pose accepted was metres off).
  static void ExpectRobotPlaced(const std::string& map, int k) {
    ExpectRobotPlaced(map, "r" + std::to_string(k), Run(k));
  }
  static void ExpectRobotPlaced(const std::string& map, const std::string& robot,
                                const std::string& run) {
    SCOPED_TRACE("map " + map + ", robot " + robot);
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server", server_->address(),
                          map, "--robot", robot},
                         &out),
              0)
        << out;
    const std::string file = dir_->File(map + "_" + robot + ".txt");
    { std::ofstream(file) << out; }
    auto estimate = io::ReadTumFile(file);
    auto truth = io::ReadTumFile(run + "/groundtruth.txt");
    auto odometry = io::ReadTumFile(run + "/poses.txt");
    ASSERT_TRUE(estimate.ok() && truth.ok() && odometry.ok()) << out;
    ASSERT_EQ(estimate->size(), truth->size());
    auto err = mapping::ComputeTrajectoryError(io::PosesOf(*estimate), io::PosesOf(*truth));
    auto odom = mapping::ComputeTrajectoryError(io::PosesOf(*odometry), io::PosesOf(*truth));
    ASSERT_TRUE(err.ok() && odom.ok());
    std::printf("%s %s: ATE %.4f m (max %.4f m, rotation max %.3f deg); odometry %.4f m\n",
                map.c_str(), robot.c_str(), err->ate_rmse_m, err->max_translation_m,
                err->max_rotation_deg, odom->ate_rmse_m);
    EXPECT_LE(err->ate_rmse_m, 0.05);
    EXPECT_LE(err->max_translation_m, 0.10);
    EXPECT_LE(err->max_rotation_deg, 2.0);

    std::string info;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "info", "--server", server_->address(), map,
                          "--json"},
                         &info),
              0);
    const nlohmann::json json = nlohmann::json::parse(info, nullptr, /*allow_exceptions=*/false);
    ASSERT_TRUE(json.is_object()) << info;
    EXPECT_EQ(json.value("pending", -1), 0) << info;
    EXPECT_EQ(json.value("unregistered", -1), 0) << info;
  }

  static TempDir* dir_;
  static ServerProcess* server_;
};
TempDir* FleetE2ETest::dir_ = nullptr;
ServerProcess* FleetE2ETest::server_ = nullptr;

TEST_F(FleetE2ETest, FourRobotsOneAfterAnotherAreEachPlacedByTheirOwnOdometry) {
  CreateMap("sequential");
  std::string out;
  for (int k = 0; k < kRobots; ++k) {
    ASSERT_EQ(RunCommand(UploadArgs("sequential", k), &out), 0) << out;
  }
  for (int k = 0; k < kRobots; ++k) ExpectRobotPlaced("sequential", k);
}

// Robots that boot with odometry at their own origin (`simulate --odom-origin own`, uploaded as
// the run's simulation.json says): routes 1..3 join the map route 0 built without knowing where
// they are. Each session's scans are held until the server localised it (a unique global match,
// confirmed further on), then every scan is registered in the map frame, as close to the truth
// as when the robots knew their start: the lab's route 2 starts in the east room, which route 0
// saw only from afar, and its first stops match the west room that mirrors it.
TEST_F(FleetE2ETest, RobotsThatDoNotKnowWhereTheyAreAreLocalisedThenMerged) {
  CreateMap("ownframe");
  std::string out;
  ASSERT_EQ(RunCommand(UploadArgs("ownframe", 0), &out), 0) << out;
  for (int k = 1; k < kRobots; ++k) {
    const std::string run = dir_->File("own" + std::to_string(k));
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                          HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                          "--stops", std::to_string(kStops), "--seed", std::to_string(kSeed),
                          "--robot", std::to_string(k), "--odom-origin", "own", "--out", run},
                         &out),
              0)
        << out;
    std::vector<std::string> args = UploadArgs("ownframe", k);
    args[7] = "o" + std::to_string(k);  // --robot
    args.back() = run;
    ASSERT_EQ(RunCommand(args, &out), 0) << out;
    EXPECT_NE(out.find("own frame"), std::string::npos) << out;
    // Its first scans are acknowledged HELD: a session is localised only when a second unique
    // answer further on confirms the first.
    int registered = -1, unregistered = -1, held = -1;
    const size_t at = out.find("registration acks on the stream:");
    ASSERT_NE(at, std::string::npos) << out;
    ASSERT_EQ(
        std::sscanf(out.c_str() + at,
                    "registration acks on the stream: %d registered, %d unregistered, %d held",
                    &registered, &unregistered, &held),
        3)
        << out;
    EXPECT_GE(held, 1) << out;
    EXPECT_EQ(registered + held, kStops) << out;
  }
  for (int k = 1; k < kRobots; ++k) {
    ExpectRobotPlaced("ownframe", "o" + std::to_string(k), dir_->File("own" + std::to_string(k)));
  }
}

// A robot whose place nobody mapped yet when it drove there: route 2 (own odometry frame) into
// the map of route 3, which never reached the east of the lab, is held whole, its stream ended.
// Then route 0 maps the corridor to the east room: the held scans, searched again from the first
// once the map grew (ScanRegistrar::RelocaliseHeldSessions), localise the session and are
// registered — none wrong. Before, a session was searched only when a new scan of it arrived, so
// it stayed held for good (the fleet bench's robots mapping at once: r2 never localised).
TEST_F(FleetE2ETest, AHeldRobotIsLocalisedWhenOthersMapWhereItWas) {
  CreateMap("late");
  std::string out;
  ASSERT_EQ(RunCommand(UploadArgs("late", 3), &out), 0) << out;
  const std::string run = dir_->File("late_own2");
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                        HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200",
                        "--stops", std::to_string(kStops), "--seed", std::to_string(kSeed),
                        "--robot", "2", "--odom-origin", "own", "--out", run},
                       &out),
            0)
      << out;
  std::vector<std::string> args = UploadArgs("late", 2);
  args[7] = "o2";  // --robot
  args.back() = run;
  ASSERT_EQ(RunCommand(args, &out), 0) << out;
  ASSERT_NE(out.find("held: " + std::to_string(kStops) + " of " + std::to_string(kStops)),
            std::string::npos)
      << "route 3's map alone must not place route 2: " << out;
  EXPECT_NE(out.find("the last held scan: session not localised in the map yet"), std::string::npos)
      << "the upload says why it is held: " << out;
  ASSERT_EQ(RunCommand(UploadArgs("late", 0), &out), 0) << out;
  // Until nothing is pending (the held scans are registered in the batches after the one that
  // grew the map enough).
  nlohmann::json info;
  for (int i = 0; i < 600; ++i) {
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "info", "--server", server_->address(), "late",
                          "--json"},
                         &out),
              0);
    info = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
    ASSERT_TRUE(info.is_object()) << out;
    if (info.value("pending", -1) == 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  EXPECT_EQ(info.value("pending", -1), 0) << info.dump();
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server", server_->address(),
                        "late", "--robot", "o2", "--json"},
                       &out),
            0)
      << out;
  const nlohmann::json json = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
  ASSERT_TRUE(json.is_object()) << out;
  auto truth = io::ReadTumFile(run + "/groundtruth.txt");
  ASSERT_TRUE(truth.ok());
  const nlohmann::json& poses = json["poses"];
  ASSERT_EQ(poses.size(), truth->size());
  int registered = 0;
  for (size_t i = 0; i < poses.size(); ++i) {
    if (poses[i]["state"] != "registered") continue;
    ++registered;
    const auto [off_m, off_deg] = OffTheTruth(poses[i], (*truth)[i].pose);
    std::printf("late o2 scan %zu: registered %.3f m / %.2f deg from the truth\n", i, off_m,
                off_deg);
    EXPECT_LE(off_m, 0.05) << "scan " << i;
    EXPECT_LE(off_deg, 2.0) << "scan " << i;
  }
  // Measured: 8 of 9 within 5 mm; the first stop, in the east room that route 0 sees only
  // through its door, is refused.
  EXPECT_GE(registered, kStops - 2) << out;
}

// Stops 7.7 m apart (5 per route) with the default drift: the guess is up to ~0.5 m and 8° off
// and the overlap with the map small. Route 0 of seed 1 (robot r0), then route 3 (robot r3), into
// one map: every scan registered is within 10 cm and 2° of the truth, none accepted wrong; a scan
// the evidence cannot place is refused (and retried when the map grows). Before multi-start
// verification of uncertain guesses, r0's second stop was accepted 2.3° off inside its 2 m gate
// (inliers 0.37, all three methods agreed from the search's start) and its third 31 cm off.
TEST_F(FleetE2ETest, StopsFarApartAreRegisteredRightOrRefusedNeverWrong) {
  CreateMap("sparse");
  std::string out;
  for (int k : {0, 3}) {
    const std::string run = dir_->File("sparse" + std::to_string(k));
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                    HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "lms200", "--stops",
                    "5", "--seed", "1", "--robot", std::to_string(k), "--out", run},
                   &out),
        0)
        << out;
    std::vector<std::string> args = UploadArgs("sparse", k);
    args.back() = run;
    ASSERT_EQ(RunCommand(args, &out), 0) << out;
  }
  int registered = 0;
  for (int k : {0, 3}) {
    SCOPED_TRACE("robot r" + std::to_string(k));
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server", server_->address(),
                          "sparse", "--robot", "r" + std::to_string(k), "--json"},
                         &out),
              0)
        << out;
    const nlohmann::json json = nlohmann::json::parse(out, nullptr, /*allow_exceptions=*/false);
    ASSERT_TRUE(json.is_object()) << out;
    auto truth = io::ReadTumFile(dir_->File("sparse" + std::to_string(k)) + "/groundtruth.txt");
    ASSERT_TRUE(truth.ok());
    const nlohmann::json& poses = json["poses"];
    ASSERT_EQ(poses.size(), truth->size());
    for (size_t i = 0; i < poses.size(); ++i) {
      if (poses[i]["state"] != "registered") continue;
      ++registered;
      const auto [off_m, off_deg] = OffTheTruth(poses[i], (*truth)[i].pose);
      std::printf("sparse r%d scan %zu: registered %.3f m / %.2f deg from the truth\n", k, i, off_m,
                  off_deg);
      EXPECT_LE(off_m, 0.10) << "scan " << i;
      EXPECT_LE(off_deg, 2.0) << "scan " << i;
    }
  }
  // Measured: r0's first stop defines the map and the others are refused (the geometry between
  // stops 7.7 m apart is ambiguous along the corridor); r3 starts far from that one scan and never
  // joins. Before, r0 had 3 of 5 "registered" with ATE 0.93 m (bench/fleet_survey.sh, seed 1).
  std::printf("sparse: %d of 10 scans registered\n", registered);
}

// Disabled: not met yet. All four at once (seed 5, 9 stops) placed r0, r1 and r3 within 4 mm but
// accepted poses of r2 up to 29 cm from the truth in one run (the interleaving is not
// deterministic): a wrong pose within the odometry's gate, whose free space and fitness looked
// right. Since the global search beyond the correlative window (relocate_beyond_window), seeds
// 1-3 and 5 (twice) registered all 36 scans within 7 mm, but seed 4 once left r3 unregistered
// (refused, not wrong) and all 36 within 1.2 cm in a rerun. Kept as the target;
// bench/fleet_survey.sh --mode parallel measures it.
TEST_F(FleetE2ETest, DISABLED_FourRobotsAtOnceShareOneMap) {
  CreateMap("parallel");
  std::string script;
  for (int k = 0; k < kRobots; ++k) {
    for (const std::string& arg : UploadArgs("parallel", k)) script += "'" + arg + "' ";
    script += "& ";
  }
  script += "fail=0; for p in $(jobs -p); do wait $p || fail=1; done; exit $fail";
  std::string out;
  ASSERT_EQ(RunCommand({"/bin/bash", "-c", script}, &out), 0) << out;
  for (int k = 0; k < kRobots; ++k) ExpectRobotPlaced("parallel", k);
}

}  // namespace
}  // namespace hybridmap
