#include "mapping/registration/session_localiser.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace hybridmap::mapping {
namespace {

// A 2D cell as one key: two 32-bit signed indices.
uint64_t CellKey(const Eigen::Vector2f& p, float inv_resolution) {
  const auto ix = static_cast<int32_t>(std::floor(p.x() * inv_resolution));
  const auto iy = static_cast<int32_t>(std::floor(p.y() * inv_resolution));
  return (static_cast<uint64_t>(static_cast<uint32_t>(ix)) << 32) | static_cast<uint32_t>(iy);
}

Eigen::Vector2f CellCentre(uint64_t key, float resolution) {
  const auto ix = static_cast<int32_t>(static_cast<uint32_t>(key >> 32));
  const auto iy = static_cast<int32_t>(static_cast<uint32_t>(key & 0xffffffffu));
  return {(static_cast<float>(ix) + 0.5f) * resolution,
          (static_cast<float>(iy) + 0.5f) * resolution};
}

std::vector<Eigen::Vector2f> Centres(const absl::flat_hash_set<uint64_t>& cells, float resolution) {
  std::vector<Eigen::Vector2f> out;
  out.reserve(cells.size());
  for (uint64_t key : cells) out.push_back(CellCentre(key, resolution));
  return out;
}

// p_b = R(−yaw_a)(p − t_a): a point of the odometry frame in the frame of the base at `a`.
Eigen::Vector2f Into(const core::Pose& a, const Eigen::Vector2f& p) {
  const double yaw = core::YawOf(a.rotation);
  const Eigen::Vector2d d = p.cast<double>() - a.translation.head<2>();
  const double c = std::cos(yaw), s = std::sin(yaw);
  return Eigen::Vector2d(c * d.x() + s * d.y(), -s * d.x() + c * d.y()).cast<float>();
}

// The first of the points in each cell.
std::vector<Eigen::Vector2f> FirstPerCell(const std::vector<Eigen::Vector2f>& points,
                                          float inv_resolution) {
  absl::flat_hash_set<uint64_t> cells;
  std::vector<Eigen::Vector2f> out;
  for (const Eigen::Vector2f& p : points) {
    if (cells.insert(CellKey(p, inv_resolution)).second) out.push_back(p);
  }
  return out;
}

}  // namespace

std::string WhyNotUnique(const GlobalMatch& match, const GlobalSearchOptions& options) {
  if (match.truncated) return "the search stopped at its work limit";
  if (match.score < options.min_score) return "best below the minimum score";
  if (match.runner_up_score >= options.ambiguity_ratio * match.score) {
    return "another place scores alike, waiting for more evidence";
  }
  return "the pose is free along a ridge (a corridor's length), waiting for more evidence";
}

std::string GlobalMatchFigures(const GlobalMatch& match) {
  return absl::StrFormat(
      "best %.3f at (%.2f, %.2f, %.1f°), runner-up %.3f at (%.2f, %.2f, %.1f°), basin %.2f m / "
      "%.1f°, %.2f M poses scored",
      match.score, match.pose.x_m, match.pose.y_m, match.pose.yaw_rad * 180.0 / M_PI,
      match.runner_up_score, match.runner_up.x_m, match.runner_up.y_m,
      match.runner_up.yaw_rad * 180.0 / M_PI, match.basin_reach_m,
      match.basin_reach_rad * 180.0 / M_PI, static_cast<double>(match.nodes_scored) * 1e-6);
}

std::vector<Eigen::Vector2f> StructureBand(const std::vector<Eigen::Vector3f>& points,
                                           double base_z, const SessionLocaliserOptions& options) {
  return HeightBand(points, static_cast<float>(base_z + options.band_min_m),
                    static_cast<float>(base_z + options.band_max_m));
}

std::vector<Eigen::Vector2f> HeightBand(const std::vector<Eigen::Vector3f>& points, float z_min,
                                        float z_max) {
  std::vector<Eigen::Vector2f> out;
  out.reserve(points.size());
  for (const Eigen::Vector3f& p : points) {
    if (p.z() >= z_min && p.z() <= z_max) out.push_back(p.head<2>());
  }
  return out;
}

MapFootprint::MapFootprint(const SessionLocaliserOptions& options) : options_(options) {}

void MapFootprint::AddStructure(const std::vector<Eigen::Vector2f>& points) {
  const auto inv = static_cast<float>(1.0 / options_.search.resolution_m);
  for (const Eigen::Vector2f& p : points) {
    const uint64_t key = CellKey(p, inv);
    structure_.insert(key);
    seen_.insert(key);
  }
}

void MapFootprint::AddSeen(const std::vector<Eigen::Vector2f>& points) {
  const auto inv = static_cast<float>(1.0 / options_.search.resolution_m);
  for (const Eigen::Vector2f& p : points) seen_.insert(CellKey(p, inv));
}

const GlobalGrid* MapFootprint::Grid() {
  if (structure_.empty()) return nullptr;
  const bool grew = static_cast<double>(structure_.size()) >
                    static_cast<double>(built_at_cells_) * (1.0 + options_.rebuild_growth);
  if (grid_ == nullptr || grew) {
    const auto resolution = static_cast<float>(options_.search.resolution_m);
    grid_ = std::make_unique<GlobalGrid>(Centres(structure_, resolution),
                                         Centres(seen_, resolution), options_.search);
    built_at_cells_ = structure_.size();
  }
  return grid_.get();
}

void HeldEvidence::Add(const std::vector<Eigen::Vector2f>& odom_points,
                       const core::Pose& odometry) {
  HeldScan held;
  held.odometry = odometry;
  if (last_odometry_.has_value()) {
    path_m_ += (odometry.translation.head<2>() - last_odometry_->translation.head<2>()).norm();
  }
  last_odometry_ = odometry;
  held.path_m = path_m_;
  held.points = odom_points;
  HeldScan kept = held;
  kept.points = FirstPerCell(odom_points, static_cast<float>(1.0 / options_.search.resolution_m));
  history_.push_back(std::move(kept));
  while (history_.size() > options_.replay_max_scans) {
    history_.pop_front();
    ++history_dropped_;
  }
  scans_.push_back(std::move(held));
  while (scans_.size() > options_.evidence_max_scans ||
         (scans_.size() > 1 &&
          scans_.back().path_m - scans_.front().path_m > options_.evidence_path_m)) {
    scans_.pop_front();
  }
  ++scans_since_search_;
}

LocaliseAttempt HeldEvidence::TryLocalise(MapFootprint& footprint) {
  LocaliseAttempt attempt;
  attempt.evidence_scans = scans_.size();
  if (replayed_at_cells_ == 0) replayed_at_cells_ = footprint.structure_cells();
  if (scans_.empty()) return attempt;
  const core::Pose& latest = scans_.back().odometry;
  if (last_search_.has_value()) {
    const double moved =
        (latest.translation.head<2>() - last_search_->translation.head<2>()).norm();
    const double turned = std::abs(
        core::WrapAngle(core::YawOf(latest.rotation) - core::YawOf(last_search_->rotation)));
    if (moved < options_.search_every_m && turned < options_.search_every_rad &&
        scans_since_search_ < options_.search_every_scans) {
      attempt.detail = absl::StrCat("waiting for the robot to move on since the last search (",
                                    last_search_detail_, ")");
      return attempt;
    }
  }
  // The evidence in the latest base's frame, one point per cell.
  const auto inv = static_cast<float>(1.0 / options_.search.resolution_m);
  absl::flat_hash_set<uint64_t> cells;
  std::vector<Eigen::Vector2f> points;
  for (const HeldScan& held : scans_) {
    for (const Eigen::Vector2f& p : held.points) {
      const Eigen::Vector2f q = Into(latest, p);
      if (cells.insert(CellKey(q, inv)).second) points.push_back(q);
    }
  }
  attempt.evidence_cells = points.size();
  if (points.size() < options_.min_evidence_cells) {
    attempt.detail = absl::StrFormat("%d structure cells of evidence over %d scans, need %d",
                                     points.size(), scans_.size(), options_.min_evidence_cells);
    return attempt;
  }
  const GlobalGrid* grid = footprint.Grid();
  if (grid == nullptr) {
    attempt.detail = "the map has no structure to search yet";
    return attempt;
  }
  absl::StatusOr<GlobalMatch> match = GlobalSearch(*grid, points, options_.search);
  last_search_ = latest;
  scans_since_search_ = 0;
  attempt.searched = true;
  if (!match.ok()) {
    attempt.detail = absl::StrCat("global search failed: ", match.status().message());
    last_search_detail_ = attempt.detail;
    return attempt;
  }
  attempt.match = *match;
  const std::string figures =
      absl::StrFormat("global search over %d scans (%d cells): %s", scans_.size(), points.size(),
                      GlobalMatchFigures(*match));
  if (!match->unique) {
    attempt.detail = absl::StrCat(figures, ": ", WhyNotUnique(*match, options_.search));
  } else {
    // map ← base(latest) = match, the odometry keeping its own height and tilt.
    Confirm(ToMapPose(match->pose, nullptr), figures, &attempt);
  }
  last_search_detail_ = attempt.detail;
  return attempt;
}

void HeldEvidence::Confirm(const core::Pose& map_base, const std::string& figures,
                           LocaliseAttempt* attempt) {
  const core::Pose& latest = scans_.back().odometry;
  // map ← odom = (map ← base) ∘ (odom ← base)⁻¹, in the plane.
  const core::Pose map_from_odom = map_base * core::PlanarPart(latest).Inverse();
  const double yaw = core::YawOf(latest.rotation);
  const double map_yaw = core::YawOf(map_base.rotation);
  if (candidate_.has_value()) {
    const double on_m = path_m_ - candidate_->path_m;
    const double on_rad = std::abs(core::WrapAngle(yaw - candidate_->yaw_rad));
    if (on_m < options_.confirm_after_m && on_rad < options_.confirm_after_rad) {
      attempt->detail = absl::StrFormat(
          "%s: a candidate, %.2f m / %.2f rad on from the last; waiting to move %.2f m on to "
          "confirm it",
          figures, on_m, on_rad, options_.confirm_after_m);
      return;
    }
    // Where the candidate puts the robot now, against this answer.
    const core::Pose before = candidate_->map_from_odom * core::PlanarPart(latest);
    const double apart_m = (before.translation - map_base.translation).head<2>().norm();
    const double apart_rad = std::abs(core::WrapAngle(core::YawOf(before.rotation) - map_yaw));
    // The odometry's heading drift over the path also moves the robot sideways (its lever arm).
    const double tolerance_rad = std::min(options_.confirm_rad + options_.confirm_rad_per_m * on_m,
                                          options_.confirm_max_rad);
    const double tolerance_m =
        std::min(options_.confirm_m + options_.confirm_m_per_m * on_m + tolerance_rad * on_m,
                 options_.confirm_max_m);
    if (apart_m <= tolerance_m && apart_rad <= tolerance_rad) {
      attempt->map_from_odom = map_from_odom;
      attempt->localised = true;
      attempt->detail = absl::StrFormat(
          "%s: localised (confirms the answer of %.2f m before, "
          "%.3f m / %.4f rad apart)",
          figures, on_m, apart_m, apart_rad);
      return;
    }
    attempt->detail = absl::StrFormat(
        "%s: a new candidate (the last one, %.2f m before, put the robot %.2f m / %.3f rad "
        "from here)",
        figures, on_m, apart_m, apart_rad);
  } else {
    attempt->detail = absl::StrCat(figures, ": a candidate, to be confirmed further on");
  }
  candidate_ = Candidate{map_from_odom, path_m_, yaw};
  attempt->candidate = true;
  // The confirmation must come from other scans than the candidate's: a look-alike that one
  // scan fits is not confirmed by the same scan again.
  scans_.clear();
}

std::optional<HeldEvidence::Replayed> HeldEvidence::ReplayStep(MapFootprint& footprint) {
  const size_t cells = footprint.structure_cells();
  if (replay_ == nullptr) {
    if (history_.empty() || cells == 0 ||
        static_cast<double>(cells) <
            static_cast<double>(replayed_at_cells_) * (1.0 + options_.replay_growth)) {
      return std::nullopt;
    }
    replayed_at_cells_ = cells;
    SessionLocaliserOptions options = options_;
    options.search_every_m = options_.replay_every_m;
    options.search_every_rad = M_PI;
    options.search_every_scans = std::numeric_limits<int>::max();
    options.replay_max_scans = 0;  // the replay keeps no history of its own
    replay_ = std::make_unique<HeldEvidence>(options);
    replay_next_ = history_dropped_;
    replay_last_ = LocaliseAttempt();
  }
  replay_next_ = std::max(replay_next_, history_dropped_);
  while (replay_next_ - history_dropped_ < history_.size()) {
    const HeldScan& held = history_[replay_next_ - history_dropped_];
    replay_->Add(held.points, held.odometry);
    LocaliseAttempt attempt = replay_->TryLocalise(footprint);
    ++replay_next_;
    if (!attempt.searched) continue;
    replay_last_ = std::move(attempt);
    if (replay_last_.localised) {
      replay_.reset();
      return Replayed{std::move(replay_last_), replay_next_ - 1, held.odometry};
    }
    return std::nullopt;  // one search per step
  }
  replay_.reset();  // every held scan replayed, not localised
  return Replayed{std::move(replay_last_), 0, core::Pose()};
}

}  // namespace hybridmap::mapping
