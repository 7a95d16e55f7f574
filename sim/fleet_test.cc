// A fleet on one clock: each robot's scans see the others as boxes at their true poses.
#include "sim/fleet.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "core/file_io.h"
#include "nlohmann/json.hpp"

namespace hybridmap::sim {
namespace {

namespace fs = std::filesystem;

// A closed 12 × 4 m room. Route 0 runs east along y = 2, route 1 north across it at x = 6.
constexpr char kRoom[] = R"({"format":"hybridmap.scene","version":1,"name":"hall",
  "floor":{"min":[0,0],"max":[12,4]},
  "ceilings":[{"name":"hall","min":[0,0],"max":[12,4],"height_m":2.8}],
  "walls":[{"from":[0,0],"to":[12,0],"height_m":3},{"from":[12,0],"to":[12,4],"height_m":3},
           {"from":[12,4],"to":[0,4],"height_m":3},{"from":[0,4],"to":[0,0],"height_m":3}],
  "objects":[],
  "robot":{"path":[[1,2],[11,2]],"extra_paths":[[[6,0.5],[6,3.5]]]}})";

// r0 stands at (1, 2) facing east and scans at 2.5 s on the fleet's clock; r1 drives north along
// x = 6 at 1 m/s from 1 s: at 2.5 s it crosses r0's view at (6, 2).
constexpr char kFleet[] = R"({"format":"hybridmap.fleet","version":1,"robots":[
  {"route":0,"sensor":"lms200","stops":1,"start_s":1.5,"odom_origin":"own"},
  {"route":1,"sensor":"sr4000","frames":30,"speed_m_s":1.0}]})";

Scene Room() {
  absl::StatusOr<Scene> scene = ParseScene(kRoom, ".");
  EXPECT_TRUE(scene.ok()) << scene.status();
  return *scene;
}

SimulationOptions Defaults() {
  SimulationOptions o;
  o.lms200.mixed_pixel_probability = 0.0;
  o.sr4000.mixed_pixel_probability = 0.0;
  return o;
}

int SurfaceIndex(const Simulator& sim, const std::string& id) {
  const std::vector<std::string> ids = sim.surface_ids();
  for (size_t i = 0; i < ids.size(); ++i) {
    if (ids[i] == id) return static_cast<int>(i);
  }
  return -1;
}

// How many of `scan`'s points are labelled `surface`; every one must lie in the box of size
// `size` at `pose` (map frame).
size_t PointsInBox(const Simulator& sim, const SimulatedScan& scan, int surface, const Pose2D& pose,
                   const Eigen::Vector3d& size) {
  const core::Pose map_from_sensor = scan.truth * sim.extrinsic();
  const core::Pose box = pose.To3D();
  size_t n = 0;
  for (size_t i = 0; i < scan.cloud.size(); ++i) {
    if (scan.labels[i] != surface) continue;
    const Eigen::Vector3d q =
        box.Inverse() * (map_from_sensor * scan.cloud.points[i].cast<double>());
    const double tol = 0.05;  // LMS200 σ 1 cm and 1 cm rounding
    EXPECT_LE(std::abs(q.x()), 0.5 * size.x() + tol);
    EXPECT_LE(std::abs(q.y()), 0.5 * size.y() + tol);
    EXPECT_GE(q.z(), -tol);
    EXPECT_LE(q.z(), size.z() + tol);
    ++n;
  }
  return n;
}

TEST(SimFleetTest, ARobotSeesTheOtherAsABoxAtItsTruePoseAtTheScansStamp) {
  const Scene scene = Room();
  absl::StatusOr<FleetSpec> fleet = ParseFleet(kFleet, Defaults());
  ASSERT_TRUE(fleet.ok()) << fleet.status();
  ASSERT_EQ(fleet->robots.size(), 2u);
  EXPECT_EQ(fleet->robots[0].id, "r0");
  EXPECT_EQ(fleet->robots[0].options.mode, RunMode::kStopAndScan);
  EXPECT_EQ(fleet->robots[1].options.mode, RunMode::kContinuous);
  EXPECT_EQ(fleet->robots[1].options.seed, 2u);  // defaults.seed + K
  auto sims = CreateFleet(scene, *fleet);
  ASSERT_TRUE(sims.ok()) << sims.status();
  Simulator& r0 = *(*sims)[0];
  Simulator& r1 = *(*sims)[1];
  ASSERT_EQ(r0.robots().size(), 1u);
  EXPECT_EQ(r0.robots()[0].id, "robot:r1");
  EXPECT_EQ(r0.stamp_ns(0), 2'500'000'000);
  const int surface = SurfaceIndex(r0, "robot:r1");
  ASSERT_GT(surface, 0);
  auto scan = r0.Scan(0);
  ASSERT_TRUE(scan.ok());
  const Pose2D there = r1.motion().At(r0.stamp_ns(0));
  EXPECT_NEAR(there.x, 6.0, 1e-9);
  EXPECT_NEAR(there.y, 2.0, 1e-6);
  EXPECT_GT(PointsInBox(r0, *scan, surface, there, fleet->robot_size_m),
            100u);  // 5 m away: ~6 × 25 rays
  // The own origin of r0 does not change what it sees: its truth is in the map frame.
  EXPECT_NEAR(scan->odometry.translation.norm(), 0.0, 1e-12);
  EXPECT_NEAR(scan->truth.translation.x(), 1.0, 1e-9);
  // r1's camera looks north along x = 6: r0 (at x = 1) is never in its frames, so no label.
  const int r0_surface = SurfaceIndex(r1, "robot:r0");
  ASSERT_GT(r0_surface, 0);
  auto frame = r1.Scan(15);
  ASSERT_TRUE(frame.ok());
  EXPECT_EQ(
      PointsInBox(r1, *frame, r0_surface, r0.motion().At(r1.stamp_ns(15)), fleet->robot_size_m),
      0u);
}

TEST(SimFleetTest, ARobotIsSeenOnlyDuringItsRunUnlessParkedRobotsAreVisible) {
  // r0 scans at 1 s; r1 starts at 5 s: parked at its start (6, 0.5), unseen by default.
  const Scene scene = Room();
  const std::string late = R"({"format":"hybridmap.fleet","version":1,"robots":[
    {"route":0,"sensor":"lms200","stops":1},
    {"route":1,"sensor":"lms200","stops":2,"start_s":4}]})";
  for (const bool parked : {false, true}) {
    nlohmann::json j = nlohmann::json::parse(late);
    j["visible_when_parked"] = parked;
    absl::StatusOr<FleetSpec> fleet = ParseFleet(j.dump(), Defaults());
    ASSERT_TRUE(fleet.ok()) << fleet.status();
    auto sims = CreateFleet(scene, *fleet);
    ASSERT_TRUE(sims.ok()) << sims.status();
    Simulator& r0 = *(*sims)[0];
    auto scan = r0.Scan(0);
    ASSERT_TRUE(scan.ok());
    const Pose2D start = (*sims)[1]->motion().At(r0.stamp_ns(0));
    EXPECT_NEAR(start.y, 0.5, 1e-9);
    const size_t seen =
        PointsInBox(r0, *scan, SurfaceIndex(r0, "robot:r1"), start, fleet->robot_size_m);
    EXPECT_EQ(seen > 50, parked) << seen;
  }
}

// Two robots whose runs ended before the third's scans: both are absent at once. Collapsed onto
// one point they aborted the simulator inside Embree's BVH build (an assertion on the mixed
// fleet of two LMS200 stop-and-scan robots and two shorter SR4000 runs).
TEST(SimFleetTest, RobotsAbsentAtOnceDoNotBreakTheOthersScans) {
  const Scene scene = Room();
  const std::string fleet_text = R"({"format":"hybridmap.fleet","version":1,"robots":[
    {"route":0,"sensor":"lms200","stops":2,"start_s":3},
    {"route":1,"sensor":"sr4000","frames":5},
    {"route":1,"sensor":"sr4000","frames":5,"start_at_m":1.5}]})";
  absl::StatusOr<FleetSpec> fleet = ParseFleet(fleet_text, Defaults());
  ASSERT_TRUE(fleet.ok()) << fleet.status();
  auto sims = CreateFleet(scene, *fleet);
  ASSERT_TRUE(sims.ok()) << sims.status();
  Simulator& r0 = *(*sims)[0];
  ASSERT_EQ(r0.robots().size(), 2u);
  for (int i = 0; i < r0.num_scans(); ++i) {
    auto scan = r0.Scan(i);
    ASSERT_TRUE(scan.ok()) << scan.status();
    // Neither absent robot is seen: no point carries its label.
    for (const char* id : {"robot:r1", "robot:r2"}) {
      const int surface = SurfaceIndex(r0, id);
      ASSERT_GT(surface, 0) << id;
      EXPECT_EQ(std::count(scan->labels.begin(), scan->labels.end(), surface), 0) << id;
    }
  }
}

TEST(SimFleetTest, BadFleetFilesAreClearErrors) {
  struct Case {
    std::string text;
    std::string message;
  };
  for (const Case& c : std::vector<Case>{
           {"{", "not valid JSON"},
           {R"({"format":"hybridmap.fleet","version":1,"robots":[]})", "fleet.robots: must be"},
           {R"({"format":"hybridmap.fleet","version":2,"robots":[{}]})", "fleet.version"},
           {R"({"format":"hybridmap.fleet","version":1,"robots":[{"rout":1}]})",
            "fleet.robots[0]: unknown key 'rout'"},
           {R"({"format":"hybridmap.fleet","version":1,"robots":[{"id":"a"},{"id":"a"}]})",
            "fleet.robots[1].id: is not unique"},
           {R"({"format":"hybridmap.fleet","version":1,"robots":[{"sensor":"kinect"}]})",
            "fleet.robots[0].sensor: unknown sensor"},
           {R"({"format":"hybridmap.fleet","version":1,"robots":[{"stops":0}]})",
            "fleet.robots[0].stops: must be an integer >= 1"}}) {
    absl::StatusOr<FleetSpec> fleet = ParseFleet(c.text, Defaults());
    ASSERT_FALSE(fleet.ok()) << c.message;
    EXPECT_EQ(fleet.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(fleet.status().message().find(c.message), std::string::npos)
        << fleet.status().message();
  }
}

TEST(SimFleetTest, WritesARunDirectoryPerRobotAndTheSameBytesTwice) {
  const Scene scene = Room();
  absl::StatusOr<FleetSpec> fleet = ParseFleet(kFleet, Defaults());
  ASSERT_TRUE(fleet.ok());
  const fs::path base =
      fs::temp_directory_path() /
      ("hybridmap_fleet_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
  fs::remove_all(base);
  ASSERT_TRUE(WriteFleetRun(scene, *fleet, "", (base / "a").string()).ok());
  ASSERT_TRUE(WriteFleetRun(scene, *fleet, "", (base / "b").string()).ok());
  for (const char* name :
       {"fleet.json", "robot_0/scan_000001.pcd", "robot_0/poses.txt", "robot_0/robots.json",
        "robot_0/labels/scan_000001.labels", "robot_1/scan_000030.pcd", "robot_1/groundtruth.txt",
        "robot_1/simulation.json"}) {
    ASSERT_TRUE(fs::exists(base / "a" / name)) << name;
    EXPECT_EQ(core::ReadFile((base / "a" / name).string()).value_or(""),
              core::ReadFile((base / "b" / name).string()).value_or(""))
        << name;
  }
  const nlohmann::json info =
      nlohmann::json::parse(core::ReadFile((base / "a" / "fleet.json").string()).value_or(""));
  ASSERT_EQ(info["robots"].size(), 2u);
  EXPECT_EQ(info["robots"][0]["dir"], "robot_0");
  EXPECT_EQ(info["robots"][0]["surface"], "robot:r0");
  EXPECT_EQ(info["robots"][0]["odom_frame"], "own");
  EXPECT_EQ(info["clock_start_ns"], 1'000'000'000);
  const nlohmann::json legend = nlohmann::json::parse(
      core::ReadFile((base / "a" / "robot_0" / "labels" / "surfaces.json").string()).value_or(""));
  EXPECT_EQ(legend["surfaces"].back(), "robot:r1");
  const nlohmann::json others = nlohmann::json::parse(
      core::ReadFile((base / "a" / "robot_0" / "robots.json").string()).value_or(""));
  ASSERT_EQ(others.size(), 1u);
  EXPECT_EQ(others[0]["id"], "robot:r1");
  EXPECT_NEAR(others[0]["track"][0]["y"].get<double>(), 2.0, 1e-6);
  fs::remove_all(base);
}

}  // namespace
}  // namespace hybridmap::sim
