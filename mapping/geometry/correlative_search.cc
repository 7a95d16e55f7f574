#include "mapping/geometry/correlative_search.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "mapping/geometry/likelihood_raster.h"

namespace hybridmap::mapping {
namespace {

// Guard against a window or a reach that would make the search explode.
constexpr int kMaxYawSteps = 2000;
constexpr double kMinYawStepRad = 0.002;
constexpr double kMaxYawStepRad = 0.02;

// Sliding maximum over `k` consecutive entries starting at each index (van Herk / Gil–Werman
// would be O(n); k is ≤ 8 here, so the direct form is as fast and obviously right).
void SlidingMax(const float* in, int n, int stride, int k, float* out) {
  for (int i = 0; i < n; ++i) {
    float m = CorrelativeGrid::kUnknown;
    for (int j = i; j < std::min(n, i + k); ++j) m = std::max(m, in[j * stride]);
    out[i * stride] = m;
  }
}

// Coarse level at the fine grid's size: coarse(x, y) = max of fine over [x, x+f) × [y, y+f).
// A scan point that lands at p under the coarse pose lands in that square under each of the
// f × f fine translations the coarse pose stands for.
std::vector<float> CoarseLevel(const std::vector<float>& fine, int width, int height, int factor) {
  const size_t size = fine.size();
  std::vector<float> rows(size);
  for (int y = 0; y < height; ++y) {
    const size_t row = static_cast<size_t>(y) * static_cast<size_t>(width);
    SlidingMax(&fine[row], width, 1, factor, &rows[row]);
  }
  std::vector<float> coarse(size, 0.0f);
  for (int x = 0; x < width; ++x) SlidingMax(&rows[x], height, width, factor, &coarse[x]);
  return coarse;
}

struct Candidate {
  double bound = 0.0;  // coarse score × the smallest cost factor in its block
  int yaw_index = 0;
  int ix = 0;  // coarse translation index (fine steps: ix·factor .. ix·factor + factor − 1)
  int iy = 0;
};

}  // namespace

absl::Status ValidateCorrelativeSearchOptions(const CorrelativeSearchOptions& o) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(o.window_xy_m)) {
    return absl::InvalidArgumentError("correlative search: window_xy_m must be > 0");
  }
  if (!std::isfinite(o.window_yaw_rad) || o.window_yaw_rad < 0.0 || o.window_yaw_rad > M_PI) {
    return absl::InvalidArgumentError("correlative search: window_yaw_rad must be in [0, pi]");
  }
  if (!positive(o.resolution_m)) {
    return absl::InvalidArgumentError("correlative search: resolution_m must be > 0");
  }
  if (o.coarse_factor < 1 || o.coarse_factor > 16) {
    return absl::InvalidArgumentError("correlative search: coarse_factor must be in [1, 16]");
  }
  if (!positive(o.sigma_m)) {
    return absl::InvalidArgumentError("correlative search: sigma_m must be > 0");
  }
  if (!std::isfinite(o.known_radius_m) || o.known_radius_m < 0.0 ||
      !(o.min_known_fraction > 0.0 && o.min_known_fraction <= 1.0)) {
    return absl::InvalidArgumentError(
        "correlative search: known_radius_m must be >= 0 and min_known_fraction in (0, 1]");
  }
  if (o.candidates < 1) {
    return absl::InvalidArgumentError("correlative search: candidates must be >= 1");
  }
  if (!std::isfinite(o.translation_cost_per_m) || o.translation_cost_per_m < 0.0 ||
      !std::isfinite(o.rotation_cost_per_rad) || o.rotation_cost_per_rad < 0.0) {
    return absl::InvalidArgumentError("correlative search: costs must be finite and >= 0");
  }
  if (o.window_xy_m / o.resolution_m > 2000.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "correlative search: window_xy_m / resolution_m = ", o.window_xy_m / o.resolution_m,
        " steps, at most 2000"));
  }
  return absl::OkStatus();
}

CorrelativeGrid::CorrelativeGrid(const std::vector<Eigen::Vector2f>& structure,
                                 const std::vector<Eigen::Vector2f>& seen,
                                 const CorrelativeSearchOptions& options) {
  internal::LikelihoodRaster raster = internal::BuildLikelihoodRaster(
      structure, seen, options.resolution_m, options.sigma_m, options.known_radius_m);
  if (raster.width == 0) return;  // empty(): the caller reports it
  origin_ = raster.origin;
  inv_resolution_ = raster.inv_resolution;
  width_ = raster.width;
  height_ = raster.height;
  known_ = std::move(raster.known);
  fine_.resize(known_.size());
  for (size_t i = 0; i < fine_.size(); ++i) {
    fine_[i] = known_[i] != 0 ? raster.likelihood[i] : kUnknown;
  }
  coarse_ = CoarseLevel(fine_, width_, height_, options.coarse_factor);
}

Eigen::Vector2i CorrelativeGrid::Cell(const Eigen::Vector2f& p) const {
  return {internal::RoundHalfUp((p.x() - origin_.x()) * inv_resolution_),
          internal::RoundHalfUp((p.y() - origin_.y()) * inv_resolution_)};
}

float CorrelativeGrid::Fine(const Eigen::Vector2f& p) const { return FineAt(Cell(p)); }

float CorrelativeGrid::Coarse(const Eigen::Vector2f& p) const { return CoarseAt(Cell(p)); }

bool CorrelativeGrid::Known(const Eigen::Vector2f& p) const {
  const Eigen::Vector2i cell = Cell(p);
  return Inside(cell) && known_[IndexOf(cell)] != 0;
}

namespace {

// CorrelativeSearch's checks of its inputs beyond the options.
absl::Status CheckSearchInputs(const CorrelativeGrid& grid,
                               const std::vector<Eigen::Vector2f>& scan,
                               const CorrelativeSearchOptions& options) {
  if (scan.empty()) return absl::InvalidArgumentError("correlative search: empty scan");
  if (grid.empty()) {
    return absl::FailedPreconditionError("correlative search: the map grid is empty");
  }
  if (std::abs(grid.resolution_m() - options.resolution_m) > 1e-6 * options.resolution_m) {
    return absl::InvalidArgumentError(absl::StrCat(
        "correlative search: resolution_m ", options.resolution_m, " differs from the grid's ",
        grid.resolution_m(), " (translations step whole cells)"));
  }
  return absl::OkStatus();
}

// A refined pose: its objective (score × cost), its score and its correction.
struct Refined {
  double objective, score, dx, dy, yaw;
};

// The window of one search around the guess, its steps, and how a pose in it scores.
class SearchWindow {
 public:
  SearchWindow(const CorrelativeGrid& grid, const CorrelativeSearchOptions& options)
      : grid_(grid), options_(options) {}

  // Places the window for `scan` about `pivot`: its points relative to the pivot, and their
  // reach: the yaw step moves the farthest point by about one cell (Olson). INVALID_ARGUMENT
  // when the yaw window needs more than kMaxYawSteps steps.
  absl::Status Place(const std::vector<Eigen::Vector2f>& scan, const Eigen::Vector2f& pivot) {
    pivot_ = pivot;
    local_.reserve(scan.size());
    float reach = 0.0f;
    for (const Eigen::Vector2f& p : scan) {
      local_.push_back(p - pivot);
      reach = std::max(reach, local_.back().norm());
    }
    yaw_step_ = std::clamp(options_.resolution_m / std::max(kMinReachM, static_cast<double>(reach)),
                           kMinYawStepRad, kMaxYawStepRad);
    yaw_half_ = static_cast<int>(std::ceil(options_.window_yaw_rad / yaw_step_));
    if (2 * yaw_half_ + 1 > kMaxYawSteps) {
      return absl::InvalidArgumentError("correlative search: yaw window too wide for the reach");
    }
    f_ = options_.coarse_factor;
    res_ = options_.resolution_m;
    fine_half_ = static_cast<int>(std::ceil(options_.window_xy_m / res_));
    // Coarse translation blocks cover fine steps [-fine_half, fine_half].
    coarse_count_ = (2 * fine_half_ + 1 + f_ - 1) / f_;
    n_ = static_cast<double>(local_.size());
    min_denominator_ = options_.min_known_fraction * n_;
    return absl::OkStatus();
  }

  // Every yaw step at every coarse translation block, scored by its bound, the best
  // options.candidates first; `rotated` receives the scan's cells per yaw step.
  std::vector<Candidate> CoarseCandidates(std::vector<std::vector<Eigen::Vector2i>>* rotated,
                                          int* poses_scored) const {
    rotated->assign(static_cast<size_t>(2 * yaw_half_ + 1), {});
    std::vector<Candidate> candidates;
    candidates.reserve(static_cast<size_t>(2 * yaw_half_ + 1) * coarse_count_ * coarse_count_);
    for (int k = -yaw_half_; k <= yaw_half_; ++k) {
      const double yaw = k * yaw_step_;
      const Eigen::Rotation2D<float> r(static_cast<float>(yaw));
      std::vector<Eigen::Vector2i>& pts = (*rotated)[static_cast<size_t>(k + yaw_half_)];
      pts.reserve(local_.size());
      for (const Eigen::Vector2f& p : local_) pts.push_back(grid_.Cell(r * p + pivot_));
      for (int iy = 0; iy < coarse_count_; ++iy) {
        for (int ix = 0; ix < coarse_count_; ++ix) {
          const Eigen::Vector2i t(-fine_half_ + ix * f_, -fine_half_ + iy * f_);
          ++*poses_scored;
          candidates.push_back({Score(pts, t, true, nullptr) * Cost(BlockMinDistance(ix, iy), yaw),
                                k + yaw_half_, ix, iy});
        }
      }
    }
    const size_t keep = std::min(candidates.size(), static_cast<size_t>(options_.candidates));
    std::partial_sort(candidates.begin(), candidates.begin() + static_cast<ptrdiff_t>(keep),
                      candidates.end(),
                      [](const Candidate& a, const Candidate& b) { return a.bound > b.bound; });
    candidates.resize(keep);
    return candidates;
  }

  // The coarse poses `candidates` at the fine resolution (each stands for f × f fine
  // translations): every refined pose, for the runner-up; the winner into `result`.
  std::vector<Refined> Refine(const std::vector<Candidate>& candidates,
                              const std::vector<std::vector<Eigen::Vector2i>>& rotated,
                              CorrelativeResult* result) const {
    std::vector<Refined> refined;
    refined.reserve(candidates.size() * static_cast<size_t>(f_ * f_));
    double best = -1.0;
    for (const Candidate& c : candidates) {
      const std::vector<Eigen::Vector2i>& pts = rotated[static_cast<size_t>(c.yaw_index)];
      const double yaw = (c.yaw_index - yaw_half_) * yaw_step_;
      for (int sy = 0; sy < f_; ++sy) {
        const int fy = -fine_half_ + c.iy * f_ + sy;
        if (fy > fine_half_) break;
        for (int sx = 0; sx < f_; ++sx) {
          const int fx = -fine_half_ + c.ix * f_ + sx;
          if (fx > fine_half_) break;
          double known_fraction = 0.0;
          const double score = Score(pts, Eigen::Vector2i(fx, fy), false, &known_fraction);
          ++result->poses_scored;
          const double objective = score * Cost(std::hypot(fx, fy) * res_, yaw);
          refined.push_back({objective, score, fx * res_, fy * res_, yaw});
          if (objective > best) {
            best = objective;
            result->dx_m = fx * res_;
            result->dy_m = fy * res_;
            result->dyaw_rad = yaw;
            result->score = score;
            result->known_fraction = known_fraction;
          }
        }
      }
    }
    return refined;
  }

  // The score of `scan` (map frame) as placed by the guess.
  double GuessScore(const std::vector<Eigen::Vector2f>& scan) const {
    std::vector<Eigen::Vector2i> guess_cells;
    guess_cells.reserve(scan.size());
    for (const Eigen::Vector2f& p : scan) guess_cells.push_back(grid_.Cell(p));
    return Score(guess_cells, Eigen::Vector2i::Zero(), false, nullptr);
  }

 private:
  // A yaw step moves the farthest point by about a cell; its reach counts as at least this.
  static constexpr double kMinReachM = 1e-3;

  double Cost(double t_m, double yaw_rad) const {
    return std::exp(-(options_.translation_cost_per_m * t_m +
                      options_.rotation_cost_per_rad * std::abs(yaw_rad)));
  }
  // Smallest distance from the guess of any translation in a coarse block (for the bound).
  double BlockMinDistance(int ix, int iy) const {
    auto axis = [&](int i) {
      const int lo = -fine_half_ + i * f_;
      const int hi = std::min(fine_half_, lo + f_ - 1);
      if (lo <= 0 && hi >= 0) return 0.0;
      return std::min(std::abs(lo), std::abs(hi)) * res_;
    };
    return std::hypot(axis(ix), axis(iy));
  }
  // Mean likelihood over the points in known space (denominator at least min_denominator_).
  // Translations are whole cells: each point's cell is rounded once per yaw, a translation
  // adds the integer offset `t`.
  double Score(const std::vector<Eigen::Vector2i>& cells, const Eigen::Vector2i& t, bool coarse,
               double* known_fraction) const {
    double sum = 0.0;
    int known = 0;
    for (const Eigen::Vector2i& c : cells) {
      const float v = coarse ? grid_.CoarseAt(c + t) : grid_.FineAt(c + t);
      if (v >= 0.0f) {
        sum += v;
        ++known;
      }
    }
    if (known_fraction != nullptr) *known_fraction = known / n_;
    return sum / std::max(static_cast<double>(known), min_denominator_);
  }

  const CorrelativeGrid& grid_;
  const CorrelativeSearchOptions& options_;
  Eigen::Vector2f pivot_ = Eigen::Vector2f::Zero();
  std::vector<Eigen::Vector2f> local_;  // the scan's points relative to the pivot
  double yaw_step_ = 0.0;
  int yaw_half_ = 0;      // yaw steps on either side of the guess
  int f_ = 1;             // options.coarse_factor
  double res_ = 0.0;      // options.resolution_m
  int fine_half_ = 0;     // fine translation steps on either side of the guess, per axis
  int coarse_count_ = 0;  // coarse translation blocks per axis
  double n_ = 0.0;        // the scan's points
  double min_denominator_ = 0.0;
};

// The runner-up into `result`: the best refined pose in another basin (farther from the
// winner than options.distinct_m or options.distinct_rad).
void PickRunnerUp(const std::vector<Refined>& refined, const CorrelativeSearchOptions& options,
                  CorrelativeResult* result) {
  double runner_up = -1.0;
  for (const Refined& r : refined) {
    const bool distinct =
        std::hypot(r.dx - result->dx_m, r.dy - result->dy_m) > options.distinct_m ||
        std::abs(r.yaw - result->dyaw_rad) > options.distinct_rad;
    if (distinct && r.objective > runner_up) {
      runner_up = r.objective;
      result->runner_up_score = r.score;
      result->runner_up_dx_m = r.dx;
      result->runner_up_dy_m = r.dy;
      result->runner_up_dyaw_rad = r.yaw;
    }
  }
}

}  // namespace

absl::StatusOr<CorrelativeResult> CorrelativeSearch(const CorrelativeGrid& grid,
                                                    const std::vector<Eigen::Vector2f>& scan,
                                                    const Eigen::Vector2f& pivot,
                                                    const CorrelativeSearchOptions& options) {
  if (absl::Status s = ValidateCorrelativeSearchOptions(options); !s.ok()) return s;
  if (absl::Status s = CheckSearchInputs(grid, scan, options); !s.ok()) return s;
  SearchWindow window(grid, options);
  if (absl::Status s = window.Place(scan, pivot); !s.ok()) return s;
  CorrelativeResult result;
  std::vector<std::vector<Eigen::Vector2i>> rotated;
  const std::vector<Candidate> candidates = window.CoarseCandidates(&rotated, &result.poses_scored);
  const std::vector<Refined> refined = window.Refine(candidates, rotated, &result);
  PickRunnerUp(refined, options, &result);
  result.guess_score = window.GuessScore(scan);
  return result;
}

}  // namespace hybridmap::mapping
