#include "mapping/geometry/correlative_search.h"

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <vector>

#include "gtest/gtest.h"

namespace hybridmap::mapping {
namespace {

// Points every `step` metres along the segment a → b.
void AddSegment(const Eigen::Vector2f& a, const Eigen::Vector2f& b, float step,
                std::vector<Eigen::Vector2f>* out) {
  const int n = static_cast<int>(std::ceil((b - a).norm() / step));
  for (int i = 0; i <= n; ++i) out->push_back(a + (b - a) * (static_cast<float>(i) / n));
}

// A 10 × 6 m room with an inner wall and two boxes: constrains x, y and yaw.
std::vector<Eigen::Vector2f> Room(float step) {
  std::vector<Eigen::Vector2f> p;
  AddSegment({0, 0}, {10, 0}, step, &p);
  AddSegment({10, 0}, {10, 6}, step, &p);
  AddSegment({10, 6}, {0, 6}, step, &p);
  AddSegment({0, 6}, {0, 0}, step, &p);
  AddSegment({6, 0}, {6, 3.5f}, step, &p);
  AddSegment({2, 4}, {2.8f, 4}, step, &p);
  AddSegment({2.8f, 4}, {2.8f, 4.6f}, step, &p);
  AddSegment({8, 1}, {8.5f, 1.6f}, step, &p);
  return p;
}

// Floor samples: what the map has seen (known space).
std::vector<Eigen::Vector2f> Floor(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi) {
  std::vector<Eigen::Vector2f> p;
  for (float x = lo.x(); x <= hi.x(); x += 0.2f) {
    for (float y = lo.y(); y <= hi.y(); y += 0.2f) p.emplace_back(x, y);
  }
  return p;
}

// `points` moved by the inverse of the correction (dx, dy, dyaw) about `pivot`: what a scan placed
// by a guess that is off by that much looks like.
std::vector<Eigen::Vector2f> Displace(const std::vector<Eigen::Vector2f>& points,
                                      const Eigen::Vector2f& pivot, float dx, float dy,
                                      float dyaw) {
  const Eigen::Rotation2D<float> r(-dyaw);
  std::vector<Eigen::Vector2f> out;
  for (const Eigen::Vector2f& p : points)
    out.push_back(r * (p - pivot - Eigen::Vector2f(dx, dy)) + pivot);
  return out;
}

TEST(CorrelativeSearchTest, RecoversAKnownOffsetInARoom) {
  CorrelativeSearchOptions options;
  const std::vector<Eigen::Vector2f> map = Room(0.05f);
  const CorrelativeGrid grid(map, Floor({0, 0}, {10, 6}), options);
  std::mt19937 rng(7);
  std::normal_distribution<float> noise(0.0f, 0.01f);
  std::vector<Eigen::Vector2f> seen = Room(0.08f);
  for (Eigen::Vector2f& p : seen) p += Eigen::Vector2f(noise(rng), noise(rng));
  const Eigen::Vector2f pivot(4.0f, 2.5f);
  for (const auto& [dx, dy, dyaw_deg] : std::vector<std::tuple<float, float, float>>{
           {0.4f, -0.3f, 6.0f}, {-0.7f, 0.2f, -9.0f}, {0.0f, 0.0f, 0.0f}}) {
    const float dyaw = dyaw_deg * static_cast<float>(M_PI / 180.0);
    absl::StatusOr<CorrelativeResult> r =
        CorrelativeSearch(grid, Displace(seen, pivot, dx, dy, dyaw), pivot, options);
    ASSERT_TRUE(r.ok()) << r.status();
    // One fine cell and one yaw step (≈ resolution / reach) of slack.
    EXPECT_NEAR(r->dx_m, dx, 0.051) << dx << " " << dy << " " << dyaw_deg;
    EXPECT_NEAR(r->dy_m, dy, 0.051);
    EXPECT_NEAR(r->dyaw_rad, dyaw, 0.01);
    EXPECT_GT(r->score, 0.8);
    EXPECT_GE(r->score, r->guess_score);
  }
}

// A corridor: x is not constrained by the walls. The scan reaches 4 m past the map's end; with
// unknown space scored as misses it would be pulled back onto the known part; here it stays put.
TEST(CorrelativeSearchTest, UnknownSpaceDoesNotPullAScanBackAlongACorridor) {
  CorrelativeSearchOptions options;
  std::vector<Eigen::Vector2f> map;
  AddSegment({0, 0}, {10, 0}, 0.05f, &map);
  AddSegment({0, 2.5f}, {10, 2.5f}, 0.05f, &map);
  const CorrelativeGrid grid(map, Floor({0, 0}, {10, 2.5f}), options);
  std::vector<Eigen::Vector2f> scan;
  AddSegment({5, 0}, {14, 0}, 0.08f, &scan);
  AddSegment({5, 2.5f}, {14, 2.5f}, 0.08f, &scan);
  const Eigen::Vector2f pivot(9.0f, 1.25f);
  absl::StatusOr<CorrelativeResult> r =
      CorrelativeSearch(grid, Displace(scan, pivot, 0.0f, 0.15f, 0.05f), pivot, options);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_NEAR(r->dx_m, 0.0, 0.051);
  EXPECT_NEAR(r->dy_m, 0.15, 0.051);
  EXPECT_NEAR(r->dyaw_rad, 0.05, 0.01);
  EXPECT_LT(r->known_fraction, 0.7);  // the part beyond the map's end stayed unknown
}

TEST(CorrelativeSearchTest, RefusesBadInput) {
  CorrelativeSearchOptions options;
  const CorrelativeGrid grid(Room(0.05f), {}, options);
  EXPECT_EQ(CorrelativeSearch(grid, {}, {0, 0}, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  const CorrelativeGrid empty({}, {}, options);
  EXPECT_TRUE(empty.empty());
  EXPECT_EQ(CorrelativeSearch(empty, Room(0.1f), {0, 0}, options).status().code(),
            absl::StatusCode::kFailedPrecondition);
  CorrelativeSearchOptions finer = options;  // valid, but not the grid's cell size
  finer.resolution_m = options.resolution_m / 2;
  ASSERT_TRUE(ValidateCorrelativeSearchOptions(finer).ok());
  EXPECT_EQ(CorrelativeSearch(grid, Room(0.1f), {0, 0}, finer).status().code(),
            absl::StatusCode::kInvalidArgument);
  for (auto mutate : std::vector<void (*)(CorrelativeSearchOptions&)>{
           [](CorrelativeSearchOptions& o) { o.resolution_m = 0; },
           [](CorrelativeSearchOptions& o) { o.window_xy_m = -1; },
           [](CorrelativeSearchOptions& o) { o.window_yaw_rad = 4; },
           [](CorrelativeSearchOptions& o) { o.sigma_m = NAN; },
           [](CorrelativeSearchOptions& o) { o.coarse_factor = 0; },
           [](CorrelativeSearchOptions& o) { o.min_known_fraction = 0; },
           [](CorrelativeSearchOptions& o) { o.candidates = 0; },
           [](CorrelativeSearchOptions& o) { o.translation_cost_per_m = -1; },
           [](CorrelativeSearchOptions& o) { o.window_xy_m = 1000; }}) {
    CorrelativeSearchOptions bad;
    mutate(bad);
    EXPECT_EQ(ValidateCorrelativeSearchOptions(bad).code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(CorrelativeSearch(grid, Room(0.1f), {0, 0}, bad).status().code(),
              absl::StatusCode::kInvalidArgument);
  }
}

TEST(CorrelativeGridTest, LikelihoodAndKnownSpace) {
  CorrelativeSearchOptions options;
  const CorrelativeGrid grid({{1.0f, 1.0f}}, Floor({0, 0}, {2, 2}), options);
  EXPECT_NEAR(grid.Fine({1.0f, 1.0f}), 1.0, 1e-6);
  // One σ away (on the grid: 0.05 m cells, σ 0.07 m): exp(-0.5·(0.05/0.07)²) at one cell.
  EXPECT_NEAR(grid.Fine({1.05f, 1.0f}), std::exp(-0.5 * std::pow(0.05 / 0.07, 2)), 1e-5);
  EXPECT_EQ(grid.Fine({1.5f, 1.5f}), 0.0f);  // seen floor, no structure: a miss
  EXPECT_TRUE(grid.Known({1.5f, 1.5f}));
  EXPECT_FALSE(grid.Known({5.0f, 5.0f}));
  EXPECT_EQ(grid.Fine({50.0f, 50.0f}), CorrelativeGrid::kUnknown);
  // A cell is the rounded position; whole-cell offsets of it are the translated positions.
  const Eigen::Vector2i cell = grid.Cell({1.0f, 1.0f});
  EXPECT_EQ(grid.Cell({1.024f, 0.976f}), cell);  // within half a 0.05 m cell
  EXPECT_EQ(grid.FineAt(cell + Eigen::Vector2i(1, 0)), grid.Fine({1.05f, 1.0f}));
  EXPECT_EQ(grid.FineAt(Eigen::Vector2i(-1, -1)), CorrelativeGrid::kUnknown);
  // Coarse bounds fine over the block it stands for.
  for (float x = 0.7f; x < 1.3f; x += 0.01f) {
    EXPECT_GE(grid.Coarse({x - 0.15f, 1.0f}) + 1e-6f, grid.Fine({x, 1.0f})) << x;
  }
}

}  // namespace
}  // namespace hybridmap::mapping
