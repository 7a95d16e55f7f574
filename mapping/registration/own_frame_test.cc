// Sessions whose odometry frame is their own (ScanContext::own_frame) on the simulator's lab: a
// robot that joins a map without knowing where it is is held until the global search finds one
// place for its recent scans, then registered within centimetres of the truth, and never merged
// at a wrong place. The registrar is driven as the map worker drives it: held scans are added
// again, as retries and newest first, once a later scan localised the session. Skipped, with a
// message, when the simulator binary or the scene is not available.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "gtest/gtest.h"
#include "mapping/registration/scan_registrar.h"
#include "mapping/testing/sim_run_gtest.h"

namespace hybridmap::mapping {
namespace {

using testing::SimRun;

constexpr char kScene[] = HYBRIDMAP_SOURCE_DIR "/sim/scenes/lab.json";

const SimRun* GetRun(const std::string& sensor, const std::string& extra_args, std::string* skip) {
  return testing::SimRunOrSkip(HYBRIDMAP_BINARY_DIR "/sim/hybridmap-sim", kScene, sensor,
                               extra_args, skip);
}

// The run's odometry as a robot that booted at its first pose reports it: odom ← base, starting
// at the identity.
std::vector<core::Pose> OwnFrameOdometry(const SimRun& run) {
  std::vector<core::Pose> own;
  const core::Pose origin_inv = run.odometry.front().Inverse();
  for (const core::Pose& odometry : run.odometry) own.push_back(origin_inv * odometry);
  return own;
}

struct Drive {
  std::vector<ScanResult> results;  // the main sensor's, final (a held scan's after its retry)
  int localised_at = -1;            // index of the scan (laser or 3D) that localised the session
  int held = 0;                     // main-sensor scans held at some point
  std::vector<ScanResult> laser;    // the laser scans', in upload order (retries not replaced)
};

// One robot's session as the map worker drives it: frame i is its laser scan, then its 3D scan;
// a held scan is added again, as a retry, newest frame first (its laser scan before its 3D scan),
// right after a scan localised the session.
class SessionDriver {
 public:
  SessionDriver(const SimRun& run, const std::vector<core::Pose>& odometry, std::string session,
                bool own_frame, int profile = 0)
      : run_(run),
        odometry_(odometry),
        context_{session, /*retry=*/false, own_frame, profile},
        retry_{session, /*retry=*/true, own_frame, profile} {
    drive_.results.resize(run.scans.size());
  }

  size_t frames() const { return run_.scans.size(); }
  const Drive& drive() const { return drive_; }

  void AddFrame(ScanRegistrar& registrar, size_t i) {
    for (bool laser : {true, false}) {
      if (laser && i >= run_.laser_scans.size()) continue;
      ScanResult r = Add(registrar, i, laser, context_);
      const bool localised = r.localised;
      if (r.status == ScanStatus::kHeld) {
        held_.push_back({i, laser});
        if (!laser) ++drive_.held;
      }
      if (laser) drive_.laser.push_back(r);
      if (!laser) drive_.results[i] = std::move(r);
      if (localised) RetryHeld(registrar, i);
    }
  }

 private:
  struct Held {
    size_t index;
    bool laser;
  };

  ScanResult Add(ScanRegistrar& registrar, size_t i, bool laser, ScanContext c) {
    c.stamp_ns = run_.stamps_ns[i];
    absl::StatusOr<ScanResult> r =
        laser ? registrar.AddPlanarLaserScan(run_.laser_scans[i], odometry_[i],
                                             run_.laser_extrinsic, c)
              : registrar.AddScan(run_.scans[i], odometry_[i], run_.extrinsic, c);
    EXPECT_TRUE(r.ok()) << r.status();
    if (!r.ok()) return ScanResult();
    r->map_points = core::PointCloud();
    return *std::move(r);
  }

  void RetryHeld(ScanRegistrar& registrar, size_t i) {
    if (drive_.localised_at < 0) drive_.localised_at = static_cast<int>(i);
    std::stable_sort(held_.begin(), held_.end(), [](const Held& a, const Held& b) {
      return a.index != b.index ? a.index > b.index : a.laser && !b.laser;
    });
    for (const Held& h : held_) {
      ScanResult again = Add(registrar, h.index, h.laser, retry_);
      EXPECT_NE(again.status, ScanStatus::kHeld) << "held again after localisation";
      if (!h.laser) drive_.results[h.index] = std::move(again);
    }
    held_.clear();
  }

  const SimRun& run_;
  const std::vector<core::Pose>& odometry_;
  const ScanContext context_;
  const ScanContext retry_;
  std::vector<Held> held_;
  Drive drive_;
};

// Adds every scan of `run` as session `session` with the odometry `odometry`, registered with
// sensor profile `profile` (SessionDriver).
Drive DriveSession(ScanRegistrar& registrar, const SimRun& run,
                   const std::vector<core::Pose>& odometry, const std::string& session,
                   bool own_frame, int profile = 0) {
  SessionDriver driver(run, odometry, session, own_frame, profile);
  for (size_t i = 0; i < driver.frames(); ++i) driver.AddFrame(registrar, i);
  return driver.drive();
}

struct Errors {
  int registered = 0;
  int held = 0;
  double max_m = 0.0;
  double rmse_m = 0.0;
};

Errors ErrorsOf(const Drive& drive, const SimRun& run, const char* label) {
  Errors e;
  double sum_sq = 0.0;
  for (size_t i = 0; i < drive.results.size(); ++i) {
    const ScanResult& r = drive.results[i];
    if (r.status == ScanStatus::kHeld) ++e.held;
    if (r.status != ScanStatus::kRegistered) {
      std::printf("  %s scan %zu %s: %s\n", label, i,
                  r.status == ScanStatus::kHeld ? "held" : UnregisteredReasonName(r.reason),
                  r.detail.c_str());
      continue;
    }
    ++e.registered;
    const double d = (r.pose.translation - run.truth[i].translation).head<2>().norm();
    e.max_m = std::max(e.max_m, d);
    sum_sq += d * d;
  }
  e.rmse_m = e.registered > 0 ? std::sqrt(sum_sq / e.registered) : 0.0;
  std::printf(
      "%s: %d of %zu registered (%d held at first), localised at scan %d, error RMSE %.4f m, "
      "max %.4f m\n",
      label, e.registered, drive.results.size(), drive.held, drive.localised_at, e.rmse_m, e.max_m);
  return e;
}

// Two LMS200 stop-and-scan robots: route 0 builds the map (its odometry a map pose, as today);
// route K joins it with odometry from its own origin, in another part of the lab.
TEST(OwnFrameTest, StopAndScanRobotJoinsWithoutKnowingWhereItIs) {
  std::string skip;
  const SimRun* map_run = GetRun("lms200", "--stops 9 --seed 5", &skip);
  if (map_run == nullptr) GTEST_SKIP() << skip;
  for (int robot : {1, 2, 3}) {
    SCOPED_TRACE(robot);
    const SimRun* joining =
        GetRun("lms200", "--stops 9 --seed 5 --robot " + std::to_string(robot), &skip);
    ASSERT_NE(joining, nullptr);
    auto registrar = ScanRegistrar::Create(Lms200Options());
    ASSERT_TRUE(registrar.ok()) << registrar.status();
    const Drive first = DriveSession(**registrar, *map_run, map_run->odometry, "r0", false);
    EXPECT_EQ(first.held, 0);
    const Drive drive =
        DriveSession(**registrar, *joining, OwnFrameOdometry(*joining), "r1", /*own_frame=*/true);
    const std::string label = "LMS200 route " + std::to_string(robot) + " from its own origin";
    const Errors e = ErrorsOf(drive, *joining, label.c_str());
    if (drive.localised_at >= 0) {
      std::printf("  localising scan %d: %s\n", drive.localised_at,
                  drive.results[static_cast<size_t>(drive.localised_at)].detail.c_str());
    }
    EXPECT_GE(drive.localised_at, 0) << "never localised";
    EXPECT_GE(e.registered, 7);
    EXPECT_LE(e.max_m, 0.05) << "a scan merged at a wrong place";
  }
}

// The map's first session with its own frame defines the map frame: its first scan is accepted
// at its (own-frame) odometry, nothing is held.
TEST(OwnFrameTest, FirstSessionOfAnEmptyMapDefinesTheMapFrame) {
  std::string skip;
  const SimRun* run = GetRun("lms200", "--stops 9 --seed 5", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  auto registrar = ScanRegistrar::Create(Lms200Options());
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  const std::vector<core::Pose> own = OwnFrameOdometry(*run);
  const Drive drive = DriveSession(**registrar, *run, own, "boot", /*own_frame=*/true);
  EXPECT_EQ(drive.held, 0);
  EXPECT_EQ(drive.localised_at, 0);
  ASSERT_EQ(drive.results.front().status, ScanStatus::kRegistered);
  EXPECT_TRUE(drive.results.front().defined_map);
  EXPECT_LT((drive.results.front().pose.translation - own.front().translation).norm(), 1e-9);
  int registered = 0;
  for (const ScanResult& r : drive.results) registered += r.status == ScanStatus::kRegistered;
  EXPECT_EQ(registered, 9);
}

// A camera robot with a planar laser (continuous, 10 Hz) joins the map of another one from its own
// origin: its laser scans localise it.
TEST(OwnFrameTest, CameraAndLaserRobotJoinsWithoutKnowingWhereItIs) {
  std::string skip;
  const SimRun* map_run = GetRun("sr4000", "--planar-laser --frames 300 --seed 1", &skip);
  if (map_run == nullptr) GTEST_SKIP() << skip;
  const SimRun* joining = GetRun("sr4000", "--planar-laser --frames 300 --seed 1 --robot 2", &skip);
  ASSERT_NE(joining, nullptr);
  auto registrar = ScanRegistrar::Create(Sr4000Options());
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  DriveSession(**registrar, *map_run, map_run->odometry, "r0", false);
  const Drive drive =
      DriveSession(**registrar, *joining, OwnFrameOdometry(*joining), "r2", /*own_frame=*/true);
  const Errors e = ErrorsOf(drive, *joining, "SR4000 + laser route 2 from its own origin");
  EXPECT_GE(drive.localised_at, 0) << "never localised";
  EXPECT_GE(e.registered, 280);
  EXPECT_LE(e.max_m, 0.05) << "a frame merged at a wrong place";
}

// A camera robot with a planar laser joins a map that stop-and-scan robots built, with no planar
// laser before it: its laser scans are the laser map's first. Placed at the localisation's guess
// (σ 8 cm / 1.7°), the laser map would carry that error along the whole route and every frame
// placed by the laser with it (the mixed fleet: a 0.5° turn, 14 cm at the lab's far end); matched
// against the 3D map's walls at the laser's height, it starts in the map's own frame.
TEST(OwnFrameTest, CameraAndLaserRobotJoinsAStopAndScanMap) {
  std::string skip;
  const SimRun* map_run = GetRun("lms200", "--stops 9 --seed 5", &skip);
  if (map_run == nullptr) GTEST_SKIP() << skip;
  for (int route : {2, 3}) {
    SCOPED_TRACE(route);
    const SimRun* joining = GetRun(
        "sr4000", "--planar-laser --frames 300 --seed 1 --robot " + std::to_string(route), &skip);
    ASSERT_NE(joining, nullptr);
    auto registrar = ScanRegistrar::Create(Lms200Options(), {Sr4000Options()});
    ASSERT_TRUE(registrar.ok()) << registrar.status();
    DriveSession(**registrar, *map_run, map_run->odometry, "r0", false);
    const Drive drive = DriveSession(**registrar, *joining, OwnFrameOdometry(*joining), "r1",
                                     /*own_frame=*/true, /*profile=*/1);
    const std::string label =
        absl::StrCat("SR4000 + laser route ", route, " joining LMS200 stops, from its own origin");
    const Errors e = ErrorsOf(drive, *joining, label.c_str());
    EXPECT_GE(drive.localised_at, 0) << "never localised";
    EXPECT_GE(e.registered, 250);
    EXPECT_LE(e.max_m, 0.03) << "the frames are not in the stop-and-scan map's frame";
  }
}

// `run`'s odometry with a jump `jump` (in the robot's frame where it happens) at frame `at`: every
// later odometry pose moved by odometry(at) J odometry(at)⁻¹.
std::vector<core::Pose> JumpedOdometry(const SimRun& run, size_t at, double x, double y,
                                       double yaw) {
  core::Pose jump;
  jump.translation = Eigen::Vector3d(x, y, 0.0);
  jump.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  std::vector<core::Pose> odometry = run.odometry;
  const core::Pose shift = run.odometry[at] * jump * run.odometry[at].Inverse();
  for (size_t i = at; i < odometry.size(); ++i) odometry[i] = shift * odometry[i];
  return odometry;
}

// The largest error of a registered frame among the first `frames` of `drive` (plane, m).
double MaxErrorM(const Drive& drive, const SimRun& run, size_t frames) {
  double max_m = 0.0;
  for (size_t i = 0; i < std::min(frames, drive.results.size()); ++i) {
    if (drive.results[i].status != ScanStatus::kRegistered) continue;
    max_m = std::max(
        max_m, (drive.results[i].pose.translation - run.truth[i].translation).head<2>().norm());
  }
  return max_m;
}

// The odometry of a camera + laser robot jumps (a wheel spinning on a threshold, a bump) at frame
// 80, and every guess from there is off by the jump: across the corridor, along it, or a turn.
// The laser scan at the jump either finds the walls again (a turn of 0.15 rad) or it loses the
// map it saw a tenth of a second before (SuddenLoss) or does not converge: refused, and the
// camera frame of its stamp with it rather than matched from the same wrong guess. No frame is
// merged at a wrong place. Before, each of these jumps but the turn extended the laser map at
// the wrong guess (a second copy of the walls 0.5–0.7 m off), or was taken 0.39 m off.
TEST(OwnFrameTest, AJumpOfTheOdometryIsRefusedNotMerged) {
  std::string skip;
  const SimRun* run = GetRun("sr4000", "--planar-laser --frames 300 --seed 1", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  constexpr size_t kJumpAt = 80;
  constexpr size_t kFrames = 100;
  struct Jump {
    double x, y, yaw;
    bool found_again;  // the laser scan at the jump registers it
  };
  for (const Jump& j :
       {Jump{0.0, 0.5, 0.0, false}, Jump{0.6, 0.0, 0.0, false}, Jump{0.7, 0.0, 0.0, false},
        Jump{0.3, 0.45, 0.0, false}, Jump{0.0, 0.0, 0.15, true}, Jump{0.0, 0.0, 0.25, false}}) {
    SCOPED_TRACE(absl::StrCat("jump ", j.x, " m, ", j.y, " m, ", j.yaw, " rad"));
    const std::vector<core::Pose> odometry = JumpedOdometry(*run, kJumpAt, j.x, j.y, j.yaw);
    auto registrar = ScanRegistrar::Create(Sr4000Options());
    ASSERT_TRUE(registrar.ok()) << registrar.status();
    SessionDriver driver(*run, odometry, "r0", /*own_frame=*/false);
    for (size_t i = 0; i < kFrames; ++i) driver.AddFrame(**registrar, i);
    const Drive& drive = driver.drive();
    const ScanResult& laser = drive.laser[kJumpAt];
    const ScanResult& frame = drive.results[kJumpAt];
    std::printf("jump %.2f m, %.2f m, %.2f rad\n  laser: %s: %s\n  frame: %s: %s\n", j.x, j.y,
                j.yaw, UnregisteredReasonName(laser.reason), laser.detail.c_str(),
                UnregisteredReasonName(frame.reason), frame.detail.c_str());
    if (j.found_again) {
      EXPECT_EQ(laser.status, ScanStatus::kRegistered);
      EXPECT_EQ(frame.status, ScanStatus::kRegistered);
    } else {
      EXPECT_EQ(laser.status, ScanStatus::kUnregistered);
      EXPECT_EQ(frame.status, ScanStatus::kUnregistered);
      EXPECT_NE(frame.detail.find("planar laser scan of its spot was refused"), std::string::npos)
          << frame.detail;
    }
    int registered_after = 0;
    for (size_t i = kJumpAt; i < kFrames; ++i) {
      registered_after += drive.results[i].status == ScanStatus::kRegistered;
    }
    const double max_m = MaxErrorM(drive, *run, kFrames);
    std::printf("  %d frames of %zu registered after the jump, max error %.3f m\n",
                registered_after, kFrames - kJumpAt, max_m);
    EXPECT_LE(max_m, 0.05) << "a frame merged at a wrong place";
  }
}

// A session whose scans are all registered as retries — a robot localised from its held scans
// (the worker's replay) registers every one of them so, none live — has no live anchor: each
// retried camera frame is still re-anchored on the laser scan of its stamp, retried just before
// it, and placed by it. Before, with no live anchor each retry was guessed from the odometry
// alone and every camera frame matched from there (the four SR4000 robots through hybridmapd:
// r3's frames 50–64, 7–19 cm off, in two runs).
TEST(OwnFrameTest, RetriesOfASessionWithNoLiveScanArePlacedByTheirLaserScans) {
  std::string skip;
  const SimRun* run = GetRun("sr4000", "--planar-laser --frames 300 --seed 1", &skip);
  if (run == nullptr) GTEST_SKIP() << skip;
  auto registrar = ScanRegistrar::Create(Sr4000Options());
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  SessionDriver first(*run, run->odometry, "first", /*own_frame=*/false);
  for (size_t i = 0; i < 40; ++i) first.AddFrame(**registrar, i);
  ScanContext retry{"late", /*retry=*/true, /*own_frame=*/false};
  int placed = 0;
  int frames = 0;
  double max_m = 0.0;
  for (size_t i = 20; i < 60; ++i) {
    retry.stamp_ns = run->stamps_ns[i];
    absl::StatusOr<ScanResult> laser =
        (*registrar)
            ->AddPlanarLaserScan(run->laser_scans[i], run->odometry[i], run->laser_extrinsic,
                                 retry);
    ASSERT_TRUE(laser.ok()) << laser.status();
    absl::StatusOr<ScanResult> frame =
        (*registrar)->AddScan(run->scans[i], run->odometry[i], run->extrinsic, retry);
    ASSERT_TRUE(frame.ok()) << frame.status();
    if (laser->status != ScanStatus::kRegistered) continue;
    ++frames;
    EXPECT_EQ(frame->status, ScanStatus::kRegistered) << i << ": " << frame->detail;
    if (frame->detail.rfind("placed by the planar laser", 0) == 0) ++placed;
    max_m = std::max(max_m, (frame->pose.translation - run->truth[i].translation).head<2>().norm());
  }
  std::printf("%d of %d retried frames whose laser scan registered were placed by it, max %.4f m\n",
              placed, frames, max_m);
  EXPECT_GE(frames, 35);
  EXPECT_EQ(placed, frames);
  EXPECT_LE(max_m, 0.02);
}

// Camera + laser robots that upload at once, robot k starting k × `lag` frames after the first:
// frame i of every run (its laser scan, then its camera frame) before frame i + 1 of any, as a map
// worker interleaves the streams. The laser map is begun by whichever laser scan came first, so
// the others' first scans find none of it near them, or little.
std::vector<Drive> DriveAtOnce(ScanRegistrar& registrar, std::vector<SessionDriver>& drivers,
                               size_t lag) {
  size_t frames = 0;
  for (const SessionDriver& d : drivers) frames = std::max(frames, d.frames());
  for (size_t j = 0; j < frames + drivers.size() * lag; ++j) {
    for (size_t k = 0; k < drivers.size(); ++k) {
      if (j < k * lag || j - k * lag >= drivers[k].frames()) continue;
      drivers[k].AddFrame(registrar, j - k * lag);
    }
  }
  std::vector<Drive> drives;
  for (const SessionDriver& d : drivers) drives.push_back(d.drive());
  return drives;
}

// Two camera + laser robots at once (routes 0 and 2, map poses), route 0's odometry jumping 0.6 m
// along the corridor at frame 80: route 0 is refused from the jump until its laser finds the
// walls again as well as before (then registered on, the jump corrected), never merged where the
// jump put it, and the other robot maps on undisturbed. Before the lost state lasted (SuddenLoss
// within 1 m of odometry only), one scan in the stretch of refusals matched the corridor's other
// part with inliers 0.3 and route 0 went on there: 286 of 300 "registered", 41 cm RMSE.
TEST(OwnFrameTest, AJumpOfOneRobotsOdometryLeavesTheOtherRobotsMapAlone) {
  std::string skip;
  const SimRun* route0 = GetRun("sr4000", "--planar-laser --frames 300 --seed 1", &skip);
  if (route0 == nullptr) GTEST_SKIP() << skip;
  const SimRun* route2 = GetRun("sr4000", "--planar-laser --frames 300 --seed 1 --robot 2", &skip);
  ASSERT_NE(route2, nullptr);
  constexpr size_t kJumpAt = 80;
  const std::vector<core::Pose> jumped = JumpedOdometry(*route0, kJumpAt, 0.6, 0.0, 0.0);
  auto registrar = ScanRegistrar::Create(Sr4000Options());
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  std::vector<SessionDriver> drivers;
  drivers.emplace_back(*route0, jumped, "r0", false);
  drivers.emplace_back(*route2, route2->odometry, "r2", false);
  const std::vector<Drive> drives = DriveAtOnce(**registrar, drivers, 0);
  const Errors jumping = ErrorsOf(drives[0], *route0, "route 0, its odometry jumping at frame 80");
  const Errors other = ErrorsOf(drives[1], *route2, "route 2 beside it");
  EXPECT_EQ(drives[0].results[kJumpAt].status, ScanStatus::kUnregistered);
  EXPECT_LE(jumping.max_m, 0.05) << "route 0 merged at a wrong place";
  EXPECT_GE(jumping.registered, 250) << "route 0 not found again after its jump";
  EXPECT_GE(other.registered, 290);
  EXPECT_LE(other.max_m, 0.02);
}

// Every robot of `routes` at once (DriveAtOnce): each frame registered within 5 cm of the truth,
// at most 10 of each robot's frames and laser scans refused. Each robot must extend the
// laser map where it starts rather than be refused until it reaches the part another mapped (and
// be tracked by its camera alone until then), PlanarLaserOptions::extend_where_unmapped. Before,
// lab route 1 at once with route 0 drifted to 1.9 m RMSE, every frame "registered"; with the four
// robots 6 s apart (lag 60), routes 1 and 2 refused 72 and 73 laser scans that saw a little of
// the others' map (poor fitness) and came out 17 and 4 cm off.
void ExpectPlacedAtOnce(const std::vector<int>& routes, size_t lag) {
  std::string skip;
  std::vector<const SimRun*> runs;
  for (int route : routes) {
    runs.push_back(GetRun(
        "sr4000", "--planar-laser --frames 300 --seed 1 --robot " + std::to_string(route), &skip));
    if (runs.back() == nullptr) GTEST_SKIP() << skip;
  }
  auto registrar = ScanRegistrar::Create(Sr4000Options());
  ASSERT_TRUE(registrar.ok()) << registrar.status();
  std::vector<SessionDriver> drivers;
  for (size_t k = 0; k < runs.size(); ++k) {
    drivers.emplace_back(*runs[k], runs[k]->odometry, "r" + std::to_string(k), false);
  }
  const std::vector<Drive> drives = DriveAtOnce(**registrar, drivers, lag);
  for (size_t k = 0; k < runs.size(); ++k) {
    const std::string label =
        absl::StrCat("SR4000 + laser route ", routes[k], " of ", absl::StrJoin(routes, ", "),
                     " at once, ", lag, " frames apart");
    const Errors e = ErrorsOf(drives[k], *runs[k], label.c_str());
    int laser_refused = 0;
    for (const ScanResult& l : drives[k].laser) {
      if (l.status == ScanStatus::kRegistered) continue;
      if (++laser_refused <= 5) std::printf("  laser: %s\n", l.detail.c_str());
    }
    std::printf("  %d laser scans refused\n", laser_refused);
    EXPECT_GE(e.registered, static_cast<int>(runs[k]->scans.size()) - 10) << label;
    EXPECT_LE(laser_refused, 10) << label;
    EXPECT_LE(e.max_m, 0.05) << label << ": a frame merged at a wrong place";
  }
}

TEST(OwnFrameTest, CameraAndLaserRobotsStartingApartMapAtOnce) {
  for (int route : {1, 2, 3}) {
    SCOPED_TRACE(route);
    ExpectPlacedAtOnce({0, route}, 0);
  }
}

TEST(OwnFrameTest, FourCameraAndLaserRobotsMapAtOnce) {
  for (size_t lag : {0, 60, 120}) {
    SCOPED_TRACE(lag);
    ExpectPlacedAtOnce({0, 1, 2, 3}, lag);
  }
}

// The robots of a fleet file (sim/fleets/, docs/simulator.md) simulated at once, each seeing the
// others: runs[k] is robot k's. Cached per file text; nullptr with *skip set without the
// simulator or the scene.
const std::vector<SimRun>* FleetRunsOrSkip(const std::string& fleet_json, std::string* skip) {
  static auto* cache = new std::map<std::string, std::vector<SimRun>>();
  if (auto it = cache->find(fleet_json); it != cache->end()) return &it->second;
  const std::string simulator = testing::FindSimulator(HYBRIDMAP_BINARY_DIR "/sim/hybridmap-sim");
  if (simulator.empty()) {
    *skip = "simulator not built: build target hybridmap-sim or set HYBRIDMAP_SIM_BINARY";
    return nullptr;
  }
  const char* tmp = std::getenv("TMPDIR");
  const std::string dir = absl::StrCat(tmp != nullptr && *tmp != '\0' ? tmp : "/tmp",
                                       "/own_frame_fleet_", getpid(), "_", cache->size());
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/fleet.in.json") << fleet_json;
  const std::string command =
      absl::StrCat("'", simulator, "' simulate --scene '", kScene, "' --fleet '", dir,
                   "/fleet.in.json' --out '", dir, "/f' > /dev/null 2>&1");
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  std::vector<SimRun> runs;
  for (int k = 0;; ++k) {
    const std::string robot = absl::StrCat(dir, "/f/robot_", k);
    if (!std::filesystem::exists(robot)) break;
    absl::StatusOr<SimRun> run = testing::LoadRun(robot);
    EXPECT_TRUE(run.ok()) << run.status();
    if (run.ok()) runs.push_back(*std::move(run));
  }
  std::filesystem::remove_all(dir);
  std::vector<SimRun>& slot = (*cache)[fleet_json];
  slot = std::move(runs);
  return &slot;
}

// The lab's four camera + laser robots of one fleet (sim/fleets/lab_four_own.json at their map
// poses), of which routes 0 and 3 upload: they pass each other in the corridor near (4.8, 5.2)
// 15 s in, where each sees the other's 0.5 m box (and the two robots that do not upload, as a
// person or a forklift would be) fill much of its laser scan. Their scans' points on the other
// uploading robot are left out (other_robot_radius_m), so neither is matched against nor inserts
// the other's body. Before, robot 3's laser matched the other robot's side where it had inserted
// it (a "wall" confirmed by three scans) and its frames came out 10 cm off, robot 0's 5.7 cm;
// the same drive with the mask off shows the case is still that hard. Uploads drift apart: with
// robot 0's 0.6 s behind robot 3's, robot 3's scans saw robot 0 where it had no pose yet, and a
// mask that only looked for a pose near the stamp left it in (robot 3 20 cm off); the mask takes
// it ahead of its newest pose at its speed (other_robot_max_lag_s).
TEST(OwnFrameTest, RobotsPassingEachOtherLeaveEachOtherOut) {
  std::string skip;
  std::string robots;
  for (int route = 0; route < 4; ++route) {
    absl::StrAppend(&robots, route == 0 ? "" : ",", R"({"id": "r)", route, R"(", "route": )", route,
                    R"(, "sensor": "sr4000", "frames": 300, "planar_laser": true})");
  }
  const std::vector<SimRun>* all = FleetRunsOrSkip(
      absl::StrCat(R"({"format": "hybridmap.fleet", "version": 1, "robots": [)", robots, "]}"),
      &skip);
  if (all == nullptr) GTEST_SKIP() << skip;
  ASSERT_EQ(all->size(), 4u);
  // Each case: the fleet mask on or off (and whether it follows a lagging upload), the route
  // whose upload leads, and by how many frames (0.1 s each) the other's upload lags behind it.
  struct Case {
    bool mask;
    bool lag_aware;
    int leader;
    size_t lag;
  };
  for (const Case c : {Case{true, true, 0, 0}, Case{true, true, 3, 6}, Case{false, false, 0, 0},
                       Case{true, false, 3, 6}}) {
    const int follower = c.leader == 0 ? 3 : 0;
    const std::vector<const SimRun*> runs = {&(*all)[c.leader], &(*all)[follower]};
    ScanRegistrarOptions options = Sr4000Options();
    if (!c.mask) options.other_robot_radius_m = 0.0;
    if (!c.lag_aware) options.other_robot_max_lag_s = 0.0;
    auto registrar = ScanRegistrar::Create(options);
    ASSERT_TRUE(registrar.ok()) << registrar.status();
    std::vector<SessionDriver> drivers;
    for (size_t k = 0; k < runs.size(); ++k) {
      drivers.emplace_back(*runs[k], runs[k]->odometry, "r" + std::to_string(k), false);
    }
    const std::vector<Drive> drives = DriveAtOnce(**registrar, drivers, c.lag);
    double worst_m = 0.0;
    for (size_t k = 0; k < runs.size(); ++k) {
      const std::string label =
          absl::StrCat("fleet route ", k == 0 ? c.leader : follower, c.mask ? "" : ", no mask",
                       c.mask && !c.lag_aware ? ", mask not lag-aware" : "", ", route ", follower,
                       "'s upload ", c.lag, " frames behind");
      const Errors e = ErrorsOf(drives[k], *runs[k], label.c_str());
      worst_m = std::max(worst_m, e.max_m);
      if (!c.lag_aware) continue;
      EXPECT_GE(e.registered, 295) << label;
      EXPECT_LE(e.max_m, 0.03) << label << ": a frame merged at a wrong place";
    }
    if (!c.lag_aware) {
      EXPECT_GT(worst_m, 0.05) << "the robots no longer disturb each other's scans";
    }
  }
}

}  // namespace
}  // namespace hybridmap::mapping
