// The hybrid pass: downsample, structure, clusters, recognition, meshes; stable ids; the
// incremental pass over a dirty region.
#include "server/mapping/hybrid_pass.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <thread>

#include "absl/strings/numbers.h"
#include "absl/strings/str_format.h"
#include "server/mapping/hybrid_internal.h"
#include "server/mapping/voxel.h"

namespace hybridmap::mapping {
namespace {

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

Points Downsample(const Points& points, double leaf) {
  core::PointCloud c;
  c.points = points;
  return VoxelDownsample(c, leaf).points;
}

Eigen::AlignedBox3f BoxOf(const Points& points) {
  Eigen::AlignedBox3f box;
  for (const Eigen::Vector3f& p : points) box.extend(p);
  return box;
}

double PlaneHeightOrNan(const std::vector<core::StructurePlane>& planes) {
  for (const core::StructurePlane& p : planes) {
    if (p.kind == core::PlaneKind::kFloor) return -p.coefficients(3);
  }
  return std::numeric_limits<double>::quiet_NaN();
}

void FinishPlane(const HybridOptions& o, core::StructurePlane* plane) {
  if (o.plane_inlier_leaf_m > 0) plane->inliers = Downsample(plane->inliers, o.plane_inlier_leaf_m);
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

// Object ids from `previous` for the same model within 10 cm; others numbered after.
void AssignObjectIds(const core::HybridMap* previous, std::vector<core::ObjectInstance>* objects) {
  constexpr double kSameObjectM = 0.10;
  uint64_t next = 1;
  if (previous) {
    for (const core::ObjectInstance& o : previous->objects)
      next = std::max(next, ObjectNumber(o.id) + 1);
  }
  for (core::ObjectInstance& obj : *objects) {
    if (!obj.id.empty()) continue;
    if (previous) {
      for (const core::ObjectInstance& p : previous->objects) {
        if (p.model_id == obj.model_id &&
            (p.pose.translation - obj.pose.translation).norm() <= kSameObjectM) {
          obj.id = p.id;
          break;
        }
      }
    }
    if (obj.id.empty()) obj.id = absl::StrFormat("obj-%06d", next++);
  }
  // Two objects that took the same previous id: the later gets a new one.
  for (size_t i = 0; i < objects->size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if ((*objects)[j].id == (*objects)[i].id) {
        (*objects)[i].id = absl::StrFormat("obj-%06d", next++);
        break;
      }
    }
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

// Clusters of `remainder` → clusters, objects, meshes appended to `map`.
// Incremental passes: a recomputed cluster with the same extent (within two leaves) and point
// count (within 2 %) as one of `reuse`'s keeps that cluster's objects and meshes.
struct Reusable {
  const core::HybridMap* previous = nullptr;
  std::vector<const core::Cluster*> clusters;
};

const core::Cluster* FindSame(const Reusable* reuse, const Points& points, double leaf) {
  if (reuse == nullptr) return nullptr;
  const Eigen::AlignedBox3f box = BoxOf(points);
  for (const core::Cluster* c : reuse->clusters) {
    const double n = static_cast<double>(c->points.size());
    if (std::abs(n - static_cast<double>(points.size())) > 0.02 * n) continue;
    const Eigen::AlignedBox3f b = BoxOf(c->points);
    if ((b.min() - box.min()).cwiseAbs().maxCoeff() <= 2 * leaf &&
        (b.max() - box.max()).cwiseAbs().maxCoeff() <= 2 * leaf) {
      return c;
    }
  }
  return nullptr;
}

void ClustersObjectsMeshes(const Points& points, const Points& normals,
                           const std::vector<int>& remainder, double floor_z,
                           const std::vector<core::StructurePlane>& structure,
                           const RecognitionLibrary& library, const HybridOptions& o,
                           uint64_t* next_cluster, uint64_t* next_mesh, core::HybridMap* map,
                           HybridStats* stats, const Reusable* reuse = nullptr) {
  Clock::time_point t = Clock::now();
  Points rest(remainder.size()), rest_n(remainder.size());
  for (size_t i = 0; i < remainder.size(); ++i) {
    rest[i] = points[remainder[i]];
    rest_n[i] = normals[remainder[i]];
  }
  const int min_points = EffectiveMinClusterPoints(o);
  double object_diagonal = 0;
  for (const RecognitionModel& m : library.models()) {
    object_diagonal = std::max<double>(object_diagonal, m.size_m.head<2>().norm());
  }
  const std::vector<std::vector<int>> clusters = MergeStacked(
      rest,
      internal::EuclideanClusters(rest, o.cluster_tolerance_m, min_points, o.max_cluster_points),
      2 * o.cluster_tolerance_m, object_diagonal);
  stats->cluster_s += Since(t);
  const internal::Recogniser recogniser(library, o, structure, points);
  // Recognition and meshing per cluster on o.threads workers; results kept per cluster and
  // appended in cluster order, so they do not depend on the thread count.
  struct Result {
    core::Cluster cluster;
    std::vector<core::ObjectInstance> objects;
    std::vector<core::TriangleMesh> meshes;
    double recognition_s = 0, mesh_s = 0;
  };
  std::vector<Result> results(clusters.size());
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t k = next++; k < clusters.size(); k = next++) {
      Result& r = results[k];
      Points cn;
      for (int i : clusters[k]) {
        r.cluster.points.push_back(rest[i]);
        cn.push_back(rest_n[i]);
      }
      if (const core::Cluster* same = FindSame(reuse, r.cluster.points, o.leaf_m)) {
        for (const core::ObjectInstance& obj : reuse->previous->objects) {
          if (obj.cluster_id == same->id) r.objects.push_back(obj);
        }
        for (const core::TriangleMesh& mesh : reuse->previous->meshes) {
          if (mesh.cluster_id == same->id) r.meshes.push_back(mesh);
        }
        continue;
      }
      Clock::time_point t0 = Clock::now();
      const std::vector<int> unexplained =
          recogniser.Recognise(r.cluster.points, cn, 0, floor_z, &r.objects);
      r.recognition_s = Since(t0);
      t0 = Clock::now();
      // What no object explains: one mesh per connected piece.
      Points left;
      for (int i : unexplained) left.push_back(r.cluster.points[i]);
      for (const std::vector<int>& piece : internal::EuclideanClusters(
               left, o.cluster_tolerance_m, min_points, o.max_cluster_points)) {
        Points pts;
        for (int i : piece) pts.push_back(left[i]);
        core::TriangleMesh mesh = internal::TriangulateCluster(pts, o);
        if (!mesh.triangles.empty()) r.meshes.push_back(std::move(mesh));
      }
      r.mesh_s = Since(t0);
    }
  };
  std::vector<std::thread> workers;
  for (int w = 1; w < o.threads; ++w) workers.emplace_back(work);
  work();
  for (std::thread& w : workers) w.join();
  for (Result& r : results) {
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

absl::StatusOr<core::HybridMap> UpdateHybridMap(const core::PointCloud& map_points,
                                                const Eigen::AlignedBox3f& dirty,
                                                const core::HybridMap& previous,
                                                const RecognitionLibrary& library,
                                                const HybridOptions& options, HybridStats* stats) {
  if (absl::Status s = ValidateHybridOptions(options); !s.ok()) return s;
  if (dirty.isEmpty() || !dirty.min().allFinite() || !dirty.max().allFinite()) {
    return absl::InvalidArgumentError("dirty region is empty or not finite");
  }
  if (absl::Status s = CheckFinite(map_points); !s.ok()) return s;
  HybridStats local;
  HybridStats& st = stats ? *stats : local;
  st = HybridStats{};
  const Clock::time_point start = Clock::now();
  st.input_points = map_points.size();

  // Everything within reach of the dirty region: its clusters may extend by a model's size.
  double largest_model = 0;
  for (const RecognitionModel& m : library.models()) {
    largest_model = std::max<double>(largest_model, m.size_m.head<2>().norm());
  }
  Eigen::AlignedBox3f grown = dirty;
  const float margin = static_cast<float>(options.cluster_tolerance_m + largest_model);
  grown.min() -= Eigen::Vector3f(margin, margin, 0);
  grown.max() += Eigen::Vector3f(margin, margin, 0);
  grown.min().z() = -std::numeric_limits<float>::infinity();
  grown.max().z() = std::numeric_limits<float>::infinity();

  core::HybridMap map;
  // Every previous cluster the region touches is recomputed, and the region grows to cover it
  // (transitively), so no carried-over cluster overlaps what is recomputed.
  std::vector<char> drop_cluster(previous.clusters.size(), 0);
  std::vector<Eigen::AlignedBox3f> boxes;
  for (const core::Cluster& c : previous.clusters) boxes.push_back(BoxOf(c.points));
  Eigen::AlignedBox3f crop = grown;
  for (bool grew = true; grew;) {
    grew = false;
    for (size_t k = 0; k < boxes.size(); ++k) {
      if (drop_cluster[k] || !boxes[k].intersects(crop)) continue;
      drop_cluster[k] = 1;
      crop.extend(boxes[k]);
      grew = true;
    }
  }
  // Carry over what lies outside.
  uint64_t next_cluster = 1, next_mesh = 1;
  std::vector<uint64_t> dropped_ids;
  for (size_t k = 0; k < previous.clusters.size(); ++k) {
    next_cluster = std::max(next_cluster, previous.clusters[k].id + 1);
    if (drop_cluster[k]) {
      dropped_ids.push_back(previous.clusters[k].id);
    } else {
      map.clusters.push_back(previous.clusters[k]);
    }
  }
  auto dropped = [&](uint64_t id) {
    return std::find(dropped_ids.begin(), dropped_ids.end(), id) != dropped_ids.end();
  };
  for (const core::ObjectInstance& o : previous.objects) {
    if (!dropped(o.cluster_id)) map.objects.push_back(o);
  }
  for (const core::TriangleMesh& m : previous.meshes) {
    next_mesh = std::max(next_mesh, m.id + 1);
    if (!dropped(m.cluster_id)) map.meshes.push_back(m);
  }

  Clock::time_point t = Clock::now();
  core::PointCloud cropped;
  for (const Eigen::Vector3f& p : map_points.points) {
    if (crop.contains(p)) cropped.points.push_back(p);
  }
  const Points points = VoxelDownsample(cropped, options.leaf_m).points;
  st.downsampled_points = points.size();
  st.downsample_s = Since(t);

  // Structure: points explained by a previous plane go to it; the rest may hold new planes.
  t = Clock::now();
  const Points normals = internal::EstimateNormals(points, options.normal_radius_m);
  st.normals_s = Since(t);
  map.planes = previous.planes;
  std::vector<Points> plane_points(map.planes.size());
  std::vector<int> unassigned;
  std::vector<Eigen::AlignedBox3f> plane_boxes;
  for (const core::StructurePlane& p : map.planes) {
    Eigen::AlignedBox3f b = BoxOf(p.outline.empty() ? p.inliers : p.outline);
    b.min() -= Eigen::Vector3f::Constant(1.0f);
    b.max() += Eigen::Vector3f::Constant(1.0f);
    plane_boxes.push_back(b);
  }
  for (size_t i = 0; i < points.size(); ++i) {
    int owner = -1;
    for (size_t k = 0; k < map.planes.size() && owner < 0; ++k) {
      const Eigen::Vector3d n = map.planes[k].coefficients.head<3>();
      const double dist = n.dot(points[i].cast<double>()) + map.planes[k].coefficients(3);
      const bool normal_ok =
          !normals[i].allFinite() || std::abs(normals[i].cast<double>().dot(n)) >= 0.5;
      if (std::abs(dist) <= options.plane_distance_m && normal_ok &&
          plane_boxes[k].contains(points[i])) {
        owner = static_cast<int>(k);
      }
    }
    if (owner >= 0) {
      plane_points[owner].push_back(points[i]);
    } else {
      unassigned.push_back(static_cast<int>(i));
    }
  }
  // New planes in what is left (their floor/ceiling tests see the region only).
  Points left(unassigned.size()), left_n(unassigned.size());
  for (size_t i = 0; i < unassigned.size(); ++i) {
    left[i] = points[unassigned[i]];
    left_n[i] = normals[unassigned[i]];
  }
  std::vector<int> left_rest;
  double lowest_ceiling = std::numeric_limits<double>::quiet_NaN();
  for (const core::StructurePlane& p : previous.planes) {
    if (p.kind != core::PlaneKind::kCeiling) continue;
    const double h = -p.coefficients(3) / p.coefficients(2);
    if (!(h >= lowest_ceiling)) lowest_ceiling = h;
  }
  std::vector<core::StructurePlane> found =
      internal::ExtractPlanes(left, left_n, options, &left_rest, lowest_ceiling);
  for (core::StructurePlane& plane : found) {
    st.structure_points += plane.inliers.size();
    bool merged = false;
    for (size_t k = 0; k < map.planes.size() && !merged; ++k) {
      if (SamePlane(plane, map.planes[k])) {
        plane_points[k].insert(plane_points[k].end(), plane.inliers.begin(), plane.inliers.end());
        merged = true;
      }
    }
    if (!merged) {
      map.planes.push_back(plane);
      plane_points.emplace_back();
    }
  }
  for (size_t k = 0; k < map.planes.size(); ++k) {
    if (plane_points[k].empty()) continue;
    st.structure_points += plane_points[k].size();
    core::StructurePlane& plane = map.planes[k];
    Points inliers;
    for (const Eigen::Vector3f& p : plane.inliers) {
      if (!crop.contains(p)) inliers.push_back(p);
    }
    inliers.insert(inliers.end(), plane_points[k].begin(), plane_points[k].end());
    plane.inliers = std::move(inliers);
    FinishPlane(options, &plane);
  }
  AssignPlaneIds(&previous, &map.planes);
  st.structure_s = Since(t);

  // Clusters of the region; pieces of clusters kept from before are not duplicated.
  std::vector<int> remainder;
  for (int i : left_rest) remainder.push_back(unassigned[i]);
  st.remainder_points = remainder.size();
  double floor_z = PlaneHeightOrNan(map.planes);
  if (!std::isfinite(floor_z)) floor_z = BoxOf(points).min().z();
  core::HybridMap fresh;
  Reusable reuse;
  reuse.previous = &previous;
  for (size_t k = 0; k < previous.clusters.size(); ++k) {
    if (drop_cluster[k]) reuse.clusters.push_back(&previous.clusters[k]);
  }
  ClustersObjectsMeshes(points, normals, remainder, floor_z, map.planes, library, options,
                        &next_cluster, &next_mesh, &fresh, &st, &reuse);
  std::vector<core::ObjectInstance> kept_objects = map.objects;
  AssignObjectIds(&previous, &fresh.objects);
  // A fresh object may not reuse the id of an object carried over.
  uint64_t next_obj = 1;
  for (const core::ObjectInstance& o : previous.objects)
    next_obj = std::max(next_obj, ObjectNumber(o.id) + 1);
  for (const core::ObjectInstance& o : fresh.objects)
    next_obj = std::max(next_obj, ObjectNumber(o.id) + 1);
  for (core::ObjectInstance& o : fresh.objects) {
    for (const core::ObjectInstance& k : kept_objects) {
      if (k.id == o.id) o.id = absl::StrFormat("obj-%06d", next_obj++);
    }
  }
  map.clusters.insert(map.clusters.end(), fresh.clusters.begin(), fresh.clusters.end());
  map.objects.insert(map.objects.end(), fresh.objects.begin(), fresh.objects.end());
  map.meshes.insert(map.meshes.end(), fresh.meshes.begin(), fresh.meshes.end());
  FillCounts(map, &st);
  st.total_s = Since(start);
  return map;
}

}  // namespace hybridmap::mapping
