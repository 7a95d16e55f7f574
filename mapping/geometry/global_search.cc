#include "mapping/geometry/global_search.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>
#include <utility>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/strings/str_cat.h"
#include "mapping/geometry/likelihood_raster.h"

namespace hybridmap::mapping {
namespace {

constexpr double kTwoPi = 2.0 * M_PI;
// Cartographer's rule gives steps below this for points kilometres away; a finer step only
// multiplies the work.
constexpr double kMinAngularStepRad = 0.1 * M_PI / 180.0;
// A grid larger than this many finest cells is left empty (depth levels × 2 bytes each).
constexpr double kMaxGlobalGridCells = 16.0 * 1024.0 * 1024.0;
// Likelihoods are stored as 16-bit signed fixed point: sums are exact integers, so a bound is
// exactly ≥ every score it bounds and the two searches break ties identically.
constexpr double kQuantum = 32767.0;
// The covariance's neighbourhood: poses within this many steps (x, y, heading) of the winner.
constexpr int kCovarianceSteps = 3;
// Limits of a search's extent (hard, against options or windows that would never finish).
constexpr int kMaxHeadings = 36000;
constexpr double kMaxWindowCells = 1e8;  // cell indices stay ints

using core::WrapAngle;

// One level of the stack: value(x, y) = max of the finest level over the 2^h × 2^h cells whose
// lower corner is (x, y), for x in [−offset, width_finest); 0 outside.
struct Level {
  int offset = 0;
  int width = 0;
  int height = 0;
  std::vector<int16_t> values;

  int32_t At(int x, int y) const {
    x += offset;
    y += offset;
    if (static_cast<unsigned>(x) >= static_cast<unsigned>(width) ||
        static_cast<unsigned>(y) >= static_cast<unsigned>(height)) {
      return 0;
    }
    return values[static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)];
  }
};

// Level h from level h−1: the square of side 2s at (x, y) is the four squares of side s at
// (x, y), (x+s, y), (x, y+s), (x+s, y+s).
Level CoarserLevel(const Level& finer, int finest_width, int finest_height) {
  const int s = finer.offset + 1;  // 2^(h−1)
  Level level;
  level.offset = 2 * s - 1;
  level.width = finest_width + level.offset;
  level.height = finest_height + level.offset;
  level.values.resize(static_cast<size_t>(level.width) * static_cast<size_t>(level.height));
  size_t i = 0;
  for (int y = -level.offset; y < finest_height; ++y) {
    for (int x = -level.offset; x < finest_width; ++x) {
      level.values[i++] =
          static_cast<int16_t>(std::max(std::max(finer.At(x, y), finer.At(x + s, y)),
                                        std::max(finer.At(x, y + s), finer.At(x + s, y + s))));
    }
  }
  return level;
}

}  // namespace

core::Pose ToMapPose(const PlanarPose& planar, const core::Pose* guess) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(planar.x_m, planar.y_m, guess ? guess->translation.z() : 0.0);
  const Eigen::Quaterniond yaw(Eigen::AngleAxisd(planar.yaw_rad, Eigen::Vector3d::UnitZ()));
  if (guess == nullptr) {
    pose.rotation = yaw;
    return pose;
  }
  // The guess's tilt: its rotation with its own heading taken off.
  const Eigen::Quaterniond guess_yaw(
      Eigen::AngleAxisd(core::YawOf(guess->rotation), Eigen::Vector3d::UnitZ()));
  pose.rotation = (yaw * guess_yaw.conjugate() * guess->rotation).normalized();
  return pose;
}

PlanarPose ToPlanarPose(const core::Pose& pose) {
  return {pose.translation.x(), pose.translation.y(), core::YawOf(pose.rotation)};
}

struct GlobalGrid::Impl {
  internal::LikelihoodRaster raster;  // origin, resolution, known (its likelihood is cleared)
  std::vector<Level> levels;          // levels[h]: squares of 2^h cells
  Eigen::Vector4f bounds = Eigen::Vector4f::Zero();
  double resolution_m = 0.0;
};

absl::Status ValidateGlobalSearchOptions(const GlobalSearchOptions& o) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("global search: ", what));
  };
  if (!positive(o.resolution_m)) return bad("resolution_m must be > 0");
  if (!positive(o.sigma_m)) return bad("sigma_m must be > 0");
  if (!non_negative(o.known_radius_m)) return bad("known_radius_m must be >= 0");
  if (o.depth < 1 || o.depth > 10) return bad("depth must be in [1, 10]");
  if (!non_negative(o.angular_step_rad) || o.angular_step_rad > M_PI) {
    return bad("angular_step_rad must be in [0, pi] (0: from the points' extent)");
  }
  if (!(o.min_score >= 0.0 && o.min_score <= 1.0)) return bad("min_score must be in [0, 1]");
  if (!non_negative(o.basin_reach_m)) return bad("basin_reach_m must be >= 0");
  if (!non_negative(o.basin_reach_rad)) return bad("basin_reach_rad must be >= 0");
  if (!(o.ambiguity_ratio > 0.0 && o.ambiguity_ratio <= 1.0)) {
    return bad("ambiguity_ratio must be in (0, 1]");
  }
  if (!(o.free_penalty >= 0.0 && o.free_penalty <= 1.0))
    return bad("free_penalty must be in [0, 1]");
  if (!non_negative(o.free_clearance_m)) return bad("free_clearance_m must be >= 0");
  if (o.max_points < 1) return bad("max_points must be >= 1");
  if (o.max_nodes < 0) return bad("max_nodes must be >= 0 (0: no limit)");
  return absl::OkStatus();
}

GlobalGrid::GlobalGrid(const std::vector<Eigen::Vector2f>& structure,
                       const std::vector<Eigen::Vector2f>& seen, const GlobalSearchOptions& options)
    : impl_(std::make_unique<Impl>()) {
  if (!ValidateGlobalSearchOptions(options).ok()) return;  // empty(): the search reports it
  internal::LikelihoodRaster raster = internal::BuildLikelihoodRaster(
      structure, seen, options.resolution_m, options.sigma_m, options.known_radius_m);
  if (raster.width == 0 ||
      static_cast<double>(raster.width) * raster.height > kMaxGlobalGridCells) {
    return;
  }
  Level finest;
  finest.width = raster.width;
  finest.height = raster.height;
  finest.values.resize(raster.known.size());
  const std::vector<uint8_t> near_structure =
      internal::NearMask(raster, structure, options.free_clearance_m);
  for (size_t i = 0; i < finest.values.size(); ++i) {
    double v = 0.0;  // unknown
    if (raster.known[i] != 0)
      v = near_structure[i] != 0 ? raster.likelihood[i] : -options.free_penalty;
    finest.values[i] = static_cast<int16_t>(std::lround(v * kQuantum));
  }
  raster.likelihood = {};
  impl_->levels.push_back(std::move(finest));
  for (int h = 1; h < options.depth; ++h) {
    impl_->levels.push_back(CoarserLevel(impl_->levels.back(), raster.width, raster.height));
  }
  Eigen::Vector2f lo = structure.front();
  Eigen::Vector2f hi = structure.front();
  for (const Eigen::Vector2f& p : structure) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  impl_->bounds << lo.x(), lo.y(), hi.x(), hi.y();
  impl_->resolution_m = options.resolution_m;
  impl_->raster = std::move(raster);
}

GlobalGrid::~GlobalGrid() = default;
GlobalGrid::GlobalGrid(GlobalGrid&&) noexcept = default;
GlobalGrid& GlobalGrid::operator=(GlobalGrid&&) noexcept = default;

bool GlobalGrid::empty() const { return impl_ == nullptr || impl_->levels.empty(); }

float GlobalGrid::Likelihood(const Eigen::Vector2f& p) const {
  if (empty()) return 0.0f;
  const Eigen::Vector2i c = impl_->raster.Cell(p);
  return static_cast<float>(impl_->levels.front().At(c.x(), c.y()) / kQuantum);
}

Eigen::Vector4f GlobalGrid::bounds() const {
  return empty() ? Eigen::Vector4f::Zero() : impl_->bounds;
}

namespace {

// A pose of the search: heading index and translation cells (at a coarser level, the lower
// corner of the square of translations it stands for); `sum` is its score in quanta × points
// (at a coarser level, the bound).
struct Candidate {
  int64_t sum = 0;
  int heading = 0;
  int x = 0;
  int y = 0;
};

// Total order of the answers: higher sum, then the smaller (heading, y, x). Both searches use it,
// so they pick the same winner among equal scores.
bool Better(const Candidate& a, const Candidate& b) {
  if (a.sum != b.sum) return a.sum > b.sum;
  return std::tie(a.heading, a.y, a.x) < std::tie(b.heading, b.y, b.x);
}

struct Heading {
  double yaw_rad = 0.0;
  std::vector<Eigen::Vector2i> cells;  // the points rotated, in cells (translation added later)
};

// Translations searched, in finest cells of the grid (inclusive).
struct Range {
  int x_lo = 0, x_hi = -1, y_lo = 0, y_hi = -1;
  bool empty() const { return x_hi < x_lo || y_hi < y_lo; }
};

int64_t Score(const Level& level, const std::vector<Eigen::Vector2i>& cells, int tx, int ty) {
  int64_t sum = 0;
  for (const Eigen::Vector2i& c : cells) sum += level.At(c.x() + tx, c.y() + ty);
  return sum;
}

// The points both searches use: one per resolution_m cell (the first; a near wall's dense
// returns would otherwise outweigh the far structure that tells places apart), then at most
// max_points of those, evenly.
std::vector<Eigen::Vector2f> Thin(const std::vector<Eigen::Vector2f>& points,
                                  const GlobalSearchOptions& options) {
  const float inv_resolution = static_cast<float>(1.0 / options.resolution_m);
  absl::flat_hash_set<std::pair<int, int>> cells;
  std::vector<Eigen::Vector2f> thinned;
  for (const Eigen::Vector2f& p : points) {
    const Eigen::Vector2f c = (p * inv_resolution).array().floor();
    if (cells.insert({static_cast<int>(c.x()), static_cast<int>(c.y())}).second) {
      thinned.push_back(p);
    }
  }
  const size_t max = options.max_points;
  if (thinned.size() <= max) return thinned;
  std::vector<Eigen::Vector2f> out;
  out.reserve(max);
  for (size_t i = 0; i < max; ++i) out.push_back(thinned[i * thinned.size() / max]);
  return out;
}

double AngularStep(const std::vector<Eigen::Vector2f>& points, const GlobalSearchOptions& options) {
  if (options.angular_step_rad > 0.0) return options.angular_step_rad;
  double reach = 0.0;
  for (const Eigen::Vector2f& p : points) reach = std::max(reach, static_cast<double>(p.norm()));
  const double r = options.resolution_m;
  if (reach <= r) return M_PI;
  return std::max(kMinAngularStepRad, std::acos(1.0 - r * r / (2.0 * reach * reach)));
}

// Keeps the leaves that may still be the winner or its runner-up: every leaf scoring at least
// the pruning threshold when it was offered. The threshold only rises, and every leaf scoring at
// least ambiguity_ratio × the final winner is kept (no bound below it was pruned).
class Leaves {
 public:
  Leaves(const GlobalSearchOptions& options, size_t points)
      : ratio_(options.ambiguity_ratio),
        floor_(options.min_score * options.ambiguity_ratio * kQuantum *
               static_cast<double>(points)) {}

  double threshold() const { return std::max(floor_, ratio_ * static_cast<double>(best_.sum)); }
  void Offer(const Candidate& c) {
    if (static_cast<double>(c.sum) < threshold()) return;
    kept_.push_back(c);
    if (kept_.size() == 1 || Better(c, best_)) best_ = c;
    if (kept_.size() >= 2 * compacted_size_ + 1024) Compact();
  }
  bool found() const { return !kept_.empty(); }
  const Candidate& best() const { return best_; }
  // Every kept leaf scoring at least ratio × the best (each pose once).
  std::vector<Candidate> Contenders() const {
    std::vector<Candidate> out;
    for (const Candidate& c : kept_) {
      if (static_cast<double>(c.sum) >= ratio_ * static_cast<double>(best_.sum)) out.push_back(c);
    }
    return out;
  }

 private:
  void Compact() {
    const double t = threshold();
    kept_.erase(std::remove_if(kept_.begin(), kept_.end(),
                               [t](const Candidate& c) { return static_cast<double>(c.sum) < t; }),
                kept_.end());
    compacted_size_ = kept_.size();
  }

  double ratio_;
  double floor_;
  Candidate best_;
  std::vector<Candidate> kept_;
  size_t compacted_size_ = 0;
};

// One search: the points, their headings, the translations, and what both searches share.
class Search {
 public:
  Search(const GlobalGrid::Impl& grid, std::vector<Eigen::Vector2f> points,
         const GlobalSearchOptions& options)
      : grid_(grid),
        options_(options),
        points_(std::move(points)),
        leaves_(options, points_.size()) {}

  // Headings and translations of the window (absent: all of them). INVALID_ARGUMENT for a bad
  // window or one too large to search.
  absl::Status Place(const std::optional<GlobalSearchWindow>& window);
  bool empty() const { return range_.empty(); }

  void BranchAndBound();
  void Exhaustive();
  GlobalMatch Answer() const;

 private:
  std::vector<Eigen::Vector2i> Rotated(double yaw_rad) const;
  std::vector<Candidate> Roots() const;
  void Descend(std::vector<Candidate> candidates, int level);
  PlanarPose PoseOf(const Candidate& c) const;
  void Basin(const Candidate& winner, GlobalMatch* match) const;
  Eigen::Matrix3d Covariance(const Candidate& winner) const;

  const GlobalGrid::Impl& grid_;
  const GlobalSearchOptions& options_;
  std::vector<Eigen::Vector2f> points_;
  double step_rad_ = 0.0;
  std::vector<Heading> headings_;
  bool full_circle_ = false;  // headings_ go round (the heading after the last is the first)
  Range range_;
  Leaves leaves_;
  int64_t nodes_scored_ = 0;
  bool truncated_ = false;  // the branch and bound stopped at options.max_nodes
};

absl::Status CheckWindow(const GlobalSearchWindow& w) {
  const PlanarPose& c = w.center;
  if (!std::isfinite(c.x_m) || !std::isfinite(c.y_m) || !std::isfinite(c.yaw_rad)) {
    return absl::InvalidArgumentError("global search: window.center must be finite");
  }
  if (!std::isfinite(w.xy_m) || w.xy_m < 0.0) {
    return absl::InvalidArgumentError("global search: window.xy_m must be finite and >= 0");
  }
  if (!std::isfinite(w.yaw_rad) || w.yaw_rad < 0.0) {
    return absl::InvalidArgumentError("global search: window.yaw_rad must be finite and >= 0");
  }
  return absl::OkStatus();
}

absl::Status Search::Place(const std::optional<GlobalSearchWindow>& window) {
  if (window) {
    if (absl::Status s = CheckWindow(*window); !s.ok()) return s;
  }
  step_rad_ = AngularStep(points_, options_);
  full_circle_ = !window || window->yaw_rad >= M_PI;
  const double centre_yaw = window ? window->center.yaw_rad : 0.0;
  int k_lo = 0;
  int k_hi = 0;
  if (full_circle_) {
    const int n = static_cast<int>(std::ceil(kTwoPi / step_rad_ - 1e-9));
    step_rad_ = kTwoPi / n;
    k_hi = n - 1;
  } else {
    k_hi = static_cast<int>(std::ceil(window->yaw_rad / step_rad_ - 1e-9));
    k_lo = -k_hi;
  }
  if (k_hi - k_lo + 1 > kMaxHeadings) {
    return absl::InvalidArgumentError("global search: more than 36000 headings");
  }
  for (int k = k_lo; k <= k_hi; ++k) {
    const double yaw = WrapAngle(centre_yaw + k * step_rad_);
    headings_.push_back({yaw, Rotated(yaw)});
  }
  const internal::LikelihoodRaster& r = grid_.raster;
  range_ = {0, r.width - 1, 0, r.height - 1};
  if (window) {
    const double half = std::ceil(window->xy_m / grid_.resolution_m - 1e-9);
    if (half > kMaxWindowCells) {
      return absl::InvalidArgumentError("global search: window.xy_m too large for the grid");
    }
    const Eigen::Vector2i c = r.Cell(Eigen::Vector2f(static_cast<float>(window->center.x_m),
                                                     static_cast<float>(window->center.y_m)));
    const int h = static_cast<int>(half);
    // The robot stands on the grid (it reaches known_radius_m and more beyond every map point).
    range_ = {std::max(0, c.x() - h), std::min(r.width - 1, c.x() + h), std::max(0, c.y() - h),
              std::min(r.height - 1, c.y() + h)};
  }
  return absl::OkStatus();
}

std::vector<Eigen::Vector2i> Search::Rotated(double yaw_rad) const {
  const Eigen::Rotation2D<float> rotation(static_cast<float>(yaw_rad));
  const float inv_resolution = grid_.raster.inv_resolution;
  std::vector<Eigen::Vector2i> cells;
  cells.reserve(points_.size());
  // Under the translation origin + (x, y) cells, a point lands in its rotated cell + (x, y).
  for (const Eigen::Vector2f& p : points_) {
    const Eigen::Vector2f q = rotation * p * inv_resolution;
    cells.emplace_back(internal::RoundHalfUp(q.x()), internal::RoundHalfUp(q.y()));
  }
  return cells;
}

std::vector<Candidate> Search::Roots() const {
  const int top = options_.depth - 1;
  const int side = 1 << top;
  const Level& level = grid_.levels[static_cast<size_t>(top)];
  std::vector<Candidate> roots;
  for (int k = 0; k < static_cast<int>(headings_.size()); ++k) {
    const std::vector<Eigen::Vector2i>& cells = headings_[static_cast<size_t>(k)].cells;
    for (int y = range_.y_lo; y <= range_.y_hi; y += side) {
      for (int x = range_.x_lo; x <= range_.x_hi; x += side) {
        roots.push_back({Score(level, cells, x, y), k, x, y});
      }
    }
  }
  return roots;
}

// Best first: the candidates (at `level`) in order of their bounds; a leaf is offered, a square
// split into its four quarters, until the bounds fall below what the search must find.
void Search::Descend(std::vector<Candidate> candidates, int level) {
  std::sort(candidates.begin(), candidates.end(), Better);
  for (const Candidate& c : candidates) {
    if (truncated_ || static_cast<double>(c.sum) < leaves_.threshold()) return;
    if (level == 0) {
      leaves_.Offer(c);
      continue;
    }
    const int s = 1 << (level - 1);
    const Level& finer = grid_.levels[static_cast<size_t>(level - 1)];
    const std::vector<Eigen::Vector2i>& cells = headings_[static_cast<size_t>(c.heading)].cells;
    std::vector<Candidate> children;
    children.reserve(4);
    for (int dy : {0, s}) {
      for (int dx : {0, s}) {
        if (c.x + dx > range_.x_hi || c.y + dy > range_.y_hi) continue;
        children.push_back(
            {Score(finer, cells, c.x + dx, c.y + dy), c.heading, c.x + dx, c.y + dy});
      }
    }
    nodes_scored_ += static_cast<int64_t>(children.size());
    if (options_.max_nodes > 0 && nodes_scored_ >= options_.max_nodes) {
      truncated_ = true;
      return;
    }
    Descend(std::move(children), level - 1);
  }
}

void Search::BranchAndBound() {
  std::vector<Candidate> roots = Roots();
  nodes_scored_ += static_cast<int64_t>(roots.size());
  Descend(std::move(roots), options_.depth - 1);
}

void Search::Exhaustive() {
  const Level& finest = grid_.levels.front();
  for (int k = 0; k < static_cast<int>(headings_.size()); ++k) {
    const std::vector<Eigen::Vector2i>& cells = headings_[static_cast<size_t>(k)].cells;
    for (int y = range_.y_lo; y <= range_.y_hi; ++y) {
      for (int x = range_.x_lo; x <= range_.x_hi; ++x) {
        leaves_.Offer({Score(finest, cells, x, y), k, x, y});
        ++nodes_scored_;
      }
    }
  }
}

PlanarPose Search::PoseOf(const Candidate& c) const {
  const internal::LikelihoodRaster& r = grid_.raster;
  return {r.origin.x() + c.x * grid_.resolution_m, r.origin.y() + c.y * grid_.resolution_m,
          headings_[static_cast<size_t>(c.heading)].yaw_rad};
}

// The winner's basin: the contenders (poses scoring ≥ ambiguity_ratio × the winner) connected to
// it through neighbours (x, y, heading ± 1, the heading round the circle); the runner-up is the
// best contender outside it.
void Search::Basin(const Candidate& winner, GlobalMatch* match) const {
  const std::vector<Candidate> contenders = leaves_.Contenders();
  absl::flat_hash_map<std::tuple<int, int, int>, size_t> index;
  index.reserve(contenders.size());
  for (size_t i = 0; i < contenders.size(); ++i) {
    const Candidate& c = contenders[i];
    index.emplace(std::make_tuple(c.heading, c.x, c.y), i);
  }
  const int headings = static_cast<int>(headings_.size());
  std::vector<uint8_t> in_basin(contenders.size(), 0);
  std::vector<size_t> queue = {index.at(std::make_tuple(winner.heading, winner.x, winner.y))};
  in_basin[queue.front()] = 1;
  const double winner_yaw = headings_[static_cast<size_t>(winner.heading)].yaw_rad;
  while (!queue.empty()) {
    const Candidate c = contenders[queue.back()];
    queue.pop_back();
    ++match->basin_poses;
    match->basin_reach_m = std::max(
        match->basin_reach_m, std::hypot(c.x - winner.x, c.y - winner.y) * grid_.resolution_m);
    match->basin_reach_rad = std::max(
        match->basin_reach_rad,
        std::abs(WrapAngle(headings_[static_cast<size_t>(c.heading)].yaw_rad - winner_yaw)));
    for (int dk = -1; dk <= 1; ++dk) {
      int k = c.heading + dk;
      if (full_circle_) k = (k + headings) % headings;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const auto it = index.find(std::make_tuple(k, c.x + dx, c.y + dy));
          if (it == index.end() || in_basin[it->second] != 0) continue;
          in_basin[it->second] = 1;
          queue.push_back(it->second);
        }
      }
    }
  }
  const double scale = kQuantum * static_cast<double>(points_.size());
  std::optional<Candidate> runner_up;
  for (size_t i = 0; i < contenders.size(); ++i) {
    if (in_basin[i] == 0 && (!runner_up || Better(contenders[i], *runner_up))) {
      runner_up = contenders[i];
    }
  }
  if (runner_up) {
    match->runner_up = PoseOf(*runner_up);
    match->runner_up_score = static_cast<double>(runner_up->sum) / scale;
  }
}

// Olson 2009: the score-weighted second moments of (x, y, yaw) over the finest poses within
// kCovarianceSteps steps of the winner.
Eigen::Matrix3d Search::Covariance(const Candidate& winner) const {
  const Level& finest = grid_.levels.front();
  const double yaw0 = headings_[static_cast<size_t>(winner.heading)].yaw_rad;
  Eigen::Matrix3d second = Eigen::Matrix3d::Zero();
  Eigen::Vector3d first = Eigen::Vector3d::Zero();
  double total = 0.0;
  for (int dk = -kCovarianceSteps; dk <= kCovarianceSteps; ++dk) {
    const std::vector<Eigen::Vector2i> cells = Rotated(yaw0 + dk * step_rad_);
    for (int dy = -kCovarianceSteps; dy <= kCovarianceSteps; ++dy) {
      for (int dx = -kCovarianceSteps; dx <= kCovarianceSteps; ++dx) {
        const double w = static_cast<double>(Score(finest, cells, winner.x + dx, winner.y + dy));
        const Eigen::Vector3d p(dx * grid_.resolution_m, dy * grid_.resolution_m, dk * step_rad_);
        first += w * p;
        second += w * p * p.transpose();
        total += w;
      }
    }
  }
  if (total <= 0.0) return Eigen::Matrix3d::Zero();
  const Eigen::Vector3d mean = first / total;
  return second / total - mean * mean.transpose();
}

GlobalMatch Search::Answer() const {
  GlobalMatch match;
  match.nodes_scored = nodes_scored_;
  match.truncated = truncated_;
  match.angular_step_rad = step_rad_;
  match.points_used = points_.size();
  if (!leaves_.found()) return match;
  const Candidate& best = leaves_.best();
  const double scale = kQuantum * static_cast<double>(points_.size());
  match.pose = PoseOf(best);
  match.score = static_cast<double>(best.sum) / scale;
  const std::vector<Eigen::Vector2i>& cells = headings_[static_cast<size_t>(best.heading)].cells;
  size_t known = 0;
  for (const Eigen::Vector2i& c : cells) {
    const Eigen::Vector2i cell(c.x() + best.x, c.y() + best.y);
    known += grid_.raster.Inside(cell) && grid_.raster.known[grid_.raster.IndexOf(cell)] != 0;
  }
  match.known_fraction = static_cast<double>(known) / static_cast<double>(points_.size());
  match.runner_up = match.pose;
  Basin(best, &match);
  match.unique = !truncated_ && match.score >= options_.min_score &&
                 match.runner_up_score < options_.ambiguity_ratio * match.score &&
                 match.basin_reach_m <= options_.basin_reach_m &&
                 match.basin_reach_rad <= options_.basin_reach_rad;
  match.covariance = Covariance(best);
  return match;
}

// What every entry point checks: options, points, the grid and its agreement with the options.
absl::Status CheckInputs(const GlobalGrid& grid, const std::vector<Eigen::Vector2f>& points,
                         const GlobalSearchOptions& options) {
  if (absl::Status s = ValidateGlobalSearchOptions(options); !s.ok()) return s;
  if (points.empty()) return absl::InvalidArgumentError("global search: no points");
  for (const Eigen::Vector2f& p : points) {
    if (!p.allFinite()) return absl::InvalidArgumentError("global search: a point is not finite");
  }
  if (grid.empty()) return absl::FailedPreconditionError("global search: the map grid is empty");
  const GlobalGrid::Impl& impl = grid.impl();
  if (std::abs(impl.resolution_m - options.resolution_m) > 1e-9 * options.resolution_m) {
    return absl::InvalidArgumentError(absl::StrCat("global search: resolution_m ",
                                                   options.resolution_m,
                                                   " differs from the grid's ", impl.resolution_m));
  }
  if (options.depth > static_cast<int>(impl.levels.size())) {
    return absl::InvalidArgumentError(absl::StrCat("global search: depth ", options.depth,
                                                   " exceeds the grid's ", impl.levels.size()));
  }
  return absl::OkStatus();
}

// The set-up both searches share; the search itself is `run`.
template <typename Run>
absl::StatusOr<GlobalMatch> RunSearch(const GlobalGrid& grid,
                                      const std::vector<Eigen::Vector2f>& points,
                                      const GlobalSearchOptions& options,
                                      const std::optional<GlobalSearchWindow>& window, Run&& run) {
  if (absl::Status s = CheckInputs(grid, points, options); !s.ok()) return s;
  Search search(grid.impl(), Thin(points, options), options);
  if (absl::Status s = search.Place(window); !s.ok()) return s;
  if (!search.empty()) run(search);
  return search.Answer();
}

// The finest level's likelihood at a continuous cell position, bilinearly interpolated.
double Interpolated(const Level& finest, const Eigen::Vector2d& u) {
  const double fx = std::floor(u.x());
  const double fy = std::floor(u.y());
  const int x = static_cast<int>(fx);
  const int y = static_cast<int>(fy);
  const double ax = u.x() - fx;
  const double ay = u.y() - fy;
  return (1 - ay) * ((1 - ax) * finest.At(x, y) + ax * finest.At(x + 1, y)) +
         ay * ((1 - ax) * finest.At(x, y + 1) + ax * finest.At(x + 1, y + 1));
}

double InterpolatedScore(const GlobalGrid::Impl& grid, const std::vector<Eigen::Vector2f>& points,
                         const PlanarPose& pose) {
  const Eigen::Rotation2D<double> r(pose.yaw_rad);
  const Eigen::Vector2d t(pose.x_m, pose.y_m);
  const Eigen::Vector2d origin = grid.raster.origin.cast<double>();
  double sum = 0.0;
  for (const Eigen::Vector2f& p : points) {
    sum +=
        Interpolated(grid.levels.front(), (r * p.cast<double>() + t - origin) / grid.resolution_m);
  }
  return sum / (kQuantum * static_cast<double>(points.size()));
}

}  // namespace

absl::StatusOr<PlanarPose> RefineGlobalPose(const GlobalGrid& grid,
                                            const std::vector<Eigen::Vector2f>& points,
                                            const GlobalSearchOptions& options,
                                            const PlanarPose& start, double angular_step_rad,
                                            double* score) {
  if (absl::Status s = CheckInputs(grid, points, options); !s.ok()) return s;
  if (!std::isfinite(angular_step_rad) || angular_step_rad < 0.0) {
    return absl::InvalidArgumentError("global search: angular_step_rad must be finite and >= 0");
  }
  constexpr int kHalvings = 4;  // steps 1/2 .. 1/16 of a cell and a heading step
  const std::vector<Eigen::Vector2f> thinned = Thin(points, options);
  PlanarPose best = start;
  double best_score = InterpolatedScore(grid.impl(), thinned, best);
  double step_m = options.resolution_m / 2;
  double step_rad = angular_step_rad / 2;
  for (int level = 0; level < kHalvings; ++level, step_m /= 2, step_rad /= 2) {
    for (bool moved = true; moved;) {
      moved = false;
      for (const Eigen::Vector3d& d :
           {Eigen::Vector3d(step_m, 0, 0), Eigen::Vector3d(-step_m, 0, 0),
            Eigen::Vector3d(0, step_m, 0), Eigen::Vector3d(0, -step_m, 0),
            Eigen::Vector3d(0, 0, step_rad), Eigen::Vector3d(0, 0, -step_rad)}) {
        const PlanarPose next{best.x_m + d.x(), best.y_m + d.y(), best.yaw_rad + d.z()};
        if (std::abs(next.x_m - start.x_m) > options.resolution_m ||
            std::abs(next.y_m - start.y_m) > options.resolution_m ||
            std::abs(next.yaw_rad - start.yaw_rad) > angular_step_rad) {
          continue;
        }
        const double s = InterpolatedScore(grid.impl(), thinned, next);
        if (s > best_score) {
          best = next;
          best_score = s;
          moved = true;
        }
      }
    }
  }
  best.yaw_rad = WrapAngle(best.yaw_rad);
  if (score != nullptr) *score = best_score;
  return best;
}

absl::StatusOr<GlobalMatch> GlobalSearch(const GlobalGrid& grid,
                                         const std::vector<Eigen::Vector2f>& points,
                                         const GlobalSearchOptions& options,
                                         const std::optional<GlobalSearchWindow>& window) {
  return RunSearch(grid, points, options, window, [](Search& s) { s.BranchAndBound(); });
}

absl::StatusOr<GlobalMatch> BruteForceGlobalSearch(
    const GlobalGrid& grid, const std::vector<Eigen::Vector2f>& points,
    const GlobalSearchOptions& options, const std::optional<GlobalSearchWindow>& window) {
  return RunSearch(grid, points, options, window, [](Search& s) { s.Exhaustive(); });
}

}  // namespace hybridmap::mapping
