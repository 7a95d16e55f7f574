// Robot motion in the plane: following a route, and odometry that drifts from the truth.
#ifndef HYBRIDMAP_SIM_MOTION_H_
#define HYBRIDMAP_SIM_MOTION_H_

#include <Eigen/Core>
#include <Eigen/Geometry>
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

// Odometry error model. Each run draws a sign for a systematic scale error and a systematic yaw
// drift (so the defaults give about 2 % of distance and 1°/m), plus a random walk whose variance
// grows with distance (independent of how finely the motion is stepped).
struct OdometryOptions {
  double scale_error = 0.02;                  // fraction of distance travelled
  double yaw_drift_rad_per_m = M_PI / 180.0;  // 1°/m
  double trans_noise_m_per_sqrt_m = 0.005;    // σ of the random walk after 1 m
  double yaw_noise_rad_per_sqrt_m = 0.002;
  double rot_scale_error = 0.0;  // fraction of the true rotation
};

class OdometrySimulator {
 public:
  // Odometry starts at the true pose `start` (so the map frame is the ground-truth frame).
  OdometrySimulator(const OdometryOptions& options, const Pose2D& start, uint64_t seed);
  // Advances by the true motion from `true_from` to `true_to`; returns the odometry pose.
  Pose2D Step(const Pose2D& true_from, const Pose2D& true_to);
  const Pose2D& pose() const { return pose_; }
  double scale_sign() const { return scale_sign_; }
  double yaw_sign() const { return yaw_sign_; }

 private:
  OdometryOptions options_;
  Pose2D pose_;
  std::mt19937_64 rng_;
  double scale_sign_ = 1.0;
  double yaw_sign_ = 1.0;
};

}  // namespace hybridmap::sim

#endif  // HYBRIDMAP_SIM_MOTION_H_
