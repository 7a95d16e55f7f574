// A hand-made HybridMap for tests of the codec, the exporters and the services: a 10 × 6 × 3 m
// room (floor, ceiling, two walls), a chair and a desk from models/ with known poses, one box mesh
// and three clusters. Header-only, test code only.
#ifndef HYBRIDMAP_CORE_TESTING_HYBRID_FIXTURE_H_
#define HYBRIDMAP_CORE_TESTING_HYBRID_FIXTURE_H_

#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "core/hybrid_map.h"

namespace hybridmap::core::testing {

// Points on a rectangle spanned by `u` and `v` from `origin`, `step` apart.
inline std::vector<Eigen::Vector3f> GridPoints(const Eigen::Vector3f& origin,
                                               const Eigen::Vector3f& u, const Eigen::Vector3f& v,
                                               float step) {
  std::vector<Eigen::Vector3f> pts;
  const int nu = static_cast<int>(u.norm() / step), nv = static_cast<int>(v.norm() / step);
  for (int i = 0; i <= nu; ++i) {
    for (int j = 0; j <= nv; ++j) {
      pts.push_back(origin + u * (static_cast<float>(i) / static_cast<float>(nu)) +
                    v * (static_cast<float>(j) / static_cast<float>(nv)));
    }
  }
  return pts;
}

inline StructurePlane MakePlane(uint64_t id, PlaneKind kind, const Eigen::Vector3d& normal,
                                const Eigen::Vector3f& origin, const Eigen::Vector3f& u,
                                const Eigen::Vector3f& v, float step) {
  StructurePlane p;
  p.id = id;
  p.kind = kind;
  p.coefficients.head<3>() = normal;
  p.coefficients[3] = -normal.dot(origin.cast<double>());
  p.inliers = GridPoints(origin, u, v, step);
  p.outline = {origin, origin + u, origin + u + v, origin + v};
  return p;
}

// An axis-aligned closed box, 12 triangles, counter-clockwise seen from outside.
inline TriangleMesh MakeBox(uint64_t id, uint64_t cluster_id, const Eigen::Vector3f& lo,
                            const Eigen::Vector3f& hi) {
  TriangleMesh m;
  m.id = id;
  m.cluster_id = cluster_id;
  for (int i = 0; i < 8; ++i) {
    m.vertices.emplace_back((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(),
                            (i & 4) ? hi.z() : lo.z());
  }
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}

inline ObjectInstance MakeObject(const std::string& id, const std::string& model_id,
                                 const std::string& class_name, const Eigen::Vector3d& position,
                                 double yaw_rad, const Eigen::Vector3d& size, uint64_t cluster) {
  ObjectInstance o;
  o.id = id;
  o.model_id = model_id;
  o.class_name = class_name;
  o.pose.translation = position;
  o.pose.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()));
  o.size = size;
  o.confidence = 0.93;
  o.bbox_min = position - Eigen::Vector3d(size.x() / 2, size.y() / 2, 0);
  o.bbox_max = position + Eigen::Vector3d(size.x() / 2, size.y() / 2, size.z());
  o.cluster_id = cluster;
  o.fitness_rmse_m = 0.0125;
  return o;
}

inline Cluster MakeCluster(uint64_t id, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi) {
  Cluster c;
  c.id = id;
  // points on the box's faces, 5 cm apart
  const Eigen::Vector3f d = hi - lo;
  for (const auto& face :
       {GridPoints(lo, {d.x(), 0, 0}, {0, d.y(), 0}, 0.05f),
        GridPoints({lo.x(), lo.y(), hi.z()}, {d.x(), 0, 0}, {0, d.y(), 0}, 0.05f),
        GridPoints(lo, {d.x(), 0, 0}, {0, 0, d.z()}, 0.05f),
        GridPoints(lo, {0, d.y(), 0}, {0, 0, d.z()}, 0.05f)}) {
    c.points.insert(c.points.end(), face.begin(), face.end());
  }
  return c;
}

inline HybridMap MakeTestHybridMap() {
  HybridMap map;
  const float step = 0.25f;
  map.planes.push_back(MakePlane(1, PlaneKind::kFloor, {0, 0, 1}, {0, 0, 0}, {10, 0, 0},
                                 {0, 6, 0}, step));
  map.planes.push_back(MakePlane(2, PlaneKind::kCeiling, {0, 0, -1}, {0, 0, 3}, {0, 6, 0},
                                 {10, 0, 0}, step));
  map.planes.push_back(MakePlane(3, PlaneKind::kWall, {1, 0, 0}, {0, 0, 0}, {0, 6, 0},
                                 {0, 0, 3}, step));
  map.planes.push_back(MakePlane(4, PlaneKind::kWall, {0, -1, 0}, {0, 6, 0}, {10, 0, 0},
                                 {0, 0, 3}, step));
  map.objects.push_back(MakeObject("obj-000001", "chair", "chair", {2.0, 2.0, 0.0}, M_PI / 6,
                                   {0.513, 0.531, 0.8}, 11));
  map.objects.push_back(MakeObject("obj-000002", "desk", "desk", {6.0, 4.5, 0.0}, -M_PI / 2,
                                   {1.393, 0.543, 1.054}, 12));
  map.meshes.push_back(MakeBox(21, 13, {8.0f, 1.0f, 0.0f}, {8.5f, 1.5f, 0.6f}));
  map.clusters.push_back(MakeCluster(11, {1.75f, 1.75f, 0.0f}, {2.25f, 2.25f, 0.8f}));
  map.clusters.push_back(MakeCluster(12, {5.3f, 4.2f, 0.0f}, {6.7f, 4.8f, 1.05f}));
  map.clusters.push_back(MakeCluster(13, {8.0f, 1.0f, 0.0f}, {8.5f, 1.5f, 0.6f}));
  return map;
}

}  // namespace hybridmap::core::testing

#endif  // HYBRIDMAP_CORE_TESTING_HYBRID_FIXTURE_H_
