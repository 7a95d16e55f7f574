#include "mapping/geometry/planar_laser.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "mapping/registration/options.h"
#include "mapping/registration/scan_registrar.h"
#include "mapping/testing/synthetic_room.h"

namespace hybridmap::mapping {
namespace {

struct Segment {
  Eigen::Vector2d a, b;
};

// A 180° fan of 361 beams from `pose` (x, y, yaw) against `walls`, range noise σ `sigma_m`, in
// the laser frame (x ahead, y left); misses beyond 30 m are dropped.
std::vector<Eigen::Vector2d> CastFan(const std::vector<Segment>& walls, const Pose2& pose,
                                     double sigma_m, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma_m);
  std::vector<Eigen::Vector2d> out;
  for (int b = 0; b <= 360; ++b) {
    const double local = (-90.0 + 0.5 * b) * M_PI / 180.0;
    const Eigen::Vector2d d(std::cos(pose.z() + local), std::sin(pose.z() + local));
    double best = 30.0;
    for (const Segment& w : walls) {
      const Eigen::Vector2d e = w.b - w.a;
      const double den = d.x() * (-e.y()) - d.y() * (-e.x());
      if (std::abs(den) < 1e-12) continue;
      const Eigen::Vector2d r = w.a - pose.head<2>();
      const double t = (r.x() * (-e.y()) - r.y() * (-e.x())) / den;
      const double u = (d.x() * r.y() - d.y() * r.x()) / den;
      if (t > 0.05 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
    }
    if (best >= 30.0) continue;
    const double range = best + noise(rng);
    out.emplace_back(range * std::cos(local), range * std::sin(local));
  }
  return out;
}

std::vector<Segment> Box(double x0, double y0, double x1, double y1) {
  return {{{x0, y0}, {x1, y0}}, {{x1, y0}, {x1, y1}}, {{x1, y1}, {x0, y1}}, {{x0, y1}, {x0, y0}}};
}

std::vector<Segment> Room() {
  std::vector<Segment> walls = Box(0.0, 0.0, 12.0, 7.0);
  for (const Segment& s : Box(6.0, 3.0, 6.4, 3.4)) walls.push_back(s);  // a pillar
  return walls;
}

Eigen::Matrix3d Information(double sigma_m, double sigma_rad) {
  return Eigen::Vector3d(1.0 / (sigma_m * sigma_m), 1.0 / (sigma_m * sigma_m),
                         1.0 / (sigma_rad * sigma_rad))
      .asDiagonal();
}

// The matcher alone: every return enters the map at once.
PlanarLaserOptions Immediate() {
  PlanarLaserOptions o;
  o.confirm_scans = 1;
  return o;
}

TEST(PlanarLaserMapTest, RecoversAnOffsetGuessInARoom) {
  const std::vector<Segment> walls = Room();
  PlanarLaserMap map(Immediate());
  const Pose2 first(1.5, 2.0, 0.1);
  map.Insert(CastFan(walls, first, 0.01, 1), first);
  const Pose2 truth(1.9, 2.15, 0.1 + 3.0 * M_PI / 180.0);
  const Pose2 guess = truth + Pose2(0.04, -0.03, 1.0 * M_PI / 180.0);
  const PlanarMatch match =
      map.Match(CastFan(walls, truth, 0.01, 2), guess, Information(0.1, 5.0 * M_PI / 180.0));
  ASSERT_TRUE(match.converged);
  EXPECT_NEAR(match.pose.x(), truth.x(), 0.005);
  EXPECT_NEAR(match.pose.y(), truth.y(), 0.005);
  EXPECT_NEAR(match.pose.z(), truth.z(), 0.1 * M_PI / 180.0);
  EXPECT_GT(match.inlier_ratio, 0.9);
  EXPECT_LT(match.rmse_m, 0.02);
  EXPECT_GT(match.pairs, 200);
}

TEST(PlanarLaserMapTest, KeepsThePriorAlongACorridorWhoseEndsItCannotSee) {
  // Two walls 2 m apart, 100 m long: nothing observes the position along them.
  const std::vector<Segment> walls = {{{-50.0, -1.0}, {50.0, -1.0}}, {{-50.0, 1.0}, {50.0, 1.0}}};
  PlanarLaserMap map(Immediate());
  const Pose2 first(0.0, 0.0, 0.0);
  map.Insert(CastFan(walls, first, 0.01, 3), first);
  const Pose2 truth(0.5, 0.1, 0.0);
  const Pose2 guess = truth + Pose2(0.05, 0.03, 0.0);
  const PlanarMatch match =
      map.Match(CastFan(walls, truth, 0.01, 4), guess, Information(0.01, 0.01));
  ASSERT_TRUE(match.converged);
  EXPECT_NEAR(match.pose.y(), truth.y(), 0.003);  // across: the walls
  // Along: the prior (5 cm off the truth) holds; the data moves it by under a tenth of that.
  EXPECT_NEAR(match.pose.x(), guess.x(), 0.005);
  EXPECT_GT(match.covariance(0, 0), 0.5 * 0.01 * 0.01);  // the data adds little information
  EXPECT_LT(match.covariance(1, 1), 0.1 * 0.01 * 0.01);  // across, it decides
}

TEST(PlanarLaserMapTest, ReturnsOutOfThePlaneOrRangeAreDropped) {
  PlanarLaserMap map({});
  const std::vector<Eigen::Vector3d> points = {{1.0, 0.0, 0.3},         {2.0, 0.5, 0.31},
                                               {3.0, -1.0, 0.29},  // the scan plane
                                               {1.0, 1.0, 1.3},    // 1 m above it
                                               {0.05, 0.0, 0.3},   // closer than min_range_m
                                               {40.0, 0.0, 0.3},   // beyond max_range_m
                                               {std::nan(""), 0.0, 0.3}};
  const std::vector<Eigen::Vector2d> kept = map.PlanarReturns(points, Eigen::Vector2d::Zero());
  ASSERT_EQ(kept.size(), 3u);
  EXPECT_EQ(kept[1], Eigen::Vector2d(2.0, 0.5));
}

TEST(PlanarLaserMapTest, LaterReturnsWhereTheMapHasSomeAreNotAdded) {
  // A wall along x at y = 1.0 m, returns 1 cm apart, then the same wall 15 mm further out (a
  // drifted pose): the map keeps the first returns at min_spacing_m (2 cm) and adds none of the
  // drifted ones, so a scan of the wall at y = 1.0 m matches at y offset 0.
  std::vector<Eigen::Vector2d> wall, drifted;
  for (int i = 0; i <= 300; ++i) {
    wall.emplace_back(0.01 * i, 1.0);
    drifted.emplace_back(0.01 * i, 1.015);
  }
  PlanarLaserMap map(Immediate());
  const size_t first = map.Insert(wall, Pose2::Zero());
  EXPECT_GE(first, 100u);  // every second or third return: 2–3 cm apart
  EXPECT_LE(first, 151u);
  EXPECT_EQ(map.Insert(drifted, Pose2::Zero()), 0u);
  EXPECT_EQ(map.points(), first);
  const PlanarMatch match = map.Match(wall, Pose2::Zero(), Information(0.1, 0.1));
  ASSERT_TRUE(match.converged);
  EXPECT_NEAR(match.pose.y(), 0.0, 0.001);
  EXPECT_LT(match.rmse_m, 0.001);
  // A new stretch of the wall is added.
  EXPECT_EQ(map.Insert({{3.5, 1.0}, {3.51, 1.0}, {3.6, 1.0}}, Pose2::Zero()), 2u);
}

TEST(PlanarLaserMapTest, AWalkingPersonLeavesNoTrailAndTheFirstScansGhostIsTakenOut) {
  // The room seen from a standing robot, with a person (a 0.5 m box) walking 0.11 m per scan
  // across its view: the person is in the first scan too.
  const std::vector<Segment> room = Room();
  const Pose2 robot(1.5, 2.0, 0.0);
  PlanarLaserMap map({});  // confirm_scans 3 within 10 scans
  auto scan_at = [&](int k) {
    std::vector<Segment> walls = room;
    const double x = 3.0 + 0.11 * k;
    for (const Segment& s : Box(x, 1.75, x + 0.5, 2.25)) walls.push_back(s);
    return CastFan(walls, robot, 0.01, 100 + k);
  };
  auto person_points = [&]() {
    size_t n = 0;
    // Count map returns inside the band the person walked through (x 2.9–6.5, y 1.7–2.3),
    // probing the matcher: returns placed there pair with a map line only if the map has one.
    std::vector<Eigen::Vector2d> probe;
    for (double x = 2.9; x < 6.5; x += 0.05) {
      for (double y = 1.7; y < 2.3; y += 0.05) probe.emplace_back(x - robot.x(), y - robot.y());
    }
    const PlanarMatch m =
        map.Match(probe, Pose2(robot.x(), robot.y(), 0.0), Information(1e-4, 1e-4));
    n = static_cast<size_t>(m.pairs);
    return n;
  };
  map.Insert(scan_at(0), robot);
  EXPECT_GT(map.points(), 200u);
  EXPECT_EQ(map.confirmed_points(), 0u);  // the first scan: provisional
  for (int k = 1; k <= 20; ++k) map.Insert(scan_at(k), robot);
  // The room's walls were confirmed by the later scans; the first scan's view of the person and
  // every later one were not.
  EXPECT_GT(map.confirmed_points(), 200u);
  EXPECT_EQ(map.confirmed_points(), map.points());
  EXPECT_EQ(person_points(), 0u);
  // Standing still, the same person would have been confirmed: the test can fail.
  PlanarLaserMap still({});
  for (int k = 0; k <= 5; ++k) still.Insert(scan_at(0), robot);
  const PlanarMatch m = still.Match(scan_at(0), robot, Information(0.1, 0.1));
  EXPECT_GT(m.inlier_ratio, 0.95);  // the person's returns pair with the map
}

// A corridor 3 m wide and 40 m long, a pillar in every recess of its north wall (every 4 m), for
// a robot that sends keyframes a metre apart.
std::vector<Segment> Corridor() {
  std::vector<Segment> walls = {
      {{0.0, 0.0}, {40.0, 0.0}}, {{0.0, 0.0}, {0.0, 3.0}}, {{40.0, 0.0}, {40.0, 3.0}}};
  for (double x = 0.0; x < 40.0; x += 4.0) {
    walls.push_back({{x, 3.0}, {x + 3.0, 3.0}});  // the wall, then a 1 m recess 0.5 m deep
    walls.push_back({{x + 3.0, 3.0}, {x + 3.0, 3.5}});
    walls.push_back({{x + 3.0, 3.5}, {x + 4.0, 3.5}});
    walls.push_back({{x + 4.0, 3.5}, {x + 4.0, 3.0}});
    for (const Segment& p : Box(x + 1.5, 2.6, x + 1.7, 2.8)) walls.push_back(p);
  }
  return walls;
}

// Keyframes 1 m apart along the corridor, heading swinging ±15°, each matched from a guess 4 cm
// and 1° off and inserted at its match: the largest position error (m), or infinity when one
// keyframe did not converge or fell below the registrar's 0.3 inlier share.
double KeyframeRun(const PlanarLaserOptions& options) {
  const std::vector<Segment> walls = Corridor();
  PlanarLaserMap map(options);
  double worst = 0.0;
  for (int k = 0; k < 30; ++k) {
    const Pose2 truth(2.0 + k, 1.5, (k % 2 == 0 ? 15.0 : -15.0) * M_PI / 180.0);
    const std::vector<Eigen::Vector2d> fan = CastFan(walls, truth, 0.01, 300 + k);
    if (map.empty()) {
      map.Insert(fan, truth);
      continue;
    }
    const Pose2 guess = truth + Pose2(0.03, -0.025, 1.0 * M_PI / 180.0);
    const PlanarMatch m = map.Match(fan, guess, Information(0.1, 3.0 * M_PI / 180.0));
    if (!m.converged || m.inlier_ratio < 0.3) return std::numeric_limits<double>::infinity();
    worst = std::max(worst, (m.pose.head<2>() - truth.head<2>()).norm());
    map.Insert(fan, m.pose);
  }
  return worst;
}

TEST(PlanarLaserMapTest, KeyframesAMetreApartAreMatchedAgainstTheirProvisionalReturns) {
  const double keyframes = KeyframeRun({});
  EXPECT_LT(keyframes, 0.01);
  // Treated as a dense stream (each return waits for three scans' confirmation before it is
  // matched against), the map lags behind the keyframes and the matches slide (5 cm) or fail
  // (the lab's SR4000 route sent as keyframes: 26 of 34 laser scans refused): the test can fail.
  PlanarLaserOptions stream;
  stream.keyframe_spacing_m = 1e9;
  stream.keyframe_spacing_rad = 10.0;
  const double as_stream = KeyframeRun(stream);
  EXPECT_GT(as_stream, 0.03);
  std::printf("  keyframes 1 m apart: worst error %.4f m; matched as a stream %.4f m\n", keyframes,
              as_stream);
}

TEST(PlanarLaserMapTest, AWallSeenFromItsOtherSideDoesNotPullTheScanOntoItsNearFace) {
  // Two rooms split by a partition 0.2 m thick (x 9.9–10.1) with a door in its north half. The
  // map is robot A's view of the west room, facing east and west. Robot B, in the east room
  // facing west, sees the partition's east face, 0.2 m from the west face the map holds, and
  // the west room's far wall through the door.
  std::vector<Segment> walls = Box(0.0, 0.0, 20.0, 8.0);
  for (const Segment& w : Box(9.9, 0.0, 10.1, 4.0)) walls.push_back(w);
  PlanarLaserMap map(Immediate());
  for (const Pose2& a : {Pose2(5.0, 2.0, 0.0), Pose2(5.0, 2.0, M_PI)}) {
    map.Insert(CastFan(walls, a, 0.01, 21), a);
  }
  const Pose2 b(15.0, 6.0, M_PI);
  const PlanarMatch m = map.Match(CastFan(walls, b, 0.01, 22), b + Pose2(0.03, -0.02, 0.005),
                                  Information(0.5, 5.0 * M_PI / 180.0));
  ASSERT_TRUE(m.converged);
  // Paired with the near face regardless of side, the scan slid towards it (the fault this
  // checks: lab route 1 joining route 0's map came out 19–21 cm off at the east lab's wall).
  EXPECT_NEAR(m.pose.x(), b.x(), 0.01);
  EXPECT_NEAR(m.pose.y(), b.y(), 0.01);
}

// The planar laser scan 3D-embedded (laser frame = fan in its x–y plane) for the registrar.
core::PointCloud ToCloud(const std::vector<Eigen::Vector2d>& fan) {
  core::PointCloud cloud;
  for (const Eigen::Vector2d& p : fan) {
    cloud.points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.0f);
  }
  return cloud;
}

core::Pose PoseOf(const Pose2& p) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(p.x(), p.y(), 0.0);
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(p.z(), Eigen::Vector3d::UnitZ()));
  return pose;
}

TEST(PlanarLaserRegistrarTest, LaserScansCorrectTheOdometryAndAnchorTheNextGuess) {
  const std::vector<Segment> walls = Room();
  ScanRegistrarOptions options = Sr4000Options();
  auto registrar = ScanRegistrar::Create(options);
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  core::Pose extrinsic;  // laser at the base, fan horizontal
  extrinsic.translation = Eigen::Vector3d(0.0, 0.0, 0.3);

  const Pose2 t0(1.5, 2.0, 0.0);
  auto first =
      (*registrar)->AddPlanarLaserScan(ToCloud(CastFan(walls, t0, 0.01, 5)), PoseOf(t0), extrinsic);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->status, ScanStatus::kRegistered);
  EXPECT_TRUE(first->map_points.empty());
  EXPECT_GT((*registrar)->laser_map_points(), 100u);
  // Standing, two more scans confirm the first one's returns; until then they are matched
  // against its provisional returns.
  for (uint32_t seed : {51u, 52u}) {
    auto standing =
        (*registrar)
            ->AddPlanarLaserScan(ToCloud(CastFan(walls, t0, 0.01, seed)), PoseOf(t0), extrinsic);
    ASSERT_TRUE(standing.ok());
    EXPECT_EQ(standing->status, ScanStatus::kRegistered);
    EXPECT_NE(standing->detail.find("planar laser:"), std::string::npos) << standing->detail;
    EXPECT_LT(standing->correction_m, 0.005) << standing->detail;
  }

  // The robot drove 0.3 m; the odometry says 0.33 m and 0.5° more.
  const Pose2 t1(1.8, 2.0, 0.0);
  const Pose2 odom1(1.83, 2.0, 0.5 * M_PI / 180.0);
  auto second =
      (*registrar)
          ->AddPlanarLaserScan(ToCloud(CastFan(walls, t1, 0.01, 6)), PoseOf(odom1), extrinsic);
  ASSERT_TRUE(second.ok()) << second.status();
  ASSERT_EQ(second->status, ScanStatus::kRegistered) << second->detail;
  EXPECT_NEAR(second->pose.translation.x(), t1.x(), 0.006);
  EXPECT_NEAR(second->pose.translation.y(), t1.y(), 0.006);
  EXPECT_LT(std::abs(Eigen::AngleAxisd(second->pose.rotation).angle()), 0.15 * M_PI / 180.0);
  EXPECT_GT(second->correction_m, 0.02);

  // The next scan's guess starts from the laser's pose, moved by the odometry since then.
  const Pose2 odom2(2.13, 2.0, 0.5 * M_PI / 180.0);
  auto third = (*registrar)
                   ->AddPlanarLaserScan(ToCloud(CastFan(walls, Pose2(2.1, 2.0, 0.0), 0.01, 7)),
                                        PoseOf(odom2), extrinsic);
  ASSERT_TRUE(third.ok());
  const core::Pose expected_guess = second->pose * (PoseOf(odom1).Inverse() * PoseOf(odom2));
  EXPECT_NEAR((third->guess.translation - expected_guess.translation).norm(), 0.0, 1e-6);

  // A camera frame taken at the third laser scan's odometry is placed at that laser scan's pose
  // (follow_planar_laser), not matched.
  const testing::Room room = testing::MakeLabRoom();
  core::Pose camera_extrinsic;
  camera_extrinsic.translation = Eigen::Vector3d(-0.77, 0.0, 1.4);
  const core::Pose camera_truth = PoseOf(Pose2(2.1, 2.0, 0.0)) * camera_extrinsic;
  const core::PointCloud frame = testing::ScanRoom(room, camera_truth, testing::Sr4000Frame(), 11);
  auto placed = (*registrar)->AddScan(frame, PoseOf(odom2), camera_extrinsic);
  ASSERT_TRUE(placed.ok()) << placed.status();
  EXPECT_EQ(placed->status, ScanStatus::kRegistered);
  EXPECT_NEAR((placed->pose.translation - third->pose.translation).norm(), 0.0, 1e-6);
  EXPECT_NE(placed->detail.find("placed by the planar laser"), std::string::npos) << placed->detail;
  EXPECT_FALSE(placed->map_points.empty());  // the camera's points make the 3D map

  // Too few returns: unregistered, nothing changes.
  auto sparse =
      (*registrar)->AddPlanarLaserScan(ToCloud({{1.0, 0.0}, {2.0, 0.0}}), PoseOf(odom2), extrinsic);
  ASSERT_TRUE(sparse.ok());
  EXPECT_EQ(sparse->status, ScanStatus::kUnregistered);
  EXPECT_EQ(sparse->reason, UnregisteredReason::kTooFewPoints);

  // Non-finite poses are the caller's error.
  core::Pose bad = PoseOf(odom2);
  bad.translation.x() = std::nan("");
  EXPECT_EQ((*registrar)
                ->AddPlanarLaserScan(ToCloud(CastFan(walls, t1, 0.01, 8)), bad, extrinsic)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hybridmap::mapping
