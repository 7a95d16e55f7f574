#include "mapping/registration/options.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace hybridmap::mapping {
namespace {

absl::Status Positive(double value, const char* name) {
  if (value > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("mapping option ", name, " must be > 0, got ", value));
}

// ValidateOptions' checks, one group of options each: OK, or the first wrong option's error.

absl::Status CheckPositiveOptions(const ScanRegistrarOptions& o) {
  const PreprocessOptions& p = o.preprocess;
  for (const auto& [value, name] : std::initializer_list<std::pair<double, const char*>>{
           {p.max_range_m, "preprocess.max_range_m"},
           {p.voxel_leaf_m, "preprocess.voxel_leaf_m"},
           {o.registration_leaf_m, "registration_leaf_m"},
           {o.submap_leaf_m, "submap_leaf_m"},
           {o.submap_radius_m, "submap_radius_m"},
           {o.submap_rebuild_distance_m, "submap_rebuild_distance_m"},
           {o.submap_rebuild_angle_rad, "submap_rebuild_angle_rad"},
           {o.max_correspondence_m, "max_correspondence_m"},
           {o.ndt_resolution_m, "ndt_resolution_m"},
           {o.ndt_step_size_m, "ndt_step_size_m"},
           {o.transformation_epsilon, "transformation_epsilon"},
           {o.max_fitness_rmse_m, "max_fitness_rmse_m"},
           {o.fitness_inlier_m, "fitness_inlier_m"},
           {p.outlier_cell_m, "preprocess.outlier_cell_m"},
           {o.max_correction_m, "max_correction_m"},
           {o.max_correction_rad, "max_correction_rad"},
           {o.correction_gate_sigmas, "correction_gate_sigmas"},
           {o.min_correction_gate_m, "min_correction_gate_m"},
           {o.min_correction_gate_rad, "min_correction_gate_rad"},
           {o.verify_agree_m, "verify_agree_m"},
           {o.verify_agree_rad, "verify_agree_rad"},
           {o.join_sigma_m, "join_sigma_m"},
           {o.join_sigma_rad, "join_sigma_rad"},
           {o.see_through_margin_m, "see_through_margin_m"},
           {o.max_search_window_m, "max_search_window_m"},
           {o.max_search_window_rad, "max_search_window_rad"},
           {o.relocate_max_gate_m, "relocate_max_gate_m"},
           {o.manhattan_sigma_rad, "manhattan_sigma_rad"},
           {o.manhattan_max_offset_rad, "manhattan_max_offset_rad"}}) {
    if (absl::Status s = Positive(value, name); !s.ok()) return s;
  }
  return absl::OkStatus();
}

// The range band and the statistical outlier filter.
absl::Status CheckPreprocessOptions(const ScanRegistrarOptions& o) {
  const PreprocessOptions& p = o.preprocess;
  if (!(p.min_range_m >= 0.0 && p.min_range_m < p.max_range_m)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mapping option preprocess.min_range_m must be in [0, max_range_m), got ", p.min_range_m));
  }
  if (p.outlier_filter == OutlierFilter::kStatistical &&
      (p.outlier_mean_k < 2 || !(p.outlier_stddev_multiplier > 0.0))) {
    return absl::InvalidArgumentError(
        "mapping option preprocess.outlier_mean_k must be ≥ 2 and "
        "outlier_stddev_multiplier > 0");
  }
  return absl::OkStatus();
}

// The free-space check, the search's runner-up and the verification starts.
absl::Status CheckAcceptanceOptions(const ScanRegistrarOptions& o) {
  if (!(o.other_robot_radius_m >= 0.0 && o.other_robot_max_dt_s >= 0.0 &&
        o.other_robot_max_lag_s >= 0.0 && std::isfinite(o.other_robot_radius_m) &&
        std::isfinite(o.other_robot_max_dt_s) && std::isfinite(o.other_robot_max_lag_s))) {
    return absl::InvalidArgumentError(
        "mapping options other_robot_radius_m, other_robot_max_dt_s and other_robot_max_lag_s "
        "must be finite and ≥ 0");
  }
  if (!(o.max_see_through_ratio >= 0.0 && o.max_see_through_ratio <= 1.0) ||
      o.see_through_rays < 1) {
    return absl::InvalidArgumentError(
        "mapping option max_see_through_ratio must be in [0, 1] and see_through_rays ≥ 1");
  }
  if (!(o.max_runner_up_share > 0.0 && o.max_runner_up_share <= 1.0)) {
    return absl::InvalidArgumentError("mapping option max_runner_up_share must be in (0, 1]");
  }
  if (o.verify_starts < 0 || o.verify_starts > 64) {
    return absl::InvalidArgumentError("mapping option verify_starts must be within 0..64");
  }
  return absl::OkStatus();
}

// Iterations, point counts and threads.
absl::Status CheckCountOptions(const ScanRegistrarOptions& o) {
  const PreprocessOptions& p = o.preprocess;
  if (o.max_iterations < 1 || o.refine_max_iterations < 0 || o.submap_rebuild_every_scans < 1 ||
      o.min_scan_points < 3 || o.max_registration_points < o.min_scan_points ||
      p.outlier_min_neighbours < 1) {
    return absl::InvalidArgumentError(
        "mapping options max_iterations ≥ 1, refine_max_iterations ≥ 0, "
        "submap_rebuild_every_scans ≥ 1, min_scan_points ≥ 3, max_registration_points ≥ "
        "min_scan_points, preprocess.outlier_min_neighbours ≥ 1");
  }
  if (o.threads < 1 || o.threads > kMaxRegistrationThreads) {
    return absl::InvalidArgumentError(absl::StrCat("mapping option threads must be within 1..",
                                                   kMaxRegistrationThreads, ", got ", o.threads));
  }
  return absl::OkStatus();
}

// min_inlier_ratio in [0, 1], and the options for which 0 means off or none.
absl::Status CheckNonNegativeOptions(const ScanRegistrarOptions& o) {
  const PreprocessOptions& p = o.preprocess;
  if (!(o.min_inlier_ratio >= 0.0 && o.min_inlier_ratio <= 1.0)) {
    return absl::InvalidArgumentError("mapping option min_inlier_ratio must be in [0, 1]");
  }
  if (o.refine_correspondence_m < 0.0 || o.polish_correspondence_m < 0.0 ||
      o.local_map_keep_radius_m < 0.0 || o.coarse_ndt_resolution_m < 0.0 || p.min_intensity < 0.0 ||
      p.outlier_cell_per_m < 0.0) {
    return absl::InvalidArgumentError(
        "mapping options refine_correspondence_m, polish_correspondence_m, "
        "local_map_keep_radius_m, "
        "coarse_ndt_resolution_m, preprocess.min_intensity and preprocess.outlier_cell_per_m "
        "must be ≥ 0");
  }
  return absl::OkStatus();
}

// The odometry's σ, checked only when odometry_prior is on.
absl::Status CheckOdometryPriorOptions(const ScanRegistrarOptions& o) {
  if (o.odometry_prior && !(o.registration_point_sigma_m > 0.0 && o.odometry_sigma_per_m >= 0.0 &&
                            o.odometry_yaw_sigma_rad_per_m >= 0.0 && o.odometry_min_sigma_m > 0.0 &&
                            o.odometry_min_sigma_rad > 0.0 && o.odometry_z_sigma_m > 0.0 &&
                            o.odometry_tilt_sigma_rad > 0.0 && o.matcher_min_motion_m >= 0.0 &&
                            o.matcher_min_turn_rad >= 0.0)) {
    return absl::InvalidArgumentError(
        "mapping options with odometry_prior: registration_point_sigma_m, odometry_min_sigma_m, "
        "odometry_min_sigma_rad, odometry_z_sigma_m and odometry_tilt_sigma_rad must be > 0, "
        "odometry_sigma_per_m, odometry_yaw_sigma_rad_per_m, matcher_min_motion_m and "
        "matcher_min_turn_rad ≥ 0");
  }
  return absl::OkStatus();
}

// The correlative search's, when it is on.
absl::Status CheckCorrelativeOptions(const ScanRegistrarOptions& o) {
  if (o.correlative_search) {
    if (absl::Status s = ValidateCorrelativeSearchOptions(o.correlative); !s.ok()) return s;
    if (!(std::isfinite(o.correlative_min_height_m) &&
          o.correlative_max_height_m > o.correlative_min_height_m)) {
      return absl::InvalidArgumentError(
          "mapping option correlative_max_height_m must be > correlative_min_height_m");
    }
  }
  return absl::OkStatus();
}

absl::Status CheckLocalMapOptions(const ScanRegistrarOptions& o) {
  if (o.local_map_keep_radius_m > 0.0 && o.local_map_keep_radius_m < o.submap_radius_m) {
    return absl::InvalidArgumentError(
        "mapping option local_map_keep_radius_m must be 0 or ≥ submap_radius_m");
  }
  return absl::OkStatus();
}

}  // namespace

const char* RegistrationMethodName(RegistrationMethod method) {
  const auto index = static_cast<size_t>(method);
  return index < core::kRegistrationMethodCount ? core::kRegistrationMethodNames[index] : "unknown";
}

absl::StatusOr<RegistrationMethod> ParseRegistrationMethod(absl::string_view name) {
  for (size_t i = 0; i < core::kRegistrationMethodCount; ++i) {
    if (name == core::kRegistrationMethodNames[i]) return static_cast<RegistrationMethod>(i);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown registration method \"", name, "\" (expected ndt, icp or gicp)"));
}

namespace {

absl::Status CheckLocaliserOptions(const ScanRegistrarOptions& o) {
  const SessionLocaliserOptions& l = o.localiser;
  if (absl::Status s = ValidateGlobalSearchOptions(l.search); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("localiser.search: ", s.message()));
  }
  if (!(l.band_max_m > l.band_min_m)) {
    return absl::InvalidArgumentError("localiser.band_max_m must be above localiser.band_min_m");
  }
  for (const auto& [value, name] : {std::pair{l.evidence_path_m, "evidence_path_m"},
                                    {l.search_every_m, "search_every_m"},
                                    {l.search_every_rad, "search_every_rad"},
                                    {l.localised_sigma_m, "localised_sigma_m"},
                                    {l.localised_sigma_rad, "localised_sigma_rad"},
                                    {l.rebuild_growth, "rebuild_growth"},
                                    {l.confirm_after_m, "confirm_after_m"},
                                    {l.confirm_after_rad, "confirm_after_rad"},
                                    {l.confirm_m, "confirm_m"},
                                    {l.confirm_rad, "confirm_rad"},
                                    {l.confirm_max_m, "confirm_max_m"},
                                    {l.confirm_max_rad, "confirm_max_rad"}}) {
    if (!(value > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat("localiser.", name, " must be > 0"));
    }
  }
  for (const auto& [value, name] : {std::pair{l.confirm_m_per_m, "confirm_m_per_m"},
                                    {l.confirm_rad_per_m, "confirm_rad_per_m"}}) {
    if (!(value >= 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat("localiser.", name, " must be >= 0"));
    }
  }
  if (l.evidence_max_scans < 1 || l.search_every_scans < 1) {
    return absl::InvalidArgumentError(
        "localiser.evidence_max_scans and localiser.search_every_scans must be >= 1");
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateOptions(const ScanRegistrarOptions& o) {
  // In this order: the first option found wrong is the one reported.
  for (absl::Status (*check)(const ScanRegistrarOptions&) :
       {CheckPositiveOptions, CheckPreprocessOptions, CheckAcceptanceOptions, CheckCountOptions,
        CheckNonNegativeOptions, CheckOdometryPriorOptions, CheckCorrelativeOptions,
        CheckLocalMapOptions, CheckLocaliserOptions}) {
    if (absl::Status s = check(o); !s.ok()) return s;
  }
  return absl::OkStatus();
}

ScanRegistrarOptions Lms200Options() {
  ScanRegistrarOptions options;
  options.preprocess.min_range_m = 0.10;
  options.preprocess.max_range_m = 30.0;
  // Stops metres apart in corridors: match the whole 30 m range, or the corridor's length is
  // unconstrained.
  options.submap_radius_m = 30.0;
  // 1° steps of the rotating unit: 17 cm between columns at 10 m. Fixed 5 cm cells would drop
  // every surface beyond ~5 m as isolated.
  options.preprocess.outlier_cell_per_m = 0.035;
  // A stop metres from the last one sees much the map has not seen yet (measured: 0.42 on a
  // correct corridor → doorway stop).
  options.min_inlier_ratio = 0.35;
  options.max_fitness_rmse_m = 0.07;
  // Stops 3–4 m apart with 1°/m heading drift: the guess is off by up to ~0.5 m and ~7°.
  options.correlative_search = true;
  options.correlative.window_xy_m = 1.0;
  options.correlative.window_yaw_rad = 0.26;
  // Half the default: a 360° stop keeps ~2500 well spread points at the 0.1 m registration
  // leaf, enough for NDT and the ICP refine (measured on three seeds: ATE 5.2 / 3.4 / 3.5 mm
  // against 6.8 / 3.5 / 4.0 mm with 5000) at 60 % of the registration time.
  options.max_registration_points = 2500;
  // Lab route 0, seed 1, 9 stops, 7 copies of the run (the files, five with 10 µm of noise and
  // another point order, 14-bit Draco): ATE 7.2–17 mm without, 6.9–9.4 mm with; every voxel in
  // the refine stage itself at its 8 cm instead: 16–18 mm.
  options.polish_correspondence_m = 0.04;
  return options;
}

ScanRegistrarOptions Sr4000Options() {
  ScanRegistrarOptions options;
  options.preprocess.min_range_m = 0.10;
  options.preprocess.max_range_m = 10.0;
  options.preprocess.min_intensity = 0.02;       // amplitude below ~0.005: noise, wrapped phase
  options.preprocess.outlier_cell_per_m = 0.01;  // 0.25° pixels: 4 mm/m
  options.submap_radius_m = 10.0;
  // A 43° camera looking along a corridor sees its walls from ~3 to ~5 m and the floor only at
  // the far edge: the corridor's length and, in a wide hall, x, y and yaw are barely observed.
  // The odometry prior keeps those directions on the odometry; planar odometry keeps the map
  // level. In turns the view is mostly unmapped: such scans keep the prior's pose and are still
  // inserted into the local map, or it stops growing after the first turn.
  options.odometry_prior = true;
  options.planar_odometry = true;
  options.odometry_z_sigma_m = 0.01;
  options.odometry_tilt_sigma_rad = 0.003;
  options.min_inlier_ratio = 0.1;
  options.insert_unregistered = true;
  options.matcher_min_motion_m = 0.3;
  // Not for a turn alone: the odometry's heading is good over a frame, and NDT slides along a
  // corridor towards the end of the known walls (exact odometry, lab seed 1: ATE 0.16 m with
  // 0.1 rad, 0.11 m with 0.3 rad; seeds 1, 2, 3: 0.39 / 0.23 / 0.33 → 0.40 / 0.18 / 0.26 m).
  options.matcher_min_turn_rad = 0.3;
  // The odometry's 1°/m heading drift bends the map the camera matches against along with the
  // trajectory (lab run, seed 1: rotation RMSE 9.6° without, 0.94° with; ATE 1.49 → 0.40 m).
  options.manhattan_heading = true;
  // Not yet tuned for a 43° camera at 10–30 Hz (lab, seed 1: frames in turns and at the hall's
  // edge see through 10–50 % of their rays past surfaces seen from elsewhere; refused, the run
  // lost its anchor): the free-space check is off and the fixed bounds of the camera's tuning
  // stay. The odometry prior weighs every correction against the odometry's covariance already.
  options.max_see_through_ratio = 0.0;
  options.max_correction_m = 0.5;
  options.max_correction_rad = 0.25;
  return options;
}

}  // namespace hybridmap::mapping
