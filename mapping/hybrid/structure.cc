// Structure (orientation-constrained RANSAC planes in the map's level frame), normals and Euclidean
// clusters.
#include <pcl/features/normal_3d_omp.h>
#include <pcl/kdtree/kdtree_flann.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/extract_clusters.h>
#include <pcl/segmentation/sac_segmentation.h>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <map>
#include <numeric>
#include <utility>

#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"
#include "mapping/internal/pcl_util.h"

namespace hybridmap::mapping::internal {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// How far a point's normal may be from the plane's for the point to count as its inlier (edges
// and corners have tilted normals; legs touching the floor have horizontal ones).
constexpr float kInlierNormalCos = 0.5f;      // 60°
constexpr float kCandidateNormalCos = 0.96f;  // 16°: pools for horizontal / vertical planes
constexpr int kMaxHorizontalPlanes = 24;
constexpr int kMaxFailedWalls = 40;
// The band of a plane's inliers moves to their mean until it settles (mean shift, see FitPlane):
// at most this many rounds, settled when the offset moves by less than this.
constexpr int kOffsetRounds = 8;
constexpr double kOffsetSettledM = 5e-4;
// Least-squares refinement of a plane's normal on its inliers, then the inliers again: at most
// this many rounds, settled when the normal turns by less than this (0.01°).
constexpr int kNormalRounds = 4;
constexpr double kNormalSettledRad = 1.75e-4;
// The map's up: rounds of the mean of the normals near it (EstimateUp).
constexpr int kUpRounds = 32;

struct Fit {
  Eigen::Vector4d coefficients;  // unit normal, offset
  std::vector<int> inliers;      // indices into the whole cloud
};

// A structure plane in the level frame.
struct Found {
  core::PlaneKind kind;
  Eigen::Vector4d coefficients;
  std::vector<int> inliers;
};

// Whether `n` (unit) is within the plane angle tolerance of level: of z for a horizontal plane,
// of the x-y plane for a vertical one.
bool WithinTolerance(const Eigen::Vector3d& n, bool horizontal, const HybridOptions& o) {
  const double off_level = horizontal ? std::acos(std::min(1.0, std::abs(n.z())))
                                      : std::asin(std::min(1.0, std::abs(n.z())));
  return off_level <= o.plane_angle_tolerance_rad;
}

// The least-squares plane of `indices` (smallest principal axis of their scatter), its normal on
// the side of `towards`. False when fewer than 3 points.
bool LeastSquaresPlane(const Cloud& cloud, const std::vector<int>& indices,
                       const Eigen::Vector3d& towards, Eigen::Vector4d* c) {
  if (indices.size() < 3) return false;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : indices) mean += cloud[i].getVector3fMap().cast<double>();
  mean /= static_cast<double>(indices.size());
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (int i : indices) {
    const Eigen::Vector3d q = cloud[i].getVector3fMap().cast<double>() - mean;
    scatter += q * q.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(scatter);
  Eigen::Vector3d n = solver.eigenvectors().col(0).normalized();
  if (n.dot(towards) < 0) n = -n;
  *c << n, -n.dot(mean);
  return true;
}

// The inliers of the plane of unit normal `n` near offset `d`: the `free` points within
// plane_distance_m whose normals agree, the offset moved to their mean until it settles.
Fit CollectInliers(const Cloud& cloud, const Points& normals, const std::vector<char>& free,
                   const Eigen::Vector3d& n, double d, const HybridOptions& o) {
  // A model may run through two parallel surfaces (see FitPlane): from a start on the surface
  // with more of the points, the offset moves to the mean of its own inliers until it settles.
  // Each round moves it by at most plane_distance_m, so the rounds only look at the points within
  // reach, collected in one scan.
  const Eigen::Vector3f nf = n.cast<float>();
  const float reach = static_cast<float>((kOffsetRounds + 1) * o.plane_distance_m);
  std::vector<std::pair<int, float>> near;  // (index, offset along the normal)
  for (size_t i = 0; i < cloud.size(); ++i) {
    if (!free[i]) continue;
    const float along = nf.dot(cloud[i].getVector3fMap());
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
  Fit fit;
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

// The inliers' least-squares plane where it is within the plane angle tolerance of level, and
// the inliers of that plane; `fit` unchanged when the least-squares plane is not level enough or
// holds fewer points. A surface tilted against the level frame (a real floor is rarely exactly
// level: 0.5° spans 9 cm over 10 m) then comes out as one plane, not as slabs of it
// ±plane_distance_m thick.
void RefineNormal(const Cloud& cloud, const Points& normals, const std::vector<char>& free,
                  bool horizontal, const HybridOptions& o, Fit* fit) {
  for (int round = 0; round < kNormalRounds; ++round) {
    const Eigen::Vector3d n = fit->coefficients.head<3>();
    Eigen::Vector4d ls;
    if (!LeastSquaresPlane(cloud, fit->inliers, n, &ls) ||
        !WithinTolerance(ls.head<3>(), horizontal, o)) {
      return;
    }
    const double turned = std::acos(std::min(1.0, ls.head<3>().dot(n)));
    Fit refined = CollectInliers(cloud, normals, free, ls.head<3>(), ls(3), o);
    if (refined.inliers.size() < fit->inliers.size()) return;
    *fit = std::move(refined);
    if (turned < kNormalSettledRad) return;
  }
}

// RANSAC on `pool` (indices of `cloud`) with the orientation constraint, then the inliers over
// the whole cloud among `free` points whose normals agree, the normal refined by least squares
// within the tolerance (RefineNormal). Empty inliers when nothing is found.
Fit FitPlane(const Cloud::Ptr& cloud, const Points& normals, const std::vector<int>& pool,
             const std::vector<char>& free, bool horizontal, const HybridOptions& o) {
  Fit fit;
  if (pool.size() < 3) return fit;
  QuietPclConsole();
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
  const double norm = n.norm();
  if (!(norm > 0)) return fit;
  n /= norm;
  // Exactly horizontal (vertical) first, through the median offset of RANSAC's inliers along the
  // normal; the mean shift then centres it on the surface the median lies on, and least squares
  // on those inliers gives the surface's own normal.
  // RANSAC's model may be tilted by up to plane_angle_tolerance_rad, enough to run through two
  // parallel surfaces: across 6 m, 2° spans a corridor ceiling at 2.8 m and the next room's at
  // 3.0 m. The mean of such a model's inliers lies between the two, and the band around it took
  // half of one surface and none of the other (the demo's lab map lost its corridor ceiling so).
  // The median lies on the surface with more of them, and the level plane through it holds that
  // surface only, so its least-squares normal is that surface's.
  if (horizontal) {
    n = Eigen::Vector3d::UnitZ();
  } else {
    n.z() = 0;
    n.normalize();
  }
  const Eigen::Vector3f nf = n.cast<float>();
  std::vector<float> along(inliers.indices.size());
  for (size_t k = 0; k < along.size(); ++k) {
    along[k] = nf.dot((*cloud)[inliers.indices[k]].getVector3fMap());
  }
  std::nth_element(along.begin(), along.begin() + along.size() / 2, along.end());
  const double d = -static_cast<double>(along[along.size() / 2]);
  fit = CollectInliers(*cloud, normals, free, n, d, o);
  RefineNormal(*cloud, normals, free, horizontal, o, &fit);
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

Eigen::Vector3d MeanOf(const Cloud& cloud, const std::vector<int>& indices) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int i : indices) mean += cloud[i].getVector3fMap().cast<double>();
  return mean / static_cast<double>(std::max<size_t>(1, indices.size()));
}

// Whether two fits of one kind are one surface: normals within plane_merge_angle_rad, each
// one's inlier mean within plane_merge_distance_m of the other's plane and, for walls, their
// inliers overlapping along the wall (two pieces of one line with a doorway between them stay
// two walls). Walls compare the horizontal directions of their normals only: each may lean by
// up to the plane tolerance (a real scan's walls are not all square to its floor), so two
// pieces of one face may lean apart by twice that.
bool SameSurface(const Cloud& cloud, const Fit& a, const Fit& b, bool wall,
                 const HybridOptions& o) {
  const Eigen::Vector3d na = a.coefficients.head<3>(), nb = b.coefficients.head<3>();
  const double cosine =
      wall ? na.head<2>().normalized().dot(nb.head<2>().normalized()) : na.dot(nb);
  if (cosine < std::cos(o.plane_merge_angle_rad)) return false;
  const Eigen::Vector3d ma = MeanOf(cloud, a.inliers), mb = MeanOf(cloud, b.inliers);
  if (std::abs(na.dot(mb) + a.coefficients(3)) > o.plane_merge_distance_m ||
      std::abs(nb.dot(ma) + b.coefficients(3)) > o.plane_merge_distance_m) {
    return false;
  }
  if (!wall) return true;
  const Eigen::Vector3d along = Eigen::Vector3d(-na.y(), na.x(), 0).normalized();
  auto extent = [&](const Fit& f) {
    Eigen::Vector2d e(std::numeric_limits<double>::infinity(),
                      -std::numeric_limits<double>::infinity());
    for (int i : f.inliers) {
      const double s = along.dot(cloud[i].getVector3fMap().cast<double>());
      e = Eigen::Vector2d(std::min(e(0), s), std::max(e(1), s));
    }
    return e;
  };
  const Eigen::Vector2d ea = extent(a), eb = extent(b);
  return std::min(ea(1), eb(1)) > std::max(ea(0), eb(0));
}

// One plane of the union of `a` and `b`'s inliers: their least-squares plane where it is
// within the tolerance of level, else the level plane of the larger one through their mean.
// The normal keeps the larger one's side (a wall's orientation).
Fit MergeFits(const Cloud& cloud, const Fit& a, const Fit& b, bool horizontal,
              const HybridOptions& o) {
  const Fit& larger = a.inliers.size() >= b.inliers.size() ? a : b;
  Fit merged;
  std::set_union(a.inliers.begin(), a.inliers.end(), b.inliers.begin(), b.inliers.end(),
                 std::back_inserter(merged.inliers));
  Eigen::Vector4d ls;
  if (LeastSquaresPlane(cloud, merged.inliers, larger.coefficients.head<3>(), &ls) &&
      WithinTolerance(ls.head<3>(), horizontal, o)) {
    merged.coefficients = ls;
  } else {
    const Eigen::Vector3d n = larger.coefficients.head<3>();
    merged.coefficients << n, -n.dot(MeanOf(cloud, merged.inliers));
  }
  return merged;
}

// Merges the fits of one surface (SameSurface) until no two are left, largest first. Points of
// the fits are taken (`free` 0) before and after. Horizontal merged planes collect their inliers
// again over the free points (a tilted floor's slabs become the whole floor); walls keep the
// union (their inliers were trimmed to a connected piece).
void MergeSurfaces(const Cloud& cloud, const Points& normals, bool horizontal,
                   const HybridOptions& o, std::vector<char>* free, std::vector<Fit>* fits) {
  for (Fit& f : *fits) std::sort(f.inliers.begin(), f.inliers.end());
  bool merged = true;
  while (merged) {
    merged = false;
    for (size_t a = 0; a < fits->size() && !merged; ++a) {
      for (size_t b = a + 1; b < fits->size() && !merged; ++b) {
        if (!SameSurface(cloud, (*fits)[a], (*fits)[b], !horizontal, o)) continue;
        Fit m = MergeFits(cloud, (*fits)[a], (*fits)[b], horizontal, o);
        if (horizontal) {
          for (int i : m.inliers) (*free)[i] = 1;
          Fit again =
              CollectInliers(cloud, normals, *free, m.coefficients.head<3>(), m.coefficients(3), o);
          RefineNormal(cloud, normals, *free, horizontal, o, &again);
          if (again.inliers.size() >= m.inliers.size()) m = std::move(again);
          std::sort(m.inliers.begin(), m.inliers.end());
          for (int i : m.inliers) (*free)[i] = 0;
        }
        (*fits)[a] = std::move(m);
        fits->erase(fits->begin() + static_cast<std::ptrdiff_t>(b));
        merged = true;
      }
    }
  }
}

// Height of a horizontal fit (normal up) above the level frame's origin at `p`'s x-y.
double HeightAt(const Eigen::Vector4d& c, const Eigen::Vector3f& p) {
  return -(c(0) * p.x() + c(1) * p.y() + c(3)) / c(2);
}

// The map's robust bottom: the z of the point at this fraction's rank from the lowest (0.1 %;
// stray low returns stay below it).
constexpr size_t kBottomRankDivisor = 1000;

// The map in the level frame while ExtractPlanes works on it: points, normals, their cloud,
// and which points no plane has taken (`free`).
struct Level {
  Points points, normals;
  Cloud::Ptr cloud;
  std::vector<char> free;
};

Level ToLevelFrame(const Points& map_points, const Points& map_normals,
                   const Eigen::Matrix3f& to_level) {
  const size_t n = map_points.size();
  Level level;
  level.points.resize(n);
  level.normals.resize(n);
  for (size_t i = 0; i < n; ++i) {
    level.points[i] = to_level * map_points[i];
    level.normals[i] = to_level * map_normals[i];
  }
  level.cloud = ToPcl(level.points);
  level.free.assign(n, 1);
  return level;
}

// The points whose normals are within kCandidateNormalCos of vertical (horizontal planes) and
// of horizontal (vertical planes); points without a normal are in neither.
void CandidatePools(const Points& normals, std::vector<int>* horizontal,
                    std::vector<int>* vertical) {
  for (size_t i = 0; i < normals.size(); ++i) {
    const Eigen::Vector3f& nn = normals[i];
    if (!std::isfinite(nn.x())) continue;
    if (std::abs(nn.z()) >= kCandidateNormalCos) horizontal->push_back(static_cast<int>(i));
    if (std::abs(nn.z()) <= std::sqrt(1 - kCandidateNormalCos * kCandidateNormalCos)) {
      vertical->push_back(static_cast<int>(i));
    }
  }
}

// What the ceiling test compares a horizontal plane's points with: the map's robust bottom and
// the top of the horizontal-normal points of each ceiling region.
struct CeilingTest {
  float bottom = 0;
  std::map<int64_t, float> column_top;
};

CeilingTest MakeCeilingTest(const Points& points, const std::vector<int>& horizontal_pool,
                            const HybridOptions& o) {
  CeilingTest test;
  std::vector<float> sorted;
  sorted.reserve(points.size());
  for (const Eigen::Vector3f& p : points) sorted.push_back(p.z());
  const size_t k = points.size() / kBottomRankDivisor;
  std::nth_element(sorted.begin(), sorted.begin() + k, sorted.end());
  test.bottom = sorted[k];
  for (int i : horizontal_pool) {
    float& top = test.column_top
                     .try_emplace(ColumnOf(points[i], o.ceiling_region_m),
                                  -std::numeric_limits<float>::infinity())
                     .first->second;
    top = std::max(top, points[i].z());
  }
  return test;
}

// Horizontal planes of `pool` (which loses each plane's points), largest first, each surface
// once (MergeSurfaces). Their points are left free: the floor and ceilings take theirs.
std::vector<Fit> FitHorizontalPlanes(const HybridOptions& o, std::vector<int>* pool, Level* level) {
  const size_t n = level->points.size();
  std::vector<Fit> horizontal;
  for (int round = 0; round < kMaxHorizontalPlanes; ++round) {
    Fit fit = FitPlane(level->cloud, level->normals, *pool, level->free, true, o);
    if (static_cast<int>(fit.inliers.size()) < o.min_wall_inliers) break;
    std::vector<char> tried(n, 0);
    for (int i : fit.inliers) tried[i] = 1;
    RemoveFrom(pool, tried);
    for (int i : fit.inliers) level->free[i] = 0;
    horizontal.push_back(std::move(fit));
  }
  MergeSurfaces(*level->cloud, level->normals, true, o, &level->free, &horizontal);
  for (const Fit& f : horizontal) {
    for (int i : f.inliers) level->free[i] = 1;
  }
  return horizontal;
}

// The floor: the lowest horizontal plane of at least min_floor_area_m2 with (nearly) nothing
// below it; -1 when the lowest large one has too much below it. Not the plane nearest the
// lowest points: reflections and the robot's own returns lie below a real floor, and the
// lowest points of a tilted map are at one end of its floor.
int FindFloor(const std::vector<Fit>& horizontal, const Points& points, const HybridOptions& o) {
  const size_t n = points.size();
  std::vector<size_t> by_height(horizontal.size());
  std::iota(by_height.begin(), by_height.end(), 0);
  std::sort(by_height.begin(), by_height.end(), [&](size_t a, size_t b) {
    return -horizontal[a].coefficients(3) < -horizontal[b].coefficients(3);
  });
  const double leaf_area = o.leaf_m * o.leaf_m;
  for (size_t f : by_height) {
    const Fit& fit = horizontal[f];
    if (static_cast<double>(fit.inliers.size()) * leaf_area < o.min_floor_area_m2) continue;
    size_t below = 0;
    for (size_t i = 0; i < n; ++i) {
      below += HeightAt(fit.coefficients, points[i]) - points[i].z() > o.floor_band_m;
    }
    // Planes above the lowest large one have more below them.
    return static_cast<double>(below) <= o.max_points_below_floor_fraction * static_cast<double>(n)
               ? static_cast<int>(f)
               : -1;
  }
  return -1;
}

// The inliers of a horizontal fit that are the top of their ceiling region (within
// ceiling_band_m) and min_ceiling_height_m above the map's bottom.
std::vector<int> CeilingInliers(const Fit& fit, const Points& points, const CeilingTest& test,
                                const HybridOptions& o) {
  std::vector<int> kept;
  for (int i : fit.inliers) {
    const double height = HeightAt(fit.coefficients, points[i]);
    const auto it = test.column_top.find(ColumnOf(points[i], o.ceiling_region_m));
    if (it != test.column_top.end() && height >= it->second - o.ceiling_band_m &&
        height > test.bottom + o.min_ceiling_height_m) {
      kept.push_back(i);
    }
  }
  return kept;
}

// The floor (`floor_fit`, -1 for none) and the ceilings among the horizontal fits take their
// points; `lowest_ceiling` goes down to each ceiling's height. Others (table tops) stay free.
void TakeFloorAndCeilings(const std::vector<Fit>& horizontal, int floor_fit,
                          const CeilingTest& test, const HybridOptions& o, Level* level,
                          std::vector<Found>* found, double* lowest_ceiling) {
  for (size_t f = 0; f < horizontal.size(); ++f) {
    const Fit& fit = horizontal[f];
    if (static_cast<int>(f) == floor_fit) {
      for (int i : fit.inliers) level->free[i] = 0;
      found->push_back({core::PlaneKind::kFloor, fit.coefficients, fit.inliers});
      continue;
    }
    // A ceiling where it is the top of its region; elsewhere the points stay.
    const std::vector<int> kept = CeilingInliers(fit, level->points, test, o);
    if (static_cast<int>(kept.size()) >= o.min_wall_inliers) {
      for (int i : kept) level->free[i] = 0;
      found->push_back({core::PlaneKind::kCeiling, -fit.coefficients, kept});  // facing down
      *lowest_ceiling = std::min(*lowest_ceiling, -fit.coefficients(3));
    }
  }
}

// Walls of `pool` (which loses each tried plane's points): vertical, long and tall enough,
// reaching up to `wall_top_min`; each takes its points. Stops after kMaxFailedWalls planes in
// a row fail, at max_walls, or when the pool is too small for a wall.
std::vector<Fit> FitWalls(const HybridOptions& o, double wall_top_min, std::vector<int>* pool,
                          Level* level) {
  const size_t n = level->points.size();
  std::vector<Fit> walls;
  int failed = 0;
  while (static_cast<int>(walls.size()) < o.max_walls && failed < kMaxFailedWalls &&
         static_cast<int>(pool->size()) >= o.min_wall_inliers) {
    Fit fit = FitPlane(level->cloud, level->normals, *pool, level->free, false, o);
    if (fit.inliers.empty()) break;
    // Only the largest piece is judged; the rest of the plane's points may form other walls.
    fit.inliers =
        LargestPiece(*level->cloud, fit.inliers, fit.coefficients.head<3>(), o.wall_connect_cell_m);
    std::vector<char> tried(n, 0);
    for (int i : fit.inliers) tried[i] = 1;
    double length = 0, z_min = 0, z_max = 0;
    WallExtent(*level->cloud, fit.inliers, fit.coefficients.head<3>(), &length, &z_min, &z_max);
    if (static_cast<int>(fit.inliers.size()) >= o.min_wall_inliers &&
        length >= o.min_wall_length_m && z_max - z_min >= o.min_wall_height_m &&
        z_max >= wall_top_min) {
      for (int i : fit.inliers) level->free[i] = 0;
      OrientWall(*level->cloud, fit.inliers, &fit.coefficients);
      walls.push_back(std::move(fit));
      failed = 0;
    } else {
      ++failed;
    }
    RemoveFrom(pool, tried);
  }
  return walls;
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

Eigen::Vector3d EstimateUp(const Points& normals, const HybridOptions& o) {
  const Eigen::Vector3d z = Eigen::Vector3d::UnitZ();
  if (o.max_map_tilt_rad <= 0) return z;
  const double cos_tilt = std::cos(o.max_map_tilt_rad);
  std::vector<Eigen::Vector3d> near_z;
  for (const Eigen::Vector3f& nf : normals) {
    if (!nf.allFinite()) continue;
    Eigen::Vector3d n = nf.cast<double>().normalized();
    if (n.z() < 0) n = -n;
    if (n.z() >= cos_tilt) near_z.push_back(n);
  }
  if (static_cast<int>(near_z.size()) < o.min_wall_inliers) return z;
  // The densest 3 × 3 cells of the normals' x-y components (cells of the plane tolerance).
  const double cell = o.plane_angle_tolerance_rad;
  std::map<std::pair<int, int>, int> counts;
  for (const Eigen::Vector3d& n : near_z) {
    ++counts[{static_cast<int>(std::floor(n.x() / cell)),
              static_cast<int>(std::floor(n.y() / cell))}];
  }
  std::pair<int, int> best{0, 0};
  int best_count = -1;
  for (const auto& [key, count] : counts) {
    int sum = 0;
    for (int dx = -1; dx <= 1; ++dx) {
      for (int dy = -1; dy <= 1; ++dy) {
        const auto it = counts.find({key.first + dx, key.second + dy});
        if (it != counts.end()) sum += it->second;
      }
    }
    if (sum > best_count) {
      best_count = sum;
      best = key;
    }
  }
  Eigen::Vector3d up((best.first + 0.5) * cell, (best.second + 0.5) * cell, 0);
  up.z() = std::sqrt(std::max(0.0, 1 - up.head<2>().squaredNorm()));
  // Then the mean of the normals within the tolerance of it, until it settles.
  const double cos_window = std::cos(o.plane_angle_tolerance_rad);
  for (int round = 0; round < kUpRounds; ++round) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (const Eigen::Vector3d& n : near_z) {
      if (n.dot(up) >= cos_window) sum += n;
    }
    if (!(sum.norm() > 0)) break;
    const Eigen::Vector3d next = sum.normalized();
    const bool done = std::acos(std::min(1.0, next.dot(up))) < kNormalSettledRad;
    up = next;
    if (done) break;
  }
  return up;
}

std::vector<core::StructurePlane> ExtractPlanes(const Points& map_points, const Points& map_normals,
                                                const HybridOptions& o, std::vector<int>* remainder,
                                                double known_lowest_ceiling,
                                                const Eigen::Vector3d& known_up, bool floor_known) {
  std::vector<core::StructurePlane> planes;
  remainder->clear();
  const size_t n = map_points.size();
  if (n == 0) return planes;
  // The level frame: the map's up is its z (a rotation about the origin, so plane offsets are
  // the same in both frames).
  const Eigen::Vector3d up = known_up.allFinite() && known_up.norm() > 0
                                 ? Eigen::Vector3d(known_up.normalized())
                                 : EstimateUp(map_normals, o);
  const Eigen::Matrix3d to_level =
      Eigen::Quaterniond::FromTwoVectors(up, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Level level = ToLevelFrame(map_points, map_normals, to_level.cast<float>());
  std::vector<int> horizontal_pool, vertical_pool;
  CandidatePools(level.normals, &horizontal_pool, &vertical_pool);
  const CeilingTest ceiling_test = MakeCeilingTest(level.points, horizontal_pool, o);

  // Horizontal planes; then the floor and the ceilings among them.
  const std::vector<Fit> horizontal = FitHorizontalPlanes(o, &horizontal_pool, &level);
  const int floor_fit = floor_known ? -1 : FindFloor(horizontal, level.points, o);
  std::vector<Found> found;
  double lowest_ceiling = std::isfinite(known_lowest_ceiling)
                              ? known_lowest_ceiling
                              : std::numeric_limits<double>::infinity();
  TakeFloorAndCeilings(horizontal, floor_fit, ceiling_test, o, &level, &found, &lowest_ceiling);
  RemoveFrom(&vertical_pool, [&] {
    std::vector<char> t(n);
    for (size_t i = 0; i < n; ++i) t[i] = !level.free[i];
    return t;
  }());

  // Walls: vertical, long and tall enough, reaching up to (near) the ceiling.
  const double wall_top_min = std::isfinite(lowest_ceiling)
                                  ? lowest_ceiling - o.wall_top_below_ceiling_m
                                  : -std::numeric_limits<double>::infinity();
  std::vector<Fit> walls = FitWalls(o, wall_top_min, &vertical_pool, &level);
  MergeSurfaces(*level.cloud, level.normals, false, o, &level.free, &walls);
  for (Fit& w : walls) found.push_back({core::PlaneKind::kWall, w.coefficients, w.inliers});

  // Back to the map frame: the normal turns back, the offset stays.
  Cloud::Ptr map_cloud = ToPcl(map_points);
  const Eigen::Matrix3d to_map = to_level.transpose();
  for (const Found& f : found) {
    Eigen::Vector4d c;
    c << to_map * f.coefficients.head<3>(), f.coefficients(3);
    planes.push_back(MakePlane(*map_cloud, f.inliers, c, f.kind));
  }
  for (size_t i = 0; i < n; ++i) {
    if (level.free[i]) remainder->push_back(static_cast<int>(i));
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
