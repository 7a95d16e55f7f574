#include "sim/motion.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace hybridmap::sim {

using core::WrapAngle;

core::Pose Pose2D::To3D() const {
  core::Pose p;
  p.translation = Eigen::Vector3d(x, y, 0.0);
  p.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()));
  return p;
}

PathFollower::PathFollower(std::vector<Eigen::Vector2d> path) : path_(std::move(path)) {
  cumulative_.push_back(0.0);
  for (size_t i = 1; i < path_.size(); ++i) {
    cumulative_.push_back(cumulative_.back() + (path_[i] - path_[i - 1]).norm());
  }
}

Eigen::Vector2d PathFollower::PointAt(double s) const {
  if (path_.size() == 1) return path_[0];
  const auto it = std::upper_bound(cumulative_.begin(), cumulative_.end(), s);
  size_t i = static_cast<size_t>(std::distance(cumulative_.begin(), it));
  i = std::clamp<size_t>(i, 1, path_.size() - 1);
  const double seg = cumulative_[i] - cumulative_[i - 1];
  const double a = seg > 0.0 ? std::clamp((s - cumulative_[i - 1]) / seg, 0.0, 1.0) : 0.0;
  return path_[i - 1] + a * (path_[i] - path_[i - 1]);
}

Pose2D PathFollower::At(double s) const {
  s = std::clamp(s, 0.0, length_m());
  const Eigen::Vector2d p = PointAt(s);
  // Heading: direction between points a window behind and ahead, kept inside the route.
  double back = std::max(0.0, s - kHeadingWindowM);
  double ahead = std::min(length_m(), s + kHeadingWindowM);
  if (ahead - back < 1e-6) {
    back = std::max(0.0, ahead - 2.0 * kHeadingWindowM);
  }
  const Eigen::Vector2d d = PointAt(ahead) - PointAt(back);
  return {p.x(), p.y(), d.norm() > 1e-9 ? std::atan2(d.y(), d.x()) : 0.0};
}

RouteMotion::RouteMotion(PathFollower path, std::vector<Knot> knots)
    : path_(std::move(path)), knots_(std::move(knots)) {}

Pose2D RouteMotion::At(int64_t stamp_ns) const {
  const auto later =
      std::upper_bound(knots_.begin(), knots_.end(), stamp_ns,
                       [](int64_t stamp, const Knot& knot) { return stamp < knot.stamp_ns; });
  if (later == knots_.begin()) return path_.At(knots_.front().s_m);
  if (later == knots_.end()) return path_.At(knots_.back().s_m);
  const Knot& a = *(later - 1);
  const Knot& b = *later;
  const double f =
      static_cast<double>(stamp_ns - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
  return path_.At(a.s_m + f * (b.s_m - a.s_m));
}

OdometrySimulator::OdometrySimulator(const OdometryOptions& options, const Pose2D& start,
                                     uint64_t seed)
    : options_(options), pose_(start), rng_(seed), slip_rng_(seed ^ 0x5d1b5eedULL) {
  std::bernoulli_distribution coin(0.5);
  scale_sign_ = coin(rng_) ? 1.0 : -1.0;
  yaw_sign_ = coin(rng_) ? 1.0 : -1.0;
  const double c = std::cos(start.yaw_rad), s = std::sin(start.yaw_rad);
  pose_.x += c * options_.start_offset_x_m - s * options_.start_offset_y_m;
  pose_.y += s * options_.start_offset_x_m + c * options_.start_offset_y_m;
  pose_.yaw_rad = WrapAngle(pose_.yaw_rad + options_.start_offset_yaw_rad);
  if (options_.slip_every_m > 0.0) {
    next_slip_m_ = std::exponential_distribution<double>(1.0 / options_.slip_every_m)(slip_rng_);
  }
}

Pose2D OdometrySimulator::Step(const Pose2D& from, const Pose2D& to) {
  // True increment in the frame of `from`.
  const double c = std::cos(from.yaw_rad), s = std::sin(from.yaw_rad);
  const double gx = to.x - from.x, gy = to.y - from.y;
  double dx = c * gx + s * gy;
  double dy = -s * gx + c * gy;
  double dyaw = WrapAngle(to.yaw_rad - from.yaw_rad);
  const double d = std::hypot(dx, dy);
  std::normal_distribution<double> unit(0.0, 1.0);
  const double scale = 1.0 + scale_sign_ * options_.scale_error;
  const double sigma_t = options_.trans_noise_m_per_sqrt_m * std::sqrt(d);
  const double sigma_r = options_.yaw_noise_rad_per_sqrt_m * std::sqrt(d);
  // Draw all three every step so the stream does not depend on the motion.
  const double nx = unit(rng_), ny = unit(rng_), nr = unit(rng_);
  dx = dx * scale + sigma_t * nx;
  dy = dy * scale + sigma_t * ny;
  dyaw = dyaw * (1.0 + options_.rot_scale_error) + yaw_sign_ * options_.yaw_drift_rad_per_m * d +
         sigma_r * nr;
  // Compose the measured increment onto the odometry pose.
  const double co = std::cos(pose_.yaw_rad), so = std::sin(pose_.yaw_rad);
  pose_.x += co * dx - so * dy;
  pose_.y += so * dx + co * dy;
  pose_.yaw_rad = WrapAngle(pose_.yaw_rad + dyaw);
  driven_m_ += d;
  while (options_.slip_every_m > 0.0 && driven_m_ >= next_slip_m_) {
    std::uniform_real_distribution<double> angle(-M_PI, M_PI);
    std::bernoulli_distribution coin(0.5);
    const double direction = angle(slip_rng_);
    pose_.x += options_.slip_m * std::cos(direction);
    pose_.y += options_.slip_m * std::sin(direction);
    pose_.yaw_rad = WrapAngle(pose_.yaw_rad + (coin(slip_rng_) ? 1.0 : -1.0) * options_.slip_rad);
    next_slip_m_ += std::exponential_distribution<double>(1.0 / options_.slip_every_m)(slip_rng_);
    ++slips_;
  }
  return pose_;
}

}  // namespace hybridmap::sim
