// Global localisation in the plane: where in the whole map, at any heading, a set of 2D points
// fits — the points of a robot that does not know where it is (the vertical structure of one or
// a few of its scans, or its planar laser's returns, in its own frame).
//
// Cartographer's fast correlative scan matcher (Hess, Kohler, Rapp, Andor, "Real-time loop
// closure in 2D LIDAR SLAM", ICRA 2016, section V): the map is a smoothed likelihood grid; a stack
// of precomputed grids holds, at depth h, the maximum of the likelihood over the 2^h × 2^h cells
// whose lower corner is the cell, so the score of the points on a depth-h grid bounds the score of
// every translation inside that 2^h-cell square. For each heading (step from the points' extent:
// one cell at the farthest point), a branch and bound over translations visits the squares best
// first and prunes those whose bound cannot beat what it must find.
//
// What it must find is not only the best pose: an indoor map repeats (two identical rooms, a long
// corridor), and a pose that scores as well as another somewhere else is not an answer. The
// search therefore prunes against ambiguity_ratio × the best score so far and keeps every pose
// that scores at least ambiguity_ratio × the winner. The winner's basin is the set of those poses
// connected to it (neighbours in x, y and heading); the runner-up is the best of the others: the
// answer is `unique` when there is none, the basin stays within basin_reach_m / basin_reach_rad of
// the winner (else it is a ridge — a corridor's length, along which the points do not say where
// the robot stands) and the winner reaches min_score. A fixed distance would not do: along a
// corridor a pose 0.55 m on still scores 0.83 × the winner on the parallel walls, and it is the
// same answer, not another place.
//
// Score: the mean over ALL points of the likelihood at the point, exp(−d²/2σ²) of the distance d
// to the nearest map structure, with points in space the map has not seen (farther than
// known_radius_m from any map point) scoring 0 — a pose that puts the points into the unknown does
// not pay, one that puts them on the structure does — and points on open floor the map saw
// scoring −free_penalty (see the option).
//
// The likelihoods are stored as 16-bit signed fixed point, so scores are exact sums and a bound
// is exactly ≥ every score it bounds: GlobalSearch and BruteForceGlobalSearch give identical
// answers (ties go to the lower heading index, then y, then x). Memory: depth × 2 bytes per cell
// (the lab, 40 × 20 m at 5 cm: 4.6 MB at depth 7); a grid of more than 16 M cells is left empty.
//
// No PCL. Thread-compatible: a GlobalGrid is immutable after construction; GlobalSearch is a
// pure function.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_GLOBAL_SEARCH_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_GLOBAL_SEARCH_H_

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/pose.h"

namespace hybridmap::mapping {

struct GlobalSearchOptions {
  double resolution_m = 0.05;  // finest grid cell and translation step
  double sigma_m = 0.07;       // likelihood of a point at distance d: exp(−d²/2σ²)
  // Known space: within known_radius_m of a point of `seen` (GlobalGrid).
  double known_radius_m = 0.3;
  int depth = 7;  // precomputed grids of 1, 2, 4, ... 2^(depth−1) cells; 1..10
  // Heading step; 0: from the points' extent, acos(1 − r²/(2 d²)) with r = resolution_m and d
  // the largest distance of a point from the origin (Cartographer's rule), at least 0.1°.
  double angular_step_rad = 0.0;
  double min_score = 0.5;  // the winner must reach it to be an answer at all
  // The winner's basin (above) reaching farther than this from it (translation, heading) makes
  // the answer not unique: the points leave the pose free along a ridge.
  double basin_reach_m = 1.0;
  double basin_reach_rad = 0.35;
  // A runner-up in another basin scoring at least this × the winner makes the answer not unique.
  double ambiguity_ratio = 0.9;
  // Open space: known (see known_radius_m) and farther than free_clearance_m from any structure —
  // floor the map saw, with no wall near. A point there scores −free_penalty instead of 0: a pose
  // that puts the robot's walls where the map saw open floor pays for it, one that puts them into
  // the unknown does not. Look-alike places differ there: a robot in one of two identical rooms
  // matches the other as well, but once it sees the corridor outside, the wrong place puts the
  // corridor's dead end onto the floor the map saw beyond the other room's door. The clearance
  // keeps sparse structure (a wall 25 m from every scan of it, a point per 45 cm) from counting
  // as open between its points. In [0, 1] (scores are 16-bit fixed point).
  double free_penalty = 1.0;
  double free_clearance_m = 0.35;
  // The points are first thinned to one per resolution_m cell (the first of each: a near wall's
  // dense returns would otherwise outweigh the far structure that tells places apart); beyond
  // this many, those are subsampled (evenly, deterministically) before the search.
  size_t max_points = 600;
  // Work limit of the branch and bound: once it has scored this many grid poses it stops, and its
  // answer (the best found so far) is truncated and never unique. 0: no limit. A map that
  // constrains nothing (a featureless hall) prunes little; a server bounds its calls with it. The
  // exhaustive search ignores it.
  int64_t max_nodes = 0;
};

// The work limit of a search a server runs for a client or a held session (max_nodes): 5 M grid
// poses, about 2 s on this project's machine; the lab's searches score 0.15 to 0.4 M. Without it
// one held session's evidence (40 SR4000 + laser frames on a corridor-like map, which prune
// little) held a map's worker for 100 s and every uploader of the map gave up.
inline constexpr int64_t kServerSearchMaxNodes = 5'000'000;

// INVALID_ARGUMENT naming the field.
absl::Status ValidateGlobalSearchOptions(const GlobalSearchOptions& options);

// The map side: the likelihood grid of the map's vertical structure (map frame x, y) and its
// precomputed max-pooled stack. Building costs O(cells × depth).
class GlobalGrid {
 public:
  // `structure`: the map's vertical structure projected to the plane (walls, furniture; or planar
  // laser returns); `seen`: every map point projected (floor and ceiling too), which marks the
  // known space. Options other than resolution_m, sigma_m, known_radius_m, free_penalty,
  // free_clearance_m and depth are not used;
  // invalid options or no structure leave it empty().
  GlobalGrid(const std::vector<Eigen::Vector2f>& structure,
             const std::vector<Eigen::Vector2f>& seen, const GlobalSearchOptions& options);
  ~GlobalGrid();
  GlobalGrid(GlobalGrid&&) noexcept;
  GlobalGrid& operator=(GlobalGrid&&) noexcept;

  bool empty() const;
  // Likelihood at a map-frame position (to 1/32767), 0 in unknown space and outside the grid,
  // −free_penalty in open space.
  float Likelihood(const Eigen::Vector2f& p) const;
  // Map-frame bounds of the structure (min x, min y, max x, max y); zero when empty.
  Eigen::Vector4f bounds() const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

// A planar pose map ← points frame: p_map = R(yaw) p + (x, y).
struct PlanarPose {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 0.0;
};

// The map ← base pose of a planar answer, with z, roll and pitch taken from `guess` (the
// identity's without one): yaw about the map's z, then the guess's tilt.
core::Pose ToMapPose(const PlanarPose& planar, const core::Pose* guess);
// The planar part of a pose: x, y and the heading of its x axis.
PlanarPose ToPlanarPose(const core::Pose& pose);

// Restricts the search to a window around a guess (Query.Localize with a guess); absent: the whole
// map (every translation of the grid), every heading. A window is cut to the grid (the robot
// stands where the map reaches).
struct GlobalSearchWindow {
  PlanarPose center;
  double xy_m = 1.0;      // ± in x and y
  double yaw_rad = 0.35;  // ± in heading (≥ π: every heading)
};

// When no pose reaches min_score × ambiguity_ratio (the search prunes below it), there is no
// winner: score 0, unique false, every pose at zero.
struct GlobalMatch {
  PlanarPose pose;              // the winner
  double score = 0.0;           // its score, in [−free_penalty, 1]
  double known_fraction = 0.0;  // of the points, in known space at the winner
  // score ≥ min_score, no runner-up and a basin within basin_reach_m / basin_reach_rad
  bool unique = false;
  // The best pose in another basin (0 and the winner's pose when none was found above
  // ambiguity_ratio × the winner's score: the search prunes below that).
  PlanarPose runner_up;
  double runner_up_score = 0.0;
  // How far the winner's basin reaches from it (translation, heading) and how many poses it holds.
  double basin_reach_m = 0.0;
  double basin_reach_rad = 0.0;
  size_t basin_poses = 0;
  // Covariance of (x, y, yaw) at the winner, from the score surface around it at the finest
  // level (Olson 2009: score-weighted second moments of the poses within 3 steps of the winner).
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  int64_t nodes_scored = 0;  // grid poses scored over all levels (the work done)
  bool truncated = false;    // the search stopped at options.max_nodes (then not unique)
  double angular_step_rad = 0.0;
  size_t points_used = 0;
};

// Searches the map for the pose of `points` (2D, in their own frame, origin at the robot).
// INVALID_ARGUMENT for bad options (naming the field), a bad window (window.xy_m, window.yaw_rad,
// window.center), no points, a non-finite point, or resolution_m / depth other than the grid's;
// FAILED_PRECONDITION for an empty grid.
absl::StatusOr<GlobalMatch> GlobalSearch(
    const GlobalGrid& grid, const std::vector<Eigen::Vector2f>& points,
    const GlobalSearchOptions& options,
    const std::optional<GlobalSearchWindow>& window = std::nullopt);

// Refines `start` (a GlobalMatch's pose) below the grid's cell and heading step: a pattern search
// over (x, y, yaw), steps from half a cell and half of `angular_step_rad` halving down to 1/16,
// on the bilinearly interpolated likelihood (the same points, thinned as GlobalSearch thins
// them). Never moves farther than one cell and one step from `start`. *score (optional): the
// interpolated score at the answer. INVALID_ARGUMENT / FAILED_PRECONDITION as GlobalSearch.
absl::StatusOr<PlanarPose> RefineGlobalPose(const GlobalGrid& grid,
                                            const std::vector<Eigen::Vector2f>& points,
                                            const GlobalSearchOptions& options,
                                            const PlanarPose& start, double angular_step_rad,
                                            double* score = nullptr);

// The same score, exhaustively over every grid pose of the window (or the whole map): the
// baseline the benchmark and the tests compare the branch and bound with. Slow; for tests.
absl::StatusOr<GlobalMatch> BruteForceGlobalSearch(
    const GlobalGrid& grid, const std::vector<Eigen::Vector2f>& points,
    const GlobalSearchOptions& options,
    const std::optional<GlobalSearchWindow>& window = std::nullopt);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_GLOBAL_SEARCH_H_
