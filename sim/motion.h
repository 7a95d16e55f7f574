// Robot motion in the plane: following a route, and odometry that drifts from the truth.
#ifndef HYBRIDMAP_SIM_MOTION_H_
#define HYBRIDMAP_SIM_MOTION_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "core/pose.h"

namespace hybridmap::sim {

struct Pose2D {
  double x = 0.0;
  double y = 0.0;
  double yaw_rad = 0.0;
  // map ← base in 3D (z = 0).
  core::Pose To3D() const;
};

// A polyline route; heading follows the route's direction, averaged over ±kHeadingWindowM so
// the robot turns smoothly through corners.
class PathFollower {
 public:
  static constexpr double kHeadingWindowM = 0.5;
  explicit PathFollower(std::vector<Eigen::Vector2d> path);
  double length_m() const { return cumulative_.back(); }
  Pose2D At(double s_m) const;  // s clamped to [0, length]

 private:
  Eigen::Vector2d PointAt(double s_m) const;
  std::vector<Eigen::Vector2d> path_;
  std::vector<double> cumulative_;
};

// Where a robot truly is at any time stamp: its arc length along a route, linear in time between
// knots (stamp_ns, s_m) in increasing stamp order (driving, or standing where s does not change),
// held before the first knot and after the last. What another robot of a fleet sees.
class RouteMotion {
 public:
  struct Knot {
    int64_t stamp_ns = 0;
    double s_m = 0.0;
  };
  RouteMotion(PathFollower path, std::vector<Knot> knots);  // knots not empty
  Pose2D At(int64_t stamp_ns) const;
  const std::vector<Knot>& knots() const { return knots_; }
  const PathFollower& path() const { return path_; }  // the whole route, as driven

 private:
  PathFollower path_;
  std::vector<Knot> knots_;
};

// Odometry error model. Each run draws a sign for a systematic scale error and a systematic yaw
// drift (so the defaults give about 2 % of distance and 1°/m), plus a random walk whose variance
// grows with distance (independent of how finely the motion is stepped).
struct OdometryOptions {
  double scale_error = 0.02;                  // fraction of distance travelled
  double yaw_drift_rad_per_m = M_PI / 180.0;  // 1°/m
  double trans_noise_m_per_sqrt_m = 0.005;    // σ of the random walk after 1 m
  double yaw_noise_rad_per_sqrt_m = 0.002;
  double rot_scale_error = 0.0;  // fraction of the true rotation
  // Wheel slips: on average one every slip_every_m metres driven (exponential gaps; 0: none),
  // each a jump of slip_m in a random direction and ±slip_rad in yaw (a robot bumping over a
  // threshold or spinning a wheel). Drawn from their own random stream, so a run without slips
  // is unchanged by this option.
  double slip_every_m = 0.0;
  double slip_m = 0.10;
  double slip_rad = 3.0 * M_PI / 180.0;
  // The odometry starts at the true start composed with this offset (in the start's frame): a
  // robot told its map pose roughly (0: exactly).
  double start_offset_x_m = 0.0;
  double start_offset_y_m = 0.0;
  double start_offset_yaw_rad = 0.0;
};

class OdometrySimulator {
 public:
  // Odometry starts at the true pose `start` (so the map frame is the ground-truth frame), moved
  // by the options' start offset.
  OdometrySimulator(const OdometryOptions& options, const Pose2D& start, uint64_t seed);
  // Advances by the true motion from `true_from` to `true_to`; returns the odometry pose.
  Pose2D Step(const Pose2D& true_from, const Pose2D& true_to);
  const Pose2D& pose() const { return pose_; }
  double scale_sign() const { return scale_sign_; }
  int slips() const { return slips_; }
  double yaw_sign() const { return yaw_sign_; }

 private:
  OdometryOptions options_;
  Pose2D pose_;
  std::mt19937_64 rng_;
  std::mt19937_64 slip_rng_;
  double next_slip_m_ = 0.0;  // distance driven at which the next slip happens
  double driven_m_ = 0.0;
  int slips_ = 0;
  double scale_sign_ = 1.0;
  double yaw_sign_ = 1.0;
};

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_MOTION_H_
