#include "mapping/geometry/free_space.h"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/strings/str_cat.h"

namespace hybridmap::mapping {
namespace {

using Key = int64_t;
constexpr int64_t kAxisBits = 21;  // ±1 M voxels per axis: ±104 km at 10 cm
constexpr int64_t kAxisOffset = int64_t{1} << (kAxisBits - 1);
constexpr int64_t kAxisMask = (int64_t{1} << kAxisBits) - 1;
constexpr uint16_t kMaxCount = std::numeric_limits<uint16_t>::max();

Key KeyOf(const Eigen::Vector3i& v) {
  return ((static_cast<int64_t>(v.x()) + kAxisOffset) & kAxisMask) << (2 * kAxisBits) |
         ((static_cast<int64_t>(v.y()) + kAxisOffset) & kAxisMask) << kAxisBits |
         ((static_cast<int64_t>(v.z()) + kAxisOffset) & kAxisMask);
}

Eigen::Vector3i IndexOfKey(Key key) {
  return Eigen::Vector3i(static_cast<int>(((key >> (2 * kAxisBits)) & kAxisMask) - kAxisOffset),
                         static_cast<int>(((key >> kAxisBits) & kAxisMask) - kAxisOffset),
                         static_cast<int>((key & kAxisMask) - kAxisOffset));
}

struct Cell {
  uint16_t hits = 0;           // distinct scans with a point in the voxel
  uint16_t passes = 0;         // distinct scans whose rays passed through it
  uint32_t last_hit_scan = 0;  // the scans that counted last (1-based)
  uint32_t last_pass_scan = 0;
  uint32_t last_near_hit_scan = 0;  // the last scan that hit it or one of its 8 level neighbours
  uint32_t points = 0;  // hit points summed into the moments, relative to the voxel's corner
  Eigen::Vector3f sum = Eigen::Vector3f::Zero();
  Eigen::Matrix<float, 6, 1> squares = Eigen::Matrix<float, 6, 1>::Zero();  // xx xy xz yy yz zz
  // The hits' plane (normal and whether they are planar), as of `fitted_points` points.
  uint32_t fitted_points = 0;
  bool planar = false;
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();
};

// Hits fitted by a plane from this many points on: fewer are tested by their centroid.
constexpr uint32_t kMinPlanePoints = 6;
// Planar when the smallest eigenvalue is below this share of the middle one and the middle one
// is at least this (σ 1 cm: a line of points, a surface seen edge-on, has no plane).
constexpr float kPlanarEigenRatio = 0.05f;
constexpr float kMinPlaneSpreadM2 = 1e-4f;

void Fit(Cell& c) {
  c.fitted_points = c.points;
  c.planar = false;
  if (c.points < kMinPlanePoints) return;
  const float n = static_cast<float>(c.points);
  const Eigen::Vector3f mean = c.sum / n;
  const auto& q = c.squares;
  Eigen::Matrix3f cov;
  cov << q[0], q[1], q[2], q[1], q[3], q[4], q[2], q[4], q[5];
  cov = cov / n - mean * mean.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3f> eig(cov);
  const Eigen::Vector3f values = eig.eigenvalues();  // ascending
  c.planar = values[1] >= kMinPlaneSpreadM2 && values[0] <= kPlanarEigenRatio * values[1];
  c.normal = eig.eigenvectors().col(0);
}

// One end voxel of a scan: the centroid of the scan's points in it is where its ray ends.
struct End {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  int count = 0;
};

}  // namespace

absl::Status ValidateFreeSpaceOptions(const FreeSpaceOptions& o) {
  const bool lengths = o.voxel_m > 0.0 && o.voxel_m < o.max_ray_m && o.pass_radius_m > 0.0 &&
                       o.pass_radius_m <= o.voxel_m && o.sparse_pass_radius_m > 0.0 &&
                       o.sparse_pass_radius_m <= o.pass_radius_m && std::isfinite(o.max_ray_m);
  const bool margins = o.end_margin_m >= 0.0 && o.end_margin_per_m >= 0.0 &&
                       o.end_margin_per_m < 1.0 && o.min_sensor_distance_m >= 0.0;
  const bool counts = o.min_pass_scans >= 1 && o.pass_hit_ratio >= 0.0 &&
                      std::isfinite(o.pass_hit_ratio) && o.max_rays_per_scan >= 1;
  if (lengths && margins && counts) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("free space: need 0 < pass_radius_m (", o.pass_radius_m, ") <= voxel_m (",
                   o.voxel_m, ") < max_ray_m (", o.max_ray_m, "), end_margin_m (", o.end_margin_m,
                   ") >= 0, 0 <= end_margin_per_m (", o.end_margin_per_m,
                   ") < 1, min_sensor_distance_m (", o.min_sensor_distance_m,
                   ") >= 0, min_pass_scans (", o.min_pass_scans, ") >= 1, pass_hit_ratio (",
                   o.pass_hit_ratio, ") >= 0, max_rays_per_scan (", o.max_rays_per_scan, ") >= 1"));
}

struct FreeSpaceMap::Impl {
  FreeSpaceOptions options;
  absl::flat_hash_map<Key, Cell> cells;
  absl::flat_hash_set<Key> changed;  // became free, or hit while free, since TakeChangedFree
  uint32_t scan = 0;                 // scans added

  Eigen::Vector3i IndexOf(const Eigen::Vector3d& p) const {
    return (p / options.voxel_m).array().floor().cast<int>();
  }

  bool Free(const Cell& c) const {
    return c.passes >= options.min_pass_scans &&
           static_cast<double>(c.passes) >= options.pass_hit_ratio * static_cast<double>(c.hits);
  }

  // Counts the scan's hits; returns its end voxels' centroids in first-seen order.
  std::vector<Eigen::Vector3d> AddHits(const core::PointCloud& points) {
    absl::flat_hash_map<Key, size_t> end_of;
    std::vector<End> ends;
    for (const Eigen::Vector3f& p : points.points) {
      if (!p.allFinite()) continue;
      const Key key = KeyOf(IndexOf(p.cast<double>()));
      Cell& c = cells[key];
      if (c.last_hit_scan != scan) {
        c.last_hit_scan = scan;
        if (c.hits < kMaxCount) ++c.hits;
      }
      if (c.points < std::numeric_limits<uint32_t>::max()) {
        const Eigen::Vector3f l =
            (p.cast<double>() - IndexOfKey(key).cast<double>() * options.voxel_m).cast<float>();
        ++c.points;
        c.sum += l;
        c.squares += (Eigen::Matrix<float, 6, 1>() << l.x() * l.x(), l.x() * l.y(), l.x() * l.z(),
                      l.y() * l.y(), l.y() * l.z(), l.z() * l.z())
                         .finished();
      }
      auto [it, inserted] = end_of.try_emplace(key, ends.size());
      if (inserted) ends.emplace_back();
      ends[it->second].sum += p.cast<double>();
      ++ends[it->second].count;
    }
    std::vector<Eigen::Vector3d> centroids;
    centroids.reserve(ends.size());
    for (const End& e : ends) centroids.push_back(e.sum / e.count);
    for (const auto& [key, index] : end_of) {
      if (Free(cells.at(key))) changed.insert(key);  // new points in a voxel seen through
      const Eigen::Vector3i v = IndexOfKey(key);
      for (int dx = -1; dx <= 1; ++dx) {
        for (int dy = -1; dy <= 1; ++dy) {
          cells[KeyOf(v + Eigen::Vector3i(dx, dy, 0))].last_near_hit_scan = scan;
        }
      }
    }
    return centroids;
  }

  // Whether the ray origin + t·dir (t ≤ t1) passes through what voxel v holds: across the plane
  // of its hits within pass_radius_m of their centroid (before t1); for hits that are not planar
  // within sparse_pass_radius_m of their centroid; within pass_radius_m of its centre while it has
  // none.
  bool PassesThrough(const Eigen::Vector3i& v, Cell* c, const Eigen::Vector3d& origin,
                     const Eigen::Vector3d& dir, double t1) const {
    const Eigen::Vector3d corner = v.cast<double>() * options.voxel_m;
    const double radius = options.pass_radius_m;
    if (c == nullptr || c->points == 0) {
      const Eigen::Vector3d r = corner + Eigen::Vector3d::Constant(0.5 * options.voxel_m) - origin;
      return (r - r.dot(dir) * dir).squaredNorm() <= radius * radius;
    }
    if (c->fitted_points != c->points) Fit(*c);
    const Eigen::Vector3d r =
        corner + (c->sum / static_cast<float>(c->points)).cast<double>() - origin;
    if (!c->planar) {
      const double sparse = options.sparse_pass_radius_m;
      return (r - r.dot(dir) * dir).squaredNorm() <= sparse * sparse;
    }
    const Eigen::Vector3d n = c->normal.cast<double>();
    const double across = n.dot(dir);
    if (std::abs(across) < 1e-6) return false;
    const double t = n.dot(r) / across;
    return t <= t1 && (t * dir - r).squaredNorm() <= radius * radius;
  }

  void Pass(const Eigen::Vector3i& v, const Eigen::Vector3d& origin, const Eigen::Vector3d& dir,
            double t1) {
    const Key key = KeyOf(v);
    auto it = cells.find(key);
    if (!PassesThrough(v, it == cells.end() ? nullptr : &it->second, origin, dir, t1)) return;
    Cell& c = it == cells.end() ? cells[key] : it->second;
    if (c.last_near_hit_scan == scan || c.last_pass_scan == scan) return;
    const bool was_free = Free(c);
    c.last_pass_scan = scan;
    if (c.passes < kMaxCount) ++c.passes;
    if (!was_free && Free(c) && c.points > 0) changed.insert(key);
  }

  // 3D DDA (Amanatides & Woo) over the voxels the segment origin + t·dir, t in [t0, t1], crosses.
  void Walk(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t0, double t1) {
    const double voxel = options.voxel_m;
    Eigen::Vector3i v = IndexOf(origin + t0 * dir);
    Eigen::Vector3i step;
    Eigen::Vector3d t_max, t_delta;
    for (int a = 0; a < 3; ++a) {
      const double d = dir[a];
      step[a] = d > 0 ? 1 : (d < 0 ? -1 : 0);
      if (step[a] == 0) {
        t_max[a] = t_delta[a] = std::numeric_limits<double>::infinity();
        continue;
      }
      const double boundary = (v[a] + (step[a] > 0 ? 1 : 0)) * voxel;
      t_max[a] = (boundary - origin[a]) / d;
      t_delta[a] = voxel / std::abs(d);
    }
    for (double t = t0; t < t1;) {
      Pass(v, origin, dir, t1);
      int a = 0;
      t_max.minCoeff(&a);
      t = t_max[a];
      v[a] += step[a];
      t_max[a] += t_delta[a];
    }
  }

  void AddRays(const std::vector<Eigen::Vector3d>& ends, const Eigen::Vector3d& origin) {
    const size_t cap = static_cast<size_t>(options.max_rays_per_scan);
    const size_t stride = ends.size() <= cap ? 1 : (ends.size() + cap - 1) / cap;
    for (size_t i = 0; i < ends.size(); i += stride) {
      const Eigen::Vector3d d = ends[i] - origin;
      const double length = d.norm();
      const double t1 = std::min(options.max_ray_m,
                                 length - options.end_margin_m - options.end_margin_per_m * length);
      if (!(t1 > options.min_sensor_distance_m)) continue;
      Walk(origin, d / length, options.min_sensor_distance_m, t1);
    }
  }
};

absl::StatusOr<std::unique_ptr<FreeSpaceMap>> FreeSpaceMap::Create(
    const FreeSpaceOptions& options) {
  if (absl::Status s = ValidateFreeSpaceOptions(options); !s.ok()) return s;
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  return std::unique_ptr<FreeSpaceMap>(new FreeSpaceMap(std::move(impl)));
}

FreeSpaceMap::FreeSpaceMap(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FreeSpaceMap::~FreeSpaceMap() = default;

void FreeSpaceMap::AddScan(const core::PointCloud& points, const Eigen::Vector3d& sensor_origin) {
  if (!sensor_origin.allFinite()) return;
  ++impl_->scan;
  impl_->AddRays(impl_->AddHits(points), sensor_origin);
}

bool FreeSpaceMap::IsFree(const Eigen::Vector3f& p) const {
  if (!p.allFinite()) return false;
  auto it = impl_->cells.find(KeyOf(impl_->IndexOf(p.cast<double>())));
  return it != impl_->cells.end() && impl_->Free(it->second);
}

core::PointCloud FreeSpaceMap::RemoveFree(const core::PointCloud& cloud, size_t* removed) const {
  core::PointCloud kept;
  const bool with_intensity = cloud.has_intensity() && cloud.intensity.size() == cloud.size();
  kept.points.reserve(cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (IsFree(cloud.points[i])) continue;
    kept.points.push_back(cloud.points[i]);
    if (with_intensity) kept.intensity.push_back(cloud.intensity[i]);
  }
  if (removed != nullptr) *removed = cloud.size() - kept.size();
  return kept;
}

std::vector<FreeSpaceMap::Box> FreeSpaceMap::TakeChangedFree() {
  std::vector<Key> keys(impl_->changed.begin(), impl_->changed.end());
  std::sort(keys.begin(), keys.end());
  impl_->changed.clear();
  std::vector<Box> boxes;
  boxes.reserve(keys.size());
  const double voxel = impl_->options.voxel_m;
  for (Key key : keys) {
    const Eigen::Vector3d lo = IndexOfKey(key).cast<double>() * voxel;
    boxes.push_back({lo, lo + Eigen::Vector3d::Constant(voxel)});
  }
  return boxes;
}

size_t FreeSpaceMap::voxel_count() const { return impl_->cells.size(); }
size_t FreeSpaceMap::scans() const { return impl_->scan; }
const FreeSpaceOptions& FreeSpaceMap::options() const { return impl_->options; }

}  // namespace hybridmap::mapping
