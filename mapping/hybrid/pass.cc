// The hybrid pass: downsample, structure, clusters, recognition, meshes; stable ids; the
// incremental pass over a dirty region.
#include "mapping/hybrid/pass.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <set>
#include <thread>
#include <unordered_set>

#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "mapping/geometry/voxel.h"
#include "mapping/hybrid/internal.h"

namespace hybridmap::mapping {
namespace {

using internal::Downsample;
using internal::Points;
using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

absl::Status CheckFinite(const core::PointCloud& cloud) {
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    if (!cloud.points[i].allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("map point %d is not finite (NaN or Inf)", i));
    }
  }
  return absl::OkStatus();
}

// The points of `indices`, in their order.
Points Gather(const Points& points, const std::vector<int>& indices) {
  Points out(indices.size());
  for (size_t i = 0; i < indices.size(); ++i) out[i] = points[indices[i]];
  return out;
}

Eigen::AlignedBox3f BoxOf(const Points& points) {
  Eigen::AlignedBox3f box;
  for (const Eigen::Vector3f& p : points) box.extend(p);
  return box;
}

// The floor's height above the map origin's x-y, NaN without a floor.
double PlaneHeightOrNan(const std::vector<core::StructurePlane>& planes) {
  for (const core::StructurePlane& p : planes) {
    if (p.kind == core::PlaneKind::kFloor) return -p.coefficients(3) / p.coefficients(2);
  }
  return std::numeric_limits<double>::quiet_NaN();
}

// The up of a previous pass's level frame: the mean of its floor's and ceilings' normals (facing
// up), weighted by their inliers; NaN without horizontal planes.
Eigen::Vector3d UpOfPlanes(const std::vector<core::StructurePlane>& planes) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  for (const core::StructurePlane& p : planes) {
    if (p.kind == core::PlaneKind::kWall) continue;
    const Eigen::Vector3d n = p.coefficients.head<3>().normalized();
    sum += static_cast<double>(p.inliers.size()) * (n.z() < 0 ? -n : n);
  }
  if (!(sum.norm() > 0)) return Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  return sum.normalized();
}

// Inliers downsampled to the structure leaf and projected onto the plane (the plane is the
// structure; 2 coordinates in it describe an inlier, core/hybrid_size.h), then the outline.
void FinishPlane(const HybridOptions& o, core::StructurePlane* plane) {
  if (o.plane_inlier_leaf_m > 0) plane->inliers = Downsample(plane->inliers, o.plane_inlier_leaf_m);
  const Eigen::Vector3d n = plane->coefficients.head<3>();
  for (Eigen::Vector3f& p : plane->inliers) {
    const Eigen::Vector3d q = p.cast<double>();
    p = (q - (n.dot(q) + plane->coefficients(3)) * n).cast<float>();
  }
  plane->outline = internal::PlaneOutline(plane->inliers, plane->coefficients);
}

bool SamePlane(const core::StructurePlane& a, const core::StructurePlane& b) {
  constexpr double kMaxAngleRad = 3.0 * M_PI / 180;
  constexpr double kMaxOffsetM = 0.05;
  if (a.kind != b.kind) return false;
  const double cosine = a.coefficients.head<3>().dot(b.coefficients.head<3>());
  return cosine >= std::cos(kMaxAngleRad) &&
         std::abs(a.coefficients(3) - b.coefficients(3)) <= kMaxOffsetM;
}

// Plane ids from `previous` where a plane matches; new ones after the largest id in use.
void AssignPlaneIds(const core::HybridMap* previous, std::vector<core::StructurePlane>* planes) {
  uint64_t next = 1;
  if (previous) {
    for (const core::StructurePlane& p : previous->planes) next = std::max(next, p.id + 1);
  }
  std::vector<char> used(previous ? previous->planes.size() : 0, 0);
  for (core::StructurePlane& plane : *planes) {
    if (plane.id != 0) continue;
    for (size_t k = 0; k < used.size(); ++k) {
      if (!used[k] && SamePlane(plane, previous->planes[k])) {
        plane.id = previous->planes[k].id;
        used[k] = 1;
        break;
      }
    }
    if (plane.id == 0) plane.id = next++;
  }
}

uint64_t ObjectNumber(const std::string& id) {
  uint64_t n = 0;
  return (id.size() > 4 && id.rfind("obj-", 0) == 0 && absl::SimpleAtoi(id.substr(4), &n)) ? n : 0;
}

// Object ids from `previous` for the same model within 10 cm; others numbered after. Objects
// that already have an id (carried over by an incremental pass) keep it, and no other object
// takes it.
void AssignObjectIds(const core::HybridMap* previous, std::vector<core::ObjectInstance>* objects) {
  constexpr double kSameObjectM = 0.10;
  uint64_t next = 1;
  std::set<std::string> used;
  for (const core::ObjectInstance& o : *objects) {
    if (!o.id.empty()) used.insert(o.id);
    next = std::max(next, ObjectNumber(o.id) + 1);
  }
  if (previous) {
    for (const core::ObjectInstance& o : previous->objects)
      next = std::max(next, ObjectNumber(o.id) + 1);
  }
  for (core::ObjectInstance& obj : *objects) {
    if (!obj.id.empty()) continue;
    if (previous) {
      for (const core::ObjectInstance& p : previous->objects) {
        if (p.model_id == obj.model_id && !used.count(p.id) &&
            (p.pose.translation - obj.pose.translation).norm() <= kSameObjectM) {
          obj.id = p.id;
          break;
        }
      }
    }
    if (obj.id.empty()) obj.id = absl::StrFormat("obj-%06d", next++);
    used.insert(obj.id);
  }
}

// Furniture stands upright: pieces of one object the sensor saw apart (a table top over its
// legs) lie one above the other. Clusters whose x-y boxes overlap by more than half of the
// smaller one are merged (largest first, deterministic); so are pieces closer than `gap_m`
// whose union still fits in the footprint of one library model (`object_diagonal_m`: the
// largest footprint diagonal), e.g. the side panel and the front of an open shelf.
std::vector<std::vector<int>> MergeStacked(const Points& points,
                                           std::vector<std::vector<int>> clusters, double gap_m,
                                           double object_diagonal_m) {
  constexpr double kMinOverlap = 0.5;
  auto box2 = [&](const std::vector<int>& c) {
    Eigen::AlignedBox2f b;
    for (int i : c) b.extend(points[i].head<2>());
    return b;
  };
  bool merged = true;
  while (merged) {
    merged = false;
    for (size_t a = 0; a < clusters.size() && !merged; ++a) {
      const Eigen::AlignedBox2f ba = box2(clusters[a]);
      for (size_t b = a + 1; b < clusters.size() && !merged; ++b) {
        const Eigen::AlignedBox2f bb = box2(clusters[b]);
        const Eigen::AlignedBox2f i = ba.intersection(bb);
        const double smaller = std::min(ba.volume(), bb.volume());
        const bool stacked = !i.isEmpty() && smaller > 0 && i.volume() > kMinOverlap * smaller;
        const float gap = (ba.min() - bb.max()).cwiseMax(bb.min() - ba.max()).maxCoeff();
        const bool pieces = gap <= gap_m && ba.merged(bb).diagonal().norm() <= object_diagonal_m;
        if (stacked || pieces) {
          clusters[a].insert(clusters[a].end(), clusters[b].begin(), clusters[b].end());
          std::sort(clusters[a].begin(), clusters[a].end());
          clusters.erase(clusters.begin() + b);
          merged = true;
        }
      }
    }
  }
  return clusters;
}

// A wall of the structure as SplitWallResidue sees it: unit normal, offset, and the extent of
// its outline along the wall (u).
struct WallBand {
  Eigen::Vector3f n, u;
  float d = 0, u_lo = 0, u_hi = 0;
};

std::vector<WallBand> WallBands(const std::vector<core::StructurePlane>& structure) {
  std::vector<WallBand> walls;
  for (const core::StructurePlane& p : structure) {
    if (p.kind != core::PlaneKind::kWall || p.outline.empty()) continue;
    WallBand w;
    const double norm = p.coefficients.head<3>().norm();
    w.n = (p.coefficients.head<3>() / norm).cast<float>();
    w.d = static_cast<float>(p.coefficients(3) / norm);
    w.u = Eigen::Vector3f(-w.n.y(), w.n.x(), 0).normalized();
    w.u_lo = std::numeric_limits<float>::max();
    w.u_hi = -w.u_lo;
    for (const Eigen::Vector3f& q : p.outline) {
      w.u_lo = std::min(w.u_lo, w.u.dot(q));
      w.u_hi = std::max(w.u_hi, w.u.dot(q));
    }
    walls.push_back(w);
  }
  return walls;
}

// Whether `q` is within `band` of a wall's plane, inside the wall's outline along it.
bool NearWall(const Eigen::Vector3f& q, const std::vector<WallBand>& walls, float band) {
  bool near = false;
  for (const WallBand& w : walls) {
    const float u = w.u.dot(q);
    near = near || (std::abs(w.n.dot(q) + w.d) <= band && u >= w.u_lo && u <= w.u_hi);
  }
  return near;
}

// One wide cluster `c` split (see SplitWallResidue): appends to `out` the Euclidean clusters of
// its points off the walls, then (if not empty) the residue with the pieces too small.
void SplitCluster(const Points& points, const std::vector<int>& c,
                  const std::vector<WallBand>& walls, const HybridOptions& o, int min_points,
                  std::vector<std::vector<int>>* out) {
  const float band = static_cast<float>(2 * o.plane_distance_m);
  std::vector<int> residue;
  Points off_wall;
  std::vector<int> off_index;
  for (int i : c) {
    const Eigen::Vector3f& q = points[i];
    if (NearWall(q, walls, band)) {
      residue.push_back(i);
    } else {
      off_wall.push_back(q);
      off_index.push_back(i);
    }
  }
  std::vector<char> placed(off_wall.size(), 0);
  for (const std::vector<int>& piece : internal::EuclideanClusters(
           off_wall, o.cluster_tolerance_m, min_points, o.max_cluster_points)) {
    std::vector<int> members;
    for (int k : piece) {
      members.push_back(off_index[k]);
      placed[k] = 1;
    }
    std::sort(members.begin(), members.end());
    out->push_back(std::move(members));
  }
  for (size_t k = 0; k < off_wall.size(); ++k) {
    if (!placed[k]) residue.push_back(off_index[k]);
  }
  if (!residue.empty()) {
    std::sort(residue.begin(), residue.end());
    out->push_back(std::move(residue));
  }
}

// A cluster wider than any furniture (max_recognition_extent_m) is mostly a strip of wall
// residue (points just beyond the plane distance of a wall: door frames, uneven plaster) with
// whatever stands against the wall in it. Its points within twice the plane distance of a wall
// (inside the wall's outline) are taken out and the rest is clustered again, so an object
// against the wall reaches recognition on its own; the residue and the pieces below the
// minimum size stay together as one cluster (meshed as before).
std::vector<std::vector<int>> SplitWallResidue(const Points& points,
                                               std::vector<std::vector<int>> clusters,
                                               const std::vector<core::StructurePlane>& structure,
                                               const HybridOptions& o, int min_points) {
  const std::vector<WallBand> walls = WallBands(structure);
  std::vector<std::vector<int>> out;
  for (std::vector<int>& c : clusters) {
    Eigen::AlignedBox2f box;
    for (int i : c) box.extend(points[i].head<2>());
    if (walls.empty() || box.diagonal().norm() <= o.max_recognition_extent_m) {
      out.push_back(std::move(c));
      continue;
    }
    SplitCluster(points, c, walls, o, min_points, &out);
  }
  return out;
}

// Clusters of `remainder` → clusters, objects, meshes appended to `map`.
// Incremental passes: a recomputed cluster equal to a previous one (`reuse`: the same point count
// within 2 % and the same box within two leaves) IS that cluster: it keeps its id, its objects
// and its meshes (ids too); recognition and meshing run only for new or changed clusters.
struct Reusable {
  const core::HybridMap* previous = nullptr;
  std::vector<const core::Cluster*> clusters;
};

const core::Cluster* FindSame(const Reusable* reuse, const Points& points, double leaf,
                              std::vector<char>* taken) {
  if (reuse == nullptr) return nullptr;
  const Eigen::AlignedBox3f box = BoxOf(points);
  for (size_t k = 0; k < reuse->clusters.size(); ++k) {
    const core::Cluster* c = reuse->clusters[k];
    if ((*taken)[k]) continue;
    const double n = static_cast<double>(c->points.size());
    if (std::abs(n - static_cast<double>(points.size())) > 0.02 * n) continue;
    const Eigen::AlignedBox3f b = BoxOf(c->points);
    if ((b.min() - box.min()).cwiseAbs().maxCoeff() <= 2 * leaf &&
        (b.max() - box.max()).cwiseAbs().maxCoeff() <= 2 * leaf) {
      (*taken)[k] = 1;
      return c;
    }
  }
  return nullptr;
}

// The largest footprint diagonal of the library's models (0 for an empty library).
double LargestObjectDiagonal(const RecognitionLibrary& library) {
  double object_diagonal = 0;
  for (const RecognitionModel& m : library.models()) {
    object_diagonal = std::max<double>(object_diagonal, m.size_m.head<2>().norm());
  }
  return object_diagonal;
}

// The clusters of `rest`: Euclidean clusters, pieces of one object merged (MergeStacked), wall
// residue split off the wide ones (SplitWallResidue).
std::vector<std::vector<int>> ClusterRemainder(const Points& rest,
                                               const std::vector<core::StructurePlane>& structure,
                                               const RecognitionLibrary& library,
                                               const HybridOptions& o, int min_points) {
  return SplitWallResidue(
      rest,
      MergeStacked(rest,
                   internal::EuclideanClusters(rest, o.cluster_tolerance_m, min_points,
                                               o.max_cluster_points),
                   2 * o.cluster_tolerance_m, LargestObjectDiagonal(library)),
      structure, o, min_points);
}

// What recognition and meshing made of one cluster.
struct ClusterResult {
  core::Cluster cluster;
  const core::Cluster* same = nullptr;  // the previous cluster it equals (incremental passes)
  std::vector<core::ObjectInstance> objects;
  std::vector<core::TriangleMesh> meshes;
  double recognition_s = 0, mesh_s = 0;
};

// Recognition of `r`'s cluster (`normals`: of its points), then one mesh per connected piece of
// what no object explains.
void RecogniseAndMesh(const internal::Recogniser& recogniser, const Points& normals, double floor_z,
                      const HybridOptions& o, int min_points, ClusterResult* r) {
  Clock::time_point t0 = Clock::now();
  const std::vector<int> unexplained =
      recogniser.Recognise(r->cluster.points, normals, 0, floor_z, &r->objects);
  r->recognition_s = Since(t0);
  t0 = Clock::now();
  // What no object explains: one mesh per connected piece.
  Points left;
  for (int i : unexplained) left.push_back(r->cluster.points[i]);
  for (const std::vector<int>& piece :
       internal::EuclideanClusters(left, o.cluster_tolerance_m, min_points, o.max_cluster_points)) {
    Points pts;
    for (int i : piece) pts.push_back(left[i]);
    core::TriangleMesh mesh = internal::TriangulateCluster(pts, o);
    if (!mesh.triangles.empty()) r->meshes.push_back(std::move(mesh));
  }
  r->mesh_s = Since(t0);
}

// Runs `work` on `threads` threads, this one among them, and waits for all.
template <typename Work>
void RunOnThreads(int threads, const Work& work) {
  std::vector<std::thread> workers;
  for (int w = 1; w < threads; ++w) workers.emplace_back(work);
  work();
  for (std::thread& w : workers) w.join();
}

// Appends the results to `map` in cluster order: a cluster equal to a previous one as that
// one, with its objects and meshes as they were; a new one with new cluster and mesh ids.
void AppendResults(std::vector<ClusterResult>* results, const Reusable* reuse,
                   uint64_t* next_cluster, uint64_t* next_mesh, core::HybridMap* map,
                   HybridStats* stats) {
  for (ClusterResult& r : *results) {
    if (r.same != nullptr) {  // the previous cluster, with its objects and meshes as they were
      ++stats->reused_clusters;
      for (const core::ObjectInstance& obj : reuse->previous->objects) {
        if (obj.cluster_id == r.same->id) map->objects.push_back(obj);
      }
      for (const core::TriangleMesh& mesh : reuse->previous->meshes) {
        if (mesh.cluster_id == r.same->id) map->meshes.push_back(mesh);
      }
      map->clusters.push_back(*r.same);
      continue;
    }
    ++stats->recognised_clusters;
    r.cluster.id = (*next_cluster)++;
    for (core::ObjectInstance& obj : r.objects) {
      obj.cluster_id = r.cluster.id;
      map->objects.push_back(std::move(obj));
    }
    for (core::TriangleMesh& mesh : r.meshes) {
      mesh.id = (*next_mesh)++;
      mesh.cluster_id = r.cluster.id;
      map->meshes.push_back(std::move(mesh));
    }
    map->clusters.push_back(std::move(r.cluster));
    stats->recognition_s += r.recognition_s;
    stats->mesh_s += r.mesh_s;
  }
}

void ClustersObjectsMeshes(const Points& points, const Points& normals,
                           const std::vector<int>& remainder, double floor_z,
                           const std::vector<core::StructurePlane>& structure,
                           const RecognitionLibrary& library, const HybridOptions& o,
                           uint64_t* next_cluster, uint64_t* next_mesh, core::HybridMap* map,
                           HybridStats* stats, const Reusable* reuse = nullptr) {
  Clock::time_point t = Clock::now();
  const Points rest = Gather(points, remainder), rest_n = Gather(normals, remainder);
  const int min_points = EffectiveMinClusterPoints(o);
  const std::vector<std::vector<int>> clusters =
      ClusterRemainder(rest, structure, library, o, min_points);
  // Recognition and meshing per cluster on o.threads workers; results kept per cluster and
  // appended in cluster order, so they do not depend on the thread count.
  std::vector<ClusterResult> results(clusters.size());
  std::vector<char> taken(reuse ? reuse->clusters.size() : 0, 0);
  for (size_t k = 0; k < clusters.size(); ++k) {
    for (int i : clusters[k]) results[k].cluster.points.push_back(rest[i]);
    results[k].same = FindSame(reuse, results[k].cluster.points, o.leaf_m, &taken);
  }
  stats->cluster_s += Since(t);
  const internal::Recogniser recogniser(library, o, structure, points);
  std::atomic<size_t> next{0};
  RunOnThreads(o.threads, [&] {
    for (size_t k = next++; k < clusters.size(); k = next++) {
      if (results[k].same != nullptr) continue;
      RecogniseAndMesh(recogniser, Gather(rest_n, clusters[k]), floor_z, o, min_points,
                       &results[k]);
    }
  });
  AppendResults(&results, reuse, next_cluster, next_mesh, map, stats);
}

void FillCounts(const core::HybridMap& map, HybridStats* s) {
  s->planes = static_cast<int>(map.planes.size());
  s->clusters = static_cast<int>(map.clusters.size());
  s->objects = static_cast<int>(map.objects.size());
  s->meshes = static_cast<int>(map.meshes.size());
}

}  // namespace

absl::StatusOr<core::HybridMap> BuildHybridMap(const core::PointCloud& map_points,
                                               const RecognitionLibrary& library,
                                               const HybridOptions& options, HybridStats* stats,
                                               const core::HybridMap* previous) {
  if (absl::Status s = ValidateHybridOptions(options); !s.ok()) return s;
  if (absl::Status s = CheckFinite(map_points); !s.ok()) return s;
  HybridStats local;
  HybridStats& st = stats ? *stats : local;
  st = HybridStats{};
  const Clock::time_point start = Clock::now();
  st.input_points = map_points.size();
  Clock::time_point t = Clock::now();
  const Points points = VoxelDownsample(map_points, options.leaf_m).points;
  st.downsampled_points = points.size();
  st.downsample_s = Since(t);

  t = Clock::now();
  const Points normals = internal::EstimateNormals(points, options.normal_radius_m);
  st.normals_s = Since(t);
  std::vector<int> remainder;
  core::HybridMap map;
  map.planes = internal::ExtractPlanes(points, normals, options, &remainder,
                                       std::numeric_limits<double>::quiet_NaN());
  for (core::StructurePlane& plane : map.planes) {
    st.structure_points += plane.inliers.size();
    FinishPlane(options, &plane);
  }
  AssignPlaneIds(previous, &map.planes);
  st.remainder_points = remainder.size();
  st.structure_s = Since(t);

  double floor_z = PlaneHeightOrNan(map.planes);
  if (!std::isfinite(floor_z)) floor_z = BoxOf(points).min().z();
  uint64_t next_cluster = 1, next_mesh = 1;
  ClustersObjectsMeshes(points, normals, remainder, floor_z, map.planes, library, options,
                        &next_cluster, &next_mesh, &map, &st);
  AssignObjectIds(previous, &map.objects);
  FillCounts(map, &st);
  st.total_s = Since(start);
  return map;
}

// Cell (ix, iy) packed as (ix + 2^30) · 2^32 + (iy + 2^30): |index| < 2^30 (±268 000 km at 25 cm).
constexpr int64_t kCellOffset = int64_t{1} << 30;

int64_t HybridUpdateRegion::CellKey(float x, float y) const {
  const auto ix = static_cast<int64_t>(std::floor(x / cell_m));
  const auto iy = static_cast<int64_t>(std::floor(y / cell_m));
  return (ix + kCellOffset) << 32 | (iy + kCellOffset);
}

bool HybridUpdateRegion::ReadsAny(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi) const {
  const Eigen::AlignedBox2f square(lo, hi);
  if (!square.intersects(read_bounds)) return false;
  const Eigen::AlignedBox2f clipped = square.intersection(read_bounds);
  for (float x = clipped.min().x(); x < clipped.max().x() + cell_m; x += cell_m) {
    for (float y = clipped.min().y(); y < clipped.max().y() + cell_m; y += cell_m) {
      if (read.count(CellKey(std::min(x, clipped.max().x()), std::min(y, clipped.max().y())))) {
        return true;
      }
    }
  }
  return false;
}

namespace {

// Marks the cells of the x-y box [lo - grow, hi + grow].
void AddCells(const Eigen::Vector2f& lo, const Eigen::Vector2f& hi, float grow,
              HybridUpdateRegion* r, std::unordered_set<int64_t>* cells) {
  const float c = static_cast<float>(r->cell_m);
  const int64_t x0 = static_cast<int64_t>(std::floor((lo.x() - grow) / c));
  const int64_t x1 = static_cast<int64_t>(std::floor((hi.x() + grow) / c));
  const int64_t y0 = static_cast<int64_t>(std::floor((lo.y() - grow) / c));
  const int64_t y1 = static_cast<int64_t>(std::floor((hi.y() + grow) / c));
  for (int64_t ix = x0; ix <= x1; ++ix) {
    for (int64_t iy = y0; iy <= y1; ++iy) {
      cells->insert(
          r->CellKey((static_cast<float>(ix) + 0.5f) * c, (static_cast<float>(iy) + 0.5f) * c));
    }
  }
}

// A previous plane explains points this far outside its outline's (or inliers') box, with
// normals within this of its own (60°, as the structure's inlier test).
constexpr float kPlaneBoxMarginM = 1.0f;
constexpr double kPlaneNormalCos = 0.5;

// What an incremental pass keeps of the previous one (see CarryOver).
struct Carried {
  Reusable reuse;                            // the previous clusters that are re-clustered
  std::unordered_set<int64_t> voxels;        // voxels of carried clusters: not re-clustered
  uint64_t next_cluster = 1, next_mesh = 1;  // after the previous ids
};

// The previous clusters outside the work region (not recomputed), with their objects and meshes,
// appended to `map`; the recomputed ones may be reused as they were (FindSame).
Carried CarryOver(const core::HybridMap& previous, const HybridUpdateRegion& region,
                  const HybridOptions& options, core::HybridMap* map) {
  Carried carried;
  const std::set<uint64_t> dropped(region.recomputed_clusters.begin(),
                                   region.recomputed_clusters.end());
  const float inv_leaf = static_cast<float>(1.0 / options.leaf_m);
  carried.reuse.previous = &previous;
  for (const core::Cluster& c : previous.clusters) {
    carried.next_cluster = std::max(carried.next_cluster, c.id + 1);
    if (dropped.count(c.id)) {
      carried.reuse.clusters.push_back(&c);
      continue;
    }
    map->clusters.push_back(c);
    for (const Eigen::Vector3f& p : c.points) {
      if (region.Works(p)) carried.voxels.insert(VoxelKeyOf(p, inv_leaf));
    }
  }
  for (const core::ObjectInstance& o : previous.objects) {
    if (!dropped.count(o.cluster_id)) map->objects.push_back(o);
  }
  for (const core::TriangleMesh& m : previous.meshes) {
    carried.next_mesh = std::max(carried.next_mesh, m.id + 1);
    if (!dropped.count(m.cluster_id)) map->meshes.push_back(m);
  }
  return carried;
}

// The map points of the read region only, voxel-downsampled; `st` gets both counts.
Points ReadRegionPoints(const core::PointCloud& map_points, const HybridUpdateRegion& region,
                        const HybridOptions& options, HybridStats* st) {
  core::PointCloud cropped;
  for (const Eigen::Vector3f& p : map_points.points) {
    if (region.Reads(p)) cropped.points.push_back(p);
  }
  st->input_points = cropped.points.size();
  Points points = VoxelDownsample(cropped, options.leaf_m).points;
  st->downsampled_points = points.size();
  return points;
}

// The work points no carried cluster holds: those a plane explains, per plane, and the rest.
struct PlaneAssignment {
  std::vector<Points> plane_points;
  std::vector<int> unassigned;  // indices into the points
};

// Each work point not in a carried voxel goes to the first of `planes` it lies within
// plane_distance_m of, with an agreeing normal (or none) and inside the plane's box.
PlaneAssignment AssignToPlanes(const Points& points, const Points& normals,
                               const HybridUpdateRegion& region,
                               const std::unordered_set<int64_t>& carried_voxels,
                               const std::vector<core::StructurePlane>& planes,
                               const HybridOptions& options) {
  const float inv_leaf = static_cast<float>(1.0 / options.leaf_m);
  PlaneAssignment a;
  a.plane_points.resize(planes.size());
  std::vector<Eigen::AlignedBox3f> plane_boxes;
  for (const core::StructurePlane& p : planes) {
    Eigen::AlignedBox3f b = BoxOf(p.outline.empty() ? p.inliers : p.outline);
    b.min() -= Eigen::Vector3f::Constant(kPlaneBoxMarginM);
    b.max() += Eigen::Vector3f::Constant(kPlaneBoxMarginM);
    plane_boxes.push_back(b);
  }
  for (size_t i = 0; i < points.size(); ++i) {
    if (!region.Works(points[i]) || carried_voxels.count(VoxelKeyOf(points[i], inv_leaf))) {
      continue;
    }
    int owner = -1;
    for (size_t k = 0; k < planes.size() && owner < 0; ++k) {
      const Eigen::Vector3d n = planes[k].coefficients.head<3>();
      const double dist = n.dot(points[i].cast<double>()) + planes[k].coefficients(3);
      const bool normal_ok =
          !normals[i].allFinite() || std::abs(normals[i].cast<double>().dot(n)) >= kPlaneNormalCos;
      if (std::abs(dist) <= options.plane_distance_m && normal_ok &&
          plane_boxes[k].contains(points[i])) {
        owner = static_cast<int>(k);
      }
    }
    if (owner >= 0) {
      a.plane_points[owner].push_back(points[i]);
    } else {
      a.unassigned.push_back(static_cast<int>(i));
    }
  }
  return a;
}

// The lowest ceiling's height along up (its offset: the normal faces down); NaN without one.
double LowestCeiling(const std::vector<core::StructurePlane>& planes) {
  double lowest_ceiling = std::numeric_limits<double>::quiet_NaN();
  for (const core::StructurePlane& p : planes) {
    if (p.kind != core::PlaneKind::kCeiling) continue;
    const double h = p.coefficients(3);  // along up: the normal faces down
    if (!(h >= lowest_ceiling)) lowest_ceiling = h;
  }
  return lowest_ceiling;
}

bool HasFloor(const std::vector<core::StructurePlane>& planes) {
  return std::any_of(planes.begin(), planes.end(), [](const core::StructurePlane& p) {
    return p.kind == core::PlaneKind::kFloor;
  });
}

// Each `found` plane that is one of `planes` (SamePlane) adds its inliers to that plane's
// points; the others are appended to `planes` (with no points yet).
void AddFoundPlanes(const std::vector<core::StructurePlane>& found,
                    std::vector<core::StructurePlane>* planes, std::vector<Points>* plane_points) {
  for (const core::StructurePlane& plane : found) {
    bool merged = false;
    for (size_t k = 0; k < planes->size() && !merged; ++k) {
      if (SamePlane(plane, (*planes)[k])) {
        (*plane_points)[k].insert((*plane_points)[k].end(), plane.inliers.begin(),
                                  plane.inliers.end());
        merged = true;
      }
    }
    if (!merged) {
      planes->push_back(plane);
      plane_points->emplace_back();
    }
  }
}

// A previous plane's inliers in the work region are replaced by the points it explains now;
// new planes (from index `previous_planes` on) keep theirs and add those. Every plane that
// changed is finished again and its inliers counted in `st`.
void RefreshInliers(size_t previous_planes, const HybridUpdateRegion& region,
                    const std::vector<Points>& plane_points, const HybridOptions& options,
                    std::vector<core::StructurePlane>* planes, HybridStats* st) {
  for (size_t k = 0; k < planes->size(); ++k) {
    core::StructurePlane& plane = (*planes)[k];
    const bool is_new = k >= previous_planes;
    Points inliers;
    for (const Eigen::Vector3f& p : plane.inliers) {
      if (is_new || !region.Works(p)) inliers.push_back(p);
    }
    if (inliers.size() == plane.inliers.size() && plane_points[k].empty() && !is_new) continue;
    inliers.insert(inliers.end(), plane_points[k].begin(), plane_points[k].end());
    plane.inliers = std::move(inliers);
    st->structure_points += plane.inliers.size();
    FinishPlane(options, &plane);
  }
}
}  // namespace

absl::StatusOr<HybridUpdateRegion> PlanHybridUpdate(const std::vector<Eigen::AlignedBox3f>& dirty,
                                                    const core::HybridMap& previous,
                                                    const HybridOptions& options) {
  if (absl::Status s = ValidateHybridOptions(options); !s.ok()) return s;
  if (dirty.empty()) return absl::InvalidArgumentError("dirty region is empty (no box)");
  for (size_t i = 0; i < dirty.size(); ++i) {
    if (dirty[i].isEmpty() || !dirty[i].min().allFinite() || !dirty[i].max().allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrFormat("dirty region box %d is empty or not finite", i));
    }
  }
  HybridUpdateRegion r;
  const float tol = static_cast<float>(options.cluster_tolerance_m);
  std::vector<Eigen::AlignedBox2f> grown;
  for (const Eigen::AlignedBox3f& b : dirty) {
    grown.emplace_back(b.min().head<2>() - Eigen::Vector2f::Constant(tol),
                       b.max().head<2>() + Eigen::Vector2f::Constant(tol));
    AddCells(b.min().head<2>(), b.max().head<2>(), tol, &r, &r.dirty);
  }
  r.work = r.dirty;
  // Previous clusters within reach of new points are re-clustered whole.
  for (const core::Cluster& c : previous.clusters) {
    const Eigen::AlignedBox3f box = BoxOf(c.points);
    if (box.isEmpty()) continue;
    const Eigen::AlignedBox2f xy(box.min().head<2>(), box.max().head<2>());
    if (std::none_of(grown.begin(), grown.end(),
                     [&](const Eigen::AlignedBox2f& g) { return g.intersects(xy); })) {
      continue;
    }
    r.recomputed_clusters.push_back(c.id);
    AddCells(xy.min(), xy.max(), tol, &r, &r.work);
  }
  // Read = work dilated by the normal radius and a leaf.
  const int dilate =
      static_cast<int>(std::ceil((options.normal_radius_m + options.leaf_m) / r.cell_m));
  const float c = static_cast<float>(r.cell_m);
  for (int64_t key : r.work) {
    const float x = (static_cast<float>((key >> 32) - kCellOffset) + 0.5f) * c;
    const float y = (static_cast<float>((key & 0xffffffff) - kCellOffset) + 0.5f) * c;
    for (int dx = -dilate; dx <= dilate; ++dx) {
      for (int dy = -dilate; dy <= dilate; ++dy) {
        const Eigen::Vector2f p(x + dx * c, y + dy * c);
        r.read.insert(r.CellKey(p.x(), p.y()));
        r.read_bounds.extend(p - Eigen::Vector2f::Constant(0.5f * c));
        r.read_bounds.extend(p + Eigen::Vector2f::Constant(0.5f * c));
      }
    }
  }
  return r;
}

absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud& map_points,
                                                const Eigen::AlignedBox3f& dirty,
                                                const core::HybridMap& previous,
                                                const RecognitionLibrary& library,
                                                const HybridOptions& options, HybridStats* stats) {
  return UpdateHybridMap(map_points, std::vector<Eigen::AlignedBox3f>{dirty}, previous, library,
                         options, stats);
}

absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud& map_points,
                                                const std::vector<Eigen::AlignedBox3f>& dirty,
                                                const core::HybridMap& previous,
                                                const RecognitionLibrary& library,
                                                const HybridOptions& options, HybridStats* stats) {
  absl::StatusOr<HybridUpdateRegion> planned = PlanHybridUpdate(dirty, previous, options);
  if (!planned.ok()) return planned.status();
  const HybridUpdateRegion& region = *planned;
  if (absl::Status s = CheckFinite(map_points); !s.ok()) return s;
  HybridStats local;
  HybridStats& st = stats ? *stats : local;
  st = HybridStats{};
  const Clock::time_point start = Clock::now();

  // Carry over the clusters (and their objects and meshes) outside the work region.
  core::HybridMap map;
  Carried carried = CarryOver(previous, region, options, &map);

  // The map points of the read region only.
  Clock::time_point t = Clock::now();
  const Points points = ReadRegionPoints(map_points, region, options, &st);
  st.downsample_s = Since(t);

  // Structure: work points explained by a previous plane go to it; the rest may hold new planes.
  t = Clock::now();
  const Points normals = internal::EstimateNormals(points, options.normal_radius_m);
  st.normals_s = Since(t);
  map.planes = previous.planes;
  PlaneAssignment assigned =
      AssignToPlanes(points, normals, region, carried.voxels, map.planes, options);
  // New planes in what is left in the dirty cells (their floor/ceiling tests see those only);
  // the rest of the work region was judged by the previous pass and stays remainder.
  std::vector<int> searched, remainder;
  for (int i : assigned.unassigned) (region.Dirty(points[i]) ? searched : remainder).push_back(i);
  std::vector<int> left_rest;
  // The previous pass's level frame (the dirty cells alone may show too little floor to tell),
  // and its floor if it has one.
  const std::vector<core::StructurePlane> found = internal::ExtractPlanes(
      Gather(points, searched), Gather(normals, searched), options, &left_rest,
      LowestCeiling(previous.planes), UpOfPlanes(previous.planes), HasFloor(previous.planes));
  AddFoundPlanes(found, &map.planes, &assigned.plane_points);
  RefreshInliers(previous.planes.size(), region, assigned.plane_points, options, &map.planes, &st);
  AssignPlaneIds(&previous, &map.planes);
  st.structure_s = Since(t);

  // Clusters of the work region; unchanged ones keep what they had.
  for (int i : left_rest) remainder.push_back(searched[i]);
  std::sort(remainder.begin(), remainder.end());
  st.remainder_points = remainder.size();
  double floor_z = PlaneHeightOrNan(map.planes);
  if (!std::isfinite(floor_z)) floor_z = BoxOf(points).min().z();
  ClustersObjectsMeshes(points, normals, remainder, floor_z, map.planes, library, options,
                        &carried.next_cluster, &carried.next_mesh, &map, &st, &carried.reuse);
  AssignObjectIds(&previous, &map.objects);
  FillCounts(map, &st);
  st.total_s = Since(start);
  return map;
}

namespace internal {

Points Downsample(const Points& points, double leaf_m) {
  core::PointCloud c;
  c.points = points;
  return VoxelDownsample(c, leaf_m).points;
}

}  // namespace internal
}  // namespace hybridmap::mapping
