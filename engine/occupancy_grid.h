// A 2D occupancy grid from map points and sensor positions (GetOccupancyGrid): pure geometry,
// no I/O.
//
// Rule (docs/query.md): a cell holding at least one point with min_z <= z <= max_z is occupied.
// Free space by ray casting: from every sensor position inside the grid, rays are cast in all
// directions (angular step ≈ resolution / max_range, so neighbouring rays are about a cell apart
// at full range) cell by cell (Amanatides–Woo traversal); a ray that reaches an occupied cell
// within max_range marks every cell it crossed before it free; a ray that meets nothing within
// max_range marks nothing (no return: the space may be out of the sensor's view). Every other
// cell is unknown. Cells never change from occupied to free.
#ifndef HYBRIDMAP_ENGINE_OCCUPANCY_GRID_H_
#define HYBRIDMAP_ENGINE_OCCUPANCY_GRID_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

namespace hybridmap::engine {

// ROS nav_msgs/OccupancyGrid cell values.
inline constexpr int8_t kCellFree = 0;
inline constexpr int8_t kCellOccupied = 100;
inline constexpr int8_t kCellUnknown = -1;

struct GridSpec {
  double origin_x = 0.0;  // map-frame corner of cell (0, 0), metres
  double origin_y = 0.0;
  double resolution_m = 0.05;
  uint32_t width = 0;   // cells along x
  uint32_t height = 0;  // cells along y
  double min_z = 0.0;   // obstacle band, metres
  double max_z = 0.0;
  double max_range_m = 10.0;
};

class OccupancyGridBuilder {
 public:
  explicit OccupancyGridBuilder(const GridSpec& spec);

  // Marks the cell of `p` occupied when p lies in the grid and in the z band.
  void AddPoint(const Eigen::Vector3f& p);
  // Casts rays from `sensor` (x, y used) when it lies in the grid; call after every AddPoint.
  void CastFrom(const Eigen::Vector3d& sensor);

  // True when (x, y) lies in the grid (CastFrom casts only from such positions).
  bool Contains(double x, double y) const;
  // Upper bound of the cells one CastFrom visits: rays × min(range, grid diagonal) in cells.
  double RayCellsPerPosition() const;

  const GridSpec& spec() const { return spec_; }
  // Row-major from the lower-left cell, x along a row.
  const std::vector<int8_t>& cells() const { return cells_; }
  uint64_t occupied() const { return occupied_; }
  uint64_t free() const;

 private:
  bool CellOf(double x, double y, int64_t* cx, int64_t* cy) const;
  int RayCount() const;
  void CastRay(double x0, double y0, double dx, double dy);

  const GridSpec spec_;
  std::vector<int8_t> cells_;
  std::vector<int64_t> ray_cells_;  // scratch: cells crossed by the current ray
  uint64_t occupied_ = 0;
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_OCCUPANCY_GRID_H_
