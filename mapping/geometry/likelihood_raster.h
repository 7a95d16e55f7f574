// Internal to mapping/geometry: the smoothed 2D likelihood raster of a map's vertical structure
// and its known space, shared by the windowed correlative search (correlative_search.h) and the
// global search (global_search.h). Not part of the library's interface.
//
// The raster covers the bounds of `structure` and `seen` plus a margin (the likelihood's reach
// and known_radius_m, and two cells); cell (i, j) is centred at origin + (i, j) × resolution.
// Likelihood: exp(−d²/2σ²) of the distance d (whole cells) to the nearest structure point's cell,
// within 3σ, else 0. Known: within known_radius_m of a point of `seen` or `structure`.
#ifndef HYBRIDMAP_MAPPING_GEOMETRY_LIKELIHOOD_RASTER_H_
#define HYBRIDMAP_MAPPING_GEOMETRY_LIKELIHOOD_RASTER_H_

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace hybridmap::mapping::internal {

// Rounds half up. Inline: std::lround is a libm call, and this runs per point and pose.
inline int RoundHalfUp(float v) {
  const float shifted = v + 0.5f;
  const int i = static_cast<int>(shifted);
  return static_cast<float>(i) > shifted ? i - 1 : i;
}

struct LikelihoodRaster {
  Eigen::Vector2f origin = Eigen::Vector2f::Zero();
  float inv_resolution = 1.0f;
  int width = 0;  // 0: empty (no structure, or more than kMaxRasterCells cells)
  int height = 0;
  std::vector<uint8_t> known;     // width × height, row-major; 1 where the map has seen space
  std::vector<float> likelihood;  // width × height, in [0, 1], regardless of known

  // Integer cell of a map-frame position (outside the raster too). A translation by whole cells
  // moves the cell by whole cells.
  Eigen::Vector2i Cell(const Eigen::Vector2f& p) const {
    return {RoundHalfUp((p.x() - origin.x()) * inv_resolution),
            RoundHalfUp((p.y() - origin.y()) * inv_resolution)};
  }
  bool Inside(const Eigen::Vector2i& cell) const {
    return cell.x() >= 0 && cell.y() >= 0 && cell.x() < width && cell.y() < height;
  }
  size_t IndexOf(const Eigen::Vector2i& cell) const {
    return static_cast<size_t>(cell.y()) * static_cast<size_t>(width) +
           static_cast<size_t>(cell.x());
  }
};

// A raster larger than this many cells is left empty (the caller reports it).
inline constexpr double kMaxRasterCells = 64.0 * 1024.0 * 1024.0;

LikelihoodRaster BuildLikelihoodRaster(const std::vector<Eigen::Vector2f>& structure,
                                       const std::vector<Eigen::Vector2f>& seen,
                                       double resolution_m, double sigma_m, double known_radius_m);

// 1 for every cell of `raster` within radius_m of a point of `points`, else 0 (width × height,
// row-major).
std::vector<uint8_t> NearMask(const LikelihoodRaster& raster,
                              const std::vector<Eigen::Vector2f>& points, double radius_m);

}  // namespace hybridmap::mapping::internal

#endif  // HYBRIDMAP_MAPPING_GEOMETRY_LIKELIHOOD_RASTER_H_
