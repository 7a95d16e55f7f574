// The simulator as the client library's ScanSource.
#include "sim/live_stream.h"

#include <gtest/gtest.h>

#include <chrono>

namespace hybridmap::sim {
namespace {

const char kLabScene[] = HYBRIDMAP_SIM_DIR "/scenes/lab.json";

std::unique_ptr<Simulator> MakeSim(int robot, bool planar_laser = false) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  EXPECT_TRUE(scene.ok());
  SimulationOptions o;
  o.sensor = SensorType::kSr4000;
  o.mode = RunMode::kContinuous;
  o.frames = 3;
  o.rate_hz = 20.0;
  o.robot = robot;
  o.planar_laser = planar_laser;
  auto sim = Simulator::Create(*scene, o);
  EXPECT_TRUE(sim.ok()) << sim.status();
  return std::move(*sim);
}

TEST(SimulatorScanSourceTest, GivesEveryScanWithPosesAndTheSameScanWhenAskedAgain) {
  SimulatorScanSource source(MakeSim(0), "sim_robot_1", /*realtime=*/false);
  ASSERT_EQ(source.size(), 3u);
  auto a = source.Get(1);
  auto b = source.Get(1);
  ASSERT_TRUE(a.ok() && b.ok()) << a.status();
  EXPECT_EQ(a->stamp_ns, 1'050'000'000);
  EXPECT_EQ(a->name, "sim_robot_1/scan_000002");
  EXPECT_EQ(a->extrinsic.translation, Eigen::Vector3d(-0.77, 0.0, 1.4));
  ASSERT_EQ(a->cloud.size(), b->cloud.size());
  EXPECT_GT(a->cloud.size(), 20000u);
  for (size_t i = 0; i < a->cloud.size(); i += 101)
    EXPECT_EQ(a->cloud.points[i], b->cloud.points[i]);
  EXPECT_EQ(source.Get(3).status().code(), absl::StatusCode::kOutOfRange);
}

// With a planar laser: per frame its scan first, then the camera's, at the same stamp and
// odometry, each with its own kind, extrinsic and points.
TEST(SimulatorScanSourceTest, InterleavesThePlanarLaserBeforeEachFrame) {
  std::unique_ptr<Simulator> reference = MakeSim(0, true);
  SimulatorScanSource source(MakeSim(0, true), "r1", false);
  ASSERT_EQ(source.size(), 6u);
  for (size_t index = 0; index < 6; ++index) {
    SCOPED_TRACE(index);
    const int frame = static_cast<int>(index / 2);
    const bool laser = index % 2 == 0;
    auto scan = source.Get(index);
    ASSERT_TRUE(scan.ok()) << scan.status();
    auto expected = laser ? reference->LaserScan(frame) : reference->Scan(frame);
    ASSERT_TRUE(expected.ok());
    EXPECT_EQ(scan->stamp_ns, reference->stamp_ns(frame));
    EXPECT_EQ(scan->odom_pose.translation, expected->odometry.translation);
    ASSERT_EQ(scan->cloud.size(), expected->cloud.size());
    EXPECT_EQ(scan->cloud.points.front(), expected->cloud.points.front());
    if (laser) {
      ASSERT_TRUE(scan->sensor_kind.has_value());
      EXPECT_EQ(*scan->sensor_kind, client::SensorKind::kLidar2dPlanar);
      EXPECT_EQ(scan->extrinsic.translation, reference->laser_extrinsic().translation);
      EXPECT_LE(scan->cloud.size(), 361u);
      EXPECT_EQ(scan->name, "r1/laser/scan_00000" + std::to_string(frame + 1));
    } else {
      EXPECT_FALSE(scan->sensor_kind.has_value());
      EXPECT_EQ(scan->extrinsic.translation, reference->extrinsic().translation);
      EXPECT_GT(scan->cloud.size(), 20000u);
    }
  }
  EXPECT_EQ(source.Get(6).status().code(), absl::StatusCode::kOutOfRange);
}

TEST(SimulatorScanSourceTest, RobotsStartInDifferentPlaces) {
  SimulatorScanSource first(MakeSim(0), "r1", false), second(MakeSim(1), "r2", false);
  auto a = first.Get(0), b = second.Get(0);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_GT((a->odom_pose.translation - b->odom_pose.translation).norm(), 10.0);
}

TEST(SimulatorScanSourceTest, RealtimePacesScansAtTheirStamps) {
  SimulatorScanSource source(MakeSim(0), "r", /*realtime=*/true);
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < 3; ++i) ASSERT_TRUE(source.Get(i).ok());
  // Frames 0, 1, 2 at 20 Hz: the last is due 100 ms after the first.
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(100));
}

TEST(SimulatorScanSourceTest, ASharedClockPacesAFleetRobotFromTheFleetsStart) {
  // The robot's first frame is at 1 s; on a clock that started at 0.85 s it is due 150 ms after
  // the shared wall start, not at once.
  SimulatorScanSource source(MakeSim(0), "r", /*realtime=*/true);
  const auto start = std::chrono::steady_clock::now();
  source.ShareClock(
      850'000'000,
      std::chrono::duration_cast<std::chrono::nanoseconds>(start.time_since_epoch()).count());
  ASSERT_TRUE(source.Get(0).ok());
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(150));
}

// The lag a fleet run reports is measured from when each scan was due: 0 until the source has
// started (and always without realtime), then scan 0's wall time plus its stamp's offset.
TEST(SimulatorScanSourceTest, EachScanIsDueAtItsStampFromTheFirstGet) {
  SimulatorScanSource paced(MakeSim(0, /*planar_laser=*/true), "r", /*realtime=*/true);
  ASSERT_EQ(paced.size(), 6u);  // laser and camera per frame
  EXPECT_EQ(paced.DueWallNs(0), 0);
  const int64_t before = std::chrono::duration_cast<std::chrono::nanoseconds>(
                             std::chrono::steady_clock::now().time_since_epoch())
                             .count();
  ASSERT_TRUE(paced.Get(0).ok());
  const int64_t first = paced.DueWallNs(0);
  EXPECT_GE(first, before);
  EXPECT_EQ(paced.DueWallNs(1), first);  // the laser and camera of frame 0
  EXPECT_NEAR(static_cast<double>(paced.DueWallNs(4) - first), 1e8, 1e6);  // frame 2 at 20 Hz
  EXPECT_EQ(paced.DueWallNs(6), 0);                                        // no such scan
  SimulatorScanSource unpaced(MakeSim(0), "r", /*realtime=*/false);
  ASSERT_TRUE(unpaced.Get(0).ok());
  EXPECT_EQ(unpaced.DueWallNs(0), 0);
}

}  // namespace
}  // namespace hybridmap::sim
