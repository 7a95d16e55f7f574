#include "mapping/testing/floor_plan.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace hybridmap::mapping::testing {
namespace {

using Segment = FloorPlan::Segment;

// Distance along the ray o + t d to the segment, or +inf.
float RayHit(const Eigen::Vector2f& o, const Eigen::Vector2f& d, const Segment& s) {
  const Eigen::Vector2f e = s.b - s.a;
  const float denom = d.x() * e.y() - d.y() * e.x();
  if (std::abs(denom) < 1e-9f) return std::numeric_limits<float>::infinity();
  const Eigen::Vector2f w = s.a - o;
  const float t = (w.x() * e.y() - w.y() * e.x()) / denom;
  const float u = (w.x() * d.y() - w.y() * d.x()) / denom;
  if (t <= 0.0f || u < 0.0f || u > 1.0f) return std::numeric_limits<float>::infinity();
  return t;
}

float DistanceToSegment(const Eigen::Vector2f& p, const Segment& s) {
  const Eigen::Vector2f e = s.b - s.a;
  const float t = std::clamp((p - s.a).dot(e) / std::max(e.squaredNorm(), 1e-12f), 0.0f, 1.0f);
  return (s.a + t * e - p).norm();
}

// The closed outline through `corners`, as walls.
void AddOutline(const std::vector<Eigen::Vector2f>& corners, std::vector<Segment>* walls) {
  for (size_t i = 0; i < corners.size(); ++i) {
    walls->push_back({corners[i], corners[(i + 1) % corners.size()]});
  }
}

// An axis-aligned box (furniture) from its lower corner and size.
void AddBox(float x, float y, float w, float h, std::vector<Segment>* walls) {
  AddOutline({{x, y}, {x + w, y}, {x + w, y + h}, {x, y + h}}, walls);
}

}  // namespace

std::vector<Eigen::Vector2f> FloorPlan::Structure(float step_m) const {
  std::vector<Eigen::Vector2f> out;
  for (const Segment& s : walls) {
    const int n = std::max(1, static_cast<int>(std::ceil((s.b - s.a).norm() / step_m)));
    for (int i = 0; i <= n; ++i) out.push_back(s.a + (s.b - s.a) * (static_cast<float>(i) / n));
  }
  return out;
}

std::vector<Eigen::Vector2f> FloorPlan::Seen(float step_m) const {
  std::vector<Eigen::Vector2f> out;
  for (const Eigen::Vector4f& f : floors) {
    const int nx = static_cast<int>((f[2] - f[0]) / step_m) + 1;
    const int ny = static_cast<int>((f[3] - f[1]) / step_m) + 1;
    for (int i = 0; i < nx * ny; ++i) {
      out.emplace_back(f[0] + static_cast<float>(i % nx) * step_m,
                       f[1] + static_cast<float>(i / nx) * step_m);
    }
  }
  return out;
}

std::vector<Eigen::Vector2f> FloorPlan::Scan(double x, double y, double yaw, float max_range_m,
                                             float angular_step_rad, float noise_m,
                                             uint32_t seed) const {
  std::mt19937 rng(seed);
  std::normal_distribution<float> noise(0.0f, noise_m);
  const Eigen::Vector2f origin(static_cast<float>(x), static_cast<float>(y));
  const int rays = static_cast<int>(std::round(2.0 * M_PI / angular_step_rad));
  std::vector<Eigen::Vector2f> out;
  for (int i = 0; i < rays; ++i) {
    const float local = static_cast<float>(i) * angular_step_rad;
    const float world = local + static_cast<float>(yaw);
    const Eigen::Vector2f d(std::cos(world), std::sin(world));
    float range = std::numeric_limits<float>::infinity();
    for (const Segment& s : walls) range = std::min(range, RayHit(origin, d, s));
    if (range > max_range_m) continue;
    range += noise(rng);
    out.emplace_back(range * std::cos(local), range * std::sin(local));
  }
  return out;
}

bool FloorPlan::Free(const Eigen::Vector2f& p, float clearance_m) const {
  const bool on_floor = std::any_of(floors.begin(), floors.end(), [&](const Eigen::Vector4f& f) {
    return p.x() > f[0] && p.y() > f[1] && p.x() < f[2] && p.y() < f[3];
  });
  return on_floor && std::all_of(walls.begin(), walls.end(), [&](const Segment& s) {
           return DistanceToSegment(p, s) >= clearance_m;
         });
}

Eigen::Vector2f FloorPlan::RandomFree(float clearance_m, std::mt19937* rng) const {
  Eigen::Vector2f lo = floors.front().head<2>();
  Eigen::Vector2f hi = floors.front().tail<2>();
  for (const Eigen::Vector4f& f : floors) {
    lo = lo.cwiseMin(f.head<2>());
    hi = hi.cwiseMax(f.tail<2>());
  }
  std::uniform_real_distribution<float> ux(lo.x(), hi.x());
  std::uniform_real_distribution<float> uy(lo.y(), hi.y());
  for (;;) {
    const Eigen::Vector2f p(ux(*rng), uy(*rng));
    if (Free(p, clearance_m)) return p;
  }
}

FloorPlan LShapedRoom() {
  FloorPlan plan;
  AddOutline({{0, 0}, {12, 0}, {12, 5}, {5, 5}, {5, 11}, {0, 11}}, &plan.walls);
  AddBox(8.0f, 2.0f, 1.0f, 1.0f, &plan.walls);         // a box
  AddBox(2.0f, 7.5f, 0.3f, 0.3f, &plan.walls);         // a pillar
  AddBox(0.0f, 9.5f, 0.6f, 1.2f, &plan.walls);         // a cabinet against the west wall
  plan.walls.push_back({{7.0f, 0.0f}, {7.0f, 1.5f}});  // a stub wall
  plan.floors = {{0, 0, 12, 5}, {0, 5, 5, 11}};
  return plan;
}

FloorPlan TwoIdenticalRooms(float offset_m) {
  FloorPlan plan;
  for (const float ox : {0.0f, offset_m}) {
    AddOutline({{ox, 0}, {ox + 6, 0}, {ox + 6, 4}, {ox, 4}}, &plan.walls);
    AddBox(ox + 1.0f, 2.6f, 1.2f, 0.6f, &plan.walls);
    AddBox(ox + 4.5f, 0.5f, 0.4f, 0.4f, &plan.walls);
    plan.walls.push_back({{ox + 3.0f, 4.0f}, {ox + 3.0f, 3.0f}});
    plan.floors.emplace_back(ox, 0, ox + 6, 4);
  }
  return plan;
}

FloorPlan LabSizedFloor() {
  FloorPlan plan;
  AddOutline({{0, 0}, {40, 0}, {40, 20}, {0, 20}}, &plan.walls);
  // The corridor y ∈ [8, 11] between two walls, with a 1 m door into every room.
  const float south_doors[] = {3.0f, 16.0f, 24.5f, 36.0f};
  const float north_doors[] = {5.5f, 12.0f, 22.0f, 33.0f};
  float x = 0.0f;
  for (const float door : south_doors) {
    plan.walls.push_back({{x, 8.0f}, {door, 8.0f}});
    x = door + 1.0f;
  }
  plan.walls.push_back({{x, 8.0f}, {40.0f, 8.0f}});
  x = 0.0f;
  for (const float door : north_doors) {
    plan.walls.push_back({{x, 11.0f}, {door, 11.0f}});
    x = door + 1.0f;
  }
  plan.walls.push_back({{x, 11.0f}, {40.0f, 11.0f}});
  // Rooms of different widths (9, 12, 10, 9 m south; 7.5, 11.5, 9.5, 11.5 m north).
  for (const float wx : {9.0f, 21.0f, 31.0f}) plan.walls.push_back({{wx, 0.0f}, {wx, 8.0f}});
  for (const float wx : {7.5f, 19.0f, 28.5f}) plan.walls.push_back({{wx, 11.0f}, {wx, 20.0f}});
  AddBox(2.0f, 1.0f, 2.0f, 0.8f, &plan.walls);
  AddBox(14.0f, 4.0f, 1.5f, 1.5f, &plan.walls);
  AddBox(23.0f, 1.0f, 0.6f, 3.0f, &plan.walls);
  AddBox(33.0f, 5.0f, 3.0f, 1.0f, &plan.walls);
  AddBox(3.0f, 15.0f, 1.0f, 1.0f, &plan.walls);
  AddBox(11.0f, 17.5f, 4.0f, 0.7f, &plan.walls);
  AddBox(21.0f, 13.0f, 0.5f, 0.5f, &plan.walls);
  AddBox(30.0f, 14.0f, 2.5f, 1.2f, &plan.walls);
  AddBox(36.0f, 18.0f, 1.5f, 1.0f, &plan.walls);
  AddBox(6.5f, 5.5f, 0.8f, 2.5f, &plan.walls);
  AddBox(18.0f, 0.0f, 3.0f, 0.6f, &plan.walls);
  AddBox(27.0f, 6.0f, 0.5f, 0.5f, &plan.walls);
  AddBox(37.5f, 1.0f, 0.6f, 0.6f, &plan.walls);
  AddBox(0.0f, 12.0f, 0.6f, 2.0f, &plan.walls);
  AddBox(24.0f, 18.5f, 1.2f, 1.5f, &plan.walls);
  AddBox(38.0f, 12.0f, 2.0f, 0.8f, &plan.walls);
  AddBox(17.0f, 9.3f, 0.4f, 0.4f, &plan.walls);  // bins and a bench in the corridor
  AddBox(6.0f, 8.0f, 0.3f, 0.3f, &plan.walls);
  AddBox(28.0f, 10.4f, 1.6f, 0.6f, &plan.walls);
  plan.floors = {{0, 0, 40, 20}};
  return plan;
}

}  // namespace hybridmap::mapping::testing
