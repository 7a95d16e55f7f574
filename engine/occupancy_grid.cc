#include "engine/occupancy_grid.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace hybridmap::engine {

OccupancyGridBuilder::OccupancyGridBuilder(const GridSpec& spec)
    : spec_(spec), cells_(static_cast<size_t>(spec.width) * spec.height, kCellUnknown) {}

bool OccupancyGridBuilder::CellOf(double x, double y, int64_t* cx, int64_t* cy) const {
  const double fx = std::floor((x - spec_.origin_x) / spec_.resolution_m);
  const double fy = std::floor((y - spec_.origin_y) / spec_.resolution_m);
  if (!(fx >= 0 && fy >= 0 && fx < spec_.width && fy < spec_.height)) return false;
  *cx = static_cast<int64_t>(fx);
  *cy = static_cast<int64_t>(fy);
  return true;
}

void OccupancyGridBuilder::AddPoint(const Eigen::Vector3f& p) {
  if (p.z() < spec_.min_z || p.z() > spec_.max_z) return;
  int64_t cx = 0, cy = 0;
  if (!CellOf(p.x(), p.y(), &cx, &cy)) return;
  int8_t& cell = cells_[static_cast<size_t>(cy * spec_.width + cx)];
  if (cell != kCellOccupied) {
    cell = kCellOccupied;
    ++occupied_;
  }
}

namespace {
constexpr double kTwoPi = 6.283185307179586;
}  // namespace

bool OccupancyGridBuilder::Contains(double x, double y) const {
  int64_t cx = 0, cy = 0;
  return CellOf(x, y, &cx, &cy);
}

int OccupancyGridBuilder::RayCount() const {
  const double step = spec_.resolution_m / std::max(spec_.max_range_m, spec_.resolution_m);
  return std::clamp(static_cast<int>(std::ceil(kTwoPi / step)), 8, 1 << 16);
}

double OccupancyGridBuilder::RayCellsPerPosition() const {
  const double range_cells = std::min(spec_.max_range_m / spec_.resolution_m,
                                      static_cast<double>(spec_.width) + spec_.height);
  return RayCount() * (range_cells + 1.0);
}

void OccupancyGridBuilder::CastFrom(const Eigen::Vector3d& sensor) {
  int64_t cx = 0, cy = 0;
  if (!CellOf(sensor.x(), sensor.y(), &cx, &cy)) return;
  const int rays = RayCount();
  for (int i = 0; i < rays; ++i) {
    const double angle = kTwoPi * i / rays;
    CastRay(sensor.x(), sensor.y(), std::cos(angle), std::sin(angle));
  }
}

// Amanatides & Woo: visit the cells along (x0, y0) + t·(dx, dy), t in [0, max_range].
void OccupancyGridBuilder::CastRay(double x0, double y0, double dx, double dy) {
  const double res = spec_.resolution_m;
  int64_t cx = 0, cy = 0;
  if (!CellOf(x0, y0, &cx, &cy)) return;
  const int step_x = dx > 0 ? 1 : -1;
  const int step_y = dy > 0 ? 1 : -1;
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const double gx = x0 - spec_.origin_x, gy = y0 - spec_.origin_y;
  const double next_x = (static_cast<double>(cx) + (step_x > 0 ? 1 : 0)) * res;
  const double next_y = (static_cast<double>(cy) + (step_y > 0 ? 1 : 0)) * res;
  double t_max_x = dx != 0 ? (next_x - gx) / dx : kInf;
  double t_max_y = dy != 0 ? (next_y - gy) / dy : kInf;
  const double t_delta_x = dx != 0 ? res / std::abs(dx) : kInf;
  const double t_delta_y = dy != 0 ? res / std::abs(dy) : kInf;
  ray_cells_.clear();
  double t = 0.0;
  while (t <= spec_.max_range_m) {
    const size_t index = static_cast<size_t>(cy * spec_.width + cx);
    if (cells_[index] == kCellOccupied) {
      for (const int64_t crossed : ray_cells_) cells_[static_cast<size_t>(crossed)] = kCellFree;
      return;
    }
    ray_cells_.push_back(static_cast<int64_t>(index));
    if (t_max_x < t_max_y) {
      t = t_max_x;
      t_max_x += t_delta_x;
      cx += step_x;
    } else {
      t = t_max_y;
      t_max_y += t_delta_y;
      cy += step_y;
    }
    if (cx < 0 || cy < 0 || cx >= spec_.width || cy >= spec_.height) return;
  }
}

uint64_t OccupancyGridBuilder::free() const {
  return static_cast<uint64_t>(std::count(cells_.begin(), cells_.end(), kCellFree));
}

}  // namespace hybridmap::engine
