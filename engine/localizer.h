// Global localisation against a stored map, without gRPC (Query.Localize's engine side): the
// planar projections of a map's points and of a scan that mapping::GlobalSearch matches, and a
// bounded cache of the map grids per (map, points content): versions that change only other
// layers (the hybrid pass commits its own) share one grid.
//
// Heights: a map's floor is the map frame's z = 0 plane and a scan's base frame is
// gravity-aligned with z = 0 on the floor (a ground robot). Vertical structure is what lies in
// the registrar's correlative band above the floor (ScanRegistrarOptions::correlative_min/
// max_height_m: walls, furniture, pillars, not the floor or the ceiling); the map's known space
// is every map point. A planar laser's returns are structure as they are.
//
// Thread safety: the projections are pure; GlobalGridCache is internally synchronised. Two calls
// that miss the cache for the same map content at once both build the grid (the second Put
// replaces the first); nothing waits on a build.
#ifndef HYBRIDMAP_ENGINE_LOCALIZER_H_
#define HYBRIDMAP_ENGINE_LOCALIZER_H_

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <list>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"
#include "core/point_cloud.h"
#include "core/pose.h"
#include "mapping/geometry/global_search.h"

namespace hybridmap::engine {

struct LocalizerOptions {
  mapping::GlobalSearchOptions search;  // max_nodes = mapping::kServerSearchMaxNodes
  double min_height_m;                  // structure band above the floor; the registrar's defaults
  double max_height_m;
  // Scan points farther than this from the base are dropped (beyond any indoor sensor's range;
  // far points would only make the heading step finer and the call slower).
  double max_range_m = 40.0;
  size_t cached_grids = 4;  // (map, points content) grids kept, least recently used dropped
  LocalizerOptions();
};

// The map's points (map frame) projected: structure (z in the band) and seen (every point).
struct MapProjection {
  std::vector<Eigen::Vector2f> structure;
  std::vector<Eigen::Vector2f> seen;
  void Add(const core::PointCloud& cloud, const LocalizerOptions& options);
};

// A scan's structure in its base frame, projected: `cloud` in the sensor frame, mapped by
// `extrinsic` (base ← sensor); `planar`: every point (a horizontal 2D laser), else the points in
// the height band. Non-finite points and points beyond max_range_m are dropped.
std::vector<Eigen::Vector2f> ProjectScan(const core::PointCloud& cloud, const core::Pose& extrinsic,
                                         bool planar, const LocalizerOptions& options);

// The content key of a map's points at a version: a hash of its LOD 0 points tiles' keys and
// content hashes (storage::TileInfo), in the order given.
struct PointsTile {
  int32_t ix = 0;
  int32_t iy = 0;
  int32_t iz = 0;
  uint64_t content_hash = 0;
};
uint64_t PointsContentKey(const std::vector<PointsTile>& tiles);

class GlobalGridCache {
 public:
  explicit GlobalGridCache(size_t capacity) : capacity_(capacity) {}
  // The grid of (map, content key), or null.
  std::shared_ptr<const mapping::GlobalGrid> Get(const std::string& map, uint64_t content);
  void Put(const std::string& map, uint64_t content,
           std::shared_ptr<const mapping::GlobalGrid> grid);
  // Drops every grid of `map` (it was deleted).
  void Forget(const std::string& map);

 private:
  using Entry =
      std::pair<std::pair<std::string, uint64_t>, std::shared_ptr<const mapping::GlobalGrid>>;
  const size_t capacity_;
  absl::Mutex mu_;
  std::list<Entry> entries_ ABSL_GUARDED_BY(mu_);  // most recently used first
};

}  // namespace hybridmap::engine

#endif  // HYBRIDMAP_ENGINE_LOCALIZER_H_
