// Correlative scan matching in the plane (Olson, "Real-time correlative scan matching", ICRA 2009;
// the same idea as Cartographer's real-time correlative matcher): an exhaustive search over
// (x, y, yaw) inside a window around the guess, scoring the scan's vertical structure against a
// smoothed 2D likelihood grid of the map's vertical structure. Two levels: every pose of the
// window on a coarse translation grid (max-pooled likelihoods), then the best coarse poses at the
// fine resolution.
//
// Unknown space: a scan point where the map has seen nothing is neither a match nor a miss. A
// stop sees farther along a corridor than the map reaches (the map was built behind it); scoring
// such points as misses pulls the scan back onto the known part — the bias that makes matchers
// slide along corridors. The score is therefore the mean likelihood over the scan points that
// land in known space, with the denominator kept at least min_known_fraction × all points so that
// pushing points out of the known space does not pay.
//
// Why: the local matchers (NDT, ICP) converge to the nearest minimum. Stops of a stop-and-scan run
// are metres apart with degrees of heading drift; a 4° error moves a wall 0.7 m at 10 m range, far
// outside any pairing distance, and the 3D matcher slides along a corridor instead. An indoor
// robot moves in the plane, so the global part of the problem is 3-DoF and small enough to search
// exhaustively; the 3D matcher then refines from the winner.
//
// No PCL. Thread-compatible (a CorrelativeGrid is immutable after construction).
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_CORRELATIVE_SEARCH_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_CORRELATIVE_SEARCH_H_

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace hybridmap::mapping {

struct CorrelativeSearchOptions {
  double window_xy_m = 1.0;      // search ±this in x and y around the guess
  double window_yaw_rad = 0.26;  // search ±this in yaw (15°)
  double resolution_m = 0.05;    // fine grid cell and translation step
  int coarse_factor = 4;         // coarse cell = resolution_m × this
  double sigma_m = 0.07;  // likelihood of a point at distance d from the map: exp(-d²/2σ²)
  // Known space: within known_radius_m of any map point (floor and ceiling included).
  double known_radius_m = 0.3;
  double min_known_fraction = 0.5;
  int candidates = 16;  // coarse poses refined at the fine resolution
  // Two refined poses farther apart than this (either) are in different basins: the runner-up
  // (CorrelativeResult) is the best pose in a basin other than the winner's.
  double distinct_m = 0.3;
  double distinct_rad = 0.07;
  // Odometry prior: the score is multiplied by exp(−(c_t·|t| + c_r·|yaw|)) (Cartographer's
  // translation/rotation_delta_cost_weight). Along a direction the map does not constrain (a
  // corridor's length) the score is flat up to noise of a few per cent, and the guess must win:
  // measured on the lab corridor, 0.02/m let a stop slide 1 m, 0.3/m keeps it within 5 cm.
  // Heading is well constrained by walls: its cost stays small.
  double translation_cost_per_m = 0.3;
  double rotation_cost_per_rad = 0.02;
};

absl::Status ValidateCorrelativeSearchOptions(const CorrelativeSearchOptions& options);

// The map side: a smoothed likelihood grid of 2D points (map frame x, y) at two resolutions.
class CorrelativeGrid {
 public:
  // `structure`: the map's vertical structure projected to the plane; `seen`: every map point
  // projected (floor and ceiling too), which marks the known space.
  CorrelativeGrid(const std::vector<Eigen::Vector2f>& structure,
                  const std::vector<Eigen::Vector2f>& seen,
                  const CorrelativeSearchOptions& options);

  // Likelihood in [0, 1] at a map-frame position, fine or coarse level (the max over the
  // coarse_factor² fine cells a coarse pose stands for); kUnknown where the map has seen nothing
  // (coarse: none of those cells) and outside the grid.
  static constexpr float kUnknown = -1.0f;
  float Fine(const Eigen::Vector2f& p) const;
  float Coarse(const Eigen::Vector2f& p) const;
  // Whether the map has seen the position (within known_radius_m of a map point).
  bool Known(const Eigen::Vector2f& p) const;
  bool empty() const { return width_ == 0; }
  double resolution_m() const { return 1.0 / static_cast<double>(inv_resolution_); }

  // Integer cell coordinates of a map-frame position (outside the grid too). A translation by
  // whole cells moves them by whole cells: the search rounds each rotated point once and scores
  // every translation by integer offsets.
  Eigen::Vector2i Cell(const Eigen::Vector2f& p) const;
  // kUnknown outside the grid. Inline: the search's inner loop.
  float FineAt(const Eigen::Vector2i& cell) const {
    return Inside(cell) ? fine_[IndexOf(cell)] : kUnknown;
  }
  float CoarseAt(const Eigen::Vector2i& cell) const {
    return Inside(cell) ? coarse_[IndexOf(cell)] : kUnknown;
  }

 private:
  bool Inside(const Eigen::Vector2i& cell) const {
    return cell.x() >= 0 && cell.y() >= 0 && cell.x() < width_ && cell.y() < height_;
  }
  // Index of an Inside cell in fine_/coarse_/known_.
  size_t IndexOf(const Eigen::Vector2i& cell) const {
    return static_cast<size_t>(cell.y()) * static_cast<size_t>(width_) +
           static_cast<size_t>(cell.x());
  }

  Eigen::Vector2f origin_ = Eigen::Vector2f::Zero();
  float inv_resolution_ = 1.0f;
  int width_ = 0;
  int height_ = 0;
  std::vector<uint8_t> known_;
  std::vector<float> fine_;
  std::vector<float> coarse_;
};

struct CorrelativeResult {
  // The winning correction, applied about `pivot`: p' = R(yaw) (p − pivot) + pivot + (dx, dy).
  double dx_m = 0.0;
  double dy_m = 0.0;
  double dyaw_rad = 0.0;
  double score = 0.0;           // the winner's score (see above), before the cost, in [0, 1]
  double guess_score = 0.0;     // the same at the guess (no correction)
  double known_fraction = 0.0;  // of the scan points, in known space at the winner
  int poses_scored = 0;
  // The best refined pose in another basin (options.distinct_*): its score (0 when none) and its
  // correction. A runner-up that scores nearly as well as the winner makes the answer ambiguous.
  double runner_up_score = 0.0;
  double runner_up_dx_m = 0.0;
  double runner_up_dy_m = 0.0;
  double runner_up_dyaw_rad = 0.0;
};

// Searches the window around the guess. `scan`: the scan's vertical structure in the map frame
// as placed by the guess, projected to the plane; `pivot`: the guessed sensor position (x, y).
// INVALID_ARGUMENT for bad options or an empty scan; FAILED_PRECONDITION for an empty grid.
absl::StatusOr<CorrelativeResult> CorrelativeSearch(const CorrelativeGrid& grid,
                                                    const std::vector<Eigen::Vector2f>& scan,
                                                    const Eigen::Vector2f& pivot,
                                                    const CorrelativeSearchOptions& options);

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_CORRELATIVE_SEARCH_H_
