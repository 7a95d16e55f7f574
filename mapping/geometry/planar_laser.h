// A 2D laser map and scan-to-map matching in (x, y, yaw): the robot's pose source when it
// carries a fixed horizontal laser scanner beside its 3D sensor, as the SR4000 paper's robot did
// (its poses came from 2D laser SLAM composed with the camera's extrinsic).
//
// Why a 2D laser bounds what a forward-looking ToF camera cannot: the camera sees 3–5 m of a
// corridor's side walls, which say nothing about the corridor's length, so each frame matched
// against the map its predecessors built adds its error to the last (a random walk along track,
// plus the odometry's scale error). A 180° laser that reaches 30 m keeps seeing the same far
// walls, door frames and pillars for many metres; each scan is matched against a map built from
// its predecessors' views of those same surfaces, so the reference does not move with the robot.
//
// The map keeps the returns themselves: a return is added only where the map has none within
// `min_spacing_m`, so the first scans that see a surface fill it in and later scans, with
// their own pose errors, do not move it (cell centroids did, and their results depended on
// where the grid cut the walls: docs/mapping.md). A scan is matched by Gauss-Newton on
// point-to-line residuals (the line of the `normal_neighbours` nearest map returns) plus the
// prior's information on the correction, as the 3D fine stage does: directions the scan does
// not observe keep the prior.
//
// Not thread-safe; one per map, used on the map's worker. Own code rather than a library's:
// Debian 12 has MRPT 2.5 (libmrpt-slam-dev: ICP-SLAM, RBPF mapping), but it brings 85 packages
// (OpenCV among them) and its ICP-SLAM has no Gaussian odometry prior whose covariance could
// become the 3D stage's anchor; this matcher is that stage's prior-weighted Gauss-Newton in 2D,
// on the nanoflann index the pipeline already uses. Comparing against MRPT's ICP-SLAM on the
// same runs is a benchmark still to write.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_PLANAR_LASER_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_PLANAR_LASER_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"

namespace hybridmap::mapping {

struct PlanarLaserOptions {
  // A return is added to the map only where it has none within this (see the file comment).
  double min_spacing_m = 0.02;
  // ... and only once returns of `confirm_scans` scans fell within max(confirm_radius_m,
  // confirm_radius_per_m × range) of where it was first seen, within candidate_lifetime_scans:
  // a person walking past leaves no trail in the map. The map's first scan is taken whole but
  // provisionally: its returns are matched against once confirmed the same way (all of them
  // while fewer than min_points are: the next scans need a target), and taken out again if they
  // are not confirmed. 1: every return at once.
  int confirm_scans = 3;
  double confirm_radius_m = 0.03;
  double confirm_radius_per_m = 0.01;  // about the beams' spacing at that range, 0.5° apart
  int candidate_lifetime_scans = 10;
  // Keyframes: a scan with none of the map's last kRecentScans inserted scans within
  // keyframe_spacing_m and keyframe_spacing_rad of its pose (a robot that sends a scan per metre
  // or per 30° of motion, not a 10 Hz stream). A wall spot is then seen by a few scans, metres
  // apart, rather than by dozens: a keyframe's unconfirmed returns enter the map at once,
  // provisionally like the first scan's (taken out again unless confirm_scans scans see them
  // within candidate_lifetime_scans), and a keyframe is matched against the provisional returns
  // too; else the map would lag confirm_scans keyframes behind the robot and the next keyframe
  // would find nothing to match.
  double keyframe_spacing_m = 0.3;
  double keyframe_spacing_rad = 0.3;
  double min_range_m = 0.1;  // returns closer or farther are ignored
  double max_range_m = 30.0;
  double max_plane_offset_m = 0.2;  // base-frame height band around the scan's median height
  double match_radius_m = 30.0;     // map returns within this of the guess take part
  // A map return's line: PCA of its `normal_neighbours` nearest map returns within
  // `normal_radius_m` (far walls are sampled sparsely: 0.5° beams are 17 cm apart at 20 m).
  int normal_neighbours = 10;
  double normal_radius_m = 0.3;
  double max_line_ratio = 0.1;    // λmin / λmax above this: not a line (corner, clutter)
  double correspondence_m = 0.3;  // first iterations' pair distance; then `fine_correspondence_m`
  double fine_correspondence_m =
      0.05;                     // 0.1 let a person beside a wall pull the scan (docs/mapping.md)
  double point_sigma_m = 0.01;  // σ of one return's point-to-line residual
  int max_iterations = 20;
  double epsilon = 1e-5;          // stop when the step is below this (m, rad)
  int min_points = 20;            // fewer usable returns: unregistered
  double min_inlier_ratio = 0.3;  // returns within fine_correspondence_m of the map
  double max_correction_m = 0.5;  // beyond: unregistered (the guess is kept)
  // A scan that sees little or none of the map (fewer than min_points returns near a map line
  // seen from their side at correspondence_m, or fewer than min_inlier_ratio of them within
  // fine_correspondence_m at the end) is where the map has little yet: a robot starting in a part
  // of the site another did not map. It extends the map at its guess, as the map's first scan
  // began it, when the guess is as good as the laser's tracking (ScanRegistrar: the session's
  // first scan, or one whose last anchor is a laser scan; not a session in its own frame).
  // false: refused (the robot is tracked by its 3D sensor alone until it sees enough of the
  // mapped part).
  bool extend_where_unmapped = true;
  double max_correction_rad = 0.2;
  // Floors of the reported pose σ: the matcher's information counts every return as independent,
  // which overstates it (neighbouring returns share their map cells' errors).
  double min_sigma_m = 0.003;
  double min_sigma_rad = 0.001;
};

// Pose in the plane: x, y (m) and yaw (rad), map ← base.
using Pose2 = Eigen::Vector3d;

struct PlanarMatch {
  bool converged = false;
  Pose2 pose = Pose2::Zero();
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // of pose: x, y, yaw
  int iterations = 0;
  int pairs = 0;              // returns paired with a map line in the last iteration
  double inlier_ratio = 0.0;  // share of the scan's returns within fine_correspondence_m
  double rmse_m = 0.0;        // point-to-line residuals of the inliers paired with a line
};

class PlanarLaserMap {
 public:
  explicit PlanarLaserMap(const PlanarLaserOptions& options);
  ~PlanarLaserMap();
  PlanarLaserMap(const PlanarLaserMap&) = delete;
  PlanarLaserMap& operator=(const PlanarLaserMap&) = delete;

  const PlanarLaserOptions& options() const { return options_; }
  bool empty() const;
  size_t points() const;
  // All but the map's first scan's returns not confirmed yet (see confirm_scans).
  size_t confirmed_points() const;

  // The returns of one scan in the base frame, projected onto the plane: points of `base_points`
  // that are finite, within [min_range_m, max_range_m] of `sensor_xy` and within
  // max_plane_offset_m of the scan's median height.
  std::vector<Eigen::Vector2d> PlanarReturns(const std::vector<Eigen::Vector3d>& base_points,
                                             const Eigen::Vector2d& sensor_xy) const;

  // Matches `returns` (base frame) against the map, starting from `guess`, minimising the
  // point-to-line residuals plus (pose − guess)ᵀ prior_information (pose − guess).
  // Not const: the kd-tree over the map and the lines are rebuilt after inserts.
  PlanarMatch Match(const std::vector<Eigen::Vector2d>& returns, const Pose2& guess,
                    const Eigen::Matrix3d& prior_information);

  // Adds the returns (base frame) placed at `pose` that have no map return within
  // min_spacing_m (as candidates, or provisionally for a keyframe: see confirm_scans and
  // keyframe_spacing_m); returns how many entered the map.
  size_t Insert(const std::vector<Eigen::Vector2d>& returns, const Pose2& pose);

 private:
  struct Impl;
  PlanarLaserOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hybridmap::mapping

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_PLANAR_LASER_H_
