// Whole runs in the default lab scene and in small synthetic scenes.
#include "sim/simulation.h"

#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <set>
#include <string>

#include "sim/motion.h"
#include "sim/scene.h"

namespace hybridmap::sim {
namespace {

const char kLabScene[] = HYBRIDMAP_SIM_DIR "/scenes/lab.json";

std::string Bytes(const SimulatedScan& s) {
  std::string out(reinterpret_cast<const char*>(&s.stamp_ns), sizeof(s.stamp_ns));
  for (const Eigen::Vector3f& p : s.cloud.points)
    out.append(reinterpret_cast<const char*>(p.data()), 12);
  out.append(reinterpret_cast<const char*>(s.cloud.intensity.data()), 4 * s.cloud.intensity.size());
  const core::Pose* poses[] = {&s.odometry, &s.truth};
  for (const core::Pose* p : poses) {
    out.append(reinterpret_cast<const char*>(p->translation.data()), 24);
    out.append(reinterpret_cast<const char*>(p->rotation.coeffs().data()), 32);
  }
  return out;
}

TEST(SceneTest, DefaultLabHasWhatTheIssueAsksFor) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok()) << scene.status();
  EXPECT_NEAR(scene->floor_max.x() - scene->floor_min.x(), 30.0, 3.0);
  EXPECT_NEAR(scene->floor_max.y() - scene->floor_min.y(), 15.0, 2.0);
  ASSERT_EQ(scene->ceilings.size(), 3u);  // corridor, hall, room
  for (const CeilingRegion& c : scene->ceilings) {
    EXPECT_GE(c.height_m, 2.8);
    EXPECT_LE(c.height_m, 3.5);
  }
  size_t doorways = 0;
  for (const Wall& w : scene->walls) doorways += w.openings.size();
  EXPECT_GE(doorways, 3u);
  absl::StatusOr<SceneGeometry> geometry = BuildSceneGeometry(*scene);
  ASSERT_TRUE(geometry.ok()) << geometry.status();
  size_t furniture = 0, distractors = 0, pillars = 0;
  for (const ObjectTruth& o : geometry->objects) {
    if (o.class_name == "pillar") {
      ++pillars;
    } else {
      ++furniture;
      distractors += o.in_library ? 0 : 1;
    }
  }
  EXPECT_GE(furniture, 30u);
  EXPECT_GE(distractors, 5u);
  EXPECT_GE(pillars, 2u);
}

TEST(SceneTest, BadScenesAreClearErrors) {
  const char* kMinimal = R"({"format":"hybridmap.scene","version":1,"name":"t",
    "floor":{"min":[0,0],"max":[5,5]},"ceilings":[],"walls":[],"objects":[],
    "robot":{"path":[[1,1],[2,1]]}})";
  EXPECT_TRUE(ParseScene(kMinimal, ".").ok());
  struct Case {
    std::string text;
    std::string message;
  };
  std::string unknown = kMinimal;
  unknown.replace(unknown.find("\"name\""), 6, "\"nmae\"");
  std::string version = kMinimal;
  version.replace(version.find("\"version\":1"), 11, "\"version\":2");
  std::string wall = kMinimal;
  wall.replace(
      wall.find("\"walls\":[]"), 10,
      R"("walls":[{"from":[0,0],"to":[1,0],"height_m":3,"openings":[{"at_m":0.5,"width_m":1}]}])");
  std::string object = kMinimal;
  object.replace(object.find("\"objects\":[]"), 12,
                 R"("objects":[{"id":"a","model":"desk","x":"1","y":2}])");
  for (const Case& c :
       std::vector<Case>{{"{", "not valid JSON"},
                         {unknown, "unknown key 'nmae'"},
                         {version, "scene.version: must be 1"},
                         {wall, "scene.walls[0].openings[0]: must lie within the wall"},
                         {object, "scene.objects[0].x: must be a number"}}) {
    absl::StatusOr<Scene> s = ParseScene(c.text, ".");
    ASSERT_FALSE(s.ok()) << c.message;
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(s.status().message().find(c.message), std::string::npos) << s.status().message();
  }
}

TEST(SceneTest, DoorwaysAreOpenAndWallsClosed) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  const TriangleMesh structure = BuildStructureMesh(*scene);
  auto raycaster = Raycaster::Create({&structure}, 0);
  ASSERT_TRUE(raycaster.ok());
  // From the corridor (8, 1.25, 1 m up) north through the 1.8 m doorway at x 7.1..8.9: the ray
  // crosses the hall to its north wall (inner face y = 14.9); at x = 5 it stops at the corridor
  // wall (face y = 2.4).
  std::vector<RayHit> hits;
  for (const double x : {8.0, 5.0}) {
    Eigen::Isometry3f pose = Eigen::Isometry3f::Identity();
    pose.translation() = Eigen::Vector3f(static_cast<float>(x), 1.25f, 1.0f);
    (*raycaster)->Cast(pose, {Eigen::Vector3f::UnitY()}, 50.0f, &hits);
    ASSERT_TRUE(hits[0].hit());
    EXPECT_NEAR(hits[0].range_m, x == 8.0 ? 14.9 - 1.25 : 2.4 - 1.25, 1e-4) << x;
  }
  // Straight up in the corridor: the 2.8 m ceiling.
  Eigen::Isometry3f pose = Eigen::Isometry3f::Identity();
  pose.translation() = Eigen::Vector3f(3.0f, 1.25f, 0.9f);
  (*raycaster)->Cast(pose, {Eigen::Vector3f::UnitZ()}, 50.0f, &hits);
  EXPECT_NEAR(hits[0].range_m, 2.8 - 0.9, 1e-4);
}

SimulationOptions SmallRun(SensorType sensor, uint64_t seed) {
  SimulationOptions o;
  o.sensor = sensor;
  o.seed = seed;
  o.mode = sensor == SensorType::kLms200 ? RunMode::kStopAndScan : RunMode::kContinuous;
  o.stops = 3;
  o.frames = 4;
  o.people = true;
  return o;
}

TEST(SimulationTest, SameSeedGivesTheSameBytesWhateverTheThreads) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  for (const SensorType sensor : {SensorType::kLms200, SensorType::kSr4000}) {
    SimulationOptions a = SmallRun(sensor, 42), b = a, c = a;
    a.num_threads = 2;
    b.num_threads = 1;
    c.seed = 43;
    auto sa = Simulator::Create(*scene, a), sb = Simulator::Create(*scene, b),
         sc = Simulator::Create(*scene, c);
    ASSERT_TRUE(sa.ok() && sb.ok() && sc.ok());
    // Scans asked for in different orders: the bytes must not depend on it.
    std::map<int, std::string> bytes_a, bytes_b;
    for (int i : {2, 0, 1}) {
      auto scan = (*sa)->Scan(i);
      ASSERT_TRUE(scan.ok());
      bytes_a[i] = Bytes(*scan);
    }
    for (int i : {0, 1, 2}) {
      auto scan = (*sb)->Scan(i);
      ASSERT_TRUE(scan.ok());
      bytes_b[i] = Bytes(*scan);
      auto other = (*sc)->Scan(i);
      ASSERT_TRUE(other.ok());
      EXPECT_NE(Bytes(*other), bytes_b[i]) << "a different seed must change scan " << i;
    }
    EXPECT_TRUE(bytes_a == bytes_b) << SensorTypeName(sensor);
    EXPECT_GT(bytes_a[1].size(), 100000u);
  }
}

TEST(SimulationTest, Lms200StopAndScanCastsTheFullRotatingFan) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kLms200, 1);
  o.stops = 10;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok()) << sim.status();
  EXPECT_EQ((*sim)->num_scans(), 10);
  EXPECT_EQ((*sim)->sensor().directions().size(), 361u * 360u);
  // Odometry starts at the true pose; the stops run from the start to the end of the route.
  EXPECT_EQ((*sim)->odometry(0).translation, (*sim)->truth(0).translation);
  EXPECT_NEAR((*sim)->truth(0).translation.x(), scene->robot_path.front().x(), 1e-9);
  EXPECT_NEAR((*sim)->truth(9).translation.y(), scene->robot_path.back().y(), 1e-9);
  auto scan = (*sim)->Scan(0);
  ASSERT_TRUE(scan.ok());
  EXPECT_GT(scan->cloud.size(), 120000u);  // the lab is closed: nearly every ray returns
  EXPECT_EQ(scan->cloud.intensity.size(), scan->cloud.size());
}

TEST(SimulationTest, PointsMappedByTruthAndExtrinsicLieInsideTheLab) {
  // Stop 0: the corridor's west end, floor z = 0, ceiling 2.8 m, walls at y = 0.1 and 2.4.
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kLms200, 3);
  o.people = false;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok());
  auto scan = (*sim)->Scan(0);
  ASSERT_TRUE(scan.ok());
  const core::Pose map_from_sensor = scan->truth * (*sim)->extrinsic();
  size_t floor = 0, ceiling = 0, outside = 0;
  for (const Eigen::Vector3f& p : scan->cloud.points) {
    const Eigen::Vector3d q = map_from_sensor * p.cast<double>();
    floor += std::abs(q.z()) < 0.04 ? 1 : 0;
    ceiling += std::abs(q.z() - 2.8) < 0.04 ? 1 : 0;
    const bool in_lab = q.z() > -0.04 && q.z() < 3.54 && q.x() > 0.06 && q.x() < 29.94 &&
                        q.y() > 0.06 && q.y() < 14.94;
    outside += in_lab ? 0 : 1;
  }
  const double n = static_cast<double>(scan->cloud.size());
  EXPECT_GT(floor / n, 0.2);                                // the lower half of every fan
  EXPECT_GT(ceiling / n, 0.2);                              // the upper half
  EXPECT_LT(outside / n, 0.001) << outside << " of " << n;  // noise at 4 σ only
}

TEST(SimulationTest, PointsLabelledWithAnObjectLieInThatObjectsBox) {
  // objects.json's poses and sizes against what the sensor saw, at three stops in the hall/room.
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kLms200, 5);
  o.people = false;
  o.stops = 10;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok());
  const std::vector<std::string> ids = (*sim)->surface_ids();
  ASSERT_EQ(ids.size(), 1 + (*sim)->objects().size());
  EXPECT_EQ(ids[0], "structure");
  size_t checked = 0;
  std::set<std::string> seen;
  for (const int stop : {3, 5, 8}) {
    auto scan = (*sim)->Scan(stop);
    ASSERT_TRUE(scan.ok());
    ASSERT_EQ(scan->labels.size(), scan->cloud.size());
    const core::Pose map_from_sensor = scan->truth * (*sim)->extrinsic();
    for (size_t i = 0; i < scan->cloud.size(); ++i) {
      const int32_t label = scan->labels[i];
      if (label < 1) continue;  // structure, mixed pixels
      const ObjectTruth& object = (*sim)->objects()[static_cast<size_t>(label - 1)];
      ASSERT_EQ(ids[static_cast<size_t>(label)], object.id);
      const Eigen::Vector3d p = map_from_sensor * scan->cloud.points[i].cast<double>();
      const Eigen::Vector3d q = object.rotation.conjugate() * (p - object.position);
      const Eigen::Vector3d half = 0.5 * object.size_m.cast<double>();
      const double tol = 0.05;  // 1 cm noise + 1 cm rounding, at 2.5 σ
      ASSERT_LE(std::abs(q.x()), half.x() + tol) << object.id;
      ASSERT_LE(std::abs(q.y()), half.y() + tol) << object.id;
      ASSERT_GE(q.z(), -tol) << object.id;
      ASSERT_LE(q.z(), object.size_m.z() + tol) << object.id;
      seen.insert(object.id);
      ++checked;
    }
  }
  EXPECT_GT(checked, 10000u);
  EXPECT_GT(seen.size(), 15u);
}

TEST(SimulationTest, Sr4000ContinuousRunStaysAtTheConfiguredRate) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kSr4000, 1);
  o.frames = 30;
  o.rate_hz = 20.0;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok());
  ASSERT_EQ((*sim)->num_scans(), 30);
  for (int i = 1; i < 30; ++i) EXPECT_EQ((*sim)->stamp_ns(i) - (*sim)->stamp_ns(i - 1), 50'000'000);
  EXPECT_EQ((*sim)->extrinsic().translation, Eigen::Vector3d(-0.77, 0.0, 1.4));
  o.rate_hz = 5.0;
  EXPECT_EQ(Simulator::Create(*scene, o).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SimulationTest, KeyframesKeepAFramePerMetreOrTurnOfTheStream) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kSr4000, 1);
  o.frames = 600;
  auto stream = Simulator::Create(*scene, o);
  ASSERT_TRUE(stream.ok());
  o.keyframe_spacing_m = 1.0;
  o.keyframe_spacing_rad = 30.0 * M_PI / 180.0;
  auto keyframes = Simulator::Create(*scene, o);
  ASSERT_TRUE(keyframes.ok());
  const int n = (*keyframes)->num_scans();
  EXPECT_GT(n, 20);  // the lab's 34 m route
  EXPECT_LT(n, 60);
  // The first frame of the stream, then each one the odometry moved 1 m or turned 30° from the
  // last kept: every kept frame is one of the stream's, in order.
  EXPECT_EQ((*keyframes)->stamp_ns(0), (*stream)->stamp_ns(0));
  int j = 0;
  for (int i = 1; i < n; ++i) {
    const core::Pose motion = (*keyframes)->odometry(i - 1).Inverse() * (*keyframes)->odometry(i);
    EXPECT_TRUE(motion.translation.head<2>().norm() >= 1.0 ||
                Eigen::AngleAxisd(motion.rotation).angle() >= 30.0 * M_PI / 180.0)
        << "keyframe " << i;
    while (j < (*stream)->num_scans() && (*stream)->stamp_ns(j) < (*keyframes)->stamp_ns(i)) ++j;
    ASSERT_LT(j, (*stream)->num_scans());
    EXPECT_EQ((*stream)->stamp_ns(j), (*keyframes)->stamp_ns(i));
    EXPECT_EQ((*stream)->odometry(j).translation, (*keyframes)->odometry(i).translation);
  }
  o.keyframe_spacing_m = -1.0;
  EXPECT_EQ(Simulator::Create(*scene, o).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SimulationTest, PlanarLaserScansAHorizontalFanAtItsMountHeight) {
  // Frame 0: the corridor's west end (walls at y = 0.1 and 2.4), the laser 0.3 m up.
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kSr4000, 1);
  o.frames = 10;
  o.people = false;
  o.planar_laser = true;
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok()) << sim.status();
  ASSERT_TRUE((*sim)->has_planar_laser());
  auto laser = (*sim)->LaserScan(0);
  ASSERT_TRUE(laser.ok());
  auto camera = (*sim)->Scan(0);
  ASSERT_TRUE(camera.ok());
  EXPECT_EQ(laser->stamp_ns, camera->stamp_ns);
  EXPECT_EQ(laser->truth.translation, camera->truth.translation);
  ASSERT_GT(laser->cloud.size(), 300u);  // of 361 beams: everything in a closed lab but misses
  ASSERT_LE(laser->cloud.size(), 361u);
  const core::Pose map_from_laser = laser->truth * (*sim)->laser_extrinsic();
  size_t side_walls = 0;
  for (const Eigen::Vector3f& p : laser->cloud.points) {
    const Eigen::Vector3d q = map_from_laser * p.cast<double>();
    EXPECT_NEAR(q.z(), 0.3, 1e-4);  // a horizontal fan
    EXPECT_LE(p.norm(), 30.0f);
    EXPECT_GE(p.x(), -1e-4f);  // 180° ahead of the robot
    side_walls += std::abs(q.y() - 0.1) < 0.04 || std::abs(q.y() - 2.4) < 0.04 ? 1 : 0;
  }
  EXPECT_GT(side_walls, laser->cloud.size() / 2);
  // Without the option there is no laser; stop-and-scan runs refuse it.
  o.planar_laser = false;
  auto plain = Simulator::Create(*scene, o);
  ASSERT_TRUE(plain.ok());
  EXPECT_EQ((*plain)->LaserScan(0).status().code(), absl::StatusCode::kFailedPrecondition);
  SimulationOptions stops = SmallRun(SensorType::kLms200, 3);
  stops.planar_laser = true;
  EXPECT_EQ(Simulator::Create(*scene, stops).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SimulationTest, OwnOriginOdometryIsTheMapRunsSeenFromTheTrueStart) {
  // Same seed: own(i) composed with the true start is the map-origin run's odometry(i); the
  // truth and the scans' bytes do not change. Both modes, the laser too.
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions stops = SmallRun(SensorType::kLms200, 4);
  stops.robot = 2;
  SimulationOptions frames = SmallRun(SensorType::kSr4000, 4);
  frames.frames = 40;
  frames.planar_laser = true;
  for (const SimulationOptions& map_options : {stops, frames}) {
    SimulationOptions own_options = map_options;
    own_options.odom_origin = OdometryOrigin::kOwn;
    auto map = Simulator::Create(*scene, map_options), own = Simulator::Create(*scene, own_options);
    ASSERT_TRUE(map.ok() && own.ok()) << own.status();
    ASSERT_EQ((*own)->num_scans(), (*map)->num_scans());
    const core::Pose start = (*map)->truth(0);
    EXPECT_GT(start.translation.norm(), 1.0);  // the test means something
    EXPECT_NEAR((*own)->odometry(0).translation.norm(), 0.0, 1e-12);
    for (int i = 0; i < (*own)->num_scans(); ++i) {
      const core::Pose composed = start * (*own)->odometry(i);
      EXPECT_NEAR((composed.translation - (*map)->odometry(i).translation).norm(), 0.0, 1e-9) << i;
      EXPECT_NEAR(composed.rotation.angularDistance((*map)->odometry(i).rotation), 0.0, 1e-9) << i;
      EXPECT_EQ((*own)->truth(i).translation, (*map)->truth(i).translation);
      EXPECT_EQ((*own)->stamp_ns(i), (*map)->stamp_ns(i));
    }
    const int last = (*own)->num_scans() - 1;
    auto a = (*map)->Scan(last), b = (*own)->Scan(last);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->cloud.points, b->cloud.points);
    EXPECT_EQ(a->labels, b->labels);
    if ((*own)->has_planar_laser()) {
      auto laser = (*own)->LaserScan(last);
      ASSERT_TRUE(laser.ok());
      EXPECT_EQ(laser->odometry.translation, b->odometry.translation);
    }
  }
  // A start offset belongs to a map origin.
  SimulationOptions offset = stops;
  offset.odom_origin = OdometryOrigin::kOwn;
  offset.odometry.start_offset_x_m = 0.5;
  EXPECT_EQ(Simulator::Create(*scene, offset).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SimulationTest, StartAtReverseAndLengthChooseThePartOfTheRoute) {
  // The lab's route 0 begins (1.5, 1.25) → (8, 1.25) east along the corridor (docs/simulator.md).
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  const PathFollower route(scene->robot_path);
  std::vector<Eigen::Vector2d> backwards(scene->robot_path.rbegin(), scene->robot_path.rend());
  const PathFollower reversed(backwards);
  for (const RunMode mode : {RunMode::kStopAndScan, RunMode::kContinuous}) {
    SimulationOptions o = SmallRun(SensorType::kLms200, 2);
    o.mode = mode;
    o.stops = 4;
    o.frames = 300;  // at most 1.2 m/s: the rest of the route in 30 s
    o.start_at_m = 2.0;
    auto rest = Simulator::Create(*scene, o);
    ASSERT_TRUE(rest.ok()) << rest.status();
    const Pose2D start = route.At(2.0), end = route.At(route.length_m());
    EXPECT_NEAR(((*rest)->truth(0).translation.head<2>() - Eigen::Vector2d(3.5, 1.25)).norm(), 0,
                1e-9);
    const int last = (*rest)->num_scans() - 1;
    EXPECT_NEAR(((*rest)->truth(last).translation.head<2>() - Eigen::Vector2d(end.x, end.y)).norm(),
                0.0, 1e-9);
    EXPECT_EQ((*rest)->odometry(0).translation, (*rest)->truth(0).translation);
    EXPECT_NEAR(Eigen::AngleAxisd((*rest)->truth(0).rotation).angle(), std::abs(start.yaw_rad),
                1e-9);
    // 6 m from there, driven backwards from the route's end.
    o.start_at_m = 1.0;
    o.length_m = 6.0;
    o.reverse = true;
    auto part = Simulator::Create(*scene, o);
    ASSERT_TRUE(part.ok());
    const int n = (*part)->num_scans();
    const Pose2D from = reversed.At(1.0), to = reversed.At(7.0);
    EXPECT_NEAR(((*part)->truth(0).translation.head<2>() - Eigen::Vector2d(from.x, from.y)).norm(),
                0.0, 1e-9);
    EXPECT_NEAR(((*part)->truth(n - 1).translation.head<2>() - Eigen::Vector2d(to.x, to.y)).norm(),
                0.0, 1e-9);
    // Heading along the reversed route: opposite to the forward route's at the same place.
    const Pose2D forward = route.At(route.length_m() - 3.0), backward = reversed.At(3.0);
    EXPECT_NEAR(std::abs(core::WrapAngle(forward.yaw_rad - backward.yaw_rad)), M_PI, 1e-6);
    // The true pose at any stamp: the scans' truth at theirs; held before and after the run.
    for (int i = 0; i < n; ++i) {
      const Pose2D at = (*part)->motion().At((*part)->stamp_ns(i));
      EXPECT_NEAR((at.To3D().translation - (*part)->truth(i).translation).norm(), 0.0, 1e-6) << i;
    }
    const Pose2D before = (*part)->motion().At(0), after = (*part)->motion().At(int64_t{1} << 60);
    EXPECT_NEAR(before.x, from.x, 1e-9);
    EXPECT_NEAR(after.y, to.y, 1e-9);
    // Deterministic.
    auto again = Simulator::Create(*scene, o);
    ASSERT_TRUE(again.ok());
    auto a = (*part)->Scan(n - 1), b = (*again)->Scan(n - 1);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(Bytes(*a), Bytes(*b));
    o.start_at_m = 1000.0;
    EXPECT_EQ(Simulator::Create(*scene, o).status().code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST(SimulationTest, StopAndScanMotionStandsAtEachStopThenDrives) {
  absl::StatusOr<Scene> scene = LoadScene(kLabScene);
  ASSERT_TRUE(scene.ok());
  SimulationOptions o = SmallRun(SensorType::kLms200, 2);
  o.stops = 3;
  o.length_m = 4.0;  // along the corridor: stops 2 m apart
  auto sim = Simulator::Create(*scene, o);
  ASSERT_TRUE(sim.ok());
  // Stop 0 at t = 1 s, standing 10 s, then 4 s to the next stop at 0.5 m/s.
  EXPECT_EQ((*sim)->stamp_ns(1), 1'000'000'000 + 14'000'000'000);
  EXPECT_NEAR((*sim)->motion().At(6'000'000'000).x, 1.5, 1e-9);   // standing at stop 0
  EXPECT_NEAR((*sim)->motion().At(13'000'000'000).x, 2.5, 1e-9);  // halfway to stop 1
  EXPECT_NEAR((*sim)->motion().At(20'000'000'000).x, 3.5, 1e-9);  // standing at stop 1
}

TEST(SimulationTest, TwinRoomsLookTheSameFromInsideAndRouteZeroLeavesIntoTheCorridor) {
  absl::StatusOr<Scene> scene = LoadScene(HYBRIDMAP_SIM_DIR "/scenes/twin_rooms.json");
  ASSERT_TRUE(scene.ok()) << scene.status();
  ASSERT_EQ(scene->extra_robot_paths.size(), 2u);
  // The same models at the same poses, room B 8 m east of room A.
  std::map<std::string, const PlacedObject*> by_id;
  for (const PlacedObject& o : scene->objects) by_id[o.id] = &o;
  size_t pairs = 0;
  for (const PlacedObject& a : scene->objects) {
    if (a.id.rfind("room_a_", 0) != 0) continue;
    const PlacedObject* b = by_id["room_b_" + a.id.substr(7)];
    ASSERT_NE(b, nullptr) << a.id;
    EXPECT_EQ(b->model_id, a.model_id);
    EXPECT_NEAR((b->position - a.position - Eigen::Vector3d(8, 0, 0)).norm(), 0.0, 1e-9) << a.id;
    EXPECT_EQ(b->yaw_rad, a.yaw_rad);
    ++pairs;
  }
  EXPECT_EQ(2 * pairs, scene->objects.size());
  EXPECT_GE(pairs, 8u);
  // Route 0 starts in room A; route 2 is its loop in room B: the same relative pose, and (but
  // for the rays that leave through the doorway) the same ranges.
  SimulationOptions o = SmallRun(SensorType::kLms200, 1);
  o.people = false;
  o.stops = 6;
  auto in_a = Simulator::Create(*scene, o);
  o.robot = 2;
  auto in_b = Simulator::Create(*scene, o);
  ASSERT_TRUE(in_a.ok() && in_b.ok()) << in_a.status();
  EXPECT_NEAR(((*in_b)->truth(0).translation - (*in_a)->truth(0).translation).x(), 8.0, 1e-9);
  std::vector<RayHit> a, b;
  ASSERT_TRUE((*in_a)->CastScan(0, &a).ok());
  ASSERT_TRUE((*in_b)->CastScan(0, &b).ok());
  ASSERT_EQ(a.size(), b.size());
  size_t same = 0;
  for (size_t i = 0; i < a.size(); ++i)
    same += std::abs(a[i].range_m - b[i].range_m) < 1e-3 ? 1 : 0;
  EXPECT_GT(static_cast<double>(same) / static_cast<double>(a.size()), 0.99);
  // The route leaves room A (x < 8, y > 2.5) through its doorway into the corridor (y < 2.5);
  // every stop's scan is a closed scene's.
  const int last = (*in_a)->num_scans() - 1;
  EXPECT_LT((*in_a)->truth(0).translation.x(), 8.0);
  EXPECT_GT((*in_a)->truth(0).translation.y(), 2.5);
  EXPECT_LT((*in_a)->truth(last).translation.y(), 2.5);
  auto scan = (*in_a)->Scan(last);
  ASSERT_TRUE(scan.ok());
  EXPECT_GT(scan->cloud.size(), 120000u);
  // The mapping robot (route 1) covers both rooms and the corridor's branch.
  SimulationOptions mapper = SmallRun(SensorType::kSr4000, 1);
  mapper.robot = 1;
  mapper.frames = 700;  // 74 m at 1.2 m/s
  mapper.odom_origin = OdometryOrigin::kOwn;
  auto sim = Simulator::Create(*scene, mapper);
  ASSERT_TRUE(sim.ok()) << sim.status();
  auto frame = (*sim)->Scan(699);
  ASSERT_TRUE(frame.ok());
  EXPECT_GT(frame->cloud.size(), 10000u);
  EXPECT_GT((*sim)->truth(699).translation.y(), 10.0);  // the branch's dead end
}

TEST(OdometryTest, DriftMatchesTheConfiguredModelOnAStraightLine) {
  // 10 m straight in 5 cm steps, noise off: the error is exactly the systematic part.
  OdometryOptions o;
  o.trans_noise_m_per_sqrt_m = 0.0;
  o.yaw_noise_rad_per_sqrt_m = 0.0;
  o.yaw_drift_rad_per_m = 0.0;
  OdometrySimulator odom(o, {0, 0, 0}, 1);
  for (int i = 0; i < 200; ++i) odom.Step({i * 0.05, 0, 0}, {(i + 1) * 0.05, 0, 0});
  EXPECT_NEAR(odom.pose().x, 10.0 + odom.scale_sign() * 0.2, 1e-9);  // 2 % of 10 m
  EXPECT_NEAR(odom.pose().y, 0.0, 1e-12);
  // Yaw drift 1°/m: 10° after 10 m, whatever the step size.
  for (const double step : {0.05, 1.0}) {
    OdometryOptions y = o;
    y.yaw_drift_rad_per_m = M_PI / 180.0;
    OdometrySimulator yaw(y, {0, 0, 0}, 1);
    const int n = static_cast<int>(std::lround(10.0 / step));
    for (int i = 0; i < n; ++i) yaw.Step({i * step, 0, 0}, {(i + 1) * step, 0, 0});
    EXPECT_NEAR(yaw.pose().yaw_rad, yaw.yaw_sign() * 10.0 * M_PI / 180.0, 1e-9) << step;
  }
}

TEST(OdometryTest, RandomWalkGrowsWithTheSquareRootOfDistance) {
  OdometryOptions o;
  o.scale_error = 0.0;
  o.yaw_drift_rad_per_m = 0.0;
  o.yaw_noise_rad_per_sqrt_m = 0.0;
  o.trans_noise_m_per_sqrt_m = 0.01;
  double sum_sq = 0.0;
  const int runs = 400;
  for (int r = 0; r < runs; ++r) {
    OdometrySimulator odom(o, {0, 0, 0}, static_cast<uint64_t>(r));
    for (int i = 0; i < 100; ++i) odom.Step({i * 0.04, 0, 0}, {(i + 1) * 0.04, 0, 0});
    sum_sq += odom.pose().y * odom.pose().y;
  }
  // Lateral σ after 4 m: 0.01 · sqrt(4) = 2 cm (±10 % for 400 runs).
  EXPECT_NEAR(std::sqrt(sum_sq / runs), 0.02, 0.002);
}

}  // namespace
}  // namespace hybridmap::sim
