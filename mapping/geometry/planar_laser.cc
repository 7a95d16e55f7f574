#include "mapping/geometry/planar_laser.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <unordered_map>

#include "Eigen/Eigenvalues"
#include "core/pose.h"
#include "mapping/geometry/point_index.h"

namespace hybridmap::mapping {
namespace {

using core::WrapAngle;

Eigen::Matrix2d Rotation(double yaw) { return Eigen::Rotation2Dd(yaw).toRotationMatrix(); }

// A map line for a target return: a point on it and its unit normal (zero when the
// neighbourhood is no line).
struct Line {
  bool computed = false;
  Eigen::Vector2d point = Eigen::Vector2d::Zero();
  Eigen::Vector2d normal = Eigen::Vector2d::Zero();
};

}  // namespace

// The map's returns, each kept as measured: a return is added only where the map has none within
// min_spacing_m, so a surface is densified up to that spacing by the first scans that see it and
// is not moved by later ones (a map rebuilt from every scan follows the poses it is built from,
// with their errors). A hash grid of min_spacing_m cells finds the neighbours for that test; a
// kd-tree over the confirmed returns around the scan serves the matching.
struct PlanarLaserMap::Impl {
  std::vector<Eigen::Vector3f> points;  // z = 0
  // Per point: the unit direction from it towards the robot that saw it. A wall's two faces are
  // a wall's thickness apart; a return pairs only with a line seen from its own side, or a
  // robot on the far side of a partition would be pulled onto its near face (lab route 1 joining
  // route 0's map: 19 cm, the east lab's wall).
  std::vector<Eigen::Vector2f> views;
  std::unordered_map<uint64_t, std::vector<uint32_t>> grid;
  PointIndex index;
  std::vector<Eigen::Vector3f> target;        // the confirmed points near target_centre, in `index`
  std::vector<Eigen::Vector2f> target_views;  // views[] of target[]
  Eigen::Vector2f target_centre = Eigen::Vector2f::Zero();
  bool index_stale = true;  // points changed since `index` was built
  bool target_with_provisional = false;
  // The first scan's and keyframes' returns, in the map at once (the next scan needs a target)
  // but only provisionally: each must be confirmed like a candidate or it is taken out again.
  struct Provisional {
    int scans = 1;
    int64_t last_scan = 1;
  };
  std::unordered_map<uint32_t, Provisional> provisional;  // by index into `points`
  std::vector<Line> lines;              // per indexed point, computed on first use
  std::vector<size_t> line_neighbours;  // LineOf's scratch
  std::vector<float> line_distances;
  // The target is rebuilt when the guess moved this share of match_radius_m, and takes the
  // points within this margin × match_radius_m.
  static constexpr float kTargetMoveShare = 0.1f;
  static constexpr float kTargetReachMargin = 1.1f;
  static constexpr size_t kMinLinePoints = 3;  // neighbours a line is fitted to, at least
  static constexpr double kHuberSigmas = 2.0;  // the residuals' Huber threshold, in σ

  // Returns not yet in the map: each waits until returns of confirm_scans different scans fell
  // within its confirmation radius (a wall), and is dropped when that does not happen within
  // candidate_lifetime_scans (a person walking by). Bucketed by kCandidateCellM.
  struct Candidate {
    Eigen::Vector2d position;
    double radius_sq = 0.0;
    int scans = 1;
    int64_t last_scan = 0;
  };
  static constexpr double kCandidateCellM = 0.1;
  std::unordered_map<uint64_t, std::vector<Candidate>> candidates;
  int64_t scans_inserted = 0;
  // The poses of the last inserted scans, newest last, for IsKeyframe.
  static constexpr size_t kRecentScans = 16;
  std::deque<Pose2> recent_poses;

  // True when none of the recently inserted scans lies within the keyframe spacing of `pose`.
  bool IsKeyframe(const Pose2& pose, const PlanarLaserOptions& options) const {
    return std::none_of(recent_poses.begin(), recent_poses.end(), [&](const Pose2& q) {
      return (q.head<2>() - pose.head<2>()).norm() < options.keyframe_spacing_m &&
             std::abs(WrapAngle(q.z() - pose.z())) < options.keyframe_spacing_rad;
    });
  }
  void RememberPose(const Pose2& pose) {
    recent_poses.push_back(pose);
    if (recent_poses.size() > kRecentScans) recent_poses.pop_front();
  }

  // The candidate within its radius of p, or null; `cell` gets p's candidate cell.
  Candidate* FindCandidate(const Eigen::Vector2d& p, double max_radius, uint64_t* cell) {
    const auto ix = static_cast<int64_t>(std::floor(p.x() / kCandidateCellM));
    const auto iy = static_cast<int64_t>(std::floor(p.y() / kCandidateCellM));
    *cell = Key(ix, iy);
    const auto reach = static_cast<int64_t>(std::ceil(max_radius / kCandidateCellM));
    Candidate* best = nullptr;
    double best_sq = 0.0;
    for (int64_t dx = -reach; dx <= reach; ++dx) {
      for (int64_t dy = -reach; dy <= reach; ++dy) {
        const auto it = candidates.find(Key(ix + dx, iy + dy));
        if (it == candidates.end()) continue;
        for (Candidate& c : it->second) {
          const double d_sq = (c.position - p).squaredNorm();
          if (d_sq < c.radius_sq && (best == nullptr || d_sq < best_sq)) {
            best = &c;
            best_sq = d_sq;
          }
        }
      }
    }
    return best;
  }
  void ExpireCandidates(int64_t lifetime) {
    for (auto it = candidates.begin(); it != candidates.end();) {
      std::vector<Candidate>& list = it->second;
      list.erase(std::remove_if(
                     list.begin(), list.end(),
                     [&](const Candidate& c) { return scans_inserted - c.last_scan > lifetime; }),
                 list.end());
      it = list.empty() ? candidates.erase(it) : std::next(it);
    }
  }
  // `viewpoint`: where the robot that saw p stood.
  void AddPoint(const Eigen::Vector2d& p, const Eigen::Vector2d& viewpoint, uint64_t cell) {
    grid[cell].push_back(static_cast<uint32_t>(points.size()));
    points.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.0f);
    views.push_back(ViewFrom(p, viewpoint));
    index_stale = true;
  }
  // Takes the provisional points that were not confirmed in time out of the map.
  void ExpireProvisional(int64_t lifetime, double spacing) {
    if (provisional.empty()) return;
    std::vector<char> drop(points.size(), 0);
    size_t dropped = 0;
    for (auto it = provisional.begin(); it != provisional.end();) {
      if (scans_inserted - it->second.last_scan > lifetime) {
        drop[it->first] = 1;
        ++dropped;
        it = provisional.erase(it);
      } else {
        ++it;
      }
    }
    if (dropped == 0) return;
    std::vector<Eigen::Vector3f> kept;
    std::vector<Eigen::Vector2f> kept_views;
    kept.reserve(points.size() - dropped);
    kept_views.reserve(points.size() - dropped);
    std::unordered_map<uint32_t, Provisional> renumbered;
    for (size_t i = 0; i < points.size(); ++i) {
      if (drop[i]) continue;
      if (auto it = provisional.find(static_cast<uint32_t>(i)); it != provisional.end()) {
        renumbered[static_cast<uint32_t>(kept.size())] = it->second;
      }
      kept.push_back(points[i]);
      kept_views.push_back(views[i]);
    }
    points = std::move(kept);
    views = std::move(kept_views);
    provisional = std::move(renumbered);
    grid.clear();
    for (size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3f& q = points[i];
      grid[Key(static_cast<int64_t>(std::floor(q.x() / spacing)),
               static_cast<int64_t>(std::floor(q.y() / spacing)))]
          .push_back(static_cast<uint32_t>(i));
    }
    index_stale = true;
  }

  // Match's target: the confirmed points within `reach` of `centre`, so a scan's cost is
  // bounded by what lies around it, not by the size of the map. Rebuilt after inserts (nearly
  // every scan) and when the guess moved a tenth of the radius.
  // `with_provisional`: the provisional returns (not confirmed yet) take part too.
  void SelectTarget(const Eigen::Vector2f& centre, float reach, bool with_provisional) {
    if (!(index_stale || with_provisional != target_with_provisional ||
          (centre - target_centre).norm() > kTargetMoveShare * reach)) {
      return;
    }
    index_stale = false;
    target_centre = centre;
    target_with_provisional = with_provisional;
    target.clear();
    target_views.clear();
    const float reach_sq = (kTargetReachMargin * reach) * (kTargetReachMargin * reach);
    for (size_t i = 0; i < points.size(); ++i) {
      if ((points[i].head<2>() - centre).squaredNorm() <= reach_sq &&
          (with_provisional || provisional.count(static_cast<uint32_t>(i)) == 0)) {
        target.push_back(points[i]);
        target_views.push_back(views[i]);
      }
    }
    index.Build(target);
    lines.assign(target.size(), Line());
  }
  // The map line of target point `m` (computed on first use), through its neighbours seen from
  // its side (their views within 90° of its own), its normal towards that side; the normal is
  // zero when the neighbourhood is no line.
  const Line& LineOf(size_t m, const PlanarLaserOptions& options) {
    Line& line = lines[m];
    if (line.computed) return line;
    line.computed = true;
    const float normal_sq = static_cast<float>(options.normal_radius_m * options.normal_radius_m);
    const size_t found = index.Knn(target[m], static_cast<size_t>(options.normal_neighbours),
                                   &line_neighbours, &line_distances);
    while (!line_neighbours.empty() && line_distances.back() > normal_sq) {
      line_neighbours.pop_back();
      line_distances.pop_back();
    }
    const Eigen::Vector2f view = target_views[m];
    line_neighbours.erase(
        std::remove_if(line_neighbours.begin(), line_neighbours.end(),
                       [&](size_t k) { return target_views[k].dot(view) <= 0.0f; }),
        line_neighbours.end());
    if (found < kMinLinePoints || line_neighbours.size() < kMinLinePoints) return line;
    // The line through the neighbours' mean: single returns carry the sensor's noise, their mean
    // over the neighbourhood much less.
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    for (size_t k : line_neighbours) mean += target[k].head<2>().cast<double>();
    mean /= static_cast<double>(line_neighbours.size());
    Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
    for (size_t k : line_neighbours) {
      const Eigen::Vector2d d = target[k].head<2>().cast<double>() - mean;
      cov += d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(cov);
    const Eigen::Vector2d lambda = solver.eigenvalues();  // ascending
    if (lambda(1) <= 0.0 || lambda(0) > options.max_line_ratio * lambda(1)) return line;
    line.point = mean;
    line.normal = solver.eigenvectors().col(0);
    if (line.normal.dot(view.cast<double>()) < 0.0) line.normal = -line.normal;
    return line;
  }
  // One Gauss-Newton step's point-to-line system of `returns` placed at `pose`, each paired with
  // its nearest target point within `pair_reach_m` when that point has a line: H and g (Huber
  // weights, σ = point_sigma_m) added to `h`, `g`; returns the pairs.
  int PointToLineSystem(const std::vector<Eigen::Vector2d>& returns, const Pose2& pose,
                        double pair_reach_m, const PlanarLaserOptions& options, Eigen::Matrix3d* h,
                        Eigen::Vector3d* g) {
    const double sigma_sq = options.point_sigma_m * options.point_sigma_m;
    const double huber = kHuberSigmas * options.point_sigma_m;
    const float max_sq = static_cast<float>(pair_reach_m * pair_reach_m);
    const Eigen::Matrix2d r = Rotation(pose.z());
    size_t m = 0;
    float distance_sq = 0.0f;
    int pairs = 0;
    for (const Eigen::Vector2d& q : returns) {
      const Eigen::Vector2d rq = r * q;
      const Eigen::Vector2d p = rq + pose.head<2>();
      const Eigen::Vector3f pf(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.0f);
      if (!index.Nearest(pf, max_sq, &m, &distance_sq)) continue;
      const Line& line = LineOf(m, options);
      if (line.normal.squaredNorm() < 0.5 || !SeenFromItsSide(line, p, pose)) continue;
      const double residual = line.normal.dot(p - line.point);
      const double w = std::abs(residual) <= huber ? 1.0 : huber / std::abs(residual);
      Eigen::Vector3d j;
      j << line.normal.x(), line.normal.y(), line.normal.dot(Eigen::Vector2d(-rq.y(), rq.x()));
      *h += (w / sigma_sq) * j * j.transpose();
      *g += (w * residual / sigma_sq) * j;
      ++pairs;
    }
    return pairs;
  }
  // Fitness over every return placed at `pose`: the share within fine_correspondence_m of the
  // map, and the RMSE of the point-to-line residuals of those paired with a line.
  void Fitness(const std::vector<Eigen::Vector2d>& returns, const Pose2& pose,
               const PlanarLaserOptions& options, double* inlier_ratio, double* rmse_m) {
    const float inlier_sq =
        static_cast<float>(options.fine_correspondence_m * options.fine_correspondence_m);
    const Eigen::Matrix2d r = Rotation(pose.z());
    size_t m = 0;
    float distance_sq = 0.0f;
    size_t inliers = 0, on_lines = 0;
    double sum_sq = 0.0;
    for (const Eigen::Vector2d& q : returns) {
      const Eigen::Vector2d p = r * q + pose.head<2>();
      const Eigen::Vector3f pf(static_cast<float>(p.x()), static_cast<float>(p.y()), 0.0f);
      if (!index.Nearest(pf, inlier_sq, &m, &distance_sq)) continue;
      const Line& line = LineOf(m, options);
      const bool on_line = line.normal.squaredNorm() >= 0.5;
      if (on_line && !SeenFromItsSide(line, p, pose)) continue;  // a wall's far face
      ++inliers;
      if (!on_line) continue;
      const double e = line.normal.dot(p - line.point);
      sum_sq += e * e;
      ++on_lines;
    }
    *inlier_ratio = static_cast<double>(inliers) / static_cast<double>(returns.size());
    *rmse_m = on_lines == 0 ? 0.0 : std::sqrt(sum_sq / static_cast<double>(on_lines));
  }

  // The unit direction from p towards `viewpoint`.
  static Eigen::Vector2f ViewFrom(const Eigen::Vector2d& p, const Eigen::Vector2d& viewpoint) {
    const Eigen::Vector2d d = viewpoint - p;
    const double norm = d.norm();
    return norm > 0.0 ? Eigen::Vector2f((d / norm).cast<float>()) : Eigen::Vector2f::Zero();
  }
  // True when the robot at `pose` sees the line, at its return p, from the side the line's
  // normal faces (the robot's base stands for the laser: they are centimetres apart).
  static bool SeenFromItsSide(const Line& line, const Eigen::Vector2d& p, const Pose2& pose) {
    return line.normal.dot(pose.head<2>() - p) > 0.0;
  }

  static uint64_t Key(int64_t ix, int64_t iy) {
    return static_cast<uint64_t>(ix + (int64_t{1} << 31)) << 32 |
           (static_cast<uint64_t>(iy + (int64_t{1} << 31)) & 0xFFFFFFFFu);
  }
  // True when some point lies within `spacing` of p; `cell` gets p's grid cell.
  bool Occupied(const Eigen::Vector2d& p, double spacing, uint64_t* cell) const {
    const auto ix = static_cast<int64_t>(std::floor(p.x() / spacing));
    const auto iy = static_cast<int64_t>(std::floor(p.y() / spacing));
    *cell = Key(ix, iy);
    const double spacing_sq = spacing * spacing;
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const auto it = grid.find(Key(ix + dx, iy + dy));
        if (it == grid.end()) continue;
        for (uint32_t i : it->second) {
          if ((points[i].head<2>().cast<double>() - p).squaredNorm() < spacing_sq) return true;
        }
      }
    }
    return false;
  }
};

PlanarLaserMap::PlanarLaserMap(const PlanarLaserOptions& options)
    : options_(options), impl_(std::make_unique<Impl>()) {}
PlanarLaserMap::~PlanarLaserMap() = default;

bool PlanarLaserMap::empty() const { return impl_->points.empty(); }
size_t PlanarLaserMap::points() const { return impl_->points.size(); }
size_t PlanarLaserMap::confirmed_points() const {
  return impl_->points.size() - impl_->provisional.size();
}

std::vector<Eigen::Vector2d> PlanarLaserMap::PlanarReturns(
    const std::vector<Eigen::Vector3d>& base_points, const Eigen::Vector2d& sensor_xy) const {
  std::vector<double> heights;
  heights.reserve(base_points.size());
  for (const Eigen::Vector3d& p : base_points) {
    if (p.allFinite()) heights.push_back(p.z());
  }
  std::vector<Eigen::Vector2d> out;
  if (heights.empty()) return out;
  std::nth_element(heights.begin(), heights.begin() + heights.size() / 2, heights.end());
  const double median = heights[heights.size() / 2];
  out.reserve(base_points.size());
  for (const Eigen::Vector3d& p : base_points) {
    if (!p.allFinite() || std::abs(p.z() - median) > options_.max_plane_offset_m) continue;
    const double range = (p.head<2>() - sensor_xy).norm();
    if (range < options_.min_range_m || range > options_.max_range_m) continue;
    out.push_back(p.head<2>());
  }
  return out;
}

size_t PlanarLaserMap::Insert(const std::vector<Eigen::Vector2d>& returns, const Pose2& pose) {
  const Eigen::Matrix2d r = Rotation(pose.z());
  const bool direct = options_.confirm_scans <= 1;
  // The map's first scan and keyframes: in at once, provisionally.
  const bool provisionally =
      !direct && (impl_->points.empty() || impl_->IsKeyframe(pose, options_));
  impl_->RememberPose(pose);
  const int64_t scan = ++impl_->scans_inserted;
  size_t added = 0;
  for (const Eigen::Vector2d& q : returns) {
    const Eigen::Vector2d p = r * q + pose.head<2>();
    uint64_t cell = 0;
    const double radius =
        std::max(options_.confirm_radius_m, options_.confirm_radius_per_m * q.norm());
    if (!impl_->provisional.empty() && !direct) {
      // A return near a provisional point confirms it (there are at most a scan's worth of them
      // in a stream, candidate_lifetime_scans scans' worth with keyframes).
      auto best = impl_->provisional.end();
      double best_sq = radius * radius;
      for (auto it = impl_->provisional.begin(); it != impl_->provisional.end(); ++it) {
        const double d_sq = (impl_->points[it->first].head<2>().cast<double>() - p).squaredNorm();
        if (d_sq < best_sq) {
          best = it;
          best_sq = d_sq;
        }
      }
      if (best != impl_->provisional.end() && best->second.last_scan != scan) {
        best->second.last_scan = scan;
        if (++best->second.scans >= options_.confirm_scans) {
          impl_->provisional.erase(best);
          impl_->index_stale = true;  // it joins the match target
        }
      }
    }
    if (impl_->Occupied(p, options_.min_spacing_m, &cell)) continue;
    if (direct || provisionally) {
      if (provisionally)
        impl_->provisional[static_cast<uint32_t>(impl_->points.size())] = {1, scan};
      impl_->AddPoint(p, pose.head<2>(), cell);
      ++added;
      continue;
    }
    uint64_t candidate_cell = 0;
    Impl::Candidate* c = impl_->FindCandidate(
        p, options_.confirm_radius_per_m * options_.max_range_m + options_.confirm_radius_m,
        &candidate_cell);
    if (c == nullptr) {
      impl_->candidates[candidate_cell].push_back({p, radius * radius, 1, scan});
      continue;
    }
    if (c->last_scan == scan) continue;  // the same scan twice: no confirmation
    c->last_scan = scan;
    if (++c->scans < options_.confirm_scans) continue;
    impl_->AddPoint(p, pose.head<2>(), cell);  // confirmed: this scan's return enters the map
    c->scans = 0;  // the candidate may confirm a neighbouring return of a later scan
    ++added;
  }
  if (scan % 10 == 0) impl_->ExpireCandidates(options_.candidate_lifetime_scans);
  impl_->ExpireProvisional(options_.candidate_lifetime_scans, options_.min_spacing_m);
  return added;
}

PlanarMatch PlanarLaserMap::Match(const std::vector<Eigen::Vector2d>& returns, const Pose2& guess,
                                  const Eigen::Matrix3d& prior_information) {
  PlanarMatch out;
  out.pose = guess;
  const auto min_points = static_cast<size_t>(options_.min_points);
  if (returns.size() < min_points || points() < min_points) return out;
  // Provisional returns take part while too few are confirmed (the map's first scans) and for a
  // keyframe (keyframe_spacing_m).
  impl_->SelectTarget(
      guess.head<2>().cast<float>(), static_cast<float>(options_.match_radius_m),
      /*with_provisional=*/confirmed_points() < min_points || impl_->IsKeyframe(guess, options_));
  if (impl_->target.size() < static_cast<size_t>(options_.min_points)) return out;

  Eigen::Matrix3d h_last = Eigen::Matrix3d::Zero();
  bool fine = false;
  for (int iteration = 0; iteration < options_.max_iterations; ++iteration) {
    const double pair_reach = fine ? options_.fine_correspondence_m : options_.correspondence_m;
    Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
    Eigen::Vector3d g = Eigen::Vector3d::Zero();
    out.pairs = impl_->PointToLineSystem(returns, out.pose, pair_reach, options_, &h, &g);
    if (out.pairs < options_.min_points) return out;  // not converged: too little overlap
    Eigen::Vector3d delta = out.pose - guess;
    delta.z() = WrapAngle(delta.z());
    const Eigen::Matrix3d a = h + prior_information;
    const Eigen::Vector3d step = a.ldlt().solve(-(g + prior_information * delta));
    out.pose += step;
    out.pose.z() = WrapAngle(out.pose.z());
    out.iterations = iteration + 1;
    h_last = a;
    if (step.head<2>().norm() < options_.epsilon && std::abs(step.z()) < options_.epsilon) {
      if (fine) break;
      fine = true;
    }
  }
  out.converged = out.iterations > 0;
  out.covariance = h_last.inverse();
  const double min_var_m = options_.min_sigma_m * options_.min_sigma_m;
  const double min_var_rad = options_.min_sigma_rad * options_.min_sigma_rad;
  out.covariance(0, 0) = std::max(out.covariance(0, 0), min_var_m);
  out.covariance(1, 1) = std::max(out.covariance(1, 1), min_var_m);
  out.covariance(2, 2) = std::max(out.covariance(2, 2), min_var_rad);
  impl_->Fitness(returns, out.pose, options_, &out.inlier_ratio, &out.rmse_m);
  return out;
}

}  // namespace hybridmap::mapping
