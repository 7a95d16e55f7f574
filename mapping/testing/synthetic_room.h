// A synthetic room with known ground truth for tests and benchmarks: axis-aligned walls, floor and
// ceiling, boxes and pillars, ray-cast analytically as an LMS200 stop or an SR4000 frame would see
// them, plus an odometry drift model. Plain Eigen; deterministic for a given seed.
#ifndef HYBRIDMAP_MAPPING_TESTING_SYNTHETIC_ROOM_H_
#define HYBRIDMAP_MAPPING_TESTING_SYNTHETIC_ROOM_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/point_cloud.h"
#include "core/pose.h"

namespace hybridmap::mapping::testing {

struct Box {
  Eigen::Vector3d min;
  Eigen::Vector3d max;
};
struct Pillar {  // vertical cylinder
  Eigen::Vector2d center;
  double radius_m = 0.2;
  double z_max_m = 1.0;
};

struct Room {
  Eigen::Vector3d min{0.0, 0.0, 0.0};
  Eigen::Vector3d max{8.0, 6.0, 2.8};
  std::vector<Box> boxes;
  std::vector<Pillar> pillars;
  // Distance along the unit ray from `origin` (inside the room) to the first surface.
  double Cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) const;
};
// 8 × 6 × 2.8 m with a table-like box, cabinets and two pillars: no symmetry registration could
// slide along.
Room MakeLabRoom();

struct SensorModel {
  double azimuth_min_rad = 0.0;
  double azimuth_max_rad = 0.0;
  double azimuth_step_rad = 0.0;
  double elevation_min_rad = 0.0;
  double elevation_max_rad = 0.0;
  double elevation_step_rad = 0.0;
  double max_range_m = 30.0;
  double range_noise_m = 0.005;   // Gaussian σ along the ray
  double outlier_fraction = 0.0;  // returns replaced by a uniform range in (0.3, true range)
  double nan_fraction = 0.0;      // returns replaced by NaN (missing)
  double far_fraction = 0.0;      // returns replaced by a range beyond max_range_m
};
// A rotating LMS200 stop: 360° × (−60°, 80°), 1° × 0.5°.
SensorModel Lms200Stop();
// An SR4000 frame: 176 × 144 pixels, 43.6° × 34.6°, 10 m, 1 cm noise.
SensorModel Sr4000Frame();

// A scan in the sensor frame (x forward, y left, z up) from `sensor` (map ← sensor).
core::PointCloud ScanRoom(const Room& room, const core::Pose& sensor, const SensorModel& model,
                          uint32_t seed);

struct DriftModel {
  double distance_scale_error = 0.02;                           // 2 % of distance travelled
  double yaw_drift_rad_per_m = 1.0 * 3.14159265358979 / 180.0;  // 1°/m
};
// Odometry of a ground-truth trajectory (map ← base): starts at truth[0], then integrates each
// step's motion with its translation scaled and its yaw drifting by distance.
std::vector<core::Pose> DriftOdometry(const std::vector<core::Pose>& truth,
                                      const DriftModel& drift);

core::Pose PlanarPose(double x, double y, double yaw_rad, double z = 0.0);

}  // namespace hybridmap::mapping::testing

#endif  // HYBRIDMAP_MAPPING_TESTING_SYNTHETIC_ROOM_H_
