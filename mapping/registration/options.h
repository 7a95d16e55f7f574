// Options of the registration pipeline: typed, with defaults and units in their names. Parsed once
// when a map's registrar is created (ValidateOptions), stored const afterwards. No PCL here.
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_OPTIONS_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_OPTIONS_H_

#include <cstddef>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/registration_methods.h"
#include "mapping/geometry/correlative_search.h"
#include "mapping/geometry/planar_laser.h"
#include "mapping/registration/session_localiser.h"

namespace hybridmap::mapping {

// Upper bound of ScanRegistrarOptions::threads.
inline constexpr int kMaxRegistrationThreads = 64;

// Registration method, chosen per map. Names on the wire/config: "ndt", "icp", "gicp".
// The values index core::kRegistrationMethodNames (core/registration_methods.h).
enum class RegistrationMethod {
  kNdt = 0,              // pcl::NormalDistributionsTransform (the first paper; default)
  kPointToPlaneIcp = 1,  // pcl::IterativeClosestPointWithNormals, point-to-plane LLS
  kGicp = 2,             // pcl::GeneralizedIterativeClosestPoint
};
static_assert(static_cast<size_t>(RegistrationMethod::kGicp) + 1 == core::kRegistrationMethodCount,
              "one name per method in core/registration_methods.h");
const char* RegistrationMethodName(RegistrationMethod method);
// INVALID_ARGUMENT for an unknown name (never a silent default).
absl::StatusOr<RegistrationMethod> ParseRegistrationMethod(absl::string_view name);

// How isolated points are removed after the voxel grid.
enum class OutlierFilter {
  kNone = 0,
  // pcl::StatisticalOutlierRemoval (meanK, stddev multiplier) on the voxel-downsampled cloud.
  kStatistical = 1,
  // Neighbour count on a hash grid: a voxel point is kept when the 3×3×3 cells of edge
  // outlier_cell_m around it hold at least outlier_min_neighbours other points. O(n), no kNN;
  // removes the same isolated returns as SOR (measured in preprocess_test) at a fraction of it.
  kNeighbourCount = 2,
};

// Per sensor: sanitise, voxel grid, outlier removal (in that order).
struct PreprocessOptions {
  double min_range_m = 0.10;   // points closer to the sensor origin are dropped (robot body)
  double max_range_m = 30.0;   // LMS200: 30 m (80 m mode off); SR4000: 10 m
  double voxel_leaf_m = 0.02;  // centroid voxel grid; the map's leaf size (tiles' LOD 0)
  // Points whose intensity is below this are dropped (only when the scan has intensity). ToF
  // cameras: low amplitude means noise or phase wrap-around. 0 keeps all.
  double min_intensity = 0.0;
  OutlierFilter outlier_filter = OutlierFilter::kNeighbourCount;
  int outlier_mean_k = 50;                 // kStatistical: neighbours (second paper: 50)
  double outlier_stddev_multiplier = 1.0;  // kStatistical: keep ≤ μ + m·σ (second paper: 1.0)
  double outlier_cell_m = 0.05;            // kNeighbourCount: cell edge
  // kNeighbourCount: beyond the range where this × range exceeds outlier_cell_m, cells grow with
  // the range (the sensor's angular step spreads far returns apart). About twice the coarsest
  // angular step in radians; 0 keeps cells fixed (far surfaces then look isolated and are lost).
  double outlier_cell_per_m = 0.0;
  int outlier_min_neighbours = 3;  // kNeighbourCount: fewer in the 27 cells → outlier
};

struct ScanRegistrarOptions {
  PreprocessOptions preprocess;
  PlanarLaserOptions planar_laser;  // scans given to AddPlanarLaserScan
  RegistrationMethod method = RegistrationMethod::kNdt;

  // Registration works on coarser copies: the scan at registration_leaf_m, the local map (the
  // rolling in-memory map registration matches against) at submap_leaf_m.
  double registration_leaf_m = 0.1;
  double submap_leaf_m = 0.08;
  // At most this many registration points (an even stride over the voxel cloud): bounds the
  // matcher's cost for dense 360° stops.
  int max_registration_points = 5000;
  double submap_radius_m = 12.0;  // submap = local-map voxels within this of the guessed sensor
  // The local map drops whole blocks farther than this from the latest pose (bounded memory);
  // 0 keeps everything.
  double local_map_keep_radius_m = 60.0;
  // The matcher's target is rebuilt when the sensor moved this far / turned this much since the
  // last build, or after this many inserted scans, whichever comes first.
  double submap_rebuild_distance_m = 0.5;
  double submap_rebuild_angle_rad = 0.25;
  int submap_rebuild_every_scans = 5;
  // The target holds only the part of the submap the sensor can see from its guessed pose: the
  // cone around the scan's mean viewing direction that holds all of its points, widened by what
  // the rebuild thresholds above let the sensor turn or move before the next rebuild. A camera's
  // 43° view needs a tenth of the 10 m sphere; a 360° scanner's cone is everything (no change).
  bool submap_view_cone = true;
  // The submap rebuild's k-nearest normals (its costliest part) run on this many threads. The
  // result does not depend on it; 1 keeps a map's registration on its worker thread alone.
  int threads = 2;

  // Matcher parameters.
  double max_correspondence_m = 0.3;  // ICP/GICP pairing distance; fitness inlier distance
  double ndt_resolution_m = 0.5;      // NDT cell edge
  // Global stage in the plane before the local matchers: correlative search over (x, y, yaw)
  // inside a window around the guess, on the vertical structure of scan and submap
  // (correlative_search.h). Fixes heading errors of several degrees and guesses off by up to a
  // metre, where the local matchers slide to the nearest wrong minimum. Assumes the robot moves
  // on a floor (z up); roll, pitch and z are left to the 3D matchers.
  bool correlative_search = false;
  CorrelativeSearchOptions correlative;
  // What the search matches: points in this height band above the robot's base frame (the floor
  // for a ground robot): walls, furniture and pillars, not the floor or the ceiling. Must lie
  // below the lowest ceiling.
  double correlative_min_height_m = 0.15;
  double correlative_max_height_m = 2.2;

  // A coarse NDT pass at this cell edge before the chosen method, for guesses off by tens of cm
  // and several degrees (stop-and-scan stops metres apart). 0 disables it.
  double coarse_ndt_resolution_m = 0.0;
  double ndt_step_size_m = 0.1;  // NDT More-Thuente max step
  int max_iterations = 60;
  // Convergence: the step between iterations below this, in metres and radians.
  double transformation_epsilon = 5e-4;
  // After the chosen method, a point-to-plane ICP pass with a tighter pairing distance (the
  // fine stage; NDT's cells alone limit accuracy to a few cm). 0 disables it.
  double refine_correspondence_m = 0.08;
  // Degeneracy-aware update: along directions the geometry does not observe (eigenvalue of the
  // point-to-plane information below this × paired points), keep the guess. 0 disables it.
  double degeneracy_min_eigen_ratio = 0.0;
  int refine_max_iterations = 15;
  // Without the odometry prior: a last point-to-plane ICP pass from the chosen answer over every
  // registration voxel within submap_radius_m (not the max_registration_points subsample), at
  // this tighter pairing distance; taken when it converges within this distance of the answer.
  // The subsample's even stride over the voxels makes which voxels are matched, and with them
  // the answer, jump with any change of the scan's points (the upload's Draco quantisation,
  // 10 µm of noise: lab route 0, 9 stops, ATE 4–17 mm from copies of one run); the pairing
  // distance of the refine stage leaves the answer up to ~0.1° off. 0 disables it.
  double polish_correspondence_m = 0.0;
  // Odometry prior: the registration's correction from the guess is fused with the odometry's
  // motion since the last registered scan, each weighted by its information — the
  // point-to-plane information of the paired points (σ registration_point_sigma_m each) and the
  // odometry's (σ growing with the distance driven). Directions the geometry barely observes (a
  // corridor's length for a camera looking along it) follow the odometry, well observed ones
  // the scan: the soft form of degeneracy_min_eigen_ratio, which it replaces when on.
  bool odometry_prior = false;
  double registration_point_sigma_m = 0.02;
  double odometry_sigma_per_m = 0.02;            // x, y: σ per metre driven (scale error)
  double odometry_yaw_sigma_rad_per_m = 0.0175;  // yaw: σ per metre driven (1°/m drift)
  double odometry_min_sigma_m = 0.005;           // x, y floor (a robot standing still)
  double odometry_min_sigma_rad = 0.002;         // yaw floor
  double odometry_z_sigma_m = 0.02;              // z: a ground robot's odometry is planar
  double odometry_tilt_sigma_rad = 0.01;         // roll, pitch
  // With odometry_prior: the method's matcher (and the coarse stage) run only when the odometry
  // moved at least this far or turned at least matcher_min_turn_rad since the last registered
  // scan; closer, the fine stage alone converges from the guess (consecutive frames of a ToF
  // camera at 10–30 Hz). 0: always run.
  double matcher_min_motion_m = 0.0;
  double matcher_min_turn_rad = 0.0;
  // With odometry_prior: Manhattan heading. Indoors most walls run along two perpendicular
  // axes; the first scan that sees walls fixes those axes (map frame, mod 90°), and every later
  // scan's own wall normals, placed by the estimate, measure its heading against them (σ
  // manhattan_sigma_rad) when they agree on an offset within manhattan_max_offset_rad. An
  // absolute heading: matching each frame against the map its predecessors built cannot see a
  // slow heading drift that bends map and trajectory together (a narrow camera looking ahead).
  // Wrong where walls do not follow two axes; walls of other directions are ignored as outliers.
  bool manhattan_heading = false;
  double manhattan_sigma_rad = 0.003;
  double manhattan_max_offset_rad = 0.17;

  // Acceptance: converged, inlier ratio ≥ min_inlier_ratio and inlier RMSE ≤ max_fitness_rmse_m
  // (a registration point is an inlier when a map point lies within fitness_inlier_m), and the
  // correction from the guess within what the odometry allows (the gate below), or beyond it but
  // within the hard bounds max_correction_m / _rad and confirmed by verify_starts.
  double fitness_inlier_m = 0.1;
  double min_inlier_ratio = 0.5;
  double max_fitness_rmse_m = 0.05;
  double max_correction_m = 1.5;
  double max_correction_rad = 0.5;
  // The gate: correction_gate_sigmas × the guess's predicted σ — the session's last registered
  // pose's covariance (its registration's posterior) plus the odometry's since (σ per metre
  // driven below, and the lateral error a heading error makes over the distance), in x, y
  // together and in yaw; at least min_correction_gate_m / _rad (registration noise at a stop).
  double correction_gate_sigmas = 4.0;
  double min_correction_gate_m = 0.15;
  double min_correction_gate_rad = 0.05;
  // A correction beyond the gate is accepted only when the matcher, started from verify_starts
  // poses spread around the answer (and from the guess), reaches it (within verify_agree_m /
  // verify_agree_rad) from at least two starts and from no start converges elsewhere to a pose
  // that explains nearly as many points (90 % of its inlier ratio): one basin. Otherwise the scan
  // is refused as ambiguous (and retried when the map around it grows).
  // The correlative search's window widens with the gate up to these (stop-and-scan): a guess
  // whose uncertainty exceeds the window could have its answer outside it, and the local
  // matchers would settle in the nearest wrong basin (lab, odometry drift × 4: a stop accepted
  // 26° off within a 0.5 rad gate while the window was 0.26 rad).
  // When the gate exceeds correlative.window_* (a robot joining, or far from its last
  // registered scan), the search's answer is ambiguous (refused, retried later) if its runner-up
  // — the best pose in another basin (CorrelativeSearchOptions::distinct_*) — scores at least
  // this share of the winner's: a symmetric room or a corridor whose two readings fit alike.
  double max_runner_up_share = 0.9;
  double max_search_window_m = 2.5;
  double max_search_window_rad = 0.6;
  // A guess more uncertain than that window (stops far apart, a robot far from its last
  // registered scan, the stops after a refused one): the global search of the scan's vertical
  // structure (mapping/geometry/global_search.h, the options of localiser.search) over the map's
  // whole footprint within the gate. A unique answer becomes the guess, as uncertain as a
  // localisation (localiser.localised_sigma_*), and the registration from it is verified from
  // several starts like an uncertain guess. Otherwise (off, or no unique answer) the scan is
  // refused as ambiguous and retried when the map grows. Without it one refused stop left every
  // later stop of its run refused: each one's gate grows with the path since the last registered
  // scan (lab, a robot joining a map surveyed from another route: 2.9 to 18 m). Not for sessions
  // whose odometry frame is their own (ScanContext::own_frame; see Relocate), nor for a gate wider
  // than relocate_max_gate_m: one scan's unique answer in a window that wide was a look-alike
  // (four robots at once, 5 stops: a first stop retried with a 16 m gate was placed in the room
  // 18.7 m away that mirrors its own, score 0.53, no runner-up; the map then grew from it).
  bool relocate_beyond_window = true;
  double relocate_max_gate_m = 5.0;
  int verify_starts = 8;
  // Verify also within the gate when the gate exceeds correlative.window_* (a guess more
  // uncertain than the default search): where the prior cannot tell basins apart, the answer must
  // show it is the only one (lab route 0, stops 7.7 m apart: a stop accepted 2.3° off within a
  // 2 m / 0.47 rad gate, inliers 0.37, which every method reached from the search's start).
  bool verify_uncertain = true;
  // Stop-and-scan with a method other than point-to-plane ICP: point-to-plane ICP also runs from
  // the same start and the answer explaining more registration points (inlier ratio) is taken
  // (real room pair: NDT settled 12 cm / 8° off with inliers 0.41 where ICP reached 0.68).
  bool icp_hypothesis = true;
  double verify_agree_m = 0.05;
  double verify_agree_rad = 0.02;
  // Free-space consistency, evidence independent of the matcher's cost: of up to
  // see_through_rays rays from the sensor to registration points (placed by the answer), the
  // share that passes through a mapped surface (a planar map point within half a submap leaf of
  // the ray, crossed at more than 30° and over see_through_margin_m short of the ray's end)
  // must not exceed max_see_through_ratio. A wrong pose puts walls where the scan saw through.
  // 0 disables the check.
  double max_see_through_ratio = 0.1;
  int see_through_rays = 300;
  double see_through_margin_m = 0.3;
  // A session's first scan when the map already holds others' scans: its guess is its odometry
  // as uploaded (a pose in the map frame), this uncertain (σ of x and y, and of yaw).
  double join_sigma_m = 0.25;
  double join_sigma_rad = 0.05;
  // A fleet's robots see each other: a scan's points (3D or planar laser) within
  // other_robot_radius_m, in the plane, of another session's registered pose at the time stamp
  // nearest the scan's (ScanContext::stamp_ns; within other_robot_max_dt_s) lie on that robot.
  // They are left out of the scan's registration and of what it inserts: a robot passing another
  // in a corridor filled most of its laser scan with the other's body, which was matched (5.7 cm
  // off) and inserted as a wall that later scans matched (10 cm off; bench/fleet_own_frame.sh).
  // The radius covers the robot's half-diagonal (0.35 m for a 0.5 m square base) and the other's
  // motion within the time offset. 0 disables; so does a scan without a stamp.
  double other_robot_radius_m = 0.5;
  double other_robot_max_dt_s = 0.25;
  // Uploads drift apart (0.6 s seen with four robots on two cores): where another robot has no
  // pose near the scan's stamp, it is taken between its tracked poses around it, or ahead of its
  // newest at its speed, when they are at most this far in time from the stamp (s). Without it a
  // robot whose upload ran ahead of another's matched the other's body (20 cm off,
  // own_frame_test.cc).
  double other_robot_max_lag_s = 2.0;
  // Sessions whose odometry frame is their own (ScanContext::own_frame): how they are localised
  // in the map before their scans are merged (session_localiser.h).
  SessionLocaliserOptions localiser;
  int min_scan_points = 50;  // after preprocessing; fewer → unregistered

  // Guess = odometry ∘ extrinsic, re-anchored on the last registered scan: the odometry's motion
  // since that scan applied to its corrected pose. false: the raw odometry pose (the naive way;
  // drift then grows until corrections exceed the bound).
  bool reanchor_odometry = true;
  // A ground robot on a level floor: the odometry's height, roll and pitch are absolute, so the
  // re-anchored guess takes them from the odometry instead of carrying the last scan's errors
  // in them (with odometry_prior they then act as an absolute prior, a forward-looking camera
  // that sees the floor only at its far edge cannot tilt the map). A registered scan is levelled
  // the same way, about the sensor, before it is inserted, reported and re-anchored on.
  bool planar_odometry = false;
  // Unregistered scans keep their guessed pose; their points are not inserted unless this is set.
  bool insert_unregistered = false;
  // With a planar laser (AddPlanarLaserScan): a scan whose anchor is a registered laser scan is
  // placed at the laser's pose moved by the odometry since, not matched. Matching the camera's
  // frames on top moved them by its own errors and fed those into the next laser scan's guess:
  // lab, SR4000 + laser, seeds 1–8, ATE 0.7–1.6 cm matched (median 1.0), 0.3–1.7 cm placed
  // (median 0.9). When the laser scan before was not registered, the scan is matched as usual.
  bool follow_planar_laser = true;
};

// OK, or INVALID_ARGUMENT naming the first bad field.
absl::Status ValidateOptions(const ScanRegistrarOptions& options);

// Defaults for the two simulated sensors (ranges, and what suits their density).
ScanRegistrarOptions Lms200Options();
ScanRegistrarOptions Sr4000Options();

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_OPTIONS_H_
