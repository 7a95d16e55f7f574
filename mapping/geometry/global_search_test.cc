#include "mapping/geometry/global_search.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "mapping/testing/floor_plan.h"

namespace hybridmap::mapping {
namespace {

using testing::FloorPlan;

constexpr float kScanRangeM = 8.0f;
constexpr float kRayStepRad = static_cast<float>(0.5 * M_PI / 180.0);
constexpr float kRangeNoiseM = 0.01f;

double AngleError(double a, double b) { return std::abs(std::remainder(a - b, 2.0 * M_PI)); }

struct Map {
  explicit Map(const FloorPlan& p, const GlobalSearchOptions& o = {})
      : plan(p), grid(p.Structure(0.02f), p.Seen(0.2f), o) {}
  FloorPlan plan;
  GlobalGrid grid;
};

// A random free pose and heading, and the scan it sees.
struct Shot {
  PlanarPose truth;
  std::vector<Eigen::Vector2f> points;
};
Shot RandomShot(const FloorPlan& plan, std::mt19937* rng) {
  const Eigen::Vector2f p = plan.RandomFree(0.4f, rng);
  std::uniform_real_distribution<double> yaw(-M_PI, M_PI);
  Shot shot;
  shot.truth = {p.x(), p.y(), yaw(*rng)};
  shot.points = plan.Scan(shot.truth.x_m, shot.truth.y_m, shot.truth.yaw_rad, kScanRangeM,
                          kRayStepRad, kRangeNoiseM, (*rng)());
  return shot;
}

// Within one cell per axis and one heading step of the truth.
bool WithinOneStep(const GlobalMatch& m, const PlanarPose& truth, double resolution_m) {
  constexpr double kSlack = 1e-6;
  return std::abs(m.pose.x_m - truth.x_m) <= resolution_m + kSlack &&
         std::abs(m.pose.y_m - truth.y_m) <= resolution_m + kSlack &&
         AngleError(m.pose.yaw_rad, truth.yaw_rad) <= m.angular_step_rad + kSlack;
}

// Searches `n` random shots of the plan's whole map: how many winners are right (within one step),
// right and unique, wrong and unique.
struct Survey {
  int right = 0;
  int right_unique = 0;
  int wrong_unique = 0;
};
Survey SurveyRandomShots(const Map& map, const GlobalSearchOptions& options, uint32_t seed, int n) {
  std::mt19937 rng(seed);
  Survey survey;
  for (int i = 0; i < n; ++i) {
    const Shot shot = RandomShot(map.plan, &rng);
    const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, shot.points, options);
    if (!m.ok()) {
      ADD_FAILURE() << m.status();
      continue;
    }
    const bool right = WithinOneStep(*m, shot.truth, options.resolution_m);
    survey.right += right;
    survey.right_unique += right && m->unique;
    survey.wrong_unique += !right && m->unique;
    if (!right || !m->unique) {
      std::fprintf(stderr, "pose %d: truth (%.3f, %.3f, %.4f) got (%.3f, %.3f, %.4f) %.3f / %.3f\n",
                   i, shot.truth.x_m, shot.truth.y_m, shot.truth.yaw_rad, m->pose.x_m, m->pose.y_m,
                   m->pose.yaw_rad, m->score, m->runner_up_score);
    }
  }
  return survey;
}

TEST(GlobalSearchTest, FindsRandomPosesInAnLShapedRoomUniquely) {
  const GlobalSearchOptions options;
  const Survey survey = SurveyRandomShots(Map(testing::LShapedRoom(), options), options, 11, 20);
  EXPECT_GE(survey.right_unique, 19);
  EXPECT_EQ(survey.wrong_unique, 0);
}

// 40 × 20 m of rectangular rooms and a corridor: a corner of one room can look like a corner of
// another within 8 m, so not every answer is unique; the winner must still be right, and no wrong
// pose unique.
TEST(GlobalSearchTest, FindsRandomPosesOnALabSizedFloor) {
  const GlobalSearchOptions options;
  const Survey survey = SurveyRandomShots(Map(testing::LabSizedFloor(), options), options, 5, 8);
  EXPECT_EQ(survey.right, 8);
  EXPECT_GE(survey.right_unique, 4);
  EXPECT_EQ(survey.wrong_unique, 0);
}

void ExpectSameAnswer(const GlobalMatch& a, const GlobalMatch& b) {
  EXPECT_EQ(a.score, b.score);
  EXPECT_EQ(a.pose.x_m, b.pose.x_m);
  EXPECT_EQ(a.pose.y_m, b.pose.y_m);
  EXPECT_EQ(a.pose.yaw_rad, b.pose.yaw_rad);
  EXPECT_EQ(a.runner_up_score, b.runner_up_score);
  EXPECT_EQ(a.unique, b.unique);
  EXPECT_EQ(a.known_fraction, b.known_fraction);
}

// Small enough for the exhaustive search: 2° headings, 120 points.
GlobalSearchOptions SmallSearch() {
  GlobalSearchOptions options;
  options.angular_step_rad = 2.0 * M_PI / 180.0;
  options.max_points = 120;
  return options;
}

TEST(GlobalSearchTest, BranchAndBoundGivesTheExhaustiveAnswer) {
  const GlobalSearchOptions options = SmallSearch();
  // Two identical rooms: a runner-up near the winner's score, which the pruning must keep.
  const Map map(testing::TwoIdenticalRooms(7.0f), options);
  std::mt19937 rng(3);
  for (int i = 0; i < 3; ++i) {
    const Shot shot = RandomShot(map.plan, &rng);
    const absl::StatusOr<GlobalMatch> fast = GlobalSearch(map.grid, shot.points, options);
    const absl::StatusOr<GlobalMatch> slow = BruteForceGlobalSearch(map.grid, shot.points, options);
    ASSERT_TRUE(fast.ok() && slow.ok());
    EXPECT_GT(fast->score, options.min_score);
    EXPECT_GT(fast->runner_up_score, 0.0);  // the other room
    ExpectSameAnswer(*fast, *slow);
    // The bounds prune: far fewer poses scored than the exhaustive search's.
    EXPECT_LT(fast->nodes_scored * 10, slow->nodes_scored);
  }
}

TEST(GlobalSearchTest, BranchAndBoundGivesTheExhaustiveAnswerInAWindow) {
  const GlobalSearchOptions options = SmallSearch();
  const Map map(testing::LShapedRoom(), options);
  std::mt19937 rng(8);
  for (int i = 0; i < 3; ++i) {
    const Shot shot = RandomShot(map.plan, &rng);
    const GlobalSearchWindow window{
        {shot.truth.x_m + 0.3, shot.truth.y_m - 0.2, shot.truth.yaw_rad}, 2.0, 0.5};
    const absl::StatusOr<GlobalMatch> fast = GlobalSearch(map.grid, shot.points, options, window);
    const absl::StatusOr<GlobalMatch> slow =
        BruteForceGlobalSearch(map.grid, shot.points, options, window);
    ASSERT_TRUE(fast.ok() && slow.ok());
    ExpectSameAnswer(*fast, *slow);
    EXPECT_TRUE(WithinOneStep(*fast, shot.truth, options.resolution_m));
  }
}

TEST(GlobalSearchTest, TwoIdenticalRoomsAreAmbiguous) {
  const GlobalSearchOptions options;
  constexpr float kOffsetM = 10.0f;
  const Map map(testing::TwoIdenticalRooms(kOffsetM), options);
  const PlanarPose truth{2.2, 1.3, 0.4};  // in the first room
  const std::vector<Eigen::Vector2f> scan =
      map.plan.Scan(truth.x_m, truth.y_m, truth.yaw_rad, kScanRangeM, kRayStepRad, 0.005f, 1);
  const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_FALSE(m->unique);
  EXPECT_GE(m->score, options.min_score);
  EXPECT_GE(m->runner_up_score, options.ambiguity_ratio * m->score);
  // One of the two is the truth, the other the same place in the other room.
  const PlanarPose other{truth.x_m + kOffsetM, truth.y_m, truth.yaw_rad};
  const bool winner_first = m->pose.x_m < kOffsetM / 2;
  const PlanarPose& in_first = winner_first ? m->pose : m->runner_up;
  const PlanarPose& in_second = winner_first ? m->runner_up : m->pose;
  EXPECT_NEAR(in_first.x_m, truth.x_m, 0.1);
  EXPECT_NEAR(in_first.y_m, truth.y_m, 0.1);
  EXPECT_LT(AngleError(in_first.yaw_rad, truth.yaw_rad), 0.02);
  EXPECT_NEAR(in_second.x_m, other.x_m, 0.1);
  EXPECT_NEAR(in_second.y_m, other.y_m, 0.1);
  EXPECT_LT(AngleError(in_second.yaw_rad, other.yaw_rad), 0.02);
}

TEST(GlobalSearchTest, AWindowRestrictsTheSearch) {
  const GlobalSearchOptions options;
  constexpr float kOffsetM = 10.0f;
  const Map map(testing::TwoIdenticalRooms(kOffsetM), options);
  const PlanarPose truth{kOffsetM + 2.2, 1.3, -2.0};  // in the second room
  const std::vector<Eigen::Vector2f> scan =
      map.plan.Scan(truth.x_m, truth.y_m, truth.yaw_rad, kScanRangeM, kRayStepRad, 0.005f, 2);
  const GlobalSearchWindow window{
      {truth.x_m - 0.4, truth.y_m + 0.3, truth.yaw_rad + 0.1}, 1.0, 0.3};
  const absl::StatusOr<GlobalMatch> windowed = GlobalSearch(map.grid, scan, options, window);
  const absl::StatusOr<GlobalMatch> global = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(windowed.ok() && global.ok());
  EXPECT_FALSE(global->unique);  // the whole map: the other room
  EXPECT_TRUE(windowed->unique);
  EXPECT_TRUE(WithinOneStep(*windowed, truth, options.resolution_m));
  EXPECT_LT(windowed->nodes_scored, global->nodes_scored);
  // A window away from the truth cannot reach it.
  const GlobalSearchWindow elsewhere{{truth.x_m, truth.y_m + 2.0, truth.yaw_rad}, 1.0, 0.3};
  const absl::StatusOr<GlobalMatch> off = GlobalSearch(map.grid, scan, options, elsewhere);
  ASSERT_TRUE(off.ok());
  EXPECT_GE(std::abs(off->pose.y_m - truth.y_m), 0.9);
}

TEST(GlobalSearchTest, PointsInUnknownSpaceScoreZero) {
  GlobalSearchOptions options;
  // A wall along x = 0 seen only around it: beyond known_radius_m (0.3 m) is unknown.
  std::vector<Eigen::Vector2f> wall;
  for (int i = 0; i <= 100; ++i) wall.emplace_back(0.0f, 0.05f * static_cast<float>(i));
  // One seen point at the robot's position: the grid reaches it.
  const GlobalGrid grid(wall, {{1.0f, 2.5f}}, options);
  EXPECT_GT(grid.Likelihood({0.0f, 2.0f}), 0.99f);
  EXPECT_EQ(grid.Likelihood({0.5f, 2.0f}), 0.0f);   // unknown
  EXPECT_EQ(grid.Likelihood({50.0f, 2.0f}), 0.0f);  // outside the grid
  // The same pose, one search pose: the points on the wall, then as many again in unknown space.
  std::vector<Eigen::Vector2f> points;
  for (int i = 0; i < 40; ++i) points.emplace_back(-1.0f, 0.1f * static_cast<float>(i) - 2.0f);
  const GlobalSearchWindow at{{1.0, 2.5, 0.0}, 0.0, 0.0};
  options.min_score = 0.0;
  const absl::StatusOr<GlobalMatch> on_wall = GlobalSearch(grid, points, options, at);
  for (int i = 0; i < 40; ++i) points.emplace_back(1.0f, 0.1f * static_cast<float>(i) - 2.0f);
  const absl::StatusOr<GlobalMatch> half = GlobalSearch(grid, points, options, at);
  ASSERT_TRUE(on_wall.ok() && half.ok());
  EXPECT_GT(on_wall->score, 0.99);
  EXPECT_NEAR(on_wall->known_fraction, 1.0, 1e-9);
  EXPECT_NEAR(half->score, on_wall->score / 2.0, 1e-6);
  EXPECT_NEAR(half->known_fraction, 0.5, 1e-9);
}

TEST(GlobalSearchTest, ACorridorIsNotUniqueAndItsCovarianceRunsAlongIt) {
  const GlobalSearchOptions options;
  FloorPlan corridor;
  corridor.walls = {{{0, 0}, {30, 0}}, {{0, 2}, {30, 2}}};
  corridor.floors = {{0, 0, 30, 2}};
  const Map map(corridor, options);
  const std::vector<Eigen::Vector2f> scan =
      corridor.Scan(15.0, 0.8, 0.0, 4.0f, kRayStepRad, 0.005f, 4);
  const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(m.ok());
  EXPECT_FALSE(m->unique);
  const Eigen::Matrix3d& c = m->covariance;
  EXPECT_TRUE(c.isApprox(c.transpose()));
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(c);
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-12);
  // Along the corridor the score is flat over the ±3 cells (variance 4 cells²), across it falls
  // off with σ (about 2 cells²).
  EXPECT_GT(c(0, 0), 1.5 * c(1, 1));
}

TEST(GlobalSearchTest, CovarianceIsSmallAndPositiveInARoom) {
  const GlobalSearchOptions options;
  const Map map(testing::LShapedRoom(), options);
  const std::vector<Eigen::Vector2f> scan =
      map.plan.Scan(3.0, 2.0, 0.3, kScanRangeM, kRayStepRad, 0.005f, 5);
  const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(m.ok() && m->unique);
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(m->covariance);
  EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
  // At most the spread of the 7 × 7 × 7 neighbourhood itself.
  EXPECT_LT(m->covariance(0, 0), std::pow(3 * options.resolution_m, 2));
  EXPECT_LT(m->covariance(2, 2), std::pow(3 * m->angular_step_rad, 2));
}

// The refinement moves the answer below the cell: over random poses its error is well under the
// grid's, and never beyond one cell and one step from the search's pose.
TEST(GlobalSearchTest, RefinementGoesBelowTheCell) {
  const GlobalSearchOptions options;
  const Map map(testing::LShapedRoom(), options);
  std::mt19937 rng(21);
  double grid_error = 0.0;
  double refined_error = 0.0;
  for (int i = 0; i < 10; ++i) {
    const Shot shot = RandomShot(map.plan, &rng);
    const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, shot.points, options);
    ASSERT_TRUE(m.ok());
    ASSERT_TRUE(WithinOneStep(*m, shot.truth, options.resolution_m));
    double score = 0.0;
    const absl::StatusOr<PlanarPose> refined =
        RefineGlobalPose(map.grid, shot.points, options, m->pose, m->angular_step_rad, &score);
    ASSERT_TRUE(refined.ok());
    EXPECT_LE(std::abs(refined->x_m - m->pose.x_m), options.resolution_m + 1e-9);
    EXPECT_LE(AngleError(refined->yaw_rad, m->pose.yaw_rad), m->angular_step_rad + 1e-9);
    EXPECT_GE(score, m->score - 0.05);  // interpolation lowers the peak a little
    grid_error += std::hypot(m->pose.x_m - shot.truth.x_m, m->pose.y_m - shot.truth.y_m);
    refined_error += std::hypot(refined->x_m - shot.truth.x_m, refined->y_m - shot.truth.y_m);
  }
  std::fprintf(stderr, "mean error: grid %.4f m, refined %.4f m\n", grid_error / 10,
               refined_error / 10);
  EXPECT_LT(refined_error, 0.6 * grid_error);
  EXPECT_LT(refined_error / 10, 0.015);  // mean below 1.5 cm (the grid's 5 cm cells)
}

TEST(GlobalSearchTest, RejectsBadOptionsNamingTheField) {
  const Map map(testing::LShapedRoom());
  const std::vector<Eigen::Vector2f> points = {{1.0f, 0.0f}};
  struct Case {
    std::string field;
    void (*set)(GlobalSearchOptions*);
  };
  const Case cases[] = {
      {"resolution_m", [](GlobalSearchOptions* o) { o->resolution_m = 0.0; }},
      {"sigma_m", [](GlobalSearchOptions* o) { o->sigma_m = -1.0; }},
      {"known_radius_m", [](GlobalSearchOptions* o) { o->known_radius_m = NAN; }},
      {"depth", [](GlobalSearchOptions* o) { o->depth = 11; }},
      {"angular_step_rad", [](GlobalSearchOptions* o) { o->angular_step_rad = -0.1; }},
      {"min_score", [](GlobalSearchOptions* o) { o->min_score = 1.5; }},
      {"basin_reach_m", [](GlobalSearchOptions* o) { o->basin_reach_m = -1.0; }},
      {"basin_reach_rad", [](GlobalSearchOptions* o) { o->basin_reach_rad = INFINITY; }},
      {"free_penalty", [](GlobalSearchOptions* o) { o->free_penalty = 1.5; }},
      {"free_clearance_m", [](GlobalSearchOptions* o) { o->free_clearance_m = -0.1; }},
      {"ambiguity_ratio", [](GlobalSearchOptions* o) { o->ambiguity_ratio = 0.0; }},
      {"max_points", [](GlobalSearchOptions* o) { o->max_points = 0; }},
      {"max_nodes", [](GlobalSearchOptions* o) { o->max_nodes = -1; }},
  };
  for (const Case& c : cases) {
    GlobalSearchOptions options;
    c.set(&options);
    const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, points, options);
    EXPECT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_NE(m.status().message().find(c.field), std::string::npos) << m.status();
  }
  const GlobalSearchOptions options;
  EXPECT_EQ(GlobalSearch(map.grid, {}, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(GlobalSearch(map.grid, {{NAN, 0.0f}}, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  GlobalSearchOptions other_resolution;
  other_resolution.resolution_m = 0.1;
  EXPECT_EQ(GlobalSearch(map.grid, points, other_resolution).status().code(),
            absl::StatusCode::kInvalidArgument);
  const GlobalSearchWindow bad_window{{0.0, 0.0, 0.0}, -1.0, 0.1};
  const absl::StatusOr<GlobalMatch> w = GlobalSearch(map.grid, points, options, bad_window);
  EXPECT_EQ(w.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(w.status().message().find("window.xy_m"), std::string::npos);
}

TEST(GlobalSearchTest, AnEmptyGridIsAFailedPrecondition) {
  const GlobalSearchOptions options;
  const GlobalGrid grid({}, {{1.0f, 1.0f}}, options);
  EXPECT_TRUE(grid.empty());
  EXPECT_EQ(grid.bounds(), Eigen::Vector4f::Zero());
  EXPECT_EQ(GlobalSearch(grid, {{1.0f, 0.0f}}, options).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(BruteForceGlobalSearch(grid, {{1.0f, 0.0f}}, options).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(GlobalSearchTest, AWorkLimitTruncatesTheSearchAndItsAnswerIsNotUnique) {
  GlobalSearchOptions options;
  const Map map(testing::LShapedRoom(), options);
  const std::vector<Eigen::Vector2f> scan =
      map.plan.Scan(3.0, 2.0, 0.3, kScanRangeM, kRayStepRad, 0.005f, 5);
  const absl::StatusOr<GlobalMatch> full = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(full.ok() && full->unique && !full->truncated);
  options.max_nodes = full->nodes_scored / 2;
  const absl::StatusOr<GlobalMatch> cut = GlobalSearch(map.grid, scan, options);
  ASSERT_TRUE(cut.ok());
  EXPECT_TRUE(cut->truncated);
  EXPECT_FALSE(cut->unique);
  EXPECT_LT(cut->nodes_scored, full->nodes_scored);
  // A window far bigger than the map is cut to the grid: the same work as no window.
  const GlobalSearchWindow huge{{6.0, 5.0, 0.0}, 1e4, M_PI};
  options.max_nodes = 0;
  const absl::StatusOr<GlobalMatch> windowed = GlobalSearch(map.grid, scan, options, huge);
  ASSERT_TRUE(windowed.ok());
  EXPECT_TRUE(windowed->unique);
  EXPECT_LE(windowed->nodes_scored, 2 * full->nodes_scored);
}

TEST(GlobalSearchTest, NoPoseReachingTheFloorIsNoAnswer) {
  const GlobalSearchOptions options;
  const Map map(testing::LShapedRoom(), options);
  // A scan of a pattern the room does not have: a dense ring of 1 m radius.
  std::vector<Eigen::Vector2f> ring;
  for (int i = 0; i < 360; ++i) {
    ring.emplace_back(std::cos(i * M_PI / 180.0), std::sin(i * M_PI / 180.0));
  }
  const absl::StatusOr<GlobalMatch> m = GlobalSearch(map.grid, ring, options);
  ASSERT_TRUE(m.ok());
  EXPECT_FALSE(m->unique);
  EXPECT_LT(m->score, options.min_score);
}

TEST(GlobalSearchTest, TheMapPoseKeepsTheGuessTiltAndHeight) {
  core::Pose guess;
  guess.translation = {1.0, 2.0, 0.3};
  guess.rotation = Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitY());
  const PlanarPose planar{5.0, 6.0, -1.0};
  const core::Pose pose = ToMapPose(planar, &guess);
  EXPECT_DOUBLE_EQ(pose.translation.z(), 0.3);
  const PlanarPose back = ToPlanarPose(pose);
  EXPECT_NEAR(back.x_m, 5.0, 1e-12);
  EXPECT_NEAR(back.yaw_rad, -1.0, 1e-9);
  // The tilt (the angle between the base's z and the map's) is the guess's.
  const double tilt = std::acos((pose.rotation * Eigen::Vector3d::UnitZ()).z());
  EXPECT_NEAR(tilt, 0.05, 1e-9);
  EXPECT_NEAR(ToPlanarPose(ToMapPose(planar, nullptr)).yaw_rad, -1.0, 1e-12);
}

}  // namespace
}  // namespace hybridmap::mapping
