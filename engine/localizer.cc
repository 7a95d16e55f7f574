#include "engine/localizer.h"

#include <Eigen/Geometry>
#include <cmath>

#include "core/content_hash.h"
#include "mapping/registration/options.h"

namespace hybridmap::engine {

LocalizerOptions::LocalizerOptions() {
  const mapping::ScanRegistrarOptions registrar;
  min_height_m = registrar.correlative_min_height_m;
  max_height_m = registrar.correlative_max_height_m;
  search.max_nodes = mapping::kServerSearchMaxNodes;
}

void MapProjection::Add(const core::PointCloud& cloud, const LocalizerOptions& options) {
  for (const Eigen::Vector3f& p : cloud.points) {
    if (!p.allFinite()) continue;
    seen.push_back(p.head<2>());
    if (p.z() >= options.min_height_m && p.z() <= options.max_height_m) {
      structure.push_back(p.head<2>());
    }
  }
}

std::vector<Eigen::Vector2f> ProjectScan(const core::PointCloud& cloud, const core::Pose& extrinsic,
                                         bool planar, const LocalizerOptions& options) {
  const Eigen::Isometry3f base_from_sensor = extrinsic.ToIsometry().cast<float>();
  std::vector<Eigen::Vector2f> out;
  out.reserve(cloud.points.size());
  for (const Eigen::Vector3f& p : cloud.points) {
    if (!p.allFinite()) continue;
    const Eigen::Vector3f b = base_from_sensor * p;
    if (b.head<2>().norm() > options.max_range_m) continue;
    if (planar || (b.z() >= options.min_height_m && b.z() <= options.max_height_m)) {
      out.push_back(b.head<2>());
    }
  }
  return out;
}

uint64_t PointsContentKey(const std::vector<PointsTile>& tiles) {
  uint64_t state = core::kFnv1a64Offset;
  for (const PointsTile& t : tiles) {
    const int64_t fields[] = {t.ix, t.iy, t.iz, static_cast<int64_t>(t.content_hash)};
    state = core::Fnv1a64(absl::string_view(reinterpret_cast<const char*>(fields), sizeof(fields)),
                          state);
  }
  return state;
}

std::shared_ptr<const mapping::GlobalGrid> GlobalGridCache::Get(const std::string& map,
                                                                uint64_t content) {
  absl::MutexLock lock(&mu_);
  for (auto it = entries_.begin(); it != entries_.end(); ++it) {
    if (it->first.first == map && it->first.second == content) {
      entries_.splice(entries_.begin(), entries_, it);
      return entries_.front().second;
    }
  }
  return nullptr;
}

void GlobalGridCache::Forget(const std::string& map) {
  absl::MutexLock lock(&mu_);
  entries_.remove_if([&](const Entry& e) { return e.first.first == map; });
}

void GlobalGridCache::Put(const std::string& map, uint64_t content,
                          std::shared_ptr<const mapping::GlobalGrid> grid) {
  absl::MutexLock lock(&mu_);
  entries_.remove_if(
      [&](const Entry& e) { return e.first.first == map && e.first.second == content; });
  entries_.push_front({{map, content}, std::move(grid)});
  while (entries_.size() > capacity_) entries_.pop_back();
}

}  // namespace hybridmap::engine
