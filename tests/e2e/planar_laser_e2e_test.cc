// A ToF camera with a planar laser as the pose source, end to end through the real processes:
// `hybridmap simulate --sensor sr4000 --planar-laser` → `hybridmap upload --wait-registered`
// (camera frames and laser scans interleaved in one session) into hybridmapd → `hybridmap map
// trajectory --sensor sr4000`, scored against the simulator's ground truth (issue 4: a 300-frame
// SR4000 run with ATE ≤ 3 cm). The second test restarts the server halfway: the laser map is
// rebuilt from the stored laser scans, so the second half is matched against the same map.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/file_io.h"
#include "io/scan_io.h"
#include "mapping/geometry/ate.h"
#include "tests/testing/server_process.h"

namespace hybridmap {
namespace {

namespace fs = std::filesystem;
using testing::RunCommand;
using testing::ServerProcess;
using testing::TempDir;

constexpr double kMaxAteM = 0.03;  // issue 4's SR4000 target
constexpr size_t kFrames = 300;

// Frames [begin, end) of the run in `from` (and of its laser/ run) as a run directory `to`.
void CopyFrames(const std::string& from, const std::string& to, size_t begin, size_t end) {
  for (const char* sub : {"", "laser"}) {
    const fs::path src = fs::path(from) / sub, dst = fs::path(to) / sub;
    fs::create_directories(dst);
    auto files = io::ListScanFiles(src.string());
    auto poses = io::ReadTumFile((src / "poses.txt").string());
    ASSERT_TRUE(files.ok() && poses.ok());
    ASSERT_EQ(files->size(), poses->size());
    std::vector<io::StampedPose> part(poses->begin() + begin, poses->begin() + end);
    for (size_t i = begin; i < end; ++i) {
      fs::copy_file((*files)[i], dst / fs::path((*files)[i]).filename());
    }
    ASSERT_TRUE(io::WriteTumFile((dst / "poses.txt").string(), part).ok());
    fs::copy_file(src / "extrinsic.txt", dst / "extrinsic.txt");
  }
}

class PlanarLaserE2ETest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    run_ = dir_->File("run");
    std::string out;
    ASSERT_EQ(
        RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                    HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "sr4000", "--frames",
                    std::to_string(kFrames), "--seed", "1", "--planar-laser", "--out", run_},
                   &out),
        0)
        << out;
    auto truth = io::ReadTumFile(run_ + "/groundtruth.txt");
    ASSERT_TRUE(truth.ok()) << truth.status();
    truth_ = new std::vector<io::StampedPose>(*truth);
  }
  static void TearDownTestSuite() {
    delete truth_;
    delete dir_;
  }
  void SetUp() override {
    if (truth_ == nullptr) GTEST_SKIP() << "the simulation failed in SetUpTestSuite";
  }

  static std::string Upload(const ServerProcess& server, const std::string& run,
                            const std::string& robot = "r1") {
    std::string out;
    EXPECT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "upload", "--server", server.address(), "--map",
                          "lab", "--robot", robot, "--sensor", "sr4000", "--wait-registered", run},
                         &out),
              0)
        << out;
    return out;
  }

  // `hybridmap map trajectory lab [--sensor S] [--robot R]`, parsed.
  static std::vector<io::StampedPose> Trajectory(const ServerProcess& server,
                                                 const std::string& sensor, const std::string& file,
                                                 const std::string& robot = "") {
    std::string out;
    std::vector<std::string> argv = {HYBRIDMAP_CLI_PATH, "map", "trajectory", "--server",
                                     server.address(),   "lab"};
    if (!sensor.empty()) argv.insert(argv.end(), {"--sensor", sensor});
    if (!robot.empty()) argv.insert(argv.end(), {"--robot", robot});
    EXPECT_EQ(RunCommand(argv, &out), 0) << out;
    { std::ofstream(file) << out; }
    auto poses = io::ReadTumFile(file);
    EXPECT_TRUE(poses.ok()) << poses.status();
    return poses.ok() ? *poses : std::vector<io::StampedPose>{};
  }

  // The camera frames' trajectory against the ground truth: one pose per frame, same stamps.
  static mapping::TrajectoryError CameraError(const std::vector<io::StampedPose>& camera) {
    EXPECT_EQ(camera.size(), truth_->size());
    if (camera.size() != truth_->size()) return {};
    for (size_t i = 0; i < camera.size(); ++i) {
      EXPECT_EQ(camera[i].stamp_ns, (*truth_)[i].stamp_ns) << "pose " << i;
    }
    auto err = mapping::ComputeTrajectoryError(io::PosesOf(camera), io::PosesOf(*truth_));
    EXPECT_TRUE(err.ok()) << err.status();
    return err.ok() ? *err : mapping::TrajectoryError{};
  }

  static TempDir* dir_;
  static std::string run_;
  static std::vector<io::StampedPose>* truth_;
};
TempDir* PlanarLaserE2ETest::dir_ = nullptr;
std::string PlanarLaserE2ETest::run_;
std::vector<io::StampedPose>* PlanarLaserE2ETest::truth_ = nullptr;

TEST_F(PlanarLaserE2ETest, Sr4000WithPlanarLaserMeetsTheTarget) {
  ServerProcess server(HYBRIDMAPD_PATH, dir_->File("one.sqlite"), dir_->path());
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
  std::string out;
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"}, &out),
      0)
      << out;
  out = Upload(server, run_);
  EXPECT_NE(out.find("300 scans + 300 planar-laser scans"), std::string::npos) << out;
  EXPECT_NE(out.find("of 600 scans (300 planar-laser)"), std::string::npos) << out;

  const std::vector<io::StampedPose> camera =
      Trajectory(server, "sr4000", dir_->File("camera.txt"));
  const mapping::TrajectoryError err = CameraError(camera);
  std::printf(
      "service SR4000 + planar laser, %zu frames: ATE RMSE %.4f m (max %.4f m), rotation "
      "RMSE %.3f deg (max %.3f deg)\n",
      camera.size(), err.ate_rmse_m, err.max_translation_m, err.rotation_rmse_deg,
      err.max_rotation_deg);
  EXPECT_LE(err.ate_rmse_m, kMaxAteM);
  EXPECT_LE(err.rotation_rmse_deg, 0.5);

  // Every scan, laser included, in the trajectory: two poses per stamp, each registered.
  const std::vector<io::StampedPose> all = Trajectory(server, "", dir_->File("all.txt"));
  ASSERT_EQ(all.size(), 2 * kFrames);
  ASSERT_EQ(
      RunCommand({HYBRIDMAP_CLI_PATH, "map", "info", "--server", server.address(), "lab", "--json"},
                 &out),
      0)
      << out;
  const nlohmann::json info = nlohmann::json::parse(out);
  EXPECT_EQ(info.at("registered").get<int>() + info.at("unregistered").get<int>(), 600) << out;
  EXPECT_GE(info.at("registered").get<int>(), 570) << out;  // ≥ 95 %
  EXPECT_EQ(info.at("pending").get<int>(), 0) << out;

  // `hybridmap eval ate` scores the whole trajectory (duplicate stamps) against the ground truth:
  // the laser poses are map ← base at the same stamps, as accurate as the camera's.
  ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "eval", "ate", dir_->File("all.txt"),
                        run_ + "/groundtruth.txt", "--json"},
                       &out),
            0)
      << out;
  const nlohmann::json eval = nlohmann::json::parse(out);
  EXPECT_EQ(eval.at("estimate").at("poses").get<int>(), 600);
  EXPECT_LE(eval.at("estimate").at("ate_rmse_m").get<double>(), kMaxAteM);
  EXPECT_EQ(server.Terminate(), 0);
}

// Half the run, a server restart, the other half as a second session: the restarted worker
// rebuilds the laser map from the stored laser scans, so the second half keeps the accuracy.
TEST_F(PlanarLaserE2ETest, RestartHalfwayKeepsTheLaserMap) {
  const std::string first = dir_->File("first"), second = dir_->File("second");
  CopyFrames(run_, first, 0, kFrames / 2);
  CopyFrames(run_, second, kFrames / 2, kFrames);
  const std::string db = dir_->File("restart.sqlite");
  std::string out;
  {
    ServerProcess server(HYBRIDMAPD_PATH, db, dir_->path());
    ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"},
                         &out),
              0)
        << out;
    out = Upload(server, first);
    EXPECT_NE(out.find("150 scans + 150 planar-laser scans"), std::string::npos) << out;
    EXPECT_EQ(server.Terminate(), 0);
  }
  ServerProcess server(HYBRIDMAPD_PATH, db, dir_->path());
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
  Upload(server, second);
  // Sessions r1.first and r1.second, in that order: the run's frames in time order.
  const std::vector<io::StampedPose> camera =
      Trajectory(server, "sr4000", dir_->File("restart_camera.txt"));
  const mapping::TrajectoryError err = CameraError(camera);
  std::vector<io::StampedPose> second_half(camera.begin() + kFrames / 2, camera.end());
  std::vector<io::StampedPose> second_truth(truth_->begin() + kFrames / 2, truth_->end());
  auto second_err =
      mapping::ComputeTrajectoryError(io::PosesOf(second_half), io::PosesOf(second_truth));
  ASSERT_TRUE(second_err.ok());
  std::printf(
      "service SR4000 + planar laser, restart after %zu frames: ATE RMSE %.4f m, "
      "rotation RMSE %.3f deg; frames after the restart: ATE RMSE %.4f m\n",
      kFrames / 2, err.ate_rmse_m, err.rotation_rmse_deg, second_err->ate_rmse_m);
  EXPECT_LE(err.ate_rmse_m, kMaxAteM);
  EXPECT_LE(second_err->ate_rmse_m, kMaxAteM);
  EXPECT_EQ(server.Terminate(), 0);
}

// Two robots that send keyframes (a scan per metre or 30° of odometry, `simulate --keyframes
// 1,30`) instead of a 10 Hz stream: route 0 from the lab's west end, route 1 from its east end,
// so the second robot sees the east lab's partition from the side the first did not.
class KeyframeRobotsTest : public PlanarLaserE2ETest {
 protected:
  // Its own runs only (not the suite's 10 Hz run).
  static void SetUpTestSuite() { dir_ = new TempDir(); }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  void SetUp() override {}
  // Route `route`'s keyframe run, simulated once per test.
  std::string KeyframeRun(const std::string& route) {
    const std::string run = dir_->File(std::string("keyframes") + route);
    if (fs::exists(run + "/groundtruth.txt")) return run;
    std::string out;
    EXPECT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "simulate", "--scene",
                          HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json", "--sensor", "sr4000",
                          "--frames", "600", "--keyframes", "1,30", "--seed", "1", "--robot", route,
                          "--planar-laser", "--out", run},
                         &out),
              0)
        << out;
    return run;
  }
  // Every scan of robot `robot` (its upload's output `upload`), laser and camera, registered, and
  // its camera trajectory within the target with no alignment.
  void ExpectPlaced(const ServerProcess& server, const std::string& run, const std::string& robot,
                    const std::string& upload) {
    // "registered: N, unregistered: 0 of N scans (K planar-laser) in session ..."
    EXPECT_NE(upload.find("unregistered: 0 of"), std::string::npos) << upload;
    auto truth = io::ReadTumFile(run + "/groundtruth.txt");
    ASSERT_TRUE(truth.ok()) << truth.status();
    EXPECT_EQ(
        Trajectory(server, "planar-laser", dir_->File("laser_" + robot + ".txt"), robot).size(),
        truth->size());
    const std::vector<io::StampedPose> camera =
        Trajectory(server, "sr4000", dir_->File("camera_" + robot + ".txt"), robot);
    ASSERT_EQ(camera.size(), truth->size());
    auto err = mapping::ComputeTrajectoryError(io::PosesOf(camera), io::PosesOf(*truth));
    ASSERT_TRUE(err.ok()) << err.status();
    std::printf(
        "service SR4000 + planar laser keyframes, robot %s: %zu keyframes, ATE RMSE %.4f m "
        "(max %.4f m)\n",
        robot.c_str(), truth->size(), err->ate_rmse_m, err->max_translation_m);
    EXPECT_LE(err->ate_rmse_m, kMaxAteM) << robot;
    EXPECT_LE(err->max_translation_m, 0.05) << robot;
  }
  void CreateLab(const ServerProcess& server) {
    std::string out;
    ASSERT_EQ(RunCommand({HYBRIDMAP_CLI_PATH, "map", "create", "--server", server.address(), "lab"},
                         &out),
              0)
        << out;
  }
};

// One after the other into one map. Before the keyframe rule the first robot registered 41 of its
// 68 scans (ATE 1.9 m); before the same-side pairing the second came out 20 cm off.
TEST_F(KeyframeRobotsTest, TwoRobotsFromOppositeEndsShareOneMap) {
  ServerProcess server(HYBRIDMAPD_PATH, dir_->File("keyframes.sqlite"), dir_->path());
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
  CreateLab(server);
  for (const char* route : {"0", "1"}) {
    const std::string run = KeyframeRun(route);
    const std::string robot = std::string("r") + route;
    ExpectPlaced(server, run, robot, Upload(server, run, robot));
  }
  EXPECT_EQ(server.Terminate(), 0);
}

// Both uploaded at once: the laser map is defined by whichever laser scan the server took first,
// so the other robot's first scans see nothing of it. Each extends the laser map where it starts;
// before that rule the second robot's laser scans were refused until it reached the part the
// first had mapped, and it was tracked by its camera alone.
TEST_F(KeyframeRobotsTest, TwoRobotsFromOppositeEndsAtOnceShareOneMap) {
  ServerProcess server(HYBRIDMAPD_PATH, dir_->File("at_once.sqlite"), dir_->path());
  ASSERT_TRUE(server.Start(0, {"--hybrid-pass", "off"}));
  CreateLab(server);
  const std::vector<std::string> routes = {"0", "1"};
  std::string script;
  for (const std::string& route : routes) {
    script += absl::StrCat("'", HYBRIDMAP_CLI_PATH, "' upload --server ", server.address(),
                           " --map lab --robot r", route, " --sensor sr4000 --wait-registered '",
                           KeyframeRun(route), "' >'", dir_->File("upload" + route + ".log"),
                           "' 2>&1 & ");
  }
  script += "fail=0; for p in $(jobs -p); do wait $p || fail=1; done; exit $fail";
  std::string out;
  ASSERT_EQ(RunCommand({"/bin/bash", "-c", script}, &out), 0) << out;
  for (const std::string& route : routes) {
    absl::StatusOr<std::string> upload = core::ReadFile(dir_->File("upload" + route + ".log"));
    ASSERT_TRUE(upload.ok()) << upload.status();
    ExpectPlaced(server, KeyframeRun(route), "r" + route, *upload);
  }
  EXPECT_EQ(server.Terminate(), 0);
}

}  // namespace
}  // namespace hybridmap
