// Registering scans into one map: preprocess, guess, match against a local submap, accept/reject.
//
// One ScanRegistrar per map. NOT thread-safe: it is driven by that map's single worker thread (the
// one writer of the map); calls block for the scan's processing time (milliseconds to ~100 ms).
// It holds a rolling in-memory local map (voxel centroids at submap_leaf_m, grouped in blocks and
// evicted beyond local_map_keep_radius_m), so the cost per scan stays flat as the map grows.
// Pure math: nothing here touches the network or the disk; PCL stays inside the .cc files.
#ifndef HYBRIDMAP_MAPPING_REGISTRATION_SCAN_REGISTRAR_H_
#define HYBRIDMAP_MAPPING_REGISTRATION_SCAN_REGISTRAR_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "mapping/registration/options.h"

namespace hybridmap::mapping {

// kHeld: a scan of a session whose odometry frame is its own (ScanContext::own_frame) while the
// session is not localised in the map: nothing of it is merged; register it again (as a retry)
// once a later scan of the session localised it (ScanResult::localised).
enum class ScanStatus { kRegistered = 0, kUnregistered = 1, kHeld = 2 };

// Why a scan is unregistered (kNone when registered). Values may be stored: never renumber.
enum class UnregisteredReason {
  kNone = 0,
  kTooFewPoints = 1,  // fewer than min_scan_points after preprocessing
  kEmptySubmap = 2,   // nothing of the map near the guess
  kNotConverged = 3,  // the matcher did not converge
  kPoorFitness = 4,   // inlier ratio or inlier RMSE outside the thresholds
  // correction from the guess beyond what the odometry's covariance allows (correction_gate_*)
  // or beyond the hard bounds max_correction_m / _rad
  kCorrectionTooLarge = 5,
  // the correction is beyond the odometry's gate and starts spread over it did not all
  // converge to the same pose: more than one basin, none taken
  kAmbiguous = 6,
  // placed by the answer, the scan saw through surfaces of the map (max_see_through_ratio)
  kFreeSpaceConflict = 7,
};
const char* UnregisteredReasonName(UnregisteredReason reason);

// Wall-clock milliseconds per stage of one scan.
struct StageTimesMs {
  double preprocess = 0.0;  // sanitise + voxel grid + outlier removal
  double submap = 0.0;      // rebuilding the matcher's target (0 when the cached one is reused)
  double registration = 0.0;
  double insert = 0.0;  // transform to the map frame + local-map update
  double total = 0.0;
};

struct ScanResult {
  ScanStatus status = ScanStatus::kUnregistered;
  UnregisteredReason reason = UnregisteredReason::kNone;
  std::string detail;        // human-readable figures behind the status
  bool defined_map = false;  // the first scan of the map: accepted at its guess
  // This scan localised its session (ScanContext::own_frame) in the map: it was then registered
  // from the localisation's pose, and the session's held scans can be registered now. Also set
  // when the session's first scan met an empty map (its odometry frame becomes the map frame).
  bool localised = false;
  // The global search's best and runner-up scores, for own-frame sessions not localised yet and
  // for a stop whose guess was more uncertain than the correlative search covers
  // (relocate_beyond_window); 0: no global search ran for this scan.
  double localise_score = 0.0;
  double localise_runner_up_score = 0.0;

  core::Pose guess;             // map ← base the registration started from
  core::Pose pose;              // map ← base: corrected when registered, the guess otherwise
  double fitness_rmse_m = 0.0;  // RMSE of inlier distances (≤ max_correspondence_m)
  double inlier_ratio = 0.0;    // share of registration points with a map point that close
  int iterations = 0;           // of the chosen method (plus the refine stage)
  bool converged = false;
  int degenerate_directions = 0;  // of 6, where the guess was kept (degeneracy_min_eigen_ratio)
  // Correlative search (when on): mean likelihood of the scan's vertical structure at the guess
  // and at the search's winner, in [0, 1].
  double search_guess_score = 0.0;
  double search_score = 0.0;
  double search_runner_up_score = 0.0;  // the best pose in another basin (0: none)
  Eigen::Vector3d search_correction = Eigen::Vector3d::Zero();  // its (dx m, dy m, dyaw rad)
  double correction_m = 0.0;                                    // |pose.t − guess.t|
  double correction_rad = 0.0;                                  // angle of guess.R⁻¹ pose.R
  // Points (or laser returns) of the scan left out as lying on other robots of the fleet
  // (ScanRegistrarOptions::other_robot_radius_m).
  size_t other_robot_points = 0;
  // What the odometry allowed: correction_gate_sigmas × the predicted σ of the guess (x, y and
  // yaw), floored; a correction beyond it is accepted only when confirmed from several starts.
  double gate_m = 0.0;
  double gate_rad = 0.0;
  bool joined = false;             // the session's first registration against a map others built
  bool icp_hypothesis = false;     // point-to-plane ICP's answer was taken (icp_hypothesis)
  double see_through_ratio = 0.0;  // share of checked rays that crossed a mapped surface
  // Point-to-plane evidence at the answer, independent of the matcher's cost: of the registration
  // points whose nearest map point (within fitness_inlier_m) lies on a plane, the share within
  // kTightPlaneResidualM of that plane, and the median distance to it (stop-and-scan only: not
  // computed on the odometry-prior path, which runs at the camera's frame rate).
  double plane_tight_share = 0.0;
  double plane_residual_m = 0.0;
  // The answer's posterior σ (the geometry's information fused with the guess's): the worst
  // horizontal direction and yaw.
  double posterior_sigma_m = 0.0;
  double posterior_sigma_rad = 0.0;

  size_t input_points = 0;
  size_t preprocessed_points = 0;  // after sanitise + voxel + outliers (sensor frame)
  // The accepted points in the map frame at `pose` (at voxel_leaf_m), for the tiles. Empty when
  // the scan is unregistered (unless insert_unregistered).
  core::PointCloud map_points;
  StageTimesMs times_ms;
};

// Which robot session a scan belongs to. Each session's odometry is its own: its guesses are
// re-anchored on its own registered scans, never on another robot's; the map is shared.
struct ScanContext {
  std::string session;  // any key, e.g. the session id; "" is a session like any other
  // A retry of a scan refused earlier (ScanRegistrar::AddScan again, later, once the map grew):
  // its guess is re-anchored on the session's registered scan nearest in odometry, and it does
  // not become the session's anchor (later scans of the session may already be registered).
  bool retry = false;
  // The session's odometry is in the robot's own frame, not the map's: until the session is
  // localised (a unique global match of its recent scans' structure against the whole map,
  // session_localiser.h), its scans are kHeld; then its guesses are that placement composed with
  // its odometry. In an empty map the session's frame becomes the map frame. Fixed by the
  // session's first scan.
  bool own_frame = false;
  // The sensor profile the scan is registered with: 0 the options given to Create, k its
  // others[k − 1] (a map shared by robots with different sensors).
  int profile = 0;
  // When the scan was taken (the robots' clocks are one clock), for
  // ScanRegistrarOptions::other_robot_radius_m; 0: unknown.
  int64_t stamp_ns = 0;
};

class ScanRegistrar {
 public:
  // `options`: the map's; `others`: the options of further sensors sharing the map (a stop-and-
  // scan LMS200 beside SR4000 + laser robots), for scans whose ScanContext::profile names them.
  // A scan is preprocessed, guessed, matched and accepted by its profile's options; what the map
  // keeps for every sensor alike — the local map (submap_leaf_m, local_map_keep_radius_m), the
  // laser map (planar_laser), the held sessions' footprint (localiser) and threads — follows
  // `options` (the others' values of those fields are replaced). INVALID_ARGUMENT when any of them
  // does not validate (naming which).
  static absl::StatusOr<std::unique_ptr<ScanRegistrar>> Create(
      const ScanRegistrarOptions& options, const std::vector<ScanRegistrarOptions>& others = {});
  ~ScanRegistrar();
  ScanRegistrar(const ScanRegistrar&) = delete;
  ScanRegistrar& operator=(const ScanRegistrar&) = delete;

  // Registers one scan (`scan` in the sensor frame, `odometry` map ← base, `extrinsic`
  // base ← sensor). INVALID_ARGUMENT only for a non-finite pose or an unknown context.profile;
  // a scan that cannot be registered is an OK result with status kUnregistered.
  absl::StatusOr<ScanResult> AddScan(const core::PointCloud& scan, const core::Pose& odometry,
                                     const core::Pose& extrinsic,
                                     const ScanContext& context = ScanContext());

  // Seeds the local map with already registered map-frame points (e.g. LOD 0 tiles loaded from
  // storage after a restart), with the pose they were seen from for the eviction radius. After
  // seeding, the next scan is registered, not taken as the first.
  // A scan of a fixed horizontal 2D laser (planar_laser.h): registered in (x, y, yaw) against the
  // map's 2D laser map, starting from the same re-anchored odometry guess, with the same prior.
  // When registered, its pose (height, roll and pitch from the odometry) re-anchors the next
  // scans' guesses and its covariance becomes their prior's anchor part, so 3D scans taken
  // between laser scans start from the laser's pose. Its returns go into the laser map only:
  // `map_points` stays empty (a single line of points adds nothing to the 3D map's surfaces).
  // Unregistered laser scans change nothing. The laser map lives in memory (not in SeedMap).
  absl::StatusOr<ScanResult> AddPlanarLaserScan(const core::PointCloud& scan,
                                                const core::Pose& odometry,
                                                const core::Pose& extrinsic,
                                                const ScanContext& context = ScanContext());

  // `last_pose` / `last_odometry`: the anchor of session "" (the single-session callers).
  void SeedMap(const core::PointCloud& map_points, const core::Pose& last_pose,
               const core::Pose& last_odometry);
  // After a restart: one registered scan of `session` (map ← base `pose`, its uploaded
  // `odometry`), so the session's next scans are re-anchored on its own registered scans. Call in
  // upload order; the last one becomes the session's anchor.
  void SeedSession(const std::string& session, const core::Pose& pose, const core::Pose& odometry);
  // Rebuilds the laser map after a restart: adds the returns of one already registered planar
  // laser scan (as given to AddPlanarLaserScan) at its registered pose `pose` (map ← base; its x,
  // y and yaw are used), exactly as AddPlanarLaserScan inserted them. Call for every registered
  // laser scan in the order they were added, then SeedMap (which sets the guesses' anchor).
  void SeedLaserScan(const core::PointCloud& scan, const core::Pose& pose,
                     const core::Pose& extrinsic);

  // Held sessions (ScanContext::own_frame, not localised yet) whose held scans, searched again
  // from the first against the map as it grows (HeldEvidence::ReplayStep: once the map grew
  // enough since they were last; one global search per session and call), localise them. Robots
  // that map at once reach a held robot's place only after it left, and its own later scans
  // search only where it is then. Each returned session is localised: its next scans (and
  // retries of its held ones) are registered with the placement found at its `held_index`-th
  // held scan (0: its first held scan, in the order they were added). Call between scans (the
  // worker: after a batch, and while relocalising() when it has nothing else to do).
  struct Relocalised {
    std::string session;
    size_t held_index = 0;
    std::string detail;  // what the search found
  };
  std::vector<Relocalised> RelocaliseHeldSessions();
  // A replay of RelocaliseHeldSessions is under way (more calls continue it).
  bool relocalising() const;

  // The options of sensor profile `profile` (0: Create's `options`); profile < profiles().
  const ScanRegistrarOptions& options(int profile = 0) const;
  int profiles() const;
  int64_t scans_added() const;
  size_t local_map_voxels() const;
  size_t laser_map_points() const;

 private:
  class Impl;
  explicit ScanRegistrar(std::unique_ptr<Impl> impl);
  // Prefixes the detail of a scan that localised its session with what the localisation found.
  // The detail of what the session's localisation and the fleet mask did, added to the result's.
  absl::StatusOr<ScanResult> WithDetail(absl::StatusOr<ScanResult> result);
  // INVALID_ARGUMENT unless context.profile names one of the registrar's sensor profiles.
  absl::Status CheckProfile(const ScanContext& context) const;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_REGISTRATION_SCAN_REGISTRAR_H_
