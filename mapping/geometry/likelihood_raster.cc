#include "mapping/geometry/likelihood_raster.h"

#include <algorithm>
#include <cmath>

namespace hybridmap::mapping::internal {
namespace {

// The likelihood splat (and the raster's margin) reaches this many σ: exp(−3²/2) ≈ 1 % beyond.
constexpr double kLikelihoodReachSigmas = 3.0;
// Cells of margin beyond the splats' reach around the points.
constexpr float kMarginCells = 2.0f;

// Splats a disc (known space) or a Gaussian (likelihood; max, not sum: a dense wall is not more
// likely than a sparse one) around each point of `points` on the raster's cells: apply(cell
// index, squared distance in cells) for every cell within radius_m of the point's cell. Both are
// idempotent per centre cell, so a cell is splatted once however many points fall into it (a
// wall's points at every height: the submap's 3D points project onto far fewer 2D cells).
// `centred`: scratch, the centre cells done.
template <typename Apply>
void Splat(const LikelihoodRaster& raster, const std::vector<Eigen::Vector2f>& points,
           double radius_m, std::vector<uint8_t>* centred, Apply&& apply) {
  const int radius = static_cast<int>(std::ceil(radius_m * raster.inv_resolution));
  const int width = raster.width;
  const int height = raster.height;
  centred->assign(static_cast<size_t>(width) * static_cast<size_t>(height), 0);
  for (const Eigen::Vector2f& p : points) {
    const Eigen::Vector2i cell = raster.Cell(p);
    if (raster.Inside(cell)) {
      uint8_t& done = (*centred)[raster.IndexOf(cell)];
      if (done != 0) continue;
      done = 1;
    }
    for (int dy = -radius; dy <= radius; ++dy) {
      const int y = cell.y() + dy;
      if (y < 0 || y >= height) continue;
      for (int dx = -radius; dx <= radius; ++dx) {
        const int x = cell.x() + dx;
        if (x < 0 || x >= width || dx * dx + dy * dy > radius * radius) continue;
        apply(static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x),
              dx * dx + dy * dy);
      }
    }
  }
}

}  // namespace

LikelihoodRaster BuildLikelihoodRaster(const std::vector<Eigen::Vector2f>& structure,
                                       const std::vector<Eigen::Vector2f>& seen,
                                       double resolution_m, double sigma_m, double known_radius_m) {
  LikelihoodRaster raster;
  if (structure.empty()) return raster;
  const float resolution = static_cast<float>(resolution_m);
  raster.inv_resolution = 1.0f / resolution;
  Eigen::Vector2f lo = structure.front();
  Eigen::Vector2f hi = structure.front();
  for (const std::vector<Eigen::Vector2f>* points : {&structure, &seen}) {
    for (const Eigen::Vector2f& p : *points) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  const float margin =
      static_cast<float>(std::max(kLikelihoodReachSigmas * sigma_m, known_radius_m)) +
      kMarginCells * resolution;
  raster.origin = lo - Eigen::Vector2f::Constant(margin);
  const Eigen::Vector2f extent = hi - lo + Eigen::Vector2f::Constant(2.0f * margin);
  const double cells =
      std::ceil(extent.x() * raster.inv_resolution) * std::ceil(extent.y() * raster.inv_resolution);
  if (!(cells <= kMaxRasterCells)) return raster;
  raster.width = static_cast<int>(std::ceil(extent.x() * raster.inv_resolution)) + 1;
  raster.height = static_cast<int>(std::ceil(extent.y() * raster.inv_resolution)) + 1;
  const size_t size = static_cast<size_t>(raster.width) * static_cast<size_t>(raster.height);

  std::vector<uint8_t> centred;
  raster.known.assign(size, 0);
  for (const std::vector<Eigen::Vector2f>* points : {&seen, &structure}) {
    Splat(raster, *points, known_radius_m, &centred, [&](size_t i, int) { raster.known[i] = 1; });
  }
  raster.likelihood.assign(size, 0.0f);
  const double inv_two_sigma_sq = 1.0 / (2.0 * sigma_m * sigma_m);
  const double cell_sq = resolution_m * resolution_m;
  Splat(raster, structure, kLikelihoodReachSigmas * sigma_m, &centred, [&](size_t i, int d_sq) {
    raster.likelihood[i] = std::max(
        raster.likelihood[i], static_cast<float>(std::exp(-d_sq * cell_sq * inv_two_sigma_sq)));
  });
  return raster;
}

std::vector<uint8_t> NearMask(const LikelihoodRaster& raster,
                              const std::vector<Eigen::Vector2f>& points, double radius_m) {
  std::vector<uint8_t> near(raster.known.size(), 0);
  std::vector<uint8_t> centred;
  Splat(raster, points, radius_m, &centred, [&](size_t i, int) { near[i] = 1; });
  return near;
}

}  // namespace hybridmap::mapping::internal
