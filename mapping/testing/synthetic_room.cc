#include "mapping/testing/synthetic_room.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

namespace hybridmap::mapping::testing {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kDeg = M_PI / 180.0;

// Entry distance of a ray into an axis-aligned box (slab method), kInf when missed.
double CastBox(const Box& box, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double t_near = -kInf;
  double t_far = kInf;
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(d[axis]) < 1e-12) {
      if (o[axis] < box.min[axis] || o[axis] > box.max[axis]) return kInf;
      continue;
    }
    double t0 = (box.min[axis] - o[axis]) / d[axis];
    double t1 = (box.max[axis] - o[axis]) / d[axis];
    if (t0 > t1) std::swap(t0, t1);
    t_near = std::max(t_near, t0);
    t_far = std::min(t_far, t1);
  }
  if (t_near > t_far || t_near <= 1e-6) return kInf;
  return t_near;
}

double CastPillar(const Pillar& pillar, const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  const Eigen::Vector2d oc = o.head<2>() - pillar.center;
  const Eigen::Vector2d d2 = d.head<2>();
  const double a = d2.squaredNorm();
  if (a < 1e-12) return kInf;
  const double b = 2.0 * oc.dot(d2);
  const double c = oc.squaredNorm() - pillar.radius_m * pillar.radius_m;
  const double disc = b * b - 4 * a * c;
  if (disc < 0) return kInf;
  const double t = (-b - std::sqrt(disc)) / (2 * a);
  if (t <= 1e-6) return kInf;
  const double z = o.z() + t * d.z();
  if (z < 0.0 || z > pillar.z_max_m) return kInf;
  return t;
}

}  // namespace

double Room::Cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
  double t = kInf;
  for (int axis = 0; axis < 3; ++axis) {  // the room's inside: exit through a wall
    if (d[axis] > 1e-12) t = std::min(t, (max[axis] - o[axis]) / d[axis]);
    if (d[axis] < -1e-12) t = std::min(t, (min[axis] - o[axis]) / d[axis]);
  }
  for (const Box& box : boxes) t = std::min(t, CastBox(box, o, d));
  for (const Pillar& pillar : pillars) t = std::min(t, CastPillar(pillar, o, d));
  return t;
}

Room MakeLabRoom() {
  Room room;
  room.boxes = {
      {{1.0, 4.0, 0.0}, {2.6, 4.8, 0.75}},  // table
      {{6.9, 0.3, 0.0}, {7.8, 1.0, 1.9}},   // cabinet
      {{0.2, 0.2, 0.0}, {0.8, 1.6, 1.2}},   // shelf
      {{4.5, 2.5, 0.0}, {5.1, 3.0, 0.45}},  // crate
      {{3.0, 5.6, 1.0}, {5.0, 6.0, 1.6}},   // wall-mounted board
      {{5.5, 4.8, 0.0}, {6.2, 5.5, 1.0}},   // desk block
  };
  room.pillars = {{{3.2, 1.5}, 0.18, 2.8}, {{6.0, 3.6}, 0.12, 1.1}};
  return room;
}

SensorModel Lms200Stop() {
  SensorModel model;
  model.azimuth_min_rad = -180.0 * kDeg;
  model.azimuth_max_rad = 180.0 * kDeg;
  model.azimuth_step_rad = 1.0 * kDeg;
  model.elevation_min_rad = -60.0 * kDeg;
  model.elevation_max_rad = 80.0 * kDeg;
  model.elevation_step_rad = 0.5 * kDeg;
  model.max_range_m = 30.0;
  model.range_noise_m = 0.005;
  return model;
}

SensorModel Sr4000Frame() {
  SensorModel model;
  model.azimuth_min_rad = -21.8 * kDeg;
  model.azimuth_max_rad = 21.8 * kDeg;
  model.azimuth_step_rad = 43.6 * kDeg / 175.0;
  model.elevation_min_rad = -17.3 * kDeg;
  model.elevation_max_rad = 17.3 * kDeg;
  model.elevation_step_rad = 34.6 * kDeg / 143.0;
  model.max_range_m = 10.0;
  model.range_noise_m = 0.01;
  return model;
}

core::PointCloud ScanRoom(const Room& room, const core::Pose& sensor, const SensorModel& model,
                          uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, model.range_noise_m);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const Eigen::Matrix3d r = sensor.rotation.toRotationMatrix();
  core::PointCloud cloud;
  const int n_az = static_cast<int>(
      std::floor((model.azimuth_max_rad - model.azimuth_min_rad) / model.azimuth_step_rad + 1e-9));
  const int n_el = static_cast<int>(std::floor(
      (model.elevation_max_rad - model.elevation_min_rad) / model.elevation_step_rad + 1e-9));
  for (int i = 0; i <= n_az; ++i) {
    const double az = model.azimuth_min_rad + i * model.azimuth_step_rad;
    if (i == n_az && az >= M_PI - 1e-9 && model.azimuth_min_rad <= -M_PI + 1e-9) break;
    for (int j = 0; j <= n_el; ++j) {
      const double el = model.elevation_min_rad + j * model.elevation_step_rad;
      const Eigen::Vector3d local(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                  std::sin(el));
      const double t = room.Cast(sensor.translation, r * local);
      if (!(t < model.max_range_m)) continue;
      double range = t + noise(rng);
      const double u = uniform(rng);
      if (u < model.nan_fraction) {
        const float nan = std::numeric_limits<float>::quiet_NaN();
        cloud.points.emplace_back(nan, nan, nan);
        continue;
      }
      if (u < model.nan_fraction + model.outlier_fraction) {
        range = 0.3 + uniform(rng) * (t - 0.3);
      } else if (u < model.nan_fraction + model.outlier_fraction + model.far_fraction) {
        range = model.max_range_m + 1.0 + uniform(rng) * 10.0;
      }
      cloud.points.push_back((local * range).cast<float>());
    }
  }
  return cloud;
}

std::vector<core::Pose> DriftOdometry(const std::vector<core::Pose>& truth,
                                      const DriftModel& drift) {
  std::vector<core::Pose> odometry;
  if (truth.empty()) return odometry;
  odometry.push_back(truth[0]);
  for (size_t i = 1; i < truth.size(); ++i) {
    core::Pose step = truth[i - 1].Inverse() * truth[i];
    const double distance = step.translation.norm();
    step.translation *= 1.0 + drift.distance_scale_error;
    step.rotation = (step.rotation * Eigen::AngleAxisd(drift.yaw_drift_rad_per_m * distance,
                                                       Eigen::Vector3d::UnitZ()))
                        .normalized();
    odometry.push_back(odometry.back() * step);
  }
  return odometry;
}

core::Pose PlanarPose(double x, double y, double yaw_rad, double z) {
  core::Pose pose;
  pose.translation = Eigen::Vector3d(x, y, z);
  pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()));
  return pose;
}

}  // namespace hybridmap::mapping::testing
