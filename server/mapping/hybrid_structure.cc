// Structure (orientation-constrained RANSAC planes), normals and Euclidean clusters.
#include <pcl/features/normal_3d_omp.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <algorithm>
#include <utility>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

#include "server/mapping/hybrid_internal.h"
#include "server/mapping/voxel.h"

namespace hybridmap::mapping::internal {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

Cloud::Ptr ToPcl(const Points& points) {
  Cloud::Ptr cloud(new Cloud);
  cloud->resize(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    (*cloud)[i].getVector3fMap() = points[i];
  }
  return cloud;
}

// How far a point's normal may be from the plane's for the point to count as its inlier (edges
// and corners have tilted normals; legs touching the floor have horizontal ones).
constexpr float kInlierNormalCos = 0.5f;      // 60°
constexpr float kCandidateNormalCos = 0.96f;  // 16°: pools for horizontal / vertical planes
constexpr int kMaxHorizontalPlanes = 24;
constexpr int kMaxFailedWalls = 40;

struct Fit {
  Eigen::Vector4d coefficients;
  std::vector<int> inliers;  // indices into the whole cloud
};

// RANSAC on `pool` (indices of `cloud`) with the orientation constraint, then the inliers over
// the whole cloud among `free` points whose normals agree. Empty inliers when nothing is found.
Fit FitPlane(const Cloud::Ptr& cloud, const Points& normals, const std::vector<int>& pool,
             const std::vector<char>& free, bool horizontal, const HybridOptions& o) {
  Fit fit;
  if (pool.size() < 3) return fit;
  pcl::SACSegmentation<pcl::PointXYZ> seg;
  seg.setOptimizeCoefficients(true);
  seg.setModelType(horizontal ? pcl::SACMODEL_PERPENDICULAR_PLANE : pcl::SACMODEL_PARALLEL_PLANE);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setAxis(Eigen::Vector3f::UnitZ());
  seg.setEpsAngle(o.plane_angle_tolerance_rad);
  seg.setDistanceThreshold(o.plane_distance_m);
  seg.setMaxIterations(o.ransac_max_iterations);
  seg.setInputCloud(cloud);
  pcl::IndicesPtr indices(new std::vector<int>(pool));
  seg.setIndices(indices);
  pcl::PointIndices inliers;
  pcl::ModelCoefficients coefficients;
  seg.segment(inliers, coefficients);
  if (inliers.indices.empty() || coefficients.values.size() != 4) return fit;
  Eigen::Vector3d n(coefficients.values[0], coefficients.values[1], coefficients.values[2]);
  double d = coefficients.values[3];
  const double norm = n.norm();
  if (!(norm > 0)) return fit;
  n /= norm;
  d /= norm;
  // Exactly horizontal (vertical), through the median offset of RANSAC's inliers along the
  // normal; the mean shift below then centres it on the surface the median lies on.
  if (horizontal) {
    n = Eigen::Vector3d::UnitZ();
  } else {
    n.z() = 0;
    n.normalize();
  }
  const Eigen::Vector3f nf = n.cast<float>();
  {
    std::vector<float> along(inliers.indices.size());
    for (size_t k = 0; k < along.size(); ++k) {
      along[k] = nf.dot((*cloud)[inliers.indices[k]].getVector3fMap());
    }
    std::nth_element(along.begin(), along.begin() + along.size() / 2, along.end());
    d = -static_cast<double>(along[along.size() / 2]);
  }
  // RANSAC's model may be tilted by up to plane_angle_tolerance_rad, enough to run through two
  // parallel surfaces: across 6 m, 2° spans a corridor ceiling at 2.8 m and the next room's at
  // 3.0 m. The mean of such a model's inliers lies between the two, and the band around it took
  // half of one surface and none of the other (the demo's lab map lost its corridor ceiling so).
  // From the median, which lies on the surface with more of them, the offset moves to the mean of
  // its own inliers until it settles (mean shift, a few rounds). Each round moves it by at most
  // plane_distance_m, so the rounds only look at the points within reach, collected in one scan.
  constexpr int kOffsetRounds = 8;
  constexpr double kOffsetSettledM = 5e-4;
  const float reach = static_cast<float>((kOffsetRounds + 1) * o.plane_distance_m);
  std::vector<std::pair<int, float>> near;  // (index, offset along the normal)
  for (size_t i = 0; i < cloud->size(); ++i) {
    if (!free[i]) continue;
    const float along = nf.dot((*cloud)[i].getVector3fMap());
    if (std::abs(along + static_cast<float>(d)) > reach) continue;
    const Eigen::Vector3f& pn = normals[i];
    if (std::isfinite(pn.x()) && std::abs(pn.dot(nf)) < kInlierNormalCos) continue;
    near.emplace_back(static_cast<int>(i), along);
  }
  auto inliers_at = [&](double offset, double* sum) {
    std::vector<int> in;
    *sum = 0;
    for (const auto& [i, along] : near) {
      if (std::abs(along + static_cast<float>(offset)) > o.plane_distance_m) continue;
      in.push_back(i);
      *sum += along;
    }
    return in;
  };
  double sum = 0;
  fit.inliers = inliers_at(d, &sum);
  for (int round = 0; round < kOffsetRounds && !fit.inliers.empty(); ++round) {
    const double settled = -sum / static_cast<double>(fit.inliers.size());
    const bool done = std::abs(settled - d) < kOffsetSettledM;
    d = settled;
    fit.inliers = inliers_at(d, &sum);
    if (done) break;
  }
  fit.coefficients << n, d;
  return fit;
}

// Column key of the ceiling regions.
int64_t ColumnOf(const Eigen::Vector3f& p, double region_m) {
  const int64_t cx = static_cast<int64_t>(std::floor(p.x() / region_m));
  const int64_t cy = static_cast<int64_t>(std::floor(p.y() / region_m));
  return (cx << 32) ^ (cy & 0xffffffff);
}

void RemoveFrom(std::vector<int>* pool, const std::vector<char>& taken) {
  pool->erase(std::remove_if(pool->begin(), pool->end(), [&](int i) { return taken[i] != 0; }),
              pool->end());
}

// The wall's normal points to the side the sensor saw it from: the side with points just off
// the face (floor and ceiling edges, objects) rather than the solid wall behind it.
void OrientWall(const Cloud& cloud, const std::vector<int>& inliers, Eigen::Vector4d* c) {
  const Eigen::Vector3d n = c->head<3>();
  Eigen::Vector2d lo(1e18, 1e18), hi(-1e18, -1e18);
  const Eigen::Vector3d along(-n.y(), n.x(), 0);
  for (int i : inliers) {
    const Eigen::Vector3d p = cloud[i].getVector3fMap().cast<double>();
    const Eigen::Vector2d q(along.dot(p), p.z());
    lo = lo.cwiseMin(q);
    hi = hi.cwiseMax(q);
  }
  int front = 0, back = 0;
  for (const pcl::PointXYZ& pt : cloud) {
    const Eigen::Vector3d p = pt.getVector3fMap().cast<double>();
    const double s = n.dot(p) + (*c)(3);
    if (std::abs(s) < 0.04 || std::abs(s) > 0.16) continue;
    const double a = along.dot(p);
    if (a < lo.x() || a > hi.x() || p.z() < lo.y() || p.z() > hi.y()) continue;
    (s > 0 ? front : back)++;
  }
  if (back > front) *c = -*c;
}

// Extent of the inliers along the plane's horizontal direction and in z.
void WallExtent(const Cloud& cloud, const std::vector<int>& inliers, const Eigen::Vector3d& n,
                double* length, double* z_min, double* z_max) {
  const Eigen::Vector3d along(-n.y(), n.x(), 0);
  double a_lo = 1e18, a_hi = -1e18;
  *z_min = 1e18;
  *z_max = -1e18;
  for (int i : inliers) {
    const Eigen::Vector3d p = cloud[i].getVector3fMap().cast<double>();
    a_lo = std::min(a_lo, along.dot(p));
    a_hi = std::max(a_hi, along.dot(p));
    *z_min = std::min(*z_min, p.z());
    *z_max = std::max(*z_max, p.z());
  }
  *length = a_hi - a_lo;
}

// The largest 8-connected piece of the inliers on a grid of `cell` in the plane (along, z).
std::vector<int> LargestPiece(const Cloud& cloud, const std::vector<int>& inliers,
                              const Eigen::Vector3d& n, double cell) {
  const Eigen::Vector3d along(-n.y(), n.x(), 0);
  std::map<std::pair<int, int>, std::vector<int>> cells;
  for (int i : inliers) {
    const Eigen::Vector3d p = cloud[i].getVector3fMap().cast<double>();
    cells[{static_cast<int>(std::floor(along.dot(p) / cell)),
           static_cast<int>(std::floor(p.z() / cell))}]
        .push_back(i);
  }
  std::map<std::pair<int, int>, int> label;
  std::vector<std::vector<int>> pieces;
  for (const auto& [key, members] : cells) {
    if (label.count(key)) continue;
    const int id = static_cast<int>(pieces.size());
    pieces.emplace_back();
    std::vector<std::pair<int, int>> stack = {key};
    label[key] = id;
    while (!stack.empty()) {
      const std::pair<int, int> c = stack.back();
      stack.pop_back();
      const std::vector<int>& pts = cells[c];
      pieces[id].insert(pieces[id].end(), pts.begin(), pts.end());
      for (int dx = -1; dx <= 1; ++dx) {
        for (int dz = -1; dz <= 1; ++dz) {
          const std::pair<int, int> nb(c.first + dx, c.second + dz);
          if (cells.count(nb) && !label.count(nb)) {
            label[nb] = id;
            stack.push_back(nb);
          }
        }
      }
    }
  }
  size_t best = 0;
  for (size_t k = 1; k < pieces.size(); ++k) {
    if (pieces[k].size() > pieces[best].size()) best = k;
  }
  std::vector<int> out = pieces.empty() ? std::vector<int>{} : pieces[best];
  std::sort(out.begin(), out.end());
  return out;
}

core::StructurePlane MakePlane(const Cloud& cloud, const std::vector<int>& inliers,
                               const Eigen::Vector4d& coefficients, core::PlaneKind kind) {
  core::StructurePlane plane;
  plane.kind = kind;
  plane.coefficients = coefficients;
  plane.inliers.reserve(inliers.size());
  for (int i : inliers) plane.inliers.push_back(cloud[i].getVector3fMap());
  return plane;
}

}  // namespace

Points EstimateNormals(const Points& points, double radius_m) {
  Cloud::Ptr cloud = ToPcl(points);
  pcl::NormalEstimationOMP<pcl::PointXYZ, pcl::Normal> ne(2);
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  ne.setSearchMethod(tree);
  ne.setInputCloud(cloud);
  ne.setRadiusSearch(radius_m);
  pcl::PointCloud<pcl::Normal> normals;
  ne.compute(normals);
  Points out(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    out[i] = normals[i].getNormalVector3fMap();
  }
  return out;
}

std::vector<core::StructurePlane> ExtractPlanes(const Points& points, const Points& normals,
                                                const HybridOptions& o, std::vector<int>* remainder,
                                                double known_lowest_ceiling) {
  std::vector<core::StructurePlane> planes;
  Cloud::Ptr cloud = ToPcl(points);
  const size_t n = points.size();
  std::vector<char> free(n, 1);
  std::vector<int> horizontal_pool, vertical_pool;
  std::vector<float> zs;
  zs.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    zs.push_back(points[i].z());
    const Eigen::Vector3f& nn = normals[i];
    if (!std::isfinite(nn.x())) continue;
    if (std::abs(nn.z()) >= kCandidateNormalCos) horizontal_pool.push_back(static_cast<int>(i));
    if (std::abs(nn.z()) <= std::sqrt(1 - kCandidateNormalCos * kCandidateNormalCos)) {
      vertical_pool.push_back(static_cast<int>(i));
    }
  }
  if (n == 0) return planes;
  // Robust bottom of the map, and the top of each ceiling region.
  std::vector<float> sorted = zs;
  const size_t k = n / 1000;
  std::nth_element(sorted.begin(), sorted.begin() + k, sorted.end());
  const float bottom = sorted[k];
  std::map<int64_t, float> column_top;
  for (int i : horizontal_pool) {
    float& top = column_top
                     .try_emplace(ColumnOf(points[i], o.ceiling_region_m),
                                  -std::numeric_limits<float>::infinity())
                     .first->second;
    top = std::max(top, points[i].z());
  }

  // Horizontal planes: floor, ceilings; others (table tops) stay in the remainder.
  bool have_floor = false;
  double lowest_ceiling = std::isfinite(known_lowest_ceiling)
                              ? known_lowest_ceiling
                              : std::numeric_limits<double>::infinity();
  for (int round = 0; round < kMaxHorizontalPlanes; ++round) {
    Fit fit = FitPlane(cloud, normals, horizontal_pool, free, true, o);
    if (static_cast<int>(fit.inliers.size()) < o.min_wall_inliers) break;
    const double height = -fit.coefficients(3);
    std::vector<char> tried(n, 0);
    for (int i : fit.inliers) tried[i] = 1;
    if (!have_floor && height <= bottom + o.floor_band_m) {
      have_floor = true;
      for (int i : fit.inliers) free[i] = 0;
      planes.push_back(MakePlane(*cloud, fit.inliers, fit.coefficients, core::PlaneKind::kFloor));
    } else {
      // A ceiling where it is the top of its region; elsewhere the points stay.
      std::vector<int> kept;
      for (int i : fit.inliers) {
        const auto it = column_top.find(ColumnOf(points[i], o.ceiling_region_m));
        if (it != column_top.end() && height >= it->second - o.ceiling_band_m &&
            height > bottom + o.min_ceiling_height_m) {
          kept.push_back(i);
        }
      }
      if (static_cast<int>(kept.size()) >= o.min_wall_inliers) {
        for (int i : kept) free[i] = 0;
        Eigen::Vector4d c(0, 0, -1, height);  // facing down
        planes.push_back(MakePlane(*cloud, kept, c, core::PlaneKind::kCeiling));
        lowest_ceiling = std::min(lowest_ceiling, height);
      }
    }
    RemoveFrom(&horizontal_pool, tried);
  }
  RemoveFrom(&vertical_pool, [&] {
    std::vector<char> t(n);
    for (size_t i = 0; i < n; ++i) t[i] = !free[i];
    return t;
  }());

  // Walls: vertical, long and tall enough, reaching up to (near) the ceiling.
  const double wall_top_min = std::isfinite(lowest_ceiling)
                                  ? lowest_ceiling - o.wall_top_below_ceiling_m
                                  : -std::numeric_limits<double>::infinity();
  int walls = 0, failed = 0;
  while (walls < o.max_walls && failed < kMaxFailedWalls &&
         static_cast<int>(vertical_pool.size()) >= o.min_wall_inliers) {
    Fit fit = FitPlane(cloud, normals, vertical_pool, free, false, o);
    if (fit.inliers.empty()) break;
    // Only the largest piece is judged; the rest of the plane's points may form other walls.
    fit.inliers =
        LargestPiece(*cloud, fit.inliers, fit.coefficients.head<3>(), o.wall_connect_cell_m);
    std::vector<char> tried(n, 0);
    for (int i : fit.inliers) tried[i] = 1;
    double length = 0, z_min = 0, z_max = 0;
    WallExtent(*cloud, fit.inliers, fit.coefficients.head<3>(), &length, &z_min, &z_max);
    if (static_cast<int>(fit.inliers.size()) >= o.min_wall_inliers &&
        length >= o.min_wall_length_m && z_max - z_min >= o.min_wall_height_m &&
        z_max >= wall_top_min) {
      for (int i : fit.inliers) free[i] = 0;
      OrientWall(*cloud, fit.inliers, &fit.coefficients);
      planes.push_back(MakePlane(*cloud, fit.inliers, fit.coefficients, core::PlaneKind::kWall));
      ++walls;
      failed = 0;
    } else {
      ++failed;
    }
    RemoveFrom(&vertical_pool, tried);
  }
  remainder->clear();
  for (size_t i = 0; i < n; ++i) {
    if (free[i]) remainder->push_back(static_cast<int>(i));
  }
  return planes;
}

std::vector<std::vector<int>> EuclideanClusters(const Points& points, double tolerance_m,
                                                int min_points, int max_points) {
  std::vector<std::vector<int>> out;
  if (points.empty()) return out;
  Cloud::Ptr cloud = ToPcl(points);
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  tree->setInputCloud(cloud);
  pcl::EuclideanClusterExtraction<pcl::PointXYZ> ec;
  ec.setClusterTolerance(tolerance_m);
  ec.setMinClusterSize(min_points);
  ec.setMaxClusterSize(max_points);
  ec.setSearchMethod(tree);
  ec.setInputCloud(cloud);
  std::vector<pcl::PointIndices> clusters;
  ec.extract(clusters);
  for (pcl::PointIndices& c : clusters) {
    std::sort(c.indices.begin(), c.indices.end());
    out.push_back(std::move(c.indices));
  }
  return out;
}

}  // namespace hybridmap::mapping::internal
