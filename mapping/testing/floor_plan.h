// A 2D floor plan with known ground truth for the planar searches' tests and benchmarks: wall
// segments, the floor's rectangles (what a map has seen), and a 360° planar laser ray-cast
// against the walls. Plain Eigen; deterministic for a given seed.
#ifndef HYBRIDMAP_MAPPING_TESTING_FLOOR_PLAN_H_
#define HYBRIDMAP_MAPPING_TESTING_FLOOR_PLAN_H_

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <vector>

namespace hybridmap::mapping::testing {

struct FloorPlan {
  struct Segment {
    Eigen::Vector2f a, b;
  };
  std::vector<Segment> walls;
  std::vector<Eigen::Vector4f> floors;  // (min x, min y, max x, max y), metres

  // Points every step_m along every wall (the map's vertical structure).
  std::vector<Eigen::Vector2f> Structure(float step_m) const;
  // Points on a step_m lattice over every floor rectangle (the map's seen space).
  std::vector<Eigen::Vector2f> Seen(float step_m) const;
  // What a 360° planar laser at (x, y, yaw) sees: the first wall along each ray (every
  // angular_step_rad, up to max_range_m, range noise σ noise_m), in the laser's frame.
  std::vector<Eigen::Vector2f> Scan(double x, double y, double yaw, float max_range_m,
                                    float angular_step_rad, float noise_m, uint32_t seed) const;
  // Whether (x, y) is on a floor at least clearance_m from every wall.
  bool Free(const Eigen::Vector2f& p, float clearance_m) const;
  // A uniformly random Free position (rejection sampling).
  Eigen::Vector2f RandomFree(float clearance_m, std::mt19937* rng) const;
};

// An L-shaped room (12 × 5 m and 5 × 6 m arms) with a pillar, a box, a stub wall and a cabinet:
// no symmetry.
FloorPlan LShapedRoom();
// Two closed 6 × 4 m rooms, identical inside (an asymmetric interior), the second `offset_m`
// along x from the first.
FloorPlan TwoIdenticalRooms(float offset_m);
// A 40 × 20 m floor: a corridor, eight rooms with doors, furniture; the size of the lab scene.
FloorPlan LabSizedFloor();

}  // namespace hybridmap::mapping::testing

#endif  // HYBRIDMAP_MAPPING_TESTING_FLOOR_PLAN_H_
