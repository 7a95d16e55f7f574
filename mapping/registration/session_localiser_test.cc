// HeldEvidence against a MapFootprint on a known floor plan: a robot whose odometry frame is its
// own is localised once a second search confirms the first, and a search that reaches its work
// limit is never taken (the worker that runs it must not stall on one session's evidence).
#include "mapping/registration/session_localiser.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/pose.h"
#include "mapping/testing/floor_plan.h"

namespace hybridmap::mapping {
namespace {

core::Pose PlanarPose(double x, double y, double yaw) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(x, y, 0.0);
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return pose;
}

// The L-shaped room's footprint: its walls as structure, its floor as seen space.
MapFootprint RoomFootprint(const SessionLocaliserOptions& options) {
  const testing::FloorPlan room = testing::LShapedRoom();
  MapFootprint footprint(options);
  footprint.AddStructure(room.Structure(0.02F));
  footprint.AddSeen(room.Seen(0.05F));
  return footprint;
}

// The robot's odometry frame: 7 m and 1.2 rad away from the map's.
const core::Pose& OdomFromMap() {
  static const core::Pose pose = PlanarPose(7.0, -3.0, 1.2);
  return pose;
}

// Holds a scan of the room taken at the true pose (map frame) into `evidence`, in the robot's
// odometry frame; returns the attempt and, in *odometry, the scan's odometry.
// `drift`: the odometry's error at this scan (odometry = odom ← map ∘ drift ∘ truth).
LocaliseAttempt HoldScanAt(const core::Pose& truth, uint32_t seed, HeldEvidence* evidence,
                           MapFootprint* footprint, core::Pose* odometry,
                           const core::Pose& drift = core::Pose()) {
  const testing::FloorPlan room = testing::LShapedRoom();
  const double yaw = core::YawOf(truth.rotation);
  const std::vector<Eigen::Vector2f> scan =
      room.Scan(truth.translation.x(), truth.translation.y(), yaw, 30.0F,
                static_cast<float>(0.5 * M_PI / 180.0), 0.01F, seed);
  *odometry = OdomFromMap() * drift * truth;
  std::vector<Eigen::Vector2f> odom_points;
  for (const Eigen::Vector2f& p : scan) {
    const Eigen::Vector3d q = *odometry * Eigen::Vector3d(p.x(), p.y(), 0.0);
    odom_points.push_back(q.head<2>().cast<float>());
  }
  evidence->Add(odom_points, *odometry);
  return evidence->TryLocalise(*footprint);
}

TEST(SessionLocaliserTest, AConfirmedAnswerGivesTheMapFromOdometry) {
  const SessionLocaliserOptions options;
  ASSERT_EQ(options.search.max_nodes, kServerSearchMaxNodes);
  MapFootprint footprint = RoomFootprint(options);
  HeldEvidence evidence(options);
  core::Pose odometry;
  const LocaliseAttempt first =
      HoldScanAt(PlanarPose(2.0, 2.0, 0.3), 1, &evidence, &footprint, &odometry);
  ASSERT_TRUE(first.searched) << first.detail;
  EXPECT_TRUE(first.candidate) << first.detail;
  EXPECT_FALSE(first.localised) << first.detail;
  EXPECT_FALSE(first.match.truncated);
  EXPECT_LT(first.match.nodes_scored, kServerSearchMaxNodes);
  // A scan from the same place searches nothing, and says what the last search found.
  const LocaliseAttempt again =
      HoldScanAt(PlanarPose(2.0, 2.0, 0.3), 3, &evidence, &footprint, &odometry);
  EXPECT_FALSE(again.searched);
  EXPECT_EQ(again.detail, absl::StrCat("waiting for the robot to move on since the last search (",
                                       first.detail, ")"));
  const LocaliseAttempt second =
      HoldScanAt(PlanarPose(3.5, 2.2, 0.5), 2, &evidence, &footprint, &odometry);
  ASSERT_TRUE(second.localised) << second.detail;
  // map ← odom is the inverse of the odometry's offset, to the search's resolution.
  const core::Pose expected = OdomFromMap().Inverse();
  EXPECT_LT((second.map_from_odom.translation - expected.translation).head<2>().norm(), 0.05)
      << second.detail;
  EXPECT_LT(std::abs(core::WrapAngle(core::YawOf(second.map_from_odom.rotation) -
                                     core::YawOf(expected.rotation))),
            0.02)
      << second.detail;
}

TEST(SessionLocaliserTest, ASearchStoppedAtItsWorkLimitIsNeverTaken) {
  SessionLocaliserOptions options;
  options.search.max_nodes = 2000;  // far below what the room's search needs
  MapFootprint footprint = RoomFootprint(options);
  HeldEvidence evidence(options);
  core::Pose odometry;
  const core::Pose stops[] = {PlanarPose(2.0, 2.0, 0.3), PlanarPose(3.5, 2.2, 0.5),
                              PlanarPose(5.0, 2.0, 0.2), PlanarPose(6.5, 2.5, 0.0)};
  uint32_t seed = 1;
  for (const core::Pose& stop : stops) {
    const LocaliseAttempt attempt = HoldScanAt(stop, seed++, &evidence, &footprint, &odometry);
    ASSERT_TRUE(attempt.searched) << attempt.detail;
    EXPECT_TRUE(attempt.match.truncated) << attempt.detail;
    EXPECT_FALSE(attempt.match.unique) << attempt.detail;
    EXPECT_FALSE(attempt.candidate) << attempt.detail;
    EXPECT_FALSE(attempt.localised) << attempt.detail;
    EXPECT_NE(attempt.detail.find("work limit"), std::string::npos) << attempt.detail;
  }
}

// A candidate confirmed 40 m of odometry path later by an answer 2 m from where it puts the
// robot: the drift rule alone (0.1 m + 5 % + ε × path) allows 58 m there and would localise the
// session 2 m off; capped at confirm_max_m (1.5 m) the answer is a new candidate instead.
TEST(SessionLocaliserTest, AConfirmationFarOnIsNoLooserThanItsCap) {
  for (const bool capped : {true, false}) {
    SessionLocaliserOptions options;
    if (!capped) options.confirm_max_m = options.confirm_max_rad = 1000.0;
    MapFootprint footprint = RoomFootprint(options);
    HeldEvidence evidence(options);
    core::Pose odometry;
    const LocaliseAttempt first =
        HoldScanAt(PlanarPose(2.0, 2.0, 0.3), 1, &evidence, &footprint, &odometry);
    ASSERT_TRUE(first.candidate) << first.detail;
    // 20 m out and back in odometry, no structure seen on the way.
    evidence.Add({}, odometry * PlanarPose(20.0, 0.0, 0.0));
    evidence.Add({}, odometry);
    const LocaliseAttempt second = HoldScanAt(PlanarPose(3.5, 2.2, 0.5), 2, &evidence, &footprint,
                                              &odometry, PlanarPose(0.0, 2.0, 0.0));
    ASSERT_TRUE(second.searched) << second.detail;
    ASSERT_TRUE(second.match.unique) << second.detail;
    EXPECT_EQ(second.localised, !capped) << second.detail;
    EXPECT_EQ(second.candidate, capped) << second.detail;
    if (capped) {
      EXPECT_NE(second.detail.find("a new candidate"), std::string::npos) << second.detail;
    }
  }
}

}  // namespace
}  // namespace hybridmap::mapping
